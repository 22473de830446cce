"""python/bench/real_shapes.py and python/bench/gpu.py on the tests' tiny shapes with
upstream's code: the table comes out, the language model's sequence in every variant is
the length the cost model (SPEC §7) assumes for it, and the extrapolation to the real
depth is ``T + Σ_g (n_g/b_g − 1)·T_g``."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

import adp

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def bench(upstream: SimpleNamespace) -> SimpleNamespace:
    """The two scripts, imported from python/bench (they are not part of the wheel)."""
    sys.path.insert(0, str(BENCH))
    try:
        return SimpleNamespace(
            real_shapes=importlib.import_module("real_shapes"),
            gpu=importlib.import_module("gpu"),
        )
    finally:
        sys.path.remove(str(BENCH))


TINY = ["--tiny", "--repeats", "1", "--warmup", "0", "--threads", "1"]


def test_real_shapes_on_tiny_shapes(
    bench: SimpleNamespace, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.json"
    result = bench.real_shapes.main([*TINY, "--ratios", "0.3", "0.6", "--json", str(out)])
    printed = capsys.readouterr().out
    assert "| upstream |" in printed
    assert "| pruned ρ=0.6 |" in printed
    assert "query build, once per instruction" in printed
    assert "| 0.3 |" in printed  # the episode rows at the log's γ
    rows = {r["variant"]: r for r in result.rows}
    assert list(rows) == ["upstream", "attached, full", "pruned ρ=0.3", "pruned ρ=0.6"]
    # 2 images of 196 patches, BOS, proprio, 35 text, 56 action placeholders, stop.
    assert rows["upstream"]["sequence"] == rows["attached, full"]["sequence"] == 486
    for row in result.rows:
        assert row["sequence"] == row["flops_sequence"], row["variant"]
    assert rows["pruned ρ=0.3"]["sequence"] == 486 - 392 + adp.keep_count(0.3, 392)
    # The log's γ is the replay's.
    replayed = adp.replay(str(bench.real_shapes.EPISODE_LOG))
    assert result.gamma == pytest.approx(replayed.report["gamma"])
    saved = json.loads(out.read_text())
    assert saved["rows"][0]["variant"] == "upstream"
    assert saved["overhead"]["query_build_ms"] > 0


def test_extrapolation_to_the_real_depth(bench: SimpleNamespace) -> None:
    rs = bench.real_shapes
    groups = [
        rs.Group("LLM layer", [object()] * 2, 32),
        rs.Group("vision block", [object()] * 4, 24),
    ]
    # 3 of the 4 vision blocks ran (the forward stops at the second-to-last).
    sample = rs.Sample(
        total_ms=100.0,
        group_ms={"LLM layer": 40.0, "vision block": 30.0},
        fired={"LLM layer": 2, "vision block": 3},
        invocations={"LLM layer": 2, "vision block": 6},
        sequence=10,
    )
    assert rs.scale(groups[0], 2) == 16.0
    assert rs.scale(groups[1], 3) == 23 / 3
    assert rs.extrapolate(sample, groups) == pytest.approx(100 + 15 * 40 + (23 / 3 - 1) * 30)


def test_gpu_script_on_the_cpu(bench: SimpleNamespace, capsys: pytest.CaptureFixture[str]) -> None:
    args: list[Any] = ["--device", "cpu", *TINY, "--ratios", "0.5", "--vision-depth", "2"]
    assert bench.gpu.main(args) == 0
    printed = capsys.readouterr().out
    assert "| pruned ρ=0.5 |" in printed
    assert "s in all" in printed
