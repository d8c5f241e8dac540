"""The `collide` command line: parse options, call `pipeline`, print with Rich.

The app and its error edge are in `cli.app`; the commands in `cli.analysis`
(the pipeline's stages) and `cli.tools` (inspect, calibrate, excite,
simulate, model). Importing them registers them on the app. `main` is the
console entry point: usage errors, signals and the machine's own failures
(a full disk, no memory) leave as one line on stderr, never a traceback.
"""

from __future__ import annotations

import signal
import sys
import warnings
from typing import TYPE_CHECKING

from . import analysis, live, tools  # noqa: F401  (registers the commands, in --help order)
from .app import app, err

if TYPE_CHECKING:
    import click

SIGNAL_EXIT = {signal.SIGTERM: 143, signal.SIGHUP: 129}


def _stop(signum, _frame) -> None:
    """A termination signal: this process's temporary outputs go, one line is said, the process ends now.

    (An exception raised here could land in a finalizer and be ignored; ending
    at once, after removing what `ftcollide.base.atomic` staged, cannot.)
    """
    import os

    from ftcollide.base.atomic import remove_active

    remove_active()
    _line(f"stopped by {signal.Signals(signum).name}; nothing was written")
    sys.stderr.flush()
    os._exit(SIGNAL_EXIT.get(signum, 1))


def _line(message: str) -> None:
    err.print(f"error: {message}", markup=False, highlight=False, soft_wrap=True)


def main(argv: list[str] | None = None) -> int:
    """Run ``collide`` with ``argv`` (default: the command line); returns the exit status."""
    import typer

    # Typer may carry its own copy of click: take its exception classes from what it raises
    usage_error: type[click.UsageError] = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")
    for sig in SIGNAL_EXIT:
        signal.signal(sig, _stop)
    warnings.simplefilter("ignore")  # numpy's and scipy's warnings are not the user's business: results say it
    try:
        rc = app(args=argv, prog_name="collide", standalone_mode=False)
    except usage_error as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # `collide` or `collide run` alone: the help
            exc.show()
            return exc.exit_code
        command = exc.ctx.command_path if exc.ctx is not None else "collide"
        _line(f"{exc.format_message()} (see: {command} --help)")
        return 2
    except (typer.Abort, KeyboardInterrupt):
        _line("interrupted; nothing was written")
        return 130
    except MemoryError:
        _line("not enough memory for this job (try smaller logs or fewer kernel threads)")
        return 2
    except OSError as exc:
        from ftcollide.base.atomic import describe

        _line(f"{exc.filename or 'collide'}: {describe(exc)}")
        return 2
    return rc if isinstance(rc, int) else 0


def run() -> None:
    """The console script: `main` with the process's arguments, its status as the exit code."""
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    run()
