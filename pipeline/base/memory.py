"""Keep freed memory in the process during a streaming run.

A streaming pass allocates the same chunk-sized arrays (tens of MB) for
every chunk and frees them again. With glibc's defaults, freed blocks above
the dynamic trim threshold go back to the kernel at once, so the next chunk
faults the same amount in afresh: page faults and zeroed pages on every
chunk, in ``sys`` time. On a virtual machine that hands freed pages back to
its host (virtio-balloon free page reporting) each of those faults is a
host fault, and compensation ran at a third to a half of its speed
(docs/measured.md, "The residual table's encoding and the allocator").

`retain_freed_memory` tells glibc to keep what it frees (a fixed mmap
threshold of 32 MB, and no trimming below 2 GiB), so a process's footprint is its peak,
reused from chunk to chunk. Peak memory is unchanged; memory is returned when
the process ends. It also keeps every thread on one malloc arena: the reader,
derivative and writer threads each had their own and each kept its own peak
(one arena peaks lower at the same speed: a few hundred allocations per
chunk do not contend). It is called by the command line and by batch workers,
not on import: a library should not retune its host process unasked.
Elsewhere than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from functools import lru_cache

# glibc's mallopt parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8
MMAP_THRESHOLD = 32 << 20  # glibc's ceiling on 64-bit; larger blocks are mapped whatever is asked
TRIM_THRESHOLD = 2**31 - 1  # mallopt takes an int: trim only above 2 GiB of free heap top


@lru_cache(maxsize=1)
def retain_freed_memory() -> bool:
    """Ask glibc to reuse freed memory instead of returning it; True when it took effect."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others without mallopt
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
    ok &= mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    ok &= mallopt(M_ARENA_MAX, 1) == 1  # before the threads start: they would each take an arena
    return bool(ok)
