"""Type stubs of adp's Rust extension (checked against it by ``mypy.stubtest``)."""

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, Optional, Union, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "Decision",
    "EpisodeLogger",
    "Gate",
    "Query",
    "Replay",
    "__version__",
    "cli_main",
    "cli_signals",
    "episode_columns",
    "failed_report",
    "flops",
    "flops_model",
    "keep_count",
    "replay",
    "score",
    "score_hidden",
    "select",
    "select_batch",
    "task_totals",
    "view_quotas",
]

__version__: str

_ArrayLike = Any  # numpy arrays, CPU (or other) torch tensors, nested lists
_State = Literal["full", "pruned"]
_Rounding = Literal["official", "paper"]
_Order = Literal["position", "score"]
_Scoring = Literal["naive", "factorised", "cached", "free"]
_Split = Union[str, Sequence[float], None]
_Views = Union[int, Sequence[int], None]
_F32 = npt.NDArray[np.float32]
_I64 = npt.NDArray[np.int64]

@final
class Decision:
    """One gate decision: the state of window ``window`` (numbered from 1: ``0`` is an
    ``InvalidValueError``), decided when window ``closed_window = window - 1`` closed
    (SPEC §4)."""

    def __new__(
        cls,
        window: int,
        state: str,
        reason: str,
        delta: Optional[float] = None,
        thresholds: Optional[dict[str, Optional[float]]] = None,
        raw: Optional[str] = None,
        streak: int = 0,
    ) -> Decision: ...
    @property
    def window(self) -> int: ...
    @property
    def closed_window(self) -> int: ...
    @property
    def state(self) -> _State: ...
    @property
    def pruned(self) -> bool: ...
    @property
    def reason(self) -> str: ...
    @property
    def delta(self) -> Optional[float]: ...
    @property
    def thresholds(self) -> dict[str, Optional[float]]: ...
    @property
    def mean(self) -> Optional[float]: ...
    @property
    def ema(self) -> Optional[float]: ...
    @property
    def max(self) -> Optional[float]: ...
    @property
    def min(self) -> Optional[float]: ...
    @property
    def upper(self) -> Optional[float]: ...
    @property
    def lower(self) -> Optional[float]: ...
    @property
    def raw(self) -> Optional[_State]: ...
    @property
    def streak(self) -> int: ...
    def to_dict(self) -> dict[str, Any]: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __ne__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, ...]: ...

@final
class Gate:
    """The ADP gate of one episode (SPEC §1-4)."""

    def __new__(
        cls,
        preset: str = "official",
        *,
        history_limit: Optional[int] = None,
        **overrides: Any,
    ) -> Gate: ...
    @staticmethod
    def from_config(
        config: Union[str, os.PathLike[str], dict[str, Any]],
        *,
        history_limit: Optional[int] = None,
    ) -> Gate: ...
    @staticmethod
    def keys() -> list[str]: ...
    @staticmethod
    def presets() -> list[str]: ...
    @property
    def state(self) -> _State: ...
    @property
    def pruned(self) -> bool: ...
    @property
    def window(self) -> int: ...
    @property
    def streak(self) -> int: ...
    @property
    def deltas_seen(self) -> int: ...
    @property
    def open_poses(self) -> int: ...
    @property
    def config(self) -> dict[str, Any]: ...
    @property
    def selector(self) -> dict[str, Any]: ...
    @property
    def notes(self) -> dict[str, str]: ...
    @property
    def history(self) -> list[Decision]: ...
    @property
    def history_limit(self) -> int: ...
    def set_history_limit(self, limit: int) -> None: ...
    def history_array(self) -> npt.NDArray[Any]: ...
    def step(
        self,
        actions: _ArrayLike,
        *,
        start_position: Optional[Sequence[float]] = None,
        start_orientation: Optional[Sequence[float]] = None,
    ) -> Decision: ...
    def observe(
        self, position: Sequence[float], orientation: Optional[Sequence[float]] = None
    ) -> None: ...
    def close_window(
        self, poses: Optional[_ArrayLike] = None, orientations: Optional[_ArrayLike] = None
    ) -> Decision: ...
    def decide(self, delta: Optional[float]) -> Decision: ...
    def reset(self) -> None: ...
    def __copy__(self) -> Gate: ...
    def __deepcopy__(self, memo: Any) -> Gate: ...
    def __getstate__(self) -> bytes: ...
    def __setstate__(self, state: bytes) -> None: ...
    def __getnewargs__(self) -> tuple[()]: ...

@final
class EpisodeLogger:
    """Writes one episode to an MCAP file in the project's log format."""

    def __new__(
        cls,
        path: Union[str, os.PathLike[str]],
        *,
        gate: Optional[Gate] = None,
        metadata: Optional[dict[str, Any]] = None,
        compression: Literal["lz4", "zstd", "none"] = "lz4",
        overwrite: bool = False,
    ) -> EpisodeLogger: ...
    @property
    def path(self) -> Path: ...
    @property
    def closed(self) -> bool: ...
    def chunk(
        self, actions: _ArrayLike, *, time_ns: Optional[int] = None, index: Optional[int] = None
    ) -> int: ...
    def pose(
        self,
        position: Sequence[float],
        orientation: Optional[Sequence[float]] = None,
        *,
        time_ns: Optional[int] = None,
        step: Optional[int] = None,
    ) -> int: ...
    def decision(self, decision: Decision, *, time_ns: Optional[int] = None) -> None: ...
    def metadata(self, entries: dict[str, Any]) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...
    def __enter__(self) -> EpisodeLogger: ...
    def __exit__(
        self,
        _exc_type: Optional[type] = None,
        _exc: Optional[BaseException] = None,
        _tb: Any = None,
    ) -> bool: ...

@final
class Query:
    """A text query, ready to score vision states (SPEC §5, factorised)."""

    @staticmethod
    def build(
        text: _ArrayLike,
        w_q: _ArrayLike,
        w_k: _ArrayLike,
        heads: int,
        kv_heads: Optional[int] = None,
        b_q: Optional[_ArrayLike] = None,
        b_k: Optional[_ArrayLike] = None,
        norm_weight: Optional[_ArrayLike] = None,
        eps: float = 1e-6,
    ) -> Query: ...
    def score(self, vision: _ArrayLike) -> _F32: ...
    @property
    def hidden(self) -> int: ...
    @property
    def heads(self) -> int: ...
    @property
    def kv_heads(self) -> int: ...
    @property
    def head_dim(self) -> int: ...
    @property
    def text_len(self) -> int: ...
    @property
    def weight(self) -> _F32: ...
    @property
    def scale(self) -> float: ...
    @property
    def offset(self) -> float: ...
    @property
    def eps(self) -> Optional[float]: ...

def score(q: _ArrayLike, k: _ArrayLike, heads: int, kv_heads: Optional[int] = None) -> _F32:
    """Scores vision tokens from projections (SPEC §5)."""

def score_hidden(
    text: _ArrayLike,
    vision: _ArrayLike,
    w_q: _ArrayLike,
    w_k: _ArrayLike,
    heads: int,
    kv_heads: Optional[int] = None,
    b_q: Optional[_ArrayLike] = None,
    b_k: Optional[_ArrayLike] = None,
    norm_weight: Optional[_ArrayLike] = None,
    eps: float = 1e-6,
) -> _F32:
    """Scores vision tokens from hidden states and one layer's weights (SPEC §5)."""

def select(
    scores: _ArrayLike,
    ratio: float,
    views: _Views = None,
    split: _Split = None,
    rounding: _Rounding = "official",
    order: _Order = "position",
) -> _I64:
    """Selects the vision tokens to keep (SPEC §6)."""

def select_batch(
    scores: _ArrayLike,
    ratio: float,
    views: _Views = None,
    split: _Split = None,
    rounding: _Rounding = "official",
    order: _Order = "position",
    batch_mean: bool = False,
) -> _I64:
    """Selects per sample of a batch ``(B, L_vis)`` (SPEC §6)."""

def keep_count(ratio: float, length: int, rounding: _Rounding = "official") -> int:
    """The total number of tokens to keep (SPEC §6)."""

def view_quotas(
    k: int, views: Sequence[int], split: _Split = None, rounding: _Rounding = "official"
) -> list[int]:
    """The per-view quotas (SPEC §6)."""

def flops(
    ratio: float,
    pruned_share: float,
    model: Union[str, dict[str, Any], None] = None,
    rounding: _Rounding = "official",
    scoring: _Scoring = "naive",
) -> dict[str, Any]:
    """The cost model (SPEC §7)."""

def flops_model(name: str = "openvla-oft-7b") -> dict[str, Any]:
    """A cost-model preset's model description."""

_Source = Union[str, os.PathLike[str], bytes, bytearray, memoryview, Any]

def replay(
    source: _Source,
    *,
    preset: str = "official",
    config: Union[str, os.PathLike[str], dict[str, Any], None] = None,
    mode: Optional[Literal["commanded", "observed"]] = None,
    omega: Optional[int] = None,
    actions_topic: Optional[str] = None,
    pose_topic: Optional[str] = None,
    decision_topic: Optional[str] = None,
    field: Union[str, Sequence[str], Mapping[str, str], None] = None,
    model: str = "openvla-oft-7b",
    ratio: Optional[float] = None,
    tolerance: float = 1e-09,
    no_audit: bool = False,
    label: Optional[str] = None,
) -> Replay: ...

@final
class Replay:
    @property
    def decisions(self) -> list[Decision]: ...
    @property
    def log_times(self) -> list[int]: ...
    @property
    def initial_state(self) -> _State: ...
    @property
    def report(self) -> dict[str, Any]: ...
    @property
    def outcome(self) -> Literal["success", "mismatch", "damaged"]: ...
    @property
    def exit_code(self) -> int: ...
    def to_numpy(self) -> dict[str, npt.NDArray[Any]]: ...
    def to_arrow(self) -> Any: ...
    def __len__(self) -> int: ...

def cli_main(argv: Sequence[str]) -> int: ...
def cli_signals() -> None: ...
def episode_columns() -> list[tuple[str, Literal["int", "float", "str"]]]: ...
def failed_report(path: str, error: str) -> dict[str, Any]: ...
def task_totals(episodes: Iterable[Mapping[str, Any]]) -> dict[str, Any]: ...
