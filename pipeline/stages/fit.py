"""Whether the model fits the arm in the log: the residual of the log against the sensor's noise, per axis.

A model that fits leaves a residual at the sensor's noise wherever nothing
touches the arm (1 to 1.5 times it on the bundled recordings, the
derivative filter's error included). A model of another arm, masses far
off, joint angles converted twice or not at all, or joints in another order
leave a residual tens to hundreds of times the noise as soon as the arm
moves: every later figure is then wrong, however plausible it looks.

The residual's spread is measured robustly (1.4826 times the median
absolute deviation), so the contacts, a minority of a log's samples, do
not count; the samples are every k-th of the log by index (k doubling as
the log grows), so the figure is the same for any chunking and the memory
bounded. The noise is detection's (`ftcollide.stages.detect`), measured at
rest at the log's start, with the reading's quantization added (step²/12):
at rest a coarse step hides the noise under one level, in motion the
prediction crosses the steps and their error shows in the residual.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.contract import WRENCH_COLUMNS
from ..base.errors import option

CAPACITY = 1 << 16  # samples kept at most
JOIN = 128  # small pieces are joined in runs of this many
MISFIT_RATIO = 3.0  # a residual this many times the noise on some axis: the model does not fit the arm
MAD_TO_SIGMA = 1.4826  # the median absolute deviation of a normal distribution, in its σ


@dataclass(frozen=True)
class ModelFit:
    """The residual's robust spread per axis against the noise (``ratio``), and whether that says misfit.

    Attributes:
        residual_sigma: (6,) the residual's robust σ over the log (N, N·m).
        noise_sigma: (6,) the sensor's noise σ at rest (N, N·m).
        samples: how many of the log's samples it was measured on.
        step: (6,) the reading's quantization step (N, N·m), or None when not known (a residual table).
        calibrated_on: what the model says it was calibrated on, for the warning ("" when it says nothing).
    """

    residual_sigma: np.ndarray
    noise_sigma: np.ndarray
    samples: int
    step: np.ndarray | None = None
    calibrated_on: str = ""

    @property
    def floor(self) -> np.ndarray:
        """The residual a fitting model leaves: the noise, and the quantization in motion (step / √12)."""
        q = np.zeros(6) if self.step is None else np.asarray(self.step, dtype=float)
        return np.sqrt(self.noise_sigma**2 + q**2 / 12.0)

    @property
    def ratio(self) -> np.ndarray:
        return self.residual_sigma / np.maximum(self.floor, 1e-12)

    @property
    def fits(self) -> bool:
        return bool(np.all(self.ratio <= MISFIT_RATIO))

    def as_dict(self) -> dict:
        """The record of summary.json's ``model_fit``."""
        axes = list(WRENCH_COLUMNS)
        return {"residual_sigma": dict(zip(axes, map(float, self.residual_sigma), strict=True)),
                "noise_sigma": dict(zip(axes, map(float, self.noise_sigma), strict=True)),
                "floor_sigma": dict(zip(axes, map(float, self.floor), strict=True)),
                "ratio": dict(zip(axes, (round(float(r), 2) for r in self.ratio), strict=True)),
                "worst_axis": axes[int(np.argmax(self.ratio))], "fits": self.fits, "samples": self.samples,
                "threshold": MISFIT_RATIO}

    def warning(self) -> str | None:
        """The warning for a model that does not fit (None when it does)."""
        if self.fits:
            return None
        order = np.argsort(-self.ratio)
        axes = ", ".join(f"{WRENCH_COLUMNS[k]} {self.ratio[k]:.3g}×" for k in order if self.ratio[k] > MISFIT_RATIO)
        calibrated = f"; this model was calibrated on {self.calibrated_on}" if self.calibrated_on else ""
        return (f"the model does not fit the arm in this log: its residual is {axes} the sensor's noise (robust "
                f"spread over the log against the noise at rest; a model that fits leaves about 1-1.5×), so "
                f"its events, points and forces are not to be trusted{calibrated}. Usual causes: a model of "
                "another arm, masses far off (collide calibrate on a contact-free log of this arm), joint angles "
                f"converted twice or not at all ({option('read.angles')}), joints in another order than the "
                "model's, or a wrong sensor mount or sign")


class FitTracker:
    """Every k-th residual sample of a log by index, folded in chunk by chunk (`fit` at the end)."""

    def __init__(self) -> None:
        self.every = 1
        self.seen = 0
        self.index: list[np.ndarray] = []
        self.values: list[np.ndarray] = []
        self.kept = 0

    def add(self, residual: np.ndarray) -> None:
        """(6, N) the next N samples of the residual."""
        n = residual.shape[1]
        first = (-self.seen) % self.every  # the first of these whose index is a multiple of `every`
        idx = np.arange(self.seen + first, self.seen + n, self.every)
        self.seen += n
        if idx.size:
            self.index.append(idx)
            self.values.append(residual[:, idx - (self.seen - n)].copy())
            self.kept += idx.size
            if len(self.index) >= 2 * JOIN and self.index[-JOIN].size < JOIN:  # a live stream's one-sample
                # pieces: the last JOIN of them joined, not held as tiny arrays each
                self.index[-JOIN:] = [np.concatenate(self.index[-JOIN:])]
                self.values[-JOIN:] = [np.concatenate(self.values[-JOIN:], axis=1)]
        while self.kept > CAPACITY:  # keep every other one: the indices stay multiples of `every`
            self.every *= 2
            idx = np.concatenate(self.index)
            values = np.concatenate(self.values, axis=1)
            keep = idx % self.every == 0
            self.index, self.values, self.kept = [idx[keep]], [values[:, keep]], int(keep.sum())

    def fit(self, noise_sigma: np.ndarray) -> ModelFit | None:
        """The `ModelFit` of what was folded in (None without enough samples to tell)."""
        if self.kept < 100:
            return None
        w = np.concatenate(self.values, axis=1)
        spread = MAD_TO_SIGMA * np.median(np.abs(w - np.median(w, axis=1, keepdims=True)), axis=1)
        return ModelFit(spread, np.asarray(noise_sigma, dtype=float), self.kept)
