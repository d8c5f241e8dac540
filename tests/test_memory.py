"""`retain_freed_memory`: chunk-sized buffers are reused, not returned to the kernel and faulted in again."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import ROOT

CHILD = """
import resource, sys
sys.path.insert(0, {root!r})
import numpy as np
from ftcollide.base.memory import retain_freed_memory
if {retain}:
    assert retain_freed_memory()
def chunk():  # what one chunk of a stream allocates: several 8 MB arrays, then all freed
    arrays = [np.ones(1 << 20) for _ in range(8)]
    return sum(float(a[-1]) for a in arrays)
chunk()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    chunk()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def faults(retain: bool) -> int:
    code = CHILD.format(root=str(ROOT), retain=retain)
    return int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_freed_chunks_are_reused_without_page_faults():
    default, retained = faults(False), faults(True)
    # 20 chunks of 64 MiB: glibc's default gives back what it trims and faults it in again
    # (measured here: 4 k pages, 16 MiB, per chunk); kept, the heap is reused as it is (0)
    assert default > 20 * 2000
    assert retained < 200
