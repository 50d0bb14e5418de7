"""Trajectories against their closed forms; start poses valid along the whole thesis run."""

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models.layout import PRESETS
from rppm_opt.runtime import JointLimits, ThesisTrajectory, WaypointTrajectory, start_pose


def test_thesis_segments_peak_speed_and_return():
    """Each line reaches v T / pi from the start at peak speed 0.11 m/s and returns to it."""
    start = ro.Pose(0.3, 0.22, 0.0)
    tr = ThesisTrajectory(start)
    p0 = np.array([0.3, 0.22, 0.0])
    out = tr.sample(10.0) - p0  # half of the first 4 s out-and-back of the 225 deg line
    assert np.hypot(out[0], out[1]) == pytest.approx(0.11 * 4 / np.pi, rel=1e-12)
    assert np.degrees(np.arctan2(out[1], out[0])) % 360 == pytest.approx(225.0)
    h = 1e-4
    speeds = [
        np.linalg.norm(tr.sample(t + h)[:2] - tr.sample(t - h)[:2]) / (2 * h)
        for t in np.arange(8.0, 16.0, 0.01)
    ]
    assert max(speeds) == pytest.approx(0.11, rel=1e-4)
    for t in (0.0, 12.0, 16.0, 18.0, 28.0, 30.0, 48.0, 52.0, 59.0):
        assert tr.sample(t) == pytest.approx(p0, abs=1e-12)
    rot = tr.sample(22.0) - p0
    assert rot[2] == pytest.approx(0.15 * 4 / np.pi)


def test_waypoints_are_hit_at_rest():
    """The minimum-jerk profile passes each waypoint at its time with zero velocity."""
    poses = [ro.Pose(0.3, 0.2, 0.0), ro.Pose(0.32, 0.18, 0.1), ro.Pose(0.28, 0.21, -0.05)]
    tr = WaypointTrajectory(poses, [0.0, 1.0, 2.5])
    for p, t in zip(poses, [0.0, 1.0, 2.5], strict=True):
        assert tr.sample(t) == pytest.approx(p.as_array(), abs=1e-12)
        v = (tr.sample(t + 1e-6) - tr.sample(t - 1e-6)) / 2e-6
        assert np.max(np.abs(v)) < 1e-4
    mid = tr.sample(0.5)
    assert mid == pytest.approx((poses[0].as_array() + poses[1].as_array()) / 2, abs=1e-12)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_start_pose_keeps_the_thesis_run_inside_travel_and_away_from_singularities(name):
    """Along the thesis trajectory every preset is reachable, inside travel and conditioned."""
    robot = ro.RPPM.preset(name)
    tr = ThesisTrajectory.for_robot(robot)
    limits = JointLimits.for_robot(robot)
    worst_margin, worst_cond = np.inf, np.inf
    for t in np.arange(0.0, 59.0, 0.1):
        pose = tr.pose(t)
        q = robot.ik(pose)
        worst_margin = min(worst_margin, min(limits.margin(k, v) for k, v in q.items()))
        worst_cond = min(worst_cond, robot.conditioning(pose)[0])
    assert worst_margin > 0.1
    assert worst_cond > 0.05
    assert start_pose(robot).x == tr.start[0]
