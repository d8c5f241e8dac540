"""How late the wrench stream is stamped against the joints, from the robot's own motion.

A wrench stamped ``d`` late reads, at stamp ``t``, what the robot exerted at
``t − d``: the residual of contact-free motion is then ``e(t) ≈ −d ṗ(t)``,
``p`` the model's wrench of the motion. The least-squares ``d`` over a stretch
of motion, every axis weighted by its noise and each with its own offset, is
``d = −Σ e ṗ / Σ ṗ²``; samples that do not fit (contacts) are left out and
the fit made again. A recorder that stamps on receipt makes ``d`` a few
milliseconds, which puts up to a newton into the residual of fast motion.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...robot.model import RobotModel
from ..derivatives import DEFAULT, DerivativeOptions, savgol_derivatives
from .options import CompensationOptions, predict

MIN_SAMPLES = 500  # a stretch shorter than this tells nothing
OUTLIER_K = 5.0  # residuals beyond this many σ of an axis are a contact, not the motion
SIGNIFICANT_S = 1e-4  # a delay below this (or below 3 σ of its estimate) is not applied


@dataclass(frozen=True)
class DelayFit:
    """The wrench stream's lag behind the joints (s, wrench late positive), its standard error, the samples."""

    delay_s: float
    std_s: float
    samples: int

    @property
    def significant(self) -> bool:
        return abs(self.delay_s) > max(SIGNIFICANT_S, 3.0 * self.std_s)


def _spread(x: np.ndarray) -> np.ndarray:
    """Per axis, a robust σ of ``x`` (1.4826 × its median absolute deviation)."""
    mad = np.median(np.abs(x - np.median(x, axis=1, keepdims=True)), axis=1)
    return np.maximum(1.4826 * mad, 1e-9)[:, None]


def estimate_wrench_delay(model: RobotModel, stretch: dict | None, derivatives: DerivativeOptions,
                          options: CompensationOptions) -> DelayFit | None:
    """The delay that best explains a stretch of motion's residual (`motion_stretch`'s dict), or None.

    ``derivatives``: the filter the log is compensated with (a centred fit is used, whatever its causality:
    the estimate looks at a stretch whole).
    """
    if stretch is None or stretch["t"].size < MIN_SAMPLES:
        return None
    t, q, w = stretch["t"], stretch["q"], stretch["wrench"]
    dt = float(np.median(np.diff(t)))
    filt = replace(derivatives if derivatives.fixed else DEFAULT, causal=False)
    dq, ddq = savgol_derivatives(t, q, filt, None, dt, axis=-1, compiled=options.compiled)
    if stretch.get("dq") is not None:
        dq = stretch["dq"]
    grav, iner = predict(model, np.ascontiguousarray(q), np.ascontiguousarray(dq), np.ascontiguousarray(ddq),
                         replace(options, threads=1))
    p = grav + iner
    h = filt.half_width(dt)
    inner = slice(h + 1, t.size - h - 1)  # the filter's end fits are left out
    e = (w - p)[:, inner]
    rate = np.gradient(p, t, axis=1)[:, inner]
    parts = (grav[:, inner], iner[:, inner])
    keep = np.ones(e.shape[1], dtype=bool)
    d, den, sigma = 0.0, 0.0, _spread(e)
    for _ in range(3):
        ec, rc = _without_scales(e[:, keep], rate[:, keep], [x[:, keep] for x in parts])
        den = float(np.sum((rc / sigma) ** 2))
        if den <= 0.0:
            return None
        d = -float(np.sum(ec * rc / sigma**2)) / den
        fit = e + d * rate
        sigma = _spread(fit[:, keep])  # what the lag does not explain: noise and model error, axis by axis
        keep = np.all(np.abs(fit - np.median(fit[:, keep], axis=1, keepdims=True)) <= OUTLIER_K * sigma, axis=0)
        if keep.sum() < MIN_SAMPLES // 2:
            return None
    return DelayFit(d, float(np.sqrt(1.0 / den)), int(keep.sum()))


def _without_scales(e: np.ndarray, rate: np.ndarray, parts: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``e`` and ``rate`` with, per axis, what an offset and a scale of each part of the model's wrench
    (gravity, inertia) explain taken out: a model whose masses are off (a scale) is not taken for a lag,
    whose residual is along the rate (Frisch-Waugh: the shared lag is then fitted on what is left)."""
    out_e, out_r = np.empty_like(e), np.empty_like(rate)
    for a in range(e.shape[0]):
        X = np.column_stack([np.ones(e.shape[1]), *(x[a] for x in parts)])
        beta, *_ = np.linalg.lstsq(X, np.column_stack([e[a], rate[a]]), rcond=None)
        resid = np.column_stack([e[a], rate[a]]) - X @ beta
        out_e[a], out_r[a] = resid[:, 0], resid[:, 1]
    return out_e, out_r
