"""Line-of-action geometry: the nine cylinder scenarios by hand, properties of every primitive."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftcollide.stages.geometry import (
    CYLINDER_CASES,
    intersect,
    intersect_cylinder,
    line_of_action,
    nearest_approach,
    signed_distance,
)

R, L = 0.05, 0.4  # cylinder radius and length, along z from -0.2 to 0.2


def unit(*v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def through(point, direction):
    """A line through ``point`` along ``direction``, given by a point one metre back."""
    e = unit(*direction)
    return np.asarray(point, dtype=float) - e, e


SCENARIOS = {
    # name: (point on the line, direction, expected entry point or None, expected entry normal)
    "side-side": ((0, 0, 0.1), (1, 0, 0), (-R, 0, 0.1), (-1, 0, 0)),
    "side-bottom": ((0, 0, -0.2), (1, 0, 1), (0, 0, -0.2), (0, 0, -1)),
    "side-top": ((R, 0, 0.15), (-1, 0, 1), (R, 0, 0.15), (1, 0, 0)),
    "bottom-top": ((0, 0, 0), (0.05, 0, 1), (-0.01, 0, -0.2), (0, 0, -1)),
    "axial": ((0.02, 0.01, 0), (0, 0, 1), (0.02, 0.01, -0.2), (0, 0, -1)),
    "tangent": ((R, 0, 0), (0, 1, 0), (R, 0, 0), (1, 0, 0)),
    "miss-beyond-ends": ((0, 0, 0.3), (1, 0, 0), None, None),
    "miss-parallel": ((0.1, 0, 0), (0, 0, 1), None, None),
    "miss": ((0.1, 0, 0), (0, 1, 0), None, None),
}


def test_the_nine_scenarios_are_all_named():
    assert sorted(SCENARIOS) == sorted(CYLINDER_CASES)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_cylinder_scenario_gives_its_case_and_entry_point(name):
    point, direction, entry, normal = SCENARIOS[name]
    p0, e = through(point, direction)
    c = intersect_cylinder(p0[None], e[None], R, L)
    assert c.case[0] == name
    if entry is None:
        assert not c.hit[0] and np.isnan(c.h_in[0])
    else:
        assert c.hit[0]
        np.testing.assert_allclose(c.point_in(p0[None], e[None])[0], entry, atol=1e-9)
        np.testing.assert_allclose(c.normal_in[0], normal, atol=1e-9)


def test_line_of_action_of_a_force_at_a_point_passes_through_it():
    p = np.array([[0.3, -0.2, 0.5]])
    f = np.array([[10.0, 5.0, -3.0]])
    line = line_of_action(f, np.cross(p, f))
    d = np.cross(p - line.point, line.direction)
    assert np.linalg.norm(d) < 1e-12
    assert abs(line.pitch[0]) < 1e-12 and line.magnitude[0] == pytest.approx(np.linalg.norm(f))
    # r0 is the line's point nearest the origin
    assert abs(line.point[0] @ line.direction[0]) < 1e-12


def test_pitch_measures_a_torque_along_the_force():
    f = np.array([[0.0, 0.0, 10.0]])
    m = np.array([[0.0, 0.0, 2.0]])  # a pure twist about the force
    assert line_of_action(f, m).pitch[0] == pytest.approx(0.2)


PRIMITIVES = {
    "cylinder": dict(radius=0.05, length=0.4),
    "capsule": dict(radius=0.05, length=0.3),
    "sphere": dict(radius=0.07),
    "box": dict(size=(0.1, 0.2, 0.3)),
}

coords = st.floats(-1.0, 1.0, allow_nan=False)
directions = st.tuples(coords, coords, coords).filter(lambda v: np.linalg.norm(v) > 1e-3)


def _inside_point(kind, u):
    """A point inside the primitive from three numbers in [-1, 1]."""
    u = np.asarray(u, dtype=float) * 0.9
    if kind == "box":
        return u * 0.5 * np.asarray(PRIMITIVES["box"]["size"])
    if kind == "sphere":
        return u / max(1.0, np.linalg.norm(u)) * PRIMITIVES["sphere"]["radius"] * 0.9
    r, half = PRIMITIVES[kind]["radius"], 0.5 * PRIMITIVES[kind]["length"]
    rho = np.hypot(u[0], u[1])
    scale = 1.0 / max(1.0, rho)
    return np.array([u[0] * scale * r * 0.9, u[1] * scale * r * 0.9, u[2] * half])


@pytest.mark.parametrize("kind", list(PRIMITIVES))
@settings(max_examples=150, deadline=None)
@given(u=st.tuples(coords, coords, coords), d=directions)
def test_a_line_through_the_solid_enters_on_the_surface_with_nothing_before(kind, u, d):
    params = PRIMITIVES[kind]
    inside = _inside_point(kind, u)
    p0, e = through(inside, d)
    c = intersect(kind, p0[None], e[None], **params)
    assert c.hit[0]
    p_in, p_out = c.point_in(p0[None], e[None])[0], c.point_out(p0[None], e[None])[0]
    # on the line and on the surface
    assert np.linalg.norm(np.cross(p_in - p0, e)) < 1e-9
    assert abs(signed_distance(kind, p_in, **params)) < 1e-9
    assert abs(signed_distance(kind, p_out, **params)) < 1e-9
    # the entry comes first, and there is no material before it (a push enters there)
    assert c.h_in[0] <= c.h_out[0] + 1e-12
    before = p0 + (c.h_in[0] - np.linspace(1e-6, 1.0, 200))[:, None] * e
    assert np.all(signed_distance(kind, before, **params) > 0)
    # the outward normal points against the direction of entry
    assert c.normal_in[0] @ e <= 1e-9


@pytest.mark.parametrize("kind", list(PRIMITIVES))
@settings(max_examples=150, deadline=None)
@given(p=st.tuples(coords, coords, coords), d=directions)
def test_crossings_agree_with_marching_along_the_line(kind, p, d):
    params = PRIMITIVES[kind]
    p0, e = np.asarray(p) * 0.3, unit(*d)
    c = intersect(kind, p0[None], e[None], **params)
    h = np.linspace(-2.0, 2.0, 40_001)  # 0.1 mm steps
    inside = signed_distance(kind, p0 + h[:, None] * e, **params) <= 0
    if inside.any():
        assert c.hit[0]
        assert h[inside][0] == pytest.approx(c.h_in[0], abs=2e-4)
        assert h[inside][-1] == pytest.approx(c.h_out[0], abs=2e-4)
    else:
        _, dist = nearest_approach(kind, p0[None], e[None], reach=2.0, **params)
        assert not c.hit[0] or dist[0] < 1e-4  # grazing lines may fall between the march's steps


@pytest.mark.parametrize("kind", list(PRIMITIVES))
def test_nearest_approach_finds_the_brute_force_minimum(kind):
    params = PRIMITIVES[kind]
    rng = np.random.default_rng(0)
    p0 = rng.uniform(-0.5, 0.5, (50, 3))
    e = rng.normal(size=(50, 3))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    h, d = nearest_approach(kind, p0, e, reach=2.0, **params)
    grid = np.linspace(-2, 2, 8001)
    brute = signed_distance(kind, p0[:, None, :] + grid[None, :, None] * e[:, None, :], **params).min(axis=1)
    # the distance is 1-Lipschitz: the grid's minimum is within half a step (0.25 mm) of the true one
    assert np.all(d <= brute + 1e-9)
    assert np.all(brute - d <= 2.5e-4 + 1e-9)
