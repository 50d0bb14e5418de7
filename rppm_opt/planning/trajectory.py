"""Desired platform motions: the thesis's test trajectory and smooth waypoint profiles.

The thesis test trajectory (docs/reference.md section 7) moves the platform centre from its homed
pose with sinusoidal velocity profiles, each "out and back" segment of duration T with peak
speed v returning exactly to the start:

    s(tau) = v T / (2 pi) * (1 - cos(2 pi tau / T)),  0 <= tau <= T,

so that ds/dtau = v sin(2 pi tau / T): out for T/2, back for T/2, peak displacement
v T / pi. Segments (out-and-back period 4 s unless noted):

    0-8 s pause; 8-16 s line at 225 deg, 0.11 m/s, twice; 16-20 s pause;
    20-28 s rotation about the centre, 0.15 rad/s, twice; 28-32 s pause;
    32-48 s line at 218 deg, 0.11 m/s, four times; 48-56 s pause;
    56-59 s line at 232 deg, 0.11 m/s, once over 3 s (so the run ends at the start pose).

The 5-bar has no platform orientation, so its rotation segment is a pause.

Waypoint profiles interpolate poses with the minimum-jerk quintic
``p(s) = p0 + (p1 - p0)(10 s^3 - 15 s^4 + 6 s^5)``, zero velocity and acceleration at every
waypoint.

Every trajectory gives its twist and acceleration (:meth:`Trajectory.velocity`,
:meth:`Trajectory.acceleration`; exact for the profiles here), what the model's
feed-forward needs, and :meth:`Trajectory.scaled` runs the same path faster:
``p_k(t) = p(k t)``, so velocities scale by ``k`` and accelerations by ``k^2``.
"""

from __future__ import annotations

import numbers
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rppm_opt.errors import NonFiniteInputError, NotNumericError, PathError

__all__ = [
    "START_POSES",
    "Hold",
    "Segment",
    "ThesisTrajectory",
    "TimeScaled",
    "Trajectory",
    "WaypointTrajectory",
    "start_pose",
]


#: Bounds of :class:`TimeScaled`'s speed factor (beyond them its accelerations, ``speed^2``
#: times the motion's, or its duration leave any machine's range).
MIN_SPEED, MAX_SPEED = 1e-6, 1e6


def _pose_cls():
    from rppm_opt.models import Pose

    return Pose


# Homed (start) pose per mechanism, chosen so that the whole thesis trajectory keeps every
# branch reachable, every joint inside its travel and the layouts' wrench matrices well
# conditioned (tests/planning/test_trajectory.py checks this for every preset).
START_POSES: dict[str, tuple[float, float, float]] = {
    "8bar": (0.28, 0.22, 0.2),
    "6bar": (0.30, 0.22, 0.0),
    "5bar": (0.30, 0.25, 0.0),
}


def start_pose(robot):
    """The documented start (homed) pose of ``robot``'s mechanism."""
    return _pose_cls()(*START_POSES[robot.mechanism])


class Trajectory(ABC):
    """A desired platform pose as a function of time."""

    duration: float

    @abstractmethod
    def sample(self, t: float) -> np.ndarray:
        """Desired (x, y, phi) at time ``t`` (held constant past the end)."""

    def pose(self, t: float):
        """Desired pose at ``t`` as a :class:`rppm_opt.Pose`."""
        x, y, phi = self.sample(t)
        return _pose_cls()(float(x), float(y), float(phi))

    def starting_at(self, pose) -> Trajectory:
        """This motion started from ``pose`` (the pose measured at activation).

        Absolute trajectories (waypoints) return themselves; relative ones (the thesis
        trajectory, a hold) are rebased, as the thesis starts from the homed pose.
        """
        return self

    def velocity(self, t: float) -> np.ndarray:
        """Desired twist (xdot, ydot, phidot) at ``t`` (central difference unless exact)."""
        h = 1e-5
        return (self.sample(t + h) - self.sample(t - h)) / (2 * h)

    def acceleration(self, t: float) -> np.ndarray:
        """Desired acceleration at ``t`` (central difference unless exact)."""
        h = 1e-4
        return (self.sample(t + h) - 2 * self.sample(t) + self.sample(t - h)) / (h * h)

    def feedforward(self, t: float):
        """Precomputed feed-forward of this cycle, ``(tau_ff, wrench_ff)``, or None.

        Plain trajectories have none; :class:`rppm_opt.planning.feedforward.ModelFeedforward`
        (and planned motions) supply it. A lookup, never a model evaluation.
        """
        return None

    def scaled(self, speed: float) -> Trajectory:
        """The same path run ``speed`` times faster (:class:`TimeScaled`)."""
        return TimeScaled(self, speed)


@dataclass(frozen=True)
class Segment:
    """An out-and-back sinusoidal-velocity motion.

    Attributes:
        t0: start time, s.
        period: duration of one out-and-back, s.
        repeats: number of out-and-backs.
        peak: peak speed (m/s for a line, rad/s for a rotation).
        direction: unit (dx, dy, dphi) of the motion.
    """

    t0: float
    period: float
    repeats: int
    peak: float
    direction: tuple[float, float, float]

    @property
    def t1(self) -> float:
        return self.t0 + self.period * self.repeats

    def displacement(self, t: float) -> np.ndarray:
        if t <= self.t0 or t >= self.t1:
            return np.zeros(3)
        tau = (t - self.t0) % self.period
        s = self.peak * self.period / (2 * np.pi) * (1 - np.cos(2 * np.pi * tau / self.period))
        return s * np.asarray(self.direction)

    def rate(self, t: float, order: int = 1) -> np.ndarray:
        """First (``order=1``) or second time derivative of :meth:`displacement`."""
        if t <= self.t0 or t >= self.t1:
            return np.zeros(3)
        w = 2 * np.pi / self.period
        arg = w * ((t - self.t0) % self.period)
        v = self.peak * (np.sin(arg) if order == 1 else w * np.cos(arg))
        return v * np.asarray(self.direction)

    @classmethod
    def line(cls, t0, period, repeats, peak, angle_deg) -> Segment:
        a = np.deg2rad(angle_deg)
        return cls(t0, period, repeats, peak, (float(np.cos(a)), float(np.sin(a)), 0.0))

    @classmethod
    def rotation(cls, t0, period, repeats, peak) -> Segment:
        return cls(t0, period, repeats, peak, (0.0, 0.0, 1.0))


class ThesisTrajectory(Trajectory):
    """The thesis's 59 s test trajectory from ``start`` (see the module docstring).

    Args:
        start: the homed pose.
        planar: False for the 5-bar (the rotation segment becomes a pause).
        line_speed: peak speed of the line segments, m/s.
        rotation_rate: peak rate of the rotation segment, rad/s.
    """

    def __init__(
        self, start, planar: bool = True, line_speed: float = 0.11, rotation_rate: float = 0.15
    ) -> None:
        self.start = np.array([start.x, start.y, start.phi], dtype=float)
        v = line_speed
        self.segments = [
            Segment.line(8.0, 4.0, 2, v, 225.0),
            Segment.line(32.0, 4.0, 4, v, 218.0),
            Segment.line(56.0, 3.0, 1, v, 232.0),
        ]
        if planar:
            self.segments.insert(1, Segment.rotation(20.0, 4.0, 2, rotation_rate))
        self.duration = 59.0

    @classmethod
    def for_robot(cls, robot, start=None) -> ThesisTrajectory:
        return cls(start or start_pose(robot), planar=robot.mechanism != "5bar")

    def starting_at(self, pose) -> ThesisTrajectory:
        out = ThesisTrajectory.__new__(ThesisTrajectory)
        out.__dict__.update(self.__dict__)
        out.start = np.array([pose.x, pose.y, pose.phi], dtype=float)
        return out

    def sample(self, t: float) -> np.ndarray:
        p = self.start.copy()
        for seg in self.segments:
            if seg.t0 < t < seg.t1:
                p += seg.displacement(t)
        return p

    def velocity(self, t: float) -> np.ndarray:
        return sum((seg.rate(t, 1) for seg in self.segments), np.zeros(3))

    def acceleration(self, t: float) -> np.ndarray:
        return sum((seg.rate(t, 2) for seg in self.segments), np.zeros(3))


class Hold(Trajectory):
    """Stay at one pose; with ``pose=None``, wherever the machine is at activation."""

    def __init__(self, pose=None, duration: float = np.inf) -> None:
        self.p = None if pose is None else np.array([pose.x, pose.y, pose.phi], dtype=float)
        self.duration = duration

    def sample(self, t: float) -> np.ndarray:
        if self.p is None:
            raise PathError(
                f"Hold(None) has no pose until starting_at() rebases it (sampled at t = {t!r})"
            )
        return self.p.copy()

    def starting_at(self, pose) -> Hold:
        return self if self.p is not None else Hold(pose, self.duration)

    def velocity(self, t: float) -> np.ndarray:
        return np.zeros(3)

    def acceleration(self, t: float) -> np.ndarray:
        return np.zeros(3)


class WaypointTrajectory(Trajectory):
    """Minimum-jerk motion through poses, reaching ``poses[k]`` at ``times[k]``.

    Args:
        poses: the waypoints (rppm_opt.Pose or (x, y, phi)).
        times: strictly increasing arrival times, s; ``times[0]`` is where motion starts.
    """

    def __init__(self, poses: Sequence, times: Sequence[float]) -> None:
        if isinstance(poses, str | bytes) or isinstance(times, str | bytes):
            raise NotNumericError(f"poses and times must be numbers, got {poses!r}, {times!r}")
        try:
            pts = [np.array([p.x, p.y, p.phi]) if hasattr(p, "x") else np.asarray(p, float)
                   for p in poses]  # fmt: skip
            self.points = np.array(pts, dtype=float)
            self.times = np.atleast_1d(np.asarray(times, dtype=float))
        except (TypeError, ValueError):
            raise NotNumericError(
                f"poses and times must be numbers, got {poses!r}, {times!r}"
            ) from None
        if not (np.all(np.isfinite(self.points)) and np.all(np.isfinite(self.times))):
            raise NonFiniteInputError(
                f"waypoints and times must be finite: {self.points.tolist()}, {self.times.tolist()}"
            )
        if self.points.shape != (len(self.times), 3) or len(self.times) < 2:
            raise PathError(
                "need at least two waypoints (x, y, phi), one time per waypoint; got poses "
                f"of shape {self.points.shape} and times {self.times.tolist()}"
            )
        if np.any(np.diff(self.times) <= 0):
            raise PathError(f"waypoint times must increase strictly: {self.times.tolist()}")
        if self.times[0] < 0:
            raise PathError(f"waypoint times must start at t >= 0: {self.times.tolist()}")
        self.duration = float(self.times[-1])

    def sample(self, t: float) -> np.ndarray:
        if t <= self.times[0]:
            return self.points[0].copy()
        if t >= self.times[-1]:
            return self.points[-1].copy()
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        s = (t - self.times[k]) / (self.times[k + 1] - self.times[k])
        blend = s**3 * (10 - 15 * s + 6 * s * s)
        return self.points[k] + (self.points[k + 1] - self.points[k]) * blend

    def _rate(self, t: float, order: int) -> np.ndarray:
        if t <= self.times[0] or t >= self.times[-1]:
            return np.zeros(3)
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        dt = self.times[k + 1] - self.times[k]
        s = (t - self.times[k]) / dt
        if order == 1:
            d = 30 * s * s * (1 - s) ** 2 / dt
        else:
            d = 60 * s * (1 - s) * (1 - 2 * s) / dt**2
        return (self.points[k + 1] - self.points[k]) * d

    def velocity(self, t: float) -> np.ndarray:
        return self._rate(t, 1)

    def acceleration(self, t: float) -> np.ndarray:
        return self._rate(t, 2)


class TimeScaled(Trajectory):
    """``inner`` run ``speed`` times faster along the same path: ``p(t) = inner(speed t)``.

    Args:
        inner: the trajectory to compress in time.
        speed: time factor, > 0 (2: twice as fast, half the duration).
    """

    def __init__(self, inner: Trajectory, speed: float) -> None:
        if isinstance(speed, bool) or not isinstance(speed, numbers.Real):
            raise NotNumericError(f"speed must be a number, got {speed!r}")
        speed = float(speed)
        if not (np.isfinite(speed) and speed > 0):
            raise PathError(f"speed must be a positive number, got {speed!r}")
        if not MIN_SPEED <= speed <= MAX_SPEED:
            raise PathError(
                f"speed must be {MIN_SPEED:g} to {MAX_SPEED:g} times the motion's own, got "
                f"{speed!r}"
            )
        self.inner = inner
        self.speed = speed
        self.duration = inner.duration / speed

    def sample(self, t: float) -> np.ndarray:
        return self.inner.sample(self.speed * t)

    def velocity(self, t: float) -> np.ndarray:
        return self.speed * self.inner.velocity(self.speed * t)

    def acceleration(self, t: float) -> np.ndarray:
        return self.speed**2 * self.inner.acceleration(self.speed * t)

    def starting_at(self, pose) -> TimeScaled:
        inner = self.inner.starting_at(pose)
        return self if inner is self.inner else TimeScaled(inner, self.speed)
