"""How to compensate (`CompensationOptions`), and the model's prediction of the wrench (`predict`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...contract import STAGES
from ...errors import OptionError, check_number
from ...robot import kernels
from ...robot.dynamics import base_wrench_parts
from ...robot.model import RobotModel
from ..derivatives import DerivativeOptions


@dataclass(frozen=True)
class CompensationOptions:
    """How to compensate.

    Attributes:
        stages: which of ``bias``, ``gravity``, ``inertia`` to subtract.
        bias: a known sensor offset (6 values in S, contract sign); estimated when None.
        bias_window_s: length of the rest window at the start used to estimate the bias.
        derivatives: the Savitzky–Golay window, order and causality for missing ``dq``/``ddq``
            (a window or order left None is tuned on the log: `ftcollide.stages.tuning`).
        backend: ``"auto"`` (compiled kernel where the model allows), ``"numba"`` or ``"numpy"``.
        threads: threads for the compiled kernel.
    """

    stages: tuple[str, ...] = STAGES
    bias: tuple[float, ...] | None = None
    bias_window_s: float = 0.5
    derivatives: DerivativeOptions = field(default_factory=DerivativeOptions)
    backend: str = "auto"
    threads: int = 1

    def __post_init__(self) -> None:
        unknown = [s for s in self.stages if s not in STAGES]
        if unknown:
            raise OptionError("compensation.stages", f"stages among {', '.join(STAGES)}, got {', '.join(unknown)}")
        if self.bias is not None and len(self.bias) != 6:
            raise OptionError("compensation.bias", "six values fx fy fz mx my mz (N, N·m)")
        for v in self.bias or ():
            check_number("compensation.bias", v, what="N, N·m")
        check_number("compensation.bias_window_s", self.bias_window_s, 0.0, above=True, what="s")
        check_number("compensation.threads", self.threads, 1, 256, integer=True)
        if self.backend not in ("auto", "numba", "numpy"):
            raise OptionError("compensation.backend", f"auto, numba or numpy, got {self.backend!r}")


def predict(model: RobotModel, q, dq, ddq, options: CompensationOptions) -> tuple[np.ndarray, np.ndarray]:
    """Gravity and inertia parts of the wrench in S, axis-major (6, N) each, from (n, N) joints."""
    use_kernel = options.backend == "numba" or (options.backend == "auto" and kernels.supports(model))
    if use_kernel:
        return kernels.base_wrench_joint_major(model, q, dq, ddq, threads=options.threads)
    T = lambda x: None if x is None else x.T  # noqa: E731
    grav, iner = base_wrench_parts(model, q.T, T(dq), T(ddq), frame="sensor")
    return np.ascontiguousarray(grav.T), np.ascontiguousarray(iner.T)

