"""The thesis's joint-space PID through the motor law, step by step and in symbols.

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

:meth:`PIDController.compute` is the law step by step; :meth:`PIDController.symbolic_law`
is the same law in the fused cycle's symbols (the equivalence tests hold them equal).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.errors import InvalidInputError, InvalidSettingError
from rppm_opt.models.drives import DCMotor, MotorLaw
from rppm_opt.runtime.control.base import (
    FEEDFORWARDS,
    Command,
    Controller,
    ControlState,
    CycleLayout,
    CycleSymbols,
    Desired,
    FusedIO,
    SymbolicLaw,
)

__all__ = ["PIDController", "PIDGains"]


@dataclass(frozen=True)
class PIDGains:
    """PID gains at the output shaft (N m/rad, N m s/rad, N m/(rad s)); thesis defaults.

    ``integral_limit_nm``: the anti-windup clamp, ``Ki |integral| <= integral_limit_nm``
    per joint, N m. The thesis states no clamp: 1.0 N m is an assumption of this project,
    not a thesis value; the PID runs' sensitivity to it is measured by
    :func:`rppm_opt.studies.lab.calibrate.clamp_sweep` (docs/guide/simulated-machine.md).
    """

    kp: float = 100.0
    kv: float = 20.0
    ki: float = 10.0
    integral_limit_nm: float = 1.0


class PIDController(Controller):
    """The thesis's joint-space PID through the motor law (see the module docstring).

    Args:
        gains: PID gains.
        feedforward: ``"desired"`` (qdot_d in the back-EMF term), ``"measured"``, or
            ``"model"`` (qdot_d and the model's torque ``Desired.tau_ff``).
        rate_cutoff_hz: cut-off of the loop's low-pass on the measured joint rates, which
            the desired rate goes through under model feed-forward.
    """

    name = "pid"

    def __init__(
        self,
        gains: PIDGains | None = None,
        feedforward: str = "desired",
        rate_cutoff_hz: float = 50.0,
    ) -> None:
        if feedforward not in FEEDFORWARDS:
            raise InvalidSettingError(
                f"feedforward must be one of {FEEDFORWARDS}, not {feedforward!r}"
            )
        self.gains = gains or PIDGains()
        self.feedforward = feedforward
        self.rate_cutoff_hz = float(rate_cutoff_hz)
        self.law: MotorLaw | None = None
        self.period = 1e-3
        self.integral = np.zeros(0)

    def configure(self, robot, period: float, motor: DCMotor) -> None:
        self.law = MotorLaw.of(motor)
        self.period = period
        n = len(robot.actuated)
        self.integral = np.zeros(n)
        self._tau = np.zeros(n)
        self._volts = np.zeros(n)
        self._ilim = self.gains.integral_limit_nm / self.gains.ki if self.gains.ki else np.inf
        self._alpha = 1.0 - np.exp(-2 * np.pi * self.rate_cutoff_hz * period)
        self._rate_d = np.zeros(n)

    def reset(self, state: ControlState) -> None:
        self.integral[:] = 0.0
        self._rate_d[:] = 0.0

    def position_torque(self, state: ControlState, desired: Desired) -> np.ndarray:
        """``Kp e + Kv edot + Ki integral(e)``; advances the integral (call once a cycle)."""
        g = self.gains
        e = desired.q - state.q
        if g.ki:
            self.integral += e * self.period
            np.clip(self.integral, -self._ilim, self._ilim, out=self.integral)
        rate_d = desired.qdot
        if self.feedforward == "model":  # filtered like the measured rate (module docstring)
            self._rate_d += self._alpha * (desired.qdot - self._rate_d)
            rate_d = self._rate_d
        return g.kp * e + g.kv * (rate_d - state.qdot) + g.ki * self.integral

    def command(self, state: ControlState, desired: Desired, tau: np.ndarray) -> Command:
        """The motor law's voltages for joint torques ``tau`` (feed-forward per setting).

        With ``feedforward="model"`` the model's torque ``desired.tau_ff`` is added first.
        """
        if self.feedforward == "model":
            if desired.tau_ff is None:
                raise InvalidInputError(
                    "feedforward='model' needs Desired.tau_ff from the trajectory: use "
                    "simulate(..., feedforward='model') or a ModelFeedforward trajectory"
                )
            tau = tau + desired.tau_ff
        rate = state.qdot if self.feedforward == "measured" else desired.qdot
        return Command(tau, self.law.voltage(rate, tau))

    def compute(self, state: ControlState, desired: Desired) -> Command:
        return self.command(state, desired, self.position_torque(state, desired))

    # -- the law in the fused cycle ---------------------------------------------------------
    def cycle_layout(self, robot) -> CycleLayout:
        n = len(robot.actuated)
        return CycleLayout(state=(("rate_d", n), ("integral", n)))

    def rate_symbols(self, c: CycleSymbols) -> tuple:
        """``(edot, rate, rate_d_new)`` of :meth:`position_torque` and :meth:`command` in
        symbols: the rate error, the rate in the motor law and the filtered desired rate
        (carried as the state ``rate_d``)."""
        model = self.feedforward == "model"
        rate_d = c.state["rate_d"]
        rate_d_new = rate_d + self._alpha * (c.qdotd - rate_d) if model else c.qdotd
        rate = c.qdot if self.feedforward == "measured" else c.qdotd
        return rate_d_new - c.qdot, rate, rate_d_new if model else rate_d

    def symbolic_law(self, c: CycleSymbols) -> SymbolicLaw:
        """:meth:`compute` in the cycle's symbols: ``Kp e + Kv edot + Ki I + tau_ff``, the
        integral advanced by ``e dt`` and clamped, then the motor law."""
        g = self.gains
        edot, rate, rate_d = self.rate_symbols(c)
        integral = c.state["integral"]
        if g.ki:
            bound = float(self._ilim)
            integral = ca.fmin(ca.fmax(integral + c.e * self.period, -bound), bound)
        tau = g.kp * c.e + g.kv * edot + g.ki * integral + c.tau_ff
        return SymbolicLaw(
            outputs={"tau": tau, "volts": self.law.voltage_symbolic(rate, tau)},
            state={"rate_d": rate_d, "integral": integral},
        )

    def fused_key(self) -> tuple:
        return (
            type(self).__qualname__, self.name, self.feedforward, repr(self.law),
            float(self._alpha), repr(self.gains), self.period, float(self._ilim),
        )  # fmt: skip

    def fused_start(self, io: FusedIO) -> None:
        io.state.rate_d[:] = self._rate_d
        io.state.integral[:] = self.integral

    def fused_end(self, io: FusedIO) -> None:
        self._rate_d[:] = io.state.rate_d
        self.integral[:] = io.state.integral
