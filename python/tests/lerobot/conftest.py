"""Tiny random SmolVLA, π0 and π0.5 policies, built offline from lerobot's own classes
(``policies.py`` beside this file says how: the SmolVLM2 config and processor saved to
a folder that is ``vlm_model_name``, π0's Gemma sizes and vision tower set while the
policy is constructed), for the tests of :mod:`adp.integrations.lerobot`.

lerobot 0.5+ needs Python ≥ 3.12: ``scripts/test-python`` builds the main test
environment on such an interpreter where one exists, with lerobot in it
(``python/requirements-test.txt``); elsewhere these tests skip, saying so. Nothing
reaches a hub (``HF_HUB_OFFLINE=1``).
"""

from __future__ import annotations

import importlib.util
import os
import sys
import warnings
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing here may reach a hub
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")

if sys.version_info < (3, 12):
    pytest.skip(
        f"lerobot 0.5+ needs Python >= 3.12, this is {sys.version.split()[0]} "
        "(scripts/test-python uses one where it finds it)",
        allow_module_level=True,
    )
torch = pytest.importorskip("torch")
with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # lerobot's imports warn about optional packages
    pytest.importorskip("lerobot", reason="lerobot is not installed")


def load_policies() -> ModuleType:
    """``policies.py`` (the tests import the installed package only, so helpers are
    loaded by path)."""
    path = Path(__file__).with_name("policies.py")
    spec = importlib.util.spec_from_file_location("adp_test_lerobot_policies", path)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


class Backbone:
    """Records what the backbone's forward receives in each call of a chunk (the
    prefill and every denoising step): the prefix length, the position ids, the KV
    cache's length, the attention mask's key length. A patch of the instance's
    ``forward``, installed before adp attaches and removed after it detaches."""

    def __init__(self, policy: Any) -> None:
        model = policy.model
        self.module = getattr(model, "vlm_with_expert", None) or model.paligemma_with_expert
        self.calls: list[dict[str, Any]] = []

    def __enter__(self) -> Backbone:
        original = self.module.forward

        def forward(*args: Any, **kwargs: Any) -> Any:
            embeds = kwargs["inputs_embeds"]
            cache = kwargs.get("past_key_values")
            self.calls.append(
                {
                    "prefix": None if embeds[0] is None else int(embeds[0].shape[1]),
                    "suffix": None if embeds[1] is None else int(embeds[1].shape[1]),
                    "cache": None if cache is None else int(cache.get_seq_length()),
                    "keys": int(kwargs["attention_mask"].shape[-1]),
                    "positions": kwargs["position_ids"].clone(),
                }
            )
            return original(*args, **kwargs)

        self.module.forward = forward
        return self

    def __exit__(self, *exc: object) -> None:
        del self.module.forward

    def prefix_lengths(self) -> list[int]:
        """The prefix length of each call: the prefill's, then the KV cache's of each
        denoising step (checked equal to its attention mask's prefix keys)."""
        out = []
        for c in self.calls:
            if c["prefix"] is not None:
                out.append(c["prefix"])
            else:
                assert c["keys"] - c["suffix"] == c["cache"], c
                out.append(c["cache"])
        return out


@pytest.fixture(scope="session")
def lr(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """The builders of ``policies.py`` at the tiny shapes, and the tests' helpers."""
    torch.set_num_threads(1)  # tiny models: one thread is the steadier on a busy machine
    p = load_policies()
    tiny = p.SHAPES["tiny"]
    folder = p.smolvlm_folder(tmp_path_factory.mktemp("smolvlm2"), tiny)

    def build(name: str, seed: int = 0, **kw: Any) -> Any:
        if name == "smolvla":
            return p.smolvla(folder, tiny, seed, **kw)
        return p.pi(name, tiny, seed, **kw)

    return SimpleNamespace(
        policies=p,
        build=build,
        smolvla=lambda seed=0, **kw: build("smolvla", seed, **kw),
        pi=lambda name, seed=0, **kw: build(name, seed, **kw),
        batch=p.batch,
        prefix_of=p.prefix_of,
        chunk=p.chunk,
        Backbone=Backbone,
        folder=folder,
        CAMERAS=p.CAMERAS,
        STEPS=4,
        DENOISE=tiny.steps,
        TOKENS=tiny.tokens("smolvla"),
    )


@pytest.fixture(scope="module", params=["smolvla", "pi0", "pi05"])
def kind(request: pytest.FixtureRequest) -> str:
    return str(request.param)
