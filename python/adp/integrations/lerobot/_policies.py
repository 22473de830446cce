"""What the integration knows of each policy: where its prefix is embedded, which
backbone prefills it, its scoring layer, and how its prefix is laid out.

- **SmolVLA** (``SmolVLAPolicy``; ``policy.model`` a ``VLAFlowMatching``): the backbone
  ``model.vlm_with_expert`` (``SmolVLMWithExpertModel``) runs SmolVLM2's text model cut
  to ``num_vlm_layers`` layers (``LlamaDecoderLayer``: RMSNorm with gain ``w``, GQA
  15/5 in SmolVLM2-500M) over the prefix ``[per camera: image tokens (with
  ``add_image_special_tokens``: 2 start tokens before, 1 end token after), language,
  state]``; image and language embeddings are scaled by ``√D`` in ``embed_prefix``.
- **π0** (``PI0Policy``; ``PI0Pytorch``) and **π0.5** (``PI05Policy``;
  ``PI05Pytorch``): the backbone ``model.paligemma_with_expert`` runs PaliGemma's Gemma
  (``PiGemmaModel`` of ``lerobot/policies/pi_gemma.py``, whose decoder layer normalises
  with ``PiGemmaRMSNorm``: gain ``1 + w``; MQA 8/1 in Gemma-2B) over ``[per camera: image
  tokens, language]``; the embedding module scales the language embeddings by ``√D``
  (transformers 5), so the prefix is layer 0's input as it is. π0.5's adaptive norm
  (adaRMS, conditioned on the flow time) is in the action expert only; its PaliGemma
  layers are π0's. π0.5's prompt holds the discretised state (``Task: …, State: …;``).

The scoring layer is read by :class:`adp.torch.LayerWeights`: SmolVLM2's as the
``llama`` family it is a member of, PaliGemma's decoder layer as the ``gemma`` family
after checking that it is lerobot's non-adaptive ``PiGemmaRMSNorm`` layer over a
``GemmaAttention``; any other layer is refused.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any, Optional

import torch

import adp.torch as at
from adp._errors import InputTypeError, ShapeError
from adp.integrations.lerobot._prefix import Layout

__all__ = ["POLICIES", "Kind", "identify"]

#: The policies the integration knows, by class name (lerobot 0.5-0.6).
POLICIES = {"SmolVLAPolicy": "smolvla", "PI0Policy": "pi0", "PI05Policy": "pi05"}

# The parameters of embed_prefix that carry the language tokens and their mask.
_LANGUAGE = {
    "smolvla": ("lang_tokens", "lang_masks"),
    "pi0": ("lang_tokens", "lang_masks"),
    "pi05": ("tokens", "masks"),
}


def _mro_names(obj: Any) -> list[str]:
    return [c.__name__ for c in type(obj).__mro__]


def _name(obj: Any) -> str:
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


@dataclasses.dataclass(frozen=True)
class Kind:
    """One attached policy's structure (see the module docs).

    ``model`` is ``policy.model`` (whose ``sample_actions`` and ``embed_prefix`` are
    patched), ``backbone`` the VLM-with-expert module (whose ``embed_image`` and
    ``forward`` are), ``layers`` the VLM's decoder layers, ``embedding`` its input
    embedding (which makes the language tokens' states from their ids), ``tokens``/
    ``masks`` the names of ``embed_prefix``'s language parameters."""

    name: str
    policy: Any
    model: Any
    backbone: Any
    layers: Any
    embedding: Any
    tokens: str
    masks: str
    signature: inspect.Signature

    @property
    def label(self) -> str:
        """The policy's name as lerobot's papers write it."""
        return {"smolvla": "SmolVLA", "pi0": "π0", "pi05": "π0.5"}[self.name]

    def weights(self, index: int) -> at.LayerWeights:
        """The scoring layer's weights, read now (see the module docs)."""
        return _weights(self.name, self.layers[index])

    def queue_len(self) -> Optional[int]:
        """Actions left in the policy's queue (``None`` where it keeps none adp knows)."""
        queue = getattr(self.policy, "_action_queue", None)
        if queue is None:
            queues = getattr(self.policy, "_queues", None)
            queue = queues.get("action") if isinstance(queues, dict) else None
        return None if queue is None else len(queue)

    def layout(self, images: list[int], bound: dict[str, Any], embs: torch.Tensor) -> Layout:
        """The layout of the prefix ``embed_prefix`` returned (``embs``), from the image
        token counts its ``embed_image`` calls gave (one per camera, in order)."""
        tokens = bound.get(self.tokens)
        if not isinstance(tokens, torch.Tensor) or tokens.dim() != 2:
            raise ShapeError(
                f"{self.tokens}: expected the language tokens (B, L) in embed_prefix, got "
                f"{type(tokens).__name__}"
            )
        lang = int(tokens.shape[1])
        cameras = []
        pos = 0
        if self.name == "smolvla":
            special = bool(getattr(self.model, "add_image_special_tokens", False))
            start = len(self.model.global_image_start_token) if special else 0
            end = len(self.model.image_end_token) if special else 0
            for n in images:
                cameras.append((pos + start, n))
                pos += start + n + end
            language = (pos, lang)
            state = bound.get("state")
            pos += lang + (
                1
                if not isinstance(state, torch.Tensor) or state.dim() == 2
                else int(state.shape[1])
            )
            pos = max(pos, int(getattr(self.model, "prefix_length", -1)))
        else:
            for n in images:
                cameras.append((pos, n))
                pos += n
            language = (pos, lang)
            pos += lang
        layout = Layout(tuple(cameras), language, pos)
        layout.check(embs, f"{self.label} embed_prefix")
        return layout


def _weights(name: str, layer: torch.nn.Module) -> at.LayerWeights:
    kind = type(layer).__name__
    if name == "smolvla":
        return at.LayerWeights.from_layer(layer)  # SmolVLM2's text model is a Llama
    attn: Any = getattr(layer, "self_attn", None)
    norm: Any = getattr(layer, "input_layernorm", None)
    if (
        kind != "_PiGemmaDecoderLayerBase"
        or "GemmaAttention" not in _mro_names(attn)
        or type(norm).__name__ != "PiGemmaRMSNorm"
    ):
        raise InputTypeError(
            f"layer: π0's scoring layer is a {kind} (self_attn {type(attn).__name__}, "
            f"input_layernorm {type(norm).__name__}); adp scores lerobot's PiGemma decoder "
            "layer (GemmaAttention, PiGemmaRMSNorm) exactly and no other"
        )
    if getattr(norm, "dense", None) is not None:
        raise InputTypeError(
            "layer: the scoring layer's PiGemmaRMSNorm is adaptive (adaRMS); adp scores the "
            "PaliGemma layers, whose norm is the plain (1 + w) RMSNorm"
        )
    # The prefix adp scores is the layer's input as passed (the embedding module scales
    # the language tokens; PiGemmaModel.forward scales nothing): no input scale.
    return at.LayerWeights.from_layer(layer, family="gemma", input_scale=1.0)


def _backbone(name: str, model: Any) -> tuple[Any, Any, Any]:
    """The backbone, the VLM's decoder layers and its language model (or ``None``s)."""
    backbone: Any
    if name == "smolvla":
        backbone = getattr(model, "vlm_with_expert", None)
        get_vlm = getattr(backbone, "get_vlm_model", None)
        vlm = get_vlm() if callable(get_vlm) else None
        lm = getattr(vlm, "text_model", None)
    else:
        backbone = getattr(model, "paligemma_with_expert", None)
        paligemma = getattr(backbone, "paligemma", None)
        lm = getattr(getattr(paligemma, "model", None), "language_model", None)
    return backbone, getattr(lm, "layers", None), lm


def identify(policy: Any) -> Kind:
    """The :class:`Kind` of ``policy`` (the object that runs, unwrapped), or an
    :class:`adp.InputTypeError` saying what it lacks."""
    expected = "policy: expected lerobot's SmolVLAPolicy, PI0Policy or PI05Policy (lerobot 0.5-0.6)"
    names = _mro_names(policy)
    name = next((POLICIES[n] for n in names if n in POLICIES), None)
    if name is None:
        raise InputTypeError(f"{expected}, got {_name(policy)}")
    model: Any = getattr(policy, "model", None)
    missing = [
        m
        for m in ("select_action", "predict_action_chunk", "reset")
        if not callable(getattr(policy, m, None))
    ]
    missing += [
        f"model.{m}"
        for m in ("sample_actions", "embed_prefix", "denoise_step")
        if not callable(getattr(model, m, None))
    ]
    backbone, layers, lm = _backbone(name, model)
    for m in ("embed_image", "forward"):
        if not callable(getattr(backbone, m, None)):
            missing.append(f"the backbone's {m}")
    if layers is None or len(layers) == 0:
        missing.append("the VLM's decoder layers")
    if missing:
        raise InputTypeError(f"{expected}, got {_name(policy)}, which lacks {', '.join(missing)}")
    tokens, masks = _LANGUAGE[name]
    # the class's method (the instance's attribute may be a wrapper), without self
    signature = inspect.signature(type(model).embed_prefix)
    signature = signature.replace(parameters=list(signature.parameters.values())[1:])
    absent = [p for p in (tokens, masks) if p not in signature.parameters]
    if absent:
        raise InputTypeError(
            f"{expected}: {_name(policy)}.model.embed_prefix has no parameter "
            f"{', '.join(absent)}, not the lerobot code this integration reads"
        )
    get_embedding = getattr(lm, "get_input_embeddings", None)
    embedding = get_embedding() if callable(get_embedding) else None
    if not isinstance(embedding, torch.nn.Module):
        embedding = None
    return Kind(name, policy, model, backbone, layers, embedding, tokens, masks, signature)
