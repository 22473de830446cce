"""adp.EpisodeLogger: files in the project's MCAP format, read back by the `mcap` Python
library and by `adp-cli replay` (whose audit compares the logged decisions with its own
replay of the episode)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import adp


def episode(path: Path, preset: str = "official", windows: int = 7) -> list[adp.Decision]:
    """A closed-loop episode: per window a chunk, the poses after each action, the
    gate's decision; observed mode (the official preset's source)."""
    gate = adp.Gate(preset)
    rng = np.random.default_rng(3)
    decisions = []
    with adp.EpisodeLogger(
        path, gate=gate, metadata={"task": "pick up the cube", "seed": 3}
    ) as log:
        position = np.array([0.4, 0.0, 0.2])
        log.pose(position, [0.0, 0.0, 0.0, 1.0])
        gate.observe(position)
        for w in range(windows):
            chunk = rng.normal(size=(8, 7)) * (0.005 if w % 3 == 1 else 0.02)
            assert log.chunk(chunk) == w + 1
            for action in chunk:
                position = position + action[:3]
                log.pose(position, [0.0, 0.0, 0.0, 1.0])
                gate.observe(position)
            decision = gate.close_window() if preset != "paper" else gate.step(chunk)
            log.decision(decision)
            decisions.append(decision)
    return decisions


def test_read_back_with_the_mcap_library(tmp_path: Path) -> None:
    reader_mod = pytest.importorskip("mcap.reader")
    path = tmp_path / "episode.mcap"
    decisions = episode(path)
    with path.open("rb") as f:
        reader = reader_mod.make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {"adp.ActionChunk", "adp.EndEffectorPose", "adp.GateDecision"}
        assert all(s.encoding == "jsonschema" for s in schemas.values())
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"/adp/actions", "/adp/ee_pose", "/adp/decision"}
        assert all(c.message_encoding == "json" for c in topics.values())
        by_topic: dict[str, list[dict[str, Any]]] = {t: [] for t in topics}
        times = []
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic[channel.topic].append(json.loads(message.data))
            times.append(message.log_time)
        metadata: dict[str, dict[str, str]] = {}
        for m in reader.iter_metadata():  # several `adp` records merge, later keys winning
            metadata.setdefault(m.name, {}).update(m.metadata)
    assert times == sorted(times)
    assert len(set(times)) == len(times)  # automatic times strictly increase
    chunks, poses, logged = (
        by_topic["/adp/actions"],
        by_topic["/adp/ee_pose"],
        by_topic["/adp/decision"],
    )
    assert [c["index"] for c in chunks] == list(range(1, 8))
    assert all(c["omega"] == 8 and len(c["actions"]) == 8 for c in chunks)
    assert len(poses) == 1 + 7 * 8
    assert [p["step"] for p in poses] == list(range(57))
    assert poses[0]["pose"]["position"] == {"x": 0.4, "y": 0.0, "z": 0.2}
    assert [d["window"] for d in logged] == [d.window for d in decisions]
    assert [d["state"] for d in logged] == [d.state for d in decisions]
    assert [d["reason"] for d in logged] == [d.reason for d in decisions]
    assert [d["delta"] for d in logged] == [d.delta for d in decisions]
    assert metadata["adp"]["task"] == "pick up the cube"
    assert metadata["adp"]["seed"] == "3"
    assert metadata["adp"]["omega"] == "8"
    assert metadata["adp"]["format_version"] == "1"
    assert json.loads(metadata["adp"]["config"]) == adp.Gate("official").config


def test_round_trip_through_adp_cli_replay(tmp_path: Path, adp_cli: Path) -> None:
    path = tmp_path / "episode.mcap"
    decisions = episode(path)
    out = subprocess.run(
        [str(adp_cli), "replay", str(path), "--preset", "official", "--json"],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "NO_COLOR": "1"},
    )
    assert out.returncode == 0, out.stderr  # 0: the audit agreed with every logged decision
    replayed = [json.loads(line) for line in out.stdout.splitlines() if line.strip()]
    assert [r["window"] for r in replayed] == [d.window for d in decisions]
    assert [r["state"] for r in replayed] == [d.state for d in decisions]
    assert [r["reason"] for r in replayed] == [d.reason for d in decisions]
    assert [r["delta"] for r in replayed] == [d.delta for d in decisions]
    assert [r["streak"] for r in replayed] == [d.streak for d in decisions]


def test_a_wrong_logged_decision_fails_the_audit(tmp_path: Path, adp_cli: Path) -> None:
    path = tmp_path / "tampered.mcap"
    gate = adp.Gate("official")
    with adp.EpisodeLogger(path) as log:
        log.pose([0.0, 0.0, 0.0])
        gate.observe([0.0, 0.0, 0.0])
        for w in range(4):
            log.chunk(np.zeros((8, 7)))
            for s in range(8):
                p = [0.01 * (w * 8 + s + 1), 0.0, 0.0]
                log.pose(p)
                gate.observe(p)
            d = gate.close_window()
            flipped = "full" if d.pruned else "pruned"
            log.decision(
                adp.Decision(d.window, flipped, d.reason, d.delta, d.thresholds, d.raw, d.streak)
            )
    out = subprocess.run(
        [str(adp_cli), "replay", str(path)], capture_output=True, text=True, check=False
    )
    assert out.returncode == 1, (out.stdout, out.stderr)


def test_explicit_times_numbers_and_flush(tmp_path: Path) -> None:
    reader_mod = pytest.importorskip("mcap.reader")
    path = tmp_path / "explicit.mcap"
    log = adp.EpisodeLogger(path, compression="zstd")
    assert log.pose([0.0, 0.0, 0.0], time_ns=10) == 0
    assert log.chunk(np.zeros((4, 7), np.float32), time_ns=20, index=5) == 5
    assert log.chunk(np.full((4, 7), np.nan), time_ns=30) == 6
    assert log.pose([1.0, 2.0, 3.0], time_ns=40, step=9) == 9
    log.decision(adp.Gate("paper").step(np.zeros((4, 7))), time_ns=50)
    log.metadata({"note": "flushed"})
    log.flush()
    assert path.stat().st_size > 0
    assert not log.closed
    log.close()
    log.close()  # twice is fine
    assert log.closed
    assert "closed=True" in repr(log)
    with pytest.raises(adp.LogError, match="the logger is closed"):
        log.pose([0.0, 0.0, 0.0])
    with path.open("rb") as f:
        messages = [
            (c.topic, m.log_time, json.loads(m.data))
            for _, c, m in reader_mod.make_reader(f).iter_messages()
        ]
    assert [t for _, t, _ in messages] == [10, 20, 30, 40, 50]
    assert messages[2][2]["actions"][0] == [None] * 7  # non-finite values as null
    assert messages[3][2]["step"] == 9


def test_logger_errors(tmp_path: Path) -> None:
    with pytest.raises(adp.LogError, match="cannot open"):
        adp.EpisodeLogger(tmp_path / "missing" / "x.mcap")
    with pytest.raises(adp.InvalidValueError, match="compression: expected 'lz4'"):
        adp.EpisodeLogger(tmp_path / "x.mcap", compression="gzip")  # type: ignore[arg-type]
    with adp.EpisodeLogger(tmp_path / "y.mcap") as log:
        with pytest.raises(adp.ShapeError, match=r"actions: expected an array of shape \(ω, 7\)"):
            log.chunk(np.zeros((8, 6)))
        with pytest.raises(adp.ShapeError, match="position: expected 3 numbers"):
            log.pose([0.0])
        with pytest.raises(adp.InvalidValueError, match="chunk numbers start at 1"):
            log.chunk(np.zeros((8, 7)), index=0)
