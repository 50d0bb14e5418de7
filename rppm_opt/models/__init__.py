"""The RPPM as symbols: geometry, layouts, kinematics, screws and the wrench matrix [$'*]."""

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
