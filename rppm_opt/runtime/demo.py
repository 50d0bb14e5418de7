"""A short hybrid run with its figures, for the end of ``rppm-opt demo``.

:func:`run_hybrid_demo` runs the 8-bar with all six joints actuated along a 4 s out-and-back
motion while it holds a constant external load on the platform (20 N along x, 0.5 N m), with
the min-max distribution solved warm-started in every cycle, and writes:

- ``hybrid_sensed_torques.png``: joint torques sensed through the wrist cells (like thesis
  Figure 3.24);
- ``hybrid_distribution.png``: the distribution's torques against the torque limits, with the
  pseudo-inverse's peak for comparison;
- ``hybrid_wrench.png``: the platform wrench the cells measure against the requested one;
- the run plots of :mod:`rppm_opt.runtime.plots` (joints, pose, voltages, wrist forces),
  prefixed ``hybrid_``; the log and ``summary.json`` under ``hybrid_run/``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["DEMO_LOAD", "run_hybrid_demo"]

#: External load on the platform in the demo: fx, fy (N), mz (N m).
DEMO_LOAD = (20.0, 0.0, 0.5)


def _joint_plot(log, joints, kind: str, ylabel: str, title: str, limit=None):
    fig, ax = plt.subplots(figsize=(10, 4))
    for j in joints:
        ax.plot(log.t, log[f"{kind}_{j}"], label=j)
    if limit is not None:
        for s in (1, -1):
            ax.axhline(s * limit, color="k", ls="--", lw=1)
        ax.text(log.t.iloc[0], limit * 0.93, f"limit +-{limit:g} N m", va="top")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="best", ncol=len(joints))
    fig.tight_layout()
    return fig


def run_hybrid_demo(out_dir: Path, duration: float = 5.0, seed: int = 0) -> dict:
    """Run the hybrid demo (see the module docstring); returns the run's summary.

    Args:
        out_dir: where the PNGs and ``hybrid_run/`` go (created).
        duration: simulated seconds (the motion takes 0.5-4.5 s).
        seed: the simulated sensors' seed.
    """
    import rppm_opt as ro
    from rppm_opt.runtime.hybrid import HybridController
    from rppm_opt.runtime.plots import plot_run
    from rppm_opt.runtime.simulate import simulate
    from rppm_opt.runtime.trajectory import WaypointTrajectory, start_pose
    from rppm_opt.runtime.wrench_profile import WrenchProfile

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robot = ro.RPPM.thesis()
    s = start_pose(robot)
    away = ro.Pose(s.x - 0.03, s.y - 0.03, s.phi + 0.1)
    trajectory = WaypointTrajectory([s, s, away, s], [0.0, 0.5, 2.5, 4.5])
    limit = 4.2
    ctrl = HybridController(
        wrench=WrenchProfile.hold(DEMO_LOAD), method="minmax", limits=limit,
        force_space="internal",
    )  # fmt: skip
    run = simulate(
        robot, ctrl, trajectory, duration=duration, seed=seed,
        external_wrench=np.array(DEMO_LOAD), out_dir=out / "hybrid_run",
        overrun_burst=None,  # a simulation: overruns are counted, they do not stop it
    )  # fmt: skip
    log = run.log
    joints = list(robot.actuated)
    figures = {
        "hybrid_sensed_torques": _joint_plot(
            log, joints, "tau_sensed", "sensed torque (N m)",
            "Joint torques sensed through the wrist cells (cf. thesis Fig. 3.24)",
        ),
        "hybrid_distribution": _joint_plot(
            log, joints, "tau_des", "tau_des (N m)",
            "Min-max distribution of the held load, per cycle, against the limits", limit,
        ),
    }  # fmt: skip
    ax = figures["hybrid_distribution"].axes[0]
    ax.plot(log.t, log.pinv_peak_nm, "k:", label="pinv peak |tau|")
    ax.legend(loc="best", ncol=len(joints) + 1)
    fig, axes = plt.subplots(3, 1, figsize=(10, 6), sharex=True)
    for a, c, unit in zip(axes, ("fx", "fy", "mz"), ("N", "N", "N m"), strict=True):
        a.plot(log.t, log[f"wrench_m_{c}"], label="measured (cells)")
        a.plot(log.t, log[f"wrench_d_{c}"], "--", label="requested")
        a.set_ylabel(f"{c} ({unit})")
    axes[0].legend(loc="best")
    axes[0].set_title("Platform wrench of the branches: measured vs requested (-load)")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    figures["hybrid_wrench"] = fig
    paths = []
    for name, f in figures.items():
        path = out / f"{name}.png"
        f.savefig(path, dpi=110)
        plt.close(f)
        paths.append(path)
    for path in plot_run(run, out / "hybrid_run"):
        target = out / f"hybrid_{path.name}"
        path.replace(target)
        paths.append(target)
    summary = dict(run.summary)
    summary["plots"] = [p.name for p in paths]
    summary["external_load"] = list(DEMO_LOAD)
    return summary
