"""What a fleet audit costs per episode on this machine, each figure beside its baseline
in the same run.

    python python/bench/fleet.py                # the figures of docs/fleet.md
    python python/bench/fleet.py --quick        # few, short episodes (a smoke run)

The episodes are generated logs in the project's format (``adp.EpisodeLogger``: chunks
of ω = 8 actions, a pose after each action, the run-time decisions; zstd-less lz4
chunks), ``--windows`` windows each, in task folders. Timed, over the same files:

1. baseline: ``adp-cli replay FILES... --report R`` (the wheel's command, one process,
   ``-j`` threads), wall time including the process start;
2. ``adp.fleet.audit_files(folder, jobs=…)``: threads in this process;
3. ``adp.fleet.audit(folder)`` on a local Ray (``ray.init(num_cpus=jobs)``; started
   before the timing), when ray is installed.

Each figure is the median over ``--repeat`` runs, the runs alternating, reported per
episode and as a ratio to the baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

import adp
import adp.fleet

TASKS = ("pick_cube", "stack_blocks", "open_drawer", "wipe_table")


def write_fleet(root: Path, episodes: int, windows: int) -> int:
    """Generated episodes in task folders; returns their total size in bytes."""
    rng = np.random.default_rng(0)
    size = 0
    for i in range(episodes):
        folder = root / TASKS[i % len(TASKS)]
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"ep_{i:05d}.mcap"
        gate = adp.Gate("official")
        position = np.array([0.4, 0.0, 0.3])
        with adp.EpisodeLogger(path, gate=gate) as log:
            log.pose(position)
            gate.observe(position)
            for w in range(windows):
                speed = 0.02 if (w // 5) % 2 == 0 else 0.002
                chunk = rng.normal(size=(8, 7)) * speed
                chunk[:, 6] = 1.0
                log.chunk(chunk)
                for action in chunk:
                    position = position + action[:3]
                    log.pose(position)
                    gate.observe(position)
                log.decision(gate.close_window())
        size += path.stat().st_size
    return size


def timed(fn: Callable[[], Any]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--windows", type=int, default=60)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", help="also write the figures to this file")
    parser.add_argument("--keep", help="copy the generated episodes to this folder")
    args = parser.parse_args()
    if args.quick:
        args.episodes, args.windows, args.repeat = 40, 10, 1
    cli = shutil.which("adp-cli")
    if cli is None:
        raise SystemExit("adp-cli is not on the PATH (pip install adp-py)")
    try:
        import ray
    except ImportError:
        ray = None

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "fleet"
        size = write_fleet(root, args.episodes, args.windows)
        files = sorted(str(p) for p in root.rglob("*.mcap"))
        report = Path(tmp) / "report.jsonl"

        def run_cli() -> None:
            subprocess.run(
                [cli, "replay", "-j", str(args.jobs), "--report", str(report), *files],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                check=True,
            )

        def run_local() -> None:
            result = adp.fleet.audit_files(root, jobs=args.jobs)
            assert result.total["episodes"] == args.episodes

        def run_ray() -> None:
            result = adp.fleet.audit(str(root))
            assert result.total["episodes"] == args.episodes

        runs: dict[str, Callable[[], None]] = {"adp-cli replay": run_cli, "audit_files": run_local}
        if ray is not None:
            ray.init(num_cpus=args.jobs, include_dashboard=False, log_to_driver=False)
            run_ray()  # warm: workers started, the module imported on them
            runs["audit (Ray)"] = run_ray
        times: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(args.repeat):
            for name, fn in runs.items():
                times[name].append(timed(fn))
        # The rows agree with the CLI's report, whichever engine made them.
        want = sorted(
            (json.loads(line) for line in report.read_text().splitlines()),
            key=lambda r: r["path"],
        )
        got = adp.fleet.audit_files(root, jobs=args.jobs).episodes
        assert [r["gamma"] for r in got] == [r["gamma"] for r in want]
        if ray is not None:
            ray.shutdown()
        if args.keep:
            shutil.copytree(root, args.keep, dirs_exist_ok=True)

    base = statistics.median(times["adp-cli replay"])
    figures: dict[str, Any] = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
        "episodes": args.episodes,
        "windows": args.windows,
        "bytes_per_episode": size // args.episodes,
        "jobs": args.jobs,
        "runs": {},
    }
    print(
        f"{args.episodes} episodes × {args.windows} windows (ω = 8), "
        f"{size / args.episodes / 1024:.1f} KiB each, {args.jobs} jobs, "
        f"median of {args.repeat}; {figures['machine']}"
    )
    for name, ts in times.items():
        median = statistics.median(ts)
        per = median / args.episodes
        figures["runs"][name] = {"seconds": median, "per_episode_s": per, "ratio": median / base}
        print(
            f"  {name:<15} {median:8.3f} s   {per * 1e3:7.3f} ms/episode   "
            f"{median / base:5.2f}× the CLI"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
