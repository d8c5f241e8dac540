"""The sensor's baseline through the log: drift tracked, steps and payloads told from contacts.

A real strain-gauge sensor's offset drifts (a warm-up of a few newtons over
minutes, then a slow wander), a cable or a sensor can step, and a robot can
take up a payload. None of these is a collision, and a constant bias taken
at the start of the log turns each into an event that never ends.

**Tracking.** After compensation, the residual's baseline ``b`` and its
rate of change are followed by a critically damped level-and-slope tracker
(time constant ``tau_s``, 2 s by default), fed only with contact-free
samples: those whose force and moment deviations from ``b`` lie within
``k`` noise σ of it (the force band never wider than the detector's
off-level), and only once the residual has been back inside that band for
``hold_s``. A contact therefore never feeds the baseline; while one lasts,
the baseline goes on along its slope, so a steady drift is followed without
lag, during contacts too. What detection and localization see is the
residual minus ``b``; each event records the ``b`` it was computed with.

**Long stretches.** A stretch outside the band that lasts ``max_contact_s``
(10 s by default, longer than a contact or the paper's hung weights, which
last a few seconds) is looked at as a whole (`resolve`):

- a *steady* stretch (its last seconds scatter about their mean no more
  than the noise does) is a **baseline shift**: ``b`` jumps to the new level,
  a record says when and by how much, and detection goes on;
- a stretch that follows the arm's pose is a **payload change**: the wrench
  of a rigid body on the payload link (mass, first and second moments: the
  ten inertial parameters of the calibration regressor) plus a constant is
  fitted to it; when that explains it within the noise and the arm moved
  enough to tell, the payload is compensated from then on and a record gives
  its mass and centre of mass. A payload taken up at rest looks like a step
  until the arm moves; the fit then takes the earlier step in, and the two
  records become one.
- anything else stays an event (a long contact) and is looked at again
  ``max_contact_s`` later.

The per-sample loop is compiled, and its state carries over between chunks,
so the result is the same for any chunking.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..robot.model import RobotModel
from .options import BASELINE_MODES, BaselineOptions  # noqa: F401  (the stage's own options)

STEADY_K = 3.0  # a stretch is steady when its per-axis scatter is within this many σ
PAYLOAD_FIT_K = 3.0  # a payload explains a stretch when the fit's per-axis RMS is within this many σ
PAYLOAD_MIN_MOTION_RAD = 0.1  # the arm must move this much within the stretch for a payload to be told apart
PAYLOAD_MIN_MASS_KG = 0.05
FIT_SAMPLES = 4000  # samples of a stretch the payload is fitted on (evenly spread)
PAYLOAD_MIN_INLIERS = 0.8  # share of a stretch's samples the payload fit must explain (the rest: contacts)




@njit(cache=True)
def _track(t, r, b, slope, state, gate_f, gate_m, tau, hold, max_out, track, out, base):  # pragma: no cover
    """Follow the baseline over samples; stop early at a stretch ``max_out`` long (returns its index, else N).

    A critically damped level-and-slope tracker (time constant ``tau``): a
    steady drift is followed without lag, and while the baseline is held (a
    contact, a long stretch) it goes on along its slope.

    ``state``: [time of the previous sample, time of the last out-of-band sample, when the current
    out-of-band stretch is next due less ``max_out`` (NaN when none), 1 when the loop stopped at a stretch
    that is due, when the current stretch began (NaN when none)].
    """
    state[3] = 0.0
    N = t.shape[0]
    for i in range(N):
        dt = t[i] - state[0] if state[0] == state[0] else 0.0
        if track:
            for a in range(6):
                b[a] += slope[a] * dt
        df = 0.0
        for a in range(3):
            d = r[a, i] - b[a]
            df += d * d
        dm = 0.0
        for a in range(3, 6):
            d = r[a, i] - b[a]
            dm += d * d
        if df > gate_f * gate_f or dm > gate_m * gate_m:
            if np.isnan(state[2]) or t[i] - state[1] >= hold:
                state[2] = t[i]
                state[4] = t[i]
            state[1] = t[i]
        elif track and t[i] - state[1] >= hold and dt > 0:
            gain_level = min(2.0 * dt / tau, 1.0)
            gain_slope = dt / (tau * tau)
            for a in range(6):
                e = r[a, i] - b[a]
                b[a] += gain_level * e
                slope[a] += gain_slope * e
        if not np.isnan(state[2]) and t[i] - state[1] >= hold:
            state[2] = np.nan  # the stretch ended: back in the band long enough
            state[4] = np.nan
        state[0] = t[i]
        for a in range(6):
            out[a, i] = r[a, i] - b[a]
            base[a, i] = b[a]
        if not np.isnan(state[2]) and t[i] - state[2] >= max_out:
            state[2] = t[i]  # looked at now; again max_out later if it goes on
            state[3] = 1.0
            return i + 1
    return N


@dataclass
class Shift:
    """A persistent wrench change that is no contact: a baseline shift or a payload change."""

    kind: str  # "baseline-shift" or "payload"
    t_start: float
    t_detected: float
    delta: np.ndarray  # the baseline's change (S, N and N·m); for a payload, the constant part
    mass_kg: float | None = None
    com_m: np.ndarray | None = None  # in the payload link's frame
    link: str | None = None
    fit_rms: np.ndarray | None = None
    correction: Correction | None = None  # what to take off the samples since the stretch began
    carried_kg: float | None = None  # the payload carried after the change
    transients: list[dict] = field(default_factory=list)  # events that were this change's own take-up, not contacts

    def as_dict(self) -> dict:
        d = {"kind": self.kind, "t_start": self.t_start, "t_detected": self.t_detected,
             "delta": [float(v) for v in self.delta]}
        if self.kind == "payload":
            assert self.com_m is not None and self.fit_rms is not None  # a payload record has both
            d |= {"link": self.link, "mass_kg": self.mass_kg, "com_m": [float(v) for v in self.com_m],
                  "carried_kg": self.carried_kg, "fit_rms": [float(v) for v in self.fit_rms],
                  "transients": list(self.transients)}
        return d


TAKE_UP_S = 0.05  # an event within this of a payload change's start is its take-up, not a contact


def take_up_transients(shifts: list[Shift], events: list) -> list[int]:
    """The events (indices) that are a payload change's own transient: they span its start (within
    `TAKE_UP_S`); each is recorded on the change (`Shift.transients`) and is no collision."""
    out = []
    for sh in shifts:
        if sh.kind != "payload":
            continue
        for k, ev in enumerate(events):
            if k not in out and ev.t_onset <= sh.t_start + TAKE_UP_S and ev.t_end >= sh.t_start - TAKE_UP_S:
                out.append(k)
                sh.transients.append({"t_onset": float(ev.t_onset), "t_end": float(ev.t_end),
                                      "peak_force_n": float(ev.peak_force_n)})
    return sorted(out)


def payload_body(model: RobotModel, link: str | None = None) -> int:
    """The body a payload rides on: ``link``'s, else the child of the last revolute joint."""
    if link is not None:
        return model.body_index(link)
    revolute = [k for k, j in enumerate(model.joints) if not j.is_prismatic]
    return (revolute[-1] if revolute else model.n_joints - 1) + 1


@dataclass
class BaselineTracker:
    """The tracking state across chunks (see the module docstring)."""

    model: RobotModel
    options: BaselineOptions
    sigma: np.ndarray  # per-axis noise σ of the residual
    off_n: float = np.inf  # the detector's off-level: the force band never reaches past it
    b: np.ndarray = field(default_factory=lambda: np.zeros(6))
    slope: np.ndarray = field(default_factory=lambda: np.zeros(6))  # per second
    state: np.ndarray = field(default_factory=lambda: np.array([np.nan, -np.inf, np.nan, 0.0, np.nan]))
    payload: np.ndarray = field(default_factory=lambda: np.zeros(10))  # inertial parameters of the payload
    shifts: list[Shift] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.gate_f = min(self.options.k * float(np.sqrt(np.sum(self.sigma[:3] ** 2))), self.off_n)
        self.gate_m = self.options.k * float(np.sqrt(np.sum(self.sigma[3:] ** 2)))
        self.body = payload_body(self.model, self.options.payload_link)

    def correct(self, t, q, residual, dq=None, ddq=None):
        """Pieces ``(start, stop, corrected residual, baseline)`` of a chunk, split where a stretch is due.

        The caller hands each piece to detection and, at a split, calls `resolve` before the next.
        """
        N = t.shape[0]
        out = np.empty((6, N))
        base = np.empty((6, N))
        start = 0
        t = np.ascontiguousarray(t, dtype=float)
        while start < N:
            r = residual[:, start:]
            if np.any(self.payload):  # the payload as it stands now: a change at a split applies from there
                r = r - self.payload_wrench(q[:, start:], None if dq is None else dq[:, start:],
                                            None if ddq is None else ddq[:, start:])
            r = np.ascontiguousarray(r, dtype=float)
            stop = start + _track(t[start:], r, self.b, self.slope, self.state, self.gate_f, self.gate_m,
                                  self.options.tau_s, self.options.hold_s, self.options.max_contact_s,
                                  self.options.mode == "track", out[:, start:], base[:, start:])
            yield start, stop, out[:, start:stop], base[:, start:stop]
            start = stop

    @property
    def due(self) -> bool:
        """Whether the last piece ended where a long stretch is to be looked at."""
        return bool(self.state[3])

    @property
    def stretch_start(self) -> float:
        """When the current stretch outside the band began (NaN when there is none)."""
        return float(self.state[4])

    def payload_wrench(self, q, dq=None, ddq=None) -> np.ndarray:
        """The payload's wrench on the sensor (S, contract sign), (6, N), from joints (n, N)."""
        from .identify import regressor

        zeros = np.zeros_like(q)
        Y = regressor(self.model, q.T, (zeros if dq is None else dq).T, (zeros if ddq is None else ddq).T,
                      bodies=[self.body])
        return (Y @ self.payload).T

    def resolve(self, t, q, w, t_onset: float, dq=None, ddq=None) -> Shift | None:
        """Look at a long stretch (its samples ``t``, ``q``, corrected residual ``w`` from its onset on).

        Returns the shift or payload change it was (and applies it), or None for a long contact.
        """
        sigma = self.sigma
        t_now = float(t[-1])
        settle = t >= t_now - min(2.0, 0.5 * self.options.max_contact_s)
        mean = w[:, settle].mean(axis=1)
        scatter = np.sqrt(np.mean((w[:, settle] - mean[:, None]) ** 2, axis=1))
        steady = bool(np.all(scatter <= STEADY_K * sigma))
        moved = float(np.ptp(q, axis=1).max()) if q.shape[1] else 0.0
        if moved >= PAYLOAD_MIN_MOTION_RAD and not steady:
            shift = self._payload(t, q, w, t_onset, t_now, dq, ddq)
            if shift is not None:
                return shift
        if steady:
            self.b = self.b + mean
            shift = Shift("baseline-shift", t_onset, t_now, mean)
            shift.correction = Correction(t_onset, mean)
            self.shifts.append(shift)
            return shift
        return None

    def _payload(self, t, q, w, t_onset, t_now, dq, ddq) -> Shift | None:
        from .derivatives import DEFAULT, savgol_derivatives
        from .identify import regressor

        if dq is None or ddq is None:
            dq, ddq = savgol_derivatives(t, q, DEFAULT, axis=-1)
        pick = np.unique(np.linspace(0, t.size - 1, min(FIT_SAMPLES, t.size)).astype(int))
        Y = regressor(self.model, q[:, pick].T, dq[:, pick].T, ddq[:, pick].T, bodies=[self.body])
        K = pick.size
        A = np.concatenate([Y, np.broadcast_to(np.eye(6), (K, 6, 6))], axis=2)  # (K, 6, 16)
        y = w[:, pick].T  # (K, 6)
        x, inliers = _robust_fit(A / self.sigma[None, :, None], y / self.sigma[None, :])
        if inliers.mean() < PAYLOAD_MIN_INLIERS:
            return None
        fit = np.einsum("kij,j->ki", A, x)
        fit_rms = np.sqrt(np.mean((y - fit)[inliers] ** 2, axis=0))
        if abs(x[0]) < PAYLOAD_MIN_MASS_KG or np.any(fit_rms > PAYLOAD_FIT_K * self.sigma):
            return None
        self.payload = self.payload + x[:10]
        constant = x[10:]
        link = self.model.bodies[self.body].name
        previous = self.shifts[-1] if self.shifts else None
        start = t_onset
        correction = Correction(t_onset, constant, x[:10])
        if previous is not None and previous.kind == "baseline-shift" and \
                np.all(np.abs(previous.delta + constant) <= 5 * self.sigma + 0.05 * np.abs(previous.delta)):
            # the step before was this payload, taken up at rest: one record from its start
            self.shifts.pop()
            start = previous.t_start
            constant = constant + previous.delta
        # the fitted constant also takes back an earlier step that was this payload's weight (c ≈ −step)
        self.b = self.b + correction.constant
        # the change: a part taken up (mass > 0) or put down (< 0), its centre of mass in the link frame
        com = x[1:4] / x[0]
        shift = Shift("payload", start, t_now, constant, float(x[0]), com, link, fit_rms,
                      carried_kg=float(self.payload[0]))
        shift.correction = correction
        self.shifts.append(shift)
        return shift


@dataclass
class Correction:
    """What a resolved stretch changes from ``t_start`` on: a constant and a payload increment (10 parameters)."""

    t_start: float
    constant: np.ndarray
    payload: np.ndarray | None = None


def _robust_fit(A: np.ndarray, y: np.ndarray, k: float = 4.0, rounds: int = 3):
    """Least squares of (K, 6, p) against (K, 6), both in noise units; samples off by more than ``k`` (their
    six axes' RMS) are left out and the fit repeated (contacts within the stretch are such samples)."""
    keep = np.ones(A.shape[0], dtype=bool)
    x = np.zeros(A.shape[2])
    for r in range(rounds + 1):
        x, *_ = np.linalg.lstsq(A[keep].reshape(-1, A.shape[2]), y[keep].reshape(-1), rcond=None)
        off = np.sqrt(np.mean((y - np.einsum("kij,j->ki", A, x)) ** 2, axis=1))
        # first the best 70 % (a fit of everything is pulled by the contacts), then within k of the fit
        new = off <= (np.quantile(off, 0.7) if r == 0 else k)
        if np.array_equal(new, keep) or new.sum() < A.shape[2]:
            break
        keep = new
    return x, keep
