"""Forward kinematics and link motion, batched over N samples (Wang et al. 2025, §2).

Every function takes joint arrays shaped ``(N, n)`` and returns arrays with
the sample axis first; there is no per-sample Python loop (the loop runs
over the n joints). Body indices follow `RobotModel`: 0 is the base, ``k+1``
the child of joint ``k``.

This is the plain-numpy reference path: it follows the paper's recursion
(eq. 18) in each link's own frame, link by link, and is what the fast kernels
of `ftcollide.robot.kernels` are tested against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import RobotModel
from .spatial import axis_angle_matrix


@dataclass(frozen=True)
class LinkMotion:
    """Pose and motion of every body, expressed in the base frame B.

    Shapes: ``R`` (N, nb, 3, 3) body orientation in B; ``origin``, ``com``,
    ``omega`` (rad/s), ``alpha`` (rad/s²), ``acc_com`` (m/s², no gravity)
    (N, nb, 3); ``axis`` (N, n, 3) the unit axis of each joint in B and
    ``joint_origin`` (N, n, 3) a point on it.
    """

    R: np.ndarray
    origin: np.ndarray
    com: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    acc_com: np.ndarray
    axis: np.ndarray
    joint_origin: np.ndarray


def as_batch(x: np.ndarray | None, n: int, N: int | None = None) -> np.ndarray:
    """``x`` as an (N, n) float array (a single sample becomes N = 1); zeros (N, n) when None."""
    if x is None:
        assert N is not None, "the batch size, for an absent array"
        return np.zeros((N, n))
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    if x.shape[1] != n:
        raise ValueError(f"expected {n} joint values per sample, got {x.shape[1]}")
    return x


def _joint_transform(model: RobotModel, k: int, qk: np.ndarray):
    """Rotation (N,3,3) and translation (N,3) of body k+1 in its parent body's frame."""
    j = model.joints[k]
    R0, p0 = j.origin[:3, :3], j.origin[:3, 3]
    N = qk.shape[0]
    if j.is_prismatic:
        R = np.broadcast_to(R0, (N, 3, 3))
        p = p0 + qk[:, None] * (R0 @ j.axis)
    else:
        R = R0 @ axis_angle_matrix(j.axis, qk)
        p = np.broadcast_to(p0, (N, 3))
    return R, p


def forward_kinematics(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of every body in B: rotations (N, nb, 3, 3) and origins (N, nb, 3)."""
    q = as_batch(q, model.n_joints)
    N, nb = q.shape[0], model.n_joints + 1
    R = np.empty((N, nb, 3, 3))
    p = np.empty((N, nb, 3))
    R[:, 0] = np.eye(3)
    p[:, 0] = 0.0
    for k, parent in enumerate(model.parents):
        Rk, pk = _joint_transform(model, k, q[:, k])
        R[:, k + 1] = R[:, parent] @ Rk
        p[:, k + 1] = p[:, parent] + np.einsum("nij,nj->ni", R[:, parent], pk)
    return R, p


def link_motion(
    model: RobotModel,
    q: np.ndarray,
    dq: np.ndarray | None = None,
    ddq: np.ndarray | None = None,
) -> LinkMotion:
    """Angular velocity, angular acceleration and centre-of-mass acceleration of every body.

    Wang et al. 2025, eq. 18, in each body's own frame (``R`` rotates body k+1 into its
    parent, ``p`` is its origin in the parent, ``z`` its joint axis):

    - ``ω_k = Rᵀ ω_p + q̇ z``
    - ``α_k = Rᵀ α_p + (Rᵀ ω_p) × q̇ z + q̈ z``
    - ``a_k = Rᵀ (a_p + α_p × p + ω_p × (ω_p × p))``
    - ``a_ck = a_k + α_k × c_k + ω_k × (ω_k × c_k)``

    A prismatic joint adds ``2 ω_k × ḋ z + d̈ z`` to ``a_k`` and nothing to
    ``ω`` and ``α``. The base is at rest; gravity is left out (it enters the
    dynamics as an active force). Results are returned in B.
    """
    n = model.n_joints
    q = as_batch(q, n)
    N = q.shape[0]
    dq = as_batch(dq, n, N)
    ddq = as_batch(ddq, n, N)
    nb = n + 1
    R = np.empty((N, nb, 3, 3))
    origin = np.empty((N, nb, 3))
    w = np.zeros((N, nb, 3))  # in each body's own frame
    dw = np.zeros((N, nb, 3))
    a = np.zeros((N, nb, 3))
    R[:, 0] = np.eye(3)
    origin[:, 0] = 0.0
    for k, parent in enumerate(model.parents):
        j = model.joints[k]
        Rk, pk = _joint_transform(model, k, q[:, k])
        z = j.axis
        wp = np.einsum("nji,nj->ni", Rk, w[:, parent])  # Rᵀ ω_p
        dwp = np.einsum("nji,nj->ni", Rk, dw[:, parent])
        ap = a[:, parent] + np.cross(dw[:, parent], pk) + np.cross(w[:, parent], np.cross(w[:, parent], pk))
        a_k = np.einsum("nji,nj->ni", Rk, ap)
        if j.is_prismatic:
            w[:, k + 1] = wp
            dw[:, k + 1] = dwp
            a[:, k + 1] = a_k + 2.0 * np.cross(wp, dq[:, k, None] * z) + ddq[:, k, None] * z
        else:
            w[:, k + 1] = wp + dq[:, k, None] * z
            dw[:, k + 1] = dwp + np.cross(wp, dq[:, k, None] * z) + ddq[:, k, None] * z
            a[:, k + 1] = a_k
        R[:, k + 1] = R[:, parent] @ Rk
        origin[:, k + 1] = origin[:, parent] + np.einsum("nij,nj->ni", R[:, parent], pk)

    c_local = np.stack([b.com for b in model.bodies])  # (nb, 3)
    acc_c_local = a + np.cross(dw, c_local) + np.cross(w, np.cross(w, c_local))
    to_base = lambda v: np.einsum("nbij,nbj->nbi", R, v)  # noqa: E731
    axes_local = np.stack([j.axis for j in model.joints]) if n else np.zeros((0, 3))
    return LinkMotion(
        R=R,
        origin=origin,
        com=origin + np.einsum("nbij,bj->nbi", R, c_local),
        omega=to_base(w),
        alpha=to_base(dw),
        acc_com=to_base(acc_c_local),
        axis=np.einsum("nkij,kj->nki", R[:, 1:], axes_local),
        joint_origin=origin[:, 1:],
    )


def subtree_matrix(model: RobotModel) -> np.ndarray:
    """``S[j, i]`` is True when body i is moved by joint j (i in the subtree of j's child)."""
    n = model.n_joints
    S = np.zeros((n, n + 1), dtype=bool)
    for k in range(n):
        S[k, k + 1] = True
        p = model.parents[k]
        while p > 0:  # every joint above moves this body too
            S[p - 1, k + 1] = True
            p = model.parents[p - 1]
    return S


def jacobian(model: RobotModel, q: np.ndarray, body: int = -1, point: np.ndarray | None = None,
             dq: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Geometric Jacobian of a point fixed on ``body``, in B, and the bias acceleration ``J̇ q̇``.

    Rows are the point's linear velocity then the body's angular velocity:
    ``[v; ω] = J q̇`` and ``[a; α] = J q̈ + J̇ q̇``.

    Args:
        q: (N, n) joint positions; body: body index (default the last);
        point: (3,) the point in the body's frame (default its origin);
        dq: (N, n) joint velocities, when ``J̇ q̇`` is wanted.

    Returns:
        ``J`` (N, 6, n), and ``J̇ q̇`` (N, 6) or None without ``dq``.
    """
    n = model.n_joints
    q = as_batch(q, n)
    body = body % (n + 1)
    local = np.zeros(3) if point is None else np.asarray(point, dtype=float)
    motion = link_motion(model, q, dq, None)
    p = motion.origin[:, body] + motion.R[:, body] @ local
    moves = subtree_matrix(model)[:, body].astype(float)  # (n,) joints that move this body
    prismatic = np.array([j.is_prismatic for j in model.joints], dtype=bool)
    lever = np.cross(motion.axis, p[:, None, :] - motion.joint_origin)
    J = np.empty((q.shape[0], 6, n))
    J[:, :3] = np.where(prismatic[None, :, None], motion.axis, lever).transpose(0, 2, 1) * moves
    J[:, 3:] = np.where(prismatic[None, :, None], 0.0, motion.axis).transpose(0, 2, 1) * moves
    if dq is None:
        return J, None
    # with q̈ = 0 the point's acceleration is exactly J̇ q̇ (rigid-body transport from the COM)
    r = p - motion.com[:, body]
    w, dw = motion.omega[:, body], motion.alpha[:, body]
    acc = motion.acc_com[:, body] + np.cross(dw, r) + np.cross(w, np.cross(w, r))
    return J, np.concatenate([acc, dw], axis=1)


def inverse_kinematics(model: RobotModel, position: np.ndarray, rotation: np.ndarray, q0: np.ndarray,
                       body: int = -1, iterations: int = 60, tol: float = 1e-11) -> np.ndarray:
    """Joint positions that put ``body``'s frame at the given poses: damped Newton, all samples at once.

    Args:
        position: (N, 3) target origins in B; rotation: (N, 3, 3) or (3, 3) target orientations;
        q0: (n,) or (N, n) the starting guess (the solution branch is the one nearest it).

    Returns:
        (N, n) joint positions.

    Raises:
        ValueError: when some target is out of reach or singular (names the first such sample).
    """
    from scipy.spatial.transform import Rotation

    position = np.asarray(position, dtype=float)
    N = position.shape[0]
    rotation = np.broadcast_to(rotation, (N, 3, 3))
    q = np.array(np.broadcast_to(q0, (N, model.n_joints)), dtype=float)
    damping = 1e-6
    for _ in range(iterations):
        R, o = forward_kinematics(model, q)
        err = np.concatenate([position - o[:, body],
                              Rotation.from_matrix(rotation @ R[:, body].transpose(0, 2, 1)).as_rotvec()], axis=1)
        size = np.abs(err).max(axis=1)
        if size.max() < tol:
            return q
        J, _ = jacobian(model, q, body)
        JT = J.transpose(0, 2, 1)
        A = JT @ J + damping * np.eye(model.n_joints)
        step = np.linalg.solve(A, (JT @ err[:, :, None]))[:, :, 0]
        # limit each step so a far target cannot throw the solution onto another branch
        scale = np.minimum(1.0, 0.5 / np.maximum(np.abs(step).max(axis=1), 1e-300))
        q += scale[:, None] * step
    bad = int(np.argmax(size))
    raise ValueError(f"inverse kinematics did not converge at sample {bad} (pose error {size[bad]:.2e}): "
                     "the target is out of reach or at a singularity")
