"""The policy's normalisation, inverted: ``observation.state`` and actions back in the
robot's units, for the gate (positions in metres, deltas as the robot executes them).

Since lerobot 0.4 a policy sees batches its preprocessor has normalised
(``NormalizerProcessorStep``, one mode per feature type, as ``policy.config
.normalization_mapping`` names them) and returns normalised actions (its postprocessor's
``UnnormalizerProcessorStep`` undoes that). :class:`Statistics` inverts each mode as
lerobot does, in ``float64``:

- ``MEAN_STD``: ``x·σ + μ``;
- ``MIN_MAX``: ``(x + 1)/2·(max − min) + min``;
- ``QUANTILES``: ``(x + 1)/2·(q99 − q01) + q01``; ``QUANTILE10`` the same with q10, q90;
- ``IDENTITY``: ``x``;

where a zero range (``max = min``) is lerobot's ``eps``, as its normaliser divides by.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Optional

import numpy as np

from adp._errors import ConfigError, InputTypeError

__all__ = ["MODES", "Statistics"]

#: The normalisation modes lerobot 0.4–0.6 knows, with the statistics each needs.
MODES: dict[str, tuple[str, ...]] = {
    "IDENTITY": (),
    "MEAN_STD": ("mean", "std"),
    "MIN_MAX": ("min", "max"),
    "QUANTILES": ("q01", "q99"),
    "QUANTILE10": ("q10", "q90"),
}


def _name(value: Any) -> str:
    """An enum of lerobot's (``FeatureType.STATE``, ``NormalizationMode.MEAN_STD``) or
    its string, as the string."""
    return str(getattr(value, "value", value))


def _array(value: Any, what: str) -> np.ndarray[Any, Any]:
    if hasattr(value, "detach"):  # a torch tensor
        value = value.detach().cpu().double().numpy()
    try:
        return np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise InputTypeError(f"stats: {what} is not numbers ({type(value).__name__})") from e


class Statistics:
    """The statistics and modes that normalised one policy's inputs and outputs.

    ``stats`` maps a feature key (``"observation.state"``, ``"action"``) to its
    statistics (``{"mean": …, "std": …}``, …); ``modes`` maps a feature type
    (``"STATE"``, ``"ACTION"``) to its mode (a key of :data:`MODES`)."""

    def __init__(
        self, stats: Mapping[str, Mapping[str, Any]], modes: Mapping[str, str], eps: float = 1e-8
    ) -> None:
        self.stats = {str(k): dict(v) for k, v in stats.items()}
        self.modes = {_name(k): _name(v) for k, v in modes.items()}
        self.eps = float(eps)
        for kind, mode in self.modes.items():
            if mode not in MODES:
                raise ConfigError(
                    f"stats: {kind} is normalised with {mode}, which adp cannot invert "
                    f"(known: {', '.join(MODES)})"
                )

    @classmethod
    def from_source(cls, source: Any, config: Any) -> Optional[Statistics]:
        """The statistics of ``source``: a lerobot preprocessor (a pipeline holding a
        ``NormalizerProcessorStep``), that step itself, or a dict of dataset statistics
        (``dataset.meta.stats``) read with the modes of ``config.normalization_mapping``;
        ``None`` for ``None``."""
        if source is None:
            return None
        step = source
        steps = getattr(source, "steps", None)
        if steps is not None and not isinstance(source, Mapping):
            found = [s for s in steps if hasattr(s, "norm_map") and hasattr(s, "stats")]
            if not found:
                raise InputTypeError(
                    f"stats: {type(source).__name__} has no normaliser step (a step with "
                    "stats and norm_map, lerobot's NormalizerProcessorStep)"
                )
            step = found[0]
        if hasattr(step, "norm_map") and hasattr(step, "stats"):
            return cls(step.stats or {}, step.norm_map or {}, getattr(step, "eps", 1e-8))
        if isinstance(source, Mapping):
            mapping = getattr(config, "normalization_mapping", None) or {}
            return cls(source, mapping)
        raise InputTypeError(
            "stats: expected the policy's preprocessor, its NormalizerProcessorStep or a dict "
            f"of dataset statistics, got {type(source).__name__}"
        )

    def mode(self, kind: str) -> str:
        """The mode of feature type ``kind`` (``IDENTITY`` when none is named)."""
        return self.modes.get(kind, "IDENTITY")

    def check(self, key: str, kind: str) -> None:
        """Raises :class:`adp.ConfigError` unless ``key`` can be unnormalised."""
        names = MODES[self.mode(kind)]
        have = self.stats.get(key, {})
        missing = [n for n in names if n not in have]
        if missing:
            raise ConfigError(
                f"stats: {key} is normalised with {self.mode(kind)}, which needs "
                f"{', '.join(names)}; the statistics given lack {', '.join(missing)}"
            )

    def unnormalize(self, key: str, kind: str, x: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
        """``x`` (``(..., n)``, normalised as feature ``key`` of type ``kind``) in the
        robot's units, ``float64`` (see the module docs)."""
        mode = self.mode(kind)
        x = np.asarray(x, dtype=np.float64)
        if mode == "IDENTITY" or key not in self.stats:
            return x
        self.check(key, kind)
        s = self.stats[key]
        out: np.ndarray[Any, Any]
        if mode == "MEAN_STD":
            out = x * _array(s["std"], f"{key} std") + _array(s["mean"], f"{key} mean")
            return out
        low_name, high_name = MODES[mode]
        low = _array(s[low_name], f"{key} {low_name}")
        high = _array(s[high_name], f"{key} {high_name}")
        span = high - low
        span = np.where(span == 0, self.eps, span)
        out = (x + 1.0) / 2.0 * span + low
        return out
