"""adp.torch against the Rust path and against a naive torch attention-score computation
on tiny random Hugging Face models (Llama: MHA, Qwen2: GQA with q/k biases)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import adp

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

import adp.torch as at  # noqa: E402

HIDDEN = 64


def tiny_llama() -> Any:
    cfg = transformers.LlamaConfig(
        hidden_size=HIDDEN,
        intermediate_size=128,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=4,
        vocab_size=100,
        rms_norm_eps=1e-5,
    )
    torch.manual_seed(0)
    return transformers.LlamaModel(cfg).eval()


def tiny_qwen2() -> Any:
    cfg = transformers.Qwen2Config(
        hidden_size=HIDDEN,
        intermediate_size=128,
        num_hidden_layers=2,
        num_attention_heads=8,
        num_key_value_heads=2,
        vocab_size=100,
        rms_norm_eps=1e-6,
    )
    torch.manual_seed(1)
    model = transformers.Qwen2Model(cfg).eval()
    with torch.no_grad():  # random biases (HF initialises them to zero)
        for layer in model.layers:
            layer.self_attn.q_proj.bias.normal_(0, 0.5)
            layer.self_attn.k_proj.bias.normal_(0, 0.5)
            layer.input_layernorm.weight.uniform_(0.5, 1.5)
    return model


MODELS = {"llama": tiny_llama, "qwen2": tiny_qwen2}


def naive_scores(layer: Any, text: Any, vision: Any) -> Any:
    """The direct form with the layer's own modules: norm, both projections, per-head
    Q·Kᵀ/√d (no softmax, no rotary embedding), mean over heads and text tokens."""
    attn = layer.self_attn
    d = attn.head_dim
    with torch.no_grad():
        q = attn.q_proj(layer.input_layernorm(text)).double()
        k = attn.k_proj(layer.input_layernorm(vision)).double()
    heads, kv = q.shape[-1] // d, k.shape[-1] // d
    q = q.unflatten(-1, (heads, d)).transpose(-2, -3)  # (..., H, T, d)
    k = k.unflatten(-1, (kv, d)).transpose(-2, -3)
    k = k.repeat_interleave(heads // kv, dim=-3)
    logits = q @ k.transpose(-1, -2) / d**0.5  # (..., H, T, V)
    return logits.mean(dim=(-3, -2))


def states(seed: int, *shape: int) -> Any:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, generator=g)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_layer_weights_from_hf(name: str) -> None:
    model = MODELS[name]()
    w = at.LayerWeights.from_layer(model.layers[0])
    cfg = model.config
    assert (w.heads, w.kv_heads, w.head_dim) == (
        cfg.num_attention_heads,
        cfg.num_key_value_heads,
        HIDDEN // cfg.num_attention_heads,
    )
    assert w.eps == cfg.rms_norm_eps
    assert (w.b_q is not None) == (name == "qwen2")


@pytest.mark.parametrize("name", sorted(MODELS))
def test_against_naive_torch(name: str) -> None:
    model = MODELS[name]()
    layer = model.layers[0]
    text, vision = states(2, 9, HIDDEN), states(3, 48, HIDDEN)
    want = naive_scores(layer, text, vision)
    query = at.TorchQuery.build(text, at.LayerWeights.from_layer(layer))
    got = query.score(vision)
    assert got.dtype == torch.float32
    scale = want.abs().max().item()
    assert (got.double() - want).abs().max().item() <= 2e-5 * scale
    # a batch of instructions
    tb, vb = states(4, 3, 9, HIDDEN), states(5, 3, 48, HIDDEN)
    batched = at.TorchQuery.build(tb, at.LayerWeights.from_layer(layer)).score(vb)
    assert batched.shape == (3, 48)
    assert (batched.double() - naive_scores(layer, tb, vb)).abs().max().item() <= 2e-5 * scale * 4


@pytest.mark.parametrize("name", sorted(MODELS))
def test_against_the_rust_path(name: str) -> None:
    model = MODELS[name]()
    layer = model.layers[0]
    w = at.LayerWeights.from_layer(layer)
    text, vision = states(6, 11, HIDDEN), states(7, 64, HIDDEN)

    def np32(t: Any) -> Any:
        return None if t is None else t.detach().numpy()

    rust = adp.Query.build(
        np32(text), np32(w.w_q), np32(w.w_k), w.heads, w.kv_heads,
        np32(w.b_q), np32(w.b_k), np32(w.norm_weight), w.eps,
    )  # fmt: skip
    rust_scores = rust.score(np32(vision))
    torch_scores = at.TorchQuery.build(text, w).score(vision)
    np.testing.assert_allclose(
        torch_scores.numpy(), rust_scores, rtol=0, atol=1e-5 * np.abs(rust_scores).max()
    )
    # Rust accepts the CPU tensors themselves (read in place through .numpy()).
    from_tensors = adp.Query.build(
        text, w.w_q, w.w_k, w.heads, w.kv_heads, w.b_q, w.b_k, w.norm_weight, w.eps
    )
    np.testing.assert_array_equal(from_tensors.score(vision), rust_scores)
    for views, split in ((None, None), ([32, 32], [0.4, 0.6]), (2, "0.3:0.7")):
        for rounding in ("official", "paper"):
            for order in ("position", "score"):
                got = at.select(torch_scores, 0.4, views, split, rounding, order)
                want = adp.select(torch_scores.numpy(), 0.4, views, split, rounding, order)  # type: ignore[arg-type]
                assert got.tolist() == want.tolist()
                # independently computed scores pick the same tokens
                assert (
                    got.tolist()
                    == adp.select(rust_scores, 0.4, views, split, rounding, order).tolist()
                )  # type: ignore[arg-type]


def test_selection_matches_rust_on_ties_and_batches() -> None:
    g = torch.Generator().manual_seed(8)
    for trial in range(200):
        n = int(torch.randint(4, 80, (1,), generator=g))
        scores = (
            torch.randint(0, 4, (3, n), generator=g).float()
            if trial % 2
            else torch.randn(3, n, generator=g)
        )
        ratio = float(torch.rand(1, generator=g)) * 0.9 + 0.1
        views = 2 if n % 2 == 0 else None
        split = [0.3, 0.7] if views else None
        try:
            want = adp.select_batch(scores.numpy(), ratio, views, split)
        except adp.InvalidValueError:
            continue
        assert at.select(scores, ratio, views, split).tolist() == want.tolist()
        mean = adp.select_batch(scores.numpy(), ratio, views, split, batch_mean=True)
        assert at.select(scores, ratio, views, split, batch_mean=True).tolist() == mean.tolist()
        for b in range(3):
            assert at.select(scores[b], ratio, views, split).tolist() == want[b].tolist()


def test_select_errors() -> None:
    s = torch.tensor([0.0, 1.0, float("nan"), 3.0])
    with pytest.raises(adp.InvalidValueError, match="NaN score at index 2 of sample 0"):
        at.select(s, 0.5)
    # unchecked, a NaN ranks last
    assert at.select(s, 0.75, validate=False).tolist() == [0, 1, 3]
    with pytest.raises(adp.ShapeError, match="views: expected view sizes summing to the 4"):
        at.select(torch.zeros(4), 0.5, views=[1, 2])
    with pytest.raises(adp.InvalidValueError, match="fewer than the 4 views"):
        at.select(torch.zeros(8), 0.25, views=4)
    with pytest.raises(adp.ShapeError, match="scores: expected"):
        at.select(torch.zeros(2, 2, 2), 0.5)


def test_bfloat16_model_scores_close_to_float32() -> None:
    model = tiny_llama()
    layer = model.layers[0]
    text, vision = states(9, 9, HIDDEN), states(10, 48, HIDDEN)
    f32 = at.TorchQuery.build(text, at.LayerWeights.from_layer(layer)).score(vision)
    model16 = model.to(torch.bfloat16)
    w16 = at.LayerWeights.from_layer(model16.layers[0])
    s16 = at.TorchQuery.build(text.bfloat16(), w16).score(vision.bfloat16())
    assert s16.dtype == torch.float32  # accumulates in float32 whatever the model's dtype
    assert (s16 - f32).abs().max().item() < 0.05 * f32.abs().max().item()


def test_vision_selector_caches_queries_and_keeps_positions(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    built: list[tuple[int, ...]] = []
    build = at.TorchQuery.build

    def counting(text: Any, *args: Any, **kwargs: Any) -> Any:
        built.append(tuple(text.shape))
        return build(text, *args, **kwargs)

    monkeypatch.setattr(at.TorchQuery, "build", staticmethod(counting))
    model = tiny_qwen2()
    sel = at.VisionSelector(
        model.layers[0], ratio=0.5, views=[16, 16], split=[0.4, 0.6], cache_size=2
    )
    text, vision = states(11, 1, 7, HIDDEN), states(12, 1, 32, HIDDEN)
    ids = torch.arange(7).unsqueeze(0)
    first = sel.select(vision, text, token_ids=ids, positions=(1, 5))
    assert len(built) == 1
    assert first.pruned
    assert first.embeddings.shape == (1, 16, HIDDEN)
    assert first.indices is not None
    assert first.indices.shape == (1, 16)
    assert torch.equal(first.embeddings[0], vision[0, first.indices[0]])
    assert first.position_ids is not None
    assert first.position_ids.tolist()[0] == [
        0,
        *(1 + first.indices[0]).tolist(),
        33,
        34,
        35,
        36,
        37,
    ]
    # Token ids at layer 0 are the text's content (its embeddings): the query is served
    # from the cache, not built again, even for other states under the same ids. They are
    # shifted, a change the layer's RMSNorm does not cancel (a scale it would): without
    # the cache they score otherwise.
    assert first.scores is not None
    shifted = text + 1.0
    again = sel.select(vision, shifted, token_ids=ids)
    assert len(built) == 1
    assert again.scores is not None
    assert torch.equal(again.scores, first.scores)
    uncached = at.VisionSelector(
        model.layers[0], ratio=0.5, views=[16, 16], split=[0.4, 0.6], cache_size=0
    ).select(vision, shifted, token_ids=ids)
    assert len(built) == 2
    assert uncached.scores is not None
    assert not torch.equal(uncached.scores, first.scores)
    fresh = sel.select(vision, -text)  # no key: rebuilt
    assert len(built) == 3
    assert fresh.scores is not None
    assert not torch.equal(fresh.scores, first.scores)
    sel.query(text, token_ids="b")
    sel.query(text, token_ids="c")
    assert len(sel._queries) == 2
    assert sel.kept(32) == 16
    unbatched = sel.select(vision[0], text[0], token_ids=ids)
    assert unbatched.embeddings.shape == (16, HIDDEN)


def test_pruned_forward_runs_on_sdpa_without_attentions() -> None:
    model = tiny_llama()  # default attention implementation (SDPA): no output_attentions
    sel = at.VisionSelector(model.layers[0], ratio=0.25, views=2)
    pruner = at.ActionAwarePruner(sel, adp.Gate("official", initial_state="pruned"))
    bos, text = states(13, 1, 1, HIDDEN), states(14, 1, 6, HIDDEN)
    vision = states(15, 1, 32, HIDDEN)
    assert pruner.pruned
    out = pruner(vision, text, token_ids="pick", positions=(1, 6))
    assert out.pruned
    assert out.position_ids is not None
    seq = torch.cat([bos, out.embeddings, text], dim=1)
    with torch.no_grad():
        hidden = model(
            inputs_embeds=seq, position_ids=out.position_ids, attention_mask=out.attention_mask
        ).last_hidden_state
    assert hidden.shape == (1, 1 + 8 + 6, HIDDEN)
    assert torch.isfinite(hidden).all()


def test_action_aware_pruner_loop() -> None:
    model = tiny_llama()
    pruner = at.ActionAwarePruner.from_config(
        {"preset": "paper", "cold_start": 0, "selector": {"ratio": 0.5, "split": [0.5, 0.5]}},
        model.layers[0],
        views=2,
    )
    assert pruner.selector.ratio == 0.5
    text, vision = states(16, 6, HIDDEN), states(17, 32, HIDDEN)
    seen = []
    for w in range(6):
        out = pruner(vision, text, token_ids="task")
        seen.append((pruner.gate.window, out.pruned, out.embeddings.shape[0]))
        chunk = torch.full((8, 7), 0.01 * (1 + w % 2))
        pruner.end_window(chunk)
    assert pruner.forwards == 6
    assert pruner.pruned_forwards == sum(p for _, p, _ in seen)
    assert all(n == (16 if p else 32) for _, p, n in seen)
    assert [d.window for d in pruner.gate.history] == [2, 3, 4, 5, 6, 7]
    assert all(p == (d.state == "pruned") for (_, p, _), d in zip(seen[1:], pruner.gate.history))
    with pytest.raises(adp.InvalidValueError, match="actions"):
        pruner.end_window()
    pruner.reset()
    assert pruner.gate.window == 1
    observed = at.ActionAwarePruner(at.VisionSelector(model.layers[0]))
    observed.observe([0.0, 0.0, 0.0])
    observed.observe([0.1, 0.0, 0.0])
    assert observed.end_window().window == 2


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_on_cuda_matches_cpu() -> None:
    model = tiny_qwen2()
    text, vision = states(18, 1, 9, HIDDEN), states(19, 1, 64, HIDDEN)
    cpu = at.VisionSelector(model.layers[0], ratio=0.4, views=2, split=[0.4, 0.6]).select(
        vision, text
    )
    gpu_model = model.cuda()
    gpu = at.VisionSelector(gpu_model.layers[0], ratio=0.4, views=2, split=[0.4, 0.6]).select(
        vision.cuda(), text.cuda()
    )
    assert gpu.embeddings.device.type == "cuda"
    assert gpu.indices is not None
    assert cpu.indices is not None
    assert gpu.indices.cpu().tolist() == cpu.indices.tolist()
