"""Weights that change after attach on tiny OpenVLA-OFT models, and the weights adp can
or cannot score through: ``load_state_dict`` of the language model and a changed input
embedding are seen at the next pruned call (the kept patches are a fresh selection's,
not the cached query's); unmerged PEFT LoRA adapters on ``q_proj``/``k_proj`` are scored
through the adapted projections (against the brute force through the model's own
adapted modules), followed when disabled or merged, and seen when injected after attach;
DoRA and quantised weights are refused with what to do."""

from __future__ import annotations

import copy
import warnings
from types import SimpleNamespace
from typing import Any

import pytest
from openvla_reference import (
    Capture,
    assert_same_selection,
    brute_force,
    pruned_gate,
    reference_kept,
)

import adp

torch = pytest.importorskip("torch")

from adp.integrations import openvla_oft  # noqa: E402

RATIO = 0.5


def reference(ov: SimpleNamespace, model: Any, heads: Any, inp: dict[str, Any]) -> Any:
    """The kept patches SPEC §5-6 give for ``model`` (not attached) on ``inp``, with the
    scores (brute force through the model's own layer-0 modules)."""
    with Capture(model) as seen:
        ov.predict(model, heads, "l1", False, **inp)
    scores = brute_force(model, seen.text[0], seen.vision[0])
    return reference_kept(scores, RATIO, [ov.PATCHES] * 2, None), scores


def kept(ov: SimpleNamespace, model: Any, heads: Any, handle: Any, inp: dict[str, Any]) -> Any:
    ov.predict(model, heads, "l1", False, **inp)
    return handle.last_indices[0].tolist()


def check(ov: SimpleNamespace, got: list[int], want: Any) -> None:
    assert_same_selection(got, want[0], want[1], [ov.PATCHES] * 2)


def test_weights_loaded_after_attach_are_scored(
    ov: SimpleNamespace, upstream: SimpleNamespace, heads: SimpleNamespace
) -> None:
    model = ov.build(upstream, seed=31)
    twin = copy.deepcopy(model)  # changed alike, never attached: the reference
    other = ov.build(upstream, seed=32)
    inp = ov.inputs(2, seed=6)
    with openvla_oft.attach(model, gate=pruned_gate(), ratio=RATIO) as handle:
        before = kept(ov, model, heads, handle, inp)
        check(ov, before, reference(ov, twin, heads, inp))
        # The language model only: the vision features stay, the query must not.
        for m in (model, twin):
            m.language_model.load_state_dict(other.language_model.state_dict())
        after = kept(ov, model, heads, handle, inp)
        want = reference(ov, twin, heads, inp)
        check(ov, after, want)
        assert after != before  # what the stale query would have kept
        # The input embedding alone (the query's cache key is the prompt's token ids).
        for m in (model, twin):
            with torch.no_grad():
                m.get_input_embeddings().weight.mul_(-1.5)
        embedded = kept(ov, model, heads, handle, inp)
        check(ov, embedded, reference(ov, twin, heads, inp))
        assert embedded != after


def lora(peft: Any, **options: Any) -> Any:
    return peft.LoraConfig(
        r=4, lora_alpha=8, target_modules=["q_proj", "k_proj"], init_lora_weights=False, **options
    )


def peft_model(peft: Any, model: Any, **options: Any) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return peft.get_peft_model(model, lora(peft, **options))


def test_unmerged_lora_adapters_are_scored_through(
    ov: SimpleNamespace, upstream: SimpleNamespace, heads: SimpleNamespace
) -> None:
    peft = pytest.importorskip("peft")
    base = ov.build(upstream, seed=33)
    inp = ov.inputs(2, seed=7)
    plain = reference(ov, base, heads, inp)
    wrapped = peft_model(peft, base)  # random A and B: the adapters change the scores
    layer = base.language_model.model.layers[0]
    assert type(layer.self_attn.q_proj).__name__ == "Linear"
    assert hasattr(layer.self_attn.q_proj, "lora_A")
    adapted = reference(ov, base, heads, inp)  # through the adapted q_proj, k_proj
    assert adapted[0] != plain[0]
    with openvla_oft.attach(wrapped, gate=pruned_gate(), ratio=RATIO) as handle:
        got = kept(ov, wrapped, heads, handle, inp)
        check(ov, got, adapted)
        with wrapped.disable_adapter():  # switched off: the base weights again
            check(ov, kept(ov, wrapped, heads, handle, inp), plain)
        merged = wrapped.merge_and_unload()  # merged into the weights, adapters removed
        assert merged is base
        assert not hasattr(layer.self_attn.q_proj, "lora_A")
        after_merge = kept(ov, base, heads, handle, inp)
        assert handle.pruned_forwards == 3
    check(ov, after_merge, reference(ov, base, heads, inp))
    check(ov, after_merge, adapted)  # the merged weights score as the adapted ones


def test_adapters_injected_after_attach_are_seen(
    ov: SimpleNamespace, upstream: SimpleNamespace, heads: SimpleNamespace
) -> None:
    peft = pytest.importorskip("peft")
    model = ov.build(upstream, seed=34)
    inp = ov.inputs(2, seed=8)
    with openvla_oft.attach(model, gate=pruned_gate(), ratio=RATIO) as handle:
        plain = kept(ov, model, heads, handle, inp)
        wrapped = peft_model(peft, model)
        got = kept(ov, wrapped, heads, handle, inp)
    check(ov, got, reference(ov, model, heads, inp))
    assert got != plain


def test_dora_and_quantised_weights_are_refused(
    ov: SimpleNamespace, upstream: SimpleNamespace
) -> None:
    peft = pytest.importorskip("peft")
    model = ov.build(upstream, seed=35)
    wrapped = peft_model(peft, model, use_dora=True)
    with pytest.raises(adp.InputTypeError, match=r"DoRA adapter 'default' .*merge_and_unload\(\)"):
        openvla_oft.attach(wrapped)
    assert "predict_action" not in vars(model)
    quantised = ov.build(upstream, seed=36)
    q_proj = quantised.language_model.model.layers[0].self_attn.q_proj
    q_proj.weight = torch.nn.Parameter(  # what load_in_8bit leaves there: int8 weights
        torch.zeros(q_proj.weight.shape, dtype=torch.int8), requires_grad=False
    )
    with pytest.raises(
        adp.InputTypeError,
        match=r"q_proj\.weight is torch\.int8 .* quantised model \(load_in_8bit / load_in_4bit\)",
    ):
        openvla_oft.attach(quantised)
