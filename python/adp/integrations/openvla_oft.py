"""ADP on OpenVLA-OFT at run time, without edits to its code.

:func:`attach` patches one ``OpenVLAForActionPrediction`` instance (from upstream's
``prismatic/extern/hf/modeling_prismatic.py``, imported locally or run as a Hub
checkpoint's remote code), and :meth:`Attachment.detach` restores it exactly. The call
``model.predict_action(**inputs, ...)`` stays as upstream's ``get_vla_action`` writes it.
A wrapper of the model is followed to the instance whose methods run
(``torch.compile``'s ``_orig_mod``, PEFT's ``base_model.model``, a bound
``predict_action``'s ``__self__``): see :func:`adp.torch.integration.resolve_model`.

Upstream's ``predict_action`` embeds the prompt, hands its non-action token embeddings
(``language_embeddings``: BOS, the prompt, the empty token, the stop token) to
``_process_vision_features``, which returns the projected patches ``(B, L_vis, D)``
with ``L_vis = P·C`` (``P = get_num_patches()`` per image, ``C =
get_num_images_in_input()`` images); it appends the proprio token, counts ``NUM_PATCHES
= P·C (+1 proprio) (+1 diffusion timestep)`` and runs the language model on ``[BOS,
patches, proprio, (timestep), prompt, action placeholders, stop]``, slicing the action
hidden states at ``NUM_PATCHES + NUM_PROMPT_TOKENS``. Attached, while the gate's state
for the coming window is ``pruned``:

- ``_process_vision_features`` scores the ``L_vis`` patches at layer 0 against the
  ``language_embeddings`` it is given (SPEC §5: ``Φ(v) = c·((x_v ⊙ γ)·w) /
  sqrt(mean(x_v²) + ε) + c·u·b_K``, the query cached per instruction by the content of
  the call's token ids and by the weights' versions; the prompt's padding, where the
  call's ``attention_mask`` has any, left out of the query) and keeps ``k = Σ_c k_c``
  of them, ``k_c`` per camera view (SPEC §6), in token order (``order="position"``) or
  in descending score (``"score"``);
- ``_regression_or_discrete_prediction`` and ``_run_diffusion_prediction`` get
  ``NUM_PATCHES − (L_vis − k)``, so the action slice follows the kept count; the
  attention mask follows by itself (upstream builds it from the shortened block);
- with ``positions="original"`` the language model's forward gets the tokens' original
  position ids (``0``, ``1 + i`` for a kept patch ``i``, ``1 + L_vis + j`` after the
  vision block) and always an attention mask; ``"compact"`` (the reference) lets it
  number the shortened sequence ``0 … S'−1``.

While the state is ``full`` every patched method calls upstream's unchanged, so the
model computes exactly what it computes unattached. A call that was to prune but never
reached the patched ``_process_vision_features`` raises :class:`adp.InputTypeError`.

:meth:`Attachment.episode` feeds the gate from the evaluation loop (upstream's
``run_libero_eval.py`` ``run_episode``, or ``vla-scripts/deploy.py``'s request handler)
and records each window to an :class:`adp.EpisodeLogger`; ``docs/openvla-oft.md`` shows
the lines to add.
"""

from __future__ import annotations

import inspect
import os
import warnings
import weakref
from collections.abc import Sequence
from typing import Any, Callable, Optional, Union

import numpy as np
import torch

import adp
import adp.torch as at
from adp._errors import ConfigError, InputTypeError, InvalidValueError, ShapeError
from adp.torch import integration as kit

__all__ = ["Attachment", "Episode", "attach", "attachment", "episode"]

Split = Union[str, Sequence[float], None]

# Upstream's methods that the attachment wraps, with the parameters it reads.
_METHODS = {
    "predict_action": ("input_ids",),
    "_process_vision_features": ("pixel_values", "language_embeddings"),
    "_regression_or_discrete_prediction": ("projected_patch_embeddings", "NUM_PATCHES"),
    "_run_diffusion_prediction": ("projected_patch_embeddings", "NUM_PATCHES"),
}
# Tokens that `_run_diffusion_prediction` appends to the block it is given (the
# diffusion timestep embedding); `_regression_or_discrete_prediction` appends none.
_APPENDED = {"_regression_or_discrete_prediction": 0, "_run_diffusion_prediction": 1}

_EXPECTED = (
    "model: expected OpenVLA-OFT's OpenVLAForActionPrediction "
    "(prismatic/extern/hf/modeling_prismatic.py, local or Hub remote code)"
)

_attached: weakref.WeakKeyDictionary[Any, Attachment] = weakref.WeakKeyDictionary()


def _name(obj: Any) -> str:
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


def _check_model(model: Any) -> dict[str, inspect.Signature]:
    """The signatures of the wrapped methods, or an :class:`InputTypeError` saying what
    the model lacks (and what it wraps, if anything)."""
    missing = [m for m in _METHODS if not callable(getattr(model, m, None))]
    backbone = getattr(model, "vision_backbone", None)
    for m in ("get_num_patches", "get_num_images_in_input"):
        if not callable(getattr(backbone, m, None)):
            missing.append(f"vision_backbone.{m}")
    language_model: Any = getattr(model, "language_model", None)
    if not callable(getattr(language_model, "forward", None)):
        missing.append("language_model")
    if missing:
        raise InputTypeError(
            f"{_EXPECTED}, got {_name(model)}, which lacks {', '.join(missing)}"
            f"{kit.wrapper_hint(model, 'predict_action')}"
        )
    signatures = {}
    for method, params in _METHODS.items():
        sig = inspect.signature(getattr(model, method))
        absent = [p for p in params if p not in sig.parameters]
        if absent:
            raise InputTypeError(
                f"{_EXPECTED}, got {_name(model)}, whose {method} has no parameter "
                f"{', '.join(absent)}: not upstream's code, which this integration patches"
            )
        signatures[method] = sig
    layers = kit.decoder_layers(language_model)
    if layers is None or len(layers) == 0:
        raise InputTypeError(
            f"{_EXPECTED}, got {_name(model)}, whose language model "
            f"({_name(language_model)}) exposes no decoder layers"
        )
    return signatures


def _split_len(split: Split) -> Optional[int]:
    if split is None:
        return None
    if isinstance(split, str):
        return len(split.split(":"))
    return len(split)


class Attachment:
    """ADP attached to one OpenVLA-OFT model (made by :func:`attach`).

    ``gate`` is the :class:`adp.Gate` whose state decides each call, ``selector`` the
    :class:`adp.torch.VisionSelector` (layer 0 of the model's language model, the keep
    ratio, the order of the kept patches), ``positions`` ``"compact"`` or
    ``"original"``, ``log`` the per-episode log path pattern (or ``None``).
    After each ``predict_action`` call, ``last_indices`` holds the kept patch indices
    ``(B, k)`` (``int64``, into the ``L_vis`` patches of all views; ascending, or in
    descending score with ``order="score"``) and ``last_scores`` the scores ``(B,
    L_vis)``, both ``None`` when the call ran full. ``forwards`` counts the calls that
    reached the vision path, ``pruned_forwards`` those that pruned it; a call decided
    ``pruned`` that never reached it raises. ``notes`` lists what was accepted without
    effect (a split on a one-camera model). A context manager: ``with attach(model) as
    handle:`` detaches on exit.
    """

    def __init__(
        self,
        model: Any,
        selector: at.VisionSelector,
        gate: adp.Gate,
        split: Split,
        positions: str,
        signatures: dict[str, inspect.Signature],
        log: Union[str, os.PathLike[str], None] = None,
        overwrite: bool = False,
    ) -> None:
        self._model = weakref.ref(model)
        self._kind = type(model).__name__
        self.selector = selector
        self.gate = gate
        self.positions = positions
        self.log = log
        self.overwrite = overwrite
        self.notes: list[str] = []
        self.last_indices: Optional[torch.Tensor] = None
        self.last_scores: Optional[torch.Tensor] = None
        self._split = split
        self._signatures = signatures
        self._calls = kit.Calls()
        self._patches = kit.Patches()
        self._episode: Optional[Episode] = None
        self._episodes = 0

    # --- state -----------------------------------------------------------------------

    @property
    def model(self) -> Any:
        """The attached model, the instance whose methods run (``None`` once it is gone)."""
        return self._model()

    @property
    def attached(self) -> bool:
        """Whether the model is still patched."""
        return self._patches.active

    @property
    def forwards(self) -> int:
        """``predict_action`` calls that reached the vision path."""
        return self._calls.forwards

    @property
    def pruned_forwards(self) -> int:
        """``predict_action`` calls whose patches were scored and selected."""
        return self._calls.pruned_forwards

    @property
    def _backbone(self) -> Any:
        # Read at each call: the model's vision backbone may be replaced after attach
        # (upstream's FiLM wrapper is applied that way).
        backbone = getattr(self.model, "vision_backbone", None)
        if backbone is None:
            raise InvalidValueError("model: the attached model is gone")
        return backbone

    @property
    def ratio(self) -> float:
        """The keep ratio ρ."""
        return self.selector.ratio

    @property
    def split(self) -> Split:
        """The view weights (``None``: in proportion to the view sizes)."""
        return self._split

    @property
    def order(self) -> str:
        """``"position"`` (ascending) or ``"score"`` (descending score): the kept patches'
        order in the sequence."""
        return self.selector.order

    @property
    def pruned(self) -> bool:
        """Whether the next ``predict_action`` call prunes: the gate's state for the
        window about to run is ``pruned`` (and ρ < 1: ρ ≥ 1 keeps every patch)."""
        return self.ratio < 1.0 and self.gate.pruned

    @property
    def current_episode(self) -> Optional[Episode]:
        """The episode that :meth:`episode` started last, until it ends."""
        ep = self._episode
        return None if ep is None or ep.ended else ep

    def views(self) -> list[int]:
        """The view sizes ``[P] * C`` the model's vision backbone reports now."""
        patches = int(self._backbone.get_num_patches())
        return [patches] * int(self._backbone.get_num_images_in_input())

    def kept(self) -> int:
        """How many patches a pruned call keeps, ``k = Σ_c k_c`` (SPEC §6)."""
        views = self.views()
        if self.ratio >= 1.0:
            return sum(views)
        split = self._split_for(views)
        return sum(at.quotas(sum(views), self.ratio, views, split, self.selector.rounding))

    def clear_cache(self) -> None:
        """Forgets the cached queries (a change of the weights does it by itself)."""
        self.selector.clear_cache()

    def episode(
        self, task: Optional[str] = None, logger: Any = None, *, reset: bool = True
    ) -> Episode:
        """A new episode (the gate starts over; the previous episode ends): see
        :class:`Episode`. ``task``: the instruction (upstream's ``task_description``), the
        log's ``task``; ``logger``: an :class:`adp.EpisodeLogger` or a path for this
        episode's log, by default :attr:`log` formatted for it
        (:func:`adp.torch.integration.log_path`); an existing log is replaced only when
        :func:`attach` was given ``overwrite=True``. ``reset=False``: the episode running,
        if there is one (a server that learns of a new episode from its client's
        request), a new one otherwise."""
        running = self.current_episode
        if not reset and running is not None:
            return running
        if self._episode is not None:
            self._episode.end()
        self._episode = None
        number = self._episodes + 1
        if logger is None and self.log is not None:
            logger = kit.log_path(self.log, episode=number, task=task)
        ep = Episode(self, task=task, logger=logger, overwrite=self.overwrite)
        self._episodes = number
        self._episode = ep
        return ep

    # --- patching --------------------------------------------------------------------

    def detach(self) -> None:
        """Restores the model exactly as it was before :func:`attach` (its instance
        attributes; the class and the files were never touched) and ends the current
        episode (closing its log). Idempotent."""
        self._patches.restore()
        if self._episode is not None:
            self._episode.end()
        model = self.model
        if model is not None and _attached.get(model) is self:
            del _attached[model]

    def __enter__(self) -> Attachment:
        return self

    def __exit__(self, *exc: object) -> None:
        self.detach()

    def __repr__(self) -> str:
        state = "attached" if self.attached else "detached"
        return (
            f"Attachment({state}, ratio={self.ratio}, split={self.split!r}, "
            f"positions={self.positions!r}, gate={self.gate.state!r}, "
            f"forwards={self.forwards}, pruned_forwards={self.pruned_forwards})"
        )

    def _install(self, model: Any) -> None:
        self._patches.add(model, "predict_action", self._wrap_predict_action(model))
        self._patches.add(model, "_process_vision_features", self._wrap_vision(model))
        for head in _APPENDED:
            self._patches.add(model, head, self._wrap_head(head, getattr(model, head)))
        if self.positions == "original":
            lm = model.language_model
            self._patches.add(lm, "forward", self._wrap_language_model(lm.forward))

    def _unreached(self) -> str:
        return (
            "predict_action: this call was to prune (the gate's state is pruned), but it "
            f"never reached the _process_vision_features adp patched on this {self._kind}: "
            "the methods that ran belong to another object (a copy or wrapper made before "
            "attach, or a predict_action taken from the model before attach); attach to "
            "the model whose predict_action runs"
        )

    def _wrap_predict_action(self, model: Any) -> Callable[..., Any]:
        original = model.predict_action
        sig = self._signatures["predict_action"]

        def predict_action(*args: Any, **kwargs: Any) -> Any:
            bound = sig.bind_partial(*args, **kwargs).arguments
            extra = bound.get("kwargs", {})
            self._check_pixels(bound.get("pixel_values", extra.get("pixel_values")))
            with self._calls.run(
                self.pruned,
                self._unreached(),
                input_ids=bound.get("input_ids"),
                attention_mask=bound.get("attention_mask", extra.get("attention_mask")),
            ) as call:
                try:
                    out = original(*args, **kwargs)
                finally:
                    self.last_indices = call.inputs.get("indices")
                    self.last_scores = call.inputs.get("scores")
            self._record(out)
            return out

        return predict_action

    def _record(self, out: Any) -> None:
        """The predicted chunk, for the current episode's window (upstream returns
        ``(actions (ω, 7), action hidden states)``)."""
        ep = self.current_episode
        if ep is None or not ep.started or not isinstance(out, tuple) or not out:
            return
        actions = out[0]
        if isinstance(actions, (np.ndarray, torch.Tensor)) and actions.ndim == 2:
            ep.predicted(actions)

    def _wrap_vision(self, model: Any) -> Callable[..., Any]:
        original = model._process_vision_features
        sig = self._signatures["_process_vision_features"]

        def _process_vision_features(*args: Any, **kwargs: Any) -> Any:
            patches = original(*args, **kwargs)
            call = self._calls.current()
            if call is None:  # not from predict_action (a training forward): untouched
                return patches
            views = self._check_views(patches)
            call.inputs["vision_len"] = sum(views)
            if not call.pruned:
                call.reach(dropped=False)
                return patches
            text = sig.bind(*args, **kwargs).arguments.get("language_embeddings")
            if not isinstance(text, torch.Tensor):
                raise InputTypeError(
                    "language_embeddings: _process_vision_features got no text states to "
                    "score against"
                )
            self.selector.views = views
            self.selector.split = self._split_for(views)
            selection = self.selector.select(
                patches,
                text,
                token_ids=_token_ids(call.inputs.get("input_ids")),
                text_mask=_text_mask(call.inputs.get("attention_mask"), text),
            )
            call.inputs["indices"], call.inputs["scores"] = selection.indices, selection.scores
            call.reach(dropped=True)
            return selection.embeddings

        return _process_vision_features

    def _wrap_head(self, name: str, original: Callable[..., Any]) -> Callable[..., Any]:
        sig = self._signatures[name]
        appended = _APPENDED[name]

        def head(*args: Any, **kwargs: Any) -> Any:
            call = self._calls.current()
            indices = None if call is None else call.inputs.get("indices")
            if call is None or indices is None:
                return original(*args, **kwargs)
            bound = sig.bind(*args, **kwargs)
            dropped = int(call.inputs["vision_len"]) - int(indices.shape[-1])
            num_patches = int(bound.arguments["NUM_PATCHES"]) - dropped
            block = bound.arguments["projected_patch_embeddings"]
            if int(block.shape[1]) + appended != num_patches:
                raise InvalidValueError(
                    f"NUM_PATCHES: {name} got {num_patches + dropped} for a block of "
                    f"{int(block.shape[1]) + dropped} tokens before pruning; this "
                    "predict_action counts patches differently from upstream's"
                )
            bound.arguments["NUM_PATCHES"] = num_patches
            return original(*bound.args, **bound.kwargs)

        return head

    def _wrap_language_model(self, original: Callable[..., Any]) -> Callable[..., Any]:
        def forward(*args: Any, **kwargs: Any) -> Any:
            call = self._calls.current()
            embeds = kwargs.get("inputs_embeds")
            indices = None if call is None else call.inputs.get("indices")
            if (
                call is None
                or indices is None
                or args
                or embeds is None
                or kwargs.get("position_ids") is not None
            ):
                return original(*args, **kwargs)
            batch, length = int(embeds.shape[0]), int(embeds.shape[1])
            rest = length - 1 - int(indices.shape[-1])
            positions = at.position_ids(indices, 1, rest, int(call.inputs["vision_len"]))
            kwargs["position_ids"] = positions.to(embeds.device).expand(batch, -1)
            if kwargs.get("attention_mask") is None:
                kwargs["attention_mask"] = torch.ones(
                    (batch, length), dtype=torch.long, device=embeds.device
                )
            return original(**kwargs)

        return forward

    # --- checks ----------------------------------------------------------------------

    def _check_pixels(self, pixel_values: Any) -> None:
        """``pixel_values`` must hold ``get_num_images_in_input()`` images (6 channels
        each with a fused DINOv2 + SigLIP backbone, 3 otherwise)."""
        if not isinstance(pixel_values, torch.Tensor) or pixel_values.dim() != 4:
            return  # upstream reports it
        inner = getattr(self._backbone, "vision_backbone", self._backbone)  # FiLM wraps it
        per_image = 6 if getattr(inner, "use_fused_vision_backbone", True) else 3
        images = int(self._backbone.get_num_images_in_input())
        channels = int(pixel_values.shape[1])
        if channels != per_image * images:
            raise ShapeError(
                f"pixel_values: expected {per_image * images} channels ({images} images of "
                f"{per_image}, vision_backbone.get_num_images_in_input() = {images}), got "
                f"{channels} ({channels / per_image:g} images); call "
                "model.vision_backbone.set_num_images_in_input(n) for n cameras"
            )

    def _check_views(self, patches: Any) -> list[int]:
        views = self.views()
        if not isinstance(patches, torch.Tensor) or patches.dim() != 3:
            raise ShapeError(
                "projected patches: expected (B, L_vis, D) from _process_vision_features, "
                f"got {type(patches).__name__}"
            )
        length = int(patches.shape[1])
        if length != sum(views):
            raise ShapeError(
                f"views: _process_vision_features returned {length} patches, expected "
                f"get_num_patches() × get_num_images_in_input() = {views[0] if views else 0} "
                f"× {len(views)} = {sum(views)}"
            )
        self._split_for(views)
        return views

    def _split_for(self, views: list[int]) -> Split:
        """The split to select with for these views: the configured one; ``None`` on one
        camera view, where a split has no effect (the reference ignores it there: noted
        once); an error for more weights than views."""
        split = self._split
        n = _split_len(split)
        if n is None:
            return None
        if len(views) == 1:
            note = (
                f"split: {split!r} weighs {n} views, but the model has one camera view "
                "(vision_backbone.get_num_images_in_input() = 1); ignored, as the "
                "reference ignores it there: every kept patch comes from that view"
            )
            if note not in self.notes:
                self.notes.append(note)
                warnings.warn(note, _CONFIG_WARNING, stacklevel=4)
            return None
        if n > len(views):
            raise InvalidValueError(
                f"split: {n} view weights ({split!r}) for a model with {len(views)} camera "
                f"views (vision_backbone.get_num_images_in_input() = {len(views)}); pass "
                f"split=None (views in proportion to their sizes) or {len(views)} weights"
            )
        return split


# Config notes are warnings of this category (``adp.ConfigWarning`` where the package
# has it, ``UserWarning`` otherwise).
_CONFIG_WARNING: type[Warning] = getattr(adp, "ConfigWarning", UserWarning)


def _token_ids(input_ids: Any) -> torch.Tensor:
    """The query cache's key: the call's token ids, whose content (copied to the host:
    upstream's ``predict_action`` already waits for the device on them) determines the
    text states at layer 0 while the input embedding is unchanged."""
    if not isinstance(input_ids, torch.Tensor):
        raise InputTypeError(
            "input_ids: expected the prompt's token ids as a tensor, got "
            f"{type(input_ids).__name__}"
        )
    return input_ids


def _text_mask(attention_mask: Any, text: torch.Tensor) -> Optional[torch.Tensor]:
    """The padding of ``language_embeddings`` ``(B, L, D)``: the call's attention mask
    over the prompt ``(B, L_p)``, then the tokens upstream appends after it (the empty
    token where it inserts one, the stop token), which are real; ``None`` when the prompt
    has no padding (one host read of the mask, on a pruned call)."""
    if not isinstance(attention_mask, torch.Tensor) or attention_mask.dim() != 2:
        return None
    batch, prompt = int(attention_mask.shape[0]), int(attention_mask.shape[1])
    appended = int(text.shape[1]) - prompt
    if batch != int(text.shape[0]) or appended not in (1, 2):
        return None
    real = attention_mask != 0
    if bool(real.all()):
        return None
    tail = torch.ones((batch, appended), dtype=torch.bool, device=real.device)
    return torch.cat([real, tail], dim=1).to(text.device)


def attach(
    model: Any,
    gate: Optional[adp.Gate] = None,
    config: Any = None,
    ratio: Optional[float] = None,
    split: Split = None,
    positions: str = "compact",
    *,
    order: str = "position",
    batch_mean: bool = False,
    log: Union[str, os.PathLike[str], None] = None,
    overwrite: bool = False,
) -> Attachment:
    """Attaches ADP to an OpenVLA-OFT ``OpenVLAForActionPrediction`` instance and returns
    the :class:`Attachment` (call its ``detach()`` to restore the model).

    ``model``: the model, or a wrapper whose ``predict_action`` is the model's
    (``torch.compile(model)``, ``peft.get_peft_model(model, …)``, the bound
    ``model.predict_action``): the instance whose methods run is patched.
    ``gate``: the :class:`adp.Gate` deciding each call (default ``adp.Gate("official")``);
    or ``config``: a config file or dict read by :meth:`adp.Gate.from_config` (the
    reference's ``prune_v2_config.json`` as it is, or adp's TOML/JSON), which also gives
    the keep ratio and the view split. ``ratio`` (ρ > 0; ρ ≥ 1 keeps every patch, as the
    reference's ``qk_keep_ratio < 1`` guard does) and ``split`` (view weights, ``[0.4,
    0.6]`` or ``"0.4:0.6"``; no effect on a one-camera model, noted) given here
    override the gate's or config's. The views are the model's cameras:
    ``vision_backbone.get_num_images_in_input()`` views of ``get_num_patches()``
    patches, read at each call. ``positions``: ``"compact"`` (the reference: the
    shortened sequence numbered ``0 … S'−1``) or ``"original"`` (every token keeps its
    unpruned position id). ``order``: the kept patches in token order (``"position"``)
    or in descending score (``"score"``, the reference's order without a split).
    ``batch_mean``: one selection per batch from the scores averaged over its samples
    (the reference's), instead of one per sample. ``log``: a path pattern for each
    episode's log (``"logs/{task}/{episode:03d}.mcap"``, see :meth:`Attachment.episode`);
    a log that exists already is refused (:class:`adp.LogError`, ``errno.EEXIST``, when
    its episode starts) unless ``overwrite=True`` (a rerun of an evaluation replaces its
    logs).

    Raises :class:`adp.InputTypeError` for a model that is not upstream's
    ``OpenVLAForActionPrediction`` (or is attached already, or carries adapters or
    quantised weights adp cannot score through), :class:`adp.ConfigError` for a scoring
    layer other than 0 and :class:`adp.InvalidValueError` for a bad ratio, a split for
    more views than the model has (two cameras or more), an unknown ``positions`` or
    ``order``.
    """
    if positions not in ("compact", "original"):
        raise InvalidValueError(f"positions: expected 'compact' or 'original', got {positions!r}")
    if order not in ("position", "score"):
        raise InvalidValueError(f"order: expected 'position' or 'score', got {order!r}")
    model = kit.resolve_model(model, "predict_action").model
    signatures = _check_model(model)
    if model in _attached:
        raise InputTypeError(
            f"model: adp is attached to this {type(model).__name__} already; detach that "
            "handle first"
        )
    settings = kit.selector_settings(gate, config, ratio, split)
    if settings.layer != 0:
        raise ConfigError(
            f"layer: the selector's scoring layer is {settings.layer}; OpenVLA-OFT's "
            "predict_action hands layer 0's text states to _process_vision_features, so only "
            "layer 0 (the reference's qk_layer = 0) can be attached"
        )
    kit.check_overwrite(overwrite)
    if log is not None:
        kit.log_path(log, episode=1, task=None)  # a pattern that formats, or raise now
    layers = kit.decoder_layers(model.language_model)
    assert layers is not None  # _check_model saw them
    get_embeddings = getattr(model, "get_input_embeddings", None)
    embedding = get_embeddings() if callable(get_embeddings) else None
    selector = at.VisionSelector(
        layers[0],
        ratio=settings.ratio,
        split=settings.split,
        order=order,
        batch_mean=batch_mean,
        embedding=embedding if isinstance(embedding, torch.nn.Module) else None,
    )
    handle = Attachment(
        model,
        selector,
        settings.gate,
        settings.split,
        positions,
        signatures,
        log=log,
        overwrite=overwrite,
    )
    handle._split_for(handle.views())  # a split for these views, or raise now
    handle.kept()  # the quotas must settle for these views (SPEC §6), or raise now
    handle._install(model)
    _attached[model] = handle
    return handle


def attachment(model: Any) -> Optional[Attachment]:
    """The :class:`Attachment` of ``model`` (or of the model a wrapper of it runs), or
    ``None`` when adp is not attached to it."""
    return _attached.get(kit.resolve_model(model, "predict_action").model)


def episode(
    model: Any, task: Optional[str] = None, logger: Any = None, *, reset: bool = True
) -> Episode:
    """A new :class:`Episode` of the attachment of ``model`` (the gate starts over; see
    :meth:`Attachment.episode`), for an evaluation loop that is handed the model only
    (upstream's ``run_episode``); with ``reset=False``, the episode running if there is
    one (upstream's ``deploy.py``, one request at a time)."""
    handle = attachment(model)
    if handle is None:
        raise InputTypeError(
            f"model: adp is not attached to this {type(model).__name__}; call "
            "adp.integrations.openvla_oft.attach(model, ...) where the model is loaded"
        )
    return handle.episode(task=task, logger=logger, reset=reset)


class Episode(kit.Episode):
    """The gate's side of one episode of upstream's evaluation loop (``run_episode`` in
    ``experiments/robot/libero/run_libero_eval.py``, or a client's episode served by
    ``vla-scripts/deploy.py``), for either source of motion, and its record:
    :class:`adp.torch.integration.Episode` on the attachment's gate.

    Call :meth:`next_chunk` where the loop queries the policy because its action queue
    ran out (its first call, after the wait steps, starts the episode), and
    :meth:`executed` after each ``env.step``; the attachment hands each predicted chunk
    to :meth:`predicted` itself. A window is one chunk: when the next chunk is queried,
    the window of the chunk that just ran closes, from the observed end-effector
    positions (``official`` presets) or from the executed actions composed by forward
    kinematics (``paper``), whichever ``gate.config["source"]`` names; its decision
    sets the state of the chunk about to be predicted. As in the reference loop, the
    window in which the episode ends (``done``) is never closed. ``decisions`` lists the
    decisions of this episode.
    """

    def __init__(
        self,
        attachment: Attachment,
        *,
        task: Optional[str] = None,
        logger: Any = None,
        overwrite: bool = False,
    ) -> None:
        super().__init__(attachment.gate, task=task, logger=logger, overwrite=overwrite)
        self.attachment = attachment
