"""Checks of the reading against the model's wrench of the robot's own motion, folded in piece by piece.

`OffsetFit`: where the sensor's origin really is, from the moment residual.
`ScaleFit`: per axis, how strongly the reading follows the model (a negated
axis, a unit a thousand times off, a dead channel). Both fold in every
8th sample of the log by its index, so any chunking gives the same fit.
"""

from __future__ import annotations

import numpy as np

from ...base.contract import WRENCH_COLUMNS
from ...base.errors import option
from ...robot.model import RobotModel
from .sums_numpy import passes

OFFSET_GATE_N = 3.0  # samples whose residual force is above this are left out of the offset fit (contacts)
OFFSET_WARN_M = 0.005  # an offset this large, and well determined, is worth a warning
OFFSET_STRIDE = 8  # three unknowns: every 8th sample identifies them as well, for an eighth of the time




class OffsetFit:
    """Where the sensor's origin really is, from the moment residual of contact-free motion.

    A sensor whose origin sits at ``d`` from the one the model assumes reads
    the moment ``m − d × f``; the bias window absorbs ``d × f`` of the rest
    pose, so the residual moment is ``Δf × d`` with ``Δf`` the model's force
    minus the rest pose's. Least squares over the samples whose residual
    force is small (no contact) gives ``d`` and, from the moment noise, its
    standard error per axis: a robot at rest identifies nothing, the forces
    of its motion identify the components they are perpendicular to.
    """

    def __init__(self, f_rest: np.ndarray, compiled: bool = True) -> None:
        self.f_rest = np.asarray(f_rest, dtype=float)
        self.passes = passes(compiled)
        self.normal = np.zeros((3, 3))
        self.rhs = np.zeros(3)
        self.mm = 0.0
        self.n = 0

    def add(self, grav: np.ndarray, iner: np.ndarray, residual: np.ndarray, start: int = 0) -> None:
        """Fold in a piece whose first sample is the log's ``start``-th (its predicted gravity and inertia
        wrench, its residual): every `OFFSET_STRIDE`-th sample of the log, by its index, so any chunking
        folds in the same ones."""
        acc = np.zeros(14)  # normal (9), rhs (3), Σ|m|², count
        self.passes.offset_sums(grav, iner, residual, self.f_rest, (-start) % OFFSET_STRIDE, OFFSET_STRIDE,
                                OFFSET_GATE_N**2, acc)
        self.normal += acc[:9].reshape(3, 3)
        self.rhs += acc[9:12]
        self.mm += acc[12]
        self.n += int(acc[13])

    def solve(self) -> dict | None:
        """``{"offset_m", "std_m", "explained"}`` (S axes), or None with too few samples."""
        if self.n < 100:
            return None
        w, v = np.linalg.eigh(self.normal)
        good = w > 1e-9 * max(w.max(), 1e-300)
        inv = (v[:, good] / w[good]) @ v[:, good].T
        d = inv @ self.rhs
        sigma2 = max((self.mm - float(self.rhs @ d)) / max(3 * self.n - 3, 1), 0.0)
        std = np.sqrt(np.maximum(np.diag(inv), 0.0) * sigma2)
        std[np.diag(inv) <= 0] = np.inf
        explained = float(self.rhs @ d) / self.mm if self.mm > 0 else 0.0
        return {"offset_m": d.tolist(), "std_m": std.tolist(), "explained": explained}

    def warning(self, model: RobotModel) -> str | None:
        fit = self.solve()
        if fit is None:
            return None
        d, std = np.asarray(fit["offset_m"]), np.asarray(fit["std_m"])
        known = std < 0.002
        if fit["explained"] < 0.5 or not np.any(known & (np.abs(d) > OFFSET_WARN_M) & (np.abs(d) > 5 * std)):
            return None
        parts = ", ".join(f"{a} {1000 * d[k]:+.1f} ± {1000 * std[k]:.1f} mm" if known[k] else f"{a} not determined"
                          for k, a in enumerate("xyz"))
        T = np.asarray(model.sensor.T_B_S)
        return (f"the moment residual fits a sensor origin {parts} from the one the model gives "
                f"({', '.join(f'{1000 * v:.1f}' for v in T[:3, 3])} mm in B; explains {100 * fit['explained']:.0f} % "
                f"of the moment residual): check the sensor mount ({option('sensor_pose')})")


SCALE_STRIDE = 8  # every 8th sample of the log, by its index (any chunking folds in the same ones)
SCALE_OK = (0.5, 3.0)  # an axis whose fitted scale is outside is said (a payload carried gave 1.47)
SCALE_MOTION = (2.0, 2.0, 2.0, 0.2, 0.2, 0.2)  # N, N·m: the model's wrench must vary this much (std) to tell
SCALE_GATE = np.array([3.0, 3.0, 3.0, 0.3, 0.3, 0.3])  # N, N·m: a residual within this is no contact (`ScaleFit`)




class ScaleFit:
    """How strongly each axis of the reading follows the model's wrench as the robot moves.

    The reading less the bias is fitted, per axis, as ``s · p + c`` with ``p``
    the model's gravity and inertia wrench; the residual is the rest, so
    ``s = 1 + cov(residual, p) / var(p)``. A sensor in the contract's units,
    signs and mount, on a model with the right masses, gives ``s ≈ 1`` on
    every axis the motion moves; ``−1`` is an axis of the opposite sign, about
    1000 a unit a thousand times too small (mN, N·mm), 0 a channel that does
    not follow the robot, and anything far from 1 a model (or a scale) that is
    off. Between `SCALE_OK`'s bounds nothing is said: a payload the model does
    not carry (2 kg on this 10 kg arm, held for most of a log, gave up to 1.47)
    and a model somewhat off are the baseline tracker's and `calibrate`'s to
    tell. At rest, or on an axis the motion barely moves, nothing is
    determined and nothing is said.

    Contacts are left out without knowing where they are: where at least half
    of an axis's samples have a residual within `SCALE_GATE`, which no contact
    has, the model fits that axis and it is fitted on those; otherwise the
    axis is off by far, and all its samples are fitted (a gate would cut off
    the very samples that show by how much). The gate is fixed and the samples
    every `SCALE_STRIDE`-th of the log, so any chunking gives the same fit.
    """

    def __init__(self, compiled: bool = True) -> None:
        self.acc = np.zeros((6, 2, 6))
        self.passes = passes(compiled)

    def add(self, grav: np.ndarray, iner: np.ndarray, residual: np.ndarray, start: int = 0) -> None:
        """Fold in a piece whose first sample is the log's ``start``-th."""
        self.passes.scale_sums(grav, iner, residual, (-start) % SCALE_STRIDE, SCALE_STRIDE, SCALE_GATE, self.acc)

    def _sums(self) -> np.ndarray:
        """Per axis (6, 6) the sums of the samples within the gate, or of all where fewer than half are."""
        inside, every = self.acc[:, 0], self.acc.sum(axis=1)
        return np.where((inside[:, 4] >= 0.5 * every[:, 4])[:, None], inside, every)

    def scales(self) -> np.ndarray:
        """Per axis the fitted scale, NaN where the model's wrench varies too little to tell."""
        sums = self._sums()
        n = np.maximum(sums[:, 4], 1.0)
        mean_p = sums[:, 0] / n
        var_p = sums[:, 1] / n - mean_p**2
        cov = sums[:, 3] / n - mean_p * sums[:, 2] / n
        moved = (sums[:, 4] >= 100) & (var_p > np.square(SCALE_MOTION))
        return np.where(moved, 1.0 + cov / np.where(moved, var_p, 1.0), np.nan)

    def explained(self) -> np.ndarray:
        """Per axis the fraction of the residual's variance that a scale explains (``corr(e, p)²``)."""
        sums = self._sums()
        n = np.maximum(sums[:, 4], 1.0)
        var_p = sums[:, 1] / n - (sums[:, 0] / n) ** 2
        var_e = sums[:, 5] / n - (sums[:, 2] / n) ** 2
        cov = sums[:, 3] / n - sums[:, 0] / n * sums[:, 2] / n
        return cov**2 / np.maximum(var_p * var_e, 1e-300)

    def off_axes(self) -> frozenset[int]:
        """The axes whose fitted scale is outside `SCALE_OK`."""
        s = self.scales()
        return frozenset(k for k in range(6) if np.isfinite(s[k]) and not SCALE_OK[0] <= s[k] <= SCALE_OK[1])

    def warning(self, exclude: frozenset[int] = frozenset()) -> str | None:
        """The warning for the axes off, but those in ``exclude`` (`pose_and_scale_warnings`)."""
        s = self.scales()
        off = sorted(self.off_axes() - exclude)
        if not off:
            return None
        axes = ", ".join(f"{WRENCH_COLUMNS[k]} {s[k]:,.0f}×" if abs(s[k]) >= 100 else f"{WRENCH_COLUMNS[k]} {s[k]:.2f}×"
                         for k in off)
        hints = []
        if any(s[k] < -SCALE_OK[0] for k in off):
            hints.append(f"near −1 an axis of the opposite sign (the sensor's mount, {option('sensor_pose')})")
        if any(-SCALE_OK[0] <= s[k] < SCALE_OK[0] for k in off):
            hints.append("near 0 a channel that does not measure this axis, or a unit larger than N (kgf: 0.10, "
                         "lbf: 0.22)")
        if any(SCALE_OK[1] < s[k] <= 100 for k in off):
            hints.append("a few times 1 a scaled channel or a model far lighter than the robot (collide calibrate)")
        if any(s[k] > 100 for k in off):
            hints.append(f"near 1000 a unit a thousand times too small (mN for N: {option('read.force_unit', 'mN')}; "
                         f"N·mm for N·m: {option('read.moment_unit', 'Nmm')})")
        return (f"the reading follows the model's wrench of the robot's own motion by a scale far from 1 on "
                f"{axes} (fitted on the log's motion): {'; '.join(hints)}; the residual on those axes is not "
                "what contacts alone put there")


CLIP_SHARE = 1e-3  # of the range: a reading this near it is at it (a clipped channel, quantized, reads a step below)
STEP_SAMPLES = 4096  # samples of each axis the reading's step is estimated from when the model does not state it
STEP_CAP = 1e-2  # of the range: an estimated step above this is not a quantization step (too few distinct values)


class SaturationTracker:
    """Where a channel of the reading sat at the sensor's range (``sensor.range``, as the model or the
    command line states it), folded in chunk by chunk; `intervals` at the end.

    A channel sits at its range while it reads within one resolution step of it, or `CLIP_SHARE` of it if
    that is more: a sensor that clips at 250 N and then scales and quantizes its counts reads 249.99, not
    250. The step is the model's ``sensor.resolution``, else the reading's own, estimated on the log's first
    samples (the spacing of its distinct values).

    Without a stated range nothing is flagged: a flat top at a log's extreme is what a clipped channel
    shows, but also the top level of a quantized reading's hardest push, and every plateau of a
    noise-free one, so it cannot tell clipping on its own.
    """

    def __init__(self, stated: tuple[float, ...] | None, resolution: tuple[float, ...] | None = None) -> None:
        self.range = None if stated is None else np.asarray(stated, dtype=float)
        self.step = None if resolution is None else np.asarray(resolution, dtype=float)
        self.limit: np.ndarray | None = None  # known once the step is (the first chunk)
        self.runs: list[tuple[int, float, float]] = []
        self._open: list[list[float] | None] = [None] * 6  # a stretch at the range still open at a chunk's end

    def _limits(self, reading: np.ndarray) -> np.ndarray:
        """Per axis, the level from which a reading is at the range: the range less the larger of one step and
        `CLIP_SHARE` of it."""
        assert self.range is not None
        step = self.step if self.step is not None else np.array([reading_step(reading[a, :STEP_SAMPLES])
                                                                 for a in range(6)])
        step = np.minimum(step, STEP_CAP * self.range)
        return self.range - np.maximum(step, CLIP_SHARE * self.range)

    def add(self, t: np.ndarray, reading: np.ndarray) -> None:
        if self.range is None or not t.size:
            return
        if self.limit is None:
            self.limit = self._limits(reading)
        for a in range(6):
            at = np.abs(reading[a]) >= self.limit[a]
            edges = np.flatnonzero(np.diff(np.r_[0, at.astype(np.int8), 0]))
            still = self._open[a]
            if still is not None and not at[0]:
                self.runs.append((a, still[0], still[1]))
                still = None
            for lo, hi in zip(edges[0::2], edges[1::2], strict=True):
                span = [float(t[lo]), float(t[hi - 1])]
                if still is not None and lo == 0:
                    span[0] = still[0]
                    still = None
                if hi == t.size:
                    still = span  # it may go on in the next chunk
                else:
                    self.runs.append((a, span[0], span[1]))
            self._open[a] = still

    def intervals(self) -> list[tuple[int, float, float]]:
        """``(axis, t_start, t_end)`` of every stretch a channel sat at the range."""
        for a in range(6):
            still = self._open[a]
            if still is not None:
                self.runs.append((a, still[0], still[1]))
                self._open[a] = None
        return sorted(self.runs, key=lambda r: r[1])


def reading_step(x: np.ndarray) -> float:
    """The quantization step of a channel's reading: the median spacing of its distinct values (0 when it has
    fewer than three: nothing to tell)."""
    values = np.unique(x[np.isfinite(x)])
    if values.size < 3:
        return 0.0
    return float(np.median(np.diff(values)))


POSE_STRIDE = 8  # every 8th sample of the log, by its index (any chunking folds in the same ones)
POSE_GATE = np.array([15.0, 15.0, 15.0, 1.5, 1.5, 1.5])  # N, N·m: a cable's pull is within, a push beyond
POSE_WARN = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1])  # N, N·m: a pose-borne residual this large is said
POSE_EXPLAINED = 0.5  # ... when it is at least this fraction of the axis's residual


class PoseFit:
    """Whether the residual follows the robot's pose: a cable, hose or dress pack the model does not hold.

    The residual of every `POSE_STRIDE`-th sample within `POSE_GATE` (pushes
    and impacts are beyond it; a cable's few newtons are not) is fitted, per
    axis, by a constant and the joints' cosines and sines (the degree-1 cell
    basis, `ftcollide.robot.cell`). A fitted part of `POSE_WARN` or more that
    explains `POSE_EXPLAINED` of the axis's variance is what a cell term
    holds: `collide calibrate` on a contact-free log of the cell fits one.
    A model that has a cell term is checked all the same (what is left).
    """

    def __init__(self) -> None:
        self.normal = np.zeros((0, 0))  # sized by the first piece's joints
        self.rhs = np.zeros((0, 6))
        self.ee = np.zeros(6)
        self.sum = np.zeros(6)
        self.n = 0

    def add(self, q: np.ndarray, residual: np.ndarray, start: int = 0) -> None:
        """Fold in a piece (joints (n, N), residual (6, N)) whose first sample is the log's ``start``-th."""
        first = (-start) % POSE_STRIDE
        e = residual[:, first::POSE_STRIDE]
        inside = (np.abs(e) < POSE_GATE[:, None]).all(axis=0)
        count = int(np.count_nonzero(inside))
        if not count:
            return
        qq = q[:, first::POSE_STRIDE]
        if count < inside.size:
            e, qq = e[:, inside], qq[:, inside]
        n = qq.shape[0]
        phi = np.empty((2 * n + 1, count))  # the degree-1 cell basis: 1, cos q, sin q
        phi[0] = 1.0
        np.cos(qq, out=phi[1:n + 1])
        np.sin(qq, out=phi[n + 1:])
        e = np.ascontiguousarray(e)
        if not self.n:
            self.normal, self.rhs = np.zeros((phi.shape[0],) * 2), np.zeros((phi.shape[0], 6))
        self.normal += phi @ phi.T
        self.rhs += phi @ e.T
        self.ee += np.einsum("ij,ij->i", e, e)
        self.sum += e.sum(axis=1)
        self.n += e.shape[1]

    def explained(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Per axis the RMS of the pose-borne part (constant removed) and the fraction of variance it explains."""
        if self.n < 500:
            return None
        coef = np.linalg.lstsq(self.normal, self.rhs, rcond=None)[0]  # (terms, 6)
        mean = self.sum / self.n
        var = np.maximum(self.ee / self.n - mean**2, 1e-300)
        fitted = np.einsum("ta,ta->a", coef, self.rhs) / self.n - mean**2  # variance of the fitted part
        fitted = np.clip(fitted, 0.0, var)
        return np.sqrt(fitted), fitted / var

    def axes(self) -> frozenset[int]:
        """The axes whose residual follows the pose."""
        got = self.explained()
        if got is None:
            return frozenset()
        rms, share = got
        return frozenset(k for k in range(6) if rms[k] >= POSE_WARN[k] and share[k] >= POSE_EXPLAINED)

    def warning(self, has_cell: bool, exclude: frozenset[int] = frozenset()) -> str | None:
        """The warning for the axes that follow the pose, but those in ``exclude`` (`pose_and_scale_warnings`)."""
        got = self.explained()
        off = sorted(self.axes() - exclude)
        if got is None or not off:
            return None
        rms, share = got
        axes = ", ".join(f"{WRENCH_COLUMNS[k]} {rms[k]:.2f} {'N' if k < 3 else 'N·m'} rms "
                         f"({100 * share[k]:.0f} % of it)" for k in off)
        what = "what the model's cell term leaves" if has_cell else "the model has no cell term"
        return (f"the residual follows the robot's pose on {axes}: a cable, hose or dress pack pulling, or masses "
                f"the model lacks ({what}); `collide calibrate` on a contact-free log of this cell fits a cell term "
                "with the parameters")


def pose_and_scale_warnings(scales: ScaleFit | None, poses: PoseFit | None, has_cell: bool
                            ) -> tuple[str | None, str | None]:
    """The scale check's warning and the pose check's, an axis both would name given by the one that explains
    more of its residual: a cable's pull can follow the model's wrench, and a negated axis is pose-borne in
    part (on a cabled cell the scale alone had read mz −1.80×, "an axis of the opposite sign")."""
    scale_off = frozenset() if scales is None else scales.off_axes()
    pose_axes = frozenset() if poses is None else poses.axes()
    both = scale_off & pose_axes
    pose_better: frozenset[int] = frozenset()
    if both and scales is not None and poses is not None:
        fit = poses.explained()
        assert fit is not None  # it named axes
        by_scale = scales.explained()
        pose_better = frozenset(k for k in both if fit[1][k] > by_scale[k])
    return (None if scales is None else scales.warning(pose_better),
            None if poses is None else poses.warning(has_cell, both - pose_better))
