"""SmolVLA, π0 and π0.5 policies built offline from lerobot's own classes, with random
weights, at three sizes (:data:`SHAPES`): ``tiny`` for the tests, ``wide`` (the real
layer widths and token counts, two layers) and ``full`` (the published sizes) for
``python/bench/lerobot.py``. Loaded by path by the tests' conftest and the bench.

No hub is reached (set ``HF_HUB_OFFLINE=1``); the sizes are set here:

- **SmolVLA**: ``SmolVLMWithExpertModel`` reads the VLM's config and processor with
  ``AutoConfig``/``AutoProcessor.from_pretrained(config.vlm_model_name)``. A
  ``SmolVLMConfig`` (tiny: a Llama text model 64 wide, 4 heads of 16 over 2 key heads
  (GQA), 4 layers cut to ``num_vlm_layers = 3``; a SigLIP tower 32 wide reading 64-pixel
  images in patches of 8, pixel-shuffled by 2: 16 tokens per camera) and a
  ``SmolVLMProcessor`` over a word-level tokenizer that names SmolVLM's special tokens
  are saved into a folder, and that folder is ``vlm_model_name``
  (``load_vlm_weights=False``: random weights). The action expert is lerobot's (0.75 ×
  the width, cross-attention every other layer).
- **π0 / π0.5**: ``PI0Pytorch`` takes its Gemma sizes from ``get_gemma_config(variant)``
  (it knows ``gemma_2b`` and ``gemma_300m`` only) and builds PaliGemma with
  SigLIP-so400m's tower and a 257 152-token vocabulary. While the policy is
  constructed, :func:`gemma_sizes` replaces ``get_gemma_config`` in the policy's module
  (tiny: PaliGemma's Gemma 64 wide, 8 heads of 8 over 1 key head (MQA), 3 layers; the
  expert 32 wide, the same heads) and the two model classes with subclasses whose only
  change is the config they pass on (tiny: a tower 32 wide, 2 layers, patches of 8 at
  32 pixels: 16 tokens per camera, projected to the text width; a 96-token
  vocabulary); each object gets lerobot's own class back afterwards.

Below ``full``, each VLM's linear layers get PyTorch's default scale and the scoring
layer's input norm a random gain, so that scores spread (lerobot's own initialisation,
std 0.02, makes them nearly tied).
"""

from __future__ import annotations

import contextlib
import dataclasses
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Optional

import torch

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # lerobot's imports warn about optional packages
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.pi0 import modeling_pi0
    from lerobot.policies.pi0.configuration_pi0 import PI0Config
    from lerobot.policies.pi05 import modeling_pi05
    from lerobot.policies.pi05.configuration_pi05 import PI05Config
    from lerobot.policies.smolvla.configuration_smolvla import SmolVLAConfig
    from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

STATE_DIM = 8  # LIBERO's state: eef position (3), axis-angle (3), gripper (2)
ACTION_DIM = 7
CAMERAS = ("observation.images.top", "observation.images.wrist")
WORDS = [f"w{i}" for i in range(60)] + [
    "pick",
    "up",
    "the",
    "black",
    "bowl",
    "and",
    "place",
    "it",
    "on",
    "plate",
]
SPECIAL = ["<pad>", "<unk>", "<fake_token_around_image>", "<global-img>", "<image>"]
SPECIAL += ["<end_of_utterance>", "<video>"]
LANGUAGE_IDS = (8, 70)  # token ids a batch draws from (below every vocabulary here)


@dataclasses.dataclass(frozen=True)
class Shapes:
    """One size of the three policies.

    ``text`` is SmolVLM2's text config (``layers`` of them kept), ``vision`` its SigLIP
    tower (``image`` pixels, pixel-shuffle ``scale``); ``gemma``/``expert`` are
    π0's Gemma sizes (``get_gemma_config``'s fields), ``pi_vision`` its tower at
    ``pi_image`` pixels, ``vocab`` its vocabulary; ``chunk``, ``steps`` (denoising),
    ``language`` (tokens of a batch's instruction)."""

    name: str
    text: dict[str, int]
    layers: int
    vision: dict[str, int]
    image: int
    scale: int
    gemma: dict[str, int]
    expert: dict[str, int]
    pi_vision: dict[str, int]
    pi_image: int
    vocab: int
    chunk: int
    steps: int
    language: int
    spread: bool = True

    def tokens(self, policy: str) -> int:
        """Image tokens per camera."""
        if policy == "smolvla":
            return (self.image // self.vision["patch_size"]) ** 2 // self.scale**2
        return (self.pi_image // self.pi_vision["patch_size"]) ** 2


def _gemma(
    width: int, depth: int, mlp: int, heads: int = 8, kv: int = 1, d: int = 256
) -> dict[str, int]:
    return dict(width=width, depth=depth, mlp_dim=mlp, num_heads=heads, num_kv_heads=kv, head_dim=d)


def _siglip(hidden: int, inter: int, layers: int, heads: int, patch: int) -> dict[str, int]:
    return dict(
        hidden_size=hidden,
        intermediate_size=inter,
        num_hidden_layers=layers,
        num_attention_heads=heads,
        patch_size=patch,
    )


def _smol_text(layers: int, **kw: int) -> dict[str, int]:
    base = dict(hidden_size=960, intermediate_size=2560, num_attention_heads=15)
    base.update(num_key_value_heads=5, head_dim=64)
    base.update(kw)
    base["num_hidden_layers"] = layers
    return base


SHAPES = {
    "tiny": Shapes(
        name="tiny",
        text=_smol_text(
            4,
            hidden_size=64,
            intermediate_size=128,
            num_attention_heads=4,
            num_key_value_heads=2,
            head_dim=16,
        ),
        layers=3,
        vision=_siglip(32, 64, 2, 2, 8),
        image=64,
        scale=2,
        gemma=_gemma(64, 3, 128, d=8),
        expert=_gemma(32, 3, 64, d=8),
        pi_vision=_siglip(32, 64, 2, 2, 8),
        pi_image=32,
        vocab=96,
        chunk=8,
        steps=3,
        language=6,
    ),
    # The real layer widths, heads and token counts (64 per camera for SmolVLA, 256 for
    # π0; 48 language tokens; 50 actions; 10 steps) with two layers and a tiny tower.
    "wide": Shapes(
        name="wide",
        text=_smol_text(4),
        layers=2,
        vision=_siglip(32, 64, 1, 2, 4),
        image=64,
        scale=2,
        gemma=_gemma(2048, 2, 16384),
        expert=_gemma(1024, 2, 4096),
        pi_vision=_siglip(32, 64, 1, 2, 4),
        pi_image=64,
        vocab=96,
        chunk=50,
        steps=10,
        language=48,
    ),
    # The published sizes: SmolVLM2-500M (its text model cut to 16 layers, SigLIP-B/16 at
    # 512 px, 64 tokens per camera); PaliGemma (Gemma-2B, SigLIP-So400m/14 at 224 px,
    # 256 tokens per camera, 257 152 tokens) with Gemma-300M as the expert.
    "full": Shapes(
        name="full",
        text=_smol_text(32),
        layers=16,
        vision=_siglip(768, 3072, 12, 12, 16),
        image=512,
        scale=4,
        gemma=_gemma(2048, 18, 16384),
        expert=_gemma(1024, 18, 4096),
        pi_vision=_siglip(1152, 4304, 27, 16, 14),
        pi_image=224,
        vocab=257152,
        chunk=50,
        steps=10,
        language=48,
        spread=False,
    ),
}


def features(image: int, cameras: tuple[str, ...] = CAMERAS) -> dict[str, Any]:
    inputs = {key: PolicyFeature(FeatureType.VISUAL, (3, image, image)) for key in cameras}
    inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (STATE_DIM,))
    return {
        "input_features": inputs,
        "output_features": {"action": PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))},
    }


def smolvlm_folder(root: Path, shapes: Shapes) -> Path:
    """A SmolVLM2 config and processor saved where ``from_pretrained`` reads them."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import (
        PreTrainedTokenizerFast,
        SmolVLMConfig,
        SmolVLMImageProcessor,
        SmolVLMProcessor,
        SmolVLMVideoProcessor,
    )

    vocab = {w: i for i, w in enumerate(SPECIAL + WORDS)}
    tok = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token="<pad>",
        unk_token="<unk>",
        fake_image_token="<fake_token_around_image>",
        global_image_token="<global-img>",
        image_token="<image>",
        end_of_utterance_token="<end_of_utterance>",
    )
    vision = dict(shapes.vision, image_size=shapes.image)
    config = SmolVLMConfig(
        text_config=dict(
            shapes.text, model_type="llama", vocab_size=len(vocab), max_position_embeddings=2048
        ),
        vision_config=vision,
        scale_factor=shapes.scale,
        image_token_id=vocab["<image>"],
    )
    root.mkdir(parents=True, exist_ok=True)
    config.save_pretrained(root)
    processor = SmolVLMProcessor(
        image_processor=SmolVLMImageProcessor(),
        tokenizer=tokenizer,
        video_processor=SmolVLMVideoProcessor(),
        image_seq_len=shapes.tokens("smolvla"),
    )
    processor.save_pretrained(root)
    return root


def spread(layers: Any, seed: int) -> None:
    """PyTorch's default scale for the VLM's linear layers and a random gain (around
    ``1 + w``'s 1 for Gemma) for its first input norm."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in layers.modules():
            if isinstance(module, torch.nn.Linear):
                bound = module.in_features**-0.5
                w = (torch.rand(module.weight.shape, generator=g) * 2 - 1) * bound
                module.weight.copy_(w)
        norm = layers[0].input_layernorm.weight
        offset = 0.6 if float(norm.mean()) > 0.5 else -0.4
        norm.copy_(torch.rand(norm.shape, generator=g) * 0.8 + offset)


def smolvla(folder: Path, shapes: Shapes, seed: int = 0, **overrides: Any) -> Any:
    """A ``SmolVLAPolicy`` whose VLM is the one saved in ``folder`` (see the docs)."""
    options: dict[str, Any] = dict(
        vlm_model_name=str(folder),
        load_vlm_weights=False,
        num_vlm_layers=shapes.layers,
        resize_imgs_with_padding=(shapes.image, shapes.image),
        chunk_size=shapes.chunk,
        n_action_steps=min(4, shapes.chunk),
        max_state_dim=STATE_DIM,
        max_action_dim=STATE_DIM,
        num_steps=shapes.steps,
        tokenizer_max_length=max(48, shapes.language),
        device="cpu",
    )
    options.update(features(shapes.image))
    options.update(overrides)
    torch.manual_seed(seed)
    with warnings.catch_warnings(), contextlib.redirect_stdout(None):
        warnings.simplefilter("ignore")
        policy = SmolVLAPolicy(SmolVLAConfig(**options))
    if shapes.spread:
        spread(policy.model.vlm_with_expert.get_vlm_model().text_model.layers, seed)
    return policy.eval()


@contextlib.contextmanager
def gemma_sizes(module: Any, shapes: Shapes) -> Iterator[None]:
    """While a π0 or π0.5 policy is built: ``shapes``' Gemma sizes, vision tower and
    vocabulary (see the module docs)."""
    pali_cls = module.PaliGemmaForConditionalGenerationWithPiGemma
    expert_cls = module.PiGemmaForCausalLM
    sizes = {
        "gemma_2b": modeling_pi0.GemmaConfig(**shapes.gemma),
        "gemma_300m": modeling_pi0.GemmaConfig(**shapes.expert),
    }
    vocab = shapes.vocab

    class Pali(pali_cls):  # type: ignore[misc, valid-type]
        def __init__(self, config: Any) -> None:
            config.text_config.vocab_size = vocab
            config._vocab_size = vocab
            config.image_token_index = vocab - 1
            for key, value in shapes.pi_vision.items():
                setattr(config.vision_config, key, value)
            config.vision_config.projection_dim = config.text_config.hidden_size
            super().__init__(config)
            self.__class__ = pali_cls

    class Expert(expert_cls):  # type: ignore[misc, valid-type]
        def __init__(self, config: Any, **kwargs: Any) -> None:
            config.vocab_size = vocab
            super().__init__(config, **kwargs)
            self.__class__ = expert_cls

    saved = module.get_gemma_config
    module.get_gemma_config = sizes.__getitem__
    module.PaliGemmaForConditionalGenerationWithPiGemma = Pali
    module.PiGemmaForCausalLM = Expert
    try:
        yield
    finally:
        module.get_gemma_config = saved
        module.PaliGemmaForConditionalGenerationWithPiGemma = pali_cls
        module.PiGemmaForCausalLM = expert_cls


def pi(
    name: str,
    shapes: Shapes,
    seed: int = 0,
    cameras: tuple[str, ...] = CAMERAS,
    **overrides: Any,
) -> Any:
    """A ``PI0Policy`` (``name = "pi0"``) or ``PI05Policy`` (``"pi05"``)."""
    module, config_cls = (modeling_pi0, PI0Config) if name == "pi0" else (modeling_pi05, PI05Config)
    policy_cls = module.PI0Policy if name == "pi0" else module.PI05Policy
    options: dict[str, Any] = dict(
        image_resolution=(shapes.pi_image, shapes.pi_image),
        chunk_size=shapes.chunk,
        n_action_steps=min(4, shapes.chunk),
        max_state_dim=STATE_DIM,
        max_action_dim=STATE_DIM,
        num_inference_steps=shapes.steps,
        device="cpu",
    )
    options.update(features(shapes.pi_image, cameras))
    options.update(overrides)
    torch.manual_seed(seed)
    with gemma_sizes(module, shapes), warnings.catch_warnings(), contextlib.redirect_stdout(None):
        warnings.simplefilter("ignore")
        policy = policy_cls(config_cls(**options))
    if shapes.spread:
        spread(policy.model.paligemma_with_expert.paligemma.model.language_model.layers, seed)
    return policy.eval()


def batch(
    policy: Any,
    size: int = 1,
    seed: int = 0,
    tokens: int = 6,
    pad: int = 0,
    device: Optional[str] = None,
) -> dict[str, Any]:
    """An observation batch as the policy's preprocessor hands it over: images in [0, 1],
    a normalised state, language tokens (the last ``pad`` of sample 0 padding)."""
    g = torch.Generator().manual_seed(seed)
    side = int(policy.config.input_features[CAMERAS[0]].shape[-1])
    out: dict[str, Any] = {
        key: torch.rand(size, 3, side, side, generator=g) for key in policy.config.image_features
    }
    out["observation.state"] = torch.randn(size, STATE_DIM, generator=g)
    out["observation.language.tokens"] = torch.randint(*LANGUAGE_IDS, (size, tokens), generator=g)
    mask = torch.ones(size, tokens, dtype=torch.bool)
    if pad:
        mask[0, tokens - pad :] = False
    out["observation.language.attention_mask"] = mask
    if device is not None:
        out = {k: v.to(device) for k, v in out.items()}
    return out


def prefix_of(policy: Any, inputs: dict[str, Any]) -> tuple[Any, ...]:
    """The prefix lerobot's own ``embed_prefix`` (the class's method, whatever is
    attached to the instance) embeds for ``inputs``."""
    model = policy.model
    if type(policy).__name__ == "SmolVLAPolicy":
        images, img_masks = policy.prepare_images(inputs)
        args = (images, img_masks, inputs["observation.language.tokens"])
        args += (inputs["observation.language.attention_mask"], policy.prepare_state(inputs))
    else:
        images, img_masks = policy._preprocess_images(inputs)
        args = (images, img_masks, inputs["observation.language.tokens"])
        args += (inputs["observation.language.attention_mask"],)
    with torch.no_grad():
        return tuple(type(model).embed_prefix(model, *args))


def chunk(policy: Any, inputs: dict[str, Any], seed: int = 123) -> Any:
    """``predict_action_chunk`` with the flow's noise seeded."""
    torch.manual_seed(seed)
    with torch.inference_mode():
        return policy.predict_action_chunk(dict(inputs))
