"""The `collide` Typer app, its consoles, and the one place user errors become a line on stderr.

Every error a user can cause arrives here as a `CollideError` and leaves as
one line on stderr with exit status 2; nothing else is caught.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from typer.core import TyperGroup

from ftcollide import __version__
from ftcollide.base.errors import CollideError
from ftcollide.base.memory import retain_freed_memory

from .options import expand_short_range, for_command_line

if TYPE_CHECKING:
    from ftcollide.robot.model import RobotModel


def _plain_help_labels() -> None:
    """Help without Typer's ``<bool>`` beside flags and ``{LOG}`` in the usage line: ``--json`` and ``LOG``.

    Typer draws both from methods of its parameter classes; where a Typer
    release lacks them there is nothing to change and its own labels stay.
    """
    from typer import core

    option_type = getattr(core.TyperOption, "display_type_rich", None)
    if option_type is not None:
        def display_type_rich(self, ctx):
            return None if self.is_flag or self.count else option_type(self, ctx)

        core.TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]
    if hasattr(core.TyperArgument, "_usage_display_name"):
        def usage_name(self) -> str:
            name = self.display_name_raw.upper()
            name = name if self.required else f"[{name}]"
            return name + ("..." if self.nargs != 1 else "")

        core.TyperArgument._usage_display_name = usage_name  # type: ignore[method-assign]


class _Commands(TyperGroup):
    """The app's commands, each handed its arguments with ``--sensor-range F M`` written out in full."""

    def resolve_command(self, ctx, args):
        return super().resolve_command(ctx, expand_short_range(args))


_plain_help_labels()
app = typer.Typer(
    cls=_Commands,
    name="collide",
    help="Collision detection and contact localization for robot arms on a base-mounted "
    "six-axis force/torque sensor.\n\nExample: collide run samples/logs/demo.parquet "
    "-m samples/models/aubo_i5.toml -o out",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# Piped output is read by programs and people alike: give tables room instead of
# Rich's 80-column default, so nothing is truncated.
out = Console(width=None if sys.stdout.isatty() else 160)
err = Console(stderr=True)


def fail(exc: CollideError) -> None:
    """The error as one line on stderr (options named by their flags), and exit status 2."""
    err.print(f"error: {for_command_line(str(exc))}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(2)


def warn(message: str) -> None:
    """One line on stderr, never styled: warnings are read by people and scripts alike."""
    err.print(f"warning: {for_command_line(message)}", markup=False, highlight=False, soft_wrap=True)


def note(message: str) -> None:
    """One line on stderr saying how an input was read (columns by alias, lines skipped)."""
    err.print(f"note: {for_command_line(message)}", markup=False, highlight=False, soft_wrap=True)


_pending: list[str] = []


def warn_later(message: str) -> None:
    """A warning printed once the command's work has succeeded (a failing command prints its error alone)."""
    _pending.append(message)


def robot_from_options(model: Path, sensor_pose=None, sensor_mount=None, sensor_sign=None,
                       sensor_range=None) -> RobotModel:
    """The model with the sensor options applied; says so on stderr when nothing states the sensor mount."""
    from ftcollide.robot.load import load_model

    robot = load_model(model, sensor_pose=sensor_pose, sensor_mount=sensor_mount, sensor_sign=sensor_sign,
                       sensor_range=sensor_range)
    mount = robot.mount_warning()
    if mount:
        warn_later(mount)
    return robot


@contextmanager
def user_errors():
    try:
        yield
    except CollideError as exc:
        _pending.clear()
        fail(exc)
    except OSError as exc:  # the machine's answer (a full disk, no permission) on a path the library did not name
        from ftcollide.base.atomic import OutputError, describe

        _pending.clear()
        fail(OutputError(exc.filename or "collide", describe(exc)))
    while _pending:
        warn(_pending.pop(0))


@contextmanager
def progress_bar(label: str, enabled: bool):
    """A Rich progress bar on a terminal; nothing when piped."""
    if not (enabled and err.is_terminal):
        yield lambda done, total, stage=None: None
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:,.0f} samples"),
                  TimeRemainingColumn(), console=err, transient=True) as bar:
        task = bar.add_task(label, total=None)

        def update(done: int, total: int | None, stage: str | None = None) -> None:
            if stage:
                bar.update(task, completed=done, total=total, description=stage)
            else:
                bar.update(task, completed=done, total=total)

        yield update


@contextmanager
def log_progress():
    """A Rich progress bar over logs on a terminal; nothing when piped."""
    if not err.is_terminal:
        yield lambda done, total, name: None
        return
    with Progress(TextColumn("logs"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TextColumn("{task.description}"), TimeRemainingColumn(), console=err, transient=True) as bar:
        task = bar.add_task("", total=None)

        def update(done: int, total: int, name: str) -> None:
            bar.update(task, completed=done, total=total, description=name)

        yield update


def version_callback(value: bool) -> None:
    if value:
        out.print(f"collide {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[bool, typer.Option("--version", callback=version_callback, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """collide: force compensation and collision localization from a base F/T sensor."""
    retain_freed_memory()  # chunk buffers are reused, not faulted in afresh for every chunk
