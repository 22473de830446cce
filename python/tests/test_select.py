"""adp.select, adp.select_batch, adp.keep_count, adp.view_quotas (SPEC §6) against a
plain-Python reading of the rule."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
import pytest

import adp


def ref_keep_count(ratio: float, n: int, rounding: str) -> int:
    product = ratio * n
    k = max(1, round(product)) if rounding == "official" else math.floor(product)
    return min(k, n)


def ref_quotas(k: int, views: list[int], split: Optional[list[float]], rounding: str) -> list[int]:
    c = len(views)
    if split is None:
        weights = [1.0] * c
    elif len(split) == c:
        weights = list(split)
    else:  # two weights, more views: the first, then the rest shared equally
        weights = [split[0]] + [split[1] / (c - 1)] * (c - 1)
    total = sum(weights)
    shares = [w / total for w in weights]
    if rounding == "official":
        quotas = [max(1, round(k * p)) for p in shares]
        order = sorted(range(c), key=lambda i: -shares[i])  # stable
        step = 0
        while sum(quotas) != k:
            i = order[step % c]
            step += 1
            if sum(quotas) < k:
                quotas[i] += 1
            elif quotas[i] > 1:
                quotas[i] -= 1
    else:
        quotas = [math.floor(p * k) for p in shares]
    return [min(q, n) for q, n in zip(quotas, views)]


def ref_select(
    scores: np.ndarray,
    ratio: float,
    views: Optional[list[int]],
    split: Optional[list[float]],
    rounding: str = "official",
    order: str = "position",
) -> list[int]:
    n = len(scores)
    sizes = views or [n]
    quotas = ref_quotas(ref_keep_count(ratio, n, rounding), sizes, split, rounding)
    kept: list[int] = []
    start = 0
    for size, quota in zip(sizes, quotas):
        idx = list(range(start, start + size))
        idx.sort(key=lambda i: (-float(scores[i]), i))  # larger first, lower index on ties
        kept += idx[:quota]
        start += size
    if order == "position":
        return sorted(kept)
    return sorted(kept, key=lambda i: (-float(scores[i]), i))


@pytest.mark.parametrize("rounding", ["official", "paper"])
@pytest.mark.parametrize("order", ["position", "score"])
def test_against_the_plain_reading(rounding: str, order: str) -> None:
    rng = np.random.default_rng(42)
    for trial in range(300):
        c = int(rng.integers(1, 4))
        views = [int(x) for x in rng.integers(1, 40, size=c)]
        n = sum(views)
        # Few distinct values so that ties are common.
        scores = (
            rng.integers(0, 5, size=n).astype(np.float32)
            if trial % 2
            else rng.normal(size=n).astype(np.float32)
        )
        split = None if trial % 3 == 0 else [float(w) for w in rng.uniform(0.1, 1.0, size=c)]
        ratio = float(rng.uniform(0.05, 1.0))
        k = ref_keep_count(ratio, n, rounding)
        if (rounding == "official" and k < c) or k == 0:
            continue
        want = ref_select(scores, ratio, views, split, rounding, order)
        got = adp.select(scores, ratio, views=views, split=split, rounding=rounding, order=order)
        assert got.dtype == np.int64
        assert got.tolist() == want, (views, split, ratio)


def test_reference_shapes() -> None:
    scores = np.random.default_rng(0).normal(size=512).astype(np.float32)
    kept = adp.select(scores, 0.4, views=[256, 256], split="0.4:0.6")
    # k = round(0.4·512) = 205; quotas 82 and 123
    assert len(kept) == 205
    assert (kept < 256).sum() == 82
    assert kept.tolist() == sorted(kept.tolist())
    assert adp.view_quotas(205, [256, 256], [0.4, 0.6]) == [82, 123]
    assert adp.select(scores, 0.4, views=2, split=[0.4, 0.6]).tolist() == kept.tolist()
    assert adp.keep_count(0.5, 5) == 2  # round half to even
    assert adp.keep_count(0.5, 7) == 4
    assert adp.keep_count(0.7, 5, "paper") == 3
    assert adp.view_quotas(10, [8, 8, 8], [0.5, 0.5]) == [6, 2, 2]


def test_ties_keep_the_lower_index() -> None:
    scores = np.zeros(10, dtype=np.float32)
    assert adp.select(scores, 0.3).tolist() == [0, 1, 2]
    scores[7] = 1.0
    assert adp.select(scores, 0.3, order="score").tolist() == [7, 0, 1]
    # -0.0 and 0.0 are equal scores
    signed = np.array([0.0, -0.0, 0.0, -0.0], dtype=np.float32)
    assert adp.select(signed, 0.5).tolist() == [0, 1]


def test_batches() -> None:
    rng = np.random.default_rng(3)
    scores = rng.normal(size=(5, 64)).astype(np.float32)
    kept = adp.select_batch(scores, 0.25, views=[32, 32], split=[0.25, 0.75])
    assert kept.shape == (5, 16)
    assert kept.dtype == np.int64
    for row, s in zip(kept, scores):
        assert row.tolist() == adp.select(s, 0.25, views=[32, 32], split=[0.25, 0.75]).tolist()
    mean = adp.select_batch(scores, 0.25, views=[32, 32], split=[0.25, 0.75], batch_mean=True)
    want = adp.select(
        scores.astype(np.float64).mean(axis=0), 0.25, views=[32, 32], split=[0.25, 0.75]
    )
    assert (mean == want).all()
    assert adp.select_batch(np.zeros((0, 64), np.float32), 0.25).shape == (0, 16)


def test_inputs_are_converted_once() -> None:
    scores = np.random.default_rng(4).normal(size=100)
    want = adp.select(scores.astype(np.float32), 0.3)
    assert adp.select(scores, 0.3).tolist() == want.tolist()  # float64
    assert adp.select(scores.astype(np.float32).tolist(), 0.3).tolist() == want.tolist()
    assert adp.select(np.repeat(scores.astype(np.float32), 2)[::2], 0.3).tolist() == want.tolist()


def test_errors() -> None:
    scores = np.arange(8, dtype=np.float32)
    with pytest.raises(adp.InvalidValueError, match=r"ratio: must lie in \(0, 1\], got 1.5"):
        adp.select(scores, 1.5)
    with pytest.raises(adp.InvalidValueError, match="NaN score at index 3"):
        adp.select(np.array([0, 1, 2, np.nan], np.float32), 0.5)
    with pytest.raises(adp.ShapeError, match=r"views: expected view sizes summing to the 8"):
        adp.select(scores, 0.5, views=[3, 4])
    with pytest.raises(adp.ShapeError, match=r"views: expected a number of equal views dividing"):
        adp.select(scores, 0.5, views=3)
    with pytest.raises(adp.InvalidValueError, match="fewer than the 4 views"):
        adp.select(scores, 0.2, views=[2, 2, 2, 2])
    with pytest.raises(
        adp.ShapeError, match=r"scores: expected a 1-D array \(L_vis,\) \(use select_batch"
    ):
        adp.select(scores.reshape(2, 4), 0.5)
    with pytest.raises(adp.ShapeError, match=r"scores: expected a 2-D array \(B, L_vis\)"):
        adp.select_batch(scores, 0.5)
    with pytest.raises(adp.InvalidValueError, match="rounding: expected 'official' or 'paper'"):
        adp.select(scores, 0.5, rounding="floor")  # type: ignore[arg-type]
    with pytest.raises(adp.InvalidValueError, match="order: expected 'position' or 'score'"):
        adp.select(scores, 0.5, order="value")  # type: ignore[arg-type]
    with pytest.raises(adp.ConfigError, match="split"):
        adp.select(scores, 0.5, views=2, split="0.4:x")
    with pytest.raises(adp.InputTypeError, match="split: expected weights"):
        adp.select(scores, 0.5, views=2, split=object())  # type: ignore[arg-type]
