"""DC motors through the gearhead: the electrical model and the thesis's motor law.

Armature circuit and torque (motor side): ``V = K_emf w_m + L dI/dt + R I``, ``tau_m = K_T I``.
Through a gearhead of ratio ``N`` and efficiency ``eta``: ``w_m = N qdot`` and the output
torque is ``tau = eta N K_T I``.

The thesis drops friction and inductance and commands ``V = K_emf qdot + (R_A/K_T) tau_cmd``.
rppm_opt reads it at the output shaft, through the gearhead (docs/reference.md section 7):

    V = N K_emf qdot + R_A / (N K_T) tau_cmd,

with ``qdot`` in rad/s and ``tau_cmd`` in N m at the joint. This reading gives voltages of the
thesis's size (a few volts) for the thesis gains.

Constants of the Micro-Mo 3557 at 12 V, derived from the motor table (docs/reference.md section 6)
as K = 12 V / no-load speed and R = 12 V / stall current, stall current = stall torque / K:
regular K = 0.0239 V s/rad, R = 2.49 ohm; Supra K = 0.0212 V s/rad, R = 1.38 ohm.
Inductance and rotor inertia are typical catalogue values of the 3557 class.

This module is the one statement of the drive constants: the gearhead ratio
(:data:`GEAR_RATIO`), the rotor inertia (:data:`ROTOR_INERTIA`), the gear efficiency
(:data:`GEAR_EFFICIENCY`), the motors' catalogue data (:meth:`DCMotor.regular`,
:meth:`DCMotor.supra`) and the motor law (:class:`MotorLaw`).
:class:`~rppm_opt.models.mass_params.MassParams`, the simulated plant and the CANopen
configuration take their defaults from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rppm_opt.errors import InvalidSettingError

__all__ = ["GEAR_EFFICIENCY", "GEAR_RATIO", "MOTORS", "ROTOR_INERTIA", "DCMotor", "MotorLaw"]

_OZ_IN = 0.00706155  # N m per oz-in
_RPM = 2.0 * np.pi / 60.0

#: The motor variants of the lab machine (Micro-Mo 3557), the keys of :data:`ROTOR_INERTIA`.
MOTORS = ("regular", "supra")

#: Planetary gearhead ratio of every drive (thesis Chapter 2: 134:1).
GEAR_RATIO = 134.0

#: Rotor inertia of the Micro-Mo 3557 variants at the motor shaft, kg m^2. The thesis's
#: scanned datasheet (Appendix A) gives only the order of magnitude, about 10 g cm^2; 12 g
#: cm^2 is the catalogue figure of the 3557 class, taken for both variants (assumption).
ROTOR_INERTIA = {"regular": 1.2e-6, "supra": 1.2e-6}

#: Fraction of the motor torque a drive's gearhead delivers at the output on the lab
#: machine: the simulator's former value, between the datasheet's motor efficiency
#: (75-78 %) and above typical planetary heads (60-70 %); to be calibrated.
#: :class:`~rppm_opt.models.mass_params.MassParams` and the simulated plant use it; a
#: :class:`DCMotor` built without a ``gear_efficiency`` is lossless (1.0), as the motor law
#: assumes.
GEAR_EFFICIENCY = 0.8


@dataclass(frozen=True)
class DCMotor:
    """A brushed DC motor with its gearhead.

    Attributes:
        name: label.
        k_emf: back-EMF constant, V s/rad (equal to the torque constant K_T in SI units).
        k_t: torque constant, N m/A.
        resistance: armature resistance R_A, ohm.
        inductance: armature inductance L, H (0 drops the electrical lag).
        rotor_inertia: rotor inertia, kg m^2 (motor side; :data:`ROTOR_INERTIA`).
        gear_ratio: gearhead ratio N (:data:`GEAR_RATIO`).
        gear_efficiency: fraction of motor torque delivered at the output (1.0, lossless,
            unless given; the lab machine's value is :data:`GEAR_EFFICIENCY`).
        rated_voltage: supply voltage, V.
    """

    name: str
    k_emf: float
    k_t: float
    resistance: float
    inductance: float = 0.0
    rotor_inertia: float = ROTOR_INERTIA["regular"]
    gear_ratio: float = GEAR_RATIO
    gear_efficiency: float = 1.0
    rated_voltage: float = 12.0

    @classmethod
    def from_table(
        cls, name: str, no_load_rpm: float, stall_oz_in: float, voltage: float = 12.0, **kw
    ) -> DCMotor:
        """Constants from the catalogue's no-load speed and stall torque at ``voltage``."""
        k = voltage / (no_load_rpm * _RPM)
        stall_current = stall_oz_in * _OZ_IN / k
        return cls(name, k, k, voltage / stall_current, rated_voltage=voltage, **kw)

    @classmethod
    def regular(cls, **kw) -> DCMotor:
        """Micro-Mo 3557 regular (14.5 W, 4800 rpm no-load, 16.3 oz-in stall)."""
        kw.setdefault("inductance", 0.5e-3)
        return cls.from_table("3557-regular", 4800.0, 16.3, **kw)

    @classmethod
    def supra(cls, **kw) -> DCMotor:
        """Micro-Mo 3557 Supra (26.1 W, 5400 rpm no-load, 26.2 oz-in stall)."""
        kw.setdefault("inductance", 0.3e-3)
        kw.setdefault("rotor_inertia", ROTOR_INERTIA["supra"])
        return cls.from_table("3557-supra", 5400.0, 26.2, **kw)

    @classmethod
    def named(cls, name: str, **kw) -> DCMotor:
        """``"regular"`` or ``"supra"``."""
        if name == "regular":
            return cls.regular(**kw)
        if name == "supra":
            return cls.supra(**kw)
        raise InvalidSettingError(f"unknown motor {name!r}: choose 'regular' or 'supra'")

    @property
    def no_load_speed(self) -> float:
        """Output-shaft speed at the rated voltage with no load, rad/s (V / (K_emf N))."""
        return self.rated_voltage / (self.k_emf * self.gear_ratio)

    @property
    def reflected_inertia(self) -> float:
        """Rotor inertia seen at the output shaft, N^2 J_m (kg m^2)."""
        return self.gear_ratio**2 * self.rotor_inertia

    @property
    def back_emf_damping(self) -> float:
        """Output-side damping of a motor on a stiff voltage source, eta N^2 K_T K_emf / R."""
        n = self.gear_ratio
        return self.gear_efficiency * n * n * self.k_t * self.k_emf / self.resistance

    def output_torque(self, current: np.ndarray) -> np.ndarray:
        """Joint torque from armature current, eta N K_T I."""
        return self.gear_efficiency * self.gear_ratio * self.k_t * np.asarray(current)

    def steady_current(self, volts: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Armature current with dI/dt = 0: (V - K_emf N qdot) / R."""
        return (np.asarray(volts) - self.k_emf * self.gear_ratio * np.asarray(qdot)) / (
            self.resistance
        )

    def step_current(
        self, current: np.ndarray, volts: np.ndarray, qdot: np.ndarray, dt: float
    ) -> np.ndarray:
        """Armature current after ``dt`` at constant V and speed (exact for the RL circuit)."""
        target = self.steady_current(volts, qdot)
        if self.inductance <= 0.0:
            return target
        decay = np.exp(-self.resistance * dt / self.inductance)
        return target + (np.asarray(current) - target) * decay


@dataclass(frozen=True)
class MotorLaw:
    """The thesis's motor law at the output shaft: V = N K_emf qdot + R_A/(N K_T) tau.

    It ignores friction, inductance and the gearhead's efficiency: the feedback terms of the
    controller absorb what it leaves out.
    """

    volts_per_rad_s: float
    volts_per_nm: float

    @classmethod
    def of(cls, motor: DCMotor) -> MotorLaw:
        n = motor.gear_ratio
        return cls(n * motor.k_emf, motor.resistance / (n * motor.k_t))

    def voltage(self, qdot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return self.volts_per_rad_s * np.asarray(qdot) + self.volts_per_nm * np.asarray(tau)

    def voltage_symbolic(self, qdot, tau):
        """:meth:`voltage` of CasADi symbols (the same expression, for a compiled cycle)."""
        return self.volts_per_rad_s * qdot + self.volts_per_nm * tau
