"""Audits of a fleet's episodes: every log replayed through the gate (``adp.replay``, the
same Rust code as ``adp-cli replay``), gathered into one table with totals per task.

Two engines, the same rows:

- :func:`audit_files`: one machine, a thread pool (the replay releases the GIL);
- :func:`audit`: a Ray cluster, through Ray Data (``ray.data.read_binary_files``), so
  that ``paths`` may be local folders or object-store URIs (``s3://bucket/fleet/``,
  ``gs://…``) that the cluster can read. Needs ``pip install "adp-py[ray]"``.

Each episode's row holds ``path``, ``task`` (the log's ``task`` metadata entry, else the
folder holding the file), ``outcome`` (``success``, ``mismatch``, ``damaged`` or
``failed``), ``windows``, ``pruned``, ``gamma``, ``flops_saved``, the audit's verdict and
first divergence, how the file ended (``ending``, ``damage``) and ``error`` for a file
that could not be replayed: the fields of ``adp-cli replay --report``. A damaged or
unreadable file is a row, never an exception.

>>> import adp.fleet
>>> result = adp.fleet.audit_files(["examples/pick_place.mcap"])  # doctest: +SKIP
>>> result.total["gamma"]  # doctest: +SKIP
0.4375
"""

from __future__ import annotations

import contextlib
import importlib
import operator
import os
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Optional, Union

from adp._adp import episode_columns, failed_report, replay, task_totals
from adp._errors import AdpError, InputTypeError, InvalidValueError, LogError

__all__ = ["EPISODE_COLUMNS", "FleetAudit", "audit", "audit_files", "replay_episode"]

#: The columns of an episode's row, in order (``adp-cli replay --report``'s row fields,
#: as the Rust library declares them).
EPISODE_COLUMNS: tuple[str, ...] = tuple(name for name, _ in episode_columns())
_KINDS: dict[str, str] = dict(episode_columns())

#: ``adp.replay``'s keywords that a fleet audit passes on to every episode.
ReplayOptions = Mapping[str, Any]


def _needs(module: str, extra: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(
            f'{module} is needed for this ({e}); install it with pip install "adp-py[{extra}]"'
        ) from e


def replay_episode(
    source: Any, path: str, options: Optional[ReplayOptions] = None
) -> dict[str, Any]:
    """One episode's row: ``adp.replay(source, label=path, **options).report``'s row
    fields, or, when the file cannot be replayed, a row with outcome ``failed`` and the
    reason in ``error`` (as ``adp-cli replay`` reports it for one of several files)."""
    label = _printable(path)
    try:
        report = replay(source, label=label, **dict(options or {})).report
    except AdpError as e:
        reason = str(e)
        prefix = f"{label}: "
        report = failed_report(
            label, reason[len(prefix) :] if reason.startswith(prefix) else reason
        )
    row = {k: report[k] for k in EPISODE_COLUMNS}
    row["path"] = path
    return row


def _printable(path: str) -> str:
    """``path`` as valid Unicode: a name that is not UTF-8 (carried by ``os.fsdecode``
    as lone surrogates) with its bytes as ``\\xNN`` escapes, for the reports made in
    Rust; rows keep the path as ``os.fsdecode`` gives it."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")


def _failed_row(path: str, error: str) -> dict[str, Any]:
    row = dict(failed_report(_printable(path), error))
    row = {k: row[k] for k in EPISODE_COLUMNS}
    row["path"] = path
    return row


def _row(i: int, row: Any) -> dict[str, Any]:
    """Row ``i`` of :meth:`FleetAudit.of`, its columns in order."""
    if not isinstance(row, Mapping):
        raise InputTypeError(f"rows: row {i} is a {type(row).__name__}, not a mapping")
    missing = [k for k in EPISODE_COLUMNS if k not in row]
    if missing:
        raise InvalidValueError(
            f"rows: row {i} lacks {', '.join(map(repr, missing[:5]))}"
            f"{' and more' if len(missing) > 5 else ''} (the columns are "
            "adp.fleet.EPISODE_COLUMNS)"
        )
    return {k: row[k] for k in EPISODE_COLUMNS}


@dataclass(frozen=True)
class FleetAudit:
    """A fleet's audit: one row per episode (sorted by path), totals per task (sorted by
    task, episodes with no task last) and over all episodes."""

    episodes: list[dict[str, Any]]
    tasks: list[dict[str, Any]]
    total: dict[str, Any]
    text: str = ""
    options: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def of(
        cls, rows: Iterable[Mapping[str, Any]], options: Optional[ReplayOptions] = None
    ) -> FleetAudit:
        """The audit of episode rows (in any order): mappings holding every column of
        :data:`EPISODE_COLUMNS` (``adp.InputTypeError`` / ``adp.InvalidValueError``
        naming ``rows`` otherwise)."""
        episodes = sorted((_row(i, r) for i, r in enumerate(rows)), key=lambda r: str(r["path"]))
        totals = task_totals([{**r, "path": _printable(str(r["path"]))} for r in episodes])
        return cls(
            episodes,
            list(totals["tasks"]),
            dict(totals["all"]),
            str(totals["table"]),
            dict(options or {}),
        )

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows of the episodes that could not be replayed."""
        return [r for r in self.episodes if r["outcome"] == "failed"]

    @property
    def damaged(self) -> list[dict[str, Any]]:
        """The rows of damaged episodes (what was intact was replayed)."""
        return [r for r in self.episodes if r["ending"] == "damaged"]

    @property
    def mismatched(self) -> list[dict[str, Any]]:
        """The rows of the episodes whose audit found a mismatch."""
        return [r for r in self.episodes if r["audit"] == "mismatch"]

    def to_arrow(self) -> Any:
        """The episodes as a ``pyarrow.Table`` (columns :data:`EPISODE_COLUMNS`)."""
        pa = _needs("pyarrow", "arrow")

        types = {"int": pa.int64(), "float": pa.float64(), "str": pa.string()}
        schema = pa.schema([(c, types[_KINDS[c]]) for c in EPISODE_COLUMNS])
        return pa.Table.from_pylist(self.episodes, schema=schema)

    def tasks_to_arrow(self) -> Any:
        """The totals per task, then a row ``task = None`` for all tasks, as a
        ``pyarrow.Table``."""
        pa = _needs("pyarrow", "arrow")
        return pa.Table.from_pylist([*self.tasks, self.total])

    def table(self) -> str:
        """The totals per task as text, as ``adp-cli replay`` prints them after its
        per-file table."""
        return self.text


PathsLike = Union[
    str,
    bytes,
    "os.PathLike[str]",
    "os.PathLike[bytes]",
    Iterable[Union[str, bytes, "os.PathLike[str]", "os.PathLike[bytes]"]],
]

#: The most ``jobs`` an audit accepts, and the threads it starts per core at most (as
#: ``adp-cli replay --jobs``).
MAX_JOBS = 4096
JOBS_PER_CORE = 4


def _one_path(p: Any) -> str:
    """A path as ``str``: a ``bytes`` path (or a ``PathLike`` giving bytes) decoded as
    ``os.fsdecode`` does, as the names a walk finds are."""
    if not isinstance(p, (str, bytes, os.PathLike)):
        raise InputTypeError(
            f"paths: expected a path (str, bytes or os.PathLike) or a list of them, "
            f"got a {type(p).__name__} in the list"
        )
    try:
        path = os.fspath(p)
    except TypeError as e:  # a __fspath__ that returns neither str nor bytes
        raise InputTypeError(f"paths: {e}") from e
    return os.fsdecode(path)


def _path_list(paths: PathsLike) -> list[str]:
    if isinstance(paths, (str, bytes, os.PathLike)):
        return [_one_path(paths)]
    if isinstance(paths, (bytearray, memoryview)) or not isinstance(paths, Iterable):
        raise InputTypeError(
            f"paths: expected a path (str, bytes or os.PathLike) or a list of them, "
            f"got {type(paths).__name__}"
        )
    return [_one_path(p) for p in paths]


def _extensions(file_extensions: Any, name: str = "file_extensions") -> tuple[str, ...]:
    """``file_extensions`` as a tuple of names: a ``str`` is one extension (``"mcap"``),
    never its characters."""
    if isinstance(file_extensions, str):
        file_extensions = (file_extensions,)
    if not isinstance(file_extensions, Iterable) or isinstance(file_extensions, (bytes, bytearray)):
        raise InputTypeError(
            f"{name}: expected an extension such as 'mcap' or a list of them, "
            f"got {type(file_extensions).__name__}"
        )
    out = tuple(file_extensions)
    for e in out:
        if not isinstance(e, str):
            raise InputTypeError(
                f"{name}: expected extensions as str such as 'mcap', got a "
                f"{type(e).__name__} in the list"
            )
    # ".mcap" (pathlib's suffix) means "mcap"; an audit that can match no file is refused.
    out = tuple(e.lstrip(".") for e in out)
    if not out or not all(out):
        raise InvalidValueError(
            f"{name}: expected extensions such as 'mcap' or '.mcap', got {list(file_extensions)!r}"[
                :300
            ]
        )
    return out


def _threads(jobs: Any, files: int) -> int:
    """The worker threads of an audit: ``jobs`` (an int in 1..=:data:`MAX_JOBS`, not a
    bool; ``None`` for one per core), at most one per file and :data:`JOBS_PER_CORE` per
    core, as ``adp-cli replay --jobs`` counts them."""
    cores = max(1, os.cpu_count() or 1)
    if jobs is None:
        asked = cores
    else:
        wrong = InputTypeError(f"jobs: expected an integer, got {type(jobs).__name__}")
        numpy_bool = type(jobs).__module__ == "numpy" and type(jobs).__name__ in ("bool", "bool_")
        if isinstance(jobs, bool) or numpy_bool or not hasattr(type(jobs), "__index__"):
            raise wrong
        try:
            asked = operator.index(jobs)
        except TypeError:
            raise wrong from None
        if not 1 <= asked <= MAX_JOBS:
            shown = str(asked) if abs(asked) < 10**20 else "a larger integer"
            raise InvalidValueError(f"jobs: must be in 1..={MAX_JOBS}, got {shown}")
    return max(1, min(asked, JOBS_PER_CORE * cores, files))


def _check_options(options: ReplayOptions) -> None:
    """Raises the error ``adp.replay`` would raise for ``options`` (a bad ``preset``,
    ``omega=-1``, an unknown keyword), once, before any file is read. ``adp.replay``
    checks its keywords before it reads its source, so replaying no bytes reaches the
    read (``LogError``: nothing to replay) exactly when every keyword is valid. The
    config's warnings are left to the episodes' replays."""
    import warnings

    if "label" in options:
        raise InputTypeError("label: each episode is labelled by its path; not an option here")
    with warnings.catch_warnings(), contextlib.suppress(LogError):
        warnings.simplefilter("ignore")
        replay(b"", **dict(options))


def _expand_local(
    paths: list[str], extensions: Sequence[str]
) -> tuple[list[str], list[dict[str, Any]]]:
    """The files to replay under ``paths`` (sorted), and a failed row for each thing the
    walk could not read: a folder it cannot list, an entry it cannot tell the kind of (a
    link loop), a matching name that is not a regular file (a named pipe, device, socket
    or dangling link: skipped, never opened), a link back to a folder above it (a loop:
    not followed). Links to folders are followed, each folder walked once. A file
    reached by several paths (named and inside a walked folder, a link or a hard link to
    it) is replayed once, under the first path that reaches it (in the order of
    ``paths``, each folder walked in name order, depth first).

    The walk is iterative (an explicit stack, depth first, folders in name order): a
    tree of any depth is walked without Python's recursion limit."""
    files: list[str] = []
    failed: list[dict[str, Any]] = []
    walked: set[tuple[int, int]] = set()
    seen: set[tuple[int, int]] = set()

    def matches(name: str) -> bool:
        return any(name.endswith("." + e) for e in extensions)

    def add(path: str, st: Optional[os.stat_result]) -> None:
        if st is not None:
            key = (st.st_dev, st.st_ino)
            if key in seen:
                return  # the same file under another path: audited once
            seen.add(key)
        files.append(path)

    def stat(path: str) -> Optional[os.stat_result]:
        try:
            return os.stat(path)
        except (OSError, ValueError):
            return None  # its replay says why it cannot be read

    def walk(top: str) -> None:
        # (folder, the folders above it): popped depth first, subfolders pushed in
        # reverse name order so they are walked in name order.
        stack: list[tuple[str, frozenset[tuple[int, int]]]] = [(top, frozenset())]
        while stack:
            folder, above = stack.pop()
            try:
                st = os.stat(folder)
                key = (st.st_dev, st.st_ino)
                if key in above:
                    failed.append(
                        _failed_row(
                            folder, "a link back to a folder above it (a loop): not followed"
                        )
                    )
                    continue
                if key in walked:
                    continue  # reached through another link: its files are listed once
                walked.add(key)
                with os.scandir(folder) as it:
                    entries = sorted(it, key=lambda e: e.name)
            except OSError as e:
                failed.append(_failed_row(folder, f"cannot list the folder: {_os_error(e)}"))
                continue
            inner = above | {key}
            subfolders: list[str] = []
            for entry in entries:
                path = os.path.join(folder, entry.name)
                try:
                    is_dir = entry.is_dir()
                    is_file = not is_dir and entry.is_file()
                except OSError as e:
                    failed.append(_failed_row(path, f"cannot tell what it is: {_os_error(e)}"))
                    continue
                if is_dir:
                    subfolders.append(path)
                elif matches(entry.name):
                    if is_file:
                        add(path, stat(path))
                    else:
                        failed.append(
                            _failed_row(
                                path,
                                "not a regular file (a named pipe, device, socket or "
                                "dangling link): skipped",
                            )
                        )
            stack.extend((p, inner) for p in reversed(subfolders))

    for p in paths:
        if os.path.isdir(p):
            walk(p)
        else:
            add(p, stat(p))
    return sorted(files), failed


def _os_error(e: OSError) -> str:
    return f"{e.strerror or e} (errno {e.errno})" if e.errno is not None else str(e)


def audit_files(
    paths: PathsLike,
    *,
    jobs: Optional[int] = None,
    file_extensions: Union[str, Iterable[str]] = ("mcap",),
    **options: Any,
) -> FleetAudit:
    """Audits local files on this machine: ``paths`` are files or folders (``str``,
    ``bytes`` or ``os.PathLike``, or a list of them; searched for ``*.mcap``, or the
    ``file_extensions`` given: a ``str`` is one extension), replayed ``jobs`` at a time
    (an int in 1..=4096; default one per core; at most one thread per file and 4 per
    core are started) with ``adp.replay``'s keywords ``options`` (``preset``,
    ``config``, ``mode``, ``actions_topic``, ...).

    The options are checked once, before any file: a bad one raises the error
    ``adp.replay`` raises (``adp.ConfigError`` for ``preset="nope"``,
    ``adp.InvalidValueError`` for ``omega=-1``), not a failed row per file. Wrong kinds
    of ``paths``, ``jobs`` or ``file_extensions`` are ``adp.InputTypeError``, a
    ``jobs`` out of range ``adp.InvalidValueError``, each naming the argument.

    The walk loses nothing silently: a folder it cannot list, an entry whose kind it
    cannot tell, and a matching name that is not a regular file (a named pipe is never
    opened) each give a row with outcome ``failed`` and the reason in ``error``. Links to
    folders are followed, each folder once (a link back to a folder above it is a failed
    row, not a loop); a tree of any depth is walked; names that are not UTF-8 are
    carried as ``os.fsdecode`` gives them. Each file is audited once, by device and
    inode: a file reached by several paths (named and inside a folder, a symbolic or
    hard link to it) is one row, under the first path that reaches it, so no episode
    is counted twice in the totals."""
    path_list = _path_list(paths)
    extensions = _extensions(file_extensions)
    _threads(jobs, 1)  # jobs checked before the walk
    _check_options(options)
    files, failed = _expand_local(path_list, extensions)
    with ThreadPoolExecutor(max_workers=_threads(jobs, len(files))) as pool:
        rows = list(pool.map(lambda p: replay_episode(p, p, options), files))
    return FleetAudit.of(rows + failed, options)


class _ReplayBatch:
    """The Ray Data map over a batch of ``read_binary_files`` rows (``bytes``, ``path``):
    each becomes its episode's row, as one JSON text column (rows of one schema whatever
    the values, so that the blocks concatenate)."""

    def __init__(self, options: ReplayOptions) -> None:
        self.options = dict(options)

    def __call__(self, batch: dict[str, Any]) -> dict[str, Any]:
        import json

        out = []
        for data, path in zip(batch["bytes"], batch["path"]):
            row = replay_episode(bytes(data), str(path), self.options)
            out.append(json.dumps(row))
        return {"row": out}


def audit(
    paths: PathsLike,
    *,
    file_extensions: Optional[Union[str, Iterable[str]]] = ("mcap",),
    filesystem: Any = None,
    concurrency: Optional[int] = None,
    ray_remote_args: Optional[Mapping[str, Any]] = None,
    batch_size: int = 16,
    **options: Any,
) -> FleetAudit:
    """Audits a fleet's episodes on Ray: ``paths`` are files, folders or URIs that
    ``ray.data.read_binary_files`` reads (a local folder, ``s3://bucket/prefix/``; a
    ``pyarrow.fs`` ``filesystem`` for credentials or endpoints), each episode replayed on
    a worker with ``adp.replay``'s keywords ``options``. Uses the running Ray cluster
    (``ray.init()`` first to choose one; otherwise Ray starts a local one).

    A worker holds one episode's bytes at a time per task; the driver receives one small
    row per episode. A ``config`` given as a path must be readable on every worker: pass
    a dict to ship it with the job."""
    ray = _needs("ray", "ray")
    _check_options(options)
    data = ray.data.read_binary_files(
        _path_list(paths),
        include_paths=True,
        file_extensions=list(_extensions(file_extensions)) if file_extensions else None,
        filesystem=filesystem,
        ray_remote_args=dict(ray_remote_args or {}),
    )
    mapped = data.map_batches(
        _ReplayBatch(options),
        batch_size=batch_size,
        batch_format="numpy",
        concurrency=concurrency,
    )
    import json

    rows = [json.loads(r["row"]) for r in mapped.take_all()]
    return FleetAudit.of(rows, options)
