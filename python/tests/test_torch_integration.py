"""adp.torch.integration, the integration kit: settings, the object that runs, instance
patches, the call check, and episodes recorded to MCAP, replayed by adp.replay and the
adp-cli command with an audit that agrees on every window (the scoring layer and the
weights' versions are in test_torch_config.py; the kit's use on real OpenVLA-OFT models
is in openvla_oft/)."""

from __future__ import annotations

import copy
import errno
import gc
import json
import pickle
import subprocess
import sys
from pathlib import Path
from typing import Any, Optional

import numpy as np
import pytest

import adp

torch = pytest.importorskip("torch")

from adp.torch import integration as kit  # noqa: E402

# --- settings ------------------------------------------------------------------------


def test_selector_settings_from_gate_config_and_overrides() -> None:
    s = kit.selector_settings()
    assert s.gate.config == adp.Gate("official").config
    assert (s.ratio, s.split, s.layer) == (0.75, None, 0)
    reference = {"qk_keep_ratio": 0.3, "qk_keep_split": "0.25:0.75", "qk_layer": 2}
    s = kit.selector_settings(config=reference)
    assert (s.ratio, s.split, s.layer) == (0.3, [0.25, 0.75], 2)
    s = kit.selector_settings(config=reference, ratio=1.5, split=[0.5, 0.5])
    assert (s.ratio, s.split) == (1.5, [0.5, 0.5])  # ρ ≥ 1 is allowed: nothing dropped
    gate = adp.Gate("paper")
    assert kit.selector_settings(gate=gate).gate is gate
    with pytest.raises(adp.InvalidValueError, match="gate, config: pass one"):
        kit.selector_settings(gate=gate, config=reference)
    with pytest.raises(adp.InputTypeError, match=r"gate: expected an adp\.Gate"):
        kit.selector_settings(gate="official")  # type: ignore[arg-type]
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(adp.InvalidValueError, match=r"ratio: must be finite and > 0"):
            kit.selector_settings(ratio=bad)
    with pytest.raises(adp.InputTypeError, match="ratio: expected a number"):
        kit.selector_settings(ratio=True)  # type: ignore[arg-type]


def test_to_host_and_to_vector() -> None:
    t = torch.tensor([1.0, 2.0], dtype=torch.bfloat16)
    host = kit.to_host(t)
    assert isinstance(host, np.ndarray)
    assert host.dtype == np.float64
    assert kit.to_host([1, 2]) == [1, 2]
    assert kit.to_vector(torch.ones(1, 3), "position") == [1.0, 1.0, 1.0]
    with pytest.raises(adp.InputTypeError, match="position: expected numbers"):
        kit.to_vector("left", "position")


def test_close_window_follows_the_source() -> None:
    observed = adp.Gate("official")
    observed.observe([0.0, 0.0, 0.0])
    observed.observe([0.1, 0.0, 0.0])
    assert kit.close_window(observed).window == 2
    commanded = adp.Gate("paper")
    with pytest.raises(adp.InvalidValueError, match="commanded source needs"):
        kit.close_window(commanded)
    assert kit.close_window(commanded, np.zeros((8, 7))).window == 2


# --- the object that runs ------------------------------------------------------------


class Policy(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.lin = torch.nn.Linear(2, 2)

    def select_action(self, x: Any) -> Any:
        return self.lin(x)


class Proxy(torch.nn.Module):
    """Forwards the attributes it lacks to the wrapped policy (as PEFT's PeftModel and
    torch.compile's OptimizedModule do)."""

    def __init__(self, inner: Any) -> None:
        super().__init__()
        self.inner = inner

    def __getattr__(self, name: str) -> Any:
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(self.inner, name)


def test_resolve_model_follows_wrappers_to_the_object_that_runs() -> None:
    policy = Policy()
    assert kit.resolve_model(policy, "select_action") == kit.Resolved(policy, "")
    assert kit.resolve_model(policy.select_action, "select_action").model is policy
    with pytest.raises(adp.InputTypeError, match="its bound method train"):
        kit.resolve_model(policy.train, "select_action")
    compiled = torch.compile(policy)  # nothing is compiled until it is called
    assert type(compiled).__name__ == "OptimizedModule"
    assert kit.resolve_model(compiled, "select_action").model is policy
    nested = Proxy(Proxy(compiled))
    found = kit.resolve_model(nested, "select_action")
    assert found.model is policy
    assert found.path == ".select_action.__self__"  # the bound method names its object
    # An object without the method is returned as it is, and a hint names what it wraps.
    plain = torch.nn.Sequential(policy)
    assert kit.resolve_model(plain, "select_action").model is plain
    dp = torch.nn.DataParallel(policy)
    assert kit.wrapper_hint(dp, "select_action") == (
        "; it wraps a Policy in .module: attach to that"
    )
    assert kit.wrapper_hint(torch.nn.Sequential(torch.nn.Linear(1, 1)), "select_action") == ""
    # A patch is followed to the object it patches.
    patches = kit.Patches()
    patches.add(policy, "select_action", policy.select_action)
    assert kit.resolve_model(Proxy(policy), "select_action").model is policy
    patches.restore()


# --- patches -------------------------------------------------------------------------


def test_patches_restore_exactly_and_refuse_copies() -> None:
    policy = Policy()
    before = dict(vars(policy))
    patches = kit.Patches()
    calls = []

    def wrapper(x: Any) -> Any:
        calls.append(x)
        return original(x)

    original = policy.select_action
    patch = patches.add(policy, "select_action", wrapper)
    assert policy.select_action is patch
    assert patch.__wrapped__ == original  # type: ignore[attr-defined]
    assert patch.__name__ == "select_action"  # type: ignore[attr-defined]
    x = torch.ones(1, 2)
    assert torch.equal(policy.select_action(x), policy.lin(x))
    assert len(calls) == 1
    assert patches.active
    copiers = ((copy.copy, "copy"), (copy.deepcopy, "deepcopy"), (pickle.dumps, "pickle"))
    for copier, what in copiers:
        with pytest.raises(adp.InvalidValueError, match=f"{what}: adp is attached to this Policy"):
            copier(policy)
    # A later patch on top of ours: restoring would drop it, so it is refused.
    policy.select_action = lambda x: patch(x)
    with pytest.raises(adp.InvalidValueError, match="select_action: replaced on"):
        patches.restore()
    policy.select_action = patch
    patches.restore()
    patches.restore()  # idempotent
    assert not patches.active
    assert vars(policy).keys() == before.keys()
    assert copy.deepcopy(policy) is not policy  # copies work again
    shallow = copy.copy(policy)
    assert "select_action" not in vars(shallow)
    assert "__reduce_ex__" not in vars(shallow)


def test_patches_hold_their_objects_weakly() -> None:
    import weakref

    policy = Policy()
    patches = kit.Patches()
    patches.add(policy, "select_action", policy.select_action)
    ref = weakref.ref(policy)
    del policy
    gc.collect()
    assert ref() is None
    assert not patches.active
    patches.restore()


# --- calls ---------------------------------------------------------------------------


def test_a_pruned_call_that_never_reached_the_vision_path_raises() -> None:
    calls = kit.Calls()
    assert calls.current() is None
    with calls.run(True, "never reached") as call:
        assert calls.current() is call
        with calls.run(False, "inner") as inner:  # a nested call is its own
            assert calls.current() is inner
            inner.reach(dropped=False)
        assert calls.current() is call
        call.reach(dropped=True)
        call.reach(dropped=True)  # counted once
    assert calls.current() is None
    assert (calls.forwards, calls.pruned_forwards) == (2, 1)
    with calls.run(False, "full calls need not reach it"):
        pass
    unreached = "never reached: patched another object"
    with pytest.raises(adp.InputTypeError, match=unreached), calls.run(True, unreached):
        pass
    # An error inside the call is the error that comes out.
    with pytest.raises(KeyError), calls.run(True, "never reached"):
        raise KeyError("upstream's")
    assert (calls.forwards, calls.pruned_forwards) == (2, 1)


# --- episodes and their record ------------------------------------------------------


class Arm:
    """A simulated arm: the end effector moves by the commanded translation, slower and
    faster in turns, so that the gate sees both full and pruned windows."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.position = np.array([0.4, 0.0, 0.2])

    def chunk(self, w: int) -> np.ndarray:
        scale = 0.02 if w % 4 < 2 else 0.3
        chunk = self.rng.normal(0.0, scale, size=(8, 7))
        chunk[:, 6] = np.sign(chunk[:, 6])
        return chunk

    def step(self, action: np.ndarray) -> np.ndarray:
        self.position = self.position + 0.05 * np.clip(action[:3], -1, 1)
        return self.position.copy()


def replayed(path: Path, **options: Any) -> Any:
    r = adp.replay(path, **options)
    assert r.outcome == "success", r.report
    return r


def cli_replay(path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """The wheel's ``adp-cli`` (the Rust command line in the extension)."""
    run = "import sys; from adp._cli import main; main(['adp-cli'] + sys.argv[1:])"
    return subprocess.run(
        [sys.executable, "-c", run, "replay", str(path), *args],
        capture_output=True,
        text=True,
        check=False,
    )


def run_episode(
    gate: adp.Gate, path: Path, seed: int, chunks: int, executed: int = 8, **kw: Any
) -> tuple[kit.Episode, list[np.ndarray]]:
    """A policy loop as upstream's run_episode: next_chunk when the queue is empty, the
    predicted chunk, then `executed` actions with the position after each; the episode
    and the executed chunks."""
    arm = Arm(seed)
    episode = kit.Episode(gate, logger=path, task="pick up the bowl", **kw)
    ran = []
    for w in range(chunks):
        episode.next_chunk(arm.position)
        chunk = arm.chunk(w)
        episode.predicted(chunk)
        for action in chunk[:executed]:
            episode.executed(action, arm.step(action))
        ran.append(chunk[:executed])
    episode.end()
    return episode, ran


def logged(path: Path, topic: str) -> list[Any]:
    """The JSON messages of ``topic`` in the log, in log-time order."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


@pytest.mark.parametrize(("preset", "executed"), [("official", 8), ("paper", 8), ("paper", 5)])
def test_a_recorded_episode_replays_and_the_audit_agrees_on_every_window(
    tmp_path: Path, preset: str, executed: int
) -> None:
    gate = adp.Gate(preset)
    path = tmp_path / "deep" / "episode.mcap"  # missing folders are made
    episode, ran = run_episode(gate, path, seed=1, chunks=12, executed=executed)
    assert episode.ended
    assert episode.logger is not None
    assert episode.logger.closed
    decisions = episode.decisions
    assert len(decisions) == 11  # the last window stays open, as in the reference loop
    assert {d.state for d in decisions} == {"full", "pruned"}
    r = replayed(path, preset=preset)
    assert r.report["audit"] == "agrees"
    assert r.decisions[: len(decisions)] == decisions  # decision by decision, δ included
    # The last window is in the log too: the replay decides it, the run never did.
    assert len(r.decisions) == len(decisions) + 1
    out = cli_replay(path, "--preset", preset)
    assert out.returncode == 0, out.stderr
    assert (
        f"{len(decisions)} logged decisions, {len(decisions)} compared: all agree"
        in out.stdout + out.stderr
    )
    # The chunks are the executed actions, bit for bit; a pose after each.
    chunks = logged(path, "/adp/actions")
    assert [c["actions"] for c in chunks] == [c.tolist() for c in ran]
    steps = [p["step"] for p in logged(path, "/adp/ee_pose")]
    assert steps == list(range(12 * executed + 1))
    # The log's metadata: the task, the gate's configuration.
    from mcap.reader import make_reader

    meta: dict[str, str] = {}
    with path.open("rb") as f:
        for record in make_reader(f).iter_metadata():  # later records add keys
            meta.update(record.metadata if record.name == "adp" else {})
    assert meta["task"] == "pick up the bowl"
    assert json.loads(meta["config"])["source"] == gate.config["source"]


def test_a_replay_with_another_gate_disagrees(tmp_path: Path) -> None:
    """The audit is not vacuous: the same log replayed with another rule mismatches."""
    path = tmp_path / "episode.mcap"
    run_episode(adp.Gate("official"), path, seed=2, chunks=12)
    r = adp.replay(path, preset="official-avg")
    assert r.report["audit"] == "mismatch"
    assert cli_replay(path, "--preset", "official-avg").returncode == 1


def test_one_pose_per_request_makes_the_windows(tmp_path: Path) -> None:
    """A server sees one observation per request: next_chunk(position) alone closes each
    window (the chunk counted as executed whole), as a gate fed those poses decides."""
    for preset in ("official", "paper"):
        arm = Arm(3)
        path = tmp_path / f"{preset}.mcap"
        episode = kit.Episode(adp.Gate(preset), logger=path, task="serve")
        reference = adp.Gate(preset)
        want = []
        previous = np.zeros((8, 7))
        for w in range(10):
            got = episode.next_chunk(arm.position)
            if w:
                if preset == "official":
                    reference.observe(arm.position.tolist())
                    want.append(reference.close_window())
                else:
                    want.append(reference.step(previous))
                assert got == want[-1]
            elif preset == "official":
                reference.observe(arm.position.tolist())
            previous = arm.chunk(w)
            episode.predicted(previous)
            for action in previous:  # the client runs the chunk; the server sees none
                arm.step(action)
        episode.end()
        assert episode.decisions == want == reference.history
        r = replayed(path, preset=preset)
        assert r.report["audit"] == "agrees"
        assert r.decisions[: len(want)] == want


def test_positions_at_next_chunk_count_once(tmp_path: Path) -> None:
    """A position that executed() already reported is not a second pose; one the arm
    reached since is the window's last; with nothing run since, window 1 restarts."""
    gate = adp.Gate("official")
    episode = kit.Episode(gate, logger=tmp_path / "e.mcap")
    assert episode.next_chunk([0.0, 0.0, 0.0]) is None
    assert episode.next_chunk([1.0, 0.0, 0.0]) is None  # nothing ran: window 1 restarts
    assert gate.open_poses == 1
    episode.predicted(np.zeros((8, 7)))
    for i in range(8):
        episode.executed(np.zeros(7), [1.0, 0.0, 0.01 * (i + 1)])
    assert gate.open_poses == 9
    d = episode.next_chunk([1.0, 0.0, 0.08])  # the last reported position: no new pose
    assert d is not None
    assert d.delta == pytest.approx(0.08)
    for _ in range(8):
        episode.executed(np.zeros(7), [1.0, 0.0, 0.08])
    d = episode.next_chunk([1.0, 0.0, 0.5])  # the arm moved since: the window's last pose
    assert d is not None
    assert d.delta == pytest.approx(0.42)
    assert episode.next_chunk([2.0, 0.0, 0.0]) is None  # nothing ran: not a pose
    episode.predicted(np.zeros((8, 7)))
    d = episode.next_chunk([1.0, 0.0, 0.6])
    assert d is not None
    assert d.delta == pytest.approx(0.1)
    episode.end()  # window 5 never ran: its decision is not logged
    r = replayed(tmp_path / "e.mcap")
    assert r.report["audit"] == "agrees"
    assert r.report["logged"] == r.report["compared"] == 2
    # The replay cannot close window 4 either: the log's last, one pose after its chunk.
    assert r.decisions == episode.decisions[:2]


def test_a_logger_given_and_the_end_of_an_episode(tmp_path: Path) -> None:
    path = tmp_path / "given.mcap"
    gate = adp.Gate("official")
    logger = adp.EpisodeLogger(path, gate=gate)
    with kit.Episode(gate, logger=logger, task="stack", metadata={"robot": "sim"}) as episode:
        episode.next_chunk([0.0, 0.0, 0.0])
        episode.predicted(np.zeros((8, 7)))
        for i in range(8):
            episode.executed(np.zeros(7), [0.0, 0.0, 0.01 * i])
        assert episode.logger is logger
    assert logger.closed  # the episode ended: its logger is closed, its window written
    with pytest.raises(adp.InvalidValueError, match="next_chunk: the episode has ended"):
        episode.next_chunk([0.0, 0.0, 0.0])
    with pytest.raises(adp.InvalidValueError, match="is closed; one logger per episode"):
        kit.Episode(gate, logger=logger)
    r = replayed(path)
    assert len(r.decisions) == 1  # the open window, decided by the replay alone
    assert r.report["audit"] is None  # no decision logged: nothing to audit


def test_an_episode_dropped_without_end_still_closes_its_log(tmp_path: Path) -> None:
    path = tmp_path / "dropped.mcap"
    episode: Optional[kit.Episode] = kit.Episode(adp.Gate("paper"), logger=path)
    assert episode is not None
    episode.next_chunk()
    for action in Arm(4).chunk(0):
        episode.executed(action)
    del episode
    gc.collect()
    r = replayed(path, preset="paper")
    assert len(r.decisions) == 1
    assert r.report["ending"] == "intact"


def test_an_existing_log_is_refused_unless_overwrite(tmp_path: Path) -> None:
    """A rerun must not lose the run before it: the same path is refused (errno EEXIST,
    the file as it was) unless overwrite=True, which replaces it with the new run."""
    path = tmp_path / "runs" / "e.mcap"

    def run(step: float, **overwrite: Any) -> kit.Episode:
        episode = kit.Episode(adp.Gate("official"), logger=path, task="t", **overwrite)
        episode.next_chunk([0.0, 0.0, 0.0])
        episode.predicted(np.zeros((8, 7)))
        for i in range(1, 9):
            episode.executed(np.zeros(7), [0.0, 0.0, step * i])
        episode.next_chunk([0.0, 0.0, step * 8])
        episode.end()
        return episode

    first = run(0.01)
    before = path.read_bytes()
    for kwargs in ({}, {"overwrite": False}):
        with pytest.raises(adp.LogError, match="overwrite=True") as caught:
            run(0.05, **kwargs)
        assert caught.value.errno == errno.EEXIST
        assert caught.value.filename == str(path)
        assert path.read_bytes() == before
    with pytest.raises(adp.InputTypeError, match="overwrite: expected a bool, got str"):
        kit.Episode(adp.Gate("official"), logger=path, overwrite="yes")  # type: ignore[arg-type]
    assert path.read_bytes() == before
    # A refused episode leaves the caller's gate as it was.
    busy = adp.Gate("paper")
    busy.step(np.full((8, 7), 0.01))
    with pytest.raises(adp.LogError):
        kit.Episode(busy, logger=path)
    assert len(busy.history) == 1
    second = run(0.05, overwrite=np.True_)  # as EpisodeLogger takes it
    r = replayed(path)  # the new run's motion, not the first's
    assert r.decisions[0].delta == second.decisions[0].delta == pytest.approx(0.4)
    assert first.decisions[0].delta == pytest.approx(0.08)


def test_episode_errors(tmp_path: Path) -> None:
    gate = adp.Gate("official")
    with pytest.raises(adp.InputTypeError, match=r"gate: expected an adp\.Gate"):
        kit.Episode("official")  # type: ignore[arg-type]
    with pytest.raises(adp.InputTypeError, match=r"logger: expected an adp\.EpisodeLogger"):
        kit.Episode(gate, logger=3)
    with pytest.raises(adp.InputTypeError, match="task: expected a string"):
        kit.Episode(gate, task=3)  # type: ignore[arg-type]
    episode = kit.Episode(gate)
    episode.predicted(np.zeros((8, 7)))  # before the start: ignored
    episode.next_chunk([0.0, 0.0, 0.0])
    with pytest.raises(adp.ShapeError, match=r"actions: expected a predicted chunk .* \(8, 6\)"):
        episode.predicted(np.zeros((8, 6)))
    with pytest.raises(adp.ShapeError, match="action: expected 7 values"):
        episode.executed(np.zeros(6), [0.0, 0.0, 0.0])
    with pytest.raises(adp.InputTypeError, match="action: expected numbers"):
        episode.executed("stop", [0.0, 0.0, 0.0])


def test_log_path() -> None:
    assert kit.log_path("logs/{episode:03d}.mcap", episode=7, task=None) == Path("logs/007.mcap")
    got = kit.log_path("logs/{task}/{episode}.mcap", episode=1, task="pick up/the bowl?")
    assert got == Path("logs/pick up_the bowl_/1.mcap")
    assert kit.log_path("{task}.mcap", episode=1, task=None) == Path("task.mcap")
    with pytest.raises(adp.InvalidValueError, match=r"not a pattern of \{episode\} and \{task\}"):
        kit.log_path("logs/{run}.mcap", episode=1, task=None)
    with pytest.raises(adp.InputTypeError, match="log: expected a path pattern"):
        kit.log_path(3, episode=1, task=None)  # type: ignore[arg-type]
