"""Shared fixtures: the thesis pose and random well-conditioned poses of any robot."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import SingularPoseError, UnreachablePoseError

THESIS_POSE = ro.Pose(0.25, 0.18, -np.pi / 12)


def random_poses(
    robot: ro.RPPM, n: int, seed: int = 0, min_sine: float = 0.15, min_inv_cond: float = 0.02
) -> list[ro.Pose]:
    """``n`` random reachable poses of ``robot`` away from singularities (rejection sampling)."""
    rng = np.random.default_rng(seed)
    out: list[ro.Pose] = []
    for _ in range(200 * n):
        x, y = rng.uniform(0.0, 0.5), rng.uniform(-0.1, 0.45)
        phi = rng.uniform(-np.pi / 2, np.pi / 2) if robot.mechanism != "5bar" else 0.0
        pose = ro.Pose(x, y, phi)
        try:
            c = robot.conditioning(pose)
            robot.wrench_matrix(pose)
        except (UnreachablePoseError, SingularPoseError):
            continue
        if c.branch_sine > min_sine and c.inverse_condition > min_inv_cond:
            out.append(pose)
            if len(out) == n:
                return out
    raise RuntimeError(f"could not sample {n} poses for {robot!r}")


@pytest.fixture(scope="session")
def thesis_robot() -> ro.RPPM:
    return ro.RPPM.thesis()


@pytest.fixture(scope="session")
def thesis_pose() -> ro.Pose:
    return THESIS_POSE
