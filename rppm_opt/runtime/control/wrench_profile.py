"""Desired platform wrenches in time, run alongside the pose trajectory.

A profile gives, at every time ``t``, the wrench ``F = [$'*] tau`` (fx, fy on global axes, mz
about the platform centre; (fx, fy) in the 5-bar) that the joints are to apply to the
platform, the convention of :func:`rppm_opt.problems.distribute`. Typical uses:

- free motion: zero (:meth:`WrenchProfile.zero`);
- holding a payload whose weight or a known external load ``W_ext`` acts on the platform:
  the joints must apply ``-W_ext`` (:meth:`WrenchProfile.hold`);
- a push on the environment: a constant, a step or a ramp.

Profiles are tiny immutable objects evaluated once per control cycle by the hybrid
controller (:mod:`rppm_opt.runtime.control.hybrid`) through :meth:`WrenchProfile.sample`, which
writes into the caller's array.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rppm_opt.errors import InvalidInputError, NonFiniteInputError, ShapeError

__all__ = ["ConstantWrench", "RampWrench", "StepWrench", "WrenchProfile"]


def _vector(w, name: str) -> np.ndarray:
    arr = np.array(w, dtype=float).ravel()
    if arr.size not in (2, 3):
        raise ShapeError(f"{name} must be 2 or 3 finite components, got {w!r}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInputError(f"{name} must be 2 or 3 finite components, got {w!r}")
    arr.setflags(write=False)
    return arr


class WrenchProfile:
    """A desired platform wrench as a function of time (subclasses define :meth:`sample`)."""

    wrench_size: int

    def sample(self, t: float, out: np.ndarray) -> np.ndarray:
        """Write the desired wrench at ``t`` into ``out`` and return it."""
        raise NotImplementedError(f"{type(self).__name__} defines no sample()")

    def __call__(self, t: float) -> np.ndarray:
        return self.sample(t, np.zeros(self.wrench_size))

    @staticmethod
    def zero(size: int = 3) -> ConstantWrench:
        """Free motion: no wrench on the platform."""
        return ConstantWrench(np.zeros(size))

    @staticmethod
    def hold(external_wrench) -> ConstantWrench:
        """Hold the constant external load ``external_wrench``: apply its negative."""
        return ConstantWrench(-_vector(external_wrench, "external_wrench"))


@dataclass(frozen=True)
class ConstantWrench(WrenchProfile):
    """The same wrench at every time."""

    wrench: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "wrench", _vector(self.wrench, "wrench"))

    @property
    def wrench_size(self) -> int:
        return self.wrench.size

    def sample(self, t: float, out: np.ndarray) -> np.ndarray:
        out[:] = self.wrench
        return out


@dataclass(frozen=True)
class StepWrench(WrenchProfile):
    """``before`` until time ``at``, ``after`` from then on."""

    at: float
    after: np.ndarray
    before: np.ndarray | None = None

    def __post_init__(self) -> None:
        after = _vector(self.after, "after")
        object.__setattr__(self, "after", after)
        before = np.zeros(after.size) if self.before is None else self.before
        object.__setattr__(self, "before", _vector(before, "before"))
        if self.before.size != after.size:
            raise ShapeError(
                f"before and after must have the same size, got {self.before.tolist()} "
                f"and {after.tolist()}"
            )

    @property
    def wrench_size(self) -> int:
        return self.after.size

    def sample(self, t: float, out: np.ndarray) -> np.ndarray:
        out[:] = self.after if t >= self.at else self.before
        return out


@dataclass(frozen=True)
class RampWrench(WrenchProfile):
    """Linear from ``start`` (until ``t0``) to ``end`` (from ``t1``), constant outside."""

    t0: float
    t1: float
    end: np.ndarray
    start: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not self.t1 > self.t0:
            raise InvalidInputError(f"a ramp needs t1 > t0, got t0={self.t0!r}, t1={self.t1!r}")
        end = _vector(self.end, "end")
        object.__setattr__(self, "end", end)
        start = np.zeros(end.size) if self.start is None else self.start
        object.__setattr__(self, "start", _vector(start, "start"))
        if self.start.size != end.size:
            raise ShapeError(
                f"start and end must have the same size, got {self.start.tolist()} "
                f"and {end.tolist()}"
            )

    @property
    def wrench_size(self) -> int:
        return self.end.size

    def sample(self, t: float, out: np.ndarray) -> np.ndarray:
        s = min(max((t - self.t0) / (self.t1 - self.t0), 0.0), 1.0)
        np.multiply(self.end - self.start, s, out=out)
        out += self.start
        return out
