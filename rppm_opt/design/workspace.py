"""The wrench-feasible workspace: where a machine holds a required wrench set.

A pose belongs to it when every branch reaches and every in-plane force of ``F`` N together
with a moment of either sign up to ``M`` N m is inside the reachable wrench set
(``F ||c_xy|| + M |c_z| <= tau h(c)`` for every facet, :mod:`rppm_opt.design.facets`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rppm_opt.design.optimize import evaluate_geometry
from rppm_opt.errors import InvalidSettingError
from rppm_opt.models import RPPM, Geometry

__all__ = ["FeasibleWorkspace", "feasible_workspace"]


@dataclass(frozen=True)
class FeasibleWorkspace:
    """The wrench-feasible workspace on a grid.

    Attributes:
        x, y, phi: The grid axes (m, m, rad).
        feasible: ``(phi, y, x)`` the load is held there.
        reachable: ``(phi, y, x)`` every branch reaches.
        torque_needed: ``(phi, y, x)`` the smallest torque limit holding the load (N m, NaN
            out of reach).
        area: ``(phi,)`` feasible area, m^2.
        cell: The area of one grid cell, m^2.
    """

    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    feasible: np.ndarray
    reachable: np.ndarray
    torque_needed: np.ndarray
    area: np.ndarray
    cell: float


def feasible_workspace(
    robot: RPPM,
    geometry: Geometry | None = None,
    load: tuple[float, float] = (20.0, 0.5),
    tau_max: float = 4.2,
    x: Any = None,
    y: Any = None,
    phi: Any = 0.2,
    resolution: float = 0.005,
) -> FeasibleWorkspace:
    """Where ``robot``'s layout with ``geometry`` holds ``load`` within ``tau_max``.

    Args:
        load: ``(F, M)``: every in-plane force of ``F`` N with ``|mz| <= M`` N m.
        tau_max: Torque limit of every actuated joint, N m.
        x, y: Grid axes (m); by default every base's reach disc at ``resolution``.
        phi: Platform orientation(s), rad.
    """
    g = robot.geometry if geometry is None else geometry
    if not (np.isfinite(tau_max) and tau_max > 0):
        raise InvalidSettingError(f"tau_max must be a positive torque, got {tau_max!r}")
    if x is None or y is None:
        reach = float(np.max(g.links.sum(axis=1)))
        lo, hi = g.bases.min(axis=0) - reach, g.bases.max(axis=0) + reach
        x = np.arange(lo[0], hi[0] + resolution / 2, resolution) if x is None else x
        y = np.arange(lo[1], hi[1] + resolution / 2, resolution) if y is None else y
    xs, ys, ps = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (x, y, phi))
    PP, YY, XX = np.meshgrid(ps, ys, xs, indexing="ij")
    poses = np.stack([XX.ravel(), YY.ravel(), PP.ravel()], axis=1)
    need = evaluate_geometry(robot, g, poses, "min_torque", tau_max=1.0, load=load)
    need = need.reshape(PP.shape)
    reachable = np.isfinite(need)
    feasible = reachable & (need <= tau_max)
    dx = float(np.mean(np.diff(xs))) if len(xs) > 1 else resolution
    dy = float(np.mean(np.diff(ys))) if len(ys) > 1 else resolution
    cell = dx * dy
    return FeasibleWorkspace(
        xs, ys, ps, feasible, reachable, need, feasible.sum(axis=(1, 2)) * cell, cell
    )
