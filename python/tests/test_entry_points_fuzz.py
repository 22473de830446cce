"""Every entry point of the wheel against generated hostile values.

For each function and method, a seeded generator draws arguments from a pool of
hostile values (``None``, strings, bytes, huge and negative integers, NaN and ±Inf,
self-containing and very deep lists, dicts, arrays of odd dtypes and shapes, objects
of no numeric kind) mixed with valid ones, and calls it. The property: the call
returns, or raises an ``adp.AdpError`` (the documented exceptions), within a time
limit; a gate whose call raised is left exactly as it was (its pickled state is
unchanged).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import adp

SEED = 20261215
CALLS = 150  # per entry point


def hostile_pool() -> list[Any]:
    loop: list[Any] = []
    loop.append(loop)
    cyclic: dict[str, Any] = {}
    cyclic["selector"] = cyclic
    deep: list[Any] = []
    for _ in range(3000):
        deep = [deep]
    return [
        None,
        "",
        "x" * 10_000,
        "official",
        b"\x00\xff",
        0,
        -1,
        1,
        7,
        2**31,
        2**63,
        2**64 - 1,
        2**64,
        -(2**70),
        10**400,
        0.0,
        -0.0,
        0.5,
        1.0,
        1e-300,
        1e308,
        float("nan"),
        float("inf"),
        float("-inf"),
        True,
        complex(1, 2),
        [],
        [0.5],
        [1, 1],
        [256, 256],
        [0.4, 0.6],
        [[0.0] * 7] * 8,
        [None, 1.0],
        ["a", "b"],
        loop,
        cyclic,
        deep,
        {},
        {"preset": "paper"},
        {"tau": "x"},
        {1: 2},
        object(),
        np.float32(0.5),
        np.int64(-5),
        np.zeros(0, np.float32),
        np.zeros((0, 7)),
        np.zeros((8, 7)),
        np.full((8, 7), np.nan),
        np.zeros((8, 6)),
        np.zeros((2, 3, 4), np.float32),
        np.zeros((10**9, 0), np.float32),
        np.zeros((10**12, 0, 16), np.float32),
        np.ones(16, np.float32),
        np.ones((4, 16), np.float32),
        np.array(["a", "b"]),
        np.array([1 + 2j]),
        np.array([object()], dtype=object),
        np.frombuffer(bytes(65), np.float32, count=16, offset=1),
        np.ones((16, 4), np.float32)[:, ::2],
    ]


POOL = hostile_pool()


def draw(rng: np.random.Generator, valid: list[Any]) -> Any:
    """A hostile value, or (one time in three) one of `valid`."""
    if valid and rng.random() < 1 / 3:
        return valid[int(rng.integers(len(valid)))]
    return POOL[int(rng.integers(len(POOL)))]


def call_safely(f: Callable[..., Any], *args: Any, **kwargs: Any) -> BaseException | None:
    """Calls `f`; returns the AdpError it raised (None when it returned). Anything else
    fails the test, naming the arguments."""
    start = time.monotonic()
    error: BaseException | None = None
    try:
        f(*args, **kwargs)
    except adp.AdpError as e:
        error = e
    except BaseException as e:
        shown = ", ".join([short(a) for a in args] + [f"{k}={short(v)}" for k, v in kwargs.items()])
        raise AssertionError(
            f"{f.__qualname__}({shown}) raised {type(e).__name__}, not an adp.AdpError: {e!s:.300}"
        ) from e
    assert time.monotonic() - start < 10, f"{f.__qualname__} took too long"
    message = str(error) if error is not None else ""
    assert len(message) < 2000, f"{f.__qualname__}: a {len(message)}-character message"
    return error


def short(v: Any) -> str:
    text = repr(v) if not isinstance(v, (list, dict)) or len(repr(v)[:200]) < 200 else "[…]"
    return text[:80]


def gate_state(gate: adp.Gate) -> bytes:
    return gate.__getstate__()


def warm_gate(preset: str) -> adp.Gate:
    gate = adp.Gate(preset, history_limit=5)
    for d in (0.1, 0.3, 0.2, 0.4):
        gate.decide(d)
    return gate


@pytest.mark.parametrize("preset", ["official", "paper"])
def test_gate_methods_refuse_or_fail_safe_and_a_refusal_changes_nothing(preset: str) -> None:
    rng = np.random.default_rng(SEED)
    gate = warm_gate(preset)
    methods: list[tuple[str, Callable[[], tuple[tuple[Any, ...], dict[str, Any]]]]] = [
        ("step", lambda: ((draw(rng, [np.zeros((8, 7))]),), {})),
        (
            "step",
            lambda: (
                (np.zeros((8, 7)),),
                {
                    "start_position": draw(rng, [[0.0, 0.0, 0.0]]),
                    "start_orientation": draw(rng, [None, [0.0, 0.0, 0.0, 1.0]]),
                },
            ),
        ),
        ("observe", lambda: ((draw(rng, [[0.0, 0.1, 0.2]]), draw(rng, [None])), {})),
        ("decide", lambda: ((draw(rng, [0.2, None]),), {})),
        ("set_history_limit", lambda: ((draw(rng, [3]),), {})),
        ("__setstate__", lambda: ((draw(rng, [gate_state(warm_gate(preset))]),), {})),
    ]
    for _ in range(CALLS):
        name, make = methods[int(rng.integers(len(methods)))]
        args, kwargs = make()
        before = gate_state(gate)
        error = call_safely(getattr(gate, name), *args, **kwargs)
        if error is not None:
            assert gate_state(gate) == before, f"{name} raised {error!r} and changed the gate"
        if rng.random() < 0.3:
            gate.close_window()
        # Whatever happened, the gate still works and decides (fail-safe included).
        d = gate.decide(0.1)
        assert d.state in ("full", "pruned")


def test_gate_constructors() -> None:
    rng = np.random.default_rng(SEED + 1)
    keys = adp.Gate.keys()
    for _ in range(CALLS):
        kwargs = {keys[int(rng.integers(len(keys)))]: draw(rng, [])}
        if rng.random() < 0.5:
            kwargs["history_limit"] = draw(rng, [10])
        call_safely(adp.Gate, draw(rng, ["official", "paper"]), **kwargs)
        call_safely(adp.Gate.from_config, draw(rng, [{"preset": "paper"}, {"tau": 4}]))
        call_safely(
            adp.Decision,
            draw(rng, [2]),
            draw(rng, ["full"]),
            draw(rng, ["above"]),
            draw(rng, [0.1, None]),
            draw(rng, [None, {"max": 0.2}]),
            draw(rng, [None, "pruned"]),
            draw(rng, [0, 3]),
        )


def test_selector_entry_points() -> None:
    rng = np.random.default_rng(SEED + 2)
    scores = np.linspace(0.0, 1.0, 16, dtype=np.float32)
    for _ in range(CALLS):
        call_safely(
            adp.select,
            draw(rng, [scores]),
            draw(rng, [0.5]),
            views=draw(rng, [None, 2, [8, 8]]),
            split=draw(rng, [None, "0.4:0.6"]),
            rounding=draw(rng, ["official", "paper"]),
            order=draw(rng, ["position", "score"]),
        )
        call_safely(
            adp.select_batch,
            draw(rng, [scores.reshape(2, 8)]),
            draw(rng, [0.5]),
            batch_mean=draw(rng, [False, True]),
        )
        call_safely(adp.keep_count, draw(rng, [0.5]), draw(rng, [16]), draw(rng, ["paper"]))
        call_safely(
            adp.view_quotas, draw(rng, [8]), draw(rng, [[8, 8]]), draw(rng, [None, [0.4, 0.6]])
        )


def test_scoring_entry_points() -> None:
    rng = np.random.default_rng(SEED + 3)
    text = np.ones((3, 16), np.float32)
    vision = np.ones((5, 16), np.float32)
    w = np.eye(16, dtype=np.float32)
    query = adp.Query.build(text, w, w, heads=4)
    for _ in range(CALLS):
        call_safely(adp.score, draw(rng, [text]), draw(rng, [vision]), draw(rng, [4]))
        call_safely(
            adp.score_hidden,
            draw(rng, [text]),
            draw(rng, [vision]),
            draw(rng, [w]),
            draw(rng, [w]),
            draw(rng, [4]),
            kv_heads=draw(rng, [None, 2]),
            eps=draw(rng, [1e-6]),
        )
        call_safely(
            adp.Query.build,
            draw(rng, [text]),
            draw(rng, [w]),
            draw(rng, [w]),
            draw(rng, [4]),
            norm_weight=draw(rng, [None, np.ones(16, np.float32)]),
        )
        call_safely(query.score, draw(rng, [vision]))


def test_cost_model_entry_points() -> None:
    rng = np.random.default_rng(SEED + 4)
    model = adp.flops_model()
    for _ in range(CALLS):
        broken = dict(model)
        key = list(model)[int(rng.integers(len(model)))]
        broken[key] = draw(rng, [model[key]])
        call_safely(
            adp.flops,
            draw(rng, [0.5]),
            draw(rng, [0.4]),
            model=draw(rng, [None, broken, "openvla-oft-7b"]),
            rounding=draw(rng, ["official"]),
            scoring=draw(rng, ["naive", "cached"]),
        )
        call_safely(adp.flops_model, draw(rng, ["openvla-oft-7b"]))


def test_logger_entry_points(tmp_path: Path) -> None:
    rng = np.random.default_rng(SEED + 5)
    for i in range(CALLS // 5):
        call_safely(
            adp.EpisodeLogger,
            draw(rng, [tmp_path / f"try-{i}.mcap"]),
            gate=draw(rng, [None]),
            metadata=draw(rng, [None, {"task": "x"}]),
            compression=draw(rng, ["lz4", "none"]),
        )
    with adp.EpisodeLogger(tmp_path / "ep.mcap") as log:
        for _ in range(CALLS):
            call_safely(log.chunk, draw(rng, [np.zeros((8, 7))]), time_ns=draw(rng, [None, 5]))
            call_safely(
                log.pose, draw(rng, [[0.0, 0.0, 0.0]]), draw(rng, [None]), step=draw(rng, [None])
            )
            call_safely(log.decision, draw(rng, [adp.Decision(2, "full", "above")]))
            call_safely(log.metadata, draw(rng, [{"k": "v"}]))
    assert log.closed


def test_the_pool_is_hostile_enough() -> None:
    # The generator draws from every kind the property is about.
    kinds = {type(v).__name__ for v in POOL}
    assert {"NoneType", "str", "bytes", "int", "float", "list", "dict", "ndarray"} <= kinds
    assert any(isinstance(v, float) and math.isnan(v) for v in POOL)
