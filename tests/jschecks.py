"""The JavaScript checks' folder (tests/js: Foxglove's own MCAP reader, schemas and WebSocket client), its
packages installed from the lock file when one is missing; a test that needs it skips, saying so, without
Node.js and npm."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

JS_CHECK = Path(__file__).resolve().parent / "js"


def js_checks() -> Path:
    """tests/js with every package of its package.json installed (``npm ci`` from the lock file)."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("Node.js and npm are not installed: the checks with Foxglove's own reader and client need them")
    wanted = json.loads((JS_CHECK / "package.json").read_text(encoding="utf-8"))["dependencies"]
    if not all((JS_CHECK / "node_modules" / name / "package.json").is_file() for name in wanted):
        subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--silent"], cwd=JS_CHECK, check=True, timeout=300)
    return JS_CHECK
