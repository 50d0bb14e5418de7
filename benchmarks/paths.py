"""Smooth pose paths of the real robot, shared by the benchmarks.

``thesis_path`` is the 8-bar with all six joints actuated moving on a small loop around the
thesis pose (x, y on an ellipse of 4 cm by 3 cm, phi swinging +-0.2 rad), with a rotating
planar load of 20 N: the per-cycle distribution sees a new wrench matrix every cycle, as it
does in the control loop.
"""

from __future__ import annotations

import numpy as np

import rppm_opt as ro


def thesis_path(steps: int = 2000, force_n: float = 20.0):
    """(poses, wrench matrices, wrenches) along the loop, one per 1 ms cycle."""
    robot = ro.RPPM.thesis()
    s = np.linspace(0.0, 1.0, steps, endpoint=False)
    poses = [
        ro.Pose(
            0.25 + 0.04 * np.cos(2 * np.pi * t),
            0.18 + 0.03 * np.sin(2 * np.pi * t),
            -np.pi / 12 + 0.2 * np.sin(4 * np.pi * t),
        )
        for t in s
    ]
    As = [robot.wrench_matrix(p) for p in poses]
    ws = [force_n * np.array([np.cos(2 * np.pi * t), np.sin(2 * np.pi * t), 0.0]) for t in s]
    return poses, As, ws
