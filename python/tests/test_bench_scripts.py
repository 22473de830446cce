"""The timing scripts of this issue run (small sizes), so that they cannot rot: the
observed-gate bench (its three paths checked to decide alike inside the script), and
the GPU script's refusal where no CUDA GPU exists (its run on the tests' shapes is in
openvla_oft/test_bench.py, which needs upstream's code)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, check=False, cwd=ROOT, env=env
    )


def test_observed_bench(tmp_path: Path) -> None:
    out = run("python/bench/observed.py", "--quick", "--json", str(tmp_path / "o.json"))
    assert out.returncode == 0, out.stderr
    result = json.loads((tmp_path / "o.json").read_text())
    paths = ["close_window(poses)", "observe × ω + close_window()", "NumPy"]
    assert list(result["median_ns"]) == paths
    assert result["ratio_to_one_call"]["close_window(poses)"] == 1.0
    assert all(t > 0 for t in result["median_ns"].values())
    for name in paths:
        assert name in out.stdout


def test_gpu_script_refuses_without_a_gpu() -> None:
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("a CUDA GPU is here: the script would run")
    env = dict(os.environ, CUDA_VISIBLE_DEVICES="")
    out = run("python/bench/gpu.py", env=env)
    assert out.returncode == 2
    assert out.stdout == ""
    assert "no CUDA GPU here" in out.stderr
    assert "--device cpu --tiny" in out.stderr
    assert "Traceback" not in out.stderr
