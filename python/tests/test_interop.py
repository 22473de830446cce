"""Logs written by independent tools replay through `adp-cli replay`: ROS 2 logs written
by `mcap-ros2-support` (`Float32MultiArray` / `Float64MultiArray` chunks,
`geometry_msgs/msg/PoseStamped` poses, CDR) and JSON logs written by the `mcap` library
(the project's `adp.ActionChunk` schema, `foxglove.PoseInFrame` poses), each checked
decision by decision against `adp.Gate` fed the same numbers."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import adp


def trajectory(windows: int = 24, omega: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Chunks (windows × ω × 7) and positions (1 + windows·ω × 3) of an arm that alternates
    fast and slow phases."""
    rng = np.random.default_rng(17)
    speed = np.repeat(np.array([0.02, 0.02, 0.002, 0.002, 0.015, 0.003]), windows // 6 + 1)
    chunks = rng.normal(size=(windows, omega, 7)) * 0.2
    chunks[:, :, :3] *= speed[:windows, None, None]
    chunks[:, :, 6] = 1.0
    positions = np.concatenate(
        [np.array([[0.4, 0.0, 0.3]]), 0.4 + np.cumsum(chunks[:, :, :3].reshape(-1, 3), 0)]
    )
    return chunks, positions


def expected(preset: str, chunks: np.ndarray, positions: np.ndarray) -> list[adp.Decision]:
    gate = adp.Gate(preset)
    omega = chunks.shape[1]
    out = []
    if preset == "paper":
        for c in chunks:
            out.append(gate.step(c))
        return out
    gate.observe(positions[0])
    for w in range(len(chunks)):
        for p in positions[w * omega + 1 : (w + 1) * omega + 1]:
            gate.observe(p)
        out.append(gate.close_window())
    return out


def replay(adp_cli: Path, path: Path, *args: str) -> list[dict[str, Any]]:
    out = subprocess.run(
        [str(adp_cli), "replay", str(path), "--json", *args],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return [json.loads(line) for line in out.stdout.splitlines()]


def check(got: list[dict[str, Any]], want: list[adp.Decision], exact: bool) -> None:
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert (g["window"], g["state"], g["reason"]) == (w.window, w.state, w.reason)
        assert w.delta is not None
        if exact:
            assert g["delta"] == w.delta
        else:
            assert g["delta"] == pytest.approx(w.delta, rel=1e-6)


@pytest.mark.parametrize("scalar", ["float32", "float64"])
def test_ros2_logs_written_by_mcap_ros2_support(
    tmp_path: Path, adp_cli: Path, scalar: str, episodes: Any
) -> None:
    pytest.importorskip("mcap_ros2.writer")
    chunks, positions = trajectory()
    if scalar == "float32":
        chunks = chunks.astype(np.float32).astype(np.float64)
    path = episodes.write_ros2(tmp_path / f"ros2-{scalar}.mcap", chunks, positions, scalar=scalar)
    check(replay(adp_cli, path), expected("official", chunks, positions), exact=True)
    check(
        replay(adp_cli, path, "--preset", "paper"),
        expected("paper", chunks, positions),
        exact=False,
    )


def test_json_logs_written_by_the_mcap_library(
    tmp_path: Path, adp_cli: Path, episodes: Any
) -> None:
    pytest.importorskip("mcap.writer")
    chunks, positions = trajectory()
    path = episodes.write_json(tmp_path / "json.mcap", chunks, positions)
    check(replay(adp_cli, path), expected("official", chunks, positions), exact=True)
