"""The example and the timing script run end to end (small shapes), so they cannot rot."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str) -> str:
    out = subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, check=False, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_closed_loop_example(tmp_path: Path, adp_cli: Path) -> None:
    pytest.importorskip("transformers")
    log = tmp_path / "loop.mcap"
    out = run("python/examples/closed_loop.py", "--quick", "--out", str(log))
    assert "success" in out
    assert "LLM forward, pruned" in out
    assert f"adp-cli replay {log} --preset official" in out
    assert log.stat().st_size > 0
    replay = subprocess.run(
        [str(adp_cli), "replay", str(log), "--preset", "official"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert replay.returncode == 0, replay.stdout + replay.stderr  # the audit agrees
    assert "all agree" in replay.stdout


def test_overhead_script(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    out = run("python/bench/overhead.py", "--quick", "--json", str(tmp_path / "o.json"))
    assert "adp.Gate.step" in out
    assert (tmp_path / "o.json").exists()


def test_exact_keys_script() -> None:
    pytest.importorskip("torch")
    out = run("python/bench/exact_keys.py", "--quick")
    assert "exact keys (per-head k_norm)" in out
