"""Independent checks of a design: LP re-evaluation and a derivative-free global search.

- :func:`lp_worst_force`: the worst-case in-plane force at one pose by linear programming
  (HiGHS through :func:`scipy.optimize.linprog`), from the numeric wrench matrix of an
  :class:`~rppm_opt.models.RPPM` built with the geometry (not the parametric model, not
  the facets): the per-direction capacity LPs ``max r_d`` s.t. ``A tau_d = r_d u_d``,
  ``|tau_d| <= tau_max`` along ``n`` equally spaced load angles ``u_d``, solved together as
  one LP with a common ``r`` (their minimum). Sampling the angles overestimates the true
  worst case by at most a factor ``1 / cos(pi / n)`` (the radius of a polygon's inscribed
  disc is reached at one angle; its neighbours on the grid are within ``pi / n``).
- :func:`reevaluate`: that LP at every pose of a finer region (the default region at ten
  times the poses), against the design's reported optimum.
- :func:`global_search`: CMA-ES (the ``cmaes`` package, the ``design`` extra) or SciPy's
  differential evolution on the closed-form worst case with the constraints as penalties,
  from several seeds: a derivative-free search for a better geometry than the gradient
  solution's (symmetric parametrisation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import sparse
from scipy.optimize import differential_evolution, linprog

from rppm_opt.design.optimize import (
    DesignResult,
    Parametrisation,
    evaluate_geometry,
)
from rppm_opt.design.region import as_region, task_region
from rppm_opt.errors import InvalidSettingError, SolverError, require
from rppm_opt.models import RPPM

__all__ = ["GlobalSearch", "Reevaluation", "global_search", "lp_worst_force", "reevaluate"]


def lp_worst_force(A: np.ndarray, tau_max: Any, n_dirs: int = 360, moment: float = 0.0) -> float:
    """Worst-case in-plane force at one pose by LP (see the module docstring), N.

    Args:
        A: ``(3, n)`` wrench matrix.
        tau_max: Symmetric torque limit(s), N m.
        n_dirs: Load angles sampled over the full turn.
        moment: The moment carried with the force (this sign only), N m.
    """
    A = np.asarray(A, dtype=float)
    m, n = A.shape
    lim = np.broadcast_to(np.asarray(tau_max, dtype=float), (n,))
    th = 2.0 * np.pi * np.arange(n_dirs) / n_dirs
    U = np.zeros((n_dirs, m))
    U[:, 0], U[:, 1] = np.cos(th), np.sin(th)
    # variables: tau_d (n each), then r; rows: A tau_d - r u_d = (0, 0, moment)
    blocks = sparse.kron(sparse.identity(n_dirs, format="csr"), sparse.csr_matrix(A), "csr")
    col = sparse.csr_matrix(-U.reshape(-1, 1))
    A_eq = sparse.hstack([blocks, col], format="csr")
    b_eq = np.tile(np.array([0.0, 0.0, moment])[:m], n_dirs)
    c = np.zeros(n * n_dirs + 1)
    c[-1] = -1.0
    hi = np.append(np.tile(lim, n_dirs), np.inf)
    bounds = np.stack([-hi, hi], axis=1)
    res = linprog(c, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status != 0:
        raise SolverError(f"HiGHS failed on the worst-case force LP: {res.message}")
    return float(res.x[-1])


@dataclass(frozen=True)
class Reevaluation:
    """A design re-evaluated by LP on a finer region.

    Attributes:
        poses: ``(M, 3)`` the fine region.
        lp: ``(M,)`` LP worst-case force at each.
        lp_worst: The smallest of them.
        reported: The design's optimum (over its own, coarser region).
        relative_gap: ``(reported - lp_worst) / reported``.
        direction_bound: ``1 - cos(pi / n_dirs)``, the LP's sampling error bound (relative).
        spacing_change: Largest relative change of the LP value between neighbouring fine
            poses: what one fine step can move the worst case (the grid's resolution).
    """

    poses: np.ndarray
    lp: np.ndarray
    lp_worst: float
    reported: float
    relative_gap: float
    direction_bound: float
    spacing_change: float


def reevaluate(
    result: DesignResult, poses: Any = None, factor: int = 10, n_dirs: int = 360
) -> Reevaluation:
    """LP worst-case force of ``result.geometry`` at every pose of a finer region.

    Args:
        result: A ``"worst_force"`` design (zero moment).
        poses: The fine region; by default the thesis task region with ``factor`` times the
            design's poses (only for a design over the default region).
        factor: See ``poses``.
        n_dirs: Load angles of each LP.
    """
    if result.objective_name != "worst_force" or result.settings.get("moment", 0.0) != 0.0:
        raise InvalidSettingError("reevaluate checks a worst_force design at zero moment")
    P = task_region(factor * len(result.region)) if poses is None else as_region(poses)
    robot = result.robot()
    tau = result.settings["tau_max"]
    lp = np.array([lp_worst_force(robot.wrench_matrix(p), tau, n_dirs) for p in P])
    w = float(np.min(lp))
    steps = np.abs(np.diff(lp)) / np.maximum(lp[1:], 1e-300)
    return Reevaluation(
        poses=P,
        lp=lp,
        lp_worst=w,
        reported=result.objective,
        relative_gap=(result.objective - w) / result.objective,
        direction_bound=1.0 - np.cos(np.pi / n_dirs),
        spacing_change=float(np.max(steps)) if len(steps) else 0.0,
    )


@dataclass(frozen=True)
class GlobalSearch:
    """Best values a derivative-free search found, one per seed.

    Attributes:
        values: Best penalised-free worst case of each seed (feasible points only).
        parameters: The parameters of each.
        evaluations: Function evaluations of each.
        method: ``"cmaes"`` or ``"differential_evolution"``.
    """

    values: np.ndarray
    parameters: np.ndarray
    evaluations: np.ndarray
    method: str

    @property
    def best(self) -> float:
        return float(np.max(self.values))


def global_search(
    robot: RPPM,
    region: Any = None,
    tau_max: Any = 4.2,
    bounds: Any = None,
    link_total: Any = "start",
    margin: float = 0.2,
    seeds: tuple[int, ...] = (0, 1, 2),
    method: str = "cmaes",
    budget: int = 1500,
) -> GlobalSearch:
    """Derivative-free search of the symmetric geometry's worst-case force (zero moment).

    The link budget removes ``l2`` (``l2 = L / 3 - l1``); a point outside the bounds, or
    with a branch below the sine margin at a region pose, is infeasible and scored by how
    far (never better than a feasible one). Each seed starts at a random point of the box.

    Raises:
        MissingExtraError: ``method="cmaes"`` without the ``cmaes`` package.
        InvalidSettingError: an unknown method.
    """
    P = as_region(region)
    par = Parametrisation.of("symmetric", robot.geometry, bounds)
    L = par.link_sum(par.start) if link_total == "start" else link_total
    free = L is None
    lo = par.lower if free else par.lower[:3]
    hi = par.upper if free else par.upper[:3]

    def full(z):
        return np.asarray(z, float) if free else np.append(z, L / 3.0 - z[2])

    def score(z):  # to minimise
        p = full(z)
        over = np.sum(np.maximum(par.lower - p, 0) + np.maximum(p - par.upper, 0))
        if over > 0:
            return 1e3 + 1e4 * over
        g = par.geometry(p)
        values = evaluate_geometry(robot, g, P, "worst_force", tau_max)
        sine = _branch_sine(robot, g, P)
        short = float(np.sum(np.maximum(margin - sine, 0.0)))
        if short > 0 or not np.all(np.isfinite(values)):
            return 1e3 + 1e3 * short
        return -float(np.min(values))

    vals, pars, evals = [], [], []
    if method == "cmaes":
        cmaes = require("cmaes", "design", "the CMA-ES global search")
        for seed in seeds:
            rng = np.random.default_rng(seed)
            opt = cmaes.CMA(
                mean=lo + rng.random(lo.size) * (hi - lo),
                sigma=0.3 * float(np.min(hi - lo)),
                bounds=np.stack([lo, hi], axis=1),
                seed=seed,
                population_size=12,
            )
            best, best_z, count = np.inf, None, 0
            while count < budget:
                sols = []
                for _ in range(opt.population_size):
                    z = opt.ask()
                    f = score(z)
                    count += 1
                    sols.append((z, f))
                    if f < best:
                        best, best_z = f, z
                opt.tell(sols)
                if opt.should_stop():
                    break
            vals.append(-best)
            pars.append(full(best_z))
            evals.append(count)
    elif method == "differential_evolution":
        for seed in seeds:
            res = differential_evolution(
                score, list(zip(lo, hi, strict=True)), seed=seed, maxiter=budget // 45,
                popsize=15, tol=1e-10, polish=False,
            )  # fmt: skip
            vals.append(-res.fun)
            pars.append(full(res.x))
            evals.append(res.nfev)
    else:
        raise InvalidSettingError(
            f"unknown search method {method!r}; use 'cmaes' or 'differential_evolution'"
        )
    return GlobalSearch(np.array(vals), np.array(pars), np.array(evals), method)


def _branch_sine(robot: RPPM, geometry, P: np.ndarray) -> np.ndarray:
    from rppm_opt.design.optimize import branch_sines

    return branch_sines(robot, geometry, P)
