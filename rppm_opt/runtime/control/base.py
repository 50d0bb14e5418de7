"""Controllers: the interface the loop calls every cycle, and the thesis's PID.

A controller is configured once for a robot and a period (this is where anything costly,
such as a distribution solver, is built), reset when the amplifiers come on, then called
every cycle with the loop's :class:`ControlState` and :class:`Desired` and returns a
:class:`Command` (joint torques and the motor voltages). ``Command.extras`` carries
controller-specific values the loop logs (for example a distribution solver's time and
status in the hybrid controller); their names are ``Controller.log_fields``.

PID in the thesis's form (Chapter 3), joint space, per actuated joint:

    e = q_d - q,    tau = Kp e + Kv (qdot_d - qdot) + Ki integral(e dt),
    V = N K_emf qdot_ff + R_A / (N K_T) tau.

Units (the thesis does not state them): e in rad at the output shaft, tau in N m at the
output shaft, so Kp = 100 N m/rad, Kv = 20 N m s/rad, Ki = 10 N m/(rad s), and the motor law
taken through the gearhead (:class:`rppm_opt.models.drives.MotorLaw`). This reading gives
voltages of the thesis's size (a few volts). The feed-forward rate ``qdot_ff`` is the
desired joint rate (default) or the measured one. With ``feedforward="model"`` the law
also adds the model's feed-forward torque ``Desired.tau_ff`` (computed before the run,
:mod:`rppm_opt.planning.feedforward`) to the feedback torque before the motor law, and uses
the desired rate:

    tau = tau_ff + Kp e + Kv edot + Ki integral(e dt).

Under model feed-forward the rate error compares like with like: the desired rate passes
through the same first-order low-pass as the loop's measured rate (``rate_cutoff_hz``, the
loop's 50 Hz by default). Otherwise the filter's lag, about ``1 / (2 pi f_c)`` = 3.2 ms,
turns ``Kv (qdot_d - qdot)`` into a hidden acceleration feed-forward of
``Kv / (2 pi f_c)`` = 0.064 N m s^2/rad per joint, which the model's inertia torque would
then count twice (measured: joint errors twice as large with the feed-forward as without
it at 3x speed, before this filter). The integral is clamped (anti-windup) so
that Ki * |integral| <= ``integral_limit_nm``: in a redundant layout the joints' targets
are never exactly consistent (homing errors) and an unclamped integral would wind up the
actuators against each other.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from rppm_opt.models.drives import DCMotor

__all__ = ["FEEDFORWARDS", "Command", "ControlState", "Controller", "Desired"]

#: Feed-forward settings of the controllers: the rate in the motor law's back-EMF term
#: (desired or measured), or the desired rate plus the model's torque (``"model"``).
FEEDFORWARDS = ("desired", "measured", "model")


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

    def run_summary(self, log) -> dict:
        """Controller-specific figures of merit from the run's log (added to the summary)."""
        return {}
