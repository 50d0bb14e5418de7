"""Time-optimal path following by reachability analysis on the capability set's facets.

The problem and its discretisation are those of :func:`~rppm_opt.problems.topp.solve_topp`:
on a grid ``s_0 < ... < s_N`` the path acceleration ``a_i`` is constant on each interval,
``b = sdot^2`` is linear in ``s`` there (``b_{i+1} = b_i + 2 (s_{i+1} - s_i) a_i``), and the
torque limits hold at both ends of every interval with that interval's ``a_i`` (and at any
interior points a planner adds). With the wrench zonotope in facet form ``F(s) w <= h(s)``
(:func:`~rppm_opt.problems.capability.zonotope_batch`), the torques disappear: the limits on
interval ``i`` are a few dozen rows ``alpha a_i + beta b_i <= r`` in two variables, with
``alpha = F (m + 2 (s - s_i) c)``, ``beta = F c`` and ``r = h - F g`` at each of the
interval's constraint points. That is the canonical form of reachability-based TOPP (Pham and
Pham, "A new approach to time-optimal path parameterization based on reachability
analysis", IEEE T-RO 34(3), 2018):

1. the controllable sets ``K_i = [lo_i, hi_i]`` backwards from ``K_N = {b_N}``: the values of
   ``b_i`` from which some admissible ``a_i`` reaches ``K_{i+1}``, a two-variable LP per
   stage, solved exactly by eliminating ``a`` (each lower bound on ``a`` against each upper
   bound, both linear in ``b``);
2. a greedy forward pass from ``b_0``: the largest admissible ``a_i`` that keeps ``b_{i+1}``
   in ``K_{i+1}``.

Where every stage's rows keep the pointwise maximum of two admissible profiles admissible
(written in ``(b_i, b_{i+1})``, no row bounds both from above at once), the greedy profile
is the largest at every grid point, so it minimises the traversal time ``sum 2 ds_i /
(sqrt b_i + sqrt b_{i+1})`` of the same discretisation: the SOCP's optimum, found without
an iterative solver. A row does bound both where a facet's velocity term outweighs its
inertia term over one interval, ``F c > F m / (2 ds) > 0``: near the path's dynamic
singularities, where ``F m`` passes zero. There the greedy profile chatters along the limit
curve and loses a little against the SOCP on the same grid (on the thesis path, the 8-bar
with all six drives: 0.13 % at ``N = 200``, 0.019 % at 400, 0.001 % at 1000; on a smooth
spline, 7e-6 at 100 and 2e-6 at 200), a loss that falls with the square of the interval.
The stage recursions are :mod:`~rppm_opt.problems.kernels` (compiled with numba when it is
installed, the same Python otherwise); everything else is one vectorised pass over the
grid.

Viscous friction (the drives' ``b qdot`` and the bearings' wrench per unit ``sdot``) adds a
term ``gamma sdot`` to each facet row, linear in ``sdot``, not in ``b``. As in the SOCP it
enters conservatively through lines that are exact at a reference speed ``u`` (the previous
pass's solution): where it pushes towards the facet, ``sdot <= (u + b / u) / 2`` (the
tangent of the concave ``sqrt``); where it helps, ``sdot >= min(b / u, u)`` (two rows). The
profile then keeps every facet exactly, and the passes converge on the exact bound.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rppm_opt.errors import ShapeError
from rppm_opt.problems.capability import zonotope_batch
from rppm_opt.problems.kernels import backend, kernel
from rppm_opt.problems.limits import torque_limits
from rppm_opt.problems.topp import (
    MotionStatus,
    PathDynamics,
    SolverStats,
    TOPPResult,
    _boundary,
    _diagnose,
    _empty,
    _interior,
    _point_limits,
    _point_scale,
    _times,
)

__all__ = ["StageRows", "distribute_along", "solve_topp_ra", "stage_rows"]

#: Relative tolerance below which a row's ``a`` coefficient counts as zero, and a pair of
#: bounds as parallel.
FLAT_RTOL = 1e-12
#: Written in ``(b_i, b_{i+1})``, a row reads ``p b_i + q b_{i+1} <= r`` (``q = alpha / (2
#: ds)``, ``p = beta - q``). Where ``|q| <= COUPLING_RTOL |p|`` (the row's inertia term over
#: the interval is that small beside its velocity term: near a cusp of the path, where ``x'``
#: vanishes, or a dynamic singularity) it is kept as a bound on ``b_i`` alone, ``p b_i <= r -
#: max(q lo_{i+1}, q hi_{i+1})`` with the next controllable set's ends: conservative, and
#: lower by at most that fraction. Taken literally such a row makes the greedy pass brake
#: hard (``b_i`` at the row's bound leaves ``a_i`` only the row's tiny slack over a tiny
#: ``alpha``), and at a cusp stop.
COUPLING_RTOL = 1e-3
#: Relative slack before a stage's empty set (or a start speed outside ``K_0``) counts as
#: infeasible rather than rounding.
FEAS_RTOL = 1e-9

_OK, _EMPTY_STAGE, _START_OUTSIDE = -1, 0, 1


@kernel
def _kinds(alpha, beta, r, ds2, lo_n, hi_n, kind, flat_p, flat_r):  # pragma: no cover
    """Mark one interval's rows: 1 an upper bound on ``a``, -1 a lower bound, 0 a bound on
    ``b_i`` alone, ``flat_p b_i <= flat_r`` (see :data:`COUPLING_RTOL`)."""
    amax = 0.0
    for j in range(alpha.size):
        v = abs(alpha[j])
        if v > amax:
            amax = v
    for j in range(alpha.size):
        q = alpha[j] / ds2
        p = beta[j] - q
        tiny = abs(alpha[j]) <= FLAT_RTOL * amax
        weak = abs(q) <= COUPLING_RTOL * abs(p) and (q <= 0.0 or hi_n < np.inf)
        if tiny or weak:
            kind[j] = 0
            flat_p[j] = p
            if q > 0.0:
                flat_r[j] = r[j] - q * hi_n
            elif q < 0.0:
                flat_r[j] = r[j] - q * lo_n
            else:
                flat_r[j] = r[j]
        elif alpha[j] > 0.0:
            kind[j] = 1
        else:
            kind[j] = -1


@kernel
def _cut(kap, rho, scale, size, lo, hi):  # pragma: no cover - compiled
    """``[lo, hi]`` cut by ``kap b <= rho`` (``scale``: of ``kap``, below which the row
    is parallel to ``b = const``; ``size``: of ``rho``). Returns ``(lo, hi, violated)``:
    a parallel row violated beyond rounding empties the set."""
    if kap > FLAT_RTOL * scale:
        return lo, min(hi, rho / kap), False
    if kap < -FLAT_RTOL * scale:
        return max(lo, rho / kap), hi, False
    return lo, hi, rho < -FEAS_RTOL * size


@kernel
def _reach(alpha, beta, r, ds, b0, bN, klo, khi, b, a):  # pragma: no cover - compiled
    """Controllable sets backwards, then the greedy profile forwards (in place).

    ``alpha, beta, r``: ``(N, R)`` rows ``alpha a_i + beta b_i <= r`` of each interval;
    ``klo, khi``: ``(N + 1,)`` the controllable sets (out); ``b`` ``(N + 1,)`` and ``a``
    ``(N,)`` the profile (out). Returns ``(code, stage)``: code -1 success, 0 the set of
    ``stage`` is empty, 1 ``b0`` lies outside ``K_0``.
    """
    N, R = alpha.shape
    inf = np.inf
    kinds = np.empty((N, R), dtype=np.int8)
    flat_p = np.empty(R)
    flat_r = np.empty(R)
    klo[N] = bN
    khi[N] = bN
    for i in range(N - 1, -1, -1):
        inv = 0.5 / ds[i]
        lo_n = klo[i + 1]
        hi_n = khi[i + 1]
        kind = kinds[i]
        _kinds(alpha[i], beta[i], r[i], 2.0 * ds[i], lo_n, hi_n, kind, flat_p, flat_r)
        lo = 0.0
        hi = inf
        bad = False
        # the rows on their own: flat ones bound b; every (lower on a, upper on a) pair too
        for p in range(R):
            ap = alpha[i, p]
            if kind[p] == 0:
                bp = flat_p[p]
                rp = flat_r[p]
                scale = abs(rp) + abs(bp) * max(hi_n, 1.0)
                if bp > FLAT_RTOL * scale:
                    hi = min(hi, rp / bp)
                elif bp < -FLAT_RTOL * scale:
                    lo = max(lo, rp / bp)
                elif rp < -FEAS_RTOL * max(scale, 1e-300):
                    bad = True
                continue
            if kind[p] > 0:
                continue
            sp = beta[i, p] / ap  # a >= rho_p - sigma_p b
            rhop = r[i, p] / ap
            # against the next set's upper end: a <= (hi_n - b) inv
            lo, hi, v = _cut(inv - sp, hi_n * inv - rhop, inv + abs(sp),
                             abs(hi_n * inv) + abs(rhop), lo, hi)  # fmt: skip
            bad = bad or v
            for q in range(R):
                aq = alpha[i, q]
                if kind[q] <= 0:
                    continue
                sq = beta[i, q] / aq  # a <= rho_q - sigma_q b
                rhoq = r[i, q] / aq
                lo, hi, v = _cut(sq - sp, rhoq - rhop, abs(sp) + abs(sq),
                                 abs(rhoq) + abs(rhop), lo, hi)  # fmt: skip
                bad = bad or v
        # the upper rows against the next set's lower end: a >= (lo_n - b) inv
        for q in range(R):
            aq = alpha[i, q]
            if kind[q] <= 0:
                continue
            sq = beta[i, q] / aq
            rhoq = r[i, q] / aq
            lo, hi, v = _cut(sq - inv, rhoq - lo_n * inv, inv + abs(sq),
                             abs(lo_n * inv) + abs(rhoq), lo, hi)  # fmt: skip
            bad = bad or v
        # the next set's own ends: lo_n <= b + 2 ds a <= hi_n pairs with itself trivially
        if bad or lo > hi * (1.0 + FEAS_RTOL) + 1e-300:
            return _EMPTY_STAGE, i
        klo[i] = lo
        khi[i] = max(lo, hi)
    if b0 < klo[0] * (1.0 - FEAS_RTOL) - 1e-300 or b0 > khi[0] * (1.0 + FEAS_RTOL) + 1e-300:
        return _START_OUTSIDE, 0
    b[0] = b0
    for i in range(N):
        inv = 0.5 / ds[i]
        bi = b[i]
        up = (khi[i + 1] - bi) * inv
        down = (klo[i + 1] - bi) * inv
        kind = kinds[i]  # the flat rows hold for any b_{i+1} in K_{i+1}
        for j in range(R):
            aj = alpha[i, j]
            if kind[j] > 0:
                up = min(up, (r[i, j] - beta[i, j] * bi) / aj)
            elif kind[j] < 0:
                down = max(down, (r[i, j] - beta[i, j] * bi) / aj)
        ai = up if up >= down else 0.5 * (up + down)  # equal but for rounding
        nb = bi + 2.0 * ds[i] * ai
        nb = min(max(nb, klo[i + 1]), khi[i + 1])
        a[i] = (nb - bi) * inv
        b[i + 1] = nb
    b[N] = bN
    a[N - 1] = (bN - b[N - 1]) * 0.5 / ds[N - 1]
    return _OK, -1


class StageRows:
    """The rows ``alpha a_i + beta b_i <= r`` of every interval, ``(N, R)`` each (padding
    rows are ``0 <= 1``), and the grid's interval lengths ``ds``."""

    __slots__ = ("alpha", "beta", "ds", "r")

    def __init__(self, alpha, beta, r, ds):
        self.alpha, self.beta, self.r, self.ds = alpha, beta, r, ds


def _facet_rows(Fw, h, lam2, gamma, u):
    """Rows of one set of constraint points: ``F (m a + c (b + lam2 a) + g) + gamma sdot <=
    h``, with ``Fw = F [m c g]`` ``(P, K, 3)`` and ``lam2 = 2 (s - s_i)``. With ``gamma``
    (viscous), ``sdot`` at ``b' = b + lam2 a`` is replaced by the lines through the reference
    speed ``u``. Returns ``(alpha, beta, r)`` of shape ``(P, K)`` (``(P, 2K)`` with viscous
    friction)."""
    Fm, Fc, Fg = Fw[..., 0], Fw[..., 1], Fw[..., 2]
    alpha = Fm + lam2[:, None] * Fc
    beta = Fc
    r = h - Fg
    if gamma is None:
        return alpha, beta, r
    u = u[:, None]
    push = np.maximum(gamma, 0.0)  # sdot <= (u + b'/u) / 2
    helps = np.minimum(gamma, 0.0)  # sdot >= b'/u and sdot >= u
    k1 = push / (2 * u) + helps / u
    k2 = push / (2 * u)
    row1 = (alpha + lam2[:, None] * k1, beta + k1, r - push * u / 2)
    row2 = (alpha + lam2[:, None] * k2, beta + k2, r - push * u / 2 - helps * u)
    return tuple(np.concatenate([x, y], axis=1) for x, y in zip(row1, row2, strict=True))


def _offsets(F, A, lim, factors):
    """Facet offsets ``h`` of ``F`` for the limits scaled about their centre by ``factors``
    (``(P,)``, None: the limits), and ``F A`` ``(P, K, n)``."""
    proj = F @ A
    lo, hi = _point_limits(lim, factors, np.arange(A.shape[0]))
    return np.sum(np.maximum(hi[:, None, :] * proj, lo[:, None, :] * proj), axis=-1), proj


def stage_rows(dyn: PathDynamics, limits: Any, *, cv=None, sdot_ref=None, point_scale=None,
               interior=None, sdot_max=None, Z=None) -> StageRows:  # fmt: skip
    """The two-variable rows of every interval (see the module docstring).

    Args:
        dyn: the path's dynamics.
        limits: torque limits.
        cv: ``(N + 1, n)`` viscous torque per unit ``sdot`` (``PathDynamics.viscous_torque``);
            with it ``sdot_ref`` is needed.
        sdot_ref: ``(N + 1,)`` reference speeds of the viscous lines.
        point_scale: ``(N + 1,)`` factors on the limits about their centre.
        interior: ``(idx, pe, cv_e)``: constraint points inside intervals ``idx``.
        sdot_max: a cap on the path speed.
        Z: the facets of ``dyn.A`` (:func:`zonotope_batch`), if already computed.
    """
    lim = torque_limits(limits, dyn.n)
    Z = zonotope_batch(dyn.A, lim, compiled=True) if Z is None else Z
    N = dyn.size - 1
    ds = np.diff(dyn.s)
    F = Z.normals  # zeros where a candidate facet does not exist
    if point_scale is None:
        h = Z.offsets
    else:
        h, _ = _offsets(F, dyn.A, lim, point_scale)
    u = gam = None
    if cv is not None:
        u = np.asarray(sdot_ref, dtype=float)
        u = np.maximum(u, 1e-3 * max(float(u.max()), 1e-3))  # any u > 0 bounds sqrt(b)
        gam = F @ np.einsum("pmn,pn->pm", dyn.A, cv)[..., None]
        gam = gam[..., 0]
    Fw = F @ np.stack([dyn.m, dyn.c, dyn.g], axis=-1)
    if dyn.m_left is dyn.m and dyn.c_left is dyn.c and dyn.g_left is dyn.g:
        Fw_left = Fw
    else:
        Fw_left = F @ np.stack([dyn.m_left, dyn.c_left, dyn.g_left], axis=-1)
    zero = np.zeros(N)
    blocks = [
        _facet_rows(Fw[:-1], h[:-1], zero, None if gam is None else gam[:-1],
                    None if u is None else u[:-1]),
        _facet_rows(Fw_left[1:], h[1:], 2 * ds, None if gam is None else gam[1:],
                    None if u is None else u[1:]),
    ]  # fmt: skip
    valid = [Z.valid[:-1], Z.valid[1:]]
    if cv is not None:
        valid = [np.concatenate([v, v], axis=1) for v in valid]
    alpha = np.concatenate([blk[0] for blk in blocks], axis=1)
    beta = np.concatenate([blk[1] for blk in blocks], axis=1)
    r = np.concatenate([blk[2] for blk in blocks], axis=1)
    ok = np.concatenate(valid, axis=1)
    if interior is not None:
        alpha, beta, r, ok = _with_interior(dyn, lim, interior, point_scale, alpha, beta, r,
                                            ok, u)  # fmt: skip
    alpha = np.where(ok, alpha, 0.0)
    beta = np.where(ok, beta, 0.0)
    r = np.where(ok, r, 1.0)  # padding: 0 <= 1
    if sdot_max is not None:  # b <= sdot_max^2 (at the end point: through the next set)
        N1 = (N, 1)
        alpha = np.concatenate([alpha, np.zeros(N1)], axis=1)
        beta = np.concatenate([beta, np.ones(N1)], axis=1)
        r = np.concatenate([r, np.full(N1, float(sdot_max) ** 2)], axis=1)
    return StageRows(*(np.ascontiguousarray(x) for x in (alpha, beta, r, ds)))


def _with_interior(dyn, lim, interior, point_scale, alpha, beta, r, ok, u):
    """Append each interior point's rows to its interval (padded to the busiest one)."""
    e_idx, pe, cv_e = interior
    E = e_idx.size
    if E == 0:
        return alpha, beta, r, ok
    N = dyn.size - 1
    Ze = zonotope_batch(pe.A, lim, compiled=True)
    if not Ze.ok.all():
        i = int(np.flatnonzero(~Ze.ok)[0])
        raise ShapeError(f"interior point {i} (s = {pe.s[i]:.6g}) has a rank-deficient wrench "
                         "matrix")  # fmt: skip
    Fe = Ze.normals
    f_e = None if point_scale is None else np.minimum(point_scale[e_idx], point_scale[e_idx + 1])
    he, proj = _offsets(Fe, pe.A, lim, f_e)
    delta = pe.s - dyn.s[e_idx]
    gam = ue = None
    if u is not None:
        gam = np.einsum("pkn,pn->pk", proj, cv_e)
        lam = delta / np.diff(dyn.s)[e_idx]
        ue = np.sqrt(np.maximum(u[e_idx] ** 2 + lam * (u[e_idx + 1] ** 2 - u[e_idx] ** 2), 0.0))
        ue = np.maximum(ue, 1e-3 * max(float(u.max()), 1e-3))
    Fw = Fe @ np.stack([pe.m, pe.c, pe.g], axis=-1)
    ae, be, re = _facet_rows(Fw, he, 2 * delta, gam, ue)
    ve = Ze.valid if gam is None else np.concatenate([Ze.valid, Ze.valid], axis=1)
    order = np.argsort(e_idx, kind="stable")
    idx = e_idx[order]
    rank = np.arange(E) - np.searchsorted(idx, idx, side="left")
    slots = int(rank.max()) + 1
    Kr = ae.shape[1]
    shape = (N, slots * Kr)
    out = [np.zeros(shape), np.zeros(shape), np.ones(shape), np.zeros(shape, dtype=bool)]
    cols = rank[:, None] * Kr + np.arange(Kr)[None, :]
    for arr, val in zip(out, (ae[order], be[order], re[order], ve[order]), strict=True):
        arr[idx[:, None], cols] = val
    return (np.concatenate([alpha, out[0]], axis=1), np.concatenate([beta, out[1]], axis=1),
            np.concatenate([r, out[2]], axis=1), np.concatenate([ok, out[3]], axis=1))  # fmt: skip


def solve_topp_ra(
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
    torques: bool = True,
) -> TOPPResult:
    """Minimum-time parametrisation under torque limits by reachability on the facets.

    The arguments and the result are those of :func:`~rppm_opt.problems.topp.solve_topp`
    (the same discretisation, so the same optimum on the same grid), plus:

    Args:
        torques: also distribute the torques at both ends of every interval (the
            minimum-max-torque solution of each required wrench within the limits, as the
            result's ``tau`` and ``extras["tau_end"]``); False leaves them NaN (the
            parametrisation alone, as toppra returns it).

    Returns:
        A :class:`~rppm_opt.problems.topp.TOPPResult` whose ``stats.solver`` is
        ``"reachability"`` (``iterations``: the passes; ``return_status``: the kernels'
        backend, numba or python). An infeasible problem says where and why, as the SOCP's.
    """
    t_build = time.perf_counter()
    lim = torque_limits(limits, dyn.n)
    b0 = _boundary(sdot_start, "start") ** 2
    bN = _boundary(sdot_end, "end") ** 2
    ps = _point_scale(point_scale, dyn.size)
    if sdot_max is not None:
        sdot_max = _boundary(sdot_max, "maximum")
    visc = None if viscous is None else np.broadcast_to(np.asarray(viscous, float), (dyn.n,))
    cv = dyn.viscous_torque(visc)
    inner = _interior(dyn, interior, visc)
    Z = zonotope_batch(dyn.A, lim, compiled=True)
    N = dyn.size - 1
    if not Z.ok.all() or (sdot_max is not None and bN > float(sdot_max) ** 2 * (1 + FEAS_RTOL)):
        where, why = _diagnose(dyn, lim, b0, bN)
        stats = SolverStats("reachability", 0, 0.0, time.perf_counter() - t_build, backend())
        return _empty(dyn, MotionStatus.INFEASIBLE, why, where, stats)
    if cv is None:
        schedule = [None]
    elif sdot_ref is not None:
        schedule = [np.asarray(sdot_ref, dtype=float)]
    else:
        schedule = [None] + ["previous"] * (max(passes, 2) - 1)
    klo, khi = np.empty(N + 1), np.empty(N + 1)
    b, a = np.empty(N + 1), np.empty(N)
    solve = 0.0
    build = time.perf_counter() - t_build
    for ref in schedule:
        t0 = time.perf_counter()
        if isinstance(ref, str):
            ref = np.sqrt(np.maximum(b, 0.0))
        rows = stage_rows(dyn, lim, cv=None if ref is None else cv, sdot_ref=ref,
                          point_scale=ps, interior=inner, sdot_max=sdot_max, Z=Z)  # fmt: skip
        t1 = time.perf_counter()
        build += t1 - t0
        code, stage = _reach(rows.alpha, rows.beta, rows.r, rows.ds, b0, bN, klo, khi, b, a)
        solve += time.perf_counter() - t1
        if code != _OK:
            stats = SolverStats("reachability", len(schedule), solve, build, backend())
            where, why = _diagnose(dyn, lim, b0, bN)
            if code == _START_OUTSIDE and not why.startswith("the start speed"):
                where, why = (
                    0.0,
                    (
                        f"the start speed {np.sqrt(b0):.4g} is outside the speeds "
                        f"[{np.sqrt(klo[0]):.4g}, {np.sqrt(khi[0]):.4g}] from which the end speed "
                        f"{np.sqrt(bN):.4g} can be reached within the limits"
                        + ("" if sdot_max is None else f" and the speed cap {sdot_max:g}")
                    ),
                )
            elif code == _EMPTY_STAGE and why.startswith("the boundary speeds"):
                why = (f"no admissible speed at s = {dyn.s[stage]:.4g} (grid point {stage}) "
                       f"reaches the end speed: {why}")  # fmt: skip
            return _empty(dyn, MotionStatus.INFEASIBLE, why, where, stats)
    stats = SolverStats("reachability", len(schedule), solve, build, backend())
    t = _times(dyn.s, b)
    n = dyn.n
    tau = np.full((N + 1, n), np.nan)
    tau_end = np.full((N, n), np.nan)
    if torques:
        tau, tau_end = _interval_torques(dyn, lim, ps, visc, a, b)
    return TOPPResult(MotionStatus.OPTIMAL, "", dyn.s, b.copy(), a.copy(), tau, None, t,
                      float(t[-1]), None, stats,
                      {"tau_end": tau_end, "controllable": (klo.copy(), khi.copy())})  # fmt: skip


def _interval_torques(dyn: PathDynamics, lim, ps, visc, a, b):
    """Min-max torques at the start and the end of every interval: ``A tau = w`` with the
    drives' viscous torque inside the limits (``tau + b_d (dq/ds) sdot``), as the SOCP's."""
    N = dyn.size - 1
    sd = np.sqrt(np.maximum(b, 0.0))
    drive = np.zeros((N + 1, dyn.n)) if visc is None else visc * dyn.rate * sd[:, None]
    out = []
    for end, pts in ((0, np.arange(N)), (1, np.arange(1, N + 1))):
        m_, c_, g_ = dyn.coefficients(end, pts)
        w = m_ * a[:, None] + c_ * b[pts][:, None] + g_ + dyn.viscous[pts] * sd[pts][:, None]
        out.append(distribute_along(dyn.A[pts], w, lim, shift=drive[pts],
                                    factors=None if ps is None else ps[pts]))  # fmt: skip
    tau0, tau1 = out
    return np.vstack([tau0, tau1[-1:]]), tau1


def distribute_along(A, w, lim, shift=None, factors=None) -> np.ndarray:
    """``(P, n)`` min-max torques ``tau`` with ``A_p tau_p = w_p`` and ``tau_p + shift_p``
    within the limits (scaled about their centre by ``factors_p``), one warm-started
    :class:`~rppm_opt.problems.distribution_solver.DistributionSolver` along the points
    (the points a factor below 1 changes go through
    :func:`~rppm_opt.problems.distribution.distribute`).

    ``A (tau + shift) = w + A shift`` within the limits is the same problem on a fixed box.
    """
    from rppm_opt.problems.distribution import distribute
    from rppm_opt.problems.distribution_solver import DistributionSolver

    P, k, n = A.shape
    shift = np.zeros((P, n)) if shift is None else shift
    target = w + np.einsum("pkn,pn->pk", A, shift)
    solver = DistributionSolver(n, (lim.lo, lim.hi), method="minmax", n_rows=k)
    out = np.empty((P, n))
    for p in range(P):
        f = 1.0 if factors is None else float(factors[p])
        if f == 1.0:
            solver.solve_into(A[p], target[p], out[p])
        else:
            c = lim.centre
            out[p] = distribute(A[p], target[p], (c + (lim.lo - c) * f, c + (lim.hi - c) * f)).tau
    return out - shift
