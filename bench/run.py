"""`make bench`: speed and accuracy figures, each beside a baseline run in the same process.

One module per section, run in this order:

- ``throughput.bench_startup``: the start-up of a command, short logs in numpy;
- ``kernel_rates``: base-wrench samples/s on one core against numpy, Pinocchio's per-sample Python loop
  and its C++ batch;
- ``throughput``: ``compensate`` end to end (Parquet to Parquet, against the code before) and the realistic
  log's rates against the Pinocchio loop;
- ``filters``: the derivative filter's ways of summing long windows, its accuracy/lag trade-off;
- ``streaming``: peak memory of a 1e7-sample log, a day-long 1 kHz stream, bags of growing length;
- ``localization``: MuJoCo recordings on the AUBO-i5 (beside the paper's one-sample method) and on the vendor
  meshes (beside bounding primitives);
- ``cells``: drift and payloads, a cabled cell commissioned by ``calibrate``, stamps a recorder put on;
- ``recordings``: MCAP decoding against mcap-ros2-support;
- ``online``: the filter tuned on the log, and the causal mode's alarm latency;
- ``overlap``: overlapping contacts separated, against separation off.

Run from the repository root: ``python bench/run.py [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sections, beside this file

from cells import bench_cabled_cell, bench_real_sensors, bench_recorder_stamps  # noqa: E402
from common import MODEL_PATH, _clock_ghz, _cpu_name, _vector_lanes  # noqa: E402
from filters import bench_derivatives, bench_filter_ways  # noqa: E402
from kernel_rates import bench_kernels  # noqa: E402
from live import bench_follow, bench_live  # noqa: E402
from localization import bench_localization, bench_mesh_localization  # noqa: E402
from online import bench_causal, bench_tuning  # noqa: E402
from overlap import bench_overlapping  # noqa: E402
from recordings import bench_mcap  # noqa: E402
from streaming import bench_fleet_stream, bench_mcap_stream, bench_memory  # noqa: E402
from throughput import bench_end_to_end, bench_realistic_compensate, bench_startup  # noqa: E402

from ftcollide.robot.load import load_model  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    args = parser.parse_args()
    model = load_model(MODEL_PATH)
    print(f"collide bench on {os.cpu_count()} cores of {_cpu_name()} ({_clock_ghz() or 0:.2f} GHz, "
          f"{_vector_lanes()} doubles a vector); model {model.name} ({model.total_mass:.2f} kg)")
    bench_startup()
    N = 100_000 if args.quick else 1_000_000
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bench_kernels(model, N)
        bench_end_to_end(model, N, tmp)
        bench_filter_ways(args.quick)
        bench_realistic_compensate(args.quick, tmp)
        bench_memory(200_000 if args.quick else 10_000_000, tmp)
    with tempfile.TemporaryDirectory() as d:
        bench_fleet_stream(0.25 if args.quick else 24.0, Path(d))
    bench_derivatives(model)
    bench_localization(model, args.quick)
    bench_mesh_localization(args.quick)
    bench_real_sensors(args.quick)
    bench_mcap(model, args.quick)
    bench_mcap_stream((5.0, 15.0) if args.quick else (10.0, 60.0))
    bench_tuning(args.quick)
    bench_causal(args.quick)
    bench_cabled_cell(args.quick)
    bench_overlapping(args.quick)
    bench_recorder_stamps(args.quick)
    bench_live(args.quick)
    bench_follow()
    print(f"\npeak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
