"""The policy-loop helper: gates (one, or one per sample of a batch of episodes) tied to
a :class:`VisionSelector`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Optional, Union

import torch

import adp
from adp._errors import InputTypeError, InvalidValueError, ShapeError
from adp.torch._checks import shape
from adp.torch._select import Views
from adp.torch._selector import Selection, VisionSelector
from adp.torch._weights import LayerWeights
from adp.torch.integration import close_window, scoring_layer, to_host

__all__ = ["ActionAwarePruner"]


def _gates(gate: Union[adp.Gate, Sequence[adp.Gate], None]) -> list[adp.Gate]:
    if gate is None:
        return [adp.Gate("official")]
    if isinstance(gate, adp.Gate):
        return [gate]
    if isinstance(gate, Sequence) and gate and all(isinstance(g, adp.Gate) for g in gate):
        if len({id(g) for g in gate}) != len(gate):
            raise InvalidValueError("gate: each sample needs its own Gate, got one twice")
        return list(gate)
    raise InputTypeError(
        f"gate: expected an adp.Gate or a non-empty list of them, got {type(gate).__name__}"
    )


class ActionAwarePruner:
    """A :class:`adp.Gate` tied to a :class:`VisionSelector` for a policy loop.

    Before each forward, :meth:`__call__` prunes the vision tokens when the gate's
    state for the window about to run is ``"pruned"`` and passes them through
    otherwise; after each chunk, report the motion: commanded (:meth:`step` with the
    chunk's actions) or observed (:meth:`observe` at the window's start and after each
    executed action, then :meth:`close_window`), or :meth:`end_window`, which follows
    the preset's source. ``forwards`` and ``pruned_forwards`` count the calls (a forward
    counts as pruned when any sample was).

    ``gate`` may be a list of gates, one per sample of a batch of episodes: sample
    ``b`` is pruned when ``gates[b]`` says so; feed each gate its own episode's motion
    (``gates[b].observe(...)``, or :meth:`step_all`, :meth:`observe_all`,
    :meth:`close_windows`, :meth:`end_windows` with one row per sample).
    ``batch_mean`` overrides the selector's setting (one selection for the batch from
    the scores averaged over the samples pruned).
    """

    def __init__(
        self,
        selector: VisionSelector,
        gate: Union[adp.Gate, Sequence[adp.Gate], None] = None,
        *,
        batch_mean: Optional[bool] = None,
    ) -> None:
        if not isinstance(selector, VisionSelector):
            raise InputTypeError(
                f"selector: expected a VisionSelector, got {type(selector).__name__}"
            )
        self.selector = selector
        self.gates = _gates(gate)
        self.batch_mean = batch_mean
        self.forwards = 0
        self.pruned_forwards = 0

    @classmethod
    def from_config(
        cls,
        config: Any,
        layer: Union[torch.nn.Module, LayerWeights],
        views: Views = None,
        *,
        batch: Optional[int] = None,
        **selector_options: Any,
    ) -> ActionAwarePruner:
        """A pruner from a config file or dict (see :meth:`adp.Gate.from_config`): the
        gate from it (with the reference's ``use_dynamic_visual_strategy`` and
        ``qk_keep_enabled`` switches), and the selector's keep ratio and view split from
        its selector settings (the reference's ``qk_keep_ratio``, ``qk_keep_split``).

        ``layer`` is the model (its decoder layer ``qk_layer`` is taken) or the config's
        scoring layer itself: a layer whose index is known and differs raises
        :class:`adp.ConfigError`. ``batch``: that many gates from the config, one per
        sample of a batch of episodes."""
        gate = adp.Gate.from_config(config)
        settings = gate.selector
        scoring = scoring_layer(layer, int(settings["layer"]))
        if scoring is not layer and "embedding" not in selector_options:
            # a model: its input embedding makes layer 0's text states from token ids
            get = getattr(layer, "get_input_embeddings", None)
            embedding = get() if callable(get) and int(settings["layer"]) == 0 else None
            if isinstance(embedding, torch.nn.Module):
                selector_options["embedding"] = embedding
        selector = VisionSelector(
            scoring,
            ratio=settings["ratio"],
            views=views,
            split=settings["split"],
            **selector_options,
        )
        if batch is None:
            return cls(selector, gate)
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
            raise InvalidValueError(f"batch: expected a positive number of samples, got {batch!r}")
        return cls(selector, [gate] + [adp.Gate.from_config(config) for _ in range(batch - 1)])

    @property
    def gate(self) -> adp.Gate:
        """The gate (of a pruner with one gate)."""
        if len(self.gates) != 1:
            raise InvalidValueError(
                f"gate: this pruner has {len(self.gates)} gates, one per sample: use gates[b]"
            )
        return self.gates[0]

    @gate.setter
    def gate(self, gate: adp.Gate) -> None:
        self.gates = _gates(gate)

    @property
    def pruned(self) -> bool:
        """Whether the next forward (the window running now) prunes (any sample)."""
        return any(g.pruned for g in self.gates)

    @property
    def pruned_samples(self) -> list[bool]:
        """Per gate, whether its sample's next forward prunes."""
        return [g.pruned for g in self.gates]

    def __call__(
        self,
        vision: torch.Tensor,
        text: torch.Tensor,
        token_ids: Any = None,
        positions: Optional[tuple[int, int]] = None,
        *,
        text_mask: Optional[torch.Tensor] = None,
        attention_mask: Optional[torch.Tensor] = None,
        batch_mean: Optional[bool] = None,
    ) -> Selection:
        """The vision tokens for the next forward: pruned (see
        :meth:`VisionSelector.select`) when the gate says so, all of them otherwise
        (``indices`` then is ``None``; ``position_ids`` and ``attention_mask`` are
        still given with ``positions``, so the forward's call looks the same)."""
        states = self.pruned_samples
        if len(states) > 1 and (
            not isinstance(vision, torch.Tensor)
            or vision.dim() != 3
            or vision.shape[0] != len(states)
        ):
            got = shape(vision) if isinstance(vision, torch.Tensor) else type(vision).__name__
            raise ShapeError(
                f"vision: expected a batch of {len(states)} samples (B, L_vis, D), one per "
                f"gate, got {got}"
            )
        self.forwards += 1
        if not any(states) or not self.selector.prunes:
            return self.selector.passthrough(vision, positions, attention_mask)
        self.pruned_forwards += 1
        mean = self.batch_mean if batch_mean is None else batch_mean
        return self.selector.select(
            vision,
            text,
            token_ids=token_ids,
            positions=positions,
            batch_mean=mean,
            text_mask=text_mask,
            attention_mask=attention_mask,
            prune=None if all(states) else states,
        )

    def step(self, actions: Any) -> adp.Decision:
        """Commanded mode: the chunk ``(ω, 7)`` just executed closes its window (checked
        and converted as :meth:`adp.Gate.step` does: any other shape raises
        :class:`adp.ShapeError`, complex values :class:`adp.InputTypeError`)."""
        return self.gate.step(actions)

    def observe(self, position: Any, orientation: Any = None) -> None:
        """Observed mode: the measured end-effector position (and orientation; a torch
        tensor is read on the host)."""
        self.gate.observe(to_host(position), to_host(orientation))

    def close_window(self) -> adp.Decision:
        """Observed mode: closes the window."""
        return self.gate.close_window()

    def end_window(self, actions: Any = None) -> adp.Decision:
        """Closes the window from the preset's source of motion: observed poses
        (``official`` presets) or the chunk's ``actions`` (``paper``)."""
        return close_window(self.gate, actions)

    def _rows(self, name: str, rows: Any) -> list[Any]:
        n = len(self.gates)
        if isinstance(rows, (str, bytes)) or not hasattr(rows, "__len__") or len(rows) != n:
            got = shape(rows) if isinstance(rows, torch.Tensor) else repr(type(rows).__name__)
            raise ShapeError(f"{name}: expected one row per gate ({n}), got {got}")
        return [rows[b] for b in range(n)]

    def step_all(self, actions: Any) -> list[adp.Decision]:
        """:meth:`step` for every gate: ``actions`` ``(B, ω, 7)``, one chunk per sample."""
        return [g.step(a) for g, a in zip(self.gates, self._rows("actions", actions))]

    def observe_all(self, positions: Any, orientations: Any = None) -> None:
        """:meth:`observe` for every gate: ``positions`` ``(B, 3)`` (``orientations``
        ``(B, 4)``), one row per sample."""
        rows = self._rows("positions", positions)
        turns = (
            [None] * len(rows) if orientations is None else self._rows("orientations", orientations)
        )
        for g, p, o in zip(self.gates, rows, turns):
            g.observe(to_host(p), to_host(o))

    def close_windows(self) -> list[adp.Decision]:
        """:meth:`close_window` for every gate."""
        return [g.close_window() for g in self.gates]

    def end_windows(self, actions: Any = None) -> list[adp.Decision]:
        """:meth:`end_window` for every gate (``actions`` ``(B, ω, 7)`` where needed)."""
        chunks = [None] * len(self.gates) if actions is None else self._rows("actions", actions)
        return [close_window(g, a) for g, a in zip(self.gates, chunks)]

    def reset(self, sample: Optional[int] = None) -> None:
        """A new episode: the gate (or ``gates[sample]``) starts over; cached queries and
        counters stay."""
        if sample is None:
            for g in self.gates:
                g.reset()
            return
        if isinstance(sample, bool) or not isinstance(sample, int):
            raise InputTypeError(f"sample: expected an integer, got {type(sample).__name__}")
        if not 0 <= sample < len(self.gates):
            raise InvalidValueError(
                f"sample: expected 0 ≤ sample < {len(self.gates)}, got {sample}"
            )
        self.gates[sample].reset()
