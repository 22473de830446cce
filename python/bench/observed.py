"""The observed-mode gate from Python, per window: ``gate.close_window(poses)`` (the
window's ``ω + 1`` positions in one call) beside the pose-by-pose path (``ω`` calls of
``gate.observe`` and one of ``gate.close_window()``) and a pure-NumPy implementation of
the same preset, in the same run.

    python python/bench/observed.py            # the figures of docs/performance.md
    python python/bench/observed.py --quick    # a smoke run

The ``official`` preset (net distance, adjacent extrema τ = 3 with the reference's ties
and history, middle case pruned, cold start 0, reset after 3 pruned), windows of ω = 8
steps of one random trajectory as ``(9, 3)`` ``float64`` arrays, each window starting at
the pose the previous one ended at. The NumPy implementation computes δ in the
reference's float order and the same rule; the script first checks that the three paths
decide every window alike. Each figure is the median over repetitions of the mean time
per window within one repetition, the three paths alternating.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from typing import Any, Callable

import numpy as np

import adp

OMEGA = 8


class NumpyOfficialGate:
    """The ``official`` preset in NumPy (SPEC §2-4): ``δ = sqrt((x·x + y·y) + z·z)`` of
    the window's last position minus its first, full until three deltas are known, then
    ``δ ≥ max`` of the two before → pruned, ``δ < min`` → full, else pruned; a pruned
    decision after three in a row becomes full; a non-finite window is full and adds no δ.
    """

    def __init__(self) -> None:
        self.deltas: list[float] = []
        self.streak = 0

    def close_window(self, positions: np.ndarray) -> str:
        if not np.isfinite(positions).all():
            self.streak = 0
            return "full"
        x, y, z = positions[-1] - positions[0]
        delta = float(np.sqrt((x * x + y * y) + z * z))
        self.deltas.append(delta)
        if len(self.deltas) < 3:
            state = "full"
        else:
            previous = self.deltas[-3:-1]
            if delta >= max(previous):
                state = "pruned"
            elif delta < min(previous):
                state = "full"
            else:
                state = "pruned"  # the middle case
        if state == "pruned" and self.streak >= 3:
            state = "full"
        self.streak = self.streak + 1 if state == "pruned" else 0
        return state


def windows(count: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out, position = [], np.array([0.4, 0.0, 0.2])
    for w in range(count):
        steps = rng.normal(0.0, 0.01 * (1 + w % 3), size=(OMEGA, 3))
        window = np.vstack([position, position + np.cumsum(steps, axis=0)])
        out.append(window)
        position = window[-1].copy()
    return out


def per_window(fn: Callable[[np.ndarray], Any], data: list[np.ndarray]) -> float:
    start = time.perf_counter_ns()
    for w in data:
        fn(w)
    return (time.perf_counter_ns() - start) / len(data)


def bench(count: int, repeats: int) -> dict[str, Any]:
    data = windows(count)
    one, by_pose = adp.Gate("official", history_limit=0), adp.Gate("official", history_limit=0)
    check = NumpyOfficialGate()
    first = [True]

    def pose_by_pose(w: np.ndarray) -> Any:
        rows = w if first[0] else w[1:]
        first[0] = False
        for p in rows:
            by_pose.observe(p)
        return by_pose.close_window()

    for w in data:  # the three paths decide alike (and warm up)
        a, b = one.close_window(w), pose_by_pose(w)
        assert a == b, "close_window(poses) must decide as pose by pose"
        assert a.state == check.close_window(w), "the NumPy gate must decide the same"

    ref = NumpyOfficialGate()
    paths: dict[str, Callable[[np.ndarray], Any]] = {
        "close_window(poses)": one.close_window,
        "observe × ω + close_window()": pose_by_pose,
        "NumPy": ref.close_window,
    }
    times: dict[str, list[float]] = {name: [] for name in paths}
    for _ in range(repeats):
        for name, fn in paths.items():
            times[name].append(per_window(fn, data))
    medians = {name: statistics.median(t) for name, t in times.items()}
    base = medians["close_window(poses)"]
    return {
        "omega": OMEGA,
        "windows": count,
        "repeats": repeats,
        "median_ns": medians,
        "ratio_to_one_call": {name: t / base for name, t in medians.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="few windows and repetitions")
    parser.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = parser.parse_args()
    result = bench(2_000, 3) if args.quick else bench(20_000, 15)
    print(
        f"adp {adp.__version__}, numpy {np.__version__}, Python {platform.python_version()}, "
        f"{platform.machine()}; official preset, ω = {OMEGA}, (9, 3) float64 windows, "
        f"median of {result['repeats']} × {result['windows']} windows"
    )
    for name, ns in result["median_ns"].items():
        ratio = result["ratio_to_one_call"][name]
        print(f"  {name:<30} {ns / 1000:8.2f} µs per window   {ratio:5.2f}× close_window(poses)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
