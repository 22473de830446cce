"""Hostile calls, case by case: each is an ``adp.AdpError`` (or a fail-safe decision)
with a short message, never a crash or a bare built-in exception. No verdict depends on
the clock: a hang (a deadlock, a loop counting to 2⁶⁴, an endless read) is left to the
test harness's timeout."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

import adp

CHUNK = np.tile([0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (8, 1))


def invalid(d: adp.Decision) -> bool:
    return (d.state, d.reason, d.delta) == ("full", "invalid_input", None)


# Item 2: the logger.


def test_flush_and_pose_from_two_threads_do_not_deadlock(tmp_path: Path) -> None:
    log = adp.EpisodeLogger(tmp_path / "ep.mcap")
    errors: list[BaseException] = []

    def flusher() -> None:
        try:
            for _ in range(100):
                log.flush()
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    def poser() -> None:
        try:
            for i in range(600):
                log.pose([0.001 * i, 0.0, 0.0])
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=f, daemon=True) for f in (flusher, poser)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()  # a deadlock hangs here
    assert not errors, errors
    log.close()


def test_a_second_logger_on_an_open_file_is_refused(tmp_path: Path) -> None:
    mcap = pytest.importorskip("mcap.reader")
    path = tmp_path / "ep.mcap"
    first = adp.EpisodeLogger(path)
    first.chunk(CHUNK)
    with pytest.raises(adp.LogError, match="exists"):
        adp.EpisodeLogger(path)
    with pytest.raises(adp.LogError, match="another"):
        adp.EpisodeLogger(path, overwrite=True)
    first.pose([0.0, 0.0, 0.0])
    first.close()
    with path.open("rb") as f:
        messages = list(mcap.make_reader(f).iter_messages())
    assert len(messages) == 2, "the first logger's file is whole"
    # Once closed, the file may be written again, when asked to.
    with adp.EpisodeLogger(path, overwrite=True) as again:
        again.chunk(CHUNK)


# Item 3: crashes of the interpreter, allocations, echoed values.


def test_self_referencing_and_deep_values_are_config_errors() -> None:
    d: dict[str, object] = {"preset": "paper"}
    d["selector"] = d
    with pytest.raises(adp.ConfigError, match="nested deeper"):
        adp.Gate.from_config(d)
    loop: list[object] = []
    loop.append(loop)
    with pytest.raises(adp.ConfigError, match="nested deeper"):
        adp.Gate(tau=loop)
    deep: list[object] = []
    for _ in range(50_000):
        deep = [deep]
    with pytest.raises(adp.ConfigError, match="nested deeper"):
        adp.Gate(tau=deep)


def test_scores_are_not_allocated_before_the_shapes_are_checked() -> None:
    q = np.zeros((10**12, 0, 16), np.float32)  # no element: no memory
    k = np.zeros((10, 16), np.float32)
    with pytest.raises(adp.ShapeError):
        adp.score(q, k, heads=2)
    text = np.zeros((10**12, 0, 16), np.float32)
    vision = np.zeros((10, 16), np.float32)
    w = np.zeros((16, 16), np.float32)
    with pytest.raises(adp.ShapeError):
        adp.score_hidden(text, vision, w, w, heads=2)


def test_error_messages_never_echo_a_whole_value() -> None:
    with pytest.raises(adp.ConfigError) as e:
        adp.Gate(tau=[0.5] * 10**6)
    assert len(str(e.value)) < 500
    with pytest.raises(adp.ConfigError) as e:
        adp.Gate(tau=10**5000)
    assert len(str(e.value)) < 500
    with pytest.raises(adp.AdpError) as e2:
        adp.Gate("x" * 10**6)
    assert len(str(e2.value)) < 500


# Item 4: config files read with a size cap.


def test_a_config_read_from_dev_zero_is_refused() -> None:
    with pytest.raises(adp.ConfigError, match="larger than"):
        adp.Gate.from_config("/dev/zero")


# Item 6: gate edge cases.


def test_close_window_with_no_observation_is_invalid_input() -> None:
    gate = adp.Gate()
    for _ in range(4):
        assert invalid(gate.close_window())
    assert gate.deltas_seen == 0


@pytest.mark.parametrize(
    ("position", "orientation"),
    [
        ([float("nan"), 0.0, 0.0], None),
        ([0.0, float("inf"), 0.0], [0.0, 0.0, 0.0, 1.0]),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]),
        ([0.0, 0.0, 0.0], [float("nan"), 0.0, 0.0, 1.0]),
    ],
)
def test_a_bad_start_pose_is_invalid_input(
    position: list[float], orientation: list[float] | None
) -> None:
    gate = adp.Gate("paper")
    gate.step(CHUNK)
    d = gate.step(CHUNK, start_position=position, start_orientation=orientation)
    assert invalid(d), d
    # The tracked pose is the one before: the next window measures as before.
    reference = adp.Gate("paper")
    reference.step(CHUNK)
    reference.decide(None)
    assert gate.step(CHUNK) == reference.step(CHUNK)


def test_an_invalid_observation_does_not_leak_into_a_step() -> None:
    gate = adp.Gate()
    gate.observe([float("nan"), 0.0, 0.0])
    before = gate.__getstate__()
    with pytest.raises(adp.InvalidValueError, match="close_window"):
        gate.step(CHUNK)
    assert gate.__getstate__() == before
    assert invalid(gate.close_window())
    assert gate.step(CHUNK).delta is not None


def test_forgetting_close_window_keeps_memory_bounded() -> None:
    gate = adp.Gate()
    for i in range(70_000):
        gate.observe([i * 1e-4, 0.0, 0.0])
    assert gate.open_poses <= 65_536
    assert invalid(gate.close_window())


def test_view_quotas_of_a_huge_total_are_clipped_to_the_views() -> None:
    assert adp.view_quotas(2**64 - 1, [1, 1]) == [1, 1]
    with pytest.raises(adp.InvalidValueError, match="k"):
        adp.view_quotas(2**64, [1, 1])
    with pytest.raises(adp.InvalidValueError, match="views"):
        adp.view_quotas(1, [-1, 1])


def test_a_crafted_state_is_refused_and_changes_nothing() -> None:
    gate = adp.Gate(history_limit=3)
    for d in (0.1, 0.2, 0.3, 0.4):
        gate.decide(d)
    good = json.loads(gate.__getstate__())
    target = adp.Gate()
    before = target.__getstate__()
    for change in (
        {"window": 0},
        {"streak": 7},
        {"state": "pruned", "streak": 0},
        {"history_limit": 1},
    ):
        state = json.loads(json.dumps(good))
        state["gate"].update(change)
        with pytest.raises(adp.InvalidValueError, match="state"):
            target.__setstate__(json.dumps(state).encode())
        assert target.__getstate__() == before, change
    state = json.loads(json.dumps(good))
    state["gate"]["config"]["tau"] = 1
    with pytest.raises(adp.AdpError):
        target.__setstate__(json.dumps(state).encode())
    state = json.loads(json.dumps(good))
    state["selector"]["ratio"] = 4.0
    with pytest.raises(adp.AdpError):
        target.__setstate__(json.dumps(state).encode())
    with pytest.raises(adp.InputTypeError):
        target.__setstate__("not bytes")  # type: ignore[arg-type]
    target.__setstate__(json.dumps(good).encode())
    assert target.window == gate.window


# Item 8: smaller ones.


def test_config_files_refuse_duplicate_keys(tmp_path: Path) -> None:
    path = tmp_path / "gate.json"
    path.write_text('{"preset": "paper", "cold_start": 1, "cold_start": 3}')
    with pytest.raises(adp.ConfigError, match="duplicate key"):
        adp.Gate.from_config(path)


@pytest.mark.parametrize("rule", ["extrema", "mean", "always"])
def test_alpha_outside_its_range_is_refused_whatever_the_rule(rule: str) -> None:
    for alpha in (1.5, -0.5, 0.0):
        with pytest.raises(adp.ConfigError, match="alpha"):
            adp.Gate(rule=rule, alpha=alpha)


def test_reference_tau_of_one_is_refused() -> None:
    with pytest.raises(adp.ConfigError, match="tau"):
        adp.Gate.from_config({"adjacent_extrema_window": 1})


def test_toml_nan_is_reported_as_nan(tmp_path: Path) -> None:
    path = tmp_path / "gate.toml"
    path.write_text("min_step = nan\n")
    with pytest.raises(adp.ConfigError, match="min_step: expected a finite number, got NaN"):
        adp.Gate.from_config(path)


def test_argument_errors_are_adp_errors() -> None:
    with pytest.raises(adp.InvalidValueError, match="history_limit"):
        adp.Gate(history_limit=-1)
    with pytest.raises(adp.InputTypeError, match="preset"):
        adp.Gate(None)  # type: ignore[arg-type]
    gate = adp.Gate()
    with pytest.raises(adp.InputTypeError, match="delta"):
        gate.decide("x")  # type: ignore[arg-type]
    with pytest.raises(adp.InvalidValueError, match="limit"):
        gate.set_history_limit(-3)
    with pytest.raises(adp.InputTypeError, match="ratio"):
        adp.select(np.ones(4, np.float32), "half")  # type: ignore[arg-type]
    with pytest.raises(adp.InputTypeError, match="rounding"):
        adp.keep_count(0.5, 10, rounding=None)  # type: ignore[arg-type]
    with pytest.raises(adp.InvalidValueError, match="window"):
        adp.Decision(-1, "full", "above")
    with pytest.raises(adp.InputTypeError, match="heads"):
        adp.score(np.ones((2, 4), np.float32), np.ones((3, 4), np.float32), heads=1.5)  # type: ignore[arg-type]


def test_select_none_says_none() -> None:
    with pytest.raises(adp.InputTypeError, match="NoneType"):
        adp.select(None, 0.5)
    with pytest.raises(adp.InputTypeError, match="scores"):
        adp.select([1.0, None, 2.0], 0.5)


def test_unaligned_float32_views_are_copied_once() -> None:
    buf = np.arange(65, dtype=np.uint8).tobytes()
    scores = np.frombuffer(buf, np.float32, count=16, offset=1)
    assert not scores.flags.aligned
    got = adp.select(scores, 0.5)
    np.testing.assert_array_equal(got, adp.select(scores.copy(), 0.5))


def test_flops_refuses_models_that_do_not_hold_together() -> None:
    model = adp.flops_model()
    for change in (
        {"layers": 0},
        {"heads": {"heads": 32, "kv_heads": 5, "head_dim": 128}},
        {"heads": {"heads": 0, "kv_heads": 0, "head_dim": 128}},
    ):
        with pytest.raises(adp.AdpError):
            adp.flops(0.5, 0.4, model={**model, **change})
