"""Figures of force capability on the manipulator (thesis Figures 5.1-5.7).

- :func:`draw_manipulator`: bases, links, joints and platform at a pose.
- :func:`plot_force_polygons`: force polygons of several methods drawn around the platform
  centre (the loading point), over the manipulator, with the moment shading: at each force
  inside the exact polygon, the moment the layout can still add in both senses.
- :func:`plot_torques_vs_angle`: joint torques at capacity versus load angle, one panel a
  method, limits dashed.

matplotlib only, no display needed (the caller picks the backend; the CLI uses Agg).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from rppm_opt.errors import InvalidInputError, require
from rppm_opt.models import RPPM, Pose
from rppm_opt.problems.capability import force_polygon, wrench_zonotope
from rppm_opt.problems.limits import torque_limits
from rppm_opt.studies.chapter5 import method_capacity, torques_vs_angle

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

__all__ = [
    "METHOD_STYLE",
    "draw_manipulator",
    "moment_shading",
    "plot_force_polygons",
    "plot_torques_vs_angle",
]

#: Line colour and label of each method in every figure.
METHOD_STYLE = {
    "nonredundant": ("tab:gray", "non-redundant (s1 s2 s3)"),
    "pinv": ("tab:blue", "pseudo-inverse"),
    "pnorm_bfgs": ("tab:orange", "p-norm BFGS (thesis)"),
    "minmax": ("tab:red", "min-max (exact)"),
}


def draw_manipulator(ax: Axes, robot: RPPM, pose: Pose, colour: str = "0.25") -> None:
    """Draw the branches, joints and platform of ``robot`` at ``pose`` (metres)."""
    g = robot.geometry
    elbows, wrists = robot.elbows(pose), robot.wrists(pose)
    for k, j in enumerate(robot.branches):
        b = g.bases[j - 1]
        xs = [b[0], elbows[k, 0], wrists[k, 0]]
        ys = [b[1], elbows[k, 1], wrists[k, 1]]
        ax.plot(xs, ys, "-", color=colour, lw=2.5, solid_capstyle="round", zorder=3)
        ax.plot(*b, "s", color="k", ms=8, zorder=4)
        for name, p in ((f"s{j}", b), (f"e{j}", elbows[k])):
            filled = name in robot.actuated
            ax.plot(*p, "o", ms=7, zorder=5, mfc=colour if filled else "white", mec=colour)
            ax.annotate(name, p, textcoords="offset points", xytext=(5, 5), fontsize=8)
    if robot.mechanism != "5bar":
        tri = np.vstack([wrists, wrists[:1]])
        ax.fill(tri[:, 0], tri[:, 1], color="0.85", ec=colour, lw=1.5, zorder=3)
    ax.plot(pose.x, pose.y, "+", color="k", ms=10, zorder=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def moment_shading(A: np.ndarray, limits, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
    """Moment available in both senses at each force (fx, fy): NaN outside the polygon.

    For the zonotope ``N w <= h``, the largest ``mz`` at force ``f`` is
    ``min_{n_z > 0} (h - n_xy . f) / n_z`` and the most negative one likewise; the shading
    is the smaller magnitude of the two (closed form, no LP).
    """
    z = wrench_zonotope(A, limits)
    n, h = z.normals, z.offsets
    f = np.stack([fx.ravel(), fy.ravel()], axis=-1)
    slack = h[None, :] - f @ n[:, :2].T
    nz = n[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(nz > 1e-12, slack / nz, np.inf).min(axis=1)
        down = np.where(nz < -1e-12, slack / -nz, np.inf).min(axis=1)
    inside = np.all(slack >= -1e-12 * np.abs(h).max(), axis=1)
    out = np.where(inside, np.minimum(up, down), np.nan)
    return out.reshape(fx.shape)


def _method_polygon(A: np.ndarray, limits, method: str, angles: np.ndarray, **kw) -> np.ndarray:
    if method == "minmax":
        return np.asarray(force_polygon(A, limits))
    caps = np.array(
        [
            method_capacity(A, limits, (np.cos(a), np.sin(a), 0.0)[: A.shape[0]], method, **kw)
            for a in angles
        ]
    )
    return np.stack([caps * np.cos(angles), caps * np.sin(angles)], axis=-1)


def plot_force_polygons(
    robot: RPPM,
    pose: Pose,
    limits,
    methods: Sequence[str] = ("pinv", "pnorm_bfgs", "minmax"),
    nonredundant: RPPM | None = None,
    n_angles: int = 180,
    scale: float | None = None,
    title: str | None = None,
) -> Figure:
    """Force polygons (mz = 0) of each method drawn around the platform centre.

    Args:
        robot: the (redundant) layout whose polygons are drawn.
        pose: the pose; polygons are centred on its platform centre.
        limits: torque limits of ``robot``'s actuated joints.
        methods: any of ``"pinv"``, ``"pnorm_bfgs"``, ``"minmax"`` (exact polygon, with
            the moment shading) and ``"nonredundant"`` (requires ``nonredundant``).
        nonredundant: a square layout drawn for comparison (its exact polygon).
        n_angles: directions sampled for the methods without a closed-form polygon.
        scale: metres per newton on the drawing (chosen to fit when None).
        title: figure title.
    """
    a = robot.wrench_matrix(pose)
    angles = np.linspace(0.0, 2 * np.pi, n_angles, endpoint=False)
    polys: dict[str, np.ndarray] = {}
    for m in methods:
        if m == "nonredundant":
            if nonredundant is None:
                raise InvalidInputError(
                    f"method 'nonredundant' (in methods={tuple(methods)!r}) needs the "
                    "nonredundant layout: nonredundant=None"
                )
            an = nonredundant.wrench_matrix(pose)
            polys[m] = np.asarray(force_polygon(an, torque_limits(limits, an.shape[1])))
        else:
            polys[m] = _method_polygon(a, limits, m, angles)
    biggest = max(float(np.abs(p).max()) for p in polys.values())
    scale = scale if scale is not None else 0.22 / biggest
    fig, ax = plt.subplots(figsize=(8, 7), layout="constrained")
    draw_manipulator(ax, robot, pose)
    centre = np.array([pose.x, pose.y])
    if "minmax" in polys and a.shape[0] == 3:  # the 5-bar has no moment to shade
        poly = polys["minmax"]
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 160), np.linspace(lo[1], hi[1], 160))
        shade = moment_shading(a, limits, gx, gy)
        cs = ax.contourf(
            centre[0] + scale * gx,
            centre[1] + scale * gy,
            shade,
            levels=12,
            cmap="Greens",
            alpha=0.55,
            zorder=1,
        )
        fig.colorbar(cs, ax=ax, shrink=0.7, label="moment available in both senses (N m)")
    for m, poly in polys.items():
        colour, label = METHOD_STYLE[m]
        closed = np.vstack([poly, poly[:1]])
        ax.plot(
            centre[0] + scale * closed[:, 0],
            centre[1] + scale * closed[:, 1],
            "-",
            color=colour,
            lw=1.8,
            label=label,
            zorder=7,
        )
    bar = 10 ** np.floor(np.log10(biggest / 2))
    x0, y0 = ax.get_xlim()[0] + 0.02, ax.get_ylim()[0] + 0.02
    ax.plot([x0, x0 + scale * bar], [y0, y0], "k-", lw=3)
    ax.annotate(f"{bar:g} N", (x0, y0), textcoords="offset points", xytext=(0, 5), fontsize=9)
    fig.legend(loc="outside lower center", ncol=len(polys), fontsize=9)
    ax.set_title(title or f"Force capability at {pose_label(pose)} (mz = 0)")
    return fig


def pose_label(pose: Pose) -> str:
    return f"x = {pose.x:.3g} m, y = {pose.y:.3g} m, phi = {np.degrees(pose.phi):.3g} deg"


def plot_torques_vs_angle(
    panels: Sequence[tuple[str, np.ndarray, Sequence[str]]],
    limits,
    n_angles: int = 181,
    title: str | None = None,
) -> Figure:
    """Joint torques at each method's capacity versus load angle (mz = 0), a panel each.

    Args:
        panels: ``(method, A, joint names)`` per panel.
        limits: torque limits (a scalar or per joint of each panel's ``A``).
        n_angles: load angles over [0, 360) degrees.
    """
    angles = np.linspace(0.0, 2 * np.pi, n_angles)
    fig, axes = plt.subplots(
        len(panels),
        1,
        figsize=(8, 2.4 * len(panels)),
        sharex=True,
        layout="constrained",
        squeeze=False,
    )
    for ax, (method, a, names) in zip(axes[:, 0], panels, strict=True):
        lim = torque_limits(limits, a.shape[1])
        _, taus = torques_vs_angle(a, lim, method, angles)
        for k, name in enumerate(names):
            ax.plot(np.degrees(angles), taus[:, k], lw=1.4, label=name)
        for v in (lim.hi.max(), lim.lo.min()):
            ax.axhline(v, color="k", ls="--", lw=0.8)
        ax.set_ylabel("torque (N m)")
        ax.set_title(METHOD_STYLE[method][1], fontsize=10, loc="left")
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    axes[-1, 0].set_xlabel("load angle (deg from +x)")
    axes[-1, 0].set_xticks(np.arange(0, 361, 45))
    if title:
        fig.suptitle(title)
    return fig
