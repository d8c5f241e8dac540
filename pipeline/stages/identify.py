"""Inertial parameters and sensor bias from the robot's own contact-free logs (`collide calibrate`).

The base wrench is linear in each body's ten inertial parameters
``π_i = (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)`` (the
inertia about the body's *origin*, in its frame, which keeps it linear) and
in the constant sensor bias: ``w = Y(q, q̇, q̈) π + b``. Per body, in B, with
``R, o`` its pose, ``a_o`` its origin's acceleration, ``ω, α`` (and
``ω_b, α_b`` in its own frame):

- force ``f = m (g − a_o) − ([α×] + [ω×]²) R h``, with ``h = m c``;
- moment about B's origin ``o × f + (R h) × (g − a_o) − R (I α_b + ω_b × I ω_b)``.

Not every parameter shows in the base wrench (a link's mass along its own
joint axis, say); `identifiable` finds the combinations that do from the
singular values of the stacked regressor, and the fit is regularized toward
the nominal model so the directions the data do not see stay nominal.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg

from ..robot.cell import CellTerm, cell_basis
from ..robot.kinematics import LinkMotion, as_batch, link_motion
from ..robot.model import RobotModel, frozen
from ..robot.spatial import skew
from .options import CalibrationOptions  # noqa: F401  (the stage's own options)

PARAM_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz")
BIAS_NAMES = ("bias_fx", "bias_fy", "bias_fz", "bias_mx", "bias_my", "bias_mz")


def column_scale(A: np.ndarray) -> np.ndarray:
    """Column norms for scaling; columns that are round-off (below 1e-9 of the largest) scale to zero.

    Normalizing a column of pure round-off to unit length would count it as
    identifiable.
    """
    norms = np.linalg.norm(A, axis=0)
    dead = norms <= 1e-9 * norms.max()
    return np.where(dead, np.inf, np.where(norms > 0, norms, 1.0))


def _cross_mat(v: np.ndarray) -> np.ndarray:
    """Batched [v×] for v (N, 3) → (N, 3, 3)."""
    N = v.shape[0]
    M = np.zeros((N, 3, 3))
    M[:, 0, 1], M[:, 0, 2] = -v[:, 2], v[:, 1]
    M[:, 1, 0], M[:, 1, 2] = v[:, 2], -v[:, 0]
    M[:, 2, 0], M[:, 2, 1] = -v[:, 1], v[:, 0]
    return M


def _inertia_map(v: np.ndarray) -> np.ndarray:
    """L(v) with I v = L(v) (Ixx, Ixy, Ixz, Iyy, Iyz, Izz), batched: (N, 3) → (N, 3, 6)."""
    N = v.shape[0]
    L = np.zeros((N, 3, 6))
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    L[:, 0, 0], L[:, 0, 1], L[:, 0, 2] = x, y, z
    L[:, 1, 1], L[:, 1, 3], L[:, 1, 4] = x, y, z
    L[:, 2, 2], L[:, 2, 4], L[:, 2, 5] = x, y, z
    return L


def nominal_parameters(model: RobotModel) -> np.ndarray:
    """π of every body (nb · 10), inertia moved from the centre of mass to the body's origin."""
    out = []
    for b in model.bodies:
        c = np.asarray(b.com)
        I_o = np.asarray(b.inertia) + b.mass * (c @ c * np.eye(3) - np.outer(c, c))
        out += [b.mass, *(b.mass * c), I_o[0, 0], I_o[0, 1], I_o[0, 2], I_o[1, 1], I_o[1, 2], I_o[2, 2]]
    return np.array(out)


def _origin_acceleration(model: RobotModel, motion: LinkMotion) -> np.ndarray:
    """Acceleration of each body's origin in B, from its centre's: a_o = a_c − α × r − ω × (ω × r)."""
    r = motion.com - motion.origin
    return motion.acc_com - np.cross(motion.alpha, r) - np.cross(motion.omega, np.cross(motion.omega, r))


def regressor(model: RobotModel, q, dq=None, ddq=None, frame: str = "sensor", bodies=None) -> np.ndarray:
    """Y with ``w = Y π + b``: (N, 6, nb · 10); rows fx..mz of the robot-on-sensor wrench.

    ``bodies``: only these bodies' ten columns each, in that order (all bodies when None).
    """
    q = as_batch(q, model.n_joints)
    N = q.shape[0]
    motion = link_motion(model, q, dq, ddq)
    a_o = _origin_acceleration(model, motion)
    g = np.asarray(model.gravity)
    chosen = list(range(model.n_joints + 1)) if bodies is None else list(bodies)
    Y = np.zeros((N, 6, len(chosen) * 10))
    for col, i in enumerate(chosen):
        R = motion.R[:, i]
        o = motion.origin[:, i]
        ga = g[None, :] - a_o[:, i]
        W = _cross_mat(motion.omega[:, i])
        A = _cross_mat(motion.alpha[:, i])
        K = -(A + W @ W) @ R  # force per unit h (body frame)
        w_b = np.einsum("nji,nj->ni", R, motion.omega[:, i])
        a_b = np.einsum("nji,nj->ni", R, motion.alpha[:, i])
        Lw = _inertia_map(w_b)
        E = _inertia_map(a_b) + _cross_mat(w_b) @ Lw  # I α_b + ω_b × I ω_b = E · (I params)
        Ox = _cross_mat(o)
        cols = slice(10 * col, 10 * col + 10)
        block = np.zeros((N, 6, 10))
        block[:, :3, 0] = ga
        block[:, :3, 1:4] = K
        block[:, 3:, 0] = np.einsum("nij,nj->ni", Ox, ga)
        # moment of h: o × (K h) + (R h) × (g − a_o) = (Ox K − [ga×] R) h
        block[:, 3:, 1:4] = Ox @ K - _cross_mat(ga) @ R
        block[:, 3:, 4:] = -R @ E
        Y[:, :, cols] = block
    if frame == "sensor":
        T = np.asarray(model.sensor.T_B_S)
        Rs, p = T[:3, :3], T[:3, 3]
        S = np.zeros((6, 6))
        S[:3, :3] = Rs.T
        S[3:, 3:] = Rs.T
        S[3:, :3] = -Rs.T @ skew(p)
        Y = np.einsum("ij,njk->nik", S, Y)
    return Y


def parameter_labels(model: RobotModel) -> list[str]:
    return [f"{b.name}.{p}" for b in model.bodies for p in PARAM_NAMES]


@dataclass
class Identifiability:
    """Which combinations of parameters the base wrench sees."""

    rank: int
    singular_values: np.ndarray
    tolerance: float
    basis: np.ndarray  # (rank, P): rows span the identifiable directions (orthonormal)
    combinations: list[dict[str, float]] = field(default_factory=list)
    unidentifiable: list[str] = field(default_factory=list)


def identifiable(model: RobotModel, q, dq=None, ddq=None, tol: float = 1e-8,
                 with_bias: bool = True) -> Identifiability:
    """The identifiable parameter combinations from an SVD of the stacked, column-scaled regressor.

    ``tol`` is relative to the largest singular value. Each combination lists
    the physical parameters it mixes (weights ≥ 1 % of its largest);
    parameters orthogonal to every identifiable direction are unidentifiable.
    """
    Y = regressor(model, q, dq, ddq).reshape(-1, (model.n_joints + 1) * 10)
    labels = parameter_labels(model)
    if with_bias:
        Y = np.hstack([Y, np.tile(np.eye(6), (Y.shape[0] // 6, 1))])
        labels = labels + list(BIAS_NAMES)
    scale = column_scale(Y)
    _, s, Vt = np.linalg.svd(Y / scale, full_matrices=False)
    rank = int(np.sum(s > tol * s[0]))
    basis = Vt[:rank]
    combos = []
    for v in basis:
        big = np.abs(v) >= 0.01 * np.abs(v).max()
        combos.append({labels[k]: float(v[k]) for k in np.flatnonzero(big)})
    seen = np.linalg.norm(basis, axis=0)
    return Identifiability(rank, s, tol, basis, combos, [labels[k] for k in np.flatnonzero(seen < 1e-6)])


# ---------------------------------------------------------------------------
# estimation
# ---------------------------------------------------------------------------


@dataclass
class Calibration:
    model: RobotModel
    parameters: np.ndarray
    std_errors: np.ndarray
    bias: np.ndarray
    labels: list[str]
    rank: int
    condition_number: float
    samples_used: int
    outliers: int
    rms_before: np.ndarray
    rms_after: np.ndarray
    notes: list[str]
    physical: bool = True
    combinations: list[dict[str, float]] = field(default_factory=list)
    derivatives: dict = field(default_factory=dict)  # the derivative filter the fit used (`Tuning.as_dict`)
    kept: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), repr=False)  # samples not outliers
    recordings: list[str] = field(default_factory=list)  # what the logs say they recorded (their metadata)


def _physical(p10: np.ndarray) -> tuple[bool, str]:
    """Whether a body's parameters load as a model (positive mass, PSD inertia, triangle inequality)."""
    m = p10[0]
    if m <= 0:
        return False, f"mass {m:.4g} kg"
    c = p10[1:4] / m
    I_o = np.array([[p10[4], p10[5], p10[6]], [p10[5], p10[7], p10[8]], [p10[6], p10[8], p10[9]]])
    I_c = I_o - m * (c @ c * np.eye(3) - np.outer(c, c))
    e = np.linalg.eigvalsh(I_c)
    if e[0] < 0.0:
        return False, f"inertia about the centre of mass not positive semi-definite (eigenvalues {e.round(6)})"
    if e[0] + e[1] < e[2]:
        return False, "principal moments violate the triangle inequality"
    return True, ""


def _physical_bodies(p: np.ndarray, n_bodies: int) -> np.ndarray:
    """`_physical`'s verdict on each of the first ``n_bodies`` bodies of ``p``, for all of them at once."""
    P = p[:10 * n_bodies].reshape(n_bodies, 10)
    m = P[:, 0]
    positive = m > 0
    c = P[:, 1:4] / np.where(positive, m, 1.0)[:, None]
    I_o = np.stack([P[:, [4, 5, 6]], P[:, [5, 7, 8]], P[:, [6, 8, 9]]], axis=1)
    cc = c[:, 0] * c[:, 0] + c[:, 1] * c[:, 1] + c[:, 2] * c[:, 2]
    I_c = I_o - m[:, None, None] * (cc[:, None, None] * np.eye(3) - c[:, :, None] * c[:, None, :])
    e = np.linalg.eigvalsh(I_c)
    return positive & ~(e[:, 0] < 0.0) & ~(e[:, 0] + e[:, 1] < e[:, 2])


def model_with_parameters(model: RobotModel, params: np.ndarray) -> RobotModel:
    """A copy of ``model`` whose bodies carry ``params`` (inertia given about each origin)."""
    bodies = []
    for k, b in enumerate(model.bodies):
        p = params[10 * k:10 * k + 10]
        m = float(p[0])
        c = p[1:4] / m if abs(m) > 1e-12 else np.zeros(3)
        I_o = np.array([[p[4], p[5], p[6]], [p[5], p[7], p[8]], [p[6], p[8], p[9]]])
        I_c = I_o - m * (c @ c * np.eye(3) - np.outer(c, c))
        bodies.append(dataclasses.replace(b, mass=m, com=frozen(c), inertia=frozen(0.5 * (I_c + I_c.T))))
    return dataclasses.replace(model, base=bodies[0], links=tuple(bodies[1:]))


MARGIN = 1e-7  # kg·m²: principal moments are pushed this far inside the physical region


def _pseudo_inertia(p10: np.ndarray) -> np.ndarray:
    """The 4x4 pseudo-inertia [[Σ, h], [hᵀ, m]], Σ = ½ tr(I) 1 − I (I about the origin); of bodies' rows
    ``(..., 10)``, ``(..., 4, 4)``.

    A body is physical (positive mass, PSD inertia about its centre of mass,
    triangle inequality) exactly when this matrix is positive semi-definite,
    a convex condition (Wensing, Kim and Slotine, 2017).
    """
    p10 = np.asarray(p10, dtype=float)
    m, h = p10[..., 0], p10[..., 1:4]
    xx, xy, xz, yy, yz, zz = (p10[..., k] for k in range(4, 10))
    half = 0.5 * (xx + yy + zz)
    J = np.empty((*p10.shape[:-1], 4, 4))
    J[..., 0, 0], J[..., 1, 1], J[..., 2, 2] = half - xx, half - yy, half - zz
    J[..., 0, 1] = J[..., 1, 0] = -xy
    J[..., 0, 2] = J[..., 2, 0] = -xz
    J[..., 1, 2] = J[..., 2, 1] = -yz
    J[..., :3, 3] = J[..., 3, :3] = h
    J[..., 3, 3] = m
    return J


def _from_pseudo_inertia(J: np.ndarray) -> np.ndarray:
    """The parameter rows ``(..., 10)`` of pseudo-inertias ``(..., 4, 4)``."""
    S = J[..., :3, :3]
    tr = S[..., 0, 0] + S[..., 1, 1] + S[..., 2, 2]
    return np.stack([J[..., 3, 3], J[..., 0, 3], J[..., 1, 3], J[..., 2, 3], tr - S[..., 0, 0], -S[..., 0, 1],
                     -S[..., 0, 2], tr - S[..., 1, 1], -S[..., 1, 2], tr - S[..., 2, 2]], axis=-1)


def _project_bodies(p: np.ndarray, n_bodies: int) -> np.ndarray:
    """Each body's parameters moved to the nearest physical ones (pseudo-inertia eigenvalues clipped)."""
    out = p.copy()
    e, V = np.linalg.eigh(_pseudo_inertia(p[:10 * n_bodies].reshape(n_bodies, 10)))
    floor = np.maximum(MARGIN, 1e-9 * np.maximum(1.0, e[:, -1]))
    clipped = (V * np.maximum(e, floor[:, None])[:, None, :]) @ np.swapaxes(V, -1, -2)
    out[:10 * n_bodies] = _from_pseudo_inertia(clipped).ravel()
    return out


def _constrained_fit(pi: np.ndarray, A: np.ndarray, scale: np.ndarray, n_bodies: int,
                     iterations: int = 3000) -> np.ndarray:
    """The physical parameters nearest the fit in the data's metric: min ‖A(π − π̂)‖² s.t. every J_k ⪰ 0.

    A convex problem, solved by ADMM. The consensus metric is, per body, a
    multiple of ``⟨p, q⟩ = tr(J(p) J(q))`` (the pseudo-inertia map J is
    linear and injective), under which clipping J's eigenvalues is the exact
    projection onto the physical set; the bias is unconstrained.
    """
    P = pi.size
    nb10 = 10 * n_bodies
    G = np.stack([_pseudo_inertia(e).ravel() for e in np.eye(10)], axis=1)  # vec(J) = G p
    M = G.T @ G
    H = A.T @ A
    D = np.zeros((P, P))
    for k in range(n_bodies):
        sl = slice(10 * k, 10 * k + 10)
        d = float(np.mean(np.diag(H)[sl])) / float(np.mean(np.diag(M)))
        D[sl, sl] = max(d, 1e-12) * M
    if P > nb10:  # the bias: free, a unit weight only keeps the system well posed
        D[nb10:, nb10:] = np.eye(P - nb10) * max(float(np.mean(np.diag(H)[nb10:])), 1e-12) * 1e-6
    rho = 1.0
    chol = np.linalg.cholesky(H + rho * D + 1e-12 * np.eye(P) * np.trace(H) / P)
    Hpi = H @ pi
    z = _project_bodies(pi, n_bodies)
    u = np.zeros(P)
    for _ in range(iterations):
        rhs = Hpi + rho * D @ (z - u)
        x = scipy.linalg.cho_solve((chol, True), rhs)  # (the two triangular solves, not two LU ones)
        z_old = z
        z = x + u
        z[:nb10] = _project_bodies(z, n_bodies)[:nb10]
        u = u + x - z
        if np.max(np.abs(z - z_old)) <= 1e-12 * max(1.0, np.max(np.abs(z))) and \
                np.max(np.abs(x - z)) <= 1e-10 * max(1.0, np.max(np.abs(z))):
            break
    return z


def _make_physical(pi: np.ndarray, null: np.ndarray, n_bodies: int, min_mass: float) -> tuple[np.ndarray, list[int]]:
    """Move the fit along directions the base wrench cannot see until every body is physical.

    Alternating projections between the convex set of physical bodies
    (positive semi-definite pseudo-inertia, with a small margin) and the
    affine set of parameter vectors that predict exactly the fitted wrench
    (``pi + null z``); the returned point is on the affine set, so no
    prediction changes.
    """
    def violations(p):  # judged as the model loader judges
        return [int(k) for k in np.flatnonzero(~_physical_bodies(p, n_bodies))]

    if not violations(pi):
        return pi, []
    if null.shape[1] == 0:
        return pi, violations(pi)
    p = pi.copy()
    to_null = np.linalg.pinv(null)  # (the least-squares solution operator, the same each round: made once)
    for _ in range(500):
        target = _project_bodies(p, n_bodies)
        p = pi + null @ (to_null @ (target - pi))
        if not violations(p):
            break
    return p, violations(p)


def fit(model: RobotModel, data: list[tuple[np.ndarray, ...]], options: CalibrationOptions = CalibrationOptions()
        ) -> Calibration:
    """Fit the inertial parameters, the bias and (``options.cell``) a cell term to contact-free recordings.

    The cell term (`ftcollide.robot.cell`) is fitted with the parameters, not
    after them: by Frisch–Waugh–Lovell, the parameters fitted to the wrench and
    the regressor with their projections on the cell basis removed (per axis)
    are those of the joint least squares fit, and the cell coefficients are then
    the fit of what the parameters leave. A spring the inertial fit had to hold
    alone bends the parameters (and leaves a residual that follows the pose);
    fitted jointly it does neither. Parameter combinations the cell basis also
    spans (the weight of the first links) keep their nominal values, and the
    cell term takes the difference. With ``auto`` the fit without it is kept
    unless the cell term takes ``options.cell_gain`` of some axis's residual.

    Args:
        data: per log, ``(q, dq, ddq, wrench)`` with joints (N, n) and the reading (N, 6)
            already multiplied by the sensor's sign.
    """
    Ys, ws, qs = [], [], []
    for q, dq, ddq, w in data:
        s = slice(None, None, options.stride)
        Ys.append(regressor(model, q[s], dq[s], ddq[s]))
        ws.append(w[s])
        qs.append(q[s])
    Y = np.concatenate(Ys)  # (N, 6, P)
    w = np.concatenate(ws)  # (N, 6)
    rigid = _fit_parameters(model, Y, w, options)
    if options.cell == "off":
        return rigid
    q = np.concatenate(qs)
    joints = tuple(model.coordinates)
    phi = cell_basis(q[:, list(joints)].T, options.cell_degree).T  # (N, terms)
    Q, _ = np.linalg.qr(phi)
    Y_off = Y - np.einsum("nt,tap->nap", Q, np.einsum("nt,nap->tap", Q, Y))
    ones_off = np.ones(Q.shape[0]) - Q @ Q.sum(axis=0)  # the bias's column, its projection removed too
    cal = _fit_parameters(model, Y_off, w - Q @ (Q.T @ w), options, ones_off[:, None, None] * np.eye(6))
    keep = cal.kept
    P = Y.shape[2]
    rest = w - np.einsum("nij,j->ni", Y, cal.parameters[:P]) - (cal.bias if options.with_bias else 0.0)
    coef, *_ = np.linalg.lstsq(phi[keep], rest[keep], rcond=None)  # (terms, 6)
    after = np.sqrt(((rest - phi @ coef) ** 2)[keep].mean(axis=0))
    gain = 1.0 - after / np.maximum(rigid.rms_after, 1e-300)
    axes = ("fx", "fy", "fz", "mx", "my", "mz")
    said = ", ".join(f"{a} {100 * g:.0f} %" for a, g in zip(axes, gain, strict=True))
    if options.cell == "auto" and gain.max() < options.cell_gain:
        rigid.notes.append(f"no cell term: one would take {said} off the residual (kept from "
                           f"{100 * options.cell_gain:.0f} % on some axis)")
        return rigid
    cell = CellTerm(joints, options.cell_degree, frozen(coef.T), {
        "fitted_on_samples": int(keep.sum()), "rms_without": [float(v) for v in rigid.rms_after],
        "rms_with": [float(v) for v in after]})
    cal.model = dataclasses.replace(cal.model, cell=cell)
    cal.rms_before = np.sqrt(((w - np.einsum("nij,j->ni", Y, nominal_parameters(model))
                               - (cal.bias if options.with_bias else 0.0)) ** 2)[keep].mean(axis=0))
    cal.rms_after = after
    cal.notes.append(f"a cell term ({len(axes)} x {phi.shape[1]} coefficients, degree {options.cell_degree} in the "
                     f"joints' cosines and sines) fitted with the parameters: it takes {said} off the residual "
                     "(cables, hoses or a dress pack the rigid model does not hold)")
    return cal


def _fit_parameters(model: RobotModel, Y: np.ndarray, w: np.ndarray, options: CalibrationOptions,
                    bias_columns: np.ndarray | None = None) -> Calibration:
    """Fit the inertial parameters (and bias) to the regressor ``Y`` (N, 6, P) and wrench ``w`` (N, 6).

    Weighted least squares (weights 1/σ per axis, σ re-estimated robustly),
    a weak ridge toward the nominal parameters (relative to each column's
    norm), and rounds of outlier rejection. The identifiable combinations are
    what the data fix; the rest is then chosen, without changing the
    predicted wrench, so that every body is physical (positive mass, inertia
    about its centre of mass positive semi-definite and satisfying the
    triangle inequality). A body that cannot be made physical that way is
    reset to its nominal values, and the notes say so.

    ``bias_columns`` (N, 6, 6): the bias's regressor when it is not the identity (projected, as `fit` does).
    """
    N, _, P = Y.shape
    if options.with_bias:
        ones = np.broadcast_to(np.eye(6), (N, 6, 6)) if bias_columns is None else bias_columns
        Y = np.concatenate([Y, ones], axis=2)
    nb = model.n_joints + 1
    pi0 = np.r_[nominal_parameters(model), np.zeros(6) if options.with_bias else []]
    labels = parameter_labels(model) + (list(BIAS_NAMES) if options.with_bias else [])
    reg = np.full(pi0.size, options.regularization)
    if options.with_bias:
        reg[-6:] = 0.0  # the bias is free
    keep = np.ones(N, dtype=bool)
    sigma = np.ones(6)
    notes: list[str] = []

    def solve(keep, sigma):
        A = (Y[keep] / sigma[None, :, None]).reshape(-1, Y.shape[2])
        b = (w[keep] / sigma).reshape(-1)
        scale = column_scale(A)
        # round-off columns get a unit ridge (they stay nominal); the others one relative to their norm
        D = np.where(np.isfinite(scale), np.sqrt(reg) * np.where(np.isfinite(scale), scale, 1.0), 1.0)
        pi, *_ = np.linalg.lstsq(np.vstack([A, np.diag(D)]), np.r_[b, D * pi0], rcond=None)
        return pi, A, scale

    for _round in range(options.max_rounds):
        pi, A, scale = solve(keep, sigma)
        res = w - np.einsum("nij,j->ni", Y, pi)
        r_keep = res[keep]
        sigma_new = 1.4826 * np.median(np.abs(r_keep - np.median(r_keep, axis=0)), axis=0)
        sigma_new = np.where(sigma_new > 0, sigma_new, r_keep.std(axis=0) + 1e-12)
        norm = np.sqrt(((res / sigma_new) ** 2).sum(axis=1))
        new_keep = norm <= options.outlier_k * np.sqrt(6.0)  # a 6-dof residual of unit σ has norm ≈ √6
        done = (new_keep == keep).all() and np.allclose(sigma_new, sigma, rtol=0.05)
        keep, sigma = new_keep, sigma_new
        if done:
            break
    pi, A, scale = solve(keep, sigma)
    outliers = int((~keep).sum())
    if outliers:
        notes.append(f"{outliers} of {N} samples rejected as outliers (> {options.outlier_k:g} σ)")
    # identifiable part and null space of the (scaled) regressor
    U, sv, Vt = np.linalg.svd(A / scale, full_matrices=False)
    rank = int(np.sum(sv > 1e-8 * sv[0]))
    # directions in π (bias included) that change no prediction; dead columns are free directions too
    finite = np.isfinite(scale)
    null = Vt[rank:].T / np.where(finite, scale, 1.0)[:, None]
    null[~finite] = 0.0
    null = np.hstack([null, np.eye(pi.size)[:, ~finite]])
    body_part = np.zeros_like(pi, dtype=bool)
    body_part[:10 * nb] = True
    min_mass = 1e-4
    phys, left = _make_physical(pi, null, nb, min_mass)
    if left:
        # No physical point predicts exactly the fitted wrench (noise in the identifiable
        # combinations of thin links can put it just outside): fit under the constraint.
        constrained = _constrained_fit(pi, A, scale, nb)
        still = np.flatnonzero(~_physical_bodies(constrained, nb)).tolist()
        names = ", ".join(model.bodies[k].name for k in left)

        def misfit(p):
            return float(np.sqrt(np.mean((((w - np.einsum("nij,j->ni", Y, p)) / sigma) ** 2)[keep])))

        cost = misfit(constrained) / misfit(pi)
        if not still and cost <= 1.2:
            notes.append(f"the unconstrained fit is not physical for {names}: fitted again under the "
                         f"physical-consistency constraint (weighted residual x{cost:.2f})")
            phys, left = constrained, []
        elif not still:
            notes.append(f"the unconstrained fit is not physical for {names}, and the best physical fit found "
                         f"leaves a weighted residual x{cost:.2f} larger: the unconstrained fit is written "
                         "(right for compensation, which is linear in the parameters; not valid for simulation)")
            phys = pi
        else:
            # The regressor is linear, so compensation is right with the unconstrained fit;
            # it is just not a simulation model.
            notes.append(f"no physically consistent parameters fit the data for {names}: written as fitted "
                         "(right for compensation, which is linear in them; not valid for simulation)")
            phys = pi
    elif not np.allclose(phys, pi):
        notes.append("the fit was made physical along directions the base wrench does not see "
                     "(the predicted wrench is unchanged)")
    pi = phys
    H = A.T @ A + np.diag(np.where(np.isfinite(scale), reg * np.where(np.isfinite(scale), scale, 0.0) ** 2, 1.0))
    std = np.sqrt(np.maximum(np.diag(np.linalg.pinv(H)), 0.0))
    before = np.sqrt(((w - np.einsum("nij,j->ni", Y, pi0)) ** 2)[keep].mean(axis=0))
    after = np.sqrt(((w - np.einsum("nij,j->ni", Y, pi)) ** 2)[keep].mean(axis=0))
    bias = pi[-6:] if options.with_bias else np.zeros(6)
    fitted = model_with_parameters(model, pi[:P])
    cal = Calibration(fitted, pi, std, bias, labels, rank, float(sv[0] / sv[rank - 1]), int(keep.sum()), outliers,
                      before, after, notes)
    cal.physical = not left
    cal.kept = keep
    # each identifiable direction as a combination of physical parameters (weights ≥ 5 % of its largest)
    for v in Vt[:rank]:
        weights = np.where(np.isfinite(scale), v * np.where(np.isfinite(scale), scale, 0.0), 0.0)
        top = np.abs(weights).max()
        cal.combinations.append({labels[k]: float(weights[k] / top) for k in np.argsort(-np.abs(weights))
                                 if abs(weights[k]) >= 0.05 * top})
    return cal


MIN_SAMPLES = 100  # a log shorter than this cannot identify anything
FIRST_FILTERS = ((0.1, 5), (0.2, 7))  # (window s, order) tried besides the default one for the first fit
MOUNT_ROUNDS = 4  # inertial fit and mount fit in turn, at most this many times


def calibrate_logs(model: RobotModel, paths, options: CalibrationOptions = CalibrationOptions(),
                   derivatives=None, read=None, fit_mount: bool = False) -> Calibration:
    """Read contact-free logs, estimate their derivatives, and `fit`.

    ``derivatives``: the `DerivativeOptions` for logs without dq/ddq; a window
    or order left None is tuned with the fit: the parameters are fitted with
    the default filter, the filter is tuned on the first log's motion with
    the fitted model (`ftcollide.stages.tuning`; the nominal model's error
    would hide what the filter does), and the parameters fitted again with it.
    The choice is ``Calibration.derivatives``.

    ``read``: how the logs are read (`ftcollide.io.logs.ReadOptions`).

    ``fit_mount``: also fit the sensor origin's translation. The moment
    residual of a sensor whose origin is off by ``d`` is ``Δf × d``; the
    inertial fit and the offset fit are made in turn, the model's mount
    moved each time, until the offset stops changing (0.1 mm).
    """
    from ..io.source import open_input
    from ..io.tables import RECORDING_KEY
    from .derivatives import DEFAULT, DerivativeOptions, savgol_derivatives
    from .tuning import fixed_tuning, motion_stretch, tune_derivatives

    chunks = []
    recordings = []
    for p in paths:
        opened = open_input(p, read)
        opened.refuse_residual()
        said = opened.table.metadata.get(RECORDING_KEY) if opened.table is not None else None
        if said:
            recordings.append(said.decode("utf-8", errors="replace"))
        chunk = opened.read_all(model, read)
        if len(chunk) < MIN_SAMPLES:
            from ..base.errors import InputError

            raise InputError(p, "", f"a contact-free log of at least {MIN_SAMPLES} samples to calibrate on, got "
                             f"{len(chunk)}")
        chunks.append(chunk)

    def samples(filter_options):
        data = []
        for chunk in chunks:
            q = chunk.q
            if chunk.dq is not None and chunk.ddq is not None:
                dq, ddq = chunk.dq, chunk.ddq
            else:
                dq, ddq = savgol_derivatives(chunk.t, q, filter_options, axis=-1)
                if chunk.dq is not None:
                    dq = chunk.dq
            data.append((q.T, dq.T, ddq.T, (chunk.wrench * model.sensor.sign).T))
        return data

    asked = derivatives if derivatives is not None else DerivativeOptions()
    logged = all(c.dq is not None and c.ddq is not None for c in chunks)
    if logged or asked.fixed:
        tuning = fixed_tuning(asked, logged=logged)
        data = samples(tuning.options)
        cal = fit(model, data, options)
    else:
        first = DerivativeOptions(asked.window_s or DEFAULT.window_s, asked.order or DEFAULT.order, asked.causal)
        starts = [first] if asked.window_s or asked.order else [first, *(
            DerivativeOptions(w, o, asked.causal) for w, o in FIRST_FILTERS)]
        # The filter is tuned with a fitted model, and a model fitted with one filter's derivatives has taken
        # up that filter's errors: tuned with it, the same filter wins again. The fit starts from the filter of
        # a few spread ones that leaves the least weighted residual (an arm 2.4x its URDF, moved fast: the
        # default one left 1.77x the moment noise, the longer ones 1.02x).
        fits = [fit(model, samples(f), replace(options, cell="off")) for f in starts]
        cal = min(fits, key=lambda c: float(np.sum((c.rms_after / np.maximum(fits[0].rms_after, 1e-300)) ** 2)))
        _, stretch, _scanned = motion_stretch(iter(chunks[:1]))
        if stretch is not None:
            stretch["wrench"] = stretch["wrench"] * float(model.sensor.sign) - cal.bias[:, None]
        tuning = tune_derivatives(cal.model, stretch, asked)
        data = samples(tuning.options)
        cal = fit(model, data, options)
    note = tuning.note
    cal.derivatives = tuning.as_dict()
    cal.notes.append(note)
    cal.recordings = recordings
    if not fit_mount:
        return cal
    moved = np.zeros(3)
    for _ in range(MOUNT_ROUNDS):
        d, std = _mount_offset(cal, data)
        moved += d
        shifted = np.asarray(cal.model.sensor.T_B_S).copy()
        shifted[:3, 3] += shifted[:3, :3] @ d
        sensor = dataclasses.replace(cal.model.sensor, T_B_S=frozen(shifted), stated=True)
        cal = fit(model.with_sensor(sensor), data, options)
        if np.linalg.norm(d) < 1e-4:
            break
    cal.notes.append("sensor mount fitted: its origin moved by (" + ", ".join(f"{1000 * v:+.1f}" for v in moved)
                     + ") mm in S, last step's standard errors (" + ", ".join(f"{1000 * v:.2f}" for v in std)
                     + ") mm; rotation not fitted")
    cal.derivatives = tuning.as_dict()
    cal.notes.append(note)
    cal.recordings = recordings
    return cal


def _mount_offset(cal: Calibration, data, samples: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """One Gauss–Newton step of the sensor-origin offset (S axes) and its standard errors.

    The residual of the calibrated model is fitted by a change of every
    inertial parameter, of the bias and of the offset together (the offset's
    columns: ``[f]×`` on the moment rows, ``f`` the model's force): the
    inertial parameters alone can take up part of an offset, so fitting the
    offset alone would stop short of it.
    """
    rows_A, rows_y = [], []
    per_log = max(samples // max(len(data), 1), 100)
    for q, dq, ddq, w in data:
        pick = np.unique(np.linspace(0, q.shape[0] - 1, min(per_log, q.shape[0])).astype(int))
        Y = regressor(cal.model, q[pick], dq[pick], ddq[pick])
        pred = np.einsum("nij,j->ni", Y, cal.parameters[:Y.shape[2]]) + cal.bias  # (the last six: the bias)
        if cal.model.cell is not None:
            pred += cal.model.cell.wrench(q[pick].T).T
        J = np.zeros((pick.size, 6, 3))
        J[:, 3:, :] = _cross_mat(pred[:, :3])  # f × d = [f]× d: the moment of a force about an origin moved by −d
        A = np.concatenate([Y, np.broadcast_to(np.eye(6), (pick.size, 6, 6)), J], axis=2)
        rows_A.append(A.reshape(-1, A.shape[2]))
        rows_y.append((w[pick] - pred).reshape(-1))
    A, y = np.concatenate(rows_A), np.concatenate(rows_y)
    scale = np.maximum(np.linalg.norm(A, axis=0), 1e-300)
    x, *_ = np.linalg.lstsq(A / scale, y, rcond=None)
    x /= scale
    d = x[-3:]
    dof = max(y.size - np.linalg.matrix_rank(A / scale), 1)
    sigma2 = float(np.sum((y - A @ x) ** 2)) / dof
    cov = np.linalg.pinv((A / scale).T @ (A / scale))[-3:, -3:] / np.outer(scale[-3:], scale[-3:])
    return d, np.sqrt(np.maximum(np.diag(cov), 0.0) * sigma2)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace('\\', '\\\\').replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (the sensor's mode)
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict, header: str = "") -> str:
    """The project's model file as TOML (its structure only: scalars, lists, tables, arrays of tables)."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    scalars = {k: v for k, v in doc.items() if not isinstance(v, dict | list) or
               (isinstance(v, list) and not (v and isinstance(v[0], dict)))}
    lines += [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    for k, v in doc.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{k}]]"]
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items() if not isinstance(vv, list) or
                          not (vv and isinstance(vv[0], dict))]
                for kk, vv in item.items():
                    if isinstance(vv, list) and vv and isinstance(vv[0], dict):
                        for sub in vv:
                            lines += [f"[[{k}.{kk}]]"] + [f"{a} = {_toml_value(b)}" for a, b in sub.items()]
    return "\n".join(lines) + "\n"


def calibrated_model_text(cal: Calibration, source_model: RobotModel, logs: list[str],
                          holdout: tuple[str, np.ndarray, np.ndarray] | None = None) -> str:
    """The calibrated model as the project's TOML model file, with a header saying what it was fitted on.

    Args:
        holdout: ``(log, rms with the nominal model, rms with the calibrated one)`` when checked.
    """
    from ..robot.modelfile import model_to_dict

    doc = model_to_dict(cal.model)
    doc["name"] = f"{source_model.name} (calibrated)"
    axes = ("fx", "fy", "fz", "mx", "my", "mz")
    doc["fitted"] = {
        "on": list(logs),
        "samples": cal.samples_used,
        "outliers": cal.outliers,
        "identifiable_combinations": cal.rank,
        "condition_number": cal.condition_number,
        "sensor_bias": [float(v) for v in cal.bias],
        "rms_before": [float(v) for v in cal.rms_before],
        "rms_after": [float(v) for v in cal.rms_after],
        "physical": cal.physical,
        "parameters": list(cal.labels),
        "estimates": [float(v) for v in cal.parameters],
        "std_errors": [float(v) for v in cal.std_errors],
        **({"recording": "; ".join(cal.recordings)} if cal.recordings else {}),
    }
    if holdout is not None:
        doc["fitted"] |= {"holdout": holdout[0], "holdout_rms_nominal": [float(v) for v in holdout[1]],
                          "holdout_rms_calibrated": [float(v) for v in holdout[2]]}
    header = (f"Calibrated by `collide calibrate` from {source_model.source or source_model.name}\n"
              f"fitted on: {', '.join(logs)} ({cal.samples_used} samples, {cal.outliers} outliers rejected)\n"
              f"{cal.rank} identifiable parameter combinations, condition number {cal.condition_number:.1f}\n"
              "residual RMS before -> after (" + ", ".join(axes) + "):\n  "
              + " ".join(f"{a:.4g}" for a in cal.rms_before) + "\n  -> " + " ".join(f"{a:.4g}" for a in cal.rms_after)
              + "\nsensor bias estimated: " + " ".join(f"{v:+.4g}" for v in cal.bias)
              + "\nParameters the base wrench cannot see keep their nominal values (or were moved, without"
              "\nchanging any predicted wrench, to make each body physical).")
    if holdout is not None:
        header += (f"\nheld-out {holdout[0]}: " + " ".join(f"{a:.4g}" for a in holdout[1]) + "\n  -> "
                   + " ".join(f"{a:.4g}" for a in holdout[2]))
    header += ("\n[fitted] lists every parameter (inertia about each body's origin) with its estimate and"
               "\nstandard error; parameters the data cannot see show the prior's width.")
    for line in cal.recordings:
        header += f"\nthe log says it recorded: {line}"
    for line in cal.notes:
        header += f"\nnote: {line}"
    return to_toml(doc, header)
