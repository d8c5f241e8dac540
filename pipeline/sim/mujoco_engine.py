"""MuJoCo as an independent physics engine: the base wrench a real sensor would read.

`to_mjcf` writes a `RobotModel` as MJCF (bodies nested along the joints,
explicit inertials, the link surfaces as non-colliding geoms, contacts
disabled); `mujoco_base_wrench` prescribes ``q, dq, ddq`` (and optional
external forces at points on links) and reads back, from MuJoCo's own
recursive Newton–Euler, the wrench the robot puts on its base. MuJoCo is an
optional dependency (``pip install 'ftcollide[sim]'``).

MuJoCo's ``cfrc_int`` of the base body is the action of the world (the
sensor) on the robot, as a spatial force about the subtree's centre of mass
in world axes; the contract's reading is its negative, moved to S.
"""

from __future__ import annotations

import numpy as np

from ..base.errors import CollideError, option
from ..robot.dynamics import to_sensor_frame
from ..robot.model import RobotModel

try:  # optional
    import mujoco
except ImportError:  # pragma: no cover - exercised only without the extra
    mujoco = None


def require_mujoco():
    """The mujoco module, or one line saying how to get it (or to do without it).

    Raises:
        CollideError: MuJoCo, an optional dependency, is not installed.
    """
    if mujoco is None:
        raise CollideError("the MuJoCo engine needs the optional dependency MuJoCo: pip install 'ftcollide[sim]' "
                           f"(or '.[sim]' in a clone), or simulate with our own dynamics: "
                           f"{option('engine', 'kane')}")
    return mujoco



def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _num(v) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


def _geom(surface, index: int) -> str:
    pos = _num(surface.pose[:3, 3])
    quat = _num(_quat_wxyz(surface.pose[:3, :3]))
    if surface.kind in ("cylinder", "capsule"):
        size = _num([surface.radius, surface.length / 2])
    elif surface.kind == "sphere":
        size = _num([surface.radius])
    else:
        size = _num(np.asarray(surface.size) / 2)
    return (f'<geom name="s{index}" type="{surface.kind}" size="{size}" pos="{pos}" quat="{quat}" '
            f'contype="0" conaffinity="0" group="1"/>')


def _mesh_asset(ref, name: str) -> str:
    """A collision mesh as an MJCF asset: MuJoCo reads STL and OBJ files itself, anything else inline."""
    if ref.path.lower().endswith((".stl", ".obj")):
        return f'<mesh name="{name}" file="{ref.path}" scale="{_num(ref.scale)}" inertia="shell"/>'
    tris = ref.loaded.triangles
    return (f'<mesh name="{name}" vertex="{_num(tris.reshape(-1, 3))}" '
            f'face="{_num(np.arange(tris.shape[0] * 3))}" inertia="shell"/>').replace(".0 ", " ")


def _mesh_geom(ref, name: str) -> str:
    return (f'<geom name="{name}" type="mesh" mesh="{name}" pos="{_num(ref.pose[:3, 3])}" '
            f'quat="{_num(_quat_wxyz(ref.pose[:3, :3]))}" contype="0" conaffinity="0" group="2"/>')


def body_name(name: str) -> str:
    """MJCF body name of a link (MuJoCo reserves 'world')."""
    return "world_link" if name == "world" else name


def _inertial(link) -> str:
    I = link.inertia
    mass = max(link.mass, 1e-9)
    full = _num([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]) if np.any(I) else "1e-12 1e-12 1e-12 0 0 0"
    return f'<inertial pos="{_num(link.com)}" mass="{mass!r}" fullinertia="{full}"/>'


def to_mjcf(model: RobotModel) -> str:
    """The model as an MJCF document (the base welded to the world at the origin)."""
    children: dict[int, list[int]] = {}
    for k, p in enumerate(model.parents):
        children.setdefault(p, []).append(k)
    counter = iter(range(10**6))
    assets: list[str] = []

    def body_xml(index: int, depth: int) -> str:
        pad = "  " * depth
        link = model.bodies[index]
        lines = []
        if index == 0:
            lines.append(f'{pad}<body name="{body_name(link.name)}" pos="0 0 0">')
            T = np.asarray(model.sensor.T_B_S)
            lines.append(f'{pad}  <site name="ft_sensor" pos="{_num(T[:3, 3])}" quat="{_num(_quat_wxyz(T[:3, :3]))}"/>')
        else:
            j = model.joints[index - 1]
            lines.append(f'{pad}<body name="{body_name(link.name)}" pos="{_num(j.origin[:3, 3])}" '
                         f'quat="{_num(_quat_wxyz(j.origin[:3, :3]))}">')
            kind = "slide" if j.is_prismatic else "hinge"
            lines.append(f'{pad}  <joint name="{j.name}" type="{kind}" axis="{_num(j.axis)}" limited="false" '
                         'damping="0" armature="0" frictionloss="0"/>')
        lines.append(f"{pad}  {_inertial(link)}")
        for s in link.surfaces:
            lines.append(f"{pad}  {_geom(s, next(counter))}")
        for ref in link.collision_meshes:
            name = f"m{len(assets)}"
            assets.append(_mesh_asset(ref, name))
            lines.append(f"{pad}  {_mesh_geom(ref, name)}")
        for k in children.get(index, []):
            lines.append(body_xml(k + 1, depth + 1))
        lines.append(f"{pad}</body>")
        return "\n".join(lines)

    g = _num(model.gravity)
    tree = body_xml(0, 2)
    asset = "  <asset>\n" + "".join(f"    {a}\n" for a in assets) + "  </asset>\n" if assets else ""
    return f"""<mujoco model="{model.name}">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false" balanceinertia="false"/>
  <option gravity="{g}" timestep="0.001" integrator="RK4">
    <flag contact="disable" energy="disable"/>
  </option>
{asset}  <worldbody>
{tree}
  </worldbody>
  <sensor>
    <force name="ft_force" site="ft_sensor"/>
    <torque name="ft_torque" site="ft_sensor"/>
  </sensor>
</mujoco>
"""


class MujocoRobot:
    """A compiled MuJoCo model of a `RobotModel`, with joint order matched by name."""

    def __init__(self, model: RobotModel) -> None:
        require_mujoco()
        self.model = model
        self.m = mujoco.MjModel.from_xml_string(to_mjcf(model))
        self.d = mujoco.MjData(self.m)
        self.qadr = np.array([self.m.jnt_qposadr[mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, j.name)]
                              for j in model.joints])
        self.vadr = np.array([self.m.jnt_dofadr[mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, j.name)]
                              for j in model.joints])
        self.body_ids = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, body_name(b.name)) for b in model.bodies]

    def first_hit(self, q: np.ndarray, point: np.ndarray, direction: np.ndarray, back_m: float = 3.0):
        """MuJoCo's own ray cast from ``back_m`` upstream of ``point`` along ``direction`` (unit, in B), pose ``q``.

        Returns ``(body index, hit point in B)`` of the first geom the ray meets
        (its meshes' triangles, its primitives), or ``(-1, None)``.
        """
        m, d = self.m, self.d
        d.qpos[self.qadr] = q
        mujoco.mj_kinematics(m, d)
        start = np.asarray(point, dtype=float) - back_m * np.asarray(direction, dtype=float)
        geom = np.zeros(1, np.int32)
        dist = mujoco.mj_ray(m, d, start, np.asarray(direction, dtype=float), None, 1, -1, geom)
        if dist < 0:
            return -1, None
        body = int(m.geom_bodyid[geom[0]])
        return self.body_ids.index(body) if body in self.body_ids else -1, start + dist * np.asarray(direction)

    def base_wrench(
        self,
        q: np.ndarray,
        dq: np.ndarray | None = None,
        ddq: np.ndarray | None = None,
        ext_body: np.ndarray | None = None,
        ext_point: np.ndarray | None = None,
        ext_force: np.ndarray | None = None,
    ) -> np.ndarray:
        """Robot-on-sensor wrench in S (contract sign), (N, 6), from MuJoCo's dynamics.

        Args:
            q, dq, ddq: prescribed motion (N, n).
            ext_body: (N,) body index (model numbering; -1 for none) of an external force, or (N, K) for up
                to K forces at once (contacts that overlap in time, a cable beside a push).
            ext_point: (N, 3) or (N, K, 3) its point of application, fixed in that body's frame.
            ext_force: (N, 3) or (N, K, 3) the force in B (acting on the robot).

        Returns:
            The wrench (N, 6); after the call ``self.last_points`` holds the
            points of application in B as MuJoCo placed them (NaN where none),
            shaped as ``ext_point``.
        """
        m, d = self.m, self.d
        q = np.atleast_2d(q)
        N = q.shape[0]
        dq = np.zeros_like(q) if dq is None else np.atleast_2d(dq)
        ddq = np.zeros_like(q) if ddq is None else np.atleast_2d(ddq)
        out = np.empty((N, 6))
        base = self.body_ids[0]
        single = ext_body is None or np.ndim(ext_body) == 1
        if ext_body is None or ext_force is None or ext_point is None:
            bodies, points, forces = np.full((N, 0), -1), np.zeros((N, 0, 3)), np.zeros((N, 0, 3))
        else:
            bodies = np.asarray(ext_body).reshape(N, -1)
            points = np.asarray(ext_point, dtype=float).reshape(N, -1, 3)
            forces = np.asarray(ext_force, dtype=float).reshape(N, -1, 3)
        placed = np.full(points.shape, np.nan)
        internal, com = np.empty((N, 6)), np.empty((N, 3))
        root = m.body_rootid[base]
        for i in range(N):
            d.qpos[self.qadr] = q[i]
            d.qvel[self.vadr] = dq[i]
            d.qacc[self.vadr] = ddq[i]
            d.xfrc_applied[:] = 0.0
            active = np.flatnonzero(bodies[i] >= 0)
            if active.size:
                mujoco.mj_kinematics(m, d)
                mujoco.mj_comPos(m, d)
            for k in active:
                b = self.body_ids[int(bodies[i, k])]
                f = forces[i, k]
                point = d.xpos[b] + d.xmat[b].reshape(3, 3) @ points[i, k]
                placed[i, k] = point
                d.xfrc_applied[b, :3] += f
                r = point - d.xipos[b]
                d.xfrc_applied[b, 3:] += (r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2],
                                          r[0] * f[1] - r[1] * f[0])  # (r × f, as np.cross computes it)
            mujoco.mj_inverse(m, d)
            mujoco.mj_rnePostConstraint(m, d)
            internal[i] = d.cfrc_int[base]
            com[i] = d.subtree_com[root]
        torque_c, force = internal[:, :3], internal[:, 3:]
        # world-on-robot about c → robot-on-world about B's origin (the cross products for all samples at once)
        out[:, :3] = -force
        out[:, 3:] = -(torque_c + np.cross(com, force))
        self.last_points = (placed[:, 0] if placed.shape[1] else np.full((N, 3), np.nan)) if single else placed
        return to_sensor_frame(self.model, out)


def mujoco_base_wrench(model: RobotModel, q, dq=None, ddq=None, **external) -> np.ndarray:
    """One-shot `MujocoRobot(model).base_wrench(...)`."""
    return MujocoRobot(model).base_wrench(q, dq, ddq, **external)
