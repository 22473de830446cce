"""Every scalar argument of every entry point of the binding, given a value of the wrong
kind (bytes for a string, a string for a number, a lone surrogate, a negative or a
2**64 integer, an object), raises a documented adp error naming the argument: never
Python's own ``TypeError``, ``OverflowError`` or ``UnicodeEncodeError``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import adp
import adp._adp

EXAMPLE = (Path(__file__).resolve().parents[2] / "examples" / "pick_place.mcap").read_bytes()

# Values of the wrong kind for each kind of argument; each must be refused.
STRINGS: list[Any] = [b"x", bytearray(b"x"), 1, 1.5, object(), "\ud800", "x\udcff"]
# A bool is not a number (Python's True is an int): refused wherever a number is read.
NOT_NUMBERS: list[Any] = [True, False, np.bool_(True)]
INTEGERS: list[Any] = [-1, -(2**70), 2**64, 10**30, 1.5, "1", b"1", object(), 1 + 2j, *NOT_NUMBERS]
FLOATS: list[Any] = ["x", b"x", object(), 10**400, [1.0], 1 + 2j, *NOT_NUMBERS]
BOOLS: list[Any] = ["x", b"x", object(), [True]]
KINDS = {"str": STRINGS, "int": INTEGERS, "float": FLOATS, "bool": BOOLS}


def logger(tmp: Path) -> adp.EpisodeLogger:
    return adp.EpisodeLogger(tmp / "episode.mcap", overwrite=True)


# (entry point, a call of it with keywords, {argument: kind}); `call` gets a fresh folder.
ENTRY_POINTS: list[tuple[str, Callable[[Path, dict[str, Any]], Any], dict[str, str]]] = [
    (
        "replay",
        lambda tmp, kw: adp.replay(EXAMPLE, **kw),
        {
            "preset": "str",
            "mode": "str",
            "omega": "int",
            "actions_topic": "str",
            "pose_topic": "str",
            "decision_topic": "str",
            "field": "str",
            "model": "str",
            "ratio": "float",
            "tolerance": "float",
            "no_audit": "bool",
            "label": "str",
        },
    ),
    ("Gate", lambda tmp, kw: adp.Gate(**kw), {"preset": "str", "history_limit": "int"}),
    ("Gate overrides", lambda tmp, kw: adp.Gate("paper", **kw), {"rule": "str", "tau": "int"}),
    ("Gate.from_config", lambda tmp, kw: adp.Gate.from_config({}, **kw), {"history_limit": "int"}),
    (
        "Gate.set_history_limit",
        lambda tmp, kw: adp.Gate().set_history_limit(**{"limit": 3, **kw}),
        {"limit": "int"},
    ),
    ("Gate.decide", lambda tmp, kw: adp.Gate().decide(**{"delta": 0.1, **kw}), {"delta": "float"}),
    (
        "Decision",
        lambda tmp, kw: adp.Decision(**{"window": 2, "state": "full", "reason": "above", **kw}),
        {
            "window": "int",
            "state": "str",
            "reason": "str",
            "delta": "float",
            "raw": "str",
            "streak": "int",
        },
    ),
    (
        "EpisodeLogger",
        lambda tmp, kw: adp.EpisodeLogger(tmp / "new.mcap", **kw).close(),
        {"compression": "str", "overwrite": "bool"},
    ),
    (
        "EpisodeLogger.chunk",
        lambda tmp, kw: logger(tmp).chunk(np.zeros((8, 7)), **kw),
        {"time_ns": "int", "index": "int"},
    ),
    (
        "EpisodeLogger.pose",
        lambda tmp, kw: logger(tmp).pose([0.0, 0.0, 0.0], **kw),
        {"time_ns": "int", "step": "int"},
    ),
    (
        "EpisodeLogger.decision",
        lambda tmp, kw: logger(tmp).decision(adp.Decision(2, "full", "above"), **kw),
        {"time_ns": "int"},
    ),
    (
        "keep_count",
        lambda tmp, kw: adp.keep_count(**{"ratio": 0.5, "length": 10, **kw}),
        {"ratio": "float", "length": "int", "rounding": "str"},
    ),
    (
        "view_quotas",
        lambda tmp, kw: adp.view_quotas(**{"k": 4, "views": [4, 4], **kw}),
        {"k": "int", "rounding": "str", "views": "int"},
    ),
    (
        "select",
        lambda tmp, kw: adp.select(np.ones(8, np.float32), **{"ratio": 0.5, **kw}),
        {"ratio": "float", "rounding": "str", "order": "str"},
    ),
    (
        "select_batch",
        lambda tmp, kw: adp.select_batch(np.ones((2, 8), np.float32), **{"ratio": 0.5, **kw}),
        {"batch_mean": "bool"},
    ),
    (
        "flops",
        lambda tmp, kw: adp.flops(**{"ratio": 0.5, "pruned_share": 0.5, **kw}),
        {
            "ratio": "float",
            "pruned_share": "float",
            "rounding": "str",
            "scoring": "str",
            "model": "str",
        },
    ),
    ("flops_model", lambda tmp, kw: adp.flops_model(**kw), {"name": "str"}),
    (
        "score",
        lambda tmp, kw: adp.score(
            np.ones((2, 8), np.float32), np.ones((3, 8), np.float32), **{"heads": 2, **kw}
        ),
        {"heads": "int", "kv_heads": "int"},
    ),
    (
        "failed_report",
        lambda tmp, kw: adp._adp.failed_report(**{"path": "a.mcap", "error": "e", **kw}),
        {"path": "str", "error": "str"},
    ),
]

CASES = [
    pytest.param(call, arg, value, id=f"{name}-{arg}-{i}")
    for name, call, args in ENTRY_POINTS
    for arg, kind in args.items()
    for i, value in enumerate(KINDS[kind])
]


@pytest.mark.parametrize(("call", "arg", "value"), CASES)
def test_a_wrong_kind_of_argument_is_an_adp_error_naming_it(
    tmp_path: Path, call: Callable[[Path, dict[str, Any]], Any], arg: str, value: Any
) -> None:
    # "views" and "field" hold a list: the wrong value goes inside it.
    kwargs = {arg: [4, value] if arg == "views" else [value] if arg == "field" else value}
    error: BaseException | None = None
    try:
        call(tmp_path, kwargs)
    except BaseException as e:  # any exception: judged below
        error = e
    assert error is not None, f"{arg}={value!r} was accepted"
    assert isinstance(error, adp.AdpError), (
        f"{arg}={value!r} raised {type(error).__name__}, not an adp error: {error}"
    )
    assert arg in str(error), f"{arg}={value!r}: {error}"


@pytest.mark.parametrize("call", [pytest.param(c, id=n) for n, c, _ in ENTRY_POINTS])
def test_each_entry_point_accepts_its_valid_call(
    tmp_path: Path, call: Callable[[Path, dict[str, Any]], Any]
) -> None:
    call(tmp_path, {})


def test_the_issues_cases() -> None:
    for kwargs, kind in [
        ({"omega": -1}, adp.InvalidValueError),
        ({"omega": 2**64}, adp.InvalidValueError),
        ({"mode": 3}, adp.InputTypeError),
        ({"label": b"x"}, adp.InputTypeError),
    ]:
        with pytest.raises(kind, match=next(iter(kwargs))):
            adp.replay(EXAMPLE, **kwargs)


def test_sizes_at_the_limits_through_the_binding() -> None:
    # ρ = 1 keeps every token at every size the binding accepts; the quotas of 2**64 - 1
    # sum to it (official) or stay below it (paper, floors).
    for n in [2**53 + 1, 2**53 + 3, 2**63 + 1, 2**64 - 1]:
        assert adp.keep_count(1.0, n) == n
        assert adp.keep_count(1.0, n, "paper") == n
    k = 2**64 - 1
    for views in ([k, k], [k, k, k], [k] * 5):
        assert sum(adp.view_quotas(k, views)) == k
        assert sum(adp.view_quotas(k, views, rounding="paper")) <= k
    with pytest.raises(adp.InvalidValueError, match="length"):
        adp.keep_count(1.0, 2**64)


def test_a_bool_is_not_a_number_anywhere() -> None:
    # The issue's cases, each once accepted as 1 (or 1.0).
    for call, arg in [
        (lambda: adp.Decision(True, "full", "above"), "window"),
        (lambda: adp.keep_count(0.5, True), "length"),
        (lambda: adp.Gate(history_limit=True), "history_limit"),
        (lambda: adp.Gate().decide(True), "delta"),
        (lambda: adp.replay(EXAMPLE, omega=True), "omega"),
        (lambda: adp.replay(EXAMPLE, ratio=True), "ratio"),
        (lambda: adp.Gate().observe([True, 0.0, 0.0]), "position"),
        (lambda: adp.Gate().observe(np.zeros(3, bool)), "position"),
        (lambda: adp.Gate().observe((0.0, 0.0, 0.0), [0.0, 0.0, 0.0, np.True_]), "orientation"),
    ]:
        with pytest.raises(adp.InputTypeError, match=rf"{arg}: .*bool"):
            call()
    # NumPy numbers stay numbers.
    assert adp.keep_count(np.float32(0.5), np.int64(10)) == 5
    adp.Gate().observe(np.zeros(3, np.float32))


def test_a_bool_array_is_not_numbers(tmp_path: Path) -> None:
    # Arrays of bools (and a 0-d bool array as a scalar) were read as 0.0 and 1.0.
    scores = np.array([True, False, True, False])
    logger = adp.EpisodeLogger(tmp_path / "e.mcap")
    for call, arg in [
        (lambda: adp.Gate("paper").step(np.zeros((8, 7), dtype=bool)), "actions"),
        (lambda: adp.Gate().decide(np.array(True)), "delta"),
        (lambda: adp.select(scores, 0.5), "scores"),
        (lambda: adp.select([True, False, True, False], 0.5), "scores"),
        (lambda: logger.chunk(np.zeros((8, 7), dtype=bool)), "actions"),
        (lambda: adp.Gate().decide(np.array(True, dtype=object)), "delta"),
        (lambda: adp.keep_count(np.array(True, dtype=object), 10), "ratio"),
        (lambda: adp.Gate().observe(np.array([True, 0.0, 0.0], dtype=object)), "position"),
        (lambda: logger.pose(np.array([0.0, True, 0.0], dtype=object)), "position"),
    ]:
        with pytest.raises(adp.InputTypeError, match=rf"{arg}: .*(bool|got ndarray)"):
            call()
    logger.close()
    torch = pytest.importorskip("torch")
    with pytest.raises(adp.InputTypeError, match=r"scores: .*bool"):
        adp.select(torch.tensor([True, False, True, False]), 0.5)
    assert list(adp.select(scores.astype(np.float32), 0.5)) == [0, 2]


def test_a_source_whose_read_is_not_a_method_is_an_input_type_error() -> None:
    class NotCallable:
        read = 5

    class Raises:
        def read(self, n: int) -> bytes:
            raise OSError(5, "the stream broke")

    with pytest.raises(adp.InputTypeError, match=r"source: .*read is int"):
        adp.replay(NotCallable())
    # A read() that raises: its own exception, as it is.
    with pytest.raises(OSError, match="the stream broke") as raised:
        adp.replay(Raises())
    assert type(raised.value) is OSError


def test_window_numbers_start_at_1_and_messages_state_the_real_range() -> None:
    with pytest.raises(
        adp.InvalidValueError, match=r"window: must be in 1\.\.=18446744073709551615, got 0"
    ):
        adp.Decision(0, "full", "above")
    assert adp.Decision(1, "full", "above").closed_window == 0
    for omega in [0, -1, 2**64]:
        with pytest.raises(adp.InvalidValueError, match=r"omega: must be in 1\.\.=") as e:
            adp.replay(EXAMPLE, omega=omega)
        assert "0..=" not in str(e.value)


def test_size_errors_name_the_functions_own_arguments() -> None:
    # The core's select path calls them scores and ratio; these functions have none.
    with pytest.raises(adp.InvalidValueError, match=r"^length: no vision tokens"):
        adp.keep_count(1.0, 0)
    with pytest.raises(adp.InvalidValueError, match=r"^length:"):
        adp.keep_count(0.5, 0, "paper")
    for k, views in [(0, [4, 4]), (1, [4, 4]), (3, [1] * 5)]:
        with pytest.raises(adp.InvalidValueError, match=r"^k: keeps") as e:
            adp.view_quotas(k, views)
        assert "ratio" not in str(e.value)
    with pytest.raises(adp.InvalidValueError, match=r"^ratio:"):
        adp.keep_count(1.5, 4)  # keep_count's own ratio keeps its name
