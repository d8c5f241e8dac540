"""ftcollide: collision detection and contact localization for robot arms on a base-mounted F/T sensor.

The names a script or a notebook calls (imported when first used, so that
``import ftcollide`` stays light)::

    import ftcollide

    robot = ftcollide.load_model("samples/models/aubo_i5.toml")
    events = ftcollide.locate("samples/logs/demo.parquet", robot)
    events = ftcollide.evaluate(events, "samples/logs/demo_truth.csv", robot)
    events.to_frame()

- models: `load_model`, `RobotModel`;
- the pipeline: `run_pipeline` (every stage, the report folder), `compensate_log` (the residual table),
  `CompensationStream` (compensation piece by piece), `locate` (events, nothing written), `evaluate`
  (against a ground-truth table), `read_truth`;
- options, one frozen object per stage, defaults declared there: `RunOptions` holding `ReadOptions`,
  `CompensationOptions` (with `DerivativeOptions`), `DetectionOptions`, `LocateOptions`, `BaselineOptions`;
- results: `RunResult`, `CompensationResult`, `CompensatedPiece`, `Events` of `Event` records, the
  events.json document `EventsDocument`;
- errors: `CollideError` and its kinds `InputError`, `OptionError`, `ModelError`, `UnknownLinkError`,
  `OutputError`.

Subsystems, each a package that imports only those listed before it: ``base`` (errors, whole-or-nothing
outputs, the data contract's names, the allocator and cache settings); ``robot`` (the model and its mechanics);
``io`` (reading logs, the residual table); ``stages`` (derivatives → compensate → detect → locate, the
streaming driver, the events document, calibration); ``report`` and ``sim``; ``run``, ``batch`` and
``api`` on top. ``tests/test_layering.py`` holds the layering true.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .base.cache import ensure_numba_cache

__version__ = "0.1.0"

ensure_numba_cache()  # before any module compiles: a read-only install must still run

_EXPORTS = {
    "load_model": "robot.load",
    "RobotModel": "robot.model",
    "run_pipeline": "run",
    "RunOptions": "options",
    "RunResult": "run",
    "compensate_log": "stages.compensate",
    "CompensationStream": "stages.compensate",
    "CompensationOptions": "stages.options",
    "CompensationResult": "stages.compensate",
    "CompensatedPiece": "stages.compensate",
    "DerivativeOptions": "stages.options",
    "DetectionOptions": "stages.options",
    "LocateOptions": "stages.options",
    "BaselineOptions": "stages.options",
    "ReadOptions": "io.options",
    "locate": "api",
    "evaluate": "api",
    "read_truth": "report.evaluate",
    "Events": "report.records",
    "Event": "report.records",
    "EventsDocument": "stages.events",
    "CollideError": "base.errors",
    "InputError": "base.errors",
    "OptionError": "base.errors",
    "ModelError": "base.errors",
    "UnknownLinkError": "base.errors",
    "OutputError": "base.atomic",
}

__all__ = [
    "BaselineOptions",
    "CollideError",
    "CompensatedPiece",
    "CompensationOptions",
    "CompensationResult",
    "CompensationStream",
    "DerivativeOptions",
    "DetectionOptions",
    "Event",
    "Events",
    "EventsDocument",
    "InputError",
    "LocateOptions",
    "ModelError",
    "OptionError",
    "OutputError",
    "ReadOptions",
    "RobotModel",
    "RunOptions",
    "RunResult",
    "UnknownLinkError",
    "compensate_log",
    "evaluate",
    "load_model",
    "locate",
    "read_truth",
    "run_pipeline",
]


def __getattr__(name: str) -> Any:
    """A public name, imported from its module the first time it is asked for."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ftcollide' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # asked once: the next lookup finds it without this function
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])


if TYPE_CHECKING:  # the names, for type checkers and editors
    from .api import evaluate, locate
    from .base.atomic import OutputError
    from .base.errors import CollideError, InputError, ModelError, OptionError, UnknownLinkError
    from .io.logs import ReadOptions
    from .report.evaluate import read_truth
    from .report.records import Event, Events
    from .robot.load import load_model
    from .robot.model import RobotModel
    from .run import RunOptions, RunResult, run_pipeline
    from .stages.baseline import BaselineOptions
    from .stages.compensate import (
        CompensatedPiece,
        CompensationOptions,
        CompensationResult,
        CompensationStream,
        compensate_log,
    )
    from .stages.derivatives import DerivativeOptions
    from .stages.detect import DetectionOptions
    from .stages.events import EventsDocument
    from .stages.locate import LocateOptions
