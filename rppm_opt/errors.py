"""Exceptions of rppm_opt.

Every error the toolkit raises on purpose derives from :class:`RPPMError`, so a caller can
catch the whole family with one clause. Messages name the branch, joint, pose or value at
fault.
"""

from __future__ import annotations


class RPPMError(Exception):
    """Base class of every error raised by rppm_opt."""


class GeometryError(RPPMError, ValueError):
    """Invalid geometry: non-positive lengths, coincident bases, degenerate platform."""


class LayoutError(RPPMError, ValueError):
    """Impossible mechanism or actuation layout (too few actuators, wrist actuated, ...)."""


class UnknownJointError(LayoutError, KeyError):
    """A joint name that is not part of the robot."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class NonFiniteInputError(RPPMError, ValueError):
    """NaN or infinite value in an input (pose, joint angle, matrix, wrench)."""


class UnreachablePoseError(RPPMError, ValueError):
    """A pose that some branch cannot reach (it names the branch and the distance)."""


class SingularPoseError(RPPMError, ValueError):
    """A posture at which a joint weight of the wrench matrix is unbounded."""


class SensingError(RPPMError, ValueError):
    """Sensed joints that do not determine the pose, or that no pose is consistent with."""


class InfeasibleWrenchError(RPPMError, ValueError):
    """A wrench beyond the torque limits of the layout (raised in strict mode)."""


class SolverError(RPPMError, RuntimeError):
    """A numerical back-end failed or returned an answer that does not check out."""


class HardwareError(RPPMError, RuntimeError):
    """A fault reported by, or detected on, the machine's interface."""


class ShapeError(RPPMError, ValueError):
    """An array of the wrong shape (wrench matrix, wrench, direction, torque limits)."""


class TorqueLimitError(RPPMError, ValueError):
    """Torque limits that are negative, non-finite, inverted (lower > upper) or misshapen."""


class RankDeficientError(RPPMError, ValueError):
    """A wrench matrix (or its columns with non-zero torque range) of less than full row rank."""


class SafetyTripError(HardwareError):
    """A safety check of the control loop tripped; ``reason`` names the cause.

    Reasons: ``estop``, ``watchdog``, ``amplifier_fault``, ``limit_switch``, ``joint_limit``,
    ``overrun``, ``nonfinite_reading``, ``saturated_reading``, ``implausible_reading`` (a
    joint moved faster than its motor can), ``sensor_disagreement`` (redundant sensors that
    no pose reconciles), ``following_error``, ``fds_failure``.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(f"{reason}: {message}")
        self.reason = reason
        self.detail = message


class LogDirectoryError(RPPMError, OSError):
    """A run's log directory that cannot be created or written (checked before the run)."""


class LogFormatError(RPPMError, ValueError):
    """A run directory without a readable log (neither ``log.parquet`` nor a stream)."""


class InvalidInputError(RPPMError, ValueError):
    """An input of the wrong kind or outside its choices: text or ``None`` where numbers
    are expected, a ragged list, an unknown option, a zero direction."""


class InvalidSettingError(InvalidInputError):
    """A setting out of its range or unknown (method, back-end, tolerance, exponent, step)."""


class NotNumericError(InvalidInputError):
    """An input that is not a (rectangular) array of numbers: a string, a ragged list, None."""


class PlanningError(RPPMError, ValueError):
    """A motion problem that cannot be posed: a boundary pose outside the joint travel,
    limits below the drives' friction, a plan used before it is optimal."""


class PlantParameterError(RPPMError, ValueError):
    """A simulated machine's parameter that is physically impossible (negative friction,
    non-positive time constant, ...); the message names the field and quotes the value."""


class OptionValueError(RPPMError, ValueError):
    """A command-line option given a value it cannot take; names the option, quotes the value.

    ``option`` is the flag (``"--tau-max"``), ``value`` the text or number given.
    """

    def __init__(self, option: str, value, reason: str) -> None:
        super().__init__(f"{option} {value!r}: {reason}")
        self.option = option
        self.value = value
        self.reason = reason


class MassParamsError(RPPMError, ValueError):
    """Physically impossible mass or friction parameters (negative mass, non-positive
    inertia, efficiency outside (0, 1], NaN, misshapen arrays)."""


class BusConfigError(HardwareError, ValueError):
    """A field-bus configuration (TOML) that is malformed: it names the key and quotes the value."""


class BusBudgetError(BusConfigError):
    """A bus layout whose cyclic frames do not fit the control period at the bitrate."""
