"""adp: Action-aware Dynamic Pruning of vision tokens for Vision-Language-Action policies.

A **gate** decides after each action chunk (a *window* of ω actions) whether the next
chunk runs with pruned or full vision, from the end effector's motion; a **selector**
scores each vision token by how much the instruction's text tokens attend to it at an
early layer and keeps the top share per camera view. All the logic is in Rust (the
``adp._adp`` extension); this package re-exports it and adds :mod:`adp.torch`, the
on-device selector and the policy-loop helper for PyTorch models.

>>> import adp
>>> gate = adp.Gate("paper")
>>> gate.state
'full'
>>> decision = gate.step([[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 8)
>>> (decision.window, decision.state, decision.reason)
(2, 'full', 'cold_start')
"""

from __future__ import annotations

from typing import Any

from adp._adp import (
    Decision,
    EpisodeLogger,
    Gate,
    Query,
    Replay,
    __version__,
    flops,
    flops_model,
    keep_count,
    replay,
    score,
    score_hidden,
    select,
    select_batch,
    view_quotas,
)
from adp._errors import (
    AdpError,
    ConfigError,
    ConfigWarning,
    InputTypeError,
    InvalidValueError,
    LogError,
    ShapeError,
)

__all__ = [
    "AdpError",
    "ConfigError",
    "ConfigWarning",
    "Decision",
    "EpisodeLogger",
    "Gate",
    "InputTypeError",
    "InvalidValueError",
    "LogError",
    "Query",
    "Replay",
    "ShapeError",
    "__version__",
    "flops",
    "flops_model",
    "keep_count",
    "replay",
    "score",
    "score_hidden",
    "select",
    "select_batch",
    "view_quotas",
]


def __getattr__(name: str) -> Any:
    # `adp.torch` and `adp.fleet` are imported on first use, so that `import adp` needs
    # neither torch nor anything of a fleet's.
    if name in ("torch", "fleet"):
        import importlib

        return importlib.import_module(f"adp.{name}")
    raise AttributeError(f"module 'adp' has no attribute {name!r}")
