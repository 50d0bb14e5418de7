"""Geometric paths for the planners: :class:`Path`, poses ``x(s)`` for ``s`` in ``[0, 1]``.

A path carries exact first and second derivatives ``dx/ds`` and ``d2x/ds2`` (the time-optimal
planner's path dynamics need both): :meth:`Path.line`, :meth:`Path.arc`, a C2 spline through
waypoints (:meth:`Path.waypoints`) or the path of the thesis's test trajectory without its
pauses (:meth:`Path.thesis`). It knows its breakpoints (where the second derivative jumps)
and its reversals (where the motion turns back and friction changes sign), and puts a grid
point on each (:meth:`Path.grid`), so that the dynamics are imposed on both sides of them.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from rppm_opt.errors import (
    InvalidSettingError,
    NonFiniteInputError,
    NotNumericError,
    PathError,
    ShapeError,
)
from rppm_opt.planning.trajectory import ThesisTrajectory

__all__ = ["MAX_GRID_INTERVALS", "MIN_GRID_INTERVALS", "MIN_PATH_LENGTH", "Path"]

#: Most grid (or collocation) intervals a planner takes; ``rppm-opt plan --grid`` has the same
#: bound. Beyond it the problem is too large to solve in memory, not a finer answer.
MAX_GRID_INTERVALS = 5000
#: Fewest grid intervals of a path.
MIN_GRID_INTERVALS = 2
#: Shortest path, m of chord length (orientation counted at 0.1 m/rad): below it there is no
#: motion to plan, and the solvers' tolerances would make up a duration.
MIN_PATH_LENGTH = 1e-6
#: Metres per radian of orientation in a path's chord length.
CHORD_M_PER_RAD = 0.1


# ----------------------------------------------------------------------------- paths
class Path:
    """A geometric path of poses ``x(s)``, ``s`` in ``[0, 1]``, with exact derivatives.

    Args:
        evaluate: ``s (N,) -> (x, dx/ds, d2x/ds2)``, each ``(N, 3)``.
        name: label.
    """

    def __init__(self, evaluate, name: str = "path", breakpoints=()) -> None:
        self._evaluate = evaluate
        self.name = name
        self.breakpoints = tuple(float(b) for b in breakpoints if 0.0 < b < 1.0)

    def grid(self, intervals: int) -> np.ndarray:
        """About ``intervals`` uniform intervals, with a grid point on every breakpoint.

        A breakpoint is where the second derivative jumps (a junction of two segments);
        the dynamics are imposed on both sides of it only if it is a grid point.
        """
        intervals = _count(intervals, "grid intervals", MIN_GRID_INTERVALS, MAX_GRID_INTERVALS)
        s = np.linspace(0.0, 1.0, intervals + 1)
        points = [*self.breakpoints, *self.reversals()]
        if not points:
            return s
        b = np.asarray(points)
        near = np.min(np.abs(s[:, None] - b[None, :]), axis=1) < 0.5 / intervals
        near[[0, -1]] = False
        return np.unique(np.concatenate([s[~near], b]))

    def reversals(self, samples: int = 4001) -> tuple[float, ...]:
        """Where the path stops and turns back inside a segment (``x'(s)`` passes zero).

        There the passive bearings' (and the drives') friction changes sign with the
        direction of motion, so the planners put a grid point on each (:meth:`grid`);
        breakpoints are left out (they are grid points already).
        Found on ``samples`` points (``x'`` of consecutive points pointing apart) and
        refined by bisection to 1e-12 in ``s``.
        """
        cached = getattr(self, "_reversals", None)
        if cached is not None:
            return cached
        s = np.linspace(0.0, 1.0, samples)
        _, dx, _ = self(s)
        turn = np.flatnonzero(np.einsum("ij,ij->i", dx[:-1], dx[1:]) < 0)
        out = []
        for i in turn:
            lo, hi, ref = s[i], s[i + 1], dx[i]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if float(self(mid)[1][0] @ ref) > 0:
                    lo = mid
                else:
                    hi = mid
                if hi - lo < 1e-12:
                    break
            out.append(0.5 * (lo + hi))
        known = np.asarray([0.0, 1.0, *self.breakpoints])
        out = tuple(float(q) for q in out if np.min(np.abs(known - q)) > 1e-9)
        object.__setattr__(self, "_reversals", out)
        return out

    def __call__(self, s, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses and their first and second derivatives at ``s``, each ``(N, 3)``.

        At a breakpoint ``side="left"`` gives the limits from below (the segment that
        ends there), ``"right"`` those from above.
        """
        s = np.atleast_1d(_numbers(s, "the path parameter"))
        if s.size == 0:
            raise PathError("the path parameter is empty: give one or more s in [0, 1]")
        if not np.all(np.isfinite(s)) or np.any(s < -1e-12) or np.any(s > 1 + 1e-12):
            raise PathError(f"the path parameter must lie in [0, 1], got {s.min()}..{s.max()}")
        if self.breakpoints:
            x, dx, ddx = self._evaluate(np.clip(s, 0.0, 1.0), side)
        else:
            x, dx, ddx = self._evaluate(np.clip(s, 0.0, 1.0))
        return np.asarray(x, float), np.asarray(dx, float), np.asarray(ddx, float)

    def poses(self, s) -> np.ndarray:
        """``(N, 3)`` poses at ``s``."""
        return self(s)[0]

    def __repr__(self) -> str:
        return f"Path({self.name!r})"

    @classmethod
    def line(cls, start, end) -> Path:
        """The straight line from ``start`` to ``end`` (orientation linear too)."""
        a, b = _pose3(start, "start"), _pose3(end, "end")
        d = b - a
        chord = float(np.hypot(np.linalg.norm(d[:2]), CHORD_M_PER_RAD * d[2]))
        if not chord >= MIN_PATH_LENGTH:
            raise PathError(
                f"the line from {a.tolist()} to {b.tolist()} has no length ({chord:.3g} m of "
                f"chord < {MIN_PATH_LENGTH:g} m): there is no motion to plan"
            )

        def ev(s):
            one = np.ones_like(s)[:, None]
            return a + s[:, None] * d, one * d, 0 * one * d

        return cls(ev, "line")

    @classmethod
    def arc(cls, centre, radius: float, angles: tuple[float, float], phi=(0.0, 0.0)) -> Path:
        """A circular arc of the platform centre, orientation linear from ``phi[0]``.

        Args:
            centre: ``(x, y)`` of the circle.
            radius: m.
            angles: start and end angle of the centre on the circle, rad.
            phi: platform orientation at the start and the end, rad.
        """
        c = _numbers(centre, "the arc centre").ravel()
        if c.size != 2:
            raise ShapeError(f"the arc centre must be (x, y), got {c.tolist()}")
        r = _real(radius, "the arc radius")
        if not r > 0:
            raise PathError(f"the arc radius must be positive, got {radius!r}")
        t0, t1 = _pair(angles, "the arc angles")
        p0, p1 = _pair(phi, "the arc orientations phi")
        dt, dp = t1 - t0, p1 - p0
        chord = float(np.hypot(r * dt, CHORD_M_PER_RAD * dp))
        if not (np.isfinite(chord) and chord >= MIN_PATH_LENGTH):
            raise PathError(
                f"the arc about {c.tolist()} of radius {r!r} from {t0!r} to {t1!r} rad (phi "
                f"{p0!r} to {p1!r}) has no length ({chord:.3g} m < {MIN_PATH_LENGTH:g} m): "
                "there is no motion to plan"
            )

        def ev(s):
            th = t0 + dt * s
            cs, sn = np.cos(th), np.sin(th)
            x = np.stack([c[0] + r * cs, c[1] + r * sn, p0 + dp * s], axis=1)
            dx = np.stack([-r * sn * dt, r * cs * dt, np.full_like(s, dp)], axis=1)
            ddx = np.stack([-r * cs * dt**2, -r * sn * dt**2, np.zeros_like(s)], axis=1)
            return x, dx, ddx

        return cls(ev, "arc")

    @classmethod
    def waypoints(cls, poses: Sequence, length: float = CHORD_M_PER_RAD) -> Path:
        """A C2 cubic spline through poses, parametrised by chord length.

        Args:
            poses: two or more poses.
            length: metres per radian of orientation in the chord length.
        """
        if poses is None or isinstance(poses, str | bytes):
            raise NotNumericError(f"waypoints must be a list of poses, got {poses!r}")
        length = _real(length, "length (m per rad)")
        if not length > 0:
            raise PathError(f"length must be positive (m per rad), got {length!r}")
        pts = np.array([_pose3(p, f"waypoint {k}") for k, p in enumerate(poses)])
        if len(pts) < 2:
            raise PathError(f"a path needs at least two waypoints, got {pts.tolist()}")
        steps = np.hypot(np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1),
                         length * np.diff(pts[:, 2]))  # fmt: skip
        if np.any(steps <= 0):
            k = int(np.flatnonzero(steps <= 0)[0])
            raise PathError(f"waypoints {k} and {k + 1} coincide: {pts[k].tolist()}")
        if not steps.sum() >= MIN_PATH_LENGTH:
            raise PathError(
                f"the waypoints {pts.tolist()} span no length ({steps.sum():.3g} m of chord "
                f"< {MIN_PATH_LENGTH:g} m): there is no motion to plan"
            )
        knots = np.concatenate([[0.0], np.cumsum(steps)]) / steps.sum()
        if len(pts) == 2:
            return cls.line(pts[0], pts[1])
        spline = CubicSpline(knots, pts, axis=0, bc_type="natural")
        d1, d2 = spline.derivative(1), spline.derivative(2)
        return cls(lambda s: (spline(s), d1(s), d2(s)), "waypoints")

    @classmethod
    def thesis(cls, robot, start=None) -> Path:
        """The thesis test trajectory's path without its pauses (``runtime.trajectory``).

        ``s`` is the moving time of :class:`~rppm_opt.planning.trajectory.ThesisTrajectory`
        (35 s: 8 + 8 + 16 + 3) divided by its total; its own timing is one feasible
        parametrisation of this path. The 5-bar has no rotation segment.
        """
        traj = ThesisTrajectory.for_robot(robot, start)
        segs = traj.segments
        spans = np.array([seg.period * seg.repeats for seg in segs])
        total = float(spans.sum())
        edges = np.concatenate([[0.0], np.cumsum(spans)])
        x0 = traj.start

        def ev(s, side="right"):
            tm = s * total
            k = np.clip(np.searchsorted(edges, tm, side=side) - 1, 0, len(segs) - 1)
            x = np.tile(x0, (s.size, 1))
            dx = np.zeros((s.size, 3))
            ddx = np.zeros((s.size, 3))
            for j, seg in enumerate(segs):
                m = k == j
                if not m.any():
                    continue
                tau = tm[m] - edges[j]
                # within a segment the motion repeats every period (the end of a period is
                # its own end, not the start of the next)
                tau = np.where(tau >= seg.period * seg.repeats, seg.period, np.mod(tau, seg.period))
                w = 2 * np.pi / seg.period
                d = np.asarray(seg.direction)
                x[m] += (seg.peak / w * (1 - np.cos(w * tau)))[:, None] * d
                dx[m] = (total * seg.peak * np.sin(w * tau))[:, None] * d
                ddx[m] = (total**2 * seg.peak * w * np.cos(w * tau))[:, None] * d
            return x, dx, ddx

        path = cls(ev, "thesis", breakpoints=edges[1:-1] / total)
        path.thesis_moving_time = total
        return path


def _numbers(value, name: str) -> np.ndarray:
    """``value`` as a float array, or a named error for text, None or a ragged list."""
    if value is None or isinstance(value, str | bytes | dict):
        raise NotNumericError(f"{name} must be numbers, got {value!r}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise NotNumericError(f"{name} must be numbers, got {value!r}") from None


def _real(value, name: str) -> float:
    """A finite real number (not text, not a bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise NotNumericError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise NonFiniteInputError(f"{name} must be finite, got {value!r}")
    return v


def _pair(value, name: str) -> tuple[float, float]:
    arr = _numbers(value, name).ravel()
    if arr.size != 2:
        raise ShapeError(f"{name} must be two numbers, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInputError(f"{name} must be finite, got {value!r}")
    return float(arr[0]), float(arr[1])


def _count(value, name: str, lo: int, hi: int) -> int:
    """An integer in ``[lo, hi]`` (an integral float is taken; text, a bool, NaN are not)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise NotNumericError(f"{name} must be an integer, got {value!r}")
    if not (np.isfinite(value) and float(value).is_integer()):
        raise InvalidSettingError(f"{name} must be an integer, got {value!r}")
    n = int(value)
    if not lo <= n <= hi:
        raise InvalidSettingError(f"{name} must be {lo} to {hi}, got {value!r}")
    return n


def _path_grid(grid) -> np.ndarray:
    """A grid of ``s``: two or more strictly increasing values in ``[0, 1]``."""
    s = _numbers(grid, "the grid")
    if s.ndim != 1 or s.size < 2:
        raise ShapeError(f"the grid must be two or more values of s, got {np.asarray(grid)!r}")
    if not np.all(np.isfinite(s)):
        raise NonFiniteInputError(f"the grid is not finite: {s.tolist()}")
    if np.any(np.diff(s) <= 0) or s[0] < 0 or s[-1] > 1:
        raise PathError(f"the grid must increase strictly within [0, 1], got {s.tolist()}")
    return s


def _load(load, k: int) -> np.ndarray | None:
    """A constant load wrench of ``k`` values (``(fx, fy, mz)``; the 5-bar takes ``(fx, fy)``
    or ``(fx, fy, 0)``), finite; ``None`` stays ``None``."""
    if load is None:
        return None
    w = _numbers(load, "the load")
    if w.ndim > 1 or not (w.size == k or (k == 2 and w.size == 3 and w.ravel()[2] == 0)):
        want = "(fx, fy, mz)" if k == 3 else "(fx, fy)"
        raise ShapeError(f"the load must be {k} values {want}, got {np.asarray(load).tolist()!r}")
    w = w.ravel()[:k]
    if not np.all(np.isfinite(w)):
        raise NonFiniteInputError(f"the load is not finite: {w.tolist()}")
    return w


def _pose3(p, name: str) -> np.ndarray:
    arr = np.array([p.x, p.y, p.phi]) if hasattr(p, "x") else _numbers(p, name).ravel()
    if arr.size == 2:
        arr = np.append(arr, 0.0)
    if arr.size != 3:
        raise ShapeError(f"{name} must be a pose (x, y, phi), got {arr.tolist()}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInputError(f"{name} is not finite: {arr.tolist()}")
    return arr.astype(float)
