"""adp.score, adp.score_hidden, adp.Query (SPEC §5) against the naive computation in
NumPy (float64): both projections, per-head Q·Kᵀ/√d, the mean over heads and text."""

from __future__ import annotations

import threading
from typing import Optional

import numpy as np
import pytest

import adp


def rms_norm(x: np.ndarray, gamma: Optional[np.ndarray], eps: float) -> np.ndarray:
    if gamma is None:
        return x
    return x / np.sqrt((x * x).mean(axis=-1, keepdims=True) + eps) * gamma


def naive_from_projections(q: np.ndarray, k: np.ndarray, heads: int, kv_heads: int) -> np.ndarray:
    t, _ = q.shape
    v, _ = k.shape
    d = q.shape[1] // heads
    qh = q.reshape(t, heads, d)
    kh = k.reshape(v, kv_heads, d)
    kh = np.repeat(kh, heads // kv_heads, axis=1)  # head h reads key head h // group
    logits = np.einsum("thd,vhd->htv", qh, kh) / np.sqrt(d)
    return logits.mean(axis=(0, 1))


def naive_hidden(text, vision, w_q, w_k, heads, kv_heads, b_q=None, b_k=None, gamma=None, eps=1e-6):  # type: ignore[no-untyped-def]
    f = np.float64
    tn = rms_norm(text.astype(f), None if gamma is None else gamma.astype(f), eps)
    vn = rms_norm(vision.astype(f), None if gamma is None else gamma.astype(f), eps)
    q = tn @ w_q.astype(f).T + (0 if b_q is None else b_q.astype(f))
    k = vn @ w_k.astype(f).T + (0 if b_k is None else b_k.astype(f))
    return naive_from_projections(q, k, heads, kv_heads)


def layer(
    rng: np.random.Generator, hidden: int, heads: int, kv_heads: int, head_dim: int, bias: bool
):  # type: ignore[no-untyped-def]
    f = np.float32
    w_q = (rng.normal(size=(heads * head_dim, hidden)) / np.sqrt(hidden)).astype(f)
    w_k = (rng.normal(size=(kv_heads * head_dim, hidden)) / np.sqrt(hidden)).astype(f)
    b_q = rng.normal(size=heads * head_dim).astype(f) if bias else None
    b_k = rng.normal(size=kv_heads * head_dim).astype(f) if bias else None
    gamma = rng.uniform(0.5, 1.5, size=hidden).astype(f)
    return w_q, w_k, b_q, b_k, gamma


def assert_scores_close(got: np.ndarray, want: np.ndarray) -> None:
    assert got.dtype == np.float32
    assert got.shape == want.shape
    scale = max(np.abs(want).max(), 1e-6)
    assert np.abs(got - want).max() <= 2e-5 * scale


@pytest.mark.parametrize(("heads", "kv_heads"), [(4, 4), (4, 2), (4, 1), (6, 3)])
@pytest.mark.parametrize("bias", [False, True])
def test_hidden_against_naive(heads: int, kv_heads: int, bias: bool) -> None:
    rng = np.random.default_rng(heads * 10 + kv_heads + bias)
    hidden, head_dim = 48, 8
    w_q, w_k, b_q, b_k, gamma = layer(rng, hidden, heads, kv_heads, head_dim, bias)
    text = rng.normal(size=(7, hidden)).astype(np.float32)
    vision = rng.normal(size=(30, hidden)).astype(np.float32)
    want = naive_hidden(text, vision, w_q, w_k, heads, kv_heads, b_q, b_k, gamma, 1e-5)
    kv = None if kv_heads == heads else kv_heads
    got = adp.score_hidden(text, vision, w_q, w_k, heads, kv, b_q, b_k, gamma, 1e-5)
    assert_scores_close(got, want)
    query = adp.Query.build(
        text, w_q, w_k, heads, kv_heads=kv, b_q=b_q, b_k=b_k, norm_weight=gamma, eps=1e-5
    )
    assert (query.hidden, query.heads, query.kv_heads, query.head_dim, query.text_len) == (
        hidden, heads, kv_heads, head_dim, 7,
    )  # fmt: skip
    assert query.eps == pytest.approx(1e-5)
    assert query.weight.shape == (hidden,)
    assert (query.offset != 0.0) == bias
    assert query.scale == pytest.approx(1 / (heads * 7 * np.sqrt(head_dim)))
    assert_scores_close(query.score(vision), want)


def test_without_norm() -> None:
    rng = np.random.default_rng(5)
    w_q, w_k, _, _, _ = layer(rng, 16, 2, 2, 8, False)
    text = rng.normal(size=(3, 16)).astype(np.float32)
    vision = rng.normal(size=(9, 16)).astype(np.float32)
    want = naive_hidden(text, vision, w_q, w_k, 2, 2)
    assert_scores_close(adp.score_hidden(text, vision, w_q, w_k, 2), want)
    assert adp.Query.build(text, w_q, w_k, 2).eps is None


@pytest.mark.parametrize(("heads", "kv_heads"), [(4, 4), (8, 2)])
def test_projections_against_naive(heads: int, kv_heads: int) -> None:
    rng = np.random.default_rng(11)
    d = 16
    q = rng.normal(size=(5, heads * d)).astype(np.float32)
    k = rng.normal(size=(40, kv_heads * d)).astype(np.float32)
    want = naive_from_projections(q.astype(np.float64), k.astype(np.float64), heads, kv_heads)
    assert_scores_close(adp.score(q, k, heads, kv_heads), want)


def test_batches() -> None:
    rng = np.random.default_rng(12)
    w_q, w_k, b_q, b_k, gamma = layer(rng, 32, 4, 2, 8, True)
    text = rng.normal(size=(3, 6, 32)).astype(np.float32)
    vision = rng.normal(size=(3, 20, 32)).astype(np.float32)
    got = adp.score_hidden(text, vision, w_q, w_k, 4, 2, b_q, b_k, gamma)
    assert got.shape == (3, 20)
    for b in range(3):
        want = adp.score_hidden(text[b], vision[b], w_q, w_k, 4, 2, b_q, b_k, gamma)
        np.testing.assert_array_equal(got[b], want)
    # one instruction for a batch of vision states
    shared = adp.score_hidden(text[0], vision, w_q, w_k, 4, 2, b_q, b_k, gamma)
    query = adp.Query.build(text[0], w_q, w_k, 4, 2, b_q, b_k, gamma)
    np.testing.assert_array_equal(shared, query.score(vision))
    for b in range(3):
        np.testing.assert_array_equal(query.score(vision[b]), shared[b])
    q = rng.normal(size=(3, 4, 32)).astype(np.float32)
    k = rng.normal(size=(3, 10, 16)).astype(np.float32)
    batched = adp.score(q, k, 4, 2)
    assert batched.shape == (3, 10)
    for b in range(3):
        np.testing.assert_array_equal(batched[b], adp.score(q[b], k[b], 4, 2))


def test_other_dtypes_are_converted() -> None:
    rng = np.random.default_rng(13)
    w_q, w_k, _, _, gamma = layer(rng, 16, 2, 2, 8, False)
    text = rng.normal(size=(3, 16))
    vision = rng.normal(size=(9, 16))
    want = adp.score_hidden(
        text.astype(np.float32), vision.astype(np.float32), w_q, w_k, 2, norm_weight=gamma
    )
    got = adp.score_hidden(
        text, vision.T.copy().T, w_q.astype(np.float64), w_k, 2, norm_weight=gamma.tolist()
    )
    np.testing.assert_array_equal(got, want)


def test_shape_errors_name_the_argument() -> None:
    rng = np.random.default_rng(14)
    w_q, w_k, _, b_k, gamma = layer(rng, 16, 4, 2, 4, True)
    text = rng.normal(size=(3, 16)).astype(np.float32)
    vision = rng.normal(size=(9, 16)).astype(np.float32)
    with pytest.raises(adp.ShapeError, match=r"w_k: expected shape \(8, 16\) \(N_kv·d, D\)"):
        adp.Query.build(text, w_q, w_q, 4, kv_heads=2)
    with pytest.raises(adp.ShapeError, match=r"vision: expected \(L_vis, D\) with D = 16"):
        adp.Query.build(text, w_q, w_k, 4, 2).score(vision[:, :8])
    with pytest.raises(adp.ShapeError, match=r"text: expected a 2-D array \(L_txt, D\)"):
        adp.Query.build(text[0], w_q, w_k, 4, 2)
    with pytest.raises(adp.ShapeError, match=r"b_q: expected shape \(16,\)"):
        adp.Query.build(text, w_q, w_k, 4, 2, b_q=b_k)
    with pytest.raises(adp.ShapeError, match=r"norm_weight: expected shape \(16,\) \(D\)"):
        adp.Query.build(text, w_q, w_k, 4, 2, norm_weight=gamma[:4])
    with pytest.raises(adp.ShapeError, match="w_q: expected a width divisible by heads = 5"):
        adp.Query.build(text, w_q, w_k, 5)
    with pytest.raises(
        adp.InvalidValueError, match=r"heads: kv_heads \(3\) must divide heads \(4\)"
    ):
        adp.Query.build(text, w_q, w_k, 4, 3)
    with pytest.raises(adp.InvalidValueError, match="eps: must be finite"):
        adp.Query.build(text, w_q, w_k, 4, 2, eps=-1.0)
    with pytest.raises(adp.ShapeError, match=r"k: expected the batch size 2 of q \(2, 3, 16\)"):
        adp.score(np.zeros((2, 3, 16), np.float32), np.zeros((3, 9, 8), np.float32), 4, 2)
    with pytest.raises(adp.ShapeError, match=r"k: expected width N_kv·d = 2·4 = 8"):
        adp.score(np.zeros((3, 16), np.float32), np.zeros((9, 16), np.float32), 4, 2)
    with pytest.raises(adp.InputTypeError, match="text: expected real numbers"):
        adp.Query.build(text.astype(np.complex64), w_q, w_k, 4, 2)


def test_threads_share_one_query() -> None:
    rng = np.random.default_rng(15)
    w_q, w_k, b_q, b_k, gamma = layer(rng, 256, 8, 2, 16, True)
    text = rng.normal(size=(12, 256)).astype(np.float32)
    visions = [rng.normal(size=(512, 256)).astype(np.float32) for _ in range(8)]
    query = adp.Query.build(text, w_q, w_k, 8, 2, b_q, b_k, gamma)
    want = [query.score(v) for v in visions]
    wanted_kept = [adp.select(s, 0.5, views=2, split="0.4:0.6") for s in want]
    errors: list[BaseException] = []

    def work(i: int) -> None:
        try:
            for _ in range(20):
                for j in range(i, i + 8):
                    v = visions[j % 8]
                    s = query.score(v)
                    np.testing.assert_array_equal(s, want[j % 8])
                    np.testing.assert_array_equal(
                        adp.select(s, 0.5, views=2, split="0.4:0.6"), wanted_kept[j % 8]
                    )
        except BaseException as e:
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
