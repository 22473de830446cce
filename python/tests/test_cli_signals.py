"""The wheel's ``adp-cli`` command (``adp._cli:main``, what the console command runs)
ends on SIGINT, SIGTERM and SIGHUP as the cargo binary does: every temporary output file
removed, the outputs it would have replaced left as they were, the process ended by the
signal."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pick_place.mcap"


def temporaries(folder: Path) -> list[str]:
    return sorted(n for n in os.listdir(folder) if n.startswith(".") and n.endswith(".tmp"))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=str)
def test_a_signal_leaves_no_temporary_file(tmp_path: Path, sig: signal.Signals) -> None:
    log = tmp_path / "in.mcap"
    shutil.copy(EXAMPLE, log)
    out = tmp_path / "out.mcap"
    kept = tmp_path / "report.jsonl"
    kept.write_bytes(b"earlier\n")
    # The figure goes to a named pipe nobody reads: the run blocks opening it, with the
    # temporary files of --write and --report already made.
    fifo = tmp_path / "plot.svg"
    os.mkfifo(fifo)
    argv = ["adp-cli", "replay", str(log), "--write", str(out)]
    argv += ["--report", str(kept), "--plot", str(fifo)]
    code = f"import sys, adp._cli; adp._cli.main({argv!r})"
    with subprocess.Popen(
        [sys.executable, "-c", code],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    ) as proc:
        # Polled, not timed: a run that ends first fails here; one that never makes the
        # files is left to the harness's timeout.
        while len(temporaries(tmp_path)) < 2:
            assert proc.poll() is None, (
                f"the run ended first: {proc.stderr and proc.stderr.read()!r}"
            )
            time.sleep(0.002)
        proc.send_signal(sig)
        status = proc.wait(timeout=60)
    assert status == -sig, status
    assert temporaries(tmp_path) == []
    assert not out.exists(), "no half copy"
    assert kept.read_bytes() == b"earlier\n"


def test_a_panic_ends_the_command_as_it_ends_the_binary(tmp_path: Path, adp_cli: Path) -> None:
    # Whatever the Rust code does when stderr is full (it should not panic), the wheel's
    # command exits as the cargo binary does, not with a Python traceback and 1.
    missing = str(tmp_path / "nosuch.mcap")
    codes = []
    for command in [
        [str(adp_cli), "replay", missing],
        [
            sys.executable,
            "-c",
            f"import adp._cli; adp._cli.main({['adp-cli', 'replay', missing]!r})",
        ],
    ]:
        with open("/dev/full", "w") as full:
            codes.append(subprocess.run(command, stderr=full, check=False).returncode)
    assert codes[1] == codes[0], codes
    assert codes[0] in (2, 101), codes  # 2 once stderr errors are not panics
