"""``Gate.close_window(poses)``: a whole observed window in one call, against the
pose-by-pose path (``observe`` per pose, then ``close_window()``) and against δ computed
in NumPy, on random trajectories; its checks and its fail-safe (SPEC §2, §4)."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import pytest

import adp

PRESETS = [
    ("official", {}),
    ("official-avg", {}),
    ("paper", {}),
    ("official", {"distance": "arc", "min_step": 0.004}),
    ("official", {"distance": "hypot"}),
]


def trajectory(
    rng: np.random.Generator, windows: int, bad_share: float = 0.0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Windows of ``ω + 1`` poses (ω drawn from 1 … 12) of one continuous trajectory,
    each starting at the pose the window before ended at, with unit quaternions; some
    interior poses (never a shared one) get NaN or ±Inf in a position or a quaternion
    (a position in every seventh window from the fourth on)."""
    out = []
    position = np.array([0.4, 0.0, 0.2])
    angle = 0.0
    for w in range(windows):
        forced = bad_share > 0 and w % 7 == 3  # some invalid windows whatever the draw
        omega = max(int(rng.integers(1, 13)), 2 if forced else 1)
        scale = rng.choice([0.0, 0.001, 0.02, 0.05])  # stops give exact ties
        steps = rng.normal(0.0, scale, size=(omega, 3))
        positions = np.vstack([position, position + np.cumsum(steps, axis=0)])
        angles = angle + np.concatenate([[0.0], np.cumsum(rng.normal(0.0, 0.1, omega))])
        quats = np.zeros((omega + 1, 4))
        quats[:, 2], quats[:, 3] = np.sin(angles / 2), np.cos(angles / 2)
        position, angle = positions[-1].copy(), float(angles[-1])
        if forced or (omega >= 2 and rng.random() < bad_share):
            row = int(rng.integers(1, omega))
            value = rng.choice([np.nan, np.inf, -np.inf])
            if forced or rng.random() < 0.5:
                positions[row, int(rng.integers(3))] = value
            else:
                quats[row, int(rng.integers(4))] = value
        out.append((positions, quats))
    return out


def gate(preset: str, overrides: dict[str, Any]) -> adp.Gate:
    return adp.Gate(preset, **overrides)


@pytest.mark.parametrize(("preset", "overrides"), PRESETS)
@pytest.mark.parametrize("seed", range(6))
def test_one_call_decides_as_pose_by_pose(
    preset: str, overrides: dict[str, Any], seed: int
) -> None:
    rng = np.random.default_rng(seed)
    with_q = overrides.get("distance") == "hypot" or seed % 2 == 1
    by_pose, at_once = gate(preset, overrides), gate(preset, overrides)
    for i, (positions, quats) in enumerate(trajectory(rng, 40, bad_share=0.15)):
        for p, q in zip(positions[1:] if i else positions, quats[1:] if i else quats):
            by_pose.observe(p.tolist(), q.tolist() if with_q else None)
        want = by_pose.close_window()
        got = at_once.close_window(positions, quats if with_q else None)
        assert got == want, f"window {i + 1}"
        assert at_once.open_poses == by_pose.open_poses
    assert at_once.history == by_pose.history
    assert any(d.reason == "invalid_input" for d in at_once.history)
    assert any(d.pruned for d in at_once.history)
    assert at_once.__getstate__() == by_pose.__getstate__()  # the whole state


def net_delta(positions: np.ndarray) -> Optional[float]:
    """The ``official`` preset's δ in the reference's float order (SPEC §2):
    ``sqrt((x·x + y·y) + z·z)`` of the last pose minus the first."""
    if not np.isfinite(positions).all():
        return None
    x, y, z = positions[-1] - positions[0]
    return float(np.sqrt((x * x + y * y) + z * z))


@pytest.mark.parametrize("seed", range(4))
def test_delta_bit_for_bit_as_numpy_computes_it(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    at_once, by_delta = adp.Gate("official"), adp.Gate("official")
    for i in range(60):
        # Windows that need not join: each one is measured from its own first row.
        positions = rng.normal(0.0, 0.05, size=(int(rng.integers(1, 12)), 3)) + i * 0.01
        if rng.random() < 0.1:
            positions[int(rng.integers(len(positions))), int(rng.integers(3))] = np.nan
        want = net_delta(positions)
        got = at_once.close_window(positions)
        assert got.delta == want, f"window {i + 1}"
        assert got == by_delta.decide(want)


def test_every_array_form_reads_the_same() -> None:
    rng = np.random.default_rng(7)
    windows = [w for w, _ in trajectory(rng, 12)]
    reference = adp.Gate("official")
    want = [reference.close_window(w) for w in windows]
    forms = {
        "list": lambda w: w.tolist(),
        "strided": lambda w: np.asfortranarray(w),
        "read-only": lambda w: np.frombuffer(w.tobytes()).reshape(w.shape),
    }
    for name, form in forms.items():
        g = adp.Gate("official")
        assert [g.close_window(form(w)) for w in windows] == want, name
    g = adp.Gate("official")  # float32 is read as float32, then widened exactly
    narrow = [w.astype(np.float32) for w in windows]
    widened = adp.Gate("official")
    assert [g.close_window(w) for w in narrow] == [
        widened.close_window(w.astype(np.float64)) for w in narrow
    ]


def test_the_first_row_replaces_the_pose_the_last_window_left() -> None:
    g = adp.Gate("official")
    assert g.close_window(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])).delta == 0.1
    assert g.open_poses == 1
    d = g.close_window(np.array([[5.0, 0.0, 0.0], [5.0, 0.3, 0.0]]))
    assert d.delta == 0.3  # from its own first row, not from 0.1
    # Back to pose by pose: the last row starts the next window.
    g.observe([5.0, 0.3, 0.5])
    assert g.close_window().delta == 0.5
    assert g.close_window(np.array([[1.0, 2.0, 3.0]])).delta == 0.0  # one pose: no motion


@pytest.mark.parametrize("row", [0, 1, 2])
def test_a_non_finite_pose_anywhere_is_invalid_input(row: int) -> None:
    g = adp.Gate("official")
    window = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]])
    window[row, 1] = np.nan
    d = g.close_window(window)
    assert (d.state, d.reason, d.delta) == ("full", "invalid_input", None)
    assert g.deltas_seen == 0
    assert g.close_window(np.array([[0.2, 0.0, 0.0], [0.2, 0.0, 0.5]])).delta == 0.5
    hypot = adp.Gate("official", distance="hypot")
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))
    quats[row] = 0.0  # an all-zero quaternion is no orientation
    assert hypot.close_window(np.zeros((3, 3)), quats).reason == "invalid_input"


@pytest.mark.parametrize(
    ("poses", "match"),
    [
        (np.zeros((0, 3)), r"poses: expected an array of shape \(n, 3\) with n ≥ 1 .*\(0, 3\)"),
        (np.zeros((4, 2)), r"got shape \(4, 2\)"),
        (np.zeros(3), r"got shape \(3,\)"),
        (np.zeros((2, 3, 1)), r"got shape \(2, 3, 1\)"),
        ([[0.0, 0.0, 0.0], [1.0, 2.0]], "poses"),
    ],
)
def test_bad_shapes_raise_and_change_nothing(poses: Any, match: str) -> None:
    g = adp.Gate("official")
    g.close_window(np.zeros((3, 3)))
    before = g.__getstate__()
    with pytest.raises((adp.ShapeError, adp.InputTypeError), match=match):
        g.close_window(poses)
    assert g.__getstate__() == before


def test_orientations_must_match_the_poses() -> None:
    g = adp.Gate("official", distance="hypot")
    before = g.__getstate__()
    with pytest.raises(adp.ShapeError, match=r"orientations: expected an array of shape \(3, 4\)"):
        g.close_window(np.zeros((3, 3)), np.zeros((2, 4)))
    with pytest.raises(adp.InvalidValueError, match="hypot distance needs an orientation"):
        g.close_window(np.zeros((3, 3)))
    with pytest.raises(adp.InvalidValueError, match="orientations: needs poses"):
        g.close_window(None, np.zeros((3, 4)))
    assert g.__getstate__() == before


def test_poses_observed_since_the_last_close_are_not_mixed_in() -> None:
    g = adp.Gate("official")
    g.observe([0.0, 0.0, 0.0])
    g.observe([0.1, 0.0, 0.0])
    before = g.__getstate__()
    with pytest.raises(adp.InvalidValueError, match=r"observe\(\) since the last close"):
        g.close_window(np.zeros((3, 3)))
    assert g.__getstate__() == before
    assert g.close_window().delta == 0.1
