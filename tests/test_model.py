"""Model loaders: URDF, the project's model file (URDF-style and D-H), sensor mounts, bad files."""

from __future__ import annotations

import json
import tomllib

import jsonschema
import numpy as np
import pytest
from conftest import AUBO_URDF, BRANCHY_URDF, ROOT

from ftcollide.base.errors import ModelError, UnknownLinkError
from ftcollide.robot.dynamics import base_wrench
from ftcollide.robot.kinematics import forward_kinematics
from ftcollide.robot.load import load_model
from ftcollide.robot.modelfile import load_model_file, model_to_dict
from ftcollide.robot.spatial import rot_x, rot_z, transform
from ftcollide.robot.urdf import load_urdf

SCHEMA = json.loads((ROOT / "schemas" / "model.schema.json").read_text())
G = np.array([0.0, 0.0, -9.80665])


def test_aubo_sample_has_six_joints_and_the_public_descriptions_mass(aubo):
    assert aubo.joint_names == ("shoulder_joint", "upperArm_joint", "foreArm_joint",
                                "wrist1_joint", "wrist2_joint", "wrist3_joint")
    assert aubo.total_mass == pytest.approx(9.8833, abs=1e-4)
    assert all(b.surfaces for b in aubo.bodies)


def test_fixed_joints_are_merged_into_their_parent_body(branchy):
    # world + base merge into the base body; tool merges into l3's body
    assert branchy.link_names == ("world", "l1", "l2", "l3", "wheel", "side")
    assert branchy.body_index("base") == 0 and branchy.body_index("tool") == 3
    raw_mass = 3.0 + 2.0 + 3.5 + 1.2 + 0.7 + 0.4 + 1.1
    assert branchy.total_mass == pytest.approx(raw_mass)
    assert branchy.links[2].mass == pytest.approx(1.9)  # l3 + tool


def test_mesh_collisions_are_kept_and_reported_unusable(branchy):
    body = branchy.bodies[branchy.body_index("tool")]
    assert body.meshes[0].filename == "package://branchy/tool.stl"
    assert branchy.unusable_surfaces() == ["l3"]  # the tool's only geometry is a mesh


def test_unknown_link_names_the_known_ones(aubo):
    with pytest.raises(UnknownLinkError, match="unknown link 'elbow'.*upperArm_Link"):
        aubo.body_index("elbow")


def test_model_file_round_trips_the_urdf(aubo, tmp_path):
    d = model_to_dict(aubo)
    jsonschema.validate(d, SCHEMA)
    path = tmp_path / "aubo.json"
    path.write_text(json.dumps(d))
    again = load_model_file(path)
    q = np.random.default_rng(0).uniform(-3, 3, (50, 6))
    np.testing.assert_allclose(base_wrench(again, q, q, q), base_wrench(aubo, q, q, q), atol=1e-10)


def test_bundled_model_file_validates_and_carries_the_sensor_mount():
    path = ROOT / "samples" / "models" / "aubo_i5.toml"
    jsonschema.validate(tomllib.loads(path.read_text()), SCHEMA)
    model = load_model(path)
    assert model.sensor.T_B_S[2, 3] == pytest.approx(-0.0255)
    # the sensor sits below the base: the weight's moment about S equals that about B
    w = base_wrench(model, np.zeros((1, 6)))
    assert w[0, 2] == pytest.approx(-9.80665 * model.total_mass)


def test_sensor_pose_option_moves_the_wrench_into_the_sensor_frame():
    model = load_model(AUBO_URDF, sensor_pose=(0.1, 0.0, -0.02, 0.0, 0.0, np.pi), sensor_sign=-1)
    assert model.sensor.sign == -1
    q = np.random.default_rng(3).uniform(-2, 2, (5, 6))
    in_b = base_wrench(model, q, frame="base")
    in_s = base_wrench(model, q, frame="sensor")
    R = rot_z(np.pi)
    p = np.array([0.1, 0.0, -0.02])
    np.testing.assert_allclose(in_s[:, :3], in_b[:, :3] @ R, atol=1e-12)
    np.testing.assert_allclose(in_s[:, 3:], (in_b[:, 3:] - np.cross(p, in_b[:, :3])) @ R, atol=1e-12)


def test_sensor_mount_side_file(tmp_path):
    side = tmp_path / "mount.json"
    side.write_text(json.dumps({"xyz": [0, 0, -0.03], "rpy": [0, 0, 0.5]}))
    model = load_model(AUBO_URDF, sensor_mount=side)
    assert model.sensor.T_B_S[2, 3] == pytest.approx(-0.03)


UR5_DH = [  # standard D-H of a UR5-like arm: (a, alpha, d)
    (0.0, np.pi / 2, 0.089159), (-0.425, 0.0, 0.0), (-0.39225, 0.0, 0.0),
    (0.0, np.pi / 2, 0.10915), (0.0, -np.pi / 2, 0.09465), (0.0, 0.0, 0.0823),
]


def _dh_file(tmp_path, modified: bool):
    links = [{"name": "base", "mass": 4.0, "com": [0, 0, 0.03], "inertia": [0.01, 0, 0, 0.01, 0, 0.01]}]
    rng = np.random.default_rng(1)
    coms = rng.uniform(-0.1, 0.1, (6, 3))
    for i in range(6):
        links.append({"name": f"link{i + 1}", "mass": 1.0 + i, "com": coms[i].tolist(),
                      "inertia": [0.01, 0.001, 0, 0.012, 0, 0.009]})
    joints = [{"name": f"j{i + 1}", "a": a, "alpha": al, "d": d, "theta": 0.1 * i}
              for i, (a, al, d) in enumerate(UR5_DH)]
    data = {"format": "collide-model/1", "kinematics": "mdh" if modified else "dh",
            "links": links, "joints": joints}
    jsonschema.validate(data, SCHEMA)
    path = tmp_path / "dh.json"
    path.write_text(json.dumps(data))
    return path, coms


def _tz(d):
    return transform(p=[0, 0, d])


def _tx(a):
    return transform(p=[a, 0, 0])


@pytest.mark.parametrize("modified", [False, True], ids=["standard", "modified"])
def test_dh_kinematics_and_link_frames_match_the_dh_matrix_product(tmp_path, modified):
    path, coms = _dh_file(tmp_path, modified)
    model = load_model_file(path)
    q = np.random.default_rng(2).uniform(-3, 3, (20, 6))
    R, p = forward_kinematics(model, q)
    w = base_wrench(model, q, frame="base")
    for s in range(q.shape[0]):
        T = np.eye(4)
        mc = 4.0 * np.array([0, 0, 0.03])
        for i, (a, al, d) in enumerate(UR5_DH):
            th = q[s, i] + 0.1 * i
            if modified:
                T = T @ transform(rot_x(al)) @ _tx(a) @ transform(rot_z(th)) @ _tz(d)
            else:
                T = T @ transform(rot_z(th)) @ _tz(d) @ _tx(a) @ transform(rot_x(al))
            mc = mc + (1.0 + i) * (T[:3, :3] @ coms[i] + T[:3, 3])
        mass = 4.0 + sum(1.0 + i for i in range(6))
        # the moment of the weight is the mass-weighted centre of mass, placed in the D-H frames
        np.testing.assert_allclose(w[s, 3:], np.cross(mc / mass, mass * G), atol=1e-10)
        if modified:  # body frames are the D-H frames themselves
            np.testing.assert_allclose(p[s, -1], T[:3, 3], atol=1e-12)


BROKEN = {
    "xacro.urdf": ('<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r"><xacro:property name="a" '
                   'value="1"/></robot>', "xacro"),
    "malformed.urdf": ("<robot name='r'><link name='a'></robot>", "line 1 column"),
    "notrobot.urdf": ("<model/>", "a <robot> root element"),
    "loop.urdf": ("<robot name='r'><link name='a'/><link name='b'/>"
                  "<joint name='j1' type='revolute'><parent link='a'/><child link='b'/></joint>"
                  "<joint name='j2' type='revolute'><parent link='b'/><child link='a'/></joint></robot>",
                  "one root link"),
    "dangling.urdf": ("<robot name='r'><link name='a'/><joint name='j' type='revolute'>"
                      "<parent link='a'/><child link='ghost'/></joint></robot>", "a link named 'ghost'"),
    "badmass.urdf": ("<robot name='r'><link name='a'/><link name='b'><inertial><mass value='-1'/>"
                     "</inertial></link><joint name='j' type='revolute'><parent link='a'/>"
                     "<child link='b'/></joint></robot>", "a mass >= 0"),
    "floating.urdf": ("<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='floating'>"
                      "<parent link='a'/><child link='b'/></joint></robot>", "type revolute"),
    "nojoints.urdf": ("<robot name='r'><link name='a'/></robot>", "at least one revolute"),
    "badnumber.urdf": ("<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='revolute'>"
                       "<origin xyz='0 zero 0'/><parent link='a'/><child link='b'/></joint></robot>",
                       "origin xyz: 3 numbers"),
    "bad.toml": ("links = [", "valid TOML"),
    "nolinks.toml": ('format = "collide-model/1"\njoints = []\n', "links"),
    "badkind.json": ('{"kinematics": "euler", "links": [{"name": "a"}], "joints": [{}]}', "'urdf', 'dh' or 'mdh'"),
    "badsign.json": ('{"sensor": {"sign": 2}, "urdf": "x.urdf"}', "+1 or -1"),
}


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_broken_model_files_raise_one_clear_model_error(tmp_path, name):
    text, expected = BROKEN[name]
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ModelError) as info:
        load_model(path)
    message = str(info.value)
    assert str(path) in message and expected in message and "\n" not in message


def test_missing_model_file_and_xacro_suffix_are_model_errors(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "nope.urdf")
    x = tmp_path / "robot.urdf.xacro"
    x.write_text("<robot/>")
    with pytest.raises(ModelError, match="expand the xacro"):
        load_model(x)


def test_model_is_immutable(aubo):
    with pytest.raises(ValueError):
        aubo.links[0].com[0] = 1.0
    with pytest.raises(AttributeError):
        aubo.name = "other"


def test_fingerprint_changes_with_the_sensor(aubo, offset_sensor):
    assert aubo.fingerprint() != aubo.with_sensor(offset_sensor).fingerprint()
    assert load_urdf(BRANCHY_URDF).fingerprint() == load_urdf(BRANCHY_URDF).fingerprint()
