"""The exception hierarchy (adp._errors, bridged from Rust in crates/adp-py/src/errors.rs)."""

from __future__ import annotations

import pickle
import re
from typing import Any

import numpy as np
import pytest

import adp

CLASSES = {
    adp.ShapeError: ValueError,
    adp.InvalidValueError: ValueError,
    adp.ConfigError: ValueError,
    adp.InputTypeError: TypeError,
    adp.LogError: OSError,
}


def test_hierarchy() -> None:
    assert issubclass(adp.AdpError, Exception)
    for cls, builtin in CLASSES.items():
        assert issubclass(cls, adp.AdpError)
        assert issubclass(cls, builtin)
        assert cls.__module__ == "adp"
        assert getattr(adp, cls.__name__) is cls


def test_each_class_is_raised_by_the_core() -> None:
    with pytest.raises(adp.ShapeError) as shape:
        adp.Gate("paper").step(np.zeros((8, 3)))
    assert (
        str(shape.value)
        == "actions: expected an array of shape (ω, 7) with ω ≥ 1, got shape (8, 3)"
    )
    with pytest.raises(adp.InvalidValueError) as value:
        adp.select(np.zeros(4, np.float32), 0.0)
    assert str(value.value) == "ratio: must lie in (0, 1], got 0"
    with pytest.raises(adp.ConfigError) as config:
        adp.Gate(rule="median")
    assert str(config.value).startswith('config: rule = "median": unknown variant `median`')
    with pytest.raises(adp.InputTypeError) as kind:
        adp.select("0.1 0.2", 0.5)
    assert str(kind.value) == "scores: expected a numeric array, got str"


def test_errors_are_caught_as_builtins() -> None:
    with pytest.raises(ValueError, match="actions"):
        adp.Gate("paper").step([[0.0] * 6])
    with pytest.raises(TypeError, match="scores"):
        adp.select([object()], 0.5)


def test_errors_pickle() -> None:
    err = adp.ShapeError("q: expected (3, 4), got (3,)")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is adp.ShapeError
    assert str(back) == str(err)


def test_poses_must_be_numbers() -> None:
    gate = adp.Gate()
    with pytest.raises(
        adp.InputTypeError, match=r"position: expected 3 numbers \[x, y, z\] \(metres\), got a list"
    ):
        gate.observe(["a", "b", "c"])
    with pytest.raises(adp.InputTypeError, match=r"position: expected 3 numbers .*, got float"):
        gate.observe(1.0)  # type: ignore[arg-type]
    with pytest.raises(adp.InputTypeError, match=r"position: expected 3 numbers .*, got str"):
        gate.observe("abc")  # type: ignore[arg-type]


def test_ragged_lists_are_input_type_errors() -> None:
    with pytest.raises(adp.InputTypeError, match="scores: expected a numeric array"):
        adp.select([[1.0, 2.0], [3.0]], 0.5)


BAD = "bogus"


@pytest.mark.parametrize(
    ("name", "call"),
    [
        ("rounding", lambda: adp.select(np.zeros(4, np.float32), 0.5, rounding=BAD)),
        ("rounding", lambda: adp.keep_count(0.5, 8, rounding=BAD)),
        ("rounding", lambda: adp.view_quotas(4, [4, 4], rounding=BAD)),
        ("rounding", lambda: adp.flops(0.5, 0.4, rounding=BAD)),
        ("order", lambda: adp.select(np.zeros(4, np.float32), 0.5, order=BAD)),
        ("scoring", lambda: adp.flops(0.5, 0.4, scoring=BAD)),
        ("mode", lambda: adp.replay(b"", mode=BAD)),
        ("compression", lambda: adp.EpisodeLogger("/nonexistent/x.mcap", compression=BAD)),
        ("state", lambda: adp.Decision(2, BAD, "above")),
        ("reason", lambda: adp.Decision(2, "full", BAD)),
        ("raw", lambda: adp.Decision(2, "full", "above", raw=BAD)),
        ("thresholds", lambda: adp.Decision(2, "full", "above", thresholds={BAD: 0.1})),
    ],
)
def test_every_choice_is_refused_alike(name: str, call: Any) -> None:
    # One parser per vocabulary, one message for every argument that names a choice.
    with pytest.raises(adp.InvalidValueError) as e:
        call()
    choices = r"'[a-z0-9_-]+'(, '[a-z0-9_-]+')* or '[a-z0-9_-]+'"
    assert re.fullmatch(rf"{name}: expected {choices}, got \"{BAD}\"", str(e.value)), e.value
