"""Kane's-method dynamics against Pinocchio (independent code, parsing the same URDF itself)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import AUBO_URDF, BRANCHY_URDF, PANDA_URDF, UR5E_URDF, random_states, rel_err

from ftcollide.robot.dynamics import base_wrench, kane_joint_torques
from ftcollide.robot.kernels import base_wrench_fast
from ftcollide.robot.urdf import load_urdf

G = 9.80665


class PinocchioRobot:
    """Pinocchio's model of a URDF with our joint order mapped by name."""

    def __init__(self, path, joint_names):
        self.m = pin.buildModelFromUrdf(str(path))
        self.m.gravity.linear[:] = [0.0, 0.0, -G]  # Pinocchio's default is 9.81
        self.d = self.m.createData()
        self.ids = [self.m.getJointId(n) for n in joint_names]
        self.nq = [self.m.joints[i].nq for i in self.ids]
        self.roots = [i for i in range(1, self.m.njoints) if self.m.parents[i] == 0]

    def config(self, q, dq, ddq):
        qp, vp, ap = pin.neutral(self.m), np.zeros(self.m.nv), np.zeros(self.m.nv)
        for k, i in enumerate(self.ids):
            iq, iv = self.m.idx_qs[i], self.m.idx_vs[i]
            if self.nq[k] == 2:  # continuous joint: (cos, sin)
                qp[iq:iq + 2] = [np.cos(q[k]), np.sin(q[k])]
            else:
                qp[iq] = q[k]
            vp[iv], ap[iv] = dq[k], ddq[k]
        return qp, vp, ap

    def torques_and_base_wrench(self, q, dq, ddq):
        qp, vp, ap = self.config(q, dq, ddq)
        tau_all = pin.rnea(self.m, self.d, qp, vp, ap)
        pin.forwardKinematics(self.m, self.d, qp, vp, ap)  # rnea does not refresh oMi
        tau = np.array([tau_all[self.m.idx_vs[i]] for i in self.ids])
        # data.f[j] is what the parent exerts on joint j's subtree; the robot on the sensor is minus that
        w = np.zeros(6)
        for j in self.roots:
            f = self.d.oMi[j].act(self.d.f[j])
            w -= np.r_[f.linear, f.angular]
        base = self.m.inertias[0]  # the root link's inertia, fixed to the world
        weight = base.mass * np.array([0.0, 0.0, -G])
        w[:3] += weight
        w[3:] += np.cross(base.lever, weight)
        return tau, w


@pytest.mark.parametrize("path", [AUBO_URDF, BRANCHY_URDF, UR5E_URDF], ids=["aubo_i5", "branchy", "ur5e"])
def test_joint_torques_and_base_wrench_agree_with_pinocchio_on_1000_random_states(path):
    model = load_urdf(path)
    ref = PinocchioRobot(path, model.joint_names)
    q, dq, ddq = random_states(model, 1000, seed=1)
    tau = kane_joint_torques(model, q, dq, ddq)
    wrench = base_wrench(model, q, dq, ddq, frame="base")
    expected = [ref.torques_and_base_wrench(*s) for s in zip(q, dq, ddq, strict=True)]
    tau_ref = np.array([e[0] for e in expected])
    w_ref = np.array([e[1] for e in expected])
    assert rel_err(tau, tau_ref) <= 1e-9
    assert rel_err(wrench, w_ref) <= 1e-9


def test_compiled_kernel_agrees_with_pinocchio(aubo):
    ref = PinocchioRobot(AUBO_URDF, aubo.joint_names)
    q, dq, ddq = random_states(aubo, 1000, seed=2)
    grav, iner = base_wrench_fast(aubo, q, dq, ddq)
    w_ref = np.array([ref.torques_and_base_wrench(*s)[1] for s in zip(q, dq, ddq, strict=True)])
    assert rel_err(grav + iner, w_ref) <= 1e-9


def test_static_torques_are_pinocchios_generalized_gravity(branchy):
    ref = PinocchioRobot(BRANCHY_URDF, branchy.joint_names)
    q, _, _ = random_states(branchy, 50, seed=3)
    zeros = np.zeros_like(q)
    tau = kane_joint_torques(branchy, q, zeros, zeros)
    for k in range(q.shape[0]):
        qp, _, _ = ref.config(q[k], zeros[k], zeros[k])
        g = pin.computeGeneralizedGravity(ref.m, ref.d, qp)
        expected = np.array([g[ref.m.idx_vs[i]] for i in ref.ids])
        np.testing.assert_allclose(tau[k], expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def _panda_with_mimic(tmp_path, multiplier: str, offset: str):
    text = PANDA_URDF.read_text().replace('<mimic joint="panda_finger_joint1"/>',
                                          f'<mimic joint="panda_finger_joint1" multiplier="{multiplier}" '
                                          f'offset="{offset}"/>')
    path = tmp_path / "panda.urdf"
    path.write_text(text)
    return path


@pytest.mark.parametrize("mimic", [None, ("-0.5", "0.01")], ids=["as-shipped", "multiplier-offset"])
def test_panda_with_its_mimic_finger_agrees_with_pinocchio_expanded_by_hand(mimic, tmp_path):
    path = PANDA_URDF if mimic is None else _panda_with_mimic(tmp_path, *mimic)
    multiplier, offset = (1.0, 0.0) if mimic is None else map(float, mimic)
    model = load_urdf(path)
    assert model.n_joints == 9 and model.coordinate_names[-1] == "panda_finger_joint1"
    ref = PinocchioRobot(path, model.joint_names)  # Pinocchio takes the mimic joint as a joint of its own
    rng = np.random.default_rng(4)
    n = 500
    q = np.column_stack([rng.uniform(-2.5, 2.5, (n, 7)), rng.uniform(0.0, 0.04, n)])
    dq, ddq = rng.uniform(-2.0, 2.0, (n, 8)), rng.uniform(-6.0, 6.0, (n, 8))
    ours = base_wrench(model, model.expand(q.T).T, model.expand(dq.T, rates=True).T,
                       model.expand(ddq.T, rates=True).T, frame="base")
    by_hand = [np.column_stack([v, multiplier * v[:, 7] + c]) for v, c in ((q, offset), (dq, 0.0), (ddq, 0.0))]
    w_ref = np.array([ref.torques_and_base_wrench(*s)[1] for s in zip(*by_hand, strict=True)])
    assert rel_err(ours, w_ref) <= 1e-9
