"""Simulated recordings with known contacts: MuJoCo's physics, a sensor model, ground truth.

Simulated data for accuracy checks comes from MuJoCo, not from our own
dynamics, so that our model is never graded by itself. A recording is a
prescribed motion (``q``, ``dq``, ``ddq``), contacts (a point fixed on a
link, a force of given magnitude and direction over a time window), and a
sensor model (bias, white noise, quantization) applied to the wrench MuJoCo
computes. Encoders can be quantized too.

The ground truth has the contract's columns (``event_id t_start t_end link x
y z fx fy fz``: point and force in B at the contact's middle sample) and,
as extra columns, ``t_point`` (that sample's time) and ``x_link y_link
z_link`` (the point in the link's frame, which does not move with the robot).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..robot.kinematics import forward_kinematics
from ..robot.model import RobotModel
from ..stages.geometry import signed_distance
from .mujoco_engine import MujocoRobot, require_mujoco
from .options import ExcitationOptions

AXES = ("fx", "fy", "fz", "mx", "my", "mz")


@dataclass(frozen=True)
class SensorModel:
    """What the F/T sensor does to the true wrench, per axis: bias, noise σ, saturation at ``±full_scale``
    (None: none), then the quantization step (so a clipped channel reads the step nearest its range, 249.99
    for a 250 N range in steps of 0.03 N, as a sensor that scales its clipped counts does) and a latency
    (the reading stamped ``t`` is the wrench at ``t − latency_s``, linearly interpolated; held at the first
    sample before it).

    A real strain-gauge sensor's offset also moves (`drift`): a warm-up
    ``warmup × (1 − exp(−t / warmup_tau_s))`` from the log's start, a wander
    (a random walk pulled back to zero with time constant ``wander_tau_s``,
    of stationary σ ``wander`` per axis), and steps (``steps``: ``(t, six
    values)`` pairs added from ``t`` on: a cable pulled tight, a sensor that
    jumps).

    What the cell adds: mains ``hum`` (amplitudes per axis at ``hum_hz``, a
    random phase each) and a mount resonance (``resonance_hz`` > 0: the wrench
    reaches the gauges through a second-order mode of damping ratio
    ``resonance_damping``, unit gain at rest, so motion and impacts ring).
    """

    bias: tuple[float, ...] = (0.0,) * 6
    noise: tuple[float, ...] = (0.0,) * 6
    resolution: tuple[float, ...] = (0.0,) * 6
    full_scale: tuple[float, ...] | None = None
    latency_s: float = 0.0
    warmup: tuple[float, ...] = (0.0,) * 6
    warmup_tau_s: float = 180.0
    wander: tuple[float, ...] = (0.0,) * 6
    wander_tau_s: float = 120.0
    steps: tuple = ()
    hum: tuple[float, ...] = (0.0,) * 6
    hum_hz: float = 50.0
    resonance_hz: float = 0.0
    resonance_damping: float = 0.05

    def drift(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The offset's motion (N, 6) at times ``t`` (warm-up, wander and steps; zeros when there are none)."""
        out = np.zeros((t.size, 6))
        u = t - t[0]
        if any(self.warmup):
            out += np.outer(1.0 - np.exp(-u / self.warmup_tau_s), self.warmup)
        if any(self.wander):
            from scipy.signal import lfilter

            dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
            a = np.exp(-dt / self.wander_tau_s)
            white = rng.normal(size=(t.size, 6))
            out += lfilter([np.sqrt(1.0 - a * a)], [1.0, -a], white, axis=0) * np.asarray(self.wander)
        for t_step, values in self.steps:
            out[t >= t_step] += np.asarray(values, dtype=float)
        return out

    def read(self, wrench: np.ndarray, rng: np.random.Generator, t: np.ndarray | None = None) -> np.ndarray:
        """Readings (N, 6) of the true wrench (N, 6) at times ``t`` (needed for a latency, drift, hum or mode)."""
        moving = any(self.warmup) or any(self.wander) or bool(self.steps)
        if (self.latency_s > 0 or moving or any(self.hum) or self.resonance_hz > 0) and t is None:
            raise ValueError("a sensor latency, drift, hum or resonance needs the sample times")
        if self.resonance_hz > 0 and t is not None:
            wrench = mount_resonance(wrench, t, self.resonance_hz, self.resonance_damping)
        if self.latency_s > 0 and t is not None:
            wrench = np.stack([np.interp(t - self.latency_s, t, wrench[:, k]) for k in range(6)], axis=1)
        out = wrench + np.asarray(self.bias) + rng.normal(size=wrench.shape) * np.asarray(self.noise)
        if moving and t is not None:
            out += self.drift(t, rng)
        if any(self.hum) and t is not None:
            phase = rng.uniform(0.0, 2 * np.pi, 6)
            out += np.sin(2 * np.pi * self.hum_hz * t[:, None] + phase) * np.asarray(self.hum)
        if self.full_scale is not None:  # the gauges clip; the counts are then scaled and quantized
            fs = np.asarray(self.full_scale, dtype=float)
            out = np.clip(out, -fs, fs)
        step = np.asarray(self.resolution, dtype=float)
        return np.where(step > 0, np.round(out / np.where(step > 0, step, 1.0)) * step, out)


def mount_resonance(wrench: np.ndarray, t: np.ndarray, f_hz: float, damping: float) -> np.ndarray:
    """The wrench (N, 6) through ``ω² / (s² + 2ζωs + ω²)`` (bilinear, pre-warped at ``f_hz``), at rest at first."""
    from scipy.signal import bilinear, lfilter, lfilter_zi

    fs = 1.0 / float(np.median(np.diff(t)))
    w = 2 * fs * np.tan(np.pi * f_hz / fs)  # pre-warped, so the mode rings at f_hz
    b, a = bilinear([w * w], [1.0, 2 * damping * w, w * w], fs)
    zi = lfilter_zi(b, a)
    return np.stack([lfilter(b, a, wrench[:, k], zi=zi * wrench[0, k])[0] for k in range(6)], axis=1)


@dataclass(frozen=True)
class Cable:
    """A cable, hose or dress pack: a spring from ``point_link`` (fixed on ``link``) to ``anchor_b`` (fixed in
    the cell, in B). Its tension is ``preload_n + stiffness_n_m × (length − rest_length_m)`` (never below 0):
    a wrench the configuration sets, which the rigid-body model does not hold."""

    link: str
    point_link: tuple[float, float, float]
    anchor_b: tuple[float, float, float]
    stiffness_n_m: float
    rest_length_m: float = 0.0
    preload_n: float = 0.0

    def force(self, point_b: np.ndarray) -> np.ndarray:
        """The pull (N, 3) on the robot, in B, with its attachment at ``point_b`` (N, 3)."""
        to_anchor = np.asarray(self.anchor_b) - point_b
        length = np.linalg.norm(to_anchor, axis=1)
        tension = np.maximum(self.preload_n + self.stiffness_n_m * (length - self.rest_length_m), 0.0)
        return to_anchor * (tension / np.maximum(length, 1e-9))[:, None]


@dataclass(frozen=True)
class Payload:
    """A rigid part taken up on ``link`` at ``t_pick`` and put down at ``t_place`` (its weight and inertia ride
    on the link in between): mass (kg), centre of mass (m, link frame), inertia about it (kg·m², link axes)."""

    link: str
    mass_kg: float
    com_m: tuple[float, float, float]
    t_pick: float
    t_place: float = np.inf
    inertia: tuple[float, ...] = (0.0,) * 6  # ixx ixy ixz iyy iyz izz

    def on(self, model: RobotModel) -> RobotModel:
        """The robot carrying the payload."""
        import dataclasses

        from ..robot.model import Link, combine, frozen
        from ..robot.spatial import inertia_matrix

        b = model.body_index(self.link)
        T = np.asarray(model.frames[self.link][1])  # the link in its body's frame
        part = Link("payload", self.mass_kg, frozen(self.com_m), frozen(inertia_matrix(*self.inertia)))
        body = model.bodies[b]
        carried = dataclasses.replace(combine(body.name, [(body, np.eye(4)), (part, T)]), surfaces=body.surfaces,
                                      meshes=body.meshes)
        bodies = list(model.bodies)
        bodies[b] = carried
        return dataclasses.replace(model, base=bodies[0], links=tuple(bodies[1:]))


@dataclass(frozen=True)
class Contact:
    """A force on a link: at ``point_link`` (link frame), along ``direction`` (unit), between two times.

    ``frame`` says whether the direction is fixed on the link (``"link"``, a
    push that turns with it) or in B (``"base"``, e.g. gravity on a hung weight).
    """

    id: str
    link: str
    point_link: tuple[float, float, float]
    direction: tuple[float, float, float]
    magnitude_n: float
    t_start: float
    t_end: float
    frame: str = "link"
    profile: str = "step"
    rise_s: float = 0.0  # ``hand``: the time its force takes to build up, and to ease off at the end
    fall_s: float = 0.0
    vary: float = 0.0  # ``hand``: while held, the force varies by this share of it (a sine), ...
    vary_hz: float = 1.0  # ... at this rate, from this phase (rad)
    phase: float = 0.0
    sway_rad: float = 0.0  # the force's direction swings by this angle (a weight on a string), ...
    sway_hz: float = 1.0  # ... at this rate, about an axis across it

    def shape(self, t: np.ndarray) -> np.ndarray:
        """The force's magnitude over time as a fraction of ``magnitude_n`` (0 outside the window).

        ``step``: constant; ``half-sine``: an impact rising and falling; ``ramp``: rising
        linearly to full at the end; ``cut``: a hung weight, full until the rope is cut at
        ``t_end`` (the paper's experiment, with ``t_start`` when it was hung); ``hand``: as a hand
        pushes, building up over ``rise_s`` and easing off over ``fall_s`` (raised-cosine edges),
        varying by ``vary`` of itself while held.
        """
        u = (t - self.t_start) / max(self.t_end - self.t_start, 1e-12)
        inside = (t >= self.t_start) & (t < self.t_end)
        if self.profile == "half-sine":
            return np.where(inside, np.sin(np.pi * u), 0.0)
        if self.profile == "ramp":
            return np.where(inside, u, 0.0)
        if self.profile in ("step", "cut"):
            return inside.astype(float)
        if self.profile == "hand":
            up = _edge((t - self.t_start) / max(self.rise_s, 1e-12))
            down = _edge((self.t_end - t) / max(self.fall_s, 1e-12))
            held = 1.0 + self.vary * np.sin(2 * np.pi * self.vary_hz * (t - self.t_start) + self.phase)
            return np.where(inside, np.minimum(up, down) * held, 0.0)
        raise ValueError(f"unknown contact profile {self.profile!r}")

    def directions(self, d: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The unit direction (N, 3) at times ``t``: ``d`` swung by ``sway_rad`` about an axis across it."""
        if self.sway_rad == 0.0:
            return np.broadcast_to(d, (t.size, 3))
        across = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
        across /= np.linalg.norm(across)
        angle = self.sway_rad * np.sin(2 * np.pi * self.sway_hz * (t - self.t_start))
        other = np.cross(across, d)  # d turned about `across`: in the plane of d and `other`
        return np.cos(angle)[:, None] * d + np.sin(angle)[:, None] * other


def _edge(u: np.ndarray) -> np.ndarray:
    """A raised-cosine edge: 0 at u ≤ 0, 1 at u ≥ 1, smooth between."""
    v = np.clip(u, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * v)


def sine_motion(t: np.ndarray, n: int, amp: float = 0.6, speed: float = 1.0, rest_s: float = 0.0):
    """Exact q, dq, ddq of joint sines, at rest (q = q0) until ``rest_s`` then ramping in."""
    w = speed * np.array([1.3, 0.9, 1.7, 2.3, 1.9, 2.9, 1.1, 2.1])[:n]
    q0 = np.array([0.3, -0.5, 1.0, -0.2, 0.8, 0.1, 0.0, 0.0])[:n]
    tt = np.clip(t - rest_s, 0.0, None)
    # amplitude ramps as 1 - exp(-tt²): smooth start from rest
    env = 1.0 - np.exp(-(tt**2))
    denv = 2 * tt * np.exp(-(tt**2))
    ddenv = (2 - 4 * tt**2) * np.exp(-(tt**2)) * (t > rest_s)
    s, c = np.sin(np.outer(tt, w)), np.cos(np.outer(tt, w))
    q = q0 + amp * env[:, None] * s
    dq = amp * (denv[:, None] * s + env[:, None] * w * c)
    ddq = amp * (ddenv[:, None] * s + 2 * denv[:, None] * w * c - env[:, None] * w**2 * s)
    return q, dq, ddq


# The paper's end-point rectangle (§5): seconds per side and the dwell after each side, per speed.
RECTANGLE_SPEEDS = {"fast": (1.0, 1.0), "medium": (1.5, 0.5), "slow": (2.0, 0.0)}
RECTANGLE_SIDES = ((-1.0, 0.0), (0.0, 1.0), (1.0, 0.0), (0.0, -1.0))  # −x, +y, +x (4–6 s when slow), −y
RECTANGLE_Q0 = (0.0, -0.3, 1.6, 0.3, 1.57, 0.0)  # AUBO-i5: tool down, 0.58 m out, Jacobian condition ≤ 9


def step5(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quintic step ``s(u) = 10u³ − 15u⁴ + 6u⁵`` on [0, 1] (ADAMS' STEP5) and its first two derivatives."""
    u = np.clip(u, 0.0, 1.0)
    inside = (u > 0) & (u < 1)
    return (u**3 * (10 - 15 * u + 6 * u**2), np.where(inside, 30 * u**2 * (1 - u) ** 2, 0.0),
            np.where(inside, 60 * u * (1 - u) * (1 - 2 * u), 0.0))


def rectangle_path(t: np.ndarray, speed: str = "medium", size=(0.2, 0.3), rest_s: float = 1.0):
    """The end point's offset from its start, velocity and acceleration (each (N, 3), in B).

    The point rests for ``rest_s``, then runs the rectangle (``size`` m along x and y)
    side by side, each side a quintic step of the speed's duration followed by its dwell:
    ``x(t) = x0 + Σ_k Δx_k s((t − t_k)/T)``, and the same for y. One lap is 8 s at every speed.
    """
    side, dwell = RECTANGLE_SPEEDS[speed]
    off, vel, acc = (np.zeros((t.size, 3)) for _ in range(3))
    for k, (sx, sy) in enumerate(RECTANGLE_SIDES):
        d = np.array([sx * size[0], sy * size[1], 0.0])
        s, ds, dds = step5((t - rest_s - k * (side + dwell)) / side)
        off += s[:, None] * d
        vel += ds[:, None] * d / side
        acc += dds[:, None] * d / side**2
    return off, vel, acc


def rectangle_motion(model: RobotModel, t: np.ndarray, speed: str = "medium", size=(0.2, 0.3),
                     rest_s: float = 1.0, q0=RECTANGLE_Q0):
    """Exact q, dq, ddq that drive the last link's origin around the rectangle, its orientation held.

    Inverse kinematics from the start pose ``q0``; then ``q̇ = J⁻¹ [v; 0]`` and
    ``q̈ = J⁻¹ ([a; 0] − J̇ q̇)`` from the same Jacobian, so the three agree exactly.
    """
    from ..robot.kinematics import inverse_kinematics, jacobian

    q0 = np.asarray(q0, dtype=float)[: model.n_joints]
    R0, o0 = forward_kinematics(model, q0[None])
    off, vel, acc = rectangle_path(t, speed, size, rest_s)
    q = inverse_kinematics(model, o0[0, -1] + off, R0[0, -1], q0)
    J, _ = jacobian(model, q)
    twist = np.concatenate([vel, np.zeros_like(vel)], axis=1)
    dq = np.linalg.solve(J, twist[:, :, None])[:, :, 0]
    _, bias = jacobian(model, q, dq=dq)
    ddq = np.linalg.solve(J, (np.concatenate([acc, np.zeros_like(acc)], axis=1) - bias)[:, :, None])[:, :, 0]
    return q, dq, ddq


def surface_point(model: RobotModel, link: str, surface: int, angle: float, along: float):
    """A point on an axial surface (cylinder or capsule side) of ``link`` and the inward direction there.

    Args:
        angle: around the axis (rad); along: 0 at the bottom end, 1 at the top.

    Returns:
        ``(point, inward)`` in the link's frame.
    """
    body = model.bodies[model.body_index(link)]
    s = body.surfaces[surface]
    T_body_link = model.frames[link][1]
    local = np.array([s.radius * np.cos(angle), s.radius * np.sin(angle), (along - 0.5) * s.length])
    normal = np.array([np.cos(angle), np.sin(angle), 0.0])
    R, p = s.pose[:3, :3], s.pose[:3, 3]
    point_body, inward_body = R @ local + p, -(R @ normal)
    # back from the merged body's frame into the link's own
    Tl = np.asarray(T_body_link)
    return Tl[:3, :3].T @ (point_body - Tl[:3, 3]), Tl[:3, :3].T @ inward_body


@dataclass
class Recording:
    columns: dict[str, np.ndarray]
    truth: list[dict]
    wrench_true: np.ndarray = field(repr=False)
    contact_index: np.ndarray = field(repr=False)  # (N,) index into contacts (the first), -1 where none
    wrench_kept: np.ndarray | None = field(default=None, repr=False)  # (N,) the samples the recorder kept
    wrench_stamps: np.ndarray | None = field(default=None, repr=False)  # (N,) their stamps as written


def simulate(
    model: RobotModel,
    t: np.ndarray,
    q: np.ndarray,
    dq: np.ndarray,
    ddq: np.ndarray,
    contacts: Sequence[Contact] = (),
    sensor: SensorModel = SensorModel(),
    rng: np.random.Generator | None = None,
    encoder_step: float = 0.0,
    with_dq: bool = True,
    with_ddq: bool = False,
    encoder_noise: float = 0.0,
    payloads: tuple[Payload, ...] = (),
    cables: tuple[Cable, ...] = (),
    logged: tuple[np.ndarray, np.ndarray] | None = None,
) -> Recording:
    """Simulate a recording with MuJoCo.

    Args:
        model: the robot (its sensor mount and sign apply to the readings).
        t: (N,) times; q, dq, ddq: (N, n) exact motion.
        contacts: forces on links; they may overlap in time (two hands on the arm).
        sensor: bias, noise, quantization of the readings.
        encoder_step: quantization of the logged joint positions (rad), 0 for none.
        encoder_noise: σ of white noise on the logged joint positions (rad), before quantization.
        with_dq, with_ddq: whether the log carries velocities / accelerations.
        payloads: parts carried between two times (MuJoCo simulates the robot carrying each then).
        cables: springs from links to the cell, pulling all the time.
        logged: the joint positions and velocities the log carries (N, n) when they are not ``q, dq`` at
            the same stamps (joint stamps late: the motion at ``t − lag``).
    """
    mujoco = require_mujoco()
    rng = rng or np.random.default_rng(0)
    N = t.shape[0]
    robot = MujocoRobot(model)
    slots = _slots(t, contacts) + len(cables)
    ext_body = np.full((N, slots), -1)
    ext_point = np.zeros((N, slots, 3))
    ext_force = np.zeros((N, slots, 3))
    index = np.full(N, -1)
    used = np.zeros((N, slots), dtype=bool)
    slot_of: dict[int, int] = {}

    def pose(body: int, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The body's orientation and origin in B at those samples, from MuJoCo's own kinematics."""
        R, o = np.empty((rows.size, 3, 3)), np.empty((rows.size, 3))
        for j, i in enumerate(rows):
            robot.d.qpos[robot.qadr] = q[i]
            mujoco.mj_kinematics(robot.m, robot.d)
            R[j] = robot.d.xmat[robot.body_ids[body]].reshape(3, 3)
            o[j] = robot.d.xpos[robot.body_ids[body]]
        return R, o

    for k in sorted(range(len(contacts)), key=lambda k: contacts[k].t_start):  # in order: the fewest slots
        c = contacts[k]
        on = np.flatnonzero((t >= c.t_start) & (t < c.t_end))
        slot = slot_of[k] = next(j for j in range(slots) if not used[on, j].any())
        used[on, slot] = True
        index[on] = np.where(index[on] < 0, k, index[on])
        body = model.body_index(c.link)
        T = np.asarray(model.frames[c.link][1])  # link in its body's frame
        ext_body[on, slot] = body
        ext_point[on, slot] = T[:3, :3] @ np.asarray(c.point_link) + T[:3, 3]
        d = np.asarray(c.direction, dtype=float)
        d = d / np.linalg.norm(d)
        scale = c.magnitude_n * c.shape(t[on])
        if c.frame == "base":
            ext_force[on, slot] = scale[:, None] * c.directions(d, t[on])
        else:
            swung = c.directions(T[:3, :3] @ d, t[on])  # in the body's frame
            ext_force[on, slot] = scale[:, None] * np.einsum("nij,nj->ni", pose(body, on)[0], swung)
    for j, cable in enumerate(cables):
        slot = slots - len(cables) + j
        body = model.body_index(cable.link)
        T = np.asarray(model.frames[cable.link][1])
        p_body = T[:3, :3] @ np.asarray(cable.point_link) + T[:3, 3]
        R, origin = pose(body, np.arange(N))
        ext_body[:, slot] = body
        ext_point[:, slot] = p_body
        ext_force[:, slot] = cable.force(R @ p_body + origin)
    wrench = robot.base_wrench(q, dq, ddq, ext_body=ext_body, ext_point=ext_point, ext_force=ext_force)
    points = robot.last_points
    for p in payloads:  # the same motion and contacts, with the part on the link
        held = np.flatnonzero((t >= p.t_pick) & (t < p.t_place))
        if held.size:
            wrench[held] = MujocoRobot(p.on(model)).base_wrench(q[held], dq[held], ddq[held], ext_body=ext_body[held],
                                                                ext_point=ext_point[held], ext_force=ext_force[held])
    reading = model.sensor.sign * sensor.read(wrench, rng, t)
    q_logged, dq_logged = (q, dq) if logged is None else logged
    q_log = encoder_reading(q_logged, rng, encoder_step, encoder_noise)
    cols: dict[str, np.ndarray] = {"t": t}  # the coordinates: mimic joints follow their leaders
    cols |= {f"q{i + 1}": q_log[:, k] for i, k in enumerate(model.coordinates)}
    if with_dq:
        cols |= {f"dq{i + 1}": dq_logged[:, k] for i, k in enumerate(model.coordinates)}
    if with_ddq:
        cols |= {f"ddq{i + 1}": ddq[:, k] for i, k in enumerate(model.coordinates)}
    cols |= {c: reading[:, i] for i, c in enumerate(AXES)}
    truth = []
    for k, c in enumerate(contacts):
        held = np.flatnonzero((t >= c.t_start) & (t < c.t_end))
        if held.size == 0:
            continue
        slot = slot_of[k]
        mid = held[held.size // 2] if c.profile in ("step", "cut") and c.sway_rad == 0.0 else \
            held[int(np.argmax(np.linalg.norm(ext_force[held, slot], axis=1)))]
        p, f = points[mid, slot], ext_force[mid, slot]
        truth.append({"event_id": c.id, "t_start": c.t_start, "t_end": c.t_end, "link": c.link,
                      "x": p[0], "y": p[1], "z": p[2], "fx": f[0], "fy": f[1], "fz": f[2],
                      "t_point": float(t[mid]), "x_link": c.point_link[0], "y_link": c.point_link[1],
                      "z_link": c.point_link[2]})
    return Recording(cols, truth, wrench, index)


def _slots(t: np.ndarray, contacts: Sequence[Contact]) -> int:
    """How many contacts act at once at most (at least one slot)."""
    if not contacts:
        return 1
    count = np.zeros(t.size, dtype=int)
    for c in contacts:
        count += (t >= c.t_start) & (t < c.t_end)
    return max(int(count.max()), 1)


def encoder_reading(q: np.ndarray, rng: np.random.Generator, step: float = 0.0, noise: float = 0.0) -> np.ndarray:
    """Logged joint positions: white noise of σ ``noise`` (rad), then quantization to ``step`` (rad)."""
    if noise > 0:
        q = q + rng.normal(size=q.shape) * noise
    return np.round(q / step) * step if step > 0 else q


def first_material_along(model: RobotModel, q_pose: np.ndarray, point_b: np.ndarray, direction_b: np.ndarray,
                         step: float = 2e-4, back: float = 1.5) -> np.ndarray | None:
    """Brute force: march along the line from ``back`` metres upstream; the first point inside any surface."""
    R, o = forward_kinematics(model, q_pose[None])
    h = np.arange(-back, 0.01, step)
    pts = point_b + h[:, None] * direction_b
    inside = np.zeros(h.size, dtype=bool)
    for b, body in enumerate(model.bodies):
        for s in body.surfaces:
            local = (pts - o[0, b]) @ R[0, b]
            local = (local - s.pose[:3, 3]) @ s.pose[:3, :3]
            inside |= signed_distance(s.kind, local, radius=s.radius, length=s.length, size=s.size) <= 0
    return pts[np.argmax(inside)] if inside.any() else None


def exposed_contacts(model: RobotModel, q_pose: np.ndarray, rng: np.random.Generator, n: int,
                     t0: float, spacing: float, duration: float, magnitudes=(20.0, 60.0), tilt: float = 0.3):
    """Random pushes on axial surfaces whose point is the first material along the line (so a push can reach it)."""
    R, o = forward_kinematics(model, q_pose[None])
    out: list[Contact] = []
    candidates = [(b.name, i) for b in model.bodies for i, s in enumerate(b.surfaces)
                  if s.kind in ("cylinder", "capsule")]
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        link, idx = candidates[rng.integers(len(candidates))]
        point, inward = surface_point(model, link, idx, rng.uniform(-np.pi, np.pi), rng.uniform(0.15, 0.85))
        # tilt the push away from the normal by up to `tilt` rad
        d = inward + tilt * rng.uniform(-1, 1, 3) * 0.5
        d /= np.linalg.norm(d)
        if d @ inward < 0.8:
            continue
        b = model.body_index(link)
        p_b = R[0, b] @ point + o[0, b]
        d_b = R[0, b] @ d
        first = first_material_along(model, q_pose, p_b, d_b)
        if first is None or np.linalg.norm(first - p_b) > 1e-3:
            continue
        k = len(out)
        out.append(Contact(f"c{k + 1}", link, tuple(point), tuple(d), float(rng.uniform(*magnitudes)),
                           t0 + k * spacing, t0 + k * spacing + duration))
    return out


def mesh_contacts(model: RobotModel, poses: np.ndarray, rng: np.random.Generator, n: int, t0: float,
                  spacing: float, duration: float, magnitudes=(20.0, 80.0), tilt: float = 0.3) -> list[Contact]:
    """Random pushes on the links' collision meshes that MuJoCo's own ray cast finds first along their line.

    A point is drawn on a random triangle (by area) of a random mesh, pushed
    along one of its normals tilted by up to ``tilt``; it is kept only when
    MuJoCo's ray from far upstream meets that body at that point (within
    0.1 mm) in every pose the push spans.

    Args:
        poses: one pose (n_joints,) for a robot at rest, or (n, P, n_joints): the P poses contact ``k``
            spans (e.g. at its start, middle and end).
    """
    from .mujoco_engine import MujocoRobot

    robot = MujocoRobot(model)
    meshes = [(b, ref) for b, body in enumerate(model.bodies) for ref in body.collision_meshes if b > 0]
    areas = [0.5 * np.linalg.norm(np.cross(r.loaded.triangles[:, 1] - r.loaded.triangles[:, 0],
                                            r.loaded.triangles[:, 2] - r.loaded.triangles[:, 0]), axis=1)
             for _, r in meshes]
    total = np.array([a.sum() for a in areas])
    out: list[Contact] = []
    tries = 0
    while len(out) < n and tries < 200 * n:
        tries += 1
        k = len(out)
        pose_set = poses[k] if poses.ndim == 3 else poses[None]
        i = rng.choice(len(meshes), p=total / total.sum())
        b, ref = meshes[i]
        j = rng.choice(len(areas[i]), p=areas[i] / areas[i].sum())
        u, w = rng.uniform(size=2)
        if u + w > 1:
            u, w = 1 - u, 1 - w
        tri = ref.loaded.triangles[j]
        p_mesh = tri[0] + u * (tri[1] - tri[0]) + w * (tri[2] - tri[0])
        normal = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        normal /= max(np.linalg.norm(normal), 1e-300)
        side = rng.choice([-1.0, 1.0])  # which side is outside is for MuJoCo's ray to tell, not the winding
        d_mesh = side * normal + tilt * rng.uniform(-1, 1, 3) * 0.5
        d_mesh /= np.linalg.norm(d_mesh)
        if abs(d_mesh @ normal) < 0.8:
            continue
        p_body = ref.pose[:3, :3] @ p_mesh + ref.pose[:3, 3]
        d_body = ref.pose[:3, :3] @ d_mesh
        ok = True
        for q in pose_set:
            R, o = forward_kinematics(model, q[None])
            p_b, d_b = R[0, b] @ p_body + o[0, b], R[0, b] @ d_body
            hit_body, hit = robot.first_hit(q, p_b, d_b)
            if hit_body != b or np.linalg.norm(hit - p_b) > 1e-4:
                ok = False
                break
        if not ok:
            continue
        link = model.bodies[b].name
        out.append(Contact(f"c{k + 1}", link, tuple(p_body), tuple(d_body), float(rng.uniform(*magnitudes)),
                           t0 + k * spacing, t0 + k * spacing + duration))
    return out




def excitation_trajectory(model: RobotModel, options: ExcitationOptions | None = None):
    """``(t, q, dq, ddq, condition number)`` of the best conditioned `fourier_excitation` within the speed
    limit: a trajectory too fast for ``options.max_speed_rad_s`` is run again, the same shapes slower."""
    o = options if options is not None else ExcitationOptions()
    t = np.arange(int(o.duration_s * o.rate_hz)) / o.rate_hz
    base_hz = o.base_hz
    q, dq, ddq, cond = fourier_excitation(model, t, o.harmonics, base_hz, o.candidates, o.seed, o.amplitude)
    for _ in range(8):
        over = np.abs(dq).max() / o.max_speed_rad_s
        if over <= 1.0:
            break
        base_hz /= over * 1.02
        q, dq, ddq, cond = fourier_excitation(model, t, o.harmonics, base_hz, o.candidates, o.seed, o.amplitude)
    return t, q, dq, ddq, cond


def fourier_excitation(model: RobotModel, t: np.ndarray, harmonics: int = 4, base_hz: float = 0.1,
                       candidates: int = 12, seed: int = 0, amplitude: float = 0.9, rest_s: float = 1.0):
    """An excitation trajectory for calibration: a finite Fourier series per joint within its limits.

    ``q_j(t) = q0_j + Σ_k a_jk sin(2π k f t) + b_jk cos(2π k f t) − (its value at rest)``,
    faded in after ``rest_s`` seconds at rest (so the bias can be seen first). Of
    ``candidates`` random coefficient sets, scaled to ``amplitude`` × the joint
    range, the one whose base-wrench regressor has the lowest condition number
    (identifiable part) is returned, as exact ``q, dq, ddq``.
    """
    from ..stages.identify import column_scale, regressor

    rng = np.random.default_rng(seed)
    n = model.n_joints
    lo = np.array([j.lower if j.lower is not None else -np.pi for j in model.joints])
    hi = np.array([j.upper if j.upper is not None else np.pi for j in model.joints])
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    w = 2 * np.pi * base_hz * np.arange(1, harmonics + 1)
    u = np.clip((t - rest_s) / 2.0, 0.0, 1.0)
    fade = u**3 * (10 - 15 * u + 6 * u**2)
    dfade = np.where((u > 0) & (u < 1), 30 * u**2 * (1 - u) ** 2 / 2.0, 0.0)
    ddfade = np.where((u > 0) & (u < 1), 60 * u * (1 - u) * (1 - 2 * u) / 4.0, 0.0)
    best = None
    sample = slice(None, None, max(1, t.size // 400))
    for _ in range(candidates):
        a = rng.normal(size=(n, harmonics)) / np.arange(1, harmonics + 1)
        b = rng.normal(size=(n, harmonics)) / np.arange(1, harmonics + 1)
        s, c = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
        f = s @ a.T + c @ b.T - b.sum(axis=1)  # zero at t = 0
        peak = np.abs(f).max(axis=0)
        k = amplitude * np.minimum(half, np.pi) / np.maximum(peak, 1e-9) * 0.5
        f, df = f * k, ((c * w) @ a.T - (s * w) @ b.T) * k
        ddf = (-(s * w**2) @ a.T - (c * w**2) @ b.T) * k
        q = np.clip(centre, -1.0, 1.0) * 0.0 + 0.3 + fade[:, None] * f
        dq = dfade[:, None] * f + fade[:, None] * df
        ddq = ddfade[:, None] * f + 2 * dfade[:, None] * df + fade[:, None] * ddf
        Y = regressor(model, q[sample], dq[sample], ddq[sample]).reshape(-1, 10 * (n + 1))
        sv = np.linalg.svd(Y / column_scale(Y), compute_uv=False)
        cond = sv[0] / sv[np.sum(sv > 1e-8 * sv[0]) - 1]
        if best is None or cond < best[0]:
            best = (cond, q, dq, ddq)
    assert best is not None  # at least one candidate was tried
    return best[1], best[2], best[3], float(best[0])
