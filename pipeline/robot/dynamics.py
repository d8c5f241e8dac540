"""Kane's-method dynamics: joint torques and the wrench the robot puts on its base sensor.

Wang et al. 2025, §3. With generalized speeds ``u_j = q̇_j`` the partial velocities of
body i are ``ω_i^(j) = z_j`` and ``v_ci^(j) = z_j × (c_i − o_j)`` (zero when
joint j does not move body i). Kane's equations ``F_j + F*_j + τ_j = 0``, with
the generalized active force of gravity ``F_j = Σ m_i g · v_ci^(j)`` and the
generalized inertia force ``F*_j = −Σ [m_i a_ci · v_ci^(j) + (I_i α_i + ω_i × I_i ω_i) · ω_i^(j)]``,
give the joint torques.

The base wrench comes from the same equations with six virtual speeds of the
base: its translations (partial velocities ``e_k``, no rotation) and
rotations (``ω = e_k``, ``v_ci = e_k × c_i``). Their generalized forces are
the wrench the robot exerts on the sensor: force ``Σ m_i (g − a_ci)`` and,
about B's origin, ``Σ [c_i × m_i (g − a_ci) − (I_i α_i + ω_i × I_i ω_i)]``,
split into a gravity part (q only) and an inertia part (q, q̇, q̈), then
moved into the sensor frame S.

Everything here is the reference path in plain numpy; `base_wrench` uses the
model-specialised kernels of `ftcollide.robot.kernels` when asked for speed.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .kinematics import LinkMotion, as_batch, link_motion, subtree_matrix
from .model import RobotModel

Frame = Literal["base", "sensor"]


def _body_inertias_in_base(model: RobotModel, motion: LinkMotion) -> np.ndarray:
    """Euler's term ``I α + ω × I ω`` of every body, in B (N, nb, 3)."""
    I_local = np.stack([b.inertia for b in model.bodies])  # (nb, 3, 3)
    R = motion.R
    # Work in each body's frame, where its inertia is constant.
    w = np.einsum("nbji,nbj->nbi", R, motion.omega)
    dw = np.einsum("nbji,nbj->nbi", R, motion.alpha)
    Iw = np.einsum("bij,nbj->nbi", I_local, w)
    euler = np.einsum("bij,nbj->nbi", I_local, dw) + np.cross(w, Iw)
    return np.einsum("nbij,nbj->nbi", R, euler)


def partial_velocities(model: RobotModel, motion: LinkMotion) -> tuple[np.ndarray, np.ndarray]:
    """Partial angular velocities (N, n, nb, 3) and partial COM velocities (N, n, nb, 3), in B."""
    S = subtree_matrix(model)  # (n, nb)
    z = motion.axis  # (N, n, 3)
    prismatic = np.array([j.is_prismatic for j in model.joints])
    lever = motion.com[:, None, :, :] - motion.joint_origin[:, :, None, :]  # (N, n, nb, 3)
    z_b = np.broadcast_to(z[:, :, None, :], lever.shape)
    v = np.where(prismatic[None, :, None, None], z_b, np.cross(z_b, lever))
    w = np.where(prismatic[None, :, None, None], 0.0, z_b)
    mask = S[None, :, :, None]
    return np.where(mask, w, 0.0), np.where(mask, v, 0.0)


def _generalized_forces(model: RobotModel, motion: LinkMotion):
    """Per-body active (gravity) and inertia forces and inertia torques, in B."""
    m = np.array([b.mass for b in model.bodies])  # (nb,)
    g = np.asarray(model.gravity)
    f_active = m[:, None] * g[None, :]  # (nb, 3), the same for every sample
    f_inertia = -m[None, :, None] * motion.acc_com  # (N, nb, 3)
    t_inertia = -_body_inertias_in_base(model, motion)
    return f_active, f_inertia, t_inertia


def kane_joint_torques(
    model: RobotModel,
    q: np.ndarray,
    dq: np.ndarray | None = None,
    ddq: np.ndarray | None = None,
) -> np.ndarray:
    """Joint torques (N·m; N for prismatic joints) that produce the motion, (N, n).

    ``τ_j = −(F_j + F*_j)`` from Kane's equations (Wang et al. 2025, §3, eq. 13–14).
    """
    motion = link_motion(model, q, dq, ddq)
    w_part, v_part = partial_velocities(model, motion)
    f_active, f_inertia, t_inertia = _generalized_forces(model, motion)
    F = np.einsum("njbi,bi->nj", v_part, f_active)
    F_star = np.einsum("njbi,nbi->nj", v_part, f_inertia) + np.einsum("njbi,nbi->nj", w_part, t_inertia)
    return -(F + F_star)


def base_wrench_parts(
    model: RobotModel,
    q: np.ndarray,
    dq: np.ndarray | None = None,
    ddq: np.ndarray | None = None,
    frame: Frame = "sensor",
) -> tuple[np.ndarray, np.ndarray]:
    """The robot-on-sensor wrench split into its gravity and inertia parts, each (N, 6).

    Columns ``fx fy fz mx my mz``. With ``frame="sensor"``, in S with moments
    about S's origin; with ``"base"``, in B about B's origin. The sensor's
    sign convention is not applied here: these are the wrench of
    the data contract (``f = M g`` at rest; docs/reference.md, "Formats"), to be compared with readings
    already multiplied by ``model.sensor.sign``.

    The generalized forces along six virtual base speeds (Wang et al. 2025, §3): for the
    translations, ``Σ_i F_i · e_k``; for the rotations, ``Σ_i (c_i × F_i + T_i) · e_k``.
    """
    n = model.n_joints
    q = as_batch(q, n)
    motion = link_motion(model, q, dq, ddq)
    f_active, f_inertia, t_inertia = _generalized_forces(model, motion)
    c = motion.com
    grav = np.concatenate([np.broadcast_to(f_active.sum(axis=0), (q.shape[0], 3)),
                           np.cross(c, f_active[None]).sum(axis=1)], axis=1)
    iner = np.concatenate([f_inertia.sum(axis=1),
                           (np.cross(c, f_inertia) + t_inertia).sum(axis=1)], axis=1)
    if frame == "sensor":
        grav, iner = to_sensor_frame(model, grav), to_sensor_frame(model, iner)
    return grav, iner


def base_wrench(
    model: RobotModel,
    q: np.ndarray,
    dq: np.ndarray | None = None,
    ddq: np.ndarray | None = None,
    frame: Frame = "sensor",
) -> np.ndarray:
    """The whole robot-on-sensor wrench (gravity + inertia), (N, 6). See `base_wrench_parts`."""
    grav, iner = base_wrench_parts(model, q, dq, ddq, frame)
    return grav + iner


def to_sensor_frame(model: RobotModel, wrench_b: np.ndarray) -> np.ndarray:
    """Move (N, 6) wrenches from B (about B's origin) into S (about S's origin)."""
    T = np.asarray(model.sensor.T_B_S)
    R, p = T[:3, :3], T[:3, 3]
    f = wrench_b[:, :3]
    m = wrench_b[:, 3:] - np.cross(p, f)
    return np.concatenate([f @ R, m @ R], axis=1)


def from_sensor_frame(model: RobotModel, wrench_s: np.ndarray) -> np.ndarray:
    """Move (N, 6) wrenches from S (about S's origin) into B (about B's origin)."""
    T = np.asarray(model.sensor.T_B_S)
    R, p = T[:3, :3], T[:3, 3]
    f = wrench_s[:, :3] @ R.T
    m = wrench_s[:, 3:] @ R.T + np.cross(p, f)
    return np.concatenate([f, m], axis=1)


def centre_of_mass(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """Whole-robot centre of mass in B, (N, 3)."""
    motion = link_motion(model, q)
    m = np.array([b.mass for b in model.bodies])
    return np.einsum("b,nbi->ni", m, motion.com) / m.sum()
