"""The derivative filter's window and order, chosen on the log itself.

On contact-free motion the compensation's residual is the sensor's noise
plus what the derivative estimate gets wrong, times the robot's inertia. Too
short a window passes the encoder's quantization (amplified about ``1/W²``
in ``ddq``); too long a one, or too low an order, bends the motion. Both
show in the residual, and which wins depends on the encoder, the rate, the
motion's bandwidth and the robot's inertia, all of which the log shows. So
candidates (windows of 10 ms to 0.45 s, orders 2 to 7, centred or causal as
asked) are tried on a stretch of the log's motion, and the one that leaves
the least residual is kept.

The stretch is the first `TUNE_S` seconds after the robot starts moving
(contacts in it are masked out on a first residual); the residual is
evaluated on an even grid of at most `GRID_POINTS` samples of it, each
axis scored relative to the best candidate on that axis, so forces and
moments weigh alike. Without motion in the stretch nothing is measured and
`DEFAULT` (50 ms, order 3) is used, which the record says.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from ..robot import kernels
from ..robot.dynamics import base_wrench_parts
from ..robot.model import RobotModel
from .derivatives import DEFAULT, GAP_FACTOR, DerivativeOptions, savgol_weights

CANDIDATE_WINDOWS_S = (0.01, 0.014, 0.02, 0.028, 0.04, 0.05, 0.056, 0.08, 0.11, 0.16, 0.22, 0.32, 0.45)
CANDIDATE_ORDERS = (2, 3, 4, 5, 6, 7)
TUNE_S = 60.0  # seconds of motion the candidates are tried on
SCAN_S = 600.0  # a log still at rest this long after its start is not read further for tuning
GRID_POINTS = 2000  # samples of that stretch the residual is evaluated at
GRID_POINTS_GENERAL = 300  # as many where the model is evaluated in numpy: beyond the kernel, or a short log
MOVING_RAD_S = 0.05  # a joint faster than this is moving
CONTACT_K = 8.0  # a residual this many robust σ from its median is a contact (masked, with a margin)
CONTACT_MARGIN_S = 0.3
TIE = 1.02  # a candidate within 2 % of the best is no better than the default-nearest one


@dataclass(frozen=True)
class Tuning:
    """The derivative filter chosen for a log, and how.

    Attributes:
        options: the window, order and causality used.
        source: ``"tuned"``, ``"given"``, ``"logged"`` (the log carries dq and ddq) or ``"default"``.
        note: how it was chosen, in words (printed and recorded).
        seconds: seconds of motion the candidates were tried on (0 when none were).
        candidates: ``(window_s, order, score)`` of the best few, best first; the score is the
            mean over axes of the residual variance relative to the best candidate's on that axis.
    """

    options: DerivativeOptions
    source: str
    note: str
    seconds: float = 0.0
    candidates: tuple = field(default_factory=tuple)

    def as_dict(self) -> dict:
        """The record written to events.json, summary.json and the residual table's metadata."""
        return {"window_s": self.options.window_s, "order": self.options.order, "causal": self.options.causal,
                "source": self.source, "note": self.note, "tuned_on_s": self.seconds,
                "candidates": [{"window_s": w, "order": o, "score": s} for w, o, s in self.candidates]}


def fixed_tuning(options: DerivativeOptions, logged: bool = False) -> Tuning:
    """The record of a filter that is not tuned: given, or not needed (the log carries dq and ddq)."""
    if logged:
        return Tuning(options if options.fixed else replace(DEFAULT, causal=options.causal), "logged",
                      "dq and ddq are logged: no derivative filter")
    return Tuning(options, "given", f"{options.describe()} (given)")


def motion_stretch(chunks: Iterator, keep_s: float | None = None) -> tuple[list, dict | None, float]:
    """Read chunks until `TUNE_S` seconds of motion are seen (or `SCAN_S` seconds without any).

    Args:
        keep_s: keep only the chunks that begin within this many seconds of the
            log's start (None: all of them, for a caller that cannot read the log twice).

    Returns:
        ``(read, stretch, scanned_s)``: the chunks read and kept (from the log's start), the
        contiguous stretch as ``{"t", "q", "dq", "wrench"}`` from the first moving
        sample on (None when the robot does not move in what was read), and how many seconds of
        the log were read looking for it.
    """
    read: list = []
    pieces: list = []
    start = None
    last = None  # the previous chunk's last sample: the steps across chunk borders count too
    previous = None
    t_first = None
    t_last = None
    for chunk in chunks:
        if t_first is None and chunk.t.size:
            t_first = float(chunk.t[0])
        if chunk.t.size:
            t_last = float(chunk.t[-1])
        if keep_s is None or (chunk.t.size and chunk.t[0] - t_first <= keep_s):
            read.append(chunk)
        if start is None and t_first is not None and chunk.t.size and chunk.t[-1] - t_first > SCAN_S:
            break  # a long rest: tuned on nothing rather than read on
        t, q = chunk.t, chunk.q
        if start is None and t.size:
            tt = t if last is None else np.r_[last[0], t]
            qq = q if last is None else np.concatenate([last[1], q], axis=1)
            last = (t[-1:], q[:, -1:])
            if tt.size > 1:
                speed = np.abs(np.diff(qq, axis=1)).max(axis=0) / np.maximum(np.diff(tt), 1e-12)
                moving = np.flatnonzero(speed > MOVING_RAD_S) - (tt.size - t.size)  # index of the step's start
                if moving.size:
                    start = int(moving[0])
                    if start < 0:  # the first moving step began at the previous chunk's last sample
                        assert previous is not None  # a step before this chunk's first sample
                        pieces.append((previous, len(previous.t) - 1))
                    pieces.append((chunk, max(start, 0)))
        elif start is not None:
            pieces.append((chunk, 0))
        previous = chunk
        if start is not None:
            if chunk.t[-1] - pieces[0][0].t[pieces[0][1]] >= TUNE_S:
                break
    scanned = 0.0 if t_first is None or t_last is None else t_last - t_first
    if start is None:
        return read, None, scanned

    def cat(get):
        parts = [get(c) for c, _ in pieces]
        if any(p is None for p in parts):
            return None
        return np.concatenate([p[..., lo:] for p, (_, lo) in zip(parts, pieces, strict=True)], axis=-1)

    t = cat(lambda c: c.t)
    keep = t < t[0] + TUNE_S
    return read, {"t": t[keep], "q": cat(lambda c: c.q)[:, keep],
                  "dq": None if cat(lambda c: c.dq) is None else cat(lambda c: c.dq)[:, keep],
                  "wrench": cat(lambda c: c.wrench)[:, keep]}, scanned


def _candidates(options: DerivativeOptions, dt: float, n_samples: int) -> list[DerivativeOptions]:
    windows = (options.window_s,) if options.window_s is not None else CANDIDATE_WINDOWS_S
    orders = (options.order,) if options.order is not None else CANDIDATE_ORDERS
    seen, out = set(), []
    for o in orders:
        for w in windows:
            cand = DerivativeOptions(w, o, options.causal)
            W = 2 * cand.half_width(dt) + 1
            if W <= o + 1 or W > n_samples // 4 or (W, o) in seen:  # an order needs more samples than terms
                continue
            seen.add((W, o))
            out.append(cand)
    return out


def _resampled(t: np.ndarray, q: np.ndarray, dt: float, points: np.ndarray, reach: int,
               causal: bool, plain: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
    """For a stretch whose steps stray from ``dt`` (messages lost, stamps re-timed or jittered): around each
    point, ``reach`` positions every ``dt`` up to it (causal) or about it, the joint positions there from a
    cubic spline through the samples, laid end to end; and each point's place in that array. The filters'
    uniform weights then hold at every point. None for a stretch on its nominal period. ``plain``: the
    spline in numpy (`ftcollide.io.spline`: a short log's, without importing scipy's)."""
    from .derivatives import UNIFORM_TOLERANCE

    if np.all(np.abs(np.diff(t) - dt) <= UNIFORM_TOLERANCE * dt):
        return None
    from ..io.spline import cubic_spline

    centre = reach - 1 if causal else reach // 2
    offsets = (np.arange(reach) - centre) * dt
    at = (t[points][:, None] + offsets[None, :]).ravel()
    x = cubic_spline(t, q.T, at, plain).T
    place = np.arange(points.size) * reach + centre
    x[:, place] = q[:, points]  # the samples themselves, as they are
    return np.ascontiguousarray(x), place.astype(np.int64)


def _derivatives_at(x: np.ndarray, n: int, W: int, order: int, causal: bool, dt: float, points: np.ndarray):
    """dq and ddq of ``n`` rows (`fir.sample_major`) at sample indices ``points`` (each with a whole window there)."""
    pos = W - 1 if causal else W // 2
    d1 = np.empty((n, points.size))
    d2 = np.empty_like(d1)
    c1, c2 = savgol_weights(W, order, 1, pos, dt), savgol_weights(W, order, 2, pos, dt)
    from .fir import correlate_at

    correlate_at(x, n, c1, c2, pos, points, d1, d2)
    return d1, d2


def _derivatives_of_each(q: np.ndarray, cands: list[DerivativeOptions], dt: float, points: np.ndarray) -> list:
    """`_derivatives_at` of each candidate in numpy, on the rows ``q`` themselves: the windows of one length
    gathered once for all its orders."""
    from .fir_numpy import correlate_at

    out: list = [None] * len(cands)
    lengths: dict[tuple[int, int], list[int]] = {}
    for k, c in enumerate(cands):
        W = 2 * c.half_width(dt) + 1
        lengths.setdefault((W, W - 1 if c.causal else W // 2), []).append(k)
    for (W, pos), which in lengths.items():
        orders = [cands[k].order or 0 for k in which]
        d1, d2 = correlate_at(q, np.stack([savgol_weights(W, o, 1, pos, dt) for o in orders]),
                              np.stack([savgol_weights(W, o, 2, pos, dt) for o in orders]), pos, points)
        for f, k in enumerate(which):
            out[k] = (d1[f], d2[f])
    return out


def _on_both_cores(fn, items: list) -> list:
    """``[fn(x) for x in items]``, every other item on a second thread (``fn`` spends its time in compiled
    code without the GIL: the filter and the kernel); each result is the one a single thread gets."""
    if len(items) < 2 or (os.cpu_count() or 1) < 2:
        return [fn(x) for x in items]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="collide-tuning") as pool:
        odd = pool.submit(lambda: [fn(x) for x in items[1::2]])
        even = [fn(x) for x in items[0::2]]
        out = [None] * len(items)
        out[0::2], out[1::2] = even, odd.result()
    return out


def _predict(model: RobotModel, q, dq, ddq) -> np.ndarray:
    """The model's wrench by the compiled kernel (a model it covers)."""
    g, i = kernels.base_wrench_joint_major(model, q, dq, ddq)
    w = g + i
    return w if model.cell is None else w + model.cell.wrench(q)


def _predict_numpy(model: RobotModel, q, dq, ddq) -> np.ndarray:
    """The model's wrench by the numpy dynamics, (6, P) from (n, P) joints."""
    g, i = base_wrench_parts(model, q.T, dq.T, ddq.T, frame="sensor")
    w = (g + i).T
    return w if model.cell is None else w + model.cell.wrench(q)


def _wrench_forms(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model's wrench at the poses ``q`` (n, P) as forms in the rates: gravity (with the cell term) (6, P),
    and the inertia's ``A`` (6, n, P) and ``Q`` (6, n, n, P, symmetric in its joints), so that the inertial
    wrench is ``Σ_j A_j q̈_j + Σ_jk Q_jk q̇_j q̇_k`` (rigid bodies: linear in q̈, quadratic in q̇, exactly).

    ``n (n + 3) / 2`` evaluations of the numpy model per pose, whatever the number of filters tried with
    them (66 on a short log: 2.4 times fewer for six joints); used where that is fewer than the filters.
    """
    n, P = q.shape
    eye = np.eye(n)
    pairs = [(j, k) for j in range(n) for k in range(j + 1, n)]
    dq_units = [np.zeros(n)] * n + [eye[j] for j in range(n)] + [eye[j] + eye[k] for j, k in pairs]
    ddq_units = [eye[j] for j in range(n)] + [np.zeros(n)] * (n + len(pairs))
    K = len(dq_units)
    rates = lambda units: np.repeat(np.array(units), P, axis=0)  # noqa: E731  (K·P, n), unit by unit
    g, i = base_wrench_parts(model, np.tile(q.T, (K, 1)), rates(dq_units), rates(ddq_units), frame="sensor")
    i = i.reshape(K, P, 6).transpose(0, 2, 1)  # (K, 6, P)
    grav = g[:P].T + (0.0 if model.cell is None else model.cell.wrench(q))
    A = i[:n].transpose(1, 0, 2)  # (6, n, P)
    D = i[n:2 * n]  # q̇ = e_j: Q_jj
    Q = np.empty((6, n, n, P))
    for j in range(n):
        Q[:, j, j] = D[j]
    for m, (j, k) in enumerate(pairs):
        Q[:, j, k] = Q[:, k, j] = 0.5 * (i[2 * n + m] - D[j] - D[k])
    return grav, A, Q


def _inertia(A: np.ndarray, Q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """The inertial wrench (6, P) of `_wrench_forms` at the rates ``dq``, ``ddq`` (n, P)."""
    return np.einsum("ajp,jp->ap", A, ddq) + np.einsum("ajkp,jp,kp->ap", Q, dq, dq)


def _from_default(c: DerivativeOptions) -> float:
    """How far a candidate filter is from the default one: log window ratio plus order difference."""
    assert c.window_s is not None and c.order is not None and DEFAULT.window_s is not None \
        and DEFAULT.order is not None
    return abs(float(np.log(c.window_s / DEFAULT.window_s))) + abs(c.order - DEFAULT.order)


def tune_derivatives(model: RobotModel, stretch: dict | None, options: DerivativeOptions,
                     compiled: bool = True, scanned_s: float | None = None) -> Tuning:
    """Choose the derivative filter's window and order (those not given) on a stretch of motion.

    Args:
        model: the robot, as it is to be compensated.
        stretch: `motion_stretch`'s ``{"t", "q", "dq", "wrench"}`` (wrench in S, contract sign), or None.
        options: what is fixed already (a given window or order, causality).
        compiled: the compiled filter sums and kernel (numba), or plain numpy for a log too short to be worth
            loading them (the residual is then evaluated on `GRID_POINTS_GENERAL` samples).
        scanned_s: how much of the log was read looking for motion (`motion_stretch`), for the record.

    Returns:
        The choice and its record; `DEFAULT` (with the asked causality) when there is nothing to measure.
    """
    if options.fixed:
        return fixed_tuning(options)
    fallback = replace(DEFAULT, window_s=options.window_s or DEFAULT.window_s,
                       order=options.order or DEFAULT.order, causal=options.causal)
    if stretch is None:
        read = f"the log's first {SCAN_S / 60:g} minutes" if scanned_s is None or scanned_s >= SCAN_S else \
            f"the log ({scanned_s:.3g} s)"
        return Tuning(fallback, "default", f"{fallback.describe()}: the robot does not move in {read}, where the "
                      f"filter is tuned (its joints turn slower than {MOVING_RAD_S:g} rad/s)")
    t, q, wrench = stretch["t"], stretch["q"], stretch["wrench"]
    dt = float(np.median(np.diff(t)))
    cands = _candidates(options, dt, t.size)
    gaps = np.diff(t) > GAP_FACTOR * dt
    if not cands or t.size < 200:
        return Tuning(fallback, "default", f"{fallback.describe()}: too little motion to tune it "
                      f"({t[-1] - t[0]:.2f} s)")
    reach = max(2 * c.half_width(dt) + 1 for c in cands)
    valid = np.arange(reach, t.size - reach)
    if gaps.any():  # no window may span a gap in the samples
        near = np.convolve(np.r_[gaps, False].astype(float), np.ones(2 * reach + 1), mode="same") > 0
        valid = valid[~near[valid]]
    if valid.size < 100:
        return Tuning(fallback, "default", f"{fallback.describe()}: too little gap-free motion to tune it")
    budget = GRID_POINTS if compiled and kernels.supports(model) else GRID_POINTS_GENERAL
    points = valid[np.unique(np.linspace(0, valid.size - 1, min(budget, valid.size)).astype(int))]
    q = np.ascontiguousarray(q)
    points = points.astype(np.int64)
    q_at = np.ascontiguousarray(q[:, points])
    logged_dq = None if stretch.get("dq") is None else np.ascontiguousarray(stretch["dq"][:, points])
    w_at = wrench[:, points]
    rows, where = q, points  # the rows the filters run on, and the points' places in them
    resampled = _resampled(t, q, dt, points, reach, options.causal, plain=not compiled)
    if resampled is not None:
        rows, where = resampled
    if compiled:
        from .fir import sample_major

        x = sample_major(rows)
    else:
        x = rows

    def residual(c: DerivativeOptions) -> np.ndarray:
        assert c.order is not None  # candidates are whole filters
        dq, ddq = _derivatives_at(x, q.shape[0], 2 * c.half_width(dt) + 1, c.order, c.causal, dt, where)
        return w_at - _predict(model, q_at, logged_dq if logged_dq is not None else dq, ddq)

    if compiled and kernels.supports(model):
        residuals = np.stack(_on_both_cores(residual, cands))  # (C, 6, P)
    else:  # the model in numpy
        if compiled:
            steps = [_derivatives_at(x, q.shape[0], 2 * c.half_width(dt) + 1, c.order or 0, c.causal, dt, where)
                     for c in cands]
        else:
            steps = _derivatives_of_each(x, cands, dt, where)
        rates = [(logged_dq if logged_dq is not None else d1, d2) for d1, d2 in steps]
        n = q.shape[0]
        if n * (n + 3) // 2 < len(cands):  # evaluated once at the points, then each candidate's rates applied
            grav, A, Q = _wrench_forms(model, q_at)
            residuals = np.stack([w_at - grav - _inertia(A, Q, d1, d2) for d1, d2 in rates])
        else:  # many joints: candidate by candidate
            residuals = np.stack([w_at - _predict_numpy(model, q_at, d1, d2) for d1, d2 in rates])
    # contacts, found on the residual of the candidate nearest the default, are left out (with a margin)
    near_default = int(np.argmin([_from_default(c) for c in cands]))
    ref = residuals[near_default]
    dev = ref - np.median(ref, axis=1, keepdims=True)
    sigma = 1.4826 * np.median(np.abs(dev), axis=1, keepdims=True) + 1e-12
    hit = np.any(np.abs(dev) > CONTACT_K * sigma, axis=0)
    margin = int(np.ceil(CONTACT_MARGIN_S / dt))
    hit_t = t[points[hit]]
    quiet = np.ones(points.size, dtype=bool)
    if hit_t.size:
        k = np.searchsorted(hit_t, t[points])
        before = np.abs(t[points] - hit_t[np.maximum(k - 1, 0)])
        after = np.abs(hit_t[np.minimum(k, hit_t.size - 1)] - t[points])
        quiet = np.minimum(before, after) > margin * dt
    if quiet.sum() < 100:
        quiet[:] = True
    r = residuals[:, :, quiet]
    var = np.var(r, axis=2)  # (C, 6)
    score = np.mean(var / np.maximum(var.min(axis=0, keepdims=True), 1e-300), axis=1)
    # scores equal to rounding are one filter (centred, orders 2k and 2k + 1 give the same second derivative,
    # and with dq logged nothing else is used): the lower order, tried first, is kept, whatever the last bits
    order = np.argsort(np.round(score / score.min(), 9), kind="stable")
    if score[near_default] <= TIE * score[order[0]]:  # no measurable gain: keep the familiar setting
        order = np.r_[near_default, order[order != near_default]]
    best = cands[int(order[0])]
    seconds = float(t[-1] - t[0])
    rms_best = np.sqrt(var[order[0]])
    which = "ddq from q (dq as logged)" if logged_dq is not None else "dq and ddq from q"
    note = (f"{which}, {best.describe()}: tuned on {seconds:.0f} s of motion ({len(cands)} windows and orders tried; "
            f"residual rms {', '.join(f'{v:.3g}' for v in rms_best[:3])} N, "
            f"{', '.join(f'{v:.3g}' for v in rms_best[3:])} N·m)")
    top = tuple((cands[k].window_s, cands[k].order, float(score[k])) for k in order[:5])
    return Tuning(best, "tuned", note, seconds, top)
