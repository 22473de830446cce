"""adp.integrations.openvla_oft.attach on tiny random OpenVLA-OFT models built from the
upstream code: unchanged results when full, the pruned sequence's bookkeeping, the kept
patches against a brute-force reference of the model's own layer 0, original positions
against the unpruned model with the dropped patches masked out, detach, errors."""

from __future__ import annotations

import errno
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import adp

torch = pytest.importorskip("torch")

from openvla_reference import (  # noqa: E402
    Capture,
    assert_same_selection,
    brute_force,
    keep_count,
    pruned_gate,
    reference_kept,
    view_quotas,
)

from adp.integrations import openvla_oft  # noqa: E402


def snapshot(obj: Any) -> dict[str, int]:
    return {k: id(v) for k, v in vars(obj).items()}


@pytest.mark.parametrize(("head", "proprio"), [("l1", False), ("diffusion", True)])
def test_full_gate_and_ratio_one_change_nothing(
    ov: SimpleNamespace, model: Any, heads: SimpleNamespace, head: str, proprio: bool
) -> None:
    inp = ov.inputs(2)
    want_actions, want_hidden = ov.predict(model, heads, head, proprio, **inp)
    before, before_lm = snapshot(model), snapshot(model.language_model)
    for gate, ratio, positions in (
        (adp.Gate("official"), 0.5, "compact"),  # the first window is full
        (pruned_gate(), 1.0, "compact"),
        (pruned_gate(), 1.0, "original"),
        (pruned_gate(), 0.999, "original"),  # pruned, and k = round(0.999·98) = 98
    ):
        with openvla_oft.attach(model, gate=gate, ratio=ratio, positions=positions) as handle:
            actions, hidden = ov.predict(model, heads, head, proprio, **inp)
            assert handle.forwards == 1
            if ratio < 1 and gate.pruned:  # scored and selected, every patch kept
                assert handle.pruned_forwards == 1
                assert handle.last_indices.tolist() == [list(range(2 * ov.PATCHES))]
            else:  # full, or ρ = 1: nothing to drop
                assert handle.pruned_forwards == 0
                assert handle.last_indices is None
        assert np.array_equal(actions, want_actions), (gate.state, ratio, positions)
        assert torch.equal(hidden, want_hidden)
        assert snapshot(model) == before
        assert snapshot(model.language_model) == before_lm
    actions, hidden = ov.predict(model, heads, head, proprio, **inp)  # detached
    assert np.array_equal(actions, want_actions)
    assert torch.equal(hidden, want_hidden)


@pytest.mark.parametrize(
    ("fixture", "images", "ratio", "split", "head", "proprio"),
    [
        ("model", 2, 0.5, [0.4, 0.6], "l1", True),
        ("model", 1, 0.25, None, "l1", False),
        ("model", 3, 0.6, [0.5, 0.3, 0.2], "diffusion", False),
        ("model", 3, 0.5, "0.4:0.6", None, False),  # two weights, three views; discrete
        ("gqa_model", 2, 0.3, None, "diffusion", True),
        ("gqa_model", 1, 0.7, None, "l1", True),
    ],
)
def test_pruned_forward_keeps_the_reference_patches(
    request: pytest.FixtureRequest,
    ov: SimpleNamespace,
    heads: SimpleNamespace,
    fixture: str,
    images: int,
    ratio: float,
    split: Any,
    head: str,
    proprio: bool,
) -> None:
    model = request.getfixturevalue(fixture)
    model.vision_backbone.set_num_images_in_input(images)
    try:
        inp = ov.inputs(images, seed=images)
        views = [ov.PATCHES] * images
        with Capture(model) as seen, ov.LanguageModelInputs(model) as full:
            ov.predict(model, heads, head, proprio, **inp)
        scores = brute_force(model, seen.text[0], seen.vision[0])
        want = reference_kept(scores, ratio, views, split)
        k = len(want)
        assert k == keep_count(ratio, ov.PATCHES * images)
        with openvla_oft.attach(model, gate=pruned_gate(), ratio=ratio, split=split) as handle:
            with ov.LanguageModelInputs(model) as pruned:
                actions, hidden = ov.predict(model, heads, head, proprio, **inp)
            got = handle.last_indices
            assert handle.kept() == k
        assert got.shape == (1, k)
        assert got.dtype == torch.int64
        assert_same_selection(got[0].tolist(), want, scores, views)
        # Every language-model forward (2 DDIM steps for diffusion) is shorter by
        # exactly L_vis − k, and the action slice still has ω·7 rows.
        assert len(pruned.calls) == len(full.calls) >= 1
        assert [n - (sum(views) - k) for n in full.lengths] == pruned.lengths
        assert hidden.shape == (1, 56, ov.HIDDEN)
        assert actions.shape == (8, 7)
        assert np.isfinite(actions).all()
        for call in pruned.calls:
            assert call["position_ids"] is None  # compact: the reference's numbering
            assert call["attention_mask"].shape == call["inputs_embeds"].shape[:2]
    finally:
        model.vision_backbone.set_num_images_in_input(2)


def test_quotas_of_the_split(ov: SimpleNamespace, model: Any, heads: SimpleNamespace) -> None:
    """ρ = 0.5 of 2 × 49 with 0.4:0.6: k = 49, quotas round(19.6) = 20 and round(29.4)
    = 29 (SPEC §6)."""
    assert ov.PATCHES == 49
    with openvla_oft.attach(model, gate=pruned_gate(), ratio=0.5, split="0.4:0.6") as handle:
        ov.predict(model, heads, "l1", False, **ov.inputs(2))
        kept = handle.last_indices[0]
    assert int((kept < 49).sum()) == 20
    assert int((kept >= 49).sum()) == 29


def masked_reference(model: Any, dropped: list[int]) -> Any:
    """Runs the unattached model with the dropped patches masked out of the attention
    mask upstream builds (a test-side wrapper of _build_multimodal_attention)."""
    original = model._build_multimodal_attention

    def build(input_embeddings: Any, projected_patch_embeddings: Any, attention_mask: Any) -> Any:
        embeds, mask = original(input_embeddings, projected_patch_embeddings, attention_mask)
        mask = mask.clone()
        mask[:, [1 + i for i in dropped]] = 0
        return embeds, mask

    model._build_multimodal_attention = build
    return model


@pytest.mark.parametrize(
    ("fixture", "head"), [("model", "l1"), ("model", "diffusion"), ("gqa_model", "l1")]
)
def test_original_positions_equal_masking_the_dropped_patches(
    request: pytest.FixtureRequest,
    ov: SimpleNamespace,
    heads: SimpleNamespace,
    fixture: str,
    head: str,
) -> None:
    model = request.getfixturevalue(fixture)
    inp = ov.inputs(2, seed=5)
    results = {}
    for positions in ("original", "compact"):
        with openvla_oft.attach(model, gate=pruned_gate(), ratio=0.4, positions=positions) as h:
            with ov.LanguageModelInputs(model) as seen:
                results[positions] = ov.predict(model, heads, head, True, **inp)
            kept = h.last_indices[0].tolist()
        if positions == "original":
            vision = 2 * ov.PATCHES
            for call in seen.calls:  # 0, 1 + kept, then 1 + L_vis + j: the unpruned numbering
                pos = call["position_ids"][0].tolist()
                assert pos[: 1 + len(kept)] == [0] + [1 + i for i in kept]
                rest = len(pos) - 1 - len(kept)
                assert pos[1 + len(kept) :] == list(range(1 + vision, 1 + vision + rest))
                assert call["attention_mask"] is not None
    dropped = sorted(set(range(2 * ov.PATCHES)) - set(kept))
    masked_reference(model, dropped)
    try:
        want_actions, want_hidden = ov.predict(model, heads, head, True, **inp)
    finally:
        del model._build_multimodal_attention
    actions, hidden = results["original"]
    np.testing.assert_allclose(actions, want_actions, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(hidden, want_hidden, rtol=1e-4, atol=1e-5)
    # The compact numbering computes something else: the position patch is what matters.
    compact_hidden = results["compact"][1]
    assert not torch.allclose(compact_hidden, want_hidden, rtol=1e-3, atol=1e-4)


def test_film(ov: SimpleNamespace, upstream: SimpleNamespace, heads: SimpleNamespace) -> None:
    """FiLM on (upstream's FiLMedPrismaticVisionBackbone, applied after attach as
    upstream's get_vla applies it after loading): pruned keeps the reference patches of
    the FiLM-conditioned features, full is unchanged."""
    model = ov.build(upstream, seed=3)
    early = openvla_oft.attach(model, gate=pruned_gate(), ratio=0.5, split=[0.4, 0.6])
    model.vision_backbone = upstream.film.FiLMedPrismaticVisionBackbone(
        vision_backbone=model.vision_backbone, llm_dim=ov.HIDDEN
    )
    inp = ov.inputs(2, seed=9)

    def run() -> Any:
        torch.manual_seed(0)
        with torch.inference_mode():
            return model.predict_action(
                **inp,
                unnorm_key=ov.UNNORM_KEY,
                action_head=heads.l1,
                proprio=np.zeros(8),
                proprio_projector=heads.proprio,
                use_film=True,
            )

    with ov.LanguageModelInputs(model) as lm:
        run()
    got = early.last_indices[0].tolist()
    early.detach()
    with Capture(model) as seen:
        want_actions, _ = run()
    with openvla_oft.attach(model):
        assert np.array_equal(run()[0], want_actions)
    scores = brute_force(model, seen.text[0], seen.vision[0])
    views = [ov.PATCHES] * 2
    assert_same_selection(got, reference_kept(scores, 0.5, views, [0.4, 0.6]), scores, views)
    # BOS, the kept half, proprio, 16 prompt tokens and the empty one, 56 actions, stop
    assert lm.lengths[0] == 1 + ov.PATCHES + 1 + 16 + 1 + 56 + 1


def test_queries_are_cached_by_the_instructions_token_ids(
    ov: SimpleNamespace, model: Any, heads: SimpleNamespace, monkeypatch: pytest.MonkeyPatch
) -> None:
    import adp.torch as at

    built = []
    build = at.TorchQuery.build

    def counting(text: Any, *args: Any, **kwargs: Any) -> Any:
        built.append(text.shape)
        return build(text, *args, **kwargs)

    monkeypatch.setattr(at.TorchQuery, "build", staticmethod(counting))
    a, b = (5190, 701, 278), (3638, 278, 701)  # same length, other words
    with openvla_oft.attach(model, gate=pruned_gate(), ratio=0.5) as handle:
        kept = {}
        for words in (a, a, b, a, b):
            inp = ov.inputs(2, seed=1, words=words)
            ov.predict(model, heads, "l1", False, **inp)
            kept.setdefault(words, []).append(handle.last_indices)
    assert len(built) == 2  # one query per instruction
    assert all(torch.equal(k, kept[a][0]) for k in kept[a])
    assert not torch.equal(kept[a][0], kept[b][0])
    for words in (a, b):  # each cached query is its own instruction's
        with Capture(model) as seen:
            ov.predict(model, heads, "l1", False, **ov.inputs(2, seed=1, words=words))
        scores = brute_force(model, seen.text[0], seen.vision[0])
        views = [ov.PATCHES] * 2
        want = reference_kept(scores, 0.5, views, None)
        assert_same_selection(kept[words][0][0].tolist(), want, scores, views)


def test_config_gives_gate_ratio_and_split(
    ov: SimpleNamespace, model: Any, heads: SimpleNamespace
) -> None:
    reference = {
        "decision_method": "adjacent",
        "initial_state": 1,
        "qk_keep_ratio": 0.3,
        "qk_keep_split": "0.25:0.75",
        "qk_layer": 0,
    }
    with openvla_oft.attach(model, config=reference) as handle:
        assert (handle.ratio, handle.split, handle.gate.state) == (0.3, [0.25, 0.75], "pruned")
        ov.predict(model, heads, "l1", False, **ov.inputs(2))
        kept = handle.last_indices[0]
        views = [ov.PATCHES] * 2
        assert kept.numel() == keep_count(0.3, sum(views))
        assert int((kept < views[0]).sum()) == view_quotas(kept.numel(), views, [0.25, 0.75])[0]
    # The reference's static pruning (use_dynamic_visual_strategy = false): the gate
    # from that config prunes every window.
    static = {"qk_keep_ratio": 0.5, "use_dynamic_visual_strategy": False}
    with openvla_oft.attach(model, config=static) as handle:
        for _ in range(2):
            assert handle.pruned
            ov.predict(model, heads, "l1", False, **ov.inputs(2))
            assert handle.last_indices is not None
            handle.gate.decide(1.0)
    with openvla_oft.attach(model, config=reference, ratio=0.5, split=None) as handle:
        assert handle.ratio == 0.5
        assert handle.split == [0.25, 0.75]


def test_detach_restores_the_instance(model: Any) -> None:
    before, before_lm = dict(vars(model)), dict(vars(model.language_model))
    handle = openvla_oft.attach(model, positions="original")
    assert "predict_action" in vars(model)
    assert "forward" in vars(model.language_model)
    assert handle.attached
    handle.detach()
    handle.detach()  # idempotent
    assert not handle.attached
    assert vars(model).keys() == before.keys()
    assert all(vars(model)[k] is v for k, v in before.items())
    assert all(vars(model.language_model)[k] is v for k, v in before_lm.items())
    assert vars(model.language_model).keys() == before_lm.keys()
    # An instance attribute that was there before comes back, not the class's method.
    marker = model.predict_action
    model.predict_action = marker
    try:
        with openvla_oft.attach(model):
            assert model.predict_action is not marker
        assert vars(model)["predict_action"] is marker
    finally:
        del model.predict_action


def test_a_rerun_refuses_the_logs_it_would_replace_unless_overwrite(
    model: Any, tmp_path: Path
) -> None:
    pattern = str(tmp_path / "logs" / "{task}" / "{episode:03d}.mcap")
    log = tmp_path / "logs" / "stack" / "001.mcap"
    with openvla_oft.attach(model, log=pattern) as handle:
        handle.episode(task="stack").end()
    before = log.read_bytes()
    with openvla_oft.attach(model, log=pattern) as handle:
        with pytest.raises(adp.LogError, match="overwrite=True") as caught:
            handle.episode(task="stack")
        assert caught.value.errno == errno.EEXIST
        assert handle.current_episode is None
        handle.episode(task="place").end()  # another task's log is new: written
    assert log.read_bytes() == before
    assert (tmp_path / "logs" / "place" / "001.mcap").is_file()
    with pytest.raises(adp.InputTypeError, match="overwrite: expected a bool"):
        openvla_oft.attach(model, log=pattern, overwrite="no")
    assert openvla_oft.attachment(model) is None
    with openvla_oft.attach(model, log=pattern, overwrite=True) as handle:
        episode = handle.episode(task="stack")
        assert episode.logger is not None
        assert episode.logger.path == log
        episode.next_chunk([0.1, 0.2, 0.3])  # the start pose: logged, unlike the first run
        episode.end()
    assert len(log.read_bytes()) > len(before)  # replaced by the new run's log


def test_a_model_dropped_while_attached_is_freed(
    ov: SimpleNamespace, upstream: SimpleNamespace
) -> None:
    import gc
    import weakref

    model = ov.build(upstream, seed=5)
    handle = openvla_oft.attach(model)
    ref = weakref.ref(model)
    del model
    gc.collect()
    assert ref() is None
    assert handle.model is None
    handle.detach()  # nothing left to restore


def test_detach_refuses_to_drop_a_later_patch(model: Any) -> None:
    handle = openvla_oft.attach(model)
    ours = model._process_vision_features
    model._process_vision_features = lambda *a, **k: ours(*a, **k)
    with pytest.raises(adp.InvalidValueError, match="_process_vision_features: replaced"):
        handle.detach()
    model._process_vision_features = ours
    handle.detach()
    assert "_process_vision_features" not in vars(model)


def test_errors(ov: SimpleNamespace, model: Any, heads: SimpleNamespace) -> None:
    with pytest.raises(adp.InputTypeError, match=r"OpenVLAForActionPrediction.*Linear.*lacks"):
        openvla_oft.attach(torch.nn.Linear(2, 2))
    with pytest.raises(adp.InputTypeError, match="LlamaForCausalLM, which lacks predict_action"):
        openvla_oft.attach(model.language_model)
    with pytest.raises(adp.InvalidValueError, match="positions: expected 'compact' or 'original'"):
        openvla_oft.attach(model, positions="packed")
    with pytest.raises(adp.InvalidValueError, match="gate, config: pass one"):
        openvla_oft.attach(model, gate=adp.Gate(), config={"qk_keep_ratio": 0.5})
    with pytest.raises(adp.ConfigError, match=r"layer: .* is 2"):
        openvla_oft.attach(model, config={"qk_keep_ratio": 0.5, "qk_layer": 2})
    for ratio in (0.0, -0.5, float("nan")):
        with pytest.raises(adp.InvalidValueError, match="ratio: must be finite and > 0"):
            openvla_oft.attach(model, ratio=ratio)
    with openvla_oft.attach(model, gate=pruned_gate(), ratio=1.5) as handle:
        assert not handle.pruned  # ρ ≥ 1 keeps every patch
        assert handle.kept() == 2 * ov.PATCHES
    with pytest.raises(adp.InvalidValueError, match=r"split: 3 view weights .* 2 camera views"):
        openvla_oft.attach(model, split=[0.2, 0.3, 0.5])
    assert "predict_action" not in vars(model)  # nothing was patched by a failed attach

    with openvla_oft.attach(model, gate=pruned_gate(), split=[0.4, 0.6]) as handle:
        with pytest.raises(adp.InputTypeError, match=r"attached to this .* already"):
            openvla_oft.attach(model)
        # Views that do not match get_num_images_in_input(): three images for two views.
        with pytest.raises(adp.ShapeError, match=r"pixel_values: expected 12 channels .* got 18"):
            ov.predict(model, heads, "l1", False, **ov.inputs(3))
        assert handle.last_indices is None
        ov.predict(model, heads, "l1", False, **ov.inputs(2))  # still works afterwards
        assert handle.last_indices is not None
    # The split is checked against the views of each call (one camera: see test_views).
    model.vision_backbone.set_num_images_in_input(3)
    try:
        with openvla_oft.attach(model, gate=pruned_gate(), split=[0.2, 0.3, 0.5]) as handle:
            model.vision_backbone.set_num_images_in_input(2)
            with pytest.raises(adp.InvalidValueError, match="split: 3 view weights"):
                ov.predict(model, heads, "l1", False, **ov.inputs(2))
            assert handle.last_indices is None
    finally:
        model.vision_backbone.set_num_images_in_input(2)
