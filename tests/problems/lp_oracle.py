"""Reference LPs for the capability tests, formulated here (not the library's LP helpers).

Each is one scipy HiGHS LP with the columns of ``A`` scaled to unit length (and the rows
to a largest entry of 1), so that HiGHS sees a well-scaled problem at any scale of ``A``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

HIGHS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


def _scaled(A):
    A = np.asarray(A, float)
    cs = np.linalg.norm(A, axis=0)
    cs[cs == 0.0] = 1.0
    rs = np.max(np.abs(A / cs), axis=1)
    rs[rs == 0.0] = 1.0
    return (A / cs) / rs[:, None], cs, rs


def bounds_of(limits, n):
    """``(lo, hi)`` arrays of a scalar, per-joint or ``(lower, upper)`` limit."""
    if isinstance(limits, tuple):
        return (np.broadcast_to(np.asarray(x, float), (n,)).copy() for x in limits)
    t = np.broadcast_to(np.asarray(limits, float), (n,))
    return -t.copy(), t.copy()


def lp_capacity(A, lo, hi, d, offset=None) -> float:
    """``max t`` s.t. ``A tau = offset + t d``, ``lo <= tau <= hi``; AssertionError if none.

    Where the ray starts at the origin inside the box (so ``t = 0`` is feasible and the
    answer is ``1 / exact_gauge(A, d, lo, hi)``) and HiGHS gives no clean answer, the exact
    rational value is used instead: status 4 (numerical trouble, as on nearly parallel
    columns), "infeasible" (impossible: ``tau = 0, t = 0`` is feasible) or a negative optimum
    (an origin on the set's boundary, met to HiGHS's tolerance only)."""
    res, k = _ray_lp(A, lo, hi, d, offset)
    zero_inside = bool(np.all(np.asarray(lo) <= 0) and np.all(np.asarray(hi) >= 0))
    unclean = res.status in (2, 4) or (res.status == 0 and res.x[-1] < 0)
    if offset is None and zero_inside and unclean:
        g = exact_gauge(np.asarray(A, float), np.asarray(d, float), lo, hi)
        return 0.0 if g == np.inf else 1.0 / g
    assert res.status == 0, res.message
    return float(res.x[-1]) / k


def lp_ray(A, lo, hi, d, offset=None) -> tuple[float, np.ndarray]:
    """:func:`lp_capacity` and the torques that reach ``offset + t d``."""
    res, k = _ray_lp(A, lo, hi, d, offset)
    assert res.status == 0, res.message
    cs = _scaled(A)[1]
    return float(res.x[-1]) / k, res.x[:-1] / cs


def _ray_lp(A, lo, hi, d, offset=None):
    """HiGHS's result for :func:`lp_ray` and the scale ``k`` of ``d`` it was solved with."""
    B, cs, rs = _scaled(A)
    m, n = B.shape
    o = np.zeros(m) if offset is None else np.asarray(offset, float)
    d = np.asarray(d, float)
    k = float(np.max(np.abs(d)))  # t d = (t k) (d / k): solve for a largest entry of 1
    d = d / k
    res = linprog(
        np.r_[np.zeros(n), -1.0],
        A_eq=np.c_[B, -d / rs],
        b_eq=o / rs,
        bounds=[*zip(lo * cs, hi * cs, strict=True), (None, None)],
        method="highs",
        options=HIGHS,
    )
    return res, k


def lp_wrench_distance(A, lo, hi, w) -> float:
    """``min ||A tau - w||_inf`` over the torque box."""
    A = np.asarray(A, float)
    m, n = A.shape
    cs = np.linalg.norm(A, axis=0)
    cs[cs == 0.0] = 1.0
    B = A / cs
    res = linprog(
        np.r_[np.zeros(n), 1.0],
        A_ub=np.block([[B, -np.ones((m, 1))], [-B, -np.ones((m, 1))]]),
        b_ub=np.r_[w, -w],
        bounds=[*zip(lo * cs, hi * cs, strict=True), (0, None)],
        method="highs",
        options=HIGHS,
    )
    assert res.status == 0, res.message
    return float(res.x[-1])


def lp_max_moment(A, lo, hi, sign: float) -> float:
    """``max sign * mz`` over the whole reachable set (any force)."""
    res = linprog(
        -sign * np.asarray(A, float)[2],
        bounds=list(zip(lo, hi, strict=True)),
        method="highs",
        options=HIGHS,
    )
    assert res.status == 0, res.message
    return float(-res.fun)


def lp_worst_force(A, lo, hi, n_angles: int = 72) -> float:
    """Smallest LP capacity over all load angles at mz = 0: ``n_angles`` samples, the
    lowest local minima refined by a bounded scalar minimisation (near a minimum the
    capacity is ``b / cos(theta - theta_0)``, smooth)."""
    from scipy.optimize import minimize_scalar

    m = np.asarray(A).shape[0]

    def cap(th):
        d = np.zeros(m)
        d[:2] = np.cos(th), np.sin(th)
        return lp_capacity(A, lo, hi, d)

    step = 2 * np.pi / n_angles
    angles = step * np.arange(n_angles)
    caps = np.array([cap(th) for th in angles])
    # refine around each of the three lowest local minima of the samples (another edge's
    # minimum may hide between two samples)
    local = [
        k for k in range(n_angles) if caps[k] <= caps[k - 1] and caps[k] <= caps[(k + 1) % n_angles]
    ]
    best = float(caps.min())
    for k in sorted(local, key=lambda k: caps[k])[:3]:
        res = minimize_scalar(
            cap,
            bounds=(angles[k] - step, angles[k] + step),
            method="bounded",
            options={"xatol": 1e-10},
        )
        best = min(best, float(res.fun))
    return best


def size_of(A, lo, hi) -> float:
    """``sum_i |a_i| (hi_i - lo_i) / 2``: a length scale of the reachable set."""
    return float(np.sum(np.linalg.norm(A, axis=0) * (np.asarray(hi) - np.asarray(lo)) / 2))


def exact_gauge(A, w, lo, hi) -> float:
    """The min-max value (``min s``: ``A tau = w``, ``s lo <= tau <= s hi``) in exact rational
    arithmetic, no LP: the largest ``n . w / h(n)`` over the normals ``n = +-(a_i x a_j)``
    (three rows) or ``+-perp(a_i)`` (two rows) of the columns with a range, ``h`` the
    support value of the torque box. Every facet normal of the wrench zonotope is one of
    them and each gives a lower bound (weak duality), so the largest is the value for a
    matrix of full rank. ``inf`` when a facet through the origin faces ``w`` (outside the
    cone)."""
    from fractions import Fraction as F

    act = [k for k in range(A.shape[1]) if hi[k] > lo[k] and A[:, k].any()]
    C = {k: [F(float(x)) for x in A[:, k]] for k in act}
    W = [F(float(x)) for x in w]
    L = {k: F(float(lo[k])) for k in act}
    H = {k: F(float(hi[k])) for k in act}
    best = F(0)
    if A.shape[0] == 2:
        normals = [[-C[i][1], C[i][0]] for i in act]
    else:
        normals = []
        for x, i in enumerate(act):
            for j in act[x + 1 :]:
                a, b = C[i], C[j]
                n0 = a[1] * b[2] - a[2] * b[1]
                n1 = a[2] * b[0] - a[0] * b[2]
                normals.append([n0, n1, a[0] * b[1] - a[1] * b[0]])
    for n in normals:
        if any(n):
            for sg in (1, -1):
                nw = sg * sum(p * q for p, q in zip(n, W, strict=True))
                h = F(0)
                for k in act:
                    p = sg * sum(u * v for u, v in zip(n, C[k], strict=True))
                    h += max(H[k] * p, L[k] * p)
                if h == 0:
                    if nw > 0:
                        return np.inf
                    continue
                best = max(best, nw / h)
    return float(best)
