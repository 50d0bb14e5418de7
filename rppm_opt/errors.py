"""Exceptions of rppm_opt, and what is raised rather than returned as a status.

Every error the toolkit raises on purpose derives from :class:`RPPMError`, so a caller can
catch the whole family with one clause. Messages name the branch, joint, pose, option or
value at fault and quote the value. Each class also derives from the built-in exception
that Python would raise for the same fault (``ValueError`` for a bad value, ``KeyError``
for an unknown name, ``RuntimeError`` for a failure at run time, ``OSError`` or
``FileNotFoundError`` for a file), so an ``except ValueError`` written for the built-in
keeps working. No module raises a built-in exception class itself (a test scans the
source); ``NotImplementedError`` stays in abstract methods only.

Returned as a status (the question was well posed and the answer is "no" or "not
exactly"):

- a distribution that the limits cannot carry, whose matrix is singular, whose back-end
  failed or ran out of iterations: :class:`rppm_opt.problems.Distribution` ``status``
  INFEASIBLE (with the reachable ``scale``), SINGULAR, SOLVER_FAILURE, ITERATION_LIMIT;
  the per-cycle :class:`~rppm_opt.problems.DistributionSolver` likewise. ``strict=True``
  raises :class:`InfeasibleWrenchError`, :class:`RankDeficientError` or
  :class:`SolverError` instead (ITERATION_LIMIT stays a status);
- a motion plan that the limits make infeasible or whose solver stops: ``Plan.status``
  (``"infeasible"``, ``"iteration_limit"``, ``"solver_error"``, with ``message`` and
  ``infeasible_at``); the findings of ``check_plan`` (a
  :class:`~rppm_opt.planning.plan.PlanCheck`);
- a run that ends early: ``Run.stop_reason``. A safety trip (its ``reason``), Ctrl-C
  (``"interrupted"``), a termination signal (``"terminated"``) or any other exception
  during the cycles (``"exception"``, the exception in ``Run.error``) takes the machine's
  stop path and returns the run and its log; ``simulate`` and ``ControlLoop.run`` do not
  raise it;
- a desired motion whose feed-forward exceeds the torque limits: the feed-forward table's
  ``status`` ``"torque_limit_exceeded"``, with where and which joint.

Raised (the call cannot answer):

- bad input: not numbers (:class:`NotNumericError`), a wrong shape (:class:`ShapeError`),
  NaN or infinity (:class:`NonFiniteInputError`), an unknown name or a value out of range
  (:class:`InvalidInputError`, :class:`InvalidSettingError`, :class:`OptionValueError` on
  the command line), impossible torque limits, mass or plant parameters, geometry or layout;
- a pose that a branch cannot reach or that is singular (:class:`UnreachablePoseError`,
  :class:`SingularPoseError`), sensed joints that do not fix the pose
  (:class:`SensingError`); a motion problem that cannot be posed, or a path or trajectory
  that cannot be built (:class:`PlanningError`, :class:`PathError`);
- a wrench beyond the limits or a flat wrench set where the answer needs one
  (:class:`InfeasibleWrenchError`, :class:`RankDeficientError`: capacities, polygons,
  ``strict`` distributions); a numerical back-end whose answer does not check out
  (:class:`SolverError`);
- hardware: a fault on the machine's interface or bus (:class:`HardwareError`), a safety
  check that trips (:class:`SafetyTripError`; inside the control loop it becomes the run's
  stop reason), a malformed bus configuration (:class:`BusConfigError`);
- files: a log directory that cannot be written (:class:`LogDirectoryError`), a run
  directory without a readable log (:class:`LogFormatError`), a file that only a source
  checkout has (:class:`SourceCheckoutError`);
- an optional dependency that is not installed (:class:`MissingExtraError`, raised by
  :func:`require`): the message names the extra of ``pyproject.toml`` that brings it and
  the pip command, ``pip install "rppm_opt[sim]"``.

The classes (built-in bases in parentheses)::

    RPPMError
    +-- GeometryError (ValueError)
    +-- LayoutError (ValueError)
    |   +-- UnknownJointError (KeyError)
    +-- NonFiniteInputError (ValueError)
    +-- UnreachablePoseError (ValueError)
    +-- SingularPoseError (ValueError)
    +-- SensingError (ValueError)
    +-- InfeasibleWrenchError (ValueError)
    +-- RankDeficientError (ValueError)
    +-- ShapeError (ValueError)
    +-- TorqueLimitError (ValueError)
    +-- MassParamsError (ValueError)
    +-- PlantParameterError (ValueError)
    +-- InvalidInputError (ValueError)
    |   +-- InvalidSettingError
    |   +-- NotNumericError
    +-- PlanningError (ValueError)
    |   +-- PathError
    +-- OptionValueError (ValueError)
    +-- LogFormatError (ValueError)
    +-- LogDirectoryError (OSError)
    +-- SourceCheckoutError (FileNotFoundError)
    +-- MissingExtraError (ImportError)
    +-- SolverError (RuntimeError)
    +-- CycleBuildError (TypeError)
    +-- HardwareError (RuntimeError)
        +-- SafetyTripError
        +-- BusConfigError (ValueError)
            +-- BusBudgetError
"""

from __future__ import annotations

import importlib
from types import ModuleType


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


class CycleBuildError(RPPMError, TypeError):
    """A controller's symbolic law does not give what the fused cycle needs (the command,
    a new value of each state part it declared)."""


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


class PathError(PlanningError):
    """A path or trajectory that cannot be built or evaluated: fewer than two waypoints,
    coincident waypoints, waypoint times that do not increase, a non-positive radius or
    speed, a path parameter outside [0, 1], a hold sampled before it has its pose."""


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


class SourceCheckoutError(RPPMError, FileNotFoundError):
    """A file that only a source checkout of rppm_opt has (the benchmarks), missing from
    this installation; the message names the path."""


class MassParamsError(RPPMError, ValueError):
    """Physically impossible mass or friction parameters (negative mass, non-positive
    inertia, efficiency outside (0, 1], NaN, misshapen arrays)."""


class BusConfigError(HardwareError, ValueError):
    """A field-bus configuration (TOML) that is malformed: it names the key and quotes the value."""


class BusBudgetError(BusConfigError):
    """A bus layout whose cyclic frames do not fit the control period at the bitrate."""


class MissingExtraError(RPPMError, ImportError):
    """An optional dependency that is not installed: the message names the module, what
    needs it, the extra that brings it and the pip command (``pip install "rppm_opt[sim]"``).

    ``name`` is the missing module (as for :class:`ImportError`), ``extra`` the extra.
    Raised by :func:`require`, or by :meth:`of` where a module imports several names of an
    optional package in a ``try`` block.
    """

    extra: str = ""

    @classmethod
    def of(cls, exc: ImportError, extra: str, needed_by: str | None = None,
           module: str | None = None) -> MissingExtraError:  # fmt: skip
        """The error for the failed import ``exc`` of an optional dependency.

        Args:
            exc: the :class:`ImportError` of the import.
            extra: the extra of ``pyproject.toml`` that installs the dependency.
            needed_by: what needs it, for the message (``"the simulated machine"``).
            module: the module imported (default: the one ``exc`` names).
        """
        module = module or exc.name or "an optional dependency"
        who = f"{needed_by} needs" if needed_by else "rppm_opt needs"
        err = cls(
            f"{who} {module!r}, which cannot be imported ({exc}): install the "
            f'"{extra}" extra, pip install "rppm_opt[{extra}]"',
            name=exc.name or module,
        )
        err.extra = extra
        return err


def require(module: str, extra: str, needed_by: str | None = None) -> ModuleType:
    """Import the optional dependency ``module``, or say which extra brings it.

    The core (:mod:`rppm_opt.models`, :mod:`rppm_opt.problems`, :mod:`rppm_opt.planning`)
    needs only its numerical dependencies; the rest comes with the extras of
    ``pyproject.toml`` (``sim``, ``bus``, ``log``, ``studies``, ``figures``, ``cluster``,
    ``cli``, ``all``), and each module that needs one imports it through this function (or
    :meth:`MissingExtraError.of`).

    Args:
        module: the dotted module name (``"mujoco"``, ``"matplotlib.pyplot"``).
        extra: the extra that installs it.
        needed_by: what needs it, for the message (``"the simulated machine"``).

    Returns:
        The imported module.

    Raises:
        MissingExtraError: ``module`` (or a module it needs) cannot be imported.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError.of(exc, extra, needed_by, module) from exc
