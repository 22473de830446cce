"""The selector: a scoring layer's weights, a query cache keyed by content and by the
weights' versions, and the selection of SPEC §6, returning what the language model's
forward needs."""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from collections.abc import Hashable, Sequence
from typing import Any, Optional, Union

import numpy as np
import torch

from adp._errors import InputTypeError, InvalidValueError, ShapeError
from adp.torch._checks import check_count, check_mask, check_ratio, check_states, shape
from adp.torch._query import TorchQuery
from adp.torch._select import Split, Views, _views, position_ids, quotas, select
from adp.torch._weights import LayerWeights, WeightsWatch

__all__ = ["Selection", "VisionSelector"]


@dataclasses.dataclass(frozen=True)
class Selection:
    """What the selector kept, and what the language model's forward needs.

    ``embeddings`` ``(B, k, D)`` (or ``(k, D)``): the kept vision states in token order;
    ``indices`` ``(B, k)``: where they sit in the vision sequence (``None`` when nothing
    was dropped); ``scores`` ``(B, L_vis)`` (``None`` when not computed).

    With ``positions = (prefix, suffix)``, for the sequence ``[prefix tokens, kept
    vision tokens, suffix tokens]``: ``position_ids`` ``(B, S')`` that keep every
    token's original position, and ``attention_mask`` ``(B, S')``, the caller's mask
    of the full sequence (ones by default) for the tokens kept. Pass **both** to the
    model: with position ids alone and no cache, transformers reads each gap in the ids
    as the start of a new packed sequence.

    In a batch where only some samples are pruned (one gate per sample), every sample
    has the length of the longest: a pruned sample's kept tokens come first, then
    padding (copies of its last kept token) that ``vision_mask`` ``(B, k)`` marks
    ``False`` and ``attention_mask`` masks out. ``samples`` ``(B,)`` (``bool``) says
    which samples were pruned; ``None`` means all (or, with ``indices = None``, none).
    """

    embeddings: torch.Tensor
    indices: Optional[torch.Tensor]
    scores: Optional[torch.Tensor] = None
    position_ids: Optional[torch.Tensor] = None
    attention_mask: Optional[torch.Tensor] = None
    vision_mask: Optional[torch.Tensor] = None
    samples: Optional[torch.Tensor] = None

    @property
    def pruned(self) -> bool:
        """Whether tokens were dropped (from any sample)."""
        return self.indices is not None


def _is_token_ids(token_ids: Any) -> bool:
    if isinstance(token_ids, torch.Tensor):
        return not (token_ids.is_floating_point() or token_ids.is_complex())
    if isinstance(getattr(token_ids, "dtype", None), np.dtype):  # a NumPy array of ids
        return bool(token_ids.dtype.kind in "iu")
    if isinstance(token_ids, (list, tuple)) and token_ids:
        flat = token_ids
        while flat and isinstance(flat[0], (list, tuple)):
            flat = [v for row in flat for v in row]
        return all(isinstance(v, int) and not isinstance(v, bool) for v in flat)
    return False


def _ids_key(token_ids: Any) -> Hashable:
    if isinstance(token_ids, torch.Tensor):
        # .tolist() of a tensor on an accelerator waits for it: pass CPU ids (the
        # tokenizer's output before `.to(device)`) or a list.
        return ("ids", tuple(token_ids.shape), tuple(token_ids.reshape(-1).tolist()))
    if isinstance(token_ids, np.ndarray):
        return ("ids", tuple(token_ids.shape), tuple(token_ids.reshape(-1).tolist()))
    flat = token_ids
    dims = [len(flat)]
    while flat and isinstance(flat[0], (list, tuple)):
        dims.append(len(flat[0]))
        flat = [v for row in flat for v in row]
    return ("ids", tuple(dims), tuple(flat))


@dataclasses.dataclass
class _Cached:
    query: TorchQuery
    text: Optional[torch.Tensor]  # kept to verify a key that does not determine the text


def _same(a: Optional[torch.Tensor], b: Optional[torch.Tensor]) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and a.dtype == b.dtype and bool(torch.equal(a, b))


class VisionSelector:
    """Scores vision tokens by text-to-vision attention at one layer and keeps the top
    share per view (SPEC §5-6), all on the model's device.

    ``layer`` is a Hugging Face decoder layer of a known type (or :class:`LayerWeights`);
    ``ratio`` the keep ratio ρ (ρ ≥ 1 keeps every token, as the reference's
    ``qk_keep_ratio < 1`` guard does); ``views`` the view sizes (``[256, 256]`` for
    OpenVLA-OFT's two cameras) or a number of equal views; ``split`` the view weights
    (``[0.4, 0.6]`` or ``"0.4:0.6"``); ``rounding`` ``"official"`` or ``"paper"``;
    ``order`` of the kept indices; ``batch_mean`` selects once per batch from the
    scores averaged over its samples (the reference's behaviour) instead of per sample;
    ``family`` reads a layer of an unknown type as a known family (see
    :meth:`LayerWeights.from_layer`); ``embedding`` is the module whose weights make the
    text states of a layer-0 selector from the token ids (the model's input embedding,
    ``model.get_input_embeddings()``), watched with the layer's weights.

    Queries are cached by content (``cache_size`` of them, newest kept; 0 turns the
    cache off): see :meth:`query`. The cache is also keyed by the weights' versions
    (:class:`~adp.torch.WeightsWatch`): when a weight of the layer (or of ``embedding``)
    is written in place (``load_state_dict``), moved, or its module replaced (PEFT
    adapters injected, merged, switched), the next query re-reads the layer and the
    cached queries are dropped; nothing stale is served.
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
        *,
        batch_mean: bool = False,
        family: Optional[str] = None,
        embedding: Optional[torch.nn.Module] = None,
    ) -> None:
        self._layer: Optional[torch.nn.Module] = None
        self._family = family
        if isinstance(layer, LayerWeights):
            self.weights = layer
        elif isinstance(layer, torch.nn.Module):
            self.weights = LayerWeights.from_layer(layer, family=family)
            self._layer = layer
        else:
            raise InputTypeError(
                f"layer: expected a decoder layer or LayerWeights, got {type(layer).__name__}"
            )
        if embedding is not None and not isinstance(embedding, torch.nn.Module):
            raise InputTypeError(
                f"embedding: expected a torch module (the input embedding), got "
                f"{type(embedding).__name__}"
            )
        self._watch = WeightsWatch(layer, embedding)
        self.ratio = ratio
        if rounding not in ("official", "paper"):
            raise InvalidValueError(f"rounding: expected 'official' or 'paper', got {rounding!r}")
        if order not in ("position", "score"):
            raise InvalidValueError(f"order: expected 'position' or 'score', got {order!r}")
        if views is not None and not isinstance(views, (int, Sequence)):
            raise InputTypeError(
                f"views: expected a number of views or a list of sizes, got {type(views).__name__}"
            )
        self.views = views
        self.split = split
        self.rounding = rounding
        self.order = order
        self.cache_size = check_count("cache_size", cache_size)
        self.batch_mean = bool(batch_mean)
        self._queries: OrderedDict[Hashable, _Cached] = OrderedDict()

    @property
    def ratio(self) -> float:
        """The keep ratio ρ (finite, > 0; ρ ≥ 1 keeps every token), checked when set."""
        return self._ratio

    @ratio.setter
    def ratio(self, ratio: float) -> None:
        self._ratio = check_ratio(ratio)

    def _refresh(self) -> None:
        """Re-reads the layer's weights and drops the cached queries when anything the
        score reads changed since the last query."""
        if self._watch.changed():
            if self._layer is not None:
                self.weights = LayerWeights.from_layer(self._layer, family=self._family)
            self._queries.clear()

    @property
    def layer_index(self) -> Optional[int]:
        """The index of the scoring layer in its model, when known."""
        return self.weights.layer_index

    @property
    def prunes(self) -> bool:
        """Whether a pruned forward drops any token: false for ρ ≥ 1."""
        return self.ratio < 1.0

    def query(
        self,
        text: torch.Tensor,
        token_ids: Any = None,
        text_mask: Optional[torch.Tensor] = None,
    ) -> TorchQuery:
        """The query of the text states ``text`` (SPEC §5), from the cache when it holds
        the query of the same content; ``token_ids=None`` builds it anew.

        ``token_ids`` is the text's token ids (a tensor or nested list of ints; CPU ids
        cost no host synchronisation) or any other hashable key of the instruction.
        Token ids determine the text states only at layer 0 (they are the ids'
        embeddings); anywhere else, and for any other key, a cached query is served
        only when its text states (and mask) equal the ones passed, checked with
        ``torch.equal`` (one host read on an accelerator). A stale query is never
        served; a key seen with another batch size or mask is another entry, and a
        change of the weights (see the class docs) empties the cache."""
        self._refresh()
        if token_ids is None or self.cache_size == 0:
            return TorchQuery.build(text, self.weights, text_mask)
        check_states("text", text)
        mask = None
        if text_mask is not None:
            mask = check_mask("text_mask", text_mask, tuple(text.shape[:-1]))
        by_ids = _is_token_ids(token_ids)
        key: Hashable = _ids_key(token_ids) if by_ids else token_ids
        try:
            hash(key)
        except TypeError as e:
            raise InputTypeError(
                f"token_ids: expected token ids or a hashable key, got {type(token_ids).__name__}"
            ) from e
        trusted = by_ids and self.weights.layer_index == 0
        mask_key = None if mask is None else tuple(mask.reshape(-1).tolist())
        key = (key, tuple(text.shape), text.dtype, str(text.device), mask_key)
        hit = self._queries.get(key)
        if hit is not None and (trusted or _same(hit.text, text)):
            self._queries.move_to_end(key)
            return hit.query
        query = TorchQuery.build(text, self.weights, mask)
        kept_text = None if trusted else text.detach().clone()
        self._queries[key] = _Cached(query, kept_text)
        self._queries.move_to_end(key)
        while len(self._queries) > self.cache_size:
            self._queries.popitem(last=False)
        return query

    def clear_cache(self) -> None:
        """Forgets every cached query (the weights' versions do that by themselves)."""
        self._queries.clear()

    def kept(self, vision_len: int) -> int:
        """How many vision tokens a pruned forward keeps."""
        if not self.prunes:
            return vision_len
        return sum(quotas(vision_len, self.ratio, self.views, self.split, self.rounding))

    @torch.no_grad()
    def scores(
        self,
        vision: torch.Tensor,
        text: torch.Tensor,
        token_ids: Any = None,
        text_mask: Optional[torch.Tensor] = None,
    ) -> torch.Tensor:
        """``float32`` importance scores ``(B, L_vis)`` (or ``(L_vis,)``) of ``vision``."""
        return self.query(text, token_ids, text_mask).score(vision)

    def passthrough(
        self,
        vision: torch.Tensor,
        positions: Optional[tuple[int, int]] = None,
        attention_mask: Optional[torch.Tensor] = None,
    ) -> Selection:
        """Every vision token (``indices = None``), with the sequence's ``position_ids``
        ``0 … S-1`` and ``attention_mask`` when ``positions`` is given, so that the
        caller's forward looks the same pruned or not."""
        check_states("vision", vision)
        if vision.dim() not in (2, 3):
            raise ShapeError(f"vision: expected (L_vis, D) or (B, L_vis, D), got {shape(vision)}")
        pos = mask = None
        if positions is not None:
            n = int(vision.shape[-2])
            b = int(vision.shape[0]) if vision.dim() == 3 else 1
            idx = torch.arange(n, device=vision.device).expand(b, -1)
            pos, mask = _sequence(idx, None, positions, n, attention_mask)
        elif attention_mask is not None:
            raise InvalidValueError("attention_mask: needs positions=(prefix, suffix)")
        return Selection(embeddings=vision, indices=None, position_ids=pos, attention_mask=mask)

    @torch.no_grad()
    def select(
        self,
        vision: torch.Tensor,
        text: torch.Tensor,
        token_ids: Any = None,
        positions: Optional[tuple[int, int]] = None,
        batch_mean: Optional[bool] = None,
        *,
        text_mask: Optional[torch.Tensor] = None,
        attention_mask: Optional[torch.Tensor] = None,
        prune: Optional[Sequence[bool]] = None,
    ) -> Selection:
        """Scores ``vision`` ``(B, L_vis, D)`` (or ``(L_vis, D)``) against ``text`` and keeps
        the top share per view (see :class:`Selection` for what comes back).

        ``positions = (prefix, suffix)``: the number of tokens before and after the vision
        block in the sequence, for ``position_ids`` and ``attention_mask``;
        ``attention_mask`` ``(B, prefix + L_vis + suffix)``: the caller's mask of the
        full sequence (padding); ``text_mask``: the text's padding (see
        :meth:`TorchQuery.build`); ``batch_mean``: one selection for the batch (default:
        the selector's setting); ``prune`` ``(B,)``: which samples to prune (default
        all; the others keep every token)."""
        check_states("vision", vision)
        if vision.dim() not in (2, 3):
            raise ShapeError(f"vision: expected (L_vis, D) or (B, L_vis, D), got {shape(vision)}")
        rows = None
        if prune is not None:
            flags = [bool(p) for p in prune]
            if vision.dim() != 3 or len(flags) != vision.shape[0]:
                raise ShapeError(
                    f"prune: expected one flag per sample of vision {shape(vision)}, "
                    f"got {len(flags)}"
                )
            if not any(flags):
                return self.passthrough(vision, positions, attention_mask)
            if not all(flags):
                rows = [i for i, p in enumerate(flags) if p]
        if not self.prunes:
            return self.passthrough(vision, positions, attention_mask)
        mean = self.batch_mean if batch_mean is None else bool(batch_mean)
        scores = self.scores(vision, text, token_ids, text_mask)
        n = int(vision.shape[-2])
        sizes = _views(self.views, n)
        args = (self.ratio, sizes, self.split, self.rounding, self.order)
        vision_mask = samples = None
        if rows is None:
            indices = select(scores, *args, batch_mean=mean)
            if vision.dim() == 3 and indices.dim() == 1:
                indices = indices.expand(vision.shape[0], -1)
        else:
            picked = torch.tensor(rows, device=scores.device)
            part = select(scores.index_select(0, picked), *args, batch_mean=mean)
            k = int(part.shape[-1])
            indices = torch.arange(n, device=scores.device).repeat(vision.shape[0], 1)
            padded = torch.cat([part, part[:, -1:].expand(-1, n - k)], dim=-1)
            indices[picked] = padded
            vision_mask = torch.ones(indices.shape, dtype=torch.bool, device=scores.device)
            vision_mask[picked, k:] = False
            samples = torch.zeros(vision.shape[0], dtype=torch.bool, device=scores.device)
            samples[picked] = True
        indices = indices.to(vision.device)
        if vision.dim() == 2:
            kept = vision.index_select(0, indices)
        else:
            kept = vision.gather(1, indices.unsqueeze(-1).expand(-1, -1, vision.shape[-1]))
        pos = mask = None
        if positions is not None:
            idx = indices if indices.dim() == 2 else indices.unsqueeze(0)
            pos, mask = _sequence(idx, vision_mask, positions, n, attention_mask)
        elif attention_mask is not None:
            raise InvalidValueError("attention_mask: needs positions=(prefix, suffix)")
        return Selection(
            embeddings=kept,
            indices=indices,
            scores=scores,
            position_ids=pos,
            attention_mask=mask,
            vision_mask=vision_mask,
            samples=samples,
        )


def _sequence(
    indices: torch.Tensor,
    vision_mask: Optional[torch.Tensor],
    positions: tuple[int, int],
    vision_len: int,
    attention_mask: Optional[torch.Tensor],
) -> tuple[torch.Tensor, torch.Tensor]:
    """``position_ids`` and ``attention_mask`` ``(B, prefix + k + suffix)`` of the sequence
    ``[prefix, vision[indices], suffix]`` whose original is ``[prefix, vision, suffix]``."""
    if not (isinstance(positions, (tuple, list)) and len(positions) == 2):
        raise InputTypeError(f"positions: expected (prefix, suffix), got {positions!r}")
    prefix = check_count("positions[0] (prefix)", positions[0])
    suffix = check_count("positions[1] (suffix)", positions[1])
    b = int(indices.shape[0])
    pos = position_ids(indices, prefix, suffix, vision_len)
    full = prefix + vision_len + suffix
    if attention_mask is None:
        src = torch.ones((b, full), dtype=torch.int64, device=indices.device)
    else:
        if not isinstance(attention_mask, torch.Tensor):
            raise InputTypeError(
                f"attention_mask: expected a torch tensor, got {type(attention_mask).__name__}"
            )
        want = (b, full)
        if attention_mask.dim() == 1 and b == 1:
            attention_mask = attention_mask.unsqueeze(0)
        check_mask("attention_mask", attention_mask, want)
        src = attention_mask.to(indices.device)
    mask = src.gather(1, pos.clamp(max=full - 1))
    if vision_mask is not None:
        vis = mask[:, prefix : prefix + indices.shape[1]]
        vis.masked_fill_(~vision_mask.to(mask.device), 0)
    return pos, mask
