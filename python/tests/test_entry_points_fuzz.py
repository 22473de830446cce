"""Every entry point of the wheel against generated hostile values.

For each function and method, a seeded generator starts from a valid call and replaces
one argument (three calls in four) by a value from a pool of hostile values (``None``,
strings, bytes, huge and negative integers, NaN and ±Inf, self-containing and very deep
lists, dicts, arrays of odd dtypes and shapes, objects of no numeric kind), keeping the
others valid, so that each hostile value meets the entry point's own checks rather than
a neighbour's. The properties: a valid call succeeds; a hostile call returns, or raises
an ``adp.AdpError`` (the documented exceptions) with a short message; each entry point
both accepts and refuses a share of the calls; a gate whose call raised is left exactly
as it was (the same state as a twin that never saw the call).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import adp

SEED = 20261215
CALLS = 150  # per entry point
# The share of calls left valid; the others have one argument replaced.
VALID_SHARE = 1 / 4
# Each entry point must accept, and refuse, at least this share of its calls.
MIN_SHARE = 1 / 10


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

# A call: positional arguments and keywords.
Call = tuple[tuple[Any, ...], dict[str, Any]]


@dataclass
class Tally:
    """The calls made to one entry point, and what they gave. Its hostile values come
    from the pool in an order of its own, each once before any comes again."""

    name: str
    order: list[int]
    calls: int = 0
    hostile: int = 0
    accepted: int = 0
    refused: int = 0

    @staticmethod
    def new(name: str, rng: np.random.Generator) -> Tally:
        return Tally(name, [int(i) for i in rng.permutation(len(POOL))])

    def next_hostile(self) -> Any:
        value = POOL[self.order[self.hostile % len(POOL)]]
        self.hostile += 1
        return value

    def check(self) -> None:
        """The entry point met every hostile value, and both accepted and refused a share
        of its calls (one that refused everything, or nothing, fails)."""
        assert self.hostile >= len(POOL), self
        assert self.accepted >= self.calls * MIN_SHARE, self
        assert self.refused >= self.calls * MIN_SHARE, self


def fuzz(
    rng: np.random.Generator, f: Callable[..., Any], valid: list[Call], tally: Tally
) -> tuple[Call, BaseException | None]:
    """One call of `f`: one of `valid` (every fourth call), or one of `valid` with one
    argument, positional or keyword, replaced by the next hostile value. A valid call
    must succeed. Returns the call made and its error."""
    call = valid[int(rng.integers(len(valid)))]
    tally.calls += 1
    if tally.calls % round(1 / VALID_SHARE) == 1:
        error = call_safely(f, *call[0], **call[1])
        assert error is None, f"{f.__qualname__}: a valid call {shown(call)} raised {error!r}"
        tally.accepted += 1
        return call, None
    args, kwargs = list(call[0]), dict(call[1])
    slots: list[int | str] = [*range(len(args)), *kwargs]
    slot = slots[int(rng.integers(len(slots)))]
    if isinstance(slot, int):
        args[slot] = tally.next_hostile()
    else:
        kwargs[slot] = tally.next_hostile()
    call = (tuple(args), kwargs)
    error = call_safely(f, *args, **kwargs)
    if error is None:
        tally.accepted += 1
    else:
        tally.refused += 1
    return call, error


def fuzz_all(
    rng: np.random.Generator, entry_points: list[tuple[Callable[..., Any], list[Call]]]
) -> None:
    """`CALLS` calls of each entry point, interleaved; then each one's tally checked."""
    tallies = [Tally.new(f.__qualname__, rng) for f, _ in entry_points]
    for _ in range(CALLS):
        for (f, valid), tally in zip(entry_points, tallies):
            fuzz(rng, f, valid, tally)
    for tally in tallies:
        tally.check()


def call_safely(f: Callable[..., Any], *args: Any, **kwargs: Any) -> BaseException | None:
    """Calls `f`; returns the AdpError it raised (None when it returned). Anything else
    fails the test, naming the arguments. (A call that hangs is left to the test
    harness's timeout: no verdict here depends on the clock.)"""
    error: BaseException | None = None
    try:
        f(*args, **kwargs)
    except adp.AdpError as e:
        error = e
    except BaseException as e:
        raise AssertionError(
            f"{f.__qualname__}{shown((args, kwargs))} raised {type(e).__name__}, "
            f"not an adp.AdpError: {e!s:.300}"
        ) from e
    message = str(error) if error is not None else ""
    assert len(message) < 2000, f"{f.__qualname__}: a {len(message)}-character message"
    return error


def shown(call: Call) -> str:
    args, kwargs = call
    return (
        "("
        + ", ".join([short(a) for a in args] + [f"{k}={short(v)}" for k, v in kwargs.items()])
        + ")"
    )


def short(v: Any) -> str:
    # Lists and dicts may hold themselves, or nest thousands deep: their length only.
    if isinstance(v, (list, dict)):
        return f"<{type(v).__name__} of {len(v)}>"
    return repr(v)[:80]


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
    # The twin gets only the calls the gate accepted: a refused call must leave the gate
    # as if it had never been made.
    twin = warm_gate(preset)
    chunk = np.linspace(-0.02, 0.02, 56).reshape(8, 7)
    methods: list[tuple[str, list[Call]]] = [
        ("step", [((np.zeros((8, 7)),), {}), ((chunk,), {})]),
        (
            "step from a pose",
            [
                ((chunk,), {"start_position": [0.0, 0.0, 0.0], "start_orientation": None}),
                (
                    (chunk,),
                    {"start_position": [0.1, 0.0, 0.2], "start_orientation": [0.0, 0.0, 0.0, 1.0]},
                ),
            ],
        ),
        ("observe", [(([0.0, 0.1, 0.2], None), {}), (([0.1, 0.1, 0.2], [0.0, 0.0, 0.0, 1.0]), {})]),
        ("decide", [((0.2,), {}), ((None,), {})]),
        ("set_history_limit", [((3,), {}), ((8,), {})]),
        ("__setstate__", [((gate_state(warm_gate(preset)),), {})]),
    ]
    tallies = {label: Tally.new(label, rng) for label, _ in methods}
    for _ in range(CALLS * len(methods)):
        label, valid = methods[int(rng.integers(len(methods)))]
        name = label.split()[0]
        if name in ("step", "decide") and gate.open_poses:
            # A commanded window is refused while an observed one is open (a valid call
            # needs it closed).
            assert gate.close_window() == twin.close_window()
        before = gate_state(gate)
        call, error = fuzz(rng, getattr(gate, name), valid, tallies[label])
        if error is None:
            getattr(twin, name)(*call[0], **call[1])
        else:
            assert gate_state(gate) == before, f"{name} raised {error!r} and changed the gate"
        if rng.random() < 0.3:
            assert gate.close_window() == twin.close_window()
        assert gate_state(gate) == gate_state(twin), f"{name}{shown(call)}"
        # Whatever happened, the gate still decides, as its twin does.
        assert gate.decide(0.1) == twin.decide(0.1)
    for tally in tallies.values():
        tally.check()


def test_gate_constructors() -> None:
    rng = np.random.default_rng(SEED + 1)
    # A valid value (not the presets' own) for every key of the config (SPEC §2–4).
    overrides: dict[str, Any] = {
        "alpha": 0.3,
        "cold_start": 1,
        "distance": "net",
        "frame": "world",
        "history": "paper",
        "hypot_angle": "sum",
        "hypot_position": "sum",
        "initial_state": "pruned",
        "lever_arm": 0.2,
        "middle": "hold",
        "min_step": 0.001,
        "p": 0.3,
        "periodic_off": 2,
        "periodic_on": 2,
        "reset": False,
        "reset_limit": 2,
        "rotation": "axis-angle",
        "rotation_scale": 0.5,
        "rule": "mean",
        "seed": 7,
        "source": "commanded",
        "tau": 4,
        "ties": "paper",
        "translation_scale": 0.05,
    }
    assert sorted(overrides) == adp.Gate.keys()
    gate_calls: list[Call] = [
        ((preset,), {key: value, "history_limit": limit})
        for preset in ("official", "paper")
        for key, value in overrides.items()
        for limit in (None, 10)
    ]
    fuzz_all(
        rng,
        [
            (adp.Gate, gate_calls),
            (adp.Gate.from_config, [(({"preset": "paper"},), {}), (({"tau": 4},), {})]),
            (
                adp.Decision,
                [
                    ((2, "full", "above", 0.1, None, "pruned", 0), {}),
                    ((5, "pruned", "above", 0.3, {"max": 0.2}, "pruned", 3), {}),
                    ((3, "full", "cold_start", None, None, None, 0), {}),
                ],
            ),
        ],
    )


def test_selector_entry_points() -> None:
    rng = np.random.default_rng(SEED + 2)
    scores = np.linspace(0.0, 1.0, 16, dtype=np.float32)
    fuzz_all(
        rng,
        [
            (
                adp.select,
                [
                    (
                        (scores, 0.5),
                        {"views": None, "split": None, "rounding": "official", "order": "position"},
                    ),
                    (
                        (scores, 0.25),
                        {
                            "views": [8, 8],
                            "split": "0.4:0.6",
                            "rounding": "paper",
                            "order": "position",
                        },
                    ),
                    (
                        (scores, 0.5),
                        {"views": 2, "split": [0.4, 0.6], "rounding": "official", "order": "score"},
                    ),
                ],
            ),
            (
                adp.select_batch,
                [
                    ((scores.reshape(2, 8), 0.5), {"batch_mean": False}),
                    ((scores.reshape(4, 4), 0.5), {"batch_mean": True}),
                ],
            ),
            (adp.keep_count, [((0.5, 16, "paper"), {}), ((0.3, 512, "official"), {})]),
            (adp.view_quotas, [((8, [8, 8], None), {}), ((9, [8, 8], [0.4, 0.6]), {})]),
        ],
    )


def test_scoring_entry_points() -> None:
    rng = np.random.default_rng(SEED + 3)
    text = np.ones((3, 16), np.float32)
    vision = np.ones((5, 16), np.float32)
    w = np.eye(16, dtype=np.float32)
    w_kv = np.eye(16, dtype=np.float32)[:8]
    query = adp.Query.build(text, w, w, heads=4)
    fuzz_all(
        rng,
        [
            (adp.score, [((text, vision, 4), {}), ((text, vision[:, :8], 4), {"kv_heads": 2})]),
            (
                adp.score_hidden,
                [
                    ((text, vision, w, w, 4), {"kv_heads": None, "eps": 1e-6}),
                    ((text, vision, w, w_kv, 4), {"kv_heads": 2, "eps": 1e-5}),
                ],
            ),
            (
                adp.Query.build,
                [
                    ((text, w, w, 4), {"norm_weight": None}),
                    ((text, w, w_kv, 4), {"kv_heads": 2, "norm_weight": np.ones(16, np.float32)}),
                ],
            ),
            (query.score, [((vision,), {}), ((vision[:2],), {})]),
        ],
    )


def test_cost_model_entry_points() -> None:
    rng = np.random.default_rng(SEED + 4)
    model = adp.flops_model()
    flops_calls: list[Call] = [
        ((0.5, 0.4), {"model": None, "rounding": "official", "scoring": "naive"}),
        ((0.3, 0.44), {"model": "openvla-oft-7b", "rounding": "paper", "scoring": "cached"}),
        ((0.7, 0.0), {"model": dict(model), "rounding": "official", "scoring": "cached"}),
    ]

    def with_model_key(key: str) -> Callable[[Any], Any]:
        def flops_with_model_key(value: Any) -> Any:
            # The model description itself, with this key's value replaced.
            return adp.flops(0.5, 0.4, model={**model, key: value})

        flops_with_model_key.__qualname__ = f"flops(model={{{key!r}: …}})"
        return flops_with_model_key

    fuzz_all(
        rng,
        [
            (adp.flops, flops_calls),
            (adp.flops_model, [(("openvla-oft-7b",), {})]),
            *[(with_model_key(key), [((model[key],), {})]) for key in model if key != "name"],
        ],
    )


def test_logger_entry_points(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Hostile paths ("official", "x" * 10 000) are relative: they land in tmp_path.
    monkeypatch.chdir(tmp_path)
    rng = np.random.default_rng(SEED + 5)

    def open_and_close(path: Any, **kwargs: Any) -> None:
        adp.EpisodeLogger(path, **kwargs).close()

    logger_calls: list[Call] = [
        (
            (tmp_path / "a.mcap",),
            {"gate": None, "metadata": None, "compression": "lz4", "overwrite": True},
        ),
        (
            (tmp_path / "b.mcap",),
            {
                "gate": adp.Gate(),
                "metadata": {"task": "x"},
                "compression": "none",
                "overwrite": True,
            },
        ),
    ]
    tally = Tally.new("EpisodeLogger", rng)
    for _ in range(CALLS):
        fuzz(rng, open_and_close, logger_calls, tally)
    tally.check()
    with adp.EpisodeLogger(tmp_path / "ep.mcap") as log:
        fuzz_all(
            rng,
            [
                (log.chunk, [((np.zeros((8, 7)),), {"time_ns": None})]),
                (log.pose, [(([0.0, 0.0, 0.0], None), {"step": None})]),
                (log.decision, [((adp.Decision(2, "full", "above"),), {})]),
                (log.metadata, [(({"k": "v"},), {})]),
            ],
        )
    assert log.closed
