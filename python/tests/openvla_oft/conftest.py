"""Tiny random OpenVLA-OFT models built from the upstream files (``../shared`` beside
the repository: ``third_party/openvla-oft``), for the tests of
:mod:`adp.integrations.openvla_oft`.

These tests run in the OpenVLA-OFT test environment of ``scripts/test-python``
(``python/requirements-openvla.txt``: transformers 4.40.1, tokenizers 0.19.1, timm
0.9.10, diffusers, peft), where upstream's code runs as its users run it; elsewhere they
skip. The references the tests compare with (``reference.py`` beside this file) are
importable as ``openvla_reference``.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
import sys
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing here may reach a hub

torch = pytest.importorskip("torch")


def _load_reference() -> Any:
    spec = importlib.util.spec_from_file_location(
        "openvla_reference", Path(__file__).with_name("reference.py")
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


sys.modules.setdefault("openvla_reference", _load_reference())

UPSTREAM = Path(__file__).resolve().parents[3].parent / "shared" / "third_party" / "openvla-oft"
PACKAGES = ("prismatic", "prismatic/extern", "prismatic/extern/hf", "prismatic/training")
PACKAGES += ("prismatic/vla", "prismatic/models")
HIDDEN = 64
IMAGE = 112  # pixels: 7 × 7 = 49 patches of 16 per image and backbone
PATCHES = (IMAGE // 16) ** 2
UNNORM_KEY = "libero_spatial_no_noops"
# A prompt as upstream's get_vla_action builds it, tokenised: BOS, "In: What action
# should the robot take to …?\nOut:" (random ids stand in for the words).
PROMPT_HEAD = [1, 512, 29901, 1724, 3158, 881, 278, 19964, 2125, 304]
PROMPT_TAIL = [29973, 13, 3744, 29901]


def _environment() -> str | None:
    """Why upstream's code cannot run here, or None."""
    if not UPSTREAM.is_dir():
        return f"OpenVLA-OFT upstream files missing: {UPSTREAM}"
    try:
        import timm
        import transformers
    except ImportError as e:
        return f"OpenVLA-OFT tests need the openvla test environment ({e.name} missing)"
    if transformers.__version__ != "4.40.1" or not timm.__version__.startswith("0.9."):
        return (
            "OpenVLA-OFT tests run in the openvla test environment (transformers 4.40.1, "
            f"timm 0.9.x; here {transformers.__version__}, {timm.__version__})"
        )
    return None


@pytest.fixture(scope="session")
def upstream(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """Upstream's modules, imported from a copy of the folder with empty package
    ``__init__.py`` files (its own import the whole training stack)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # timm and transformers warn about torch APIs
        reason = _environment()
    if reason:
        pytest.skip(reason)
    # One thread: these models are tiny, and on a machine whose cores are busy a second
    # thread makes each small kernel wait (ten times slower than one thread there).
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("openvla-oft")
    shutil.copytree(UPSTREAM, root / "src")
    src = root / "src"
    for package in PACKAGES:
        (src / package / "__init__.py").touch()
    sys.path.insert(0, str(src))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # timm and transformers warn about torch APIs
        modules = {
            name: importlib.import_module(f"prismatic.{path}")
            for name, path in {
                "configuration": "extern.hf.configuration_prismatic",
                "modeling": "extern.hf.modeling_prismatic",
                "heads": "models.action_heads",
                "projectors": "models.projectors",
                "film": "models.film_vit_wrapper",
                "constants": "vla.constants",
            }.items()
        }
    return SimpleNamespace(src=src, **modules)


def norm_stats() -> dict[str, Any]:
    bounds = {"q01": [-1.0] * 7, "q99": [1.0] * 7, "min": [-1.0] * 7, "max": [1.0] * 7}
    bounds["mask"] = [True] * 6 + [False]
    return {UNNORM_KEY: {"action": bounds, "proprio": {"q01": [-1.0] * 8, "q99": [1.0] * 8}}}


def text_config(kv_heads: int = 4) -> dict[str, Any]:
    heads = 4 if kv_heads == 4 else 8
    return dict(
        hidden_size=HIDDEN,
        intermediate_size=128,
        num_hidden_layers=2,
        num_attention_heads=heads,
        num_key_value_heads=kv_heads,
        vocab_size=32064,
        pad_token_id=32000,
        max_position_embeddings=2048,
        rms_norm_eps=1e-5,
    )


def build(upstream: SimpleNamespace, kv_heads: int = 4, images: int = 2, seed: int = 0) -> Any:
    """``OpenVLAForActionPrediction`` from upstream's code: two ``vit_tiny_patch16_224``
    at ``IMAGE`` pixels (``PATCHES`` patches per image) for DINOv2 and SigLIP, a
    2-layer Llama (``kv_heads`` < 4: grouped-query attention). The language model's
    linear layers get PyTorch's default scale (upstream initialises them with std 0.02,
    which makes attention nearly uniform and blind to positions) and the first input
    norm a random gain."""
    config = upstream.configuration.OpenVLAConfig(
        vision_backbone_id="dinosiglip-vit-so-224px",
        llm_backbone_id="llama2-7b-pure",
        image_sizes=[IMAGE, IMAGE],
        norm_stats=norm_stats(),
        text_config=text_config(kv_heads),
    )
    config.timm_model_ids = ["vit_tiny_patch16_224", "vit_tiny_patch16_224"]
    torch.manual_seed(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = upstream.modeling.OpenVLAForActionPrediction(config)
    with torch.no_grad():
        for module in model.language_model.modules():
            if isinstance(module, torch.nn.Linear):
                bound = module.in_features**-0.5
                module.weight.uniform_(-bound, bound)
        model.language_model.model.layers[0].input_layernorm.weight.uniform_(0.5, 1.5)
    model.vision_backbone.set_num_images_in_input(images)
    return model.eval()


@pytest.fixture(scope="session")
def model(upstream: SimpleNamespace) -> Any:
    return build(upstream)


@pytest.fixture(scope="session")
def gqa_model(upstream: SimpleNamespace) -> Any:
    return build(upstream, kv_heads=2, seed=1)


@pytest.fixture(scope="session")
def heads(upstream: SimpleNamespace) -> SimpleNamespace:
    """Upstream's L1 regression and diffusion heads, proprio and noisy-action projectors
    for the tiny models (2 DDIM steps at inference)."""
    torch.manual_seed(7)
    diffusion = upstream.heads.DiffusionActionHead(
        input_dim=HIDDEN, hidden_dim=HIDDEN, action_dim=7, num_diffusion_steps_train=50
    )
    diffusion.noise_scheduler.set_timesteps(2)
    return SimpleNamespace(
        l1=upstream.heads.L1RegressionActionHead(
            input_dim=HIDDEN, hidden_dim=HIDDEN, action_dim=7
        ).eval(),
        diffusion=diffusion.eval(),
        proprio=upstream.projectors.ProprioProjector(llm_dim=HIDDEN, proprio_dim=8).eval(),
        noisy=upstream.projectors.NoisyActionProjector(llm_dim=HIDDEN).eval(),
    )


def prompt_ids(words: list[int]) -> Any:
    return torch.tensor([PROMPT_HEAD + words + PROMPT_TAIL])


def inputs(images: int, seed: int = 0, words: tuple[int, ...] = (5190, 701, 278)) -> dict[str, Any]:
    """What upstream's processor returns for a prompt and ``images`` camera images:
    ``input_ids``, ``attention_mask``, ``pixel_values`` (6 channels per image)."""
    g = torch.Generator().manual_seed(seed)
    ids = prompt_ids(list(words))
    return {
        "input_ids": ids,
        "attention_mask": torch.ones_like(ids),
        "pixel_values": torch.randn(1, 6 * images, IMAGE, IMAGE, generator=g),
    }


def predict(model: Any, heads: SimpleNamespace, head: str, proprio: bool, **inp: Any) -> Any:
    """``model.predict_action`` as upstream's ``get_vla_action`` calls it (the diffusion
    noise seeded), returning ``(actions, action hidden states)``."""
    kwargs: dict[str, Any] = dict(unnorm_key=UNNORM_KEY, do_sample=False)
    if head == "l1":
        kwargs["action_head"] = heads.l1
    elif head == "diffusion":
        kwargs.update(action_head=heads.diffusion, noisy_action_projector=heads.noisy)
    if proprio:
        kwargs.update(proprio=np.linspace(-0.5, 0.5, 8), proprio_projector=heads.proprio)
    torch.manual_seed(123)
    with torch.inference_mode():
        return model.predict_action(**inp, **kwargs)


class LanguageModelInputs:
    """Records the ``inputs_embeds``, ``position_ids`` and ``attention_mask`` of every
    language-model forward (a forward pre-hook, removed on exit)."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.calls: list[dict[str, Any]] = []

    def __enter__(self) -> LanguageModelInputs:
        def hook(_module: Any, _args: Any, kwargs: dict[str, Any]) -> None:
            self.calls.append(
                {k: kwargs.get(k) for k in ("inputs_embeds", "position_ids", "attention_mask")}
            )

        # The decoder under the causal-LM head: what reaches it after any patch of the
        # head's forward.
        decoder = self.model.language_model.model
        self.handle = decoder.register_forward_pre_hook(hook, with_kwargs=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self.handle.remove()

    @property
    def lengths(self) -> list[int]:
        return [int(c["inputs_embeds"].shape[1]) for c in self.calls]


@pytest.fixture(scope="session")
def ov(upstream: SimpleNamespace) -> SimpleNamespace:
    """The helpers above, for the test modules (which cannot import this file)."""
    return SimpleNamespace(
        upstream=upstream,
        build=build,
        inputs=inputs,
        predict=predict,
        prompt_ids=prompt_ids,
        LanguageModelInputs=LanguageModelInputs,
        UNNORM_KEY=UNNORM_KEY,
        HIDDEN=HIDDEN,
        IMAGE=IMAGE,
        PATCHES=PATCHES,
    )
