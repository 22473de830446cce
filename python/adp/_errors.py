"""The exceptions adp raises, all under :class:`AdpError`.

Each also derives from the built-in exception a caller would expect, so code that
catches ``ValueError`` or ``TypeError`` keeps working:

- :class:`ShapeError` (``ValueError``): an array has the wrong shape or length; the
  message names the argument and the expected shape, e.g.
  ``actions: expected an array of shape (ω, 7) with ω ≥ 1, got shape (8, 6)``.
- :class:`InvalidValueError` (``ValueError``): a value is outside its domain (a keep
  ratio outside (0, 1], a NaN score, a configuration the quota repair cannot settle).
- :class:`ConfigError` (``ValueError``): a configuration (preset, override, file) names
  an unknown key or value.
- :class:`InputTypeError` (``TypeError``): an argument is not of a kind adp can read
  (not numeric, not a path or a dict, ...).
- :class:`LogError` (``OSError``): writing an MCAP log failed. When the operating
  system said why, ``errno`` (``errno.ENOSPC`` for a full disk, ``errno.EEXIST`` for an
  existing file given to ``EpisodeLogger`` without ``overwrite=True``), ``strerror`` and
  ``filename`` (the path) are set as for ``OSError``; an ``EpisodeLogger`` error also
  has ``window``, the window whose record was not written (``None`` before the first
  chunk).

An argument of the wrong kind (``omega="x"``, ``label=b"x"``) is an
:class:`InputTypeError`, a value out of range (``omega=-1``, ``omega=2**64``) or a
string that is not valid Unicode (a lone surrogate) an :class:`InvalidValueError`; both
name the argument.

One warning, not an error: :class:`ConfigWarning` (a ``UserWarning``), raised with
``warnings.warn`` for each key of a config that is read without effect or in a way a
user may not expect (``adp.replay(config=...)`` with the reference implementation's
``L_eff``, or ``qk_keep_enabled`` while the gate decides). Turn it into an error with
``warnings.simplefilter("error", adp.ConfigWarning)``.

A NaN or infinite *action* or *position* is never an error: the gate turns it into a
full-vision decision with reason ``invalid_input``.
"""

from __future__ import annotations

__all__ = [
    "AdpError",
    "ConfigError",
    "ConfigWarning",
    "InputTypeError",
    "InvalidValueError",
    "LogError",
    "ShapeError",
]


class AdpError(Exception):
    """Base class of every exception adp raises."""


class ShapeError(AdpError, ValueError):
    """An array has the wrong shape or length."""


class InvalidValueError(AdpError, ValueError):
    """A value is outside its domain."""


class ConfigError(AdpError, ValueError):
    """A configuration names an unknown key or value, or cannot be read."""


class InputTypeError(AdpError, TypeError):
    """An argument is not of a kind adp can read."""


class LogError(AdpError, OSError):
    """Writing or reading an MCAP log failed.

    ``errno``, ``strerror`` and ``filename`` are those of ``OSError`` (set when the
    operating system said why); ``window`` is, for an ``EpisodeLogger``, the window
    whose record was not written (``None`` before the first chunk, or elsewhere)."""

    window: int | None = None


class ConfigWarning(UserWarning):
    """A configuration key was read without effect, or in a way a user may not expect;
    the message names the key (``config: L_eff: accepted; the reference never uses it
    (no effect)``)."""


for _cls in (
    AdpError,
    ShapeError,
    InvalidValueError,
    ConfigError,
    InputTypeError,
    LogError,
    ConfigWarning,
):
    _cls.__module__ = "adp"  # shown as adp.ShapeError in tracebacks; pickles by that name
del _cls
