"""TODO docstring (split from runtime/control/base.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rppm_opt.models.drives import DCMotor, MotorLaw
from rppm_opt.runtime.control.base import FEEDFORWARDS, Command, Controller, ControlState, Desired

__all__ = ["PIDController", "PIDGains"]


@dataclass(frozen=True)
class PIDGains:
    """PID gains at the output shaft (N m/rad, N m s/rad, N m/(rad s)); thesis defaults."""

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
            raise ValueError(f"feedforward must be one of {FEEDFORWARDS}, not {feedforward!r}")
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
                raise ValueError(
                    "feedforward='model' needs Desired.tau_ff from the trajectory: use "
                    "simulate(..., feedforward='model') or a ModelFeedforward trajectory"
                )
            tau = tau + desired.tau_ff
        rate = state.qdot if self.feedforward == "measured" else desired.qdot
        return Command(tau, self.law.voltage(rate, tau))

    def compute(self, state: ControlState, desired: Desired) -> Command:
        return self.command(state, desired, self.position_torque(state, desired))
