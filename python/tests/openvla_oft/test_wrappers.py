"""Wrappers and copies of tiny OpenVLA-OFT models: ``torch.compile``, PEFT and a bound
``predict_action`` are followed to the instance that runs (the same kept patches and
actions as attaching to the model itself; forwarding proxies of one's own are in
test_torch_integration.py); a wrapper without ``predict_action`` is refused naming what
it wraps; a call that was to prune and never reached the patched vision path raises;
deep and shallow copies of an attached model are refused (pickling too, in
test_torch_integration.py: upstream's model does not pickle even unattached), and a copy
made after detach is attached on its own."""

from __future__ import annotations

import copy
import functools
import warnings
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from openvla_reference import pruned_gate

import adp

torch = pytest.importorskip("torch")

from adp.integrations import openvla_oft  # noqa: E402

METHODS = (
    "predict_action",
    "_process_vision_features",
    "_regression_or_discrete_prediction",
    "_run_diffusion_prediction",
)


class Delegate(torch.nn.Module):
    """Has upstream's methods as its own, each calling the wrapped model's: attach patches
    the delegate, but upstream's code then runs on the wrapped model, whose
    ``_process_vision_features`` is not patched."""

    def __init__(self, inner: Any) -> None:
        super().__init__()
        self.inner = inner
        for name in METHODS:
            method = getattr(inner, name)
            object.__setattr__(self, name, functools.wraps(method)(self._call(method)))

    @staticmethod
    def _call(method: Any) -> Any:
        return lambda *args, **kwargs: method(*args, **kwargs)

    @property
    def vision_backbone(self) -> Any:
        return self.inner.vision_backbone

    @property
    def language_model(self) -> Any:
        return self.inner.language_model


def pruned_run(ov: SimpleNamespace, heads: Any, target: Any, model: Any, caller: Any) -> Any:
    """Attaches to ``target``, predicts through ``caller``: the kept patches, the actions,
    the counters, and that the instance patched is ``model``."""
    inp = ov.inputs(2, seed=3)
    with openvla_oft.attach(target, gate=pruned_gate(), ratio=0.5, split=[0.4, 0.6]) as handle:
        assert handle.model is model
        assert openvla_oft.attachment(target) is handle
        assert openvla_oft.attachment(model) is handle
        assert "predict_action" in vars(model)
        actions, _ = ov.predict(caller, heads, "l1", True, **inp)
        counts = (handle.forwards, handle.pruned_forwards)
        kept = handle.last_indices
    assert "predict_action" not in vars(model)  # detached from the model itself
    return kept, actions, counts


def test_wrappers_are_followed_to_the_instance_that_runs(
    ov: SimpleNamespace, upstream: SimpleNamespace, heads: SimpleNamespace
) -> None:
    model = ov.build(upstream, seed=21)
    want_kept, want_actions, counts = pruned_run(ov, heads, model, model, model)
    assert counts == (1, 1)
    compiled = torch.compile(model)  # compiles the forward (the training path) when called
    for target, caller in (
        (compiled, compiled),
        (model.predict_action, model),  # the bound method, called after attach
    ):
        kept, actions, counts = pruned_run(ov, heads, target, model, caller)
        assert counts == (1, 1), type(target).__name__
        assert torch.equal(kept, want_kept)
        assert np.array_equal(actions, want_actions)


def test_peft_model_is_followed_to_its_base_model(
    ov: SimpleNamespace, upstream: SimpleNamespace, heads: SimpleNamespace
) -> None:
    peft = pytest.importorskip("peft")
    model = ov.build(upstream, seed=22)
    config = peft.LoraConfig(r=4, lora_alpha=8, target_modules=["q_proj", "k_proj"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        wrapped = peft.get_peft_model(model, config)
    assert wrapped.base_model.model is model
    kept, _, counts = pruned_run(ov, heads, wrapped, model, wrapped)
    assert counts == (1, 1)
    assert kept.shape == (1, ov.PATCHES)


def test_a_wrapper_without_predict_action_is_refused_naming_what_it_wraps(model: Any) -> None:
    with pytest.raises(
        adp.InputTypeError,
        match=r"DataParallel, which lacks predict_action.* it wraps an "
        r"OpenVLAForActionPrediction in \.module: attach to that",
    ):
        openvla_oft.attach(torch.nn.DataParallel(model))
    assert "predict_action" not in vars(model)


def test_a_pruned_call_that_never_reaches_the_patch_raises(
    ov: SimpleNamespace, model: Any, heads: SimpleNamespace
) -> None:
    delegate = Delegate(model)
    inp = ov.inputs(2, seed=1)
    with openvla_oft.attach(delegate, gate=adp.Gate("official")) as handle:
        assert handle.model is delegate  # its methods are its own: nothing to follow
        ov.predict(delegate, heads, "l1", False, **inp)  # full: runs, nothing to check
        assert handle.forwards == 0  # it never reached the patch
    with openvla_oft.attach(delegate, gate=pruned_gate(), ratio=0.5) as handle:
        with pytest.raises(
            adp.InputTypeError,
            match=r"was to prune .* never reached the _process_vision_features adp patched on "
            r"this Delegate",
        ):
            ov.predict(delegate, heads, "l1", False, **inp)
        assert (handle.forwards, handle.pruned_forwards) == (0, 0)
    assert all(vars(delegate)[name].__name__ == name for name in METHODS)  # restored


def test_copies_of_an_attached_model_are_refused(
    ov: SimpleNamespace, upstream: SimpleNamespace, heads: SimpleNamespace
) -> None:
    model = ov.build(upstream, seed=23)
    inp = ov.inputs(2, seed=2)
    want, _ = ov.predict(model, heads, "l1", False, **inp)
    handle = openvla_oft.attach(model, gate=pruned_gate(), ratio=0.5)
    for copier, what in ((copy.deepcopy, "deepcopy"), (copy.copy, "copy")):
        # A shallow copy too: it would share the patches, bound to the original model.
        with pytest.raises(
            adp.InvalidValueError,
            match=rf"^{what}: adp is attached to this OpenVLAForActionPrediction .* detach first",
        ):
            copier(model)
    assert handle.attached
    handle.detach()
    twin = copy.deepcopy(model)  # detached: copies as any model does
    with openvla_oft.attach(twin, gate=pruned_gate(), ratio=0.5) as other:
        pruned, _ = ov.predict(twin, heads, "l1", False, **inp)
        assert other.pruned_forwards == 1
        full, _ = ov.predict(model, heads, "l1", False, **inp)  # the original: not attached
    assert np.array_equal(full, want)
    assert not np.array_equal(pruned, want)
