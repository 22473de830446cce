"""Overhead of adp's Python API, each figure beside its baseline in the same run.

    python python/bench/overhead.py            # the figures of docs/performance.md
    python python/bench/overhead.py --quick    # small shapes, few repetitions (a smoke run)

1. ``gate.step`` per call from Python (an ``(8, 7)`` float32 chunk, the ``paper`` preset)
   beside a pure-NumPy implementation of the same rule (arc distance, adjacent extrema
   with paper ties, cold start 2, reset limit 3), checked to decide the same.
2. One step of scoring with a built query plus selection, from NumPy, at OpenVLA-OFT
   shapes (D = 4096, 32 heads × 128, 35 text tokens, 512 vision tokens as 2 × 256,
   keep ratio 0.5, split 0.4:0.6) beside the reference implementation's PyTorch scoring
   (input RMSNorm of text and vision, both projections, per-head ``Q·Kᵀ/√d``, the mean,
   then ``torch.topk`` per view): CPU, the same number of threads for both.
3. The same with ``adp.torch`` on CPU tensors (``TorchQuery.score`` + ``adp.torch.select``).

Every figure is the median over repetitions of the mean time per call inside one
repetition; the runs of a figure and of its baseline alternate, so that a noisy machine
hurts both alike.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from typing import Any, Callable

import numpy as np

import adp


def per_call(fn: Callable[[], Any], calls: int) -> float:
    start = time.perf_counter_ns()
    for _ in range(calls):
        fn()
    return (time.perf_counter_ns() - start) / calls


def compare(
    a: Callable[[], Any], b: Callable[[], Any], calls: int, repeats: int
) -> tuple[float, float]:
    """Median ns per call of `a` and of `b`, their repetitions interleaved."""
    a(), b()  # warm up
    ta, tb = [], []
    for _ in range(repeats):
        ta.append(per_call(a, calls))
        tb.append(per_call(b, calls))
    return statistics.median(ta), statistics.median(tb)


class NumpyPaperGate:
    """The `paper` preset in NumPy: arc distance in the body frame (`Σ‖v_u‖`), adjacent
    extrema (τ = 3) with paper ties and history, middle case pruned, cold start 2,
    consecutive-prune reset at 3 (SPEC §2-4)."""

    def __init__(self) -> None:
        self.deltas: list[float] = []
        self.window = 1
        self.state = "full"
        self.streak = 0

    def step(self, actions: np.ndarray) -> str:
        if not np.isfinite(actions).all():
            state, valid = "full", False
        else:
            valid = True
            delta = float(np.sqrt((actions[:, :3] ** 2).sum(axis=1)).sum())
            self.deltas.append(delta)
            h = self.deltas
            if len(h) < 2:
                state = "full"  # insufficient history: the initial state
            else:
                previous = h[-3:-1]
                if delta >= max(previous):
                    state = "pruned"
                elif delta <= min(previous):
                    state = "full"
                else:
                    state = "pruned"
        nxt = self.window + 1
        cold = nxt <= 2
        reset = state == "pruned" and self.streak >= 3
        if valid and (cold or reset):
            state = "full"
        self.streak = self.streak + 1 if state == "pruned" else 0
        self.window, self.state = nxt, state
        return state


def bench_gate(calls: int, repeats: int) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    chunks = [(rng.normal(size=(8, 7)) * 0.02).astype(np.float32) for _ in range(64)]
    check_gate, check_np = adp.Gate("paper", history_limit=0), NumpyPaperGate()
    for c in chunks * 4:
        assert check_gate.step(c).state == check_np.step(c), "the NumPy rule must decide the same"
    gate, ref = adp.Gate("paper", history_limit=0), NumpyPaperGate()
    i = [0, 0]

    def rust() -> None:
        i[0] = (i[0] + 1) & 63
        gate.step(chunks[i[0]])

    def numpy() -> None:
        i[1] = (i[1] + 1) & 63
        ref.step(chunks[i[1]])

    t_rust, t_numpy = compare(rust, numpy, calls, repeats)
    return {"gate_step_ns": t_rust, "numpy_rule_ns": t_numpy, "ratio": t_numpy / t_rust}


def reference_importance(torch: Any, text: Any, vision: Any, p: dict[str, Any]) -> Any:
    """The reference implementation's scoring at layer 0 (its
    `_compute_qk_importance_generic`): norm, both projections, per-head logits, mean."""
    F = torch.nn.functional

    def norm(x: Any) -> Any:
        return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + p["eps"]) * p["gamma"]

    q = F.linear(norm(text), p["w_q"])
    k = F.linear(norm(vision), p["w_k"])
    b, t, _ = q.shape
    v = k.shape[1]
    h, d = p["heads"], p["head_dim"]
    q = q.view(b, t, h, d).permute(0, 2, 1, 3)
    k = k.view(b, v, h, d).permute(0, 2, 1, 3)
    scores = torch.matmul(q, k.transpose(-2, -1)) * (1.0 / math.sqrt(d))
    return scores.mean(dim=(0, 1, 2))


def reference_select(
    torch: Any, importance: Any, ratio: float, views: list[int], split: list[float]
) -> Any:
    keep = max(1, round(len(importance) * ratio))
    per_view = adp.view_quotas(keep, views, split)
    kept, start = [], 0
    for n, k in zip(views, per_view):
        kept.append(torch.topk(importance[start : start + n], k=k, sorted=False).indices + start)
        start += n
    return torch.sort(torch.cat(kept)).values


def bench_scoring(
    hidden: int,
    heads: int,
    text_len: int,
    views: list[int],
    calls: int,
    repeats: int,
    threads: int,
) -> dict[str, Any]:
    import torch

    import adp.torch as at

    torch.set_num_threads(threads)
    head_dim = hidden // heads
    rng = np.random.default_rng(1)
    f = np.float32
    w_q = (rng.normal(size=(hidden, hidden)) / math.sqrt(hidden)).astype(f)
    w_k = (rng.normal(size=(hidden, hidden)) / math.sqrt(hidden)).astype(f)
    gamma = rng.uniform(0.5, 1.5, size=hidden).astype(f)
    text = rng.normal(size=(text_len, hidden)).astype(f)
    vision = rng.normal(size=(sum(views), hidden)).astype(f)
    ratio, split = 0.5, [0.4, 0.6]
    eps = 1e-5

    t0 = time.perf_counter_ns()
    query = adp.Query.build(text, w_q, w_k, heads, norm_weight=gamma, eps=eps)
    build_ns = time.perf_counter_ns() - t0

    params = {
        "w_q": torch.from_numpy(w_q),
        "w_k": torch.from_numpy(w_k),
        "gamma": torch.from_numpy(gamma),
        "eps": eps,
        "heads": heads,
        "head_dim": head_dim,
    }
    t_text, t_vision = torch.from_numpy(text)[None], torch.from_numpy(vision)[None]

    def reference() -> Any:
        with torch.no_grad():
            imp = reference_importance(torch, t_text, t_vision, params)
            return reference_select(torch, imp, ratio, views, split)

    def rust() -> Any:
        return adp.select(query.score(vision), ratio, views=views, split=split)

    weights = at.LayerWeights(
        w_q=params["w_q"],
        w_k=params["w_k"],
        heads=heads,
        kv_heads=heads,
        norm_weight=params["gamma"],
        eps=eps,
    )
    tq = at.TorchQuery.build(t_text[0], weights)
    v0 = t_vision[0]

    def on_torch() -> Any:
        return at.select(tq.score(v0), ratio, views, split)

    want = reference().tolist()
    assert rust().tolist() == want, "the Rust path keeps the reference's tokens"
    assert on_torch().tolist() == want, "adp.torch keeps the reference's tokens"

    # Beside the reference: each call runs right after the reference's, which evicts the
    # caches (its weights are 2 × 64 MiB), as in a policy loop between two steps.
    ref_ns, rust_ns = compare(reference, rust, calls, repeats)
    ref2_ns, torch_ns = compare(reference, on_torch, calls, repeats)
    # Back to back: the vision states stay in the caches.
    warm = calls * 20
    rust_warm_ns, _ = compare(rust, lambda: None, warm, repeats)
    torch_warm_ns, _ = compare(on_torch, lambda: None, warm, repeats)
    score_only_ns, _ = compare(lambda: query.score(vision), lambda: None, warm, repeats)
    scores = query.score(vision)

    def select_only() -> Any:
        return adp.select(scores, ratio, views=views, split=split)

    select_only_ns, _ = compare(select_only, lambda: None, warm, repeats)
    return {
        "shapes": {
            "hidden": hidden,
            "heads": heads,
            "head_dim": head_dim,
            "text": text_len,
            "views": views,
        },
        "threads": threads,
        "query_build_ns": build_ns,
        "rust_score_select_ns": rust_ns,
        "rust_score_select_warm_ns": rust_warm_ns,
        "torch_score_select_warm_ns": torch_warm_ns,
        "rust_score_ns": score_only_ns,
        "rust_select_ns": select_only_ns,
        "reference_ns": ref_ns,
        "rust_ratio": ref_ns / rust_ns,
        "torch_score_select_ns": torch_ns,
        "reference_ns_beside_torch": ref2_ns,
        "torch_ratio": ref2_ns / torch_ns,
    }


def fmt_ns(ns: float) -> str:
    if ns < 1e4:
        return f"{ns / 1e3:.2f} µs"
    if ns < 1e7:
        return f"{ns / 1e6:.3f} ms"
    return f"{ns / 1e9:.3f} s"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="small shapes and few repetitions")
    parser.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    parser.add_argument(
        "--threads", type=int, default=os.cpu_count() or 1, help="threads of torch and of adp"
    )
    args = parser.parse_args()
    # Before the first parallel call: rayon reads it when its pool starts.
    os.environ["RAYON_NUM_THREADS"] = str(args.threads)

    if args.quick:
        gate = bench_gate(calls=2_000, repeats=3)
        scoring = bench_scoring(256, 4, 8, [32, 32], calls=3, repeats=3, threads=args.threads)
    else:
        gate = bench_gate(calls=100_000, repeats=15)
        scoring = bench_scoring(4096, 32, 35, [256, 256], calls=3, repeats=11, threads=args.threads)

    import torch

    versions = f"numpy {np.__version__}, torch {torch.__version__}"
    print(f"adp {adp.__version__}, {versions}, Python {platform.python_version()}")
    print(f"{platform.machine()}, {os.cpu_count()} cores, {scoring['threads']} threads; medians")

    def row(label: str, ns: float, note: str = "") -> None:
        print(f"  {label:<36} {fmt_ns(ns):>12}{note}")

    print("\ngate.step, (8, 7) float32 chunk, paper preset")
    row("adp.Gate.step", gate["gate_step_ns"], " per call")
    row("pure NumPy, same rule", gate["numpy_rule_ns"], f" per call ({gate['ratio']:.1f}× slower)")
    s = scoring["shapes"]
    vis = " + ".join(map(str, s["views"]))
    print(
        f"\nscoring + selection, D = {s['hidden']}, {s['heads']} heads × {s['head_dim']}, "
        f"{s['text']} text tokens, vision {vis}, ρ = 0.5, split 0.4:0.6"
    )
    row("Query.build (once per instruction)", scoring["query_build_ns"])
    print("  right after the reference's step (caches evicted):")
    row("  query.score + adp.select", scoring["rust_score_select_ns"])
    ratio = scoring["rust_ratio"]
    row("  reference PyTorch scoring + topk", scoring["reference_ns"], f" ({ratio:.0f}× slower)")
    row("  adp.torch score + select (CPU)", scoring["torch_score_select_ns"])
    ratio = scoring["torch_ratio"]
    row("  reference, same run", scoring["reference_ns_beside_torch"], f" ({ratio:.0f}× slower)")
    print("  back to back (vision states in the caches):")
    row("  query.score + adp.select", scoring["rust_score_select_warm_ns"])
    row("    of which query.score", scoring["rust_score_ns"])
    row("    of which adp.select", scoring["rust_select_ns"])
    row("  adp.torch score + select (CPU)", scoring["torch_score_select_warm_ns"])
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"gate": gate, "scoring": scoring}, f, indent=2)


if __name__ == "__main__":
    main()
