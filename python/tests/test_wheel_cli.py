"""The wheel's `adp-cli` command, installed into a fresh virtual environment, against the
cargo-built binary: the same stdout, stderr and exit code."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import sysconfig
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
    # (This one's site-packages, and the folders its own .pth files add: an environment
    # layered over another one keeps its packages there.)
    outer = [sysconfig.get_path("purelib")]
    outer += [p for p in sys.path if p.endswith("site-packages") and p not in outer]
    Path(site, "outer.pth").write_text("".join(p + "\n" for p in outer))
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


# Windows of the long log below: its `--json` output (one line a window, about 250 bytes)
# is many times what a pipe holds (64 KiB by default, at most 1 MiB).
LONG_WINDOWS = 40_000


@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A poses-only log of `LONG_WINDOWS` windows at `--omega 1`."""
    path = tmp_path_factory.mktemp("long") / "long.mcap"
    with adp.EpisodeLogger(path) as log:
        for i in range(LONG_WINDOWS + 1):
            log.pose([1e-3 * (i % 7), 0.0, 0.0])
    return path


def long_replay(wheel_cli: Path, log: Path, repo: Path) -> subprocess.Popen[bytes]:
    """`adp-cli replay LOG --json --omega 1` with stdout and stderr to pipes."""
    return subprocess.Popen(
        [str(wheel_cli), "replay", str(log), "--json", "--omega", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=repo,
    )


def test_output_through_a_pipe_that_closes(wheel_cli: Path, long_log: Path, repo: Path) -> None:
    # `adp-cli replay … | head -1`: the reader goes away after a line while adp-cli still
    # has most of its output to write (far more than the pipe holds); adp-cli's own exit
    # status is 0, and nothing is said on stderr.
    with long_replay(wheel_cli, long_log, repo) as proc:
        assert proc.stdout is not None
        assert proc.stderr is not None
        line = proc.stdout.readline()
        proc.stdout.close()
        stderr = proc.stderr.read().decode()
        code = proc.wait()
    assert line.startswith(b"{"), line
    assert (code, stderr) == (0, "")


def test_ctrl_c_stops_a_replay(wheel_cli: Path, long_log: Path, repo: Path) -> None:
    # SIGINT ends the process at once, as it ends the cargo binary (default action: exit by
    # the signal), and not once the replay is done. Measured in output, not seconds: the
    # replay writes its decisions as it goes; its first block on stdout says the Rust code
    # runs; then the test stops reading and sends SIGINT. Unread, the process can write no
    # more than the pipe holds, so a process the signal ends leaves at most that behind
    # the first block, and one that runs on to the end writes a line for every window.
    with long_replay(wheel_cli, long_log, repo) as proc:
        assert proc.stdout is not None
        fd = proc.stdout.fileno()
        capacity = fcntl.fcntl(fd, fcntl.F_GETPIPE_SZ)
        first = os.read(fd, 1 << 20)
        assert first, "the replay wrote nothing"
        os.kill(proc.pid, signal.SIGINT)
        rest = proc.stdout.read()
        code = proc.wait()
    lines = (first + rest).count(b"\n")
    assert code == -signal.SIGINT
    assert len(rest) <= capacity, (
        f"{len(rest)} bytes after the signal ({lines} of {LONG_WINDOWS} windows' lines); "
        f"the pipe holds {capacity}"
    )
    assert lines < LONG_WINDOWS // 4


@pytest.mark.parametrize("closed", ["stdout", "stderr"])
def test_a_closed_stdout_or_stderr_still_runs_as_the_binary(
    wheel_cli: Path, repo: Path, tmp_path: Path, closed: str
) -> None:
    # `adp-cli … >&-` or `2>&-`: Python gives a closed descriptor's stream as None; the
    # command flushed it and died (exit 1, no report). It runs as the binary does.
    report = tmp_path / "r.jsonl"
    example = repo / "examples" / "pick_place.mcap"
    command = f'"{wheel_cli}" replay "{example}" --report "{report}"'
    redirect = ">&-" if closed == "stdout" else "2>&-"
    out = subprocess.run(["sh", "-c", f"{command} {redirect}"], capture_output=True, check=False)
    assert out.returncode == 0, out
    assert '"outcome":"success"' in report.read_text()
