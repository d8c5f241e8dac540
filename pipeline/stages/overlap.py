"""Contacts that overlap in time: one detected event cut into the physical contacts it holds.

A base sensor sees only the sum of the wrenches on the arm, but the sum
changes in steps: while one contact is held steady, the onset of a second is
a new wrench on top of a known one, and the release of the first leaves the
second alone. Within an event, `split_event` looks for such steps: at each
sample, the mean residual (in noise σ per axis) over a window after it less
the mean over a window before it, with a short gap between them for the step
itself (``window_s``, ``gap_s``). A step is a local maximum of that jump
above ``k_step``, its force at least ``relative`` × the force before it, with both
windows steady (their scatter within ``steady_k`` σ plus ``steady_rel`` of
their level, on every axis: a held push turns with its link a little): a ramp,
a push that varies slowly, an impact, are never steady on both sides and are
not cut. Each step is matched to the contacts active before it: the end of
one (the jump undoes its force within ``match`` of it),
the same contact pressing harder or easing off (the jump is a multiple of
its wrench: the same line of action, ``same_line``, ``same_line_m``), or the beginning of a
new one (the jump is its wrench; the sum of two can be smaller than either).

Each contact is then located on a stretch where it is alone (what is left
after the other ended, or before the other began), else on the increment:
the stretch after its onset less the level held just before it
(`Part.level`). A step on a held contact after which the level is not steady
(a second contact that is not a step: an impact, a rising push) cannot be
separated: the event says so (`Split.reason`) and is located whole.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .options import OverlapOptions


@dataclass
class Part:
    """One physical contact of an event: its own span ``[start, end]``, the samples ``[lo, hi]`` it is located
    on, what is taken off those (``level``, 6, S: the other contacts' held wrench; zeros when alone), and
    the other parts it overlapped (indices into `Split.parts`)."""

    start: int
    end: int
    lo: int
    hi: int
    level: np.ndarray
    source: str  # "alone" or "increment"
    wrench: np.ndarray  # its wrench as the step showed it (6, S)
    others: list[int] = field(default_factory=list)


@dataclass
class Split:
    """The contacts an event holds (two or more), or none (``parts`` empty: one contact, or not separable,
    with ``reason`` then)."""

    parts: list[Part]
    reason: str | None = None
    steps: list[int] = field(default_factory=list)  # the samples where a contact began or ended


def _window_stats(z: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and scatter (6, n − size + 1) of every window of ``size`` samples (window k: samples k … k+size−1)."""
    c1 = np.concatenate([np.zeros((z.shape[0], 1)), np.cumsum(z, axis=1)], axis=1)
    c2 = np.concatenate([np.zeros((z.shape[0], 1)), np.cumsum(z * z, axis=1)], axis=1)
    mean = (c1[:, size:] - c1[:, :-size]) / size
    var = (c2[:, size:] - c2[:, :-size]) / size - mean**2
    return mean, np.sqrt(np.maximum(var, 0.0))


def _same_line(a: np.ndarray, b: np.ndarray, cos_min: float, apart_m: float) -> bool:
    """Whether two wrenches (6,) have one line of action: forces parallel or opposed within ``cos_min``, the
    lines (through ``f × m / |f|²``) within ``apart_m`` of each other."""
    fa, fb = a[:3], b[:3]
    na, nb = np.linalg.norm(fa), np.linalg.norm(fb)
    if na < 1e-9 or nb < 1e-9 or abs(float(fa @ fb)) < cos_min * na * nb:
        return False
    pa, pb = np.cross(fa, a[3:]) / na**2, np.cross(fb, b[3:]) / nb**2
    return bool(np.linalg.norm(np.cross(pb - pa, fa / na)) <= apart_m)


def split_event(t: np.ndarray, w: np.ndarray, sigma: np.ndarray, options: OverlapOptions,
                held_n: float = 0.0) -> Split:
    """Cut an event's residual ``w`` (6, n, S, its local baseline off) at times ``t`` into its contacts.

    ``sigma``: the residual's noise σ per axis (6,); ``held_n``: the force a held contact has at least (the
    detection's on-level: an event may begin a little before its contact does).
    """
    n = w.shape[1]
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    W = max(int(round(options.window_s / dt)), 3)
    g = max(int(round(options.gap_s / dt)), 1)
    if not options.enabled or n < 2 * (W + g) + 1:
        return Split([])
    sig = np.maximum(np.asarray(sigma, dtype=float), 1e-12)
    z = w / sig[:, None]
    mean, scatter = _window_stats(z, W)
    centres = np.arange(W + g, n - W - g + 1)
    before, after = mean[:, centres - g - W], mean[:, centres + g]
    allowed = options.steady_k + options.steady_rel * np.abs(mean)  # a held push turns with its link a little
    steady = np.all(scatter <= allowed, axis=0)
    steady_before, steady_after = steady[centres - g - W], steady[centres + g]
    jump = np.linalg.norm(after - before, axis=0)
    force_jump = np.linalg.norm((after - before)[:3] * sig[:3, None], axis=0)
    big = (jump >= options.k_step) & (force_jump >= options.relative * np.linalg.norm(before[:3] * sig[:3, None],
                                                                                       axis=0))
    # local maxima of the jump, one per step (the window's reach apart)
    reach = W + g
    order = np.argsort(-jump)
    taken = np.zeros(centres.size, dtype=bool)
    steps, unsteady = [], []
    for k in order:
        if jump[k] < options.k_step:
            break
        if not big[k] or taken[max(k - reach, 0):k + reach + 1].any():
            continue
        taken[k] = True
        if steady_before[k] and steady_after[k]:
            steps.append(k)
        elif steady_before[k] and np.linalg.norm(before[:, k]) >= options.k_step and \
                np.linalg.norm(after[:, k]) >= options.k_step:
            unsteady.append(k)
    if not steps:
        if unsteady:
            k = min(unsteady)
            return Split([], f"a change on top of a held contact at {t[centres[k]] - t[0]:.3f} s into the event "
                         "is not a step to a steady level (an impact or a rising push): the contacts are not "
                         "separated")
        return Split([])
    steps.sort()
    phys = lambda k, side: side[:, k] * sig  # noqa: E731 - a window mean back in N, N·m
    # the jump is as large wherever the gap holds the step: the step is where the residual first passes
    # halfway from the level before to the level after
    at = {}
    for k in steps:
        c = int(centres[k])
        d = after[:, k] - before[:, k]
        lo, hi = c - g, c + g + 1
        share = ((z[:, lo:hi] - before[:, k][:, None]).T @ d) / float(d @ d)
        past = np.flatnonzero(share >= 0.5)
        at[k] = lo + int(past[0]) if past.size else c
    calm = np.flatnonzero(steady[:max(int(centres[steps[0]]) - g - W + 1, 1)])  # the first contact, settled
    first_level = mean[:, calm[0]] * sig if calm.size else phys(steps[0], before)
    if np.linalg.norm(first_level[:3]) < held_n:  # the event began below the on-level: its first step is its onset
        first_level = phys(steps[0], after)
        steps = steps[1:]
    active: list[int] = [0]
    parts = [Part(0, n - 1, 0, 0, np.zeros(6), "alone", first_level)]
    kept = []
    for k in steps:
        c = at[k]
        delta = phys(k, after) - phys(k, before)
        ends: int | None = None
        best = options.match
        for j in active:  # forces only: in noise σ the moments would outweigh them by their lever arms
            own = parts[j].wrench[:3]
            miss = float(np.linalg.norm(delta[:3] + own)) / max(float(np.linalg.norm(own)), 1e-12)
            if miss <= best:
                ends, best = j, miss
        if ends is not None:
            parts[ends].end = c
            active.remove(ends)
            kept.append(k)
            continue
        if any(_same_line(delta, parts[j].wrench, options.same_line, options.same_line_m) for j in active):
            continue  # a held contact pressing harder or easing off: the same line of action, scaled
        if not active:
            return Split([], f"a step {t[c] - t[0]:.3f} s into the event after every contact begun in it had "
                         "ended: the contacts are not separated")
        parts.append(Part(c, n - 1, 0, 0, np.zeros(6), "alone", delta))
        active.append(len(parts) - 1)
        kept.append(k)
    steps = kept
    if len(parts) < 2:
        left = [phys(k, after) for k in steps if at[k] == parts[0].end]
        if parts[0].end < n - 1 and left and np.linalg.norm(left[0][:3]) >= held_n:
            return Split([], f"a contact ended {t[parts[0].end] - t[0]:.3f} s into the event while another held, "
                         "whose onset was no step to a steady level: the contacts are not separated")
        return Split([])
    cuts = sorted({0, n - 1, *(at[k] for k in steps)})
    for j, part in enumerate(parts):
        part.others = [i for i, other in enumerate(parts) if i != j and other.start < part.end
                       and part.start < other.end]
        alone = [(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)
                 if part.start <= a and b <= part.end and not any(parts[i].start <= a and b <= parts[i].end
                                                                 for i in part.others)]
        if alone:
            a, b = max(alone, key=lambda ab: ab[1] - ab[0])
            part.lo, part.hi = a + (g if a > 0 else 0), b - (g if b < n - 1 else 0)
        else:  # on top of others held: the stretch after its onset, less what they held just before
            nxt = min([c for c in cuts if c > part.start], default=n - 1)
            part.lo, part.hi, part.source = part.start + g, nxt - g, "increment"
            k = next(s for s in steps if at[s] == part.start)
            part.level = phys(k, before)
        if part.hi - part.lo < 2:
            return Split([], "a contact of the event has no stretch of its own long enough to locate: the "
                         "contacts are not separated")
    return Split(parts, steps=[at[k] for k in steps])
