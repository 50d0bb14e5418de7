"""Figures of a motion plan: the phase plane of a path plan and the torques against time.

:func:`phase_plane_figure` draws a path plan's speed ``sdot`` against the path parameter
``s`` under the limit curve of the torque limits; :func:`torque_figure` draws a plan's
joint torques (and, with a voltage range, its voltages) against time with their limits.
Both take a :class:`~rppm_opt.planning.plan.Plan` and return the matplotlib figure.
"""

from __future__ import annotations

import numpy as np

from rppm_opt.errors import PlanningError, require
from rppm_opt.planning.plan import Plan

__all__ = ["phase_plane_figure", "torque_figure"]


# ----------------------------------------------------------------------------- figures
def phase_plane_figure(plan: Plan):
    """``sdot`` against ``s`` with the limit curve of the torque limits (a path plan)."""
    plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

    if plan.kind != "path":
        raise PlanningError("the phase plane belongs to a path plan (plan_path)")
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(plan.s, plan.limit_sdot, color="0.6", lw=1, label="limit curve (torque limits)")
    if plan.ok:
        ax.plot(plan.s, plan.sdot, color="C0", lw=1.5, label=f"plan, {plan.duration:.3f} s")
    top = np.nanmax(plan.sdot) if plan.ok else np.nanmax(plan.limit_sdot)
    ax.set_ylim(0, 1.3 * top if np.isfinite(top) and top > 0 else 1.0)
    ax.set_xlabel("path parameter s")
    ax.set_ylabel("path speed ds/dt (1/s)")
    ax.set_title(f"{getattr(plan.path, 'name', 'path')}: time-optimal phase plane")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


def torque_figure(plan: Plan):
    """Joint torques (and voltages, with a range) against time, with their limits."""
    plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

    robot = plan.robot
    rows = 2 if plan.voltages is not None else 1
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.8 * rows), sharex=True, squeeze=False)
    ax = axes[0, 0]
    for j, q in enumerate(robot.actuated):
        ax.plot(plan.t, plan.torques[:, j], lw=1, label=q)
    ax.axhline(float(plan.limits.hi.max()), color="k", lw=0.8, ls="--")
    ax.axhline(float(plan.limits.lo.min()), color="k", lw=0.8, ls="--")
    ax.set_ylabel("torque (N m)")
    ax.legend(ncol=len(robot.actuated), fontsize=7, loc="upper right")
    ax.set_title(f"{plan.kind} plan: {plan.duration:.3f} s, limits dashed")
    if plan.voltages is not None:
        ax = axes[1, 0]
        for j, q in enumerate(robot.actuated):
            ax.plot(plan.t, plan.voltages[:, j], lw=1, label=q)
        if plan.voltage is not None:
            ax.axhline(plan.voltage.limit, color="k", lw=0.8, ls="--")
            ax.axhline(-plan.voltage.limit, color="k", lw=0.8, ls="--")
        ax.set_ylabel("motor law voltage (V)")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    return fig
