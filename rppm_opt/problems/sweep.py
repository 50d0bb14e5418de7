"""Pose sweeps, the robot-agnostic part: batched wrench zonotopes and a chunk runner.

A sweep evaluates the force capability of many wrench matrices at once, stacked as an
``(N, m, n)`` array (one ``m x n`` wrench matrix per pose). The maths is the closed-form
hyperplane shifting of :mod:`rppm_opt.problems.capability` (Gouttefarde and Krut, 2010)
applied along a leading batch axis:

- facet normals ``n = a_i x a_j / |a_i x a_j|`` for every pair of columns (``m = 3``; both
  signs), or the column perpendiculars (``m = 2``), dropping near-parallel pairs with the
  same tolerance as the single-pose code;
- facet offsets ``h = sum_k max(hi_k n . a_k, lo_k n . a_k)``;
- capacity along ``d``: ``min_{n . d > 0} h / (n . d)``;
- worst-case force at moment ``mz`` (the largest force magnitude reachable in *every*
  direction of the (fx, fy) plane): the distance from the origin to the nearest edge line
  of the polygon ``n_xy . f <= h - n_z mz``, i.e. ``min_k (h_k - n_z,k mz) / |n_xy,k|``.
  For a convex polygon containing the origin the nearest boundary point is the foot of a
  perpendicular on an edge, and every other (even redundant) half-plane is farther, so
  the minimum over all facets is exact;
- largest moment anywhere in the set: ``sum_k max(hi_k a_z,k, lo_k a_z,k)``.

Duplicate facets, which :func:`~rppm_opt.problems.capability.wrench_zonotope` removes,
cannot change a minimum, so the values agree with the single-pose functions to rounding
(tests check ``rtol = 1e-12`` at sampled poses). The batch is the 1-pose functions' maths on
a stack, not a different method.

A wrench matrix that is not finite, or whose moving columns span fewer than ``m``
directions (relative singular-value threshold :data:`~rppm_opt.problems._checks.RANK_RTOL`,
as in the single-pose rank test), gets status :attr:`Status.DEGENERATE` and NaN values;
callers mark unreachable and singular poses themselves before the batch (see
:mod:`rppm_opt.studies`). Every NaN in a sweep result therefore has a status code saying
why.

:func:`map_chunks` runs a picklable function over chunks of work: in-process by default,
or on a :class:`concurrent.futures.Executor` or a ``dask.distributed.Client``, with a tqdm
progress bar, returning results in chunk order.
"""

from __future__ import annotations

import concurrent.futures as cf
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from rppm_opt.errors import ShapeError
from rppm_opt.problems._checks import RANK_RTOL
from rppm_opt.problems.capability import PARALLEL_RTOL
from rppm_opt.problems.limits import TorqueLimits, torque_limits

__all__ = [
    "STATUS_ATTRS",
    "BatchCapability",
    "Status",
    "ZonotopeBatch",
    "batch_capability",
    "batch_capacity",
    "batch_inverse_condition",
    "batch_max_moment",
    "batch_worst_force",
    "map_chunks",
    "zonotope_batch",
]


class Status(IntEnum):
    """Why a sweep point has (or lacks) capability values.

    Attributes:
        OK: Values computed.
        UNREACHABLE: Some branch cannot reach its wrist point (no wrench matrix exists).
        SINGULAR: An actuated joint's weight is unbounded (branch stretched or folded).
        DEGENERATE: The wrench matrix is finite but its reachable set is flat (rank below
            the number of rows: a parallel singularity), or it is not finite.
    """

    OK = 0
    UNREACHABLE = 1
    SINGULAR = 2
    DEGENERATE = 3


#: CF-style attributes of a status variable (netCDF readers can decode the codes).
STATUS_ATTRS = {
    "flag_values": np.array([s.value for s in Status], dtype=np.int8),
    "flag_meanings": " ".join(s.name.lower() for s in Status),
    "long_name": "sweep point status",
    "description": (
        "0 ok; 1 unreachable (a branch cannot reach its wrist); 2 singular (an actuated "
        "joint weight is unbounded); 3 degenerate (flat reachable wrench set). Capability "
        "values are NaN exactly where status != 0."
    ),
}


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


def _stack(A: Any) -> np.ndarray:
    arr = np.asarray(A, dtype=float)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1] not in (2, 3) or arr.shape[2] < 1:
        raise ShapeError(
            f"a batch of wrench matrices must have shape (N, 3, n) or (N, 2, n), got {arr.shape}"
        )
    return arr


def zonotope_batch(A: Any, limits: Any) -> ZonotopeBatch:
    """Facets of the reachable wrench set of every matrix in a stack (hyperplane shifting).

    Args:
        A: ``(N, m, n)`` wrench matrices (a single ``(m, n)`` matrix is a batch of one).
            Non-finite entries are allowed and make that pose degenerate.
        limits: Torque limits shared by all poses (scalar, per joint, ``(lower, upper)``);
            they must contain zero torque (capacities are measured from the zero wrench).

    Returns:
        The batch of H-representations; see :class:`ZonotopeBatch`.
    """
    A = _stack(A)
    N, m, n = A.shape
    lim = torque_limits(limits, n)
    lim.require_zero()
    finite = np.all(np.isfinite(A), axis=(1, 2))
    A = np.where(finite[:, None, None], A, 0.0)
    moving = lim.hi > lim.lo
    G = A[:, :, moving]
    if G.shape[2] == 0:
        ok = np.zeros(N, dtype=bool)
    else:
        sv = np.linalg.svd(G, compute_uv=False)
        rank = np.sum(sv > RANK_RTOL * sv[:, :1], axis=1)
        ok = finite & (sv[:, 0] > 0.0) & (rank >= m)
    norms = np.linalg.norm(G, axis=1)
    if m == 2:
        C = np.stack([-G[:, 1], G[:, 0]], axis=-1)
        cn = norms
        keep = cn > 0.0
    else:
        I, J = np.triu_indices(G.shape[2], 1)
        C = np.cross(np.swapaxes(G[:, :, I], 1, 2), np.swapaxes(G[:, :, J], 1, 2))
        cn = np.linalg.norm(C, axis=-1)
        keep = cn > PARALLEL_RTOL * norms[:, I] * norms[:, J]
    keep &= ok[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        U = np.where(keep[..., None], C / cn[..., None], 0.0)
    normals = np.concatenate([U, -U], axis=1)
    valid = np.concatenate([keep, keep], axis=1)
    proj = normals @ A
    offsets = np.sum(np.maximum(lim.hi * proj, lim.lo * proj), axis=-1)
    return ZonotopeBatch(A, lim, normals, offsets, valid, ok)


def batch_capacity(Z: ZonotopeBatch, directions: Any) -> np.ndarray:
    """Capacity of every pose along every direction: ``(N, D)``, NaN where not ``ok``.

    Args:
        Z: From :func:`zonotope_batch`.
        directions: ``(D, m)`` wrench directions, used as given (unit directions give N
            or N m), or one ``(m,)`` direction.
    """
    d = np.asarray(directions, dtype=float)
    if d.ndim == 1:
        d = d[None]
    if d.ndim != 2 or d.shape[1] != Z.dim:
        raise ShapeError(f"directions must have shape (D, {Z.dim}), got {d.shape}")
    if not np.all(np.isfinite(d)) or np.any(~np.any(d, axis=1)):
        raise ValueError("directions must be finite and non-zero")
    nd = Z.normals @ d.T
    dtol = PARALLEL_RTOL * np.linalg.norm(d, axis=1)
    up = (nd > dtol) & Z.valid[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(up, Z.offsets[..., None] / nd, np.inf)
    cap = np.min(t, axis=1)
    return np.where(Z.ok[:, None], cap, np.nan)


def batch_worst_force(Z: ZonotopeBatch, mz: float = 0.0) -> np.ndarray:
    """Largest force magnitude reachable in every (fx, fy) direction at moment ``mz``: ``(N,)``.

    The radius of the largest origin-centred disc inside the force polygon (the minimum
    of the polygon's radius over all load angles); NaN where not ``ok``; 0 when ``mz`` is
    not reachable with zero force.
    """
    if Z.dim != 3:
        raise ShapeError("the worst-case force at a moment needs 3-row wrench matrices")
    nxy = np.linalg.norm(Z.normals[..., :2], axis=-1)
    b = Z.offsets - Z.normals[..., 2] * mz
    line = Z.valid & (nxy > PARALLEL_RTOL)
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


def batch_inverse_condition(A: Any, moment_scale: float = 1.0) -> np.ndarray:
    """Smallest over largest singular value of each ``A`` with its moment row divided by
    ``moment_scale`` (a length): ``(N,)``; 0 for non-finite or wide-row matrices."""
    A = _stack(A).copy()
    _, m, n = A.shape
    finite = np.all(np.isfinite(A), axis=(1, 2))
    A[~finite] = 0.0
    if m == 3:
        A[:, 2] /= moment_scale
    sv = np.linalg.svd(A, compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        ic = sv[:, -1] / sv[:, 0]
    good = finite & (sv[:, 0] > 0.0) & (n >= m)
    return np.where(good, ic, 0.0)


@dataclass(frozen=True, eq=False)
class BatchCapability:
    """Capability of a batch of poses under one set of torque limits.

    Attributes:
        capacity: ``(N, D)`` capacity along each requested direction.
        worst_force: ``(N,)`` largest force reachable in every direction at ``mz = 0``.
        moment_ccw, moment_cw: ``(N,)`` pure-moment capacity (``fx = fy = 0``) each sign.
        max_moment_ccw, max_moment_cw: ``(N,)`` largest ``|mz|`` of each sign in the set.
        degenerate: ``(N,)`` poses whose set is flat or whose matrix is not finite.
    """

    capacity: np.ndarray
    worst_force: np.ndarray
    moment_ccw: np.ndarray
    moment_cw: np.ndarray
    max_moment_ccw: np.ndarray
    max_moment_cw: np.ndarray
    degenerate: np.ndarray


def batch_capability(A: Any, limits: Any, directions: Any) -> BatchCapability:
    """Every capability a sweep reports, for a ``(N, 3, n)`` stack of wrench matrices."""
    Z = zonotope_batch(A, limits)
    if Z.dim != 3:
        raise ShapeError("batch_capability needs 3-row wrench matrices (fx, fy, mz)")
    cap = batch_capacity(Z, directions)
    moments = batch_capacity(Z, np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    top, bottom = batch_max_moment(Z)
    return BatchCapability(
        capacity=cap,
        worst_force=batch_worst_force(Z, 0.0),
        moment_ccw=moments[:, 0],
        moment_cw=moments[:, 1],
        max_moment_ccw=top,
        max_moment_cw=bottom,
        degenerate=~Z.ok,
    )


def _is_dask_client(executor: Any) -> bool:
    return type(executor).__module__.startswith("distributed") and hasattr(executor, "get_executor")


def map_chunks(
    fn: Callable[[Any], Any],
    chunks: Sequence[Any] | Iterable[Any],
    executor: Any = None,
    progress: bool = True,
    weights: Sequence[int] | None = None,
    desc: str = "sweep",
    unit: str = "pose",
) -> list[Any]:
    """``[fn(c) for c in chunks]``, locally or spread over workers, with a progress bar.

    Args:
        fn: A picklable function of one chunk (a module-level function or a
            :func:`functools.partial` of one) when an executor is used.
        chunks: The work items.
        executor: None (run here, in order), a :class:`concurrent.futures.Executor`, or a
            ``dask.distributed.Client`` (its chunks run on the cluster's workers).
        progress: Show a tqdm bar.
        weights: Progress units per chunk (e.g. poses); 1 each by default.
        desc, unit: Progress-bar label and unit.

    Returns:
        The results in chunk order. An exception in any chunk propagates (chunk functions
        are expected to mark bad points rather than raise).
    """
    from tqdm import tqdm

    chunks = list(chunks)
    w = [1] * len(chunks) if weights is None else list(weights)
    bar = tqdm(total=sum(w), desc=desc, unit=unit, disable=not progress, leave=False)
    results: list[Any] = [None] * len(chunks)
    try:
        if executor is None:
            for i, c in enumerate(chunks):
                results[i] = fn(c)
                bar.update(w[i])
            return results
        pool = executor.get_executor(pure=False) if _is_dask_client(executor) else executor
        futures = {pool.submit(fn, c): i for i, c in enumerate(chunks)}
        try:
            for f in cf.as_completed(futures):
                i = futures[f]
                results[i] = f.result()
                bar.update(w[i])
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        return results
    finally:
        bar.close()
