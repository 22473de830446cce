"""adp.integrations.lerobot on tiny SmolVLA, π0 and π0.5 policies (see conftest.py):
the kept tokens against a float64 brute force from the backbone's own layer, the prefix
the backbone receives, exactness where nothing is pruned, detach, and what is refused."""

from __future__ import annotations

import copy
import warnings
from types import SimpleNamespace
from typing import Any

import pytest
import torch

import adp
import adp.torch as at
from adp.integrations import lerobot as adp_lerobot

# A static config: every chunk pruned (the reference's use_dynamic_visual_strategy off).
ALWAYS = {"use_dynamic_visual_strategy": False, "qk_keep_ratio": 0.5}


def position(batch: dict[str, Any]) -> Any:
    """The tests' pose: the first three numbers of the (normalised) state."""
    return batch["observation.state"][:, :3]


def layers_of(policy: Any) -> Any:
    model = policy.model
    if hasattr(model, "vlm_with_expert"):
        return model.vlm_with_expert.get_vlm_model().text_model.layers
    return model.paligemma_with_expert.paligemma.model.language_model.layers


def spans(policy: Any, inputs: dict[str, Any]) -> tuple[list[tuple[int, int]], int]:
    """The cameras' spans and the language's start in the prefix, from the config (the
    tests' policies have no special image tokens)."""
    cameras = len(policy.config.image_features)
    tokens = 16
    return [(c * tokens, tokens) for c in range(cameras)], cameras * tokens


@torch.no_grad()
def brute_force(policy: Any, inputs: dict[str, Any]) -> torch.Tensor:
    """SPEC §5's score of every image token, in float64, from the scoring layer's own
    modules (its input norm, q_proj, k_proj, its heads and logit scale): the mean over
    the query heads and the unmasked language tokens of ``q_t · k_v · scale``."""
    embs, _, _ = (t.double() if t.is_floating_point() else t for t in policy_prefix(policy, inputs))
    layer = copy.deepcopy(layers_of(policy)[0]).double()
    attn = layer.self_attn
    normed = layer.input_layernorm(embs)
    normed = normed[0] if isinstance(normed, tuple) else normed  # PiGemmaRMSNorm: (x, gate)
    d = attn.head_dim
    b, s, _ = embs.shape
    q = attn.q_proj(normed).view(b, s, -1, d)
    k = attn.k_proj(normed).view(b, s, -1, d)
    heads, kv = q.shape[2], k.shape[2]
    k = k.repeat_interleave(heads // kv, dim=2)
    cams, start = spans(policy, inputs)
    vision = torch.cat([torch.arange(c, c + n) for c, n in cams])
    tokens = inputs["observation.language.tokens"].shape[1]
    text = torch.arange(start, start + tokens)
    mask = inputs["observation.language.attention_mask"].double()
    logits = torch.einsum("bthd,bvhd->btv", q[:, text], k[:, vision]) * attn.scaling
    total = (logits * mask[:, :, None]).sum(1)
    return total / (heads * mask.sum(1, keepdim=True))


def policy_prefix(policy: Any, inputs: dict[str, Any]) -> tuple[Any, ...]:
    return LR.prefix_of(policy, inputs)


def expected(scores: torch.Tensor, ratio: float, views: list[int], split: Any) -> list[list[int]]:
    """The kept indices SPEC §6 gives for float64 scores: per camera the top ``k_c``,
    larger first, equal scores by lower index; checked to be no float32 tie."""
    quotas = at.quotas(sum(views), ratio, views, split, "official")
    out = []
    for row in scores:
        kept: list[int] = []
        start = 0
        for n, q in zip(views, quotas):
            part = row[start : start + n]
            order = sorted(range(n), key=lambda i: (-float(part[i]), i))
            if q < n:
                gap = float(part[order[q - 1]] - part[order[q]])
                assert gap > 1e-5 * float(part.abs().max()), "a near tie: pick another seed"
            kept += [start + i for i in sorted(order[:q])]
            start += n
        out.append(kept)
    return out


LR: Any = None


@pytest.fixture(autouse=True)
def _helpers(lr: SimpleNamespace) -> None:
    global LR
    LR = lr


@pytest.fixture(scope="module")
def policies(lr: SimpleNamespace) -> dict[str, Any]:
    return {name: lr.build(name) for name in ("smolvla", "pi0", "pi05")}


@pytest.mark.parametrize(("ratio", "split"), [(0.5, None), (0.3, "0.25:0.75")])
def test_kept_tokens_equal_a_float64_brute_force_per_camera_and_sample(
    lr: SimpleNamespace, policies: dict[str, Any], kind: str, ratio: float, split: Any
) -> None:
    policy = policies[kind]
    inputs = lr.batch(policy, size=3, seed=5, pad=2)
    want = expected(brute_force(policy, inputs), ratio, [16, 16], split)
    gate = adp.Gate.from_config(ALWAYS)
    with adp_lerobot.attach(policy, gate=gate, ratio=ratio, split=split, pose=position) as h:
        lr.chunk(policy, inputs)
        assert h.pruned_forwards == 1
        assert h.last_samples == [True] * 3
        assert h.views() == [16, 16]
        assert h.last_indices is not None
        assert h.last_scores is not None
        assert h.last_indices.tolist() == want
        brute = brute_force(policy, inputs)
        torch.testing.assert_close(h.last_scores.double(), brute, rtol=1e-4, atol=1e-6)
    assert len({tuple(r) for r in want}) == 3  # the samples keep different tokens


def test_the_prefix_is_shorter_by_exactly_the_dropped_tokens_in_every_step(
    lr: SimpleNamespace, policies: dict[str, Any], kind: str
) -> None:
    policy = policies[kind]
    inputs = lr.batch(policy, size=2, seed=1)
    with lr.Backbone(policy) as full:
        lr.chunk(policy, inputs)
    lengths = full.prefix_lengths()
    assert len(lengths) == 1 + lr.DENOISE
    assert len(set(lengths)) == 1
    prefix = lengths[0]
    with lr.Backbone(policy) as pruned:
        handle = adp_lerobot.attach(policy, config=ALWAYS, ratio=0.25, pose=position)
        lr.chunk(policy, inputs)
        handle.detach()
    k = handle.kept([16, 16])
    assert k == 8
    assert pruned.prefix_lengths() == [prefix - (32 - k)] * (1 + lr.DENOISE)
    assert handle.last_prefix_len == prefix - (32 - k)
    # compact positions: the prefix numbered 0 … S'−1 per sample, the suffix after it
    prefill = pruned.calls[0]["positions"]
    assert prefill.tolist() == [list(range(prefix - 24))] * 2


def test_full_decisions_ratio_one_and_detach_are_bit_identical(
    lr: SimpleNamespace, policies: dict[str, Any], kind: str
) -> None:
    policy = policies[kind]
    inputs = lr.batch(policy, size=2, seed=2, pad=1)
    before = {name: dict(vars(obj)) for name, obj in (("policy", policy), ("model", policy.model))}
    reference = lr.chunk(policy, inputs)
    # a full window (the official preset starts full)
    with adp_lerobot.attach(policy, pose=position) as h:
        assert not h.pruned
        torch.testing.assert_close(lr.chunk(policy, inputs), reference, rtol=0, atol=0)
        assert (h.forwards, h.pruned_forwards, h.last_indices) == (1, 0, None)
    # ρ = 1 with a gate that says pruned
    with adp_lerobot.attach(policy, config=ALWAYS, ratio=1.0, pose=position) as h:
        assert h.gate.pruned
        assert torch.equal(lr.chunk(policy, inputs), reference)
        assert h.pruned_forwards == 0
    # a ρ < 1 that keeps every token: also the unpruned path
    with adp_lerobot.attach(policy, config=ALWAYS, ratio=0.999, pose=position) as h:
        assert torch.equal(lr.chunk(policy, inputs), reference)
    # pruned, then detached
    handle = adp_lerobot.attach(policy, config=ALWAYS, ratio=0.5, pose=position)
    assert not torch.equal(lr.chunk(policy, inputs), reference)
    handle.detach()
    handle.detach()  # idempotent
    assert adp_lerobot.attachment(policy) is None
    assert torch.equal(lr.chunk(policy, inputs), reference)
    for name, obj in (("policy", policy), ("model", policy.model)):
        now = vars(obj)
        assert now.keys() == before[name].keys(), name
        assert all(now[k] is before[name][k] for k in now), name


def test_compact_pruning_equals_the_full_prefix_with_the_dropped_tokens_masked(
    lr: SimpleNamespace, policies: dict[str, Any], kind: str
) -> None:
    """Dropping tokens from the prefix is masking them out: lerobot's positions and
    masks, derived from the shortened prefix, are those of the full prefix with the
    dropped tokens' pad_masks false."""
    policy = policies[kind]
    inputs = lr.batch(policy, size=2, seed=3)
    with adp_lerobot.attach(policy, config=ALWAYS, ratio=0.5, pose=position) as h:
        pruned = lr.chunk(policy, inputs)
        indices = h.last_indices
    assert indices is not None
    model = policy.model
    original = type(model).embed_prefix

    def masked(*args: Any, **kwargs: Any) -> Any:
        embs, pad, att = original(model, *args, **kwargs)
        drop = torch.ones(pad.shape[0], 32, dtype=torch.bool)
        drop.scatter_(1, indices, False)
        pad = pad.clone()
        pad[:, :32] &= ~drop
        return embs, pad, att

    model.embed_prefix = masked
    try:
        reference = lr.chunk(policy, inputs)
    finally:
        del model.embed_prefix
    torch.testing.assert_close(pruned, reference, rtol=1e-4, atol=1e-5)


def test_original_positions_are_the_unpruned_ones(
    lr: SimpleNamespace, policies: dict[str, Any], kind: str
) -> None:
    policy = policies[kind]
    inputs = lr.batch(policy, size=2, seed=4, pad=2)
    with lr.Backbone(policy) as full:
        reference = lr.chunk(policy, inputs)
    with lr.Backbone(policy) as pruned:
        handle = adp_lerobot.attach(
            policy, config=ALWAYS, ratio=0.5, positions="original", pose=position
        )
        actions = lr.chunk(policy, inputs)
        indices = handle.last_indices
        handle.detach()
    assert indices is not None
    assert torch.isfinite(actions).all()
    assert not torch.equal(actions, reference)
    cams = torch.arange(32)
    for b in range(2):
        whole = full.calls[0]["positions"][b]
        keep = torch.cat([cams[indices[b]], torch.arange(32, whole.shape[0])])
        assert pruned.calls[0]["positions"][b].tolist() == whole[keep].tolist()
        for step in range(1, 1 + lr.DENOISE):  # every denoising step: the suffix's offset
            assert torch.equal(pruned.calls[step]["positions"][b], full.calls[step]["positions"][b])


def test_a_batch_with_some_samples_pruned_masks_their_dropped_tokens(
    lr: SimpleNamespace, policies: dict[str, Any], kind: str
) -> None:
    """One gate per environment: where only some are pruned the prefix keeps its
    length, the pruned samples' dropped tokens masked out, the others untouched."""
    policy = policies[kind]
    inputs = lr.batch(policy, size=2, seed=6)
    reference = lr.chunk(policy, inputs)
    gates = [adp.Gate.from_config(ALWAYS), adp.Gate("official")]  # pruned, full
    with lr.Backbone(policy) as seen:
        handle = adp_lerobot.attach(policy, gate=gates, ratio=0.5, pose=position)
        actions = lr.chunk(policy, inputs)
        assert handle.gates == gates
        assert handle.last_samples == [True, False]
        handle.detach()
    assert seen.prefix_lengths()[0] == lr.prefix_of(policy, inputs)[0].shape[1]
    torch.testing.assert_close(actions[1], reference[1], rtol=0, atol=1e-6)
    assert not torch.allclose(actions[0], reference[0])
    with (
        pytest.raises(adp.ShapeError, match="2 gates"),
        adp_lerobot.attach(policy, gate=gates, pose=position),
    ):
        lr.chunk(policy, lr.batch(policy, size=3))


def test_absent_cameras_keep_their_quota_masked(lr: SimpleNamespace) -> None:
    """π0 pads a camera missing from the batch with a masked image; SmolVLA reads a
    per-sample ``…_padding_mask``. Their tokens take their camera's quota, still masked
    out; the present camera's selection is the brute force's."""
    policy = lr.pi("pi0", seed=3)
    inputs = lr.batch(policy, size=2, seed=7)
    del inputs["observation.images.wrist"]
    with adp_lerobot.attach(policy, config=ALWAYS, ratio=0.5, pose=position) as h:
        actions = lr.chunk(policy, inputs)
        indices = h.last_indices
    assert torch.isfinite(actions).all()
    assert indices is not None
    full = dict(inputs, **{"observation.images.wrist": torch.zeros(2, 3, 32, 32)})
    scores = brute_force(policy, full)  # the present camera's scores do not depend on it
    assert [r[:8] for r in indices.tolist()] == [
        r[:8] for r in expected(scores, 0.5, [16, 16], None)
    ]

    smol = lr.smolvla(seed=4)
    inputs = lr.batch(smol, size=2, seed=8)
    inputs["observation.images.wrist_padding_mask"] = torch.tensor([True, False])
    with adp_lerobot.attach(smol, config=ALWAYS, ratio=0.5, pose=position) as h:
        actions = lr.chunk(smol, inputs)
    assert torch.isfinite(actions).all()
    assert h.last_indices is not None
    assert h.last_indices.shape == (2, 16)


def test_select_action_windows_and_reset(lr: SimpleNamespace, policies: dict[str, Any]) -> None:
    """One window per executed chunk (n_action_steps = 4): the gate's decisions equal
    a gate fed the same poses by hand, and each chunk runs in its window's state."""
    policy = policies["smolvla"]
    reference = adp.Gate("official")
    handle = adp_lerobot.attach(policy, pose=position, ratio=0.5)
    states = []
    policy.reset()
    for step in range(4 * 5):
        inputs = lr.batch(policy, size=1, seed=100 + step)
        reference.observe(position(inputs)[0].tolist())
        if step % 4 == 0:
            if step:
                want = reference.close_window()
                states.append(want.state)
            before = handle.pruned_forwards
        with torch.inference_mode():
            action = policy.select_action(inputs)
        assert action.shape == (1, 7)
        if step % 4 == 0:
            assert handle.pruned_forwards - before == int(reference.pruned)
    got = handle.decisions[0]
    assert [d.state for d in got] == states
    assert len(got) == 4
    assert [d.delta for d in got] == [d.delta for d in reference.history]
    assert handle.forwards == 5
    policy.reset()  # a new episode: the gate starts over at the next call
    with torch.inference_mode():
        policy.select_action(lr.batch(policy, seed=1))
    assert handle.decisions == [[]]
    assert handle.gate.window == 1
    handle.detach()


def test_one_action_per_chunk_accumulates_the_window(
    lr: SimpleNamespace, policies: dict[str, Any]
) -> None:
    policy = policies["pi0"]
    policy.config.n_action_steps = 1
    try:
        handle = adp_lerobot.attach(policy, pose=position, window=3, ratio=0.5)
        assert handle.window == 3
        policy.reset()
        for step in range(7):
            with torch.inference_mode():
                policy.select_action(lr.batch(policy, seed=step))
        assert handle.forwards == 7  # a chunk per call
        assert len(handle.decisions[0]) == 2  # windows of 3 calls closed at calls 3 and 6
        handle.detach()
        with pytest.raises(adp.InvalidValueError, match="window"):
            adp_lerobot.attach(policy, pose=position, window=0)
    finally:
        policy.config.n_action_steps = 4
    with pytest.raises(adp.InvalidValueError, match="whole number of chunks"):
        adp_lerobot.attach(policy, pose=position, window=6)


def test_wrappers_are_handled_or_refused(lr: SimpleNamespace, policies: dict[str, Any]) -> None:
    policy = policies["smolvla"]
    inputs = lr.batch(policy, size=1, seed=9)
    # torch.compile(policy) compiles forward only: adp attaches to the module it wraps
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit, imported by dynamo
        compiled = torch.compile(policy)
    with adp_lerobot.attach(compiled, config=ALWAYS, pose=position) as h:
        assert adp_lerobot.attachment(compiled) is h
        assert h.policy is policy
        torch.manual_seed(0)
        with torch.inference_mode():
            compiled.predict_action_chunk(dict(inputs))
        assert h.pruned_forwards == 1
    # compile_model=True: lerobot's sample_actions is a compiled graph: refused
    precision = torch.get_float32_matmul_precision()
    built = lr.smolvla(seed=1, compile_model=True)
    torch.set_float32_matmul_precision(precision)  # lerobot sets it globally
    with pytest.raises(adp.InputTypeError, match="compile_model=True"):
        adp_lerobot.attach(built, pose=position)
    # PEFT with lerobot's default targets (the action expert): handled
    peft = pytest.importorskip("peft")
    base = lr.smolvla(seed=2)
    base.config.pretrained_path = str(lr.folder)  # lerobot fine-tunes a saved policy only
    wrapped = base.wrap_with_peft()
    assert isinstance(wrapped, peft.PeftModel)
    with adp_lerobot.attach(wrapped, config=ALWAYS, pose=position) as h:
        torch.manual_seed(0)
        with torch.inference_mode():
            wrapped.predict_action_chunk(dict(inputs))
        assert h.pruned_forwards == 1
    # LoRA on the scoring layer, not merged: scored through the adapted projection
    config = peft.LoraConfig(target_modules=r".*text_model\.layers\.0\.self_attn\.q_proj")
    base = lr.smolvla(seed=3)
    base.config.pretrained_path = str(lr.folder)
    adapted = base.wrap_with_peft(peft_config=config)
    with torch.no_grad():
        for name, p in adapted.named_parameters():
            if "lora_B" in name:
                p.normal_(0, 0.5)  # PEFT starts B at zero: make the adapter count
    with adp_lerobot.attach(adapted, config=ALWAYS, pose=position) as h:
        torch.manual_seed(0)
        with torch.inference_mode():
            adapted.predict_action_chunk(dict(inputs))
        scores = h.last_scores
    assert scores is not None
    merged = adapted.merge_and_unload()
    torch.testing.assert_close(scores.double(), brute_force(merged, inputs), rtol=1e-4, atol=1e-6)
    assert not torch.allclose(scores.double(), brute_force(lr.smolvla(seed=3), inputs))


def test_a_chunk_that_bypasses_embed_prefix_is_an_error(
    lr: SimpleNamespace, policies: dict[str, Any]
) -> None:
    """Never a silent no-op: a pruned chunk that did not pass through the patched
    embed_prefix raises."""
    policy = lr.smolvla(seed=5)
    model = policy.model

    def bypass(*args: Any, **kwargs: Any) -> Any:
        patched = model.__dict__.pop("embed_prefix")
        try:
            return type(model).sample_actions(model, *args, **kwargs)
        finally:
            model.__dict__["embed_prefix"] = patched

    model.sample_actions = bypass
    with (
        adp_lerobot.attach(policy, config=ALWAYS, pose=position),
        pytest.raises(adp.InputTypeError, match="without calling"),
    ):
        lr.chunk(policy, lr.batch(policy))


def test_refusals(lr: SimpleNamespace, policies: dict[str, Any]) -> None:
    policy = policies["pi0"]
    with pytest.raises(adp.InputTypeError, match="SmolVLAPolicy, PI0Policy or PI05Policy"):
        adp_lerobot.attach(torch.nn.Linear(2, 2))
    with pytest.raises(adp.ConfigError, match="pose"):
        adp_lerobot.attach(policy)
    with pytest.raises(adp.ConfigError, match=r"normalises observation\.state"):
        adp_lerobot.attach(policy, pose=[0, 1, 2])
    with pytest.raises(adp.ConfigError, match="layer"):
        adp_lerobot.attach(policy, config={"qk_layer": 1}, pose=position)
    with pytest.raises(adp.InvalidValueError, match="split"):
        adp_lerobot.attach(policy, split=[0.2, 0.3, 0.5], pose=position)
    with pytest.raises(adp.InvalidValueError, match="positions"):
        adp_lerobot.attach(policy, positions="shifted", pose=position)
    with pytest.raises(adp.InvalidValueError, match="ratio"):
        adp_lerobot.attach(policy, ratio=0.0, pose=position)
    with (
        adp_lerobot.attach(policy, pose=position),
        pytest.raises(adp.InputTypeError, match="already"),
    ):
        adp_lerobot.attach(policy, pose=position)
    # a scoring layer adp does not know
    layers = layers_of(policy)
    norm = layers[0].input_layernorm
    layers[0].input_layernorm = torch.nn.LayerNorm(norm.weight.shape[0])
    try:
        with pytest.raises(adp.InputTypeError, match="PiGemma"):
            adp_lerobot.attach(policy, pose=position)
    finally:
        layers[0].input_layernorm = norm
    # an adaptive (adaRMS) norm, as π0.5's action expert has: not a PaliGemma layer
    norm.dense = torch.nn.Linear(4, 3 * norm.weight.shape[0])
    try:
        with pytest.raises(adp.InputTypeError, match="adaptive"):
            adp_lerobot.attach(policy, pose=position)
    finally:
        del norm.dense
        norm.dense = None
    smol = policies["smolvla"]
    layer = layers_of(smol)[0]
    unknown = type("MyDecoderLayer", (torch.nn.Module,), {})()
    unknown.self_attn, unknown.input_layernorm = layer.self_attn, layer.input_layernorm
    layers_of(smol)[0] = unknown
    try:
        with pytest.raises(adp.InputTypeError, match="MyDecoderLayer"):
            adp_lerobot.attach(smol, pose=position)
    finally:
        layers_of(smol)[0] = layer
