"""Accuracy campaigns on any robot: MuJoCo recordings of pushes on its collision meshes, with their truth.

Two kinds, as a safety engineer validating a cell would record them:

- `static_pushes`: the robot held in a random pose per contact, a step push
  of 20–80 N on the surface of a random link's mesh;
- `moving_contacts`: the robot moving (joint sines, within its limits) while
  pushes (steps) and impacts (half-sines) of 20–80 N land on its meshes.

Contact points are drawn on the mesh triangles and kept only where MuJoCo's
own ray cast finds them to be the first material along the force's line
(`ftcollide.sim.simulate.mesh_contacts`), in every pose the contact spans;
the base wrench comes from MuJoCo's dynamics, through the sensor model
(bias, noise, quantization). Nothing here uses `collide`'s own localization.
"""

from __future__ import annotations

import numpy as np

from ..robot.model import RobotModel
from .simulate import Contact, Recording, SensorModel, mesh_contacts, simulate

RATE_HZ = 1000.0
SENSOR = SensorModel(bias=(2.0, -1.0, 8.0, 0.2, -0.1, 0.05), noise=(0.2, 0.2, 0.2, 0.02, 0.02, 0.02),
                     resolution=(0.05, 0.05, 0.1, 0.005, 0.005, 0.005))
ENCODER_STEP = 2 * np.pi / 2**19


def _limits(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """Per coordinate: a range to draw poses from (the joint's limits, else ±1.5 rad; prismatic: its limits)."""
    lo, hi = [], []
    for k in model.coordinates:
        j = model.joints[k]
        a = j.lower if j.lower is not None else -1.5
        b = j.upper if j.upper is not None else 1.5
        if not j.is_prismatic:
            a, b = max(a, -2.8), min(b, 2.8)
        lo.append(a)
        hi.append(b)
    return np.array(lo), np.array(hi)


def static_pushes(model: RobotModel, n: int, seed: int = 0, sensor: SensorModel = SENSOR,
                  hold_s: float = 0.6, magnitudes=(20.0, 80.0), lead_s: float = 1.0,
                  profiles: tuple[str, ...] = ("step",)) -> tuple[Recording, list[Contact]]:
    """``n`` pushes, each in its own random pose held still for ``hold_s`` (the push from 0.15 to 0.45 s).

    ``profiles`` are taken in turn: ``step`` (full force at once) or ``ramp``
    (rising linearly to full over the push, as a slow squeeze does).

    The first pose is held ``lead_s`` longer, contact-free, for the bias and
    noise windows; the log carries the exact ``dq = ddq = 0`` (the poses
    change from one sample to the next, which no derivative filter could
    follow).
    """
    rng = np.random.default_rng(seed)
    lo, hi = _limits(model)
    steps = int(round(hold_s * RATE_HZ))
    ts: list[np.ndarray] = []
    qs: list[np.ndarray] = []
    contacts: list[Contact] = []
    while len(contacts) < n:
        q_pose = model.expand(rng.uniform(lo, hi)[:, None])[:, 0]
        k = len(contacts)
        t0 = lead_s + k * hold_s
        found = mesh_contacts(model, q_pose, rng, 1, t0 + 0.15, hold_s, 0.3, magnitudes)
        if not found:
            continue
        c = found[0]
        contacts.append(Contact(f"c{k + 1}", c.link, c.point_link, c.direction, c.magnitude_n, c.t_start, c.t_end,
                                profile=profiles[k % len(profiles)]))
        first = k == 0
        ts.append((0.0 if first else t0) + np.arange(steps + (int(round(lead_s * RATE_HZ)) if first else 0))
                  / RATE_HZ)
        qs.append(np.tile(q_pose, (ts[-1].size, 1)))
    t, q = np.concatenate(ts), np.concatenate(qs)
    zeros = np.zeros_like(q)
    rec = simulate(model, t, q, zeros, zeros, contacts, sensor, rng, encoder_step=ENCODER_STEP, with_ddq=True)
    return rec, contacts


def joint_sines(model: RobotModel, t: np.ndarray, seed: int = 0, amplitude: float = 0.35, rest_s: float = 1.0):
    """Exact q, dq, ddq (N, n_joints): sines about a random mid-range pose, faded in after ``rest_s`` at rest."""
    rng = np.random.default_rng(seed)
    lo, hi = _limits(model)
    mid = 0.5 * (lo + hi) + 0.25 * (hi - lo) * rng.uniform(-1, 1, lo.size)
    amp = amplitude * np.minimum(0.5 * (hi - lo), 1.0)
    w = rng.uniform(0.5, 1.6, lo.size)
    phase = rng.uniform(0, 2 * np.pi, lo.size)
    tt = np.clip(t - rest_s, 0.0, None)
    env, denv = 1.0 - np.exp(-(tt**2)), 2 * tt * np.exp(-(tt**2))
    ddenv = (2 - 4 * tt**2) * np.exp(-(tt**2)) * (t > rest_s)
    s, c = np.sin(np.outer(tt, w) + phase) - np.sin(phase), np.cos(np.outer(tt, w) + phase)
    q = mid + amp * env[:, None] * s
    dq = amp * (denv[:, None] * s + env[:, None] * w * c)
    ddq = amp * (ddenv[:, None] * s + 2 * denv[:, None] * w * c - env[:, None] * w**2 * (s + np.sin(phase)))
    q = np.clip(q, lo, hi)  # the fade keeps it inside; the clip only guards the limits' edges
    return model.expand(q.T).T, model.expand(dq.T, rates=True).T, model.expand(ddq.T, rates=True).T


def moving_contacts(model: RobotModel, n: int, seed: int = 0, sensor: SensorModel = SENSOR,
                    spacing_s: float = 1.0, magnitudes=(20.0, 80.0)) -> tuple[Recording, list[Contact]]:
    """``n`` contacts while the robot moves: steps of 0.3 s and half-sine impacts of 60 ms, alternating."""
    rng = np.random.default_rng(seed)
    t0 = 1.5  # after the rest window (bias, noise) and the fade-in
    t = np.arange(int((t0 + n * spacing_s + 0.5) * RATE_HZ)) / RATE_HZ
    q, dq, ddq = joint_sines(model, t, seed)
    contacts: list[Contact] = []
    tries = 0
    while len(contacts) < n and tries < 20 * n:
        tries += 1
        k = len(contacts)
        impact = k % 2 == 1
        start = t0 + k * spacing_s + 0.2
        duration = 0.06 if impact else 0.3
        idx = np.searchsorted(t, [start, start + duration / 2, start + duration - 1e-3])
        found = mesh_contacts(model, q[idx][None], rng, 1, start, spacing_s, duration, magnitudes)
        if found:
            c = found[0]
            contacts.append(Contact(f"c{k + 1}", c.link, c.point_link, c.direction, c.magnitude_n, start,
                                    start + duration, profile="half-sine" if impact else "step"))
    rec = simulate(model, t, q, dq, ddq, contacts, sensor, rng, encoder_step=ENCODER_STEP, with_dq=False)
    return rec, contacts


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10 - 15 * u + 6 * u * u)


def sines_with_rests(model: RobotModel, t: np.ndarray, rests=(), seed: int = 0, amplitude: float = 0.35,
                     rest_s: float = 1.0, ramp_s: float = 1.5):
    """Joint sines that slow to a stop for each ``(t0, t1)`` of ``rests`` and pick up again.

    The sines run on a warped clock whose rate falls smoothly to zero over
    ``ramp_s`` before each rest and rises after it; ``dq`` and ``ddq`` are
    the central differences of ``q`` on the sample grid (``q`` is smooth, so
    they are accurate to about ``dt²``).
    """
    rate = np.ones_like(t)
    for t0, t1 in rests:
        rate *= 1.0 - _smoothstep((t - (t0 - ramp_s)) / ramp_s) + _smoothstep((t - t1) / ramp_s)
    clock = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))]) + t[0]
    q, _, _ = joint_sines(model, clock, seed, amplitude, rest_s)
    dt = float(np.median(np.diff(t)))
    dq = np.gradient(q, dt, axis=0)
    ddq = np.gradient(dq, dt, axis=0)
    return q, dq, ddq


def payload_recording(model: RobotModel, duration_s: float, mass_kg: float, com_m, t_pick: float,
                      n_contacts: int, seed: int = 0, sensor: SensorModel = SENSOR, rest_s: float = 6.0,
                      t_place: float | None = None, magnitudes=(20.0, 80.0)):
    """The robot moving, at rest around ``t_pick`` (and ``t_place``) where it takes up (puts down) a part on its
    payload link; contacts (0.3 s steps) spread over the rest of the log."""
    from ..stages.baseline import payload_body
    from .simulate import Payload

    rng = np.random.default_rng(seed)
    t = np.arange(int(duration_s * RATE_HZ)) / RATE_HZ
    rests = [(t_pick - rest_s / 2, t_pick + rest_s / 2)]
    if t_place is not None:
        rests.append((t_place - rest_s / 2, t_place + rest_s / 2))
    q, dq, ddq = sines_with_rests(model, t, rests, seed)
    link = model.bodies[payload_body(model)].name
    part = Payload(link, mass_kg, tuple(com_m), t_pick, np.inf if t_place is None else t_place)
    busy = [(a - 2.0, b + 3.0) for a, b in rests]
    contacts: list[Contact] = []
    slots = np.linspace(3.0, duration_s - 2.0, 3 * n_contacts)
    for start in slots:
        if len(contacts) >= n_contacts:
            break
        if any(a <= start <= b for a, b in busy):
            continue
        idx = np.searchsorted(t, [start, start + 0.15, start + 0.299])
        found = mesh_or_surface_contacts(model, q[idx], rng, start)
        if found is not None:
            contacts.append(Contact(f"c{len(contacts) + 1}", found.link, found.point_link, found.direction,
                                    float(rng.uniform(*magnitudes)), start, start + 0.3))
    rec = simulate(model, t, q, dq, ddq, contacts, sensor, rng, encoder_step=ENCODER_STEP, payloads=(part,))
    return rec, contacts, part


def mesh_or_surface_contacts(model: RobotModel, poses: np.ndarray, rng, start: float):
    """One exposed push for the poses a contact spans: on meshes where the model has them, else on primitives."""
    from .simulate import exposed_contacts

    if any(b.collision_meshes for b in model.bodies):
        found = mesh_contacts(model, poses[None], rng, 1, start, 1.0, 0.3)
    else:
        found = exposed_contacts(model, poses[1], rng, 1, t0=start, spacing=0, duration=0.3)
    return found[0] if found else None


def overlapping_pairs(model: RobotModel, n_pairs: int, n_singles: int, seed: int = 0, sensor: SensorModel = SENSOR,
                      spacing_s: float = 6.0, magnitudes=(20.0, 60.0),
                      edges_s: tuple[float, float] | None = (0.02, 0.4), vary: float = 0.3, n_triples: int = 0,
                      same_link: float = 0.25, amplitude: float = 0.2) -> tuple[Recording, list[tuple[Contact, ...]]]:
    """Hands on the arm: ``n_pairs`` pairs and ``n_triples`` triples of pushes that overlap in time, then
    ``n_singles`` single pushes as controls, one group every ``spacing_s`` while the robot moves slowly and
    holds (joint sines at ``amplitude`` with a rest in every slot; 0: at rest throughout).

    As a hand pushes: each force builds up and eases off over an edge drawn from ``edges_s`` (20-400 ms by
    default; None: instantaneous steps) and varies by up to ``vary`` of itself while held. Each contact
    begins 0.2-0.8 s after the one before it, so the second may begin during the first one's rise or hold,
    and they end in a random order; a share ``same_link`` of the groups puts two contacts on one link, at
    points at least 5 cm apart. Returns the recording and the contacts, a tuple per group."""
    rng = np.random.default_rng(seed)
    slots = n_pairs + n_triples + n_singles
    t = np.arange(int((2.0 + slots * spacing_s) * RATE_HZ)) / RATE_HZ
    rests = [(2.0 + k * spacing_s + 2.5, 2.0 + k * spacing_s + 3.5) for k in range(slots)]
    if amplitude > 0:
        q, dq, ddq = sines_with_rests(model, t, rests, seed, amplitude=amplitude)
    else:
        q0 = sines_with_rests(model, t[:3], (), seed, amplitude=0.2)[0][:1]
        q, dq, ddq = np.tile(q0, (t.size, 1)), np.zeros((t.size, q0.shape[1])), np.zeros((t.size, q0.shape[1]))
    groups: list[tuple[Contact, ...]] = []
    contacts: list[Contact] = []
    for k in range(slots):
        t0 = 2.0 + k * spacing_s + 0.8
        size = 2 if k < n_pairs else 3 if k < n_pairs + n_triples else 1
        starts = [t0]
        for _ in range(size - 1):
            starts.append(starts[-1] + rng.uniform(0.2, 0.8))
        last = starts[-1] + rng.uniform(0.6, 1.0)  # every contact holds until then at least: they overlap
        spans = [(a, last + rng.uniform(-0.3, 0.9)) if size > 1 else (a, a + rng.uniform(0.5, 1.2)) for a in starts]
        spans = [(a, max(b, last - 0.2, a + 0.5)) for a, b in spans]
        shared = size > 1 and rng.uniform() < same_link
        group: list[Contact] = []
        for a, b in spans:
            for _ in range(60):
                idx = np.searchsorted(t, [a, 0.5 * (a + b), b - 1e-3])
                found = mesh_or_surface_contacts(model, q[idx], rng, a)
                if found is None:
                    continue
                links = [c.link for c in group]
                if shared and len(group) == 1:
                    ok = found.link == group[0].link and float(np.linalg.norm(
                        np.subtract(found.point_link, group[0].point_link))) >= 0.05
                else:
                    ok = found.link not in links
                if ok:
                    break
            else:
                raise ValueError("no exposed push found for a contact")
            shape: dict = {}
            if edges_s is not None:
                shape = {"profile": "hand", "rise_s": float(rng.uniform(*edges_s)),
                         "fall_s": float(rng.uniform(*edges_s)), "vary": float(rng.uniform(0.0, vary)),
                         "vary_hz": float(rng.uniform(0.3, 1.5)), "phase": float(rng.uniform(0, 2 * np.pi))}
            group.append(Contact(f"c{len(contacts) + len(group) + 1}", found.link, found.point_link,
                                 found.direction, float(rng.uniform(*magnitudes)), a, b, **shape))
        contacts += group
        groups.append(tuple(group))
    rec = simulate(model, t, q, dq, ddq, contacts, sensor, rng, encoder_step=ENCODER_STEP, with_dq=False)
    return rec, groups


def _faces_up(model: RobotModel, q: np.ndarray, contact) -> float:
    """How far up (the cosine with B's z) the surface a push meets faces, at joint angles ``q``."""
    from ..robot.kinematics import forward_kinematics

    R, _o = forward_kinematics(model, np.asarray(q)[None])
    T = np.asarray(model.frames[contact.link][1])
    push_b = R[0, model.body_index(contact.link)] @ (T[:3, :3] @ np.asarray(contact.direction))
    return float(-push_b[2] / np.linalg.norm(push_b))  # the surface's outward normal is against the push


def held_shapes(model: RobotModel, seed: int = 0, sensor: SensorModel = SENSOR, spacing_s: float = 5.0,
                amplitude: float = 0.2) -> tuple[Recording, list[Contact], list[str]]:
    """One contact at a time, each as a hand or a load makes it, none to be cut in two: a push pressing harder
    then easing off (its force ±30 % and more), one whose direction turns at its point, a weight hung on a
    string that builds up over half a second and sways (a pull), an impact (a 30 ms half-sine), and a hand's
    push with slow edges. Returns the recording, the contacts and what each one is."""
    rng = np.random.default_rng(seed)
    kinds = ["presses harder and eases off", "turns at its point", "a weight that sways", "an impact",
             "slow edges"]
    t = np.arange(int((2.0 + len(kinds) * spacing_s) * RATE_HZ)) / RATE_HZ
    rests = [(2.0 + k * spacing_s + 2.5, 2.0 + k * spacing_s + 3.5) for k in range(len(kinds))]
    q, dq, ddq = sines_with_rests(model, t, rests, seed, amplitude=amplitude)
    contacts: list[Contact] = []
    for k, kind in enumerate(kinds):
        a = 2.0 + k * spacing_s + 0.8
        b = a + (0.03 if kind == "an impact" else 1.5)
        idx = np.searchsorted(t, [a, 0.5 * (a + b), b - 1e-3])
        found = None
        while found is None or (kind == "a weight that sways" and _faces_up(model, q[idx[0]], found) > -0.5):
            found = mesh_or_surface_contacts(model, q[idx], rng, a)  # (a string hangs from an underside)
        shape: dict = {"profile": "hand", "rise_s": 0.15, "fall_s": 0.15}
        direction = found.direction
        frame = "link"
        if kind == "presses harder and eases off":
            shape |= {"vary": 0.45, "vary_hz": 0.7}
        elif kind == "turns at its point":
            shape |= {"sway_rad": 0.35, "sway_hz": 0.5}
        elif kind == "a weight that sways":
            shape |= {"rise_s": 0.5, "fall_s": 0.02, "sway_rad": 0.15, "sway_hz": 0.9}
            direction, frame = (0.0, 0.0, -1.0), "base"
        elif kind == "an impact":
            shape = {"profile": "half-sine"}
        else:
            shape |= {"rise_s": 0.4, "fall_s": 0.4, "vary": 0.2, "vary_hz": 0.4}
        contacts.append(Contact(f"c{k + 1}", found.link, found.point_link, direction,
                                float(rng.uniform(60.0, 120.0) if kind == "an impact" else rng.uniform(20.0, 50.0)),
                                a, b, frame=frame, **shape))
    rec = simulate(model, t, q, dq, ddq, contacts, sensor, rng, encoder_step=ENCODER_STEP, with_dq=False)
    return rec, contacts, kinds
