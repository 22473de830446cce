"""adp.fleet.audit_files' folder walk loses nothing silently and never hangs: a folder
it cannot list, an entry it cannot tell the kind of and a matching name that is not a
regular file are failed rows; links to folders are followed once, loops detected; names
that are not UTF-8 are carried as ``os.fsdecode`` gives them. Run as root, so the
failures are made without permissions: a path longer than ``PATH_MAX``
(``ENAMETOOLONG``), a link to itself (``ELOOP``), a named pipe."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import adp.fleet

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pick_place.mcap"


def rows(folder: Path) -> dict[str, dict[str, object]]:
    audit = adp.fleet.audit_files(folder, jobs=2)
    return {os.path.relpath(str(r["path"]), folder): r for r in audit.episodes}


def test_a_folder_too_deep_to_list_is_a_failed_row(tmp_path: Path) -> None:
    fleet = tmp_path / "fleet"
    (fleet / "day1").mkdir(parents=True)
    shutil.copy(EXAMPLE, fleet / "day1" / "a.mcap")
    # Folders nested past PATH_MAX (4096 bytes): made one relative step at a time, the
    # walk's absolute path to the deepest ones fails with ENAMETOOLONG.
    cwd = os.getcwd()
    try:
        os.chdir(fleet)
        for _ in range(24):
            os.mkdir("d" * 200)
            os.chdir("d" * 200)
        shutil.copy(EXAMPLE, "deep.mcap")
    finally:
        os.chdir(cwd)
    got = rows(fleet)
    assert got["day1/a.mcap"]["outcome"] == "success"
    failed = [r for p, r in got.items() if p.startswith("ddd")]
    assert len(failed) == 1, got.keys()
    assert failed[0]["outcome"] == "failed"
    assert "cannot list the folder" in str(failed[0]["error"])
    assert "errno 36" in str(failed[0]["error"])


def test_links_pipes_and_names_that_are_not_utf8(tmp_path: Path) -> None:
    fleet, other = tmp_path / "fleet", tmp_path / "other" / "day2"
    (fleet / "day1").mkdir(parents=True)
    other.mkdir(parents=True)
    shutil.copy(EXAMPLE, fleet / "day1" / "a.mcap")
    shutil.copy(EXAMPLE, other / "b.mcap")
    latin1 = os.fsdecode(b"caf\xe9.mcap")  # not UTF-8: a lone surrogate once decoded
    shutil.copy(EXAMPLE, fleet / "day1" / latin1)
    (fleet / "linked").symlink_to(other)  # a day folder elsewhere: followed
    (fleet / "again").symlink_to(other)  # a second link to it: its files once
    (fleet / "day1" / "up").symlink_to("..")  # a loop
    (fleet / "self.mcap").symlink_to("self.mcap")  # ELOOP
    (fleet / "gone.mcap").symlink_to("nowhere")  # dangling
    os.mkfifo(fleet / "pipe.mcap")  # never opened
    got = rows(fleet)
    assert got["day1/a.mcap"]["outcome"] == "success"
    assert got[f"day1/{latin1}"]["outcome"] == "success"
    linked = [p for p in got if p.endswith("b.mcap")]
    assert len(linked) == 1
    assert got[linked[0]]["outcome"] == "success"
    assert "loop" in str(got["day1/up"]["error"])
    assert "errno 40" in str(got["self.mcap"]["error"])
    for name in ["pipe.mcap", "gone.mcap"]:
        assert got[name]["outcome"] == "failed"
        assert "not a regular file" in str(got[name]["error"]), name
    assert len(got) == 7, sorted(got)
    # The totals table is made in Rust from valid Unicode; the rows keep the names.
    audit = adp.fleet.audit_files(fleet)
    assert audit.total["failed"] == 4
    assert any("\udce9" in str(r["path"]) for r in audit.episodes)
