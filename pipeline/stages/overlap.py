"""Contacts that overlap in time: one detected event cut into the physical contacts it holds, by their lines
of action.

A contact at a point ``p`` of a link pushing along ``u`` adds ``a(t)·[u; p × u]`` to the residual: a fixed
wrench of zero pitch (a pure force, its line of action through ``p``) in the link's frame, scaled by a
magnitude ``a(t) ≥ 0`` that may ramp, vary and ring. An event of ``k`` contacts is a sum of ``k`` such terms,
so separation is a question of rank and of lines, not of steps in magnitude:

1. **One contact?** Every wrench of one contact passes through its point, whatever its direction or
   magnitude do (a push pressing harder, turning, a weight swaying on its string): the event is one contact
   when a point fixed in some body (`point_fit`) explains it to the noise. Such an event is never cut.
2. **Its lines.** In short windows (`OverlapOptions.window_s`) the residual's rank is 1 where one contact is
   alone (a pure force: its line) and 2 where two change their ratio (a second contact rising, easing, a
   hand's push varying); a 2-D span of wrenches holds exactly two zero-pitch wrenches, the two contacts'
   lines (`two_lines`, a quadratic). A steady sum of two is rank 1 but not pure, and gives no line.
   The windows' lines, clustered, are the candidate contacts.
3. **The contacts.** Each candidate line is put in the body whose motion it follows (a link moving slowly
   carries its contacts' lines along), and the event's wrench is split sample by sample onto the lines with
   non-negative magnitudes (NNLS: a push pushes). The choices that fit best are refined with each line kept
   pure (a point and a direction in its body, `refine_lines`): the sum of two contacts spans wrenches of every
   pitch, and only its pure pair is the contacts' lines. The fewest lines (two or three) that explain the event
   to the noise are its contacts; each is then located on a stretch where it was alone, or from the event's
   wrench less the others' share.

An event that is not one contact and that no two or three lines explain says so (`Split.reason`) and is
located whole. The residual is whitened by the noise σ (force and moment axes each by their mean) so that
all six axes count alike.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .options import OverlapOptions

MAX_CONTACTS = 3
MAX_REACH_M = 3.0  # a contact's line of action passes within this of B's origin (no arm reaches farther)
CANDIDATES = 5  # the lines seen in most windows tried as contacts, in twos and threes
REFINED = 5  # of the choices of two (three) lines, the ones that fit best as seen are refined
PRIOR = 1.0 / np.array([0.01, 0.01, 0.02, 0.02])  # three lines are held near where the windows saw them (a
# point within about 1 cm, a direction within 0.02 rad: one noise σ of cost): three pure lines in a span of
# three are a family, which only where each was seen apart (alone, or with one other) pins
REFINE_EVALS = 100  # evaluations of the residual a choice's lines are refined with, at most
FIT_SAMPLES = 400  # the choice is fitted on about this many of the event's strong samples (all, at the end)
ALONE_SHARE = 0.25  # a contact is alone where the others hold less than this share of the on-level, ...
ALONE_MIN = 80  # ... and located there when such a stretch has this many samples
ALONE_PEAK = 0.6  # ... and reaches this share of the contact's peak force (else: from its share, unmixed)
SPAN_SHARE = 0.1  # a contact's span: where its share holds the on-level and this share of its peak (what
# the others' shares leak into it stays below)
NEAR_BEST = 1.03  # explanations that fit within this factor of the best one are told apart by their cost


@dataclass
class Part:
    """One physical contact of an event: its own span ``[start, end]`` (samples of the event), the samples
    ``[lo, hi]`` it is located on and its wrench there (``own``, (6, hi − lo + 1), in S), how (``source``:
    ``alone``, on a stretch where no other contact held, as recorded; else ``unmixed``: the event's wrench
    less the other contacts' share), the body its line moves with, and the other parts it overlapped
    (indices into `Split.parts`)."""

    start: int
    end: int
    lo: int
    hi: int
    own: np.ndarray
    source: str
    body: int  # the body whose motion its line follows (-1: none found; the line fixed in B)
    others: list[int] = field(default_factory=list)


@dataclass
class Split:
    """The contacts an event holds (two or more), or none (``parts`` empty: one contact, or not separable,
    with ``reason`` then); ``fit``: how closely the chosen explanation meets the wrench (rms, in noise σ)."""

    parts: list[Part]
    reason: str | None = None
    fit: float | None = None


class Frames:
    """The event's wrench in B, whitened, and each body's wrench transform over its samples.

    ``lines`` are kept in a body's frame as Plücker wrenches ``[u; p × u]`` (physical), seen in B at sample
    ``t`` as ``X(t) ℓ`` (`X` the body's wrench transform): linear in ``ℓ``."""

    def __init__(self, w_s: np.ndarray, T_B_S: np.ndarray, R: np.ndarray, o: np.ndarray, sigma: np.ndarray) -> None:
        RS, pS = T_B_S[:3, :3], T_B_S[:3, 3]
        f = RS @ w_s[:3]
        m = RS @ w_s[3:] + np.cross(pS, f.T).T
        self.T_B_S = T_B_S
        self.sf = float(np.sqrt(np.mean(np.asarray(sigma[:3], dtype=float) ** 2)))
        self.sm = float(np.sqrt(np.mean(np.asarray(sigma[3:], dtype=float) ** 2)))
        self.white = np.r_[np.full(3, 1.0 / self.sf), np.full(3, 1.0 / self.sm)]
        self.F, self.M = f.T, m.T  # (n, 3) in B
        self.Z = np.vstack([f, m]) * self.white[:, None]  # (6, n) whitened
        self.R, self.o = R, o  # (n, bodies, 3, 3), (n, bodies, 3)
        self._transforms: dict[int, np.ndarray] = {}

    @property
    def n(self) -> int:
        return self.Z.shape[1]

    def transform(self, body: int) -> np.ndarray:
        """(n, 6, 6): a body-frame wrench to B, whitened (the identity, whitened, for body −1); made once."""
        known = self._transforms.get(body)
        if known is not None:
            return known
        n = self.n
        if body < 0:
            X = np.broadcast_to(np.diag(self.white), (n, 6, 6))
        else:
            R, o = self.R[:, body], self.o[:, body]
            X = np.zeros((n, 6, 6))
            X[:, :3, :3] = R
            X[:, 3:, 3:] = R
            X[:, 3:, :3] = np.einsum("nij,njk->nik", _skew(o), R)
            X = X * self.white[None, :, None]
        self._transforms[body] = X
        return X

    def to_body(self, line_b: np.ndarray, tau: int, body: int) -> np.ndarray:
        """A whitened line in B, seen at sample ``tau``, as the Plücker wrench (6,) it is in ``body``'s frame."""
        physical = line_b / self.white
        if body < 0:
            return physical
        X = self.transform(body)[tau] / self.white[:, None]  # (6, 6) physical
        return np.linalg.solve(X, physical)


def _skew(p: np.ndarray) -> np.ndarray:
    """(n, 3) → (n, 3, 3): the cross-product matrices."""
    S = np.zeros((p.shape[0], 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = p[:, 2], -p[:, 1], p[:, 0]
    return S


def pitch(w: np.ndarray) -> float:
    """How far a whitened wrench is from a pure force: ``|f·m| / (|f| |m|)`` (0 on a line of action)."""
    return float(abs(w[:3] @ w[3:]) / max(float(np.linalg.norm(w[:3]) * np.linalg.norm(w[3:])), 1e-30))


def pure(line: np.ndarray) -> np.ndarray:
    """A Plücker wrench ``[u; m]`` (physical) with its moment's part along ``u`` taken off: a line of action."""
    u, m = line[:3], line[3:]
    return np.r_[u, m - (u @ m) / max(float(u @ u), 1e-30) * u]


def two_lines(span: np.ndarray) -> list[np.ndarray]:
    """The two zero-pitch wrenches (whitened, unit) of a 2-D span (6, 2, orthonormal), or none when the span
    holds no real one: ``(α u₁ + β u₂)_f · (α u₁ + β u₂)_m = 0`` is a quadratic in ``α / β``."""
    u1, u2 = span[:, 0], span[:, 1]
    a = u1[:3] @ u1[3:]
    b = u1[:3] @ u2[3:] + u2[:3] @ u1[3:]
    c = u2[:3] @ u2[3:]
    disc = b * b - 4 * a * c
    if disc < 0:
        return []
    if abs(a) <= 1e-12 * max(abs(b), abs(c), 1e-300):
        ratios = [(1.0, 0.0)] + ([(-c / b, 1.0)] if abs(b) > 1e-300 else [])
    else:
        root = float(np.sqrt(disc))
        ratios = [((-b + root) / (2 * a), 1.0), ((-b - root) / (2 * a), 1.0)]
    lines = [al * u1 + be * u2 for al, be in ratios]
    return [w / np.linalg.norm(w) for w in lines]


def point_residual(F: np.ndarray, M: np.ndarray, P: np.ndarray, sf: float, sm: float) -> np.ndarray:
    """Whitened residual (n, 6) of each sample's wrench from the wrenches through ``P`` (n, 3): the force that
    best explains it, with its moment about B's origin ``P × f``, taken off.

    The force is the least-squares one of ``[f/sf, (P × f)/sm] ≈ [F/sf, M/sm]``, whose normal matrix
    ``a 1 − b P Pᵀ`` (``a = 1/sf² + |P|²/sm²``, ``b = 1/sm²``) inverts in closed form (Sherman–Morrison):
    ``f = (r + b sf² (P·r) P) / a`` with ``r = F/sf² − (P × M)/sm²``.
    """
    a = 1.0 / sf**2 + np.einsum("ni,ni->n", P, P) / sm**2
    r = F / sf**2 - np.cross(P, M) / sm**2
    f = (r + (sf**2 / sm**2) * np.einsum("ni,ni->n", P, r)[:, None] * P) / a[:, None]
    return np.concatenate([(F - f) / sf, (M - np.cross(P, f)) / sm], axis=1)


def point_fit(frames: Frames, body: int, strong: np.ndarray) -> tuple[float, np.ndarray]:
    """How well one contact at a point fixed in ``body`` (any direction, any magnitude) explains the strong
    samples: the rms residual per axis in σ, and the point (in the body's frame)."""
    from scipy.optimize import least_squares

    F, M = frames.F[strong], frames.M[strong]
    if body < 0:
        R, o = np.broadcast_to(np.eye(3), (F.shape[0], 3, 3)), np.zeros((F.shape[0], 3))
    else:
        R, o = frames.R[strong, body], frames.o[strong, body]
    P0 = np.linalg.lstsq(-_skew(F).reshape(-1, 3), M.reshape(-1), rcond=None)[0]  # m = P × f = −f × P
    p0 = R[0].T @ (P0 - o[0])

    def residual(p):
        return point_residual(F, M, np.einsum("nij,j->ni", R, p) + o, frames.sf, frames.sm).ravel()

    sol = least_squares(residual, p0, method="lm", max_nfev=60)
    r = sol.fun.reshape(-1, 6)
    return float(np.sqrt(np.mean(np.sum(r * r, axis=1)) / 3.0)), sol.x


def window_lines(Z: np.ndarray, strong: np.ndarray, win: int, options: OverlapOptions,
                 white: np.ndarray) -> list[tuple[int, np.ndarray, bool]]:
    """Candidate lines (whitened, unit, in B) from windows of ``win`` samples, with the sample they were seen
    at and whether alone: rank 1 and pure (one contact alone), or rank 2 with a second direction strong enough
    (two lines)."""
    out = []
    for start in range(0, max(Z.shape[1] - win, 1), max(win // 2, 1)):
        sel = np.flatnonzero(strong[start:start + win]) + start
        if sel.size < win // 2:
            continue
        U, s, _ = np.linalg.svd(Z[:, sel], full_matrices=False)
        sn = s / np.sqrt(sel.size)  # pure noise: about 1
        rank = int(np.sum(sn > np.maximum(options.rank_k, options.rank_rel * sn[0])))
        centre = int(sel[sel.size // 2])
        if rank == 1 and pitch(U[:, 0]) <= options.pure_tol:
            found = [U[:, 0]]
        elif rank == 2 and sn[1] >= options.second_k:
            found = two_lines(U[:, :2])
        else:
            continue
        out += [(centre, w, rank == 1) for w in found if _reach(w, white) <= MAX_REACH_M]  # (a moment: no line)
    return out


def _reach(w: np.ndarray, white: np.ndarray) -> float:
    """How far from B's origin a whitened wrench's line of action passes (m; infinite with no force)."""
    f, m = w[:3] / white[:3], w[3:] / white[3:]
    ff = float(f @ f)
    return float(np.linalg.norm(np.cross(f, m)) / ff) if ff > 1e-24 * max(float(m @ m), 1e-300) else float("inf")


def cluster_lines(lines: list[tuple[int, np.ndarray, bool]],
                  options: OverlapOptions) -> list[list[tuple[int, np.ndarray, bool]]]:
    """Lines grouped by contact: a line joins the group whose latest members it is closest to (a slowly
    moving link turns its line from window to window), within ``same_line`` (|cos| of whitened wrenches)."""
    groups: list[list[tuple[int, np.ndarray, bool]]] = []
    for c, w, alone in lines:
        best, score = None, options.same_line
        for g in groups:
            s = max(abs(float(w @ v)) for _c, v, _a in g[-3:])
            if s > score:
                best, score = g, s
        if best is None:
            groups.append([(c, w, alone)])
        else:
            best.append((c, w if w @ best[-1][1] >= 0 else -w, alone))
    return groups


def _representative(group: list[tuple[int, np.ndarray, bool]]) -> tuple[int, np.ndarray]:
    """A cluster's line: the mean of its members seen alone (of all, when none was; signs aligned), at its
    middle one's sample. A line seen alone is exact; one of two in a window leans by the noise of the other."""
    alone = [m for m in group if m[2]] or group
    mean = np.mean([w for _c, w, _a in alone], axis=0)
    return alone[len(alone) // 2][0], mean / np.linalg.norm(mean)


def nnls_samples(Z: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each sample of ``Z`` (6, n) split onto its bases ``B`` (n, 6, K ≤ 3) with non-negative coefficients
    (by active sets, all at once): ``(coefficients (K, n), squared residuals (n,))``."""
    n, _, K = B.shape
    best = np.sum(Z * Z, axis=0)  # all coefficients zero
    A = np.zeros((K, n))
    for size in range(1, K + 1):
        for S in itertools.combinations(range(K), size):
            Bs = B[:, :, S]
            G = np.einsum("nki,nkj->nij", Bs, Bs) + 1e-12 * np.eye(size)
            coef = np.linalg.solve(G, np.einsum("nki,kn->ni", Bs, Z)[..., None])[..., 0]
            r = np.sum((Z.T - np.einsum("nki,ni->nk", Bs, coef)) ** 2, axis=1)
            better = np.all(coef >= 0, axis=1) & (r < best)
            best[better] = r[better]
            A[:, better] = 0.0
            for i, s in enumerate(S):
                A[s, better] = coef[better, i]
    return A, best


@dataclass
class _Fit:
    rms: float
    lines: list[np.ndarray]  # Plücker, physical, in each one's body
    bodies: list[int]
    A: np.ndarray  # (K, n) magnitudes
    X: list[np.ndarray]  # each line's body transform (n, 6, 6), whitened


def _fit(frames: Frames, strong: np.ndarray, lines: list[np.ndarray], bodies: list[int],
         refine: bool = False) -> _Fit:
    """NNLS of the event onto lines of action fixed in bodies; with ``refine``, the lines first moved to fit
    best (`refine_lines`)."""
    if refine:
        lines = refine_lines(frames, strong, lines, bodies)
    X = [frames.transform(b) for b in bodies]
    lines = [line / np.linalg.norm(line) for line in lines]
    B = np.stack([Xk @ line for Xk, line in zip(X, lines, strict=True)], axis=2)  # (n, 6, K)
    A, res = nnls_samples(frames.Z, B)
    rms = float(np.sqrt(np.mean(res[strong]) / (6.0 - len(lines))))  # per degree of freedom left
    return _Fit(rms, lines, list(bodies), A, X)


def refine_lines(frames: Frames, rows: np.ndarray, lines: list[np.ndarray], bodies: list[int]) -> list[np.ndarray]:
    """The lines of action (each a point and a direction fixed in its body: 4 degrees of freedom, a pure force)
    that explain the samples ``rows`` best, each sample's magnitudes solved non-negative (variable projection,
    Levenberg-Marquardt; magnitudes of either sign would let lines cancel each other into anything). Kept
    pure: a sum of two contacts spans wrenches of every pitch, and only their zero-pitch pair is the contacts'
    lines."""
    from scipy.optimize import least_squares

    X = [frames.transform(b)[rows] for b in bodies]
    Z = frames.Z[:, rows].T  # (m, 6)
    charts = []
    for line in lines:
        u = line[:3] / np.linalg.norm(line[:3])
        m = line[3:] / np.linalg.norm(line[:3])
        e1 = np.cross(u, np.eye(3)[int(np.argmin(np.abs(u)))])
        e1 /= np.linalg.norm(e1)
        charts.append((np.cross(u, m), u, e1, np.cross(u, e1)))  # the line's point nearest the origin, u, ⟂ axes

    def lines_of(theta: np.ndarray) -> list[np.ndarray]:
        out = []
        for k, (p0, u0, e1, e2) in enumerate(charts):
            a, b, c, d = theta[4 * k:4 * k + 4]
            u = u0 + c * e1 + d * e2
            u /= np.linalg.norm(u)
            p = p0 + a * e1 + b * e2
            out.append(np.r_[u, np.cross(p, u)])
        return out

    def split(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        B = np.stack([Xk @ line for Xk, line in zip(X, lines_of(theta), strict=True)], axis=2)  # (m, 6, K)
        return B, nnls_samples(Z.T, B)[0]

    prior = np.tile(PRIOR, len(lines)) if len(lines) > 2 else np.zeros(4 * len(lines))

    def residual(theta: np.ndarray) -> np.ndarray:
        B, A = split(theta)
        return np.r_[(Z - np.einsum("nki,in->nk", B, A)).ravel(), prior * theta]

    def jacobian(theta: np.ndarray) -> np.ndarray:
        """Kaufman's: each line's motion times its magnitudes, less what the active lines take up of it."""
        B, A = split(theta)
        K = len(charts)
        h = 1e-7
        base = lines_of(theta)
        cols = []
        for k in range(K):
            for j in range(4):
                step = theta.copy()
                step[4 * k + j] += h
                cols.append(-A[k][:, None] * (X[k] @ ((lines_of(step)[k] - base[k]) / h)))  # (m, 6)
        J = np.stack(cols, axis=2)  # (m, 6, 4K)
        active = A.T > 0  # (m, K)
        Ba = B * active[:, None, :]
        G = np.einsum("nki,nkj->nij", Ba, Ba) + np.eye(K)[None] * (~active)[:, :, None]
        J = J - Ba @ np.linalg.solve(G, np.einsum("nki,nkj->nij", Ba, J))
        return np.vstack([J.reshape(-1, 4 * K), np.diag(prior)])

    sol = least_squares(residual, np.zeros(4 * len(lines)), jac=jacobian, method="lm", max_nfev=REFINE_EVALS)
    return lines_of(sol.x)


def _oriented(frames: Frames, rows: np.ndarray, seen: list[tuple[int, np.ndarray]]) -> list[tuple[int, np.ndarray]]:
    """Each line turned the way the data push along it (positive magnitudes)."""
    L = np.column_stack([w for _tau, w in seen])
    coef = np.linalg.lstsq(L, frames.Z[:, rows], rcond=None)[0]
    return [(tau, w if coef[k].sum() >= 0 else -w) for k, (tau, w) in enumerate(seen)]


def _cost(frames: Frames, fit: _Fit, rows: np.ndarray) -> float:
    """The explanation's total force, summed over contacts and samples (N·samples): of the explanations that
    fit, the physical one has no contacts cancelling each other."""
    total = 0.0
    for k in range(len(fit.lines)):
        f = np.einsum("nij,j->ni", fit.X[k][rows, :3], fit.lines[k]) / frames.white[:3]
        total += float(np.sum(fit.A[k][rows] * np.linalg.norm(f, axis=1)))
    return total


def explanations(frames: Frames, strong: np.ndarray, t: np.ndarray, options: OverlapOptions,
                 body_of: Callable[[np.ndarray, int], int] | None) -> dict[int, _Fit]:
    """The best explanation of the event by two and by three contacts, from the lines its windows show (by
    number of contacts; none where too few lines were seen)."""
    n = frames.n
    dt = float(np.median(np.diff(t)))
    seen = window_lines(frames.Z, strong, max(int(round(options.window_s / dt)), 10), options, frames.white)
    groups = sorted((g for g in cluster_lines(seen, options) if len(g) >= options.min_windows), key=len,
                    reverse=True)[:CANDIDATES]
    reps = [_representative(g) for g in groups]
    rows = strong & (np.arange(n) % max(int(strong.sum()) // FIT_SAMPLES, 1) == 0)  # what the choice is fitted on
    chosen_by_k: dict[int, _Fit] = {}
    for k in range(2, min(MAX_CONTACTS, len(reps)) + 1):
        starts = []
        for combination in itertools.combinations(reps, k):
            chosen = _oriented(frames, rows, list(combination))
            bodies = [body_of(w / frames.white, tau) if body_of is not None else -1 for tau, w in chosen]
            if body_of is not None and min(bodies) < 0:
                continue  # a line that meets no link is no contact's
            lines = [pure(frames.to_body(w, tau, b)) for (tau, w), b in zip(chosen, bodies, strict=True)]
            starts.append(_fit(frames, rows, lines, bodies))
        refined = [_fit(frames, rows, f.lines, f.bodies, refine=True)
                   for f in sorted(starts, key=lambda f: f.rms)[:REFINED]]
        if refined:  # of those that fit about as well as the best, the one whose contacts cancel least
            least = min(f.rms for f in refined)
            near = [f for f in refined if f.rms <= NEAR_BEST * least]
            chosen_by_k[k] = min(near, key=lambda f: _cost(frames, f, rows))
    return chosen_by_k


def distinct(fit: _Fit, rows: np.ndarray, most: float) -> bool:
    """Whether the contacts of an explanation come and go each in its own time (no two magnitudes correlated
    above ``most``): lines whose magnitudes rise and fall together are one wrench the model gets wrong (a
    sensor's cross-talk, a mass off), not two hands."""
    A = fit.A[:, rows]
    if A.shape[1] < 3 or np.any(A.std(axis=1) <= 0):
        return False
    c = np.corrcoef(A)
    return bool(np.max(np.abs(c - np.eye(len(c)))) <= most)


def split_event(t: np.ndarray, w: np.ndarray, sigma: np.ndarray, options: OverlapOptions, held_n: float,
                T_B_S: np.ndarray, R: np.ndarray, o: np.ndarray,
                body_of: Callable[[np.ndarray, int], int] | None = None) -> Split:
    """Cut an event's residual into its contacts (see the module docstring).

    Args:
        t: (n,) times; w: (6, n) the residual in S, its local baseline off.
        sigma: (6,) the residual's noise σ; held_n: the force a contact holds at least (detection's on-level).
        T_B_S: the sensor's pose in B; R, o: (n, bodies, 3, 3), (n, bodies, 3): each body's pose in B.
        body_of: the body a line of action (a wrench (6,) in B, about its origin) meets at sample ``k`` of the
            event, as localization would locate it (−1 for none); None: every line is tried in every body.
    """
    n = w.shape[1]
    if not options.enabled or n < 20:
        return Split([])
    frames = Frames(w, T_B_S, R, o, sigma)
    strong = np.linalg.norm(frames.F, axis=1) > max(options.strong_k * frames.sf, 0.5 * held_n)
    if strong.sum() < 20:
        return Split([])
    nb = R.shape[1]
    accept = lambda z: options.fit_k + options.fit_rel * z  # noqa: E731 - the noise, and a share of the wrench
    size = float(np.sqrt(np.mean(np.sum(frames.Z[:, strong] ** 2, axis=0)) / 6.0))
    single = min(point_fit(frames, b, strong)[0] for b in range(-1, nb))
    if single <= options.single_k:
        return Split([], fit=single)  # one contact to the noise, whatever its magnitude and direction did
    chosen_by_k = explanations(frames, strong, t, options, body_of)
    two, three = chosen_by_k.get(2), chosen_by_k.get(3)  # the fewest contacts that explain the event
    best = two if two is not None and (two.rms <= accept(size) or three is None or two.rms <= three.rms) else three
    if single <= accept(size) and (best is None or best.rms > accept(size) or single < options.gain * best.rms
                                   or not distinct(best, strong, options.distinct)):
        return Split([], fit=single)  # one contact within the model's errors, and none better explained by more
    if best is None or best.rms > accept(size):
        why = "no two or three lines of action meeting the arm were seen in it" if best is None else \
            f"no two or three contacts explain its wrench (the best leaves {best.rms:.1f} σ)"
        return Split([], f"more than one contact at a point ({single:.1f} σ left by the best one), but {why}: "
                     "the contacts are not separated", fit=single)
    best = _fit(frames, strong, best.lines, best.bodies)  # on every sample: the magnitudes of all
    return _parts(frames, best, w, held_n)


def _parts(frames: Frames, fit: _Fit, w_s: np.ndarray, held_n: float) -> Split:
    """Each line's contact: its span (where its own force holds the on-level and `SPAN_SHARE` of its peak), and
    the event's wrench less the other contacts' share there (in S)."""
    K, n = fit.A.shape
    shares = []  # each contact's wrench in B, physical (n, 6)
    for k in range(K):
        shares.append(fit.A[k][:, None] * np.einsum("nij,j->ni", fit.X[k], fit.lines[k]) / frames.white)
    RS, pS = frames.T_B_S[:3, :3], frames.T_B_S[:3, 3]
    parts = []
    for k in range(K):
        force = np.linalg.norm(shares[k][:, :3], axis=1)
        on = np.flatnonzero(force >= max(held_n, SPAN_SHARE * float(force.max())))
        if on.size < 2:
            return Split([], "a contact the lines of action show holds less than the on-level: the "
                         "contacts are not separated", fit=fit.rms)
        start, end = int(on[0]), int(on[-1])
        others = sum((shares[j] for j in range(K) if j != k), np.zeros((n, 6)))
        quiet = np.linalg.norm(others[:, :3], axis=1) < ALONE_SHARE * held_n  # no other contact holds
        lo, hi = _longest(quiet, start, end)
        if hi - lo + 1 >= ALONE_MIN and force[lo:hi + 1].max() >= ALONE_PEAK * force[start:end + 1].max():
            parts.append(Part(start, end, lo, hi, w_s[:, lo:hi + 1].copy(), "alone", fit.bodies[k]))
            continue
        f_b, m_b = others[start:end + 1, :3], others[start:end + 1, 3:]
        f_s = f_b @ RS  # to S: f_S = Rᵀ f_B, m_S = Rᵀ (m_B − p × f_B)
        m_s = (m_b - np.cross(pS, f_b)) @ RS
        own = w_s[:, start:end + 1] - np.vstack([f_s.T, m_s.T])
        parts.append(Part(start, end, start, end, own, "unmixed", fit.bodies[k]))
    for j, part in enumerate(parts):
        part.others = [i for i, other in enumerate(parts) if i != j and other.start < part.end
                       and part.start < other.end]
    return Split(parts, fit=fit.rms)


def _longest(mask: np.ndarray, start: int, end: int) -> tuple[int, int]:
    """The longest run of ``mask`` within ``[start, end]`` (``(start, start − 1)`` when there is none)."""
    inside = np.r_[False, mask[start:end + 1], False]
    edges = np.flatnonzero(np.diff(inside.astype(np.int8)))
    if edges.size == 0:
        return start, start - 1
    runs = edges.reshape(-1, 2)
    a, b = runs[int(np.argmax(runs[:, 1] - runs[:, 0]))]
    return start + int(a), start + int(b) - 1
