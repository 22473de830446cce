"""What scoring exactly through the key projection costs where a per-head ``k_norm``
(Qwen3, Gemma 3) makes the keys non-linear in the vision states, beside the fused
one-pass form that holds without it, and beside the naive per-step form.

    python python/bench/exact_keys.py            # the figures of docs/performance.md
    python python/bench/exact_keys.py --quick    # small shapes, few repetitions (a smoke run)
    python python/bench/exact_keys.py --device cuda --dtype bfloat16

One scoring step of ``adp.torch`` with a cached query (``TorchQuery.score``), at the
shapes of an 8B-class layer (D = 4096, 32 query heads and 8 key heads of 128, 35 text
tokens, 512 vision tokens):

1. fused: a Llama/Qwen2-style layer, one pass over the vision states (``x_v·w``);
2. exact: the same layer with per-head ``q_norm``/``k_norm`` (Qwen3): ``n(x_v)·W_Kᵀ``,
   the per-head norm, then the dot with the query's per-key-head sums;
3. naive: both projections of text and vision and the per-head ``Q·Kᵀ`` every step
   (what a step costs without a cached query, the reference's form).

Every figure is the median over repetitions of the mean time per call inside one
repetition; the three forms alternate, so that a noisy machine hurts all alike.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from typing import Any, Callable

import torch

import adp.torch as at


def per_call(fn: Callable[[], Any], calls: int, sync: Callable[[], None]) -> float:
    sync()
    start = time.perf_counter_ns()
    for _ in range(calls):
        fn()
    sync()
    return (time.perf_counter_ns() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small shapes, few repetitions")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", default="float32", choices=["float32", "bfloat16", "float16"])
    parser.add_argument("--json", default=None, help="write the figures to this file")
    args = parser.parse_args()
    device, dtype = torch.device(args.device), getattr(torch, args.dtype)
    if args.quick:
        hidden, heads, kv, d, text_len, vision_len, calls, repeats = 64, 8, 2, 16, 9, 64, 5, 3
    else:
        hidden, heads, kv, d, text_len, vision_len = 4096, 32, 8, 128, 35, 512
        calls, repeats = (3, 7) if device.type == "cpu" else (200, 15)
    g = torch.Generator().manual_seed(0)

    def t(*shape: int, scale: float = 1.0) -> torch.Tensor:
        return (torch.randn(*shape, generator=g) * scale).to(device=device, dtype=dtype)

    base = {
        "w_q": t(heads * d, hidden, scale=hidden**-0.5),
        "w_k": t(kv * d, hidden, scale=hidden**-0.5),
        "heads": heads,
        "kv_heads": kv,
        "norm_weight": t(hidden).abs() + 0.5,
        "eps": 1e-6,
    }
    linear = at.LayerWeights(**base)  # type: ignore[arg-type]
    normed = at.LayerWeights(
        **base,  # type: ignore[arg-type]
        q_norm=t(d).abs() + 0.5,
        k_norm=t(d).abs() + 0.5,
    )
    text, vision = t(1, text_len, hidden), t(1, vision_len, hidden)
    fused_q = at.TorchQuery.build(text, linear)
    exact_q = at.TorchQuery.build(text, normed)
    assert fused_q.key is None
    assert exact_q.key is not None

    def naive() -> torch.Tensor:
        gain = normed.gain()
        nt = torch.nn.functional.rms_norm(text.float(), (hidden,), gain, 1e-6).to(dtype)
        nv = torch.nn.functional.rms_norm(vision.float(), (hidden,), gain, 1e-6).to(dtype)
        q = (nt @ normed.w_q.T).unflatten(-1, (heads, d)).float()
        k = (nv @ normed.w_k.T).unflatten(-1, (kv, d)).float()
        q = torch.nn.functional.rms_norm(q, (d,), normed.q_norm.float(), 1e-6)  # type: ignore[union-attr]
        k = torch.nn.functional.rms_norm(k, (d,), normed.k_norm.float(), 1e-6)  # type: ignore[union-attr]
        k = k.repeat_interleave(heads // kv, dim=-2)
        logits = torch.einsum("bthd,bvhd->bhtv", q, k) * d**-0.5
        return logits.mean(dim=(1, 2))

    want = naive()
    got = exact_q.score(vision)
    err = (got - want).abs().max().item() / want.abs().max().item()
    tolerance = 1e-4 if dtype == torch.float32 else 5e-2
    assert err < tolerance, f"exact scores differ from the naive form by {err:.2e}"

    sync: Callable[[], None] = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    forms: dict[str, Callable[[], Any]] = {
        "fused": lambda: fused_q.score(vision),
        "exact": lambda: exact_q.score(vision),
        "naive": naive,
    }
    times: dict[str, list[float]] = {k: [] for k in forms}
    with torch.no_grad():
        for fn in forms.values():
            per_call(fn, 2, sync)  # warm up
        for _ in range(repeats):
            for name, fn in forms.items():
                times[name].append(per_call(fn, calls, sync))
    med = {k: statistics.median(v) for k, v in times.items()}
    threads = torch.get_num_threads()
    load = f", load {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""
    where = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor()
    print(
        f"one scoring step, D = {hidden}, {heads} × {d} query heads, {kv} key heads, "
        f"{text_len} text and {vision_len} vision tokens, {args.dtype} on {device} "
        f"({where or platform.machine()}, {threads} torch threads{load}); medians of "
        f"{repeats} × {calls} calls"
    )
    for name, label in (
        ("fused", "fused one pass (linear keys)"),
        ("exact", "exact keys (per-head k_norm)"),
        ("naive", "naive, both projections + Q·Kᵀ"),
    ):
        ratio = med[name] / med["fused"]
        print(f"  {label:34s} {med[name] / 1e3:10.1f} µs   {ratio:8.1f}× fused")
    print(f"  exact vs naive: {med['naive'] / med['exact']:.1f}× faster")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"median_ns": med, "device": str(device), "dtype": args.dtype}, f)


if __name__ == "__main__":
    main()
