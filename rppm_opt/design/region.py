"""Task regions: the poses a design is optimised over and checked on.

:func:`task_region` gives the thesis's task region, the poses the 8-bar visits along the
test trajectory (docs/reference.md section 7): from the homed pose (0.28, 0.22, 0.2) the
three straight lines at 225, 218 and 232 degrees out to their far ends and the rotation
about the centre, each sampled once (the trajectory runs each out and back, several times).
The poses are spread over the four paths in proportion to their length, a rotation counting
as the platform's circumradius times the angle. ``kind="box"`` is the box that encloses them
(x, y and phi ranges), sampled on a grid.
"""

from __future__ import annotations

import numpy as np

from rppm_opt.errors import InvalidSettingError
from rppm_opt.planning.trajectory import START_POSES, ThesisTrajectory

__all__ = ["REGION_KINDS", "as_region", "task_region"]

#: Kinds of :func:`task_region`.
REGION_KINDS = ("trajectory", "box")
#: Platform circumradius of the thesis machine (m): weighs a rotation against a motion.
_PLATFORM_RADIUS = 0.2 / np.sqrt(3.0)


def _paths(samples: int = 400) -> list[np.ndarray]:
    """Each motion of the test trajectory from the homed 8-bar pose, out to its far end."""
    from rppm_opt.models.pose import Pose

    traj = ThesisTrajectory(Pose(*START_POSES["8bar"]), planar=True)
    out = []
    for seg in traj.segments:
        ts = seg.t0 + np.linspace(0.0, 0.5 * seg.period, samples)
        ts[0] += 1e-9
        ts[-1] -= 1e-9
        out.append(np.array([traj.sample(t) for t in ts]))
    return out


def task_region(n: int = 200, kind: str = "trajectory") -> np.ndarray:
    """``(n, 3)`` poses of the thesis's task region (see the module docstring).

    Args:
        n: Number of poses (``"box"``: about ``n``, the nearest cube of an integer).
        kind: ``"trajectory"`` (the poses of the test trajectory) or ``"box"`` (the box
            that encloses them, on a grid).

    Raises:
        InvalidSettingError: ``n`` below 2 or an unknown ``kind``.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 2:
        raise InvalidSettingError(f"a task region needs an integer n >= 2 poses, got {n!r}")
    paths = _paths()
    if kind == "box":
        allp = np.vstack(paths)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        k = max(2, round(n ** (1.0 / 3.0)))
        axes = [np.linspace(a, b, k) for a, b in zip(lo, hi, strict=True)]
        X, Y, P = np.meshgrid(*axes, indexing="ij")
        return np.stack([X.ravel(), Y.ravel(), P.ravel()], axis=1)
    if kind != "trajectory":
        raise InvalidSettingError(f"unknown region kind {kind!r}; choose one of {REGION_KINDS}")
    weights = np.array([1.0, 1.0, _PLATFORM_RADIUS])
    lengths, cums = [], []
    for p in paths:
        step = np.linalg.norm(np.diff(p, axis=0) * weights, axis=1)
        c = np.concatenate([[0.0], np.cumsum(step)])
        cums.append(c)
        lengths.append(c[-1])
    lengths = np.array(lengths)
    # the start once, then each path's share of the other n - 1 poses, its far end included
    counts = np.floor((n - 1) * lengths / lengths.sum()).astype(int)
    for k in np.argsort(-((n - 1) * lengths / lengths.sum() - counts))[: n - 1 - counts.sum()]:
        counts[k] += 1
    out = [paths[0][:1]]
    for p, c, m in zip(paths, cums, counts, strict=True):
        sk = np.linspace(0.0, c[-1], m + 1)[1:]
        out.append(np.stack([np.interp(sk, c, p[:, i]) for i in range(3)], axis=1))
    region = np.vstack(out)
    return region


def as_region(region) -> np.ndarray:
    """``(N, 3)`` poses of ``region``: None (the thesis task region), or poses."""
    from rppm_opt.errors import NonFiniteInputError, ShapeError

    if region is None:
        return task_region()
    try:
        P = np.atleast_2d(np.asarray(region, dtype=float))
    except (TypeError, ValueError):
        raise InvalidSettingError(f"a region is (N, 3) poses (x, y, phi); got {region!r}") from None
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ShapeError(f"a region is (N, 3) poses (x, y, phi); got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise NonFiniteInputError(
            f"a region has non-finite poses: {P[~np.isfinite(P).all(1)].tolist()}"
        )
    return P
