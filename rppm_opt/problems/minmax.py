"""Closed-form min-max torque distribution on scalar data (no LP, no array allocation).

The problem (:mod:`rppm_opt.problems.distribution`) is

    minimise s   subject to   A tau = w,   s lo <= tau <= s hi,

with ``lo <= 0 <= hi``. Its value is the gauge of the wrench zonotope
``Z = {A tau : lo <= tau <= hi}`` at ``w``. For any direction ``n`` and any feasible
``(tau, s)``, ``n . w = sum_k (n . a_k) tau_k <= s h(n)`` with the support value
``h(n) = sum_k max(hi_k n . a_k, lo_k n . a_k)``, so ``n . w / h(n)`` is a lower bound of the
value (weak duality) and the facet normals of ``Z`` attain it. A facet with normal ``n``
fixes every joint with ``n . a_k != 0`` at ``s`` times the limit on the side of
``sign(n . a_k)``; the joints whose columns lie in the facet plane (its spanning set) take
the rest, ``r = w - sum_{k fixed} a_k tau_k``, within ``[s lo, s hi]``. With two spanning
joints (``m = 3``) or one (``m = 2``) that is a square solve; with more (a degenerate facet:
coplanar or parallel columns) it is the same min-max problem one dimension lower, on the
facet plane, solved by this module recursively down to one dimension, where
``tau_k = t * limit_k`` with ``t = r / sum_k max(hi_k c_k, lo_k c_k)``.

A constructed point is primal feasible with ratio ``s`` and ``s = n . w / h(n)`` is a dual
bound, so it is the optimum (zero gap). A wrench with ``n . w > 0`` on a facet with
``h(n) = 0`` (possible with one-sided limits, when zero torque is on the boundary of the
torque box) lies outside the cone of ``Z``: no scaled copy of it is reachable.

Every routine takes plain Python lists and floats of moderate magnitude (the callers scale
by powers of two, :func:`normalise`), so that squares and cross products neither overflow
nor underflow.

Public names (``__all__``), the ones the distribution, the per-cycle solver and the fused
control cycle use:

- :func:`solve`: the optimum from scratch (every facet), an :class:`Answer` with status
  ``"ok"``, :data:`CONE` or :data:`FLAT`; :func:`warm_answer`: the facet spanned by the
  last cycle's joints rebuilt for new columns, if it is still the optimum.
- the per-cycle kernels on the rows of ``A``: :func:`facet3`, :func:`best3` and
  :func:`walk3` (three rows; :data:`EXIT_I` and :data:`EXIT_J` say which spanning joint
  left its range), :func:`facet2` and :func:`best2` (two rows).
- :func:`normalise` and :func:`ldexp`: the power-of-two scaling of the data.
- the tolerances the symbolic form of the warm check (the fused cycle) must share with
  these routines to agree with them: :data:`COPLANAR_COS` (a column in a facet plane) and
  :data:`RANGE_RTOL` (a spanning joint within its range).

Used by :mod:`rppm_opt.problems.distribution` (``method="minmax"``, back-end
``"zonotope"``), :mod:`rppm_opt.problems.distribution_solver` and the fused cycle
(:mod:`rppm_opt.runtime.cycle`).
"""

from __future__ import annotations

import math
from fractions import Fraction

import casadi as ca

from rppm_opt.problems._checks import CHECK_RTOL

__all__ = [
    "CONE",
    "COPLANAR_COS",
    "EXIT_I",
    "EXIT_J",
    "FLAT",
    "RANGE_RTOL",
    "Answer",
    "best2",
    "best3",
    "facet2",
    "facet3",
    "ldexp",
    "normalise",
    "solve",
    "walk3",
    "warm_answer",
    "warm_facet_check",
]

#: Columns whose unit cross product is below this are parallel (no facet of their own).
PARALLEL_SIN = 1e-10
#: Below this unit cross product a pair is thin: its facet's normal is computed exactly
#: (:func:`cross_exact`) and its torques in an orthonormal basis of the facet plane
#: (:func:`_thin_pair`); the per-cycle kernel :func:`facet3` leaves such pairs to
#: :func:`solve`.
THIN_SIN = 1e-6
#: A column is in a facet plane when ``|n . a_k| <= COPLANAR_COS |n| |a_k|``.
COPLANAR_COS = 1e-11
#: Relative tolerance of the spanning joints' range check (to ``s`` times the largest limit).
RANGE_RTOL = 1e-9
#: The same for the per-cycle kernel :func:`facet3`: a spanning joint past its limit by more
#: than rounding is a miss there (the torque clamped to the limit would leave a residual
#: of up to the tolerance, which a nearly degenerate facet turns into a wrong ratio);
#: :func:`solve` takes the cycle.
FAST_RTOL = 1e-12

#: Status strings of :func:`solve`.
CONE = "outside_cone"
FLAT = "flat"


class Answer:
    """A closed-form answer: ratio ``s``, torques ``tau`` and the spanning joints of the facet.

    ``status`` is ``"ok"``, :data:`CONE` (no scaled copy of ``w`` reachable) or :data:`FLAT`
    (the columns do not span the wrench space; ``tau`` is then ``None``).
    """

    __slots__ = ("s", "span", "status", "tau")

    def __init__(self, status: str, s: float, tau: list[float] | None, span: tuple[int, ...]):
        self.status = status
        self.s = s
        self.tau = tau
        self.span = span


def normalise(x: float) -> int:
    """Exponent ``e`` with ``x / 2**e`` in ``[0.5, 1)`` (0 for ``x == 0``)."""
    return math.frexp(x)[1] if x > 0.0 else 0


def ldexp(x: float, e: int) -> float:
    """``x * 2**e``, saturating to infinity (``math.ldexp`` raises on overflow)."""
    try:
        return math.ldexp(x, e)
    except OverflowError:
        return math.copysign(math.inf, x)


def _dot(a, b, m: int) -> float:
    if m == 3:
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    if m == 2:
        return a[0] * b[0] + a[1] * b[1]
    return a[0] * b[0]


def _normals(cols, active, m):
    """Candidate facet normals ``(n, |n|^2, spanning seed)``: pair cross products or perps."""
    out = []
    if m == 3:
        for x, i in enumerate(active):
            a = cols[i]
            aa = _dot(a, a, 3)
            for j in active[x + 1 :]:
                b = cols[j]
                n = (
                    a[1] * b[2] - a[2] * b[1],
                    a[2] * b[0] - a[0] * b[2],
                    a[0] * b[1] - a[1] * b[0],
                )
                nn = _dot(n, n, 3)
                if nn > PARALLEL_SIN * PARALLEL_SIN * aa * _dot(b, b, 3):
                    out.append((n, nn, (i, j)))
    elif m == 2:
        for i in active:
            a = cols[i]
            n = (-a[1], a[0])
            out.append((n, _dot(n, n, 2), (i,)))
    else:
        out.append(((1.0,), 1.0, ()))
    return out


def solve(cols, lo, hi, w, m: int, active=None, normals=None) -> Answer:
    """Exact min-max answer for columns ``cols`` (lists of ``m`` floats) and wrench ``w``.

    Args:
        cols: One column per joint.
        lo, hi: Limits per joint (``lo <= 0 <= hi``).
        w: The wrench, ``m`` floats.
        m: Rows (1, 2 or 3).
        active: Joints that can carry torque (default: every joint with a range and a
            non-zero column); the others get zero torque.
        normals: Candidate facet normals (default: every pair cross product for ``m = 3``,
            every column's perpendicular for ``m = 2``).

    Returns:
        An :class:`Answer`.
    """
    nj = len(cols)
    if active is None:
        active = [k for k in range(nj) if hi[k] > lo[k] and any(cols[k])]
    if not any(w):
        return Answer("ok", 0.0, [0.0] * nj, ())
    if not active:
        return Answer(FLAT, math.inf, None, ())
    if m == 1:
        return _solve_line(cols, lo, hi, w[0], active, nj)
    if m == 3 and normals is None:
        cands = _candidates3(cols, lo, hi, w, active)
        if cands is None:
            return Answer(CONE, math.inf, None, ())
        return _best(cols, lo, hi, w, m, active, cands)
    cands = []
    wn = math.sqrt(_dot(w, w, m))
    for n, nn, seed in normals if normals is not None else _normals(cols, active, m):
        nw = _dot(n, w, m)
        nrm = math.sqrt(nn)
        hp = hn = 0.0
        for k in active:
            if k in seed:
                continue
            c = cols[k]
            p = _dot(n, c, m)
            if p * p <= COPLANAR_COS * COPLANAR_COS * nn * _dot(c, c, m):
                continue
            if p > 0.0:
                hp += hi[k] * p
                hn -= lo[k] * p
            else:
                hp += lo[k] * p
                hn -= hi[k] * p
        for sign, h, val in ((1.0, hp, nw), (-1.0, hn, -nw)):
            if h > 0.0:
                cands.append((val / h, sign, n, nn, seed))
            elif val > COPLANAR_COS * nrm * wn:
                return Answer(CONE, math.inf, None, ())
    return _best(cols, lo, hi, w, m, active, cands)


def _candidates3(cols, lo, hi, w, active):
    """Every pair's facet value ``(n . w / h, sign, n, |n|^2, pair)`` for ``m = 3``, inlined;
    ``None`` when a facet through the origin faces ``w`` (outside the cone)."""
    w0, w1, w2 = w
    wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    norms = {k: cols[k][0] ** 2 + cols[k][1] ** 2 + cols[k][2] ** 2 for k in active}
    par = PARALLEL_SIN * PARALLEL_SIN
    thin = THIN_SIN * THIN_SIN
    cop = COPLANAR_COS * COPLANAR_COS
    cands = []
    for x, i in enumerate(active):
        a0, a1, a2 = cols[i]
        aa = norms[i]
        for j in active[x + 1 :]:
            b0, b1, b2 = cols[j]
            n0 = a1 * b2 - a2 * b1
            n1 = a2 * b0 - a0 * b2
            n2 = a0 * b1 - a1 * b0
            nn = n0 * n0 + n1 * n1 + n2 * n2
            if nn <= par * aa * norms[j]:
                continue
            if nn <= thin * aa * norms[j]:  # a thin pair: its normal to the last bit
                n0, n1, n2 = cross_exact(cols[i], cols[j])
                nn = n0 * n0 + n1 * n1 + n2 * n2
            hp = hn = 0.0
            tol = cop * nn
            for k in active:
                if k in (i, j):
                    continue
                c = cols[k]
                p = n0 * c[0] + n1 * c[1] + n2 * c[2]
                if p * p <= tol * norms[k]:
                    continue
                if p > 0.0:
                    hp += hi[k] * p
                    hn -= lo[k] * p
                else:
                    hp += lo[k] * p
                    hn -= hi[k] * p
            nw = n0 * w0 + n1 * w1 + n2 * w2
            n = (n0, n1, n2)
            if hp > 0.0:
                cands.append((nw / hp, 1.0, n, nn, (i, j)))
            elif nw > COPLANAR_COS * math.sqrt(nn) * wn:
                return None
            if hn > 0.0:
                cands.append((-nw / hn, -1.0, n, nn, (i, j)))
            elif -nw > COPLANAR_COS * math.sqrt(nn) * wn:
                return None
    return cands


def _best(cols, lo, hi, w, m, active, cands):
    """The answer on the facet of largest value (ties: the first that places the torques)."""
    if not cands:
        return Answer(FLAT, math.inf, None, ())
    cands.sort(key=lambda c: -c[0])
    best = cands[0][0]
    if best <= 0.0:  # w = 0 within rounding, or not in the span: the caller checks
        return Answer(FLAT, math.inf, None, ())
    for val, sign, n, nn, seed in cands:
        if val < best * (1.0 - 1e-9):
            break
        ans = facet_answer(cols, lo, hi, w, m, active, n, nn, seed, sign, best)
        if ans is not None:
            return ans
    return Answer(FLAT, math.inf, None, ())


def facet_answer(cols, lo, hi, w, m, active, n, nn, seed, sign, s):
    """Torques on the facet ``sign * n`` at ratio ``s``; ``None`` when ``w / s`` is off it."""
    nj = len(cols)
    tau = [0.0] * nj
    span = list(seed)
    r = list(w)
    for k in active:
        if k in seed:
            continue
        c = cols[k]
        p = _dot(n, c, m)
        if p * p <= COPLANAR_COS * COPLANAR_COS * nn * _dot(c, c, m):
            span.append(k)
            continue
        t = s * (hi[k] if sign * p > 0.0 else lo[k])
        tau[k] = t
        for q in range(m):
            r[q] -= c[q] * t
    tol = RANGE_RTOL * s * max(max(hi), -min(lo))
    if len(span) < m - 1:  # the normal is not that of a facet within the tolerance
        return None
    if len(span) == m - 1:
        if m == 3:
            i, j = span
            a, b = cols[i], cols[j]
            n = (
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            )
            nn = _dot(n, n, 3)
            if nn <= THIN_SIN * THIN_SIN * _dot(a, a, 3) * _dot(b, b, 3):
                free = _thin_pair(a, b, r, s * lo[i], s * hi[i], s * lo[j], s * hi[j], tol)
                if free is None:
                    return None
                tau[i], tau[j] = free
                return Answer("ok", s, tau, tuple(span))
            # r = alpha a + beta b, n = a x b: alpha = (r x b) . n / |n|^2,
            # beta = (a x r) . n / |n|^2
            alpha = (
                (r[1] * b[2] - r[2] * b[1]) * n[0]
                + (r[2] * b[0] - r[0] * b[2]) * n[1]
                + (r[0] * b[1] - r[1] * b[0]) * n[2]
            ) / nn
            beta = (
                (a[1] * r[2] - a[2] * r[1]) * n[0]
                + (a[2] * r[0] - a[0] * r[2]) * n[1]
                + (a[0] * r[1] - a[1] * r[0]) * n[2]
            ) / nn
            free = ((i, alpha), (j, beta))
        else:
            (i,) = span
            a = cols[i]
            free = ((i, _dot(a, r, m) / _dot(a, a, m)),)
        for k, t in free:
            lo_k, hi_k = s * lo[k], s * hi[k]
            if t > hi_k + tol or t < lo_k - tol:
                return None
            tau[k] = min(max(t, lo_k), hi_k)
        return Answer("ok", s, tau, tuple(span))
    # a degenerate facet: the same problem on the facet plane, one dimension lower
    sub = _plane_basis(cols[span[0]], n, m)
    pcols = [[_dot(e, cols[k], m) for e in sub] for k in span]
    pr = [_dot(e, r, m) for e in sub]
    ans = solve(pcols, [s * lo[k] for k in span], [s * hi[k] for k in span], pr, m - 1)
    if ans.status != "ok" or ans.s > 1.0 + RANGE_RTOL:
        return None
    for x, k in enumerate(span):
        tau[k] = ans.tau[x]
    return Answer("ok", s, tau, tuple(span))


def cross_exact(a, b) -> tuple[float, float, float]:
    """``a x b`` rounded once from the exact products (rational arithmetic): accurate to the
    last bit however close to parallel ``a`` and ``b`` are (a thin facet's normal)."""
    a0, a1, a2 = (Fraction(x) for x in a)
    b0, b1, b2 = (Fraction(x) for x in b)
    return float(a1 * b2 - a2 * b1), float(a2 * b0 - a0 * b2), float(a0 * b1 - a1 * b0)


def _thin_pair(a, b, r, lo_a, hi_a, lo_b, hi_b, tol):
    """``r = alpha a + beta b`` for nearly parallel ``a``, ``b``, within the ranges.

    In an orthonormal basis of the facet plane (``e1 = a / |a|``, ``e2`` from the exact
    normal) ``a = (|a|, 0)`` and ``b = (b1, b2)`` with ``b2`` small, so ``beta = r2 / b2``
    carries a large relative error while ``alpha |a| + beta b1 = r1`` holds to rounding.
    Moving ``beta`` by ``d`` along that equation changes ``A tau`` by ``d b2`` only, so
    ``beta`` is clamped into its range when that move is within rounding of ``r``
    (``|d b2| <= 4 eps (|r| + |beta b|)``) and ``alpha`` re-solved from the first equation.
    ``None`` when ``alpha`` is out of range, or ``beta`` by more than rounding: this facet
    does not hold ``r``.
    """
    n = cross_exact(a, b)
    nrm = math.sqrt(_dot(n, n, 3))
    an = math.sqrt(_dot(a, a, 3))
    if nrm == 0.0 or an == 0.0:
        return None
    e1 = [x / an for x in a]
    u = [x / nrm for x in n]
    e2 = [u[1] * e1[2] - u[2] * e1[1], u[2] * e1[0] - u[0] * e1[2], u[0] * e1[1] - u[1] * e1[0]]
    b1, b2 = _dot(b, e1, 3), _dot(b, e2, 3)
    r1, r2 = _dot(r, e1, 3), _dot(r, e2, 3)
    if b2 == 0.0:
        return None
    beta = r2 / b2
    clamped = min(max(beta, lo_b), hi_b)
    if clamped != beta:
        slack = 4.0 * 2.0**-52 * (math.sqrt(_dot(r, r, 3)) + abs(beta) * math.sqrt(_dot(b, b, 3)))
        if abs((beta - clamped) * b2) > slack and (beta > hi_b + tol or beta < lo_b - tol):
            return None
        beta = clamped
    alpha = (r1 - beta * b1) / an
    if alpha > hi_a + tol or alpha < lo_a - tol:
        return None
    return min(max(alpha, lo_a), hi_a), beta


def _plane_basis(a, n, m):
    """Orthonormal basis of the plane normal to ``n`` (``m = 3``) or of the line normal to it."""
    an = math.sqrt(_dot(a, a, m))
    e1 = [x / an for x in a]
    if m == 2:
        return [e1]
    nn = math.sqrt(_dot(n, n, 3))
    u = [x / nn for x in n]
    e2 = [u[1] * e1[2] - u[2] * e1[1], u[2] * e1[0] - u[0] * e1[2], u[0] * e1[1] - u[1] * e1[0]]
    return [e1, e2]


def _solve_line(cols, lo, hi, r, active, nj):
    """One row: ``sum_k c_k tau_k = r``; every joint at ``t`` times the limit on its side."""
    h = 0.0
    for k in active:
        c = cols[k][0]
        if r > 0.0:
            h += hi[k] * c if c > 0.0 else lo[k] * c
        else:
            h -= lo[k] * c if c > 0.0 else hi[k] * c
    if h <= 0.0:
        return Answer(CONE, math.inf, None, ())
    t = abs(r) / h
    tau = [0.0] * nj
    for k in active:
        c = cols[k][0]
        if c != 0.0:
            tau[k] = t * (hi[k] if (c > 0.0) == (r > 0.0) else lo[k])
    return Answer("ok", t, tau, tuple(active))


def warm_answer(cols, lo, hi, w, m: int, seed: tuple[int, ...]) -> Answer | None:
    """The facet spanned by ``seed`` rebuilt for these columns, if it is still the optimum.

    ``None`` when another column lies in the facet plane, the facet does not face ``w``
    or a spanning joint leaves its range (then the optimum is on another facet). When it
    returns an answer, that answer is optimal: primal feasible at ``s`` with ``s`` the dual
    bound of the facet normal.
    """
    if m == 3:
        i, j = seed
        a, b = cols[i], cols[j]
        n0 = a[1] * b[2] - a[2] * b[1]
        n1 = a[2] * b[0] - a[0] * b[2]
        n2 = a[0] * b[1] - a[1] * b[0]
        nw = n0 * w[0] + n1 * w[1] + n2 * w[2]
    else:
        (i,) = seed
        a = cols[i]
        n0, n1, n2 = -a[1], a[0], 0.0
        nw = n0 * w[0] + n1 * w[1]
    sgn = 1.0
    if nw < 0.0:  # the facet of this pair whose outward normal is on the side of w
        n0, n1, n2, nw, sgn = -n0, -n1, -n2, -nw, -1.0
    nn = n0 * n0 + n1 * n1 + n2 * n2
    cop = COPLANAR_COS * COPLANAR_COS * nn
    h = 0.0
    proj = [0.0] * len(cols)
    for k, c in enumerate(cols):
        if k in seed:
            continue
        if m == 3:
            p = n0 * c[0] + n1 * c[1] + n2 * c[2]
            cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        else:
            p = n0 * c[0] + n1 * c[1]
            cc = c[0] * c[0] + c[1] * c[1]
        if cc == 0.0:
            continue  # a zero column: no torque
        if p * p <= cop * cc:
            return None  # another column in the facet plane: a degenerate facet
        proj[k] = p
        h += hi[k] * p if p > 0.0 else lo[k] * p
    if h <= 0.0:
        return None
    s = nw / h
    tau = [0.0] * len(cols)
    r0, r1, r2 = w[0], w[1], (w[2] if m == 3 else 0.0)
    for k, c in enumerate(cols):
        p = proj[k]
        if p == 0.0:
            continue
        t = s * (hi[k] if p > 0.0 else lo[k])
        tau[k] = t
        r0 -= c[0] * t
        r1 -= c[1] * t
        if m == 3:
            r2 -= c[2] * t
    tol = RANGE_RTOL * s * max(max(hi), -min(lo))
    if m == 3:
        # r = alpha a + beta b with sgn n = a x b (Cramer's rule through triple products)
        alpha = (
            sgn
            * (
                (r1 * b[2] - r2 * b[1]) * n0
                + (r2 * b[0] - r0 * b[2]) * n1
                + (r0 * b[1] - r1 * b[0]) * n2
            )
            / nn
        )
        beta = (
            sgn
            * (
                (a[1] * r2 - a[2] * r1) * n0
                + (a[2] * r0 - a[0] * r2) * n1
                + (a[0] * r1 - a[1] * r0) * n2
            )
            / nn
        )
        if alpha > s * hi[i] + tol or alpha < s * lo[i] - tol:
            return None
        if beta > s * hi[j] + tol or beta < s * lo[j] - tol:
            return None
        tau[i] = min(max(alpha, s * lo[i]), s * hi[i])
        tau[j] = min(max(beta, s * lo[j]), s * hi[j])
    else:
        alpha = (a[0] * r0 + a[1] * r1) / (a[0] * a[0] + a[1] * a[1])
        if alpha > s * hi[i] + tol or alpha < s * lo[i] - tol:
            return None
        tau[i] = min(max(alpha, s * lo[i]), s * hi[i])
    return Answer("ok", s, tau, seed)


def warm_facet_check(A, w, e_i, e_j, lo, hi) -> tuple:
    """:func:`warm_answer`'s test of the warm facet in CasADi symbols, for a compiled
    control cycle (the warm check of :class:`~rppm_opt.problems.distribution_solver.
    DistributionSolver`, ``"zonotope"``, min-max; the same tests and tolerances).

    Args:
        A: ``(m, n)`` wrench matrix (SX), ``m`` 2 or 3.
        w: ``(m,)`` wrench (SX).
        e_i, e_j: the warm facet's spanning joints (``DistributionSolver.warm_span``)
            as one-hot vectors (SX inputs; ``e_j`` unused for ``m = 2``).
        lo, hi: the torque limits (numbers, one per joint).

    Returns:
        ``(tau, s, ok)``: the torques, the ratio ``s`` and the flag that the facet is still
        optimal: the same tests and tolerances as the numeric warm answer (another column
        in the facet plane, a facet that does not face ``w``, a spanning joint out of its
        range: not ok), and ``s <= 1``, since a wrench beyond reach goes to the solver for
        its status and scaling. Locked joints (``lo = hi``) carry no torque; zero columns
        none.
    """
    lo, hi = [float(v) for v in lo], [float(v) for v in hi]
    n, m = len(lo), A.shape[0]
    moving = [k for k in range(n) if hi[k] > lo[k]]
    span = e_i + e_j if m == 3 else e_i
    a = A @ e_i
    if m == 3:
        b = A @ e_j
        nvec = ca.cross(a, b)
    else:
        nvec = ca.vertcat(-a[1], a[0])
    nw = ca.dot(nvec, w)
    flip = ca.if_else(nw < 0, -1.0, 1.0)
    nvec, nw = flip * nvec, flip * nw
    nn = ca.dot(nvec, nvec)
    cop = COPLANAR_COS * COPLANAR_COS * nn
    h, degenerate = ca.SX(0), ca.SX(0)
    proj = {}
    for k in moving:
        ck = A[:, k]
        pk = ca.dot(nvec, ck)
        cc = ca.dot(ck, ck)
        live = (1 - span[k]) * (cc != 0)
        proj[k] = (pk, live)
        degenerate = ca.fmax(degenerate, live * (pk * pk <= cop * cc))
        h = h + live * ca.if_else(pk > 0, hi[k] * pk, lo[k] * pk)
    s = nw / h
    tau_off = ca.SX.zeros(n)
    for k, (pk, live) in proj.items():
        tau_off[k] = live * s * ca.if_else(pk > 0, hi[k], lo[k])
    r = w - A @ tau_off
    big = max(max(hi[k] for k in moving), -min(lo[k] for k in moving))
    tol = RANGE_RTOL * s * big
    ok = (1 - degenerate) * (h > 0) * (s <= 1.0 + CHECK_RTOL)
    if m == 3:
        alpha = flip * ca.dot(ca.cross(r, b), nvec) / nn
        beta = flip * ca.dot(ca.cross(a, r), nvec) / nn
        free = [(e_i, alpha), (e_j, beta)]
    else:
        free = [(e_i, ca.dot(a, r) / ca.dot(a, a))]
    tau = tau_off
    for e_k, t in free:
        hi_k, lo_k = s * ca.dot(e_k, ca.DM(hi)), s * ca.dot(e_k, ca.DM(lo))
        ok = ok * (t <= hi_k + tol) * (t >= lo_k - tol)
        tau = tau + e_k * ca.fmin(ca.fmax(t, lo_k), hi_k)
    return tau, s, ok


def facet3(r0, r1, r2, lo, hi, w0, w1, w2, i, j, others, tau, big):
    """Certificate of one facet for three rows, on the rows of ``A`` (the per-cycle kernel).

    The facet spanned by columns ``i`` and ``j`` (outward normal ``n = +-(a_i x a_j)``, the
    sign facing ``w``): every joint in ``others`` at ``s`` times the limit on the side of
    ``sign(n . a_k)``, ``s = n . w / h(n)``, and ``i``, ``j`` from ``r = alpha a_i + beta a_j``
    (Cramer's rule through triple products). Primal feasible at ``s`` with ``s`` the dual
    bound of ``n``: the optimum (zero gap). Same tests as :func:`warm_answer` with the range
    tolerance :data:`FAST_RTOL`; a thin pair (``|a_i x a_j| <= THIN_SIN |a_i| |a_j|``) is left
    to :func:`solve`, which computes its normal exactly.

    Args:
        r0, r1, r2: The rows of ``A`` (lists of ``n`` floats, moderate magnitudes).
        lo, hi: Limits per joint (lists of ``n``).
        w0, w1, w2: The wrench.
        i, j: The spanning joints.
        others: Every other joint that can carry torque (not ``i``, ``j``, not locked).
        tau: List of ``n`` floats; on success the torques of ``others``, ``i`` and ``j``
            are written into it (entries of other joints are left as they are).
        big: The largest limit magnitude (the range check's tolerance is
            ``FAST_RTOL * s * big``).

    Returns:
        The ratio ``s`` (> 0) when this facet certifies the optimum. Otherwise ``tau`` is
        partly written and the result says why: :data:`EXIT_I` (``-1.0``) or :data:`EXIT_J`
        (``-2.0``) when joint ``i`` (``j``) leaves its range, the larger relative excess
        if both do (the ray of ``w`` leaves the facet across the ridge where that joint is
        at its limit; see :func:`walk3`); ``0.0`` for anything else (a thin pair,
        another non-zero column in the facet plane, ``h <= 0``).
    """
    a0, a1, a2 = r0[i], r1[i], r2[i]
    b0, b1, b2 = r0[j], r1[j], r2[j]
    n0 = a1 * b2 - a2 * b1
    n1 = a2 * b0 - a0 * b2
    n2 = a0 * b1 - a1 * b0
    nw = n0 * w0 + n1 * w1 + n2 * w2
    sgn = 1.0
    if nw < 0.0:
        n0, n1, n2, nw, sgn = -n0, -n1, -n2, -nw, -1.0
    nn = n0 * n0 + n1 * n1 + n2 * n2
    if nn <= _THIN2 * (a0 * a0 + a1 * a1 + a2 * a2) * (b0 * b0 + b1 * b1 + b2 * b2):
        return 0.0  # a thin (or parallel) pair: solve() computes its normal exactly
    cop = _COP2 * nn
    h = q0 = q1 = q2 = 0.0
    for k in others:
        c0 = r0[k]
        c1 = r1[k]
        c2 = r2[k]
        p = n0 * c0 + n1 * c1 + n2 * c2
        lim = hi[k] if p > 0.0 else lo[k]
        if p * p <= cop * (c0 * c0 + c1 * c1 + c2 * c2):
            if c0 == 0.0 and c1 == 0.0 and c2 == 0.0:
                tau[k] = 0.0  # a zero column carries nothing
                continue
            return 0.0  # another column in the facet plane: a degenerate facet
        tau[k] = lim
        h += lim * p
        q0 += lim * c0
        q1 += lim * c1
        q2 += lim * c2
    if not h > 0.0:
        return 0.0
    s = nw / h
    x0 = w0 - s * q0
    x1 = w1 - s * q1
    x2 = w2 - s * q2
    for k in others:
        tau[k] *= s
    # r = alpha a + beta b with sgn n = a x b
    alpha = sgn * ((x1 * b2 - x2 * b1) * n0 + (x2 * b0 - x0 * b2) * n1 + (x0 * b1 - x1 * b0) * n2)
    beta = sgn * ((a1 * x2 - a2 * x1) * n0 + (a2 * x0 - a0 * x2) * n1 + (a0 * x1 - a1 * x0) * n2)
    alpha /= nn
    beta /= nn
    tol = FAST_RTOL * s * big
    lo_i, hi_i, lo_j, hi_j = s * lo[i], s * hi[i], s * lo[j], s * hi[j]
    if alpha > hi_i + tol or alpha < lo_i - tol or beta > hi_j + tol or beta < lo_j - tol:
        ei = (alpha - hi_i) / (hi_i - lo_i) if alpha > hi_i else (lo_i - alpha) / (hi_i - lo_i)
        ej = (beta - hi_j) / (hi_j - lo_j) if beta > hi_j else (lo_j - beta) / (hi_j - lo_j)
        return EXIT_I if ei >= ej else EXIT_J
    tau[i] = hi_i if alpha > hi_i else (lo_i if alpha < lo_i else alpha)
    tau[j] = hi_j if beta > hi_j else (lo_j if beta < lo_j else beta)
    return s


_THIN2 = THIN_SIN * THIN_SIN
_COP2 = COPLANAR_COS * COPLANAR_COS
#: :func:`facet3`'s answers when the first (second) spanning joint leaves its range.
EXIT_I = -1.0
EXIT_J = -2.0


def _bound3(r0, r1, r2, lo, hi, w0, w1, w2, i, j, others):
    """``(n . w, h(n))`` of the facet spanned by columns ``i`` and ``j`` (3 rows):
    ``n = a_i x a_j`` on the side facing ``w``, ``h`` its support value over ``others``.
    ``n . w / h`` is a dual bound of the optimum when ``h > 0``."""
    a0, a1, a2 = r0[i], r1[i], r2[i]
    b0, b1, b2 = r0[j], r1[j], r2[j]
    n0 = a1 * b2 - a2 * b1
    n1 = a2 * b0 - a0 * b2
    n2 = a0 * b1 - a1 * b0
    nw = n0 * w0 + n1 * w1 + n2 * w2
    if nw < 0.0:
        n0, n1, n2, nw = -n0, -n1, -n2, -nw
    h = 0.0
    for q in others:
        p = n0 * r0[q] + n1 * r1[q] + n2 * r2[q]
        h += hi[q] * p if p > 0.0 else lo[q] * p
    return nw, h


def walk3(r0, r1, r2, lo, hi, w0, w1, w2, keep, cands, others):
    """The facet across a ridge: the spanning pair ``(keep, k)`` of best dual bound.

    When a spanning joint of a facet leaves its range, the ray of ``w`` leaves the facet
    across the ridge (an edge of the zonotope along ``a_keep``) where that joint is at its
    limit. Every facet through that ridge is spanned by ``a_keep`` and one more column
    ``a_k``; for each candidate ``k`` this returns the largest dual bound
    ``|n . w| / h(n)`` with ``n = a_keep x a_k`` on the side facing ``w``, ``h`` the support
    value over the other moving joints. Any ``n`` gives a lower bound of the optimum (weak
    duality), so the largest one is the neighbour the ray enters (for a move within the
    facet's neighbourhood); the caller certifies it with :func:`facet3`, exactly as any
    other facet.

    Args:
        r0, r1, r2: The rows of ``A``.
        lo, hi: Limits per joint.
        w0, w1, w2: The wrench.
        keep: The spanning joint that stays.
        cands: The candidates ``k`` (the moving joints but ``keep`` and the one that left).
        others: Per spanning pair ``(i, j)``, ``i < j``, the other moving joints.

    Returns:
        The best ``k``, or ``-1`` when no candidate has ``h > 0``.
    """
    best, kbest = -1.0, -1
    for k in cands:
        nw, h = _bound3(r0, r1, r2, lo, hi, w0, w1, w2, keep, k,
                        others[(keep, k) if keep < k else (k, keep)])  # fmt: skip
        if h > 0.0 and nw > best * h:
            best, kbest = nw / h, k
    return kbest


def best3(r0, r1, r2, lo, hi, w0, w1, w2, pairs, others):
    """The spanning pair of largest dual bound ``|n . w| / h(n)`` over every facet (3 rows).

    ``n = a_i x a_j`` on the side facing ``w``, ``h`` its support value over ``others[(i, j)]``.
    The optimum is the largest bound (the facet the ray of ``w`` meets); the caller
    certifies the pair with :func:`facet3`. ``None`` when some pair has ``h <= 0`` with a
    wrench not in its plane (a facet through the origin: outside the cone, or zero columns;
    the general closed form decides) or no pair has a bound.
    """
    best, pbest = 0.0, None
    for pair in pairs:
        nw, h = _bound3(r0, r1, r2, lo, hi, w0, w1, w2, pair[0], pair[1], others[pair])
        if not h > 0.0:
            return None
        if nw > best * h:
            best, pbest = nw / h, pair
    return pbest


def facet2(r0, r1, lo, hi, w0, w1, i, others, tau, big):
    """Certificate of one edge for two rows (the per-cycle kernel; :func:`facet3`'s twin).

    The edge spanned by column ``i`` (outward normal ``n = +-perp(a_i)``, the sign facing
    ``w``): every joint in ``others`` at ``s`` times the limit on the side of
    ``sign(n . a_k)``, ``s = n . w / h(n)``, joint ``i`` from ``r = alpha a_i``. Optimal
    when ``alpha`` is within ``[s lo_i, s hi_i]`` (tolerance :data:`FAST_RTOL`).

    Returns:
        ``s`` (> 0) on success; :data:`EXIT_I` when joint ``i`` leaves its range; ``0.0``
        when another non-zero column is parallel to ``a_i`` or ``h <= 0``.
    """
    a0, a1 = r0[i], r1[i]
    n0, n1 = -a1, a0
    nw = n0 * w0 + n1 * w1
    if nw < 0.0:
        n0, n1, nw = -n0, -n1, -nw
    nn = n0 * n0 + n1 * n1
    cop = _COP2 * nn
    h = q0 = q1 = 0.0
    for k in others:
        c0 = r0[k]
        c1 = r1[k]
        p = n0 * c0 + n1 * c1
        lim = hi[k] if p > 0.0 else lo[k]
        if p * p <= cop * (c0 * c0 + c1 * c1):
            if c0 == 0.0 and c1 == 0.0:
                tau[k] = 0.0
                continue
            return 0.0  # a parallel column: a degenerate edge
        tau[k] = lim
        h += lim * p
        q0 += lim * c0
        q1 += lim * c1
    if not h > 0.0:
        return 0.0
    s = nw / h
    for k in others:
        tau[k] *= s
    alpha = (a0 * (w0 - s * q0) + a1 * (w1 - s * q1)) / nn
    tol = FAST_RTOL * s * big
    lo_i, hi_i = s * lo[i], s * hi[i]
    if alpha > hi_i + tol or alpha < lo_i - tol:
        return EXIT_I
    tau[i] = hi_i if alpha > hi_i else (lo_i if alpha < lo_i else alpha)
    return s


def best2(r0, r1, lo, hi, w0, w1, spans, others):
    """:func:`best3` for two rows: the column whose edge has the largest dual bound."""
    best, sbest = 0.0, None
    for span in spans:
        (i,) = span
        n0, n1 = -r1[i], r0[i]
        nw = n0 * w0 + n1 * w1
        if nw < 0.0:
            n0, n1, nw = -n0, -n1, -nw
        h = 0.0
        for q in others[span]:
            p = n0 * r0[q] + n1 * r1[q]
            h += hi[q] * p if p > 0.0 else lo[q] * p
        if not h > 0.0:
            return None
        if nw > best * h:
            best, sbest = nw / h, span
    return sbest
