"""Pose sweeps, the robot-agnostic part: batched wrench zonotopes and a chunk runner.

A sweep evaluates the force capability of many wrench matrices at once, stacked as an
``(N, m, n)`` array (one ``m x n`` wrench matrix per pose), in one of two forms:

- the per-pose kernels (:func:`capability_kernel`, :func:`inverse_condition_arrays`;
  :mod:`rppm_opt.problems.kernels`: numba when installed, the same Python otherwise): the
  facets of :func:`~rppm_opt.problems.capability.zonotope_batch` with the same scaling,
  error-free cross products, tests and tolerances, one pose at a time, so that nothing of
  size ``(N, K, n)`` is formed; the default when numba is installed;
- the vectorised numpy path: :func:`~rppm_opt.problems.capability.zonotope_batch` and the
  ``batch_*`` reductions of :mod:`rppm_opt.problems.capability`. The single-pose functions
  ``capacity``, ``moment_capacity`` and ``worst_force`` are that code on a batch of one.

Both give the same facets and agree to rounding (the tests compare them with each other,
with the single-pose functions and with LPs, and each compiled kernel with its Python).

A wrench matrix that is not finite, or whose moving columns span fewer than ``m``
directions (relative singular-value threshold of the unit columns,
:data:`~rppm_opt.problems.capability.FLAT_RTOL`, as in the single-pose rank test), gets
status :attr:`PoseStatus.DEGENERATE` and NaN values; callers mark unreachable and
singular poses themselves before the batch (see :mod:`rppm_opt.studies`). Every NaN in a
sweep result therefore has a status code saying why.

:func:`map_chunks` runs a picklable function over chunks of work: in-process by default,
or on a :class:`concurrent.futures.Executor` or a ``dask.distributed.Client``, reporting
progress to an optional ``progress(done, total)`` callback (the command line passes a
progress bar; the library draws none), returning results in chunk order.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from rppm_opt.errors import ShapeError
from rppm_opt.problems import kernels
from rppm_opt.problems.capability import (
    DIRECTION_RTOL,
    LINE_RTOL,
    ZonotopeBatch,
    _capacity_directions,
    _limits,
    batch_capacity,
    batch_max_moment,
    batch_worst_force,
    pose_facets,
    singular_extremes,
    stack_matrices,
    zonotope_batch,
)
from rppm_opt.problems.kernels import kernel

__all__ = [
    "STATUS_ATTRS",
    "BatchCapability",
    "PoseStatus",
    "ZonotopeBatch",
    "batch_capability",
    "batch_capacity",
    "batch_inverse_condition",
    "batch_max_moment",
    "batch_worst_force",
    "capability_arrays",
    "capability_kernel",
    "inverse_condition_arrays",
    "map_chunks",
    "zonotope_batch",
]


class PoseStatus(IntEnum):
    """Why a sweep point has (or lacks) capability values.

    One code per pose of a sweep (a netCDF flag variable, :data:`STATUS_ATTRS`); not to be
    confused with :class:`rppm_opt.problems.distribution.Status`, the outcome of one
    torque distribution.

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
    "flag_values": np.array([s.value for s in PoseStatus], dtype=np.int8),
    "flag_meanings": " ".join(s.name.lower() for s in PoseStatus),
    "long_name": "sweep point status",
    "description": (
        "0 ok; 1 unreachable (a branch cannot reach its wrist); 2 singular (an actuated "
        "joint weight is unbounded); 3 degenerate (flat reachable wrench set). Capability "
        "values are NaN exactly where status != 0."
    ),
}


def batch_inverse_condition(
    A: Any, moment_scale: float = 1.0, compiled: bool | None = None
) -> np.ndarray:
    """Smallest over largest singular value of each ``A`` with its moment row divided by
    ``moment_scale`` (a length): ``(N,)``; 0 for non-finite or wide-row matrices.

    ``compiled``: None runs the kernel :func:`_inverse_condition_kernel` when numba is
    installed (:data:`rppm_opt.problems.kernels.COMPILED`) and numpy's batched SVD
    otherwise; True / False force one of them (the kernel runs as Python without numba).
    Both give the singular values to rounding.
    """
    A = stack_matrices(A)
    if _use_kernel(compiled):
        out = np.zeros(len(A))
        cols = np.ascontiguousarray(np.swapaxes(A, 1, 2))
        return inverse_condition_arrays(cols, moment_scale, np.ones(len(A), np.bool_), out)
    A = A.copy()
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


def inverse_condition_arrays(
    cols: np.ndarray, moment_scale: float, run: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """The kernel behind :func:`batch_inverse_condition`, in place on checked arrays.

    ``cols`` ``(N, n, m)`` C-contiguous: the columns of each matrix; ``out[p]`` is written
    where ``run[p]`` and kept elsewhere; returns ``out``.
    """
    _inverse_condition_kernel(
        np.ascontiguousarray(cols, dtype=float),
        float(moment_scale),
        np.ascontiguousarray(run, dtype=np.bool_),
        out,
    )
    return out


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


_PURE_MOMENTS = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])


def _use_kernel(compiled: bool | None) -> bool:
    return kernels.COMPILED if compiled is None else bool(compiled)


def batch_capability(
    A: Any, limits: Any, directions: Any, compiled: bool | None = None
) -> BatchCapability:
    """Every capability a sweep reports, for a ``(N, 3, n)`` stack of wrench matrices.

    Args:
        A: ``(N, 3, n)`` wrench matrices (one ``(3, n)`` matrix is a batch of one).
        limits: Torque limits shared by every pose (they must contain zero torque).
        directions: ``(D, 3)`` capacity directions (or one ``(3,)`` direction).
        compiled: None runs the per-pose kernel :func:`capability_kernel` when numba is
            installed (:data:`rppm_opt.problems.kernels.COMPILED`) and the vectorised numpy
            path (:func:`zonotope_batch` and the ``batch_*`` reductions) otherwise; True /
            False force one of them. Both form the same facets with the same arithmetic
            and agree to rounding.
    """
    if not _use_kernel(compiled):
        return _batch_capability_numpy(A, limits, directions)
    A = stack_matrices(A)
    if A.shape[1] != 3:
        raise ShapeError("batch_capability needs 3-row wrench matrices (fx, fy, mz)")
    lim = _limits(limits, A.shape[2])
    lim.require_zero()
    d = np.ascontiguousarray(_capacity_directions(directions, 3))
    N = len(A)
    cols = np.ascontiguousarray(np.swapaxes(A, 1, 2))
    cap, scalars, degenerate = capability_arrays(cols, lim.lo, lim.hi, d, np.ones(N, np.bool_))
    return BatchCapability(
        capacity=cap,
        worst_force=scalars[:, 0],
        moment_ccw=scalars[:, 1],
        moment_cw=scalars[:, 2],
        max_moment_ccw=scalars[:, 3],
        max_moment_cw=scalars[:, 4],
        degenerate=degenerate,
    )


def capability_arrays(
    cols: np.ndarray, lo: np.ndarray, hi: np.ndarray, directions: np.ndarray, run: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel behind :func:`batch_capability`, on arrays already checked.

    Args:
        cols: ``(N, n, 3)`` C-contiguous: the columns of each wrench matrix (``A`` with its
            last two axes swapped).
        lo, hi: ``(n,)`` torque limits, containing zero.
        directions: ``(D, 3)`` non-zero finite capacity directions.
        run: ``(N,)`` bool: the poses to evaluate (the others keep NaN values).

    Returns:
        ``capacity`` ``(N, D)``; ``scalars`` ``(N, 5)``: worst force at ``mz = 0``, pure
        moment ccw / cw, largest moment ccw / cw; ``degenerate`` ``(N,)``. NaN wherever
        ``run`` is False or the pose is degenerate.
    """
    N = cols.shape[0]
    cap = np.full((N, directions.shape[0]), np.nan)
    scalars = np.full((N, 5), np.nan)
    degenerate = np.zeros(N, np.bool_)
    dirs = np.ascontiguousarray(np.vstack([directions, _PURE_MOMENTS]), dtype=float)
    capability_kernel(
        cols,
        np.ascontiguousarray(lo, dtype=float),
        np.ascontiguousarray(hi, dtype=float),
        dirs,
        0.0,
        np.ascontiguousarray(run, dtype=np.bool_),
        cap,
        scalars,
        degenerate,
    )
    return cap, scalars, degenerate


def _batch_capability_numpy(A: Any, limits: Any, directions: Any) -> BatchCapability:
    Z = zonotope_batch(A, limits)
    if Z.dim != 3:
        raise ShapeError("batch_capability needs 3-row wrench matrices (fx, fy, mz)")
    cap = batch_capacity(Z, directions)
    moments = batch_capacity(Z, _PURE_MOMENTS)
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


# --------------------------------------------------------------------------- kernels
# The per-pose form of zonotope_batch and the batch_* reductions (numba when installed, the
# same Python otherwise): the same column scaling by powers of two, the same error-free
# cross products, the same tests and tolerances, in the same order, one pose at a time, so
# that nothing of size (N, K, n) is ever formed. Singular values come from one-sided
# (Hestenes) Jacobi rotations instead of LAPACK: both are accurate to a few ulps of the
# largest singular value.


@kernel
def _inverse_condition_kernel(cols, moment_scale, run, out):  # pragma: no cover - compiled
    """``out[p]`` = the inverse condition number of ``cols[p].T`` (see
    :func:`batch_inverse_condition`) where ``run[p]``."""
    N, n, m = cols.shape
    g = np.empty((m, n))
    for p in range(N):
        if not run[p]:
            continue
        finite = True
        for i in range(n):
            for r in range(m):
                if not np.isfinite(cols[p, i, r]):
                    finite = False
        if not finite or n < m:
            out[p] = 0.0
            continue
        big = 0.0
        for i in range(n):
            for r in range(m):
                v = cols[p, i, r]
                if m == 3 and r == 2:
                    v = v / moment_scale
                g[r, i] = v
                big = max(big, abs(v))
        if not big > 0.0 or not np.isfinite(big):
            out[p] = 0.0
            continue
        e = math.frexp(big)[1]
        for i in range(n):
            for r in range(m):
                g[r, i] = math.ldexp(g[r, i], -e)
        smax, smin = singular_extremes(g)
        out[p] = smin / smax if smax > 0.0 else 0.0


@kernel
def capability_kernel(cols, lo, hi, dirs, mz, run, cap, scalars, degenerate):  # pragma: no cover
    """Facets and capability of each pose ``p`` with ``run[p]``, in place.

    ``cols`` ``(N, n, 3)``: the wrench matrices' columns; ``dirs`` ``(D + 2, 3)``: the
    capacity directions followed by the pure moments ``(0, 0, 1)`` and ``(0, 0, -1)``;
    ``mz``: the moment of the worst-force slice. Writes ``cap`` ``(N, D)``, ``scalars``
    ``(N, 5)`` (worst force, pure moments ccw / cw, largest moments ccw / cw) and
    ``degenerate`` (left as they are where the pose is degenerate or not run).
    """
    N, n, _ = cols.shape
    D = dirs.shape[0] - 2
    K = n * (n - 1) // 2
    s = np.empty((n, 3))
    na = np.empty(n)
    gen = np.empty(n, np.bool_)
    unit = np.empty((3, n))
    U = np.empty((K, 3))
    keep = np.empty(K, np.bool_)
    h_pos = np.empty(K)
    h_neg = np.empty(K)
    dn = np.empty((D + 2, 3))
    dscale = np.empty(D + 2)
    for k in range(D + 2):
        sc = max(abs(dirs[k, 0]), abs(dirs[k, 1]), abs(dirs[k, 2]))
        dscale[k] = sc
        for r in range(3):
            dn[k, r] = dirs[k, r] / sc
    for p in range(N):
        if not run[p]:
            continue
        if not pose_facets(cols, p, lo, hi, s, na, gen, unit, U, keep, h_pos, h_neg):
            degenerate[p] = True
            continue
        # capacities: the nearest facet crossing each direction
        for dd in range(D + 2):
            best = np.inf
            for k in range(K):
                if not keep[k]:
                    continue
                nd = U[k, 0] * dn[dd, 0] + U[k, 1] * dn[dd, 1] + U[k, 2] * dn[dd, 2]
                if nd > DIRECTION_RTOL:
                    best = min(best, h_pos[k] / nd)
                elif -nd > DIRECTION_RTOL:
                    best = min(best, h_neg[k] / -nd)
            if dd < D:
                cap[p, dd] = best / dscale[dd]
            else:
                scalars[p, 1 + dd - D] = best / dscale[dd]
        # worst force: the nearest facet line of the slice at mz
        worst = np.inf
        flat_bad = False
        for k in range(K):
            if not keep[k]:
                continue
            nxy = math.sqrt(U[k, 0] * U[k, 0] + U[k, 1] * U[k, 1])
            bp = h_pos[k] - U[k, 2] * mz
            bn = h_neg[k] - -U[k, 2] * mz
            if nxy > LINE_RTOL:
                worst = min(worst, bp / nxy, bn / nxy)
            elif bp < 0.0 or bn < 0.0:
                flat_bad = True
        scalars[p, 0] = 0.0 if flat_bad else max(worst, 0.0)
        # largest moments: support values along +mz and -mz
        top = 0.0
        bottom = 0.0
        for q in range(n):
            pz = cols[p, q, 2]
            top += max(hi[q] * pz, lo[q] * pz)
            bottom += max(-hi[q] * pz, -lo[q] * pz)
        scalars[p, 3] = top
        scalars[p, 4] = bottom


def _is_dask_client(executor: Any) -> bool:
    return type(executor).__module__.startswith("distributed") and hasattr(executor, "get_executor")


def map_chunks(
    fn: Callable[[Any], Any],
    chunks: Sequence[Any] | Iterable[Any],
    executor: Any = None,
    progress: Callable[[int, int], Any] | bool | None = None,
    weights: Sequence[int] | None = None,
) -> list[Any]:
    """``[fn(c) for c in chunks]``, locally or spread over workers, reporting progress.

    Args:
        fn: A picklable function of one chunk (a module-level function or a
            :func:`functools.partial` of one) when an executor is used.
        chunks: The work items.
        executor: None (run here, in order), a :class:`concurrent.futures.Executor`, or a
            ``dask.distributed.Client`` (its chunks run on the cluster's workers).
        progress: ``progress(done, total)`` called once before the first chunk and after
            each chunk, in progress units; anything not callable (None, a bool) reports
            nothing.
        weights: Progress units per chunk (e.g. poses); 1 each by default.

    Returns:
        The results in chunk order. An exception in any chunk propagates (chunk functions
        are expected to mark bad points rather than raise).
    """
    chunks = list(chunks)
    w = [1] * len(chunks) if weights is None else list(weights)
    total, done = sum(w), 0
    report = progress if callable(progress) else (lambda done, total: None)
    report(0, total)
    results: list[Any] = [None] * len(chunks)
    if executor is None:
        for i, c in enumerate(chunks):
            results[i] = fn(c)
            done += w[i]
            report(done, total)
        return results
    pool = executor.get_executor(pure=False) if _is_dask_client(executor) else executor
    futures = {pool.submit(fn, c): i for i, c in enumerate(chunks)}
    try:
        for f in cf.as_completed(futures):
            i = futures[f]
            results[i] = f.result()
            done += w[i]
            report(done, total)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    return results
