"""Selection of SPEC §6 on the device: quotas from shapes (host, cached), then a stable
top-k per view."""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Optional, Union

import torch

import adp
from adp._errors import InputTypeError, InvalidValueError, ShapeError
from adp.torch._checks import as_f32, shape

__all__ = ["Split", "Views", "position_ids", "quotas", "select"]

Views = Union[int, Sequence[int], None]
Split = Union[str, Sequence[float], None]


def _views(views: Views, length: int) -> tuple[int, ...]:
    if views is None:
        return (length,)
    if isinstance(views, int) and not isinstance(views, bool):
        if views <= 0 or length % views:
            raise ShapeError(
                f"views: expected a number of equal views dividing the {length} vision "
                f"tokens, got {views}"
            )
        return (length // views,) * views
    if isinstance(views, bool) or not isinstance(views, Sequence):
        raise InputTypeError(
            f"views: expected a number of equal views or a list of view sizes, "
            f"got {type(views).__name__}"
        )
    if any(isinstance(v, bool) or not isinstance(v, int) or v <= 0 for v in views):
        raise InvalidValueError(f"views: expected positive integer view sizes, got {list(views)}")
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
    if not isinstance(scores, torch.Tensor):
        raise InputTypeError(f"scores: expected a torch tensor, got {type(scores).__name__}")
    if scores.is_complex() or scores.dtype == torch.bool:
        raise InputTypeError(f"scores: expected real scores, got {scores.dtype}")
    if scores.dim() not in (1, 2):
        raise ShapeError(f"scores: expected (L_vis,) or (B, L_vis), got {shape(scores)}")
    length = int(scores.shape[-1])
    sizes = _views(views, length)
    per_view = quotas(length, ratio, sizes, split, rounding)
    s = as_f32(scores)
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
