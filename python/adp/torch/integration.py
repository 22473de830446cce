"""The integration kit: what an integration of adp into a policy's own code needs, in one
place, so that each integration (:mod:`adp.integrations.openvla_oft`, the next one) is
only the part that knows its policy.

An integration patches one policy **instance** at run time (never its class or files)
so that the policy's own call (``predict_action``, ``select_action``) prunes its vision
tokens while the gate's state for the coming window is ``pruned``, and feeds the gate
from the policy loop. The kit gives it:

- **Settings.** :func:`selector_settings` reads the gate, the keep ratio ρ, the view
  split and the scoring layer from ``gate=`` or ``config=`` (the reference's
  ``prune_v2_config.json`` as it is) with explicit overrides; :func:`check_ratio`;
  :func:`decoder_layers` and :func:`scoring_layer` find a model's layer
  ``qk_layer``.
- **The object that runs.** :func:`resolve_model` follows wrappers to the object whose
  methods run (``torch.compile``'s ``_orig_mod``, PEFT's ``base_model.model``, a bound
  method's ``__self__``, any proxy whose method is another object's), or refuses with a
  message naming what to attach to.
- **Patches.** :class:`Patches` sets instance attributes and restores them exactly;
  a patched model refuses ``copy.copy``, ``copy.deepcopy`` and pickling (the copy would
  run the original's patches) with a message to detach first.
- **Calls.** :class:`Calls` counts ``forwards`` and ``pruned_forwards`` and raises when a
  call decided ``pruned`` never reached the patched vision path (the patched object is
  not the one that ran): a wrapper is never a silent no-op.
- **Changed weights.** :class:`~adp.torch.VisionSelector` keys its query cache by the
  weights' versions (:class:`WeightsWatch`: in-place writes, moves, replaced modules,
  PEFT adapters), so ``load_state_dict`` after attach needs no ``clear_cache()``.
- **Episodes and their record.** :class:`Episode` cuts the policy loop into windows
  (one per executed chunk), feeds the gate from the source its preset names (observed
  end-effector positions or executed actions), and writes each window to an
  :class:`adp.EpisodeLogger`: its observed poses, executed actions and the decision,
  with the task as the log's ``task``, so that ``adp-cli replay``, :func:`adp.replay`
  and :mod:`adp.fleet` audit the run decision by decision. :func:`log_path` makes one
  path per episode from a pattern. :func:`close_window`, :func:`to_host` and
  :func:`to_vector` are the small pieces a loop of one's own needs.

>>> import adp
>>> from adp.torch import integration as kit
>>> s = kit.selector_settings(config={"qk_keep_ratio": 0.5, "qk_keep_split": "0.4:0.6"})
>>> (s.ratio, s.split, s.layer, s.gate.config["source"])
(0.5, [0.4, 0.6], 0, 'observed')
"""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import os
import re
import sys
import threading
import time
import weakref
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Callable, Optional, Union

import numpy as np
import torch

import adp
from adp._errors import ConfigError, InputTypeError, InvalidValueError, ShapeError
from adp.torch._checks import check_ratio
from adp.torch._select import Split
from adp.torch._weights import LayerWeights, WeightsWatch

__all__ = [
    "Call",
    "Calls",
    "Episode",
    "Patches",
    "Resolved",
    "Settings",
    "WeightsWatch",
    "check_ratio",
    "close_window",
    "decoder_layers",
    "log_path",
    "resolve_model",
    "scoring_layer",
    "selector_settings",
    "to_host",
    "to_vector",
    "wrapper_hint",
]


# --- values ----------------------------------------------------------------------------


def to_host(value: Any) -> Any:
    """A torch tensor as a ``float64`` NumPy array on the host, for the gate and the log
    (complex values stay complex, so that the gate rejects them); anything else as it
    is."""
    if isinstance(value, torch.Tensor):
        t = value.detach().cpu()
        return t.resolve_conj().numpy() if t.is_complex() else t.double().numpy()
    return value


def to_vector(value: Any, name: str) -> list[float]:
    """Numbers (a tensor, an array, a sequence) as a flat list of floats, or
    :class:`adp.InputTypeError` naming ``name``."""
    value = to_host(value)
    try:
        return [float(v) for v in np.asarray(value, dtype=np.float64).reshape(-1)]
    except (TypeError, ValueError) as e:
        raise InputTypeError(f"{name}: expected numbers, got {type(value).__name__}") from e


def close_window(gate: adp.Gate, actions: Any = None) -> adp.Decision:
    """Closes the gate's window from the source of motion its preset names: the observed
    poses (``official`` presets: :meth:`adp.Gate.close_window`) or the chunk's
    ``actions`` ``(ω, 7)`` (``paper``: :meth:`adp.Gate.step`)."""
    if gate.config["source"] == "commanded":
        if actions is None:
            raise InvalidValueError("actions: the commanded source needs the chunk's actions")
        return gate.step(actions)
    return gate.close_window()


# --- settings ----------------------------------------------------------------------------

_LAYER_LISTS = (
    ("layers",),
    ("model", "layers"),
    ("language_model", "layers"),
    ("language_model", "model", "layers"),
    ("model", "language_model", "layers"),
)


def decoder_layers(module: Any) -> Optional[torch.nn.ModuleList]:
    """The decoder layers of a Hugging Face model (``layers``, ``model.layers``,
    ``language_model[.model].layers``, ``model.language_model.layers``, or what
    ``get_decoder()`` returns), or ``None``."""
    for path in _LAYER_LISTS:
        obj: Any = module
        for name in path:
            obj = getattr(obj, name, None)
        if isinstance(obj, torch.nn.ModuleList):
            return obj
    get_decoder = getattr(module, "get_decoder", None)
    if callable(get_decoder):
        layers = getattr(get_decoder(), "layers", None)
        if isinstance(layers, torch.nn.ModuleList):
            return layers
    return None


def scoring_layer(
    layer: Union[torch.nn.Module, LayerWeights], index: int
) -> Union[torch.nn.Module, LayerWeights]:
    """The config's scoring layer ``qk_layer = index``: taken from a model (see
    :func:`decoder_layers`), or checked against the index a layer knows for itself
    (:class:`adp.ConfigError` when they differ)."""
    if isinstance(layer, LayerWeights):
        known = layer.layer_index
    elif isinstance(layer, torch.nn.Module):
        layers = decoder_layers(layer)
        if layers is not None:
            if index >= len(layers):
                raise ConfigError(
                    f"qk_layer: the config scores at layer {index}, but "
                    f"{type(layer).__name__} has {len(layers)} decoder layers"
                )
            return layers[index]
        known = getattr(getattr(layer, "self_attn", None), "layer_idx", None)
    else:
        raise InputTypeError(
            f"layer: expected a model, a decoder layer or LayerWeights, got {type(layer).__name__}"
        )
    if known is not None and int(known) != index:
        raise ConfigError(
            f"qk_layer: the config scores at layer {index}, but the layer passed is layer "
            f"{int(known)}; pass model.layers[{index}] (or the model) and layer {index}'s "
            f"input states (hidden_states[{index}] of an output_hidden_states forward)"
        )
    return layer


@dataclasses.dataclass(frozen=True)
class Settings:
    """What an attachment runs with: the ``gate``, the keep ratio ``ratio`` (ρ > 0; ρ ≥ 1
    keeps every token), the view weights ``split`` (``None``: in proportion to the view
    sizes) and the scoring ``layer`` (``qk_layer``)."""

    gate: adp.Gate
    ratio: float
    split: Split
    layer: int


def selector_settings(
    gate: Optional[adp.Gate] = None,
    config: Any = None,
    ratio: Optional[float] = None,
    split: Split = None,
) -> Settings:
    """The :class:`Settings` of an attachment from ``gate`` or ``config`` (a path or dict
    for :meth:`adp.Gate.from_config`, which also gives the keep ratio, the view split and
    the scoring layer: the reference's ``qk_keep_ratio``, ``qk_keep_split``,
    ``qk_layer``), not both; neither is ``adp.Gate("official")``. ``ratio`` and
    ``split`` given here override the gate's; without either, ρ = 0.75 (the reference's
    default, SPEC §4)."""
    if gate is not None and config is not None:
        raise InvalidValueError(
            "gate, config: pass one of them (a gate from a config is adp.Gate.from_config(config))"
        )
    if gate is None:
        gate = adp.Gate.from_config(config) if config is not None else adp.Gate("official")
    elif not isinstance(gate, adp.Gate):
        raise InputTypeError(f"gate: expected an adp.Gate, got {type(gate).__name__}")
    settings: dict[str, Any] = dict(gate.selector)
    if ratio is None:
        ratio = settings.get("ratio")
    if split is None:
        split = settings.get("split")
    layer = settings.get("layer")
    return Settings(
        gate=gate,
        ratio=check_ratio(0.75 if ratio is None else ratio),
        split=split,
        layer=0 if layer is None else int(layer),
    )


# --- the object that runs ----------------------------------------------------------------

# Where known wrappers keep the module they wrap, for the refusal's hint.
_WRAPPED = ("_orig_mod", "module", "base_model", "model", "policy")


@dataclasses.dataclass(frozen=True)
class Resolved:
    """What :func:`resolve_model` found: the ``model`` whose methods run, and the ``path``
    from the object given to it (``".predict_action.__self__"`` for each proxy hop,
    ``""`` for the object itself)."""

    model: Any
    path: str


def resolve_model(obj: Any, entry: str) -> Resolved:
    """The object whose ``entry`` method (``"predict_action"``, ``"select_action"``)
    really runs when ``obj.<entry>(…)`` is called, so that an integration patches that
    one: a bound method's ``__self__``; then, as long as ``obj.<entry>`` is a method
    bound to another object, that object (``torch.compile``'s ``OptimizedModule`` and
    PEFT's ``PeftModel`` forward attribute reads to the wrapped model, so
    ``compiled.predict_action.__self__`` is ``_orig_mod`` and
    ``peft_model.predict_action.__self__`` is ``base_model.model``; a proxy of one's own
    that forwards reads is followed the same way; so is an adp patch, to the object it
    patches).

    An object without ``entry`` is returned as it is: the integration's own check then
    refuses it, with :func:`wrapper_hint` naming what to attach to.

    >>> import torch
    >>> class Policy(torch.nn.Module):
    ...     def select_action(self, batch): return batch
    >>> policy = Policy()
    >>> resolve_model(policy.select_action, "select_action").model is policy
    True
    >>> class Proxy(torch.nn.Module):  # forwards what it lacks to the policy
    ...     def __init__(self, inner):
    ...         super().__init__()
    ...         self.inner = inner
    ...     def __getattr__(self, name):
    ...         try:
    ...             return super().__getattr__(name)
    ...         except AttributeError:
    ...             return getattr(self.inner, name)
    >>> resolved = resolve_model(Proxy(policy), "select_action")
    >>> resolved.model is policy, resolved.path
    (True, '.select_action.__self__')
    """
    path = ""
    if inspect.ismethod(obj):
        if obj.__name__ != entry:
            raise InputTypeError(
                f"model: expected the policy (or its bound {entry}), got its bound method "
                f"{obj.__name__}"
            )
        obj, path = obj.__self__, f".{entry}.__self__"
    seen = {id(obj)}
    while True:
        bound = getattr(obj, entry, None)
        inner = bound.__self__ if inspect.ismethod(bound) or isinstance(bound, _Patch) else None
        if inner is None or inner is obj or id(inner) in seen:
            return Resolved(model=obj, path=path)
        seen.add(id(inner))
        obj, path = inner, f"{path}.{entry}.__self__"


def wrapper_hint(obj: Any, entry: str) -> str:
    """For an object that lacks ``entry``: a hint naming the module it wraps that has
    it (``"; it wraps an OpenVLAForActionPrediction in .module: attach to that"``, for a
    ``DistributedDataParallel``), or ``""``."""
    children = _module_children(obj)
    for name in _WRAPPED:
        inner = getattr(obj, name, None) if name in children else None
        if isinstance(inner, torch.nn.Module) and callable(getattr(inner, entry, None)):
            kind = type(inner).__name__
            article = "an" if kind[:1].lower() in "aeiou" else "a"
            return f"; it wraps {article} {kind} in .{name}: attach to that"
    return ""


def _module_children(obj: Any) -> set[str]:
    modules = vars(obj).get("_modules", {}) if hasattr(obj, "__dict__") else {}
    return set(modules)


# --- patches -----------------------------------------------------------------------------


class _Patch:
    """A wrapper set as an instance attribute: callable like the method it replaces, and
    refusing to be copied or pickled (a copy of the model would run the original's
    patches)."""

    def __init__(self, fn: Callable[..., Any], original: Any, obj: Any) -> None:
        self._fn = fn
        self._owner = type(obj).__name__
        self._obj = weakref.ref(obj)
        self.__wrapped__ = original
        self.__doc__ = getattr(original, "__doc__", None)
        self.__name__ = getattr(original, "__name__", getattr(fn, "__name__", "patched"))
        self.__qualname__ = getattr(original, "__qualname__", self.__name__)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._fn(*args, **kwargs)

    @property
    def __self__(self) -> Any:
        """The patched object (as a bound method's ``__self__``), ``None`` once gone."""
        return self._obj()

    def _refuse(self, what: str) -> InvalidValueError:
        return InvalidValueError(
            f"{what}: adp is attached to this {self._owner} (its {self.__name__} is adp's "
            "patch, bound to the original model); detach first (handle.detach()), copy or "
            "save, then attach to each model that should prune"
        )

    def __deepcopy__(self, memo: Any) -> Any:
        raise self._refuse("deepcopy")

    def __reduce_ex__(self, protocol: Any) -> Any:
        raise self._refuse("pickle")

    def __repr__(self) -> str:
        return f"<adp patch of {self.__qualname__}>"


class _CopyGuard:
    """Set as a patched object's ``__reduce_ex__``, which ``copy.copy``, ``copy.deepcopy``
    and pickle read from the instance (``nn.Module`` defines no ``__copy__``): a shallow
    copy would share the patches, bound to the original, and run them on the original's
    state; deep copies and pickles would carry them too. Each is refused, named."""

    def __init__(self, obj: Any) -> None:
        self._owner = type(obj).__name__

    def __call__(self, protocol: Any = None) -> Any:
        caller = sys._getframe(1)
        copying = caller.f_globals.get("__name__") == "copy"
        what = caller.f_code.co_name if copying else "pickle"
        raise InvalidValueError(
            f"{what}: adp is attached to this {self._owner} (its patches are bound to the "
            "original model); detach first (handle.detach()), copy or save, then attach to "
            "each model that should prune"
        )

    def __deepcopy__(self, memo: Any) -> Any:
        return self(None)

    def __reduce_ex__(self, protocol: Any) -> Any:
        return self(protocol)


class Patches:
    """Instance patches, restored exactly: each :meth:`add` sets ``obj.name`` in the
    instance's ``__dict__`` (the class and its files are never touched), and
    :meth:`restore` puts back what was there (or removes the attribute), refusing
    while a later patch of someone else's sits on top of ours. The objects and the
    wrappers are held by weak reference: a model dropped while patched is freed."""

    def __init__(self) -> None:
        # (object, attribute, had it in its __dict__, the value there, our wrapper)
        self._entries: list[tuple[weakref.ref[Any], str, bool, Any, weakref.ref[Any]]] = []

    def add(self, obj: Any, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """Sets ``obj.name`` to a wrapper calling ``fn`` (its ``__wrapped__`` the current
        ``obj.name``) and returns the wrapper."""
        if not any(ref() is obj for ref, *_ in self._entries):
            self._set(obj, "__reduce_ex__", _CopyGuard(obj))
        patch = _Patch(fn, getattr(obj, name, None), obj)
        self._set(obj, name, patch)
        return patch

    def _set(self, obj: Any, name: str, value: Any) -> None:
        had = name in vars(obj)
        self._entries.append((weakref.ref(obj), name, had, vars(obj).get(name), weakref.ref(value)))
        object.__setattr__(obj, name, value)

    @property
    def active(self) -> bool:
        """Whether any patched object is still alive and patched."""
        return any(ref() is not None for ref, *_ in self._entries)

    def restore(self) -> None:
        """Restores every patched object; idempotent. Raises
        :class:`adp.InvalidValueError` (restoring nothing) when an attribute was replaced
        after the patch."""
        if not self._entries:
            return
        for ref, name, _, _, patch in self._entries:
            obj = ref()
            if obj is not None and vars(obj).get(name) is not patch():
                raise InvalidValueError(
                    f"{name}: replaced on {_qualified(obj)} after adp attached to it; restore "
                    "that change first, then detach"
                )
        for ref, name, had, value, _ in reversed(self._entries):
            obj = ref()
            if obj is None:
                continue
            if had:
                object.__setattr__(obj, name, value)
            else:
                object.__delattr__(obj, name)
        self._entries = []


def _qualified(obj: Any) -> str:
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


# --- calls -------------------------------------------------------------------------------


class Call:
    """One policy call (``predict_action``) while it runs: ``pruned`` is the decision it
    runs with (the gate's state and ρ < 1, read when it starts), ``reached`` whether it
    reached the patched vision path, ``dropped`` whether tokens were dropped;
    ``inputs`` holds what the integration carries between its wrappers (token ids,
    masks, kept indices)."""

    __slots__ = ("_calls", "dropped", "inputs", "pruned", "reached")

    def __init__(self, calls: Calls, pruned: bool, inputs: dict[str, Any]) -> None:
        self._calls = calls
        self.pruned = pruned
        self.reached = False
        self.dropped = False
        self.inputs = inputs

    def reach(self, dropped: bool) -> None:
        """The call reached the vision path, and dropped tokens or not: counts it
        (``forwards``, and ``pruned_forwards`` when ``dropped``), once per call."""
        if self.reached:
            return
        self.reached, self.dropped = True, bool(dropped)
        self._calls.forwards += 1
        if dropped:
            self._calls.pruned_forwards += 1


class Calls:
    """The policy calls of an attachment: ``forwards`` (calls that reached the vision
    path) and ``pruned_forwards`` (those that dropped tokens), and the current call of
    each thread.

    :meth:`run` opens a call; when the call ends without error, a call decided
    ``pruned`` that never reached the vision path raises :class:`adp.InputTypeError`
    with the integration's message (the object patched is not the one that ran: a
    wrapper, a copy, a method captured before attach)."""

    def __init__(self) -> None:
        self.forwards = 0
        self.pruned_forwards = 0
        self._local = threading.local()

    def current(self) -> Optional[Call]:
        """The call running in this thread, or ``None`` (a training forward)."""
        call: Optional[Call] = getattr(self._local, "call", None)
        return call

    @contextlib.contextmanager
    def run(self, pruned: bool, unreached: str, **inputs: Any) -> Iterator[Call]:
        """A call decided ``pruned`` (or not), current in this thread while the block
        runs; ``unreached`` is the message when a pruned call never reaches the vision
        path."""
        outer = self.current()
        call = Call(self, bool(pruned), inputs)
        self._local.call = call
        try:
            yield call
        finally:
            self._local.call = outer
        if call.pruned and not call.reached:
            raise InputTypeError(unreached)


# --- episodes and their record -----------------------------------------------------------

_FIELD = re.compile(r"[^\w.\- ]+")


def log_path(pattern: Union[str, os.PathLike[str]], *, episode: int, task: Optional[str]) -> Path:
    """The log path of one episode from ``pattern``: ``{episode}`` (1, 2, … in the order
    the attachment's episodes start; format specs apply: ``{episode:04d}``) and
    ``{task}`` (the task, characters other than letters, digits, ``.-_`` and spaces
    replaced by ``_``; ``"task"`` when none)."""
    if not isinstance(pattern, (str, os.PathLike)):
        raise InputTypeError(
            f"log: expected a path pattern (str or os.PathLike), got {type(pattern).__name__}"
        )
    name = _FIELD.sub("_", task).strip() if task else ""
    try:
        return Path(os.fspath(pattern).format(episode=episode, task=name or "task"))
    except (KeyError, IndexError, ValueError) as e:
        raise InvalidValueError(
            f"log: {os.fspath(pattern)!r} is not a pattern of {{episode}} and {{task}} ({e})"
        ) from None


class _Window:
    """The open window: the actions executed in it (``float64`` rows), the chunk
    predicted for it, and whether the loop reported a position after an action."""

    __slots__ = ("actions", "predicted", "reported")

    def __init__(self) -> None:
        self.actions: list[np.ndarray[Any, Any]] = []
        self.predicted: Optional[np.ndarray[Any, Any]] = None
        self.reported = False

    def chunk(self) -> Optional[np.ndarray[Any, Any]]:
        """The window's chunk: the executed actions, else the predicted chunk (counted as
        executed whole: a server returns the whole chunk to its client)."""
        if self.actions:
            return np.stack(self.actions)
        return self.predicted

    def clear(self) -> None:
        self.actions, self.predicted, self.reported = [], None, False


class _Log:
    """One episode's log. A window is written when it closes, so that its chunk message
    (stamped when the window opened, before its poses) holds the actions that really
    ran: the decision the window runs with, its chunk, its poses; then the file is
    flushed (a crash loses at most the window in progress). A decision waits for the
    window it is for: one whose window never ran is not written."""

    def __init__(self, logger: adp.EpisodeLogger) -> None:
        self.logger = logger
        self.last_ns = 0
        self.poses: list[tuple[list[float], Optional[list[float]], int, int]] = []
        self.chunk_ns: Optional[int] = None
        self.decision: Optional[tuple[adp.Decision, int]] = None

    def now(self) -> int:
        self.last_ns = max(time.time_ns(), self.last_ns + 1)
        return self.last_ns

    def pose(self, p: list[float], q: Optional[list[float]], step: int) -> None:
        self.poses.append((p, q, step, self.now()))

    def open_chunk(self) -> None:
        self.chunk_ns = self.now()

    def decided(self, decision: adp.Decision) -> None:
        """The decision for the window about to open."""
        self.decision = (decision, self.now())

    def restart(self, p: Optional[list[float]], q: Optional[list[float]]) -> None:
        """Window 1 starts again at ``p`` (nothing ran since its start pose)."""
        self.poses = [] if p is None else [(p, q, 0, self.now())]
        self.open_chunk()

    def write(self, chunk: Optional[np.ndarray[Any, Any]]) -> None:
        """Writes the closing window (its chunk ``None``: nothing ran in it, so only the
        episode's start pose, if any, is written)."""
        log = self.logger
        cut = self.chunk_ns if chunk is not None and self.chunk_ns is not None else None
        before = [e for e in self.poses if cut is None or e[3] < cut]
        for p, q, step, t in before:
            log.pose(p, q, time_ns=t, step=step)
        if cut is not None:
            if self.decision is not None:
                log.decision(self.decision[0], time_ns=self.decision[1])
            log.chunk(chunk, time_ns=cut)
            for p, q, step, t in self.poses[len(before) :]:
                log.pose(p, q, time_ns=t, step=step)
        self.poses, self.chunk_ns, self.decision = [], None, None
        log.flush()

    @staticmethod
    def finish(log: _Log, window: _Window) -> None:
        """Writes the window in progress (never closed: its motion decides nothing) and
        closes the log."""
        try:
            if not log.logger.closed:
                log.write(window.chunk())
        finally:
            log.logger.close()


def check_overwrite(overwrite: Any) -> bool:
    """``overwrite`` as a bool (``True``/``False`` or ``numpy.bool_``, as
    :class:`adp.EpisodeLogger` takes it); raises :class:`adp.InputTypeError` otherwise."""
    if not isinstance(overwrite, (bool, np.bool_)):
        raise InputTypeError(f"overwrite: expected a bool, got {type(overwrite).__name__}")
    return bool(overwrite)


def _open_logger(
    logger: Any,
    gate: adp.Gate,
    task: Optional[str],
    metadata: Optional[dict[str, Any]],
    overwrite: bool,
) -> adp.EpisodeLogger:
    entries = dict(metadata or {})
    if task is not None:
        entries["task"] = str(task)
    if isinstance(logger, adp.EpisodeLogger):
        if logger.closed:
            raise InvalidValueError(f"logger: {logger.path} is closed; one logger per episode")
        if entries:
            logger.metadata(entries)
        return logger
    if isinstance(logger, (str, os.PathLike)):
        path = Path(os.fspath(logger))
        path.parent.mkdir(parents=True, exist_ok=True)
        return adp.EpisodeLogger(path, gate=gate, metadata=entries or None, overwrite=overwrite)
    raise InputTypeError(
        f"logger: expected an adp.EpisodeLogger or a path, got {type(logger).__name__}"
    )


class Episode:
    """The gate's side of one episode of a policy loop, and its record.

    Call :meth:`next_chunk` where the loop asks the policy for a chunk (its first call
    starts the episode), :meth:`predicted` with the chunk the policy returned (an
    integration does it from its patch), and :meth:`executed` after each executed
    action. A window is one chunk: when the next chunk is asked for, the window of the
    chunk that ran closes, from the observed end-effector positions (``official``
    presets) or the executed actions composed by forward kinematics (``paper``),
    whichever ``gate.config["source"]`` names; its decision sets the state of the chunk
    about to be predicted. The window in which the episode ends is never closed (the
    reference loop stops at success). ``decisions`` lists this episode's decisions.

    ``logger``: an :class:`adp.EpisodeLogger` or a path (a logger is opened there with
    the gate's configuration; missing folders are made; an existing file is refused with
    :class:`adp.LogError` (``errno.EEXIST``) unless ``overwrite=True``). Each window is
    written when it closes: the decision it ran with, the chunk message (the executed
    actions, or the predicted chunk where the loop reported none), a pose after each
    executed action (the episode's start pose before the first); ``task`` becomes the log's ``task``
    metadata (and ``metadata`` more entries). The episode closes the logger when it
    :meth:`end`\\s (also when it is garbage-collected, and at interpreter exit), writing
    the window in progress, whose motion decided nothing; a decision for a window that
    never ran is not written. ``adp-cli replay`` then replays the same windows and its
    audit agrees with each logged decision.
    """

    def __init__(
        self,
        gate: adp.Gate,
        *,
        logger: Any = None,
        task: Optional[str] = None,
        metadata: Optional[dict[str, Any]] = None,
        overwrite: bool = False,
    ) -> None:
        if not isinstance(gate, adp.Gate):
            raise InputTypeError(f"gate: expected an adp.Gate, got {type(gate).__name__}")
        if task is not None and not isinstance(task, str):
            raise InputTypeError(f"task: expected a string, got {type(task).__name__}")
        overwrite = check_overwrite(overwrite)
        self.gate = gate
        self.task = task
        self.source: str = str(gate.config["source"])
        self.decisions: list[adp.Decision] = []
        self._window = _Window()
        self._last: Optional[list[float]] = None
        self._steps = 0
        self._started = False
        self._ended = False
        self._log: Optional[_Log] = None
        self._finalizer: Optional[weakref.finalize[Any, Any]] = None
        if logger is not None:
            self._log = _Log(_open_logger(logger, gate, task, metadata, overwrite))
            self._finalizer = weakref.finalize(self, _Log.finish, self._log, self._window)
        # Only once the episode can start (its log opened): a refused one leaves the
        # caller's gate as it was.
        gate.reset()

    @property
    def started(self) -> bool:
        """Whether :meth:`next_chunk` has run once."""
        return self._started

    @property
    def ended(self) -> bool:
        """Whether :meth:`end` has run."""
        return self._ended

    @property
    def logger(self) -> Optional[adp.EpisodeLogger]:
        """The logger this episode writes to, if any."""
        return None if self._log is None else self._log.logger

    def _check_open(self, what: str) -> None:
        if self._ended:
            raise InvalidValueError(f"{what}: the episode has ended; start a new one")

    def _position(
        self, position: Any, orientation: Any
    ) -> tuple[Optional[list[float]], Optional[list[float]]]:
        p = None if position is None else to_vector(position, "position")
        q = None if orientation is None else to_vector(orientation, "orientation")
        return p, q

    def next_chunk(self, position: Any = None, orientation: Any = None) -> Optional[adp.Decision]:
        """Before the policy predicts a chunk: closes the window of the chunk that ran
        (its decision, or ``None`` on the first call and when nothing ran since) and opens
        the next one. ``position`` (and ``orientation``) is the end-effector pose now
        (``obs["robot0_eef_pos"]``, the request's state), needed by the observed source:
        the episode's start pose on the first call; later the closing window's last
        pose, unless :meth:`executed` already reported this same position (a loop that
        reports no pose per action, such as a server that sees one observation per
        request, gets windows from these poses alone). A position given while nothing
        ran since the last call restarts window 1 there, and is not a pose of any window
        later on."""
        self._check_open("next_chunk")
        if self.source == "observed" and position is None:
            raise InvalidValueError(
                "position: the observed source needs the end-effector position at each chunk"
            )
        p, q = self._position(position, orientation)
        log, window = self._log, self._window
        if not self._started:
            self._started = True
            if p is not None:
                if self.source == "observed":
                    self.gate.observe(p, q)
                self._last = p
                if log is not None:
                    log.pose(p, q, 0)
            if log is not None:
                log.open_chunk()
            return None
        chunk = window.chunk()
        if chunk is None:  # nothing ran since the last call: no window closes
            if not self.decisions and p is not None and self._steps == 0:
                if self.source == "observed":
                    self.gate.reset()
                    self.gate.observe(p, q)
                self._last = p
                if log is not None:
                    log.restart(p, q)
            return None
        if not window.actions:  # the predicted chunk ran whole
            self._steps += len(chunk)
        if p is not None and not (window.reported and p == self._last):
            if self.source == "observed":
                self.gate.observe(p, q)
            self._last = p
            if log is not None:
                log.pose(p, q, self._steps)
        decision: Optional[adp.Decision]
        if self.source == "observed":
            decision = self.gate.close_window() if self.gate.open_poses > 1 else None
        else:
            decision = self.gate.step(chunk)
        if log is not None:
            log.write(chunk)
        if decision is not None:
            self.decisions.append(decision)
            if log is not None:
                log.decided(decision)
        if log is not None:
            log.open_chunk()
        window.clear()
        return decision

    def predicted(self, actions: Any) -> None:
        """The chunk ``(ω, 7)`` the policy predicted for the open window: it is the
        window's chunk (logged, and stepped by the commanded source) where the loop
        reports no executed action. Ignored before the episode starts."""
        self._check_open("predicted")
        if not self._started:
            return
        chunk = np.asarray(to_host(actions), dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[1] != 7 or chunk.shape[0] < 1:
            raise ShapeError(
                f"actions: expected a predicted chunk of shape (ω, 7) with ω ≥ 1, got shape "
                f"{tuple(chunk.shape)}"
            )
        self._window.predicted = chunk

    def executed(self, action: Any, position: Any = None, orientation: Any = None) -> None:
        """After each executed action: the action sent to the robot (``[Δx, Δy, Δz, Δφ,
        Δθ, Δψ, g]``; the commanded source's motion, and the log's chunk) and the
        end-effector position measured after it (the observed source's motion)."""
        self._check_open("executed")
        if not self._started:
            raise InvalidValueError(
                "executed: the episode has not started; call next_chunk before the first chunk"
            )
        if self.source == "observed" and position is None:
            raise InvalidValueError(
                "position: the observed source needs the end-effector position after "
                "each executed action"
            )
        try:
            row = np.asarray(to_host(action), dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as e:
            raise InputTypeError(f"action: expected numbers, got {type(action).__name__}") from e
        if row.shape != (7,):
            raise ShapeError(
                f"action: expected 7 values [Δx, Δy, Δz, Δφ, Δθ, Δψ, g], got {row.size}"
            )
        p, q = self._position(position, orientation)
        self._window.actions.append(row)
        self._steps += 1
        if p is not None:
            if self.source == "observed":
                self.gate.observe(p, q)
            self._last = p
            self._window.reported = True
            if self._log is not None:
                self._log.pose(p, q, self._steps)

    def end(self) -> None:
        """Ends the episode: writes the window in progress to the log (without a
        decision) and closes the logger. Idempotent; afterwards the episode refuses
        calls."""
        if self._ended:
            return
        self._ended = True
        if self._finalizer is not None:
            self._finalizer()

    def __enter__(self) -> Episode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.end()
