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

MULTI_ARRAY = """{base}MultiArrayLayout layout
{scalar}[] data
================================================================================
MSG: std_msgs/MultiArrayLayout
MultiArrayDimension[] dim
uint32 data_offset
================================================================================
MSG: std_msgs/MultiArrayDimension
string label
uint32 size
uint32 stride
"""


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
    writer_mod = pytest.importorskip("mcap_ros2.writer")
    chunks, positions = trajectory()
    if scalar == "float32":
        chunks = chunks.astype(np.float32).astype(np.float64)
    omega = chunks.shape[1]
    path = tmp_path / f"ros2-{scalar}.mcap"
    with path.open("wb") as f:
        w = writer_mod.Writer(f)
        name = "Float32MultiArray" if scalar == "float32" else "Float64MultiArray"
        array = w.register_msgdef(
            f"std_msgs/msg/{name}", MULTI_ARRAY.format(base="", scalar=scalar)
        )
        pose = w.register_msgdef("geometry_msgs/msg/PoseStamped", episodes.POSE_STAMPED)
        t = 1_000_000_000

        def write_pose(p: np.ndarray, t: int) -> None:
            w.write_message(
                "/ee_pose",
                pose,
                {
                    "header": {
                        "stamp": {"sec": t // 10**9, "nanosec": t % 10**9},
                        "frame_id": "world",
                    },
                    "pose": {
                        "position": {"x": p[0], "y": p[1], "z": p[2]},
                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    },
                },
                log_time=t,
            )

        write_pose(positions[0], t)
        for k, c in enumerate(chunks):
            t += 1_000_000
            w.write_message(
                "/policy/actions",
                array,
                {
                    "layout": {
                        "dim": [
                            {"label": "steps", "size": omega, "stride": omega * 7},
                            {"label": "action", "size": 7, "stride": 7},
                        ],
                        "data_offset": 0,
                    },
                    "data": c.reshape(-1).tolist(),
                },
                log_time=t,
            )
            for p in positions[k * omega + 1 : (k + 1) * omega + 1]:
                t += episodes.STEP_NS
                write_pose(p, t)
        w.finish()

    check(replay(adp_cli, path), expected("official", chunks, positions), exact=True)
    check(
        replay(adp_cli, path, "--preset", "paper"),
        expected("paper", chunks, positions),
        exact=False,
    )


def test_json_logs_written_by_the_mcap_library(
    tmp_path: Path, adp_cli: Path, episodes: Any
) -> None:
    writer_mod = pytest.importorskip("mcap.writer")
    chunks, positions = trajectory()
    omega = chunks.shape[1]
    path = tmp_path / "json.mcap"
    with path.open("wb") as f:
        w = writer_mod.Writer(f)
        w.start()
        chunk_schema = w.register_schema(
            name="adp.ActionChunk",
            encoding="jsonschema",
            data=json.dumps({"type": "object", "version": 1}).encode(),
        )
        pose_schema = w.register_schema(
            name="foxglove.PoseInFrame",
            encoding="jsonschema",
            data=json.dumps({"type": "object"}).encode(),
        )
        chunk_channel = w.register_channel("/actions", "json", chunk_schema)
        pose_channel = w.register_channel("/tcp", "json", pose_schema)
        t = 10**9

        def write_pose(p: np.ndarray, t: int) -> None:
            msg = {
                "timestamp": {"sec": t // 10**9, "nsec": t % 10**9},
                "frame_id": "world",
                "pose": {
                    "position": {"x": p[0], "y": p[1], "z": p[2]},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                },
            }
            w.add_message(pose_channel, t, json.dumps(msg).encode(), t)

        write_pose(positions[0], t)
        for k, c in enumerate(chunks):
            t += 1_000_000
            msg = {"index": k + 1, "omega": omega, "actions": c.tolist()}
            w.add_message(chunk_channel, t, json.dumps(msg).encode(), t)
            for p in positions[k * omega + 1 : (k + 1) * omega + 1]:
                t += episodes.STEP_NS
                write_pose(p, t)
        w.finish()

    check(replay(adp_cli, path), expected("official", chunks, positions), exact=True)
