"""docs/lerobot.md runs: the lines it shows from lerobot's ``eval_main`` are lerobot's
own apart from the line marked ``# ADP``, and its snippets, executed in order in one
namespace, run a rollout loop and lerobot's own evaluation ``rollout`` on a tiny
SmolVLA (see policies.py) with its real processors, in a gymnasium vector environment of
simulated arms in place of LIBERO; the logged episodes replay with ``adp-cli replay``
and their audit agrees on every window."""

from __future__ import annotations

import contextlib
import inspect
import io
import json
import re
import typing
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import adp

torch = pytest.importorskip("torch")
gym = pytest.importorskip("gymnasium")

DOC = Path(__file__).resolve().parents[3] / "docs" / "lerobot.md"
BLOCK = re.compile(r"```(python|json)\n(.*?)```", re.S)
STEPS = 24  # the arms' episode length


def blocks(kind: str) -> list[str]:
    return [code for lang, code in BLOCK.findall(DOC.read_text()) if lang == kind]


def eval_excerpt() -> str:
    (code,) = [c for c in blocks("python") if "policy_cfg=cfg.policy" in c]
    return code


def lerobot_eval() -> Any:
    """lerobot's ``lerobot/scripts/lerobot_eval.py``. It imports ``LeRobotDataset``
    (``lerobot[dataset]``: datasets, PyAV, torchcodec) for recording rollouts, which
    these tests do not; where that is not installed, a stand-in module satisfies the
    import, and is removed again."""
    import importlib
    import sys
    import types

    try:
        return importlib.import_module("lerobot.scripts.lerobot_eval")
    except ImportError as e:
        if "datasets" not in str(e):
            raise
    names = ("lerobot.datasets", "lerobot.datasets.lerobot_dataset")
    saved = {n: sys.modules.get(n) for n in names}
    stand_in = types.ModuleType(names[1])
    stand_in.LeRobotDataset = None  # type: ignore[attr-defined]
    sys.modules[names[0]] = types.ModuleType(names[0])
    sys.modules[names[1]] = stand_in
    try:
        return importlib.import_module("lerobot.scripts.lerobot_eval")
    finally:
        for n, m in saved.items():
            if m is None:
                sys.modules.pop(n, None)
            else:
                sys.modules[n] = m


def test_the_doc_shows_lerobots_eval_main() -> None:
    lerobot_eval = globals()["lerobot_eval"]()

    source = inspect.getsource(lerobot_eval.eval_main)  # the body indented by 4, as shown
    shown = eval_excerpt()
    upstream = "\n".join(line for line in shown.splitlines() if "# ADP" not in line)
    assert upstream.strip("\n") in source
    added = [line for line in shown.splitlines() if "# ADP" in line]
    assert len(added) == 1
    assert "adp_lerobot.attach(policy" in added[0]
    # the rollout the doc relies on: policy.reset() first, then select_action per step
    rollout = inspect.getsource(lerobot_eval.rollout)
    assert rollout.index("policy.reset()") < rollout.index("policy.select_action(observation)")


class Arm(gym.Env):  # type: ignore[misc]
    """A LIBERO-like arm: the end effector moves by the commanded translation (0.05 m
    per unit), camera images are noise that depends on the arm's position; the state is
    LIBERO's ``[eef position, axis-angle, gripper]``."""

    metadata: typing.ClassVar[dict[str, Any]] = {"render_fps": 10}

    def __init__(self, side: int) -> None:
        image = gym.spaces.Box(0, 255, (side, side, 3), dtype=np.uint8)
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Dict({"top": image, "wrist": image}),
                "agent_pos": gym.spaces.Box(-10, 10, (8,), dtype=np.float64),
            }
        )
        self.action_space = gym.spaces.Box(-1, 1, (7,), dtype=np.float32)
        self.side = side
        self.task_description = "pick up the black bowl"
        self.task = self.task_description
        self._max_episode_steps = STEPS

    def _obs(self) -> dict[str, Any]:
        g = np.random.default_rng(int(abs(self.position).sum() * 1e4) % 2**32)
        image = g.integers(0, 255, size=(self.side, self.side, 3), dtype=np.uint8)
        state = np.concatenate([self.position, np.zeros(3), [0.02, -0.02]])
        return {"pixels": {"top": image, "wrist": image[::-1].copy()}, "agent_pos": state}

    def reset(self, seed: Any = None, options: Any = None) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        self.position = np.array([-0.2, 0.0, 1.1]) + self.np_random.normal(0, 0.01, 3)
        return self._obs(), {}

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        self.position = self.position + 0.05 * np.clip(np.asarray(action[:3]), -1, 1)
        return self._obs(), 0.0, False, False, {"is_success": False}


def stats() -> dict[str, Any]:
    """Dataset statistics, as ``dataset.meta.stats`` holds them."""
    return {
        "observation.state": {
            "mean": np.array([-0.2, 0.0, 1.1, 0, 0, 0, 0.02, -0.02]),
            "std": np.array([0.1, 0.1, 0.1, 1, 1, 1, 0.01, 0.01]),
        },
        "action": {"mean": np.zeros(7), "std": np.full(7, 0.5)},
    }


def namespace(lr: SimpleNamespace, folder: Path) -> dict[str, Any]:
    """The names the doc's code uses beside its own: lerobot's functions, the arms."""
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.processor import PolicyProcessorPipeline

    rollout = lerobot_eval().rollout

    side = int(lr.build("smolvla").config.input_features[lr.CAMERAS[0]].shape[-1])
    (folder / "logs").mkdir()
    return {
        "torch": torch,
        "adp": adp,
        "make_policy_for_the_arm": lambda: lr.build("smolvla", seed=11),
        "make_pre_post_processors": make_pre_post_processors,
        "preprocess_observation": preprocess_observation,
        "stats": stats(),
        "env": gym.vector.SyncVectorEnv([lambda: Arm(side)]),
        "envs": gym.vector.SyncVectorEnv([lambda: Arm(side), lambda: Arm(side)]),
        "rollout": rollout,
        "env_preprocessor": PolicyProcessorPipeline(steps=[]),
        "env_postprocessor": PolicyProcessorPipeline(steps=[]),
        "logs": str(folder / "logs"),
    }


def test_the_docs_snippets_run(
    lr: SimpleNamespace, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (config,) = blocks("json")
    (tmp_path / "prune_v2_config.json").write_text(config)
    json.loads(config)
    monkeypatch.chdir(tmp_path)
    ns = namespace(lr, tmp_path)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # lerobot's rollout warns about its env's attributes
        for code in blocks("python"):
            if code == eval_excerpt():
                continue
            exec(compile(code, str(DOC), "exec"), ns)
    out = printed.getvalue()
    # the rollout loop: 24 steps of 4 actions per chunk
    assert "forwards=6" in out
    # lerobot's rollout over two arms: one gate each, a decision per window after the first
    assert "torch.Size([2, 24, 7])" in out
    assert "[5, 5]" in out
    # the views, the kept tokens and the prefix of the attach example
    assert "[16, 16] 8 torch.Size([1, 8])\n14\n" in out
    # the cost model's ratios
    assert "smolvla 64 1.17\npi0 256 1.67\npi05 256 1.49\n" in out
    # the logs replay and their audit agrees on every window
    files = sorted((tmp_path / "logs").glob("*.mcap"))
    assert [f.name for f in files] == ["ep1_env0.mcap", "ep1_env1.mcap"]
    for f in files:
        r = adp.replay(str(f), config=str(tmp_path / "prune_v2_config.json"))
        assert (r.report["audit"], r.report["logged"], r.report["compared"]) == ("agrees", 5, 5)
    assert "5 logged decisions, 5 compared: all agree" in out
