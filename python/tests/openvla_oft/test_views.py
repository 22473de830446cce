"""Cameras, order and batches on tiny OpenVLA-OFT models: a one-camera model accepts the
reference JSON's ``qk_keep_split`` with a note and keeps what ``split=None`` keeps;
``order="score"`` keeps the same patches in descending score, as the reference's
``torch.topk`` path without a split returns them; a padded batch through upstream's
``predict_action`` (which itself refuses batches at its ``(8, 7)`` reshape) scores each
sample without its padding, or once from the averaged scores with ``batch_mean``."""

from __future__ import annotations

import warnings
from types import SimpleNamespace
from typing import Any

import pytest
from openvla_reference import (
    Capture,
    assert_same_selection,
    brute_force,
    keep_count,
    pruned_gate,
    reference_kept,
)

import adp

torch = pytest.importorskip("torch")

from adp.integrations import openvla_oft  # noqa: E402

# The reference's prune_v2_config.json as its authors ship it, its split for two cameras.
REFERENCE = {
    "decision_method": "adjacent",
    "initial_state": 1,
    "qk_keep_ratio": 0.5,
    "qk_keep_split": "0.4:0.6",
    "qk_layer": 0,
}
NOTE = r"split: \[0\.4, 0\.6\] weighs 2 views, but the model has one camera view"


@pytest.fixture
def one_camera(model: Any) -> Any:
    model.vision_backbone.set_num_images_in_input(1)
    yield model
    model.vision_backbone.set_num_images_in_input(2)


def test_one_camera_accepts_the_reference_split_with_a_note(
    ov: SimpleNamespace, one_camera: Any, heads: SimpleNamespace
) -> None:
    model = one_camera
    inp = ov.inputs(1, seed=4)
    with pytest.warns(UserWarning, match=NOTE):
        handle = openvla_oft.attach(model, config=REFERENCE)
    with handle:
        assert handle.split == [0.4, 0.6]  # as configured; no effect on one view
        assert len(handle.notes) == 1
        assert handle.kept() == keep_count(0.5, ov.PATCHES)
        ov.predict(model, heads, "l1", False, **inp)
        got = handle.last_indices[0].tolist()
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # noted once, not at every call
            ov.predict(model, heads, "l1", False, **inp)
    with openvla_oft.attach(model, gate=pruned_gate(), ratio=0.5, split=None) as handle:
        ov.predict(model, heads, "l1", False, **inp)
        assert handle.last_indices[0].tolist() == got
    with Capture(model) as seen:
        ov.predict(model, heads, "l1", False, **inp)
    scores = brute_force(model, seen.text[0], seen.vision[0])
    views = [ov.PATCHES]
    assert_same_selection(got, reference_kept(scores, 0.5, views, None), scores, views)


def test_a_camera_removed_after_attach_is_noted_at_the_call(
    ov: SimpleNamespace, model: Any, heads: SimpleNamespace
) -> None:
    with openvla_oft.attach(model, config=REFERENCE) as handle:
        assert handle.notes == []
        model.vision_backbone.set_num_images_in_input(1)
        try:
            with pytest.warns(UserWarning, match=NOTE):
                ov.predict(model, heads, "l1", False, **ov.inputs(1))
            assert handle.last_indices.shape == (1, keep_count(0.5, ov.PATCHES))
            assert len(handle.notes) == 1
        finally:
            model.vision_backbone.set_num_images_in_input(2)


@pytest.mark.parametrize("images", [1, 2])
def test_order_score_is_the_references_topk_order(
    ov: SimpleNamespace, model: Any, heads: SimpleNamespace, images: int
) -> None:
    model.vision_backbone.set_num_images_in_input(images)
    try:
        inp = ov.inputs(images, seed=9)
        kept = {}
        for order in ("position", "score"):
            with openvla_oft.attach(
                model, gate=pruned_gate(), ratio=0.4, order=order, positions="original"
            ) as handle:
                assert handle.order == order
                with ov.LanguageModelInputs(model) as lm:
                    ov.predict(model, heads, "l1", False, **inp)
                kept[order] = handle.last_indices[0]
                scores = handle.last_scores[0]
        k = kept["position"].numel()
        assert kept["position"].tolist() == sorted(kept["score"].tolist())  # the same patches
        if images == 1:  # the reference's path without a split: torch.topk over the view
            assert torch.equal(kept["score"], torch.topk(scores, k).indices)
        values = scores[kept["score"]]
        assert bool((values[:-1] >= values[1:]).all())  # descending score
        # Each kept patch keeps its own position id, in the order it now has.
        pos = lm.calls[0]["position_ids"][0].tolist()
        assert pos[: 1 + k] == [0] + [1 + int(i) for i in kept["score"]]
    finally:
        model.vision_backbone.set_num_images_in_input(2)
    with pytest.raises(adp.InvalidValueError, match="order: expected 'position' or 'score'"):
        openvla_oft.attach(model, order="topk")


PAD = 32000


def padded_batch(ov: SimpleNamespace) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Two prompts of different lengths, the shorter padded on the left (so that both end
    with upstream's empty token and its one-sample insertion is skipped), with their
    attention mask; and each sample alone, unpadded."""
    words = ([5190, 701, 278, 3638, 4306], [3638, 278])
    rows = [[*ov.prompt_ids(list(w))[0].tolist(), 29871] for w in words]
    width = max(len(r) for r in rows)
    pixels = torch.randn(2, 12, ov.IMAGE, ov.IMAGE, generator=torch.Generator().manual_seed(3))
    ids = torch.tensor([[PAD] * (width - len(r)) + r for r in rows])
    mask = torch.tensor([[0] * (width - len(r)) + [1] * len(r) for r in rows])
    batch = {"input_ids": ids, "attention_mask": mask, "pixel_values": pixels}
    alone = [
        {
            "input_ids": torch.tensor([r]),
            "attention_mask": torch.ones(1, len(r), dtype=torch.long),
            "pixel_values": pixels[b : b + 1],
        }
        for b, r in enumerate(rows)
    ]
    return batch, alone


@pytest.mark.parametrize("batch_mean", [False, True])
def test_a_padded_batch_is_scored_without_its_padding(
    ov: SimpleNamespace, model: Any, heads: SimpleNamespace, batch_mean: bool
) -> None:
    batch, alone = padded_batch(ov)
    views = [ov.PATCHES] * 2
    per_sample = []
    for inp in alone:
        with Capture(model) as seen:
            ov.predict(model, heads, "l1", False, **inp)
        per_sample.append(brute_force(model, seen.text[0], seen.vision[0]))
    with openvla_oft.attach(model, gate=pruned_gate(), ratio=0.5, batch_mean=batch_mean) as h:
        # Upstream's predict_action runs one sample: its L1 head's reshape(8, 7) refuses
        # two, after the language model ran on the pruned batch.
        with pytest.raises(RuntimeError, match=r"shape '\[8, 7\]' is invalid"):
            ov.predict(model, heads, "l1", False, **batch)
        got = h.last_indices
    assert got.shape == (2, keep_count(0.5, sum(views)))
    if batch_mean:
        assert torch.equal(got[0], got[1])
        mean = (per_sample[0] + per_sample[1]) / 2
        assert_same_selection(got[0].tolist(), reference_kept(mean, 0.5, views, None), mean, views)
    else:
        for b, scores in enumerate(per_sample):
            want = reference_kept(scores, 0.5, views, None)
            assert_same_selection(got[b].tolist(), want, scores, views)
