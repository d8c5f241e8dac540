"""report.html's interactive part: the robot at each event's peak in 3D, and a timeline to explore.

Drawn by plotly.js (from the ``plotly`` package, embedded whole: the page needs no network). The page
carries each link's geometry once, in its own frame (primitives tessellated, collision meshes as drawn
in `ftcollide.report.scene`), and each event's link poses; the script poses the links for the event
chosen (from the list, the events table or the timeline) and draws the located link highlighted, the line
of action, the estimated point with its 1σ sphere, and the true point with the error segment when known.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from .scene import Shape, drawn_sigma, robot_entities

DECIMALS = 5  # 10 µm: vertices and poses in the page


def _cylinder(radius: float, length: float, n: int = 20) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n + 1)
    ring = np.column_stack([radius * np.cos(a), radius * np.sin(a)])
    tris = []
    for k in range(n):
        p0, p1 = ring[k], ring[k + 1]
        lo0, lo1 = [*p0, -length / 2], [*p1, -length / 2]
        hi0, hi1 = [*p0, length / 2], [*p1, length / 2]
        tris += [[lo0, lo1, hi1], [lo0, hi1, hi0], [[0, 0, length / 2], hi0, hi1], [[0, 0, -length / 2], lo1, lo0]]
    return np.asarray(tris, dtype=float)


def unit_sphere(n_lat: int = 8, n_lon: int = 14) -> np.ndarray:
    """Triangles (M, 3, 3) of a sphere of radius 1."""
    th = np.linspace(0, np.pi, n_lat + 1)
    ph = np.linspace(0, 2 * np.pi, n_lon + 1)

    def p(i, j):
        return [np.sin(th[i]) * np.cos(ph[j]), np.sin(th[i]) * np.sin(ph[j]), np.cos(th[i])]

    tris = []
    for i in range(n_lat):
        for j in range(n_lon):
            if i > 0:
                tris.append([p(i, j), p(i + 1, j), p(i, j + 1)])
            if i < n_lat - 1:
                tris.append([p(i, j + 1), p(i + 1, j), p(i + 1, j + 1)])
    return np.asarray(tris, dtype=float)


def _box(size) -> np.ndarray:
    h = 0.5 * np.asarray(size, dtype=float)
    c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * h
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return np.asarray([[c[a], c[b], c[d]] for a, b, d, _e in faces] + [[c[a], c[d], c[e]] for a, _b, d, e in faces])


def shape_triangles(s: Shape) -> np.ndarray:
    """A drawn shape's triangles in the frame it is posed in."""
    if s.kind == "mesh":
        assert s.points is not None
        local = np.asarray(s.points, dtype=float)
    elif s.kind == "sphere":
        local = unit_sphere() * (0.5 * s.size[0])
    elif s.kind == "cylinder":
        local = _cylinder(0.5 * s.size[0], s.size[2])
    elif s.kind == "cube":
        local = _box(s.size)
    else:
        return np.zeros((0, 3, 3))
    T = np.asarray(s.pose)
    return local @ T[:3, :3].T + T[:3, 3]


def indexed(triangles: np.ndarray) -> dict[str, list]:
    """Triangles as plotly's mesh3d wants them: unique vertices ``x, y, z`` and faces ``i, j, k``."""
    v = np.round(triangles.reshape(-1, 3), DECIMALS)
    if v.size == 0:
        return {"x": [], "y": [], "z": [], "i": [], "j": [], "k": []}
    unique, inverse = np.unique(v, axis=0, return_inverse=True)
    f = inverse.reshape(-1, 3)
    return {"x": unique[:, 0].tolist(), "y": unique[:, 1].tolist(), "z": unique[:, 2].tolist(),
            "i": f[:, 0].tolist(), "j": f[:, 1].tolist(), "k": f[:, 2].tolist()}


def _rounded(v) -> list[float] | None:
    return None if v is None else [round(float(x), DECIMALS) for x in np.asarray(v, dtype=float).ravel()]


def page_data(report: Mapping[str, Any], model: RobotModel, timeline, true_points: Mapping[str, np.ndarray],
              truth_rows: list[dict] | None = None) -> dict[str, Any]:
    """What the page's script draws: link geometry, each event's poses and contact, the timeline."""
    bodies: list[dict[str, Any]] = []
    body_index: dict[str, int] = {}
    for entity in robot_entities(model):
        tris = np.concatenate([shape_triangles(s) for s in entity.shapes])
        body_index[entity.frame] = len(bodies)
        bodies.append({"name": entity.frame, **indexed(tris)})
    names = [b.name for b in model.bodies]
    events = []
    for e in report["events"]:
        if e.get("q_peak") is None:
            continue
        R, o = forward_kinematics(model, np.asarray(e["q_peak"], dtype=float)[None])
        poses = []
        for entity_name in (str(body["name"]) for body in bodies):
            b = names.index(entity_name)
            poses.append(_rounded(np.r_[R[0, b].ravel(), o[0, b]]))
        located = model.frames[e["link"]][0] if e.get("link") in model.frames else None
        highlighted = body_index.get(names[located], -1) if located is not None else -1
        point = e.get("point")
        f = np.asarray(e["force"], dtype=float)
        d = f / max(float(np.linalg.norm(f)), 1e-300)
        line = None if point is None else _rounded(np.r_[np.asarray(point) - 0.4 * d, np.asarray(point) + 0.15 * d])
        err = e.get("distance_error")
        events.append({"id": e["id"], "link": e.get("link"), "body": highlighted, "poses": poses,
                       "point": _rounded(point), "sigma": drawn_sigma(e.get("uncertainty_m")), "line": line,
                       "truth": _rounded(true_points.get(e["id"])),
                       "label": (f"{e['id']} · {e.get('link') or 'no link'} · {e['peak_force']:.1f} N · t = "
                                 f"{e['t_peak']:.3f} s" + (f" · error {1000 * err:.1f} mm"
                                                          if isinstance(err, int | float) else ""))})
    t, f_env, m_env = timeline.series()
    th = report.get("thresholds") or {}
    data = {"bodies": bodies, "sphere": indexed(unit_sphere()), "events": events,
            "timeline": {"t": np.round(t, 6).tolist(), "f": np.round(f_env, 4).tolist(),
                         "m": np.round(m_env, 4).tolist(), "on": th.get("on_n"), "off": th.get("off_n"),
                         "events": [{"id": e["id"], "t0": e["t_onset"], "t1": e["t_end"], "tp": e["t_peak"],
                                     "peak": e["peak_force"], "link": e.get("link") or ""} for e in report["events"]],
                         "truth": [{"id": tr.get("event_id"), "t0": tr.get("t_start"), "t1": tr.get("t_end")}
                                   for tr in truth_rows or [] if isinstance(tr.get("t_start"), int | float)]}}
    return data


SCRIPT = r"""
(function () {
  const D = JSON.parse(document.getElementById('collide-data').textContent);
  const view = document.getElementById('view3d'), pick = document.getElementById('event-pick');
  const config = {responsive: true, displaylogo: false, scrollZoom: true};
  function posed(b, T) {
    const n = b.x.length, X = new Array(n), Y = new Array(n), Z = new Array(n);
    for (let i = 0; i < n; i++) {
      const x = b.x[i], y = b.y[i], z = b.z[i];
      X[i] = T[0] * x + T[1] * y + T[2] * z + T[9];
      Y[i] = T[3] * x + T[4] * y + T[5] * z + T[10];
      Z[i] = T[6] * x + T[7] * y + T[8] * z + T[11];
    }
    return [X, Y, Z];
  }
  function show(k) {
    const e = D.events[k];
    if (!e) return;
    pick.value = String(k);
    document.querySelectorAll('tr[data-event]').forEach(r => r.classList.toggle('chosen', r.dataset.event === e.id));
    const traces = D.bodies.map((b, bi) => {
      const [X, Y, Z] = posed(b, e.poses[bi]);
      const on = bi === e.body;
      return {type: 'mesh3d', x: X, y: Y, z: Z, i: b.i, j: b.j, k: b.k, name: b.name, hoverinfo: 'name',
              color: on ? '#c0392b' : '#aab0b7', opacity: on ? 1 : 0.6, flatshading: true, showscale: false,
              lighting: {ambient: 0.55, diffuse: 0.8, specular: 0.1}};
    });
    if (e.line) traces.push({type: 'scatter3d', mode: 'lines', name: 'line of action', hoverinfo: 'name',
      x: [e.line[0], e.line[3]], y: [e.line[1], e.line[4]], z: [e.line[2], e.line[5]],
      line: {color: '#2874a6', width: 5}});
    if (e.point) {
      traces.push({type: 'scatter3d', mode: 'markers', name: 'estimated point', x: [e.point[0]], y: [e.point[1]],
        z: [e.point[2]], marker: {size: 4, color: '#e67e22', line: {color: '#873600', width: 1}},
        hovertext: [e.label], hoverinfo: 'text'});
      if (e.sigma > 0) {
        const s = D.sphere, r = e.sigma;
        traces.push({type: 'mesh3d', name: '1σ region', hoverinfo: 'name', color: '#e67e22', opacity: 0.25,
          x: s.x.map(v => e.point[0] + r * v), y: s.y.map(v => e.point[1] + r * v),
          z: s.z.map(v => e.point[2] + r * v), i: s.i, j: s.j, k: s.k});
      }
    }
    if (e.truth) {
      traces.push({type: 'scatter3d', mode: 'markers', name: 'true point', x: [e.truth[0]], y: [e.truth[1]],
        z: [e.truth[2]], marker: {size: 5, color: '#8e44ad', symbol: 'diamond'}, hoverinfo: 'name'});
      if (e.point) traces.push({type: 'scatter3d', mode: 'lines', name: 'error', hoverinfo: 'name',
        x: [e.point[0], e.truth[0]], y: [e.point[1], e.truth[1]], z: [e.point[2], e.truth[2]],
        line: {color: '#8e44ad', width: 4, dash: 'dot'}});
    }
    // framed on the located link (else the point): a cube about it that holds every trace, and on a screen
    // narrower than tall the camera backs off in proportion, so the link stays in view on a phone
    const focus = e.body >= 0 ? traces[e.body] : null;
    const mean = a => a.reduce((s, v) => s + v, 0) / a.length;
    const c = focus ? [mean(focus.x), mean(focus.y), mean(focus.z)] : (e.point || [0, 0, 0]);
    let half = 0.05;  // the robot's bodies, the point and the true point (a line of action may leave the cube)
    const held = [...traces.slice(0, D.bodies.length), {x: [c[0]], y: [c[1]], z: [c[2]]}];
    [e.point, e.truth].forEach(p => { if (p) held.push({x: [p[0]], y: [p[1]], z: [p[2]]}); });
    held.forEach(t => ['x', 'y', 'z'].forEach((a, i) => t[a].forEach(v => {
      half = Math.max(half, Math.abs(v - c[i]));
    })));
    half *= 1.05;
    const range = i => [c[i] - half, c[i] + half];
    const narrow = Math.sqrt(Math.max(1, view.clientHeight / Math.max(view.clientWidth, 1)));
    const camera = (view.layout && view.layout.scene && view.layout.scene.camera) ||
      {eye: {x: 1.25 * narrow, y: 1.25 * narrow, z: 1.25 * narrow}, center: {x: 0, y: 0, z: 0}, up: {x: 0, y: 0, z: 1}};
    const layout = {margin: {l: 0, r: 0, t: 0, b: 0}, showlegend: false, uirevision: 'keep',
      scene: {aspectmode: 'cube', xaxis: {title: {text: 'x (m)'}, range: range(0)},
              yaxis: {title: {text: 'y (m)'}, range: range(1)}, zaxis: {title: {text: 'z (m)'}, range: range(2)},
              camera: camera}};
    document.getElementById('event-label').textContent = e.label;
    Plotly.react(view, traces, layout, config);
  }
  D.events.forEach((e, k) => {
    const o = document.createElement('option');
    o.value = String(k); o.textContent = e.label; pick.appendChild(o);
  });
  pick.addEventListener('change', () => show(Number(pick.value)));
  document.getElementById('view-reset').addEventListener('click', () => {
    const n = 1.25 * Math.sqrt(Math.max(1, view.clientHeight / Math.max(view.clientWidth, 1)));
    Plotly.relayout(view, {'scene.camera': {eye: {x: n, y: n, z: n}, center: {x: 0, y: 0, z: 0},
                                            up: {x: 0, y: 0, z: 1}}});
  });
  function choose(id) {
    const k = D.events.findIndex(e => e.id === id);
    if (k >= 0) { show(k); view.scrollIntoView({behavior: 'smooth', block: 'center'}); }
  }
  document.querySelectorAll('tr[data-event]').forEach(r => r.addEventListener('click', () => choose(r.dataset.event)));
  if (D.events.length) show(0); else view.textContent = 'No event to show.';
  const T = D.timeline, tl = document.getElementById('timeline');
  const shapes = T.events.map(e => ({type: 'rect', xref: 'x', yref: 'paper', x0: e.t0, x1: e.t1, y0: 0, y1: 1,
                                     fillcolor: 'rgba(230,126,34,0.18)', line: {width: 0}}));
  T.truth.forEach(c => shapes.push({type: 'line', xref: 'x', yref: 'paper', x0: c.t0, x1: c.t0, y0: 0, y1: 1,
                                    line: {color: '#8e44ad', width: 1, dash: 'dot'}}));
  [[T.on, 'on'], [T.off, 'off']].forEach(([v, n]) => { if (v != null) shapes.push({type: 'line', xref: 'paper',
    yref: 'y', x0: 0, x1: 1, y0: v, y1: v,
    line: {color: n === 'on' ? '#c0392b' : '#7f8c8d', width: 1, dash: 'dash'}}); });
  Plotly.newPlot(tl, [
    {type: 'scatter', mode: 'lines', name: '|f| (N)', x: T.t, y: T.f, line: {color: '#2874a6', width: 1}},
    {type: 'scatter', mode: 'lines', name: '|m| (N·m)', x: T.t, y: T.m, yaxis: 'y2',
     line: {color: '#27ae60', width: 1}},
    {type: 'scatter', mode: 'markers', name: 'events', x: T.events.map(e => e.tp), y: T.events.map(e => e.peak),
     customdata: T.events.map(e => e.id), text: T.events.map(e => e.id + ' ' + e.link + ' ' + e.peak.toFixed(1) + ' N'),
     hoverinfo: 'text', marker: {size: 10, color: '#e67e22', line: {color: '#873600', width: 1}}}
  ], {margin: {l: 50, r: 50, t: 30, b: 40}, shapes: shapes, hovermode: 'closest',
      legend: {orientation: 'h', x: 0, y: 1.02, yanchor: 'bottom'}, xaxis: {title: {text: 't (s)'}},
      yaxis: {title: {text: '|f| (N)'}}, yaxis2: {title: {text: '|m| (N·m)'}, overlaying: 'y', side: 'right'}},
    config);
  tl.on('plotly_click', ev => {
    const p = ev.points.find(q => q.customdata !== undefined);
    if (p) choose(p.customdata);
  });
})();
"""


PLOTLY_JS = Path(__file__).parent / "assets" / "plotly-gl3d.min.js"  # plotly.js's gl3d bundle (assets/NOTICE.md)


def interactive_section(data: dict[str, Any], shared_script: str | None = None) -> str:
    """The page's interactive part: the timeline, the 3D view with its event list, plotly.js and the script.

    ``shared_script``: the relative path the page loads plotly.js from (a batch's one copy beside its fleet
    report, `PLOTLY_JS`); None embeds it, so the page stands alone."""
    plotly = f"<script src='{shared_script}'></script>" if shared_script else \
        f"<script>{PLOTLY_JS.read_text(encoding='utf-8')}</script>"
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return ("<h2>Explore</h2><p class='hint'>The residual over the log: drag to zoom, hover for values, "
            "double-click to zoom out; click an event (here, in the list or in the events table) to see it in 3D."
            "</p><div id='timeline' class='plot'></div>"
            "<div class='pick'><label for='event-pick'>Event</label> <select id='event-pick'></select> "
            "<button id='view-reset' type='button'>Reset view</button></div>"
            "<p id='event-label' class='hint'></p>"
            "<div id='view3d' class='plot3d' role='img' aria-label=\"The robot at the chosen event's peak in 3D: "
            "drag to turn, scroll or pinch to zoom\"></div>"
            "<p class='hint'>The robot at the event's peak (the located link in red), the line of action in blue, "
            "the estimated point in orange with its 1σ sphere, the true point in purple with the error dotted. "
            "Drag to turn, right-drag to pan, scroll or pinch to zoom.</p>"
            f"<script type='application/json' id='collide-data'>{payload}</script>"
            f"{plotly}<script>{SCRIPT}</script>")
