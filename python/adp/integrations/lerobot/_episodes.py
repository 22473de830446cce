"""The gate's side of a LeRobot rollout: one :class:`adp.torch.integration.Episode`
per environment of the batch (the kit's windows and their record), fed from the
policy's own calls.

lerobot's ``select_action`` returns one action per call from a queue it refills with
``n_action_steps`` actions of a new chunk when it runs empty. A **window** is
``window`` executed actions (``n_action_steps`` by default: one window per chunk;
with ``n_action_steps = 1`` the window gathers ``window`` calls, each predicting a
chunk in the window's state). At each call the pose in the batch is the pose after the
previous action: the previous action is reported executed with it. Where the policy
predicts the chunk that opens the next window, the window that ran closes (its poses,
or its executed actions in commanded mode) and its decision sets the state of the chunk
about to be predicted. ``policy.reset()`` ends the episode (its logs are closed); the
next call starts one, its pose the start pose. A ``predict_action_chunk`` called by
the loop itself is one chunk whose first ``n_action_steps`` actions count as executed
(the kit's "predicted" chunk), its windows cut from one pose per call.

Every environment of a batch (lerobot's vectorised evaluation) has its own gate and its
own episode: the gate ``attach`` is given decides environment 0 and copies of it
(fresh, same config) the others; or ``attach`` is given one gate per environment.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from typing import Any, Callable, Optional, Union

import numpy as np
import torch

import adp
from adp._errors import InputTypeError, InvalidValueError, ShapeError
from adp.integrations.lerobot._stats import Statistics
from adp.torch import integration as kit

__all__ = ["ActionSpec", "LoggerSpec", "PoseSpec", "Reader", "Windows", "log_path"]

PoseSpec = Union[Sequence[int], Callable[[dict[str, Any]], Any], None]
ActionSpec = Optional[Callable[[torch.Tensor], Any]]
LoggerSpec = Union["adp.EpisodeLogger", str, "os.PathLike[str]", Callable[[int, int], Any], None]

STATE = "observation.state"


def _host(value: Any, what: str) -> np.ndarray[Any, Any]:
    value = kit.to_host(value)
    if np.iscomplexobj(value):
        raise InputTypeError(f"{what}: expected real numbers, got complex values")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputTypeError(f"{what}: expected numbers, got {type(value).__name__}") from e


def log_path(spec: LoggerSpec, episode: int, env: int, task: Optional[str]) -> Any:
    """Where environment ``env`` of episode ``episode`` (1, 2, …) is logged: a pattern's
    ``{env}`` filled in, then :func:`adp.torch.integration.log_path` (``{episode}``,
    ``{task}``); a callable's answer; ``None`` without a logger."""
    if spec is None or isinstance(spec, adp.EpisodeLogger):
        return spec
    if isinstance(spec, (str, os.PathLike)):
        pattern = os.fspath(spec).replace("{env}", str(env))
        return kit.log_path(pattern, episode=episode, task=task)
    return spec(episode, env)


def check_logger(spec: LoggerSpec) -> None:
    """Raises for a logger ``attach`` cannot use, before any episode runs."""
    if spec is None or isinstance(spec, adp.EpisodeLogger):
        return
    if isinstance(spec, (str, os.PathLike)):
        log_path(spec, 1, 0, None)  # raises for a field other than {episode}, {task}, {env}
    elif not callable(spec):
        raise InputTypeError(
            "logger: expected an adp.EpisodeLogger, a path pattern or a callable "
            f"(episode, env) -> path, got {type(spec).__name__}"
        )


class Windows:
    """The episodes of one attachment (see the module docs).

    ``gates``: the gate of environment 0, or one per environment (``fixed``); ``window``
    executed actions per window; ``reader`` reads poses and actions; ``logger`` the
    attachment's logger spec (see :func:`log_path`), ``metadata`` the logs' entries,
    ``overwrite`` whether an existing log file is replaced."""

    def __init__(
        self,
        gates: list[adp.Gate],
        window: int,
        reader: Reader,
        logger: LoggerSpec = None,
        *,
        fixed: bool = False,
        metadata: Optional[dict[str, Any]] = None,
        overwrite: bool = False,
    ) -> None:
        check_logger(logger)
        self.gate = gates[0]
        self.template = copy.copy(self.gate)
        self.template.reset()
        self.given = list(gates)
        self.fixed = fixed
        self.gates: list[adp.Gate] = list(gates)
        self.window = window
        self.reader = reader
        self.logger = logger
        self.overwrite = overwrite
        self.metadata = dict(metadata or {})
        self.source = str(self.gate.config["source"])
        self.episodes: list[kit.Episode] = []
        self.count = 0  # episodes started so far
        self.steps = 0  # executed actions in the open window
        self._poses: list[tuple[Optional[list[float]], Optional[list[float]]]] = []
        self._pending: Optional[np.ndarray[Any, Any]] = None  # the last call's actions
        self._last: list[list[adp.Decision]] = [[]]

    @property
    def started(self) -> bool:
        """Whether an episode is running."""
        return bool(self.episodes)

    @property
    def batch(self) -> int:
        """Environments of the episode running (1 before the first)."""
        return len(self.gates)

    @property
    def decisions(self) -> list[list[adp.Decision]]:
        """Per environment, the decisions of the episode running (or of the last one)."""
        return [list(e.decisions) for e in self.episodes] if self.episodes else self._last

    def reset(self) -> None:
        """``policy.reset()``: the episode running (if any) ends, its logs closed."""
        episodes, self.episodes = self.episodes, []
        if episodes:
            self._last = [list(e.decisions) for e in episodes]
        self._pending = None
        self.steps = 0
        for e in episodes:
            e.end()

    def observe(self, batch: dict[str, Any]) -> None:
        """A policy call with ``batch``: starts the episode on the first call; otherwise
        the batch's pose is the pose after the previous call's actions."""
        positions, orientations = self.reader.poses(batch)
        n = _batch_size(batch) if positions is None else len(positions)
        self._poses = [
            (
                None if positions is None else [float(v) for v in positions[b]],
                None if orientations is None else [float(v) for v in orientations[b]],
            )
            for b in range(n)
        ]
        if not self.episodes:
            self._start(n, batch)
            return
        if n != self.batch:
            raise ShapeError(
                f"batch: the episode runs {self.batch} environments, this call has {n}; "
                "call policy.reset() between episodes of different sizes"
            )
        pending, self._pending = self._pending, None
        if pending is None:
            return
        for b, e in enumerate(self.episodes):
            rows = pending[b]
            p, q = self._poses[b]
            if rows.shape[0] == 1:
                e.executed(rows[0], p, q)
            else:  # a chunk of predict_action_chunk: counted as executed whole
                e.predicted(rows)

    def _start(self, n: int, batch: dict[str, Any]) -> None:
        if self.fixed and n != len(self.given):
            raise ShapeError(
                f"batch: attach was given {len(self.given)} gates, one per environment, "
                f"and this episode has {n} environments"
            )
        if self.fixed:
            self.gates = list(self.given)
        else:
            self.gates = [self.gate] + [copy.copy(self.template) for _ in range(n - 1)]
        tasks = batch.get("task")
        self.count += 1
        self.steps = 0
        self.episodes = []
        for b, gate in enumerate(self.gates):
            task = tasks[b] if isinstance(tasks, (list, tuple)) and len(tasks) == n else None
            task = task if isinstance(task, str) else None
            meta = dict(self.metadata, episode=str(self.count), env=str(b))
            log = log_path(self.logger, self.count, b, task)
            if isinstance(log, adp.EpisodeLogger) and n != 1:
                raise InvalidValueError(
                    f"logger: one EpisodeLogger holds one episode of one environment, and "
                    f"this batch has {n}; pass a path pattern "
                    '("run/ep{episode}_env{env}.mcap") to record every one'
                )
            episode = kit.Episode(
                gate, logger=log, task=task, metadata=meta, overwrite=self.overwrite
            )
            self.episodes.append(episode)
            p, q = self._poses[b]
            episode.next_chunk(p, q)

    def chunk(self) -> list[bool]:
        """The policy predicts a chunk: closes the windows when ``window`` actions ran
        in them, and returns whether each environment's chunk is predicted pruned."""
        if not self.episodes:
            raise InvalidValueError("chunk: no episode is running (no policy call yet)")
        if self.steps >= self.window:
            for b, e in enumerate(self.episodes):
                p, q = self._poses[b]
                e.next_chunk(p, q)
            self.steps = 0
        return [g.pruned for g in self.gates]

    def act(self, action: torch.Tensor, steps: int = 1) -> None:
        """``steps`` actions executed per environment: ``action`` ``(B, A)`` (or ``(B, n,
        A)`` for ``n = steps``) as the policy returned them; reported with the next
        call's pose."""
        if not self.episodes:
            return
        self.steps += steps
        rows = self.reader.actions(action, self.batch)
        self._pending = rows.reshape(self.batch, -1, 7)

    def close(self) -> None:
        """Detach: ends the episode running."""
        self.reset()


def _batch_size(batch: dict[str, Any]) -> int:
    for value in batch.values():
        if isinstance(value, torch.Tensor) and value.dim() > 0:
            return int(value.shape[0])
    raise ShapeError("batch: holds no tensor to tell its batch size from")


class Reader:
    """Reads poses from batches and executed actions, in the robot's units."""

    def __init__(
        self,
        pose: PoseSpec,
        actions: ActionSpec,
        stats: Optional[Statistics],
    ) -> None:
        self.pose = pose
        self.action_map = actions
        self.stats = stats
        self.indices: Optional[list[int]] = None
        if pose is not None and not callable(pose):
            if isinstance(pose, (str, bytes)) or not isinstance(pose, Sequence):
                raise InputTypeError(
                    "pose: expected the indices of the end-effector position in "
                    f"observation.state or a callable of the batch, got {type(pose).__name__}"
                )
            idx = list(pose)
            if len(idx) != 3 or any(isinstance(i, bool) or not isinstance(i, int) for i in idx):
                raise InvalidValueError(
                    "pose: expected 3 integer indices (x, y, z) into observation.state, "
                    f"got {pose!r}"
                )
            self.indices = idx

    def poses(
        self, batch: dict[str, Any]
    ) -> tuple[Optional[np.ndarray[Any, Any]], Optional[np.ndarray[Any, Any]]]:
        """Positions ``(B, 3)`` (and orientations ``(B, 4)`` where the callable gives
        them) of ``batch``, or ``(None, None)`` without a pose."""
        if self.pose is None:
            return None, None
        if self.indices is not None:
            state = batch.get(STATE)
            if state is None:
                raise InvalidValueError(
                    f"pose: the batch has no {STATE} to read the end-effector position from"
                )
            values = _host(state, STATE)
            if values.ndim == 1:
                values = values[None]
            if values.ndim != 2 or max(self.indices) >= values.shape[1]:
                raise ShapeError(
                    f"pose: indices {self.indices} into {STATE} of shape {values.shape}"
                )
            if self.stats is not None:
                values = self.stats.unnormalize(STATE, "STATE", values)
            return values[:, self.indices], None
        assert callable(self.pose)
        out = self.pose(batch)
        orientation = None
        if isinstance(out, tuple):
            if len(out) != 2:
                raise ShapeError(
                    "pose: the callable returned a tuple that is not (position, orientation)"
                )
            out, orientation = out
        position = _host(out, "pose")
        if position.ndim == 1:
            position = position[None]
        if position.ndim != 2 or position.shape[1] != 3:
            raise ShapeError(
                f"pose: expected positions (B, 3) from the callable, got {position.shape}"
            )
        quat = None
        if orientation is not None:
            quat = _host(orientation, "pose orientation")
            if quat.ndim == 1:
                quat = quat[None]
            if quat.shape != (position.shape[0], 4):
                raise ShapeError(
                    f"pose: expected orientations (B, 4) [x, y, z, w], got {quat.shape}"
                )
        return position, quat

    def actions(self, action: torch.Tensor, batch: int) -> np.ndarray[Any, Any]:
        """Executed actions ``(B, n·7)``: mapped by the callable, or unnormalised with the
        policy's statistics (7 numbers each: ``[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]``)."""
        if self.action_map is not None:
            values = _host(self.action_map(action), "actions")
        else:
            values = _host(action, "action")
            if self.stats is not None:
                values = self.stats.unnormalize("action", "ACTION", values)
        if values.shape[0] != batch or values.shape[-1] != 7:
            raise ShapeError(
                f"actions: expected 7 numbers per action ([Δx, Δy, Δz, Δφ, Δθ, Δψ, g]) for "
                f"{batch} environments, got shape {values.shape}; pass actions=callable that "
                "maps the policy's action to that form"
            )
        return values.reshape(batch, -1)
