"""Joint travel: the blocked intervals against the travel figures of docs/reference.md."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models import BlockedInterval, JointLimits


def test_travel_left_matches_the_hardware_figures():
    """Sampled angles: shoulders keep ~325 deg, elbows 2 pi - 0.62, wrists 245 / 270 deg."""
    angles = np.random.default_rng(0).uniform(-np.pi, np.pi, 400_000)
    for cable, wrist_deg in ((True, 245.0), (False, 270.0)):
        jl = JointLimits.thesis(cable=cable)
        for name, expect in (
            ("s1", np.degrees(2 * np.pi - 0.62)),
            ("e2", np.degrees(2 * np.pi - 0.62)),
            ("w3", wrist_deg),
        ):
            free = 360.0 * np.mean(~jl.interval(name).contains(angles))
            assert free == pytest.approx(expect, abs=0.5), name
    assert np.degrees(2 * np.pi - 0.62) == pytest.approx(324.5, abs=0.1)


def test_margin_is_the_distance_to_the_blocked_range():
    """margin = angular distance to the nearer end of the blocked range, negative inside."""
    iv = BlockedInterval(centre=3.0, width=1.0)
    jl = JointLimits((("s1", iv),))
    assert jl.margin("s1", 3.0) == pytest.approx(-0.5)
    assert jl.margin("s1", 2.0) == pytest.approx(0.5)
    assert jl.margin("s1", -np.pi + 0.1) == pytest.approx(abs(-np.pi + 0.1 + 2 * np.pi - 3) - 0.5)
    assert jl.margin("e1", 0.3) == np.inf  # not listed: free
    assert jl.first_violation({"s1": 3.1}) is not None and "s1" in jl.first_violation({"s1": 3.1})
    assert jl.first_violation({"s1": 3.1}, extra=0.7) is None


def test_for_robot_keeps_only_its_joints():
    """A 5-bar has no wrist limits; an 8-bar has all nine joints' limits."""
    five = ro.RPPM(mechanism="5bar", actuated=("s1", "s2"))
    assert {q for q, _ in JointLimits.for_robot(five).blocked} == set(five.joints)
    assert len(JointLimits.for_robot(ro.RPPM.thesis()).blocked) == 9


def test_thesis_pose_is_inside_the_travel():
    """The thesis's Chapter 5 pose is one the real machine can reach (no joint blocked)."""
    robot = ro.RPPM.thesis()
    q = robot.ik(ro.Pose(0.25, 0.18, -np.pi / 12))
    assert JointLimits.for_robot(robot).first_violation(q) is None
