"""adp.EpisodeLogger and the files it writes into: an existing file is refused unless
``overwrite=True``, a named pipe is refused at once (never waited on), a failed write is
an ``adp.LogError`` with ``errno``, the path and the window not written, and a gate state
restored from a pickle is checked as the constructor would check it."""

from __future__ import annotations

import errno
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import adp

CHUNK = np.zeros((8, 7))


def test_an_existing_file_is_refused_unless_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "episode.mcap"
    with adp.EpisodeLogger(path) as log:
        log.chunk(CHUNK)
        log.pose([0.0, 0.0, 0.0])
    finished = path.read_bytes()
    # A finished episode, a file of any content, an empty file: refused, left as they were.
    other = tmp_path / "notes.mcap"
    other.write_bytes(b"not a log")
    empty = tmp_path / "empty.mcap"
    empty.touch()
    for existing, content in [(path, finished), (other, b"not a log"), (empty, b"")]:
        with pytest.raises(adp.LogError, match="overwrite=True") as caught:
            adp.EpisodeLogger(existing, gate=adp.Gate())
        assert caught.value.errno == errno.EEXIST
        assert caught.value.filename == str(existing)
        assert caught.value.window is None
        assert existing.read_bytes() == content
    # A link to an existing file is refused too; overwrite=True writes where it points.
    link = tmp_path / "link.mcap"
    link.symlink_to(other)
    with pytest.raises(adp.LogError, match="exists"):
        adp.EpisodeLogger(link)
    with adp.EpisodeLogger(link, overwrite=True) as log:
        log.chunk(CHUNK)
    assert link.is_symlink()
    assert other.read_bytes().startswith(b"\x89MCAP")
    with adp.EpisodeLogger(path, overwrite=True) as log:
        log.chunk(CHUNK)
    assert path.read_bytes() != finished
    with pytest.raises(adp.InputTypeError, match="overwrite: expected a bool"):
        adp.EpisodeLogger(tmp_path / "new.mcap", overwrite="yes")  # type: ignore[arg-type]
    assert not (tmp_path / "new.mcap").exists()


def test_a_named_pipe_is_refused_at_once(tmp_path: Path) -> None:
    # Without a reader, open() of a FIFO for writing would wait for one for ever (and
    # Ctrl-C would not reach Python): refused at once, with overwrite or without.
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    with pytest.raises(adp.LogError, match="exists"):
        adp.EpisodeLogger(fifo)
    with pytest.raises(adp.LogError, match="named pipe") as caught:
        adp.EpisodeLogger(fifo, overwrite=True)
    assert caught.value.errno == errno.ENXIO
    # With a reader the pipe opens, and is refused for not being a regular file.
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    try:
        with pytest.raises(adp.LogError, match="not a regular file"):
            adp.EpisodeLogger(fifo, overwrite=True)
    finally:
        os.close(reader)
    assert fifo.is_fifo()


def test_a_full_disk_is_a_log_error_with_errno_path_and_window(tmp_path: Path) -> None:
    # /dev/full fails every write with ENOSPC: the logger's first write (the header) is
    # refused with the errno and the path as given (a link to the device, here).
    full = tmp_path / "full.mcap"
    full.symlink_to("/dev/full")
    with pytest.raises(adp.LogError, match="No space left") as caught:
        adp.EpisodeLogger(full, overwrite=True)
    assert caught.value.errno == errno.ENOSPC
    assert caught.value.filename == str(full)
    assert caught.value.window is None
    assert "MCAP: I/O error" in str(caught.value), "the cause is kept"


def test_a_write_past_the_file_size_limit_names_the_window(tmp_path: Path) -> None:
    # A real write failure in the middle of an episode: RLIMIT_FSIZE (SIGXFSZ ignored)
    # makes the write that crosses the limit fail with EFBIG. The error names the window
    # not written; what flush() wrote before is replayed.
    script = """
import errno, resource, signal, sys
import numpy as np
import adp

signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))
log = adp.EpisodeLogger(sys.argv[1], compression="none")
rng = np.random.default_rng(0)
log.pose([0.0, 0.0, 0.0])
flushed = 0
try:
    for w in range(1, 10_000):
        log.chunk(rng.normal(size=(8, 7)) * 0.01)
        for k in range(8):
            log.pose([0.001 * w, 0.001 * k, 0.0])
        log.flush()
        flushed = w
except adp.LogError as e:
    print(e.errno == errno.EFBIG, e.window, flushed, e.filename == sys.argv[1])
    sys.exit(0)
sys.exit(1)
"""
    path = tmp_path / "limited.mcap"
    out = subprocess.run(
        [sys.executable, "-c", script, str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    efbig, window, flushed, same_path = out.stdout.split()
    assert efbig == "True"
    assert same_path == "True"
    assert int(window) == int(flushed) + 1, "the window whose chunk was not written"
    assert int(flushed) >= 3
    r = adp.replay(path)
    assert r.report["ending"] == "damaged"
    assert len(r.decisions) >= int(flushed) - 1


def state_of(gate: adp.Gate) -> dict[str, object]:
    state: dict[str, object] = json.loads(gate.__getstate__())
    return state


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("window", 2**64 - 1, "window"),
        ("window", 2**63, "window"),
        ("rotation", [0.0] * 9, "rigid"),
        ("rotation", [-1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], "rigid"),
        # JSON holds no NaN (the Rust tests restore one through serde): an EMA above every
        # δ seen, and a negative one.
        ("ema", 1e300, "EMA"),
        ("ema", -1.0, "EMA"),
    ],
)
def test_a_pickled_gate_state_is_checked_on_restore(field: str, value: object, match: str) -> None:
    gate = adp.Gate("official-avg")
    for d in (0.1, 0.3, 0.2):
        gate.decide(d)
    state = state_of(gate)
    inner = state["gate"]
    assert isinstance(inner, dict)
    inner["history"] = []
    if field == "rotation":
        inner["pose"]["rotation"] = value
    elif field == "ema":
        inner["rule"]["ema"] = value
    else:
        inner[field] = value
    blob = json.dumps(state).encode()
    restored = pickle.loads(pickle.dumps(gate))
    assert restored.decide(0.5).window == gate.decide(0.5).window  # a real state restores
    with pytest.raises(adp.AdpError, match=match):
        adp.Gate().__setstate__(blob)
