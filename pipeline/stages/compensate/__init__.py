"""Staged compensation: what the robot itself puts on the sensor, subtracted stage by stage.

Stages, in order (Wang et al. 2025, §3; docs/reference.md, "Formats"): ``bias``
(the sensor's constant offset, given or estimated over a rest window at the
start), ``gravity`` (from ``q``), ``inertia`` (from ``q``, ``dq``, ``ddq``,
estimated from ``q`` when the log lacks them). The residual is the external
wrench in S. Long logs stream through in pieces, bounded in memory, with the
result of the whole log at once.

Modules, by what they do: ``options`` (`CompensationOptions`, the model's
prediction), ``pieces`` (the log cut with its filter context, each piece's
derivatives and prediction, read-ahead), ``bias`` (the rest window, the sign
check), ``checks`` (the sensor's origin and each axis's scale against the
model), ``results`` (what is yielded and measured), ``stream``
(`CompensationStream`, `compensate_log`). The residual table's format is
`ftcollide.io.residual`.

May import: ``ftcollide.robot``, ``ftcollide.io``, the stages before it and ``ftcollide.base``.
"""

from __future__ import annotations

from .bias import estimate_bias
from .checks import OffsetFit, ScaleFit
from .options import CompensationOptions, predict
from .results import CompensatedPiece, CompensationResult, StageStats, Timings
from .stream import CompensationStream, compensate_log

__all__ = [
    "CompensatedPiece",
    "CompensationOptions",
    "CompensationResult",
    "CompensationStream",
    "OffsetFit",
    "ScaleFit",
    "StageStats",
    "Timings",
    "compensate_log",
    "estimate_bias",
    "predict",
]
