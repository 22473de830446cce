"""docs/openvla-oft.md runs: its upstream functions are upstream's own apart from the
lines marked ``# ADP``, and its snippets, executed in order in one namespace, run a
LIBERO-style episode loop (upstream's ``run_episode``, ``get_action``,
``get_vla_action``, ``process_action``, taken from the upstream files) on a tiny model
built from upstream's code, with a simulated arm in place of LIBERO; the episode's log
replays (``adp.replay`` and the ``adp-cli`` command) with an audit that agrees on every
window. The deployment section's ``OpenVLAServer`` (upstream's ``vla-scripts/deploy.py``
with the lines marked ``# ADP``) serves a simulated client over two episodes, each
recorded and replayed the same way."""

from __future__ import annotations

import ast
import json
import logging
import os
import re
import subprocess
import sys
import traceback
import typing
from collections import deque
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import adp

torch = pytest.importorskip("torch")

DOC = Path(__file__).resolve().parents[3] / "docs" / "openvla-oft.md"
BLOCK = re.compile(r"```(python|json)\n(.*?)```", re.S)


def blocks(kind: str) -> list[str]:
    return [code for lang, code in BLOCK.findall(DOC.read_text()) if lang == kind]


def upstream_functions(path: Path, *names: str) -> dict[str, str]:
    src = path.read_text()
    tree = ast.parse(src)
    found = {
        node.name: ast.get_source_segment(src, node) or ""
        for node in tree.body
        if isinstance(node, ast.FunctionDef) and node.name in names
    }
    assert set(found) == set(names), f"{path.name} lacks {set(names) - set(found)}"
    return found


def without_adp(code: str) -> str:
    return "\n".join(line for line in code.splitlines() if "# ADP" not in line).strip()


def server_methods(src: str) -> dict[str, str]:
    """The methods of ``class OpenVLAServer`` in ``src``, as their source text."""
    for node in ast.parse(src).body:
        if isinstance(node, ast.ClassDef) and node.name == "OpenVLAServer":
            return {
                f.name: ast.get_source_segment(src, f) or ""
                for f in node.body
                if isinstance(f, ast.FunctionDef)
            }
    return {}


def deploy_blocks() -> list[str]:
    """The deployment section's snippets: its import and its ``OpenVLAServer``."""
    code = blocks("python")
    (i,) = [i for i, c in enumerate(code) if "class OpenVLAServer" in c]
    return code[i - 1 : i + 1]


def test_the_doc_shows_upstreams_code(ov: SimpleNamespace) -> None:
    libero = ov.upstream.src / "experiments" / "robot" / "libero" / "run_libero_eval.py"
    upstream = upstream_functions(libero, "initialize_model", "run_episode")
    shown = {}
    for code in blocks("python"):
        for node in ast.parse(code).body:
            if isinstance(node, ast.FunctionDef):
                shown[node.name] = code
    assert set(shown) >= {"initialize_model", "run_episode"}
    for name in ("initialize_model", "run_episode"):
        assert without_adp(shown[name]) == upstream[name].strip(), name
        assert without_adp(shown[name]) != shown[name].strip()  # it adds lines
    added = [line for code in blocks("python") for line in code.splitlines() if "# ADP" in line]
    # LIBERO: the import, attach, and three lines in run_episode; deploy.py: the import,
    # attach, and two lines in get_server_action.
    assert len(added) == 5 + 4
    deploy = (ov.upstream.src / "vla-scripts" / "deploy.py").read_text()
    upstream_server = server_methods(deploy)
    doc_import, doc_server = deploy_blocks()
    assert without_adp(doc_import) == ""
    shown_server = server_methods(doc_server)
    assert set(shown_server) == {"__init__", "get_server_action"}
    for name, code in shown_server.items():
        assert without_adp(code) == upstream_server[name].strip(), name
        assert without_adp(code) != code.strip()


class Arm:
    """A LIBERO-like environment: the end effector moves by the commanded translation
    (the OSC controller's 0.05 m per unit), camera images are noise that depends on the
    arm's position, ``done`` never comes."""

    def __init__(self) -> None:
        self.steps: list[list[float]] = []

    def _obs(self) -> dict[str, Any]:
        g = np.random.default_rng(int(abs(self.position).sum() * 1e4) % 2**32)
        image = g.integers(0, 255, size=(IMAGE, IMAGE, 3), dtype=np.uint8)
        return {
            "robot0_eef_pos": self.position.copy(),
            "robot0_eef_quat": np.array([0.0, 0.0, 0.0, 1.0]),
            "robot0_gripper_qpos": np.array([0.02, -0.02]),
            "agentview_image": image,
            "robot0_eye_in_hand_image": image[::-1].copy(),
        }

    def reset(self) -> None:
        self.position = np.array([-0.2, 0.0, 1.1])

    def get_observation(self) -> dict[str, Any]:
        return self._obs()

    def step(self, action: list[float]) -> tuple[dict[str, Any], float, bool, dict[str, Any]]:
        self.steps.append(list(action))
        self.position = self.position + 0.05 * np.clip(np.asarray(action[:3]), -1, 1)
        return self._obs(), 0.0, False, {}


class Processor:
    """Stands in for upstream's PrismaticProcessor: the prompt's token ids (one id per
    word, from its letters) and ``pixel_values`` of 6 channels (DINOv2 + SigLIP)."""

    def __call__(self, prompt: str, image: Any) -> Any:
        import transformers

        words = re.findall(r"\w+|[^\w\s]", prompt)
        ids = [1] + [300 + sum(map(ord, w)) % 20000 for w in words]
        pixels = torch.from_numpy(np.asarray(image, dtype=np.float32) / 127.5 - 1.0)
        pixels = pixels.permute(2, 0, 1).unsqueeze(0)
        return transformers.BatchFeature(
            {
                "input_ids": torch.tensor([ids]),
                "attention_mask": torch.ones(1, len(ids), dtype=torch.long),
                "pixel_values": torch.cat([pixels, pixels.flip(-1)], dim=1),
            }
        )


def namespace(ov: SimpleNamespace, model: Any, heads: SimpleNamespace, head: str) -> dict[str, Any]:
    """Upstream's names the doc's code uses: its own functions where they run without
    LIBERO, TensorFlow and the checkpoint (get_action, get_vla_action,
    normalize_proprio, process_action and the gripper helpers, the dummy action), and
    stand-ins for the rest."""
    robot = ov.upstream.src / "experiments" / "robot"
    constants = ov.upstream.constants
    ns: dict[str, Any] = {
        "__name__": "docs",
        "np": np,
        "torch": torch,
        "deque": deque,
        # upstream's annotations
        **{name: getattr(typing, name) for name in ("Any", "Dict", "List", "Optional", "Union")},
        "DEVICE": torch.device("cpu"),
        "NUM_ACTIONS_CHUNK": constants.NUM_ACTIONS_CHUNK,
        "ACTION_PROPRIO_NORMALIZATION_TYPE": constants.ACTION_PROPRIO_NORMALIZATION_TYPE,
        "NormalizationType": constants.NormalizationType,
        "TASK_MAX_STEPS": {"libero_spatial": STEPS},
        "GenerateConfig": SimpleNamespace,
        "errors": [],
    }
    functions = {
        robot / "robot_utils.py": (
            "get_action",
            "normalize_gripper_action",
            "invert_gripper_action",
        ),
        robot / "openvla_utils.py": ("get_vla_action", "normalize_proprio"),
        robot / "libero" / "libero_utils.py": ("get_libero_dummy_action",),
        robot / "libero" / "run_libero_eval.py": ("process_action",),
    }
    for path, names in functions.items():
        for code in upstream_functions(path, *names).values():
            exec(compile(code, str(path), "exec"), ns)

    def prepare_observation(obs: dict[str, Any], resize_size: int) -> Any:
        img = obs["agentview_image"][::-1, ::-1]
        observation = {
            "full_image": img,
            "wrist_image": obs["robot0_eye_in_hand_image"][::-1, ::-1],
            "state": np.concatenate(
                (obs["robot0_eef_pos"], np.zeros(3), obs["robot0_gripper_qpos"])
            ),
        }
        return observation, img

    def log_message(message: str, log_file: Any = None) -> None:
        ns["errors"].append(message)

    ns.update(
        prepare_observation=prepare_observation,
        prepare_images_for_vla=lambda images, cfg: images,
        log_message=log_message,
        get_model=lambda cfg: model,
        get_proprio_projector=lambda cfg, llm_dim, proprio_dim: heads.proprio,
        get_action_head=lambda cfg, llm_dim: heads.l1 if head == "l1" else heads.diffusion,
        get_noisy_action_projector=lambda cfg, llm_dim: heads.noisy,
        get_processor=lambda cfg: Processor(),
        check_unnorm_key=lambda cfg, model: None,
    )
    return ns


def config(head: str) -> SimpleNamespace:
    """The fields of upstream's GenerateConfig that the loop reads."""
    return SimpleNamespace(
        model_family="openvla",
        use_proprio=True,
        use_l1_regression=head == "l1",
        use_diffusion=head == "diffusion",
        use_film=False,
        num_images_in_input=2,
        num_open_loop_steps=8,
        num_steps_wait=3,
        task_suite_name="libero_spatial",
        unnorm_key=ov_unnorm_key,
        center_crop=True,
    )


ov_unnorm_key = "libero_spatial_no_noops"
STEPS = 64  # 8 chunks of 8 actions
IMAGE = 112  # the tiny model's image size (conftest.IMAGE)


def bf16_heads(upstream: SimpleNamespace) -> SimpleNamespace:
    """The heads and projectors as upstream's loaders return them: in bfloat16."""
    torch.manual_seed(5)
    diffusion = upstream.heads.DiffusionActionHead(input_dim=64, hidden_dim=64, action_dim=7)
    diffusion.noise_scheduler.set_timesteps(2)
    parts = {
        "l1": upstream.heads.L1RegressionActionHead(input_dim=64, hidden_dim=64, action_dim=7),
        "diffusion": diffusion,
        "proprio": upstream.projectors.ProprioProjector(llm_dim=64, proprio_dim=8),
        "noisy": upstream.projectors.NoisyActionProjector(llm_dim=64),
    }
    return SimpleNamespace(**{k: v.to(torch.bfloat16).eval() for k, v in parts.items()})


@pytest.fixture(scope="module")
def bf16_model(ov: SimpleNamespace, upstream: SimpleNamespace) -> Any:
    """As upstream's get_vla returns it: bfloat16 (get_vla_action casts the pixels)."""
    return ov.build(upstream, seed=11).to(torch.bfloat16)


def adp_cli(*args: str) -> subprocess.CompletedProcess[str]:
    """The wheel's ``adp-cli`` command (the Rust command line in the extension)."""
    run = "import sys; from adp._cli import main; main(['adp-cli'] + sys.argv[1:])"
    return subprocess.run(
        [sys.executable, "-c", run, *args], capture_output=True, text=True, check=False
    )


def check_log(log: Path, config: Path, decisions: list[Any], source: str, tail: int) -> None:
    """``log`` replays with ``config``: the replay's decisions are the run's (and ``tail``
    more for the last window, which the run never closed: one where that window holds
    its chunk's executed steps), the audit agrees on every logged window, with
    ``adp.replay`` and with the ``adp-cli`` command."""
    r = adp.replay(log, config=config)
    assert r.outcome == "success", r.report
    assert r.report["audit"] == "agrees"
    assert r.decisions[: len(decisions)] == decisions
    assert len(r.decisions) == len(decisions) + tail
    assert r.report["mode"] == source
    out = adp_cli("replay", str(log), "--config", str(config))
    assert out.returncode == 0, out.stderr
    n = len(decisions)
    assert f"{n} logged decisions, {n} compared: all agree" in out.stdout + out.stderr


@pytest.mark.parametrize("source", ["observed", "commanded"])
def test_doc_snippets_run_an_episode(
    ov: SimpleNamespace,
    upstream: SimpleNamespace,
    bf16_model: Any,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    source: str,
) -> None:
    from adp.integrations import openvla_oft

    model = bf16_model
    heads = bf16_heads(upstream)
    head = "l1" if source == "observed" else "diffusion"
    (json_block,) = blocks("json")
    reference = json.loads(json_block)
    if source == "commanded":  # adp's own format: the paper preset, commanded chunks
        reference = {"preset": "paper", "selector": {"ratio": 0.5, "split": [0.4, 0.6]}}
    (tmp_path / "prune_v2_config.json").write_text(json.dumps(reference))
    ns = namespace(ov, model, heads, head)
    code = [c for c in blocks("python") if c not in deploy_blocks()[1:]]
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        for i, snippet in enumerate(code[:3]):  # the import, initialize_model, run_episode
            exec(compile(snippet, f"{DOC.name}, snippet {i + 1}", "exec"), ns)
        cfg = config(head)
        model_, action_head, proprio_projector, noisy_action_projector, processor = ns[
            "initialize_model"
        ](cfg)
        assert model_ is model
        handle = openvla_oft.attachment(model)
        assert handle is not None
        assert handle.gate.config["source"] == source
        env = Arm()
        with ov.LanguageModelInputs(model) as lm:
            success, images = ns["run_episode"](
                cfg,
                env,
                "pick up the black bowl between the plate and the ramekin",
                model,
                IMAGE,
                processor=processor,
                action_head=action_head,
                proprio_projector=proprio_projector,
                noisy_action_projector=noisy_action_projector,
            )
        assert ns["errors"] == []  # run_episode logs exceptions instead of raising them
        assert not success
        assert len(images) == STEPS
        assert len(env.steps) == 3 + STEPS
        chunks = STEPS // 8
        assert handle.forwards == chunks
        decisions = handle.gate.history
        assert len(decisions) == chunks - 1  # the last window stays open
        pruned_chunks = [d.window for d in decisions if d.pruned]
        assert handle.pruned_forwards == len(pruned_chunks) >= 1
        per_chunk = len(lm.lengths) // chunks
        lengths = lm.lengths[::per_chunk]
        full = max(lengths)
        for window, length in enumerate(lengths, start=1):
            dropped = sum(handle.views()) - handle.kept()
            assert length == (full - dropped if window in pruned_chunks else full)

        # The episode's log: replayed, it audits as agreeing on every window.
        episode = handle.current_episode
        assert episode is not None
        assert episode.decisions == decisions
        episode.end()
        log = tmp_path / "adp-logs" / "episode-0001.mcap"
        check_log(log, tmp_path / "prune_v2_config.json", decisions, source, tail=1)

        # The rest of the doc: the handle, detach, attach as a context, errors.
        observation, _ = ns["prepare_observation"](env.get_observation(), IMAGE)
        ns.update(
            cfg=cfg,
            model=model,
            observation=observation,
            processor=processor,
            action_head=action_head,
            proprio_projector=proprio_projector,
            noisy_action_projector=noisy_action_projector,
        )
        for i, snippet in enumerate(code[3:], start=4):
            exec(compile(snippet, f"{DOC.name}, snippet {i}", "exec"), ns)
    finally:
        os.chdir(cwd)
        h = openvla_oft.attachment(model)
        if h is not None:
            h.detach()
    out = capsys.readouterr().out
    assert "torch.Size([1, 24])" in out
    assert "split: 3 view weights" in out


def test_the_deploy_server_serves_recorded_episodes(
    ov: SimpleNamespace, upstream: SimpleNamespace, bf16_model: Any, tmp_path: Path
) -> None:
    """The doc's ``OpenVLAServer`` (upstream's, with its ADP lines) answers a simulated
    client: one observation per request, a new episode at each ``"reset": true``; each
    window runs from one request's end-effector position to the next's, as a gate fed
    those positions decides, and each episode's log replays with an audit that agrees."""
    from adp.integrations import openvla_oft

    model = bf16_model
    heads = bf16_heads(upstream)
    (json_block,) = blocks("json")
    config_path = tmp_path / "prune_v2_config.json"
    config_path.write_text(json_block)
    ns = namespace(ov, model, heads, "l1")
    ns.update(
        Path=Path,
        PROPRIO_DIM=8,
        get_vla=lambda cfg: model,
        get_image_resize_size=lambda cfg: IMAGE,
        json=json,
        json_numpy=SimpleNamespace(dumps=json.dumps),
        JSONResponse=lambda content: content,
        logging=logging,
        traceback=traceback,
    )
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        for i, snippet in enumerate(deploy_blocks()):
            exec(compile(snippet, f"{DOC.name}, deployment snippet {i + 1}", "exec"), ns)
        server = ns["OpenVLAServer"](config("l1"))
        handle = openvla_oft.attachment(model)
        assert handle is not None
        episodes = []
        for e in range(2):
            env = Arm()
            env.reset()
            env.position = env.position + np.array([0.05 * e, 0.0, 0.0])
            reference = adp.Gate.from_config(json.loads(json_block))
            for request in range(10):
                obs = env.get_observation()
                payload = {
                    "full_image": obs["agentview_image"],
                    "wrist_image": obs["robot0_eye_in_hand_image"],
                    "state": np.concatenate(
                        (obs["robot0_eef_pos"], np.zeros(3), obs["robot0_gripper_qpos"])
                    ),
                    "instruction": f"put the bowl on plate {e}",
                }
                if request == 0:
                    payload["reset"] = True
                reference.observe(obs["robot0_eef_pos"].tolist())
                if request:
                    reference.close_window()
                actions = server.get_server_action(payload)
                assert actions != "error", ns["errors"]
                assert len(actions) == 8
                for action in actions:  # the client executes the chunk it was sent
                    env.step(list(action))
            episodes.append((handle.current_episode, reference.history))
        assert handle.forwards == 20
        handle.detach()  # ends the second episode, closing its log
    finally:
        os.chdir(cwd)
        h = openvla_oft.attachment(model)
        if h is not None:
            h.detach()
    pruned = 0
    for e, (episode, want) in enumerate(episodes, start=1):
        assert episode.ended
        assert episode.task == f"put the bowl on plate {e - 1}"
        assert episode.decisions == want
        assert len(want) == 9
        pruned += sum(d.pruned for d in want)
        log = tmp_path / "adp-logs" / f"episode-{e:04d}.mcap"
        check_log(log, config_path, want, "observed", tail=0)  # no pose after the last
    assert handle.pruned_forwards == pruned >= 1
