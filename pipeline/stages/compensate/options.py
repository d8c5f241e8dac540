"""How to compensate (`CompensationOptions`), and the model's prediction of the wrench (`predict`)."""

from __future__ import annotations

import numpy as np

from ...robot import kernels
from ...robot.dynamics import base_wrench_parts
from ...robot.model import RobotModel
from ..options import CompensationOptions  # noqa: F401  (declared with every stage's options)


def predict(model: RobotModel, q, dq, ddq, options: CompensationOptions) -> tuple[np.ndarray, np.ndarray]:
    """Gravity and inertia parts of the wrench in S, axis-major (6, N) each, from (n, N) joints.

    The gravity part holds the model's cell term too (`ftcollide.robot.cell`), when it has one.
    """
    # "numpy" (a short log's in a fresh process): the kernel, and numba with it, is not loaded
    use_kernel = options.backend == "numba" or (options.backend == "auto" and kernels.supports(model))
    if use_kernel:
        grav, iner = kernels.base_wrench_joint_major(model, q, dq, ddq, threads=options.threads)
    else:
        T = lambda x: None if x is None else x.T  # noqa: E731
        g, i = base_wrench_parts(model, q.T, T(dq), T(ddq), frame="sensor")
        grav, iner = np.ascontiguousarray(g.T), np.ascontiguousarray(i.T)
    if model.cell is not None:  # what the cell's cables and hoses add: a function of the pose, as gravity is
        grav += model.cell.wrench(q)
    return grav, iner

