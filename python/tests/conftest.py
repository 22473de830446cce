"""Shared fixtures: where the repository and its shared test data are."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
# Third-party test data lives beside the repository (``../shared`` of its root); a test
# that needs it asks for it with ``shared_data`` and is skipped where it is absent.
SHARED = REPO.parent / "shared"
# The project's own golden data is in the repository.
GATE_VECTORS = REPO / "crates" / "adp-core" / "tests" / "data" / "gate-vectors" / "official.jsonl"


def shared_data(*parts: str) -> Path:
    """The path of third-party test data under ``../shared``; skips the calling test, with
    a one-line message naming what is missing, when it is not there."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"third-party test data missing: {path} (../shared beside the repository)")
    return path


@pytest.fixture(scope="session")
def gate_vectors() -> list[dict[str, Any]]:
    with GATE_VECTORS.open() as f:
        return [json.loads(line) for line in f if line.strip()]


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def adp_cli() -> Path:
    """The `adp-cli` binary of this checkout, built with cargo when needed: the one
    `cargo test --workspace` builds (the test command has built it already; `-p adp-cli`
    would resolve the dependencies' features for that package alone and build many of
    them again)."""
    if shutil.which("cargo") is None:
        pytest.skip("cargo is needed to build adp-cli")
    out = subprocess.run(
        ["cargo", "test", "--quiet", "--workspace", "--no-run", "--message-format=json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    for line in out.stdout.splitlines():
        msg = json.loads(line)
        exe = msg.get("executable") if msg.get("reason") == "compiler-artifact" else None
        if exe and msg["target"]["kind"] == ["bin"] and Path(exe).name == "adp-cli":
            return Path(exe)
    pytest.fail("cargo built no adp-cli executable")


@pytest.fixture(scope="session")
def episodes() -> Any:
    """The test episodes' generators (``episodes.py`` beside this file; the tests import
    the installed package only, so helpers are loaded by path)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "adp_test_episodes", Path(__file__).with_name("episodes.py")
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
