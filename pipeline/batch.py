"""`collide batch`: many logs, each as `collide run` would process it, in parallel on Dask.

Logs are found from files, folders (searched recursively for ``.csv``,
``.parquet``, ``.mcap``) and glob patterns. Each gets its own folder
``OUT/<stem>-<key>``, the key hashing the file's content and the options, so
a rerun skips logs already done with the same options (renamed or moved
files too) and redoes those whose content or options changed. One log's
failure is recorded with its message and does not stop the others.

On a ``dask.distributed`` cluster (a local one sized to the machine, or an
existing one at ``scheduler``), one task per log; without Dask the logs run
one by one in this process. Then the fleet outputs are rebuilt from every
log folder: ``OUT/fleet/events/`` (a Parquet dataset, one file per log, every
event with the log it came from), ``OUT/fleet/logs.csv`` (status per log) and
``OUT/fleet/summary.json`` / ``report.html`` (counts per log, link and day).
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from .base.atomic import write_text_atomic
from .base.errors import CollideError, InputError, OptionError
from .io.tables import TableFile
from .robot.model import RobotModel
from .robot.modelfile import model_to_dict
from .run import RunOptions

LOG_SUFFIXES = (".csv", ".parquet", ".pq", ".mcap")
DONE = "batch.json"
FLEET = "fleet"


SHARED_SCRIPT = "plotly-gl3d.min.js"  # one copy in the fleet folder; every log's report.html loads it from there
BATCH_OPTIONS = RunOptions(residual=False, events_mcap=False)  # a fleet keeps its events, not each residual


@dataclass
class LogResult:
    log: str
    folder: str
    key: str
    status: str  # "done", "skipped" (done before) or "failed"
    message: str = ""
    events: int = 0
    duration_s: float = 0.0
    warnings: list[str] = field(default_factory=list)  # what the log's run warned of (its summary.json's)


def _not_a_log(path: Path) -> bool:
    """True for a readable table without the wrench's moment columns: a truth table, a trajectory."""
    if path.suffix.lower() not in (".csv", ".parquet", ".pq"):
        return False
    try:
        names = TableFile(path).names
    except CollideError:  # unreadable: left to the run, which names what is wrong
        return False
    return not {"mx", "my", "mz"} <= set(names)  # a truth table has forces, no moments


def find_logs(inputs: Iterable[str | Path], out: Path | None = None,
              ignored: list[Path] | None = None) -> list[Path]:
    """Every log named by ``inputs`` (files, folders searched recursively, glob patterns), sorted, once each.

    A folder or pattern's tables without the moment columns mx, my, mz
    (truth tables, trajectories) are not logs: they are left out and appended to ``ignored``.
    A file named on its own is always taken.

    Raises:
        InputError: an input that names no log.
    """
    found: dict[Path, None] = {}
    out_resolved = out.resolve() if out is not None else None
    for item in inputs:
        item = str(item)
        p = Path(item)
        if p.is_dir():
            matches = [f for f in sorted(p.rglob("*")) if f.suffix.lower() in LOG_SUFFIXES and f.is_file()]
            matches = [f for f in matches if out_resolved is None or out_resolved not in f.resolve().parents]
        elif p.is_file():
            matches = [p]
        else:
            matches = [Path(m) for m in sorted(glob.glob(item, recursive=True))
                       if Path(m).is_file() and Path(m).suffix.lower() in LOG_SUFFIXES]
        if not p.is_file():
            tables = [m for m in matches if _not_a_log(m)]
            matches = [m for m in matches if m not in tables]
            if ignored is not None:
                ignored.extend(m.resolve() for m in tables if m.resolve() not in ignored)
        if not matches:
            raise InputError(item, "", "a log file, a folder holding logs (.csv, .parquet, .mcap) or a glob "
                             "pattern matching some")
        for m in matches:
            found.setdefault(m.resolve(), None)
    return list(found)


def options_digest(model: RobotModel, options: RunOptions) -> str:
    """A hash of everything that changes a log's outputs except the log itself."""
    doc = {"model": model_to_dict(model), "options": {k: _plain(v) for k, v in asdict(options).items()},
           "format": 1}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v if isinstance(v, int | float | str | bool | type(None)) else str(v)


def content_key(path: Path, digest: str) -> str:
    """Hash of the file's bytes and the options digest (16 hex digits)."""
    h = hashlib.sha256(digest.encode())
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
    return h.hexdigest()[:16]


def _folder_name(path: Path, key: str) -> str:
    return f"{path.stem}-{path.suffix.lstrip('.').lower()}-{key[:10]}"


def process_log(log: str, model: RobotModel, options: RunOptions, folder: str, key: str,
                words: Callable[[str], str] | None = None) -> LogResult:
    """One log, as `collide run` would; runs on a Dask worker or in this process. Never raises.

    ``words``: how its warnings name options (`ftcollide.run.run_pipeline`)."""
    from .base.memory import retain_freed_memory
    from .run import run_pipeline

    retain_freed_memory()  # once per worker process
    target = Path(folder)
    try:
        result = run_pipeline(log, model, target, options=options, words=words)
    except CollideError as exc:
        return _failed(log, folder, key, str(exc))
    except Exception as exc:  # noqa: BLE001 - one bad log must not stop a fleet; its message is kept
        return _failed(log, folder, key, f"{type(exc).__name__}: {exc}")
    said = list(result.report["summary"].get("warnings", []))
    done = LogResult(log, folder, key, "done", "", len(result.report["events"]), result.compensation.duration_s,
                     said)
    write_text_atomic(target / DONE, json.dumps(asdict(done), indent=2) + "\n")
    return done


def _failed(log: str, folder: str, key: str, message: str) -> LogResult:
    target = Path(folder)
    if target.is_dir() and not any(target.iterdir()):  # the run left it empty: leave no trace
        target.rmdir()
    return LogResult(log, folder, key, "failed", message)


def _already_done(folder: Path, key: str) -> LogResult | None:
    try:
        doc = json.loads((folder / DONE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if doc.get("key") != key or doc.get("status") != "done":
        return None
    return LogResult(**{**doc, "status": "skipped"})


@dataclass
class BatchResult:
    logs: list[LogResult]
    mode: str  # how the logs ran: "dask (...)" or "sequential (...)"
    fleet: Path
    ignored: list[Path] = field(default_factory=list)  # tables in the folders that are not logs

    @property
    def failed(self) -> list[LogResult]:
        return [r for r in self.logs if r.status == "failed"]


def run_batch(
    inputs: Iterable[str | Path],
    model: RobotModel,
    out: str | Path,
    options: RunOptions = BATCH_OPTIONS,
    scheduler: str | None = None,
    workers: int | None = None,
    use_dask: bool = True,
    progress: Callable[[int, int, str], None] | None = None,
    words: Callable[[str], str] | None = None,
) -> BatchResult:
    """Process every log of ``inputs`` into ``out`` and rebuild the fleet outputs.

    Args:
        options: how each log is run, as `collide run` would (all of it goes into the skip key).
        scheduler: address of a running Dask scheduler; a local cluster when None.
        workers: worker processes of the local cluster (default: the machine's cores).
        use_dask: False runs the logs one by one in this process.
        progress: called with (logs finished, logs in all, the last log's name).
        words: how the logs' warnings name options (`ftcollide.run.run_pipeline`; the command line: its flags).

    Raises:
        InputError: an input naming no log, or a scheduler that cannot be reached.
    """
    out = Path(out)
    # every log's page loads plotly.js from the fleet folder (a log folder sits beside it): one copy, not 1,000
    options = replace(options, shared_script=f"../{FLEET}/{SHARED_SCRIPT}")
    ignored: list[Path] = []
    logs = find_logs(inputs, out, ignored)
    digest = options_digest(model, options)
    results: list[LogResult] = []
    todo = []
    for path in logs:
        key = content_key(path, digest)
        folder = out / _folder_name(path, key)
        skipped = _already_done(folder, key)
        if skipped is not None:
            skipped.log = str(path)
            results.append(skipped)
        else:
            todo.append((str(path), str(folder), key))
    total = len(logs)
    if progress is not None:
        progress(len(results), total, "")
    mode = "nothing to do: every log was done before with these options"
    if todo:
        runner = _dask_runner(scheduler, workers, len(todo)) if use_dask else None
        if runner is None:
            why = ": Dask is not installed (pip install 'ftcollide[cluster]')" if use_dask else ", as asked"
            mode = f"sequential in this process{why}"
            for log_name, folder_name, key in todo:
                results.append(process_log(log_name, model, options, folder_name, key, words))
                if progress is not None:
                    progress(len(results), total, Path(log_name).name)
        else:
            client, mode, close = runner
            try:
                from dask.distributed import as_completed

                futures = {client.submit(process_log, log, model, options, folder, key, words, pure=False):
                           (log, folder, key) for log, folder, key in todo}
                for future in as_completed(futures):
                    try:
                        r = future.result()
                    except Exception as exc:  # noqa: BLE001 - a worker that died (memory, a crash) fails one log
                        r = _failed(*futures[future], f"the worker running it failed: {type(exc).__name__}: {exc}")
                    results.append(r)
                    if progress is not None:
                        progress(len(results), total, Path(r.log).name)
            finally:
                close()
    results.sort(key=lambda r: r.log)
    fleet = write_fleet(out, results)
    return BatchResult(results, mode, fleet, ignored)


def _dask_runner(scheduler: str | None, workers: int | None, n_tasks: int):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        return None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise OptionError("scheduler", f"a reachable Dask scheduler, got {scheduler!r} ({exc})") from None
        return client, f"dask, scheduler {scheduler}", client.close
    n = max(1, min(workers or os.cpu_count() or 1, n_tasks))
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()

    return client, f"dask, local cluster of {n} worker process{'es' if n > 1 else ''}", close


def write_fleet(out: Path, results: list[LogResult]) -> Path:
    """The fleet outputs from every log folder: events dataset, logs.csv, summary.json, report.html."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .base.atomic import atomic_path

    fleet = out / FLEET
    events_dir = fleet / "events"
    events_dir.mkdir(parents=True, exist_ok=True)
    wanted = set()
    rows_all = []
    for r in results:
        if r.status == "failed":
            continue
        doc = json.loads((Path(r.folder) / "events.json").read_text(encoding="utf-8"))
        rows = [_event_row(r, e, fleet) for e in doc["events"]]
        rows_all += rows
        name = f"{Path(r.folder).name}.parquet"
        wanted.add(name)
        if not (events_dir / name).exists():
            with atomic_path(events_dir / name) as tmp:
                pq.write_table(pa.Table.from_pylist(rows, schema=EVENT_SCHEMA), tmp)
    for stale in events_dir.glob("*.parquet"):  # logs no longer in the batch, or redone under a new key
        if stale.name not in wanted:
            stale.unlink()
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["log", "status", "events", "duration_s", "folder", "key", "message", "warnings"])
    for r in results:
        w.writerow([_relative(r.log, fleet), r.status, r.events, repr(r.duration_s), _relative(r.folder, fleet),
                    r.key, r.message, " | ".join(r.warnings)])
    write_text_atomic(fleet / "logs.csv", buf.getvalue())
    summary = fleet_summary(results, rows_all, fleet)
    write_text_atomic(fleet / "summary.json", json.dumps(summary, indent=2) + "\n")
    write_text_atomic(fleet / "report.html", fleet_html(summary, results, fleet))
    from .report.interactive import PLOTLY_JS

    write_text_atomic(fleet / SHARED_SCRIPT, PLOTLY_JS.read_text(encoding="utf-8"))
    return fleet


def _day(t: float) -> str:
    """UTC date of an epoch time; logs in their own (non-epoch) time base have no day."""
    import datetime

    if t < 946684800:  # before 2000-01-01: not an epoch stamp
        return "log time"
    return datetime.datetime.fromtimestamp(t, datetime.UTC).date().isoformat()


def _event_row(r: LogResult, e: dict, fleet: Path) -> dict:
    p = e.get("point") or [None, None, None]
    f = e.get("force") or [None, None, None]
    return {"log": _relative(r.log, fleet), "log_key": r.key, "id": e["id"], "t_onset": e["t_onset"],
            "t_peak": e["t_peak"], "t_end": e["t_end"], "day": _day(e["t_onset"]), "peak_force": e["peak_force"],
            "link": e["link"], "case": e["case"], "x": p[0], "y": p[1], "z": p[2], "fx": f[0], "fy": f[1], "fz": f[2],
            "uncertainty_m": e.get("uncertainty_m"), "reason": e.get("reason")}


def _event_schema():
    import pyarrow as pa

    num, text = pa.float64(), pa.string()
    return pa.schema([("log", text), ("log_key", text), ("id", text), ("t_onset", num), ("t_peak", num),
                      ("t_end", num), ("day", text), ("peak_force", num), ("link", text), ("case", text),
                      ("x", num), ("y", num), ("z", num), ("fx", num), ("fy", num), ("fz", num),
                      ("uncertainty_m", num), ("reason", text)])


EVENT_SCHEMA = _event_schema()


def _relative(path: str | Path, fleet: Path | None) -> str:
    """A path as the fleet's outputs name it: relative to the fleet folder (never the machine's absolute one)."""
    if fleet is None:
        return str(path)
    return Path(os.path.relpath(Path(path).resolve(), fleet.resolve())).as_posix()


def fleet_summary(results: list[LogResult], rows: list[dict], fleet: Path | None = None) -> dict:
    """The fleet's summary.json: counts per log, link and day, failures and each log's warnings (paths
    relative to ``fleet``, the folder it is written in)."""
    def count(key):
        c: dict[str, int] = {}
        for row in rows:
            k = row[key] if row[key] is not None else "none"
            c[k] = c.get(k, 0) + 1
        return dict(sorted(c.items()))

    hours = sum(r.duration_s for r in results if r.status != "failed") / 3600.0
    return {
        "logs": len(results),
        "done": sum(r.status == "done" for r in results),
        "skipped": sum(r.status == "skipped" for r in results),
        "failed": [{"log": _relative(r.log, fleet), "message": r.message} for r in results if r.status == "failed"],
        "events": len(rows),
        "hours": hours,
        "events_per_hour": len(rows) / hours if hours > 0 else None,
        "per_log": {_relative(r.log, fleet): r.events for r in results if r.status != "failed"},
        "warnings": {_relative(r.log, fleet): r.warnings for r in results if r.warnings},
        "per_link": count("link"),
        "per_day": count("day"),
    }


def fleet_html(summary: dict, results: list[LogResult], fleet: Path | None = None) -> str:
    """The fleet's report.html: readable on a phone (one card per row), each log linked to its own report
    (``fleet``: the folder this page is written in, for the links)."""
    import html
    import os

    from .report.documents import STYLE

    esc = html.escape

    def table(head, rows, links=None):
        out = ["<div class='box'><table class='cards'><tr>" + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr>"]
        for n, row in enumerate(rows):
            cells = []
            for h, c in zip(head, row, strict=True):
                text = esc(str(c))
                if links and links[n] and h == "log":
                    text = f"<a href='{esc(links[n], quote=True)}'>{text}</a>"
                cells.append(f"<td data-label='{esc(h, quote=True)}'>{text}</td>")
            out.append("<tr>" + "".join(cells) + "</tr>")
        return "".join(out) + "</table></div>"

    def link(r: LogResult) -> str | None:
        page = Path(r.folder) / "report.html"
        if r.status == "failed" or fleet is None or not page.is_file():
            return None
        return Path(os.path.relpath(page, fleet)).as_posix()

    rate = summary["events_per_hour"]
    parts = ["<!doctype html><html lang='en'><head><meta charset='utf-8'>",
             "<meta name='viewport' content='width=device-width, initial-scale=1'>",
             f"<title>collide fleet report</title><style>{STYLE}.bad{{color:#b03a2e}}</style></head><body>",
             "<h1>collide fleet report</h1>",
             f"<p>{summary['logs']} logs ({summary['done']} processed now, {summary['skipped']} done before, "
             f"{len(summary['failed'])} failed); {summary['events']} events in {summary['hours']:.2f} h of logs"
             + (f" ({rate:.2f} per hour)" if rate is not None else "") + ". Each log links to its own report.</p>",
             "<h2>Per log</h2>",
             table(["log", "status", "events", "duration s", "folder", "note"],
                   [(_relative(r.log, fleet), r.status, r.events if r.status != "failed" else "–",
                     f"{r.duration_s:.1f}", Path(r.folder).name, "; ".join(r.warnings) or r.message)
                    for r in results], [link(r) for r in results]),
             "<h2>Per link</h2>", table(["link", "events"], summary["per_link"].items()),
             "<h2>Per day (UTC)</h2>", table(["day", "events"], summary["per_day"].items())]
    if summary["failed"]:
        parts += ["<h2 class='bad'>Failed logs</h2>",
                  table(["log", "message"], [(f["log"], f["message"]) for f in summary["failed"]])]
    if summary["warnings"]:
        parts += ["<h2>Warnings</h2><p>What each log's run warned of (its own report says more).</p>",
                  table(["log", "warning"], [(log, w) for log, said in summary["warnings"].items() for w in said])]
    parts.append("</body></html>")
    return "\n".join(parts)
