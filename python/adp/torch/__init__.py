"""ADP for PyTorch models: the selector on the tensors' own device, and the policy-loop
helper that ties a :class:`adp.Gate` to it.

Everything here is torch ops on the device and dtype the model uses, accumulating in
``float32``; nothing leaves the device on the pruned path (the quotas of SPEC §6 depend
on shapes only and are computed once on the host; the gate's decision is a host bool).

- :class:`LayerWeights` reads the scoring layer of a Hugging Face decoder of a known
  type (:data:`LAYER_TYPES`: Llama, Mistral, Mixtral, Qwen2, Qwen3, Qwen3-MoE, Gemma,
  Gemma 2, Gemma 3): the input norm (``(1 + w)`` gains for Gemma), ``q_proj``/``k_proj``
  with their biases, per-head ``q_norm``/``k_norm`` (Qwen3, Gemma 3), grouped-query
  attention from the projections' shapes, the logit scale; any other type is refused.
- :class:`TorchQuery` is the factorised text query of SPEC §5: built once per
  instruction, then a step costs one pass over the vision tokens,
  ``Φ(v) = c·((x_v ⊙ γ)·w) / sqrt(mean(x_v²) + ε) + c·u·b_K`` (exactly through the key
  projection where a per-head ``k_norm`` makes the keys non-linear). No
  ``output_attentions`` is needed, so it works with SDPA and FlashAttention.
- :func:`select` keeps the top share per view with exactly SPEC §6's semantics
  (official or paper quotas, larger score first, equal scores by lower index).
- :class:`VisionSelector` = weights + a query cache keyed by content and by the
  weights' versions (:class:`WeightsWatch`) + selection, returning the kept vision
  embeddings, their indices, and the ``position_ids`` and ``attention_mask`` of the
  shortened sequence.
- :class:`ActionAwarePruner` decides after each chunk (the gate, or one gate per sample)
  and prunes, or not, the next forward.
- :mod:`adp.torch.integration` is the integration kit: what an integration of adp into
  a policy's own code needs (settings, the object that runs, instance patches, call
  counters, episodes and their record), shared by :mod:`adp.integrations`.

Requires ``torch`` (``pip install adp-py[torch]``).
"""

from __future__ import annotations

from adp.torch._pruner import ActionAwarePruner
from adp.torch._query import TorchQuery
from adp.torch._select import position_ids, quotas, select
from adp.torch._selector import Selection, VisionSelector
from adp.torch._weights import FAMILIES, LAYER_TYPES, LayerWeights, WeightsWatch

__all__ = [
    "FAMILIES",
    "LAYER_TYPES",
    "ActionAwarePruner",
    "LayerWeights",
    "Selection",
    "TorchQuery",
    "VisionSelector",
    "WeightsWatch",
    "position_ids",
    "quotas",
    "select",
]
