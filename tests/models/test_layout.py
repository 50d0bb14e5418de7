"""Layouts and presets: DOF, redundancy, defaults and a non-thesis geometry."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models import NONREDUNDANT_8BAR, PRESETS, REDUNDANT_8BAR
from tests.conftest import random_poses


def test_presets_cover_the_thesis_layouts():
    """Four non-redundant and six redundant 8-bar presets, with DOR from actuator counts."""
    assert len(NONREDUNDANT_8BAR) == 4 and len(REDUNDANT_8BAR) == 6
    dors = sorted(ro.RPPM.preset(n).dor for n in REDUNDANT_8BAR)
    assert dors == [1, 1, 1, 2, 2, 3]
    assert all(ro.RPPM.preset(n).dor == 0 for n in NONREDUNDANT_8BAR)
    for name, p in PRESETS.items():
        r = ro.RPPM.preset(name)
        assert r.dof == (2 if p.mechanism == "5bar" else 3)
        assert r.actuated == p.actuated


def test_defaults():
    """The design's example layouts get the documented branches, modes and column order."""
    six = ro.RPPM(mechanism="6bar", actuated=("e1", "s2", "e2"))
    assert six.branches == (1, 2) and six.modes == (-1, -1)
    assert six.joints == ("s1", "e1", "w1", "s2", "e2", "w2")
    five = ro.RPPM(mechanism="5bar", actuated=("s2", "s3"))
    assert five.branches == (2, 3) and five.joints == ("s2", "e2", "s3", "e3")
    assert ro.RPPM.thesis().actuated == ("s1", "s2", "s3", "e1", "e2", "e3")


def test_column_order_follows_actuated():
    """Permuting the actuated joints permutes the wrench-matrix columns the same way."""
    pose = ro.Pose(0.25, 0.18, -np.pi / 12)
    a = ro.RPPM(actuated=("s1", "e2", "s3")).wrench_matrix(pose)
    b = ro.RPPM(actuated=("s3", "s1", "e2")).wrench_matrix(pose)
    np.testing.assert_array_equal(b, a[:, [2, 0, 1]])


def test_other_geometry_power_balance():
    """A non-thesis geometry (unequal links, other base) keeps A^T = d q_act / d pose."""
    g = ro.Geometry(
        links=[[0.22, 0.18], [0.2, 0.21], [0.19, 0.2]],
        bases=[[0.0, 0.0], [0.55, 0.02], [0.27, 0.45]],
        wrist_offsets=[[-0.1, -0.05], [0.11, -0.06], [0.0, 0.12]],
    )
    robot = ro.RPPM(mechanism="8bar", actuated=("s1", "e1", "s2", "e3"), geometry=g)
    for pose in random_poses(robot, 5, seed=9):
        a = robot.wrench_matrix(pose)
        p = pose.as_array()
        idx = [robot.joints.index(q) for q in robot.actuated]
        for k in range(3):
            d = np.zeros(3)
            d[k] = 1e-6
            col = (robot.ik_array(p + d)[idx] - robot.ik_array(p - d)[idx]) / 2e-6
            np.testing.assert_allclose(a[k], col, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("mechanism", ["5bar", "6bar", "8bar"])
def test_conditioning_falls_to_zero_at_a_stretched_branch(mechanism):
    """The branch sine measure tends to 0 as a branch stretches out."""
    robot = ro.RPPM(mechanism=mechanism, actuated=("s1", "s2", "e1", "e2"))
    if mechanism == "5bar":
        poses = [ro.Pose(0.4 - e, 0.0) for e in (1e-2, 1e-4, 1e-6)]
    else:
        off = robot.geometry.wrist_offsets[0]
        poses = [ro.Pose(0.4 - e - off[0], -off[1], 0.0) for e in (1e-2, 1e-4, 1e-6)]
    sines = [robot.conditioning(p).branch_sine for p in poses]
    assert sines[0] > sines[1] > sines[2]
    assert sines[2] < 1e-2
