"""`collide simulate`: a scenario file in, a recording with its ground truth out.

A scenario (TOML) names the robot model (relative to the scenario file), the
motion (joint-space ``sines``, ``static`` poses, or an ``excitation`` for
calibration), the sensor (bias, noise, quantization), the encoders, and the
contacts (a point on a link's surface, a push or a hung weight, a profile).
The recording is written as ``log.csv``, ``log.parquet`` and ``log.mcap``
(ROS 2 CDR: ``/joint_states`` at the encoder rate, ``/wrench`` at the
sensor rate) with ``truth.csv``; MuJoCo computes the wrench unless
``--engine kane`` asks for our own dynamics.

Example::

    model = "../models/aubo_i5.toml"
    duration_s = 10.0
    rate_hz = 1000.0
    seed = 1

    [motion]
    kind = "sines"        # or "static" (q = [...]), "excitation", or "rectangle"
                          # (speed = "fast" | "medium" | "slow", size_m = [0.2, 0.3], q0 = [...])
    amplitude = 0.5
    speed = 0.6
    rest_s = 1.0

    [sensor]
    bias = [3.0, -2.0, 10.0, 0.3, -0.2, 0.1]
    noise = [0.2, 0.2, 0.2, 0.02, 0.02, 0.02]
    resolution = [0.6, 0.6, 1.2, 0.06, 0.06, 0.06]   # or resolution_fs = 0.0003 (of full_scale)
    full_scale = [2000, 2000, 4000, 200, 200, 200]    # readings saturate there (optional)
    latency_s = 0.001                                 # reading stamped t = wrench at t - latency
    warmup = [4.0, -3.0, 5.0, 0.3, -0.2, 0.1]         # the offset's warm-up: this much ...
    warmup_tau_s = 180.0                              # ... with this time constant
    wander = [0.3, 0.3, 0.3, 0.02, 0.02, 0.02]        # a slow random wander of this σ ...
    wander_tau_s = 300.0                              # ... and time constant
    steps = [{t = 120.0, wrench = [2.0, 0, 0, 0, 0.1, 0]}]  # the offset jumps (a cable, a sensor step)
    hum = [0.3, 0.3, 0.3, 0.0, 0.0, 0.0]              # mains hum, amplitude per axis ...
    hum_hz = 50.0                                     # ... at this frequency
    resonance_hz = 18.0                               # a mount mode the motion and impacts ring
    resonance_damping = 0.05

    [encoders]
    bits = 19
    rate_hz = 250.0
    noise = 0.0                                       # rad, before quantization
    latency_s = 0.0                                   # joint stamps late: q stamped t is q(t - latency)

    [streams]            # what the recorder does to the wrench messages (log.mcap) and rows (log.csv, .parquet)
    jitter_s = 0.0002                                 # σ of the stamps' jitter
    drop = 0.01                                       # a fraction of the messages lost at random ...
    gaps = [[30.0, 0.03], [75.0, 0.03]]               # ... and bursts lost: [t, duration] (s)

    [[cables]]           # a cable, hose or dress pack: a spring from a point on a link to one in the cell
    link = "upperArm_Link"
    point = [0.0, 0.0, 0.2]                           # on the link (its frame, m)
    anchor = [0.4, -0.3, -0.2]                        # in the cell (B, m)
    stiffness_n_m = 12.0
    rest_length_m = 0.3
    preload_n = 3.0

    [[contacts]]
    link = "upperArm_Link"
    surface = 0
    angle = 0.3          # around the surface's axis (rad)
    along = 0.6          # 0 at one end, 1 at the other
    force_n = 40.0
    t_start = 2.0
    t_end = 2.4
    profile = "step"     # step, half-sine, ramp, cut; contacts may overlap in time

    [[contacts]]         # on a link that has only collision meshes: aim a line at it
    link = "forearm_link"
    aim = [0.0, 0.0, 0.15]                            # a point the push's line passes through (link frame, m)
    direction = [0.0, 1.0, 0.0]                       # the push (link frame): it lands where the line enters the mesh
    force_n = 40.0
    t_start = 5.0
    t_end = 5.4

    [[payloads]]         # a part taken up on a link (and put down): its weight and inertia ride on the link
    link = "wrist3_Link"
    mass_kg = 2.0
    com_m = [0.01, 0.02, 0.08]
    t_pick = 150.0
    t_place = 400.0      # optional

For a payload taken up at rest, give the sines rests: ``rests = [[147.0, 153.0]]``
in ``[motion]`` (the arm slows to a stop there and picks up again).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base.errors import InputError, OptionError, check_input_file, finite_vector, option
from ..io.cdr import JOINT_STATE_DEF, WRENCH_STAMPED_DEF, cdr_joint_state, cdr_wrench_stamped
from ..robot.load import load_model
from ..robot.model import RobotModel
from .simulate import (
    RECTANGLE_Q0,
    RECTANGLE_SPEEDS,
    Cable,
    Contact,
    Payload,
    Recording,
    SensorModel,
    encoder_reading,
    fourier_excitation,
    rectangle_motion,
    simulate,
    sine_motion,
    surface_point,
)

AXES = ("fx", "fy", "fz", "mx", "my", "mz")
PROFILES = ("step", "half-sine", "ramp", "cut")
MOTIONS = ("sines", "static", "excitation", "rectangle")
MAX_SAMPLES = 100_000_000  # about a day at 1 kHz: the recording is held in memory

@dataclass(frozen=True)
class Streams:
    """What the recorder does to the wrench stream: stamps jittered (σ ``jitter_s``), messages lost at random
    (a fraction ``drop``) and in bursts (``gaps``: ``(t, duration)`` pairs)."""

    jitter_s: float = 0.0
    drop: float = 0.0
    gaps: tuple[tuple[float, float], ...] = ()

    def kept(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Which wrench samples reach the log."""
        keep = rng.uniform(size=t.size) >= self.drop if self.drop > 0 else np.ones(t.size, dtype=bool)
        for t0, span in self.gaps:
            keep &= ~((t >= t0) & (t < t0 + span))
        return keep

    def stamps(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The wrench stamps as the recorder writes them: in order, each at least a microsecond after the one
        before (a receipt clock's tick), however far the jitter would put it back."""
        if self.jitter_s <= 0:
            return t
        tick = 1e-6 * np.arange(t.size)
        return np.maximum.accumulate(t + rng.normal(size=t.size) * self.jitter_s - tick) + tick


@dataclass(frozen=True)
class Scenario:
    model: RobotModel
    model_path: str
    duration_s: float
    rate_hz: float
    seed: int
    motion: dict
    sensor: SensorModel
    encoder_bits: int
    joint_rate_hz: float
    contacts: tuple[Contact, ...]
    source: str
    encoder_noise: float = 0.0
    payloads: tuple[Payload, ...] = ()
    cables: tuple[Cable, ...] = ()
    streams: Streams = Streams()
    joint_latency_s: float = 0.0


def _vec(d: dict, key: str, n: int, source: str, place: str, default=None) -> tuple[float, ...]:
    arr = finite_vector(d.get(key, default), n, source, f"{place} {key}")
    return tuple(float(x) for x in arr)


def _vec3(d: dict, key: str, source: str, place: str, default=None) -> tuple[float, float, float]:
    x, y, z = _vec(d, key, 3, source, place, default)
    return x, y, z


def _num(d: dict, key: str, source: str, place: str, default=None, positive: bool = False) -> float:
    v = d.get(key, default)
    if not isinstance(v, int | float) or isinstance(v, bool) or not np.isfinite(v):
        raise InputError(source, f"{place} {key}".strip(), f"a number, got {v!r}")
    if positive and v <= 0:
        raise InputError(source, f"{place} {key}".strip(), f"a number above 0, got {v!r}")
    return float(v)


def load_scenario(path: str | Path) -> Scenario:
    """Read and check a scenario file.

    Raises:
        InputError: naming the field at fault.
    """
    path = check_input_file(path, "a scenario file (.toml)")
    source = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, str(exc), "valid TOML") from None
    except UnicodeDecodeError:
        raise InputError(source, "", "a UTF-8 text file") from None
    if "model" not in data:
        raise InputError(source, "model", "the robot model file, relative to the scenario")
    model_path = (path.parent / str(data["model"])).resolve()
    model = load_model(model_path)
    duration = _num(data, "duration_s", source, "", 10.0, positive=True)
    rate = _num(data, "rate_hz", source, "", 1000.0, positive=True)
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise InputError(source, "seed", f"a whole number of 0 or more, got {seed!r}")
    if duration * rate > MAX_SAMPLES:
        raise InputError(source, "duration_s", f"at most {MAX_SAMPLES:,} samples (duration_s × rate_hz), got "
                         f"{duration * rate:.3g}: simulate in parts")
    if not isinstance(data.get("motion", {}), dict):
        raise InputError(source, "motion", "a [motion] table")
    motion = dict(data.get("motion", {"kind": "sines"}))
    if motion.get("kind", "sines") not in MOTIONS:
        raise InputError(source, "motion kind", f"one of {', '.join(MOTIONS)}, got {motion.get('kind')!r}")
    if motion.get("kind") == "rectangle":
        if motion.get("speed", "medium") not in RECTANGLE_SPEEDS:
            raise InputError(source, "motion speed",
                             f"one of {', '.join(RECTANGLE_SPEEDS)}, got {motion.get('speed')!r}")
        motion["size_m"] = _vec(motion, "size_m", 2, source, "motion", (0.2, 0.3))
        motion["q0"] = _vec(motion, "q0", model.n_joints, source, "motion", RECTANGLE_Q0[: model.n_joints])
    if motion.get("kind") == "static":
        motion["q"] = _vec(motion, "q", model.n_joints, source, "motion")
    s = data.get("sensor", {})
    full_scale = _vec(s, "full_scale", 6, source, "sensor") if "full_scale" in s else None
    if full_scale is not None and min(full_scale) <= 0:
        raise InputError(source, "sensor full_scale", "six ranges above 0 (N, N·m)")
    if "resolution_fs" in s and "resolution" not in s:
        if full_scale is None:
            raise InputError(source, "sensor resolution_fs", "a full_scale to take the fraction of")
        resolution = tuple(float(x) * _num(s, "resolution_fs", source, "sensor", positive=True) for x in full_scale)
    else:
        resolution = _vec(s, "resolution", 6, source, "sensor", (0.0,) * 6)
    latency = _num(s, "latency_s", source, "sensor", 0.0)
    if latency < 0:
        raise InputError(source, "sensor latency_s", f"a latency of 0 s or more, got {latency:g}")
    steps = []
    for i, st in enumerate(s.get("steps", [])):
        if not isinstance(st, dict):
            raise InputError(source, f"sensor steps[{i}]", "a table {t = ..., wrench = [6 numbers]}")
        steps.append((_num(st, "t", source, f"sensor steps[{i}]"), _vec(st, "wrench", 6, source, f"sensor steps[{i}]")))
    sensor = SensorModel(bias=_vec(s, "bias", 6, source, "sensor", (0.0,) * 6),
                         noise=_vec(s, "noise", 6, source, "sensor", (0.0,) * 6),
                         resolution=resolution, full_scale=full_scale, latency_s=latency,
                         warmup=_vec(s, "warmup", 6, source, "sensor", (0.0,) * 6),
                         warmup_tau_s=_num(s, "warmup_tau_s", source, "sensor", 180.0, positive=True),
                         wander=_vec(s, "wander", 6, source, "sensor", (0.0,) * 6),
                         wander_tau_s=_num(s, "wander_tau_s", source, "sensor", 120.0, positive=True),
                         steps=tuple(steps), hum=_vec(s, "hum", 6, source, "sensor", (0.0,) * 6),
                         hum_hz=_num(s, "hum_hz", source, "sensor", 50.0, positive=True),
                         resonance_hz=_num(s, "resonance_hz", source, "sensor", 0.0),
                         resonance_damping=_num(s, "resonance_damping", source, "sensor", 0.05, positive=True))
    if not 0.0 <= sensor.resonance_hz < 0.5 * rate:
        raise InputError(source, "sensor resonance_hz", f"0 (none) or a frequency below half the rate "
                         f"({0.5 * rate:g} Hz), got {sensor.resonance_hz:g}")
    payloads = []
    for i, pl in enumerate(data.get("payloads", [])):
        place = f"payloads[{i}]"
        if not isinstance(pl, dict) or pl.get("link") not in model.frames:
            raise InputError(source, f"{place} link", f"a link of the model ({', '.join(sorted(model.frames))})")
        t_place = _num(pl, "t_place", source, place, np.inf) if "t_place" in pl else np.inf
        payloads.append(Payload(pl["link"], _num(pl, "mass_kg", source, place, positive=True),
                                _vec3(pl, "com_m", source, place, (0.0, 0.0, 0.0)), _num(pl, "t_pick", source, place),
                                t_place, _vec(pl, "inertia", 6, source, place, (0.0,) * 6)))
    if "rests" in motion:
        rests = motion["rests"]
        if not isinstance(rests, list) or not all(isinstance(r, list) and len(r) == 2 for r in rests):
            raise InputError(source, "motion rests", "a list of [t_start, t_end] pairs (s)")
        motion["rests"] = [tuple(float(v) for v in r) for r in rests]
    enc = data.get("encoders", {})
    bits = int(enc.get("bits", 0))
    encoder_noise = _num(enc, "noise", source, "encoders", 0.0)
    joint_rate = _num(enc, "rate_hz", source, "encoders", rate, positive=True)
    joint_latency = _num(enc, "latency_s", source, "encoders", 0.0)
    if joint_latency < 0:
        raise InputError(source, "encoders latency_s", f"a latency of 0 s or more, got {joint_latency:g}")
    streams = _streams(data.get("streams", {}), source)
    cables = tuple(_cable(c, i, model, source) for i, c in enumerate(data.get("cables", [])))
    contacts = []
    for i, c in enumerate(data.get("contacts", [])):
        place = f"contacts[{i}]"
        link = c.get("link")
        if link not in model.frames:
            raise InputError(source, f"{place} link", f"a link of the model ({', '.join(sorted(model.frames))}), "
                             f"got {link!r}")
        profile = c.get("profile", "step")
        if profile not in PROFILES:
            raise InputError(source, f"{place} profile", f"one of {', '.join(PROFILES)}, got {profile!r}")
        t0 = _num(c, "t_start", source, place)
        t1 = _num(c, "t_end", source, place)
        if not 0 <= t0 < t1 <= duration:
            raise InputError(source, f"{place} t_end", f"0 <= t_start < t_end <= duration_s ({duration:g})")
        point, inward = _contact_point(c, model, source, place)
        if profile == "cut":  # a hung weight pulls straight down, in B
            direction, frame = (0.0, 0.0, -1.0), "base"
        else:
            direction, frame = tuple(inward), "link"
        contacts.append(Contact(str(c.get("id", f"c{i + 1}")), link, tuple(point), direction,
                                _num(c, "force_n", source, place, positive=True), t0, t1, frame, profile))
    return Scenario(model, str(model_path), duration, rate, seed, motion, sensor, bits, joint_rate,
                    tuple(contacts), source, encoder_noise, tuple(payloads), cables, streams, joint_latency)


def _contact_point(c: dict, model: RobotModel, source: str, place: str) -> tuple[np.ndarray, np.ndarray]:
    """A contact's point and push direction in its link's frame: on an axial surface (``surface``, ``angle``,
    ``along``), or where a line (``aim``, ``direction``) enters the link's collision meshes."""
    link = c["link"]
    body = model.bodies[model.body_index(link)]
    if "aim" in c or "direction" in c:
        aim = np.array(_vec3(c, "aim", source, place))
        direction = np.array(_vec3(c, "direction", source, place))
        if np.linalg.norm(direction) < 1e-9:
            raise InputError(source, f"{place} direction", "a non-zero push direction (link frame)")
        direction /= np.linalg.norm(direction)
        point = mesh_entry(model, link, aim, direction)
        if point is None:
            raise InputError(source, f"{place} aim", f"a line that meets {link}'s collision meshes (the line "
                             "through aim along direction misses them)")
        return point, direction
    k = c.get("surface", 0)
    if not isinstance(k, int) or not 0 <= k < len(body.surfaces) or body.surfaces[k].kind not in ("cylinder",
                                                                                                  "capsule"):
        axial = [i for i, sf in enumerate(body.surfaces) if sf.kind in ("cylinder", "capsule")]
        raise InputError(source, f"{place} surface", f"the index of a cylinder or capsule of {link} ({axial})"
                         if axial else f"aim = [x, y, z] and direction = [x, y, z]: {link} has no cylinder or "
                         "capsule to place it on")
    return surface_point(model, link, k, _num(c, "angle", source, place, 0.0), _num(c, "along", source, place, 0.5))


def mesh_entry(model: RobotModel, link: str, aim: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
    """Where the line through ``aim`` along ``direction`` (link frame) first enters the link's collision meshes
    (Möller–Trumbore on every triangle), in the link's frame; None when it misses them."""
    b, T = model.frames[link]
    T = np.asarray(T)
    body = model.bodies[b]
    p0 = T[:3, :3] @ aim + T[:3, 3] - 10.0 * (T[:3, :3] @ direction)  # far upstream, in the body's frame
    e = T[:3, :3] @ direction
    best = np.inf
    for ref in body.collision_meshes:
        tri = ref.loaded.triangles @ ref.pose[:3, :3].T + ref.pose[:3, 3]
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        pv = np.cross(e, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        ok = np.abs(det) > 1e-14
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = p0 - tri[:, 0]
        u = np.einsum("ij,ij->i", tv, pv) * inv
        qv = np.cross(tv, e1)
        v = (qv @ e) * inv
        h = np.einsum("ij,ij->i", e2, qv) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (h > 0)
        if hit.any():
            best = min(best, float(h[hit].min()))
    if not np.isfinite(best):
        return None
    return T[:3, :3].T @ (p0 + best * e - T[:3, 3])


def _streams(st, source: str) -> Streams:
    if not isinstance(st, dict):
        raise InputError(source, "streams", "a [streams] table")
    drop = _num(st, "drop", source, "streams", 0.0)
    if not 0.0 <= drop < 1.0:
        raise InputError(source, "streams drop", f"a fraction in [0, 1), got {drop:g}")
    jitter = _num(st, "jitter_s", source, "streams", 0.0)
    if jitter < 0:
        raise InputError(source, "streams jitter_s", f"a σ of 0 s or more, got {jitter:g}")
    gaps = st.get("gaps", [])
    if not isinstance(gaps, list) or not all(isinstance(g, list) and len(g) == 2 for g in gaps):
        raise InputError(source, "streams gaps", "a list of [t, duration] pairs (s)")
    return Streams(jitter, drop, tuple((float(a), float(b)) for a, b in gaps))


def _cable(c, i: int, model: RobotModel, source: str) -> Cable:
    place = f"cables[{i}]"
    if not isinstance(c, dict) or c.get("link") not in model.frames:
        raise InputError(source, f"{place} link", f"a link of the model ({', '.join(sorted(model.frames))})")
    return Cable(c["link"], _vec3(c, "point", source, place, (0.0, 0.0, 0.0)), _vec3(c, "anchor", source, place),
                 _num(c, "stiffness_n_m", source, place, 0.0), _num(c, "rest_length_m", source, place, 0.0),
                 _num(c, "preload_n", source, place, 0.0))


def motion(sc: Scenario, t: np.ndarray):
    m = sc.motion
    n = sc.model.n_joints
    kind = m.get("kind", "sines")
    if kind == "static":
        q = np.tile(np.asarray(m["q"]), (t.size, 1))
        return q, np.zeros_like(q), np.zeros_like(q)
    if kind == "excitation":
        q, dq, ddq, _ = fourier_excitation(sc.model, t, int(m.get("harmonics", 5)), float(m.get("base_hz", 0.1)),
                                           int(m.get("candidates", 10)), sc.seed, float(m.get("amplitude", 1.0)))
        return q, dq, ddq
    if kind == "rectangle":
        try:
            return rectangle_motion(sc.model, t, m.get("speed", "medium"), m["size_m"],
                                    float(m.get("rest_s", 1.0)), m["q0"])
        except ValueError as exc:
            raise InputError(sc.source, "motion", f"a rectangle the arm can reach ({exc})") from None
    if m.get("rests"):
        from .campaigns import sines_with_rests

        return sines_with_rests(sc.model, t, m["rests"], sc.seed, float(m.get("amplitude", 0.35)),
                                float(m.get("rest_s", 1.0)))
    return sine_motion(t, n, amp=float(m.get("amplitude", 0.6)), speed=float(m.get("speed", 1.0)),
                       rest_s=float(m.get("rest_s", 1.0)))


def run_scenario(sc: Scenario, engine: str = "mujoco") -> Recording:
    """Simulate the scenario: MuJoCo's physics (default) or our own (``engine="kane"``)."""
    t = np.arange(int(round(sc.duration_s * sc.rate_hz))) / sc.rate_hz
    q, dq, ddq = motion(sc, t)
    logged = None
    if sc.joint_latency_s > 0:  # the joints stamped t carry the motion at t - latency
        q_late, dq_late, _ = motion(sc, np.maximum(t - sc.joint_latency_s, 0.0))
        logged = (q_late, dq_late)
    rng = np.random.default_rng(sc.seed)
    step = 2 * np.pi / 2**sc.encoder_bits if sc.encoder_bits > 0 else 0.0
    if engine == "mujoco":
        rec = simulate(sc.model, t, q, dq, ddq, list(sc.contacts), sc.sensor, rng, encoder_step=step,
                       encoder_noise=sc.encoder_noise, payloads=sc.payloads, cables=sc.cables, logged=logged)
    elif engine != "kane":
        raise OptionError("engine", f"mujoco or kane, got {engine!r}")
    elif sc.payloads or sc.cables:
        raise InputError(sc.source, "payloads" if sc.payloads else "cables",
                         f"the mujoco engine ({option('engine', 'mujoco')}) for a scenario with "
                         + ("payloads" if sc.payloads else "cables"))
    else:
        rec = _simulate_kane(sc, t, q, dq, ddq, rng, step, logged)
    recorder = np.random.default_rng([sc.seed, 1])  # its own stream: the readings stay as without it
    rec.wrench_kept = sc.streams.kept(t, recorder)
    rec.wrench_stamps = sc.streams.stamps(t, recorder)
    return rec


def _simulate_kane(sc, t, q, dq, ddq, rng, step, logged=None) -> Recording:
    from ..robot.dynamics import base_wrench, to_sensor_frame
    from ..robot.kinematics import forward_kinematics

    model = sc.model
    wrench_b = base_wrench(model, q, dq, ddq, frame="base")
    index = np.full(t.size, -1)
    truth = []
    R, o = forward_kinematics(model, q)
    for k, c in enumerate(sc.contacts):
        on = np.flatnonzero((t >= c.t_start) & (t < c.t_end))
        index[on] = k
        b = model.body_index(c.link)
        Tl = np.asarray(model.frames[c.link][1])
        p_body = Tl[:3, :3] @ np.asarray(c.point_link) + Tl[:3, 3]
        p = np.einsum("nij,j->ni", R[on, b], p_body) + o[on, b]
        d = np.asarray(c.direction) / np.linalg.norm(c.direction)
        d_b = np.broadcast_to(d, p.shape) if c.frame == "base" else np.einsum("nij,j->ni", R[on, b], Tl[:3, :3] @ d)
        f = (c.magnitude_n * c.shape(t[on]))[:, None] * d_b
        wrench_b[on, :3] += f
        wrench_b[on, 3:] += np.cross(p, f)
        mid = on.size // 2 if c.profile in ("step", "cut") else int(np.argmax(np.linalg.norm(f, axis=1)))
        truth.append({"event_id": c.id, "t_start": c.t_start, "t_end": c.t_end, "link": c.link,
                      "x": p[mid, 0], "y": p[mid, 1], "z": p[mid, 2], "fx": f[mid, 0], "fy": f[mid, 1],
                      "fz": f[mid, 2], "t_point": float(t[on[mid]]), "x_link": c.point_link[0],
                      "y_link": c.point_link[1], "z_link": c.point_link[2]})
    wrench = to_sensor_frame(model, wrench_b)
    reading = model.sensor.sign * sc.sensor.read(wrench, rng, t)
    q_logged, dq_logged = (q, dq) if logged is None else logged
    q_log = encoder_reading(q_logged, rng, step, sc.encoder_noise)
    cols = {"t": t} | {f"q{k + 1}": q_log[:, k] for k in range(model.n_joints)}
    cols |= {f"dq{k + 1}": dq_logged[:, k] for k in range(model.n_joints)}
    cols |= {c: reading[:, i] for i, c in enumerate(AXES)}
    return Recording(cols, truth, wrench, index)


# ---------------------------------------------------------------------------
# ROS 2 CDR encoding (little endian), for the MCAP output
# ---------------------------------------------------------------------------
def write_mcap(path: Path, rec: Recording, model: RobotModel, joint_rate_hz: float) -> None:
    """The recording as ROS 2 MCAP: JointState at the encoder rate, WrenchStamped at the sensor rate."""
    from mcap.writer import CompressionType, Writer

    from ..base.atomic import atomic_path

    t = rec.columns["t"]
    n = model.n_joints
    every = max(1, int(round((1.0 / joint_rate_hz) / np.median(np.diff(t))))) if t.size > 1 else 1
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="collide")
        sj = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_DEF.encode())
        sw = w.register_schema("geometry_msgs/msg/WrenchStamped", "ros2msg", WRENCH_STAMPED_DEF.encode())
        cj = w.register_channel("/joint_states", "cdr", sj)
        cw = w.register_channel("/wrench", "cdr", sw)
        names = list(model.joint_names)
        kept = rec.wrench_kept if rec.wrench_kept is not None else np.ones(t.size, dtype=bool)
        stamps = rec.wrench_stamps if rec.wrench_stamps is not None else t
        for i in range(t.size):
            ns = int(round(t[i] * 1e9))
            if i % every == 0:
                q = [rec.columns[f"q{k + 1}"][i] for k in range(n)]
                dq = [rec.columns[f"dq{k + 1}"][i] for k in range(n)] if "dq1" in rec.columns else None
                w.add_message(cj, log_time=ns, publish_time=ns, data=cdr_joint_state(t[i], names, q, dq))
            if kept[i]:
                wr = [rec.columns[c][i] for c in AXES]
                ns = int(round(stamps[i] * 1e9))
                w.add_message(cw, log_time=ns, publish_time=ns, data=cdr_wrench_stamped(stamps[i], wr))
        w.finish()


def write_recording(out_dir: str | Path, sc: Scenario, rec: Recording) -> list[Path]:
    """log.csv, log.parquet, log.mcap and truth.csv in ``out_dir``: the four appear together, or none."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from ..base.atomic import staged_folder

    names = ("log.parquet", "log.csv", "log.mcap", "truth.csv")
    with staged_folder(out_dir, names) as out:
        columns = dict(rec.columns)
        if rec.wrench_stamps is not None:
            columns["t"] = rec.wrench_stamps
        if rec.wrench_kept is not None and not rec.wrench_kept.all():  # one row a reading: lost ones are gone
            columns = {k: v[rec.wrench_kept] for k, v in columns.items()}
        table = pa.table(columns)
        pq.write_table(table, out / "log.parquet", compression="zstd")
        pacsv.write_csv(table, out / "log.csv")
        write_mcap(out / "log.mcap", rec, sc.model, sc.joint_rate_hz)
        truth = pa.Table.from_pylist(rec.truth) if rec.truth else pa.table({k: pa.array([], pa.float64()) for k in (
            "t_start", "t_end", "x", "y", "z")} | {"event_id": pa.array([], pa.string())})
        pacsv.write_csv(truth, out / "truth.csv")
    return [Path(out_dir) / n for n in names]
