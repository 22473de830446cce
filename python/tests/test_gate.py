"""adp.Gate and adp.Decision against the Rust core (SPEC §1-4)."""

from __future__ import annotations

import copy
import json
import math
import pickle
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import adp

CHUNK = [[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 8

# The vector file's reason names -> the project's (SPEC §4). The file calls the EMA rule's
# first comparison `cold_start`; it is `δ_1 ≥ m_1`, an `above`.
REASONS = {
    "cold_start": "above",
    "above": "above",
    "below": "below",
    "insufficient_history": "insufficient_history",
    "streak_reset": "streak_reset",
}


def expected_reason(name: str, hold: bool) -> str:
    if name == "between":
        return "middle_hold" if hold else "middle_prune"
    return REASONS[name]


def state_name(bit: int) -> str:
    return {0: "full", 1: "pruned"}[bit]


def close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-12 * max(abs(b), 1e-3)


def test_every_reference_vector_through_from_config(gate_vectors: list[dict[str, Any]]) -> None:
    assert len(gate_vectors) == 180
    windows = ties = 0
    for case in gate_vectors:
        cid = case["id"]
        options = case["options"]
        gate = adp.Gate.from_config(options)
        hold = options["adjacent_last_state"]
        omega = case["chunk_len"]
        commanded = case["mode"] == "actions"
        if not commanded:
            positions = case["positions"]
            gate.observe(positions[0])
        for e in case["expected"]:
            k = e["window"]
            assert gate.window == k + 1, f"case {cid} window {k}"
            assert gate.state == state_name(e["state"]), f"case {cid} window {k}: state"
            if not e["closed"]:
                assert e["reason"] == "open"
                continue
            windows += 1
            if commanded:
                decision = gate.step(np.asarray(case["actions"][k], dtype=np.float64))
            else:
                for p in positions[k * omega + 1 : (k + 1) * omega + 1]:
                    gate.observe(p)
                decision = gate.close_window()
            assert decision.window == k + 2
            assert decision.closed_window == k + 1
            assert decision.delta is not None
            if commanded:
                assert close(decision.delta, e["delta"]), f"case {cid} window {k}"
            else:
                # Bit for bit: the official preset reproduces the reference's float order.
                assert decision.delta == e["delta"], f"case {cid} window {k}"
            assert decision.state == state_name(e["next_state"]), f"case {cid} window {k}"
            assert decision.pruned == (e["next_state"] == 1)
            assert decision.reason == expected_reason(e["reason"], hold), f"case {cid} window {k}"
            for got, want in ((decision.upper, e["upper"]), (decision.lower, e["lower"])):
                if commanded and got is not None and want is not None:
                    assert close(got, want), f"case {cid} window {k}"
                else:
                    assert got == want, f"case {cid} window {k}"
        ties += case["exact_tie"]
    assert ties == 19
    assert windows > 800


def test_presets_and_first_window() -> None:
    assert adp.Gate.presets() == ["official", "official-avg", "paper"]
    for preset in adp.Gate.presets():
        gate = adp.Gate(preset)
        assert gate.window == 1
        assert gate.state == "full"
        assert not gate.pruned
    assert adp.Gate().config == adp.Gate("official").config
    assert adp.Gate("official-avg").config["rule"] == "ema"
    paper = adp.Gate("paper").config
    assert (paper["source"], paper["distance"], paper["cold_start"]) == ("commanded", "arc", 2)


def test_paper_preset_cold_start_then_decides() -> None:
    gate = adp.Gate("paper")
    d1 = gate.step(CHUNK)
    assert (d1.window, d1.closed_window, d1.state, d1.reason) == (2, 1, "full", "cold_start")
    assert d1.raw is not None
    assert math.isclose(d1.delta or 0.0, 0.08)  # 8 steps of 1 cm, arc
    # windows 1 and 2 are the cold start; window 3's state is the rule's (paper ties and
    # history: two deltas suffice, δ_2 = 0.08 ≥ max(δ_1) = 0.08).
    d2 = gate.step(CHUNK)
    assert (d2.window, d2.state, d2.reason) == (3, "pruned", "above")
    d3 = gate.step([[0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 8)
    assert d3.window == 4
    assert d3.state == "pruned"
    assert d3.reason == "above"
    assert d3.max == pytest.approx(0.08)
    assert d3.thresholds == {"mean": None, "ema": None, "max": d3.max, "min": d3.min}
    assert gate.state == "pruned"
    assert gate.window == 4
    assert gate.streak == 2


def test_overrides_are_checked_like_config_keys() -> None:
    gate = adp.Gate("paper", cold_start=0, tau=4, reset=False)
    cfg = gate.config
    assert (cfg["cold_start"], cfg["tau"], cfg["reset"]) == (0, 4, False)
    assert set(cfg) == set(adp.Gate.keys())
    with pytest.raises(
        adp.ConfigError, match=r'unknown key "colds_tart"; known keys: .*cold_start'
    ):
        adp.Gate("paper", colds_tart=1)
    with pytest.raises(adp.ConfigError, match="tau"):
        adp.Gate(tau="three")
    with pytest.raises(adp.ConfigError, match='unknown preset "fast"; presets are official'):
        adp.Gate("fast")
    # numpy scalars are accepted as values
    assert adp.Gate(tau=np.int64(5), alpha=np.float32(0.25), rule="ema").config["tau"] == 5


def test_nan_actions_never_raise() -> None:
    gate = adp.Gate("paper", cold_start=0)
    bad = np.array(CHUNK, dtype=np.float32)
    bad[3, 1] = np.nan
    d = gate.step(bad)
    assert (d.state, d.reason, d.delta, d.raw) == ("full", "invalid_input", None, None)
    bad[3, 1] = np.inf
    assert gate.step(bad).reason == "invalid_input"
    assert gate.deltas_seen == 0


def test_nan_positions_never_raise() -> None:
    gate = adp.Gate("official")
    gate.observe([0.0, 0.0, 0.0])
    gate.observe([float("nan"), 0.0, 0.0])
    d = gate.close_window()
    assert (d.state, d.reason, d.delta) == ("full", "invalid_input", None)


def test_observed_mode_with_numpy_and_tuples() -> None:
    a, b = adp.Gate(), adp.Gate()
    rng = np.random.default_rng(0)
    points = rng.normal(size=(33, 3)) * 0.01
    a.observe(points[0])
    b.observe(tuple(points[0].tolist()))
    for w in range(4):
        for p in points[w * 8 + 1 : (w + 1) * 8 + 1]:
            a.observe(p)
            b.observe(list(p))
        assert a.close_window() == b.close_window()
    assert a.open_poses == 1  # the last pose starts the next window


def test_action_dtypes_and_layouts_agree() -> None:
    rng = np.random.default_rng(1)
    chunks = (rng.normal(size=(6, 8, 7)) * 0.02).astype(np.float32)
    reference = adp.Gate("paper", cold_start=0)
    expected = [reference.step(c) for c in chunks]
    variants = {
        "float64": lambda c: c.astype(np.float64),
        "list": lambda c: c.tolist(),
        "fortran": np.asfortranarray,
        "strided": lambda c: np.repeat(c, 2, axis=1)[:, ::2],
        "readonly": lambda c: np.frombuffer(c.tobytes(), dtype=np.float32).reshape(8, 7),
    }
    for name, convert in variants.items():
        gate = adp.Gate("paper", cold_start=0)
        got = [gate.step(convert(c)) for c in chunks]
        assert got == expected, name


def test_step_shapes_are_errors() -> None:
    gate = adp.Gate("paper")
    for bad in (np.zeros((8, 6)), np.zeros(56), np.zeros((0, 7)), np.zeros((1, 8, 7))):
        with pytest.raises(adp.ShapeError, match=r"actions: expected an array of shape \(ω, 7\)"):
            gate.step(bad)
    with pytest.raises(adp.ShapeError, match="position: expected 3 numbers"):
        gate.observe([0.0, 1.0])
    with pytest.raises(adp.ShapeError, match="orientation: expected 4 numbers"):
        gate.observe([0.0, 1.0, 2.0], [0.0, 0.0, 1.0])
    assert gate.window == 1


def test_step_from_a_known_start_pose() -> None:
    # World frame (T ← M·T, SPEC §2): a rotation pivots about the world origin, so where
    # the window starts changes its motion. Eight rotations by ψ about z, no translation:
    # from the origin (the tracked pose of a new gate) nothing moves; from (1, 2, 3) the
    # end effector ends at Rz(8ψ)·p_0, a chord of 2·r·sin(4ψ) with r = |(1, 2)| = √5.
    psi = 0.1
    turn = [[0.0, 0.0, 0.0, 0.0, 0.0, psi, 1.0]] * 8
    chord = 2 * math.sqrt(5) * math.sin(4 * psi)
    gate = adp.Gate("paper", frame="world", distance="net", cold_start=0)
    assert gate.step(turn).delta == 0.0
    d = gate.step(turn, start_position=[1.0, 2.0, 3.0], start_orientation=[0.0, 0.0, 0.0, 1.0])
    assert d.delta == pytest.approx(chord, rel=1e-12)
    # The next window starts where this one ended: still √5 from the z axis.
    assert gate.step(turn).delta == pytest.approx(chord, rel=1e-12)
    # Body frame: a start orientation turns a chunk's direction, never its length
    # (arc = Σ‖v_u‖ whatever the rotations): 8 × 0.01 either way.
    body = adp.Gate("paper", distance="net", cold_start=0)
    turned = body.step(
        CHUNK,
        start_position=[1.0, 2.0, 3.0],
        start_orientation=[0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)],
    )
    assert turned.delta == pytest.approx(0.08, rel=1e-12)
    with pytest.raises(adp.InvalidValueError, match="start_orientation: needs start_position"):
        gate.step(CHUNK, start_orientation=[0.0, 0.0, 0.0, 1.0])


def test_decide_and_reset() -> None:
    gate = adp.Gate("official", rule="mean")
    assert gate.decide(0.1).reason == "above"
    assert gate.decide(None).reason == "invalid_input"
    assert gate.decide(float("nan")).reason == "invalid_input"
    assert gate.window == 4
    gate.reset()
    assert (gate.window, gate.state, gate.deltas_seen, gate.history) == (1, "full", 0, [])


def test_history_and_history_array() -> None:
    gate = adp.Gate("paper", cold_start=0)
    decisions = [gate.step(np.array(CHUNK) * (1 + i % 3)) for i in range(7)]
    decisions.append(gate.step(np.full((8, 7), np.nan)))
    assert gate.history == decisions
    arr = gate.history_array()
    assert arr.shape == (8,)
    assert arr.dtype.names == (
        "window", "closed_window", "state", "pruned", "reason", "delta",
        "mean", "ema", "max", "min", "raw", "streak",
    )  # fmt: skip
    assert arr["window"].tolist() == [d.window for d in decisions]
    assert arr["closed_window"].tolist() == [d.closed_window for d in decisions]
    assert arr["state"].tolist() == [d.state for d in decisions]
    assert arr["pruned"].tolist() == [d.pruned for d in decisions]
    assert arr["reason"].tolist() == [d.reason for d in decisions]
    assert arr["streak"].tolist() == [d.streak for d in decisions]
    assert math.isnan(arr["delta"][-1])
    assert arr["raw"][-1] == ""
    assert arr["delta"][:-1].tolist() == [d.delta for d in decisions[:-1]]
    gate.set_history_limit(3)
    assert gate.history == decisions[-3:]
    assert gate.history_limit == 3
    assert adp.Gate(history_limit=0).history_limit == 0
    limited = adp.Gate("paper", history_limit=2)
    for _ in range(5):
        limited.step(CHUNK)
    assert [d.window for d in limited.history] == [5, 6]
    assert adp.Gate().history_array().shape == (0,)


def test_decision_record() -> None:
    gate = adp.Gate("paper", cold_start=0)
    for _ in range(3):
        d = gate.step(CHUNK)
    as_dict = d.to_dict()
    assert as_dict == {
        "window": d.window,
        "closed_window": d.closed_window,
        "state": d.state,
        "pruned": d.pruned,
        "reason": d.reason,
        "delta": d.delta,
        "thresholds": d.thresholds,
        "raw": d.raw,
        "streak": d.streak,
    }
    json.dumps(as_dict)
    rebuilt = adp.Decision(d.window, d.state, d.reason, d.delta, d.thresholds, d.raw, d.streak)
    assert rebuilt == d
    assert pickle.loads(pickle.dumps(d)) == d
    assert copy.deepcopy(d) == d
    assert repr(d).startswith(f"Decision(window={d.window}, state='{d.state}', reason='{d.reason}'")
    assert adp.Decision(2, "full", "cold_start") != d
    with pytest.raises(adp.InvalidValueError, match="reason: expected one of cold_start"):
        adp.Decision(2, "full", "because")
    with pytest.raises(adp.InvalidValueError, match="state: expected 'full' or 'pruned'"):
        adp.Decision(2, "half", "above")


def test_pickle_and_deepcopy_resume_mid_window() -> None:
    rng = np.random.default_rng(7)
    points = np.cumsum(rng.normal(size=(60, 3)) * 0.01, axis=0)
    gate = adp.Gate("official", history_limit=100)
    gate.observe(points[0])
    for w in range(3):
        for p in points[w * 8 + 1 : (w + 1) * 8 + 1]:
            gate.observe(p)
        gate.close_window()
    for p in points[25:29]:  # mid-window
        gate.observe(p)
    clones = [pickle.loads(pickle.dumps(gate)), copy.deepcopy(gate), copy.copy(gate)]
    for clone in clones:
        assert clone.window == gate.window
        assert clone.open_poses == gate.open_poses
        assert clone.history == gate.history
        assert clone.config == gate.config
    rest = points[29:57]
    for p in rest:
        for g in [gate, *clones]:
            g.observe(p)
        if gate.open_poses == 9:
            want = gate.close_window()
            assert [c.close_window() for c in clones] == [want] * 3
    assert all(c.history == gate.history for c in clones)
    # independent after the copy
    clones[0].reset()
    assert gate.window > 1


def test_bad_state_is_an_error() -> None:
    gate = adp.Gate()
    with pytest.raises(adp.InvalidValueError, match="state: not a gate state"):
        gate.__setstate__(b"{}")


def test_from_config_files_and_dicts(tmp_path: Path) -> None:
    toml = tmp_path / "gate.toml"
    toml.write_text(
        'preset = "paper"\ncold_start = 1\n[selector]\nratio = 0.5\nsplit = [0.4, 0.6]\n'
    )
    gate = adp.Gate.from_config(toml)
    assert gate.config["cold_start"] == 1
    assert gate.config["distance"] == "arc"
    assert gate.selector == {"ratio": 0.5, "split": [0.4, 0.6], "layer": 0}
    assert adp.Gate.from_config(str(toml)).config == gate.config

    reference = tmp_path / "prune_v2_config.json"
    reference.write_text(
        json.dumps(
            {
                "decision_method": "adjacent",
                "L_eff": 0.15,
                "qk_keep_ratio": 0.5,
                "qk_keep_split": "0.4:0.6",
            }
        )
    )
    ref = adp.Gate.from_config(reference)
    assert ref.config == adp.Gate("official").config
    assert "L_eff" in ref.notes
    assert "no effect" in ref.notes["L_eff"]
    assert ref.selector["split"] == [0.4, 0.6]
    # Keys the reference lacks take its own defaults: "avg" is the EMA rule.
    assert adp.Gate.from_config({"qk_keep_ratio": 0.5}).config["rule"] == "ema"

    assert adp.Gate.from_config({"preset": "paper", "tau": 4}).config["tau"] == 4
    # A project dict that uses a key the reference also has stays a project dict.
    project = adp.Gate.from_config({"preset": "paper", "initial_state": "pruned"}).config
    assert (project["distance"], project["initial_state"]) == ("arc", "pruned")
    # ... unless its value is the reference's 0/1.
    assert adp.Gate.from_config({"initial_state": 1}).config["initial_state"] == "pruned"
    # The config of a gate rebuilds the same gate.
    assert (
        adp.Gate.from_config(adp.Gate("paper", tau=5).config).config
        == adp.Gate("paper", tau=5).config
    )

    with pytest.raises(adp.ConfigError, match=r"missing\.toml"):
        adp.Gate.from_config(tmp_path / "missing.toml")
    with pytest.raises(adp.InputTypeError, match="config: expected a path"):
        adp.Gate.from_config(3)  # type: ignore[arg-type]
    with pytest.raises(adp.ConfigError, match="unknown key"):
        adp.Gate.from_config({"preset": "paper", "nope": 1})


def test_repr() -> None:
    assert repr(adp.Gate("paper")) == (
        "Gate(window=1, state='full', rule='extrema', source='commanded', distance='arc')"
    )


def test_threads_share_one_gate() -> None:
    gate = adp.Gate("paper", history_limit=0)
    chunk = np.array(CHUNK, dtype=np.float32)

    def work() -> None:
        for _ in range(500):
            gate.step(chunk)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert gate.window == 1 + 4 * 500
