"""adp.torch scores every layer type it accepts exactly as the layer's own modules compute
the attention logits (norm with its gain, projections with biases, per-head q/k norms,
the layer's logit scale), on tiny random transformers models; unknown types are refused."""

from __future__ import annotations

from typing import Any, Callable

import pytest

import adp

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

import adp.torch as at  # noqa: E402

HIDDEN = 64


def _config(name: str, **extra: Any) -> Any:
    cls = getattr(transformers, f"{name}Config", None)
    if cls is None:
        pytest.skip(f"transformers {transformers.__version__} has no {name}Config")
    return cls(
        hidden_size=HIDDEN,
        intermediate_size=96,
        num_hidden_layers=3,
        num_attention_heads=8,
        num_key_value_heads=2,
        head_dim=16,  # ≠ D / N_h (Gemma, Qwen3 set it apart from the hidden size)
        vocab_size=64,
        rms_norm_eps=1e-5,
        **extra,
    )


def _randomise(model: Any, seed: int) -> Any:
    """Random norm gains and biases everywhere (transformers initialises them to 1 or 0,
    which would hide a missed gain offset or bias)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "norm" in name:
                p.copy_(torch.rand(p.shape, generator=g) * 1.5 - 0.25)
            elif name.endswith("bias"):
                p.copy_(torch.randn(p.shape, generator=g) * 0.5)
    return model.eval()


def _model(name: str, model_cls: str = "", **extra: Any) -> Callable[[], Any]:
    def build() -> Any:
        cfg = _config(name, **extra)
        torch.manual_seed(3)
        return _randomise(getattr(transformers, model_cls or f"{name}Model")(cfg), 4)

    return build


MODELS: dict[str, Callable[[], Any]] = {
    "llama": _model("Llama"),
    "mistral": _model("Mistral"),
    "mixtral": _model("Mixtral", num_local_experts=2, num_experts_per_tok=1),
    "qwen2": _model("Qwen2"),
    "qwen3": _model("Qwen3"),
    "qwen3_moe": _model("Qwen3Moe", num_experts=2, num_experts_per_tok=1, moe_intermediate_size=32),
    "gemma": _model("Gemma"),
    "gemma2": _model("Gemma2", query_pre_attn_scalar=24),
    "gemma3": _model("Gemma3Text", "Gemma3TextModel", query_pre_attn_scalar=24),
}
FAMILY = {
    "llama": "llama",
    "mistral": "llama",
    "mixtral": "llama",
    "qwen2": "llama",
    "qwen3_moe": "qwen3",
    "qwen3": "qwen3",
    "gemma": "gemma",
    "gemma2": "gemma",
    "gemma3": "gemma3",
}


def naive_scores(layer: Any, text: Any, vision: Any) -> Any:
    """SPEC §5 in the direct form with the layer's own modules, in float64: the input
    norm, both projections, the per-head q/k norms where the layer has them, per-head
    ``q·k`` times the layer's logit scale (no softmax, no rotary embedding), mean over
    heads and text tokens."""
    attn = layer.self_attn
    d = attn.head_dim
    with torch.no_grad():
        q = attn.q_proj(layer.input_layernorm(text))
        k = attn.k_proj(layer.input_layernorm(vision))
        q = q.unflatten(-1, (q.shape[-1] // d, d))
        k = k.unflatten(-1, (k.shape[-1] // d, d))
        if getattr(attn, "q_norm", None) is not None:
            q, k = attn.q_norm(q), attn.k_norm(k)
    q, k = q.double().transpose(-2, -3), k.double().transpose(-2, -3)  # (..., H, T, d)
    k = k.repeat_interleave(q.shape[-3] // k.shape[-3], dim=-3)
    scaling = getattr(attn, "scaling", d**-0.5)  # transformers 4.x Llama: no attribute
    logits = q @ k.transpose(-1, -2) * scaling  # (..., H, T, V)
    return logits.mean(dim=(-3, -2))


def layer_inputs(model: Any, embeds: Any) -> list[Any]:
    """What each decoder layer receives when ``embeds`` is the model's ``inputs_embeds``."""
    seen: dict[int, Any] = {}
    hooks = [
        layer.register_forward_pre_hook(
            lambda _m, args, kwargs, i=i: seen.__setitem__(
                i, (args[0] if args else kwargs["hidden_states"]).detach().clone()
            ),
            with_kwargs=True,
        )
        for i, layer in enumerate(model.layers)
    ]
    try:
        with torch.no_grad():
            model(inputs_embeds=embeds, use_cache=False)
    finally:
        for h in hooks:
            h.remove()
    return [seen[i] for i in range(len(model.layers))]


def states(seed: int, *shape: int) -> Any:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_family_scores_as_the_layer_computes(name: str) -> None:
    model = MODELS[name]()
    embeds = states(5, 2, 9 + 40, HIDDEN)  # two samples: 9 text then 40 vision tokens
    inputs = layer_inputs(model, embeds)
    for index in (0, 2):
        layer = model.layers[index]
        w = at.LayerWeights.from_layer(layer)
        assert (w.layer_index, w.head_dim, w.heads, w.kv_heads) == (index, 16, 8, 2)
        assert w.linear_keys == (FAMILY[name] not in ("qwen3", "gemma3"))
        # layer 0: the inputs_embeds as passed; layer l: what layer l receives
        states_l = embeds if index == 0 else inputs[index]
        text, vision = states_l[:, :9], states_l[:, 9:]
        want = naive_scores(layer, inputs[index][:, :9], inputs[index][:, 9:])
        got = at.TorchQuery.build(text, w).score(vision)
        assert got.dtype == torch.float32
        scale = want.abs().max().item()
        err = (got.double() - want).abs().max().item()
        assert err <= 1e-5 * scale, f"{name} layer {index}: {err} of {scale}"
        # the kept tokens are the naive scores' (no near-ties in random states)
        sel = at.VisionSelector(layer, ratio=0.5, views=2, split=[0.4, 0.6])
        kept = sel.select(vision, text)
        assert kept.indices is not None
        for b in range(2):
            assert (
                kept.indices[b].tolist() == at.select(want[b].float(), 0.5, 2, [0.4, 0.6]).tolist()
            )


def test_gemma_gain_is_one_plus_w() -> None:
    layer = MODELS["gemma"]().layers[0]
    w = at.LayerWeights.from_layer(layer)
    assert w.norm_offset == 1.0
    gain = w.gain()
    assert gain is not None
    assert torch.equal(gain, layer.input_layernorm.weight.float() + 1.0)
    # read as a Llama layer (gain w), the same layer scores differently
    as_llama = at.LayerWeights.from_layer(layer, family="llama")
    text, vision = states(6, 9, HIDDEN), states(7, 40, HIDDEN)
    exact = at.TorchQuery.build(text, w).score(vision)
    wrong = at.TorchQuery.build(text, as_llama).score(vision)
    assert (exact - wrong).abs().max() > 1e-3 * exact.abs().max()


def test_an_input_scale_is_the_norm_of_the_scaled_states() -> None:
    """A model that multiplies ``inputs_embeds`` by ``√D`` in its forward (Gemma before
    transformers 5): scoring the unscaled states with ``input_scale`` is scoring the
    scaled ones; transformers 5 scales in the embedding module, so layer 0 gets 1."""
    model = MODELS["gemma"]()
    layer = model.layers[0]
    w = at.LayerWeights.from_layer(layer)
    alpha = float(torch.tensor(HIDDEN**0.5, dtype=torch.float32))
    in_embedding = "ScaledWordEmbedding" in type(model.embed_tokens).__name__
    assert w.input_scale == (1.0 if in_embedding else alpha)
    w = at.LayerWeights(**{**w.__dict__, "input_scale": 1.0})
    assert at.LayerWeights.from_layer(layer, input_scale=alpha).input_scale == alpha
    scaled = at.LayerWeights(**{**w.__dict__, "input_scale": alpha})
    text, vision = states(8, 9, HIDDEN), states(9, 40, HIDDEN)
    want = naive_scores(layer, text * alpha, vision * alpha)
    got = at.TorchQuery.build(text, scaled).score(vision)
    assert (got.double() - want).abs().max().item() <= 1e-5 * want.abs().max().item()
    # without a norm the scale is linear
    bare = at.LayerWeights(w.w_q, w.w_k, w.heads, w.kv_heads, input_scale=2.0)
    plain = at.LayerWeights(w.w_q, w.w_k, w.heads, w.kv_heads)
    assert torch.allclose(
        at.TorchQuery.build(text, bare).score(vision),
        at.TorchQuery.build(text * 2, plain).score(vision * 2),
        rtol=1e-5,
        atol=1e-6,
    )


def test_gemma2_logit_scale_is_query_pre_attn_scalar() -> None:
    layer = MODELS["gemma2"]().layers[0]
    w = at.LayerWeights.from_layer(layer)
    assert w.logit_scale == pytest.approx(24**-0.5)
    assert w.logit_scale != w.head_dim**-0.5


@pytest.mark.parametrize("name", ["qwen3", "gemma3"])
def test_head_norms_are_not_ignored(name: str) -> None:
    """Per-head q/k norms change the scores; dropping them (the fused form) would not
    pick the same tokens."""
    layer = MODELS[name]().layers[0]
    w = at.LayerWeights.from_layer(layer)
    assert w.q_norm is not None
    assert w.k_norm is not None
    fused = at.LayerWeights(**{**w.__dict__, "q_norm": None, "k_norm": None})
    text, vision = states(10, 9, HIDDEN), states(11, 256, HIDDEN)
    exact = at.select(at.TorchQuery.build(text, w).score(vision), 0.5)
    approx = at.select(at.TorchQuery.build(text, fused).score(vision), 0.5)
    assert exact.tolist() != approx.tolist()


def test_bfloat16_exact_keys_close_to_float32() -> None:
    model = MODELS["qwen3"]()
    text, vision = states(12, 9, HIDDEN), states(13, 40, HIDDEN)
    f32 = at.TorchQuery.build(text, at.LayerWeights.from_layer(model.layers[0])).score(vision)
    w16 = at.LayerWeights.from_layer(model.to(torch.bfloat16).layers[0])
    s16 = at.TorchQuery.build(text.bfloat16(), w16).score(vision.bfloat16())
    assert s16.dtype == torch.float32
    assert (s16 - f32).abs().max().item() < 0.05 * f32.abs().max().item()


class _Custom(torch.nn.Module):
    def __init__(self, layer: Any) -> None:
        super().__init__()
        self.self_attn = layer.self_attn
        self.input_layernorm = layer.input_layernorm


def test_unknown_layer_types_are_refused_by_name() -> None:
    llama = MODELS["llama"]().layers[0]
    with pytest.raises(adp.InputTypeError, match="decoder layer type _Custom"):
        at.LayerWeights.from_layer(_Custom(llama))
    with pytest.raises(adp.InputTypeError, match="_Custom"):
        at.VisionSelector(_Custom(llama))
    # a fork that computes its logits as Llama does: named explicitly
    w = at.LayerWeights.from_layer(_Custom(llama), family="llama")
    assert torch.equal(w.w_q, llama.self_attn.q_proj.weight)
    with pytest.raises(adp.InvalidValueError, match="family"):
        at.LayerWeights.from_layer(llama, family="olmo")
    # a known family whose structure differs is refused too, never scored approximately
    qwen3 = MODELS["qwen3"]().layers[0]
    with pytest.raises(adp.InputTypeError, match="q_norm/k_norm"):
        at.LayerWeights.from_layer(qwen3, family="llama")
    with pytest.raises(adp.InputTypeError, match="q_norm/k_norm"):
        at.LayerWeights.from_layer(llama, family="qwen3")
    odd = _Custom(llama)
    odd.input_layernorm = torch.nn.LayerNorm(HIDDEN)
    with pytest.raises(adp.InputTypeError, match="LayerNorm, not an RMSNorm"):
        at.LayerWeights.from_layer(odd, family="llama")
    with pytest.raises(adp.InputTypeError, match="Linear"):
        at.LayerWeights.from_layer(torch.nn.Linear(4, 4))


def test_a_subclass_of_a_known_type_is_known() -> None:
    model = MODELS["mistral"]()

    class Patched(type(model.layers[0])):  # type: ignore[misc]
        pass

    layer = model.layers[1]
    layer.__class__ = Patched
    assert at.LayerWeights.from_layer(layer).layer_index == 1
