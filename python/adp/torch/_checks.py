"""Input checks shared by the torch path, with the core's messages and exception types:
:class:`adp.ShapeError` for shapes, :class:`adp.InputTypeError` for what cannot be read
(not a tensor, complex, integer states, another device), :class:`adp.InvalidValueError`
for values outside their domain."""

from __future__ import annotations

import math
from typing import Any, Optional

import torch

from adp._errors import InputTypeError, InvalidValueError, ShapeError

__all__ = [
    "as_f32",
    "check_count",
    "check_eps",
    "check_mask",
    "check_ratio",
    "check_same_device",
    "check_states",
    "shape",
]


def shape(t: torch.Tensor) -> str:
    """A shape as the core prints it: ``(8,)``, ``(8, 7)``."""
    dims = tuple(t.shape)
    return f"({dims[0]},)" if len(dims) == 1 else str(dims)


def as_f32(t: torch.Tensor) -> torch.Tensor:
    """``t`` in ``float32`` (no copy when it already is)."""
    return t if t.dtype == torch.float32 else t.float()


def check_states(name: str, t: Any) -> torch.Tensor:
    """A tensor of real floating-point hidden states (any float dtype, any device)."""
    if not isinstance(t, torch.Tensor):
        raise InputTypeError(f"{name}: expected a torch tensor, got {type(t).__name__}")
    if t.is_complex():
        raise InputTypeError(f"{name}: expected real numbers, got complex values ({t.dtype})")
    if not t.is_floating_point():
        raise InputTypeError(
            f"{name}: expected floating-point hidden states, got {t.dtype} "
            "(token ids go to token_ids=)"
        )
    return t


def check_same_device(name: str, t: torch.Tensor, device: torch.device) -> None:
    """``t`` lives on ``device`` (the layer's weights or the query's)."""
    if t.device != device:
        raise InputTypeError(
            f"{name}: expected a tensor on {device} (where the layer's weights are), "
            f"got one on {t.device}"
        )


def check_mask(name: str, mask: Any, want: tuple[int, ...]) -> torch.Tensor:
    """A 0/1 mask (``bool`` or integer, as tokenizers return it) of shape ``want``, as
    ``bool``; nonzero marks a real token."""
    if not isinstance(mask, torch.Tensor):
        raise InputTypeError(f"{name}: expected a torch tensor, got {type(mask).__name__}")
    if mask.is_floating_point() or mask.is_complex():
        raise InputTypeError(f"{name}: expected a bool or integer 0/1 mask, got {mask.dtype}")
    if tuple(mask.shape) != want:
        raise ShapeError(f"{name}: expected shape {want}, got {shape(mask)}")
    return mask if mask.dtype == torch.bool else mask != 0


def check_eps(name: str, eps: Any) -> float:
    """A norm's ε: finite and ≥ 0, as the core requires."""
    if isinstance(eps, bool) or not isinstance(eps, (int, float)):
        raise InputTypeError(f"{name}: expected a number, got {type(eps).__name__}")
    value = float(eps)
    if not (math.isfinite(value) and value >= 0.0):
        raise InvalidValueError(f"{name}: must be finite and non-negative, got {eps}")
    return value


def check_ratio(ratio: Any) -> float:
    """A keep ratio: finite and > 0; ρ ≥ 1 keeps every token."""
    if isinstance(ratio, bool) or not isinstance(ratio, (int, float)):
        raise InputTypeError(f"ratio: expected a number, got {type(ratio).__name__}")
    value = float(ratio)
    if not (math.isfinite(value) and value > 0.0):
        raise InvalidValueError(
            f"ratio: must be finite and > 0 (ρ ≥ 1 keeps every token), got {ratio}"
        )
    return value


def check_count(name: str, n: Any, minimum: int = 0, what: Optional[str] = None) -> int:
    """A non-negative (``≥ minimum``) Python integer, ``bool`` excluded."""
    if isinstance(n, bool) or not isinstance(n, int):
        raise InputTypeError(f"{name}: expected an integer, got {type(n).__name__}")
    if n < minimum:
        raise InvalidValueError(f"{name}: must be ≥ {minimum}{what or ''}, got {n}")
    return n
