"""`collide watch` (a guard on the cell's wires) and `collide replay` (a recorded log served as a cell)."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path
from typing import Annotated

import typer

from .app import app, err, note, robot_from_options, user_errors, warn
from .options import (
    CAUSAL,
    JOINT_DELAY,
    JOINT_TOPIC,
    READ_FLAGS,
    STAGE_FLAGS,
    WRENCH_DELAY,
    WRENCH_TOPIC,
    ModelOpt,
    SensorMountOpt,
    SensorPoseOpt,
    SensorRangeOpt,
    SensorSignOpt,
    for_command_line,
    run_options,
    with_flags,
)

# detection, localization and compensation: what a watch computes (always causal; the topics for --follow)
_NOT_LIVE = {f.name for f in (*READ_FLAGS, CAUSAL, JOINT_DELAY, WRENCH_DELAY)} - {JOINT_TOPIC.name, WRENCH_TOPIC.name}
WATCH_FLAGS = tuple(f for f in STAGE_FLAGS if f.name not in _NOT_LIVE)


def _counts(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    from ftcollide.base.errors import OptionError

    try:
        cpf, cpt = (float(x) for x in text.split(","))
    except ValueError:
        raise OptionError("--counts", f"counts per N and per N·m as CPF,CPT (1000000,1000000), got {text!r}") from None
    return cpf, cpt


@app.command()
@with_flags(WATCH_FLAGS)
def watch(
    model: ModelOpt,
    out_dir: Annotated[Path, typer.Option("--out", "-o", "--output", help="Output folder: watch.mcap (the "
                                          "recording), and the report when the watch ends.")],
    rdt_at: Annotated[str | None, typer.Option(
        "--rdt", rich_help_panel="The cell: streams, alarms, faults", metavar="HOST",
        help="HOST[:PORT]: the F/T sensor's RDT address (ATI Net F/T, Axia, Schunk FTN, OnRobot HEX; port 49152 "
        "by default).")] = None,
    rtde_at: Annotated[str | None, typer.Option(
        "--rtde", rich_help_panel="The cell: streams, alarms, faults", metavar="HOST",
        help="HOST[:PORT]: the UR controller's RTDE address (port 30004 by default).")] = None,
    follow: Annotated[Path | None, typer.Option(
        "--follow", rich_help_panel="The cell: streams, alarms, faults", metavar="PATH",
        help="Instead of --rdt and --rtde: an MCAP file or rosbag2 folder that a recorder is still writing, "
        "read as its chunks land (--joint-topic and --wrench-topic choose its channels).")] = None,
    rdt_config: Annotated[str | None, typer.Option(
        "--rdt-config", rich_help_panel="The cell: streams, alarms, faults", metavar="URL",
        help="The sensor's configuration page, for its counts per N and N·m (default: netftapi2.xml on the "
        "sensor's own web server).")] = None,
    counts: Annotated[str | None, typer.Option(
        "--counts", rich_help_panel="The cell: streams, alarms, faults", metavar="CPF,CPT",
        help="The sensor's counts per N and per N·m, instead of its configuration page (a model file's "
        "[sensor] counts are read likewise).")] = None,
    alarm_udp: Annotated[str | None, typer.Option(
        "--alarm-udp", rich_help_panel="The cell: streams, alarms, faults", metavar="HOST",
        help="HOST:PORT: also send each alarm, fault and event end as a UDP datagram (JSON) there.")] = None,
    alarm_rtde_register: Annotated[int | None, typer.Option(
        "--alarm-rtde-register", rich_help_panel="The cell: streams, alarms, faults", metavar="N",
        help="On an alarm or a sensor fault, set the controller's input bit register N (64-127) true, for a "
        "URScript thread to stop the robot.")] = None,
    on_alarm: Annotated[str | None, typer.Option(
        "--on-alarm", rich_help_panel="The cell: streams, alarms, faults", metavar="CMD",
        help="Run CMD on each alarm and sensor fault (the datagram in COLLIDE_ALARM).")] = None,
    duration: Annotated[float | None, typer.Option(
        "--duration", rich_help_panel="The cell: streams, alarms, faults", metavar="S",
        help="Stop after S seconds (default: until Ctrl-C or SIGTERM).")] = None,
    sensor_timeout: Annotated[float | None, typer.Option(
        "--sensor-timeout", rich_help_panel="The cell: streams, alarms, faults", metavar="S",
        help="The sensor's silence that is a fault (default: 20 of its periods).")] = None,
    rtde_rate: Annotated[float, typer.Option(
        "--rtde-rate", rich_help_panel="The cell: streams, alarms, faults", metavar="HZ",
        help="The joints' rate asked of the controller (500 on e-Series, 125 on CB3).")] = 500.0,
    foxglove: Annotated[str | None, typer.Option(
        "--foxglove", rich_help_panel="The cell: streams, alarms, faults", metavar="[HOST:]PORT",
        help="Serve the live view there (a Foxglove WebSocket: the arm, the residual, each contact and "
        "alarm as it comes; host 127.0.0.1 unless given); the app's address to open is printed.")] = None,
    sensor_pose: SensorPoseOpt = None,
    sensor_mount: SensorMountOpt = None,
    sensor_sign: SensorSignOpt = None,
    sensor_range: SensorRangeOpt = None,
    given: dict | None = None,
) -> None:
    """Guard a running cell: the sensor's wrench over RDT and the joints over RTDE, computed causally as they
    arrive; one JSON line on stdout for each alarm (the moment the detector fires: event, time, force,
    link and first point), each fault (the sensor silent or faulty, the controller lost) and each event's
    end (its final point). The whole watch is recorded to DIR/watch.mcap; when it ends (--duration, Ctrl-C,
    SIGTERM) DIR holds the report of `collide run`, and `collide run DIR/watch.mcap --causal` (the command
    is in summary.json) computes the same events again.

    A watch on a PC is a diagnostic or second layer beside the robot's own certified force limiting,
    never that function itself (docs/live.md).

    Example (beside the `collide replay` example, in another terminal):

        collide watch -m samples/models/aubo_i5.toml \\
            --rdt 127.0.0.1:49152 --rtde 127.0.0.1:30004 \\
            --rdt-config http://127.0.0.1:8080/netftapi2.xml \\
            --duration 12 -o watch-out

    Or a recording a recorder is still writing (here a finished one: the watch ends at its end):

        collide watch -m samples/models/aubo_i5.toml \\
            --follow samples/logs/demo.mcap -o follow-out
    """
    from ftcollide.base.errors import OptionError
    from ftcollide.live.watch import Watch, WatchSetup, parse_address, write_watch_report

    with user_errors():
        robot = robot_from_options(model, sensor_pose, sensor_mount, sensor_sign, sensor_range)
        options = run_options(given, WATCH_FLAGS)
        options = options.__class__(**{**options.__dict__, "residual": False})
        if follow is not None and (rdt_at or rtde_at):
            raise OptionError("--follow", "either a recording to follow or the cell's streams (--rdt, --rtde), "
                              "not both")
        if follow is None and not (rdt_at and rtde_at):
            raise OptionError("--rdt" if not rdt_at else "--rtde", "the sensor's --rdt HOST and the controller's "
                              "--rtde HOST (or --follow PATH, a recording being written)")
        setup = WatchSetup(
            rdt=parse_address(rdt_at, 49152, "--rdt") if rdt_at else None,
            rtde=parse_address(rtde_at, 30004, "--rtde") if rtde_at else None,
            rdt_config=rdt_config, counts=_counts(counts),
            alarm_udp=parse_address(alarm_udp, 0, "--alarm-udp") if alarm_udp else None,
            register=_register(alarm_rtde_register), on_alarm=on_alarm, duration_s=duration,
            sensor_timeout_s=sensor_timeout, rtde_hz=rtde_rate)
        view = _start_view(robot, foxglove)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            if follow is not None:
                from ftcollide.live.follow import FollowWatch

                guard: Watch | FollowWatch = FollowWatch(robot, options, follow, setup, emit=_stdout_line, say=note,
                                                         view=view)
                opening = f"following {follow} as it is written"
            else:
                guard = Watch(robot, options, setup, out_dir / "watch.mcap", emit=_stdout_line, say=note, view=view)
                cal = guard.calibration
                opening = (f"watching {guard.name} ({cal.counts_per_force:g} counts per N, "
                           f"{cal.counts_per_torque:g} per N·m: {cal.source}), recording to {out_dir / 'watch.mcap'}")
        except BaseException:
            if view is not None:
                view.close()
            raise
        previous = {s: signal.signal(s, lambda *_: guard.stop()) for s in (signal.SIGINT, signal.SIGTERM,
                                                                           signal.SIGHUP)}
        try:
            note(opening + (f" for {duration:g} s" if duration else "; Ctrl-C ends the watch"))
            if view is not None:
                note(f"live view on ws://{view.host}:{view.port}: open {view.url}")
            try:
                guard.run()
            finally:
                result = guard.finish()
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
        report = write_watch_report(out_dir, guard, result, str(model))
    c = guard.counts
    for w in report["summary"].get("warnings", []):
        warn(for_command_line(w))
    if follow is not None:
        err.print(f"followed {c.samples:,} samples ({c.records:,} messages): {c.alarms} alarms, "
                  f"{report['summary']['detected']} events", markup=False, highlight=False, soft_wrap=True)
    else:
        err.print(f"watched {c.samples:,} samples ({c.records:,} records, {c.lost} lost, {c.repeated} repeated, "
                  f"{c.reordered} reordered, {c.malformed} malformed; {c.packages:,} controller packages, "
                  f"{c.non_finite} not finite, {c.reconnects} reconnects): {c.alarms} alarms, "
                  f"{report['summary']['detected']} events", markup=False, highlight=False, soft_wrap=True)
    err.print(f"report: {out_dir / 'report.html'}; the same events again: {report['summary'].get('rerun')}",
              markup=False, highlight=False, soft_wrap=True)


def _register(n: int | None) -> int | None:
    from ftcollide.base.errors import OptionError
    from ftcollide.live.rtde import REGISTERS

    if n is not None and n not in REGISTERS:
        raise OptionError("--alarm-rtde-register", f"an input bit register 64-127 (the lower ones belong to the "
                          f"fieldbus), got {n}")
    return n


@app.command()
def replay(
    log: Annotated[Path, typer.Argument(metavar="LOG", help="The log to serve (any that `collide run` reads).")],
    model: ModelOpt,
    rdt_at: Annotated[str | None, typer.Option("--rdt", metavar="[HOST:]PORT",
                                               help="Where to serve RDT (UDP).")] = None,
    rtde_at: Annotated[str | None, typer.Option("--rtde", metavar="[HOST:]PORT",
                                                help="Where to serve RTDE (TCP).")] = None,
    http_at: Annotated[str, typer.Option("--http", metavar="[HOST:]PORT", help="Where to serve the sensor's "
                                         "configuration page, netftapi2.xml (0: any free port, printed).")] = "0",
    foxglove: Annotated[str | None, typer.Option(
        "--foxglove", metavar="[HOST:]PORT", help="Serve the log's results live there instead (or as well): the "
        "live view of `collide watch --foxglove`, computed as the log's samples come, from the first viewer's "
        "arrival; each alarm and event end a JSON line on stdout.")] = None,
    rate: Annotated[float | None, typer.Option("--rate", metavar="HZ", help="The sensor's rate: the log "
                                               "resampled to it (1000, 7000); default: the log's.")] = None,
    duration: Annotated[float | None, typer.Option("--duration", metavar="S", help="Stop after S seconds "
                                                   "(default: at the log's end).")] = None,
    wait: Annotated[float, typer.Option("--wait", metavar="S", help="Give up when no client has come after S "
                                        "seconds (the live view: start without one).")] = 60.0,
) -> None:
    """Serve a recorded log as a cell would: the wrench over ATI's RDT (the counts of a configuration page
    served over HTTP), the joints over Universal Robots' RTDE, at the log's own pace from the first
    client's start. A stand-in for a sensor and a controller, to rehearse a guard (`collide watch`) or
    to try any RDT or RTDE client. With --foxglove, the log's results are served live as a watch's view
    (open the printed address in the Foxglove app). Host 127.0.0.1 unless given.

    Example:

        collide replay samples/logs/demo.parquet \\
            -m samples/models/aubo_i5.toml --rdt 49152 --rtde 30004 \\
            --http 8080 --duration 12

    The demo's results live (in the Foxglove app: open the address printed), from the first viewer's
    arrival or after 10 s without one, to the log's end:

        collide replay samples/logs/demo.parquet \\
            -m samples/models/aubo_i5.toml --foxglove 8765 --wait 10
    """
    from ftcollide.base.errors import OptionError
    from ftcollide.live.replay import Replay, load_replay, resampled
    from ftcollide.live.watch import WatchSetup, parse_address

    with user_errors():
        robot = robot_from_options(model)
        if foxglove is None and not (rdt_at and rtde_at):
            raise OptionError("--rdt" if not rdt_at else "--rtde", "where to serve RDT (--rdt) and RTDE (--rtde), "
                              "or the live view (--foxglove)")
        if bool(rdt_at) != bool(rtde_at):
            raise OptionError("--rdt" if not rdt_at else "--rtde", "both streams (--rdt and --rtde), or neither")
        served = load_replay(log, robot)
        if rate is not None:
            served = resampled(served, rate)
        server = None
        if rdt_at and rtde_at:
            at = {name: parse_address(text, 0, flag, host_default="127.0.0.1")
                  for name, text, flag in (("rdt", rdt_at, "--rdt"), ("rtde", rtde_at, "--rtde"),
                                           ("http", http_at, "--http"))}
            server = Replay(served, robot, at["rdt"], at["rtde"], at["http"], duration_s=duration)
    stopped: dict[str, str | None] = {"by": None}
    paced = None
    if foxglove is not None:
        from ftcollide.live.paced import PacedRun

        with user_errors():
            options = run_options(None, WATCH_FLAGS)
            options = options.__class__(**{**options.__dict__, "residual": False})
            view = _start_view(robot, foxglove)
            paced = PacedRun(robot, options, served, str(log), WatchSetup(None, None, duration_s=duration),
                             emit=_stdout_line, say=note, wait_s=wait, view=view)
    if server is not None:
        server.start()
        note(f"serving {log} ({served.t.size:,} samples at {served.rate_hz:.0f} Hz): RDT on {server.rdt_at}, its "
             f"page {server.config_url}, RTDE on {server.rtde_at}; the clock starts with the first client")

    def stop(signum, _frame) -> None:
        stopped["by"] = signal.Signals(signum).name
        if server is not None:
            server.stop()
        if paced is not None:
            paced.stop()

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if paced is not None:
            _serve_view(paced, log, served, wait)
        if server is not None:
            _serve_streams(server, wait)
    finally:
        if server is not None:
            server.stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
    if server is not None:
        st = server.stats
        rdt_clients = ", ".join(dict.fromkeys(st.rdt_clients)) or "no RDT client"
        rtde_clients = ", ".join(dict.fromkeys(st.rtde_clients)) or "no RTDE client"
        err.print(f"served {st.records:,} records to {rdt_clients} and {st.packages:,} RTDE packages to {rtde_clients}"
                  + (f"; stopped by {stopped['by']}" if stopped["by"] else ""), markup=False, highlight=False,
                  soft_wrap=True)
        if st.send_errors:
            err.print(f"warning: {st.send_errors:,} RDT datagrams could not be sent (their records are lost to the "
                      f"client, as on a wire); the last: {st.send_error}", markup=False, highlight=False,
                      soft_wrap=True)


def _start_view(robot, text: str | None):
    """The live view's process and server at ``--foxglove [HOST:]PORT`` when given (an InputError, one line,
    when it cannot listen there)."""
    if text is None:
        return None
    from ftcollide.live.view import ViewProcess
    from ftcollide.live.watch import parse_address

    at = parse_address(text, 8765, "--foxglove", host_default="127.0.0.1")
    return ViewProcess(robot, at.host, at.port)


def _stdout_line(doc: dict) -> None:
    sys.stdout.write(json.dumps(doc, separators=(",", ":")) + "\n")
    sys.stdout.flush()


def _serve_view(paced, log: Path, served, wait: float) -> None:
    """The log's results live until its end (or the duration, or a signal); the viewers' count said."""
    view = paced.view
    try:
        note(f"live view of {log} ({served.t.size:,} samples at {served.rate_hz:.0f} Hz) on ws://{view.host}:"
             f"{view.port}: open {view.url}; " + ("it starts with the first viewer" if wait > 0 else "it starts now"))
        paced.run()
    finally:
        paced.finish()
    view = paced.view
    err.print(f"served {paced.counts.samples:,} samples live: {paced.counts.alarms} alarms, {paced.ended} events; "
              f"{view.counts.messages:,} messages to {view.counts.clients} viewers"
              + ("" if paced.started or wait <= 0 else f" (none came in {wait:g} s: it started without one)"),
              markup=False, highlight=False, soft_wrap=True)


def _serve_streams(server, wait: float) -> None:
    import time

    begun = time.monotonic()
    while not server.wait(0.2):
        if server.stats.started_ns is None and time.monotonic() - begun > wait:
            err.print(f"error: no client came in {wait:g} s", markup=False, highlight=False)
            raise typer.Exit(1)
