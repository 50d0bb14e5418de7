"""Figures of a geometry design (:mod:`rppm_opt.design`).

- :func:`plot_design`: the start machine and the optimised one drawn at the region's first
  pose, the region's poses coloured by their capacity before and after on one scale, and
  the per-pose capacity along the region with the poses that set the optimum marked.
- :func:`plot_capacity_maps`: the worst-case force over the plane at one orientation,
  start and optimised geometry side by side, with the region on top.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rppm_opt.design import DesignResult, evaluate_geometry
from rppm_opt.errors import require
from rppm_opt.figures.capability import draw_manipulator
from rppm_opt.models import RPPM, Pose

if TYPE_CHECKING:
    from matplotlib.figure import Figure

plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

__all__ = ["plot_capacity_maps", "plot_design"]


def _machines(result: DesignResult) -> tuple[RPPM, RPPM]:
    start = RPPM(result.mechanism, actuated=result.actuated, modes=result.modes)
    if result.start_parameters != result.parameters:
        from rppm_opt.design import Parametrisation

        par = Parametrisation.of(result.settings["parametrisation"], start.geometry)
        start = RPPM(
            result.mechanism,
            actuated=result.actuated,
            modes=result.modes,
            geometry=par.geometry(list(result.start_parameters.values())),
        )
    return start, result.robot()


def plot_design(result: DesignResult, title: str | None = None) -> Figure:
    """The two machines over the region, coloured by capacity, and the capacity along it."""
    start, best = _machines(result)
    P = result.region
    vals = [result.values_before, result.values]
    lo = float(np.nanmin(np.concatenate(vals)))
    hi = float(np.nanmax(np.concatenate(vals)))
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2), gridspec_kw={"width_ratios": [1, 1, 1.3]})
    names = ("start geometry", "optimised geometry")
    for ax, robot, v, name in zip(axes[:2], (start, best), vals, names, strict=True):
        pose = Pose(*P[0])
        draw_manipulator(ax, robot, pose)
        sc = ax.scatter(P[:, 0], P[:, 1], c=v, s=14, cmap="viridis", vmin=lo, vmax=hi, zorder=5)
        worst = int(np.nanargmax(v) if result.objective_name == "min_torque" else np.nanargmin(v))
        ax.plot(*P[worst, :2], "rx", ms=10, mew=2, zorder=6, label="worst pose")
        ax.set_aspect("equal")
        w = np.nanmax(v) if result.objective_name == "min_torque" else np.nanmin(v)
        ax.set_title(f"{name}: {w:.2f} {result.units}")
        ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(sc, ax=axes[:2], shrink=0.8, label=f"{result.objective_name} ({result.units})")
    ax = axes[2]
    idx = np.arange(len(P))
    ax.plot(idx, result.values_before, "-", color="0.5", label="start")
    ax.plot(idx, result.values, "-", color="tab:red", label="optimised")
    if result.active_poses:
        ap = np.array(result.active_poses)
        ax.plot(ap, result.values[ap], "ko", ms=6, label="sets the optimum")
    ax.set_xlabel("region pose (along the task paths)")
    ax.set_ylabel(f"{result.objective_name} ({result.units})")
    ax.legend()
    fig.suptitle(title or f"{' '.join(result.actuated)}: {result.objective_name} "
                 f"{result.before:.2f} -> {result.objective:.2f} {result.units} "
                 f"({100 * result.gain:+.1f} %)")  # fmt: skip
    return fig


def plot_capacity_maps(
    result: DesignResult, phi: float | None = None, resolution: float = 0.01
) -> Figure:
    """Worst-case force (N, zero moment) over the plane at ``phi`` (the region's first by
    default), start and optimised geometry, one colour scale, the region on top."""
    start, best = _machines(result)
    phi = float(result.region[0, 2]) if phi is None else float(phi)
    tau = result.settings.get("tau_max", 4.2)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    maps = []
    for robot in (start, best):
        g = robot.geometry
        reach = float(np.max(g.links.sum(axis=1)))
        lo, hi = g.bases.min(axis=0) - reach, g.bases.max(axis=0) + reach
        xs = np.arange(lo[0], hi[0], resolution)
        ys = np.arange(lo[1], hi[1], resolution)
        X, Y = np.meshgrid(xs, ys)
        poses = np.stack([X.ravel(), Y.ravel(), np.full(X.size, phi)], axis=1)
        v = evaluate_geometry(robot, g, poses, "worst_force", tau).reshape(X.shape)
        maps.append((X, Y, v))
    vmax = max(float(np.nanmax(m[2])) for m in maps)
    names = ("start", "optimised")
    for ax, robot, (X, Y, v), name in zip(axes, (start, best), maps, names, strict=True):
        im = ax.pcolormesh(X, Y, v, cmap="viridis", vmin=0.0, vmax=vmax, shading="auto")
        ax.plot(result.region[:, 0], result.region[:, 1], "w.", ms=3)
        for b in robot.geometry.bases:
            ax.plot(*b, "k^", ms=9)
        ax.set_aspect("equal")
        ax.set_title(f"{name} geometry, phi = {phi:.3f} rad")
    fig.colorbar(im, ax=axes, shrink=0.8, label="worst-case in-plane force (N)")
    return fig
