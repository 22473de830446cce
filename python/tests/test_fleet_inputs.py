"""adp.fleet.audit_files' own arguments and what it counts: a tree of any depth is walked,
bytes paths are paths, ``jobs`` is checked as ``adp-cli replay --jobs`` checks it and
capped as it is, a file reached by several paths is one episode, bad replay options
are one exception before any file, and the totals table escapes control characters as
the CLI's does (the rows keep them exactly)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import adp
import adp.fleet

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pick_place.mcap"


class BadPath(os.PathLike[str]):
    """A PathLike whose __fspath__ gives neither str nor bytes."""

    def __fspath__(self) -> Any:
        return 5

    def __repr__(self) -> str:
        return "BadPath()"


def names(audit: adp.fleet.FleetAudit, root: Path) -> list[str]:
    return [os.path.relpath(str(r["path"]), root) for r in audit.episodes]


def test_a_tree_deeper_than_the_recursion_limit_is_walked(tmp_path: Path) -> None:
    # One folder per level, more levels than Python's frames (the path stays under
    # PATH_MAX: two bytes a level).
    depth = sys.getrecursionlimit() + 200
    assert 2 * depth < 4000
    fleet = tmp_path / "fleet"
    levels = [str(fleet)]
    for _ in range(depth):  # one level at a time (pathlib's mkdir(parents=True) recurses)
        levels.append(os.path.join(levels[-1], "a"))
    try:
        for level in levels:
            os.mkdir(level)
        deep = Path(levels[-1])
        shutil.copy(EXAMPLE, deep / "bottom.mcap")
        shutil.copy(EXAMPLE, fleet / "top.mcap")
        (deep / "up").symlink_to(fleet)  # a loop, found at the bottom
        audit = adp.fleet.audit_files(fleet, jobs=2)
        got = dict(zip(names(audit, fleet), audit.episodes))
        assert got["top.mcap"]["outcome"] == "success"
        below = os.path.relpath(deep, fleet)
        assert got[os.path.join(below, "bottom.mcap")]["outcome"] == "success"
        assert "loop" in str(got[os.path.join(below, "up")]["error"])
        assert len(got) == 3
    finally:
        # Removed here, bottom up: pytest's own clean-up (shutil.rmtree) recurses per
        # level and would fail on this tree in a later session.
        for level in reversed(levels):
            if os.path.isdir(level):
                for name in os.listdir(level):
                    if not os.path.isdir(os.path.join(level, name)) or os.path.islink(
                        os.path.join(level, name)
                    ):
                        os.unlink(os.path.join(level, name))
                os.rmdir(level)


def test_folders_are_walked_depth_first_in_name_order(tmp_path: Path) -> None:
    # A folder reached by two links is listed under the first that the walk meets:
    # depth first, names in order (b/ before c, b/inner before c).
    fleet = tmp_path / "fleet"
    shared = tmp_path / "shared"
    shared.mkdir()
    shutil.copy(EXAMPLE, shared / "e.mcap")
    (fleet / "b" / "a").mkdir(parents=True)
    (fleet / "b" / "z").symlink_to(shared)
    (fleet / "b" / "a" / "inner").symlink_to(shared)
    (fleet / "c").symlink_to(shared)
    audit = adp.fleet.audit_files(fleet)
    assert names(audit, fleet) == ["b/a/inner/e.mcap"]


def test_bytes_paths_are_paths(tmp_path: Path) -> None:
    folder = tmp_path / "day1"
    folder.mkdir()
    shutil.copy(EXAMPLE, folder / "a.mcap")
    shutil.copy(EXAMPLE, folder / os.fsdecode(b"caf\xe9.mcap"))
    one = adp.fleet.audit_files([os.fsencode(folder / "a.mcap")])
    assert [r["outcome"] for r in one.episodes] == ["success"]
    assert one.episodes[0]["path"] == str(folder / "a.mcap")
    walked = adp.fleet.audit_files(os.fsencode(folder))
    assert sorted(str(r["path"]) for r in walked.episodes) == sorted(
        str(folder / n) for n in ["a.mcap", os.fsdecode(b"caf\xe9.mcap")]
    )
    assert {r["outcome"] for r in walked.episodes} == {"success"}
    named = adp.fleet.audit_files([os.fsencode(folder) + b"/caf\xe9.mcap"])
    assert named.episodes[0]["path"] == str(folder / os.fsdecode(b"caf\xe9.mcap"))
    assert named.episodes[0]["outcome"] == "success"


@pytest.mark.parametrize(
    "paths",
    [None, [None], 5, [1], [b"x", 2.5], bytearray(b"x"), [object()], [BadPath()]],
    ids=repr,
)
def test_paths_of_the_wrong_kind_are_input_type_errors(paths: Any) -> None:
    with pytest.raises(adp.InputTypeError, match="paths"):
        adp.fleet.audit_files(paths)


@pytest.mark.parametrize(
    ("jobs", "kind"),
    [
        ("3", adp.InputTypeError),
        (2.5, adp.InputTypeError),
        (True, adp.InputTypeError),
        (False, adp.InputTypeError),
        (b"2", adp.InputTypeError),
        (np.True_, adp.InputTypeError),
        (0, adp.InvalidValueError),
        (-1, adp.InvalidValueError),
        (4097, adp.InvalidValueError),
        (10**30, adp.InvalidValueError),
        (10**5000, adp.InvalidValueError),
    ],
    ids=lambda v: "10**5000" if type(v) is int and v > 10**100 else repr(v),
)
def test_jobs_out_of_kind_or_range_are_refused(tmp_path: Path, jobs: Any, kind: type) -> None:
    shutil.copy(EXAMPLE, tmp_path / "a.mcap")
    with pytest.raises(kind, match="jobs"):
        adp.fleet.audit_files(tmp_path, jobs=jobs)


def test_jobs_are_capped_by_files_and_cores(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    for i in range(12):
        shutil.copy(EXAMPLE, tmp_path / f"e{i:02d}.mcap")
    started: list[int] = []
    real = adp.fleet.ThreadPoolExecutor

    def pool(max_workers: int) -> Any:
        started.append(max_workers)
        return real(max_workers=max_workers)

    monkeypatch.setattr(adp.fleet, "ThreadPoolExecutor", pool)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    for jobs, threads in [(None, 2), (1, 1), (3, 3), (4096, 8), (np.int64(5), 5)]:
        started.clear()
        audit = adp.fleet.audit_files(tmp_path, jobs=jobs)
        assert started == [threads], jobs
        assert len(audit.episodes) == 12
    started.clear()
    adp.fleet.audit_files([tmp_path / "e00.mcap", tmp_path / "e01.mcap"], jobs=4096)
    assert started == [2]  # one per file


def test_a_file_reached_by_several_paths_is_one_episode(tmp_path: Path) -> None:
    g = tmp_path / "g"
    g.mkdir()
    shutil.copy(EXAMPLE, g / "x.mcap")
    (g / "y.mcap").symlink_to("x.mcap")
    os.link(g / "x.mcap", g / "z.mcap")
    once = adp.fleet.audit_files([g / "x.mcap"])
    for paths, kept in [
        ([g, g / "x.mcap", g], "x.mcap"),
        ([g / "z.mcap", g], "z.mcap"),  # the first path that reaches it
        ([g / "y.mcap", g / "y.mcap"], "y.mcap"),
    ]:
        audit = adp.fleet.audit_files(paths)
        assert names(audit, g) == [kept], paths
        assert audit.total["episodes"] == 1
        assert audit.total["windows"] == once.total["windows"]
    # Two copies are two episodes.
    shutil.copy(EXAMPLE, g / "copy.mcap")
    assert adp.fleet.audit_files(g).total["episodes"] == 2


@pytest.mark.parametrize(
    "options",
    [{"omega": -1}, {"omega": 0}, {"preset": "nope"}, {"mode": 3}, {"ratio": "x"}],
    ids=repr,
)
def test_bad_replay_options_are_one_error_before_any_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, options: dict[str, Any]
) -> None:
    for i in range(3):
        shutil.copy(EXAMPLE, tmp_path / f"e{i}.mcap")
    with pytest.raises(adp.AdpError) as expected:
        adp.replay(EXAMPLE, **options)
    replayed: list[str] = []
    real = adp.fleet.replay_episode
    monkeypatch.setattr(adp.fleet, "replay_episode", lambda *a: replayed.append(a[1]) or real(*a))
    with pytest.raises(type(expected.value)) as got:
        adp.fleet.audit_files(tmp_path, **options)
    assert str(got.value) == str(expected.value)
    assert replayed == []
    with pytest.raises(TypeError, match="presett"):
        adp.fleet.audit_files(tmp_path, presett="paper")
    with pytest.raises(adp.InputTypeError, match="label"):
        adp.fleet.audit_files(tmp_path, label="x")  # each row is labelled by its path
    assert replayed == []
    assert len(adp.fleet.audit_files(tmp_path, preset="paper").episodes) == 3


def test_one_extension_may_be_given_as_a_str(tmp_path: Path) -> None:
    shutil.copy(EXAMPLE, tmp_path / "x.mcap")
    (tmp_path / "notes.p").write_text("hello")
    (tmp_path / "a.m").write_text("hello")
    audit = adp.fleet.audit_files(tmp_path, file_extensions="mcap")
    assert names(audit, tmp_path) == ["x.mcap"]
    assert audit.failed == []
    for bad in [[1], 5, b"mcap", ["mcap", None]]:
        with pytest.raises(adp.InputTypeError, match="file_extensions"):
            adp.fleet.audit_files(tmp_path, file_extensions=bad)
    # pathlib's spelling, with its dot, is the same extension; one that can match
    # nothing is refused rather than an audit of no file.
    assert names(adp.fleet.audit_files(tmp_path, file_extensions=".mcap"), tmp_path) == ["x.mcap"]
    for empty in ["", [], ["."]]:
        with pytest.raises(adp.InvalidValueError, match="file_extensions"):
            adp.fleet.audit_files(tmp_path, file_extensions=empty)


HOSTILE = "pick\x1b[2J\x1b]0;T\x07\r\nMISMATCH\u202e"


def test_the_totals_table_escapes_control_characters_as_the_cli(
    tmp_path: Path, adp_cli: Path
) -> None:
    task = tmp_path / "t\x1b]0;pwned\x07\nx"
    task.mkdir()
    shutil.copy(EXAMPLE, task / "e\n1.mcap")
    shutil.copy(EXAMPLE, task / "e2.mcap")
    audit = adp.fleet.audit_files(task)
    text = audit.table()
    assert all(c not in text for c in "\x1b\x07\r"), repr(text)
    assert "t\\x1b]0;pwned\\x07\\nx" in text
    assert len(text.splitlines()) == 3  # header, the task, all tasks
    # The rows and totals keep the names exactly.
    assert {r["task"] for r in audit.episodes} == {task.name}
    assert [t["task"] for t in audit.tasks] == [task.name]
    # The same table as adp-cli replay prints after its files.
    out = subprocess.run(
        [str(adp_cli), "replay", *(str(task / n) for n in ["e\n1.mcap", "e2.mcap"])],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.endswith(text), (out.stdout, text)


def test_task_totals_and_reprs_escape_what_a_log_names() -> None:
    row = {**adp.replay(EXAMPLE).report, "task": HOSTILE}
    totals = adp._adp.task_totals([row])
    assert all(c not in totals["table"] for c in "\x1b\x07\r\u202e"), totals["table"]
    assert "pick\\x1b[2J\\x1b]0;T\\x07\\r\\nMISMATCH\\u{202e}" in totals["table"]
    assert totals["tasks"][0]["task"] == HOSTILE
    shown = repr(adp.replay(EXAMPLE, label=HOSTILE))
    assert all(c not in shown for c in "\x1b\x07\r\n\u202e"), shown
    assert adp.replay(EXAMPLE, label=HOSTILE).report["path"] == HOSTILE


def test_rows_that_cannot_be_totalled_are_adp_errors() -> None:
    row = adp.replay(EXAMPLE).report
    for rows, kind, match in [
        ([{**row, "windows": 2**63, "pruned": 0}] * 2, adp.InvalidValueError, "sum past"),
        ([{**row, "windows": 2**64}], adp.InvalidValueError, "row 0"),
        ([{**row, "windows": 3, "pruned": 4}], adp.InvalidValueError, "more than its windows"),
    ]:
        with pytest.raises(kind, match=match) as e:
            adp._adp.task_totals(rows)
        assert str(e.value).startswith("episodes: "), e.value
    for bad, kind in [([{}], adp.InvalidValueError), ([5], adp.InputTypeError)]:
        with pytest.raises(kind, match="rows: row 0"):
            adp.fleet.FleetAudit.of(bad)
    # Sums up to 2**64 - 1 are fine.
    big = adp._adp.task_totals([{**row, "windows": 2**63, "pruned": 0}, row])
    assert big["all"]["windows"] == 2**63 + row["windows"]
