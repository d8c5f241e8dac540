"""The sensor's bias: the reading less the model over a rest window at the start; and its sign checked there."""

from __future__ import annotations

import numpy as np

from ...base.errors import InputError, option
from ...io.logs import LogChunk, ReadOptions
from ...io.source import Input
from ...robot.model import RobotModel
from .options import CompensationOptions
from .pieces import PieceCompensator, compensated_pieces, slice_chunk

REST_SPEED = 0.05  # rad/s: above this in the bias window, the robot is not at rest


def estimate_bias(
    source: Input, model: RobotModel, options: CompensationOptions, read: ReadOptions | None = None,
    chunk_rows: int = 8192, head: list[LogChunk] | None = None,
) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Mean of ``reading − model`` over the rest window at the start of the log.

    ``head``: the log's first chunks, already read (by the filter's tuning);
    the input is read again only when they do not cover the window.

    Raises:
        InputError: the log is shorter than the window.
    """
    path = source.name
    if head:
        found = bias_over(iter(_window_head(head, options)), path, model, options)
        if found is not None:
            return found
    with source.reader(model, read, chunk_rows) as reader:
        found = bias_over(reader, path, model, options)
    if found is None:
        raise InputError(path, "", f"a log longer than the {options.bias_window_s:g} s rest window used "
                         f"to estimate the sensor bias: shorten {option('compensation.bias_window_s')} or give "
                         f"{option('compensation.bias')}")
    return found


def _window_head(head: list[LogChunk], options: CompensationOptions) -> list[LogChunk]:
    """The first chunks cut to the bias window and a second beyond it, with room for the derivative
    window: the samples the bias is computed from, no more (a chunk may hold minutes)."""
    t0 = head[0].t[0]
    span = options.bias_window_s + 1.0 + 2 * (options.derivatives.window_s or 0.0)
    out = []
    for chunk in head:
        stop = int(np.searchsorted(chunk.t, t0 + span))
        out.append(chunk if stop == len(chunk) else slice_chunk(chunk, 0, stop))
        if stop < len(chunk):
            break
    return [c for c in out if len(c)]


def bias_over(chunks, path, model: RobotModel, options: CompensationOptions):
    """`estimate_bias` on these chunks: ``(bias, warnings, predicted)``, or None when they end inside the window."""
    pieces = PieceCompensator(model, options, source=str(path))
    warnings: list[str] = []
    parts: list[np.ndarray] = []  # the window's samples, summed once at the end: the same bits for any chunking
    model_parts: list[np.ndarray] = []
    t0 = None
    fast = 0.0
    covered = False
    for t, _q, dq, reading, grav, iner, _ddq, _ring in compensated_pieces(chunks, pieces):  # at rest: raw
        t0 = t[0] if t0 is None else t0
        inside = t < t0 + options.bias_window_s
        model_part = (grav if "gravity" in options.stages else 0) + \
            (iner if "inertia" in options.stages else 0)
        parts.append((reading - model_part)[:, inside])
        model_parts.append((grav + iner)[:, inside])
        fast = max(fast, float(np.abs(dq[:, inside]).max()) if inside.any() else 0.0)
        if not inside[-1]:
            covered = True
            break
    if not covered:
        return None
    if fast > REST_SPEED:
        warnings.append(f"the robot moves during the bias window (|dq| up to {fast:.3g} rad/s): "
                        "the bias absorbs any model error of that motion")
    bias, predicted = np.concatenate(parts, axis=1).mean(axis=1), np.concatenate(model_parts, axis=1).mean(axis=1)
    check_sign(path, model, bias, predicted, options)
    return bias, warnings, predicted



def check_sign(path, model: RobotModel, bias: np.ndarray, predicted: np.ndarray, options) -> None:
    """A reading whose sign is the model's opposite gives a 'bias' of twice the robot's weight: say so.

    With the other sign the reading fits the model within a small offset, as
    a real sensor's does (a few per cent of the weight), so the fit tells the
    two apart at rest, in any pose.
    """
    weight = model.total_mass * float(np.linalg.norm(model.gravity))
    if weight <= 0 or "gravity" not in options.stages:
        return
    reading = bias + predicted  # the mean reading, in the contract's sign as the model's sign makes it
    flipped = -reading - predicted
    if np.linalg.norm(bias[:3]) > 0.5 * weight and np.linalg.norm(flipped[:3]) < 0.25 * np.linalg.norm(bias[:3]):
        other = -model.sensor.sign
        raise InputError(path, f"the first {options.bias_window_s:g} s (robot at rest)",
                         f"a reading that fits the robot's weight: the force reads "
                         f"({reading[0]:+.1f}, {reading[1]:+.1f}, {reading[2]:+.1f}) N where the model gives "
                         f"({predicted[0]:+.1f}, {predicted[1]:+.1f}, {predicted[2]:+.1f}) N, which fits sign "
                         f"{other:+d} within {np.linalg.norm(flipped[:3]):.1f} N: the sensor reports the opposite "
                         f"sign; pass {option('sensor_sign', other)}")


