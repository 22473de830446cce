"""ADP in a closed loop: a tiny VLA-shaped model, a simulated arm doing pick-and-place,
the gate deciding after every action chunk, the selector pruning the next forward, and
the episode logged to MCAP for ``adp-cli replay``.

    python python/examples/closed_loop.py [--out closed_loop.mcap] [--ratio 0.5]

Nothing is downloaded. The "VLA" is a random ``transformers.LlamaModel`` built from a
``LlamaConfig`` (it has never been trained, so its outputs mean nothing): its input is
laid out as OpenVLA-OFT's is, ``[BOS, vision tokens of two cameras, instruction tokens,
ω·7 action placeholders]``, the vision tokens being patch embeddings of two rendered
views of a toy table scene (a scene camera and a wrist camera, 256 patches each). The
chunk's actions come from a scripted pick-and-place controller; the model runs once per
chunk exactly as a policy would (scoring, pruning, forward), so the gate's decisions and
the latencies are real.

The gate uses the ``official`` preset (observed end-effector positions, as the reference
code does): the arm's position is observed at the start and after each executed action,
and the window closes when the chunk is done.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import transformers

import adp
import adp.torch as at

OMEGA = 8  # actions per chunk (LIBERO's OpenVLA-OFT)
PATCH = 8
INSTRUCTION = "pick up the red cube and place it on the green pad"


# === The world: a table, a cube, a pad, an arm with a gripper =========================


@dataclass
class Arm:
    """A point end effector with a gripper. An action is ``[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]``
    in normalised units; like robosuite's OSC controller the arm moves by
    ``0.05 m × Δ`` per step (clipped to ±1), with a little lag and noise."""

    position: np.ndarray = field(default_factory=lambda: np.array([0.45, -0.15, 0.25]))
    closed: bool = False
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))

    def apply(self, action: np.ndarray) -> None:
        move = 0.05 * np.clip(action[:3], -1.0, 1.0)
        self.position = self.position + 0.9 * move + self.rng.normal(0.0, 2e-4, size=3)
        self.position[2] = max(self.position[2], 0.02)
        self.closed = action[6] > 0.0


@dataclass
class Scene:
    arm: Arm
    cube: np.ndarray = field(default_factory=lambda: np.array([0.55, 0.08, 0.02]))
    pad: np.ndarray = field(default_factory=lambda: np.array([0.32, 0.12, 0.0]))
    held: bool = False

    def step(self, action: np.ndarray) -> None:
        self.arm.apply(action)
        near = np.linalg.norm(self.arm.position - self.cube) < 0.03
        if self.arm.closed and (self.held or near):
            self.held = True
            self.cube = self.arm.position - np.array([0.0, 0.0, 0.0])
        elif not self.arm.closed and self.held:
            self.held = False
            self.cube = np.array([*self.cube[:2], 0.02])

    @property
    def done(self) -> bool:
        return (
            not self.held
            and np.linalg.norm(self.cube[:2] - self.pad[:2]) < 0.03
            and self.cube[2] < 0.03
        )


def render(scene: Scene, size: int, wrist: bool) -> np.ndarray:
    """An RGB image (size × size × 3, floats in [0, 1]): the table seen from above, or a
    3× zoom centred on the gripper (the wrist camera), darker as the gripper rises."""
    lo, hi = np.array([0.2, -0.25]), np.array([0.7, 0.25])
    centre = scene.arm.position[:2] if wrist else (lo + hi) / 2
    half = (hi - lo) / (6 if wrist else 2)
    ys, xs = np.meshgrid(np.linspace(-1, 1, size), np.linspace(-1, 1, size), indexing="ij")
    world = np.stack([centre[0] + xs * half[0], centre[1] + ys * half[1]], axis=-1)
    img = np.full((size, size, 3), 0.55)
    img[..., 2] = 0.45  # table
    img[np.linalg.norm(world - scene.pad[:2], axis=-1) < 0.04] = (0.1, 0.8, 0.2)
    cube = np.abs(world - scene.cube[:2]).max(axis=-1) < 0.02
    img[cube] = (0.9, 0.1, 0.1)
    ring = np.abs(np.linalg.norm(world - scene.arm.position[:2], axis=-1) - 0.025) < 0.006
    img[ring] = (0.1, 0.2, 0.9) if not scene.arm.closed else (0.9, 0.9, 0.1)
    if wrist:
        img *= 1.0 - min(scene.arm.position[2], 0.3)
    return img


class Expert:
    """Scripted pick-and-place: waypoints above the cube, down, grasp, up, above the pad,
    down, release, up. Each action steps toward the current waypoint."""

    def __init__(self, scene: Scene) -> None:
        c, p = scene.cube, scene.pad
        up = 0.20
        self.waypoints = [
            (np.array([c[0], c[1], up]), -1.0, 0.03),
            (np.array([c[0], c[1], 0.02]), -1.0, 0.004),
            (np.array([c[0], c[1], 0.02]), 1.0, -4),  # close for 4 steps
            (np.array([c[0], c[1], up]), 1.0, 0.03),
            (np.array([p[0], p[1], up]), 1.0, 0.03),
            (np.array([p[0], p[1], 0.03]), 1.0, 0.004),
            (np.array([p[0], p[1], 0.03]), -1.0, -4),  # open for 4 steps
            (np.array([p[0], p[1], up]), -1.0, 0.03),
        ]
        self.i = 0
        self.wait = 0

    def chunk(self, scene: Scene) -> np.ndarray:
        """The next ω actions, planned open-loop from the current position."""
        position = scene.arm.position.copy()
        out = np.zeros((OMEGA, 7))
        for s in range(OMEGA):
            target, grip, tol = self.waypoints[min(self.i, len(self.waypoints) - 1)]
            error = target - position
            if tol < 0:  # a timed gripper step
                self.wait += 1
                if self.wait >= -tol:
                    self.i, self.wait = self.i + 1, 0
            elif np.linalg.norm(error) < tol:
                self.i += 1
            # far from the waypoint: fast; near it: slow and precise
            speed = 0.35 if np.linalg.norm(error) > 0.05 else 0.08
            step = np.clip(error / 0.05, -speed, speed)
            out[s, :3] = step
            out[s, 6] = grip
            position = position + 0.05 * step * 0.9
        return out


# === The VLA-shaped model ==============================================================


@dataclass
class TinyVLA:
    model: Any  # transformers.LlamaModel
    patch_proj: torch.Tensor  # (PATCH·PATCH·3, D): "vision backbone + projector"
    vocab: int

    @classmethod
    def build(cls, hidden: int, layers: int, heads: int, kv_heads: int, seed: int) -> TinyVLA:
        torch.manual_seed(seed)
        config = transformers.LlamaConfig(
            hidden_size=hidden,
            intermediate_size=hidden * 8 // 3,
            num_hidden_layers=layers,
            num_attention_heads=heads,
            num_key_value_heads=kv_heads,
            vocab_size=512,
            max_position_embeddings=2048,
            rms_norm_eps=1e-5,
        )
        model = transformers.LlamaModel(config).eval()
        proj = torch.randn(PATCH * PATCH * 3, hidden) / (PATCH * PATCH * 3) ** 0.5
        return cls(model, proj, config.vocab_size)

    def token_ids(self, text: str) -> torch.Tensor:
        """A toy tokenizer: BOS, then one id per word."""
        ids = [1] + [2 + sum(map(ord, w)) % (self.vocab - 2) for w in text.split()]
        return torch.tensor(ids)

    def patches(self, image: np.ndarray) -> torch.Tensor:
        h, w, _ = image.shape
        x = torch.from_numpy(image).float()
        x = x.reshape(h // PATCH, PATCH, w // PATCH, PATCH, 3).permute(0, 2, 1, 3, 4)
        return x.reshape(-1, PATCH * PATCH * 3) @ self.patch_proj


def forward(
    vla: TinyVLA,
    seq: torch.Tensor,
    position_ids: torch.Tensor | None,
    attention_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """The LLM forward. With position ids that keep the original positions, pass the
    attention mask too: without one (and without a cache), transformers would read each
    gap in the ids as the start of a new packed sequence."""
    with torch.no_grad():
        return vla.model(
            inputs_embeds=seq, position_ids=position_ids, attention_mask=attention_mask
        ).last_hidden_state


# === The loop ==========================================================================


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="MCAP log to write (default: a temporary file)"
    )
    parser.add_argument("--ratio", type=float, default=0.5, help="keep ratio ρ of pruned forwards")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-chunks", type=int, default=60)
    parser.add_argument(
        "--quick", action="store_true", help="a smaller model and images (a smoke run)"
    )
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="torch threads")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    size = 64 if args.quick else 128  # 64 or 256 patches per view
    if args.quick:
        vla = TinyVLA.build(hidden=64, layers=2, heads=4, kv_heads=2, seed=args.seed)
    else:
        vla = TinyVLA.build(hidden=256, layers=4, heads=8, kv_heads=4, seed=args.seed)
    per_view = (size // PATCH) ** 2
    views = [per_view, per_view]
    embed = vla.model.get_input_embeddings()

    gate = adp.Gate("official", history_limit=1000)
    selector = at.VisionSelector(
        vla.model.layers[0], ratio=args.ratio, views=views, split=[0.4, 0.6]
    )
    pruner = at.ActionAwarePruner(selector, gate)

    ids = vla.token_ids(INSTRUCTION)
    with torch.no_grad():
        text_states = embed(ids)  # layer 0's text hidden states: the instruction's embeddings
        bos, text = text_states[:1], text_states[1:]
        actions_in = torch.zeros(OMEGA * 7, text.shape[-1])  # OFT zeroes the action placeholders
    cache_key = tuple(ids.tolist())  # the query is built once per instruction

    # Warm up both sequence lengths once, outside every figure.
    with torch.no_grad():
        vision = torch.randn(sum(views), text.shape[-1])
        for keep in (sum(views), selector.kept(sum(views))):
            forward(vla, torch.cat([bos, vision[:keep], text, actions_in])[None], None)

    out = args.out or Path(tempfile.mkdtemp(prefix="adp-")) / "closed_loop.mcap"
    scene = Scene(Arm(rng=np.random.default_rng(args.seed)))
    expert = Expert(scene)
    timings: dict[str, list[float]] = {
        "full": [],
        "pruned": [],
        "select": [],
        "step_full": [],
        "step_pruned": [],
    }
    last: dict[str, Any] = {}

    with adp.EpisodeLogger(
        out, gate=gate, metadata={"task": INSTRUCTION, "example": "closed_loop"}
    ) as log:
        log.pose(scene.arm.position, [0.0, 0.0, 0.0, 1.0])
        pruner.observe(scene.arm.position)
        for _ in range(args.max_chunks):
            # --- one policy step: render, embed, (score + select), LLM forward --------
            t0 = time.perf_counter()
            images = [render(scene, size, wrist=False), render(scene, size, wrist=True)]
            with torch.no_grad():
                vision = torch.cat([vla.patches(im) for im in images])  # (512, D)
            t1 = time.perf_counter()
            kept = pruner(
                vision,
                torch.cat([bos, text]),
                token_ids=cache_key,
                positions=(1, len(text) + OMEGA * 7),
            )
            t2 = time.perf_counter()
            seq = torch.cat([bos, kept.embeddings, text, actions_in])[None]
            forward(vla, seq, kept.position_ids, kept.attention_mask)
            t3 = time.perf_counter()
            state = "pruned" if kept.pruned else "full"
            timings[state].append(t3 - t2)
            timings[f"step_{state}"].append(t3 - t0)
            if kept.pruned:
                timings["select"].append(t2 - t1)
            last[state] = (seq, kept.position_ids, kept.attention_mask)

            # --- execute the chunk open-loop, observing the arm after each action ------
            chunk = expert.chunk(scene)
            log.chunk(chunk)
            for action in chunk:
                scene.step(action)
                log.pose(scene.arm.position, [0.0, 0.0, 0.0, 1.0])
                pruner.observe(scene.arm.position)
            if scene.done:
                break  # as in the reference loop, the window of the success is never closed
            decision = pruner.close_window()
            log.decision(decision)

    # --- report --------------------------------------------------------------------------
    history = gate.history
    outcome = "success" if scene.done else "not done"
    print(f"task: {INSTRUCTION!r}: {outcome} after {pruner.forwards} chunks")
    pruned = sum(d.pruned for d in history)
    print(
        f"gate (official preset): {pruner.pruned_forwards} of {pruner.forwards} forwards pruned; "
        f"{len(history)} decisions, {pruned} pruned"
    )
    print("windows:  " + "".join("P" if d.pruned else "." for d in history) + "   (P = pruned)")
    k = selector.kept(sum(views))
    cfg = vla.model.config
    rest = len(text) + OMEGA * 7
    print(
        f"model: LlamaModel, {cfg.num_hidden_layers} layers, D = {cfg.hidden_size}, "
        f"{cfg.num_attention_heads} heads ({cfg.num_key_value_heads} KV); sequence "
        f"1 + {sum(views)} vision + {len(text)} text + {OMEGA * 7} action = "
        f"{1 + sum(views) + rest} tokens, {1 + k + rest} when pruned (ρ = {args.ratio}, k = {k})"
    )

    def ms(xs: list[float]) -> str:
        return f"{1e3 * statistics.median(xs):8.2f} ms" if xs else "       -   "

    def row(label: str, xs: list[float], note: str = "") -> None:
        print(f"  {label:<30}{ms(xs)}{note}")

    load = f", load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""
    print(f"\nlatency on this CPU ({torch.get_num_threads()} torch threads{load}), medians:")
    row("LLM forward, full vision", timings["full"], f"   ({len(timings['full'])} in the loop)")
    row("LLM forward, pruned", timings["pruned"], f"   ({len(timings['pruned'])} in the loop)")
    row("score + select (pruned only)", timings["select"])
    row("policy step, full", timings["step_full"])
    row("policy step, pruned", timings["step_pruned"])
    if "full" in last and "pruned" in last:
        # The same two inputs, alternated, away from the loop's other work.
        a: list[float] = []
        b: list[float] = []
        for _ in range(15):
            for name, xs in (("full", a), ("pruned", b)):
                seq, pos, mask = last[name]
                t = time.perf_counter()
                forward(vla, seq, pos, mask)
                xs.append(time.perf_counter() - t)
        speedup = statistics.median(a) / statistics.median(b)
        row("A/B (15 alternated), full", a)
        row("A/B (15 alternated), pruned", b, f"   ({speedup:.2f}× faster)")
    print(
        "\n  'LLM forward' is the language model alone (all layers, no cache), from the input\n"
        "  embeddings to the last hidden state; 'score + select' is the ADP overhead of a pruned\n"
        "  step (scoring with the cached query, per-view top-k, gathering the kept embeddings,\n"
        "  position ids); 'policy step' adds rendering the two views and the patch embedding.\n"
        "  The action head and the simulator are outside every figure."
    )
    print(f"\nlog: {out}")
    print(f"replay it:  adp-cli replay {out} --preset official")


if __name__ == "__main__":
    main()
