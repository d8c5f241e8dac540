"""Two hands on the arm: overlapping contacts separated, against the same runs with separation off.

A section of `make bench` (bench/run.py).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from common import MODEL_PATH

from ftcollide.robot.load import load_model


def bench_overlapping(quick: bool) -> None:
    """Two hands on the arm: pairs of pushes that overlap in time, each to be its own event at its own point;
    against the same runs with separation turned off (one event a pair, as before it existed)."""
    import dataclasses
    import json

    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ftcollide.options import RunOptions
    from ftcollide.run import run_pipeline
    from ftcollide.sim.campaigns import overlapping_pairs
    from ftcollide.stages.options import LocateOptions, OverlapOptions

    model = load_model(MODEL_PATH)
    seeds = (0,) if quick else (0, 1, 2)
    print(f"\n## Overlapping contacts: 12 pairs (the second push 0.4-0.9 s after the first, overlapping it by "
          f"0.4-1.0 s, on another link) and 8 single pushes a recording, slow motion and holds; seeds {seeds}")
    print("| separation | pairs separated | pair error median / p95 mm | singles median mm | false alarms |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        runs = []
        for seed in seeds:
            rec, groups = overlapping_pairs(model, 12, 8, seed=seed)
            log = tmp / f"pairs{seed}.parquet"
            pq.write_table(pa.table(rec.columns), log)
            pd.DataFrame(rec.truth).to_csv(tmp / f"truth{seed}.csv", index=False)
            runs.append((log, tmp / f"truth{seed}.csv", groups))
        for label, enabled in (("off (baseline)", False), ("on", True)):
            options = RunOptions(locate=dataclasses.replace(LocateOptions(), overlap=OverlapOptions(enabled=enabled)))
            separated, pairs, pair_err, single_err, false_alarms = 0, 0, [], [], 0
            for log, truth, groups in runs:
                out = tmp / f"out-{enabled}"
                run_pipeline(log, model, out, truth=truth, options=options)
                doc = json.loads((out / "events.json").read_text())
                false_alarms += json.loads((out / "summary.json").read_text())["false_alarms"]
                by_truth = {e["truth_id"]: e for e in doc["events"] if e.get("truth_id")}
                for group in groups:
                    errs = [by_truth.get(c.id, {}).get("distance_error") for c in group]
                    errs = [np.inf if x is None else x for x in errs]
                    if len(group) == 2:
                        pairs += 1
                        separated += all(x <= 0.01 for x in errs)
                        pair_err += errs
                    else:
                        single_err += errs
            finite = [x for x in pair_err if np.isfinite(x)]
            print(f"| {label} | {separated} of {pairs} | {1000 * np.median(finite):.2f} / "
                  f"{1000 * np.percentile(finite, 95):.1f} ({len(pair_err) - len(finite)} unmatched) | "
                  f"{1000 * np.median(single_err):.2f} | {false_alarms} |")
