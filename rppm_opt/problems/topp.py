"""Time-optimal path following (TOPP) with the actuator torques as variables.

Along a geometric path ``x(s)``, ``s`` in ``[0, 1]``, the required platform wrench is affine
in the path acceleration ``a = sddot`` and in ``b = sdot^2``::

    w(s) = m(s) a + c(s) b + g(s),     A(s) tau = w,     lo <= tau <= hi,

with ``m = M x'``, ``c = M x'' + h(x, x')`` (``h`` quadratic in the twist) and ``g`` what does
not depend on the motion (a payload wrench). Minimising the traversal time::

    T = int_0^1 ds / sqrt(b(s))

is a convex problem in ``(a, b, tau)`` (Verscheure, Demeulenaere, Swevers, De Schutter and
Diehl, "Time-optimal path tracking for robots: a convex optimization approach", IEEE TAC
54(10), 2009). On a grid ``s_0 < ... < s_N`` with ``a`` constant on each interval and ``b``
linear (``b_{i+1} = b_i + 2 (s_{i+1} - s_i) a_i``), each interval takes
``2 (s_{i+1} - s_i) / (sqrt(b_i) + sqrt(b_{i+1}))``; with ``e_i <= sqrt(b_i)`` and
``d_i >= 1 / (e_i + e_{i+1})`` written as second-order cones::

    minimise  sum_i 2 (s_{i+1} - s_i) d_i
    s.t.      e_i^2 <= b_i,   d_i (e_i + e_{i+1}) >= 1,   b_{i+1} - b_i = 2 (s_{i+1} - s_i) a_i,
              m(s_j) a_i + c(s_j) b_j + g(s_j) = A(s_j) tau_{i,j},  lo <= tau_{i,j} <= hi,
              j in {i, i + 1},

a second-order cone program solved by Clarabel to its global optimum (:func:`solve_topp`).
The dynamics are imposed at both ends of each interval with that interval's acceleration
(toppra's "interpolation" discretisation), so the profile meets them at every grid point
from both sides.

The amplifiers add a voltage range. With the motor law through the gearhead,
``V = N K_emf qdot + R tau / (N K_T)`` and ``qdot = q'(s) sdot``, so::

    |k_v q'_j(s) sdot + k_t tau_j| <= V_max,

linear in ``sdot``, not in ``b = sdot^2``: the problem is no longer convex.
:func:`solve_topp_nlp` solves it with CasADi's Opti and IPOPT in the variables
``(sdot, a, tau)``, started from the convex solution without the voltage range.

Where the problem is infeasible the result says where: :func:`limit_curve` gives, at every
grid point, the interval of ``b`` that the torque limits allow (the zonotope facets
``F(s) w <= h(s)`` of :mod:`rppm_opt.problems.capability` reduce it to a two-variable LP in
closed form); a point whose interval is empty cannot be passed at any speed.
"""

from __future__ import annotations

import enum
import numbers
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sp

from rppm_opt.errors import NonFiniteInputError, NotNumericError, ShapeError
from rppm_opt.problems.capability import zonotope_batch
from rppm_opt.problems.limits import TorqueLimits, torque_limits

__all__ = [
    "IPOPT_OPTIONS",
    "LimitCurve",
    "MotionStatus",
    "PathDynamics",
    "SolverStats",
    "TOPPResult",
    "VoltageRange",
    "ipopt_status",
    "limit_curve",
    "solve_topp",
    "solve_topp_nlp",
    "torque_box",
]

#: IPOPT options of every NLP here: quiet (nothing reaches stdout), bounded iterations.
IPOPT_OPTIONS = {
    "print_time": False,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.max_iter": 1000,
    "ipopt.tol": 1e-8,
}


class MotionStatus(enum.StrEnum):
    """Outcome of a motion problem."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration_limit"
    SOLVER_ERROR = "solver_error"


@dataclass(frozen=True)
class SolverStats:
    """How a solve went: back-end, iterations, wall times (s) and its own status text."""

    solver: str
    iterations: int
    solve_time: float
    build_time: float = 0.0
    return_status: str = ""


@dataclass(frozen=True, eq=False)
class VoltageRange:
    """The amplifiers' range through the motor law ``V = k_v qdot + k_t tau``.

    Attributes:
        volts_per_rad_s: ``k_v = N K_emf`` per actuated joint, V s/rad.
        volts_per_nm: ``k_t = R / (N K_T)`` per actuated joint, V/(N m).
        limit: ``V_max``, V (the command range is ``[-V_max, V_max]``).
    """

    volts_per_rad_s: np.ndarray
    volts_per_nm: np.ndarray
    limit: float

    @classmethod
    def uniform(cls, volts_per_rad_s: float, volts_per_nm: float, limit: float, n: int):
        """The same motor law on ``n`` joints."""
        return cls(np.full(n, float(volts_per_rad_s)), np.full(n, float(volts_per_nm)), limit)

    def voltage(self, qdot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Voltages of joint rates and torques (arrays broadcast over leading axes)."""
        return self.volts_per_rad_s * qdot + self.volts_per_nm * tau

    def scaled(self, factor: float) -> VoltageRange:
        """The same law with ``V_max`` multiplied by ``factor``."""
        return VoltageRange(self.volts_per_rad_s, self.volts_per_nm, self.limit * factor)


def torque_box(limits: TorqueLimits, voltage: VoltageRange | None, qdot: np.ndarray):
    """Torques allowed at joint rates ``qdot``: the limits cut by the voltage range.

    Returns:
        ``(lo, hi)`` arrays broadcast like ``qdot``; ``lo > hi`` where no torque is allowed.
    """
    lo = np.broadcast_to(limits.lo, np.shape(qdot)).astype(float)
    hi = np.broadcast_to(limits.hi, np.shape(qdot)).astype(float)
    if voltage is None:
        return lo, hi
    emf = voltage.volts_per_rad_s * qdot
    return (
        np.maximum(lo, (-voltage.limit - emf) / voltage.volts_per_nm),
        np.minimum(hi, (voltage.limit - emf) / voltage.volts_per_nm),
    )


@dataclass(frozen=True, eq=False)
class PathDynamics:
    """The dynamics of a path on a grid: ``w = m a + c b + g`` and ``A tau = w``.

    Attributes:
        s: ``(N + 1,)`` strictly increasing grid of the path parameter.
        m, c, g: ``(N + 1, k)`` coefficients of ``sddot``, ``sdot^2`` and the constant term.
        A: ``(N + 1, k, n)`` wrench matrices.
        rate: ``(N + 1, n)`` actuated joint rates per unit ``sdot`` (``dq/ds``); needed
            only with a voltage range.
        m_left, c_left: the coefficients as limits from below (``None``: the same as
            ``m``, ``c``); they differ at a path's breakpoints, where its curvature jumps.
            The end of each interval uses them.
        g_left: the constant term as a limit from below (``None``: ``g``); it differs where
            a bearing's friction changes sign with the path's direction (a reversal).
        viscous: ``(N + 1, k)`` wrench per unit ``sdot`` (``None``: none), the passive
            bearings' viscous friction along the path, ``J_p^T B_p J_p x'``: the full
            wrench is ``m a + c b + viscous sdot + g``.
    """

    s: np.ndarray
    m: np.ndarray
    c: np.ndarray
    g: np.ndarray
    A: np.ndarray
    rate: np.ndarray | None = None
    m_left: np.ndarray | None = None
    c_left: np.ndarray | None = None
    g_left: np.ndarray | None = None
    viscous: np.ndarray | None = None

    def __post_init__(self) -> None:
        s = np.asarray(self.s, dtype=float)
        if s.ndim != 1 or s.size < 2:
            raise ShapeError(f"the grid needs at least 2 points, got shape {s.shape}")
        if np.any(np.diff(s) <= 0):
            k = int(np.flatnonzero(np.diff(s) <= 0)[0])
            raise ShapeError(f"the grid must increase strictly; s[{k}] = {s[k]}, next {s[k + 1]}")
        A = np.asarray(self.A, dtype=float)
        if A.ndim != 3 or A.shape[0] != s.size or A.shape[1] not in (2, 3):
            raise ShapeError(f"A must have shape ({s.size}, 2 or 3, n), got {A.shape}")
        k = A.shape[1]
        out = {"s": s, "A": A}
        for name in ("m", "c", "g", "m_left", "c_left", "g_left"):
            if getattr(self, name) is None:
                out[name] = out[name[0]]
                continue
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (s.size, k):
                raise ShapeError(f"{name} must have shape ({s.size}, {k}), got {v.shape}")
            out[name] = v
        if self.viscous is None:
            out["viscous"] = np.zeros((s.size, k))
        else:
            v = np.asarray(self.viscous, dtype=float)
            if v.shape != (s.size, k):
                raise ShapeError(f"viscous must have shape ({s.size}, {k}), got {v.shape}")
            out["viscous"] = v
        if self.rate is not None:
            r = np.asarray(self.rate, dtype=float)
            if r.shape != (s.size, A.shape[2]):
                raise ShapeError(f"rate must have shape ({s.size}, {A.shape[2]}), got {r.shape}")
            out["rate"] = r
        for name, v in out.items():
            bad = ~np.isfinite(v)
            if bad.any():
                i = int(np.argwhere(bad)[0][0])
                raise NonFiniteInputError(
                    f"path dynamics {name} is not finite at grid point {i} (s = {s[i]:.6g}); "
                    "a singular or unreachable pose on the path?"
                )
        for name, v in out.items():
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    @property
    def size(self) -> int:
        """Number of grid points ``N + 1``."""
        return self.s.size

    @property
    def n(self) -> int:
        """Number of actuated joints."""
        return self.A.shape[2]

    def coefficients(self, end: int, pts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(m, c, g)`` at grid points ``pts`` for the start (0) or end (1) of an interval."""
        if end == 0:
            return self.m[pts], self.c[pts], self.g[pts]
        return self.m_left[pts], self.c_left[pts], self.g_left[pts]

    def wrench(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``(N + 1, k)`` required wrenches for accelerations ``a`` and ``b = sdot^2``."""
        b = np.asarray(b)
        sd = np.sqrt(np.maximum(b, 0.0))[:, None]
        return self.m * np.asarray(a)[:, None] + self.c * b[:, None] + self.viscous * sd + self.g

    def viscous_torque(self, drives=None) -> np.ndarray | None:
        """``(N + 1, n)`` torque per unit ``sdot`` that the viscous friction takes off the
        limits: the drives' ``b (dq/ds)`` (``drives``, N m s/rad per joint) plus a torque
        ``t_v`` with ``A t_v = viscous`` (least squares; any solution serves, since the rest
        of the torques stay free in ``A``'s null space). ``None`` when there is none.

        The distributed torques are then ``tau = tau' + t_v sdot`` with ``A tau' = m a + c b
        + g``: the bearings' viscous wrench becomes a term linear in ``sdot`` on the torques,
        like the drives' own.
        """
        out = np.zeros((np.size(self.s), self.A.shape[2]))
        any_ = False
        if drives is not None and np.any(np.asarray(drives) != 0):
            if self.rate is None:
                raise ShapeError("viscous friction needs the joint rates dq/ds (PathDynamics.rate)")
            out += np.asarray(drives, float)[None, :] * self.rate
            any_ = True
        if np.any(self.viscous != 0):
            out += PathDynamics.bearing_torque(self)
            any_ = True
        return out if any_ else None

    def bearing_torque(self) -> np.ndarray:
        """``(N + 1, n)`` least-squares ``t_v`` with ``A t_v = viscous`` at every grid point."""
        if not np.any(self.viscous != 0):
            return np.zeros((np.size(self.s), self.A.shape[2]))
        return np.einsum("njk,nk->nj", np.linalg.pinv(self.A), self.viscous)


@dataclass(frozen=True, eq=False)
class LimitCurve:
    """The speeds the torque limits allow at each grid point: ``b_lo <= sdot^2 <= b_hi``.

    Attributes:
        s: grid.
        b_lo, b_hi: bounds of ``b = sdot^2`` (``b_hi`` may be ``inf``); empty where
            ``b_lo > b_hi``.
        singular: grid points whose wrench matrix is rank deficient (no facets).
    """

    s: np.ndarray
    b_lo: np.ndarray
    b_hi: np.ndarray
    singular: np.ndarray

    @property
    def sdot_max(self) -> np.ndarray:
        """The limit curve ``sqrt(b_hi)`` (0 where the point cannot be passed)."""
        ok = (self.b_hi >= self.b_lo) & ~self.singular
        return np.where(ok, np.sqrt(np.maximum(self.b_hi, 0.0)), 0.0)

    @property
    def feasible(self) -> np.ndarray:
        """Grid points that some speed passes."""
        return (self.b_hi >= self.b_lo) & ~self.singular


def limit_curve(dyn: PathDynamics, limits: Any) -> LimitCurve:
    """The interval of ``b = sdot^2`` that admits some ``a`` at each grid point (closed form).

    With the zonotope facets ``F w <= h`` the constraints read ``alpha a + beta b <= r``
    (``alpha = F m``, ``beta = F c``, ``r = h - F g``); eliminating ``a`` pairs every lower
    bound on ``a`` with every upper bound, which leaves linear bounds on ``b``.
    """
    lim = torque_limits(limits, dyn.n)
    N1 = dyn.size
    b_lo = np.zeros(N1)
    b_hi = np.full(N1, np.inf)
    Z = zonotope_batch(dyn.A, lim)
    singular = ~Z.ok
    for i in np.flatnonzero(Z.ok):
        F, h = Z.normals[i][Z.valid[i]], Z.offsets[i][Z.valid[i]]
        alpha, beta, r = F @ dyn.m[i], F @ dyn.c[i], h - F @ dyn.g[i]
        scale = max(float(np.max(np.abs(alpha))), 1e-300)
        up = alpha > 1e-12 * scale
        down = alpha < -1e-12 * scale
        flat = ~(up | down)
        # pair (p lower on a, q upper on a): kappa b + rho <= 0
        kappa = (-beta[down] / alpha[down])[:, None] + (beta[up] / alpha[up])[None, :]
        rho = (r[down] / alpha[down])[:, None] - (r[up] / alpha[up])[None, :]
        kappa = np.concatenate([kappa.ravel(), beta[flat]])
        rho = np.concatenate([rho.ravel(), -r[flat]])
        tol = 1e-12 * max(float(np.max(np.abs(rho), initial=0.0)), 1.0)
        pos, neg, zero = kappa > tol, kappa < -tol, np.abs(kappa) <= tol
        if np.any(rho[zero] > tol):
            b_lo[i], b_hi[i] = np.inf, -np.inf
            continue
        b_hi[i] = float(np.min(-rho[pos] / kappa[pos], initial=np.inf))
        b_lo[i] = max(0.0, float(np.max(-rho[neg] / kappa[neg], initial=0.0)))
    return LimitCurve(dyn.s, b_lo, b_hi, singular)


@dataclass(frozen=True, eq=False)
class TOPPResult:
    """A time-optimal parametrisation ``s(t)`` of a path, and how it was found.

    Attributes:
        status: :class:`MotionStatus`.
        message: what went wrong, and where along the path (empty when optimal).
        s: ``(N + 1,)`` grid.
        b: ``(N + 1,)`` ``sdot^2`` at the grid points.
        a: ``(N,)`` ``sddot`` on each interval (constant there).
        tau: ``(N + 1, n)`` joint torques (at the last point, those of the last interval).
        voltages: ``(N + 1, n)`` motor voltages (``None`` without a voltage range).
        t: ``(N + 1,)`` time at each grid point.
        duration: traversal time, s (``inf`` unless optimal).
        infeasible_at: ``s`` where the path cannot be followed (``None`` if it can).
        stats: solver statistics.
    """

    status: MotionStatus
    message: str
    s: np.ndarray
    b: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    voltages: np.ndarray | None
    t: np.ndarray
    duration: float
    infeasible_at: float | None
    stats: SolverStats
    extras: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is MotionStatus.OPTIMAL

    @property
    def sdot(self) -> np.ndarray:
        """Path speed at the grid points."""
        return np.sqrt(np.maximum(self.b, 0.0))


def _times(s: np.ndarray, b: np.ndarray) -> np.ndarray:
    root = np.sqrt(np.maximum(b, 0.0))
    dt = 2.0 * np.diff(s) / np.maximum(root[:-1] + root[1:], 1e-300)
    return np.concatenate([[0.0], np.cumsum(dt)])


def _boundary(sdot, name: str) -> float:
    if isinstance(sdot, bool) or not isinstance(sdot, numbers.Real):
        raise NotNumericError(f"{name} path speed must be a number, got {sdot!r}")
    v = float(sdot)
    if not np.isfinite(v * v) or v < 0:
        raise NonFiniteInputError(f"{name} path speed must be finite and >= 0, got {sdot}")
    return v


def _diagnose(dyn: PathDynamics, lim: TorqueLimits, b0: float, bN: float) -> tuple[float, str]:
    """Where and why the torque-limited problem has no solution."""
    curve = limit_curve(dyn, lim)
    if curve.singular.any():
        i = int(np.flatnonzero(curve.singular)[0])
        return float(dyn.s[i]), (
            f"the wrench matrix loses rank at s = {dyn.s[i]:.4g} (grid point {i}): "
            "the path passes a singularity"
        )
    Z = zonotope_batch(dyn.A, lim)
    nw = np.einsum("nkm,nm->nk", Z.normals, dyn.g)
    with np.errstate(divide="ignore", invalid="ignore"):
        static = np.where(Z.valid & (Z.offsets > 0), nw / Z.offsets, -np.inf).max(axis=1)
    if (
        (np.any(static > 1 + 1e-9) and not curve.feasible.all())
        or static[0] > 1 + 1e-9
        or (static[-1] > 1 + 1e-9)
    ):
        i = int(np.flatnonzero(static > 1 + 1e-9)[0])
        return float(dyn.s[i]), (
            f"the torque limits cannot hold the load {np.round(dyn.g[i], 4).tolist()} at rest "
            f"at s = {dyn.s[i]:.4g} (grid point {i}; min-max torque ratio {static[i]:.3g})"
        )
    if not curve.feasible.all():
        i = int(np.flatnonzero(~curve.feasible)[0])
        return float(dyn.s[i]), (
            f"no speed satisfies the torque limits at s = {dyn.s[i]:.4g} (grid point {i}): "
            "the limits cannot hold the static load there"
        )
    if b0 > curve.b_hi[0] * (1 + 1e-9):
        return 0.0, (
            f"the start speed {np.sqrt(b0):.4g} exceeds the limit curve "
            f"{np.sqrt(curve.b_hi[0]):.4g} at s = 0"
        )
    if bN > curve.b_hi[-1] * (1 + 1e-9):
        return 1.0, (
            f"the end speed {np.sqrt(bN):.4g} exceeds the limit curve "
            f"{np.sqrt(curve.b_hi[-1]):.4g} at s = 1"
        )
    i = int(np.argmin(curve.b_hi))
    return float(dyn.s[i]), (
        f"the boundary speeds cannot be joined within the torque limits (the limit curve is "
        f"lowest, sdot = {np.sqrt(curve.b_hi[i]):.4g}, at s = {dyn.s[i]:.4g})"
    )


def _empty(dyn: PathDynamics, status, message, where, stats) -> TOPPResult:
    N1, n = dyn.size, dyn.n
    nan = np.full(N1, np.nan)
    return TOPPResult(
        status,
        message,
        dyn.s,
        nan,
        np.full(N1 - 1, np.nan),
        np.full((N1, n), np.nan),
        None,
        nan.copy(),
        np.inf,
        where,
        stats,
    )


def solve_topp(
    dyn: PathDynamics,
    limits: Any,
    sdot_start: float = 0.0,
    sdot_end: float = 0.0,
    sdot_max: float | None = None,
    viscous=None,
    sdot_ref=None,
    passes: int = 3,
    point_scale=None,
    interior=None,
) -> TOPPResult:
    """Minimum-time parametrisation under torque limits: the SOCP, solved by Clarabel.

    Viscous friction (``viscous``, the drives' ``b`` in N m s/rad) adds ``b qdot = b
    (dq/ds) sdot`` to each joint's torque: linear in ``sdot``, not in the problem's ``b =
    sdot^2``, so not convex as it stands. It enters conservatively through the tangent of
    the concave ``sqrt``: ``sdot = sqrt(b) <= (u + b / u) / 2`` for any ``u > 0``, exact at
    ``b = u^2``. A joint's viscous torque is bounded by that line on the side of the limit
    it pushes towards, and on the other side (where the friction helps, braking) by the
    cone variable ``e <= sqrt(b)`` that the time objective already uses, so every solution
    keeps ``lo <= tau + b qdot <= hi`` exactly. The tangents are taken at
    ``sdot_ref``, or (by default) at the solution of the previous of ``passes`` solves,
    the first without viscous friction; the bound tightens to the exact one as they agree.
    The bearings' viscous wrench (``dyn.viscous``, linear in ``sdot`` too) becomes a torque
    the same way: ``tau = tau' + t_v sdot`` with ``A t_v = dyn.viscous``
    (:meth:`PathDynamics.viscous_torque`), so ``A tau' = m a + c b + g`` and the limits
    bound ``tau' + (t_v + b dq/ds) sdot``, with the same tangents; the torques returned are
    ``tau``. :func:`solve_topp_nlp` takes viscous friction exactly.

    Args:
        dyn: the path's dynamics on its grid (``dyn.rate`` needed with ``viscous``).
        limits: torque limits (scalar, per joint or ``(lower, upper)``).
        sdot_start, sdot_end: boundary path speeds (non-zero allowed).
        sdot_max: optional cap on the path speed.
        viscous: ``(n,)`` viscous friction of each joint, N m s/rad (None: none).
        sdot_ref: ``(N + 1,)`` speeds at which to take the tangents (None: iterate).
        passes: solves when iterating the tangents (the first without viscous friction).
        point_scale: ``(N + 1,)`` factors in ``(0, 1]`` that scale the limits about their
            centre at each grid point (None: the limits everywhere); a planner tightens
            only where its check between grid points found them overstepped.
        interior: ``(idx, dyn_e)``: more constraint points inside the intervals ``idx``
            (``(E,)``), ``dyn_e`` the path's dynamics at them (a :class:`PathDynamics`, or
            any object with its arrays ``s m c g A rate viscous`` at the ``E`` points). With ``a``
            constant on an interval, ``b = b_i + 2 a_i (s - s_i)`` is linear inside it, so
            the torque limits hold exactly at those points too (a planner adds the points
            its check between grid points found overstepped).

    Returns:
        A :class:`TOPPResult`; infeasible problems carry where and why.
    """
    ps = _point_scale(point_scale, dyn.size)
    visc = None if viscous is None else np.broadcast_to(np.asarray(viscous, float), (dyn.n,))
    cv = dyn.viscous_torque(visc)  # drives' and bearings' viscous torque per unit sdot
    inner = _interior(dyn, interior, visc)
    if cv is not None and sdot_ref is None:
        res = _solve_topp(dyn, limits, sdot_start, sdot_end, sdot_max, None, None, ps, inner)
        for _ in range(max(passes, 2) - 1):
            if not res.ok:
                return res
            res = _solve_topp(dyn, limits, sdot_start, sdot_end, sdot_max, cv, np.sqrt(res.b),
                              ps, inner)  # fmt: skip
        return res
    return _solve_topp(dyn, limits, sdot_start, sdot_end, sdot_max, cv, sdot_ref, ps, inner)


def _interior(dyn: PathDynamics, interior, visc):
    """``(idx, pe, cv_e)`` of the constraint points inside intervals (checked), or None."""
    if interior is None:
        return None
    e_idx, pe = interior
    e_idx = np.asarray(e_idx, dtype=int)
    E = np.size(pe.s)
    if e_idx.shape != (E,) or np.any(e_idx < 0) or np.any(e_idx >= dyn.size - 1):
        raise ShapeError(f"interior: {E} points need as many interval indices")
    if np.any(pe.s <= dyn.s[e_idx]) or np.any(pe.s >= dyn.s[e_idx + 1]):
        raise ShapeError("interior: every point must lie strictly inside its interval")
    cv_e = PathDynamics.viscous_torque(pe, visc)
    return e_idx, pe, np.zeros((E, dyn.n)) if cv_e is None else cv_e


def _point_scale(point_scale, size: int) -> np.ndarray | None:
    """``(size,)`` factors in ``(0, 1]``, or None."""
    if point_scale is None:
        return None
    f = np.asarray(point_scale, dtype=float)
    if f.shape != (size,) or not np.all((f > 0) & (f <= 1)):
        raise ShapeError(f"point_scale must be {size} factors in (0, 1], got shape {f.shape}")
    return f


def _point_limits(lim: TorqueLimits, ps, pts) -> tuple[np.ndarray, np.ndarray]:
    """``(len(pts), n)`` lower and upper limits at grid points ``pts``."""
    lo, hi = np.tile(lim.lo, (len(pts), 1)), np.tile(lim.hi, (len(pts), 1))
    if ps is None:
        return lo, hi
    c, f = lim.centre, ps[pts][:, None]
    return c + (lo - c) * f, c + (hi - c) * f


def _solve_topp(dyn, limits, sdot_start, sdot_end, sdot_max, cv, sdot_ref,
                ps=None, interior=None) -> TOPPResult:  # fmt: skip
    """One SOCP; ``cv``: ``(N + 1, n)`` viscous torque per unit ``sdot`` (tangents at
    ``sdot_ref``), ``None``: no viscous friction in this pass; ``interior``: ``(idx, pe,
    cv_e)``, constraint points inside intervals ``idx`` (their dynamics ``pe``)."""
    import clarabel

    lim = torque_limits(limits, dyn.n)
    b0 = _boundary(sdot_start, "start") ** 2
    bN = _boundary(sdot_end, "end") ** 2
    t_build = time.perf_counter()
    N = dyn.size - 1
    n, k = dyn.n, dyn.A.shape[1]
    ds = np.diff(dyn.s)
    ib = np.arange(N + 1)
    ie = N + 1 + np.arange(N + 1)
    idd = 2 * N + 2 + np.arange(N)
    ia = 3 * N + 2 + np.arange(N)
    it0 = 4 * N + 2 + np.arange(N * n).reshape(N, n)
    it1 = it0 + N * n
    nx = 4 * N + 2 + 2 * N * n
    if interior is not None:
        e_idx, pe, cv_e = interior
        E = e_idx.size
        ite = nx + np.arange(E * n).reshape(E, n)
        nx += E * n
        delta = pe.s - dyn.s[e_idx]  # from the interval's start
        lam = delta / ds[e_idx]
    rows, cols, vals, rhs = [], [], [], []
    row = 0

    def add(r, c, v):
        rows.append(np.asarray(r).ravel())
        cols.append(np.asarray(c).ravel())
        vals.append(np.broadcast_to(v, np.shape(r)).ravel().astype(float))

    # zero cone: b_{i+1} - b_i - 2 ds_i a_i = 0; b_0, b_N fixed; dynamics at both ends
    r = row + np.arange(N)
    add(r, ib[1:], 1.0)
    add(r, ib[:-1], -1.0)
    add(r, ia, -2.0 * ds)
    rhs.append(np.zeros(N))
    row += N
    add([row, row + 1], [ib[0], ib[-1]], 1.0)
    rhs.append([b0, bN])
    row += 2
    for end, it, pts in ((0, it0, np.arange(N)), (1, it1, np.arange(1, N + 1))):
        r = row + np.arange(N * k).reshape(N, k)
        m_, c_, g_ = dyn.coefficients(end, pts)
        add(r, np.broadcast_to(ia[:, None], (N, k)), m_)
        add(r, np.broadcast_to(ib[pts][:, None], (N, k)), c_)
        rr = np.broadcast_to(r[:, :, None], (N, k, n))
        cc = np.broadcast_to(it[:, None, :], (N, k, n))
        add(rr, cc, -dyn.A[pts])
        rhs.append(-g_.ravel())
        row += N * k
    if interior is not None:  # b = b_i + 2 a_i (s - s_i) inside interval i: still linear
        r = row + np.arange(E * k).reshape(E, k)
        add(r, np.broadcast_to(ia[e_idx][:, None], (E, k)), pe.m + 2 * delta[:, None] * pe.c)
        add(r, np.broadcast_to(ib[e_idx][:, None], (E, k)), pe.c)
        add(np.broadcast_to(r[:, :, None], (E, k, n)),
            np.broadcast_to(ite[:, None, :], (E, k, n)), -pe.A)  # fmt: skip
        rhs.append(-pe.g.ravel())
        row += E * k
    n_zero = row
    # nonnegative cone: tau <= hi, -tau <= -lo, -b <= 0, -e <= 0, optional b <= bmax
    if cv is not None and sdot_ref is not None:
        u = np.asarray(sdot_ref, dtype=float)
        u = np.maximum(u, 1e-3 * max(float(u.max()), 1e-3))  # any u > 0 bounds sqrt(b)
    else:
        u = cv = None
    for it, pts in ((it0, np.arange(N)), (it1, np.arange(1, N + 1))):
        lo_p, hi_p = _point_limits(lim, ps, pts)
        for sign, bound in ((1.0, hi_p), (-1.0, -lo_p)):
            r = row + np.arange(N * n).reshape(N, n)
            add(r, it, sign)
            rhs_k = bound
            if cv is not None:
                sc = sign * cv[pts]
                # pushing towards this limit: sdot <= (u + b / u) / 2 (tangent of sqrt)
                c = np.maximum(sc, 0.0)
                add(r, np.broadcast_to(ib[pts][:, None], (N, n)), c / (2 * u[pts][:, None]))
                rhs_k = rhs_k - c * u[pts][:, None] / 2
                # away from it (the friction helps): sdot >= e, the objective's cone variable
                add(r, np.broadcast_to(ie[pts][:, None], (N, n)), np.minimum(sc, 0.0))
            rhs.append(rhs_k.ravel())
            row += N * n
    if interior is not None:
        f_e = None if ps is None else np.minimum(ps[e_idx], ps[e_idx + 1])
        lo_e, hi_e = _point_limits(lim, f_e, np.arange(E))
        if u is not None:  # the tangent at the reference speed there
            u_e = np.sqrt(np.maximum(u[e_idx] ** 2 + lam * (u[e_idx + 1] ** 2 - u[e_idx] ** 2),
                                     0.0))  # fmt: skip
            u_e = np.maximum(u_e, 1e-3 * max(float(u.max()), 1e-3))
        for sign, bound in ((1.0, hi_e), (-1.0, -lo_e)):
            r = row + np.arange(E * n).reshape(E, n)
            add(r, ite, sign)
            rhs_k = bound
            if u is not None:
                sc = sign * cv_e
                c = np.maximum(sc, 0.0)
                ue = u_e[:, None]
                add(r, np.broadcast_to(ib[e_idx][:, None], (E, n)), c / (2 * ue))
                add(r, np.broadcast_to(ia[e_idx][:, None], (E, n)), c * delta[:, None] / ue)
                rhs_k = rhs_k - c * ue / 2
                # sqrt(b) is concave along the interval: above the chord of the e's
                h_ = np.minimum(sc, 0.0)
                add(r, np.broadcast_to(ie[e_idx][:, None], (E, n)), h_ * (1 - lam)[:, None])
                add(r, np.broadcast_to(ie[e_idx + 1][:, None], (E, n)), h_ * lam[:, None])
            rhs.append(rhs_k.ravel())
            row += E * n
    add(row + np.arange(N + 1), ib, -1.0)
    rhs.append(np.zeros(N + 1))
    row += N + 1
    add(row + np.arange(N + 1), ie, -1.0)
    rhs.append(np.zeros(N + 1))
    row += N + 1
    if sdot_max is not None:
        add(row + np.arange(N + 1), ib, 1.0)
        rhs.append(np.full(N + 1, float(sdot_max) ** 2))
        row += N + 1
    n_nonneg = row - n_zero
    # second-order cones: (b+1, b-1, 2e) and (e_i + e_{i+1} + d, e_i + e_{i+1} - d, 2)
    for i in range(N + 1):
        add([row, row + 1, row + 2], [ib[i], ib[i], ie[i]], [-1.0, -1.0, -2.0])
        rhs.append([1.0, -1.0, 0.0])
        row += 3
    r0 = row + 3 * np.arange(N)
    for c_idx in (ie[:-1], ie[1:]):
        add(r0, c_idx, -1.0)
        add(r0 + 1, c_idx, -1.0)
    add(r0, idd, -1.0)
    add(r0 + 1, idd, 1.0)
    rhs.append(np.tile([0.0, 0.0, 2.0], N))
    row += 3 * N
    Amat = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(row, nx)
    )
    bvec = np.concatenate([np.asarray(v, dtype=float).ravel() for v in rhs])
    q = np.zeros(nx)
    q[idd] = 2.0 * ds
    cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_nonneg)]
    cones += [clarabel.SecondOrderConeT(3)] * (2 * N + 1)
    build = time.perf_counter() - t_build
    S = clarabel.SolverStatus
    # Clarabel's defaults first; where they stall (InsufficientProgress, seen on about one
    # problem in twenty of the thesis path), a stronger static regularisation, then no
    # equilibration
    for variant in ({}, {"static_regularization_constant": 1e-7}, {"equilibrate_enable": False}):
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.max_iter = 200
        for key, value in variant.items():
            setattr(settings, key, value)
        solver = clarabel.DefaultSolver(sp.csc_matrix((nx, nx)), q, Amat, bvec, cones, settings)
        sol = solver.solve()
        if sol.status not in (S.InsufficientProgress, S.NumericalError):
            break
    stats = SolverStats(
        "clarabel", int(sol.iterations), float(sol.solve_time), build, str(sol.status)
    )
    if sol.status in (S.PrimalInfeasible, S.AlmostPrimalInfeasible):
        where, why = _diagnose(dyn, lim, b0, bN)
        return _empty(dyn, MotionStatus.INFEASIBLE, why, where, stats)
    if sol.status == S.MaxIterations:
        return _empty(
            dyn, MotionStatus.ITERATION_LIMIT, "Clarabel hit its iteration limit", None, stats
        )
    if sol.status not in (S.Solved, S.AlmostSolved):
        where, why = _diagnose(dyn, lim, b0, bN)
        if why.startswith("the boundary speeds"):
            return _empty(dyn, MotionStatus.SOLVER_ERROR, f"Clarabel: {sol.status}", None, stats)
        return _empty(dyn, MotionStatus.INFEASIBLE, why, where, stats)
    x = np.asarray(sol.x)
    b = np.maximum(x[ib], 0.0)
    b[0], b[-1] = b0, bN
    a = x[ia]
    tau0, tau1 = x[it0], x[it1]
    if cv is not None:  # tau' + t_v sdot: the bearings' viscous wrench back in the torques
        tv = dyn.bearing_torque() * np.sqrt(np.maximum(x[ib], 0.0))[:, None]  # as solved
        tau0, tau1 = tau0 + tv[:-1], tau1 + tv[1:]
    tau = np.vstack([tau0, tau1[-1:]])
    t = _times(dyn.s, b)
    return TOPPResult(
        MotionStatus.OPTIMAL,
        "",
        dyn.s,
        b,
        a,
        tau,
        None,
        t,
        float(t[-1]),
        None,
        stats,
        {"tau_end": tau1},
    )


@lru_cache(maxsize=8)
def _topp_nlp(N: int, k: int, n: int, voltage: bool):
    """The Opti problem of one grid size, built once; the data are parameters."""
    opti = ca.Opti()
    v = opti.variable(N + 1)
    a = opti.variable(N)
    tau = [opti.variable(n, N), opti.variable(n, N)]
    P = {
        "ds": opti.parameter(N),
        "v0": opti.parameter(),
        "vN": opti.parameter(),
        "lo0": opti.parameter(n, N),
        "hi0": opti.parameter(n, N),
        "lo1": opti.parameter(n, N),
        "hi1": opti.parameter(n, N),
        "bv": opti.parameter(n),
    }
    for end in (0, 1):
        for name in ("m", "c", "g", "d"):
            P[f"{name}{end}"] = opti.parameter(k, N)
        P[f"A{end}"] = opti.parameter(k * n, N)
        P[f"rate{end}"] = opti.parameter(n, N)
    P["kv"] = opti.parameter(n)
    P["kt"] = opti.parameter(n)
    P["vmax"] = opti.parameter()
    vv = [v[:-1], v[1:]]
    opti.subject_to(v[1:] ** 2 - v[:-1] ** 2 == 2 * P["ds"] * a)
    opti.subject_to(v[0] == P["v0"])
    opti.subject_to(v[-1] == P["vN"])
    opti.subject_to(opti.bounded(0, v, ca.inf))
    for end in (0, 1):
        b = vv[end] ** 2
        w = P[f"m{end}"] * ca.repmat(a.T, k, 1) + P[f"c{end}"] * ca.repmat(b.T, k, 1) + P[f"g{end}"]
        w = w + P[f"d{end}"] * ca.repmat(vv[end].T, k, 1)  # the bearings' viscous friction
        Aw = 0
        for j in range(n):
            Aw = Aw + P[f"A{end}"][j * k : (j + 1) * k, :] * ca.repmat(tau[end][j, :], k, 1)
        opti.subject_to(ca.vec(Aw - w) == 0)
        drive = tau[end] + ca.repmat(P["bv"], 1, N) * P[f"rate{end}"] * ca.repmat(vv[end].T, n, 1)
        opti.subject_to(opti.bounded(P[f"lo{end}"], drive, P[f"hi{end}"]))
        if voltage:
            volts = ca.repmat(P["kv"], 1, N) * P[f"rate{end}"] * ca.repmat(vv[end].T, n, 1)
            volts = volts + ca.repmat(P["kt"], 1, N) * tau[end]
            vmax = ca.repmat(P["vmax"], n, N)
            opti.subject_to(opti.bounded(-vmax, volts, vmax))
    duration = ca.sum1(2 * P["ds"] / (vv[0] + vv[1] + 1e-9))
    # a small torque regulariser makes the redundant distribution unique (well-posed KKT)
    reg = 1e-6 * (ca.sumsqr(tau[0]) + ca.sumsqr(tau[1])) / (N * n)
    opti.minimize(duration + reg)
    opti.solver("ipopt", dict(IPOPT_OPTIONS))
    return opti, v, a, tau, P, duration


def ipopt_status(text: str) -> MotionStatus:
    """The :class:`MotionStatus` of IPOPT's return status text."""
    if text in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        return MotionStatus.OPTIMAL
    if text in ("Infeasible_Problem_Detected", "Restoration_Failed", "Local_Infeasibility"):
        return MotionStatus.INFEASIBLE
    if text in ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded"):
        return MotionStatus.ITERATION_LIMIT
    return MotionStatus.SOLVER_ERROR


def solve_topp_nlp(
    dyn: PathDynamics,
    limits: Any,
    voltage: VoltageRange | None = None,
    sdot_start: float = 0.0,
    sdot_end: float = 0.0,
    initial: TOPPResult | None = None,
    viscous=None,
    point_scale=None,
) -> TOPPResult:
    """Minimum-time parametrisation with torque limits and the voltage range (IPOPT).

    Viscous friction (``viscous``) is exact here: ``lo <= tau + b (dq/ds) sdot <= hi``
    with ``sdot`` a variable, and so is the bearings' (``dyn.viscous sdot`` in the
    wrench). (Its share of the voltage is linear in the rate; a caller folds it into
    ``voltage.volts_per_rad_s``.)

    The variables are the path speed ``sdot`` at the grid points (so the voltages are
    linear in them), ``a`` per interval and the torques at both ends of each interval;
    the discretisation is that of :func:`solve_topp`. It starts from ``initial`` (by
    default the convex solution without the voltage range).

    Args:
        dyn: the path's dynamics; ``dyn.rate`` is required with ``voltage``.
        limits: torque limits.
        voltage: the amplifiers' range (``None``: torque limits only).
        sdot_start, sdot_end: boundary path speeds.
        initial: a starting point (a :class:`TOPPResult` on the same grid).
        viscous: ``(n,)`` viscous friction of each joint, N m s/rad (None: none).
        point_scale: per grid point factors on the limits, as in :func:`solve_topp`.

    Returns:
        A :class:`TOPPResult` with the voltages when ``voltage`` is given.
    """
    lim = torque_limits(limits, dyn.n)
    visc = np.zeros(dyn.n) if viscous is None else np.broadcast_to(np.asarray(viscous, float),
                                                                      (dyn.n,))  # fmt: skip
    if np.any(visc != 0) and dyn.rate is None:
        raise ShapeError("viscous friction needs the joint rates dq/ds (PathDynamics.rate)")
    v0, vN = _boundary(sdot_start, "start"), _boundary(sdot_end, "end")
    if voltage is not None and dyn.rate is None:
        raise ShapeError("a voltage range needs the joint rates dq/ds (PathDynamics.rate)")
    ps = _point_scale(point_scale, dyn.size)
    if initial is None:
        initial = solve_topp(dyn, lim, v0, vN, viscous=visc, point_scale=ps)
    if not initial.ok:
        return initial
    t_build = time.perf_counter()
    N = dyn.size - 1
    n, k = dyn.n, dyn.A.shape[1]
    opti, v, a, tau, P, _duration = _topp_nlp(N, k, n, voltage is not None)
    opti = opti.copy()  # a solved Opti does not take new bounds reliably; copies are cheap
    ds = np.diff(dyn.s)
    opti.set_value(P["ds"], ds)
    opti.set_value(P["v0"], v0)
    opti.set_value(P["vN"], vN)
    for end, pts in ((0, np.arange(N)), (1, np.arange(1, N + 1))):
        lo_p, hi_p = _point_limits(lim, ps, pts)
        opti.set_value(P[f"lo{end}"], lo_p.T)
        opti.set_value(P[f"hi{end}"], hi_p.T)
    opti.set_value(P["bv"], visc)
    rate = dyn.rate if dyn.rate is not None else np.zeros((N + 1, n))
    for end, pts in ((0, slice(0, N)), (1, slice(1, N + 1))):
        for name, val in zip("mcg", dyn.coefficients(end, pts), strict=True):
            opti.set_value(P[f"{name}{end}"], val.T)
        # rows j*k:(j+1)*k hold column j of A
        opti.set_value(P[f"A{end}"], dyn.A[pts].transpose(2, 1, 0).reshape(n * k, N))
        opti.set_value(P[f"rate{end}"], rate[pts].T)
        opti.set_value(P[f"d{end}"], dyn.viscous[pts].T)
    if voltage is None:
        opti.set_value(P["kv"], np.zeros(n))
        opti.set_value(P["kt"], np.zeros(n))
        opti.set_value(P["vmax"], 1.0)
    else:
        opti.set_value(P["kv"], voltage.volts_per_rad_s)
        opti.set_value(P["kt"], voltage.volts_per_nm)
        opti.set_value(P["vmax"], voltage.limit)
    v_init = np.sqrt(np.maximum(initial.b, 0.0))
    if voltage is not None:
        v_init = _voltage_start(dyn, lim, voltage, initial, v_init)
    opti.set_initial(v, v_init)
    opti.set_initial(a, initial.a)
    opti.set_initial(tau[0], initial.tau[:-1].T)
    opti.set_initial(tau[1], initial.extras.get("tau_end", initial.tau[1:]).T)
    build = time.perf_counter() - t_build
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        st = sol.stats()
    except RuntimeError:
        sol = None
        st = opti.stats()
    elapsed = time.perf_counter() - t0
    text = str(st.get("return_status", "unknown"))
    stats = SolverStats("ipopt", int(st.get("iter_count", 0)), elapsed, build, text)
    status = ipopt_status(text)
    val = sol.value if sol is not None else opti.debug.value
    if status is not MotionStatus.OPTIMAL:
        where, why = None, f"IPOPT: {text}"
        if status is MotionStatus.INFEASIBLE:
            where, why = _nlp_where(dyn, val(v), voltage, text)
        return _empty(dyn, status, why, where, stats)
    sv = np.maximum(np.asarray(val(v)).ravel(), 0.0)
    b = sv**2
    a_ = np.asarray(val(a)).ravel()
    tau0 = np.asarray(val(tau[0])).reshape(n, N).T
    tau1 = np.asarray(val(tau[1])).reshape(n, N).T
    tau_all = np.vstack([tau0, tau1[-1:]])
    volts = None
    if voltage is not None:
        volts = voltage.voltage(rate * sv[:, None], tau_all)
    t = _times(dyn.s, b)
    return TOPPResult(
        MotionStatus.OPTIMAL,
        "",
        dyn.s,
        b,
        a_,
        tau_all,
        volts,
        t,
        float(t[-1]),
        None,
        stats,
        {"tau_end": tau1},
    )


def _voltage_start(dyn, lim, voltage, initial, v_init):
    """Scale the convex profile down where its back-EMF alone would exceed the range."""
    emf = np.abs(voltage.volts_per_rad_s * dyn.rate * v_init[:, None]).max(axis=1)
    room = 0.9 * voltage.limit
    return v_init * np.minimum(1.0, room / np.maximum(emf, 1e-300))


def _nlp_where(dyn, v, voltage, text):
    v = np.maximum(np.asarray(v).ravel(), 0.0)
    if voltage is not None and dyn.rate is not None:
        emf = np.abs(voltage.volts_per_rad_s * dyn.rate * v[:, None]).max(axis=1)
        i = int(np.argmax(emf))
        return float(dyn.s[i]), (
            f"IPOPT: {text}; the voltage range is most strained at s = {dyn.s[i]:.4g}"
        )
    return None, f"IPOPT: {text}"
