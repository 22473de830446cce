"""adp.torch under the reference config's switches (static pruning, pruning off, the
scoring layer, ρ ≥ 1), its query cache keyed by content and by the weights' versions
(load_state_dict, a changed embedding, a replaced projection, a move), and its input
checks, each a documented adp exception (quantised weights included)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import adp

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

import adp.torch as at  # noqa: E402
from adp.torch import integration as kit  # noqa: E402

HIDDEN = 64


def tiny(layers: int = 4, seed: int = 0) -> Any:
    cfg = transformers.LlamaConfig(
        hidden_size=HIDDEN,
        intermediate_size=128,
        num_hidden_layers=layers,
        num_attention_heads=4,
        num_key_value_heads=2,
        vocab_size=100,
    )
    torch.manual_seed(seed)
    return transformers.LlamaModel(cfg).eval()


def states(seed: int, *shape: int) -> Any:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed))


REFERENCE = {
    "qk_keep_enabled": True,
    "qk_layer": 0,
    "qk_keep_ratio": 0.5,
    "qk_keep_split": [0.4, 0.6],
    "use_dynamic_visual_strategy": True,
    "decision_method": "adjacent",
    "adjacent_extrema_window": 3,
    "initial_state": 0,
    "delta_method": "net",
    "L_eff": 0.15,
}


def run_loop(pruner: Any, windows: int = 8) -> list[bool]:
    """Which forwards prune over an episode of alternating fast and slow windows."""
    vision, text = states(1, 1, 32, HIDDEN), states(2, 1, 6, HIDDEN)
    pruned = []
    position = np.zeros(3)
    pruner.reset()
    pruner.observe(position)
    for w in range(windows):
        pruned.append(pruner(vision, text, token_ids="task").pruned)
        for _ in range(8):
            position = position + (0.02 if w % 2 == 0 else 0.001)
            pruner.observe(position)
        pruner.close_window()
    return pruned


def gate_loop(config: dict[str, Any], windows: int = 8) -> list[bool]:
    """The episode of `run_loop` through a plain `adp.Gate` of the same config: whether
    each window runs pruned."""
    gate = adp.Gate.from_config(config)
    position = np.zeros(3)
    gate.observe(position)
    pruned = []
    for w in range(windows):
        pruned.append(gate.pruned)
        for _ in range(8):
            position = position + (0.02 if w % 2 == 0 else 0.001)
            gate.observe(position)
        gate.close_window()
    return pruned


def test_dynamic_static_and_off_as_the_reference_loop() -> None:
    model = tiny()
    dynamic = at.ActionAwarePruner.from_config(REFERENCE, model, views=2)
    assert dynamic.selector.layer_index == 0
    got = run_loop(dynamic)
    # Each forward prunes exactly when a gate of the same config, fed the same
    # positions, says the window runs pruned.
    assert got == gate_loop(REFERENCE)
    # And by hand (SPEC §3–4, extrema τ = 3 with the reference's ties and history, reset
    # after 3): fast (F) and slow (s) windows alternate; windows 1–3 run full (three
    # deltas are needed); 4: δ₃ = F ≥ max(F, s), pruned; 5: δ₄ = s equals δ₂ (the
    # same steps from the same kind of start), between min and max: the middle case,
    # pruned; 6: F again, pruned (a streak of 3); 7: s, full (below δ₄ by a rounding, and
    # a fourth pruned one would have been reset anyway); 8: F, pruned.
    assert got == [False, False, False, True, True, True, False, True]
    # the loop overwrites qk_keep_enabled with the gate's state: no effect, and noted
    overwritten = at.ActionAwarePruner.from_config(
        {**REFERENCE, "qk_keep_enabled": False}, model, views=2
    )
    assert run_loop(overwritten) == got
    assert "qk_keep_enabled" in overwritten.gate.notes
    # static: every forward pruned, from the first on
    static = at.ActionAwarePruner.from_config(
        {**REFERENCE, "use_dynamic_visual_strategy": False}, model, views=2
    )
    assert run_loop(static) == [True] * 8
    assert set(static.gate.notes) >= {"decision_method", "adjacent_extrema_window"}
    assert "qk_keep_ratio" not in static.gate.notes
    # off: no forward pruned
    off = at.ActionAwarePruner.from_config(
        {**REFERENCE, "use_dynamic_visual_strategy": False, "qk_keep_enabled": False},
        model,
        views=2,
    )
    assert run_loop(off) == [False] * 8
    assert "qk_keep_ratio" in off.gate.notes
    assert off.pruned_forwards == 0


def test_keep_ratio_of_one_or_more_is_a_no_op() -> None:
    model = tiny()
    for ratio in (1.0, 1.5):
        pruner = at.ActionAwarePruner.from_config(
            {**REFERENCE, "qk_keep_ratio": ratio, "use_dynamic_visual_strategy": False},
            model,
            views=2,
        )
        assert pruner.selector.ratio == 1.0
        vision, text = states(3, 1, 512, HIDDEN), states(4, 1, 6, HIDDEN)
        out = pruner(vision, text)
        assert not out.pruned
        assert out.embeddings is vision
        assert pruner.selector.kept(512) == 512
    sel = at.VisionSelector(model.layers[0], ratio=1.0, views=2, split=[0.4, 0.6])
    assert not sel.select(states(5, 1, 512, HIDDEN), states(6, 1, 6, HIDDEN)).pruned
    assert at.VisionSelector(model.layers[0], ratio=3.0).kept(10) == 10


def test_the_scoring_layer_follows_qk_layer() -> None:
    model = tiny()
    config = {**REFERENCE, "qk_layer": 3}
    pruner = at.ActionAwarePruner.from_config(config, model, views=2)
    assert pruner.selector.layer_index == 3
    assert pruner.selector.weights.w_q is model.layers[3].self_attn.q_proj.weight
    same = at.ActionAwarePruner.from_config(config, model.layers[3], views=2)
    assert same.selector.layer_index == 3
    with pytest.raises(adp.ConfigError, match="layer 3, but the layer passed is layer 0"):
        at.ActionAwarePruner.from_config(config, model.layers[0], views=2)
    with pytest.raises(adp.ConfigError, match="has 4 decoder layers"):
        at.ActionAwarePruner.from_config({**REFERENCE, "qk_layer": 4}, model, views=2)
    weights = at.LayerWeights.from_layer(model.layers[0])
    with pytest.raises(adp.ConfigError, match="layer passed is layer 0"):
        at.ActionAwarePruner.from_config(config, weights, views=2)
    # layer 3 scores layer 3's inputs: hidden_states[3] of a forward
    seq = states(7, 1, 6 + 32, HIDDEN)
    with torch.no_grad():
        hidden = model(inputs_embeds=seq, output_hidden_states=True).hidden_states[3]
    pruner.gate.reset()
    text, vision = hidden[:, :6], hidden[:, 6:]
    scores = pruner.selector.scores(vision, text)
    layer = model.layers[3]
    attn = layer.self_attn
    q = attn.q_proj(layer.input_layernorm(text)).unflatten(-1, (4, 16)).transpose(1, 2)
    k = attn.k_proj(layer.input_layernorm(vision)).unflatten(-1, (2, 16)).transpose(1, 2)
    logits = q @ k.repeat_interleave(2, dim=1).transpose(-1, -2) / 4.0
    assert torch.allclose(scores, logits.mean(dim=(1, 2)), rtol=1e-4, atol=1e-5)


def test_the_query_cache_never_serves_a_stale_query() -> None:
    model = tiny()
    sel = at.VisionSelector(model.layers[0], ratio=0.5, cache_size=4)
    text, vision = states(8, 1, 7, HIDDEN), states(9, 1, 32, HIDDEN)
    first = sel.scores(vision, text, token_ids="pick")
    # the same key with other text: rebuilt, never the old query
    other = sel.scores(vision, text * 2.0 + 1.0, token_ids="pick")
    assert not torch.allclose(other, first)
    assert torch.equal(other, sel.scores(vision, text * 2.0 + 1.0))
    # the same key with another batch size: another entry, no error
    two = sel.scores(torch.cat([vision, vision]), torch.cat([text, text]), token_ids="pick")
    assert two.shape == (2, 32)
    assert torch.allclose(two[0], first)
    # token ids at layer 0 are the content: served without comparing the states
    ids = torch.arange(7).unsqueeze(0)
    q1 = sel.query(text, token_ids=ids)
    assert sel.query(text.clone(), token_ids=ids) is q1
    assert sel.query(text, token_ids=ids.tolist()) is q1  # a list of ids is the same key
    assert sel.query(text, token_ids=ids.numpy()) is q1  # and so is a NumPy array
    assert sel.query(text, token_ids=torch.arange(1, 8).unsqueeze(0)) is not q1
    # ... but not at a layer > 0, where the states depend on the vision tokens
    deep = at.VisionSelector(model.layers[2], ratio=0.5)
    d1 = deep.query(text, token_ids=ids)
    assert deep.query(text.clone(), token_ids=ids) is d1
    assert deep.query(text + 1.0, token_ids=ids) is not d1
    # a mask is part of the content
    masked = sel.query(text, token_ids="pick", text_mask=torch.tensor([[1] * 5 + [0] * 2]))
    assert masked is not sel.query(text, token_ids="pick")
    assert len(sel._queries) <= 4
    off = at.VisionSelector(model.layers[0], cache_size=0)
    assert off.query(text, token_ids="pick") is not off.query(text, token_ids="pick")
    with pytest.raises(adp.InputTypeError, match="hashable key"):
        sel.query(text, token_ids={"not": "hashable"})


def test_step_checks_chunks_as_gate_step() -> None:
    model = tiny()
    for bad in (torch.zeros(7, 8), torch.zeros(2, 28), torch.zeros(2, 8, 7), torch.zeros(8, 6)):
        pruner = at.ActionAwarePruner(at.VisionSelector(model.layers[0]), adp.Gate("paper"))
        with pytest.raises(adp.ShapeError, match=r"actions: expected an array of shape \(ω, 7\)"):
            pruner.step(bad)
        with pytest.raises(adp.ShapeError):
            adp.Gate("paper").step(bad.numpy())
        assert pruner.gate.window == 1  # nothing changed
    pruner = at.ActionAwarePruner(at.VisionSelector(model.layers[0]), adp.Gate("paper"))
    with pytest.raises(adp.InputTypeError, match="complex"):
        pruner.step(torch.zeros(8, 7, dtype=torch.complex64))
    assert pruner.step(torch.full((8, 7), 0.01, dtype=torch.bfloat16)).window == 2


def test_strict_inputs_raise_documented_exceptions() -> None:
    model = tiny()
    layer = model.layers[0]
    w = at.LayerWeights.from_layer(layer)
    text, vision = states(10, 1, 7, HIDDEN), states(11, 1, 32, HIDDEN)
    sel = at.VisionSelector(layer)
    cases: list[tuple[type[Exception], str, Any]] = [
        (
            adp.InvalidValueError,
            "eps: must be finite and non-negative",
            lambda: at.LayerWeights(
                w.w_q, w.w_k, w.heads, w.kv_heads, norm_weight=w.norm_weight, eps=-1e-6
            ),
        ),
        (
            adp.InvalidValueError,
            "eps",
            lambda: at.LayerWeights(w.w_q, w.w_k, w.heads, w.kv_heads, eps=float("nan")),
        ),
        (
            adp.InputTypeError,
            "w_q: expected floating-point",
            lambda: at.LayerWeights(w.w_q.long(), w.w_k, w.heads, w.kv_heads),
        ),
        (
            adp.InputTypeError,
            "heads: expected an integer",
            lambda: at.LayerWeights(w.w_q, w.w_k, 4.0, w.kv_heads),
        ),  # type: ignore[arg-type]
        (
            adp.InvalidValueError,
            "cache_size: must be ≥ 0",
            lambda: at.VisionSelector(layer, cache_size=-1),
        ),
        (
            adp.InputTypeError,
            "cache_size: expected an integer",
            lambda: at.VisionSelector(layer, cache_size=2.5),
        ),  # type: ignore[arg-type]
        (
            adp.InvalidValueError,
            "ratio: must be finite and > 0",
            lambda: at.VisionSelector(layer, ratio=0.0),
        ),
        (adp.InvalidValueError, "ratio", lambda: at.VisionSelector(layer, ratio=float("nan"))),
        (adp.InvalidValueError, "rounding", lambda: at.VisionSelector(layer, rounding="up")),
        (
            adp.InputTypeError,
            "vision: expected real numbers, got complex",
            lambda: sel.select(vision.to(torch.complex64), text),
        ),
        (
            adp.InputTypeError,
            "text: expected floating-point",
            lambda: sel.select(vision, torch.zeros(1, 7, dtype=torch.int64)),
        ),
        (
            adp.InputTypeError,
            "vision: expected a torch tensor",
            lambda: sel.select(vision.numpy(), text),
        ),
        (adp.ShapeError, "vision: expected", lambda: sel.select(vision[0, 0], text)),
        (adp.ShapeError, "text: expected", lambda: sel.select(vision, text[..., :10])),
        (
            adp.ShapeError,
            "vision: expected a batch of 2",
            lambda: sel.select(vision, torch.cat([text, text])),
        ),
        (adp.InputTypeError, "positions", lambda: sel.select(vision, text, positions=(1,))),  # type: ignore[arg-type]
        (adp.InvalidValueError, "prefix", lambda: sel.select(vision, text, positions=(-1, 0))),
        (
            adp.ShapeError,
            "attention_mask: expected shape",
            lambda: sel.select(
                vision, text, positions=(1, 2), attention_mask=torch.ones(1, 5, dtype=torch.int64)
            ),
        ),
        (
            adp.InvalidValueError,
            "needs positions",
            lambda: sel.select(vision, text, attention_mask=torch.ones(1, 32, dtype=torch.int64)),
        ),
        (
            adp.InputTypeError,
            "scores: expected real",
            lambda: at.select(torch.zeros(4, dtype=torch.complex64), 0.5),
        ),
        (
            adp.InvalidValueError,
            "views: expected positive integer",
            lambda: at.select(torch.zeros(4), 0.5, views=[2.5, 1.5]),
        ),  # type: ignore[list-item]
        (
            adp.InputTypeError,
            "gate: expected an adp.Gate",
            lambda: at.ActionAwarePruner(sel, "official"),
        ),  # type: ignore[arg-type]
    ]
    for exc, match, call in cases:
        with pytest.raises(exc, match=match):
            call()


def test_decoder_layers_and_scoring_layer() -> None:
    model = tiny(layers=2)
    assert kit.decoder_layers(model) is model.layers
    causal = transformers.LlamaForCausalLM(model.config)
    assert kit.decoder_layers(causal) is causal.model.layers
    assert kit.decoder_layers(torch.nn.Linear(2, 2)) is None
    assert kit.scoring_layer(model, 1) is model.layers[1]
    assert kit.scoring_layer(model.layers[1], 1) is model.layers[1]
    with pytest.raises(adp.ConfigError, match="has 2 decoder layers"):
        kit.scoring_layer(model, 2)
    with pytest.raises(adp.ConfigError, match="the layer passed is layer 1"):
        kit.scoring_layer(model.layers[1], 0)


def test_the_query_cache_is_keyed_by_the_weights_versions() -> None:
    """load_state_dict after a query was cached: the next query is the new weights' (as a
    fresh selector's), never the stale one; unchanged weights keep serving the cache."""
    model = tiny(layers=2)
    layer = model.layers[0]
    embed = model.get_input_embeddings()
    sel = at.VisionSelector(layer, ratio=0.5, embedding=embed)
    ids = torch.arange(7).unsqueeze(0)
    text, vision = embed(ids).detach(), states(2, 1, 32, HIDDEN)
    first = sel.query(text, token_ids=ids)
    assert sel.query(text, token_ids=ids) is first  # a hit
    stale = first.score(vision)
    other = tiny(layers=2, seed=5)
    model.load_state_dict(other.state_dict())  # in place: the same tensors, new values
    text = embed(ids).detach()
    got = sel.scores(vision, text, token_ids=ids)
    want = at.VisionSelector(model.layers[0], ratio=0.5).scores(vision, text)
    assert torch.equal(got, want)
    assert not torch.allclose(got, stale)
    # Only the embedding changes: the text states of the same ids change, so does the query.
    q = sel.query(text, token_ids=ids)
    with torch.no_grad():
        embed.weight.mul_(2.0)
    assert sel.query(embed(ids).detach(), token_ids=ids) is not q
    # A projection replaced by another module: re-read.
    q = sel.query(text, token_ids=ids)
    fresh = torch.nn.Linear(HIDDEN, HIDDEN, bias=False)
    layer.self_attn.q_proj = fresh
    assert sel.query(text, token_ids=ids) is not q
    assert sel.weights.w_q is fresh.weight
    # Moved to another dtype: re-read (its tensors are new storage).
    model.to(torch.float64)
    text64 = text.double()
    q64 = sel.query(text64, token_ids=ids)
    assert q64.weight.dtype == torch.float32  # accumulated in float32, from float64 weights
    assert sel.weights.w_q.dtype == torch.float64
    assert sel.query(text64, token_ids=ids) is q64


def test_weights_watch() -> None:
    model = tiny(layers=2)
    layer = model.layers[0]
    watch = at.WeightsWatch(layer)
    assert not watch.changed()
    with torch.no_grad():
        layer.mlp.up_proj.weight.add_(1.0)  # not read by the score
    assert not watch.changed()
    with torch.no_grad():
        layer.self_attn.k_proj.weight.add_(1.0)
    assert watch.changed()
    assert not watch.changed()
    layer.input_layernorm.weight.data = layer.input_layernorm.weight.data.clone()
    assert watch.changed()
    weights = at.LayerWeights.from_layer(layer)
    fixed = at.WeightsWatch(weights)
    with torch.no_grad():
        weights.w_q.add_(1.0)  # the layer's own q_proj weight
    assert fixed.changed()


def test_ratio_is_checked_when_set() -> None:
    sel = at.VisionSelector(tiny(layers=2).layers[0], ratio=0.5)
    sel.ratio = 2.0
    assert not sel.prunes
    with pytest.raises(adp.InvalidValueError, match="ratio: must be finite and > 0"):
        sel.ratio = 0.0
    assert sel.ratio == 2.0


def test_quantised_projections_are_refused_with_what_to_do() -> None:
    layer = tiny(layers=2).layers[0]
    q8 = torch.nn.Parameter(torch.zeros(HIDDEN, HIDDEN, dtype=torch.int8), requires_grad=False)
    layer.self_attn.q_proj.weight = q8
    with pytest.raises(adp.InputTypeError, match=r"q_proj\.weight is torch\.int8 .*load_in_8bit"):
        at.VisionSelector(layer)
