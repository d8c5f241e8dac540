"""Every command's --help example runs as written, from a checkout's root, in the order a newcomer would."""

from __future__ import annotations

import shlex

import pytest
from conftest import ROOT
from typer.testing import CliRunner

from ftcollide.cli.main import app

pytestmark = pytest.mark.slow  # simulations, calibrations, subprocesses: `make check` leaves them out

runner = CliRunner()
# locate reads compensate's residual.parquet and report reads run's out/events.json: the order matters
ORDER = ["model", "inspect", "compensate", "locate", "run", "report", "excite", "calibrate", "simulate", "batch"]
LIVE = ["replay", "watch"]  # run together, a replay beside a watch: tests/test_live.py


def examples(command: str, columns: int = 400) -> list[list[str]]:
    """The examples of ``command --help`` as a shell would read them pasted: ``\\`` continues a line."""
    result = runner.invoke(app, [command, "--help"], env={"COLUMNS": str(columns)})
    assert result.exit_code == 0
    lines = [line.strip(" │") for line in result.stdout.splitlines()]
    starts = [i for i, line in enumerate(lines) if line.startswith(f"collide {command}")]
    assert starts, (command, result.stdout)
    out = []
    for i in starts:
        text = lines[i]
        while text.endswith("\\"):
            i += 1
            text = text[:-1] + " " + lines[i]
        out.append(shlex.split(text)[1:])  # without "collide"
    return out


def example(command: str, columns: int = 400) -> list[str]:
    """The one example of ``command --help``."""
    found = examples(command, columns)
    assert len(found) == 1, (command, found)
    return found[0]


@pytest.mark.parametrize("command", ORDER + LIVE)
def test_each_example_pastes_whole_from_an_80_column_terminal(command):
    assert examples(command, 80) == examples(command, 400)  # no line wrapped by the terminal's width


def test_the_examples_cover_every_command():
    import typer.main

    assert sorted(ORDER + LIVE) == sorted(typer.main.get_command(app).commands)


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


def test_every_option_of_every_command_is_in_the_reference():
    import typer.main

    reference = (ROOT / "docs" / "reference.md").read_text(encoding="utf-8")
    missing = [f"{name} {opt}" for name, cmd in typer.main.get_command(app).commands.items() for p in cmd.params
               for opt in p.opts if opt.startswith("--") and opt != "--help" and opt not in reference]
    assert missing == []
