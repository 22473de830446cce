"""`adp.replay` against `adp-cli replay`: the same decisions (every field), the same
report (`--report`), the same outcome, on the bundled episode and on generated JSON and
ROS 2 logs, damaged ones included; sources as paths, bytes and file objects."""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import adp


def cli(
    adp_cli: Path, tmp_path: Path, path: Path, *args: str
) -> tuple[int, list[dict[str, Any]], dict[str, Any]]:
    """`adp-cli replay PATH --json --report R`: exit code, decisions, report."""
    report = tmp_path / f"{path.name}.report.jsonl"
    out = subprocess.run(
        [str(adp_cli), "replay", str(path), "--json", "--report", str(report), *args],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode in (0, 1, 3), out.stderr
    lines = [json.loads(line) for line in out.stdout.splitlines()]
    (row,) = [json.loads(line) for line in report.read_text().splitlines()]
    return out.returncode, lines, row


def same_number(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return bool(a == b)


def check_same(r: adp.Replay, code: int, lines: list[dict[str, Any]], row: dict[str, Any]) -> None:
    assert r.exit_code == code
    assert r.report == row
    assert len(r.decisions) == len(lines) == len(r)
    for d, t, line in zip(r.decisions, r.log_times, lines):
        want = dict(line)
        assert t == want.pop("log_time")
        got = d.to_dict()
        assert got.pop("pruned") == (want["state"] == "pruned")
        assert got == want
    table = r.to_numpy()
    assert list(table["window"]) == [line["window"] for line in lines]
    assert list(table["log_time"]) == [line["log_time"] for line in lines]
    assert list(table["state"]) == [line["state"] for line in lines]
    assert list(table["pruned"]) == [line["state"] == "pruned" for line in lines]
    assert list(table["reason"]) == [line["reason"] for line in lines]
    for got, line in zip(table["delta"], lines):
        want_delta = line["delta"]
        assert same_number(float(got), float("nan") if want_delta is None else want_delta)
    for key in lines[0]["thresholds"] if lines else ():
        for got, line in zip(table[key], lines):
            v = line["thresholds"][key]
            assert same_number(float(got), float("nan") if v is None else v)
    assert list(table["raw"]) == [line["raw"] or "" for line in lines]
    assert list(table["streak"]) == [line["streak"] for line in lines]


def test_bundled_episode_as_the_cli(repo: Path, adp_cli: Path, tmp_path: Path) -> None:
    path = repo / "examples" / "pick_place.mcap"
    code, lines, row = cli(adp_cli, tmp_path, path)
    r = adp.replay(path)
    check_same(r, code, lines, row)
    assert r.outcome == "success"
    assert r.report["ending"] == "intact"
    assert r.report["damage"] is None
    # Paths, bytes, bytearrays, memoryviews and file objects read the same.
    data = path.read_bytes()
    for source in (str(path), data, bytearray(data), memoryview(data), io.BytesIO(data)):
        other = adp.replay(source, label=str(path))
        assert other.decisions == r.decisions
        assert other.report == r.report
    with path.open("rb") as f:
        assert adp.replay(f).report == r.report
    # Keywords are the CLI's flags.
    code, lines, row = cli(adp_cli, tmp_path, path, "--preset", "paper", "--mode", "commanded")
    check_same(adp.replay(path, preset="paper", mode="commanded"), code, lines, row)
    code, lines, row = cli(adp_cli, tmp_path, path, "--no-audit", "--ratio", "0.5")
    check_same(adp.replay(path, no_audit=True, ratio=0.5), code, lines, row)


def test_bundled_episode_change_detector(repo: Path) -> None:
    # A change detector, not evidence: the counts today's gate gives on the bundled
    # example, and the decisions the same gate logged into it when it was generated
    # (the audit). They change when the gate or the example does; the decisions are
    # checked against SPEC by `test_bundled_episode_by_hand_from_its_poses`.
    r = adp.replay(repo / "examples" / "pick_place.mcap")
    assert r.report["audit"] == "agrees"
    assert r.report["windows"] == 32
    assert r.report["pruned"] == 14
    assert r.report["gamma"] == pytest.approx(14 / 32)


def by_hand(path: Path) -> list[dict[str, Any]]:
    """The `official` preset's decisions for a log, written out from SPEC §1–4 with the
    `mcap` library and plain Python: windows cut at the chunk messages, net δ, the extrema
    rule (τ = 3, reference ties and history), no cold start, a reset after 3 pruned."""
    from mcap.reader import make_reader

    chunks: list[int] = []
    poses: list[tuple[int, list[float]]] = []
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.topic == "/adp/actions":
                chunks.append(message.log_time)
            elif channel.topic == "/adp/ee_pose":
                p = json.loads(message.data)["pose"]["position"]
                poses.append((message.log_time, [p["x"], p["y"], p["z"]]))
    omega = 8
    # §1: window i runs from the last pose at or before chunk i to the last pose before
    # chunk i + 1; the last window closes once it holds a pose after each action.
    deltas = []
    for i, start_time in enumerate(chunks):
        first = max(k for k, (t, _) in enumerate(poses) if t <= start_time)
        if i + 1 < len(chunks):
            last = max(k for k, (t, _) in enumerate(poses) if t < chunks[i + 1])
        elif len(poses) - 1 - first >= omega:
            last = len(poses) - 1
        else:
            break
        # §2, net: ‖p_last − p_first‖, as the reference's numpy computes it.
        a, b = poses[first][1], poses[last][1]
        dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        deltas.append(math.sqrt((dx * dx + dy * dy) + dz * dz))
    # §3–4: each closed window decides the next one.
    out = []
    streak = 0
    for i, delta in enumerate(deltas):
        prev = deltas[max(0, i - 2) : i]
        if i + 1 < 3:  # the reference needs max(3, τ) deltas
            raw, reason, hi, lo = None, "insufficient_history", None, None
        else:
            hi, lo = max(prev), min(prev)
            if delta >= hi:
                raw, reason = "pruned", "above"
            elif delta < lo:
                raw, reason = "full", "below"
            else:
                raw, reason = "pruned", "middle_prune"
        state = raw or "full"
        if state == "pruned" and streak == 3:
            state, reason = "full", "streak_reset"
        streak = streak + 1 if state == "pruned" else 0
        out.append(
            {
                "window": i + 2,
                "state": state,
                "reason": reason,
                "delta": delta,
                "max": hi,
                "min": lo,
                "streak": streak,
            }
        )
    return out


def test_bundled_episode_by_hand_from_its_poses(repo: Path) -> None:
    # The gate's decisions on the bundled example against SPEC §1–4 written out in the
    # test: every window, its δ, the rule's thresholds, the reason and the streak.
    path = repo / "examples" / "pick_place.mcap"
    want = by_hand(path)
    got = adp.replay(path).decisions
    assert len(got) == len(want) == 32
    for d, w in zip(got, want):
        assert (d.window, d.state, d.reason, d.streak) == (
            w["window"],
            w["state"],
            w["reason"],
            w["streak"],
        ), w
        assert d.delta == pytest.approx(w["delta"], rel=1e-12, abs=0.0)
        for key in ("max", "min"):
            v = getattr(d, key)
            assert (v is None) == (w[key] is None), (key, d, w)
            if v is not None:
                assert v == pytest.approx(w[key], rel=1e-12, abs=0.0)
    # The episode exercises every reason of the rule and the reset (so that a gate
    # that always answered one way could not agree).
    assert {w["reason"] for w in want} == {
        "insufficient_history",
        "above",
        "below",
        "middle_prune",
        "streak_reset",
    }


@pytest.mark.parametrize("kind", ["json", "ros2"])
@pytest.mark.parametrize("damage", [None, 0.02, 0.6, 0.97])
def test_generated_logs_as_the_cli(
    episodes: Any, adp_cli: Path, tmp_path: Path, kind: str, damage: Any
) -> None:
    pytest.importorskip("mcap_ros2.writer" if kind == "ros2" else "mcap.writer")
    make = episodes.json_log if kind == "json" else episodes.ros2_log
    path = make(tmp_path / f"{kind}.mcap", seed=3)
    if damage is not None:
        path = episodes.cut(path, tmp_path / f"{kind}-cut.mcap", damage)
    if damage == 0.02:
        # Cut inside its first chunk, nothing intact to replay: a damaged file, so the
        # CLI says where the data ended and exits 3; adp.replay raises the same reason.
        out = subprocess.run(
            [str(adp_cli), "replay", str(path)], capture_output=True, text=True, check=False
        )
        assert out.returncode == 3
        with pytest.raises(adp.LogError) as e:
            adp.replay(path)
        assert out.stderr.strip() == f"error: {e.value}"
        assert "data ended at byte" in str(e.value)
        return
    code, lines, row = cli(adp_cli, tmp_path, path)
    r = adp.replay(path)
    check_same(r, code, lines, row)
    check_same(adp.replay(path.read_bytes(), label=str(path)), code, lines, row)
    if damage == 0.6:
        assert r.outcome == "damaged"
        assert r.exit_code == 3
        assert r.report["ending"] == "damaged"
        assert "data ended at byte" in r.report["damage"]
        assert 0 < r.report["windows"] < 25


def test_audit_mismatch_as_the_cli(episodes: Any, adp_cli: Path, tmp_path: Path) -> None:
    pytest.importorskip("mcap.writer")
    chunks, positions = episodes.trajectory(5)
    gate = adp.Gate("official")
    gate.observe(positions[0])
    logged = []
    for w in range(len(chunks)):
        for p in positions[w * 8 + 1 : (w + 1) * 8 + 1]:
            gate.observe(p)
        logged.append(gate.close_window().to_dict())
    flipped = logged[6]["window"]
    logged[6]["state"] = "full" if logged[6]["state"] == "pruned" else "pruned"
    path = episodes.json_log(tmp_path / "mismatch.mcap", 5, decisions=logged[:-1])
    code, lines, row = cli(adp_cli, tmp_path, path)
    r = adp.replay(path)
    check_same(r, code, lines, row)
    assert r.outcome == "mismatch"
    assert r.exit_code == 1
    assert r.report["audit"] == "mismatch"
    assert r.report["first_divergence"] == flipped
    assert r.report["first_divergence_what"].startswith("state")
    assert r.report["mismatch_list"][0]["window"] == flipped


def test_bad_input_raises_what_the_cli_refuses(
    episodes: Any, adp_cli: Path, tmp_path: Path, repo: Path
) -> None:
    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("not a log\n")
    out = subprocess.run(
        [str(adp_cli), "replay", str(not_mcap)], capture_output=True, text=True, check=False
    )
    assert out.returncode == 2
    with pytest.raises(adp.LogError) as e:
        adp.replay(not_mcap)
    assert str(not_mcap) in str(e.value)
    # The CLI's reason, word for word ("Error: {reason}").
    assert out.stderr.strip() == f"Error: {e.value}"
    with pytest.raises(adp.LogError):
        adp.replay(tmp_path / "absent.mcap")
    path = repo / "examples" / "pick_place.mcap"
    with pytest.raises(adp.ConfigError):
        adp.replay(path, preset="nope")
    with pytest.raises(adp.InvalidValueError):
        adp.replay(path, mode="sideways")  # type: ignore[arg-type]
    with pytest.raises(adp.InvalidValueError):
        adp.replay(path, tolerance=-1.0)
    with pytest.raises(adp.InvalidValueError):
        adp.replay(path, field="velocity=x")
    with pytest.raises(adp.InputTypeError):
        adp.replay(12345)
    with pytest.raises(adp.LogError, match="binary mode"):
        adp.replay(io.StringIO("text"))


def test_config_dict_and_fields(repo: Path, tmp_path: Path, adp_cli: Path) -> None:
    path = repo / "examples" / "pick_place.mcap"
    config = tmp_path / "gate.toml"
    config.write_text('preset = "official"\nreset_limit = 2\n')
    code, lines, row = cli(adp_cli, tmp_path, path, "--config", str(config))
    from_path = adp.replay(path, config=config)
    check_same(from_path, code, lines, row)
    from_dict = adp.replay(path, config={"preset": "official", "reset_limit": 2})
    assert from_dict.decisions == from_path.decisions
    explicit = adp.replay(
        path,
        actions_topic="/adp/actions",
        pose_topic="/adp/ee_pose",
        field={"pose": "pose.position"},
    )
    assert explicit.decisions == adp.replay(path).decisions
    # The names are used: a topic or field that is not the log's is an error saying so.
    with pytest.raises(adp.LogError, match="no pose decoded"):
        adp.replay(path, pose_topic="/adp/nope")
    with pytest.raises(adp.LogError, match=r"no pose decoded.*pose\.nope"):
        adp.replay(path, field={"pose": "pose.nope"})
    with pytest.raises(adp.LogError, match="action chunks on /adp/ee_pose"):
        adp.replay(path, actions_topic="/adp/ee_pose")


def test_config_notes_are_warnings(repo: Path, tmp_path: Path, adp_cli: Path) -> None:
    # The reference's JSON with a key its code never reads: the CLI prints a note on
    # stderr; adp.replay raises it as an adp.ConfigWarning, and replays the same.
    path = repo / "examples" / "pick_place.mcap"
    reference = {"decision_method": "adjacent", "L_eff": 0.15, "qk_keep_ratio": 0.5}
    config = tmp_path / "prune_v2_config.json"
    config.write_text(json.dumps(reference))
    out = subprocess.run(
        [str(adp_cli), "replay", str(path), "--json", "--config", str(config)],
        capture_output=True,
        text=True,
        check=False,
    )
    notes = [line for line in out.stderr.splitlines() if line.startswith("warning: config: ")]
    assert notes == ["warning: config: L_eff: accepted; the reference never uses it (no effect)"]
    assert issubclass(adp.ConfigWarning, UserWarning)
    assert not issubclass(adp.ConfigWarning, adp.AdpError)
    for given in (config, reference):
        with pytest.warns(adp.ConfigWarning) as caught:
            r = adp.replay(path, config=given)
        assert [str(w.message) for w in caught] == [n[len("warning: ") :] for n in notes]
        assert all(w.filename == __file__ for w in caught), "attributed to the caller"
        assert [d.to_dict()["delta"] for d in r.decisions] == [
            json.loads(line)["delta"] for line in out.stdout.splitlines()
        ]
        assert r.report["ratio"] == 0.5
    # Where warnings are errors (as in this suite), the note stops the replay.
    with pytest.raises(adp.ConfigWarning, match="L_eff"):
        adp.replay(path, config=reference)


def test_streams_that_cannot_seek(repo: Path) -> None:
    data = (repo / "examples" / "pick_place.mcap").read_bytes()

    class Pipe(io.RawIOBase):
        def __init__(self) -> None:
            self.inner = io.BytesIO(data)

        def readable(self) -> bool:
            return True

        def readinto(self, b: Any) -> int:
            chunk = self.inner.read(min(len(b), 1000))
            b[: len(chunk)] = chunk
            return len(chunk)

    r = adp.replay(Pipe(), label="pipe")
    assert r.decisions == adp.replay(data).decisions
    assert r.report["path"] == "pipe"


def test_to_arrow(repo: Path) -> None:
    r = adp.replay(repo / "examples" / "pick_place.mcap")
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pyarrow"):
            r.to_arrow()
        return
    table = r.to_arrow()
    numpy = r.to_numpy()
    assert table.column_names == list(numpy)
    assert table.num_rows == len(r)
    for name in ("window", "log_time", "state", "reason", "streak", "pruned"):
        assert table.column(name).to_pylist() == list(numpy[name].tolist())
    deltas = table.column("delta").to_pylist()
    assert [d is None for d in deltas] == list(np.isnan(numpy["delta"]))
    assert table.column("raw").null_count == int(np.sum(numpy["raw"] == ""))


def test_ctrl_c_interrupts_a_replay(repo: Path) -> None:
    # A replay from a stream, interrupted by SIGINT: KeyboardInterrupt comes out of
    # adp.replay at once, not after the log is read. Counted in reads, not seconds: the
    # stream sends the signal from its 200th read of 64 bytes (of about 760 for the log),
    # and the replay must read no more.
    script = """
import io, os, signal, sys
import adp

data = open(sys.argv[1], "rb").read()
SIGNAL_AT = 200

class Stream(io.RawIOBase):
    reads = 0
    def __init__(self):
        self.inner = io.BytesIO(data)
    def readable(self):
        return True
    def readinto(self, b):
        Stream.reads += 1
        if Stream.reads == SIGNAL_AT:
            os.kill(os.getpid(), signal.SIGINT)
        chunk = self.inner.read(min(len(b), 64))
        b[: len(chunk)] = chunk
        return len(chunk)

assert len(data) > 2 * 64 * SIGNAL_AT
try:
    adp.replay(Stream(), label="stream")
except KeyboardInterrupt:
    print("interrupted after", Stream.reads, "reads")
    sys.exit(0)
print("not interrupted:", Stream.reads, "reads")
sys.exit(1)
"""
    out = subprocess.run(
        [sys.executable, "-c", script, str(repo / "examples" / "pick_place.mcap")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert (out.returncode, out.stdout) == (0, "interrupted after 200 reads\n"), out.stderr
