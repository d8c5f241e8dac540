"""Every command's --help example runs as written, from a checkout's root, in the order a newcomer would (in two
chains that share no file)."""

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


# the examples in two chains that share no file (one reads what the one before it wrote), run side by side
CHAINS = {"one log": (["model", "inspect", "compensate", "locate", "run", "report"],
                      ["residual.parquet", "out/events.json", "out/report.html", "out/report/report.html"]),
          "calibration, simulation, fleet": (["excite", "calibrate", "simulate", "batch"],
                                             ["excitation.csv", "calibrated.toml", "fleet/fleet/report.html"])}


@pytest.mark.parametrize("chain", list(CHAINS))
def test_every_example_runs_as_written(tmp_path, monkeypatch, chain):
    (tmp_path / "samples").symlink_to(ROOT / "samples")  # a checkout's root as the examples see it
    monkeypatch.chdir(tmp_path)
    commands, written = CHAINS[chain]
    for command in commands:
        args = example(command)
        result = runner.invoke(app, args)
        assert result.exit_code == 0, (args, result.stdout, result.stderr)
    for name in written:
        assert (tmp_path / name).is_file(), name
    if "simulate" in commands:
        assert any((tmp_path / "sim").iterdir())


def test_the_chains_hold_every_command_once():
    assert sorted(c for commands, _ in CHAINS.values() for c in commands) == sorted(ORDER)


def test_every_option_of_every_command_is_in_the_reference():
    import typer.main

    reference = (ROOT / "docs" / "reference.md").read_text(encoding="utf-8")
    missing = [f"{name} {opt}" for name, cmd in typer.main.get_command(app).commands.items() for p in cmd.params
               for opt in p.opts if opt.startswith("--") and opt != "--help" and opt not in reference]
    assert missing == []
