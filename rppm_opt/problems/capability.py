"""Exact force capability: the reachable wrench set as a zonotope.

With ``n`` actuated joints, wrench matrix ``A`` (``m x n``, ``m`` = 3 rows fx, fy, mz or
``m`` = 2 rows fx, fy) and torque limits ``lo <= tau <= hi``, the reachable wrenches form

    Z = {A tau : lo <= tau <= hi} = c + sum_i [-1, 1] g_i,
    c = A (lo + hi) / 2,   g_i = a_i (hi_i - lo_i) / 2,

a zonotope: the Minkowski sum of one segment per joint. Its facets follow in closed form
from the hyperplane-shifting method (Gouttefarde and Krut, "Characterization of parallel
manipulator available wrench set facets", ARK 2010; also Skuric et al., pycapacity):

- ``m = 3``: every facet normal is ``n = a_i x a_j`` (normalised, both signs) for a pair of
  non-parallel columns; ``m = 2``: every edge normal is perpendicular to one column.
- The facet offset is the support value ``h = max_{lo <= tau <= hi} n . A tau =
  sum_k max(hi_k n . a_k, lo_k n . a_k)``: on that facet every joint with ``n . a_k != 0``
  is at a limit (``hi_k`` if ``n . a_k > 0``) and the joints with ``n . a_k = 0`` (the pair
  and any column coplanar with it) span the facet.

So ``Z = {w : N w <= h}`` without an LP, and

- the capacity along a direction ``d`` is ``min_{n_k . d > 0} h_k / (n_k . d)``;
- the gauge ``max_k n_k . w / h_k`` is the smallest ``s`` with ``w`` in ``s Z``: the exact
  min-max torque ratio of :mod:`rppm_opt.problems.distribution`;
- the force polygon at fixed moment ``mz`` is the half-plane intersection
  ``n_xy . f <= h - n_z mz``, whose edges inherit the facets' limiting joints.

Facets exist only when the columns with a non-zero torque range span all ``m`` rows; a
lower-dimensional set raises :class:`~rppm_opt.errors.RankDeficientError` (the per-direction
LP :func:`capacity_lp` still works there).

The module also holds the references used to check it: :func:`capacity_lp` /
:func:`polygon_lp` (one LP per direction, HiGHS) and :func:`capacity_scaling` (the thesis's
scaling factors with the square inverse or the pseudo-inverse, section 5.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np
from scipy.optimize import linprog

from rppm_opt.errors import (
    InfeasibleWrenchError,
    InvalidInputError,
    InvalidSettingError,
    NonFiniteInputError,
    RankDeficientError,
    RPPMError,
    ShapeError,
    SolverError,
    TorqueLimitError,
)
from rppm_opt.problems import _checks, kernels
from rppm_opt.problems.backends.base import HIGHS_OPTIONS
from rppm_opt.problems.kernels import kernel
from rppm_opt.problems.limits import TorqueLimits, torque_limits
from rppm_opt.problems.linear import nonredundant_torques, pinv_torques

__all__ = [
    "ForcePolygon",
    "MomentRange",
    "PolygonLP",
    "RayExit",
    "RayLP",
    "WrenchZonotope",
    "ZonotopeBatch",
    "batch_capacity",
    "batch_max_moment",
    "batch_worst_force",
    "capacity",
    "capacity_lp",
    "capacity_scaling",
    "force_polygon",
    "max_moment",
    "moment_capacity",
    "polygon_lp",
    "ray_lp",
    "stack_matrices",
    "worst_force",
    "wrench_zonotope",
    "zonotope_batch",
]

#: Relative tolerance for parallel columns (sine of their angle) and for joints that span
#: a facet (projection on its normal over the column's size).
PARALLEL_RTOL = 1e-10
#: Smallest singular value, relative to the largest, of the unit generating columns for
#: which the set counts as full-dimensional. Thinner sets are flat for this module
#: (:class:`~rppm_opt.errors.RankDeficientError`): the rounding of the facet normals
#: moves their facets by about ``eps / ratio`` of the set's size, which this bound keeps
#: near 1e-9 (the per-direction LP still answers).
FLAT_RTOL = 1e-8
#: Relative tolerance (to the size of the set) for membership and vertex tests.
SET_RTOL = 1e-10
#: A facet normal counts as crossing a direction (scaled to a largest entry of 1) when
#: their product exceeds this; below it the facet is parallel to the direction.
DIRECTION_RTOL = 1e-13
#: Tolerance (times the size of the set) of a polygon vertex on the facet inequalities
#: (about 1e-12): a few thousand units of roundoff, the error of offsets and
#: intersections near a vertex where several facets nearly meet. Much looser and points
#: slide along facets nearly parallel to each other or to the slicing plane.
_EPS = float(np.finfo(float).eps)
VERTEX_EPS = 4096.0 * _EPS
#: A facet is a line of a force polygon when its normal's (fx, fy) part exceeds this.
LINE_RTOL = 1e-12
#: Two unit facet normals closer than this (largest entry) are the same facet.
DUPLICATE_ATOL = 1e-12


class RayExit(NamedTuple):
    """Where the ray ``offset + t * direction`` leaves the wrench set.

    Attributes:
        value: Largest ``t`` with ``offset + t * direction`` reachable.
        facet: Index of the facet it leaves through (a tie picks the first).
        joints_at_limit: Joints at a torque limit on that facet.
    """

    value: float
    facet: int
    joints_at_limit: tuple[int, ...]


class MomentRange(NamedTuple):
    """A pair of non-negative moment magnitudes (N m), counter-clockwise and clockwise."""

    positive: float
    negative: float


@dataclass(frozen=True, eq=False)
class WrenchZonotope:
    """H-representation ``{w : normals @ w <= offsets}`` of ``{A tau : lo <= tau <= hi}``.

    Build it with :func:`wrench_zonotope` (the pose of a :class:`ZonotopeBatch` of one,
    with its candidate facets reduced to the distinct ones).

    Attributes:
        matrix: The wrench matrix ``A``, ``(m, n)``.
        limits: The torque limits.
        normals: Unit facet normals, ``(k, m)``.
        offsets: Facet offsets ``h``, ``(k,)``.
        signs: ``(k, n)`` int8: ``+1`` where a joint is at its upper limit on the facet,
            ``-1`` at its lower limit, ``0`` where it spans the facet or is no generator.
        generators: ``(n,)`` joints that generate the set: a torque range and a non-zero
            column (locked joints and zero columns only shift it, or not at all).
    """

    matrix: np.ndarray
    limits: TorqueLimits
    normals: np.ndarray
    offsets: np.ndarray
    signs: np.ndarray
    generators: np.ndarray

    @property
    def dim(self) -> int:
        """Number of wrench components ``m``."""
        return self.matrix.shape[0]

    @property
    def centre(self) -> np.ndarray:
        """The wrench of the mid-range torques, ``A (lo + hi) / 2``."""
        return self.matrix @ self.limits.centre

    def _tol(self) -> float:
        return SET_RTOL * _set_size(self.matrix, self.limits)

    def joints_at_limit(self, facet: int) -> tuple[int, ...]:
        """Joints at a torque limit on ``facet``."""
        return tuple(int(i) for i in np.flatnonzero(self.signs[facet]))

    def spanning_joints(self, facet: int) -> tuple[int, ...]:
        """Joints free to move on ``facet`` (their columns lie in its plane)."""
        return tuple(int(i) for i in np.flatnonzero((self.signs[facet] == 0) & self.generators))

    def contains(self, wrench: Any) -> bool:
        """True when ``wrench`` is reachable (within a relative tolerance)."""
        w = _checks.vector(wrench, self.dim, "wrench")
        return bool(np.all(self.normals @ w <= self.offsets + self._tol()))

    def support(self, direction: Any) -> float:
        """Support value ``max_{w in Z} direction . w`` (closed form, no facets needed)."""
        d = _checks.vector(direction, self.dim, "direction")
        return _support(self.matrix, self.limits, d)

    def ray(self, direction: Any, offset: Any = None) -> RayExit:
        """Exit of the ray ``offset + t * direction`` (``offset`` defaults to zero).

        Raises:
            ShapeError, NonFiniteInputError: Bad ``direction`` or ``offset``.
            InvalidInputError: A zero direction.
            InfeasibleWrenchError: The line misses the set, or leaves it behind ``t = 0``
                never having entered (no reachable point on it).
        """
        d = _direction(direction, self.dim)
        o = np.zeros(self.dim) if offset is None else _checks.vector(offset, self.dim, "offset")
        scale = float(np.max(np.abs(d)))
        d = d / scale
        nd = self.normals @ d
        slack = self.offsets - self.normals @ o
        tol = self._tol()
        up = nd > DIRECTION_RTOL
        down = nd < -DIRECTION_RTOL
        flat = ~(up | down)
        if np.any(slack[flat] < -tol):
            raise InfeasibleWrenchError(
                f"the line {o.tolist()} + t {(d * scale).tolist()} does not meet the wrench set"
            )
        t_up = slack[up] / nd[up]
        t_max = float(np.min(t_up))
        t_min = float(np.max(slack[down] / nd[down], initial=-np.inf))
        if t_min > t_max + tol / float(np.max(np.abs(nd))):
            raise InfeasibleWrenchError(
                f"the line {o.tolist()} + t {(d * scale).tolist()} does not meet the wrench set"
            )
        facet = int(np.flatnonzero(up)[int(np.argmin(t_up))])
        return RayExit(t_max / scale, facet, self.joints_at_limit(facet))

    def capacity(self, direction: Any) -> float:
        """Largest ``t`` with ``t * direction`` reachable (see :func:`capacity`)."""
        return self.ray(direction).value

    def gauge(self, wrench: Any) -> tuple[float, int]:
        """Smallest ``s >= 0`` with ``wrench`` in ``s Z``, and the facet that attains it.

        For limits that contain zero this is the exact min-max torque ratio of
        ``wrench``: ``min {max_i ratio_i(tau) : A tau = wrench}``. ``inf`` when no
        scaled copy of the set reaches the wrench (zero is on the boundary).
        """
        self.limits.require_zero()
        w = _checks.vector(wrench, self.dim, "wrench")
        nw = self.normals @ w
        tol = self._tol()
        pos = self.offsets > tol
        if np.any(~pos & (nw > tol * max(float(np.linalg.norm(w)), 1.0))):
            k = int(np.flatnonzero(~pos & (nw > 0))[0])
            return np.inf, k
        ratios = np.where(pos, nw / np.where(pos, self.offsets, 1.0), -np.inf)
        k = int(np.argmax(ratios))
        return max(float(ratios[k]), 0.0), k

    def boundary_torques(self, facet: int, wrench: Any) -> np.ndarray | None:
        """Torques within the limits that produce ``wrench``, a point on ``facet``.

        Joints at a limit on the facet take that limit, joints that generate nothing
        (locked, zero column) the torque in their range nearest zero, and the spanning
        joints solve the rest by least squares. Returns ``None`` when the spanning joints
        would leave their ranges (the point is not on that facet) or when more joints
        span the facet than the least-squares step can place (a degenerate facet; use an
        LP).
        """
        w = _checks.vector(wrench, self.dim, "wrench")
        lo, hi = self.limits.lo, self.limits.hi
        sg = self.signs[facet]
        free = (sg == 0) & self.generators
        tau = np.where(sg > 0, hi, np.where(sg < 0, lo, np.clip(0.0, lo, hi))).astype(float)
        if np.count_nonzero(free) > self.dim - 1:
            return None
        if free.any():
            rest = w - self.matrix[:, ~free] @ tau[~free]
            tau[free] = np.linalg.lstsq(self.matrix[:, free], rest, rcond=None)[0]
        span = float(np.max(hi - lo, initial=0.0))
        tol = _checks.CHECK_RTOL * max(span, 1e-300)
        if np.any(tau < lo - tol) or np.any(tau > hi + tol):
            return None
        size = _set_size(self.matrix, self.limits)
        residual = np.linalg.norm(self.matrix @ tau - w)
        if residual > _checks.CHECK_RTOL * max(float(np.linalg.norm(w)), size):
            return None
        return np.clip(tau, lo, hi)

    def moment_capacity(self) -> MomentRange:
        """Pure-moment capacity: largest ``mz`` of each sign with ``fx = fy = 0``."""
        self._require_moment()
        return MomentRange(self.capacity((0.0, 0.0, 1.0)), self.capacity((0.0, 0.0, -1.0)))

    def max_moment(self) -> MomentRange:
        """Largest ``mz`` of each sign anywhere in the set (any ``fx``, ``fy``)."""
        self._require_moment()
        return MomentRange(self.support((0.0, 0.0, 1.0)), self.support((0.0, 0.0, -1.0)))

    def _require_moment(self) -> None:
        if self.dim != 3:
            raise ShapeError("a 2-row wrench matrix (fx, fy) has no moment component")

    def slice(self, mz: float = 0.0) -> ForcePolygon:
        """The force polygon ``{(fx, fy) : (fx, fy, mz) in Z}`` (the set itself if m = 2).

        The vertices are the pairwise intersections of the facet lines that satisfy every
        facet inequality of the 3-D set (tested in wrench units, so a facet nearly
        parallel to the slicing plane cannot magnify the tolerance); their convex hull is
        the polygon.

        Raises:
            InfeasibleWrenchError: No reachable wrench has this ``mz``.
            ShapeError: ``mz`` non-zero with a 2-row matrix.
        """
        mz = _checks.scalar(mz, "mz")
        tol = self._tol()
        if self.dim == 2:
            if mz != 0.0:
                raise ShapeError("a 2-row wrench matrix (fx, fy) has no moment component")
            nxy, b3 = self.normals, self.offsets.copy()
        else:
            top, bottom = self.max_moment()
            if not -bottom - tol <= mz <= top + tol:
                raise InfeasibleWrenchError(
                    f"no reachable wrench has mz = {mz}; mz ranges over [{-bottom}, {top}]"
                )
            nxy = self.normals[:, :2]
            b3 = self.offsets - self.normals[:, 2] * mz
        norm = np.linalg.norm(nxy, axis=1)
        index = np.flatnonzero(norm > LINE_RTOL)
        lines = nxy[index] / norm[index, None]
        b = b3[index] / norm[index]
        # vertices are tested against the rounding error of the facet offsets only: a
        # looser tolerance lets points slide along facets nearly parallel to the plane
        vertex_tol = VERTEX_EPS * _set_size(self.matrix, self.limits)
        vertices, edge_lines = _halfplane_polygon(nxy, b3, lines, b, vertex_tol)
        facets = index[edge_lines]
        return ForcePolygon(
            vertices=vertices,
            mz=float(mz),
            edge_normals=lines[edge_lines],
            edge_offsets=b[edge_lines],
            edge_facets=facets,
            edge_signs=self.signs[facets],
        )


@dataclass(frozen=True, eq=False)
class ForcePolygon:
    """Exact force polygon at a fixed moment: vertices and per-edge limiting joints.

    Behaves as its ``(k, 2)`` vertex array under ``np.asarray``. Edge ``e`` joins
    ``vertices[e]`` and ``vertices[(e + 1) % k]``.

    Attributes:
        vertices: ``(k, 2)`` vertices (fx, fy), counter-clockwise.
        mz: The moment of the slice (0 for a 2-row matrix).
        edge_normals: ``(k, 2)`` outward unit normals of the edges.
        edge_offsets: ``(k,)`` offsets: the edge lies on ``edge_normals[e] . f = offset``.
        edge_facets: ``(k,)`` facet of the zonotope each edge lies on.
        edge_signs: ``(k, n)`` int8: ``+1`` / ``-1`` joints at their upper / lower limit
            along the edge, ``0`` the joints that vary along it.
    """

    vertices: np.ndarray
    mz: float
    edge_normals: np.ndarray
    edge_offsets: np.ndarray
    edge_facets: np.ndarray
    edge_signs: np.ndarray

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        return self.vertices if dtype is None else self.vertices.astype(dtype)

    def __len__(self) -> int:
        return len(self.vertices)

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the vertex array."""
        return self.vertices.shape

    @property
    def edge_joints_at_limit(self) -> tuple[tuple[int, ...], ...]:
        """For each edge, the joints held at a torque limit along it."""
        return tuple(tuple(int(i) for i in np.flatnonzero(s)) for s in self.edge_signs)

    def radius(self, angles: Any) -> np.ndarray:
        """Capacity of the slice along unit directions at ``angles`` (rad) from +fx.

        Needs the origin inside the polygon (as for any zero-centred capacity).
        """
        th = np.asarray(angles, dtype=float)
        u = np.stack([np.cos(th), np.sin(th)], axis=-1)
        nu = u @ self.edge_normals.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(nu > DIRECTION_RTOL, self.edge_offsets / nu, np.inf)
        return np.min(t, axis=-1)

    def area(self) -> float:
        """Area of the polygon (shoelace formula)."""
        x, y = self.vertices[:, 0], self.vertices[:, 1]
        return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _halfplane_polygon(nxy, b3, lines, b, tol: float):
    """Vertices (counter-clockwise) of ``{f : nxy @ f <= b3}`` and each edge's line index.

    ``lines``/``b`` are the rows of ``nxy``/``b3`` with a non-negligible ``nxy``, scaled to
    unit normals. Small sets (tens of half-planes): every pairwise intersection of the
    lines is a candidate, kept when it satisfies every (unscaled) inequality within
    ``tol`` plus their own rounding; the kept points are all on the boundary and include
    every vertex, so their convex hull is the polygon, with no special case for redundant
    or coincident lines.
    """
    k = len(b)
    I, J = np.triu_indices(k, 1)
    det = lines[I, 0] * lines[J, 1] - lines[I, 1] * lines[J, 0]
    ok = det != 0.0
    I, J, det = I[ok], J[ok], det[ok]
    x = (b[I] * lines[J, 1] - b[J] * lines[I, 1]) / det
    y = (lines[I, 0] * b[J] - lines[J, 0] * b[I]) / det
    pts = np.stack([x, y], axis=1)
    # rounding moves an intersection along its lines by about
    # eps (|b_I| + |b_J| + |f|) / |det|; a facet sees that movement through the component
    # of its (fx, fy) part along line I
    iso = 8.0 * _EPS * (np.abs(b[I]) + np.abs(b[J]) + np.abs(x) + np.abs(y))
    tangent = np.stack([-lines[I, 1], lines[I, 0]], axis=1)
    slack = (
        tol
        + np.linalg.norm(nxy, axis=1)[:, None] * iso[None, :]
        + np.abs(nxy @ tangent.T) * (iso / np.abs(det))[None, :]
    )
    inside = np.all(nxy @ pts.T <= b3[:, None] + slack, axis=0) & np.all(np.isfinite(pts), 1)
    pts = pts[inside]
    if len(pts) == 0:
        raise InfeasibleWrenchError("the force polygon is empty")
    hull = _convex_hull(pts)
    diameter = float(np.max(np.ptp(hull, axis=0)))
    if len(hull) > 1:
        # merge vertices closer than the set's tolerance (a vertex met by many lines)
        keep = [0]
        for i in range(1, len(hull)):
            if np.max(np.abs(hull[i] - hull[keep[-1]])) > SET_RTOL * diameter:
                keep.append(i)
        if len(keep) > 1 and np.max(np.abs(hull[keep[-1]] - hull[0])) <= SET_RTOL * diameter:
            keep.pop()
        hull = hull[keep]
    nxt = np.roll(hull, -1, axis=0)
    # each edge lies on the line that both its end points satisfy most tightly
    scale = np.linalg.norm(nxy, axis=1)
    idx = np.flatnonzero(scale > LINE_RTOL)
    res = np.maximum(
        np.abs(nxy[idx] @ hull.T - b3[idx, None]), np.abs(nxy[idx] @ nxt.T - b3[idx, None])
    )
    edge_lines = np.argmin(res, axis=0)
    return hull, edge_lines


def _convex_hull(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2-D points (Andrew's monotone chain)."""
    pts = np.unique(pts, axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0.0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


# --------------------------------------------------------------------------- facets
# One construction for every caller: a stack of wrench matrices (a single matrix is a
# stack of one). Scale: each column is scaled by a power of two (exact in floating point)
# so that its largest entry is in [0.5, 1), the cross products are formed from those with
# an error-free product transformation, and only then normalised, so nothing overflows or
# underflows for any scale of A and nearly parallel columns keep an accurate normal.

_SPLIT = 134217729.0  # 2**27 + 1 (Veltkamp splitting of a double)


def _two_product(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``p + e == a * b`` exactly (Dekker), for entries below 1 in magnitude."""
    p = a * b
    ca, cb = _SPLIT * a, _SPLIT * b
    ah = ca - (ca - a)
    bh = cb - (cb - b)
    al, bl = a - ah, b - bh
    e = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, e


def _cross_product(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``u x v`` along the last axis, each component ``a b - c d`` to a few ulps."""

    def dop(a, b, c, d):
        p, e = _two_product(a, b)
        q, f = _two_product(c, d)
        return (p - q) + (e - f)

    return np.stack(
        [
            dop(u[..., 1], v[..., 2], u[..., 2], v[..., 1]),
            dop(u[..., 2], v[..., 0], u[..., 0], v[..., 2]),
            dop(u[..., 0], v[..., 1], u[..., 1], v[..., 0]),
        ],
        axis=-1,
    )


def _pow2_normalise(x: np.ndarray, axis: int) -> np.ndarray:
    """``x`` scaled along ``axis`` by a power of two so its largest magnitude is in [0.5, 1)."""
    big = np.max(np.abs(x), axis=axis, keepdims=True)
    _, e = np.frexp(big)
    return np.ldexp(x, -np.where(big > 0.0, e, 0))


def _unit_rows(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``x`` (last axis) divided by their norm, and which rows are non-zero."""
    s = _pow2_normalise(x, axis=-1)
    norm = np.linalg.norm(s, axis=-1)
    nonzero = norm > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(nonzero[..., None], s / norm[..., None], 0.0)
    return u, nonzero


def _generators(A: np.ndarray, lim: TorqueLimits) -> np.ndarray:
    """``(..., n)`` joints with a torque range and a non-zero column."""
    return (lim.hi > lim.lo) & np.any(A != 0.0, axis=-2)


def _candidate_normals(A: np.ndarray, gen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit candidate facet normals (one sign) of a stack ``(N, m, n)`` and their mask.

    ``gen`` ``(N, n)`` marks the generating columns. ``m = 3``: one normal per column pair
    (masked where the pair is parallel within ``PARALLEL_RTOL``); ``m = 2``: one per
    column.
    """
    _, m, n = A.shape
    cols = np.swapaxes(A, 1, 2)  # (N, n, m)
    unit, _ = _unit_rows(cols)
    if m == 2:
        C = np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
        return C, gen.copy()
    I, J = np.triu_indices(n, 1)
    scaled = _pow2_normalise(cols, axis=-1)
    C = _cross_product(scaled[:, I], scaled[:, J])
    U, nonzero = _unit_rows(C)
    # |a x b| / (|a| |b|) is the sine of the angle between the columns
    na = np.linalg.norm(scaled, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        sine = _norm(C) / (na[:, I] * na[:, J])
    keep = nonzero & gen[:, I] & gen[:, J] & (sine > PARALLEL_RTOL)
    return np.where(keep[..., None], U, 0.0), keep


def _norm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Euclidean norm along ``axis`` without overflow or underflow of the squares."""
    big = np.max(np.abs(x), axis=axis)
    _, e = np.frexp(big)
    return np.ldexp(np.linalg.norm(_pow2_normalise(x, axis), axis=axis), e)


def _set_size(A: np.ndarray, lim: TorqueLimits) -> float:
    """A length scale of the reachable set: ``|centre| + sum_i |a_i| (hi_i - lo_i) / 2``."""
    size = float(np.sum(_norm(A, axis=0) * lim.half_range) + _norm(A @ lim.centre))
    return size if size > 0.0 else 1e-300


def _support(A: np.ndarray, lim: TorqueLimits, d: np.ndarray) -> float:
    p = A.T @ d
    return float(np.sum(np.maximum(lim.hi * p, lim.lo * p)))


def _offsets(normals: np.ndarray, A: np.ndarray, lim: TorqueLimits) -> np.ndarray:
    proj = normals @ A
    return np.sum(np.maximum(lim.hi * proj, lim.lo * proj), axis=-1)


def _rank(A: np.ndarray, gen: np.ndarray) -> np.ndarray:
    """``(N,)`` numerical rank of each stack entry's generating columns, scaled to unit length.

    Unit columns make the rank a property of the directions only (any scale of ``A``, any
    torque range); the threshold is :data:`~rppm_opt.problems._checks.RANK_RTOL`.
    """
    N, _, n = A.shape
    unit, _ = _unit_rows(np.swapaxes(A, 1, 2))
    unit = np.where(gen[..., None], unit, 0.0)
    if n == 0:
        return np.zeros(N, dtype=int)
    sv = np.linalg.svd(unit, compute_uv=False)
    return np.sum(sv > FLAT_RTOL * np.maximum(sv[:, :1], 1e-300), axis=1) * (sv[:, 0] > 0.0)


def wrench_zonotope(A: Any, limits: Any) -> WrenchZonotope:
    """The exact reachable wrench set of ``A`` under ``limits`` (hyperplane shifting).

    Args:
        A: Wrench matrix ``(m, n)``, ``m`` = 3 (fx, fy, mz) or 2 (fx, fy).
        limits: Torque limits (see :func:`~rppm_opt.problems.limits.torque_limits`).

    Returns:
        The distinct facets of ``{A tau : lo <= tau <= hi}``.

    Raises:
        RankDeficientError: The columns with a non-zero torque range do not span ``m``
            dimensions (parallel or coplanar columns only, zero ranges): the set is flat.
    """
    A, lim = _checked(A, limits)
    Z = _zonotope_batch(A[None], lim)
    m, n = A.shape
    if not Z.ok[0]:
        r = int(_rank(A[None], _generators(A[None], lim))[0])
        raise RankDeficientError(
            f"the reachable wrench set of this {m}x{n} wrench matrix is {r}-dimensional "
            f"(columns with a torque range span only {r} of {m} directions); it has no "
            "facets; use capacity_lp for a direction inside it"
        )
    half = Z.normals.shape[1] // 2
    U = Z.normals[0, :half][Z.valid[0, :half]]
    distinct = np.ones(len(U), dtype=bool)
    for i in range(1, len(U)):
        d = np.minimum(np.max(np.abs(U[:i] - U[i]), axis=1), np.max(np.abs(U[:i] + U[i]), axis=1))
        distinct[i] = not np.any(distinct[:i] & (d < DUPLICATE_ATOL))
    U = U[distinct]
    normals = np.vstack([U, -U])
    gen = _generators(A, lim)
    proj = normals @ A
    tol = PARALLEL_RTOL * np.max(np.abs(A), axis=0)
    signs = np.where(proj > tol, 1, np.where(proj < -tol, -1, 0)).astype(np.int8)
    signs[:, ~gen] = 0
    return WrenchZonotope(
        matrix=A,
        limits=lim,
        normals=normals,
        offsets=_offsets(normals, A, lim),
        signs=signs,
        generators=gen,
    )


# --------------------------------------------------------------------------- batches
# The same facets on a stack of wrench matrices, one per pose. The single-pose capacity,
# moment and worst-force functions below are this code on a batch of one, so a pose sweep
# and a single call give the same numbers.


@dataclass(frozen=True, eq=False)
class ZonotopeBatch:
    """H-representations of ``N`` wrench zonotopes ``{A_p tau : lo <= tau <= hi}``.

    Attributes:
        matrices: ``(N, m, n)`` wrench matrices (zeros where ``ok`` is False).
        limits: The torque limits, shared by every pose.
        normals: ``(N, K, m)`` unit facet normals (zeros where ``valid`` is False).
        offsets: ``(N, K)`` facet offsets.
        valid: ``(N, K)`` which candidate facets exist (non-parallel column pairs).
        ok: ``(N,)`` finite, full-rank matrices; the others are degenerate.
    """

    matrices: np.ndarray
    limits: TorqueLimits
    normals: np.ndarray
    offsets: np.ndarray
    valid: np.ndarray
    ok: np.ndarray

    @property
    def size(self) -> int:
        """Number of poses ``N``."""
        return self.matrices.shape[0]

    @property
    def dim(self) -> int:
        """Number of wrench components ``m``."""
        return self.matrices.shape[1]


def stack_matrices(A: Any) -> np.ndarray:
    """``(N, m, n)`` float array of wrench matrices (one ``(m, n)`` matrix is a stack of one)."""
    arr = _checks.as_float_array(A, "a batch of wrench matrices")
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1] not in (2, 3) or arr.shape[2] < 1:
        raise ShapeError(
            f"a batch of wrench matrices must have shape (N, 3, n) or (N, 2, n), got {arr.shape}"
        )
    return arr


def _zonotope_batch(A: np.ndarray, lim: TorqueLimits, compiled: bool = False) -> ZonotopeBatch:
    m = A.shape[1]
    finite = np.all(np.isfinite(A), axis=(1, 2))
    A = np.where(finite[:, None, None], A, 0.0)
    if compiled and m == 3 and kernels.COMPILED and A.shape[2] >= 2:
        return _zonotope_batch_compiled(A, lim)
    gen = _generators(A, lim)
    ok = finite & (_rank(A, gen) >= m)
    U, keep = _candidate_normals(A, gen)
    keep &= ok[:, None]
    U = np.where(keep[..., None], U, 0.0)
    normals = np.concatenate([U, -U], axis=1)
    valid = np.concatenate([keep, keep], axis=1)
    return ZonotopeBatch(A, lim, normals, _offsets(normals, A, lim), valid, ok)


def _zonotope_batch_compiled(A: np.ndarray, lim: TorqueLimits) -> ZonotopeBatch:
    """The same facets by :func:`rppm_opt.problems.batch.facets_kernel` (numba): the same
    scaling, cross products, tests and tolerances, pose by pose (non-finite poses zeroed)."""
    N, _, n = A.shape
    K = n * (n - 1) // 2
    U = np.zeros((N, K, 3))
    keep = np.zeros((N, K), dtype=bool)
    h_pos, h_neg = np.zeros((N, K)), np.zeros((N, K))
    ok = np.zeros(N, dtype=bool)
    cols = np.ascontiguousarray(np.swapaxes(A, 1, 2))
    facets_kernel(cols, np.ascontiguousarray(lim.lo, float), np.ascontiguousarray(lim.hi, float),
                  U, keep, h_pos, h_neg, ok)  # fmt: skip
    return ZonotopeBatch(A, lim, np.concatenate([U, -U], axis=1),
                         np.concatenate([h_pos, h_neg], axis=1),
                         np.concatenate([keep, keep], axis=1), ok)  # fmt: skip


def zonotope_batch(A: Any, limits: Any, *, compiled: bool = False) -> ZonotopeBatch:
    """Facets of the reachable wrench set of every matrix in a stack (hyperplane shifting).

    Args:
        A: ``(N, m, n)`` wrench matrices (a single ``(m, n)`` matrix is a batch of one).
            Non-finite entries are allowed and make that pose degenerate.
        limits: Torque limits shared by all poses (scalar, per joint, ``(lower, upper)``);
            they must contain zero torque (capacities are measured from the zero wrench).
        compiled: compute the facets with the numba kernel of
            :func:`rppm_opt.problems.batch.facets_kernel` (three rows; without numba, this
            code): the same facets, the offsets summed in another order (they may differ by
            rounding, e.g. ``3e-15`` where this code gives an exact 0), several times
            faster. The planners use it; the capability functions keep this code.

    Returns:
        The batch of H-representations; see :class:`ZonotopeBatch`.
    """
    A = stack_matrices(A)
    lim = _limits(limits, A.shape[2])
    lim.require_zero()
    return _zonotope_batch(A, lim, compiled)


def batch_capacity(Z: ZonotopeBatch, directions: Any) -> np.ndarray:
    """Capacity of every pose along every direction: ``(N, D)``, NaN where not ``ok``.

    Args:
        Z: From :func:`zonotope_batch`.
        directions: ``(D, m)`` wrench directions, used as given (unit directions give N
            or N m), or one ``(m,)`` direction.
    """
    d = _capacity_directions(directions, Z.dim)
    scale = np.max(np.abs(d), axis=1)
    nd = Z.normals @ (d / scale[:, None]).T
    up = (nd > DIRECTION_RTOL) & Z.valid[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(up, Z.offsets[..., None] / nd, np.inf)
    with np.errstate(over="ignore"):  # a tiny direction: a capacity beyond the floats
        cap = np.min(t, axis=1) / scale
    return np.where(Z.ok[:, None], cap, np.nan)


def _capacity_directions(directions: Any, m: int) -> np.ndarray:
    """``(D, m)`` finite non-zero capacity directions (one ``(m,)`` direction is D = 1)."""
    d = _checks.as_float_array(directions, "directions")
    if d.ndim == 1:
        d = d[None]
    if d.ndim != 2 or d.shape[1] != m or d.shape[0] == 0:
        raise ShapeError(f"directions must have shape (D, {m}), got {d.shape}")
    if not np.all(np.isfinite(d)):
        raise NonFiniteInputError(f"directions are not finite: {d.tolist()}")
    if np.any(~np.any(d, axis=1)):
        raise InvalidInputError(f"directions must be non-zero: {d.tolist()}")
    return d


def batch_worst_force(Z: ZonotopeBatch, mz: float = 0.0) -> np.ndarray:
    """Largest force magnitude reachable in every (fx, fy) direction at moment ``mz``: ``(N,)``.

    The radius of the largest origin-centred disc inside the force polygon (the minimum
    of the polygon's radius over all load angles); NaN where not ``ok``; 0 when ``mz`` is
    not reachable with zero force. For 2-row matrices (fx, fy) the set is the polygon and
    ``mz`` must be 0.
    """
    mz = _checks.scalar(mz, "mz")
    if Z.dim == 2 and mz != 0.0:
        raise ShapeError("a 2-row wrench matrix (fx, fy) has no moment component")
    nxy = np.linalg.norm(Z.normals[..., :2], axis=-1)
    b = Z.offsets - Z.normals[..., 2] * mz if Z.dim == 3 else Z.offsets
    line = Z.valid & (nxy > LINE_RTOL)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(line, b / nxy, np.inf)
    flat_bad = np.any(Z.valid & ~line & (b < 0.0), axis=1)
    worst = np.maximum(np.min(r, axis=1), 0.0)
    worst = np.where(flat_bad, 0.0, worst)
    return np.where(Z.ok, worst, np.nan)


def batch_max_moment(Z: ZonotopeBatch) -> tuple[np.ndarray, np.ndarray]:
    """Largest counter-clockwise and clockwise ``|mz|`` anywhere in each set: two ``(N,)``."""
    if Z.dim != 3:
        raise ShapeError("a 2-row wrench matrix (fx, fy) has no moment component")
    p = Z.matrices[:, 2, :]
    lo, hi = Z.limits.lo, Z.limits.hi
    pos = np.sum(np.maximum(hi * p, lo * p), axis=1)
    neg = np.sum(np.maximum(-hi * p, -lo * p), axis=1)
    return np.where(Z.ok, pos, np.nan), np.where(Z.ok, neg, np.nan)


def capacity(A: Any, limits: Any, direction: Any) -> float:
    """Exact largest ``t`` such that ``t * direction`` is a reachable wrench.

    The direction is used as given (a unit direction gives the capacity in N or N m).

    Args:
        A: Wrench matrix ``(m, n)``.
        limits: Torque limits (scalar, per joint, or ``(lower, upper)``).
        direction: ``(m,)`` wrench direction.

    Returns:
        ``min_{n_k . d > 0} (h_k) / (n_k . d)`` over the zonotope's facets (when the limits
        exclude zero torque, the exit of the ray through the set).

    Raises:
        NotNumericError: ``A`` or ``direction`` is not numbers (a string, a ragged list).
        ShapeError: ``A`` is not ``(3, n)`` or ``(2, n)``, or ``direction`` not ``(m,)``.
        NonFiniteInputError: NaN or infinity in ``A`` or ``direction``.
        InvalidInputError: A zero direction.
        TorqueLimitError: Invalid limits (negative, inverted, non-finite, misshapen).
        RankDeficientError: The reachable set is flat (see :func:`wrench_zonotope`).
        InfeasibleWrenchError: Limits that exclude zero torque and a ray that misses the set.
    """
    A, lim = _checked(A, limits)
    d = _direction(direction, A.shape[0])
    if not lim.contains_zero:
        return wrench_zonotope(A, lim).capacity(d)
    return float(batch_capacity(_batch_of_one(A, lim), d)[0, 0])


def _direction(value: Any, m: int) -> np.ndarray:
    d = _checks.vector(value, m, "direction")
    if not np.any(d):
        raise InvalidInputError(f"the direction must be non-zero, got {d.tolist()}")
    return d


def _limits(limits: Any, n: int) -> TorqueLimits:
    if limits is None or isinstance(limits, str | bytes):
        raise TorqueLimitError(f"torque limits must be numbers, got {limits!r}")
    try:
        return torque_limits(limits, n)
    except RPPMError:
        raise
    except (TypeError, ValueError) as exc:
        raise TorqueLimitError(f"torque limits are not numeric: {limits!r}") from exc


def _checked(A: Any, limits: Any) -> tuple[np.ndarray, TorqueLimits]:
    A = _checks.wrench_matrix(A)
    return A, _limits(limits, A.shape[1])


def _batch_of_one(A: np.ndarray, lim: TorqueLimits) -> ZonotopeBatch:
    Z = _zonotope_batch(A[None], lim)
    if not Z.ok[0]:
        wrench_zonotope(A, lim)  # raises the RankDeficientError that explains it
    return Z


def worst_force(A: Any, limits: Any, mz: float = 0.0) -> float:
    """Largest force magnitude reachable in every (fx, fy) direction at moment ``mz``.

    The radius of the largest origin-centred disc in the force polygon, i.e. the smallest
    capacity over all load angles (closed form; see :func:`batch_worst_force`).
    """
    A, lim = _checked(A, limits)
    lim.require_zero()
    return float(batch_worst_force(_batch_of_one(A, lim), _checks.scalar(mz, "mz"))[0])


def force_polygon(A: Any, limits: Any, mz: float = 0.0) -> ForcePolygon:
    """Exact force polygon: the reachable (fx, fy) at moment ``mz``, vertices CCW.

    For a 2-row matrix the polygon is the reachable set itself (``mz`` must be 0).
    ``np.asarray(force_polygon(...))`` is the ``(k, 2)`` vertex array; the result also
    carries the limiting joints of every edge.

    Raises:
        NotNumericError: ``A`` or ``mz`` is not numbers (a string, a ragged list).
        ShapeError: ``A`` is not ``(3, n)`` or ``(2, n)``; ``mz`` is not one number, or
            non-zero with a 2-row matrix.
        NonFiniteInputError: NaN or infinity in ``A`` or ``mz``.
        TorqueLimitError: Invalid limits (negative, inverted, non-finite, misshapen).
        RankDeficientError: The reachable set is flat (see :func:`wrench_zonotope`).
        InfeasibleWrenchError: No reachable wrench has this ``mz``.
    """
    return wrench_zonotope(A, limits).slice(mz)


def moment_capacity(A: Any, limits: Any) -> MomentRange:
    """Exact pure-moment capacity (``fx = fy = 0``), counter-clockwise and clockwise.

    Raises:
        NotNumericError: ``A`` is not numbers (a string, a ragged list).
        ShapeError: ``A`` is not ``(3, n)`` (a 2-row matrix has no moment).
        NonFiniteInputError: NaN or infinity in ``A``.
        TorqueLimitError: Invalid limits (negative, inverted, non-finite, misshapen).
        RankDeficientError: The reachable set is flat (see :func:`wrench_zonotope`).
        InfeasibleWrenchError: Limits that exclude zero torque and no pure moment reachable.
    """
    A, lim = _checked(A, limits)
    if A.shape[0] != 3:
        raise ShapeError("a 2-row wrench matrix (fx, fy) has no moment component")
    if not lim.contains_zero:
        return wrench_zonotope(A, lim).moment_capacity()
    ccw, cw = batch_capacity(_batch_of_one(A, lim), _PURE_MOMENTS)[0]
    return MomentRange(float(ccw), float(cw))


def max_moment(A: Any, limits: Any) -> MomentRange:
    """Largest ``|mz|`` of each sign anywhere in the reachable set (closed form).

    Raises:
        NotNumericError: ``A`` is not numbers (a string, a ragged list).
        ShapeError: ``A`` is not ``(3, n)`` (a 2-row matrix has no moment).
        NonFiniteInputError: NaN or infinity in ``A``.
        TorqueLimitError: Invalid limits (negative, inverted, non-finite, misshapen).
    """
    A, lim = _checked(A, limits)
    if A.shape[0] != 3:
        raise ShapeError("a 2-row wrench matrix (fx, fy) has no moment component")
    return MomentRange(
        _support(A, lim, np.array([0.0, 0.0, 1.0])), _support(A, lim, np.array([0.0, 0.0, -1.0]))
    )


_PURE_MOMENTS = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])


class RayLP(NamedTuple):
    """LP answer along a ray: the largest ``t`` and the torques that reach it."""

    value: float
    tau: np.ndarray


def ray_lp(A: Any, limits: Any, direction: Any, offset: Any = None) -> RayLP:
    """Reference LP: ``max t`` s.t. ``A tau = offset + t * direction``, ``lo <= tau <= hi``.

    Solved with HiGHS (``scipy.optimize.linprog``) at tightened tolerances.

    Raises:
        InfeasibleWrenchError: The line misses the reachable set.
        SolverError: HiGHS fails otherwise.
    """
    A = _checks.wrench_matrix(A)
    m, n = A.shape
    lim = torque_limits(limits, n)
    d = _checks.vector(direction, m, "direction")
    if not np.any(d):
        raise InvalidInputError(f"the direction must be non-zero, got {d.tolist()}")
    o = np.zeros(m) if offset is None else _checks.vector(offset, m, "offset")
    c = np.zeros(n + 1)
    c[-1] = -1.0
    bounds = [*zip(lim.lo, lim.hi, strict=True), (None, None)]
    res = linprog(
        c,
        A_eq=np.hstack([A, -d[:, None]]),
        b_eq=o,
        bounds=bounds,
        method="highs",
        options=HIGHS_OPTIONS,
    )
    if res.status == 2:
        raise InfeasibleWrenchError(f"the line {o.tolist()} + t {d.tolist()} misses the set")
    if res.status != 0:
        raise SolverError(f"HiGHS failed on the capacity LP: {res.message}")
    return RayLP(float(res.x[-1]), res.x[:-1])


def capacity_lp(A: Any, limits: Any, direction: Any) -> float:
    """Reference capacity along ``direction`` by one LP (see :func:`ray_lp`)."""
    return ray_lp(A, limits, direction).value


class PolygonLP(NamedTuple):
    """Force polygon sampled by one LP per direction.

    Attributes:
        angles: ``(k,)`` load angles from +fx (rad).
        radii: ``(k,)`` capacity along each angle.
        tau: ``(k, n)`` the LP's torques at each boundary point.
    """

    angles: np.ndarray
    radii: np.ndarray
    tau: np.ndarray

    @property
    def points(self) -> np.ndarray:
        """``(k, 2)`` boundary points ``radius * (cos, sin)``."""
        return self.radii[:, None] * np.stack([np.cos(self.angles), np.sin(self.angles)], 1)


def polygon_lp(A: Any, limits: Any, n: int = 360, mz: float = 0.0) -> PolygonLP:
    """Reference force polygon: :func:`ray_lp` along ``n`` equally spaced load angles."""
    A = _checks.wrench_matrix(A)
    m = A.shape[0]
    angles = 2.0 * np.pi * np.arange(n) / n
    offset = np.zeros(m)
    if m == 3:
        offset[2] = mz
    elif mz != 0.0:
        raise ShapeError(f"a 2-row wrench matrix (fx, fy) has no moment component, got mz={mz!r}")
    lim = torque_limits(limits, A.shape[1])
    radii = np.empty(n)
    tau = np.empty((n, A.shape[1]))
    for k, th in enumerate(angles):
        d = np.zeros(m)
        d[:2] = np.cos(th), np.sin(th)
        radii[k], tau[k] = ray_lp(A, lim, d, offset)
    return PolygonLP(angles, radii, tau)


def capacity_scaling(
    A: Any,
    limits: Any,
    direction: Any,
    method: Literal["nonredundant", "pinv"] = "pinv",
) -> float:
    """The thesis's scaling-factor capacity (section 5.3).

    ``tau_sf = A^-1 d`` (``"nonredundant"``, square ``A``) or ``A^+ d`` (``"pinv"``); each
    joint allows the scale ``sf_i = limit_i / |tau_sf_i|`` (the limit on the side of the
    torque's sign) and the capacity is ``min_i sf_i``. Exact for a non-redundant layout,
    conservative for a redundant one.
    """
    A = _checks.wrench_matrix(A)
    lim = torque_limits(limits, A.shape[1])
    lim.require_zero()
    d = _checks.vector(direction, A.shape[0], "direction")
    if method == "nonredundant":
        tau = nonredundant_torques(A, d)
    elif method == "pinv":
        tau = pinv_torques(A, d)
    else:
        raise InvalidSettingError(
            f"unknown scaling method {method!r}; use 'nonredundant' or 'pinv'"
        )
    r = lim.ratio(tau)
    return np.inf if r == 0.0 else 1.0 / r


# --------------------------------------------------------------------------- kernels
# The per-pose form of the facets above (numba when installed, the same Python otherwise):
# the same column scaling by powers of two, the same error-free cross products, the same
# tests and tolerances, in the same order, one pose at a time; the sweeps' capability kernel
# (rppm_opt.problems.batch) and zonotope_batch(compiled=True) use them. Singular values come
# from one-sided (Hestenes) Jacobi rotations instead of LAPACK: both are accurate to a few
# ulps of the largest singular value.

#: :func:`_two_product` on scalars, compiled (Dekker's splitting, the same operations).
_two_product_of = kernel(_two_product)
_JACOBI_EPS = float(np.finfo(float).eps)
_JACOBI_SWEEPS = 60
#: det(G) / trace(G)^3 of the unit columns' Gram matrix above which sigma_min / sigma_max
#: exceeds 1e-6 (far above FLAT_RTOL, beyond any rounding of the determinant), so that
#: the singular values need not be computed.
_GRAM_SAFE = 1e-12


@kernel
def _pow2_scaled(a0, a1, a2, e):  # pragma: no cover - compiled
    """``(a0, a1, a2) * 2**-e``, exactly (``math.ldexp`` each where ``2**-e`` is not a
    normal number)."""
    if -1021 <= e <= 1021:
        f = math.ldexp(1.0, -e)
        return a0 * f, a1 * f, a2 * f
    return math.ldexp(a0, -e), math.ldexp(a1, -e), math.ldexp(a2, -e)


@kernel
def singular_extremes(g):  # pragma: no cover - compiled
    """Largest and smallest singular value of ``g`` ``(k, n)``, ``k <= n``, entries below 1
    in magnitude (one-sided Jacobi on its rows; ``g`` is overwritten)."""
    k, n = g.shape
    for _ in range(_JACOBI_SWEEPS):
        rotated = False
        for a in range(k - 1):
            for b in range(a + 1, k):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for i in range(n):
                    x = g[a, i]
                    y = g[b, i]
                    alpha += x * x
                    beta += y * y
                    gamma += x * y
                if gamma == 0.0 or abs(gamma) <= _JACOBI_EPS * math.sqrt(alpha) * math.sqrt(beta):
                    continue
                diff = beta - alpha
                if abs(diff) > 1e150 * abs(gamma):
                    t = gamma / diff  # 1 / (2 zeta) for a huge zeta, without overflow
                else:
                    zeta = diff / (2.0 * gamma)
                    t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                if t == 0.0:  # a rotation below rounding: the pair is orthogonal
                    continue
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(n):
                    x = g[a, i]
                    y = g[b, i]
                    g[a, i] = c * x - s * y
                    g[b, i] = s * x + c * y
                rotated = True
        if not rotated:
            break
    smax = 0.0
    smin = np.inf
    for a in range(k):
        ss = 0.0
        for i in range(n):
            ss += g[a, i] * g[a, i]
        sv = math.sqrt(ss)
        smax = max(smax, sv)
        smin = min(smin, sv)
    return smax, smin


@kernel
def pose_facets(cols, p, lo, hi, s, na, gen, unit, U, keep, h_pos, h_neg):  # pragma: no cover
    """The facets of pose ``p``'s zonotope (``cols`` ``(N, n, 3)``), in place: unit normals
    ``U`` ``(K, 3)`` of the column pairs, ``keep`` where they exist, the offsets ``h_pos`` of
    ``+U`` and ``h_neg`` of ``-U``; ``s, na, gen, unit`` are work arrays. The arithmetic of
    :func:`~rppm_opt.problems.capability.zonotope_batch`. Returns False where the pose is
    degenerate (non-finite, or its generating columns do not span the three rows)."""
    n = cols.shape[1]
    c3 = np.empty(3)
    finite = True
    for i in range(n):
        for r in range(3):
            if not np.isfinite(cols[p, i, r]):
                finite = False
    if not finite:
        return False
    # generators; columns scaled by a power of two to a largest entry in [0.5, 1)
    n_gen = 0
    for i in range(n):
        a0 = cols[p, i, 0]
        a1 = cols[p, i, 1]
        a2 = cols[p, i, 2]
        gen[i] = hi[i] > lo[i] and (a0 != 0.0 or a1 != 0.0 or a2 != 0.0)
        e = math.frexp(max(abs(a0), abs(a1), abs(a2)))[1]
        s0, s1, s2 = _pow2_scaled(a0, a1, a2, e)
        s[i, 0] = s0
        s[i, 1] = s1
        s[i, 2] = s2
        norm = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        na[i] = norm
        if gen[i] and norm > 0.0:
            n_gen += 1
            unit[0, i] = s0 / norm
            unit[1, i] = s1 / norm
            unit[2, i] = s2 / norm
        else:
            unit[0, i] = 0.0
            unit[1, i] = 0.0
            unit[2, i] = 0.0
    # full rank: the unit generating columns span the three rows (sigma_min / sigma_max
    # above FLAT_RTOL). Their Gram matrix bounds that ratio from below by
    # sqrt(det / trace^3); only where the bound is not far above FLAT_RTOL are the
    # singular values computed.
    if n_gen < 3:
        return False
    g00 = g01 = g02 = g11 = g12 = g22 = 0.0
    for i in range(n):
        u0 = unit[0, i]
        u1 = unit[1, i]
        u2 = unit[2, i]
        g00 += u0 * u0
        g01 += u0 * u1
        g02 += u0 * u2
        g11 += u1 * u1
        g12 += u1 * u2
        g22 += u2 * u2
    det = (
        g00 * (g11 * g22 - g12 * g12)
        - g01 * (g01 * g22 - g12 * g02)
        + g02 * (g01 * g12 - g11 * g02)
    )
    trace = g00 + g11 + g22
    if not det > _GRAM_SAFE * trace * trace * trace:
        smax, smin = singular_extremes(unit)
        if not (smax > 0.0 and smin > FLAT_RTOL * max(smax, 1e-300)):
            return False
    # candidate facet normals: error-free cross products of the scaled column pairs
    k = 0
    for i in range(n):
        for j in range(i + 1, n):
            for r in range(3):
                # component r of s_i x s_j is u v - w z
                if r == 0:
                    u, v, w, z = s[i, 1], s[j, 2], s[i, 2], s[j, 1]
                elif r == 1:
                    u, v, w, z = s[i, 2], s[j, 0], s[i, 0], s[j, 2]
                else:
                    u, v, w, z = s[i, 0], s[j, 1], s[i, 1], s[j, 0]
                p1, e1 = _two_product_of(u, v)
                q1, f1 = _two_product_of(w, z)
                c3[r] = (p1 - q1) + (e1 - f1)
            e = math.frexp(max(abs(c3[0]), abs(c3[1]), abs(c3[2])))[1]
            t0, t1, t2 = _pow2_scaled(c3[0], c3[1], c3[2], e)
            norm = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            ok = norm > 0.0 and gen[i] and gen[j]
            # |a x b| / (|a| |b|): the sine of the angle between the columns
            ok = ok and math.ldexp(norm, e) / (na[i] * na[j]) > PARALLEL_RTOL
            keep[k] = ok
            if ok:
                U[k, 0] = t0 / norm
                U[k, 1] = t1 / norm
                U[k, 2] = t2 / norm
            else:
                U[k, 0] = 0.0
                U[k, 1] = 0.0
                U[k, 2] = 0.0
            # offsets of the facet pair +U and -U (support values)
            hp = 0.0
            hn = 0.0
            for q in range(n):
                proj = U[k, 0] * cols[p, q, 0] + U[k, 1] * cols[p, q, 1]
                proj = proj + U[k, 2] * cols[p, q, 2]
                hp += max(hi[q] * proj, lo[q] * proj)
                hn += max(hi[q] * -proj, lo[q] * -proj)
            h_pos[k] = hp
            h_neg[k] = hn
            k += 1
    return True


@kernel
def facets_kernel(cols, lo, hi, U, keep, h_pos, h_neg, ok):  # pragma: no cover - compiled
    """:func:`pose_facets` of every pose of ``cols`` ``(N, n, 3)``: ``U`` ``(N, K, 3)``,
    ``keep``, ``h_pos``, ``h_neg`` ``(N, K)`` and ``ok`` ``(N,)``, in place (zeros and False
    where a pose is degenerate)."""
    N, n, _ = cols.shape
    s = np.empty((n, 3))
    na = np.empty(n)
    gen = np.empty(n, np.bool_)
    unit = np.empty((3, n))
    for p in range(N):
        ok[p] = pose_facets(cols, p, lo, hi, s, na, gen, unit, U[p], keep[p], h_pos[p], h_neg[p])
        if not ok[p]:
            for k in range(U.shape[1]):
                keep[p, k] = False
                h_pos[p, k] = 0.0
                h_neg[p, k] = 0.0
                for r in range(3):
                    U[p, k, r] = 0.0
