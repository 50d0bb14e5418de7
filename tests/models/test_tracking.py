"""The loop's tracking FDS agrees with the model's exact nearest forward solution."""

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models.tracking import TrackingFDS
from rppm_opt.runtime import ThesisTrajectory


@pytest.mark.parametrize("name", ["6bar", "8bar-a", "8bar-3dor", "5bar", "5bar-2dor"])
def test_tracking_fds_matches_fk_nearest(name):
    """Gauss-Newton from the last pose gives robot.fk_nearest's pose along the thesis run."""
    robot = ro.RPPM.preset(name)
    tr = ThesisTrajectory.for_robot(robot)
    fds = TrackingFDS(robot)
    last = tr.sample(0.0)
    for t in np.arange(8.0, 30.0, 0.05):
        pose = tr.pose(t)
        q_all = robot.ik(pose)
        q = np.array([q_all[j] for j in robot.actuated])
        p, joints = fds.solve(q, last)
        exact = robot.fk_nearest(dict(zip(robot.actuated, q, strict=True)), ro.Pose(*last))
        n = 2 if robot.mechanism == "5bar" else 3
        # 1e-7: far below one encoder count (4.6e-6 m at the wrist)
        assert p[:n] == pytest.approx(exact.as_array()[:n], abs=1e-7)
        assert joints == pytest.approx(robot.ik_array(exact), abs=1e-6)
        last = p
    assert fds.fallbacks == 0


def test_tracking_fds_least_squares_under_inconsistent_readings():
    """Redundant sensing with a perturbed joint: the pose minimising the joint residual."""
    robot = ro.RPPM.preset("8bar-3dor")
    pose = ro.Pose(0.28, 0.22, 0.2)
    q_all = robot.ik(pose)
    q = np.array([q_all[j] for j in robot.actuated])
    q[0] += 0.01
    p, _ = TrackingFDS(robot).solve(q, pose.as_array())
    idx = [robot.joints.index(j) for j in robot.actuated]

    def cost(x):
        return np.sum((robot.ik_array(x)[idx] - q) ** 2)

    best = cost(p)
    for d in np.eye(3) * 1e-5:
        assert cost(p + d) >= best and cost(p - d) >= best
