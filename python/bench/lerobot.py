"""``predict_action_chunk`` of LeRobot's SmolVLA, π0 and π0.5 (lerobot's own classes,
random weights): the unattached policy beside adp attached with the gate full and with
it pruned, in the same run.

    python python/bench/lerobot.py                          # tiny policies, CPU (seconds)
    python python/bench/lerobot.py --shapes wide --threads 2   # real widths, 2 layers, CPU
    python python/bench/lerobot.py --shapes full --device cuda  # published sizes, a GPU

Needs lerobot 0.6 (``lerobot[smolvla,pi]``, Python ≥ 3.12) and the adp-py wheel; the
policies are built by ``python/tests/lerobot/policies.py`` (loaded by path), offline.

Shapes (``policies.SHAPES``):

- ``tiny``: the tests' policies (VLMs 64 wide, 16 image tokens per camera, 3 denoising
  steps).
- ``wide``: the real layer widths, heads and token counts with two VLM and two expert
  layers and a tiny vision tower: SmolVLM2's 960-wide text layers (15 heads of 64 over
  5, MLP 2560, expert 720 wide), 2 × 64 image tokens; Gemma-2B's 2048-wide layers (8
  heads of 256 over 1, MLP 16 384, Gemma-300M expert 1024 wide), 2 × 256 image tokens;
  48 language tokens, 50 actions, 10 denoising steps.
- ``full``: the published sizes (SmolVLM2-500M cut to 16 layers with SigLIP-B/16 at 512
  px; PaliGemma Gemma-2B, 18 layers, SigLIP-So400m/14 at 224 px, vocabulary 257 152, and
  Gemma-300M), for a GPU (π0 in bfloat16, about 7 GB each).

Each figure is the median over ``--repeats`` repetitions of the mean time per call in
one repetition; the three variants alternate within each repetition, so a noisy machine
hurts them alike. Pruned keeps ``k = round(ρ·L_vis)`` image tokens (``--ratio``, camera
split in proportion), the query cached after the first call. Beside each measured
ratio stands the cost model's FLOPs ratio for the same shapes (``adp.flops`` on a model
description of the policy as built).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO = Path(__file__).resolve().parents[2]
# This file is lerobot.py: its folder first on sys.path would shadow the lerobot package.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
NEVER = {"use_dynamic_visual_strategy": False, "qk_keep_enabled": False}
ALWAYS = {"use_dynamic_visual_strategy": False}


def load_policies() -> ModuleType:
    """The tests' policy builders (``python/tests/lerobot/policies.py``)."""
    sys.path.insert(0, str(REPO / "python" / "tests" / "lerobot"))
    return importlib.import_module("policies")


def cost_model(policy: Any, name: str, language: int) -> dict[str, Any]:
    """The cost model's description of ``policy`` as built (VLM layers kept, widths,
    heads, prefix tokens, expert), for ``adp.flops``."""
    model = policy.model
    cameras = len(policy.config.image_features)
    if name == "smolvla":
        backbone = model.vlm_with_expert
        text = backbone.get_vlm_model().text_model
        cfg = text.config
        layers = len(text.layers)
        expert = backbone.lm_expert
        ecfg = expert.config
        cross = sum(
            1
            for i in range(len(expert.layers))
            if not (
                backbone.self_attn_every_n_layers > 0 and i % backbone.self_attn_every_n_layers == 0
            )
        )
        tokens = policy.config.chunk_size
        steps = policy.config.num_steps
        expert_layers = len(expert.layers)
        state = 1
    else:
        backbone = model.paligemma_with_expert
        text = backbone.paligemma.model.language_model
        cfg = text.config
        layers = len(text.layers)
        ecfg = backbone.gemma_expert.config
        cross = 0
        tokens = policy.config.chunk_size + (1 if name == "pi0" else 0)
        steps = policy.config.num_inference_steps
        expert_layers = ecfg.num_hidden_layers
        state = 0
    heads = {
        "heads": cfg.num_attention_heads,
        "kv_heads": cfg.num_key_value_heads,
        "head_dim": cfg.head_dim,
    }
    eheads = {
        "heads": ecfg.num_attention_heads,
        "kv_heads": ecfg.num_key_value_heads,
        "head_dim": ecfg.head_dim,
    }
    return {
        "name": f"{name} (as built)",
        "layers": layers,
        "hidden": cfg.hidden_size,
        "intermediate": cfg.intermediate_size,
        "heads": heads,
        "sequence": {
            "bos": 0,
            "vision": 0,
            "proprio": state,
            "text": language,
            "action": 0,
            "stop": 0,
        },
        "expert": {
            "layers": expert_layers,
            "cross_layers": cross,
            "hidden": ecfg.hidden_size,
            "intermediate": ecfg.intermediate_size,
            "heads": eheads,
            "prefix_kv": cfg.num_key_value_heads * cfg.head_dim,
            "tokens": tokens,
            "steps": steps,
        },
        "_cameras": cameras,
    }


def per_call(fn: Callable[[], Any], calls: int, sync: Callable[[], None]) -> float:
    sync()
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    sync()
    return (time.perf_counter() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--shapes", choices=["tiny", "wide", "full"], default="tiny")
    parser.add_argument("--policies", default="smolvla,pi0,pi05")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--ratio", type=float, default=0.5)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calls", type=int, default=2)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    import torch

    import adp
    from adp.integrations import lerobot as adp_lerobot

    if args.threads:
        torch.set_num_threads(args.threads)
    p = load_policies()
    shapes = p.SHAPES[args.shapes]
    device = torch.device(args.device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    folder = p.smolvlm_folder(Path(tempfile.mkdtemp(prefix="smolvlm2-")), shapes)
    results: dict[str, Any] = {
        "shapes": shapes.name,
        "device": str(device),
        "threads": torch.get_num_threads(),
        "machine": platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "ratio": args.ratio,
        "repeats": args.repeats,
        "calls": args.calls,
        "policies": {},
    }
    if device.type == "cuda":
        results["gpu"] = torch.cuda.get_device_name(device)
    position = lambda b: b["observation.state"][:, :3]  # noqa: E731
    for name in args.policies.split(","):
        t0 = time.perf_counter()
        if name == "smolvla":
            policy = p.smolvla(folder, shapes)
        else:
            extra = {"dtype": "bfloat16"} if device.type == "cuda" and shapes.name == "full" else {}
            policy = p.pi(name, shapes, **extra)
        policy = policy.to(device).eval()
        built = time.perf_counter() - t0
        inputs = p.batch(policy, size=1, seed=1, tokens=shapes.language, device=str(device))

        def run(policy: Any = policy, inputs: dict[str, Any] = inputs) -> Any:
            torch.manual_seed(0)
            with torch.inference_mode():
                return policy.predict_action_chunk(dict(inputs))

        def variant(
            config: Any, policy: Any = policy, run: Callable[[], Any] = run
        ) -> Callable[[], float]:
            def timed() -> float:
                if config is None:
                    return per_call(run, args.calls, sync)
                with adp_lerobot.attach(policy, config=config, ratio=args.ratio, pose=position):
                    return per_call(run, args.calls, sync)

            return timed

        variants = {"unattached": variant(None), "full": variant(NEVER), "pruned": variant(ALWAYS)}
        for fn in variants.values():  # warm up every path once
            fn()
        times: dict[str, list[float]] = {k: [] for k in variants}
        for _ in range(args.repeats):
            for key, fn in variants.items():
                times[key].append(fn())
        with adp_lerobot.attach(policy, config=ALWAYS, ratio=args.ratio, pose=position) as h:
            run()
            views, kept, prefix = h.views(), h.kept(), h.last_prefix_len
        assert views is not None
        assert kept is not None
        assert prefix is not None
        model = cost_model(policy, name, shapes.language)
        cameras = model.pop("_cameras")
        model["sequence"]["vision"] = sum(views)
        flops = adp.flops(args.ratio, 1.0, model=model, scoring="cached")
        med = {k: statistics.median(v) for k, v in times.items()}
        row = {
            "built_s": round(built, 2),
            "cameras": cameras,
            "views": views,
            "kept": kept,
            "prefix": prefix + sum(views) - kept,
            "pruned_prefix": prefix,
            "median_s": {k: round(v, 6) for k, v in med.items()},
            "full_over_unattached": round(med["full"] / med["unattached"], 4),
            "pruned_over_unattached": round(med["pruned"] / med["unattached"], 4),
            "speedup": round(med["unattached"] / med["pruned"], 3),
            "flops_ratio": round(flops["flops_ratio"], 3),
        }
        results["policies"][name] = row
        print(
            f"{name:8s} {shapes.name} on {device}: prefix {row['prefix']} → {prefix} tokens "
            f"(k = {kept} of {sum(views)}); unattached {med['unattached'] * 1e3:.1f} ms, "
            f"attached full {med['full'] * 1e3:.1f} ms ({row['full_over_unattached']:.3f}×), "
            f"pruned {med['pruned'] * 1e3:.1f} ms: {row['speedup']:.2f}× faster "
            f"(FLOPs ratio {row['flops_ratio']:.2f})",
            flush=True,
        )
        del policy
    print(json.dumps({k: v for k, v in results.items() if k != "policies"}))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
