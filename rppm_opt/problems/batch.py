"""Pose sweeps, the robot-agnostic part: batched wrench zonotopes and a chunk runner.

A sweep evaluates the force capability of many wrench matrices at once, stacked as an
``(N, m, n)`` array (one ``m x n`` wrench matrix per pose), with the batched closed form of
:mod:`rppm_opt.problems.capability` (:func:`~rppm_opt.problems.capability.zonotope_batch`
and the ``batch_*`` reductions). The single-pose functions ``capacity``,
``moment_capacity`` and ``worst_force`` are that same code on a batch of one, so a sweep
point and a single call give identical numbers.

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
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from rppm_opt.errors import ShapeError
from rppm_opt.problems.capability import (
    ZonotopeBatch,
    batch_capacity,
    batch_max_moment,
    batch_worst_force,
    stack_matrices,
    zonotope_batch,
)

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


def batch_inverse_condition(A: Any, moment_scale: float = 1.0) -> np.ndarray:
    """Smallest over largest singular value of each ``A`` with its moment row divided by
    ``moment_scale`` (a length): ``(N,)``; 0 for non-finite or wide-row matrices."""
    A = stack_matrices(A).copy()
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
