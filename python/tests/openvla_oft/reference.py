"""What the OpenVLA-OFT tests compare the integration with: SPEC §5 computed the direct
way through the model's own layer-0 modules, SPEC §6 by sorting, and a capture of what
upstream's ``_process_vision_features`` received and returned. Loaded by the test modules
beside it (``load()`` in each)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

import adp


def pruned_gate() -> adp.Gate:
    """A gate whose first window is pruned (the reference's ``initial_state = 1``)."""
    return adp.Gate("official", initial_state="pruned")


def brute_force(model: Any, text: Any, vision: Any) -> Any:
    """SPEC §5 the direct way, in float64, through the model's own layer-0 modules:
    ``q = q_proj(input_layernorm(x_t))``, ``k = k_proj(input_layernorm(x_v))``, per
    head ``q·k/√d`` (query head ``h`` reads key head ``h // (N_h/N_kv)``), the mean over
    heads and text tokens. ``text`` ``(L_txt, D)``, ``vision`` ``(L_vis, D)``."""
    layer = model.language_model.model.layers[0]
    cfg = model.config.text_config
    heads, kv = cfg.num_attention_heads, cfg.num_key_value_heads
    d = cfg.hidden_size // heads
    with torch.no_grad():
        q = layer.self_attn.q_proj(layer.input_layernorm(text)).double()
        k = layer.self_attn.k_proj(layer.input_layernorm(vision)).double()
    q = q.reshape(-1, heads, d)
    k = k.reshape(-1, kv, d).repeat_interleave(heads // kv, dim=1)
    logits = torch.einsum("thd,vhd->htv", q, k) / math.sqrt(d)
    return logits.mean(dim=(0, 1))


def keep_count(ratio: float, vision: int) -> int:
    """SPEC §6, the reference's total: ``max(1, round(ρ·L_vis))``, Python's round (half to
    even) as the reference's own code rounds."""
    return max(1, round(ratio * vision))


def view_quotas(k: int, views: list[int], split: Any) -> list[int]:
    """SPEC §6, the reference's quotas, written out: ``p_c = α_c / Σα`` (two weights for
    more than two views: the first for view 1, the second shared by the rest),
    ``k_c = max(1, round(k·p_c))``, the sum repaired by stepping through the views in
    descending weight (stable), adding 1 or removing 1 from views above 1, then clipped
    to the view sizes."""
    if isinstance(split, str):  # the reference's "0.4:0.6"
        split = [float(w) for w in split.split(":")]
    if split is None:
        weights = [1.0] * len(views)
    elif len(split) == len(views):
        weights = [float(w) for w in split]
    else:
        first, rest = split
        weights = [float(first)] + [rest / (len(views) - 1)] * (len(views) - 1)
    shares = [w / sum(weights) for w in weights]
    quotas = [max(1, round(k * p)) for p in shares]
    order = sorted(range(len(views)), key=lambda c: -shares[c])
    step = 0
    while sum(quotas) != k:
        c = order[step % len(order)]
        step += 1
        if sum(quotas) < k:
            quotas[c] += 1
        elif quotas[c] > 1:
            quotas[c] -= 1
    return [min(q, n) for q, n in zip(quotas, views)]


def reference_kept(scores: Any, ratio: float, views: list[int], split: Any) -> list[int]:
    """SPEC §6 by sorting: per view the ``k_c`` largest, equal scores by lower index."""
    quotas = view_quotas(keep_count(ratio, sum(views)), views, split)
    kept, start = [], 0
    for size, quota in zip(views, quotas):
        order = sorted(range(size), key=lambda i: (-float(scores[start + i]), i))
        kept += [start + i for i in order[:quota]]
        start += size
    return sorted(kept)


def assert_same_selection(got: list[int], want: list[int], scores: Any, views: list[int]) -> None:
    """Equal, or different only among scores that float32 cannot tell apart from the
    view's boundary (the fast path accumulates in float32)."""
    if got == want:
        return
    diff = sorted(set(got) ^ set(want))
    scale = float(scores.abs().max())
    for i in diff:
        view = np.searchsorted(np.cumsum(views), i, side="right")
        start = int(np.sum(views[:view]))
        lo, hi = start, start + views[view]
        kept_here = [j for j in want if lo <= j < hi]
        boundary = min(float(scores[j]) for j in kept_here)
        assert abs(float(scores[i]) - boundary) <= 1e-5 * scale, (i, got, want)


class Capture:
    """Records what upstream's _process_vision_features received and returned, on a
    model that is not attached (a test-side wrapper, removed on exit)."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def __enter__(self) -> Capture:
        original = self.model._process_vision_features

        def wrapper(
            pixel_values: Any, language_embeddings: Any = None, use_film: bool = False
        ) -> Any:
            out = original(pixel_values, language_embeddings, use_film)
            self.text, self.vision = language_embeddings, out
            return out

        self.model._process_vision_features = wrapper
        return self

    def __exit__(self, *exc: object) -> None:
        del self.model._process_vision_features
