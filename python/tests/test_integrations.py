"""adp.integrations.openvla_oft without upstream's code: the episode helper against a gate
fed by hand, and the refusal of models that are not OpenVLA-OFT's (the tests on real
upstream models are in openvla_oft/)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import adp

torch = pytest.importorskip("torch")

from adp.integrations import openvla_oft  # noqa: E402


def chunks(seed: int, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(0, 0.3, size=(8, 7)) * (1 + w % 3) for w in range(n)]


def test_observed_episode_closes_a_window_per_chunk() -> None:
    handle = SimpleNamespace(gate=adp.Gate("official"))
    episode = openvla_oft.Episode(handle)  # type: ignore[arg-type]
    reference = adp.Gate("official")
    position = np.array([0.4, 0.0, 0.2])
    decisions = []
    for chunk in chunks(0, 7):
        got = episode.next_chunk(position)
        if decisions or reference.open_poses:
            want = reference.close_window()
            assert got == want
            decisions.append(want)
        else:
            assert got is None  # the episode starts: window 1 opens here
            reference.observe(position.tolist())
        for action in chunk:
            position = position + 0.05 * action[:3]
            episode.executed(action, position)
            reference.observe(position.tolist())
    assert episode.decisions == decisions == reference.history
    assert len(decisions) == 6  # the last window stays open
    assert any(d.pruned for d in decisions)


def test_commanded_episode_steps_the_executed_chunk() -> None:
    handle = SimpleNamespace(gate=adp.Gate("paper"))
    episode = openvla_oft.Episode(handle)  # type: ignore[arg-type]
    assert episode.source == "commanded"
    reference = adp.Gate("paper")
    assert episode.next_chunk() is None
    previous = None
    for chunk in chunks(1, 6):
        if previous is not None:
            assert episode.next_chunk() == reference.step(previous)
        for action in chunk[:5]:  # fewer executed than predicted: those count
            episode.executed(torch.tensor(action))
        previous = chunk[:5]
    assert episode.decisions == reference.history
    assert len(episode.decisions) == 5


def test_episode_resets_the_gate_and_checks_its_inputs() -> None:
    gate = adp.Gate("official")
    gate.observe([0.0, 0.0, 0.0])
    episode = openvla_oft.Episode(SimpleNamespace(gate=gate))  # type: ignore[arg-type]
    assert gate.open_poses == 0
    assert not episode.started
    with pytest.raises(adp.InvalidValueError, match="call next_chunk before"):
        episode.executed(np.zeros(7), [0.0, 0.0, 0.0])
    with pytest.raises(adp.InvalidValueError, match="observed source needs"):
        episode.next_chunk()
    episode.next_chunk([0.0, 0.0, 0.0])
    with pytest.raises(adp.InvalidValueError, match="observed source needs"):
        episode.executed(np.zeros(7))
    with pytest.raises(adp.InputTypeError, match="position: expected numbers"):
        episode.executed(np.zeros(7), "left")
    assert episode.next_chunk([0.0, 0.0, 0.0]) is None  # nothing executed: no window


def test_attach_refuses_what_is_not_openvla_oft() -> None:
    with pytest.raises(adp.InputTypeError, match=r"OpenVLAForActionPrediction.*Linear"):
        openvla_oft.attach(torch.nn.Linear(2, 2))
    with pytest.raises(adp.InputTypeError, match="adp is not attached"):
        openvla_oft.episode(torch.nn.Linear(2, 2))
    assert openvla_oft.attachment(torch.nn.Linear(2, 2)) is None
