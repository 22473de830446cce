"""The wheel's `adp-cli` command, installed into a fresh virtual environment, against the
cargo-built binary: the same stdout, stderr and exit code."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import sysconfig
import time
from pathlib import Path
from typing import Any

import pytest

import adp


@pytest.fixture(scope="module")
def wheel_cli(repo: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`adp-cli` of the adp-py wheel in `dist/`, installed into a new virtual environment."""
    wheels = sorted((repo / "dist").glob("adp_py-*.whl"))
    if not wheels:
        pytest.skip("no adp-py wheel in dist/ (scripts/test-python builds it)")
    venv = tmp_path_factory.mktemp("wheel-venv") / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run(
        [
            str(python),
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--no-deps",
            "--no-index",
            "--find-links",
            str(repo / "dist"),
            "adp-py",
        ],
        check=True,
    )
    # Then the new environment sees this one's packages (numpy) after its own (its adp-py
    # first: written after the install, so that pip does not find this one's).
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    Path(site, "outer.pth").write_text(sysconfig.get_path("purelib") + "\n")
    where = subprocess.run(
        [str(python), "-c", "import adp; print(adp.__file__)"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert where.startswith(site), where
    exe = venv / "bin" / "adp-cli"
    assert exe.exists(), "the wheel installed no adp-cli command"
    return exe


def run(exe: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(exe), *args], capture_output=True, text=True, check=False, cwd=cwd)


def test_replay_as_the_cargo_binary(
    wheel_cli: Path, adp_cli: Path, repo: Path, tmp_path: Path, episodes: Any
) -> None:
    cases = [
        ["replay", "examples/pick_place.mcap"],
        ["replay", "examples/pick_place.mcap", "--json"],
        ["replay", "examples/pick_place.mcap", "--csv", "--preset", "paper"],
        ["replay", "examples/pick_place.mcap", "examples/pick_place.mcap", "--json"],
        ["inspect", "examples/pick_place.mcap"],
        ["replay", "no-such-file.mcap"],
        ["replay", "--preset", "nope", "examples/pick_place.mcap"],
        ["replay"],
        ["--help"],
        ["replay", "--help"],
    ]
    pytest.importorskip("mcap.writer")
    log = episodes.json_log(tmp_path / "episode.mcap", seed=1)
    cut = episodes.cut(log, tmp_path / "cut.mcap", 0.6)
    cases += [["replay", str(log)], ["replay", str(cut)], ["replay", str(cut), "--json"]]
    for args in cases:
        want = run(adp_cli, *args, cwd=repo)
        got = run(wheel_cli, *args, cwd=repo)
        assert (got.returncode, got.stdout, got.stderr) == (
            want.returncode,
            want.stdout,
            want.stderr,
        ), args
    assert run(wheel_cli, "replay", str(cut), cwd=repo).returncode == 3
    assert run(wheel_cli, "replay", "examples/pick_place.mcap", cwd=repo).stdout.startswith(
        "replay  examples/pick_place.mcap\n"
    )


def test_version(wheel_cli: Path, repo: Path) -> None:
    out = run(wheel_cli, "--version", cwd=repo)
    assert out.returncode == 0
    assert out.stdout == f"adp-cli {adp.__version__}\n"


def test_output_through_a_pipe_that_closes(wheel_cli: Path, repo: Path) -> None:
    # `adp-cli replay … | head -1`: the reader goes away; no error, no traceback.
    proc = subprocess.run(
        f"'{wheel_cli}' replay examples/pick_place.mcap --json | head -1",
        shell=True,
        capture_output=True,
        text=True,
        cwd=repo,
        check=False,
    )
    assert proc.returncode == 0
    assert proc.stdout.count("\n") == 1
    assert "Traceback" not in proc.stderr
    assert "Error" not in proc.stderr


def test_ctrl_c_stops_a_replay(wheel_cli: Path, repo: Path, tmp_path: Path) -> None:
    # A log long enough to take a while; SIGINT ends the process at once, as it ends the
    # cargo binary (default action: exit by the signal).
    big = tmp_path / "many"
    big.mkdir()
    src = repo / "examples" / "pick_place.mcap"
    files = []
    for i in range(400):
        f = big / f"ep{i}.mcap"
        f.write_bytes(src.read_bytes())
        files.append(str(f))
    proc = subprocess.Popen(
        [str(wheel_cli), "replay", "-j", "1", *(files * 10)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=repo,
    )
    time.sleep(0.5)
    if proc.poll() is not None:
        pytest.skip("the replay ended before the signal could be sent")
    os.kill(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=10) == -signal.SIGINT
