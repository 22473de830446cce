"""The stubs (`adp/_adp.pyi`) state the types the extension returns.

`mypy.stubtest` checks names and signatures against the extension, but not what a
property or a method returns (a Rust function's return type is invisible at run time).
Here every property and method of every class in the stubs, and every function, is called
on real objects, and each result is checked against the stub's annotation
(`typing.get_type_hints` of the stub module, executed as a module): `EpisodeLogger.path`
annotated `str` while it returns a `pathlib.Path` fails here.
"""

from __future__ import annotations

import collections.abc
import importlib.machinery
import importlib.util
import inspect
import types
import typing
from pathlib import Path
from typing import Any, Callable, Union

import numpy as np
import pytest

import adp
import adp._adp


def load_stubs() -> types.ModuleType:
    """`adp/_adp.pyi` as a module (annotations resolved lazily, as a type checker
    reads them)."""
    path = Path(adp.__file__).with_name("_adp.pyi")
    source = "from __future__ import annotations\n" + path.read_text()
    loader = importlib.machinery.SourceFileLoader("adp_stubs", str(path))
    spec = importlib.util.spec_from_loader("adp_stubs", loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    exec(compile(source, str(path), "exec"), module.__dict__)
    return module


STUBS = load_stubs()


def matches(value: Any, hint: Any) -> bool:
    """Whether `value` is of the type `hint` (the subset of typing the stubs use)."""
    if hint is Any or hint is object:
        return True
    if hint is None or hint is type(None):
        return value is None
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is Union or origin is types.UnionType:
        return any(matches(value, a) for a in args)
    if origin is typing.Literal:
        return value in args
    if origin is np.ndarray:
        if not isinstance(value, np.ndarray):
            return False
        dtype = typing.get_args(args[1])[0] if len(args) > 1 else Any
        return dtype is Any or value.dtype == np.dtype(dtype)
    if origin in (list, collections.abc.Sequence):
        return isinstance(value, list) and all(matches(v, args[0]) for v in value)
    if origin is dict or origin is collections.abc.Mapping:
        return isinstance(value, dict) and all(
            matches(k, args[0]) and matches(v, args[1]) for k, v in value.items()
        )
    if origin is tuple:
        if args == ((),) or not args:
            return isinstance(value, tuple) and (not args or value == ())
        if len(args) == 2 and args[1] is Ellipsis:
            return isinstance(value, tuple) and all(matches(v, args[0]) for v in value)
        return (
            isinstance(value, tuple)
            and len(value) == len(args)
            and all(matches(v, a) for v, a in zip(value, args))
        )
    if isinstance(hint, type) and hint.__module__ == STUBS.__name__:
        hint = getattr(adp._adp, hint.__name__)  # a class of the stubs: the real one
    if hint is float:
        return isinstance(value, float)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(hint, type):
        return isinstance(value, hint)
    raise AssertionError(f"the test cannot read the annotation {hint!r}")


def returns(stub: Any) -> Any:
    return typing.get_type_hints(stub, globalns=vars(STUBS))["return"]


def check(where: str, value: Any, stub: Any) -> None:
    hint = returns(stub)
    assert matches(value, hint), (
        f"{where} returned {value!r} ({type(value).__name__}); the stub says {hint}"
    )


@pytest.fixture(scope="module")
def objects(tmp_path_factory: pytest.TempPathFactory, repo: Path) -> dict[str, Any]:
    """One real object of each class in the stubs."""
    gate = adp.Gate("paper")
    for i in range(6):
        gate.step([[0.01 * (i % 3 + 1), 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 8)
    rng = np.random.default_rng(0)
    text = rng.normal(size=(3, 16)).astype(np.float32)
    w = rng.normal(size=(16, 16)).astype(np.float32)
    logger = adp.EpisodeLogger(tmp_path_factory.mktemp("stubs") / "ep.mcap")
    return {
        "Gate": gate,
        "Decision": gate.history[-1],
        "Query": adp.Query.build(text, w, w, 4, norm_weight=np.ones(16, np.float32)),
        "EpisodeLogger": logger,
        "Replay": adp.replay(repo / "examples" / "pick_place.mcap"),
    }


def calls(objects: dict[str, Any], tmp_path: Path) -> dict[str, Callable[[Any], Any]]:
    """How to call each method of the stubs' classes (`Class.method`)."""
    vision = np.random.default_rng(1).normal(size=(5, 16)).astype(np.float32)
    chunk = [[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]] * 8
    return {
        "Decision.to_dict": lambda d: d.to_dict(),
        "Decision.__reduce__": lambda d: d.__reduce__(),
        "Gate.from_config": lambda g: adp.Gate.from_config({"preset": "paper"}),
        "Gate.keys": lambda g: adp.Gate.keys(),
        "Gate.presets": lambda g: adp.Gate.presets(),
        "Gate.set_history_limit": lambda g: g.set_history_limit(100),
        "Gate.history_array": lambda g: g.history_array(),
        "Gate.step": lambda g: g.step(chunk),
        "Gate.observe": lambda g: g.observe([0.0, 0.0, 0.0]),
        "Gate.close_window": lambda g: adp.Gate().close_window(),
        "Gate.decide": lambda g: g.decide(0.01),
        "Gate.reset": lambda g: g.__copy__().reset(),
        "Gate.__copy__": lambda g: g.__copy__(),
        "Gate.__deepcopy__": lambda g: g.__deepcopy__({}),
        "Gate.__getstate__": lambda g: g.__getstate__(),
        "Gate.__setstate__": lambda g: g.__copy__().__setstate__(g.__getstate__()),
        "Gate.__getnewargs__": lambda g: g.__getnewargs__(),
        "EpisodeLogger.chunk": lambda e: e.chunk(chunk),
        "EpisodeLogger.pose": lambda e: e.pose([0.0, 0.0, 0.0]),
        "EpisodeLogger.decision": lambda e: e.decision(objects["Decision"]),
        "EpisodeLogger.metadata": lambda e: e.metadata({"task": "stubs"}),
        "EpisodeLogger.flush": lambda e: e.flush(),
        "EpisodeLogger.__enter__": lambda e: e.__enter__(),
        "EpisodeLogger.__exit__": lambda e: adp.EpisodeLogger(tmp_path / "x.mcap").__exit__(),
        "EpisodeLogger.close": lambda e: adp.EpisodeLogger(tmp_path / "y.mcap").close(),
        "Query.build": lambda q: adp.Query.build(
            vision, np.eye(16, dtype=np.float32), np.eye(16, dtype=np.float32), 4
        ),
        "Query.score": lambda q: q.score(vision),
        "Replay.to_numpy": lambda r: r.to_numpy(),
        "Replay.to_arrow": lambda r: r.to_arrow(),
        "Replay.__len__": lambda r: r.__len__(),
    }


# Methods whose result says nothing a stub could get wrong (comparisons, constructors).
NOT_CALLED = {"__new__", "__eq__", "__ne__"}


def test_every_property_and_method_returns_what_the_stub_says(
    objects: dict[str, Any], tmp_path: Path
) -> None:
    table = calls(objects, tmp_path)
    used = set()
    classes = [n for n, v in vars(STUBS).items() if inspect.isclass(v) and n in adp._adp.__all__]
    assert sorted(classes) == sorted(objects), "a class without an object to test"
    for name in classes:
        cls = getattr(STUBS, name)
        obj = objects[name]
        for attr, member in vars(cls).items():
            where = f"{name}.{attr}"
            if isinstance(member, property):
                check(where, getattr(obj, attr), member.fget)
            elif isinstance(member, (staticmethod, classmethod)) or inspect.isfunction(member):
                if attr in NOT_CALLED:
                    continue
                if attr.startswith("__") and where not in table:
                    continue  # __doc__, __slots__ and the like
                assert where in table, f"{where}: no call for it in this test"
                fn = member.__func__ if isinstance(member, (staticmethod, classmethod)) else member
                used.add(where)
                if where == "Replay.to_arrow" and importlib.util.find_spec("pyarrow") is None:
                    continue  # the stub says Any: nothing to check but that it runs
                check(where, table[where](obj), fn)
    assert used == set(table), f"calls for methods the stubs lack: {set(table) - used}"


def test_every_function_returns_what_the_stub_says(repo: Path, tmp_path: Path) -> None:
    scores = np.random.default_rng(2).normal(size=(2, 8)).astype(np.float32)
    q = np.random.default_rng(3).normal(size=(3, 16)).astype(np.float32)
    path = repo / "examples" / "pick_place.mcap"
    code = adp._adp.cli_main(["adp-cli", "--version"])
    functions: dict[str, Callable[[], Any]] = {
        "score": lambda: adp.score(q, q, 4),
        "score_hidden": lambda: adp.score_hidden(
            q, q, np.eye(16, dtype=np.float32), np.eye(16, dtype=np.float32), 4
        ),
        "select": lambda: adp.select(scores[0], 0.5),
        "select_batch": lambda: adp.select_batch(scores, 0.5),
        "keep_count": lambda: adp.keep_count(0.5, 8),
        "view_quotas": lambda: adp.view_quotas(4, [4, 4]),
        "flops": lambda: adp.flops(0.5, 0.4),
        "flops_model": lambda: adp.flops_model(),
        "replay": lambda: adp.replay(path),
        "cli_main": lambda: code,
        # Process-wide signal handlers: called in the child processes of
        # test_cli_signals.py, not in this one.
        "cli_signals": lambda: None,
        "episode_columns": lambda: adp._adp.episode_columns(),
        "failed_report": lambda: adp._adp.failed_report("x.mcap", "not a log"),
        "task_totals": lambda: adp._adp.task_totals([adp.replay(path).report]),
    }
    stubbed = [n for n, v in vars(STUBS).items() if inspect.isfunction(v) and n in adp._adp.__all__]
    assert sorted(stubbed) == sorted(functions), "a function without a call in this test"
    for name in stubbed:
        check(name, functions[name](), getattr(STUBS, name))


def test_the_checker_catches_drift() -> None:
    # The drift this test exists for, and the cases of the checker it relies on.
    assert not matches(Path("ep.mcap"), str)
    assert matches(Path("ep.mcap"), Path)
    assert not matches(1, float)
    assert not matches(True, int)
    assert matches(None, typing.Optional[int])
    assert matches("full", typing.Literal["full", "pruned"])
    assert not matches("x", typing.Literal["full"])
    assert matches({"a": 0.5, "b": None}, dict[str, typing.Optional[float]])
    assert not matches({"a": "x"}, dict[str, typing.Optional[float]])
    f32 = np.zeros(2, np.float32)
    assert matches(f32, returns(STUBS.score))
    assert not matches(f32.astype(np.float64), returns(STUBS.score))
    assert matches([1, 2], list[int])
    assert not matches((1, 2), list[int])
