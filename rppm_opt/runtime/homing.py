"""Homing: finding each incremental encoder's zero after power-up (thesis Chapter 3).

The encoders count from an arbitrary value at power-up. Each joint has an IR home sensor
that a cutter plate triggers at a documented angle; the sensor is mounted to within
+-1.25e-2 rad of it (docs/reference.md section 6), which is the homing error left in the
calibration.

- Non-redundant layouts (as many actuators as DOF): each actuator in turn sweeps alone to
  its sensor while the others hold their place; the sensor's window is crossed slowly, the
  encoder count at its centre (mean of the rising and the falling edge) is the count at the
  documented home angle. The joint then returns to that centre and holds.
- Redundant layouts: the over-constrained chain cannot move one actuator alone, so the user
  gives approximate joint values; a minimal set (a non-redundant sub-layout) is homed as
  above with the other actuators limp (no voltage); then FDS of the minimal set gives the
  pose (the solution whose IDS is nearest the user's values for the other joints) and IDS
  gives the other actuators' angles, hence their offsets. Their error is the minimal set's
  homing errors carried through the kinematics, not a sensor's.

The sweeps run on the :class:`~rppm_opt.runtime.machines.base.Machine` interface (read, write,
advance), joint-space PD through the motor law (the PID controller with ``Ki = 0``).
:func:`power_up_machine` sets the simulator up as the lab machine is found at power-up:
un-homed encoders, sensors at their documented angles minus the simulator's homing error
(so a correct homing reproduces the simulator's own pre-homed calibration).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from rppm_opt.errors import InvalidInputError, RPPMError, SafetyTripError, ShapeError
from rppm_opt.models import RPPM, Pose
from rppm_opt.models.drives import DCMotor
from rppm_opt.runtime.control.base import ControlState, Desired
from rppm_opt.runtime.control.pid import PIDController, PIDGains
from rppm_opt.runtime.machines.scaling import EncoderCalibration

__all__ = ["HomingResult", "home", "minimal_set", "power_up_machine"]


@dataclass
class HomingResult:
    """What homing found.

    Attributes:
        calibration: the encoder calibration after homing (installed on the machine).
        homed: joints homed on their sensors, in homing order.
        solved: joints whose offsets came from FDS of the homed set and IDS.
        pose: the pose at the end of homing (FDS), None when every joint was homed.
        home_counts: encoder count at each homed joint's home angle.
        duration_s: machine time the homing took.
        sweeps: per homed joint, the sensor's rising and falling edge (raw angles, rad).
    """

    calibration: EncoderCalibration
    homed: tuple[str, ...]
    solved: tuple[str, ...]
    pose: Pose | None
    home_counts: dict[str, int]
    duration_s: float
    sweeps: dict[str, tuple[float, float]] = field(default_factory=dict)


def power_up_machine(robot, power_up_pose, home_pose=None, seed: int = 0, **kw):
    """A :class:`SimulatedMachine` as found at power-up: resting at ``power_up_pose``.

    The encoders are un-homed (zero offset: readings are raw counts times the resolution);
    the home sensors trigger at the documented home angles (IDS of ``home_pose``, the
    mechanism's start pose by default) minus ``machine.homing_error``.

    Returns:
        ``(machine, nominal)``: the machine and the documented home angles (actuated order).
    """
    from rppm_opt.planning.trajectory import start_pose
    from rppm_opt.runtime.machines.sim.machine import SimulatedMachine

    home_pose = home_pose if home_pose is not None else start_pose(robot)
    machine = SimulatedMachine(robot, power_up_pose, seed=seed, **kw)
    q_home = robot.ik(home_pose)
    nominal = np.array([q_home[j] for j in robot.actuated])
    machine.home_angles = nominal - machine.homing_error
    enc = machine.calibrations.encoders
    machine.calibrations.encoders = EncoderCalibration.zero(len(robot.actuated), enc.counts_per_rev)
    return machine, nominal


def minimal_set(robot, approx: dict[str, float], min_inverse_condition: float = 0.05):
    """A non-redundant subset of the actuated joints to home, and its sub-robot.

    The first subset (in ``robot.actuated`` order) that forms a valid layout with a
    forward solution for the approximate values and a well-conditioned wrench matrix there.
    """
    for subset in combinations(robot.actuated, robot.dof):
        try:
            sub = RPPM(robot.mechanism, subset, robot.modes, robot.geometry, robot.branches)
            for pose in sub.fk({j: approx[j] for j in subset}, tol=5e-3):
                if sub.conditioning(pose).inverse_condition >= min_inverse_condition:
                    return subset, sub
        except RPPMError:
            continue
    raise SafetyTripError("homing_failure", f"no minimal joint set of {robot.actuated} works")


class _Servo:
    """Joint-space PD hold/move on the raw (un-homed) angles; some joints may be limp."""

    def __init__(self, robot, machine, period: float, motor: DCMotor, gains: PIDGains) -> None:
        self.machine, self.period = machine, period
        self.pd = PIDController(gains)
        self.pd.configure(robot, period, motor)
        n = len(robot.actuated)
        self.limp = np.zeros(n, dtype=bool)
        self.qdot = np.zeros(n)
        self.alpha = 1.0 - np.exp(-2 * np.pi * 50.0 * period)
        r = machine.read()
        self._check(r)
        self.q = r.q.copy()
        self.home = r.home.copy()
        self.target = self.q.copy()
        self.target_rate = np.zeros(n)

    def _check(self, r) -> None:
        fault = r.safety.first_fault()
        if fault is not None:
            raise SafetyTripError(fault, f"{fault} asserted during homing at t = {r.t:.4f} s")
        if not np.all(np.isfinite(r.q)):
            raise SafetyTripError("nonfinite_reading", "joint reading not finite during homing")

    def step(self) -> None:
        """One period: command toward ``target``, let the machine advance, read."""
        state = ControlState(0.0, self.q, self.qdot, None, None, {})
        desired = Desired(0.0, None, self.target, self.target_rate)
        volts = self.pd.compute(state, desired).volts
        volts[self.limp] = 0.0
        self.machine.write(volts)
        self.machine.advance(self.period)
        r = self.machine.read()
        self._check(r)
        self.qdot += self.alpha * ((r.q - self.q) / self.period - self.qdot)
        self.q[:] = r.q
        self.home[:] = r.home

    def settle(self, seconds: float) -> None:
        self.target_rate[:] = 0.0
        for _ in range(round(seconds / self.period)):
            self.step()

    def sweep(self, k: int, name: str, direction: float, travel: float, speed: float):
        """Move joint ``k`` up to ``travel`` rad; raw angles at the sensor's two edges."""
        rising = falling = None
        was_on = bool(self.home[k])
        self.target_rate[:] = 0.0
        self.target_rate[k] = direction * speed
        steps = round(travel / (speed * self.period))
        for _ in range(steps):
            self.target[k] += direction * speed * self.period
            self.step()
            on = bool(self.home[k])
            if on and not was_on and rising is None:
                rising = self.q[k]
            if was_on and not on and rising is not None:
                falling = self.q[k]
                break
            was_on = on
        self.target_rate[k] = 0.0
        if rising is None or falling is None:
            return None
        return rising, falling


def home(
    robot,
    machine,
    nominal: np.ndarray,
    approx: dict[str, float] | None = None,
    *,
    period: float = 1e-3,
    motor: DCMotor | None = None,
    speed: float = 0.2,
    search: float = 0.15,
    gains: PIDGains | None = None,
) -> HomingResult:
    """Home ``machine`` (lifecycle: configure, activate, ..., deactivate; stop on any error).

    Args:
        robot: the :class:`rppm_opt.RPPM` (layout of the machine).
        machine: the machine, encoders un-homed.
        nominal: documented home angle of every actuated joint (``robot.actuated`` order).
        approx: approximate joint values of the actuated joints at power-up (required for
            a redundant layout; for a non-redundant one they give each sweep's direction,
            otherwise each joint searches +``search`` then the other way).
        period: servo period, s.
        motor: motor constants of the motor law (the simulator's by default).
        speed: sweep speed, rad/s (its travel per period bounds the edge detection error).
        search: sweep range beyond the expected home, rad.
        gains: servo PD gains (Ki is ignored).

    Returns:
        The :class:`HomingResult`; its calibration is installed on ``machine``.

    Raises:
        SafetyTripError: ``home_sensor_not_found``, ``homing_failure`` or a safety input;
            the machine is stopped first.
    """
    n = len(robot.actuated)
    nominal = np.asarray(nominal, dtype=float)
    if nominal.shape != (n,):
        raise ShapeError(
            f"nominal home angles need shape ({n},) for {tuple(robot.actuated)}, got shape "
            f"{nominal.shape}: {nominal.tolist()!r}"
        )
    if robot.dor > 0 and approx is None:
        raise InvalidInputError(
            f"a redundant layout {tuple(robot.actuated)} is homed from approximate joint "
            f"values (approx), got approx={approx!r}"
        )
    if motor is None:
        plant = getattr(machine, "plant", None)
        motor = plant.params.motor if plant is not None else DCMotor.regular()
    g = gains or PIDGains(kp=20.0, kv=2.0, ki=0.0)
    try:
        machine.configure()
        machine.activate()
        t0 = machine.time()
        servo = _Servo(robot, machine, period, motor, PIDGains(g.kp, g.kv, 0.0))
        raw0 = servo.q.copy()
        shift = None if approx is None else np.array([approx[j] for j in robot.actuated]) - raw0
        if robot.dor > 0:
            homed, sub = minimal_set(robot, approx)
        else:
            homed, sub = tuple(robot.actuated), None
        idx = [robot.actuated.index(j) for j in homed]
        servo.limp[:] = True
        servo.limp[idx] = False
        servo.target[:] = servo.q
        centre_raw: dict[str, float] = {}
        sweeps: dict[str, tuple[float, float]] = {}
        for k, name in zip(idx, homed, strict=True):
            if shift is not None:
                to_go = nominal[k] - (servo.q[k] + shift[k])
                direction = float(np.sign(to_go)) or 1.0
                # the approximate values may point the wrong way: then sweep back past it
                plan = [(direction, abs(to_go) + search), (-direction, 2 * (abs(to_go) + search))]
            else:
                plan = [(1.0, search), (-1.0, 2.0 * search)]
            edges = None
            for direction, travel in plan:
                edges = servo.sweep(k, name, direction, travel, speed)
                if edges is not None:
                    break
            if edges is None:
                raise SafetyTripError(
                    "home_sensor_not_found", f"{name}: no home sensor within the sweep {plan}"
                )
            sweeps[name] = edges
            centre_raw[name] = 0.5 * (edges[0] + edges[1])
            servo.target[k] = centre_raw[name]  # back to the home angle, and hold
            servo.settle(0.3)
        servo.settle(0.2)

        enc = machine.calibrations.encoders
        res = enc.resolution
        raw_now = servo.q.copy()
        angle_now = np.full(n, np.nan)
        for k, name in zip(idx, homed, strict=True):
            angle_now[k] = nominal[k] + (raw_now[k] - centre_raw[name])
        pose, solved = None, ()
        if sub is not None:
            sensed = {j: float(angle_now[robot.actuated.index(j)]) for j in homed}
            solved = tuple(j for j in robot.actuated if j not in homed)
            poses = sub.fk(sensed, tol=5e-3)
            if not poses:
                raise SafetyTripError("homing_failure", f"no FDS solution for {sensed}")

            def miss(p):
                q = robot.ik(p)
                return sum(abs(q[j] - approx[j]) for j in solved)

            pose = min(poses, key=miss)
            q = robot.ik(pose)
            for j in solved:
                angle_now[robot.actuated.index(j)] = q[j]
        counts_now = enc.to_counts(raw_now)
        calibration = EncoderCalibration(
            counts_now - np.rint(enc.sign * angle_now / res).astype(np.int64),
            enc.counts_per_rev,
            enc.sign,
        )
        home_counts = {
            name: int(counts_now[k] - np.rint((raw_now[k] - centre_raw[name]) / res))
            for k, name in zip(idx, homed, strict=True)
        }
        machine.calibrations.encoders = calibration
        duration = machine.time() - t0
        machine.deactivate()
    except BaseException:
        machine.stop()
        raise
    return HomingResult(calibration, homed, solved, pose, home_counts, duration, sweeps)
