"""Time-optimal path following: :func:`plan_path` and the path's dynamics.

:func:`path_dynamics` writes the robot's task-space dynamics along a
:class:`~rppm_opt.planning.path.Path` on a grid, ``w = m(s) sddot + c(s) sdot^2 + g(s)``
(:class:`~rppm_opt.problems.topp.PathDynamics`, with the passive bearings' Coulomb friction in
``g`` when asked). :func:`plan_path` gives the fastest motion along the path under the torque
limits, an SOCP solved to its global optimum (:func:`~rppm_opt.problems.topp.solve_topp`),
and with ``voltage`` under the amplifiers' range as well (IPOPT from the SOCP's solution,
:func:`~rppm_opt.problems.topp.solve_topp_nlp`). The limits bound the drives' commands, the
drive convention of :mod:`rppm_opt.planning`'s docstring; the result is a
:class:`~rppm_opt.planning.plan.Plan`, re-checked between its grid points and re-solved
where the discretisation oversteps a limit: by default with the limits also imposed at the
instants the check found worst (``b`` is linear in ``s`` inside an interval, so those
constraints are exact and convex), or with the limits scaled down locally or uniformly
(``tightening``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np

from rppm_opt.errors import (
    InvalidSettingError,
    SingularPoseError,
    UnreachablePoseError,
)
from rppm_opt.models.drives import DCMotor
from rppm_opt.planning.drive_limits import (
    TAU_MAX,
    _drive_voltage,
    _dynamics,
    _plan_limits,
    _saturation,
    _scale,
    voltage_range,
)
from rppm_opt.planning.path import (
    MAX_GRID_INTERVALS,
    MIN_GRID_INTERVALS,
    Path,
    _count,
    _load,
    _path_grid,
    _real,
)
from rppm_opt.planning.plan import (
    CHECK_TOL,
    SOLVE_MARGIN,
    Plan,
    PlanCheck,
    check_plan,
    mapped,
    stacked,
)
from rppm_opt.problems.reachability import distribute_along, solve_topp_ra
from rppm_opt.problems.topp import (
    PathDynamics,
    TOPPResult,
    limit_curve,
    solve_topp,
    solve_topp_nlp,
)

__all__ = ["TOPP_SOLVERS", "path_dynamics", "plan_path"]

#: The torque-limited time-optimal solvers of :func:`plan_path` (``solver=``).
TOPP_SOLVERS = {"reachability": solve_topp_ra, "socp": solve_topp}


# ----------------------------------------------------------------------------- paths
def path_dynamics(robot, path: Path, grid, load=None, params=None,
                  friction: bool = False) -> PathDynamics:  # fmt: skip
    """The path's dynamics on ``grid`` (see :class:`~rppm_opt.problems.topp.PathDynamics`).

    With ``friction`` the passive bearings' Coulomb friction is in the constant term ``g``:
    along a path travelled forwards (``sdot >= 0``) each bearing turns with the sign of its
    ``dq/ds``, so that wrench (``Dynamics.bearing_coulomb_wrench`` along ``x'``) does not
    depend on the speed; their viscous friction is ``PathDynamics.viscous``, the wrench
    ``Dynamics.bearing_viscous_wrench`` of ``x'`` per unit ``sdot``.

    Raises:
        UnreachablePoseError, SingularPoseError: the path leaves the workspace or passes a
            singularity; the message says at which ``s``.
        NotNumericError, ShapeError, PathError: ``grid`` is not two or more increasing
            values of ``s`` in ``[0, 1]``; a ``load`` that is not ``dof`` numbers.
    """
    s = _path_grid(grid)
    load = _load(load, robot.dof)
    dyn = _dynamics(robot, params)
    k = robot.dof
    x, dx, ddx = path(s)
    A = np.empty((s.size, k, len(robot.actuated)))
    for i, p in enumerate(x):
        try:
            A[i] = robot.wrench_matrix(p)
        except (UnreachablePoseError, SingularPoseError) as exc:
            raise type(exc)(f"the path at s = {s[i]:.4g}: {exc}") from None
    f = dyn.functions
    N1 = s.size
    m, c = mapped(f.path_terms, N1)(x[:, :k].T, dx[:, :k].T, ddx[:, :k].T)
    J = stacked(mapped(f.actuated_jacobian, N1)(x[:, :k].T), N1)
    rate = np.einsum("njk,nk->nj", J, dx[:, :k])
    base = np.zeros((N1, k)) if load is None else np.tile(load, (N1, 1))
    g = g_left = base
    m_left = c_left = None
    visc = dyn.bearing_viscous_wrench(x[:, :k], dx[:, :k]) if friction else None
    if friction:  # at a reversal (x' = 0) the direction on either side is -+ x''
        g = base + dyn.bearing_coulomb_wrench(x[:, :k], (dx + 1e-6 * ddx)[:, :k])
    if path.breakpoints:
        xl, dxl, ddxl = path(s, side="left")
        ml, cl = mapped(f.path_terms, N1)(xl[:, :k].T, dxl[:, :k].T, ddxl[:, :k].T)
        m_left, c_left = np.asarray(ml).T, np.asarray(cl).T
    else:
        xl, dxl, ddxl = x, dx, ddx
    if friction:  # the direction from below (at a breakpoint: of the path's left side)
        g_left = base + dyn.bearing_coulomb_wrench(xl[:, :k], (dxl - 1e-6 * ddxl)[:, :k])
    return PathDynamics(s, np.asarray(m).T, np.asarray(c).T, g, A, rate, m_left, c_left,
                        g_left, visc)  # fmt: skip


def plan_path(
    robot,
    path: Path | Sequence,
    objective: str = "time",
    limits: Any = TAU_MAX,
    voltage: Any = None,
    *,
    grid: int = 200,
    sdot_start: float = 0.0,
    sdot_end: float = 0.0,
    load=None,
    params=None,
    motor: DCMotor | None = None,
    friction: bool = True,
    min_branch_sine: float = 0.05,
    check: bool = True,
    margin_iterations: int = 12,
    tightening: str = "points",
    solver: str = "socp",
) -> Plan:
    """The fastest motion along ``path`` within the torque limits (and voltage range).

    Args:
        robot: the :class:`rppm_opt.RPPM`.
        path: a :class:`Path` or a list of poses (a spline through them).
        objective: ``"time"`` (the only objective along a fixed path).
        limits: torque limits, N m (the thesis's 4.2 by default).
        voltage: ``None`` (torque limits only), a range in volts (``12``), ``True`` (12 V)
            or a :class:`~rppm_opt.problems.topp.VoltageRange`; the motor law of ``motor``.
        grid: number of grid intervals ``N`` (about: the path's breakpoints are added),
            an integer from :data:`~rppm_opt.planning.path.MIN_GRID_INTERVALS` to
            :data:`~rppm_opt.planning.path.MAX_GRID_INTERVALS`.
        sdot_start, sdot_end: boundary path speeds (1/s).
        load: constant wrench the platform exerts on a payload, ``(fx, fy, mz)``.
        params: :class:`~rppm_opt.models.mass_params.MassParams` (the thesis's by default).
        motor: the DC motor of the voltage range (the regular 3557 by default).
        friction: plan with the drives' friction and gear efficiency (the drive convention,
            :mod:`rppm_opt.planning`); False: ideal drives, ``tau`` within ``limits``.
        min_branch_sine: every branch's ``|sin t2|`` must stay above this along the path.
        check: re-check the plan between grid points (:func:`check_plan`) and, where the
            discretisation oversteps a limit, re-solve (``tightening``).
        margin_iterations: most re-solves of that loop; a plan that still fails the check
            after them has status ``"iteration_limit"``.
        tightening: how the re-solves respond to the check: ``"points"`` (the torque
            limits also imposed, exactly, at the instant where the check found each
            overstepped interval worst: more constraint points on the same grid),
            ``"local"`` (the limits scaled down only at the grid points of the overstepped
            intervals, by their ratio) or ``"uniform"`` (every limit scaled by the worst
            ratio). The voltage range is scaled uniformly in every mode; with a voltage
            range ``"points"`` acts as ``"local"`` (the NLP has no interior points).
        solver: the torque-limited problem's solver, on the same discretisation:
            ``"socp"`` (:func:`~rppm_opt.problems.topp.solve_topp`, Clarabel, the global
            optimum) or ``"reachability"``
            (:func:`~rppm_opt.problems.reachability.solve_topp_ra`: controllable sets on the
            capability set's facets and a greedy pass, no iterative solver; 20-35x faster
            per solve, up to 0.13 % slower at ``grid=200`` on the thesis path, the gap
            falling as the grid refines; its discontinuous response to added constraint
            points keeps the re-solve loop from converging on fine grids: on the README's
            problem ``"iteration_limit"`` at ``grid=400`` and ``800``; docs/guide/planning.md).
            With a voltage range
            the NLP starts from either.

    Returns:
        A :class:`Plan` (``status`` says whether it is optimal, and where it is not):
        infeasible limits, a solver failure or a plan that still oversteps the limits
        after the re-solves are its ``status``, not errors.

    Raises:
        InvalidSettingError: an ``objective`` other than ``"time"``, a voltage range that
            is not positive, a ``grid`` outside its bounds or not an integer, a negative
            ``margin_iterations``, a ``min_branch_sine`` outside ``[0, 1)``, a
            ``tightening`` other than ``"points"``, ``"local"`` or ``"uniform"``, a
            ``solver`` other than ``"reachability"`` or ``"socp"``.
        NotNumericError: text or None where a number is expected (``grid``, a pose, ...).
        PathError: waypoints that make no path (fewer than two, two that coincide, no
            length).
        ShapeError, NonFiniteInputError: a ``load`` that is not ``dof`` finite values.
        ShapeError, NonFiniteInputError: a waypoint that is not a finite pose.
        UnreachablePoseError, SingularPoseError: the path leaves the workspace, passes a
            singularity or comes closer to one than ``min_branch_sine`` (the message names
            ``s``).
        TorqueLimitError: invalid ``limits``.
        PlanningError: ``limits`` that do not exceed a drive's Coulomb friction.
    """
    if objective != "time":
        raise InvalidSettingError(f"a path has only the 'time' objective, got {objective!r}")
    if tightening not in ("points", "local", "uniform"):
        raise InvalidSettingError(
            f"tightening must be 'points', 'local' or 'uniform', got {tightening!r}"
        )
    if solver not in TOPP_SOLVERS:
        raise InvalidSettingError(
            f"solver must be one of {', '.join(map(repr, TOPP_SOLVERS))}, got {solver!r}"
        )
    topp = TOPP_SOLVERS[solver]
    if not isinstance(path, Path):
        path = Path.waypoints(path)
    grid = _count(grid, "grid (intervals)", MIN_GRID_INTERVALS, MAX_GRID_INTERVALS)
    margin_iterations = _count(margin_iterations, "margin_iterations", 0, 100)
    min_branch_sine = _real(min_branch_sine, "min_branch_sine")
    if not 0 <= min_branch_sine < 1:
        raise InvalidSettingError(f"min_branch_sine must be in [0, 1), got {min_branch_sine!r}")
    load = _load(load, robot.dof)
    t0 = time.perf_counter()
    s = path.grid(grid)
    dyn_model = _dynamics(robot, params)
    x = path.poses(np.linspace(0, 1, 4 * grid + 1))
    for si, p in zip(np.linspace(0, 1, 4 * grid + 1), x, strict=True):
        _check_path_pose(robot, p, si, min_branch_sine)
    pd = path_dynamics(robot, path, s, load, params, friction)
    lim, fc = _plan_limits(robot, limits, dyn_model, friction)
    vr = _drive_voltage(voltage_range(robot, voltage, motor), dyn_model, friction)
    bv = dyn_model.drive_viscous if friction else None
    scale, vscale = 1.0, 1.0
    point = np.ones(pd.size)  # local tightening: a factor per grid point
    if tightening == "points" and vr is not None:
        tightening = "local"
    extra = np.empty(0)  # "points": constraint points inside intervals
    previous = None
    plan = None
    ref = None  # the last solution's speeds: the re-solves take their viscous tangents there
    for _ in range(margin_iterations + 1):
        lim_k = _scale(lim, scale * (1 - SOLVE_MARGIN))
        ps = None if np.all(point == 1.0) else point
        vr_k = vr.scaled(vscale * (1 - SOLVE_MARGIN)) if vr is not None else None
        inner = None
        if extra.size:
            idx = np.searchsorted(pd.s, extra, side="right") - 1
            inner = (idx, _points(robot, path, extra, load, params, friction))
        opts = {"torques": vr is not None} if topp is solve_topp_ra else {}
        res = topp(pd, lim_k, sdot_start, sdot_end, viscous=bv, sdot_ref=ref,
                   point_scale=ps, interior=inner, **opts)  # fmt: skip
        ref = res.sdot if res.ok else None
        if vr_k is not None and res.ok:
            res = solve_topp_nlp(pd, lim_k, vr_k, sdot_start, sdot_end, initial=res, viscous=bv,
                                 point_scale=ps)  # fmt: skip
        plan = _path_plan(robot, path, pd, res, lim, vr, load, params, fc, lim_k, bv,
                          torques=not check)  # fmt: skip
        if not plan.ok or not check:
            break
        chk = check_plan(plan)
        plan = replace(plan, check=chk, margin=min(scale * float(point.min()), vscale))
        if chk.ok:
            break
        try:
            before = (vscale, chk.max_voltage_ratio)
            # where the intervals overstep, tighten there; the model's convention alone
            # overstepped (its smooth friction), or the voltage: scale
            local = max(chk.max_torque_ratio, chk.model_ratio) > 1 + CHECK_TOL
            if tightening == "points" and local:
                extra, stuck = _more_points(plan, chk, extra)
                # a point there already, or the model's smooth friction alone oversteps
                # (no point of the planner's convention helps): tighten those intervals
                stuck |= chk.interval_model_ratios > np.maximum(chk.interval_ratios, 1 + CHECK_TOL)
                if stuck.any():
                    point = _tighten(chk, point, stuck)
                _, vscale = _rescale(chk, 1.0, vscale, previous, torque=False)
            elif tightening == "local" and local:
                point = _tighten(chk, point)
                _, vscale = _rescale(chk, 1.0, vscale, previous, torque=False)
            else:
                scale, vscale = _rescale(chk, scale, vscale, previous)
            previous = before
        except _Singular:
            break
    if check and plan.ok:  # the torques of the plan returned (the re-solves need none)
        plan = replace(plan, **_torques(robot, pd, plan, res, lim, vr, params, fc, bv))
    return replace(_unchecked(plan), solve_time=time.perf_counter() - t0)


class _Singular(Exception):
    """The fine check met a singular pose: scaling the limits cannot help."""


def _unchecked(plan: Plan) -> Plan:
    """A plan whose fine check still fails after the margin re-solves is not optimal."""
    if not plan.ok or plan.check is None or plan.check.ok:
        return plan
    c = plan.check
    if not np.isfinite(c.max_torque_ratio):
        return replace(
            plan,
            status="infeasible",
            message=(
                f"between grid points, at t = {c.worst_time:.4g} s, the motion passes a pose "
                "where the layout's wrench matrix is rank deficient (a parallel singularity): "
                "no torques produce the required wrench there"
            ),
            duration=np.inf,
            infeasible_at=c.worst_time,
        )
    return replace(
        plan,
        status="iteration_limit",
        message=(
            f"after the margin re-solves the fine check still oversteps the limits (torque "
            f"ratio {c.max_torque_ratio:.4g}, voltage ratio {c.max_voltage_ratio:.4g} at "
            f"t = {c.worst_time:.3g} s); use a finer grid"
        ),
        duration=np.inf,
        infeasible_at=c.worst_time,
    )


def _points(robot, path, s, load, params, friction) -> SimpleNamespace:
    """The path's dynamics at the points ``s`` (one or more; a guard point at the end)."""
    guard = np.append(s, 0.5 * (s[-1] + 1.0)) if s[-1] < 1.0 else s
    pd = path_dynamics(robot, path, guard, load, params, friction)
    E = s.size
    return SimpleNamespace(s=pd.s[:E], m=pd.m[:E], c=pd.c[:E], g=pd.g[:E], A=pd.A[:E],
                           rate=pd.rate[:E], viscous=pd.viscous[:E])  # fmt: skip


def _more_points(plan: Plan, chk: PlanCheck, extra: np.ndarray):
    """``extra`` and the path parameter where each overstepped interval is worst, and the
    ``(N,)`` mask of the overstepped intervals that have a point there already.

    Raises:
        _Singular: the check found a rank-deficient wrench matrix (no point helps).
    """
    r = chk.interval_ratios
    if r is None or not np.all(np.isfinite(r)):
        raise _Singular
    over = np.flatnonzero(r > 1 + CHECK_TOL)
    tau = chk.interval_worst[over] - plan.t[over]
    s_new = plan.s[over] + plan.sdot[over] * tau + 0.5 * plan.a[over] * tau**2
    ds = plan.s[over + 1] - plan.s[over]
    s_new = np.clip(s_new, plan.s[over] + 1e-6 * ds, plan.s[over + 1] - 1e-6 * ds)
    stuck = np.zeros(r.size, dtype=bool)
    if extra.size:
        near = np.min(np.abs(s_new[:, None] - extra[None, :]), axis=1) < 1e-3 * ds
        stuck[over[near]] = True
        s_new = s_new[~near]
    out = np.unique(np.concatenate([extra, s_new]))
    keep = np.concatenate([[True], np.diff(out) > 1e-12])
    return out[keep], stuck


def _tighten(chk: PlanCheck, point: np.ndarray, only=None) -> np.ndarray:
    """Scale the limits down at both ends of every interval the check found overstepped.

    The ratio of an interval is the larger of the check's two (the planner's convention
    bounded between samples, the model's). Each such grid point's factor is divided by the
    largest ratio of the intervals it
    bounds (a little more, so the re-solve lands inside); the rest keep theirs. ``only``:
    an ``(N,)`` mask of the intervals to tighten (None: every overstepped one).

    Raises:
        _Singular: the check found a rank-deficient wrench matrix (no scale helps).
    """
    r = np.maximum(chk.interval_ratios, chk.interval_model_ratios)
    if not np.all(np.isfinite(r)) or not np.isfinite(chk.max_voltage_ratio):
        raise _Singular
    over = np.where(r > 1 + CHECK_TOL, r * (1 + 1e-4), 1.0)
    if only is not None:
        over = np.where(only, over, 1.0)
    at_point = np.ones(point.size)
    at_point[:-1] = np.maximum(at_point[:-1], over)
    at_point[1:] = np.maximum(at_point[1:], over)
    return point / at_point


def _rescale(chk: PlanCheck, scale: float, vscale: float,
             previous: tuple[float, float] | None = None,
             torque: bool = True) -> tuple[float, float]:  # fmt: skip
    """Scale the torque limits and the voltage range by what the check found overstepped.

    ``previous``: the voltage scale and voltage ratio of the re-solve before; the ratio's
    response to the scale measured between the two (scaling ``V_max`` takes off only part
    of the check's ratio, the back-EMF and Coulomb shares stay) sets the next step.

    Raises:
        _Singular: the check found a rank-deficient wrench matrix (no scale helps).
    """
    if not (np.isfinite(chk.max_torque_ratio) and np.isfinite(chk.max_voltage_ratio)):
        raise _Singular
    worst = max(chk.max_torque_ratio, chk.model_ratio)
    if torque and worst > 1 + CHECK_TOL:
        scale /= worst * (1 + 1e-4)
    r = chk.max_voltage_ratio
    if r > 1 + CHECK_TOL:
        k = 1.0  # d ln(ratio) / d ln(scale)
        if previous is not None and previous[0] > vscale and previous[1] > r:
            k = float(np.clip(np.log(previous[1] / r) / np.log(previous[0] / vscale), 0.2, 1.0))
        vscale *= float(np.exp(-np.log(r * (1 + 1e-4)) / k))
    return scale, vscale


def _check_path_pose(robot, p, s, min_sine):
    try:
        cond = robot.conditioning(p)
    except UnreachablePoseError as exc:
        raise UnreachablePoseError(f"the path at s = {s:.4g}: {exc}") from None
    if cond.branch_sine < min_sine:
        raise SingularPoseError(
            f"the path at s = {s:.4g} (pose {tuple(np.round(p, 4).tolist())}) comes within "
            f"the singularity margin: smallest branch |sin t2| = {cond.branch_sine:.3g} "
            f"< {min_sine:g}"
        )


def _torques(robot, pd: PathDynamics, plan: Plan, res: TOPPResult, lim, vr, params, fc,
             viscous) -> dict:  # fmt: skip
    """The plan's torques and voltages at its grid points: the min-max distribution of the
    required wrench (its viscous torques shifted, as in :func:`_path_plan`), or the NLP's
    torques with a voltage range."""
    sd = res.sdot
    a_pt = np.append(res.a, res.a[-1])
    rates = pd.rate * sd[:, None]
    tau_v = np.zeros_like(rates) if viscous is None else viscous * rates
    if vr is None:
        tau = distribute_along(pd.A, pd.wrench(a_pt, res.b), lim, shift=tau_v)
    else:
        tau = res.tau
    law_v = vr or _drive_voltage(voltage_range(robot, True), _dynamics(robot, params),
                                 viscous is not None)  # fmt: skip
    return {"torques": tau, "voltages": law_v.voltage(rates, tau + fc * np.sign(rates))}


def _path_plan(robot, path, pd: PathDynamics, res: TOPPResult, lim, vr, load, params, fc,
               solved, viscous=None, torques: bool = True) -> Plan:  # fmt: skip
    k = robot.dof
    curve = limit_curve(pd, lim)
    if not res.ok:
        N1 = pd.size
        return Plan(
            res.status.value, res.message, "path", np.inf, res.t, np.full((N1, k), np.nan),
            np.full((N1, k), np.nan), np.full((N1, k), np.nan), res.tau, None, lim, vr,
            ((),) * N1, np.full(N1, np.nan), robot, load, pd.s, None, None, curve.sdot_max,
            res.infeasible_at, res.stats, path=path, params=params,
        )  # fmt: skip
    x, dx, ddx = path(pd.s)
    x, dx, ddx = x[:, :k], dx[:, :k], ddx[:, :k]
    sd = res.sdot
    a_pt = np.append(res.a, res.a[-1])
    W = pd.wrench(a_pt, res.b)
    rates = pd.rate * sd[:, None]
    # viscous torques tau_v at the planned rates: tau within lim - tau_v is the shifted
    # problem A (tau + tau_v) = W + A tau_v with tau + tau_v within lim
    tau_v = np.zeros_like(rates) if viscous is None else viscous * rates
    W_v = W + np.einsum("nkj,nj->nk", pd.A, tau_v)
    ratios, _ = _saturation(robot, pd.A, W_v, lim)
    _, sat = _saturation(robot, pd.A, W_v, solved)  # at the limits the solver saw
    if torques:
        tv = _torques(robot, pd, None, res, lim, vr, params, fc, viscous)
        tau, volts = tv["torques"], tv["voltages"]
    else:  # filled in for the plan returned
        tau = volts = np.full((pd.size, len(robot.actuated)), np.nan)
    return Plan(
        "optimal", "", "path", res.duration, res.t, x, dx * sd[:, None],
        dx * a_pt[:, None] + ddx * res.b[:, None], tau, volts, lim, vr, sat, ratios, robot,
        None if load is None else np.asarray(load, float)[:k], pd.s, sd, res.a,
        curve.sdot_max, None, res.stats, path=path, params=params, viscous=viscous,
        friction=viscous is not None,
    )  # fmt: skip
