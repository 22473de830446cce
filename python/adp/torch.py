"""ADP for PyTorch models: the selector on the tensors' own device, and the policy-loop
helper that ties a :class:`adp.Gate` to it.

Everything here is torch ops on the device and dtype the model uses, accumulating in
``float32``; nothing leaves the device on the pruned path (the quotas of SPEC §6 depend
on shapes only and are computed once on the host; the gate's decision is a host bool).

- :class:`LayerWeights` reads the scoring layer of a Hugging Face decoder (Llama,
  Mistral, Qwen2 style: ``input_layernorm``, ``self_attn.q_proj``, ``self_attn.k_proj``,
  grouped-query attention from the projections' shapes, q/k biases when present).
- :class:`TorchQuery` is the factorised text query of SPEC §5: built once per
  instruction, then a step costs one pass over the vision tokens,
  ``Φ(v) = c·((x_v ⊙ γ)·w) / sqrt(mean(x_v²) + ε) + c·u·b_K``. No
  ``output_attentions`` is needed, so it works with SDPA and FlashAttention.
- :func:`select` keeps the top share per view with exactly SPEC §6's semantics
  (official or paper quotas, larger score first, equal scores by lower index).
- :class:`VisionSelector` = weights + query cache + selection, returning the kept
  vision embeddings, their indices and optionally position ids that keep the original
  positions.
- :class:`ActionAwarePruner` decides after each chunk (the gate) and prunes, or not,
  the next forward.

Requires ``torch`` (``pip install adp-py[torch]``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import OrderedDict
from collections.abc import Hashable, Sequence
from typing import Any, Optional, Union

import torch

import adp
from adp._errors import InputTypeError, InvalidValueError, ShapeError

__all__ = [
    "ActionAwarePruner",
    "LayerWeights",
    "Selection",
    "TorchQuery",
    "VisionSelector",
    "position_ids",
    "quotas",
    "select",
]

Views = Union[int, Sequence[int], None]
Split = Union[str, Sequence[float], None]


def _shape(t: torch.Tensor) -> str:
    dims = tuple(t.shape)
    return f"({dims[0]},)" if len(dims) == 1 else str(dims)


@dataclasses.dataclass(frozen=True)
class LayerWeights:
    """The weights of the scoring layer (SPEC §5), as tensors of the model.

    ``w_q`` ``(N_h·d, D)`` and ``w_k`` ``(N_kv·d, D)`` in ``nn.Linear`` layout, optional
    biases ``b_q`` ``(N_h·d,)`` and ``b_k`` ``(N_kv·d,)``, the input RMSNorm's gain
    ``norm_weight`` ``(D,)`` and ``eps`` (``None``: states used as given), and the head
    geometry. Query head ``h`` reads key head ``h // (N_h/N_kv)``.
    """

    w_q: torch.Tensor
    w_k: torch.Tensor
    heads: int
    kv_heads: int
    b_q: Optional[torch.Tensor] = None
    b_k: Optional[torch.Tensor] = None
    norm_weight: Optional[torch.Tensor] = None
    eps: float = 1e-6

    def __post_init__(self) -> None:
        if self.w_q.dim() != 2 or self.w_k.dim() != 2:
            raise ShapeError(
                f"w_q, w_k: expected 2-D weights (N_h·d, D), (N_kv·d, D), "
                f"got {_shape(self.w_q)} and {_shape(self.w_k)}"
            )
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
                f"got {_shape(self.w_k)}"
            )
        for name, t, n in (
            ("b_q", self.b_q, q_out),
            ("b_k", self.b_k, self.kv_heads * d),
            ("norm_weight", self.norm_weight, hidden),
        ):
            if t is not None and tuple(t.shape) != (n,):
                raise ShapeError(f"{name}: expected shape ({n},), got {_shape(t)}")

    @property
    def hidden(self) -> int:
        """Hidden size ``D``."""
        return int(self.w_q.shape[1])

    @property
    def head_dim(self) -> int:
        """Head width ``d``."""
        return int(self.w_q.shape[0]) // self.heads

    @classmethod
    def from_layer(cls, layer: torch.nn.Module) -> LayerWeights:
        """Reads a Hugging Face decoder layer (``LlamaDecoderLayer``,
        ``MistralDecoderLayer``, ``Qwen2DecoderLayer``, ...): ``input_layernorm``,
        ``self_attn.q_proj``/``k_proj`` (with their biases, if any) and the head width
        ``self_attn.head_dim``; the head counts follow from the projections' shapes."""
        try:
            attn: Any = layer.self_attn
            q_proj: Any = attn.q_proj
            k_proj: Any = attn.k_proj
        except AttributeError as e:
            raise InputTypeError(
                "layer: expected a decoder layer with self_attn.q_proj and self_attn.k_proj "
                f"(Llama, Mistral or Qwen2 style), got {type(layer).__name__}"
            ) from e
        config = getattr(attn, "config", None)
        head_dim = getattr(attn, "head_dim", None) or getattr(config, "head_dim", None)
        if head_dim is None:
            if config is None:
                raise InputTypeError("layer: self_attn has neither head_dim nor a config")
            head_dim = int(q_proj.out_features) // int(config.num_attention_heads)
        head_dim = int(head_dim)
        norm: Any = getattr(layer, "input_layernorm", None)
        eps = 1e-6
        if norm is not None:
            eps = float(getattr(norm, "variance_epsilon", getattr(norm, "eps", 1e-6)))
        return cls(
            w_q=q_proj.weight,
            w_k=k_proj.weight,
            heads=int(q_proj.out_features) // head_dim,
            kv_heads=int(k_proj.out_features) // head_dim,
            b_q=getattr(q_proj, "bias", None),
            b_k=getattr(k_proj, "bias", None),
            norm_weight=None if norm is None else norm.weight,
            eps=eps,
        )


def _as_f32(t: torch.Tensor) -> torch.Tensor:
    return t if t.dtype == torch.float32 else t.float()


def _mean_square(x: torch.Tensor) -> torch.Tensor:
    """``mean(x²)`` over the last axis, in one pass without a temporary (on CPU,
    ``x.pow(2).mean(-1)`` is the same number several times slower)."""
    norm: torch.Tensor = torch.linalg.vector_norm(x, dim=-1)
    return norm.square() / x.shape[-1]


@dataclasses.dataclass(frozen=True)
class TorchQuery:
    """A text query ready to score vision states (SPEC §5, factorised), on the device.

    With ``s = Σ_t n(x_t)``, ``q̄ = W_Q·s + L_txt·b_Q``, ``u_g = Σ_{h∈g} q̄_h``,
    ``w = W_Kᵀ·u``: ``weight = γ ⊙ w``, ``scale = c = 1/(N_h·L_txt·√d)``,
    ``offset = c·u·b_K``. For a batch of instructions ``weight`` is ``(B, D)`` and
    ``offset`` ``(B,)``.
    """

    weight: torch.Tensor
    scale: float
    offset: Optional[torch.Tensor]
    eps: Optional[float]
    text_len: int

    @classmethod
    @torch.no_grad()
    def build(cls, text: torch.Tensor, weights: LayerWeights) -> TorchQuery:
        """Builds the query of ``text`` ``(L_txt, D)`` (or a batch ``(B, L_txt, D)``),
        the hidden states before the layer's input norm. Two matrix-vector products."""
        if text.dim() not in (2, 3) or text.shape[-1] != weights.hidden:
            raise ShapeError(
                f"text: expected (L_txt, D) or (B, L_txt, D) with D = {weights.hidden}, "
                f"got {_shape(text)}"
            )
        text_len = int(text.shape[-2])
        if text_len == 0:
            raise InvalidValueError("text_len: at least one text token is needed to score")
        x = _as_f32(text)
        gamma = None if weights.norm_weight is None else _as_f32(weights.norm_weight)
        if gamma is not None:
            inv = torch.rsqrt(_mean_square(x).unsqueeze(-1) + weights.eps)
            s = (x * inv).sum(dim=-2) * gamma
        else:
            s = x.sum(dim=-2)
        q_bar = s @ _as_f32(weights.w_q).T
        if weights.b_q is not None:
            q_bar = q_bar + text_len * _as_f32(weights.b_q)
        d = weights.head_dim
        group = weights.heads // weights.kv_heads
        lead = tuple(q_bar.shape[:-1])
        u = q_bar.reshape(*lead, weights.kv_heads, group, d).sum(dim=-2)
        u = u.reshape(*lead, weights.kv_heads * d)
        w = u @ _as_f32(weights.w_k)
        scale = 1.0 / (weights.heads * text_len * math.sqrt(d))
        offset = None
        if weights.b_k is not None:
            offset = scale * (u * _as_f32(weights.b_k)).sum(dim=-1)
        weight = w * gamma if gamma is not None else w
        return cls(
            weight=weight,
            scale=scale,
            offset=offset,
            eps=None if gamma is None else weights.eps,
            text_len=text_len,
        )

    @property
    def hidden(self) -> int:
        """Hidden size ``D``."""
        return int(self.weight.shape[-1])

    @torch.no_grad()
    def score(self, vision: torch.Tensor) -> torch.Tensor:
        """``float32`` scores ``(L_vis,)`` of vision states ``(L_vis, D)``, or ``(B, L_vis)``
        of ``(B, L_vis, D)`` (SPEC §5): ``c·(x_v·w) / sqrt(mean(x_v²) + ε) + c·u·b_K``."""
        if vision.dim() not in (2, 3) or vision.shape[-1] != self.hidden:
            raise ShapeError(
                f"vision: expected (L_vis, D) or (B, L_vis, D) with D = {self.hidden}, "
                f"got {_shape(vision)}"
            )
        x = _as_f32(vision)
        if self.weight.dim() == 1:
            dot = x @ self.weight
        else:
            if vision.dim() != 3 or vision.shape[0] != self.weight.shape[0]:
                raise ShapeError(
                    f"vision: expected a batch of {self.weight.shape[0]} (one per "
                    f"instruction of the query), got {_shape(vision)}"
                )
            dot = (x @ self.weight.unsqueeze(-1)).squeeze(-1)
        if self.eps is not None:
            dot = dot * torch.rsqrt(_mean_square(x) + self.eps)
        scores = dot * self.scale
        if self.offset is not None:
            scores = scores + (self.offset if self.offset.dim() == 0 else self.offset.unsqueeze(-1))
        return scores


def _views(views: Views, length: int) -> tuple[int, ...]:
    if views is None:
        return (length,)
    if isinstance(views, int):
        if views <= 0 or length % views:
            raise ShapeError(
                f"views: expected a number of equal views dividing the {length} vision "
                f"tokens, got {views}"
            )
        return (length // views,) * views
    sizes = tuple(int(v) for v in views)
    if sum(sizes) != length:
        raise ShapeError(
            f"views: expected view sizes summing to the {length} vision tokens, got {list(sizes)}"
        )
    return sizes


def _split_key(split: Split) -> Union[str, tuple[float, ...], None]:
    if split is None or isinstance(split, str):
        return split
    return tuple(float(w) for w in split)


@functools.lru_cache(maxsize=256)
def _quotas_cached(
    length: int,
    ratio: float,
    views: tuple[int, ...],
    split: Union[str, tuple[float, ...], None],
    rounding: str,
) -> tuple[int, ...]:
    k = adp.keep_count(ratio, length, rounding)  # type: ignore[arg-type]
    s = list(split) if isinstance(split, tuple) else split
    return tuple(adp.view_quotas(k, list(views), s, rounding))  # type: ignore[arg-type]


def quotas(
    length: int,
    ratio: float,
    views: Views = None,
    split: Split = None,
    rounding: str = "official",
) -> list[int]:
    """The per-view quotas ``k_c`` for ``length`` vision tokens (SPEC §6), computed by
    the Rust core from shapes only, and cached."""
    sizes = _views(views, length)
    return list(_quotas_cached(length, float(ratio), sizes, _split_key(split), rounding))


@torch.no_grad()
def select(
    scores: torch.Tensor,
    ratio: float,
    views: Views = None,
    split: Split = None,
    rounding: str = "official",
    order: str = "position",
    batch_mean: bool = False,
    validate: Optional[bool] = None,
) -> torch.Tensor:
    """The kept indices (``int64``, on the scores' device) of ``scores`` ``(L_vis,)`` or a
    batch ``(B, L_vis)``, with exactly the semantics of :func:`adp.select` (SPEC §6):
    quotas from shapes (host), then per view a stable descending sort, so that equal
    scores keep the lower index, and the first ``k_c``; ascending token order
    (``order="position"``) or descending score (``"score"``). ``batch_mean=True`` selects
    once from the scores averaged over the batch (the reference's behaviour).

    NaN scores are an error when ``validate`` is true; checking needs the host, so by
    default (``None``) they are checked only for CPU tensors. Unchecked, a NaN ranks
    below every number."""
    if order not in ("position", "score"):
        raise InvalidValueError(f"order: expected 'position' or 'score', got {order!r}")
    if scores.dim() not in (1, 2):
        raise ShapeError(f"scores: expected (L_vis,) or (B, L_vis), got {_shape(scores)}")
    length = int(scores.shape[-1])
    sizes = _views(views, length)
    per_view = quotas(length, ratio, sizes, split, rounding)
    s = _as_f32(scores)
    check = (s.device.type == "cpu") if validate is None else validate
    if check and bool(torch.isnan(s).any()):
        where = torch.nonzero(torch.isnan(s.reshape(-1, length)))[0].tolist()
        raise InvalidValueError(f"scores: NaN score at index {where[1]} of sample {where[0]}")
    if not check:
        s = torch.nan_to_num(s, nan=-math.inf)
    batched = s.dim() == 2
    if batch_mean and batched:
        rows = s.shape[0]
        s = s.mean(dim=0)
    rows_s = s if s.dim() == 2 else s.unsqueeze(0)
    kept = []
    start = 0
    for size, quota in zip(sizes, per_view):
        if quota:
            view = rows_s[:, start : start + size]
            idx = torch.sort(view, dim=-1, descending=True, stable=True).indices[:, :quota]
            kept.append(idx + start)
        start += size
    if kept:
        out = torch.cat(kept, dim=-1)
    else:
        out = torch.empty((rows_s.shape[0], 0), dtype=torch.int64, device=s.device)
    out = torch.sort(out, dim=-1).values
    if order == "score":
        values = rows_s.gather(-1, out)
        perm = torch.sort(values, dim=-1, descending=True, stable=True).indices
        out = out.gather(-1, perm)
    if batch_mean and batched:
        return out.expand(rows, -1)
    return out if batched else out.squeeze(0)


def position_ids(indices: torch.Tensor, prefix: int, suffix: int, vision_len: int) -> torch.Tensor:
    """Position ids ``(B, prefix + k + suffix)`` of a sequence ``[prefix tokens, kept
    vision tokens, suffix tokens]`` that keep every token's original position: ``0 …
    prefix-1``, then ``prefix + indices``, then ``prefix + vision_len + (0 … suffix-1)``.
    Pass them to the language model instead of the compacted ``0 … S'-1`` it would use."""
    idx = indices if indices.dim() == 2 else indices.unsqueeze(0)
    b = idx.shape[0]
    dev = idx.device
    head = torch.arange(prefix, device=dev).expand(b, -1)
    tail = (prefix + vision_len + torch.arange(suffix, device=dev)).expand(b, -1)
    return torch.cat([head, idx + prefix, tail], dim=-1)


@dataclasses.dataclass(frozen=True)
class Selection:
    """What the selector kept: ``embeddings`` ``(B, k, D)`` (or ``(k, D)``), the kept
    ``indices`` ``(B, k)`` into the vision sequence (``None`` when nothing was pruned),
    ``scores`` ``(B, L_vis)`` (``None`` when not computed), and ``position_ids`` when
    asked for (see :func:`position_ids`)."""

    embeddings: torch.Tensor
    indices: Optional[torch.Tensor]
    scores: Optional[torch.Tensor] = None
    position_ids: Optional[torch.Tensor] = None

    @property
    def pruned(self) -> bool:
        """Whether tokens were dropped."""
        return self.indices is not None


def _cache_key(token_ids: Any) -> Hashable:
    if isinstance(token_ids, torch.Tensor):
        # .tolist() of a tensor on an accelerator waits for it: pass CPU ids (the
        # tokenizer's output before `.to(device)`) or any hashable key instead.
        return ("ids", tuple(token_ids.reshape(-1).tolist()), tuple(token_ids.shape))
    if isinstance(token_ids, (list, tuple)):
        return ("ids", tuple(token_ids))
    return token_ids  # type: ignore[no-any-return]


class VisionSelector:
    """Scores vision tokens by text-to-vision attention at one layer and keeps the top
    share per view (SPEC §5-6), all on the model's device.

    ``layer`` is a Hugging Face decoder layer (or :class:`LayerWeights`); ``ratio`` the
    keep ratio ρ; ``views`` the view sizes (``[256, 256]`` for OpenVLA-OFT's two cameras)
    or a number of equal views; ``split`` the view weights (``[0.4, 0.6]`` or
    ``"0.4:0.6"``); ``rounding`` ``"official"`` or ``"paper"``; ``order`` of the kept
    indices. Queries are cached per instruction (``cache_size`` of them, newest kept).
    """

    def __init__(
        self,
        layer: Union[torch.nn.Module, LayerWeights],
        ratio: float = 0.75,
        views: Views = None,
        split: Split = None,
        rounding: str = "official",
        order: str = "position",
        cache_size: int = 16,
    ) -> None:
        self.weights = layer if isinstance(layer, LayerWeights) else LayerWeights.from_layer(layer)
        if not 0.0 < ratio <= 1.0:
            raise InvalidValueError(f"ratio: must lie in (0, 1], got {ratio}")
        self.ratio = float(ratio)
        self.views = views
        self.split = split
        self.rounding = rounding
        self.order = order
        self.cache_size = cache_size
        self._queries: OrderedDict[Hashable, TorchQuery] = OrderedDict()

    def query(self, text: torch.Tensor, token_ids: Any = None) -> TorchQuery:
        """The query of the text states ``text`` (SPEC §5), from the cache when
        ``token_ids`` (the text's token ids, or any hashable key of the instruction)
        was seen before; ``token_ids=None`` builds it anew (needed at a layer > 0,
        where the text states change every step)."""
        if token_ids is None:
            return TorchQuery.build(text, self.weights)
        key = _cache_key(token_ids)
        query = self._queries.get(key)
        if query is None:
            query = TorchQuery.build(text, self.weights)
            self._queries[key] = query
            while len(self._queries) > self.cache_size:
                self._queries.popitem(last=False)
        else:
            self._queries.move_to_end(key)
        return query

    def clear_cache(self) -> None:
        """Forgets every cached query (e.g. after the weights changed)."""
        self._queries.clear()

    def kept(self, vision_len: int) -> int:
        """How many vision tokens a pruned forward keeps."""
        return sum(quotas(vision_len, self.ratio, self.views, self.split, self.rounding))

    @torch.no_grad()
    def scores(
        self, vision: torch.Tensor, text: torch.Tensor, token_ids: Any = None
    ) -> torch.Tensor:
        """``float32`` importance scores ``(B, L_vis)`` (or ``(L_vis,)``) of ``vision``."""
        return self.query(text, token_ids).score(vision)

    @torch.no_grad()
    def select(
        self,
        vision: torch.Tensor,
        text: torch.Tensor,
        token_ids: Any = None,
        positions: Optional[tuple[int, int]] = None,
        batch_mean: bool = False,
    ) -> Selection:
        """Scores ``vision`` ``(B, L_vis, D)`` (or ``(L_vis, D)``) against ``text`` and keeps
        the top share per view: the kept embeddings (token order kept, as the selection
        is ascending by default), their indices, the scores, and, with ``positions =
        (prefix, suffix)`` (tokens before and after the vision block in the sequence),
        position ids that keep the original positions."""
        scores = self.scores(vision, text, token_ids)
        indices = select(
            scores,
            self.ratio,
            self.views,
            self.split,
            self.rounding,
            self.order,
            batch_mean=batch_mean,
        )
        if vision.dim() == 2:
            kept = vision.index_select(0, indices)
        else:
            idx = indices if indices.dim() == 2 else indices.expand(vision.shape[0], -1)
            kept = vision.gather(1, idx.unsqueeze(-1).expand(-1, -1, vision.shape[-1]))
            indices = idx
        pos = None
        if positions is not None:
            prefix, suffix = positions
            pos = position_ids(indices, prefix, suffix, int(vision.shape[-2]))
        return Selection(embeddings=kept, indices=indices, scores=scores, position_ids=pos)


class ActionAwarePruner:
    """A :class:`adp.Gate` tied to a :class:`VisionSelector` for a policy loop.

    Before each forward, :meth:`__call__` prunes the vision tokens when the gate's
    state for the window about to run is ``"pruned"`` and passes them through
    otherwise; after each chunk, report the motion: commanded (:meth:`step` with the
    chunk's actions) or observed (:meth:`observe` at the window's start and after each
    executed action, then :meth:`close_window`), or :meth:`end_window`, which follows
    the preset's source. ``forwards`` and ``pruned_forwards`` count the calls.
    """

    def __init__(self, selector: VisionSelector, gate: Optional[adp.Gate] = None) -> None:
        self.selector = selector
        self.gate = gate if gate is not None else adp.Gate("official")
        self.forwards = 0
        self.pruned_forwards = 0

    @classmethod
    def from_config(
        cls,
        config: Any,
        layer: Union[torch.nn.Module, LayerWeights],
        views: Views = None,
        **selector_options: Any,
    ) -> ActionAwarePruner:
        """A pruner from a config file or dict (see :meth:`adp.Gate.from_config`): the
        gate from it, and the selector's keep ratio and view split from its selector
        settings (the reference's ``qk_keep_ratio``, ``qk_keep_split``). ``layer`` must
        be the config's scoring layer (``qk_layer``, 0 by default)."""
        gate = adp.Gate.from_config(config)
        settings = gate.selector
        selector = VisionSelector(
            layer, ratio=settings["ratio"], views=views, split=settings["split"], **selector_options
        )
        return cls(selector, gate)

    @property
    def pruned(self) -> bool:
        """Whether the next forward (the window running now) prunes."""
        return self.gate.pruned

    def __call__(
        self,
        vision: torch.Tensor,
        text: torch.Tensor,
        token_ids: Any = None,
        positions: Optional[tuple[int, int]] = None,
    ) -> Selection:
        """The vision tokens for the next forward: pruned (see
        :meth:`VisionSelector.select`) when the gate says so, all of them otherwise
        (``indices`` then is ``None``)."""
        self.forwards += 1
        if not self.gate.pruned:
            return Selection(embeddings=vision, indices=None)
        self.pruned_forwards += 1
        return self.selector.select(vision, text, token_ids=token_ids, positions=positions)

    def step(self, actions: Any) -> adp.Decision:
        """Commanded mode: the chunk ``(ω, 7)`` just executed closes its window."""
        if isinstance(actions, torch.Tensor):
            actions = actions.detach().reshape(-1, 7)
        return self.gate.step(actions)

    def observe(self, position: Any, orientation: Any = None) -> None:
        """Observed mode: the measured end-effector position (and orientation)."""
        self.gate.observe(position, orientation)

    def close_window(self) -> adp.Decision:
        """Observed mode: closes the window."""
        return self.gate.close_window()

    def end_window(self, actions: Any = None) -> adp.Decision:
        """Closes the window from the preset's source of motion: observed poses
        (``official`` presets) or the chunk's ``actions`` (``paper``)."""
        if self.gate.config["source"] == "commanded":
            if actions is None:
                raise InvalidValueError("actions: the commanded source needs the chunk's actions")
            return self.step(actions)
        return self.close_window()

    def reset(self) -> None:
        """A new episode: the gate starts over; cached queries and counters stay."""
        self.gate.reset()
