"""The text query of SPEC §5 on the device: built once per instruction, then one pass
over the vision states per step."""

from __future__ import annotations

import dataclasses
from typing import Optional, Union

import torch

from adp._errors import InvalidValueError, ShapeError
from adp.torch._checks import as_f32, check_mask, check_same_device, check_states, shape
from adp.torch._weights import LayerWeights

__all__ = ["TorchQuery"]


def _mean_square(x: torch.Tensor) -> torch.Tensor:
    """``mean(x²)`` over the last axis, in one pass without a temporary (on CPU,
    ``x.pow(2).mean(-1)`` is the same number several times slower)."""
    norm: torch.Tensor = torch.linalg.vector_norm(x, dim=-1)
    return norm.square() / x.shape[-1]


def _rms(x: torch.Tensor, gain: Optional[torch.Tensor], eps: float) -> torch.Tensor:
    """``x / sqrt(mean(x²) + ε) ⊙ γ`` over the last axis (``γ = None``: no gain)."""
    out = x * torch.rsqrt(_mean_square(x).unsqueeze(-1) + eps)
    return out * gain if gain is not None else out


def _normed(x: torch.Tensor, weights: LayerWeights) -> torch.Tensor:
    """``n(α·x)``, the layer's input norm of the scaled states, in ``float32``:
    ``γ ⊙ x / sqrt(mean(x²) + ε/α²)``, or ``α·x`` without a norm."""
    alpha = weights.input_scale
    gain = weights.gain()
    if gain is None:
        return x * alpha if alpha != 1.0 else x
    return _rms(x, gain, weights.eps / alpha**2)


def _head_norm(x: torch.Tensor, weight: torch.Tensor, weights: LayerWeights) -> torch.Tensor:
    """The per-head RMSNorm (``q_norm``/``k_norm``) over the last axis ``d``."""
    gain = as_f32(weight)
    if weights.head_norm_offset:
        gain = gain + weights.head_norm_offset
    return _rms(x, gain, weights.head_norm_eps)


def _project(x: torch.Tensor, w: torch.Tensor, b: Optional[torch.Tensor]) -> torch.Tensor:
    """``x·Wᵀ + b`` in ``float32``, the product in the weights' dtype as the model computes
    it (``float32`` accumulation), so that a ``bfloat16`` weight is never copied."""
    out = x @ w.T if w.dtype == torch.float32 else (x.to(w.dtype) @ w.T).float()
    return out + as_f32(b) if b is not None else out


@dataclasses.dataclass(frozen=True)
class TorchQuery:
    """A text query ready to score vision states (SPEC §5, factorised), on the device.

    With ``s = Σ_t n(x_t)``, ``q̄ = W_Q·s + L_txt·b_Q``, ``u_g = Σ_{h∈g} q̄_h``,
    ``w = W_Kᵀ·u``: ``weight = γ ⊙ w``, ``scale = c = σ/(N_h·L_txt)`` (``σ`` the layer's
    logit scale, ``1/√d`` by default), ``offset = c·u·b_K``, ``eps`` the input norm's ε
    (divided by ``α²`` for an input scale ``α``). For a batch of instructions
    ``weight`` is ``(B, D)`` and ``offset`` ``(B,)``; with a text mask ``L_txt`` counts
    each sample's real tokens, and ``scale`` and ``text_len`` are ``(B,)`` tensors.

    Where the key side is not linear in the vision states (a per-head ``k_norm``,
    Qwen3 and Gemma 3), the fused form does not hold: then ``key`` holds the layer's
    weights, ``weight`` is ``u`` (``N_kv·d`` per instruction, ``q̄`` summed per key head
    after the per-head ``q_norm``), and :meth:`score` computes every key exactly,
    ``Φ(v) = c·Σ_g u_g·k_norm(W_K·n(x_v) + b_K)_g``.
    """

    weight: torch.Tensor
    scale: Union[float, torch.Tensor]
    offset: Optional[torch.Tensor]
    eps: Optional[float]
    text_len: Union[int, torch.Tensor]
    key: Optional[LayerWeights] = None

    @classmethod
    @torch.no_grad()
    def build(
        cls,
        text: torch.Tensor,
        weights: LayerWeights,
        text_mask: Optional[torch.Tensor] = None,
    ) -> TorchQuery:
        """Builds the query of ``text`` ``(L_txt, D)`` (or a batch ``(B, L_txt, D)``),
        the hidden states before the layer's input norm. ``text_mask`` (the shape of
        ``text`` without ``D``; ``bool`` or 0/1 integers, as a tokenizer's attention
        mask) excludes padding from ``s`` and from ``L_txt``. Two matrix-vector products
        (per-token projections of the text where the layer has a ``q_norm``)."""
        check_states("text", text)
        if text.dim() not in (2, 3) or text.shape[-1] != weights.hidden:
            raise ShapeError(
                f"text: expected (L_txt, D) or (B, L_txt, D) with D = {weights.hidden}, "
                f"got {shape(text)}"
            )
        check_same_device("text", text, weights.w_q.device)
        if text.shape[-2] == 0:
            raise InvalidValueError("text_len: at least one text token is needed to score")
        x = as_f32(text)
        mask = None
        lengths: Union[int, torch.Tensor] = int(text.shape[-2])
        if text_mask is not None:
            mask = check_mask("text_mask", text_mask, tuple(text.shape[:-1]))
            mask = mask.to(text.device)
            counts = mask.sum(dim=-1)
            empty = torch.nonzero(counts.reshape(-1) == 0)
            if empty.numel():  # one host read: a sample without text cannot be scored
                raise InvalidValueError(
                    f"text_mask: sample {int(empty[0])} has no text token to score with"
                )
            lengths = counts
        nx = _normed(x, weights)
        if mask is not None:
            nx = torch.where(mask.unsqueeze(-1), nx, 0.0)
        heads, kv, d = weights.heads, weights.kv_heads, weights.head_dim
        lead = tuple(x.shape[:-2])
        len_f = lengths if isinstance(lengths, int) else lengths.to(torch.float32)
        if weights.q_norm is None:
            q_bar = nx.sum(dim=-2) @ as_f32(weights.w_q).T
            if weights.b_q is not None:
                b_q = as_f32(weights.b_q)
                q_bar = q_bar + (len_f * b_q if isinstance(len_f, int) else len_f[..., None] * b_q)
        else:  # per-token queries, then the per-head norm, then the sum over text tokens
            q = _project(nx, weights.w_q, weights.b_q)
            q = q.reshape(*q.shape[:-1], heads, d)
            q = _head_norm(q, weights.q_norm, weights)
            if mask is not None:
                q = torch.where(mask[..., None, None], q, 0.0)
            q_bar = q.sum(dim=-3).reshape(*lead, heads * d)
        u = q_bar.reshape(*lead, kv, heads // kv, d).sum(dim=-2).reshape(*lead, kv * d)
        sigma = weights.logit_scale
        scale: Union[float, torch.Tensor] = (
            sigma / (heads * lengths)
            if isinstance(lengths, int)
            else sigma / (heads * lengths.to(torch.float32))
        )
        if not weights.linear_keys:
            return cls(weight=u, scale=scale, offset=None, eps=None, text_len=lengths, key=weights)
        w = u @ as_f32(weights.w_k)
        offset = None
        if weights.b_k is not None:
            offset = scale * (u * as_f32(weights.b_k)).sum(dim=-1)
        gain = weights.gain()
        alpha = weights.input_scale
        if gain is not None:
            weight, eps = w * gain, weights.eps / alpha**2
        else:
            weight, eps = (w * alpha if alpha != 1.0 else w), None
        return cls(weight=weight, scale=scale, offset=offset, eps=eps, text_len=lengths)

    @property
    def hidden(self) -> int:
        """Hidden size ``D``."""
        return self.key.hidden if self.key is not None else int(self.weight.shape[-1])

    @property
    def batch(self) -> Optional[int]:
        """The number of instructions of a batched query, ``None`` for one."""
        return int(self.weight.shape[0]) if self.weight.dim() == 2 else None

    @torch.no_grad()
    def score(self, vision: torch.Tensor) -> torch.Tensor:
        """``float32`` scores ``(L_vis,)`` of vision states ``(L_vis, D)``, or ``(B, L_vis)``
        of ``(B, L_vis, D)`` (SPEC §5): ``c·(x_v·w) / sqrt(mean(x_v²) + ε) + c·u·b_K``, or
        exactly through the key projection (see the class docs)."""
        check_states("vision", vision)
        if vision.dim() not in (2, 3) or vision.shape[-1] != self.hidden:
            raise ShapeError(
                f"vision: expected (L_vis, D) or (B, L_vis, D) with D = {self.hidden}, "
                f"got {shape(vision)}"
            )
        check_same_device("vision", vision, self.weight.device)
        batch = self.batch
        if batch is not None and (vision.dim() != 3 or vision.shape[0] != batch):
            raise ShapeError(
                f"vision: expected a batch of {batch} (one per instruction of the query), "
                f"got {shape(vision)}"
            )
        x = as_f32(vision)
        if self.key is not None:
            w = self.key
            k = _project(_normed(x, w), w.w_k, w.b_k)
            k = k.reshape(*k.shape[:-1], w.kv_heads, w.head_dim)
            assert w.k_norm is not None
            x = _head_norm(k, w.k_norm, w).flatten(-2)
        dot = x @ self.weight if batch is None else (x @ self.weight.unsqueeze(-1)).squeeze(-1)
        if self.key is None and self.eps is not None:
            dot = dot * torch.rsqrt(_mean_square(x) + self.eps)
        scale = self.scale
        scores = dot * (scale.unsqueeze(-1) if isinstance(scale, torch.Tensor) else scale)
        if self.offset is not None:
            scores = scores + (self.offset if self.offset.dim() == 0 else self.offset.unsqueeze(-1))
        return scores
