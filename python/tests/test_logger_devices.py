"""``adp.EpisodeLogger`` onto a character device and a socket: ``/dev/null`` (and any
device whose position stays 0) takes a whole episode without a panic, the position
counted by the logger; a Unix socket is refused as a socket, not as a named pipe. Run
as root, so the devices are made with ``mknod`` (skipped without the permission)."""

from __future__ import annotations

import errno
import os
import socket
import stat
from pathlib import Path

import numpy as np
import pytest

import adp


def episode(path: Path, windows: int = 40) -> None:
    with adp.EpisodeLogger(path, overwrite=True, gate=adp.Gate()) as log:
        log.pose([0.0, 0.0, 0.0], time_ns=1)
        for w in range(1, windows + 1):
            log.chunk(np.full((8, 7), 0.01 * w), time_ns=10 * w)
            for s in range(8):
                log.pose([0.001 * s, 0.0, 0.0], time_ns=10 * w + s + 1)
            if w > 1:
                log.decision(adp.Decision(w, "full", "cold_start"), time_ns=10 * w + 9)
            log.flush()  # one chunk ended per window


def devices(tmp_path: Path) -> list[Path]:
    made = [tmp_path / "null.mcap"]
    made[0].symlink_to("/dev/null")
    for name, minor in [("null-twin.mcap", 3), ("zero-twin.mcap", 5)]:
        try:
            os.mknod(tmp_path / name, 0o666 | stat.S_IFCHR, os.makedev(1, minor))
        except PermissionError:
            continue  # not root: the link to /dev/null still runs
        made.append(tmp_path / name)
    return made


def test_a_device_whose_position_stays_0_takes_a_whole_episode(tmp_path: Path) -> None:
    for device in devices(tmp_path):
        episode(device)  # was a PanicException (a length that underflowed) in __new__
        assert os.stat(device).st_rdev in {os.makedev(1, 3), os.makedev(1, 5)}, device


def test_a_socket_is_refused_as_a_socket(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        server.bind(str(path))
        with pytest.raises(adp.LogError, match="a socket") as caught:
            adp.EpisodeLogger(path, overwrite=True)
        assert caught.value.errno == errno.ENXIO
        assert "named pipe" not in str(caught.value)
    finally:
        server.close()
    assert stat.S_ISSOCK(os.lstat(path).st_mode), "left as it was"
