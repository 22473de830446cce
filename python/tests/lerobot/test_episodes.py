"""The gate's side of a LeRobot rollout: positions read in the robot's units through the
policy's own normalisation, the commanded source, batched environments, and the record
that ``adp-cli replay`` audits window by window."""

from __future__ import annotations

import errno
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import torch

import adp
from adp.integrations import lerobot as adp_lerobot
from adp.integrations.lerobot._stats import Statistics

STATS = {
    "observation.state": {
        "mean": [0.4, -0.1, 1.0, 0.0, 0.0, 0.0, 0.02, -0.02],
        "std": [0.2, 0.1, 0.3, 1.0, 1.0, 1.0, 0.01, 0.01],
        "min": [-1.0] * 8,
        "max": [1.0, 2.0, 3.0, 1.0, 1.0, 1.0, 0.04, 0.0],
        "q01": [-0.5] * 8,
        "q99": [0.5, 1.5, 2.5, 1.0, 1.0, 1.0, 0.04, 0.0],
        "q10": [-0.2] * 8,
        "q90": [0.2, 1.2, 2.2, 1.0, 1.0, 1.0, 0.04, 0.0],
    },
    # both give a·0.5 for a normalised action a (π0.5 reads actions by quantiles)
    "action": {"mean": [0.0] * 7, "std": [0.5] * 7, "q01": [-0.5] * 7, "q99": [0.5] * 7},
}


@pytest.mark.parametrize("mode", ["MEAN_STD", "MIN_MAX", "QUANTILES", "QUANTILE10", "IDENTITY"])
def test_statistics_invert_lerobots_normaliser(mode: str) -> None:
    from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
    from lerobot.processor import NormalizerProcessorStep, UnnormalizerProcessorStep

    features = {"observation.state": PolicyFeature(FeatureType.STATE, (8,))}
    norm_map = {FeatureType.STATE: NormalizationMode(mode)}
    stats = {"observation.state": {k: np.array(v) for k, v in STATS["observation.state"].items()}}
    step = NormalizerProcessorStep(features=features, norm_map=norm_map, stats=stats)
    raw = torch.tensor([[0.3, 0.05, 1.2, 0.1, -0.2, 0.3, 0.03, -0.01]])
    normalised = step._normalize_observation({"observation.state": raw}, inverse=False)
    ours = Statistics.from_source(step, None)
    assert ours is not None
    back = ours.unnormalize("observation.state", "STATE", normalised["observation.state"].numpy())
    np.testing.assert_allclose(back, raw.numpy(), rtol=1e-5, atol=1e-6)
    theirs = UnnormalizerProcessorStep(features=features, norm_map=norm_map, stats=stats)
    inverse = theirs._normalize_observation(normalised, inverse=True)["observation.state"]
    np.testing.assert_allclose(back, inverse.numpy(), rtol=1e-5, atol=1e-6)


def _preprocessor(policy: Any) -> Any:
    """SmolVLA's preprocessor (its tokenizer is the tests' SmolVLM2 folder); π0's
    normaliser step alone (its preprocessor's tokenizer is PaliGemma's, on the Hub)."""
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.processor import NormalizerProcessorStep

    config = policy.config
    if type(policy).__name__ == "SmolVLAPolicy":
        pre, _ = make_pre_post_processors(config, dataset_stats=STATS)
        return pre
    features = {**config.input_features, **config.output_features}
    return NormalizerProcessorStep(
        features=features, norm_map=config.normalization_mapping, stats=STATS
    )


def test_pose_indices_are_read_in_metres_through_the_preprocessor(
    lr: SimpleNamespace,
) -> None:
    policy = lr.pi("pi0", seed=2)
    pre = _preprocessor(policy)
    handle = adp_lerobot.attach(policy, pose=[0, 1, 2], stats=pre)
    reference = adp.Gate("official")
    raw = np.array([0.41, -0.12, 1.05, 0, 0, 0, 0.02, -0.02])
    policy.reset()
    for step in range(9):
        state = raw + 0.01 * step * np.array([1, 2, -1, 0, 0, 0, 0, 0])
        reference.observe(state[:3].tolist())
        if step and step % 4 == 0:
            reference.close_window()
        batch = lr.batch(policy, seed=step)
        mean = np.array(STATS["observation.state"]["mean"])
        std = np.array(STATS["observation.state"]["std"])
        batch["observation.state"] = torch.tensor((state - mean) / std, dtype=torch.float32)[None]
        with torch.inference_mode():
            policy.select_action(batch)
    got = handle.decisions[0]
    assert len(got) == 2
    for ours, want in zip(got, reference.history):
        assert ours.state == want.state
        assert ours.delta == pytest.approx(want.delta, rel=1e-6, abs=1e-9)
    handle.detach()
    # the dataset's statistics with the config's modes read the same
    assert Statistics.from_source(STATS, policy.config) is not None
    with pytest.raises(adp.InputTypeError, match="stats"):
        adp_lerobot.attach(policy, pose=[0, 1, 2], stats=42)
    with pytest.raises(adp.ConfigError, match="lack"):
        adp_lerobot.attach(policy, pose=[0, 1, 2], stats={"observation.state": {"mean": [0] * 8}})


def test_the_commanded_source_reads_the_executed_actions_unnormalised(
    lr: SimpleNamespace,
) -> None:
    policy = lr.pi("pi05", seed=4)
    pre = _preprocessor(policy)
    handle = adp_lerobot.attach(policy, gate=adp.Gate("paper"), stats=pre)
    assert handle.gate.config["source"] == "commanded"
    executed = []
    policy.reset()
    for step in range(12):
        with torch.inference_mode():
            executed.append(policy.select_action(lr.batch(policy, seed=step)).numpy()[0] * 0.5)
    reference = adp.Gate("paper")
    for w in range(2):
        reference.step(np.stack(executed[4 * w : 4 * w + 4]).astype(np.float64))
    got = handle.decisions[0]
    assert [d.delta for d in got] == pytest.approx([d.delta for d in reference.history])
    handle.detach()
    # actions that are not 7 wide need a mapping; a normalised action needs the stats
    with pytest.raises(adp.ConfigError, match="normalised"):
        adp_lerobot.attach(policy, gate=adp.Gate("paper"))
    mapped = adp_lerobot.attach(
        policy, gate=adp.Gate("paper"), actions=lambda a: torch.zeros(a.shape[0], 7)
    )
    policy.reset()
    for step in range(8):
        with torch.inference_mode():
            policy.select_action(lr.batch(policy, seed=step))
    assert [d.delta for d in mapped.decisions[0]] == [0.0]
    mapped.detach()


def _adp_cli() -> str:
    return str(Path(sys.executable).with_name("adp-cli"))


def test_a_logged_batched_rollout_replays_and_its_audit_agrees(
    lr: SimpleNamespace, tmp_path: Path
) -> None:
    """Two environments, two episodes: one file each, replayed by adp-cli, whose audit
    agrees on every window."""
    policy = lr.smolvla(seed=6)
    pre = _preprocessor(policy)
    pattern = str(tmp_path / "ep{episode}_env{env}.mcap")
    config = tmp_path / "prune_v2_config.json"  # the reference's defaults: the mean rule
    config.write_text(json.dumps({"qk_keep_ratio": 0.5, "decision_method": "avg"}))
    handle = adp_lerobot.attach(policy, config=config, pose=[0, 1, 2], stats=pre, logger=pattern)
    rng = np.random.default_rng(0)
    for _episode in range(2):
        policy.reset()
        position = np.array([[0.4, 0.0, 1.0], [0.3, 0.1, 1.1]])
        for step in range(4 * 6 + 2):  # the last window (2 actions) never closes
            batch = lr.batch(policy, size=2, seed=step)
            state = np.zeros((2, 8))
            state[:, :3] = position
            mean = np.array(STATS["observation.state"]["mean"])
            std = np.array(STATS["observation.state"]["std"])
            batch["observation.state"] = torch.tensor((state - mean) / std, dtype=torch.float32)
            with torch.inference_mode():
                action = policy.select_action(batch)
            assert action.shape == (2, 7)
            position = position + rng.normal(0, 0.01 * (1 + step % 3), (2, 3))
        assert [len(d) for d in handle.decisions] == [6, 6]
    handle.detach()
    files = sorted(p.name for p in tmp_path.glob("*.mcap"))
    assert files == ["ep1_env0.mcap", "ep1_env1.mcap", "ep2_env0.mcap", "ep2_env1.mcap"]
    pruned = 0
    for name in files:
        report = tmp_path / f"{name}.jsonl"
        command = [_adp_cli(), "replay", str(tmp_path / name), "--config", str(config)]
        out = subprocess.run(
            [*command, "--report", str(report)],
            capture_output=True,
            text=True,
            check=False,
        )
        assert out.returncode == 0, out.stderr
        row = json.loads(report.read_text().splitlines()[0])
        assert (row["audit"], row["logged"], row["compared"]) == ("agrees", 6, 6), row
        replayed = adp.replay(str(tmp_path / name), config=str(config))
        pruned += sum(d.pruned for d in replayed.decisions[:6])
    assert 0 < pruned < 24  # the gate decided both ways


def test_a_rerun_refuses_the_logs_it_would_replace_unless_overwrite(
    lr: SimpleNamespace, tmp_path: Path
) -> None:
    """The second run of the same pattern stops at its first call with errno EEXIST and
    the first run's log intact; with overwrite=True it replaces the log."""
    policy = lr.smolvla(seed=8)
    pattern = str(tmp_path / "ep{episode}.mcap")
    position = lambda b: b["observation.state"][:, :3]  # noqa: E731

    def run(**overwrite: Any) -> Any:
        handle = adp_lerobot.attach(policy, pose=position, logger=pattern, stats=STATS, **overwrite)
        try:
            policy.reset()
            for step in range(9):
                with torch.inference_mode():
                    policy.select_action(lr.batch(policy, seed=step))
            policy.reset()  # ends the episode: its log is complete
        finally:
            handle.detach()
        return handle

    run()
    log = tmp_path / "ep1.mcap"
    before = log.read_bytes()
    with pytest.raises(adp.LogError, match="overwrite=True") as caught:
        run()
    assert caught.value.errno == errno.EEXIST
    assert log.read_bytes() == before
    with pytest.raises(adp.InputTypeError, match="overwrite: expected a bool"):
        adp_lerobot.attach(policy, pose=position, logger=pattern, stats=STATS, overwrite=1)
    assert adp_lerobot.attachment(policy) is None  # the refused attach patched nothing
    handle = run(overwrite=True)
    assert log.read_bytes() != before  # a new file (its writer's start time differs)
    r = adp.replay(str(log))
    assert (r.report["audit"], r.report["logged"]) == ("agrees", 1)
    assert r.decisions[0].delta == handle.decisions[0][0].delta


def test_one_logger_holds_one_episode_of_one_environment(
    lr: SimpleNamespace, tmp_path: Path
) -> None:
    policy = lr.smolvla(seed=7)
    log = adp.EpisodeLogger(tmp_path / "one.mcap")
    position = lambda b: b["observation.state"][:, :3]  # noqa: E731
    handle = adp_lerobot.attach(policy, pose=position, logger=log, stats=STATS)
    policy.reset()
    for step in range(9):
        with torch.inference_mode():
            policy.select_action(lr.batch(policy, seed=step))
    policy.reset()
    assert log.closed  # the episode ended: its log is complete
    with (
        pytest.raises(adp.InvalidValueError, match="one logger per episode"),
        torch.inference_mode(),
    ):
        policy.select_action(lr.batch(policy, seed=0))
    handle.detach()
    r = adp.replay(str(tmp_path / "one.mcap"))
    # two decisions; the second's window (the 9th action, no pose after it) never ran as
    # far as the log knows, so the kit writes only the first
    assert len(handle.decisions[0]) == 2
    assert (r.report["audit"], r.report["logged"], r.report["compared"]) == ("agrees", 1, 1)
    with pytest.raises(adp.InvalidValueError, match="episode"):
        adp_lerobot.attach(policy, pose=position, logger=str(tmp_path / "{run}.mcap"), stats=STATS)
    with pytest.raises(adp.ConfigError, match="7 numbers"):
        adp_lerobot.attach(
            lr.smolvla(seed=8, output_features=_six_actions()), pose=position, logger=log
        )


def _six_actions() -> dict[str, Any]:
    from lerobot.configs.types import FeatureType, PolicyFeature

    return {"action": PolicyFeature(FeatureType.ACTION, (6,))}
