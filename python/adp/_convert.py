"""How adp reads array arguments that it cannot read in place.

The Rust extension reads a C-contiguous, aligned NumPy array of the expected dtype
(``float32``; action chunks also ``float64``) in place, without a copy. Everything else
comes here once and is converted once:

- a torch tensor: ``tensor.detach()``; moved to the CPU and cast with one ``.to(...)``
  when it is on another device or of another dtype (``bfloat16``, ``float16``, ...);
  then ``.numpy()``, which shares the tensor's memory (a contiguous ``float32`` CPU
  tensor is therefore never copied);
- anything else (another dtype, a strided or reversed view, a list):
  ``numpy.ascontiguousarray(obj, dtype=dtype)``;
- values beyond ``float32``'s range become ±inf without a warning (the gate treats
  them as invalid input);
- an array that is contiguous but not aligned for its dtype (a view such as
  ``np.frombuffer(buf, np.float32, offset=1)``): copied once into aligned memory.

``None``, complex values, bools (a ``bool`` array or tensor, a list of bools), strings,
and objects NumPy cannot turn into numbers (a list holding ``None``, which NumPy would
turn into NaN) raise :class:`adp.InputTypeError` naming the argument.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from adp._errors import InputTypeError

__all__ = ["as_array"]


def _torch_to_numpy(obj: Any, dtype: str) -> Any:
    torch = sys.modules.get("torch")
    if torch is None or not isinstance(obj, torch.Tensor):
        return None
    target = getattr(torch, dtype)
    tensor = obj.detach()
    if tensor.dtype == torch.bool:  # refused below with the other bool inputs
        return tensor.cpu().numpy()
    if tensor.is_complex():  # rejected below with the other complex inputs
        return tensor.cpu().resolve_conj().numpy()
    if tensor.device.type != "cpu" or tensor.dtype != target:
        tensor = tensor.to(device="cpu", dtype=target)
    return tensor.numpy()


def as_array(obj: Any, name: str, dtype: str) -> np.ndarray[Any, Any]:
    """Returns ``obj`` as a C-contiguous array of ``dtype`` (see the module docs)."""
    converted = _torch_to_numpy(obj, dtype)
    if converted is not None:
        obj = converted
    kind = getattr(getattr(obj, "dtype", None), "kind", None)
    if kind == "c" or isinstance(obj, complex):
        raise InputTypeError(f"{name}: expected real numbers, got complex values")
    if kind == "b" or isinstance(obj, (bool, np.bool_)):
        raise InputTypeError(f"{name}: expected numbers, got bools")
    if obj is None or isinstance(obj, (str, bytes)):
        raise InputTypeError(f"{name}: expected a numeric array, got {type(obj).__name__}")
    if kind is None or kind == "O":
        # A list (or an object array): NumPy would read None as NaN; refuse what is not
        # a number instead.
        try:
            probe = np.asarray(obj)
        except (TypeError, ValueError, OverflowError) as e:
            raise InputTypeError(
                f"{name}: expected a numeric array (numpy array, torch tensor or nested "
                f"list), got {type(obj).__name__}: {_brief(e)}"
            ) from e
        if probe.dtype.kind == "b":
            raise InputTypeError(f"{name}: expected numbers, got bools")
        if probe.dtype.kind not in "iuf":
            raise InputTypeError(
                f"{name}: expected numbers, got {type(obj).__name__} holding "
                f"{probe.dtype.name} values"
            )
        obj = probe
    try:
        # A float64 beyond float32's range becomes ±inf, which adp handles (a gate's
        # fail-safe): no RuntimeWarning about it.
        with np.errstate(over="ignore", invalid="ignore"):
            out = np.ascontiguousarray(obj, dtype=dtype)
    except (TypeError, ValueError, OverflowError) as e:
        raise InputTypeError(
            f"{name}: expected a numeric array (numpy array, torch tensor or nested list), "
            f"got {type(obj).__name__}: {_brief(e)}"
        ) from e
    if not out.flags.aligned:
        out = out.copy()  # one copy into aligned memory
    return out


def _brief(e: BaseException, limit: int = 200) -> str:
    """The message of ``e``, cut so that an error never echoes a whole value."""
    text = str(e)
    return text if len(text) <= limit else text[:limit] + f"… ({len(text)} characters)"
