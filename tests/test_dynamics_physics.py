"""The base wrench against closed-form statics and against MuJoCo's independent dynamics."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_states, rel_err

from ftcollide.robot.dynamics import base_wrench, base_wrench_parts, centre_of_mass, from_sensor_frame
from ftcollide.sim.mujoco_engine import MujocoRobot

G = np.array([0.0, 0.0, -9.80665])


@pytest.mark.parametrize("name", ["aubo", "branchy"])
def test_robot_at_rest_weighs_its_mass_and_its_moment_is_com_cross_weight(name, request):
    model = request.getfixturevalue(name)
    q, _, _ = random_states(model, 200, seed=4)
    w = base_wrench(model, q, frame="base")
    weight = model.total_mass * G
    np.testing.assert_allclose(w[:, :3], np.broadcast_to(weight, (200, 3)), rtol=1e-13, atol=1e-12)
    c = centre_of_mass(model, q)
    np.testing.assert_allclose(w[:, 3:], np.cross(c, weight), rtol=0, atol=1e-12)
    assert w[0, 2] < 0  # the contract: f_z < 0 at rest


def test_moving_robot_base_wrench_agrees_with_mujoco(aubo, offset_sensor):
    model = aubo.with_sensor(offset_sensor)
    t = np.linspace(0.0, 4.0, 400)
    w = np.array([0.7, 1.1, 0.9, 1.7, 2.1, 2.9])
    q = 0.8 * np.sin(np.outer(t, w))
    dq = 0.8 * w * np.cos(np.outer(t, w))
    ddq = -0.8 * w**2 * np.sin(np.outer(t, w))
    ours = base_wrench(model, q, dq, ddq)
    theirs = MujocoRobot(model).base_wrench(q, dq, ddq)
    assert rel_err(ours, theirs) <= 1e-6


def test_tree_robot_base_wrench_agrees_with_mujoco(branchy):
    q, dq, ddq = random_states(branchy, 300, seed=5)
    assert rel_err(base_wrench(branchy, q, dq, ddq), MujocoRobot(branchy).base_wrench(q, dq, ddq)) <= 1e-6


def test_external_force_adds_its_wrench_about_the_sensor_origin(aubo, offset_sensor):
    """The data contract: a force f at p adds (f, p × f); checked on MuJoCo's readings."""
    model = aubo.with_sensor(offset_sensor)
    robot = MujocoRobot(model)
    q, dq, ddq = random_states(model, 50, seed=6)
    f = np.tile([10.0, -20.0, 5.0], (50, 1))
    local = np.tile([0.2, 0.0, 0.05], (50, 1))
    body = np.full(50, 3)
    free = robot.base_wrench(q, dq, ddq)
    pushed = robot.base_wrench(q, dq, ddq, ext_body=body, ext_point=local, ext_force=f)
    p = robot.last_points
    extra = from_sensor_frame(model, pushed - free)
    np.testing.assert_allclose(extra[:, :3], f, atol=1e-9)
    np.testing.assert_allclose(extra[:, 3:], np.cross(p, f), atol=1e-9)


def test_gravity_part_depends_on_q_only_and_inertia_part_vanishes_at_rest(aubo):
    q, dq, ddq = random_states(aubo, 100, seed=7)
    g_moving, i_moving = base_wrench_parts(aubo, q, dq, ddq)
    g_still, i_still = base_wrench_parts(aubo, q)
    np.testing.assert_array_equal(g_moving, g_still)
    assert np.abs(i_still).max() == 0.0
    assert np.abs(i_moving).max() > 1.0
