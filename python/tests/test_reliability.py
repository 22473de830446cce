"""Reliability (docs/reliability.md): a long soak of garbage windows through the gate
with the heap's live bytes checked flat, many threads scoring at once, and a logging
process killed with SIGKILL mid-episode that loses nothing it flushed."""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest

import adp


class _MallInfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


def live_heap_bytes() -> int:
    """Bytes the C heap has handed out and not been given back (glibc's `mallinfo2`:
    in-use bytes of every arena plus mmapped blocks), exact to the allocation, unlike
    resident memory, which moves by pages and only when the allocator asks the kernel.
    The Rust code of the wheel allocates through it."""
    try:
        mallinfo2 = ctypes.CDLL(None).mallinfo2
    except (OSError, AttributeError):
        pytest.skip("needs glibc 2.33 or later (mallinfo2)")
    mallinfo2.restype = _MallInfo2
    info = mallinfo2()
    return int(info.uordblks + info.hblkhd)


def garbage_chunks(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, 1e300, -1e300, 1e-300])
    chunks = []
    for _ in range(n):
        chunk = rng.normal(scale=0.02, size=(8, 7))
        kind = rng.integers(6)
        if kind == 0:
            chunk.flat[rng.integers(56)] = specials[rng.integers(len(specials))]
        elif kind == 1:
            chunk[:] = 0.0
        elif kind == 2:
            chunk *= 1e300
        chunks.append(chunk)
    return chunks


def test_soak_of_garbage_windows_keeps_memory_flat() -> None:
    rng = np.random.default_rng(11)
    chunks = garbage_chunks(rng, 2000)
    for preset in ("official", "paper", "official-avg"):
        commanded = adp.Gate(preset)
        observed = adp.Gate(preset)

        def run(
            rounds: int, commanded: adp.Gate = commanded, observed: adp.Gate = observed
        ) -> None:
            for _ in range(rounds):
                for chunk in chunks:
                    finite = bool(np.isfinite(chunk).all())
                    decision = commanded.step(chunk)
                    for action in chunk:
                        observed.observe(action[:3], None)
                    closed = observed.close_window()
                    positions_finite = bool(np.isfinite(chunk[:, :3]).all())
                    for d, ok in ((decision, finite), (closed, positions_finite)):
                        if not ok:
                            assert (d.state, d.reason, d.delta) == ("full", "invalid_input", None)
                        elif d.delta is not None:
                            assert np.isfinite(d.delta)
                            assert d.delta >= 0.0

        def growth(rounds: int) -> int:
            before = live_heap_bytes()
            run(rounds)
            return live_heap_bytes() - before

        # Warm: the history fills to its limit (10 000), buffers reach their size.
        run(5)
        # Then 20 000 and 40 000 more windows (half in each mode): a leak of L bytes a
        # window grows the heap by L·20 000 more over the second run than over the first.
        short, long = growth(5), growth(10)
        extra = 5 * len(chunks) * 2
        assert long - short < extra, (
            f"{preset}: the heap grew by {short} bytes over {extra} windows, {long} over "
            f"{2 * extra}: {(long - short) / extra:.1f} bytes a window"
        )
        assert max(short, long) < 256 << 10, f"{preset}: grew {short} then {long} bytes"
        # What was soaked is still a gate: restored from its state, it decides the next
        # windows as the soaked one does.
        for soaked in (commanded, observed):
            twin = adp.Gate(preset)
            twin.__setstate__(soaked.__getstate__())
            for chunk in chunks[:50]:
                assert twin.step(chunk) == soaked.step(chunk)


def test_many_threads_scoring_at_once() -> None:
    rng = np.random.default_rng(5)
    d, heads, kv = 256, 8, 2
    text = rng.normal(size=(12, d)).astype(np.float32)
    vision = rng.normal(size=(4, 128, d)).astype(np.float32)
    w_q = (rng.normal(size=(d, d)) / 16).astype(np.float32)
    w_k = (rng.normal(size=(kv * d // heads, d)) / 16).astype(np.float32)
    query = adp.Query.build(text, w_q, w_k, heads, kv)
    expected = [query.score(v) for v in vision]
    expected_keep = [adp.select(s, 0.5, views=[64, 64], split=[0.4, 0.6]) for s in expected]
    errors: list[BaseException] = []

    def worker(seed: int) -> None:
        try:
            for i in range(60):
                j = (seed + i) % len(vision)
                s = query.score(vision[j])
                np.testing.assert_array_equal(s, expected[j])
                keep = adp.select(s, 0.5, views=[64, 64], split=[0.4, 0.6])
                np.testing.assert_array_equal(keep, expected_keep[j])
                hidden = adp.score_hidden(text, vision[j], w_q, w_k, heads, kv)
                np.testing.assert_allclose(hidden, expected[j], rtol=1e-5, atol=1e-6)
        except BaseException as e:
            errors.append(e)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors[0]


WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    import adp

    path, windows, flushed_windows = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    gate = adp.Gate("official")
    rng = np.random.default_rng(7)
    log = adp.EpisodeLogger(path, gate=gate)
    position = np.array([0.4, 0.0, 0.2])
    log.pose(position)
    gate.observe(position)
    for w in range(windows):
        chunk = rng.normal(size=(8, 7)) * 0.01
        log.chunk(chunk)
        for action in chunk:
            position = position + action[:3]
            log.pose(position)
            gate.observe(position)
        log.decision(gate.close_window())
        if w < flushed_windows:
            log.flush()
            print("flushed", w + 1, flush=True)
    print("done", flush=True)
    time.sleep(60)
    """
)


def test_a_logger_killed_mid_episode_loses_nothing_it_flushed(
    tmp_path: Path, adp_cli: Path
) -> None:
    path = tmp_path / "killed.mcap"
    with subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path), "30", "12"],
        stdout=subprocess.PIPE,
        text=True,
    ) as child:
        flushed = 0
        assert child.stdout is not None
        for line in child.stdout:
            if line.startswith("flushed"):
                flushed = int(line.split()[1])
            if line.startswith("done"):
                break
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
    assert flushed == 12

    out = subprocess.run(
        [str(adp_cli), "replay", str(path), "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    # Exit 3: a damaged (unfinished) file whose intact part was replayed, audit agreeing.
    assert out.returncode == 3, out.stderr
    decisions = [json.loads(line) for line in out.stdout.splitlines()]
    # Every flushed window is recovered: the 12 logged decisions, replayed and audited.
    assert len(decisions) == 12, out.stderr
    assert "12 compared: all agree" in out.stderr, out.stderr
    assert "byte" in out.stderr, out.stderr
