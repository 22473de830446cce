"""The scoring layer's weights (SPEC §5) read from a Hugging Face decoder layer.

Each known layer type belongs to a *family* that says how its attention logits are
formed before the rotary embedding:

- ``llama`` (Llama, Mistral, Mixtral, Qwen2): ``n(x) = γ ⊙ x / sqrt(mean(x²) + ε)``,
  ``q = W_Q·n(x) + b_Q``, ``k = W_K·n(x) + b_K``;
- ``qwen3`` (Qwen3, Qwen3-MoE): the same, then a per-head RMSNorm of width ``d`` on
  each query head and each key head (``q_norm``, ``k_norm``);
- ``gemma`` (Gemma, Gemma 2): the gain is ``1 + w``;
- ``gemma3`` (Gemma 3): ``(1 + w)`` gains, and per-head ``q_norm``/``k_norm`` with
  ``(1 + w)`` gains.

Gemma models scale the token embeddings by ``√D`` (in the model's dtype). In
transformers 5 that happens in the embedding module (``…ScaledWordEmbedding``), so the
states a caller passes as ``inputs_embeds`` reach layer 0 as they are; earlier versions
multiplied ``inputs_embeds`` inside the model's forward, so that layer 0 saw them
times ``√D``. :meth:`LayerWeights.from_layer` tells the two apart by the layer's
own modeling module and sets ``input_scale`` to match, so that the states to score are
always the ``inputs_embeds`` as passed.

The logit scale is the attention module's own ``scaling`` (``1/√d``, or Gemma 2's
``query_pre_attn_scalar^(-1/2)``). Any other layer type is refused with an error
naming it: an unknown layer is never scored approximately.

A ``q_proj``/``k_proj`` carrying unmerged PEFT LoRA adapters is scored through the
adapted projection, ``W + Σ_a ΔW_a`` over its active adapters (``ΔW_a = s_a·B_a·A_a``,
peft's own ``get_delta_weight``), in ``float32``; adapters adp cannot express as a
weight (DoRA, a LoRA bias, other PEFT tuners) are refused with a message to merge them.
Quantised projections (``load_in_8bit``/``load_in_4bit``: integer weights) are refused.

:class:`WeightsWatch` tells when anything the score reads from a layer changed: a
tensor's storage or version counter (bumped by every in-place write, so
``load_state_dict`` changes it), a module's identity (a projection replaced, adapters
injected or merged) or the adapters' state; :class:`~adp.torch.VisionSelector` keys its
query cache by it.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Hashable
from typing import Any, Optional, Union

import torch

from adp._errors import InputTypeError, InvalidValueError, ShapeError
from adp.torch._checks import as_f32, check_eps, shape

__all__ = ["FAMILIES", "LAYER_TYPES", "LayerWeights", "WeightsWatch"]

#: What each family's layers compute: the norm's gain offset (``γ = offset + w``),
#: whether the attention has per-head ``q_norm``/``k_norm``, and whether the model
#: scales its token embeddings by ``√D``.
FAMILIES: dict[str, dict[str, Any]] = {
    "llama": {"gain_offset": 0.0, "head_norms": False, "embed_scale": False},
    "qwen3": {"gain_offset": 0.0, "head_norms": True, "embed_scale": False},
    "gemma": {"gain_offset": 1.0, "head_norms": False, "embed_scale": True},
    "gemma3": {"gain_offset": 1.0, "head_norms": True, "embed_scale": True},
}

#: The decoder layer classes adp knows (by class name, subclasses included), by family.
LAYER_TYPES: dict[str, str] = {
    "LlamaDecoderLayer": "llama",
    "MistralDecoderLayer": "llama",
    "MixtralDecoderLayer": "llama",
    "Qwen2DecoderLayer": "llama",
    "Qwen3DecoderLayer": "qwen3",
    "Qwen3MoeDecoderLayer": "qwen3",
    "GemmaDecoderLayer": "gemma",
    "Gemma2DecoderLayer": "gemma",
    "Gemma3DecoderLayer": "gemma3",
}


def _family_of(layer: torch.nn.Module) -> Optional[str]:
    for cls in type(layer).__mro__:
        family = LAYER_TYPES.get(cls.__name__)
        if family is not None:
            return family
    return None


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise InvalidValueError(f"{name}: must be finite and > 0, got {value}")
    return v


@dataclasses.dataclass(frozen=True)
class LayerWeights:
    """The weights of the scoring layer (SPEC §5), as tensors of the model.

    ``w_q`` ``(N_h·d, D)`` and ``w_k`` ``(N_kv·d, D)`` in ``nn.Linear`` layout, optional
    biases ``b_q`` ``(N_h·d,)`` and ``b_k`` ``(N_kv·d,)``, the input RMSNorm's weight
    ``norm_weight`` ``(D,)`` and ``eps`` (``None``: states used as given), and the head
    geometry. Query head ``h`` reads key head ``h // (N_h/N_kv)``.

    The norm's gain is ``γ = norm_offset + norm_weight`` (Gemma: ``1 + w``). ``q_norm``
    and ``k_norm`` ``(d,)`` are per-head RMSNorm weights applied to every query and key
    head (Qwen3, Gemma 3) with ``head_norm_eps`` and gain ``head_norm_offset + w``.
    ``scaling`` is the logit scale (``None``: ``1/√d``); ``input_scale`` multiplies the
    states before the norm (Gemma's ``√D`` at layer 0); ``layer_index`` is the layer's
    index in the model, when known.
    """

    w_q: torch.Tensor
    w_k: torch.Tensor
    heads: int
    kv_heads: int
    b_q: Optional[torch.Tensor] = None
    b_k: Optional[torch.Tensor] = None
    norm_weight: Optional[torch.Tensor] = None
    eps: float = 1e-6
    norm_offset: float = 0.0
    q_norm: Optional[torch.Tensor] = None
    k_norm: Optional[torch.Tensor] = None
    head_norm_eps: float = 1e-6
    head_norm_offset: float = 0.0
    scaling: Optional[float] = None
    input_scale: float = 1.0
    layer_index: Optional[int] = None

    def __post_init__(self) -> None:
        for name in ("w_q", "w_k", "b_q", "b_k", "norm_weight", "q_norm", "k_norm"):
            t = getattr(self, name)
            if t is None:
                continue
            if not isinstance(t, torch.Tensor):
                raise InputTypeError(f"{name}: expected a torch tensor, got {type(t).__name__}")
            if not t.is_floating_point():
                raise InputTypeError(f"{name}: expected floating-point weights, got {t.dtype}")
            if t.device != self.w_q.device:
                raise InputTypeError(
                    f"{name}: expected a tensor on {self.w_q.device} (with w_q), got {t.device}"
                )
        if self.w_q.dim() != 2 or self.w_k.dim() != 2:
            raise ShapeError(
                f"w_q, w_k: expected 2-D weights (N_h·d, D), (N_kv·d, D), "
                f"got {shape(self.w_q)} and {shape(self.w_k)}"
            )
        for name in ("heads", "kv_heads"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise InputTypeError(f"{name}: expected an integer, got {type(v).__name__}")
        q_out, hidden = self.w_q.shape
        if self.heads <= 0 or q_out % self.heads:
            raise ShapeError(
                f"w_q: expected a width divisible by heads = {self.heads}, got {q_out}"
            )
        if self.kv_heads <= 0 or self.heads % self.kv_heads:
            raise InvalidValueError(
                f"heads: kv_heads ({self.kv_heads}) must divide heads ({self.heads})"
            )
        d = q_out // self.heads
        if tuple(self.w_k.shape) != (self.kv_heads * d, hidden):
            raise ShapeError(
                f"w_k: expected shape ({self.kv_heads * d}, {hidden}) (N_kv·d, D), "
                f"got {shape(self.w_k)}"
            )
        for name, t, n in (
            ("b_q", self.b_q, q_out),
            ("b_k", self.b_k, self.kv_heads * d),
            ("norm_weight", self.norm_weight, hidden),
            ("q_norm", self.q_norm, d),
            ("k_norm", self.k_norm, d),
        ):
            if t is not None and tuple(t.shape) != (n,):
                raise ShapeError(f"{name}: expected shape ({n},), got {shape(t)}")
        check_eps("eps", self.eps)
        check_eps("head_norm_eps", self.head_norm_eps)
        for name in ("norm_offset", "head_norm_offset"):
            if not math.isfinite(float(getattr(self, name))):
                raise InvalidValueError(f"{name}: must be finite, got {getattr(self, name)}")
        if self.scaling is not None:
            _positive("scaling", self.scaling)
        _positive("input_scale", self.input_scale)
        if self.layer_index is not None and (
            isinstance(self.layer_index, bool)
            or not isinstance(self.layer_index, int)
            or self.layer_index < 0
        ):
            raise InvalidValueError(
                f"layer_index: expected a non-negative integer or None, got {self.layer_index!r}"
            )

    @property
    def hidden(self) -> int:
        """Hidden size ``D``."""
        return int(self.w_q.shape[1])

    @property
    def head_dim(self) -> int:
        """Head width ``d``."""
        return int(self.w_q.shape[0]) // self.heads

    @property
    def logit_scale(self) -> float:
        """The factor of ``q·k`` in an attention logit: ``scaling``, or ``1/√d``."""
        return float(self.scaling) if self.scaling is not None else self.head_dim**-0.5

    @property
    def linear_keys(self) -> bool:
        """Whether ``k`` is linear in ``n(x_v)`` (no per-head ``k_norm``), so that the
        fused one-pass score of SPEC §5 is exact."""
        return self.k_norm is None

    def gain(self) -> Optional[torch.Tensor]:
        """The input norm's gain ``γ = norm_offset + norm_weight`` in ``float32``."""
        if self.norm_weight is None:
            return None
        g = as_f32(self.norm_weight)
        return g + self.norm_offset if self.norm_offset else g

    @classmethod
    def from_layer(
        cls,
        layer: torch.nn.Module,
        *,
        family: Optional[str] = None,
        input_scale: Optional[float] = None,
    ) -> LayerWeights:
        """Reads a Hugging Face decoder layer of a known type (:data:`LAYER_TYPES`:
        Llama, Mistral, Mixtral, Qwen2, Qwen3, Qwen3-MoE, Gemma, Gemma 2, Gemma 3):
        ``input_layernorm``, ``self_attn.q_proj``/``k_proj`` (with their biases, if
        any), ``q_norm``/``k_norm`` where the family has them, the head width
        ``self_attn.head_dim``, the logit scale ``self_attn.scaling`` and the layer's
        index ``self_attn.layer_idx``; the head counts follow from the projections'
        shapes.

        Any other type raises :class:`adp.InputTypeError` naming it; ``family``
        (a key of :data:`FAMILIES`) reads a layer of another type that computes its
        logits as that family does (a fork, a renamed class). ``input_scale``
        overrides the scale applied to the states before the norm (default: ``√D`` in
        the weights' dtype at layer 0 of a Gemma model whose forward scales its
        ``inputs_embeds``, else 1)."""
        kind = type(layer).__name__
        if family is None:
            family = _family_of(layer)
            if family is None:
                raise InputTypeError(
                    f"layer: adp does not know the decoder layer type {kind}; known types: "
                    f"{', '.join(LAYER_TYPES)} (a layer that computes its attention logits "
                    "as one of them: pass family=...)"
                )
        elif family not in FAMILIES:
            raise InvalidValueError(
                f"family: expected one of {', '.join(FAMILIES)}, got {family!r}"
            )
        traits = FAMILIES[family]
        try:
            attn: Any = layer.self_attn
            q_proj: Any = attn.q_proj
            k_proj: Any = attn.k_proj
        except AttributeError as e:
            raise InputTypeError(
                f"layer: expected a decoder layer with self_attn.q_proj and self_attn.k_proj, "
                f"got {kind}"
            ) from e
        w_q, b_q = _projection(q_proj, f"{kind}.self_attn.q_proj")
        w_k, b_k = _projection(k_proj, f"{kind}.self_attn.k_proj")
        config = getattr(attn, "config", None)
        head_dim = getattr(attn, "head_dim", None) or getattr(config, "head_dim", None)
        if head_dim is None:
            if config is None:
                raise InputTypeError(f"layer: {kind}.self_attn has neither head_dim nor a config")
            head_dim = int(w_q.shape[0]) // int(config.num_attention_heads)
        head_dim = int(head_dim)
        q_norm: Any = getattr(attn, "q_norm", None)
        k_norm: Any = getattr(attn, "k_norm", None)
        if traits["head_norms"] != (q_norm is not None or k_norm is not None):
            has = "has" if q_norm is not None or k_norm is not None else "lacks"
            raise InputTypeError(
                f"layer: {kind}.self_attn {has} per-head q_norm/k_norm, which the "
                f"{family} family does {'not have' if has == 'has' else 'have'}"
            )
        if traits["head_norms"] and (q_norm is None or k_norm is None):
            raise InputTypeError(f"layer: {kind}.self_attn needs both q_norm and k_norm")
        norm: Any = getattr(layer, "input_layernorm", None)
        for name, module in (("input_layernorm", norm), ("q_norm", q_norm), ("k_norm", k_norm)):
            if module is None:
                continue
            if "RMSNorm" not in type(module).__name__ or getattr(module, "bias", None) is not None:
                raise InputTypeError(
                    f"layer: {kind}.{name} is a {type(module).__name__}, not an RMSNorm"
                )
        index = getattr(attn, "layer_idx", None)
        if input_scale is None:
            input_scale = 1.0
            if traits["embed_scale"] and index == 0 and not _scales_in_embedding(layer):
                # the model's `inputs_embeds * normalizer`, the normalizer in its dtype
                dtype = norm.weight.dtype if norm is not None else w_q.dtype
                input_scale = float(torch.tensor(int(w_q.shape[1]) ** 0.5, dtype=dtype))
        offset = float(traits["gain_offset"])
        scaling = getattr(attn, "scaling", None)
        return cls(
            w_q=w_q,
            w_k=w_k,
            heads=int(w_q.shape[0]) // head_dim,
            kv_heads=int(w_k.shape[0]) // head_dim,
            b_q=b_q,
            b_k=b_k,
            norm_weight=None if norm is None else norm.weight,
            eps=_norm_eps(norm),
            norm_offset=offset,
            q_norm=None if q_norm is None else q_norm.weight,
            k_norm=None if k_norm is None else k_norm.weight,
            head_norm_eps=_norm_eps(q_norm),
            head_norm_offset=offset if q_norm is not None else 0.0,
            scaling=None if scaling is None else float(scaling),
            input_scale=float(input_scale),
            layer_index=None if index is None else int(index),
        )


def _scales_in_embedding(layer: torch.nn.Module) -> bool:
    """Whether the layer's modeling module scales embeddings in its embedding module
    (a ``…ScaledWordEmbedding`` class) rather than in the model's forward."""
    module = sys.modules.get(type(layer).__module__)
    return any(name.endswith("ScaledWordEmbedding") for name in dir(module))


def _norm_eps(norm: Any) -> float:
    if norm is None:
        return 1e-6
    return float(getattr(norm, "variance_epsilon", getattr(norm, "eps", 1e-6)))


_MERGE = (
    "merge the adapters into the weights first (model = model.merge_and_unload(), as "
    "upstream OpenVLA-OFT's vla-scripts/merge_lora_weights_and_save.py does)"
)


def _base_linear(proj: Any) -> Any:
    """The innermost module of a PEFT tuner layer (``base_layer`` may nest)."""
    base = proj
    while _child(base, "base_layer") is not None:
        base = _child(base, "base_layer")
    return base


def _unmerged_adapters(proj: Any) -> list[str]:
    """The active LoRA adapters of a PEFT layer whose weights are not merged into its
    base layer (none when the adapters are disabled)."""
    if getattr(proj, "disable_adapters", False):
        return []
    merged = set(getattr(proj, "merged_adapters", ()))
    active = getattr(proj, "active_adapters", ())
    if isinstance(active, str):
        active = [active]
    return [a for a in active if a in proj.lora_A and a not in merged]


def _projection(proj: Any, where: str) -> tuple[torch.Tensor, Optional[torch.Tensor]]:
    """The weight and bias a projection applies: an ``nn.Linear``'s, or a PEFT LoRA
    layer's adapted weight ``W + Σ_a ΔW_a`` (float32) over its unmerged active adapters.
    Quantised weights and adapters that are not a weight delta are refused."""
    if getattr(proj, "base_layer", None) is not None:
        base = _base_linear(proj)
        if not (hasattr(proj, "lora_A") and callable(getattr(proj, "get_delta_weight", None))):
            raise InputTypeError(
                f"layer: {where} is a {type(proj).__name__}, a PEFT adapter adp cannot score "
                f"through; {_MERGE}"
            )
        adapters = _unmerged_adapters(proj)
        for a in adapters:
            if getattr(proj, "use_dora", {}).get(a, False):
                raise InputTypeError(
                    f"layer: {where} carries the DoRA adapter {a!r} (not a weight delta adp "
                    f"can score through); {_MERGE}"
                )
            if getattr(proj, "lora_bias", {}).get(a, False) or (
                getattr(proj.lora_B[a], "bias", None) is not None
            ):
                raise InputTypeError(
                    f"layer: {where} carries the LoRA adapter {a!r} with a bias; {_MERGE}"
                )
        weight, bias = _plain_projection(base, where)
        if adapters:
            with torch.no_grad():
                adapted = weight.float()
                for a in adapters:
                    adapted = adapted + proj.get_delta_weight(a).float()
            weight = adapted
        return weight, bias
    return _plain_projection(proj, where)


def _plain_projection(proj: Any, where: str) -> tuple[torch.Tensor, Optional[torch.Tensor]]:
    weight = getattr(proj, "weight", None)
    if not isinstance(weight, torch.Tensor):
        raise InputTypeError(f"layer: {where} has no weight tensor ({type(proj).__name__})")
    if not weight.is_floating_point():
        raise InputTypeError(
            f"layer: {where}.weight is {weight.dtype} ({type(proj).__name__}): expected "
            "floating-point weights; a quantised model (load_in_8bit / load_in_4bit) cannot "
            "be scored: load it in floating point (torch_dtype=torch.bfloat16)"
        )
    bias = getattr(proj, "bias", None)
    return weight, bias if isinstance(bias, torch.Tensor) else None


def _tensor_key(t: torch.Tensor) -> tuple[int, int, Optional[int]]:
    try:
        version: Optional[int] = t._version
    except RuntimeError:  # an inference tensor keeps no version counter
        version = None
    return (id(t), t.data_ptr(), version)


# The watch runs before every query, so it reads modules through their own dicts: a
# missed ``getattr`` on a torch module costs an exception, ten times the rest.
def _child(module: Any, name: str) -> Any:
    """``module.name`` for a submodule or a plain attribute, without ``__getattr__``."""
    d = getattr(module, "__dict__", None)
    if d is None:
        return None
    children = d.get("_modules")
    if children is not None and name in children:
        return children[name]
    return d.get(name)


def _own_tensor(module: Any, name: str) -> Optional[torch.Tensor]:
    d = getattr(module, "__dict__", None)
    if d is None:
        return None
    t = d.get("_parameters", {}).get(name)
    if t is None:
        t = d.get("_buffers", {}).get(name)
    if t is None:
        t = d.get(name)
    return t if isinstance(t, torch.Tensor) else None


def _module_key(module: Any, key: list[Any], held: list[torch.Tensor]) -> None:
    """What a module contributes to the score: its identity, its own weight and bias, and
    for a PEFT layer its base layer's and each adapter's, with the adapters' state."""
    key.append(id(module))
    if _child(module, "base_layer") is not None and _child(module, "lora_A") is not None:
        _module_key(_base_linear(module), key, held)
        adapters = _unmerged_adapters(module)
        key.append(tuple(adapters))
        for a in adapters:
            key.append(float(module.scaling[a]))
            _module_key(module.lora_A[a], key, held)
            _module_key(module.lora_B[a], key, held)
        return
    for name in ("weight", "bias"):
        t = _own_tensor(module, name)
        key.append(None if t is None else _tensor_key(t))
        if t is not None:
            held.append(t)


def _version(
    objs: tuple[Union[torch.nn.Module, LayerWeights, None], ...],
) -> tuple[Hashable, list[torch.Tensor]]:
    key: list[Any] = []
    held: list[torch.Tensor] = []
    for obj in objs:
        if obj is None:
            key.append(None)
        elif isinstance(obj, LayerWeights):
            for field in dataclasses.fields(obj):
                t = getattr(obj, field.name)
                if isinstance(t, torch.Tensor):
                    key.append(_tensor_key(t))
                    held.append(t)
        elif _child(obj, "self_attn") is not None:
            attn = _child(obj, "self_attn")
            for module in (
                _child(obj, "input_layernorm"),
                _child(attn, "q_proj"),
                _child(attn, "k_proj"),
                _child(attn, "q_norm"),
                _child(attn, "k_norm"),
            ):
                if module is None:
                    key.append(None)
                else:
                    _module_key(module, key, held)
        else:
            _module_key(obj, key, held)
    return tuple(key), held


class WeightsWatch:
    """Tells when the weights a score reads have changed since the last look.

    ``WeightsWatch(*objs)`` watches decoder layers (what SPEC §5 reads of them: the input
    norm, ``q_proj``/``k_proj`` with their biases and PEFT adapters, ``q_norm``/``k_norm``),
    other modules (their ``weight`` and ``bias``: the input embedding) or
    :class:`LayerWeights`. Its :attr:`version` is a hashable key that changes whenever a
    weight is written in place (each tensor's version counter: ``load_state_dict``,
    ``copy_``, an optimiser step), moved or re-allocated (``.to()``, its storage), or a
    module is replaced, or adapters are injected, merged, switched or disabled. The
    watch keeps the tensors it read alive, so that no new tensor can take over their
    storage and look unchanged. Tensors made under ``torch.inference_mode`` keep no
    version counter: for those, only re-allocation is seen.

    >>> import torch
    >>> lin = torch.nn.Linear(2, 2)
    >>> watch = WeightsWatch(lin)
    >>> watch.changed()
    False
    >>> with torch.no_grad():
    ...     _ = lin.weight.mul_(2.0)
    >>> watch.changed(), watch.changed()
    (True, False)
    """

    def __init__(self, *objs: Union[torch.nn.Module, LayerWeights, None]) -> None:
        self._objs = objs
        self.version, self._held = _version(objs)

    def changed(self) -> bool:
        """Whether anything changed since the watch was made or last asked; the new
        version becomes the current one."""
        version, held = _version(self._objs)
        if version == self.version:
            return False
        self.version, self._held = version, held
        return True
