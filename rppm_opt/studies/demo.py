"""The demonstration run: the hybrid controller holding a load on the simulated machine.

:func:`hybrid_demo` runs the 8-bar with all six joints actuated through a short
out-and-back motion while the platform holds the constant external load :data:`DEMO_LOAD`,
under the hybrid position/force controller with the min-max torque distribution solved,
warm-started, in every cycle within :data:`DEMO_TAU_MAX`. ``rppm-opt demo`` ends with it,
and :func:`rppm_opt.figures.run.plot_hybrid` draws its figures; it needs the simulated
machine (the ``sim`` extra).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime.control.hybrid import HybridController
from rppm_opt.runtime.loop import Run
from rppm_opt.runtime.run import simulate

__all__ = ["DEMO_LOAD", "DEMO_TAU_MAX", "hybrid_demo"]

#: External load on the platform in :func:`hybrid_demo`: fx, fy (N), mz (N m).
DEMO_LOAD = (20.0, 0.0, 0.5)


#: Torque limit of every joint in :func:`hybrid_demo`, N m (the thesis's, docs/reference.md).
DEMO_TAU_MAX = 4.2


def hybrid_demo(duration: float = 5.0, seed: int = 0, out_dir: Path | str | None = None) -> Run:
    """The 8-bar with all six joints actuated holding a load along a short motion.

    A 4 s out-and-back motion (0.5-4.5 s) from the start pose while the platform holds the
    constant external load :data:`DEMO_LOAD`, under the hybrid controller with the min-max
    distribution solved warm-started in every cycle (limit :data:`DEMO_TAU_MAX`). Overruns
    are counted, they do not stop it (a simulation). ``rppm-opt demo`` ends with it; its
    figures are :func:`rppm_opt.figures.run.plot_hybrid`.

    Args:
        duration: Simulated seconds.
        seed: The simulated sensors' seed.
        out_dir: Where the run writes ``log.parquet`` and ``summary.json`` (None: nowhere).

    Returns:
        The run.
    """
    import rppm_opt as ro
    from rppm_opt.planning.trajectory import WaypointTrajectory
    from rppm_opt.runtime.control.wrench_profile import WrenchProfile

    robot = ro.RPPM.thesis()
    s = start_pose(robot)
    away = ro.Pose(s.x - 0.03, s.y - 0.03, s.phi + 0.1)
    trajectory = WaypointTrajectory([s, s, away, s], [0.0, 0.5, 2.5, 4.5])
    ctrl = HybridController(
        wrench=WrenchProfile.hold(DEMO_LOAD), method="minmax", limits=DEMO_TAU_MAX,
        force_space="internal",
    )  # fmt: skip
    return simulate(
        robot, ctrl, trajectory, duration=duration, seed=seed,
        external_wrench=np.array(DEMO_LOAD), out_dir=out_dir, overrun_burst=None,
    )  # fmt: skip
