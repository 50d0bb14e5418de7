"""Joint travel of the RPPM: the angle ranges each joint cannot reach.

The thesis gives how much travel each joint loses (docs/reference.md section 6), not where;
rppm_opt places each blocked interval where it costs the least, and every interval is
configurable:

- shoulder ``s_j``: the IR homing sensor blocks 0.62 rad (about 325 deg of travel left),
  centred on the direction pointing away from the base triangle's centroid (link 1 would
  point out of the workspace there);
- elbow ``e_j``: 0.62 rad, centred on ``t2 = pi`` (link 2 folded back over link 1);
- wrist ``w_j`` (platform relative to link 2, ``w = phi - s - e``): about 2.0 rad with the
  load-cell cable (245 deg left), pi/2 without (270 deg left), centred on the angle at
  which link 2 would lie along the platform's interior: ``w = pi - psi_j`` with ``psi_j``
  the direction of ``-o_j`` in the platform frame.

A joint is blocked when its angle is strictly inside its interval,
``|wrap(q - centre)| < width / 2``. The same object serves the pose sweeps (which poses are
usable) and the control loop's safety check (a trip when a joint leaves its travel).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from rppm_opt.errors import LayoutError
from rppm_opt.models.geometry import Geometry, wrap_angle
from rppm_opt.models.layout import parse_joint

__all__ = [
    "ELBOW_BLOCK",
    "SHOULDER_BLOCK",
    "WRIST_BLOCK_CABLE",
    "WRIST_BLOCK_FREE",
    "BlockedInterval",
    "JointLimits",
]

#: Travel lost by each joint kind (rad), docs/reference.md section 6.
SHOULDER_BLOCK = 0.62
ELBOW_BLOCK = 0.62
WRIST_BLOCK_CABLE = 2.0 * np.pi - np.deg2rad(245.0)
WRIST_BLOCK_FREE = 2.0 * np.pi - np.deg2rad(270.0)


@dataclass(frozen=True)
class BlockedInterval:
    """A range of a joint's angle that the hardware cannot reach.

    Attributes:
        centre: Centre of the blocked range (rad), same convention as :meth:`RPPM.ik`.
        width: Its width (rad); the joint is blocked where ``|wrap(q - centre)| < width/2``.
    """

    centre: float
    width: float

    def contains(self, q: Any) -> np.ndarray:
        """True where the angle ``q`` is blocked."""
        return self.margin(q) < 0.0

    def margin(self, q: Any) -> np.ndarray:
        """Angular distance (rad) from ``q`` to the blocked range; negative inside it."""
        return np.abs(wrap_angle(np.asarray(q, dtype=float) - self.centre)) - 0.5 * self.width


@dataclass(frozen=True)
class JointLimits:
    """Blocked intervals per joint name (joints not listed are free all round).

    Build the hardware's with :meth:`thesis` (every branch) or :meth:`for_robot` (the
    joints of one robot); :meth:`none` has no limits.
    """

    blocked: tuple[tuple[str, BlockedInterval], ...] = ()

    def __post_init__(self) -> None:
        names = [q for q, _ in self.blocked]
        for q in names:
            parse_joint(q)
        if len(set(names)) != len(names):
            raise LayoutError(f"a joint has two blocked intervals: {names}")

    @classmethod
    def none(cls) -> JointLimits:
        """No joint limits: every angle reachable."""
        return cls(())

    @classmethod
    def thesis(
        cls,
        geometry: Geometry | None = None,
        cable: bool = True,
        shoulder: float = SHOULDER_BLOCK,
        elbow: float = ELBOW_BLOCK,
        wrist: float | None = None,
    ) -> JointLimits:
        """The RPPM's limits: IR-sensor blocks on shoulders and elbows, wrist cable.

        Args:
            geometry: Where the bases and wrists are (thesis geometry by default).
            cable: The load-cell cable is fitted (wrist loses about 2 rad, else pi/2).
            shoulder, elbow, wrist: Widths of the blocked intervals (rad), to override.
        """
        g = geometry if geometry is not None else Geometry.thesis()
        if wrist is None:
            wrist = WRIST_BLOCK_CABLE if cable else WRIST_BLOCK_FREE
        centroid = g.bases.mean(axis=0)
        out = []
        for j in (1, 2, 3):
            out_dir = g.bases[j - 1] - centroid
            psi = np.arctan2(-g.wrist_offsets[j - 1, 1], -g.wrist_offsets[j - 1, 0])
            out += [
                (f"s{j}", BlockedInterval(float(np.arctan2(out_dir[1], out_dir[0])), shoulder)),
                (f"e{j}", BlockedInterval(float(np.pi), elbow)),
                (f"w{j}", BlockedInterval(float(wrap_angle(np.pi - psi)), wrist)),
            ]
        return cls(tuple(out))

    @classmethod
    def for_robot(cls, robot, **kwargs) -> JointLimits:
        """:meth:`thesis` limits of the joints ``robot`` has (no wrists in a 5-bar)."""
        full = cls.thesis(robot.geometry, **kwargs)
        joints = set(robot.joints)
        return cls(tuple((q, iv) for q, iv in full.blocked if q in joints))

    def interval(self, joint: str) -> BlockedInterval | None:
        """The blocked interval of ``joint`` (None when free)."""
        return dict(self.blocked).get(joint)

    def with_interval(self, joint: str, interval: BlockedInterval) -> JointLimits:
        """A copy with ``joint``'s blocked interval replaced (or added)."""
        parse_joint(joint)
        rest = tuple((q, iv) for q, iv in self.blocked if q != joint)
        return replace(self, blocked=(*rest, (joint, interval)))

    def margin(self, joint: str, q: float) -> float:
        """Distance (rad) from ``q`` to ``joint``'s blocked interval; negative inside."""
        iv = self.interval(joint)
        return np.inf if iv is None else float(iv.margin(q))

    @cached_property
    def arrays(self) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
        """The blocked arcs as arrays: joint names, arc centres and half widths (rad)."""
        names = tuple(q for q, _ in self.blocked)
        centres = np.array([iv.centre for _, iv in self.blocked])
        halves = np.array([0.5 * iv.width for _, iv in self.blocked])
        return names, centres, halves

    def first_violation(self, q: Mapping[str, float], extra: float = 0.0) -> str | None:
        """The first joint of ``q`` more than ``extra`` inside its blocked interval, named.

        Joints missing from ``q`` are not checked. Vectorised: it runs every control cycle.
        """
        names, centres, halves = self.arrays
        values = np.array([q.get(n, np.nan) for n in names])
        inside = np.abs(wrap_angle(values - centres)) - halves < -extra  # NaN: not inside
        if not inside.any():
            return None
        k = int(np.flatnonzero(inside)[0])
        lo, hi = centres[k] - halves[k], centres[k] + halves[k]
        return f"{names[k]} = {values[k]:.4f} rad inside its blocked range ({lo:.4f}, {hi:.4f})"

    def blocked_mask(self, joints: Sequence[str], q: np.ndarray) -> np.ndarray:
        """``(N, len(joints))`` True where a joint angle is blocked; ``q`` is ``(N, len)``."""
        q = np.asarray(q, dtype=float)
        out = np.zeros(q.shape, dtype=bool)
        for k, name in enumerate(joints):
            iv = self.interval(name)
            if iv is not None:
                out[:, k] = iv.contains(q[:, k])
        return out

    def to_dict(self) -> dict[str, dict[str, float]]:
        """``{joint: {"centre": .., "width": ..}}`` (JSON-ready)."""
        return {q: {"centre": iv.centre, "width": iv.width} for q, iv in self.blocked}

    @classmethod
    def from_dict(cls, d: Mapping[str, Mapping[str, float]]) -> JointLimits:
        """Inverse of :meth:`to_dict`."""
        return cls(
            tuple((q, BlockedInterval(float(v["centre"]), float(v["width"]))) for q, v in d.items())
        )
