"""The `collide` command line: parse options, call `pipeline`, print with Rich.

The app and its error edge are in `cli.app`; the commands in `cli.analysis`
(the pipeline's stages) and `cli.tools` (inspect, calibrate, excite,
simulate, model). Importing them registers them on the app.
"""

from __future__ import annotations

import sys

from . import analysis, tools  # noqa: F401  (registers the commands, in --help order)
from .app import app

if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
