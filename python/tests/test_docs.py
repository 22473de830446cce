"""The `python` snippets of docs/python.md run, in order, in one namespace (those after a
`<!-- not run -->` line need OpenVLA-OFT and are skipped)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "python.md"
BLOCK = re.compile(r"(<!-- not run -->\s*\n)?```python\n(.*?)```", re.S)


def snippets() -> list[str]:
    return [code for skip, code in BLOCK.findall(DOC.read_text()) if not skip]


def test_the_doc_has_snippets() -> None:
    assert len(snippets()) >= 8


def test_doc_snippets_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    namespace: dict[str, object] = {"__name__": "docs"}
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        for i, code in enumerate(snippets()):
            exec(compile(code, f"{DOC.name}, snippet {i + 1}", "exec"), namespace)
    finally:
        os.chdir(cwd)
    out = capsys.readouterr().out
    assert "unknown key" in out
    assert "bytes" in out


README = DOC.parents[1] / "README.md"


def test_readme_python_snippets_run(capsys: pytest.CaptureFixture[str]) -> None:
    blocks = [code for _, code in BLOCK.findall(README.read_text())]
    assert blocks, "the README shows Python usage"
    namespace: dict[str, object] = {"__name__": "readme"}
    for i, code in enumerate(blocks):
        exec(compile(code, f"README.md, snippet {i + 1}", "exec"), namespace)
    out = capsys.readouterr().out
    assert "insufficient_history" in out
