"""Joint torque distribution: which torques ``tau`` produce a required wrench ``w = A tau``.

Methods (``method=``):

``"nonredundant"``
    ``tau = A^-1 w`` for a square ``A`` (thesis section 5.3).
``"pinv"``
    ``tau = A^+ w``, the least-norm torques; ignores the limits (thesis section 5.3).
``"minmax"``
    The exact optimum of the thesis's section 5.4 problem, as an LP in ``x = (tau, s)``::

        minimise s   subject to   A tau = w,   s lo <= tau <= s hi,   s >= 0.

    ``s`` is the gauge of the torque box (:meth:`TorqueLimits.ratio`): for symmetric limits
    the largest ``|tau_i| / limit_i``; for asymmetric ones the largest ratio of a torque to
    the limit on its own side (``hi_i`` if positive, ``-lo_i`` if negative). The optimal
    value is the gauge of the wrench set at ``w`` (Gouttefarde and Krut 2010; see
    :mod:`rppm_opt.problems.capability`), so the default back-end ``"zonotope"`` solves it
    in closed form (:mod:`rppm_opt.problems.minmax`): the facet that attains
    ``max_k n_k . w / h_k`` fixes every joint not spanning it at ``s`` times a limit and a
    square solve places the rest; a degenerate facet (coplanar or parallel columns) is the
    same problem one dimension lower. Locked joints (``lo = hi = 0``), one-sided limits
    and zero columns need no special case; a wrench outside the cone of the reachable set
    (one-sided limits) is INFEASIBLE with scale 0. HiGHS is only a cross-check, used if the
    closed form cannot place the torques (not met in the property tests). The optimal
    vertex can switch abruptly along a smooth path (a column's projection on the active
    facet normal changes sign), so the torques may jump.
``"qp"``
    A unique, continuous variant: the strictly convex QP::

        minimise s^2 + eps * sum_i (tau_i / m_i)^2
        subject to A tau = w,   s lo <= tau <= s hi,

    with ``m_i = max(|lo_i|, hi_i)`` and ``eps = regularisation`` (default ``1e-2``). The
    objective is strictly convex in ``(tau, s)``, so the minimiser is unique and, with a
    full-rank ``A``, continuous in ``(A, w)`` (Berge's maximum theorem); it is positively
    homogeneous in ``w``. Its ratio exceeds the min-max optimum ``s*`` by at most a factor
    ``sqrt(1 + n eps)`` (compare the objective at both solutions).
``"pnorm_bfgs"``
    The thesis's reference (section 5.4): ``tau = A^+ w + V v`` with ``V`` a null-space basis
    from the SVD; minimise the ``p``-norm (``p = 50``) of the torque ratios over ``v`` with
    BFGS, a forward-difference gradient (perturbation ``5e-4``), golden-section line search
    (tolerance ``1e-25``) and gradient tolerance ``5e-4``; it also stops when an iteration no
    longer lowers the objective (see :func:`pnorm_bfgs`). Ratios are scaled by the largest
    limit, so with equal limits the objective is the p-norm of the torques in N m, as in
    the thesis, and its absolute tolerances mean the same.

Result (:class:`Distribution`): ``status`` OPTIMAL when the method's torques are within the
limits; INFEASIBLE when they are not, with ``scale`` the largest ``s <= 1`` for which the
method keeps ``s * w`` within the limits and ``tau`` the torques for ``scale * w`` (exact
feasibility for ``"minmax"`` and ``"nonredundant"``; for ``"qp"`` within ``sqrt(1 + n eps)``;
for ``"pinv"`` and ``"pnorm_bfgs"`` the method's own, conservative, reach); SINGULAR when
the columns of joints that can carry torque do not span the wrench space (``tau`` is then
the least-squares torque for ``w`` and does not produce it in general; ``scale`` is 0: no
fraction of the wrench is certified reachable); SOLVER_FAILURE when a back-end
fails or its answer does not check out. ``strict=True`` raises instead of every non-OPTIMAL
status except ITERATION_LIMIT. Bad input (non-finite, misshapen, negative limits) always
raises.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np

from rppm_opt.errors import (
    InfeasibleWrenchError,
    InvalidSettingError,
    RankDeficientError,
    SolverError,
    TorqueLimitError,
)
from rppm_opt.problems import _checks, minmax
from rppm_opt.problems.backends import BACKENDS, QPProblem
from rppm_opt.problems.capability import wrench_zonotope
from rppm_opt.problems.limits import TorqueLimits, torque_limits
from rppm_opt.problems.linear import nonredundant_torques, pinv_torques

__all__ = [
    "DEFAULT_BACKENDS",
    "METHODS",
    "BFGSResult",
    "Distribution",
    "Status",
    "distribute",
    "minmax_problem",
    "minmax_torques",
    "pnorm_bfgs",
    "qp_problem",
]

Method = Literal["nonredundant", "pinv", "minmax", "qp", "pnorm_bfgs"]
METHODS: tuple[str, ...] = ("nonredundant", "pinv", "minmax", "qp", "pnorm_bfgs")

#: Default back-end per optimisation method (chosen by measurement, see benchmarks/).
DEFAULT_BACKENDS = {"minmax": "zonotope", "qp": "daqp"}

#: QP back-ends tried in turn when the default one fails (ill-conditioned matrices defeat
#: DAQP and HiGHS's QP, not always the others); only when no back-end was asked for.
QP_FALLBACKS = ("highs", "clarabel", "qpoases")

#: Default regularisation ``eps`` of the ``"qp"`` method.
REGULARISATION = 1e-2
# 1e-2: at 1e-3 the torques still swung ~0.08 N m in one 1 ms cycle where the min-max vertex
# changes under pose noise (hybrid runs of the 8-bar holding a load); 1e-2 keeps the change
# below 0.01 N m for a ratio at most sqrt(1 + 6 eps) = 3 % above the optimum with six joints.

#: Relative tolerance of the checks on every result (wrench residual, limits); the one
#: statement is ``rppm_opt.problems._checks.CHECK_RTOL``.
CHECK_RTOL = _checks.CHECK_RTOL


class Status(enum.Enum):
    """Outcome of a distribution."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    SINGULAR = "singular"
    SOLVER_FAILURE = "solver_failure"
    ITERATION_LIMIT = "iteration_limit"


@dataclass(frozen=True, eq=False)
class Distribution:
    """Torques for a required wrench and how they were found.

    Attributes:
        tau: Joint torques, ``(n,)``; they produce ``scale * wrench`` (SINGULAR: the
            least-squares torques for ``wrench``, which in general do not produce it).
        max_ratio: Largest torque-to-limit ratio of ``tau`` (:meth:`TorqueLimits.ratio`).
        status: See :class:`Status` and the module docstring.
        scale: 1 when the wrench is within reach of the method, else the largest reachable
            fraction of it (0 when none is). 0 for SINGULAR: a wrench outside the span of
            the columns has no reachable fraction, and for one inside it the rank-deficient
            problem is not solved, so no fraction is certified (0, not NaN: a caller that
            scales by it commands nothing rather than NaN torques).
        joints_at_limit: Joints whose ratio equals ``max_ratio``: the ones at their limit
            when the wrench is scaled up to the method's capacity.
        iterations: Iterations of the solver (``None`` for closed forms).
        solve_time: Wall time of the solve, seconds.
        method: The distribution method.
        backend: The back-end that produced ``tau`` (``None`` for closed forms).
    """

    tau: np.ndarray
    max_ratio: float
    status: Status
    scale: float
    joints_at_limit: tuple[int, ...]
    iterations: int | None
    solve_time: float
    method: str
    backend: str | None

    @property
    def ok(self) -> bool:
        """True when the status is OPTIMAL."""
        return self.status is Status.OPTIMAL


class BFGSResult(NamedTuple):
    """Outcome of :func:`pnorm_bfgs`: torques, iterations, whether it converged, and why not.

    ``converged`` is True only when the gradient test was met; a stall (an iteration that
    no longer lowers the objective) or the iteration limit leave it False, ``reason`` says
    which.
    """

    tau: np.ndarray
    iterations: int
    converged: bool
    reason: str = ""


def _magnitude(lim: TorqueLimits) -> np.ndarray:
    mag = lim.magnitude
    return np.where(mag > 0.0, mag, 1.0)


def minmax_problem(A: np.ndarray, wrench: np.ndarray, lim: TorqueLimits) -> QPProblem:
    """The min-max LP in ``x = (tau, s)`` (module docstring) as a :class:`QPProblem`."""
    m, n = A.shape
    q = np.zeros(n + 1)
    q[-1] = 1.0
    eye = np.eye(n)
    G = np.block([[eye, -lim.hi[:, None]], [-eye, lim.lo[:, None]]])
    lb = np.full(n + 1, -np.inf)
    lb[-1] = 0.0
    return QPProblem(
        P=None,
        q=q,
        G=G,
        h=np.zeros(2 * n),
        A=np.hstack([A, np.zeros((m, 1))]),
        b=np.asarray(wrench, dtype=float),
        lb=lb,
        ub=np.full(n + 1, np.inf),
    )


def qp_problem(
    A: np.ndarray, wrench: np.ndarray, lim: TorqueLimits, regularisation: float = REGULARISATION
) -> QPProblem:
    """The regularised QP of method ``"qp"`` (module docstring) as a :class:`QPProblem`."""
    if not regularisation > 0.0:
        raise InvalidSettingError(f"the regularisation must be positive, got {regularisation}")
    lp = minmax_problem(A, wrench, lim)
    diag = np.append(regularisation / _magnitude(lim) ** 2, 1.0)
    return QPProblem(2.0 * np.diag(diag), np.zeros_like(lp.q), lp.G, lp.h, lp.A, lp.b, lp.lb, lp.ub)


def minmax_torques(A: np.ndarray, wrench: np.ndarray, lim: TorqueLimits) -> np.ndarray | None:
    """Exact min-max torques in closed form (``None`` where no scaled copy of the set reaches).

    The facets come from :func:`~rppm_opt.problems.capability.wrench_zonotope` of the
    joints that carry torque; see :mod:`rppm_opt.problems.minmax` for the construction.
    """
    A = _checks.wrench_matrix(A)
    m, n = A.shape
    w = _checks.vector(wrench, m, "wrench")
    lim = torque_limits(lim, n)
    lim.require_zero()
    res = distribute(A, w, lim, "minmax")
    if res.status is Status.OPTIMAL:
        return res.tau
    if res.status is Status.INFEASIBLE and res.scale > 0.0:
        return res.tau / res.scale
    return None


class _Scaled(NamedTuple):
    """A problem scaled by powers of two: ``A = 2^ea A1``, ``w = 2^fw w1``, limits ``2^el L1``.

    ``A1 tau1 = w1`` gives ``tau = 2^(fw - ea) tau1`` and
    ``ratio(tau) = 2^(fw - ea - el) ratio_L1(tau1)`` (exact: powers of two).
    """

    A: np.ndarray
    w: np.ndarray
    lim: TorqueLimits
    tau_exp: int
    ratio_exp: int
    lim_exp: int


def _scaled(A: np.ndarray, w: np.ndarray, lim: TorqueLimits) -> _Scaled:
    ea = minmax.normalise(float(np.max(np.abs(A))))
    fw = minmax.normalise(float(np.max(np.abs(w), initial=0.0)))
    el = minmax.normalise(float(np.max(lim.magnitude, initial=0.0)))
    L1 = TorqueLimits(np.ldexp(lim.lo, -el), np.ldexp(lim.hi, -el))
    return _Scaled(np.ldexp(A, -ea), np.ldexp(w, -fw), L1, fw - ea, fw - ea - el, el)


def _zonotope_normals(A: np.ndarray, lim: TorqueLimits):
    """Candidate facet normals of the active joints' zonotope, from the capability module."""
    try:
        zono = wrench_zonotope(A, lim)
    except RankDeficientError:
        return None
    out = []
    for nrm in zono.normals:  # both signs are in the list; the kernel tries both anyway
        v = tuple(float(x) for x in nrm)
        out.append((v, sum(x * x for x in v), ()))
    return out


def _minmax_closed_form(sc: _Scaled, active: np.ndarray) -> tuple[str, np.ndarray | None]:
    """The closed form on the scaled problem: ``("ok", tau1)``, ``("cone", None)`` or failure."""
    idx = np.flatnonzero(active)
    Aa = sc.A[:, idx]
    la, ha = sc.lim.lo[idx], sc.lim.hi[idx]
    cols = Aa.T.tolist()
    lo, hi, w = la.tolist(), ha.tolist(), sc.w.tolist()
    m = sc.A.shape[0]
    everyone = list(range(len(idx)))
    normals = _zonotope_normals(Aa, TorqueLimits(la, ha))
    ans = minmax.solve(cols, lo, hi, w, m, everyone, normals)
    if ans.status == minmax.FLAT and normals is not None:
        ans = minmax.solve(cols, lo, hi, w, m, everyone)  # every pair, not the distinct ones
    if ans.status == minmax.CONE:
        return "cone", None
    if ans.status != "ok":
        return "failed", None
    tau = np.zeros(sc.A.shape[1])
    tau[idx] = ans.tau
    return "ok", tau


def _pnorm(x: np.ndarray, p: float) -> float:
    big = float(np.max(np.abs(x)))
    if big == 0.0:
        return 0.0
    return big * float(np.sum((np.abs(x) / big) ** p)) ** (1.0 / p)


def _golden_section(phi, step: float, tol: float, max_eval: int = 400) -> tuple[float, int]:
    """Minimise ``phi(alpha)`` for ``alpha >= 0``: bracket by golden expansion, then shrink."""
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    a, fa = 0.0, phi(0.0)
    b, fb = step, phi(step)
    evals = 2
    if fb >= fa:
        lo, hi = 0.0, step
    else:
        c, fc = b + b / gr, phi(b + b / gr)
        evals += 1
        while fc < fb and evals < max_eval:
            a, b, fb = b, c, fc
            c = b + (b - a) / gr
            fc = phi(c)
            evals += 1
        lo, hi = a, c
    x1, x2 = hi - gr * (hi - lo), lo + gr * (hi - lo)
    f1, f2 = phi(x1), phi(x2)
    evals += 2
    while hi - lo > tol and evals < max_eval:
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - gr * (hi - lo)
            f1 = phi(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + gr * (hi - lo)
            f2 = phi(x2)
        evals += 1
        if not lo < x1 < x2 < hi:  # the bracket no longer shrinks in floating point
            break
    return (x1 if f1 < f2 else x2), evals


def pnorm_bfgs(
    A: np.ndarray,
    wrench: np.ndarray,
    lim: TorqueLimits,
    p: float = 50.0,
    perturbation: float = 5e-4,
    gradient_tol: float = 5e-4,
    line_search_tol: float = 1e-25,
    max_iter: int = 100,
    stall_rtol: float = 1e-12,
) -> BFGSResult:
    """The thesis's p-norm BFGS distribution (module docstring), implemented as described.

    Args:
        A: Full-row-rank wrench matrix ``(m, n)``.
        wrench: Required wrench ``(m,)``.
        lim: Torque limits.
        p: Norm exponent.
        perturbation: Forward-difference step of the gradient, in the units of ``v``.
        gradient_tol: Stop when the gradient's Euclidean norm is below this.
        line_search_tol: Golden-section bracket width at which a line search stops.
        max_iter: Largest number of BFGS iterations.
        stall_rtol: Also stop when an iteration lowers the objective by less than this
            fraction. With the thesis's perturbation the forward-difference gradient cannot
            resolve the sharp minimum of the 50-norm, so the gradient test alone is never
            met; the iterates stall a little above the optimum instead (the thesis's
            jaggedness).

    Returns:
        A :class:`BFGSResult`. A stall is not convergence: ``converged`` is False and
        ``reason`` names the stall (the thesis's settings always end that way).

    Raises:
        InvalidSettingError: ``p < 1``, NaN or a non-positive tolerance or perturbation.
        TorqueLimitError: A joint with a range on one side only (the p-norm of the ratios
            is then infinite on half of the null space; the method is defined for limits
            with both sides non-zero; locked joints, ``lo = hi = 0``, are allowed).
        RankDeficientError: ``A`` (the joints with a range) has rank below its rows.
    """
    A = _checks.wrench_matrix(A)
    m, n_all = A.shape
    wrench = _checks.vector(wrench, m, "wrench")
    lim = torque_limits(lim, n_all)
    p = _checks.setting(p, "the p-norm exponent p", low=1.0, strict=False)
    perturbation = _checks.setting(perturbation, "the BFGS perturbation")
    gradient_tol = _checks.setting(gradient_tol, "the BFGS gradient tolerance")
    line_search_tol = _checks.setting(line_search_tol, "the line-search tolerance")
    max_iter = _checks.count(max_iter, "the BFGS iteration limit")
    stall_rtol = _checks.setting(stall_rtol, "the stall tolerance", strict=False)
    moving = lim.hi > lim.lo
    one_sided = moving & ((lim.hi == 0.0) | (lim.lo == 0.0))
    if one_sided.any():
        i = int(np.flatnonzero(one_sided)[0])
        raise TorqueLimitError(
            f"the p-norm BFGS needs both torque limits of a joint non-zero (or both zero); "
            f"joint {i} has [{lim.lo[i]}, {lim.hi[i]}]"
        )
    tau_full = np.zeros(n_all)
    if not wrench.any():
        return BFGSResult(tau_full, 0, True)
    A = A[:, moving]
    lim = TorqueLimits(lim.lo[moving], lim.hi[moving])
    vt = np.linalg.svd(A)[2]
    V = vt[m:].T
    tau0 = pinv_torques(A, wrench)
    ref = float(np.max(lim.magnitude))

    def full(tau: np.ndarray) -> np.ndarray:
        out = tau_full.copy()
        out[moving] = tau
        return out

    def f(v: np.ndarray) -> float:
        return ref * _pnorm(lim.ratios(tau0 + V @ v), p)

    def grad(v: np.ndarray, fv: float) -> np.ndarray:
        g = np.empty(v.size)
        for j in range(v.size):
            e = v.copy()
            e[j] += perturbation
            g[j] = (f(e) - fv) / perturbation
        return g

    k = V.shape[1]
    v = np.zeros(k)
    if k == 0:
        return BFGSResult(full(tau0), 0, True)
    fv = f(v)
    if not math.isfinite(fv):
        return BFGSResult(full(tau0), 0, False, f"the p-norm objective is not finite ({fv})")
    g = grad(v, fv)
    H = np.eye(k)
    for it in range(max_iter):
        if np.linalg.norm(g) < gradient_tol:
            return BFGSResult(full(tau0 + V @ v), it, True)
        d = -H @ g
        if g @ d >= 0.0:
            H = np.eye(k)
            d = -g
        alpha, _ = _golden_section(
            lambda a, v=v, d=d: f(v + a * d), perturbation / np.linalg.norm(d), line_search_tol
        )
        v_new = v + alpha * d
        f_new = f(v_new)
        g_new = grad(v_new, f_new)
        s_k, y_k = v_new - v, g_new - g
        sy = float(s_k @ y_k)
        if sy > 1e-300:
            rho = 1.0 / sy
            I = np.eye(k)
            H = (I - rho * np.outer(s_k, y_k)) @ H @ (I - rho * np.outer(y_k, s_k))
            H += rho * np.outer(s_k, s_k)
        if fv - f_new <= stall_rtol * fv:
            best = v_new if f_new < fv else v
            gbest = g_new if f_new < fv else g
            if np.linalg.norm(gbest) < gradient_tol:
                return BFGSResult(full(tau0 + V @ best), it + 1, True)
            return BFGSResult(
                full(tau0 + V @ best), it + 1, False,
                f"stalled after {it + 1} iterations: the objective fell by less than "
                f"{stall_rtol:g} of itself with gradient norm {np.linalg.norm(gbest):.3g} "
                f">= {gradient_tol:g}",
            )  # fmt: skip
        v, fv, g = v_new, f_new, g_new
    converged = bool(np.linalg.norm(g) < gradient_tol)
    return BFGSResult(
        full(tau0 + V @ v), max_iter, converged,
        "" if converged else f"iteration limit {max_iter} reached",
    )  # fmt: skip


def _project(
    A: np.ndarray, tau: np.ndarray, wrench: np.ndarray, active: np.ndarray | None = None
) -> np.ndarray:
    """Least-norm correction of ``tau`` onto ``A tau = wrench`` (removes solver round-off).

    Only the ``active`` joints move (those with a torque range), so a locked joint keeps
    exactly zero torque.
    """
    if active is None:
        return tau + np.linalg.lstsq(A, wrench - A @ tau, rcond=None)[0]
    out = np.where(active, tau, 0.0)
    out[active] += np.linalg.lstsq(A[:, active], wrench - A @ out, rcond=None)[0]
    return out


def _snap(tau: np.ndarray, lim: TorqueLimits) -> np.ndarray:
    """Clip round-off past a bound: a torque beyond ``s lo`` or ``s hi`` by at most 1e-12 of
    the torque scale is set on it (``s`` the ratio of the joints whose limit is non-zero).

    A one-sided joint at its zero bound then has exactly zero torque, not ``-3e-17`` (which
    the gauge, correctly, counts as infinitely far outside a zero limit).
    """
    tol = 1e-12 * float(np.max(np.abs(tau), initial=0.0))
    limit = np.where(tau > 0.0, lim.hi, -lim.lo)
    finite = limit > 0.0
    s = float(np.max(np.abs(tau[finite]) / limit[finite], initial=0.0))
    lo, hi = s * lim.lo, s * lim.hi
    near = ((tau < lo) & (tau >= lo - tol)) | ((tau > hi) & (tau <= hi + tol))
    return np.where(near, np.clip(tau, lo, hi), tau)


def _solve_backend(backend: str, problem: QPProblem):
    try:
        solve = BACKENDS[backend]
    except KeyError:
        raise InvalidSettingError(
            f"unknown or unavailable back-end {backend!r}; available: {sorted(BACKENDS)}"
        ) from None
    return solve(problem)


def residual_ok(A: np.ndarray, tau: np.ndarray, w: np.ndarray, rtol: float = CHECK_RTOL) -> bool:
    """``A tau = w`` to ``rtol`` of the backward-error scale ``|A| |tau| + |w|`` (max norms).

    Relative to ``|w|`` alone the test fails for correct answers of an ill-conditioned ``A``
    (condition 1e10: ``|tau|`` is large and ``A tau`` carries its round-off).
    """
    r = float(np.max(np.abs(A @ tau - w), initial=0.0))
    scale = float(np.max(np.abs(A), initial=0.0)) * float(np.max(np.abs(tau), initial=0.0)) + float(
        np.max(np.abs(w), initial=0.0)
    )
    return r <= rtol * scale


def distribute(
    A: Any,
    wrench: Any,
    limits: Any,
    method: Method = "minmax",
    *,
    backend: str | None = None,
    strict: bool = False,
    regularisation: float = REGULARISATION,
    p: float = 50.0,
    perturbation: float = 5e-4,
    gradient_tol: float = 5e-4,
    line_search_tol: float = 1e-25,
    max_iter: int = 100,
) -> Distribution:
    """Joint torques that produce ``wrench`` with the wrench matrix ``A``.

    Every method but ``"pnorm_bfgs"`` (whose tolerances are absolute, in N m, as in the
    thesis) works on the problem scaled by powers of two, so the answer for ``c A`` is the
    answer for ``A`` divided by ``c`` for any ``c`` a float can hold.

    Args:
        A: Wrench matrix ``(m, n)``, one column per actuated joint.
        wrench: Required wrench ``(m,)``.
        limits: Torque limits (scalar, per joint, or ``(lower, upper)``; zero torque must
            be allowed; ``lower = upper = 0`` locks a joint).
        method: One of :data:`METHODS` (module docstring).
        backend: Solver back-end of ``"minmax"`` (``"zonotope"`` or any of
            :data:`~rppm_opt.problems.backends.BACKENDS`) or ``"qp"``;
            :data:`DEFAULT_BACKENDS` when ``None``.
        strict: Raise instead of returning a non-OPTIMAL status.
        regularisation: ``eps`` of ``"qp"``.
        p, perturbation, gradient_tol, line_search_tol, max_iter: ``"pnorm_bfgs"`` settings.

    Returns:
        A :class:`Distribution`.

    Raises:
        NotNumericError: ``A`` or ``wrench`` is not numbers (a string, a ragged list).
        ShapeError: Misshapen ``A`` or ``wrench``; a non-square ``A`` for
            ``"nonredundant"``.
        NonFiniteInputError: NaN or infinity in ``A`` or ``wrench``.
        TorqueLimitError: Invalid limits, or limits that exclude zero torque.
        InvalidSettingError: Unknown method or back-end, a setting out of range.
        InfeasibleWrenchError, RankDeficientError, SolverError: With ``strict=True``.
    """
    A = _checks.wrench_matrix(A)
    m, n = A.shape
    w = _checks.vector(wrench, m, "wrench")
    lim = torque_limits(limits, n)
    lim.require_zero()
    if not isinstance(method, str) or method not in METHODS:
        raise InvalidSettingError(f"unknown distribution method {method!r}; use one of {METHODS}")
    if method == "nonredundant" and m != n:
        nonredundant_torques(A, w)  # raises the ShapeError
    default_backend = backend is None
    if method in DEFAULT_BACKENDS:
        backend = backend or DEFAULT_BACKENDS[method]
        if backend != "zonotope" and backend not in BACKENDS:
            raise InvalidSettingError(
                f"unknown or unavailable back-end {backend!r}; available: "
                f"{['zonotope', *sorted(BACKENDS)]}"
            )
        if method == "qp" and backend in ("zonotope", "scipy"):
            raise InvalidSettingError(f"the {backend!r} back-end solves the min-max LP only")
    elif backend is not None:
        raise InvalidSettingError(f"method {method!r} takes no back-end, got {backend!r}")
    if method == "qp":
        regularisation = _checks.setting(regularisation, "the qp regularisation")
    if method == "pnorm_bfgs":
        p = _checks.setting(p, "the p-norm exponent p", low=1.0, strict=False)
        perturbation = _checks.setting(perturbation, "the BFGS perturbation")
        gradient_tol = _checks.setting(gradient_tol, "the BFGS gradient tolerance")
        line_search_tol = _checks.setting(line_search_tol, "the line-search tolerance")
        max_iter = _checks.count(max_iter, "the BFGS iteration limit")

    t0 = time.perf_counter()
    if not w.any():  # zero wrench: zero torques are every method's (unique) answer
        return _finish(A, w, lim, np.zeros(n), Status.OPTIMAL, 1.0, None, t0, method,
                       backend if method == "qp" else None, strict, "")  # fmt: skip
    moving = lim.hi > lim.lo
    active = moving & np.any(A != 0.0, axis=0)
    sc = _scaled(A, w, lim)
    if _checks.rank(sc.A[:, active]) < m:
        tau = np.zeros(n)
        if active.any():  # least squares of the scaled problem, scaled back
            tau[active] = np.linalg.lstsq(sc.A[:, active], sc.w, rcond=None)[0]
            with np.errstate(over="ignore"):
                tau = np.ldexp(tau, sc.tau_exp)
            if not np.isfinite(tau).all():  # beyond the float range: no torque to report
                tau = np.zeros(n)
        return _finish(
            A, w, lim, tau, Status.SINGULAR, 0.0, None, t0, method, None, strict,
            f"the {m}x{n} wrench matrix (joints with a torque range) has rank "
            f"{_checks.rank(sc.A[:, active])} < {m}",
        )  # fmt: skip

    iterations: int | None = None
    used: str | None = None
    status = Status.OPTIMAL
    message = ""
    if method == "pnorm_bfgs":
        res = pnorm_bfgs(A, w, lim, p, perturbation, gradient_tol, line_search_tol, max_iter)
        tau, iterations = res.tau, res.iterations
        if not res.converged:
            status, message = Status.ITERATION_LIMIT, res.reason
        return _finish(A, w, lim, tau, status, 1.0, iterations, t0, method, None, strict, message)
    if method == "nonredundant":
        tau1 = nonredundant_torques(sc.A, sc.w)
    elif method == "pinv":
        tau1 = pinv_torques(sc.A, sc.w)
    elif method == "minmax" and backend == "zonotope":
        kind, tau1 = _minmax_closed_form(sc, active)
        if kind == "cone":
            return _finish(
                A, w, lim, np.zeros(n), Status.INFEASIBLE, 0.0, None, t0, method, None, strict,
                f"the wrench {w.tolist()} is outside the cone of the reachable set: no "
                "scaled copy of it is reachable (best reachable scale 0)",
            )  # fmt: skip
        if tau1 is None:  # the closed form could not place the torques: cross-check by LP
            backend = "highs" if "highs" in BACKENDS else "scipy"
    if method in ("minmax", "qp") and backend != "zonotope":
        Aa = sc.A[:, active]
        # the optimum scales with the wrench (torques 2^-k tau, the same ratio s): give the
        # back-end a wrench whose least-squares torques are of the size of the limits, so
        # that the torques, s and the QP's weights eps / limit^2 are all O(1) (scaling the
        # limits up instead left weights of 1e-16 against torques of 1e7, on which HiGHS's
        # QP hung or died of a floating-point exception)
        ls = np.linalg.lstsq(Aa, sc.w, rcond=None)[0]
        k = minmax.normalise(float(np.max(np.abs(ls)))) - minmax.normalise(
            float(np.max(sc.lim.magnitude[active]))
        )
        la = TorqueLimits(sc.lim.lo[active], sc.lim.hi[active])
        wk = np.ldexp(sc.w, -k)
        problem = (
            minmax_problem(Aa, wk, la)
            if method == "minmax"
            else qp_problem(Aa, wk, la, regularisation)
        )
        res = _solve_backend(backend, problem)
        if default_backend and method == "qp":  # the default failed: the other QP solvers
            for other in QP_FALLBACKS:
                if res.found:
                    break
                if other in BACKENDS:
                    backend, res = other, _solve_backend(other, problem)
        used, iterations = backend, res.iterations
        if not res.found:
            if _minmax_closed_form(sc, active)[0] == "cone":  # the same feasible set
                return _finish(
                    A, w, lim, np.zeros(n), Status.INFEASIBLE, 0.0, iterations, t0, method,
                    used, strict, f"the wrench {w.tolist()} is outside the cone of the "
                    "reachable set (the LP is infeasible): best reachable scale 0",
                )  # fmt: skip
            return _finish(
                A, w, lim, np.zeros(n), Status.SOLVER_FAILURE, 0.0, iterations, t0,
                method, used, strict, f"back-end {backend!r} failed: {res.message}",
            )  # fmt: skip
        tau1 = np.zeros(n)
        tau1[active] = np.ldexp(res.x[: int(active.sum())], k)
        tau1 = _snap(_project(sc.A, tau1, sc.w, active), sc.lim)
    return _finish_scaled(sc, A, w, lim, tau1, iterations, t0, method, used, strict)


def _finish_scaled(
    sc: _Scaled,
    A: np.ndarray,
    w: np.ndarray,
    lim: TorqueLimits,
    tau1: np.ndarray,
    iterations: int | None,
    t0: float,
    method: str,
    backend: str | None,
    strict: bool,
) -> Distribution:
    """Check the answer of the scaled problem, scale it back and package it."""
    if not (np.isfinite(tau1).all() and residual_ok(sc.A, tau1, sc.w)):
        return _finish(
            A, w, lim, np.zeros(A.shape[1]), Status.SOLVER_FAILURE, 0.0, iterations, t0, method,
            backend, strict, f"the torques do not produce the wrench {w.tolist()} "
            f"(method {method!r}, back-end {backend!r})",
        )  # fmt: skip
    r1 = sc.lim.ratio(tau1)
    ratio = minmax.ldexp(r1, sc.ratio_exp) if math.isfinite(r1) else math.inf
    if ratio <= 1.0 + CHECK_RTOL:
        tau = np.ldexp(tau1, sc.tau_exp)
        return _package(lim, tau, ratio, Status.OPTIMAL, 1.0, iterations, t0, method, backend)
    if math.isinf(r1) or r1 == 0.0:
        scale, tau = 0.0, np.zeros(A.shape[1])
    else:
        scale = minmax.ldexp(1.0 / r1, -sc.ratio_exp)
        tau = np.ldexp(tau1 / r1, sc.lim_exp)  # the torques of scale * w
        if scale == 0.0:
            tau = np.zeros(A.shape[1])
    result = _package(lim, tau, lim.ratio(tau), Status.INFEASIBLE, scale, iterations, t0,
                      method, backend)  # fmt: skip
    if strict:
        raise InfeasibleWrenchError(
            f"the wrench {w.tolist()} is beyond reach by method {method!r}: torque ratio "
            f"{ratio:.6g}; best reachable scale {scale:.6g}"
        )
    return result


def _package(
    lim: TorqueLimits,
    tau: np.ndarray,
    ratio: float,
    status: Status,
    scale: float,
    iterations: int | None,
    t0: float,
    method: str,
    backend: str | None,
) -> Distribution:
    ratios = lim.ratios(tau)
    at_limit = (
        tuple(int(i) for i in np.flatnonzero(ratios >= ratio * (1.0 - 1e-6)))
        if ratio > 0.0 and math.isfinite(ratio)
        else ()
    )
    return Distribution(
        tau=tau,
        max_ratio=ratio,
        status=status,
        scale=scale,
        joints_at_limit=at_limit,
        iterations=iterations,
        solve_time=time.perf_counter() - t0,
        method=method,
        backend=backend,
    )


def _finish(
    A: np.ndarray,
    w: np.ndarray,
    lim: TorqueLimits,
    tau: np.ndarray,
    status: Status,
    scale: float,
    iterations: int | None,
    t0: float,
    method: str,
    backend: str | None,
    strict: bool,
    message: str,
) -> Distribution:
    """Check, scale and package a distribution of the unscaled problem; raise in strict mode."""
    ratio = lim.ratio(tau)
    if status in (Status.OPTIMAL, Status.ITERATION_LIMIT):
        if not (np.isfinite(tau).all() and residual_ok(A, tau, w)):
            status, message = Status.SOLVER_FAILURE, "the torques do not produce the wrench"
            tau, ratio, scale = np.zeros_like(w, shape=A.shape[1]), 0.0, 0.0
        elif ratio > 1.0 + CHECK_RTOL:
            status, scale = Status.INFEASIBLE, (0.0 if math.isinf(ratio) else 1.0 / ratio)
            tau = tau * scale if scale > 0.0 else np.zeros_like(tau)
            message = (
                f"the wrench {w.tolist()} is beyond reach by method {method!r}: torque ratio "
                f"{ratio:.6g}; best reachable scale {scale:.6g}"
            )
            ratio = lim.ratio(tau)
    result = _package(lim, tau, ratio, status, scale, iterations, t0, method, backend)
    if strict:
        if status is Status.INFEASIBLE:
            raise InfeasibleWrenchError(message)
        if status is Status.SINGULAR:
            raise RankDeficientError(message)
        if status is Status.SOLVER_FAILURE:
            raise SolverError(message)
    return result
