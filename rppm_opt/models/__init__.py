"""The RPPM as symbols: geometry, layouts, kinematics, screws and the wrench matrix [$'*].

The machine described once, as CasADi functions built once with numpy wrappers on top; it
imports nothing of rppm_opt but :mod:`rppm_opt.errors` (the one link to
:mod:`rppm_opt.problems`, the inverse dynamics' distribution, is made by :mod:`rppm_opt`).

- :mod:`.geometry`: link lengths, base positions and wrist offsets (the thesis's by
  default).
- :mod:`.pose`: :class:`~rppm_opt.models.pose.Pose`, the platform's centre and orientation.
- :mod:`.layout`: mechanisms (5-, 6-, 8-bar), actuation layouts and the named presets.
- :mod:`.kinematics`: one branch's kinematics and the forward displacement solutions.
- :mod:`.screws`: planar screws and the reciprocal product.
- :mod:`.robot`: :class:`~rppm_opt.models.robot.RPPM`, a layout with its compiled
  functions (IDS, FDS, the wrench matrix, conditioning).
- :mod:`.parametric`: the IDS and the wrench matrix as CasADi functions of the pose and
  the geometry (for design), and the symmetric machine's four parameters.
- :mod:`.tracking`: the control loop's forward displacement, Gauss-Newton from the last pose.
- :mod:`.joint_limits`: the joints' blocked travel.
- :mod:`.drives`: the DC motor through its gearhead and the thesis's motor law.
- :mod:`.mass_params`: masses, inertias and friction of the moving parts, and the drive
  constants (gear ratio, rotor inertia).
- :mod:`.dynamics`: the closed chain's task-space dynamics, inverse and forward.
"""

from rppm_opt.models.geometry import Geometry, wrap_angle
from rppm_opt.models.joint_limits import BlockedInterval, JointLimits
from rppm_opt.models.layout import (
    MECHANISMS,
    NONREDUNDANT_8BAR,
    PRESETS,
    REDUNDANT_8BAR,
    Layout,
    Preset,
)
from rppm_opt.models.pose import Pose
from rppm_opt.models.robot import RPPM, Conditioning, Screws
from rppm_opt.models.tracking import TrackingFDS

__all__ = [
    "MECHANISMS",
    "NONREDUNDANT_8BAR",
    "PRESETS",
    "REDUNDANT_8BAR",
    "RPPM",
    "BlockedInterval",
    "Conditioning",
    "Geometry",
    "JointLimits",
    "Layout",
    "Pose",
    "Preset",
    "Screws",
    "TrackingFDS",
    "wrap_angle",
]
