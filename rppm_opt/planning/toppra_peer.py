"""The time-optimal problem solved by toppra, an independent peer of :func:`plan_path`.

:func:`toppra_parametrisation` hands toppra (Pham and Pham, reachability analysis, IEEE
T-RO 2018) the same path, grid, task-space inverse dynamics and torque limits (the wrench
zonotope's facets as a second-order constraint) and returns its duration and speed profile,
so that the SOCP's optimum can be checked against a solver that shares none of its code.
toppra is a development dependency, imported only when the function is called.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rppm_opt.errors import RPPMError, require
from rppm_opt.planning.drive_limits import TAU_MAX, _dynamics, _plan_limits
from rppm_opt.planning.path import Path, _load, _path_grid
from rppm_opt.problems.capability import wrench_zonotope

__all__ = ["toppra_parametrisation"]


# ----------------------------------------------------------------------------- peer
def toppra_parametrisation(robot, path: Path, grid, limits: Any = TAU_MAX, *, load=None,
                           params=None, friction: bool = True,
                           sdot_start: float = 0.0, sdot_end: float = 0.0):  # fmt: skip
    """The same time-optimal problem solved by toppra (the peer reference; a dev dependency).

    toppra (Pham and Pham, "A new approach to time-optimal path parameterization based on
    reachability analysis", IEEE T-RO 34(3), 2018) gets the task-space inverse dynamics
    ``M(x) xdd + h(x, xd)`` as a ``SecondOrderConstraint`` with the wrench zonotope's facets
    as ``F(x) w <= g(x)`` (:func:`~rppm_opt.problems.wrench_zonotope`), the path as a
    geometric path of poses, the same grid and toppra's interpolation discretisation. Its
    path has one value per ``s``, so at a breakpoint both intervals see the right-hand
    values.

    Returns:
        ``(duration, sdot)`` on ``grid`` (``duration`` is ``inf`` when toppra fails).

    Raises:
        NotNumericError, ShapeError, PathError: ``grid`` is not two or more increasing
            values of ``s`` in ``[0, 1]``; a ``load`` that is not ``dof`` numbers.
    """
    toppra = require("toppra", "dev", "the toppra peer (toppra_parametrisation)")
    algo = require("toppra.algorithm", "dev", "the toppra peer (toppra_parametrisation)")
    constraint = require("toppra.constraint", "dev", "the toppra peer (toppra_parametrisation)")

    grid = _path_grid(grid)
    load = _load(load, robot.dof)
    dyn = _dynamics(robot, params)
    lim, _ = _plan_limits(robot, limits, dyn, friction)
    k = robot.dof
    n = len(robot.actuated)
    rows = n * (n - 1) if k == 3 else 2 * n
    f = dyn.functions.rigid_wrench
    w_load = np.zeros(k) if load is None else load

    class _Geometric(toppra.interpolator.AbstractGeometricPath):
        def __call__(self, ss, order=0):
            scalar = np.ndim(ss) == 0
            out = path(np.atleast_1d(ss))[order][:, :k]
            return out[0] if scalar else out

        @property
        def dof(self):
            return k

        @property
        def path_interval(self):
            return np.array([0.0, 1.0])

    def inv_dyn(q, qd, qdd):
        return np.asarray(f(q, qd, qdd)).ravel() + w_load

    def facets(q):
        F = np.zeros((rows, k))
        g = np.ones(rows)
        try:
            Z = wrench_zonotope(robot.wrench_matrix(q if k == 3 else np.append(q, 0.0)), lim)
        except RPPMError:  # toppra probes the shapes at a dummy pose
            return F, g
        F[: len(Z.normals)] = Z.normals
        g[: len(Z.normals)] = Z.offsets
        return F, g

    cons = constraint.SecondOrderConstraint(
        inv_dyn, lambda q: facets(q)[0], lambda q: facets(q)[1], dof=k,
        discretization_scheme=constraint.DiscretizationType.Interpolation,
    )  # fmt: skip
    inst = algo.TOPPRA([cons], _Geometric(), gridpoints=np.asarray(grid, float),
                       parametrizer="ParametrizeConstAccel")  # fmt: skip
    _sdd, sd, _, _ = inst.compute_parameterization(sdot_start, sdot_end, return_data=True)
    if sd is None:
        return np.inf, None
    s = np.asarray(grid, float)
    root = np.asarray(sd, float)
    dt = 2.0 * np.diff(s) / np.maximum(root[:-1] + root[1:], 1e-300)
    return float(np.sum(dt)), root
