"""`adp.fleet`: a fleet's episodes audited on a local Ray cluster and on this machine's
threads, row by row equal to `adp-cli replay --report` over the same files, and the
totals per task equal to the CLI's totals table; a damaged and an unreadable file are
rows, not failures."""

from __future__ import annotations

import json
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import adp
import adp.fleet

EPISODES = 200
TASKS = ("pick_cube", "stack_blocks", "open_drawer")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory, episodes: Any) -> Path:
    """200 generated episodes in task folders; one is cut (damaged), one is not a log."""
    pytest.importorskip("mcap.writer")
    root = tmp_path_factory.mktemp("fleet")
    for i in range(EPISODES - 1):
        task = TASKS[i % len(TASKS)]
        folder = root / task
        folder.mkdir(exist_ok=True)
        # Some episodes name their task in the metadata; the others by their folder.
        named = "relabelled" if i % 10 == 0 else None
        episodes.json_log(folder / f"ep_{i:04d}.mcap", seed=i, windows=12 + i % 7, task=named)
    damaged = root / TASKS[0] / "ep_0003.mcap"
    episodes.cut(damaged, damaged, 0.7)
    (root / TASKS[1] / "ep_9999.mcap").write_bytes(b"\x89MCAP0\r\nnot really")
    return root


@pytest.fixture(scope="module")
def cli_rows(
    fleet: Path, adp_cli: Path, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, Any]:
    files = sorted(str(p) for p in fleet.rglob("*.mcap"))
    assert len(files) == EPISODES
    report = tmp_path_factory.mktemp("cli") / "report.jsonl"
    out = subprocess.run(
        [str(adp_cli), "replay", *files, "--report", str(report)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 2, out.stderr  # one file is not a log
    rows = [json.loads(line) for line in report.read_text().splitlines()]
    return {"rows": rows, "stdout": out.stdout}


# Ray's own modules warn of their deprecations; the suite turns warnings into errors.
RAY_WARNINGS = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Any]:
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'adp-py[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        yield ray
    finally:
        ray.shutdown()


def check_rows(result: adp.fleet.FleetAudit, cli_rows: dict[str, Any]) -> None:
    want = sorted(
        ({k: r[k] for k in adp.fleet.EPISODE_COLUMNS} for r in cli_rows["rows"]),
        key=lambda r: r["path"],
    )
    assert len(result.episodes) == len(want) == EPISODES
    for got, expected in zip(result.episodes, want):
        assert got == expected
    (failed,) = result.failed
    assert failed["path"].endswith("ep_9999.mcap")
    assert failed["error"]
    (damaged,) = result.damaged
    assert damaged["path"].endswith("ep_0003.mcap")
    assert damaged["outcome"] == "damaged"
    assert {t["task"] for t in result.tasks} == {*TASKS, "relabelled"}
    assert result.total["episodes"] == EPISODES
    assert result.total["failed"] == 1
    assert result.total["damaged"] == 1
    assert result.total["windows"] == sum(r["windows"] for r in result.episodes)
    # The CLI's totals table, line for line.
    stdout = cli_rows["stdout"]
    totals = stdout[stdout.index("\ntask ") + 1 :]
    assert totals.startswith(result.table())


@RAY_WARNINGS
def test_ray_fleet_equals_the_cli(ray_cluster: Any, fleet: Path, cli_rows: dict[str, Any]) -> None:
    result = adp.fleet.audit(str(fleet))
    check_rows(result, cli_rows)
    pa = pytest.importorskip("pyarrow")
    table = result.to_arrow()
    assert isinstance(table, pa.Table)
    assert table.num_rows == EPISODES
    assert table.column("path").to_pylist() == [r["path"] for r in result.episodes]


def test_local_fleet_equals_the_cli(fleet: Path, cli_rows: dict[str, Any]) -> None:
    check_rows(adp.fleet.audit_files(fleet, jobs=2), cli_rows)


def test_episode_columns_are_the_rows_fields(repo: Path, tmp_path: Path, adp_cli: Path) -> None:
    # The columns come from the Rust row (adp._adp.episode_columns): the fields of
    # `--report`'s objects, in their order, each of the kind it declares.
    path = repo / "examples" / "pick_place.mcap"
    report = tmp_path / "report.jsonl"
    out = subprocess.run(
        [str(adp_cli), "replay", str(path), "--report", str(report)],
        capture_output=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    written = list(json.loads(report.read_text()))
    assert list(adp.fleet.EPISODE_COLUMNS) == written[: len(adp.fleet.EPISODE_COLUMNS)]
    kinds = dict(adp._adp.episode_columns())
    assert list(kinds) == list(adp.fleet.EPISODE_COLUMNS)
    python = {"int": int, "float": float, "str": str}
    for row in (adp.replay(path).report, adp._adp.failed_report("x.mcap", "not a log")):
        for name, kind in kinds.items():
            assert row[name] is None or type(row[name]) is python[kind], (name, row[name])
    assert (kinds["exit_code"], kinds["gamma"], kinds["task"]) == ("int", "float", "str")


def test_totals_are_sums_of_rows(fleet: Path) -> None:
    result = adp.fleet.audit_files(fleet, jobs=2)
    for t in result.tasks:
        rows = [r for r in result.episodes if r["task"] == t["task"]]
        assert t["episodes"] == len(rows)
        assert t["windows"] == sum(r["windows"] for r in rows)
        assert t["pruned"] == sum(r["pruned"] for r in rows)
        assert t["gamma"] == pytest.approx(t["pruned"] / t["windows"])
        cost = adp.flops(0.75, t["gamma"], "openvla-oft-7b")
        assert t["flops_saved"] == pytest.approx(1 - cost["mean_flops"] / cost["base_flops"])


def test_doc_snippets_run(
    fleet: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # docs/fleet.md's Python blocks (but those after `<!-- not run -->`, which need a
    # cluster and a bucket), in a folder whose `fleet/` is the generated fleet.
    pytest.importorskip("pyarrow")
    doc = Path(__file__).resolve().parents[2] / "docs" / "fleet.md"
    blocks = re.findall(r"(<!-- not run -->\s*\n)?```python\n(.*?)```", doc.read_text(), re.S)
    snippets = [code for skip, code in blocks if not skip]
    assert snippets
    (tmp_path / "fleet").symlink_to(fleet)
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "docs"}
    for i, code in enumerate(snippets):
        exec(compile(code, f"fleet.md, snippet {i + 1}", "exec"), namespace)
    out = capsys.readouterr().out
    assert "all tasks" in out
    assert "ep_9999.mcap failed" in out
