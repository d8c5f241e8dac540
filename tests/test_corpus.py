"""The committed bad-input corpus (tests/data/bad): one clear line, exit 2, nothing written, input untouched.

Read with --strict: rows with a missing value or a repeated time are refused, not dropped.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from conftest import MODEL
from typer.testing import CliRunner

from ftcollide.cli.main import app

BAD = Path(__file__).resolve().parent / "data" / "bad"
EXPECTED = json.loads((BAD / "expected.json").read_text())


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_corpus_file_gets_its_one_line_error(name, tmp_path):
    path = BAD / name
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["compensate", str(path), "-m", str(MODEL), "-o", str(out / "r.parquet"),
                                      "--bias-window", "0.05", "--strict"])
    assert result.exit_code == 2, result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}") and EXPECTED[name] in lines[0], lines
    assert "Traceback" not in result.stderr + result.stdout
    assert not out.exists() or list(out.iterdir()) == []
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before
