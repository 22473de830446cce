"""OpenVLA-OFT's latency with ADP on one CUDA GPU, at full depth: Llama-2-7B (32 layers),
DINOv2 ViT-L/14 + SigLIP So400m/14 (24 + 27 blocks), bfloat16, random weights built on
the GPU (nothing is downloaded), ``predict_action`` unattached, attached full and pruned
at ρ = 0.3 … 0.7, and the episode-level speedup at the pruned share γ of a replayed log.

    python python/bench/gpu.py                      # one table, a few minutes on an H100
    python python/bench/gpu.py --json gpu.json      # the figures as JSON as well
    python python/bench/gpu.py --device cpu --tiny  # the same code on the tests' shapes

Runs in the OpenVLA-OFT environment (``python/requirements-openvla.txt``, a CUDA build of
torch) with the adp-py wheel and upstream's files beside the repository
(``../shared/third_party/openvla-oft``); about 16 GB of GPU memory. Times are CUDA events
around each call and each block, medians over ``--repeats`` rounds after ``--warmup``
calls per variant, the variants alternating (see ``real_shapes.py``, whose measurement
this is, at full depth: nothing is extrapolated). Where no CUDA GPU exists it says so and
exits with status 2, unless ``--device cpu`` is given.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Optional

sys.path.insert(0, str(Path(__file__).resolve().parent))

import real_shapes


def main(argv: Optional[list[str]] = None) -> int:
    p = real_shapes.parser(__doc__.split("\n\n")[0])
    p.set_defaults(
        layers=real_shapes.OpenVLAOFT.LLM_LAYERS,
        vision_depth=0,
        dtype="bfloat16",
        device="cuda",
        repeats=15,
        warmup=2,
    )
    args = p.parse_args(argv)
    if args.tiny:
        args.layers = min(args.layers, 2)
    try:
        import torch
    except ImportError:
        print("gpu.py: torch is missing (run it in the OpenVLA-OFT environment)", file=sys.stderr)
        return 2
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print(
            "gpu.py: no CUDA GPU here (torch.cuda.is_available() is False, torch "
            f"{torch.__version__}); run it on a machine with one, or pass --device cpu "
            "--tiny to check the script",
            file=sys.stderr,
        )
        return 2
    start = time.perf_counter()
    if args.device.startswith("cuda"):
        torch.backends.cuda.matmul.allow_tf32 = True
    result = real_shapes.run(args)
    print(real_shapes.table(result))
    if args.device.startswith("cuda"):
        peak = torch.cuda.max_memory_allocated() / 2**30
        print(f"peak GPU memory {peak:.1f} GiB; ", end="")
    print(f"{time.perf_counter() - start:.0f} s in all")
    if args.json:
        real_shapes.write_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
