"""``adp.EpisodeLogger`` refuses a chunk or pose stamped earlier than one it already
wrote (a clock reset mid-episode): the replay cuts windows by log time, so the log would
not replay as it was written (the replay refused such a log: "cannot be replayed in
log-time order"). Nothing is written by the refused call; what came before replays."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import adp

START = 10**12


def window(log: adp.EpisodeLogger, w: int, t0: int) -> None:
    log.chunk(np.full((8, 7), 0.01), time_ns=t0)
    for s in range(8):
        log.pose([0.01 * w + 0.001 * s, 0.0, 0.0], time_ns=t0 + s + 1)


def test_a_chunk_or_pose_earlier_than_one_written_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    with adp.EpisodeLogger(path) as log:
        log.pose([0.0, 0.0, 0.0], time_ns=START)
        for w in range(1, 16):
            window(log, w, START + 100 * w)
        last = START + 100 * 15 + 8
        with pytest.raises(adp.InvalidValueError, match=r"time_ns: 1000000000 is earlier"):
            log.chunk(np.zeros((8, 7)), time_ns=10**9)  # the clock jumped back
        with pytest.raises(adp.InvalidValueError, match="time_ns"):
            log.pose([0.0, 0.0, 0.0], time_ns=last - 1)
        log.pose([0.2, 0.0, 0.0], time_ns=last)  # the same time: in order
        log.decision(adp.Decision(2, "full", "cold_start"), time_ns=1)  # any time
        assert log.chunk(np.full((8, 7), 0.01)) == 16  # the refused calls wrote nothing
    replayed = adp.replay(path)
    assert replayed.exit_code in (0, 1), replayed.report
    assert replayed.report["chunks"] == 16
    assert replayed.report["ending"] != "damaged"
