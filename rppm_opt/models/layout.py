"""Mechanisms and actuation layouts of the RPPM.

The RPPM reconfigures into an 8-bar (three branches, 3 DOF), a 6-bar (one branch removed,
3 DOF) or a 5-bar (two branches joined at one end point, 2 DOF: the platform is locked to
the forearm of one branch, and that forearm plus platform act as one link reaching the
other branch's wrist). Any shoulder ``s_j`` or elbow ``e_j`` may be actuated; wrists
``w_j`` are always passive. The degree of actuation redundancy (DOR) is the number of
actuators minus the DOF.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from rppm_opt.errors import LayoutError, UnknownJointError

__all__ = ["MECHANISMS", "PRESETS", "Layout", "Preset", "parse_joint"]

MECHANISMS = ("5bar", "6bar", "8bar")
_JOINT = re.compile(r"^([sew])([123])$")


def parse_joint(name: str) -> tuple[str, int]:
    """Split a joint name such as ``"e2"`` into its kind (``"s"``, ``"e"``, ``"w"``) and branch."""
    m = _JOINT.match(name) if isinstance(name, str) else None
    if m is None:
        raise UnknownJointError(
            f"unknown joint name {name!r}: joints are s1, e1, w1, s2, e2, w2, s3, e3, w3"
        )
    return m.group(1), int(m.group(2))


@dataclass(frozen=True)
class Layout:
    """Which branches are present, which joints are actuated and each branch's working mode.

    Attributes:
        mechanism: ``"5bar"``, ``"6bar"`` or ``"8bar"``.
        branches: present branch numbers, ascending.
        actuated: actuated joint names in column order of the wrench matrix.
        modes: working mode (sign of the elbow angle, -1 or +1) of each present branch.
        locked: 5-bar only: the branch whose forearm is locked to the platform.
    """

    mechanism: str
    branches: tuple[int, ...]
    actuated: tuple[str, ...]
    modes: tuple[int, ...]
    locked: int | None = None

    @property
    def dof(self) -> int:
        return 2 if self.mechanism == "5bar" else 3

    @property
    def dor(self) -> int:
        """Degree of actuation redundancy: actuators minus DOF."""
        return len(self.actuated) - self.dof

    @property
    def joints(self) -> tuple[str, ...]:
        """Every joint of the present branches (no wrists in the 5-bar), branch by branch."""
        kinds = "se" if self.mechanism == "5bar" else "sew"
        return tuple(f"{k}{j}" for j in self.branches for k in kinds)

    @property
    def passive(self) -> tuple[str, ...]:
        return tuple(q for q in self.joints if q not in self.actuated)

    def mode_of(self, branch: int) -> int:
        return self.modes[self.branches.index(branch)]

    @classmethod
    def build(
        cls,
        mechanism: str,
        actuated,
        modes=None,
        branches=None,
        locked: int | None = None,
    ) -> Layout:
        """Validate a layout and fill in the defaults (see :class:`rppm_opt.models.RPPM`)."""
        if not isinstance(mechanism, str) or mechanism not in MECHANISMS:
            raise LayoutError(f"unknown mechanism {mechanism!r}: choose one of {MECHANISMS}")
        if isinstance(actuated, str):
            actuated = (actuated,)
        try:
            actuated = tuple(actuated)
        except TypeError:
            raise LayoutError(
                f"actuated must be joint names such as ('s1', 's2', 's3'); got {actuated!r}"
            ) from None
        parsed = [parse_joint(q) for q in actuated]
        if len(set(actuated)) != len(actuated):
            dup = sorted({q for q in actuated if actuated.count(q) > 1})
            raise LayoutError(f"joints actuated twice: {', '.join(dup)}")
        if branches is not None:
            try:
                branches = tuple(branches)
            except TypeError:
                raise LayoutError(f"branches must be branch numbers; got {branches!r}") from None
            if not all(isinstance(b, int) and not isinstance(b, bool) for b in branches):
                raise LayoutError(f"branches must be branch numbers 1, 2, 3; got {branches!r}")
        if branches is None:
            if mechanism == "8bar":
                branches = (1, 2, 3)
            else:
                used = sorted({j for _, j in parsed})
                branches = tuple(used) if len(used) == 2 else (1, 2)
        branches = tuple(sorted(int(b) for b in branches))
        want = 3 if mechanism == "8bar" else 2
        if len(branches) != want or len(set(branches)) != want or not set(branches) <= {1, 2, 3}:
            raise LayoutError(
                f"a {mechanism} has {want} distinct branches among 1, 2, 3; got {branches}"
            )
        for (kind, j), q in zip(parsed, actuated, strict=True):
            if kind == "w":
                raise LayoutError(f"wrist {q} cannot be actuated: wrists are always passive")
            if j not in branches:
                raise LayoutError(
                    f"joint {q} belongs to branch {j}, which the {mechanism} "
                    f"with branches {branches} does not have"
                )
        dof = 2 if mechanism == "5bar" else 3
        if len(actuated) < dof:
            raise LayoutError(
                f"a {mechanism} has {dof} DOF but only {len(actuated)} actuated joint(s) "
                f"{actuated}: it would be under-actuated"
            )
        given = modes
        if modes is None:
            modes = (-1,) * len(branches)
        elif isinstance(modes, int | float) and not isinstance(modes, bool):
            modes = (modes,) * len(branches)
        elif isinstance(modes, str) or not hasattr(modes, "__len__"):
            modes = (given,)  # reported below
        modes = tuple(modes)
        if len(modes) != len(branches) or not all(
            not isinstance(m, bool | str) and m in (-1, 1) for m in modes
        ):
            raise LayoutError(
                f"modes must be -1 or +1 for each of the branches {branches}; got {given!r}"
            )
        modes = tuple(int(m) for m in modes)
        if mechanism == "5bar":
            locked = branches[0] if locked is None else locked
            if locked not in branches:
                raise LayoutError(f"locked branch {locked} is not one of {branches}")
        elif locked is not None:
            raise LayoutError("only a 5-bar has a locked forearm")
        return cls(mechanism, branches, actuated, modes, locked)


@dataclass(frozen=True)
class Preset:
    """A named actuation layout from the thesis."""

    mechanism: str
    actuated: tuple[str, ...]
    description: str
    branches: tuple[int, ...] | None = None


PRESETS: dict[str, Preset] = {
    # 8-bar, non-redundant: one actuator per branch.
    "8bar-a": Preset("8bar", ("s1", "s2", "s3"), "8-bar, all shoulders (non-redundant)"),
    "8bar-b": Preset("8bar", ("e1", "e2", "e3"), "8-bar, all elbows (non-redundant)"),
    "8bar-c": Preset("8bar", ("s1", "s2", "e3"), "8-bar, two shoulders + one elbow"),
    "8bar-d": Preset("8bar", ("e1", "e2", "s3"), "8-bar, two elbows + one shoulder"),
    # 8-bar, redundant.
    "8bar-1dor-s": Preset("8bar", ("s1", "s2", "s3", "e1"), "8-bar 1-DOR, all shoulders + e1"),
    "8bar-1dor-se": Preset(
        "8bar", ("s1", "s2", "e2", "e3"), "8-bar 1-DOR, two shoulders + two elbows"
    ),
    "8bar-1dor-e": Preset("8bar", ("e1", "e2", "e3", "s1"), "8-bar 1-DOR, all elbows + s1"),
    "8bar-2dor-s": Preset(
        "8bar", ("s1", "s2", "s3", "e1", "e2"), "8-bar 2-DOR, all shoulders + two elbows"
    ),
    "8bar-2dor-e": Preset(
        "8bar", ("e1", "e2", "e3", "s1", "s2"), "8-bar 2-DOR, all elbows + two shoulders"
    ),
    "8bar-3dor": Preset(
        "8bar", ("s1", "s2", "s3", "e1", "e2", "e3"), "8-bar 3-DOR, all six (the thesis's)"
    ),
    # 6-bar (branches 1 and 2), as run in the thesis's control experiments.
    "6bar": Preset("6bar", ("e1", "s2", "e2"), "6-bar, e1 s2 e2 (thesis PID experiment)"),
    "6bar-1dor": Preset(
        "6bar", ("s1", "e1", "s2", "e2"), "6-bar 1-DOR, s1 e1 s2 e2 (thesis hybrid experiment)"
    ),
    # 5-bar (branches 1 and 2 meet at the end point).
    "5bar": Preset("5bar", ("s1", "s2"), "5-bar, both shoulders (non-redundant)"),
    "5bar-1dor": Preset("5bar", ("s1", "s2", "e1"), "5-bar 1-DOR, both shoulders + e1"),
    "5bar-2dor": Preset("5bar", ("s1", "e1", "s2", "e2"), "5-bar 2-DOR, all four joints"),
}

# Non-redundant / redundant 8-bar preset names, for studies that compare layouts.
NONREDUNDANT_8BAR = ("8bar-a", "8bar-b", "8bar-c", "8bar-d")
REDUNDANT_8BAR = (
    "8bar-1dor-s",
    "8bar-1dor-se",
    "8bar-1dor-e",
    "8bar-2dor-s",
    "8bar-2dor-e",
    "8bar-3dor",
)
