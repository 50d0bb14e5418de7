"""Controllers: the interface the loop calls every cycle, and the one a compiled cycle asks.

A controller is configured once for a robot and a period (this is where anything costly,
such as a distribution solver, is built), reset when the amplifiers come on, then called
every cycle with the loop's :class:`ControlState` and :class:`Desired` and returns a
:class:`Command` (joint torques and the motor voltages). ``Command.extras`` carries
controller-specific values the loop logs (for example a distribution solver's time and
status in the hybrid controller); their names are ``Controller.log_fields``.

A controller whose law can run inside the fused cycle (:mod:`rppm_opt.runtime.cycle`)
states it a second time, in CasADi symbols, beside its ``compute`` in the same file, and
the equivalence tests hold the two equal (``tests/runtime/cycle/test_cycle.py``). The
cycle builder asks for it through this small public interface and nothing else:

- :meth:`Controller.cycle_layout`: the parts of the carried state, the desired values,
  the run's parameters and the extra per-cycle inputs the law needs
  (:class:`CycleLayout`);
- :meth:`Controller.symbolic_law`: the law in the cycle's symbols (:class:`CycleSymbols`)
  as a :class:`SymbolicLaw`: torques, volts, the new state, a flag where the cycle needs
  the law's Python part, the values that part reads, the logged extras;
- at run time, :meth:`Controller.fused_start` (the buffers, :class:`FusedIO`, and the
  initial state), :meth:`Controller.fused_desired` (the law's desired values at a time),
  :meth:`Controller.fused_finish` (the command; the law's Python part, where it has one)
  and :meth:`Controller.fused_end` (the carried state back into the controller).

A new controller is one file beside this one: its ``compute`` and, to be fused, these
methods.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rppm_opt.errors import InvalidSettingError
from rppm_opt.models.drives import DCMotor
from rppm_opt.problems.distribution import Status

__all__ = [
    "ALL_JOINTS",
    "FEEDFORWARDS",
    "STATUS_CODES",
    "Command",
    "ControlState",
    "Controller",
    "CycleLayout",
    "CycleSymbols",
    "Desired",
    "FusedIO",
    "NamedArrays",
    "SymbolicLaw",
    "positive_setting",
]

#: Feed-forward settings of the controllers: the rate in the motor law's back-EMF term
#: (desired or measured), or the desired rate plus the model's torque (``"model"``).
FEEDFORWARDS = ("desired", "measured", "model")

#: Joint slots of the controllers' per-joint log columns (absent or passive joints log NaN).
ALL_JOINTS = ("s1", "e1", "s2", "e2", "s3", "e3")

#: Per-cycle distribution status codes logged in ``dist_status``.
STATUS_CODES = {s: k for k, s in enumerate(Status)}


@dataclass
class ControlState:
    """What the loop knows at the start of a cycle (arrays in ``robot.actuated`` order).

    Attributes:
        t: machine time, s.
        q: sensed actuated joint angles, rad.
        qdot: their rates (filtered finite difference), rad/s.
        pose: FDS pose (``rppm_opt.Pose``), nearest the previous one.
        wrist_forces: (nb, 2) measured force of each branch on the platform, global axes, N.
        joints: every joint of the present branches at the FDS pose (IDS), rad.
    """

    t: float
    q: np.ndarray
    qdot: np.ndarray
    pose: object
    wrist_forces: np.ndarray
    joints: dict[str, float]


@dataclass
class Desired:
    """The reference for this cycle.

    Attributes:
        t: time, s.
        pose: desired pose (``rppm_opt.Pose``).
        q: desired actuated joint angles (IDS of ``pose``), rad.
        qdot: desired joint rates (finite difference of ``q``), rad/s.
        wrench: desired platform wrench (fx, fy, mz) for force control; None in free motion.
        tau_ff: feed-forward torque command per actuated joint at the output shaft, N m,
            computed before the run from the trajectory (the model's inverse dynamics,
            :mod:`rppm_opt.planning.feedforward`); None without one.
        wrench_ff: the platform's own inertial wrench of the desired motion (what the wrist
            cells feel from it), which the hybrid controller adds to its desired wrench
            under model feed-forward; None without one.
    """

    t: float
    pose: object
    q: np.ndarray
    qdot: np.ndarray
    wrench: np.ndarray | None = None
    tau_ff: np.ndarray | None = None
    wrench_ff: np.ndarray | None = None


@dataclass
class Command:
    """A controller's output: joint torques, the voltages for them, and logged extras."""

    torques: np.ndarray
    volts: np.ndarray
    extras: np.ndarray = field(default_factory=lambda: np.zeros(0))


class Controller(ABC):
    """What the loop calls. Subclasses build everything in :meth:`configure`."""

    name: str = "controller"
    log_fields: tuple[str, ...] = ()

    @abstractmethod
    def configure(self, robot, period: float, motor: DCMotor) -> None:
        """Prepare for ``robot`` at control ``period``: build solvers and buffers."""

    @abstractmethod
    def reset(self, state: ControlState) -> None:
        """Zero the controller's memory (integrators) at the start of a run."""

    @abstractmethod
    def compute(self, state: ControlState, desired: Desired) -> Command:
        """Torques and voltages for this cycle."""

    def require_run(self, robot, period: float, motor: DCMotor, trajectory, duration=None):
        """A check of the whole run before the machine is touched (``simulate`` calls it
        with the trajectory as the run will follow it): raise a named error when the run
        cannot be done as asked (a preload that cannot be held, say). Nothing by default."""
        return None

    def run_summary(self, log) -> dict:
        """Controller-specific figures of merit from the run's log (added to the summary)."""
        return {}

    # -- the law in the fused cycle (see the module docstring) -----------------------------
    def cycle_layout(self, robot) -> CycleLayout:
        """The parts the law adds to the cycle's state, desired values, parameters and
        inputs. Only controllers that define :meth:`symbolic_law` are asked."""
        return CycleLayout()

    def symbolic_law(self, cycle: CycleSymbols) -> SymbolicLaw:
        """The law in the cycle's symbols; a controller without one runs step by step."""
        raise NotImplementedError(f"{type(self).__name__} has no symbolic law")

    def fused_key(self) -> tuple:
        """Everything :meth:`symbolic_law` depends on besides the robot and the loop (the
        compiled cycle is cached under it)."""
        return (type(self).__qualname__, self.name)

    def fused_start(self, io: FusedIO) -> None:
        """The run starts in the fused cycle: the law's initial state and parameters into
        ``io``'s buffers (the controller may keep ``io`` for :meth:`fused_finish`)."""
        return None

    def fused_desired(self, t: float, wrench_ff, out: NamedArrays) -> None:
        """The law's own desired values at time ``t`` into ``out`` (its
        ``CycleLayout.desired`` parts); ``wrench_ff`` is the trajectory's inertial wrench
        or None."""
        return None

    def fused_finish(self, io: FusedIO, t: float, t_law: float) -> tuple:
        """This cycle's ``(torques, volts, extras)`` after the cycle function ran
        (``extras`` None: nothing to log); the law's Python part, where it has one.
        ``t_law`` is the ``time.perf_counter()`` at which the cycle's law began."""
        o = io.outputs
        return o.tau, o.volts, None

    def fused_end(self, io: FusedIO) -> None:
        """The run left the fused cycle: the carried state back into the controller's
        memory (so that it reads as after the same cycles step by step)."""
        return None


class NamedArrays:
    """Named arrays (views into a compiled function's buffers) as attributes."""

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        self.__dict__.update(arrays)

    def names(self) -> tuple[str, ...]:
        return tuple(self.__dict__)


@dataclass(frozen=True)
class CycleLayout:
    """What a law adds to the fused cycle, as ``(name, size)`` parts in order.

    Attributes:
        state: carried from one cycle to the next (the law gives each its new value).
        desired: per-cycle desired values (:meth:`Controller.fused_desired` fills them).
        params: constant over a run (:meth:`Controller.fused_start` sets them).
        inputs: per-cycle inputs the law's Python part sets between cycles.
    """

    state: tuple[tuple[str, int], ...] = ()
    desired: tuple[tuple[str, int], ...] = ()
    params: tuple[tuple[str, int], ...] = ()
    inputs: tuple[tuple[str, int], ...] = ()


@dataclass
class CycleSymbols:
    """The cycle's symbols (CasADi SX) a law is written in, given by the cycle builder.

    Attributes:
        robot: the :class:`~rppm_opt.models.robot.RPPM` (its compiled functions in
            ``robot.functions``).
        period: the control period, s.
        p: the tracked FDS pose (3 values; the 5-bar's third is unused).
        pose: ``(x, y, phi)`` at the FDS pose (``phi`` 0 on the 5-bar).
        q, qdot: the sensed actuated joints and their filtered rates.
        qd, qdotd: the desired joints and their finite-difference rates.
        e: the joint error ``qd - q``.
        tau_ff: the model's feed-forward torque (zeros unless ``feedforward="model"``).
        wrist_forces: ``(nb, 2)`` wrist forces on global axes.
        cells: the cell forces as read (platform frame), flat.
        reach_ok: 1 where every branch closes at the FDS pose.
        state, desired, params, inputs: the law's parts of the cycle's vectors, by name
            (generic parts too: ``state["first"]`` is 1 on the first cycle).
    """

    robot: Any
    period: float
    p: Any
    pose: Any
    q: Any
    qdot: Any
    qd: Any
    qdotd: Any
    e: Any
    tau_ff: Any
    wrist_forces: Any
    cells: Any
    reach_ok: Any
    state: dict[str, Any]
    desired: dict[str, Any]
    params: dict[str, Any]
    inputs: dict[str, Any]


@dataclass
class SymbolicLaw:
    """A law in the cycle's symbols (see :meth:`Controller.symbolic_law`).

    Attributes:
        outputs: the values the cycle function returns for the law, in order; must hold
            ``tau`` and ``volts`` (the command), and whatever :meth:`Controller.fused_finish`
            reads.
        state: the new value of every part of ``CycleLayout.state``.
        ok: 1 where the cycle needs none of the law's Python part (None: never needs it);
            returned as the output ``<controller name>_ok``.
        functions: further functions the law's Python part evaluates (compiled, cached and
            generated as C with the cycle), by name.
    """

    outputs: dict[str, Any]
    state: dict[str, Any]
    ok: Any = None
    functions: dict[str, Any] = field(default_factory=dict)


@dataclass
class FusedIO:
    """The fused cycle's buffers a controller's Python part reads and writes.

    Attributes:
        outputs: the cycle function's outputs.
        inputs: its per-cycle inputs (the law's ``CycleLayout.inputs`` among them).
        state: the carried state as this cycle read it; ``state_new``: as it will carry
            it to the next cycle (written into the next cycle's ``state`` after the write).
        desired, params: the desired values and the run's parameters.
        functions: the law's further functions (``SymbolicLaw.functions``), each with
            ``inputs``, ``outputs`` and ``__call__``.
    """

    outputs: NamedArrays
    inputs: NamedArrays
    state: NamedArrays
    state_new: NamedArrays
    desired: NamedArrays
    params: NamedArrays
    functions: dict[str, Any]


def positive_setting(value, what: str) -> float:
    """``value`` as a positive, finite float; otherwise :class:`InvalidSettingError` naming
    ``what`` and quoting the value (a controller's gains, bandwidths, horizons)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidSettingError(f"{what} must be a positive number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0.0):
        raise InvalidSettingError(f"{what} must be positive and finite, got {value!r}")
    return v
