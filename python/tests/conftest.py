"""Shared fixtures: where the repository and its shared test data are."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
# The project's shared test data lives beside the repository (``../shared`` of its root).
SHARED = REPO.parent / "shared"
GATE_VECTORS = SHARED / "testdata" / "gate-vectors" / "official.jsonl"


@pytest.fixture(scope="session")
def gate_vectors() -> list[dict[str, Any]]:
    if not GATE_VECTORS.exists():
        pytest.fail(f"gate vectors missing: {GATE_VECTORS} (shared test data beside the repository)")
    with GATE_VECTORS.open() as f:
        return [json.loads(line) for line in f if line.strip()]


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO
