"""Hands on the arm: overlapping contacts separated by their lines of action, per edge length, and contacts
that must never be cut (a push pressing harder, turning, a hung weight swaying, an impact).

A section of `make bench` (bench/run.py). Every recording is MuJoCo's.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from common import MODEL_PATH

from ftcollide.robot.load import load_model

EDGES = {"step": None, "40 ms": (0.04, 0.04), "100 ms": (0.1, 0.1), "300 ms": (0.3, 0.3)}


def _run(model, rec, tmp: Path, name: str, options=None):
    from ftcollide.options import RunOptions
    from ftcollide.run import run_pipeline
    from ftcollide.stages.options import LocateOptions

    log = tmp / f"{name}.parquet"
    pq.write_table(pa.table(rec.columns), log)
    pd.DataFrame(rec.truth).to_csv(tmp / f"{name}.csv", index=False)
    out = tmp / f"out-{name}"
    began = time.perf_counter()
    run_pipeline(log, model, out, truth=tmp / f"{name}.csv",
                 options=options or RunOptions(locate=LocateOptions(draws=0), events_mcap=False, residual=False))
    took = time.perf_counter() - began
    return json.loads((out / "events.json").read_text())["events"], took


def _score(events, groups):
    """Per group: whether each of its contacts is its own event within 1 cm of its point, its errors, and the
    events beyond its contacts."""
    by = {e["truth_id"]: e for e in events if e.get("truth_id")}
    rows = []
    for g in groups:
        a, b = min(c.t_start for c in g), max(c.t_end for c in g)
        near = [e for e in events if e["t_onset"] < b and e["t_end"] > a - 0.05]
        errs = [by.get(c.id, {}).get("distance_error") for c in g]
        ok = all(x is not None and x <= 0.01 for x in errs) and len(near) == len(g)
        split = any(e.get("overlap") for e in near)
        rows.append({"size": len(g), "ok": ok, "errors": [x for x in errs if x is not None],
                     "extra": len(near) - len(g), "split": split,
                     "reasons": [e["not_separated"] for e in near if e.get("not_separated")]})
    return rows


def bench_overlapping(quick: bool) -> None:
    """Pairs (and triples) of hands' pushes per edge length, the robot moving slowly and holding, against the
    same runs with separation off; then the contacts that must stay whole."""
    from ftcollide.options import RunOptions
    from ftcollide.sim.campaigns import held_shapes, overlapping_pairs
    from ftcollide.stages.options import LocateOptions, OverlapOptions

    model = load_model(MODEL_PATH)
    seeds = (0,) if quick else (0, 1, 2)
    pairs, triples, singles = (4, 1, 2) if quick else (8, 2, 3)
    print(f"\n## Overlapping contacts: per edge length, {pairs} pairs, {triples} triples and {singles} single pushes a "
          f"recording (seeds {seeds}), each force varying by up to 30 % while held, a contact beginning 0.2-0.8 s "
          "after the one before it (so during its rise or its hold), a quarter of the pairs on one link; the arm "
          "moving slowly (joint sines, amplitude 0.2 rad) and holding")
    print("| edges | separation | pairs separated | triples separated | separated contacts' error median / p95 mm | "
          "false splits of singles | extra events | locate s per group |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for label, edges in EDGES.items():
            runs = []
            for seed in seeds:
                rec, groups = overlapping_pairs(model, pairs, singles, seed=seed, edges_s=edges, n_triples=triples)
                runs.append((rec, groups, f"{label.replace(' ', '')}-{seed}"))
            for name, enabled in (("off (baseline)", False), ("on", True)):
                options = RunOptions(locate=dataclasses.replace(LocateOptions(draws=0),
                                                                overlap=OverlapOptions(enabled=enabled)),
                                     events_mcap=False, residual=False)
                rows, took, groups_n = [], 0.0, 0
                for rec, groups, tag in runs:
                    events, t = _run(model, rec, tmp, f"{tag}-{enabled}", options)
                    rows += _score(events, groups)
                    took += t
                    groups_n += len(groups)
                pair = [r for r in rows if r["size"] == 2]
                triple = [r for r in rows if r["size"] == 3]
                single = [r for r in rows if r["size"] == 1]
                errs = [x for r in rows if r["size"] > 1 and r["ok"] for x in r["errors"]]
                err = f"{1000 * np.median(errs):.2f} / {1000 * np.percentile(errs, 95):.2f}" if errs else "–"
                print(f"| {label} | {name} | {sum(r['ok'] for r in pair)} of {len(pair)} | "
                      f"{sum(r['ok'] for r in triple)} of {len(triple)} | {err} | "
                      f"{sum(r['split'] for r in single)} of {len(single)} | {sum(max(r['extra'], 0) for r in rows)} | "
                      f"{took / max(groups_n, 1):.2f} |")
        print("\nContacts that must stay whole (one recording each, seeds as above): a push pressing harder and "
              "easing off (±45 %), one turning at its point (±20°), a weight hung on a string (built up over 0.5 s, "
              "swaying ±9°; located as a pull), an impact (30 ms), a push with 0.4 s edges")
        print("| contact | found as one event | cut | not_separated said | error median mm |")
        print("|---|---|---|---|---|")
        tally: dict[str, list] = {}
        for seed in seeds:
            rec, contacts, kinds = held_shapes(model, seed=seed)
            for contact_kind in ("push", "pull"):
                options = RunOptions(locate=LocateOptions(draws=0, contact=contact_kind), events_mcap=False,
                                     residual=False)
                events, _ = _run(model, rec, tmp, f"held-{seed}-{contact_kind}", options)
                for c, kind in zip(contacts, kinds, strict=True):
                    if (kind == "a weight that sways") != (contact_kind == "pull"):
                        continue
                    near = [e for e in events if e["t_onset"] < c.t_end and e["t_end"] > c.t_start - 0.05]
                    tally.setdefault(kind, []).append(near)
        for kind, found in tally.items():
            one = sum(len(n) == 1 for n in found)
            cut = sum(any(e.get("overlap") for e in n) for n in found)
            said = sum(any(e.get("not_separated") for e in n) for n in found)
            errs = [e["distance_error"] for n in found for e in n if e.get("distance_error") is not None]
            median = f"{1000 * np.median(errs):.2f}" if errs else "–"
            print(f"| {kind} | {one} of {len(found)} | {cut} | {said} | {median} |")
