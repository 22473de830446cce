"""What ``adp.replay`` reads from: a path that is not a regular file (a named pipe, a
device) is refused at once instead of blocking in ``open()``, and a file object whose
``read(n)`` returns more than ``n`` bytes loses none of them."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import adp

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pick_place.mcap"


def test_a_named_pipe_path_is_refused_without_blocking(tmp_path: Path) -> None:
    # No writer ever opens the pipe: open() for reading would wait for ever. Run in a
    # child, whose exit and output are the verdict; no clock bounds it (a regression
    # hangs, which the harness's own timeout ends).
    fifo = tmp_path / "episode.mcap"
    os.mkfifo(fifo)
    link = tmp_path / "link.mcap"
    link.symlink_to(fifo)
    script = """
import sys, adp
for p in sys.argv[1:]:
    try:
        adp.replay(p)
    except adp.LogError as e:
        print("refused", "not a regular file" in str(e))
"""
    out = subprocess.run(
        [sys.executable, "-c", script, str(fifo), str(link), "/dev/zero"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[:3] == ["refused True"] * 3
    # The pipe's bytes can still be replayed through a file object, read once.
    assert fifo.is_fifo()


def test_a_path_is_opened_once_and_read_through_that_handle(tmp_path: Path) -> None:
    """The file adp.replay checked is the file it reads: the path is swapped for another
    log (then for a named pipe) after adp.replay opened it and before it reads (from the
    config note's warning, raised in between); the replay reads what it opened."""
    path = tmp_path / "episode.mcap"
    path.write_bytes(EXAMPLE.read_bytes())
    reference = {"decision_method": "adjacent", "L_eff": 0.15}  # L_eff: a note
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = [d.delta for d in adp.replay(EXAMPLE, config=reference).decisions]
        other = tmp_path / "other.mcap"
        with adp.EpisodeLogger(other) as log:  # another episode: one chunk of other motion
            log.pose([0.0, 0.0, 0.0])
            log.chunk(np.full((8, 7), 0.02))
            for i in range(1, 9):
                log.pose([0.02 * i, 0.0, 0.0])
        assert [d.delta for d in adp.replay(other, config=reference).decisions] != expected

    def swap_for_other(*_: object, **__: object) -> None:
        os.replace(other, path)

    def swap_for_pipe(*_: object, **__: object) -> None:
        path.unlink()
        os.mkfifo(path)  # no writer: reading it would block

    for swap in (swap_for_other, swap_for_pipe):
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = swap
            r = adp.replay(path, config=reference)
        assert [d.delta for d in r.decisions] == expected
        assert r.report["path"] == str(path)
        path.unlink()
        path.write_bytes(EXAMPLE.read_bytes())


class Generous(io.RawIOBase):
    """A stream whose read(n) returns up to `extra` bytes more than asked, as some
    wrappers (decompressors, network streams) do."""

    def __init__(self, data: bytes, extra: int) -> None:
        self.data, self.at, self.extra, self.oversized = data, 0, extra, 0

    def readable(self) -> bool:
        return True

    def read(self, n: int = -1) -> bytes:  # type: ignore[override]
        size = len(self.data) - self.at if n < 0 else n + self.extra
        piece = self.data[self.at : self.at + size]
        self.at += len(piece)
        self.oversized += len(piece) > n >= 0
        return piece


@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """An episode of a few MB (the replay reads a file object 1 MiB at a time)."""
    path = tmp_path_factory.mktemp("long") / "long.mcap"
    gate = adp.Gate("official")
    rng = np.random.default_rng(7)
    with adp.EpisodeLogger(path, gate=gate, compression="none") as log:
        position = np.zeros(3)
        log.pose(position)
        gate.observe(position)
        for _ in range(1500):
            chunk = rng.normal(size=(8, 7)) * 0.01
            log.chunk(chunk)
            for action in chunk:
                position = position + action[:3]
                log.pose(position)
                gate.observe(position)
            log.decision(gate.close_window())
    data = path.read_bytes()
    assert len(data) > 3 << 20
    return data


@pytest.mark.parametrize("extra", [1, 7, 4096, 1 << 20])
def test_a_read_returning_more_than_asked_loses_nothing(extra: int, long_log: bytes) -> None:
    data = long_log
    expected = adp.replay(data, label="x").report
    stream = Generous(data, extra)
    got = adp.replay(stream, label="x").report
    assert stream.oversized > 0, "the stream did return more than asked"
    assert got["ending"] == "intact"
    assert got == expected
    assert got["audit"] == "agrees"


def test_a_config_pipe_with_no_writer_is_refused_not_waited_on(tmp_path: Path) -> None:
    # It blocked in open(), Ctrl-C ignored; a regression hangs (the harness's timeout).
    fifo = tmp_path / "prune_v2_config.json"
    os.mkfifo(fifo)
    with pytest.raises(adp.ConfigError, match="nothing to read"):
        adp.replay(EXAMPLE, config=fifo)
    with pytest.raises(adp.ConfigError, match="nothing to read"):
        adp.Gate.from_config(fifo)
