"""The report's figures: the residual over time, each event in the robot's pose, the error distributions.

Each returns PNG bytes; matplotlib is imported when a figure is drawn, not before.
"""

from __future__ import annotations

import io
from functools import lru_cache

import numpy as np

from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from ..stages.events import EventRecord, EventsDocument

PHONE_PX = 358  # CSS px a figure is shown at on a 390 px phone (the page's margins off): its width there
LEGIBLE_PX = 9  # the least size of any text in a figure as shown there
TIMELINE_IN, EVENT_IN, ERRORS_IN = 7.0, 5.2, 7.0  # the figures' widths (inches)


def legible_pt(width_in: float) -> float:
    """The least font size (pt) that a figure ``width_in`` wide keeps at `LEGIBLE_PX` shown `PHONE_PX` wide."""
    return float(np.ceil(LEGIBLE_PX * 72.0 * width_in / PHONE_PX))


def _fonts(width_in: float) -> dict:
    """matplotlib's font sizes for a figure this wide: every text at `legible_pt` (titles and legends too)."""
    size = legible_pt(width_in)
    return {k: size for k in ("font.size", "axes.titlesize", "axes.labelsize", "xtick.labelsize",
                              "ytick.labelsize", "legend.fontsize", "figure.titlesize")}


PALETTE_COLOURS = 256  # a figure's PNG holds at most this many colours: a third of its RGBA size, no visible change


def _png(fig) -> bytes:
    """The figure as a palette PNG at 180 dpi (2x: shown at half size): plots of a few colours and their
    anti-aliased edges fit 256 colours, which take a third of the bytes of true colour."""
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=180, metadata={"Software": None}, facecolor="white")
    import matplotlib.pyplot as plt

    plt.close(fig)
    image = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
    out = io.BytesIO()
    image.quantize(colors=PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        out, format="PNG", optimize=True)
    return out.getvalue()


def timeline_figure(timeline, report: EventsDocument, truth_rows: list[dict] | None) -> bytes:
    """The residual's |f| and |m| over the log (largest per time bin) with the levels and events."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.rc_context(_fonts(TIMELINE_IN)):
        return _timeline(plt, timeline, report, truth_rows)


def _timeline(plt, timeline, report: EventsDocument, truth_rows: list[dict] | None) -> bytes:
    t, fnorm, mnorm = timeline.series()
    tb, b = timeline.baseline() if hasattr(timeline, "baseline") else (np.zeros(0), np.zeros((0, 6)))
    baseline = report.get("baseline") or {}
    moving = tb.size > 1 and (np.ptp(b[:, :3], axis=0).max() > 1e-6 or baseline.get("shifts"))
    if moving:
        fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(TIMELINE_IN, 7.5), sharex=True,
                                            gridspec_kw={"height_ratios": [3, 3, 2]})
        for k, (axis, color) in enumerate(zip(("fx", "fy", "fz"), ("#1f4e79", "#7d3c98", "#145a32"), strict=True)):
            ax3.plot(tb, b[:, k], lw=0.8, color=color, label=f"{axis} baseline")
        for sh in baseline.get("shifts", []):
            ax3.axvline(sh["t_start"], color="#c0392b", lw=0.8, ls="--")
            label = "payload" if sh["kind"] == "payload" else "shift"
            ax3.annotate(label, (sh["t_start"], 1.0), xycoords=("data", "axes fraction"), color="#c0392b",
                         va="top")
        ax3.set_ylabel("tracked bias [N]")
        ax3.legend(loc="upper right")
    else:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(TIMELINE_IN, 5.5), sharex=True)
    ax1.plot(t, fnorm, lw=0.6, color="#1f4e79", label="|f| residual")
    th = report["thresholds"]
    ax1.axhline(th["on_n"], color="#c0392b", lw=0.8, ls="--", label=f"on {th['on_n']:.2f} N")
    ax1.axhline(th["off_n"], color="#e67e22", lw=0.8, ls=":", label=f"off {th['off_n']:.2f} N")
    ax2.plot(t, mnorm, lw=0.6, color="#145a32", label="|m| residual (about S)")
    for ax in (ax1, ax2):
        for e in report["events"]:
            ax.axvspan(e["t_onset"], e["t_end"], color="#f5b041", alpha=0.35, lw=0)
        for tr in truth_rows or []:
            ax.axvspan(tr["t_start"], tr["t_end"], ymin=0, ymax=0.06, color="#7d3c98", alpha=0.8, lw=0)
    ax1.set_ylabel("force [N]")
    ax2.set_ylabel("moment [N·m]")
    (ax3 if moving else ax2).set_xlabel("t [s] (log time base)")
    ax1.legend(loc="upper right")
    ax2.legend(loc="upper right")
    ax1.set_title("Residual, events shaded" + ("; truth: purple bars" if truth_rows else ""))
    fig.tight_layout()
    return _png(fig)


def _cylinder_mesh(s, T_B_body, n=16):
    """Wireframe lines of an axial primitive (or a box / sphere outline) in B."""
    lines = []
    R = T_B_body[:3, :3] @ s.pose[:3, :3]
    o = T_B_body[:3, :3] @ s.pose[:3, 3] + T_B_body[:3, 3]
    a = np.linspace(0, 2 * np.pi, n + 1)
    if s.kind in ("cylinder", "capsule"):
        for z in (-0.5 * s.length, 0.5 * s.length):
            ring = np.column_stack([s.radius * np.cos(a), s.radius * np.sin(a), np.full(a.size, z)])
            lines.append(ring @ R.T + o)
        for ang in a[:-1:2]:
            seg = np.array([[s.radius * np.cos(ang), s.radius * np.sin(ang), -0.5 * s.length],
                            [s.radius * np.cos(ang), s.radius * np.sin(ang), 0.5 * s.length]])
            lines.append(seg @ R.T + o)
    elif s.kind == "sphere":
        for plane in range(3):
            ring = np.zeros((a.size, 3))
            ring[:, plane] = s.radius * np.cos(a)
            ring[:, (plane + 1) % 3] = s.radius * np.sin(a)
            lines.append(ring @ R.T + o)
    else:
        hx, hy, hz = 0.5 * np.asarray(s.size)
        corners = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
        for i in range(8):
            for j in range(i + 1, 8):
                if np.sum(np.abs(corners[i] - corners[j]) > 1e-12) == 1:
                    lines.append(corners[[i, j]] @ R.T + o)
    return lines


DRAWN_CELL_M = 0.01  # meshes are drawn clustered on a grid this fine: light figures, shapes still plain


@lru_cache(maxsize=256)
def _drawn(mesh) -> np.ndarray:
    """A light copy of a collision mesh for drawing (its own frame)."""
    from ..robot.meshes import decimate

    tris = mesh.triangles
    return tris if tris.shape[0] <= 400 else decimate(tris, DRAWN_CELL_M)


def event_figure(model: RobotModel, q_peak: np.ndarray, event: EventRecord, true_point) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    with plt.rc_context(_fonts(EVENT_IN)):
        return _event(plt, Line3DCollection, Poly3DCollection, model, q_peak, event, true_point)


def _event(plt, Line3DCollection, Poly3DCollection, model: RobotModel, q_peak: np.ndarray, event: EventRecord,
           true_point) -> bytes:
    R, o = forward_kinematics(model, q_peak[None])
    fig = plt.figure(figsize=(EVENT_IN, 5.0))
    ax = fig.add_subplot(111, projection="3d")
    wires: dict[str, list[np.ndarray]] = {"#c0392b": [], "#7f8c8d": []}
    for b, body in enumerate(model.bodies):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R[0, b], o[0, b]
        color = "#c0392b" if body.name == event["link"] else "#7f8c8d"
        wires[color] += [seg for s in body.surfaces for seg in _cylinder_mesh(s, T)]
    for color, segs in wires.items():  # one collection per colour: far faster than a plot call per segment
        if segs:
            ax.add_collection3d(Line3DCollection(segs, colors=color, linewidths=0.6))
    faces: dict[str, list[np.ndarray]] = {"#c0392b": [], "#7f8c8d": []}
    for b, body in enumerate(model.bodies):
        color = "#c0392b" if body.name == event["link"] else "#7f8c8d"
        for ref in body.collision_meshes:
            tris = _drawn(ref.mesh) @ ref.pose[:3, :3].T + ref.pose[:3, 3]
            faces[color].append(tris @ R[0, b].T + o[0, b])
    for color, parts in faces.items():
        if parts:
            ax.add_collection3d(Poly3DCollection(np.concatenate(parts), facecolors=color, edgecolors=color,
                                                 linewidths=0.1, alpha=0.12))
    f, m = np.asarray(event["force"]), np.asarray(event["moment"])
    if np.linalg.norm(f) > 0:
        e = f / np.linalg.norm(f)
        r0 = np.cross(f, m) / (f @ f)
        centre = np.asarray(event["point"]) if event["point"] is not None else r0
        line = centre + np.array([-0.5, 0.5])[:, None] * e
        ax.plot(line[:, 0], line[:, 1], line[:, 2], color="#2874a6", lw=1.2, label="line of action")
        ax.quiver(*(centre - 0.15 * e), *(0.12 * e), color="#2874a6", arrow_length_ratio=0.3)
    if event["point"] is not None:
        ax.scatter(*event["point"], color="#e67e22", s=60, label="estimated point", depthshade=False, zorder=5)
    if true_point is not None:  # drawn last and larger: never hidden under the estimate
        ax.scatter(*true_point, color="#7d3c98", s=110, marker="x", linewidths=2.2, label="true point",
                   depthshade=False, zorder=6)
    allp = o[0]
    span = max(0.35, float(np.ptp(allp, axis=0).max()) * 0.7)
    mid = allp.mean(axis=0)
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(max(-0.05, mid[2] - span), mid[2] + span)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{event['id']} at t = {event['t_peak']:.3f} s: {event['link'] or 'no point'}")
    ax.legend(loc="upper left")
    fig.tight_layout()
    return _png(fig)


def error_figure(report: EventsDocument) -> bytes | None:
    errs = [e["distance_error"] for e in report["events"] if e.get("distance_error") is not None]
    lat = [e["latency_s"] for e in report["events"] if e.get("latency_s") is not None]
    if not errs and not lat:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.rc_context(_fonts(ERRORS_IN)):
        return _errors(plt, errs, lat)


def _errors(plt, errs: list, lat: list) -> bytes:
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(ERRORS_IN, 3.4))
    if errs:
        a1.hist(np.asarray(errs) * 1000, bins=min(30, max(5, len(errs))), color="#1f4e79")
    a1.set_xlabel("position error [mm]")
    a1.set_ylabel("events")
    if lat:
        a2.hist(np.asarray(lat) * 1000, bins=min(30, max(5, len(lat))), color="#145a32")
    a2.set_xlabel("onset error [ms]")
    fig.tight_layout()
    return _png(fig)
