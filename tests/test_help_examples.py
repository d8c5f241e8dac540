"""Every command's --help example runs as written, from a checkout's root, in the order a newcomer would."""

from __future__ import annotations

import re
import shlex

import pytest
from conftest import ROOT
from typer.testing import CliRunner

from cli.main import app

runner = CliRunner()
# locate reads compensate's residual.parquet and report reads run's out/events.json: the order matters
ORDER = ["model", "inspect", "compensate", "locate", "run", "report", "excite", "calibrate", "simulate", "batch"]


def example(command: str) -> list[str]:
    result = runner.invoke(app, [command, "--help"], env={"COLUMNS": "400"})
    assert result.exit_code == 0
    lines = [m.group(1) for m in re.finditer(r"^\W*collide (" + command + r" .*?)\W*$", result.stdout, re.M)]
    assert len(lines) == 1, (command, result.stdout)
    return shlex.split(lines[0])


def test_the_examples_cover_every_command():
    import typer.main

    assert sorted(ORDER) == sorted(typer.main.get_command(app).commands)


@pytest.fixture(scope="module")
def checkout(tmp_path_factory):
    """A folder that looks like a checkout's root to the examples: the samples, nothing written yet."""
    root = tmp_path_factory.mktemp("checkout")
    (root / "samples").symlink_to(ROOT / "samples")
    return root


def test_every_example_runs_as_written(checkout, monkeypatch):
    monkeypatch.chdir(checkout)
    for command in ORDER:
        args = example(command)
        result = runner.invoke(app, args)
        assert result.exit_code == 0, (args, result.stdout, result.stderr)
    for written in ("residual.parquet", "out/events.json", "out/report.html", "out/report/report.html",
                    "excitation.csv", "calibrated.toml", "fleet/fleet/report.html"):
        assert (checkout / written).is_file(), written
    assert any((checkout / "sim").iterdir())
