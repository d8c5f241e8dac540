"""Contact points: each event's wrench, its line of action, and where it meets the robot (Wang et al. 2025, §4).

Per event:

1. **Wrench.** The samples of the plateau (``|f| ≥ plateau × peak``) are moved
   into each link's frame at their own time and averaged there (a mean
   trimmed by 1 % at each end against spikes): the contact is fixed on the
   link, not in the base frame, while the robot keeps moving. A mean, not a
   median: wrenches applied at one point sum to a wrench through that point,
   and on a quantized sensor the median sticks to a quantization level (on a
   hung weight, 0.6 N steps put it 10-50 mm off). The paper takes one sample
   at the cut.
2. **Line and surfaces.** The averaged wrench's line of action, in each
   link's frame, is intersected with that link's surface primitives
   (`ftcollide.stages.geometry`) and mesh triangles (`ftcollide.robot.bvh`). A push
   enters the surface along the force, so the
   contact is the first entry along ``+e`` over all links; a pull (the
   paper's hanging weights) is the last exit. Points are reported in B at
   the event's peak.
3. **Misses and flags.** Where noise makes the line miss every surface, the
   surface point nearest to the line is taken and the miss distance
   reported; past ``miss_tolerance_m`` the point is null. A force below
   ``min_force_n`` or a pitch ``|λ|`` above ``max_pitch_m`` (too much torque
   about the force for a single point contact) is flagged, not forced into
   a point.
4. **Second estimate.** Where the force direction turns during the event, the
   point nearest to all its lines of action (least squares, in the chosen
   link's frame), with the conditioning of that fit.
5. **Uncertainty.** The sensor noise, scaled to the averaged wrench, is
   propagated by Monte Carlo: a 1σ position uncertainty (m) and the
   probability of each candidate link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..base.errors import InputError
from ..robot.bvh import line_crossings, line_nearest, triangle_normals
from ..robot.dynamics import from_sensor_frame
from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from .detect import Detection, Event
from .geometry import closest_surface_point, intersect, line_of_action, nearest_approach
from .options import LocateOptions  # noqa: F401  (the stage's own options)

TRIM = 0.01  # share of samples cut from each end before averaging


def _average(x: np.ndarray) -> np.ndarray:
    """Mean over axis 0 with the extreme ``TRIM`` of each column left out."""
    from scipy.stats import trim_mean

    return np.asarray(trim_mean(x, TRIM, axis=0)) if x.shape[0] >= 1 / TRIM else x.mean(axis=0)




@dataclass
class Choice:
    """The chosen contact for M lines (M = 1 nominal, or the Monte Carlo draws)."""

    point: np.ndarray  # (M, 3) in B, NaN where none
    normal: np.ndarray  # (M, 3) outward normal in B
    body: np.ndarray  # (M,) body index, -1 where none
    case: np.ndarray  # (M,) surface case
    miss: np.ndarray  # (M,) m, 0 when the line hits


@dataclass
class Located:
    """One event with its wrench, point and figures (becomes one entry of events.json)."""

    event: Event
    force_b: np.ndarray
    moment_b: np.ndarray
    pitch_m: float
    samples: int
    q_peak: np.ndarray  # (n,) joint positions at the peak (rad)
    link: str | None
    case: str
    point: np.ndarray | None
    normal: np.ndarray | None
    line_miss_m: float | None
    reason: str | None
    point_lsq: np.ndarray | None = None
    lsq_conditioning: float | None = None
    uncertainty_m: float | None = None
    link_probability: dict[str, float] = field(default_factory=dict)
    baseline: np.ndarray | None = None  # the tracked sensor baseline at the onset (S), relative to the start bias
    # contacts overlapping in time (`ftcollide.stages.overlap`): the others of its event and the wrench it was
    # located from ("alone", "unmixed"), or why the event could not be separated
    overlap_with: list[Located] = field(default_factory=list, repr=False)
    located_from: str | None = None
    not_separated: str | None = None
    stamps_ns: dict[str, int] = field(default_factory=dict)  # onset, peak, end (alarm): the samples' stamps (ns)


def body_frame_wrench(R: np.ndarray, o: np.ndarray, f: np.ndarray, m: np.ndarray):
    """Wrenches (k, 3) in B about B's origin → a body's frame (pose R, o per sample) about its origin."""
    fb = np.einsum("kji,kj->ki", R, f)
    mb = np.einsum("kji,kj->ki", R, m - np.cross(o, f))
    return fb, mb


MESH_CASES = {"push": "mesh-entry", "pull": "mesh-exit"}


def choose_contact(model: RobotModel, wrench_body: dict[int, np.ndarray], T_peak: tuple[np.ndarray, np.ndarray],
                   contact: str, miss_tolerance_m: float) -> Choice:
    """Pick the contact over all surfaces and meshes for M wrenches given in each body's frame.

    A push is the first crossing along the force over every link (primitives
    and mesh triangles alike), a pull the last; a line that crosses nothing
    gets the nearest surface or mesh point within ``miss_tolerance_m``.

    Args:
        wrench_body: body index → (M, 6) wrench in that body's frame (about its origin).
        T_peak: rotations (nb, 3, 3) and origins (nb, 3) of the bodies in B at the peak.
    """
    R, o = T_peak
    M = next(iter(wrench_body.values())).shape[0]
    best_s = np.full(M, np.inf)
    point = np.full((M, 3), np.nan)
    normal = np.full((M, 3), np.nan)
    body_of = np.full(M, -1)
    case = np.full(M, "none", dtype=object)
    near_d = np.full(M, np.inf)
    near_p = np.full((M, 3), np.nan)
    near_n = np.full((M, 3), np.nan)
    near_b = np.full(M, -1)
    near_case = np.full(M, "nearest", dtype=object)
    sign = 1.0 if contact == "push" else -1.0
    lines = {}

    def keep(b, e_B, hit, p_body, n_body, label):
        """Keep the crossings of one surface of body b that come first (push) or last (pull) along the force in B."""
        p_B = p_body @ R[b].T + o[b]
        along = sign * np.einsum("ij,ij->i", p_B, e_B)
        better = hit & (along < best_s)
        best_s[better] = along[better]
        point[better] = p_B[better]
        normal[better] = (n_body @ R[b].T)[better]
        body_of[better] = b
        case[better] = label[better] if isinstance(label, np.ndarray) else label

    for b, w in wrench_body.items():
        line = line_of_action(w[:, :3], w[:, 3:])
        e_B = line.direction @ R[b].T
        lines[b] = line
        for s in model.bodies[b].surfaces:
            Rs, ts = s.pose[:3, :3], s.pose[:3, 3]
            p0 = (line.point - ts) @ Rs
            e = line.direction @ Rs
            c = intersect(s.kind, p0, e, radius=s.radius, length=s.length, size=s.size)
            h = c.h_in if contact == "push" else c.h_out
            n_local = c.normal_in if contact == "push" else c.normal_out
            p_local = p0 + np.where(c.hit, h, 0.0)[:, None] * e
            keep(b, e_B, c.hit, p_local @ Rs.T + ts, n_local @ Rs.T, c.case)
        for ref in model.bodies[b].collision_meshes:
            Rm, tm = ref.pose[:3, :3], ref.pose[:3, 3]
            p0, e = (line.point - tm) @ Rm, line.direction @ Rm
            cr = line_crossings(ref.loaded.bvh, p0, e)
            h, tri = (cr.h_first, cr.tri_first) if contact == "push" else (cr.h_last, cr.tri_last)
            hit = tri >= 0
            n_local = triangle_normals(ref.loaded.triangles[np.where(hit, tri, 0)])
            # outward at an entry faces the force, at an exit goes with it: whatever the triangles' winding
            n_local *= np.where(sign * np.einsum("ij,ij->i", n_local, e) > 0, -1.0, 1.0)[:, None]
            p_local = p0 + np.where(hit, h, 0.0)[:, None] * e
            keep(b, e_B, hit, p_local @ Rm.T + tm, n_local @ Rm.T, MESH_CASES[contact])
    none = body_of < 0
    if none.any():  # the nearest surface or mesh point, for lines that cross nothing at all
        rows = np.flatnonzero(none)
        for b, line in lines.items():
            for s in model.bodies[b].surfaces:
                Rs, ts = s.pose[:3, :3], s.pose[:3, 3]
                p0, e = (line.point[rows] - ts) @ Rs, line.direction[rows] @ Rs
                hh, dist = nearest_approach(s.kind, p0, e, reach=2.0 + float(np.abs(p0).max()), radius=s.radius,
                                            length=s.length, size=s.size)
                closer = dist < near_d[rows]
                if closer.any():
                    r = rows[closer]
                    q_local, n_l = closest_surface_point(s.kind, p0[closer] + hh[closer, None] * e[closer],
                                                         radius=s.radius, length=s.length, size=s.size)
                    near_d[r] = dist[closer]
                    near_p[r] = (q_local @ Rs.T + ts) @ R[b].T + o[b]
                    near_n[r] = n_l @ Rs.T @ R[b].T
                    near_b[r] = b
                    near_case[r] = "nearest"
            for ref in model.bodies[b].collision_meshes:
                Rm, tm = ref.pose[:3, :3], ref.pose[:3, 3]
                p0, e = (line.point[rows] - tm) @ Rm, line.direction[rows] @ Rm
                dist, p_local, tri = line_nearest(ref.loaded.bvh, p0, e, min(miss_tolerance_m, 1.0))
                closer = dist < near_d[rows]
                if not closer.any():
                    continue
                r = rows[closer]
                n_local = triangle_normals(ref.loaded.triangles[tri[closer]])
                towards = p0[closer] + np.einsum("ij,ij->i", p_local[closer] - p0[closer], e[closer])[:, None] \
                    * e[closer] - p_local[closer]  # from the mesh point to the line
                n_local *= np.where(np.einsum("ij,ij->i", n_local, towards) < 0, -1.0, 1.0)[:, None]
                near_d[r] = dist[closer]
                near_p[r] = (p_local[closer] @ Rm.T + tm) @ R[b].T + o[b]
                near_n[r] = n_local @ Rm.T @ R[b].T
                near_b[r] = b
                near_case[r] = "mesh-nearest"
    miss = np.zeros(M)
    use_near = none & (near_d <= miss_tolerance_m)
    point[use_near] = near_p[use_near]
    normal[use_near] = near_n[use_near]
    body_of[use_near] = near_b[use_near]
    case[use_near] = near_case[use_near]
    miss[none] = near_d[none]
    return Choice(point, normal, body_of, case, miss)


def _lsq_point(fb: np.ndarray, mb: np.ndarray) -> tuple[np.ndarray | None, float]:
    """The point nearest to every line of action (k samples), and λ_min/λ_max of the normal matrix."""
    line = line_of_action(fb, mb)
    P = np.eye(3)[None] - np.einsum("ki,kj->kij", line.direction, line.direction)
    A = P.sum(axis=0)
    bvec = np.einsum("kij,kj->i", P, line.point)
    eig = np.linalg.eigvalsh(A)
    conditioning = float(eig[0] / eig[-1]) if eig[-1] > 0 else 0.0
    if conditioning < 1e-3:
        return None, conditioning
    return np.linalg.solve(A, bvec), conditioning


def locate_events(
    model: RobotModel,
    t: np.ndarray,
    q: np.ndarray,
    residual_s: np.ndarray,
    detection: Detection,
    options: LocateOptions = LocateOptions(),
) -> list[Located]:
    """Locate the contact of every detected event.

    Args:
        model: the robot (surfaces per link).
        t: (N,) times; q: (n, N) joint positions (rad); residual_s: (6, N) residual in S.
        detection: the events and the noise they were found with.
        options: contact rule, plateau, tolerances, Monte Carlo draws.
    """
    bodies = check_surfaces(model)
    rng = np.random.default_rng(options.seed)
    out = []
    for ev in detection.events:
        out.append(locate_one(model, t, q, residual_s, ev, detection, options, bodies, rng))
    return out


def check_surfaces(model: RobotModel) -> list[int]:
    """The bodies with surface primitives or usable collision meshes.

    Raises:
        InputError: the model has none to locate contacts on.
    """
    bodies = [b for b, body in enumerate(model.bodies) if body.has_geometry]
    if not bodies:
        raise InputError(model.source or model.name, "", "links with surface primitives (cylinder, capsule, "
                         "sphere, box, or STL/OBJ/Collada meshes) to locate contacts on; this model has none usable "
                         "(`collide model` says why)")
    return bodies


def locate_one(model, t, q, residual_s, ev: Event, detection: Detection, options: LocateOptions, bodies, rng):
    """One event; ``t``, ``q``, ``residual_s`` hold (at least) its samples, and its indices point into them."""
    seg = slice(ev.onset, ev.end + 1)
    f_seg = residual_s[:3, seg]
    fnorm = np.sqrt(np.einsum("ij,ij->j", f_seg, f_seg))
    idx = ev.onset + np.flatnonzero(fnorm >= options.plateau * fnorm.max())  # of the residual located here
    w_B = from_sensor_frame(model, residual_s[:, idx].T)  # (k, 6) in B
    R, o = forward_kinematics(model, q[:, idx].T)  # (k, nb, 3, 3), (k, nb, 3)
    Rp, op = forward_kinematics(model, q[:, ev.peak][None])
    T_peak = (Rp[0], op[0])
    force_b = _average(w_B[:, :3])
    moment_b = _average(w_B[:, 3:])
    wrench_body = {}
    per_sample = {}
    for b in bodies:
        fb, mb = body_frame_wrench(R[:, b], o[:, b], w_B[:, :3], w_B[:, 3:])
        per_sample[b] = (fb, mb)
        wrench_body[b] = np.concatenate([_average(fb), _average(mb)])[None]
    line_b = line_of_action(force_b[None], moment_b[None])
    base = dict(event=ev, force_b=force_b, moment_b=moment_b, pitch_m=float(line_b.pitch[0]), samples=int(idx.size),
                q_peak=q[:, ev.peak].copy())
    magnitude = float(line_b.magnitude[0])
    if magnitude < options.min_force_n:
        return Located(**base, link=None, case="flagged", point=None, normal=None, line_miss_m=None,
                       reason=f"force {magnitude:.2f} N is below {options.min_force_n:g} N: too small to locate")
    if abs(base["pitch_m"]) > options.max_pitch_m:
        return Located(**base, link=None, case="flagged", point=None, normal=None, line_miss_m=None,
                       reason=f"pitch |λ| = {abs(base['pitch_m']):.3f} m exceeds {options.max_pitch_m:g} m: "
                       "not a single point contact (contact torque, two contacts or model error)")
    choice = choose_contact(model, wrench_body, T_peak, options.contact, options.miss_tolerance_m)
    b = int(choice.body[0])
    if b < 0:
        return Located(**base, link=None, case="miss", point=None, normal=None,
                       line_miss_m=float(choice.miss[0]),
                       reason=f"the line of action passes {1000 * choice.miss[0]:.1f} mm from every surface "
                       f"(tolerance {1000 * options.miss_tolerance_m:g} mm)")
    located = Located(**base, link=model.bodies[b].name, case=str(choice.case[0]), point=choice.point[0],
                      normal=choice.normal[0], line_miss_m=float(choice.miss[0]), reason=None)
    # second estimate: the point nearest to all lines, in the chosen link's frame
    if idx.size >= 3:
        p_lsq, cond = _lsq_point(*per_sample[b])
        located.lsq_conditioning = cond
        if p_lsq is not None:
            located.point_lsq = T_peak[0][b] @ p_lsq + T_peak[1][b]
    if options.draws > 0:
        _uncertainty(model, located, wrench_body, T_peak, detection, idx.size, options, rng)
    return located


def _uncertainty(model, located: Located, wrench_body, T_peak, detection: Detection, n: int,
                 options: LocateOptions, rng) -> None:
    """Monte Carlo over the noise of the averaged wrench: 1σ position spread and link probabilities."""
    K = options.draws
    sigma = detection.noise.sigma / np.sqrt(max(n, 1))
    noise_s = rng.normal(size=(K, 6)) * sigma
    noise_b = from_sensor_frame(model, noise_s)
    R, o = T_peak
    draws = {}
    for b, w in wrench_body.items():
        df, dm = body_frame_wrench(np.broadcast_to(R[b], (K, 3, 3)), np.broadcast_to(o[b], (K, 3)),
                             noise_b[:, :3], noise_b[:, 3:])
        draws[b] = w + np.concatenate([df, dm], axis=1)
    choice = choose_contact(model, draws, T_peak, options.contact, options.miss_tolerance_m)
    ok = choice.body >= 0
    if ok.any():
        d = choice.point[ok] - located.point
        located.uncertainty_m = float(np.sqrt(np.mean(np.einsum("ij,ij->i", d, d))))
    names = {int(b): model.bodies[int(b)].name for b in np.unique(choice.body[ok])}
    probs = {names[b]: float(np.mean(choice.body == b)) for b in sorted(names)}
    if (~ok).any():
        probs["none"] = float(np.mean(~ok))
    located.link_probability = dict(sorted(probs.items(), key=lambda kv: -kv[1]))



def _span(kind: str, p, e, radius: float, length: float, size) -> tuple[float, float] | None:
    """Where one line ``p + h e`` (e unit) is inside a primitive, in its own frame: ``(h_in, h_out)`` or None;
    the same solids as `ftcollide.stages.geometry.intersect`, for one line in plain arithmetic."""
    if kind == "sphere":
        return _sphere_span(p, e, radius, 0.0)
    if kind == "box":
        lo, hi = -math.inf, math.inf
        for k in range(3):
            h = 0.5 * size[k]
            if abs(e[k]) < 1e-12:
                if abs(p[k]) > h:
                    return None
                continue
            a, b = (-h - p[k]) / e[k], (h - p[k]) / e[k]
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        return (lo, hi) if hi >= lo else None
    half = 0.5 * length
    side = _cylinder_span(p, e, radius, half)
    if kind == "cylinder":
        return side
    if kind == "capsule":
        spans = [s for s in (side, _sphere_span(p, e, radius, -half), _sphere_span(p, e, radius, half)) if s]
        return (min(s[0] for s in spans), max(s[1] for s in spans)) if spans else None
    raise ValueError(f"unknown surface kind {kind!r}")


def _sphere_span(p, e, radius: float, z: float):
    x, y, w = p[0], p[1], p[2] - z
    b = x * e[0] + y * e[1] + w * e[2]
    disc = b * b - (x * x + y * y + w * w - radius * radius)
    if disc < 0:
        return None
    root = math.sqrt(disc)
    return -b - root, -b + root


def _cylinder_span(p, e, radius: float, half: float):
    a = e[0] * e[0] + e[1] * e[1]
    c = p[0] * p[0] + p[1] * p[1] - radius * radius
    if a < 1e-12:
        if c > 0:
            return None
        h1, h2 = -math.inf, math.inf
    else:
        b = 2.0 * (p[0] * e[0] + p[1] * e[1])
        delta = b * b - 4.0 * a * c
        if delta < 0:
            return None
        root = math.sqrt(delta)
        h1, h2 = (-b - root) / (2.0 * a), (-b + root) / (2.0 * a)
    if abs(e[2]) < 1e-12:
        if abs(p[2]) > half:
            return None
        z_lo, z_hi = -math.inf, math.inf
    else:
        za, zb = (-half - p[2]) / e[2], (half - p[2]) / e[2]
        z_lo, z_hi = min(za, zb), max(za, zb)
    lo, hi = max(h1, z_lo), min(h2, z_hi)
    return (lo, hi) if hi >= lo and math.isfinite(lo) else None


def first_crossing(model: RobotModel, R: np.ndarray, o: np.ndarray, force: np.ndarray, moment: np.ndarray,
                   contact: str = "push") -> tuple[int, np.ndarray] | None:
    """The contact of one wrench (in B, about B's origin) on the robot's primitives, the bodies at poses ``R``
    (nb, 3, 3), ``o`` (nb, 3): ``(body, point in B)`` where its line of action first enters a surface along
    the force (push) or last leaves one (pull), or None when it crosses none. What `choose_contact` picks for
    a line that crosses a primitive, at a fraction of its cost for one line; the readable statement of what
    `ftcollide.stages.alarm_point` compiles for a watch's alarm (models with meshes take `choose_contact`)."""
    line = line_of_action(force[None], moment[None])
    r0, e = line.point[0], line.direction[0]
    best, found = math.inf, None
    sign = 1.0 if contact == "push" else -1.0
    for b, body in enumerate(model.bodies):
        for s in body.surfaces:
            Rs = R[b] @ s.pose[:3, :3]
            ts = R[b] @ s.pose[:3, 3] + o[b]
            span = _span(s.kind, ((r0 - ts) @ Rs).tolist(), (e @ Rs).tolist(), s.radius, s.length, s.size)
            if span is None:
                continue
            h = span[0] if contact == "push" else span[1]
            if sign * h < best:
                best, found = sign * h, (b, r0 + h * e)
    return found
