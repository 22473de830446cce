"""``predict_action`` of a real OpenVLA-OFT model (upstream's code, random weights): the
unattached model beside adp attached with the gate full and with it pruned, in the same
run.

    python python/bench/openvla_oft.py                    # tiny model, CPU (a few seconds)
    python python/bench/openvla_oft.py --threads 1 --json out.json
    python python/bench/openvla_oft.py --shapes 7b --device cuda   # a GPU with ≥ 24 GB

Needs the OpenVLA-OFT environment (``python/requirements-openvla.txt``: transformers
4.40.1, timm 0.9.10, diffusers) with the adp-py wheel, and upstream's files
(``../shared/third_party/openvla-oft`` beside the repository, or ``--upstream PATH``),
which are copied to a temporary folder and imported from there.

Shapes:

- ``tiny``: two ``vit_tiny_patch16_224`` at 224 px (196 patches per image and
  backbone), a 2-layer Llama with ``D = 64`` (vocabulary 32 064), float32.
- ``7b``: OpenVLA-OFT's own: DINOv2 ViT-L/14 (registers) + SigLIP So400m/14 at 224 px
  (256 patches per image), Llama-2-7B (``D = 4096``, 32 layers, 32 heads, MLP 11 008,
  vocabulary 32 064), bfloat16, built directly on ``--device`` with random weights
  (about 15 GB; nothing is downloaded).

Each call is upstream's ``predict_action`` as ``get_vla_action`` makes it: a LIBERO
prompt of 17 tokens, ``--images`` camera images, the proprio token, the L1 regression
head (or ``--head diffusion``, ``--diffusion-steps`` DDIM steps). Every figure is the
median over ``--repeats`` repetitions of the mean time per call inside one
repetition; the three variants alternate within each repetition, so that a noisy
machine hurts them alike. The pruned variant keeps ``k = round(ρ·L_vis)`` patches
(``--ratio``, split 0.4:0.6 for two images) with the query cached after the first call.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np

REPO = Path(__file__).resolve().parents[2]
UPSTREAM = REPO.parent / "shared" / "third_party" / "openvla-oft"
PACKAGES = ["prismatic", "prismatic/extern", "prismatic/extern/hf", "prismatic/training"]
PACKAGES += ["prismatic/vla", "prismatic/models"]
UNNORM_KEY = "bench"
PROMPT = [1, 512, 29901, 1724, 3158, 881, 278, 19964, 2125, 304, 5190, 701, 278]
PROMPT += [29973, 13, 3744, 29901]


def import_upstream(folder: Path) -> SimpleNamespace:
    """Upstream's modules from a copy of ``folder`` with empty package ``__init__.py``
    files (upstream's own import the whole training stack)."""
    if not folder.is_dir():
        sys.exit(f"OpenVLA-OFT upstream files missing: {folder} (pass --upstream PATH)")
    src = Path(tempfile.mkdtemp(prefix="openvla-oft-")) / "src"
    shutil.copytree(folder, src)
    for package in PACKAGES:
        (src / package / "__init__.py").touch()
    sys.path.insert(0, str(src))
    with warnings.catch_warnings(), contextlib.redirect_stdout(sys.stderr):
        warnings.simplefilter("ignore")
        names = {
            "configuration": "extern.hf.configuration_prismatic",
            "modeling": "extern.hf.modeling_prismatic",
            "heads": "models.action_heads",
            "projectors": "models.projectors",
        }
        return SimpleNamespace(
            **{k: importlib.import_module(f"prismatic.{v}") for k, v in names.items()}
        )


def text_config(shapes: str) -> dict[str, Any]:
    if shapes == "7b":  # Llama-2-7B
        return dict(
            hidden_size=4096,
            intermediate_size=11008,
            num_hidden_layers=32,
            num_attention_heads=32,
            num_key_value_heads=32,
            vocab_size=32064,
            pad_token_id=32000,
            max_position_embeddings=2048,
            rms_norm_eps=1e-5,
        )
    return dict(
        hidden_size=64,
        intermediate_size=128,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=4,
        vocab_size=32064,
        pad_token_id=32000,
        max_position_embeddings=2048,
        rms_norm_eps=1e-5,
    )


def build(up: SimpleNamespace, args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """The model and the keyword arguments of its ``predict_action`` calls."""
    import torch

    bounds = {"q01": [-1.0] * 7, "q99": [1.0] * 7, "min": [-1.0] * 7, "max": [1.0] * 7}
    config = up.configuration.OpenVLAConfig(
        vision_backbone_id="dinosiglip-vit-so-224px",
        llm_backbone_id="llama2-7b-pure",
        image_sizes=[224, 224],
        norm_stats={UNNORM_KEY: {"action": bounds}},
        text_config=text_config(args.shapes),
    )
    if args.shapes == "tiny":
        config.timm_model_ids = ["vit_tiny_patch16_224", "vit_tiny_patch16_224"]
    dtype = torch.bfloat16 if args.shapes == "7b" else torch.float32
    device = torch.device(args.device)
    torch.manual_seed(0)
    previous = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        with device, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = up.modeling.OpenVLAForActionPrediction(config).eval()
            hidden = config.text_config.hidden_size
            if args.head == "diffusion":
                head = up.heads.DiffusionActionHead(
                    input_dim=hidden, hidden_dim=hidden, action_dim=7
                )
                head.noise_scheduler.set_timesteps(args.diffusion_steps)
                noisy = up.projectors.NoisyActionProjector(llm_dim=hidden)
            else:
                head = up.heads.L1RegressionActionHead(
                    input_dim=hidden, hidden_dim=hidden, action_dim=7
                )
                noisy = None
            proprio = up.projectors.ProprioProjector(llm_dim=hidden, proprio_dim=8)
    finally:
        torch.set_default_dtype(previous)
    model.vision_backbone.set_num_images_in_input(args.images)
    g = torch.Generator().manual_seed(1)
    ids = torch.tensor([PROMPT])
    kwargs: dict[str, Any] = dict(
        input_ids=ids.to(device),
        attention_mask=torch.ones_like(ids).to(device),
        pixel_values=torch.randn(1, 6 * args.images, 224, 224, generator=g).to(device, dtype),
        unnorm_key=UNNORM_KEY,
        do_sample=False,
        proprio=np.linspace(-0.5, 0.5, 8),
        proprio_projector=proprio.eval(),
        action_head=head.eval(),
        noisy_action_projector=None if noisy is None else noisy.eval(),
    )
    return model, kwargs


def per_call(fn: Callable[[], Any], calls: int) -> float:
    start = time.perf_counter_ns()
    for _ in range(calls):
        fn()
    return (time.perf_counter_ns() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shapes", choices=["tiny", "7b"], default="tiny")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--images", type=int, default=2)
    parser.add_argument("--head", choices=["l1", "diffusion"], default="l1")
    parser.add_argument("--diffusion-steps", type=int, default=4)
    parser.add_argument("--ratio", type=float, default=0.5)
    parser.add_argument("--positions", choices=["compact", "original"], default="compact")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calls", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument("--upstream", type=Path, default=UPSTREAM)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    import torch

    import adp
    from adp.integrations import openvla_oft

    if args.threads:
        torch.set_num_threads(args.threads)
    up = import_upstream(args.upstream)
    model, kwargs = build(up, args)
    split = [0.4, 0.6] if args.images == 2 else None

    def run() -> Any:
        with torch.inference_mode():
            return model.predict_action(**kwargs)

    def variant(gate: adp.Gate | None) -> Callable[[int], float]:
        def timed(calls: int) -> float:
            if gate is None:
                return per_call(run, calls)
            with openvla_oft.attach(
                model, gate=gate, ratio=args.ratio, split=split, positions=args.positions
            ):
                return per_call(run, calls)

        return timed

    variants = {
        "upstream": variant(None),
        "attached, full": variant(adp.Gate("official")),
        f"attached, pruned ρ={args.ratio}": variant(adp.Gate("official", initial_state="pruned")),
    }
    for timed in variants.values():  # warm up (kernels, the query cache)
        timed(1)
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.repeats):
        for name, timed in variants.items():
            times[name].append(timed(args.calls))
    medians = {name: statistics.median(t) / 1e6 for name, t in times.items()}

    with openvla_oft.attach(
        model, gate=adp.Gate("official", initial_state="pruned"), ratio=args.ratio, split=split
    ) as handle:
        run()
        vision, kept = sum(handle.views()), handle.kept()
    base = medians["upstream"]
    device = (
        torch.cuda.get_device_name() if args.device.startswith("cuda") else platform.processor()
    )
    print(
        f"predict_action, {args.shapes} shapes, {args.head} head, {args.images} images "
        f"(L_vis = {vision}, k = {kept}), {args.positions} positions; device {args.device} "
        f"({device or platform.machine()}), torch {torch.__version__} with "
        f"{torch.get_num_threads()} CPU threads, CPython {platform.python_version()}; "
        f"median of {args.repeats} × {args.calls} calls"
    )
    for name, ms in medians.items():
        print(f"  {name:<28} {ms:10.2f} ms   {base / ms:5.2f}× upstream")
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "shapes": args.shapes,
                    "device": args.device,
                    "threads": torch.get_num_threads(),
                    "head": args.head,
                    "images": args.images,
                    "vision_len": vision,
                    "kept": kept,
                    "ratio": args.ratio,
                    "median_ms": medians,
                    "torch": torch.__version__,
                    "cpus": os.cpu_count(),
                },
                indent=2,
            )
        )


if __name__ == "__main__":
    main()
