"""ADP on LeRobot's flow-matching VLAs (SmolVLA, π0, π0.5) at run time, without edits to
lerobot's code.

:func:`attach` patches one policy instance (lerobot 0.5-0.6: ``SmolVLAPolicy``,
``PI0Policy``, ``PI05Policy``), and :meth:`Attachment.detach` restores it exactly. The
user's rollout loop, or lerobot's own evaluation (``lerobot_eval.py``'s ``rollout``),
calls ``policy.select_action(batch)`` (or ``predict_action_chunk``) and
``policy.reset()`` as before; ``docs/lerobot.md`` shows the lines to add.

Each chunk is predicted by ``policy.model.sample_actions``: ``embed_prefix`` embeds
the prefix (per camera its image tokens, the language tokens, SmolVLA's state token),
the backbone prefills it once into a KV cache, and ``num_steps`` denoising steps of the
action expert attend to that cache. Attached, while the gate's state for the chunk is
``pruned``:

- ``embed_prefix``'s image tokens are scored at layer 0 of the VLM against the
  language tokens of the prefix (the instruction's tokens with their padding mask;
  π0.5's prompt also holds the discretised state, so its query is rebuilt whenever the
  state's bins change), SPEC §5: ``Φ(v) = c·((x_v ⊙ γ)·w) / sqrt(mean(x_v²) + ε) +
  c·u·b_K``, the query cached by the content of the token ids; ``k = Σ_c k_c`` of the
  ``L_vis`` image tokens are kept, ``k_c`` per camera (SPEC §6), per sample;
- the prefix ``embed_prefix`` returns is gathered at the kept tokens (language, state,
  special and padding tokens always kept), so the prefill and every denoising step see
  a prefix shorter by ``L_vis − k``, with ``pad_masks``, ``att_masks``, the 2-D masks,
  the positions ``cumsum(pad_masks) − 1`` and the suffix's offset all derived from the
  shortened prefix by lerobot itself (``positions="compact"``); with
  ``positions="original"`` the backbone's forward gets every kept token's unpruned
  position, and the suffix its unpruned offset.

While the state is ``full`` (and for ρ ≥ 1, or a ρ that keeps every token) every
patched method calls lerobot's unchanged, so the policy computes exactly what it
computes unattached.
"""

from __future__ import annotations

import inspect
import threading
import weakref
from collections.abc import Sequence
from typing import Any, Callable, Optional, Union

import torch

import adp
import adp.torch as at
from adp._errors import ConfigError, InputTypeError, InvalidValueError
from adp.integrations.lerobot._episodes import ActionSpec, LoggerSpec, PoseSpec, Reader, Windows
from adp.integrations.lerobot._policies import POLICIES, Kind, identify
from adp.integrations.lerobot._prefix import Layout, Pruned, prune
from adp.integrations.lerobot._stats import Statistics
from adp.torch import integration as kit

__all__ = ["POLICIES", "Attachment", "attach", "attachment", "resolve"]

Split = Union[str, Sequence[float], None]

_attached: weakref.WeakKeyDictionary[Any, Attachment] = weakref.WeakKeyDictionary()

#: The window of a policy that executes one action per chunk (``n_action_steps = 1``):
#: the paper's chunk on LIBERO (OpenVLA-OFT's 8 actions).
DEFAULT_WINDOW = 8


def _name(obj: Any) -> str:
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


def resolve(policy: Any) -> Any:
    """The policy object that runs (:func:`adp.torch.integration.resolve_model` on
    ``select_action``: ``torch.compile``'s ``_orig_mod``, whose ``select_action`` is not
    compiled; PEFT's ``base_model.model``; a bound method's ``__self__``; any forwarding
    proxy). Raises :class:`adp.InputTypeError` for a policy whose action sampling is
    compiled (``compile_model=True``): adp patches the Python functions inside it,
    which a compiled graph would not call."""
    obj = kit.resolve_model(policy, "select_action").model
    config = getattr(obj, "config", None)
    model = getattr(obj, "model", None)
    compiled = getattr(config, "compile_model", False) is True
    for method in ("sample_actions", "embed_prefix", "denoise_step"):
        fn = vars(model).get(method) if hasattr(model, "__dict__") else None
        if fn is not None and hasattr(fn, "_torchdynamo_orig_callable"):
            compiled = True
    if compiled:
        raise InputTypeError(
            f"policy: {type(obj).__name__} was built with compile_model=True, so lerobot runs "
            "sample_actions as a torch.compile graph, which the methods adp patches "
            "(embed_prefix, the backbone's forward) would not be part of: adp would "
            "silently run the full prefix. Build the policy with compile_model=False to "
            "attach adp"
        )
    return obj


# What a chunk's kit.Call carries between the patched methods (its ``inputs``): the
# environments' flags (pruned or not), the image token counts embed_image gave, the
# prefix's layout, the pruned prefix.
_FLAGS, _IMAGES, _LAYOUT, _PRUNED = "flags", "images", "layout", "prefix"

_UNREACHED = (
    "{label}: sample_actions predicted a pruned chunk without calling model.embed_prefix, "
    "which adp patches; this policy's code is not the lerobot code adp reads, and "
    "pruning would silently not happen"
)


class Attachment:
    """ADP attached to one LeRobot policy (made by :func:`attach`).

    ``gate`` decides environment 0 (``gates`` all of them, one per environment of the
    batch), ``selector`` is the :class:`adp.torch.VisionSelector` on layer 0 of the
    VLM, ``positions`` ``"compact"`` or ``"original"``, ``window`` the executed actions
    per window. After each chunk: ``last_indices`` ``(B, k)`` the kept image-token
    indices (``int64``, ascending, into the ``L_vis`` image tokens of all cameras),
    ``last_scores`` ``(B, L_vis)``, ``last_samples`` which samples were pruned (all
    ``None`` when the chunk ran full), ``last_layout`` the prefix's layout;
    ``last_prefix_len`` the prefix length the backbone got. ``forwards`` and
    ``pruned_forwards`` count the chunks; ``decisions`` lists each environment's
    decisions of the episode running. A context manager.
    """

    def __init__(
        self,
        kind: Kind,
        selector: at.VisionSelector,
        windows: Windows,
        positions: str,
    ) -> None:
        self.kind = kind
        self.selector = selector
        self.windows = windows
        self.positions = positions
        self.last_indices: Optional[torch.Tensor] = None
        self.last_scores: Optional[torch.Tensor] = None
        self.last_samples: Optional[list[bool]] = None
        self.last_layout: Optional[Layout] = None
        self.last_prefix_len: Optional[int] = None
        self.calls = kit.Calls()
        self._policy = weakref.ref(kind.policy)
        self._patches = kit.Patches()
        # The scoring layer's modules and weights (a module replaced or adapted after
        # attach makes a new selector, read from the layer as it is then).
        self._watch = kit.WeightsWatch(kind.layers[0])
        self._outer = threading.local()

    # --- state -----------------------------------------------------------------------

    @property
    def policy(self) -> Any:
        """The attached policy (``None`` once it is gone)."""
        return self._policy()

    @property
    def attached(self) -> bool:
        """Whether the policy is still patched."""
        return self._patches.active

    @property
    def forwards(self) -> int:
        """Chunks predicted through the patched prefix."""
        return self.calls.forwards

    @property
    def pruned_forwards(self) -> int:
        """Of those, chunks whose prefix lost image tokens."""
        return self.calls.pruned_forwards

    @property
    def gate(self) -> adp.Gate:
        """The gate of environment 0 (the one :func:`attach` was given)."""
        return self.windows.gate

    @property
    def gates(self) -> list[adp.Gate]:
        """One gate per environment of the episode running."""
        return self.windows.gates

    @property
    def decisions(self) -> list[list[adp.Decision]]:
        """Per environment, the decisions of the episode running (or the last one)."""
        return self.windows.decisions

    @property
    def window(self) -> int:
        """Executed actions per window."""
        return self.windows.window

    @property
    def ratio(self) -> float:
        """The keep ratio ρ."""
        return self.selector.ratio

    @property
    def split(self) -> Split:
        """The camera weights (``None``: in proportion to the cameras' token counts)."""
        return self.selector.split

    @property
    def pruned(self) -> bool:
        """Whether the gate of environment 0 says ``pruned`` for the window running (and
        ρ < 1)."""
        return self.ratio < 1.0 and self.gate.pruned

    def views(self) -> Optional[list[int]]:
        """The image tokens per camera of the last chunk (``None`` before the first)."""
        return None if self.last_layout is None else self.last_layout.views

    def kept(self, views: Optional[Sequence[int]] = None) -> Optional[int]:
        """``k = Σ_c k_c`` (SPEC §6) for ``views`` (default: the last chunk's)."""
        views = list(views) if views is not None else self.views()
        if views is None:
            return None
        if self.ratio >= 1.0:
            return sum(views)
        return sum(at.quotas(sum(views), self.ratio, views, self.split, self.selector.rounding))

    def clear_cache(self) -> None:
        """Forgets the cached queries (they are also dropped when the scoring layer's
        weights change)."""
        self.selector.clear_cache()

    # --- patching --------------------------------------------------------------------

    def detach(self) -> None:
        """Restores the policy exactly as it was before :func:`attach` (its instance
        attributes; classes and files were never touched), ending the episode running
        (its logs closed). Idempotent."""
        if not self._patches.active:
            return
        self._patches.restore()
        self.windows.close()
        policy = self.policy
        if policy is not None:
            _attached.pop(policy, None)

    def __enter__(self) -> Attachment:
        return self

    def __exit__(self, *exc: object) -> None:
        self.detach()

    def __repr__(self) -> str:
        state = "attached" if self.attached else "detached"
        return (
            f"Attachment({self.kind.label}, {state}, ratio={self.ratio}, "
            f"split={self.split!r}, positions={self.positions!r}, window={self.window}, "
            f"gate={self.gate.state!r}, forwards={self.forwards}, "
            f"pruned_forwards={self.pruned_forwards})"
        )

    def _install(self) -> None:
        k, patch = self.kind, self._patches.add
        patch(k.policy, "select_action", self._wrap_select(k.policy.select_action))
        patch(k.policy, "predict_action_chunk", self._wrap_predict(k.policy.predict_action_chunk))
        patch(k.policy, "reset", self._wrap_reset(k.policy.reset))
        patch(k.model, "sample_actions", self._wrap_sample(k.model.sample_actions))
        patch(k.model, "embed_prefix", self._wrap_prefix(k.model.embed_prefix))
        patch(k.backbone, "embed_image", self._wrap_image(k.backbone.embed_image))
        patch(k.backbone, "forward", self._wrap_backbone(k.backbone.forward))

    # --- the policy's entry points ---------------------------------------------------

    def _outside(self) -> bool:
        """Whether no entry point of the policy is running in this thread."""
        return getattr(self._outer, "name", None) is None

    def _wrap_select(self, original: Callable[..., Any]) -> Callable[..., Any]:
        sig = _signature(self.kind.policy, "select_action")

        def select_action(*args: Any, **kwargs: Any) -> Any:
            if not self._outside():
                return original(*args, **kwargs)
            self.windows.observe(_batch(sig, args, kwargs))
            self._outer.name = "select_action"
            try:
                action = original(*args, **kwargs)
            finally:
                self._outer.name = None
            self.windows.act(action)
            return action

        return select_action

    def _wrap_predict(self, original: Callable[..., Any]) -> Callable[..., Any]:
        sig = _signature(self.kind.policy, "predict_action_chunk")

        def predict_action_chunk(*args: Any, **kwargs: Any) -> Any:
            if not self._outside():
                return original(*args, **kwargs)  # select_action's own call
            self.windows.observe(_batch(sig, args, kwargs))
            self._outer.name = "predict_action_chunk"
            try:
                chunk = original(*args, **kwargs)
            finally:
                self._outer.name = None
            n = int(self.kind.policy.config.n_action_steps)
            self.windows.act(chunk[:, :n], steps=n)
            return chunk

        return predict_action_chunk

    def _wrap_reset(self, original: Callable[..., Any]) -> Callable[..., Any]:
        def reset(*args: Any, **kwargs: Any) -> Any:
            out = original(*args, **kwargs)
            self.windows.reset()
            return out

        return reset

    # --- inside sample_actions ---------------------------------------------------------

    def _wrap_sample(self, original: Callable[..., Any]) -> Callable[..., Any]:
        def sample_actions(*args: Any, **kwargs: Any) -> Any:
            if self._outside() or self.calls.current() is not None:
                return original(*args, **kwargs)  # not a chunk of the policy's API
            flags = self.windows.chunk()
            if self.ratio >= 1.0:
                flags = [False] * len(flags)
            unreached = _UNREACHED.format(label=self.kind.label)
            inputs = {_FLAGS: flags, _IMAGES: None, _LAYOUT: None, _PRUNED: None}
            with self.calls.run(any(flags), unreached, **inputs) as call:
                out = original(*args, **kwargs)
            if call.inputs[_PRUNED] is None:
                self.last_indices = self.last_scores = self.last_samples = None
            self.last_layout = call.inputs[_LAYOUT]
            return out

        return sample_actions

    def _wrap_image(self, original: Callable[..., Any]) -> Callable[..., Any]:
        def embed_image(*args: Any, **kwargs: Any) -> Any:
            out = original(*args, **kwargs)
            call = self.calls.current()
            images = None if call is None else call.inputs.get(_IMAGES)
            if images is not None and isinstance(out, torch.Tensor):
                images.append(int(out.shape[1]))
            return out

        return embed_image

    def _wrap_prefix(self, original: Callable[..., Any]) -> Callable[..., Any]:
        sig = self.kind.signature

        def embed_prefix(*args: Any, **kwargs: Any) -> Any:
            call = self.calls.current()
            if call is None or call.reached:
                return original(*args, **kwargs)  # a training forward, or nested
            call.inputs[_IMAGES] = []
            try:
                embs, pad_masks, att_masks = original(*args, **kwargs)
            finally:
                images, call.inputs[_IMAGES] = call.inputs[_IMAGES], None
            bound = sig.bind(*args, **kwargs).arguments
            layout = self.kind.layout(images, bound, embs)
            call.inputs[_LAYOUT] = layout
            self.last_prefix_len = layout.length
            flags = call.inputs[_FLAGS]
            if not any(flags) or self.kept(layout.views) == layout.vision_len:
                call.reach(dropped=False)
                return embs, pad_masks, att_masks
            pruned = self._select(call, layout, bound, embs, pad_masks, att_masks)
            call.reach(dropped=True)
            self.last_prefix_len = pruned.length
            return pruned.embs, pruned.pad_masks, pruned.att_masks

        return embed_prefix

    def _select(
        self,
        call: kit.Call,
        layout: Layout,
        bound: dict[str, Any],
        embs: torch.Tensor,
        pad_masks: torch.Tensor,
        att_masks: torch.Tensor,
    ) -> Pruned:
        if self._watch.changed():  # the layer's modules or weights changed: read it again
            self.selector = _selector(self.kind, self.ratio, self.split)
        device = embs.device
        vision = embs.index_select(1, layout.vision_positions(device))
        start, length = layout.language
        text = embs[:, start : start + length]
        mask = bound.get(self.kind.masks)
        self.selector.views = layout.views
        _check_split(self.split, len(layout.views))
        selection = self.selector.select(
            vision,
            text,
            token_ids=bound.get(self.kind.tokens),
            text_mask=mask if isinstance(mask, torch.Tensor) else None,
        )
        indices = selection.indices
        assert indices is not None
        flags = list(call.inputs[_FLAGS])
        pruned = prune(embs, pad_masks, att_masks, layout, indices, None if all(flags) else flags)
        call.inputs[_PRUNED] = pruned
        self.last_indices, self.last_scores, self.last_samples = indices, selection.scores, flags
        return pruned

    def _wrap_backbone(self, original: Callable[..., Any]) -> Callable[..., Any]:
        sig = _signature(self.kind.backbone, "forward")

        def forward(*args: Any, **kwargs: Any) -> Any:
            call = self.calls.current()
            pruned: Optional[Pruned] = None if call is None else call.inputs.get(_PRUNED)
            if pruned is None or self.positions != "original":
                return original(*args, **kwargs)
            arguments = _arguments(sig, args, kwargs)
            embeds = arguments.get("inputs_embeds")
            positions = arguments.get("position_ids")
            if not isinstance(embeds, (list, tuple)) or not isinstance(positions, torch.Tensor):
                return original(*args, **kwargs)
            prefix, suffix = embeds[0], embeds[1]
            if prefix is not None and suffix is None:  # the prefill
                positions = pruned.positions.to(positions.device)
            elif prefix is None and suffix is not None:  # a denoising step
                positions = positions + pruned.dropped.to(positions.device)
            arguments["position_ids"] = positions
            return original(**arguments)

        return forward


def _selector(kind: Kind, ratio: float, split: Split) -> at.VisionSelector:
    """A selector on layer 0 of the VLM, read now; its query cache keyed by the token
    ids (the language embedding watched with the layer)."""
    return at.VisionSelector(kind.weights(0), ratio=ratio, split=split, embedding=kind.embedding)


def _signature(obj: Any, method: str) -> inspect.Signature:
    """The signature of ``obj``'s class's ``method`` without ``self`` (the instance's
    attribute may be a wrapper taking ``*args, **kwargs``)."""
    sig = inspect.signature(getattr(type(obj), method))
    params = list(sig.parameters.values())[1:]
    return sig.replace(parameters=params)


def _arguments(
    sig: inspect.Signature, args: tuple[Any, ...], kwargs: dict[str, Any]
) -> dict[str, Any]:
    """A call's arguments by name (``**kwargs`` flattened in)."""
    bound = sig.bind(*args, **kwargs).arguments
    out = {}
    for name, value in bound.items():
        kind = sig.parameters[name].kind
        if kind is inspect.Parameter.VAR_KEYWORD:
            out.update(value)
        elif kind is inspect.Parameter.VAR_POSITIONAL:
            raise InputTypeError(f"{name}: adp cannot pass extra positional arguments on")
        else:
            out[name] = value
    return out


def _batch(sig: inspect.Signature, args: tuple[Any, ...], kwargs: dict[str, Any]) -> dict[str, Any]:
    batch = sig.bind_partial(*args, **kwargs).arguments.get("batch")
    if not isinstance(batch, dict):
        raise InputTypeError(
            f"batch: expected the observation batch as a dict, got {type(batch).__name__}"
        )
    return batch


def _split_len(split: Split) -> Optional[int]:
    if split is None:
        return None
    if isinstance(split, str):
        return len(split.split(":"))
    return len(split)


def _check_split(split: Split, cameras: int) -> None:
    n = _split_len(split)
    if n is not None and n > cameras:
        raise InvalidValueError(
            f"split: {n} camera weights ({split!r}) for a policy with {cameras} camera"
            f"{'s' if cameras != 1 else ''} (config.image_features); pass split=None "
            f"(cameras in proportion to their token counts) or {cameras} weights"
        )


def _gates(gate: Any) -> tuple[Optional[adp.Gate], list[adp.Gate]]:
    """``gate`` as (the gate to read settings from, the gates per environment given)."""
    if isinstance(gate, (list, tuple)):
        if not gate or not all(isinstance(g, adp.Gate) for g in gate):
            raise InputTypeError("gate: expected an adp.Gate or a non-empty list of them")
        if len({id(g) for g in gate}) != len(gate):
            raise InvalidValueError("gate: each environment needs its own Gate, got one twice")
        return gate[0], list(gate)
    return gate, []


def _settings(
    gate: Optional[adp.Gate], config: Any, ratio: Optional[float], split: Split
) -> kit.Settings:
    settings = kit.selector_settings(gate, config, ratio, split)
    if settings.layer != 0:
        raise ConfigError(
            f"layer: the selector's scoring layer is {settings.layer}; adp prunes the prefix "
            "before the backbone prefills it, when only layer 0's input (the prefix itself) "
            "exists, so only layer 0 (the reference's qk_layer = 0) can be attached"
        )
    return settings


def _mode(config: Any, kind: str) -> str:
    mapping = getattr(config, "normalization_mapping", None) or {}
    value = mapping.get(kind, "IDENTITY")
    return str(getattr(value, "value", value))


def _action_dim(config: Any) -> Optional[int]:
    feature = (getattr(config, "output_features", None) or {}).get("action")
    shape = getattr(feature, "shape", None)
    return int(shape[0]) if shape else None


def _window(window: Optional[int], n_action_steps: int) -> int:
    if window is None:
        return n_action_steps if n_action_steps > 1 else DEFAULT_WINDOW
    if isinstance(window, bool) or not isinstance(window, int) or window < 1:
        raise InvalidValueError(f"window: expected a positive number of actions, got {window!r}")
    if window % n_action_steps:
        raise InvalidValueError(
            f"window: {window} actions is not a whole number of chunks of n_action_steps = "
            f"{n_action_steps}; a window closes where the policy predicts a chunk"
        )
    return window


def attach(
    policy: Any,
    gate: Union[adp.Gate, Sequence[adp.Gate], None] = None,
    config: Any = None,
    ratio: Optional[float] = None,
    split: Split = None,
    positions: str = "compact",
    *,
    pose: PoseSpec = None,
    stats: Any = None,
    actions: ActionSpec = None,
    window: Optional[int] = None,
    logger: LoggerSpec = None,
    overwrite: bool = False,
) -> Attachment:
    """Attaches ADP to a LeRobot ``SmolVLAPolicy``, ``PI0Policy`` or ``PI05Policy`` and
    returns the :class:`Attachment` (its ``detach()`` restores the policy).

    ``gate`` (default ``adp.Gate("official")``; or a list, one gate per environment of
    the batch) or ``config`` (a file or dict for
    :meth:`adp.Gate.from_config`: the reference's ``prune_v2_config.json`` or adp's
    TOML/JSON, which also gives the keep ratio and the camera split); ``ratio`` (ρ > 0,
    ρ ≥ 1 keeps every token) and ``split`` (camera weights, ``[0.4, 0.6]`` or
    ``"0.4:0.6"``) override them. ``positions``: ``"compact"`` (lerobot numbers the
    shortened prefix ``0 … S'−1``) or ``"original"`` (unpruned positions).

    The gate's motion: ``pose`` (the observed source): the indices of the end-effector
    position in ``observation.state`` (LIBERO's ``[0, 1, 2]``), read in the robot's
    units through ``stats`` where the policy's preprocessor normalises the state, or a
    callable ``batch -> (B, 3)`` positions (or ``(positions, orientations)``); the
    commanded source reads the executed actions ``[Δx, Δy, Δz, Δφ, Δθ, Δψ, g]``
    (unnormalised through ``stats``, or mapped by ``actions``, a callable of the action
    ``(B, A)`` as ``select_action`` returns it). ``stats``: the policy's preprocessor
    (``make_pre_post_processors``' first), its ``NormalizerProcessorStep``, or the
    dataset's statistics dict. ``window``: executed actions per window (default
    ``n_action_steps``, or 8 when that is 1). ``logger``: an :class:`adp.EpisodeLogger`
    (one episode of one environment), a path pattern with ``{episode}`` and ``{env}``
    (``"runs/ep{episode}_env{env}.mcap"``) or a callable ``(episode, env) -> path``:
    each window's poses, executed actions and decision, for ``adp-cli replay``. A log
    path that exists already is refused (:class:`adp.LogError`, ``errno.EEXIST``, when
    its episode starts) unless ``overwrite=True``.

    Raises :class:`adp.InputTypeError` for another policy, a compiled one
    (``compile_model=True``), a scoring layer of an unknown type (or adapted in a way
    :class:`adp.torch.LayerWeights` refuses), or a second attach;
    :class:`adp.ConfigError` for a scoring layer other than 0, or a source whose inputs
    are missing (no ``pose`` for the observed source, no ``stats`` for a normalised
    state, actions not 7 wide); :class:`adp.InvalidValueError` for a bad ratio, split,
    window or ``positions``.
    """
    if positions not in ("compact", "original"):
        raise InvalidValueError(f"positions: expected 'compact' or 'original', got {positions!r}")
    kit.check_overwrite(overwrite)
    running = resolve(policy)
    kind = identify(running)
    if running in _attached:
        raise InputTypeError(
            f"policy: adp is attached to this {type(running).__name__} already; detach that "
            "handle first"
        )
    first, given = _gates(gate)
    settings = _settings(first, config, ratio, split)
    gate, ratio, split = settings.gate, settings.ratio, settings.split
    sources = {str(g.config["source"]) for g in given}
    if len(sources) > 1:
        raise InvalidValueError("gate: the environments' gates mix observed and commanded sources")
    cfg = running.config
    cameras = len(getattr(cfg, "image_features", {}) or {})
    if cameras:
        _check_split(split, cameras)
    source = str(gate.config["source"])
    statistics = Statistics.from_source(stats, cfg)
    reader = Reader(pose, actions, statistics)
    if source == "observed" and pose is None:
        raise ConfigError(
            "pose: the gate's source is observed (the end-effector positions): pass "
            "pose=[i, j, k] (their indices in observation.state) or a callable of the "
            "batch, or a gate of the commanded source (preset 'paper')"
        )
    if reader.indices is not None:
        if statistics is None and _mode(cfg, "STATE") != "IDENTITY":
            raise ConfigError(
                f"stats: the policy's preprocessor normalises observation.state "
                f"({_mode(cfg, 'STATE')}), so the positions in the batch are not in metres; "
                "pass stats=preprocessor (or the dataset's statistics)"
            )
        if statistics is not None:
            statistics.check("observation.state", "STATE")
    if actions is None:
        dim = _action_dim(cfg)
        if dim is not None and dim != 7:
            raise ConfigError(
                f"actions: a window holds the executed actions as 7 numbers each ([Δx, Δy, "
                f"Δz, Δφ, Δθ, Δψ, g]); this policy's actions have {dim}: pass "
                f"actions=callable mapping an action (B, {dim}) to (B, 7)"
            )
        if source == "commanded" or logger is not None:
            if statistics is None and _mode(cfg, "ACTION") != "IDENTITY":
                raise ConfigError(
                    f"stats: the policy's actions are normalised ({_mode(cfg, 'ACTION')}); "
                    "pass stats=preprocessor so that adp reads them as the robot executes them"
                )
            if statistics is not None:
                statistics.check("action", "ACTION")
    steps = _window(window, int(cfg.n_action_steps))
    metadata = {"policy": kind.name, "integration": "adp.integrations.lerobot"}
    windows = Windows(
        given or [gate],
        steps,
        reader,
        logger,
        fixed=bool(given),
        metadata=metadata,
        overwrite=overwrite,
    )
    handle = Attachment(kind, _selector(kind, ratio, split), windows, positions)
    handle._install()
    _attached[running] = handle
    return handle


def attachment(policy: Any) -> Optional[Attachment]:
    """The :class:`Attachment` of ``policy`` (or of the policy it wraps), or ``None``."""
    try:
        return _attached.get(resolve(policy))
    except InputTypeError:
        return None
