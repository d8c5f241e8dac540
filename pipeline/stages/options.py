"""Every stage's options, one frozen dataclass each, the defaults declared here once.

Light on purpose (nothing but the standard library and the package's errors): the command line reads
its flags' defaults from these classes when it starts, before any stage is imported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from ..base.contract import STAGES
from ..base.errors import OptionError, check_number, option

MAX_WINDOW_S = 60.0  # the longest derivative window (s)
BASELINE_MODES = ("track", "constant")
# a log shorter than this is compensated in plain numpy: loading numba and its cached kernels (0.9 s) costs more
# than its samples do there (docs/measured.md, "Start-up")
COMPILED_MIN_SAMPLES = 50_000


@dataclass(frozen=True)
class DerivativeOptions:
    """Window (s) and polynomial order of the Savitzky–Golay fit; None where the log is to choose.

    Attributes:
        window_s: the fit's span (s); None: tuned on the log (`ftcollide.stages.tuning`).
        order: the polynomial's order; None: tuned on the log.
        causal: fit on past samples only and evaluate at the newest one (no look-ahead).
    """

    window_s: float | None = None
    order: int | None = None
    causal: bool = False

    def __post_init__(self) -> None:
        if self.window_s is not None:
            check_number("derivatives.window_s", self.window_s, 0.0, MAX_WINDOW_S, above=True, what="s")
        if self.order is not None:
            check_number("derivatives.order", self.order, 2, 9, integer=True, what="ddq needs a quadratic at least")

    @property
    def fixed(self) -> bool:
        """Whether both the window and the order are given (nothing to tune)."""
        return self.window_s is not None and self.order is not None

    def half_width(self, dt: float) -> int:
        """Half the window in samples for a sample period ``dt`` (at least ``order``-wide).

        Raises:
            ValueError: the window or the order is still to be tuned.
        """
        if self.window_s is None or self.order is None:
            raise ValueError("the derivative window and order are tuned first (ftcollide.stages.tuning)")
        # the small offset keeps a window of exactly 2h+0.5 samples from flipping with round-off
        h = int(math.floor(0.5 * self.window_s / dt + 0.5 + 1e-9))
        return max(h, (self.order + 2) // 2)

    def describe(self) -> str:
        """``"Savitzky-Golay, 0.05 s, order 3"`` (with ``causal`` when it is)."""
        kind = "causal Savitzky-Golay" if self.causal else "Savitzky-Golay"
        return f"{kind}, {self.window_s:g} s, order {self.order}"


@dataclass(frozen=True)
class CompensationOptions:
    """How to compensate.

    Attributes:
        stages: which of ``bias``, ``gravity``, ``inertia`` to subtract.
        bias: a known sensor offset (6 values in S, contract sign); estimated when None.
        bias_window_s: length of the rest window at the start used to estimate the bias.
        derivatives: the Savitzky–Golay window, order and causality for missing ``dq``/``ddq``
            (a window or order left None is tuned on the log: `ftcollide.stages.tuning`).
        backend: ``"auto"``: compiled code (numba) where the model allows, but plain numpy for a log of fewer
            than `COMPILED_MIN_SAMPLES` samples in a process that has not loaded numba yet (loading it costs
            more than such a log's samples; the two agree to 10⁻¹¹ N); ``"numba"``: compiled always;
            ``"numpy"``: never (numba is not loaded).
        threads: threads for the compiled kernel.
    """

    stages: tuple[str, ...] = STAGES
    bias: tuple[float, ...] | None = None
    bias_window_s: float = 0.5
    derivatives: DerivativeOptions = field(default_factory=DerivativeOptions)
    backend: str = "auto"
    threads: int = 1

    def __post_init__(self) -> None:
        unknown = [s for s in self.stages if s not in STAGES]
        if unknown:
            raise OptionError("compensation.stages", f"stages among {', '.join(STAGES)}, got {', '.join(unknown)}")
        if self.bias is not None and len(self.bias) != 6:
            raise OptionError("compensation.bias", "six values fx fy fz mx my mz (N, N·m)")
        for v in self.bias or ():
            check_number("compensation.bias", v, what="N, N·m")
        check_number("compensation.bias_window_s", self.bias_window_s, 0.0, above=True, what="s")
        check_number("compensation.threads", self.threads, 1, 256, integer=True)
        if self.backend not in ("auto", "numba", "numpy"):
            raise OptionError("compensation.backend", f"auto, numba or numpy, got {self.backend!r}")

    @property
    def compiled(self) -> bool:
        """Whether the filter and the per-sample passes run compiled (numba)."""
        return self.backend != "numpy"

    def for_log(self, samples: int | None) -> CompensationOptions:
        """These options for a log of about ``samples`` samples (None: not known): ``"auto"`` becomes
        ``"numpy"`` for a short one, unless this process has loaded numba already (then the compiled code
        costs nothing more to start and is faster at any length)."""
        import sys

        if self.backend == "auto" and samples is not None and samples < COMPILED_MIN_SAMPLES \
                and "numba" not in sys.modules:
            return replace(self, backend="numpy")
        return self


@dataclass(frozen=True)
class DetectionOptions:
    """How events are found.

    Attributes:
        threshold_n: absolute on-level of ``|f|`` (N); automatic (``k_on σ_F``) when None.
        threshold_off_n: absolute off-level (N); ``k_off σ_F``, or half the on-level, when None.
        k_on, k_off: the automatic levels in units of the force noise ``σ_F``.
        band_k: the noise band the onset is refined back to, in units of ``σ_F``.
        moment_threshold_nm: also trigger on the moment norm above this (N·m).
        min_duration_s: least time above the on-level for an event.
        merge_gap_s: runs closer than this are one event.
        quiet_window_s: contact-free window at the start where noise is measured.
        noise: per-axis noise σ (fx..mz; N, N·m) when known; measured when None.
    """

    threshold_n: float | None = None
    threshold_off_n: float | None = None
    k_on: float = 8.0
    k_off: float = 4.0
    band_k: float = 2.5
    moment_threshold_nm: float | None = None
    min_duration_s: float = 0.005
    merge_gap_s: float = 0.05
    quiet_window_s: float = 0.5
    noise: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.threshold_n is not None:
            check_number("detection.threshold_n", self.threshold_n, 0.0, above=True, what="N")
        if self.threshold_off_n is not None:
            check_number("detection.threshold_off_n", self.threshold_off_n, 0.0, above=True, what="N")
            on = self.threshold_n
            if on is not None and self.threshold_off_n > on:
                raise OptionError("detection.threshold_off_n", "an off-level at most the on-level "
                                  f"{option('detection.threshold_n')} {on:g} N, got {self.threshold_off_n:g} N")
        check_number("detection.k_on", self.k_on, 0.0, above=True)
        check_number("detection.k_off", self.k_off, 0.0, above=True)
        if self.k_off > self.k_on:
            raise OptionError("detection.k_off",
                              f"at most {option('detection.k_on')} ({self.k_on:g}), got {self.k_off:g}")
        check_number("detection.band_k", self.band_k, 0.0, above=True)
        if self.moment_threshold_nm is not None:
            check_number("detection.moment_threshold_nm", self.moment_threshold_nm, 0.0, above=True, what="N·m")
        check_number("detection.min_duration_s", self.min_duration_s, 0.0, what="s")
        check_number("detection.merge_gap_s", self.merge_gap_s, 0.0, what="s")
        check_number("detection.quiet_window_s", self.quiet_window_s, 0.0, above=True, what="s")
        if self.noise is not None:
            if len(self.noise) != 6:
                raise OptionError("detection.noise", "six standard deviations fx fy fz mx my mz")
            for v in self.noise:
                check_number("detection.noise", v, 0.0, above=True, what="N, N·m")


@dataclass(frozen=True)
class OverlapOptions:
    """How an event is cut into the contacts that overlap in it, by their lines of action
    (`ftcollide.stages.overlap`).

    Attributes:
        enabled: look for more than one contact within an event at all.
        window_s: the windows the residual's rank is measured over (short: a moving link's line barely turns).
        strong_k: samples whose force exceeds this many σ (and half the on-level) are fitted.
        single_k: an event is one contact when a point fixed in a link explains it within this many σ per
            degree of freedom left (the noise alone leaves 1).
        fit_k, fit_rel: an explanation fits when its rms residual (σ per degree of freedom left) is within this
            many σ plus this share of the event's rms wrench (what a slowly moving link, and the model's own
            errors, leave).
        gain: an event that one point explains within ``fit_k``/``fit_rel`` is cut only when two or three
            contacts explain it this many times better, ...
        distinct: ... and their magnitudes come and go apart (no two correlated above this).
        rank_k, rank_rel: a window's direction counts when its singular value (per sample, in σ) is above this,
            and above this share of the first.
        second_k: a window's second direction gives two lines when it is at least this strong (σ).
        pure_tol: a window of rank 1 is one contact alone when its pitch (|f·m| / |f||m|, whitened) is within
            this (a steady sum of two is rank 1 but not pure).
        same_line: lines of windows are one contact's when their whitened wrenches' |cos| is above this.
        min_windows: a contact is a line seen in at least this many windows.
    """

    enabled: bool = True
    window_s: float = 0.1
    strong_k: float = 3.0
    single_k: float = 1.1
    fit_k: float = 1.6
    fit_rel: float = 0.005
    gain: float = 1.1
    distinct: float = 0.95
    rank_k: float = 3.0
    rank_rel: float = 0.01
    second_k: float = 8.0
    pure_tol: float = 0.02
    same_line: float = 0.995
    min_windows: int = 2

    def __post_init__(self) -> None:
        check_number("locate.overlap.window_s", self.window_s, 0.0, above=True, what="s")
        for name in ("strong_k", "single_k", "fit_k", "gain", "rank_k", "second_k"):
            check_number(f"locate.overlap.{name}", getattr(self, name), 0.0, above=True)
        for name in ("fit_rel", "rank_rel", "pure_tol"):
            check_number(f"locate.overlap.{name}", getattr(self, name), 0.0)
        check_number("locate.overlap.same_line", self.same_line, 0.0, 1.0)
        check_number("locate.overlap.distinct", self.distinct, 0.0, 1.0)
        check_number("locate.overlap.min_windows", self.min_windows, 1, integer=True)


@dataclass(frozen=True)
class LocateOptions:
    """How contact points are chosen.

    Attributes:
        contact: ``"push"`` (first entry along the force) or ``"pull"`` (last exit).
        plateau: samples with ``|f| ≥ plateau × peak`` form the event's wrench.
        min_force_n: below this the force is too small to locate.
        max_pitch_m: above this ``|λ|`` the wrench is not a single point contact.
        miss_tolerance_m: how far the line may pass from every surface and still get a point.
        draws: Monte Carlo draws for the uncertainty (0 to skip).
        seed: of the Monte Carlo draws (reruns give the same bytes).
        overlap: how an event holding two contacts at once is cut into them (`OverlapOptions`).
    """

    contact: str = "push"
    plateau: float = 0.7
    min_force_n: float = 3.0
    max_pitch_m: float = 0.05
    miss_tolerance_m: float = 0.02
    draws: int = 200
    seed: int = 0
    overlap: OverlapOptions = field(default_factory=OverlapOptions)

    def __post_init__(self) -> None:
        if self.contact not in ("push", "pull"):
            raise OptionError("locate.contact", f"push or pull, got {self.contact!r}")
        check_number("locate.plateau", self.plateau, 0.0, 1.0, above=True, what="a fraction of the peak")
        check_number("locate.min_force_n", self.min_force_n, 0.0, what="N")
        check_number("locate.max_pitch_m", self.max_pitch_m, 0.0, above=True, what="m")
        check_number("locate.miss_tolerance_m", self.miss_tolerance_m, 0.0, what="m")
        check_number("locate.draws", self.draws, 0, 100_000, integer=True)


@dataclass(frozen=True)
class BaselineOptions:
    """How the baseline is followed.

    Attributes:
        mode: ``"track"`` (follow the drift, tell steps and payloads from contacts) or ``"constant"``
            (the bias of the start holds for the whole log).
        tau_s: time constant of the tracking average.
        k: the contact-free band, in noise σ of the force and moment norms.
        hold_s: how long the residual must be back inside the band before it feeds the average again.
        max_contact_s: a stretch outside the band this long is looked at as a step or a payload.
        payload_link: the link a payload rides on (default: the last revolute joint's child).
    """

    mode: str = "track"
    tau_s: float = 2.0
    k: float = 3.0
    hold_s: float = 0.25
    max_contact_s: float = 10.0
    payload_link: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in BASELINE_MODES:
            raise OptionError("baseline.mode", f"one of {', '.join(BASELINE_MODES)}, got {self.mode!r}")
        for name, value in (("baseline.tau_s", self.tau_s), ("baseline.max_contact_s", self.max_contact_s),
                            ("baseline.hold_s", self.hold_s)):
            check_number(name, value, 0.0, above=True, what="s")
        check_number("baseline.k", self.k, 0.0, above=True)


CELL_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class CalibrationOptions:
    """How the parameters are fitted.

    Attributes:
        regularization: ridge weight toward the nominal parameters, relative to the data
            (per column, scaled by the column's norm): unseen directions stay nominal.
        outlier_k: samples whose weighted residual norm exceeds this many robust σ are
            dropped and the fit repeated (a stray contact must not poison the fit).
        stride: use every k-th sample (neighbouring samples at 1 kHz add little).
        with_bias: fit the constant sensor bias too.
        cell: fit a cell term with the parameters (`ftcollide.robot.cell`: what cables and hoses
            add as a function of the pose): ``auto`` keeps it when it takes at least
            ``cell_gain`` of the residual off some axis, ``on`` always, ``off`` never.
        cell_degree: the cell term's degree in the joints' cosines and sines (1 or 2).
        cell_gain: the fraction of an axis's residual RMS the cell term must remove to be kept (``auto``).
    """

    regularization: float = 1e-9
    outlier_k: float = 5.0
    stride: int = 5
    with_bias: bool = True
    max_rounds: int = 6
    cell: str = "auto"
    cell_degree: int = 1
    cell_gain: float = 0.1

    def __post_init__(self) -> None:
        check_number("calibration.regularization", self.regularization, 0.0)
        check_number("calibration.outlier_k", self.outlier_k, 0.0, above=True)
        check_number("calibration.stride", self.stride, 1, integer=True)
        if self.cell not in CELL_MODES:
            raise OptionError("calibration.cell", f"one of {', '.join(CELL_MODES)}, got {self.cell!r}")
        if self.cell_degree not in (1, 2):
            raise OptionError("calibration.cell_degree", f"1 or 2, got {self.cell_degree!r}")
        check_number("calibration.cell_gain", self.cell_gain, 0.0)
