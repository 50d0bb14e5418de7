"""The wrench matrix and IDS as functions of (pose, geometry) against the fixed-geometry RPPM."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import GeometryError, LayoutError
from rppm_opt.models.parametric import (
    geometry_from_vector,
    geometry_vector,
    parametric_model,
    symmetric_geometry,
    symmetric_parameters,
)

THESIS_POSE = (0.25, 0.18, -np.pi / 12)


def test_symmetric_thesis_is_the_thesis_geometry():
    """R_b = 0.5 / sqrt 3, r_p = 0.2 / sqrt 3, links 0.2 m is Geometry.thesis() (closed form)."""
    g = symmetric_geometry(0.5 / np.sqrt(3), 0.2 / np.sqrt(3), 0.2, 0.2)
    assert np.allclose(geometry_vector(g), geometry_vector(ro.Geometry.thesis()), atol=1e-15)
    assert symmetric_parameters(ro.Geometry.thesis()) == pytest.approx(
        (0.5 / np.sqrt(3), 0.2 / np.sqrt(3), 0.2, 0.2), abs=1e-15
    )
    assert geometry_from_vector(geometry_vector(g)) == g


def test_non_symmetric_geometry_is_refused():
    g = ro.Geometry(
        np.full((3, 2), 0.2),
        [[0, 0], [0.5, 0], [0.2, 0.4]],
        [[-0.1, -0.05], [0.1, -0.05], [0, 0.1]],
    )
    with pytest.raises(GeometryError, match="not the symmetric machine"):
        symmetric_parameters(g)


@pytest.mark.parametrize(
    ("mechanism", "actuated", "modes"),
    [
        ("8bar", ("s1", "s2", "s3", "e1", "e2", "e3"), (-1, -1, -1)),
        ("8bar", ("e1", "s2", "e3"), (1, -1, 1)),
        ("6bar", ("s1", "e1", "s2", "e2"), (-1, 1)),
    ],
)
def test_wrench_matrix_and_ids_equal_the_robot_built_with_the_geometry(mechanism, actuated, modes):
    """For perturbed geometries, A(pose, g) and the IDS equal RPPM(geometry=g)'s numbers."""
    rng = np.random.default_rng(3)
    base = ro.RPPM(mechanism, actuated=actuated, modes=modes)
    model = parametric_model(base)
    g0 = geometry_vector(base.geometry)
    for _ in range(5):
        g = g0 + 0.02 * rng.standard_normal(g0.size)
        robot = ro.RPPM(
            mechanism,
            actuated=actuated,
            modes=modes,
            geometry=geometry_from_vector(g),
            branches=base.branches,
        )
        pose = np.array(THESIS_POSE) + 0.01 * rng.standard_normal(3)
        A = np.array(model.wrench_matrix(pose, g)[0])
        assert np.allclose(A, robot.wrench_matrix(pose), rtol=1e-12, atol=1e-12)
        q = np.array(model.ik(pose, g)[0]).ravel()
        ref = np.array(robot.functions.ik(pose)[0]).ravel()
        assert np.allclose(np.cos(q - ref), 1.0, atol=1e-12)


def test_derivative_in_the_geometry_matches_finite_differences_of_the_robot():
    """dA/dg by CasADi against central differences of RPPM(geometry=g +- h).wrench_matrix."""
    base = ro.RPPM.thesis()
    model = parametric_model(base)
    g0 = geometry_vector(base.geometry)
    gs = ca.SX.sym("g", 18)
    J = ca.Function(
        "J", [gs], [ca.jacobian(ca.vec(model.wrench_matrix(ca.DM(THESIS_POSE), gs)[0]), gs)]
    )
    jac = np.array(J(g0))
    h = 1e-6
    for k in range(18):
        d = np.zeros(18)
        d[k] = h
        ap = ro.RPPM.thesis(geometry=geometry_from_vector(g0 + d)).wrench_matrix(THESIS_POSE)
        am = ro.RPPM.thesis(geometry=geometry_from_vector(g0 - d)).wrench_matrix(THESIS_POSE)
        fd = ((ap - am) / (2 * h)).ravel(order="F")
        assert np.allclose(jac[:, k], fd, rtol=1e-6, atol=1e-5 * np.abs(fd).max()), k


def test_the_5bar_has_no_parametric_model():
    with pytest.raises(LayoutError, match="6-bar and the 8-bar"):
        parametric_model(ro.RPPM.preset("5bar"))
