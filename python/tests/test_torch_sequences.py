"""A pruned forward fed with the selection's ``position_ids`` and ``attention_mask`` is the
full model with the dropped tokens masked out, whatever the cache setting and attention
implementation; in batches with text padding and with one gate per sample too."""

from __future__ import annotations

from typing import Any

import pytest

import adp

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

import adp.torch as at  # noqa: E402

try:
    from transformers import masking_utils
except ImportError:  # transformers 4.x
    masking_utils = None

HIDDEN = 64
PREFIX, VISION, TEXT = 1, 32, 7  # [BOS, 2 views of 16 patches, the instruction]
SUFFIX = TEXT


def tiny(name: str, attn: str) -> Any:
    cfg = getattr(transformers, f"{name}Config")(
        hidden_size=HIDDEN,
        intermediate_size=128,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=2,
        vocab_size=100,
        attn_implementation=attn,
    )
    torch.manual_seed(0)
    return getattr(transformers, f"{name}Model")(cfg).eval()


def states(seed: int, *shape: int) -> Any:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed))


def reference(model: Any, seq: Any, keep: Any, pad: Any) -> Any:
    """The full model with every dropped token masked out (and padding), original
    positions: the outputs at the kept tokens, per sample."""
    with torch.no_grad():
        out = model(inputs_embeds=seq, attention_mask=keep * pad, use_cache=False)
    return out.last_hidden_state


@pytest.mark.parametrize("use_cache", [False, True])
@pytest.mark.parametrize("attn", ["eager", "sdpa"])
@pytest.mark.parametrize("name", ["Llama", "Qwen2"])
def test_pruned_forward_is_the_masked_full_forward(name: str, attn: str, use_cache: bool) -> None:
    model = tiny(name, attn)
    b = 2
    bos, vision, text = (
        states(1, b, PREFIX, HIDDEN),
        states(2, b, VISION, HIDDEN),
        states(3, b, TEXT, HIDDEN),
    )
    pad = torch.ones(b, PREFIX + VISION + SUFFIX, dtype=torch.int64)
    pad[1, -2:] = 0  # sample 1's instruction is two tokens shorter (right padding)
    text_mask = pad[:, -TEXT:]
    sel = at.VisionSelector(model.layers[0], ratio=0.4, views=2, split=[0.4, 0.6])
    kept = sel.select(
        vision,
        torch.cat([bos, text], 1),
        text_mask=torch.cat([torch.ones(b, 1, dtype=torch.int64), text_mask], 1),
        positions=(PREFIX, SUFFIX),
        attention_mask=pad,
    )
    assert kept.indices is not None
    assert kept.position_ids is not None
    assert kept.attention_mask is not None
    k = kept.indices.shape[1]
    assert kept.attention_mask.shape == (b, PREFIX + k + SUFFIX)
    assert kept.attention_mask[1, -2:].tolist() == [0, 0]
    with torch.no_grad():
        got = model(
            inputs_embeds=torch.cat([bos, kept.embeddings, text], 1),
            position_ids=kept.position_ids,
            attention_mask=kept.attention_mask,
            use_cache=use_cache,
        ).last_hidden_state
    keep = torch.zeros(b, PREFIX + VISION + SUFFIX, dtype=torch.int64)
    keep.scatter_(1, kept.position_ids, 1)
    want = reference(model, torch.cat([bos, vision, text], 1), keep, pad)
    for s in range(b):
        real = kept.attention_mask[s].bool()
        cols = kept.position_ids[s][real]
        err = (got[s][real] - want[s, cols]).abs().max().item()
        assert err < 1e-5, f"sample {s}: {err}"
    # Position ids alone, without a cache, read each gap as a new packed sequence
    # (transformers 5): the reason the mask comes with them.
    if not use_cache and hasattr(masking_utils, "find_packed_sequence_indices"):
        with torch.no_grad():
            wrong = model(
                inputs_embeds=torch.cat([bos, kept.embeddings, text], 1)[:1],
                position_ids=kept.position_ids[:1],
                use_cache=False,
            ).last_hidden_state
        assert (wrong[0] - want[0, kept.position_ids[0]]).abs().max().item() > 1e-3


def test_one_gate_per_sample_prunes_only_its_sample() -> None:
    model = tiny("Llama", "sdpa")
    b = 3
    gates = [
        adp.Gate("official", initial_state="pruned"),
        adp.Gate("official"),
        adp.Gate("official", initial_state="pruned"),
    ]
    sel = at.VisionSelector(model.layers[0], ratio=0.25, views=2)
    pruner = at.ActionAwarePruner(sel, gates)
    assert pruner.pruned_samples == [True, False, True]
    bos, vision, text = (
        states(4, b, 1, HIDDEN),
        states(5, b, VISION, HIDDEN),
        states(6, b, TEXT, HIDDEN),
    )
    out = pruner(vision, torch.cat([bos, text], 1), positions=(1, TEXT))
    assert out.pruned
    assert out.samples is not None
    assert out.vision_mask is not None
    assert out.samples.tolist() == [True, False, True]
    assert out.embeddings.shape == (b, VISION, HIDDEN)  # the longest sample: all of sample 1
    k = sel.kept(VISION)
    assert out.vision_mask.sum(1).tolist() == [k, VISION, k]
    assert out.indices is not None
    assert out.indices[1].tolist() == list(range(VISION))
    # each pruned sample keeps exactly what it keeps alone
    for s in (0, 2):
        alone = sel.select(vision[s], torch.cat([bos, text], 1)[s])
        assert alone.indices is not None
        assert out.indices[s, :k].tolist() == alone.indices.tolist()
    assert out.position_ids is not None
    assert out.attention_mask is not None
    with torch.no_grad():
        got = model(
            inputs_embeds=torch.cat([bos, out.embeddings, text], 1),
            position_ids=out.position_ids,
            attention_mask=out.attention_mask,
            use_cache=False,
        ).last_hidden_state
    keep = torch.zeros(b, 1 + VISION + TEXT, dtype=torch.int64)
    for s in range(b):
        keep[s, out.position_ids[s][out.attention_mask[s].bool()]] = 1
    want = reference(model, torch.cat([bos, vision, text], 1), keep, torch.ones_like(keep))
    for s in range(b):
        real = out.attention_mask[s].bool()
        err = (got[s][real] - want[s, out.position_ids[s][real]]).abs().max().item()
        assert err < 1e-5, f"sample {s}: {err}"
    # the gates are fed per sample; the shape must match the number of gates
    decisions = pruner.step_all(torch.full((b, 8, 7), 0.01))
    assert [d.window for d in decisions] == [2, 2, 2]
    pruner.observe_all(torch.zeros(b, 3))
    with pytest.raises(adp.ShapeError, match="one row per gate"):
        pruner.step_all(torch.zeros(2, 8, 7))
    with pytest.raises(adp.ShapeError, match="one per gate"):
        pruner(vision[:2], torch.cat([bos, text], 1)[:2])
    with pytest.raises(adp.InvalidValueError, match="3 gates"):
        pruner.step(torch.zeros(8, 7))
    pruner.reset(1)
    assert [g.window for g in pruner.gates] == [2, 1, 2]
    with pytest.raises(adp.InvalidValueError, match="gate: each sample needs its own"):
        at.ActionAwarePruner(sel, [gates[0], gates[0]])
    batch = at.ActionAwarePruner.from_config({"preset": "paper"}, model.layers[0], batch=4)
    assert len(batch.gates) == 4
    assert len({id(g) for g in batch.gates}) == 4


def test_passthrough_keeps_the_call_the_same() -> None:
    model = tiny("Llama", "eager")
    pruner = at.ActionAwarePruner(at.VisionSelector(model.layers[0], ratio=0.5))
    assert not pruner.pruned
    vision, text = states(7, 1, VISION, HIDDEN), states(8, 1, TEXT, HIDDEN)
    out = pruner(vision, text, positions=(1, TEXT))
    assert not out.pruned
    assert out.embeddings is vision
    assert out.position_ids is not None
    assert out.attention_mask is not None
    assert out.position_ids.tolist() == [list(range(1 + VISION + TEXT))]
    assert out.attention_mask.tolist() == [[1] * (1 + VISION + TEXT)]
    assert (pruner.forwards, pruner.pruned_forwards) == (1, 0)


def test_text_mask_excludes_padding_from_the_query() -> None:
    """A padded instruction scores (and keeps) exactly what the unpadded one does."""
    model = tiny("Qwen2", "sdpa")
    sel = at.VisionSelector(model.layers[0], ratio=0.5, views=2, split=[0.4, 0.6])
    text, vision = states(9, 1, 10, HIDDEN), states(10, 1, 256, HIDDEN)
    padded = torch.cat([text, states(11, 1, 6, HIDDEN)], 1)  # six pad embeddings
    mask = torch.tensor([[1] * 10 + [0] * 6])
    alone = sel.select(vision, text)
    masked = sel.select(vision, padded, text_mask=mask)
    unmasked = sel.select(vision, padded)
    assert alone.scores is not None
    assert masked.scores is not None
    assert torch.allclose(masked.scores, alone.scores, rtol=1e-5, atol=1e-6)
    assert alone.indices is not None
    assert masked.indices is not None
    assert unmasked.indices is not None
    assert masked.indices.tolist() == alone.indices.tolist()
    assert unmasked.indices.tolist() != alone.indices.tolist()  # padding would change them
    # a batch of a padded and an unpadded instruction: per sample, as alone
    both = torch.cat([padded, torch.cat([text, text[:, :6]], 1)], 0)
    masks = torch.tensor([[1] * 10 + [0] * 6, [1] * 16])
    batch = sel.select(torch.cat([vision, vision], 0), both, text_mask=masks)
    assert batch.scores is not None
    assert torch.allclose(batch.scores[0], alone.scores[0], rtol=1e-5, atol=1e-6)
    full16 = sel.select(vision, both[1:])
    assert full16.scores is not None
    assert torch.allclose(batch.scores[1], full16.scores[0], rtol=1e-5, atol=1e-6)
    # NaN in the padding stays out of the scores
    nan_pad = padded.clone()
    nan_pad[0, 12] = float("nan")
    clean = sel.select(vision, nan_pad, text_mask=mask)
    assert clean.scores is not None
    assert torch.isfinite(clean.scores).all()
    with pytest.raises(adp.InvalidValueError, match="sample 1 has no text token"):
        sel.select(torch.cat([vision, vision]), both, text_mask=torch.tensor([[1] * 16, [0] * 16]))
    with pytest.raises(adp.ShapeError, match="text_mask: expected shape"):
        sel.select(vision, padded, text_mask=mask[:, :5])
    with pytest.raises(adp.InputTypeError, match="text_mask: expected a bool or integer"):
        sel.select(vision, padded, text_mask=mask.float())


def test_batch_mean_selects_once_for_the_batch() -> None:
    model = tiny("Llama", "eager")
    sel = at.VisionSelector(model.layers[0], ratio=0.5, views=2, batch_mean=True)
    text, vision = states(12, 3, TEXT, HIDDEN), states(13, 3, VISION, HIDDEN)
    out = sel.select(vision, text)
    assert out.indices is not None
    assert out.scores is not None
    want = at.select(out.scores.mean(0), 0.5, 2)
    assert all(row.tolist() == want.tolist() for row in out.indices)
    assert torch.equal(out.embeddings, vision[:, want])
    per_sample = sel.select(vision, text, batch_mean=False)
    assert per_sample.indices is not None
    assert not all(r.tolist() == want.tolist() for r in per_sample.indices)
    pruner = at.ActionAwarePruner(
        at.VisionSelector(model.layers[0], ratio=0.5, views=2),
        adp.Gate("official", initial_state="pruned"),
        batch_mean=True,
    )
    shared = pruner(vision, text)
    assert shared.indices is not None
    assert shared.indices.tolist() == out.indices.tolist()
