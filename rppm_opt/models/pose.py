"""The platform pose: :class:`Pose`, the centre (x, y) and orientation phi of the platform.

A pose is the generalised coordinate of every model above it (the robot's kinematics and
wrench matrix, the dynamics, the tracking FDS); it lives in its own module so that
:mod:`rppm_opt.models.robot` and :mod:`rppm_opt.models.dynamics` both use it without importing
each other. The models' private helpers here turn any pose the user gives (a :class:`Pose`,
three numbers, or two for the 5-bar) into a checked array, raising an
:class:`~rppm_opt.errors.InvalidInputError`, :class:`~rppm_opt.errors.ShapeError` or
:class:`~rppm_opt.errors.NonFiniteInputError` that names the value at fault.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from rppm_opt.errors import (
    InvalidInputError,
    NonFiniteInputError,
    ShapeError,
)

__all__ = ["Pose"]


class Pose(NamedTuple):
    """Platform pose: centre (x, y) in metres and orientation phi in radians.

    For the 5-bar, (x, y) is the end point and phi is unused.
    """

    x: float
    y: float
    phi: float = 0.0

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.phi], dtype=float)

    def distance(self, other: Pose, length: float = 0.1) -> float:
        """Pose distance: position difference and ``length`` times the wrapped angle difference."""
        dphi = np.arctan2(np.sin(self.phi - other.phi), np.cos(self.phi - other.phi))
        return float(
            np.sqrt((self.x - other.x) ** 2 + (self.y - other.y) ** 2 + (length * dphi) ** 2)
        )


def _pose_array(pose) -> np.ndarray:
    if isinstance(pose, Pose):
        x, y, phi = pose
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(phi)):
            raise NonFiniteInputError(f"pose has non-finite values: {tuple(pose)}")
        return np.array((x, y, phi), dtype=float)
    if pose is None or isinstance(pose, str | bytes | dict):
        raise InvalidInputError(f"a pose is (x, y, phi) numbers or a Pose; got {pose!r}")
    try:
        arr = np.asarray(pose, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InvalidInputError(f"a pose is (x, y, phi) numbers or a Pose; got {pose!r}") from None
    if arr.size == 2:
        arr = np.append(arr, 0.0)
    if arr.size != 3:
        raise ShapeError(f"a pose has 3 values (x, y, phi); got {arr.size}: {pose!r}")
    x, y, phi = arr.tolist()  # three scalar tests beat a numpy reduction on the hot path
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(phi)):
        raise NonFiniteInputError(f"pose has non-finite values: {(x, y, phi)}")
    return arr


def _fmt_pose(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in p) + ")"
