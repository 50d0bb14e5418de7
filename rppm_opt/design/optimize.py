"""Geometry optimisation for exact force capability: an epigraph NLP through the model.

The worst case of a capacity over a task region is a minimum over poses and facets of
smooth functions of the geometry (:mod:`rppm_opt.design.facets`), so maximising it is the
epigraph problem, over the geometry parameters ``p`` and the bound ``t``::

    maximise  t
    s.t.      tau h_k(x, p) - t ||c_k,xy(x, p)|| - M |c_k,z(x, p)| >= 0   every pair k, pose x
              cos t2_j(x, p)^2 <= 1 - margin^2                           every branch j, pose x
              sum of link lengths = L                                    (optional)
              p_lo <= p <= p_hi

(the worst-case in-plane force at a moment of either sign up to ``M``; ``"worst_moment"``
and ``"min_torque"`` move ``t`` to the moment or the torque scale, see :data:`OBJECTIVES`).
The reach constraint with ``margin > 0`` keeps every branch off its stretched and folded
postures, where the IDS's derivatives end, and ``|c_z|`` is split into the two smooth
constraints ``+c_z`` and ``-c_z``.

The absolute values in ``h_k = sum_l r_l |c_k . a_l|`` are handled by fixing their signs:
each ``|c_k . a_l|`` is replaced by ``sigma_kl (c_k . a_l)`` with ``sigma`` the signs at the
start geometry. Since ``sigma x <= |x|`` for any sign, the fixed-sign constraint is never
looser than the true one: every value the NLP reports is a capacity the geometry really has.
After each solve the signs are re-read at the solution and, where one changed, the problem is
solved again from there with the new signs (``max_rounds`` times at most); the reported
optimum is the closed-form value at the final geometry with the true absolute values.

The solver (IPOPT through CasADi, exact first and second derivatives) is built once per
layout, number of poses, parametrisation and objective, and cached: poses, signs, limits,
load, margin and link budget are its parameters.
"""

from __future__ import annotations

import functools
import itertools
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from rppm_opt.design.facets import FacetEvaluator, FacetValues, facet_function, pairs
from rppm_opt.design.region import as_region
from rppm_opt.errors import InvalidSettingError, LayoutError
from rppm_opt.models import RPPM, Geometry
from rppm_opt.models.parametric import (
    THESIS_CENTRE,
    geometry_from_vector,
    geometry_vector,
    symmetric_parameters,
    symmetric_vector,
)

__all__ = [
    "OBJECTIVES",
    "PARAMETRISATIONS",
    "STATUSES",
    "ActiveFacet",
    "DesignResult",
    "Parametrisation",
    "branch_sines",
    "evaluate_geometry",
    "optimize_geometry",
]

#: What :func:`optimize_geometry` optimises (all worst cases over the region, closed form):
#: ``"worst_force"`` the largest force reachable in every in-plane direction (N) with a
#: moment of either sign up to ``moment``; ``"worst_moment"`` the largest moment of both
#: signs (N m) with any in-plane force up to ``force``; ``"min_torque"`` the smallest torque
#: limit (N m, the motor size) that holds the load ``load = (F, M)``: every in-plane force
#: ``F`` with a moment of either sign up to ``M``.
OBJECTIVES = ("worst_force", "worst_moment", "min_torque")
#: ``"symmetric"``: base radius, platform radius, l1, l2 (4 numbers); ``"full"``: every link
#: length, base position and wrist offset (18).
PARAMETRISATIONS = ("symmetric", "full")
#: Result statuses: ``"optimal"``; ``"unreachable"`` (a region pose no geometry in the
#: bounds reaches with the margin; the message names it); ``"start_out_of_bounds"`` (the
#: start geometry violates a bound; names the parameter); ``"singular"`` (the capacity is
#: zero at some region pose for every geometry found: the region crosses a singularity;
#: names the poses); ``"signs_not_settled"`` (the facet signs still changed after
#: ``max_rounds`` solves; the value is still a true capacity); ``"solver_failed"``.
STATUSES = (
    "optimal",
    "unreachable",
    "start_out_of_bounds",
    "singular",
    "signs_not_settled",
    "solver_failed",
)
_UNITS = {"worst_force": "N", "worst_moment": "N m", "min_torque": "N m"}
_SYMMETRIC_NAMES = ("base_radius", "platform_radius", "l1", "l2")
_FULL_NAMES = tuple(
    [f"l{k}_{j}" for j in (1, 2, 3) for k in (1, 2)]
    + [f"b{a}_{j}" for j in (1, 2, 3) for a in "xy"]
    + [f"w{a}_{j}" for j in (1, 2, 3) for a in "xy"]
)


# ---------------------------------------------------------------------- parametrisation
@dataclass(frozen=True)
class Parametrisation:
    """How the design parameters ``p`` map to the geometry vector, with their bounds.

    Attributes:
        kind: ``"symmetric"`` or ``"full"``.
        names: Parameter names.
        start, lower, upper: Start values and bounds (m).
        centre: The base centre of the symmetric machine (m).
    """

    kind: str
    names: tuple[str, ...]
    start: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    centre: tuple[float, float] = THESIS_CENTRE

    def vector(self, p):
        """The geometry vector (numbers or symbols) of parameters ``p``."""
        if self.kind == "symmetric":
            return symmetric_vector(p, self.centre)
        return p

    def geometry(self, p) -> Geometry:
        return geometry_from_vector(self.vector(np.asarray(p, dtype=float)))

    def link_sum(self, p):
        """Total link length of the machine (all six links)."""
        if self.kind == "symmetric":
            return 3 * (p[2] + p[3])
        return sum(p[k] for k in range(6))

    @classmethod
    def of(cls, kind: str, geometry: Geometry, bounds: Any = None) -> Parametrisation:
        """The parametrisation ``kind`` started at ``geometry``, with ``bounds``.

        ``bounds``: None (each length within [0.5, 1.5] of its start; the full machine's
        bases within 0.1 m and wrist offsets within 0.05 m of theirs), a ``(lower, upper)``
        pair of arrays, or ``{name: (lo, hi)}`` overriding the defaults.

        Raises:
            InvalidSettingError: an unknown kind or parameter name, misshapen bounds.
            GeometryError: ``"symmetric"`` from a geometry that is not symmetric.
        """
        if kind == "symmetric":
            names = _SYMMETRIC_NAMES
            start = np.array(symmetric_parameters(geometry))
            lower, upper = 0.5 * start, 1.5 * start
        elif kind == "full":
            names = _FULL_NAMES
            start = geometry_vector(geometry)
            delta = np.concatenate([0.5 * start[:6], np.full(6, 0.1), np.full(6, 0.05)])
            lower, upper = start - delta, start + delta
        else:
            raise InvalidSettingError(
                f"unknown parametrisation {kind!r}; choose one of {PARAMETRISATIONS}"
            )
        if isinstance(bounds, dict):
            for name, (lo, hi) in bounds.items():
                if name not in names:
                    raise InvalidSettingError(
                        f"unknown design parameter {name!r}; the {kind} ones are {names}"
                    )
                k = names.index(name)
                lower[k], upper[k] = float(lo), float(hi)
        elif bounds is not None:
            try:
                lo, hi = (np.asarray(b, dtype=float).ravel() for b in bounds)
            except (TypeError, ValueError):
                raise InvalidSettingError(
                    f"bounds are (lower, upper) arrays or {{name: (lo, hi)}}; got {bounds!r}"
                ) from None
            if lo.shape != start.shape or hi.shape != start.shape:
                raise InvalidSettingError(
                    f"bounds of the {kind} parametrisation have {len(names)} entries each; "
                    f"got {lo.size} and {hi.size}"
                )
            lower, upper = lo.copy(), hi.copy()
        bad = [names[k] for k in range(len(names)) if not lower[k] <= upper[k]]
        if bad:
            raise InvalidSettingError(f"lower bound above upper bound for {', '.join(bad)}")
        return cls(kind, names, start, lower, upper)

    def outside(self, p: np.ndarray) -> list[str]:
        """Descriptions of the bounds ``p`` violates."""
        out = []
        for k, name in enumerate(self.names):
            if not self.lower[k] - 1e-12 <= p[k] <= self.upper[k] + 1e-12:
                out.append(
                    f"{name} = {p[k]:.6g} m outside [{self.lower[k]:.6g}, {self.upper[k]:.6g}]"
                )
        return out


# ---------------------------------------------------------------------- result
@dataclass(frozen=True)
class ActiveFacet:
    """A facet constraint that holds with equality at the optimum.

    Attributes:
        pose_index: Index into the region.
        pose: ``(x, y, phi)``.
        pair: The two actuated joints whose columns span the facet.
        joints_at_limit: The other actuated joints, each at a torque limit on it.
    """

    pose_index: int
    pose: tuple[float, float, float]
    pair: tuple[str, str]
    joints_at_limit: tuple[str, ...]


@dataclass(frozen=True)
class DesignResult:
    """What :func:`optimize_geometry` found.

    Attributes:
        geometry: The optimised :class:`Geometry` (``RPPM(..., geometry=result.geometry)``).
        objective: Its worst case over the region (closed form), in ``units``.
        before: The start geometry's worst case over the region (NaN when it misses a pose).
        region: ``(N, 3)`` the poses optimised over.
        status: One of :data:`STATUSES`; ``message`` says where when it is not optimal.
        message: What went wrong and where (empty when optimal).
        objective_name, units: Which objective, and its unit.
        actuated, modes, mechanism: The layout.
        parameters, start_parameters: ``{name: value}`` of the design parameters.
        values, values_before: ``(N,)`` the per-pose capacity (or needed torque).
        active: The facets active at the optimum (within ``1e-6`` of the objective).
        active_poses: Indices of the poses that set the optimum.
        solve_time: Seconds in IPOPT (all sign rounds), build excluded.
        build_time: Seconds to build the solver (0 when cached).
        sign_rounds: Number of solves, all starts.
        iterations: IPOPT iterations, all rounds.
        settings: The limits, load, margin and link budget used.
        start_values: The best admissible value reached from each start (NaN: none).
    """

    geometry: Geometry
    objective: float
    before: float
    region: np.ndarray
    status: str
    message: str
    objective_name: str
    units: str
    mechanism: str
    actuated: tuple[str, ...]
    modes: tuple[int, ...]
    parameters: dict[str, float]
    start_parameters: dict[str, float]
    values: np.ndarray
    values_before: np.ndarray
    active: tuple[ActiveFacet, ...]
    active_poses: tuple[int, ...]
    solve_time: float
    build_time: float
    sign_rounds: int
    iterations: int
    settings: dict[str, Any] = field(default_factory=dict)
    start_values: tuple[float, ...] = ()

    @property
    def ok(self) -> bool:
        return self.status == "optimal"

    @property
    def gain(self) -> float:
        """Relative improvement over the start (positive is better, for every objective)."""
        if self.objective_name == "min_torque":
            return float(self.before / self.objective - 1.0)
        return float(self.objective / self.before - 1.0)

    def robot(self) -> RPPM:
        """The optimised machine."""
        return RPPM(
            self.mechanism, actuated=self.actuated, modes=self.modes, geometry=self.geometry
        )

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures."""
        return {
            "status": self.status,
            "message": self.message,
            "objective": self.objective_name,
            "units": self.units,
            "before": self.before,
            "after": self.objective,
            "gain_percent": 100.0 * self.gain,
            "parameters": self.parameters,
            "start_parameters": self.start_parameters,
            "actuated": list(self.actuated),
            "modes": list(self.modes),
            "poses": len(self.region),
            "active_poses": list(self.active_poses),
            "active_facets": [
                {"pose": list(a.pose), "pair": list(a.pair), "at_limit": list(a.joints_at_limit)}
                for a in self.active
            ],
            "solve_time_s": self.solve_time,
            "build_time_s": self.build_time,
            "sign_rounds": self.sign_rounds,
            "iterations": self.iterations,
            "settings": self.settings,
            "geometry": {
                "links": self.geometry.links.tolist(),
                "bases": self.geometry.bases.tolist(),
                "wrist_offsets": self.geometry.wrist_offsets.tolist(),
            },
        }


# ---------------------------------------------------------------------- evaluation
@functools.lru_cache(maxsize=64)
def _evaluator(layout, relative: tuple[float, ...]) -> FacetEvaluator:
    return FacetEvaluator(layout, np.array(relative))


def _limits(tau_max: Any, n: int) -> tuple[float, np.ndarray]:
    try:
        lim = np.broadcast_to(np.asarray(tau_max, dtype=float), (n,)).copy()
    except (TypeError, ValueError):
        raise InvalidSettingError(
            f"tau_max is one torque limit or one per actuated joint ({n}), got {tau_max!r}"
        ) from None
    if not np.all(np.isfinite(lim)) or np.any(lim <= 0):
        raise InvalidSettingError(f"torque limits must be positive and finite, got {tau_max!r}")
    scale = float(lim.max())
    return scale, lim / scale


def _per_pose(fv: FacetValues, objective: str, tau: float, force: float, moment: float):
    if objective == "worst_force":
        return fv.worst_force(tau, moment)
    if objective == "worst_moment":
        return fv.worst_moment(tau, force)
    return fv.torque_needed(force, moment) * tau  # tau: scale of the relative limits


def evaluate_geometry(
    robot: RPPM,
    geometry: Geometry | None = None,
    region: Any = None,
    objective: str = "worst_force",
    tau_max: Any = 4.2,
    moment: float = 0.0,
    force: float = 0.0,
    load: tuple[float, float] = (20.0, 0.5),
) -> np.ndarray:
    """Per-pose value of ``objective`` for ``robot``'s layout with ``geometry`` (closed form).

    NaN where a branch does not reach. The worst case over the region is the ``nanmin``
    (``"min_torque"``: ``nanmax``). Arguments as :func:`optimize_geometry`.
    """
    _check_objective(objective)
    geometry = robot.geometry if geometry is None else geometry
    scale, rel = _limits(tau_max, len(robot.actuated))
    ev = _evaluator(robot.layout, tuple(rel))
    fv = ev(as_region(region), geometry_vector(geometry))
    if objective == "min_torque":
        return fv.torque_needed(*map(float, load))
    return _per_pose(fv, objective, scale, float(force), float(moment))


def branch_sines(robot: RPPM, geometry: Geometry, region: Any = None) -> np.ndarray:
    """``(N,)`` smallest ``|sin t2|`` over the branches at each region pose (0: out of reach)."""
    ev = _evaluator(robot.layout, tuple(np.ones(len(robot.actuated))))
    return ev(as_region(region), geometry_vector(geometry)).branch_sine


def _check_objective(objective: str) -> None:
    if objective not in OBJECTIVES:
        raise InvalidSettingError(f"unknown objective {objective!r}; choose one of {OBJECTIVES}")


# ---------------------------------------------------------------------- the NLP
@dataclass(frozen=True)
class _Solver:
    solver: Any
    n_x: int
    n_facet: int  # facet constraints per side
    two_sided: bool
    n_reach: int
    link_eq: bool


@functools.lru_cache(maxsize=32)
def _build(layout, n_poses: int, kind: str, objective: str, two_sided: bool, link_eq: bool,
           centre: tuple[float, float], options: tuple) -> _Solver:  # fmt: skip
    fn = facet_function(layout)
    P, n = fn.size_in(2)
    nb = len(layout.branches)
    n_p = 4 if kind == "symmetric" else 18
    par = Parametrisation(kind, (), np.zeros(n_p), np.zeros(n_p), np.zeros(n_p), centre)
    x = ca.MX.sym("x", n_p + 1)
    p_geo, t = x[:n_p], x[n_p]
    poses = ca.MX.sym("poses", 3, n_poses)
    sigma = ca.MX.sym("sigma", P, n * n_poses)
    rel = ca.MX.sym("rel", n)
    fixed = ca.MX.sym("fixed", 2)  # (tau, M) | (tau, F) | (F, M)
    margin = ca.MX.sym("margin")
    link_total = ca.MX.sym("link_total")
    t_scale = ca.MX.sym("t_scale")
    c_scale = ca.MX.sym("c_scale", P, n_poses)  # per facet: a constant positive scale
    g = par.vector(p_geo)
    cxy, cz, h, _, cos2 = fn.map(n_poses)(poses, g, sigma, rel)
    if objective == "worst_force":
        s, a, b = fixed[0], t, fixed[1]
    elif objective == "worst_moment":
        s, a, b = fixed[0], fixed[1], t
    else:
        s, a, b = t, fixed[0], fixed[1]
    cons = [ca.vec((s * h - a * cxy - b * cz) / (t_scale * c_scale))]
    if two_sided:
        cons.append(ca.vec((s * h - a * cxy + b * cz) / (t_scale * c_scale)))
    cons.append(ca.vec(1.0 - margin**2 - cos2**2))
    if link_eq:
        cons.append(par.link_sum(p_geo) - link_total)
    f = (t if objective == "min_torque" else -t) / t_scale
    p_all = ca.vertcat(
        ca.vec(poses), ca.vec(sigma), rel, fixed, margin, link_total, t_scale, ca.vec(c_scale)
    )
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", **dict(options)}
    solver = ca.nlpsol(
        "design", "ipopt", {"x": x, "p": p_all, "f": f, "g": ca.vertcat(*cons)}, opts
    )
    return _Solver(solver, n_p + 1, P * n_poses, two_sided, nb * n_poses, link_eq)


_IPOPT_DEFAULTS = (("ipopt.tol", 1e-9), ("ipopt.max_iter", 500), ("ipopt.mu_strategy", "adaptive"))


def optimize_geometry(
    robot: RPPM,
    region: Any = None,
    objective: str = "worst_force",
    tau_max: Any = 4.2,
    moment: float = 0.0,
    force: float = 0.0,
    load: tuple[float, float] = (20.0, 0.5),
    parametrisation: str = "symmetric",
    bounds: Any = None,
    link_total: Any = "start",
    margin: float = 0.2,
    start: Geometry | None = None,
    starts: int = 3,
    max_rounds: int = 10,
    working_poses: int | None = 48,
    ipopt_options: dict | None = None,
) -> DesignResult:
    """Optimise the geometry of ``robot``'s layout for a worst-case capability over a region.

    Args:
        robot: The layout (mechanism, actuated joints, working modes); its geometry is the
            start unless ``start`` is given.
        region: ``(N, 3)`` poses; None for the thesis's task region
            (:func:`~rppm_opt.design.region.task_region`, 200 poses).
        objective: One of :data:`OBJECTIVES`.
        tau_max: Torque limit, one or one per actuated joint (N m); ``"min_torque"``
            scales these.
        moment: ``"worst_force"``: the moment (either sign, N m) carried with the force.
        force: ``"worst_moment"``: the in-plane force (any direction, N) carried with it.
        load: ``"min_torque"``: ``(F, M)``, every in-plane force of ``F`` N with a moment
            of either sign up to ``M`` N m (the thesis's demonstration load by default).
        parametrisation: One of :data:`PARAMETRISATIONS`.
        bounds: See :meth:`Parametrisation.of`.
        link_total: Total length of the six links: ``"start"`` (the start's), a number (m),
            or None (free within the bounds).
        margin: Smallest ``|sin t2|`` of every branch at every region pose.
        start: Start geometry (default ``robot.geometry``).
        starts: Local solves: from ``start``, then from the best admissible points of a
            seeded 64-point Sobol sample of the bounds (closed-form values); the best
            admissible geometry is returned.
        max_rounds: Most solves per start (each re-reads the facet signs and the working poses).
        working_poses: Poses in each NLP: the worst by value and by branch sine at the
            round's start geometry; after each solve every region pose is checked in closed
            form and the solve repeated when a pose outside the set is worse or a facet
            sign changed. None: every pose, every time.
        ipopt_options: Extra IPOPT options (``{"ipopt.tol": ...}``).

    Returns:
        A :class:`DesignResult`; its ``status`` names what went wrong and where.

    Raises:
        InvalidSettingError: unknown objective or parametrisation, bad bounds, margin,
            limits, link total or rounds.
        LayoutError: a 5-bar.
        GeometryError: a symmetric parametrisation of a non-symmetric start.
    """
    _check_objective(objective)
    if robot.mechanism == "5bar":
        raise LayoutError("geometry design needs a platform (a 6-bar or an 8-bar)")
    if not (isinstance(margin, int | float) and 0.0 <= margin < 1.0):
        raise InvalidSettingError(f"margin is a |sin t2| in [0, 1), got {margin!r}")
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise InvalidSettingError(f"starts must be a positive integer, got {starts!r}")
    if isinstance(max_rounds, bool) or not isinstance(max_rounds, int) or max_rounds < 1:
        raise InvalidSettingError(f"max_rounds must be a positive integer, got {max_rounds!r}")
    P = as_region(region)
    N = len(P)
    geo0 = robot.geometry if start is None else start
    par = Parametrisation.of(parametrisation, geo0, bounds)
    n = len(robot.actuated)
    tau, rel = _limits(tau_max, n)
    F, M = (float(v) for v in load) if objective == "min_torque" else (float(force), float(moment))
    if objective == "min_torque" and (F < 0 or M < 0 or F + M == 0):
        raise InvalidSettingError(f"load (F, M) must be non-negative and not zero, got {load!r}")
    if link_total == "start":
        L = float(par.link_sum(par.start))
    elif link_total is None:
        L = float("nan")
    else:
        try:
            L = float(link_total)
        except (TypeError, ValueError):
            L = float("nan")
        if not np.isfinite(L) or L <= 0:
            raise InvalidSettingError(
                f"link_total is 'start', None or a positive length, got {link_total!r}"
            )
    settings = {
        "tau_max": np.broadcast_to(np.asarray(tau_max, float), (n,)).tolist(),
        "margin": float(margin),
        "link_total": None if np.isnan(L) else L,
        "parametrisation": par.kind,
        "bounds": {
            k: [float(a), float(b)] for k, a, b in zip(par.names, par.lower, par.upper, strict=True)
        },
    }
    if objective == "worst_force":
        settings["moment"] = M
    elif objective == "worst_moment":
        settings["force"] = F
    else:
        settings["load"] = [F, M]
    ev = _evaluator(robot.layout, tuple(rel))
    better = min if objective == "min_torque" else max
    worst = np.nanmax if objective == "min_torque" else np.nanmin

    def values(p) -> tuple[np.ndarray, FacetValues]:
        fv = ev(P, geometry_vector(par.geometry(p)))
        if objective == "min_torque":
            return fv.torque_needed(F, M) * 1.0, fv
        return _per_pose(fv, objective, tau, F, M), fv

    def result(p, status, message, v, rounds=0, iters=0, t_solve=0.0, t_build=0.0, fv=None,
               start_values=()):  # fmt: skip
        geometry = par.geometry(p) if status != "start_out_of_bounds" else geo0
        val = float(worst(v)) if np.any(np.isfinite(v)) else float("nan")
        if not np.all(np.isfinite(v)):
            val = float("nan")
        act, act_poses = (
            _active(robot, P, fv, objective, v, val, tau, F, M, rel) if fv else ((), ())
        )
        return DesignResult(
            geometry=geometry, objective=val, before=before, region=P, status=status,
            message=message, objective_name=objective, units=_UNITS[objective],
            mechanism=robot.mechanism, actuated=robot.actuated, modes=robot.modes,
            parameters=dict(zip(par.names, map(float, p), strict=True)),
            start_parameters=dict(zip(par.names, map(float, par.start), strict=True)),
            values=v, values_before=v0, active=act, active_poses=act_poses,
            solve_time=t_solve, build_time=t_build, sign_rounds=rounds, iterations=iters,
            settings=settings, start_values=tuple(float(x) for x in start_values),
        )  # fmt: skip

    v0, fv0 = values(par.start)
    before = float(worst(v0)) if np.all(np.isfinite(v0)) else float("nan")
    outside = par.outside(par.start)
    if outside:
        return result(
            par.start, "start_out_of_bounds",
            "the start geometry is outside the bounds: " + "; ".join(outside), v0,
        )  # fmt: skip

    two_sided = objective == "worst_moment" or M != 0.0
    K = N if working_poses is None else min(N, int(working_poses))
    t0 = time.perf_counter()
    opts = dict(_IPOPT_DEFAULTS)
    opts.update(ipopt_options or {})
    built = _build.cache_info().currsize
    S = _build(robot.layout, K, par.kind, objective, two_sided, not np.isnan(L), par.centre,
               tuple(sorted(opts.items())))  # fmt: skip
    t_build = time.perf_counter() - t0 if _build.cache_info().currsize > built else 0.0

    fixed = {"worst_force": (tau, M), "worst_moment": (tau, F), "min_torque": (F, M)}[objective]
    finite0 = np.isfinite(v0)
    t_scale = float(np.nanmedian(v0)) if finite0.any() and np.nanmedian(v0) > 0 else 1.0
    lbg, ubg = _constraint_bounds(S)
    lbx = np.concatenate([par.lower, [0.0]])
    ubx = np.concatenate([par.upper, [np.inf]])
    t_solve, iters, rounds_total = 0.0, 0, 0
    best_p, best_v, best_fv = par.start, v0, fv0
    best_ok = bool(np.all(np.isfinite(v0)) and np.all(fv0.branch_sine >= margin - 1e-6))
    outcomes: list[tuple[str, str]] = []
    start_values: list[float] = []

    def start_score(p):  # smaller is better; NaN: inadmissible
        v, fv = values(p)
        if not (np.all(np.isfinite(v)) and np.all(fv.branch_sine >= margin)):
            return float("nan")
        return float(worst(v)) if objective == "min_torque" else -float(worst(v))

    for n_start, p_start in enumerate(_start_points(par, starts, start_score, L)):
        v, fv = (v0, fv0) if n_start == 0 else values(p_start)
        x = np.concatenate([p_start, [_t_start(objective, v, t_scale)]])
        status, message, found = "optimal", "", float("nan")
        W = _working_set(objective, v, fv.branch_sine, K, ())
        sigma = fv.signs()[W]
        for rounds in range(1, max_rounds + 1):
            pvec = np.concatenate([
                P[W].T.ravel(order="F"), _sigma_param(sigma).ravel(order="F"), rel,
                fixed, [margin], [0.0 if np.isnan(L) else L], [t_scale],
                _facet_scale(objective, fv, W).ravel(),  # (K, P) row-major: vec of (P, K)
            ])  # fmt: skip
            t1 = time.perf_counter()
            sol = S.solver(x0=x, p=pvec, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            t_solve += time.perf_counter() - t1
            stats = S.solver.stats()
            iters += int(stats.get("iter_count", 0))
            x = np.asarray(sol["x"]).ravel()
            rs = stats.get("return_status", "")
            if not stats.get("success", False) and rs not in ("Solved_To_Acceptable_Level",):
                gval = np.asarray(sol["g"]).ravel()
                if best_ok:  # an admissible geometry is known: this is the solver's failure
                    status, message = "solver_failed", f"IPOPT: {rs} (round {rounds})"
                else:
                    status, message = _diagnose(robot, par, P, W, S, gval, rs, margin, L)
                break
            v, fv = values(x[:-1])
            admissible = bool(
                np.all(np.isfinite(v)) and np.all(fv.branch_sine >= margin - 1e-6)
                and (np.isnan(L) or abs(par.link_sum(x[:-1]) - L) <= 1e-6 * L)
            )  # fmt: skip
            if admissible:
                found = float(worst(v)) if np.isnan(found) else better(found, float(worst(v)))
                if not best_ok or better(worst(v), worst(best_v)) == worst(v):
                    best_p, best_v, best_fv, best_ok = x[:-1].copy(), v, fv, True
            # the working set holds when its worst case is the region's and every pose
            # keeps the margin; the fixed signs hold when none changed on the working set
            new_sigma = fv.signs()[W]
            tiny = 1e-9 * np.max(np.abs(fv.proj[W]), axis=(1, 2), keepdims=True)
            changed = (new_sigma != sigma) & (np.abs(fv.proj[W]) > tiny)
            covered = admissible and abs(worst(v) - worst(v[W])) <= 1e-9 * abs(worst(v))
            if covered and not changed.any():
                break
            # the poses of this set within 5 % of the worst stay (the set grows towards
            # the poses that matter rather than cycling between two), the worst of the
            # rest join
            near = W[np.abs(v[W] - worst(v)) <= 0.05 * abs(worst(v))]
            keep = near[np.argsort(np.abs(v[near] - worst(v)))][: K // 2]
            W = _working_set(objective, v, fv.branch_sine, K, keep)
            sigma = fv.signs()[W]
            x[-1] = _t_start(objective, v[W], t_scale)
        else:
            status = "signs_not_settled"
            message = (
                f"the facet signs or the working poses still changed after {max_rounds} solves"
            )
        rounds_total += rounds
        outcomes.append((status, message))
        start_values.append(found)
        if n_start == 0 and status == "unreachable":
            return result(best_p, status, message, best_v, rounds_total, iters, t_solve,
                          t_build, best_fv, start_values)  # fmt: skip
    ok = [k for k, (st, _) in enumerate(outcomes) if st == "optimal"]
    status, message = outcomes[ok[0]] if ok else outcomes[0]
    if not best_ok and status == "optimal":
        status, message = "solver_failed", "no admissible geometry found from any start"
    rounds = rounds_total
    p_out, v_out, fv_out = best_p, best_v, best_fv
    if status in ("optimal", "signs_not_settled", "solver_failed"):
        val = float(worst(v_out))
        scale = float(np.nanmax(np.abs(v_out))) if np.any(np.isfinite(v_out)) else 1.0
        if objective != "min_torque" and val <= 1e-6 * max(scale, 1e-12):
            zero = np.flatnonzero(v_out <= 1e-6 * max(scale, 1e-12))
            status = "singular"
            message = (
                f"the {objective.replace('_', '-')} capacity is zero at {len(zero)} region "
                f"pose(s) for the best geometry found, e.g. pose {zero[0]} "
                f"{_fmt(P[zero[0]])}: the region crosses a singularity of this layout"
            )
        elif objective == "min_torque" and not np.isfinite(val):
            status = "singular"
            message = (
                "no finite torque holds the load at some pose: the region crosses a singularity"
            )
        else:
            crossing = _det_crossing(P, fv_out)
            if crossing is not None:
                i, j = crossing
                status = "singular"
                message = (
                    f"det A changes sign between region poses {i} {_fmt(P[i])} and {j} "
                    f"{_fmt(P[j])} for the best geometry found: the region crosses a "
                    "singularity of this layout between them"
                )
    return result(p_out, status, message, v_out, rounds, iters, t_solve, t_build, fv_out,
                  start_values)  # fmt: skip


def _start_points(par: Parametrisation, starts: int, score, L: float) -> list[np.ndarray]:
    """The start, then the best of 64 scrambled-Sobol points of the bounds (seeded) by
    ``score`` (the closed-form value, NaN where inadmissible), each moved onto the link
    budget ``L`` by scaling its lengths."""
    points = [par.start]
    if starts == 1:
        return points
    from scipy.stats import qmc

    z = qmc.Sobol(par.start.size, scramble=True, seed=0).random(64)
    cand = par.lower + z * (par.upper - par.lower)
    if not np.isnan(L):
        cand = np.array([_onto_budget(par, c, L) for c in cand])
    inside = np.array([not par.outside(c) for c in cand])
    cand = cand[inside]
    scores = np.array([score(c) for c in cand])
    order = np.argsort(np.where(np.isfinite(scores), scores, np.inf))
    points += [cand[k] for k in order[: starts - 1] if np.isfinite(scores[k])]
    return points


def _onto_budget(par: Parametrisation, p: np.ndarray, L: float) -> np.ndarray:
    """``p`` with its link lengths scaled so that the six sum to ``L``."""
    q = p.copy()
    idx = [2, 3] if par.kind == "symmetric" else list(range(6))
    q[idx] *= L / float(par.link_sum(p))
    return q


def _det_crossing(P: np.ndarray, fv: FacetValues) -> tuple[int, int] | None:
    """A non-redundant layout's det A changing sign between neighbouring region poses.

    ``(c_01 . a_2)`` is ``det A``; neighbours are consecutive poses no farther apart than
    three times the median step (the region as a path, as :func:`task_region` orders it).
    """
    if fv.proj.shape[2] != 3 or len(P) < 2:
        return None
    det = fv.proj[:, 0, 2]
    step = np.linalg.norm(np.diff(P, axis=0), axis=1)
    near = step <= 3.0 * np.median(step)
    flips = np.flatnonzero(near & (np.sign(det[:-1]) * np.sign(det[1:]) < 0))
    return (int(flips[0]), int(flips[0]) + 1) if flips.size else None


def _t_start(objective: str, v: np.ndarray, t_scale: float) -> float:
    """A feasible start for ``t``: just inside the worst case of ``v``."""
    if not np.all(np.isfinite(v)):
        return 10.0 * t_scale if objective == "min_torque" else 0.0
    if objective == "min_torque":
        return float(np.max(v)) * 1.001
    return max(float(np.min(v)) * 0.999, 0.0)


def _facet_scale(objective: str, fv: FacetValues, W: np.ndarray) -> np.ndarray:
    """``(K, P)`` constants that bring each facet constraint to the objective's units.

    The facet inequalities are homogeneous in ``c``: dividing one by a positive constant
    changes nothing but its scale. ``||c_xy||`` (force objectives), ``|c_z|`` (moment) or
    ``h`` (torque) at the round's start geometry, floored at 1e-6 of the pose's largest.
    """
    x = {"worst_force": fv.cxy, "worst_moment": np.abs(fv.cz), "min_torque": fv.h}[objective]
    x = x[W]
    floor = 1e-6 * np.max(x, axis=1, keepdims=True)
    scale = np.maximum(x, np.maximum(floor, 1e-300))
    return scale


def _working_set(objective: str, v: np.ndarray, sine: np.ndarray, K: int, keep) -> np.ndarray:
    """``K`` region poses for the NLP: ``keep``, a quarter spread evenly over the region,
    then alternately the worst by value (NaN, out of reach, first) and the worst by branch
    sine; sorted."""
    N = len(v)
    if K >= N:
        return np.arange(N)
    key = np.where(np.isfinite(v), -v if objective == "min_torque" else v, -np.inf)
    by_value = np.argsort(key, kind="stable")
    by_sine = np.argsort(sine, kind="stable")
    chosen: list[int] = []
    seen: set[int] = set()
    spread = np.round(np.linspace(0, N - 1, max(K // 4, 1))).astype(int)
    alternate = itertools.chain.from_iterable(zip(by_value, by_sine, strict=True))
    for k in itertools.chain(keep, spread, alternate):
        if int(k) not in seen:
            seen.add(int(k))
            chosen.append(int(k))
        if len(chosen) == K:
            break
    return np.array(sorted(chosen))


def _sigma_param(sigma: np.ndarray) -> np.ndarray:
    """``(N, P, n)`` signs as the ``(P, n N)`` parameter block (pose-major columns)."""
    N, Pn, n = sigma.shape
    return sigma.transpose(1, 0, 2).reshape(Pn, N * n)


def _constraint_bounds(S: _Solver) -> tuple[np.ndarray, np.ndarray]:
    k = S.n_facet * (2 if S.two_sided else 1) + S.n_reach
    lb = np.zeros(k + (1 if S.link_eq else 0))
    ub = np.full_like(lb, np.inf)
    if S.link_eq:
        ub[-1] = 0.0
    return lb, ub


def _fmt(pose) -> str:
    return f"(x={pose[0]:.4f} m, y={pose[1]:.4f} m, phi={pose[2]:.4f} rad)"


def _diagnose(robot, par, P, W, S, gval, return_status, margin, L):
    """Name what made IPOPT fail: a pose that no geometry in the bounds reaches, or else."""
    nf = S.n_facet * (2 if S.two_sided else 1)
    reach = gval[nf : nf + S.n_reach].reshape(len(W), -1)  # (K, nb): >= 0 is feasible
    bad_w = np.flatnonzero(np.min(reach, axis=1) < -1e-6)
    bad = W[bad_w]
    reach = dict(zip(W.tolist(), reach, strict=True))
    if bad.size:
        order = bad[np.argsort([np.min(reach[int(k)]) for k in bad])]
        lone = [int(k) for k in order[:5] if not _reachable_alone(robot, par, P[k], margin, L)]
        if lone:
            k = lone[0]
            j = robot.branches[int(np.argmin(reach[int(k)]))]
            return "unreachable", (
                f"no geometry within the bounds reaches region pose {k} {_fmt(P[k])} with "
                f"every |sin t2| >= {margin:g} (branch {j} first); {len(lone)} such pose(s) "
                f"among the {min(5, bad.size)} worst: {lone}"
            )
        return "unreachable", (
            f"no geometry within the bounds reaches all region poses together with "
            f"|sin t2| >= {margin:g}; {bad.size} pose(s) stay out of reach, e.g. pose "
            f"{int(order[0])} {_fmt(P[order[0]])}"
        )
    return "solver_failed", f"IPOPT: {return_status}"


def _reachable_alone(robot, par, pose, margin, L) -> bool:
    """Whether some geometry within the bounds reaches ``pose`` alone with the margin."""
    from rppm_opt.models.parametric import parametric_model

    model = parametric_model(robot.layout)
    p = ca.MX.sym("p", len(par.start))
    _, c2 = model.ik(ca.DM(pose), par.vector(p))
    g = [1.0 - margin**2 - c2**2]
    lbg, ubg = [0.0] * c2.numel(), [np.inf] * c2.numel()
    if not np.isnan(L):
        g.append(par.link_sum(p) - L)
        lbg.append(0.0)
        ubg.append(0.0)
    s = ca.nlpsol("reach", "ipopt", {"x": p, "f": 0, "g": ca.vertcat(*g)},
                  {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"})  # fmt: skip
    best = False
    for x0 in (par.start, 0.5 * (par.lower + par.upper), par.lower, par.upper):
        s(x0=x0, lbx=par.lower, ubx=par.upper, lbg=lbg, ubg=ubg)
        if s.stats()["success"]:
            best = True
            break
    return best


def _active(robot, P, fv, objective, v, val, tau, F, M, rel):
    """Facets within 1e-6 (relative) of the optimum at the poses that set it."""
    if fv is None or not np.isfinite(val):
        return (), ()
    tol = 1e-6 * max(abs(val), 1e-12)
    poses = np.flatnonzero(np.abs(v - val) <= max(tol, 1e-4 * abs(val)))
    names = robot.actuated
    I, J = pairs(len(names))
    out = []
    for k in poses:
        cxy, cz, h = fv.cxy[k], np.abs(fv.cz[k]), fv.h[k]
        with np.errstate(divide="ignore", invalid="ignore"):
            if objective == "worst_force":
                per = (tau * h - M * cz) / cxy
            elif objective == "worst_moment":
                per = (tau * h - F * cxy) / cz
            else:
                per = (F * cxy + M * cz) / h
        target = v[k]
        for q in np.flatnonzero(np.abs(per - target) <= max(1e-6 * abs(target), 1e-12)):
            i, j = int(I[q]), int(J[q])
            at = tuple(names[m] for m in range(len(names)) if m not in (i, j))
            out.append(ActiveFacet(int(k), tuple(map(float, P[k])), (names[i], names[j]), at))
    return tuple(out), tuple(int(k) for k in poses)
