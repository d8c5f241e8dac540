"""The numba pass that frames the records of a decompressed MCAP chunk (`ftcollide.io.mcap_records`)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _record_length(buf, p, n):  # pragma: no cover - compiled
    """Length of the record at ``p``, or -1 where a damaged length (negative, past the end) ends framing."""
    length = np.int64(0)
    for k in range(8):
        length |= np.int64(buf[p + 1 + k]) << (8 * k)
    if length < 0 or length > n - p - 9:
        return -1
    return length


@njit(cache=True)
def frame(buf, want):  # pragma: no cover - compiled
    """Message records of a decompressed chunk: channel, log time, payload offset and length."""
    n = buf.shape[0]
    p = 0
    count = 0
    # first pass: count, so the outputs are allocated once
    while p + 9 <= n:
        length = _record_length(buf, p, n)
        if length < 0:
            break
        if buf[p] == 5 and length >= 22:
            count += 1
        p += 9 + length
    chan = np.empty(count, np.int64)
    times = np.empty(count, np.int64)
    offs = np.empty(count, np.int64)
    lens = np.empty(count, np.int64)
    p = 0
    i = 0
    while p + 9 <= n and i < count:
        length = _record_length(buf, p, n)
        if length < 0:
            break
        if buf[p] == 5 and length >= 22:
            c = np.int64(buf[p + 9]) | (np.int64(buf[p + 10]) << 8)
            t = np.int64(0)
            for k in range(8):
                t |= np.int64(buf[p + 15 + k]) << (8 * k)
            chan[i] = c
            times[i] = t
            offs[i] = p + 31
            lens[i] = length - 22
            i += 1
        p += 9 + length
    keep = np.zeros(count, np.bool_)
    for j in range(count):
        for w in want:
            if chan[j] == w:
                keep[j] = True
    return chan[keep], times[keep], offs[keep], lens[keep]


@njit(cache=True)
def definition_records(buf):  # pragma: no cover - compiled
    """Offsets and lengths of the Schema (0x03) and Channel (0x04) records inside a chunk."""
    n = buf.shape[0]
    p = 0
    out_o = []
    out_l = []
    while p + 9 <= n:
        length = _record_length(buf, p, n)
        if length < 0:
            break
        if buf[p] == 3 or buf[p] == 4:
            out_o.append(p)
            out_l.append(length)
        p += 9 + length
    return out_o, out_l
