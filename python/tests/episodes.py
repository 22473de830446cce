"""Episodes for the replay and fleet tests: JSON logs written by the `mcap` library
(the project's `adp.ActionChunk` schema, `foxglove.PoseInFrame` poses), ROS 2 logs written
by `mcap-ros2-support`, and damaged copies."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional

import numpy as np

STEP_NS = 50_000_000
# Small MCAP chunks, so that a cut file keeps most of its data.
CHUNK_BYTES = 4096

POSE_STAMPED = """std_msgs/Header header
geometry_msgs/Pose pose
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Pose
Point position
Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
"""


def multi_array(scalar: str = "float64") -> str:
    """The `ros2msg` definition of `std_msgs/msg/Float64MultiArray` (or of another
    scalar's: `float32`)."""
    return f"""MultiArrayLayout layout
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


FLOAT64_MULTI_ARRAY = multi_array("float64")


def trajectory(seed: int, windows: int = 24, omega: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Chunks (windows × ω × 7) and positions (1 + windows·ω × 3) of an arm whose speed
    changes from phase to phase at random."""
    rng = np.random.default_rng(seed)
    phases = rng.choice([0.002, 0.004, 0.015, 0.02], size=windows // 4 + 1)
    speed = np.repeat(phases, 4)[:windows]
    chunks = rng.normal(size=(windows, omega, 7)) * 0.2
    chunks[:, :, :3] *= speed[:, None, None]
    chunks[:, :, 6] = 1.0
    positions = np.concatenate(
        [np.array([[0.4, 0.0, 0.3]]), 0.4 + np.cumsum(chunks[:, :, :3].reshape(-1, 3), 0)]
    )
    return chunks, positions


def pose(p: np.ndarray) -> dict[str, Any]:
    """The `pose` of a `foxglove.PoseInFrame` or a `geometry_msgs/msg/PoseStamped` at
    position `p`, orientation the identity: the one pose every episode here writes."""
    return {
        "position": {"x": p[0], "y": p[1], "z": p[2]},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    }


def write_json(
    path: Path,
    chunks: np.ndarray,
    positions: np.ndarray,
    *,
    task: Optional[str] = None,
    decisions: Optional[list[dict[str, object]]] = None,
) -> Path:
    """A JSON-encoded MCAP log (`mcap` library) of `chunks` on `/actions`
    (`adp.ActionChunk`) and `positions` on `/tcp` (`foxglove.PoseInFrame`: the start, then
    one after each action), optionally run-time decisions (`adp.GateDecision` on
    `/adp/decision`, each before the chunk of its window) and a `task` metadata entry."""
    from mcap.writer import Writer

    omega = chunks.shape[1]
    with path.open("wb") as f:
        w = Writer(f, chunk_size=CHUNK_BYTES)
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
        decision_schema = w.register_schema(
            name="adp.GateDecision",
            encoding="jsonschema",
            data=json.dumps({"type": "object", "version": 1}).encode(),
        )
        chunk_channel = w.register_channel("/actions", "json", chunk_schema)
        pose_channel = w.register_channel("/tcp", "json", pose_schema)
        decision_channel = w.register_channel("/adp/decision", "json", decision_schema)
        if task is not None:
            w.add_metadata("adp", {"format_version": "1", "task": task})
        t = 10**9
        logged = {int(d["window"]): d for d in decisions or []}

        def write_pose(p: np.ndarray, t: int) -> None:
            stamp = {"sec": t // 10**9, "nsec": t % 10**9}
            msg = {"timestamp": stamp, "frame_id": "world", "pose": pose(p)}
            w.add_message(pose_channel, t, json.dumps(msg).encode(), t)

        write_pose(positions[0], t)
        for k, c in enumerate(chunks):
            if k + 1 in logged:
                t += 1
                msg = json.dumps(logged[k + 1]).encode()
                w.add_message(decision_channel, t, msg, t)
            t += 1_000_000
            msg = {"index": k + 1, "omega": omega, "actions": c.tolist()}
            w.add_message(chunk_channel, t, json.dumps(msg).encode(), t)
            for p in positions[k * omega + 1 : (k + 1) * omega + 1]:
                t += STEP_NS
                write_pose(p, t)
        w.finish()
    return path


def write_ros2(
    path: Path, chunks: np.ndarray, positions: np.ndarray, *, scalar: str = "float64"
) -> Path:
    """A ROS 2 log (`mcap-ros2-support`, CDR) of `chunks` as `Float64MultiArray` (or
    `Float32MultiArray`, `scalar="float32"`) on `/policy/actions` and `positions` as
    `geometry_msgs/msg/PoseStamped` on `/ee_pose`."""
    from mcap_ros2.writer import Writer

    omega = chunks.shape[1]
    name = "Float32MultiArray" if scalar == "float32" else "Float64MultiArray"
    with path.open("wb") as f:
        w = Writer(f, chunk_size=CHUNK_BYTES)
        array = w.register_msgdef(f"std_msgs/msg/{name}", multi_array(scalar))
        pose_stamped = w.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_STAMPED)
        t = 10**9

        def write_pose(p: np.ndarray, t: int) -> None:
            stamp = {"sec": t // 10**9, "nanosec": t % 10**9}
            msg = {"header": {"stamp": stamp, "frame_id": "world"}, "pose": pose(p)}
            w.write_message("/ee_pose", pose_stamped, msg, log_time=t)

        write_pose(positions[0], t)
        for k, c in enumerate(chunks):
            t += 1_000_000
            layout = {
                "dim": [
                    {"label": "steps", "size": omega, "stride": omega * 7},
                    {"label": "action", "size": 7, "stride": 7},
                ],
                "data_offset": 0,
            }
            w.write_message(
                "/policy/actions",
                array,
                {"layout": layout, "data": c.reshape(-1).tolist()},
                log_time=t,
            )
            for p in positions[k * omega + 1 : (k + 1) * omega + 1]:
                t += STEP_NS
                write_pose(p, t)
        w.finish()
    return path


def json_log(
    path: Path,
    seed: int,
    *,
    windows: int = 24,
    task: Optional[str] = None,
    decisions: Optional[list[dict[str, object]]] = None,
) -> Path:
    """A JSON log ([`write_json`]) of the trajectory of `seed`."""
    chunks, positions = trajectory(seed, windows)
    return write_json(path, chunks, positions, task=task, decisions=decisions)


def ros2_log(path: Path, seed: int, *, windows: int = 24) -> Path:
    """A ROS 2 log ([`write_ros2`]) of the trajectory of `seed`."""
    chunks, positions = trajectory(seed, windows)
    return write_ros2(path, chunks, positions)


def cut(src: Path, dst: Path, share: float) -> Path:
    """A copy of `src` cut after `share` of its bytes (a crash, a partial upload)."""
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * share)])
    return dst
