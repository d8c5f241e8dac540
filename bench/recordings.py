"""MCAP decoding: messages a second, file to aligned arrays, beside mcap-ros2-support's decoder.

A section of `make bench` (bench/run.py).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from common import ROOT, best_rate


def bench_mcap(model, quick: bool) -> None:
    """MCAP decoding, file to aligned arrays, beside mcap-ros2-support's decoder on the same file."""
    sys.path.insert(0, str(ROOT / "tests"))
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from mcaplogs import write_mcap_ros2

    from ftcollide.io.mcap import load_mcap

    seconds = 30.0 if quick else 300.0
    t = np.arange(int(seconds * 1000)) / 1000.0
    w = np.array([0.7, 1.1, 0.9, 1.7, 2.1, 2.9])
    q = 0.8 * np.sin(np.outer(t, w))
    wrench = np.column_stack([np.sin(t * (k + 1)) for k in range(6)])
    names = list(model.joint_names)[::-1]  # the recorder's order, not the model's
    joints = [(t[i], names, q[i, ::-1], None) for i in range(0, t.size, 4)]  # 250 Hz
    wrenches = [(t[i], wrench[i]) for i in range(t.size)]  # 1 kHz
    print(f"\n## MCAP decoding ({len(joints):,} JointState at 250 Hz + {len(wrenches):,} WrenchStamped at 1 kHz, "
          "zstd chunks, written by mcap-ros2-support)")
    with tempfile.TemporaryDirectory() as d:
        path = write_mcap_ros2(Path(d) / "b.mcap", joints, wrenches)
        n = len(joints) + len(wrenches)
        log = load_mcap(path, model)  # warm: numba's framing pass compiles once (then cached on disk)
        ours = best_rate(lambda: load_mcap(path, model), n)
        t0 = time.perf_counter()
        count = 0
        with open(path, "rb") as fh:
            for _s, _c, _m, _decoded in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                count += 1
        theirs = count / (time.perf_counter() - t0)
        print(f"  collide (chunks + numpy decode + alignment, file to arrays, best of 3): {ours / 1e6:6.2f} M msgs/s")
        print(f"  mcap-ros2-support iter_decoded_messages (decode only, one pass):      {theirs / 1e6:6.3f} M msgs/s"
              f"   collide is {ours / theirs:.0f}x faster")
        print(f"  aligned samples: {log.t.size:,}")
