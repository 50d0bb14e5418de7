"""The control loop: one fixed period, read -> FDS -> IDS -> controller -> write -> log.

Each cycle (thesis Chapter 3, generalised to every mechanism and layout):

1. ``machine.read()``: latch encoders, sample load cells and safety inputs; check them;
2. FDS: the forward solution nearest the previous pose, the thesis's choice
   (Gauss-Newton tracking, falling back to ``robot.fk_nearest``;
   :mod:`rppm_opt.models.tracking`); IDS at that pose gives every joint (passive and
   wrists too), checked against the travel limits; the cells' platform-frame forces are
   rotated to global axes;
3. the desired pose from the trajectory, desired joints by IDS (kept continuous with the
   sensed angles across +-pi), desired rates by finite difference;
4. ``controller.compute(state, desired)``: torques and voltages;
5. ``machine.write(volts)`` (saturated at the amplifiers' range), then the log row.

The cycle's compute time (steps 1-5) is measured with ``time.perf_counter`` every cycle.
Hardware (``machine.realtime``) is paced against the wall clock; a simulator is
free-running: after each cycle ``machine.advance(period)`` integrates the plant for one
period. Nothing is built inside the cycle: the robot's CasADi functions and the controller's
solvers exist before the first cycle.

Every way out of :meth:`ControlLoop.run` goes through a stop: normal end
(``machine.deactivate()``), a safety trip, an exception or Ctrl-C (``machine.stop()``, which
cannot raise); the log is then summarised and, with ``out_dir``, written.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rppm_opt.errors import RPPMError, SafetyTripError
from rppm_opt.models import Pose
from rppm_opt.models.geometry import wrap_angle
from rppm_opt.models.limits import JointLimits
from rppm_opt.models.tracking import TrackingFDS
from rppm_opt.runtime.control import Controller, ControlState, Desired
from rppm_opt.runtime.log import RunLog, summarize
from rppm_opt.runtime.motor import DCMotor
from rppm_opt.runtime.safety import SafetyMonitor
from rppm_opt.runtime.trajectory import Trajectory

__all__ = ["ControlLoop", "PacedClock", "Run"]


class PacedClock:
    """Wall-clock pacing for hardware: sleeps to the next tick, counts missed ticks."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.next_tick = time.perf_counter() + period
        self.missed = 0
        self.slack_s = 0.0

    def wait(self) -> None:
        now = time.perf_counter()
        self.slack_s = self.next_tick - now
        if self.slack_s > 0:
            time.sleep(self.slack_s)
            self.next_tick += self.period
        else:
            skipped = int(-self.slack_s // self.period) + 1
            self.missed += skipped
            self.next_tick += self.period * (skipped + 1)


@dataclass
class Run:
    """What a run leaves behind: its summary, its log and the files written."""

    summary: dict
    log_table: RunLog
    paths: dict[str, Path] = field(default_factory=dict)
    error: BaseException | None = None
    machine: object = None

    @property
    def log(self):
        """The log as a pandas DataFrame."""
        return self.log_table.frame()

    @property
    def stop_reason(self) -> str:
        return self.summary["stop_reason"]


class ControlLoop:
    """Runs a controller on a machine along a trajectory.

    Args:
        robot: the :class:`rppm_opt.RPPM` (mechanism, layout, kinematics).
        machine: a :class:`rppm_opt.runtime.hardware.Machine` (simulated or real).
        controller: a :class:`rppm_opt.runtime.control.Controller`.
        trajectory: the desired motion; ``trajectory.starting_at(pose)`` rebases it on the
            pose measured at activation.
        duration: run length, s (default: the trajectory's).
        period: control period, s.
        motor: motor constants the controller's motor law uses.
        limits: joint travel checked every cycle (default: the lab machine's).
        overrun_burst: consecutive overruns that trip the loop (None: never).
        velocity_cutoff_hz: first-order low-pass on the finite-difference joint rates.
        start_guess: pose near which the first FDS solution is picked.
        out_dir: where to write the log and summary at the stop (None: keep in memory).
        timer: clock for the compute-time measurement.
    """

    def __init__(
        self,
        robot,
        machine,
        controller: Controller,
        trajectory: Trajectory,
        *,
        duration: float | None = None,
        period: float = 1e-3,
        motor: DCMotor | None = None,
        limits: JointLimits | None = None,
        overrun_burst: int | None = 20,
        velocity_cutoff_hz: float = 50.0,
        start_guess=None,
        out_dir: Path | str | None = None,
        timer: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.robot = robot
        self.machine = machine
        self.controller = controller
        self.trajectory = trajectory
        self.duration = trajectory.duration if duration is None else duration
        if not np.isfinite(self.duration):
            raise ValueError("give a duration for a trajectory without an end")
        self.period = period
        self.motor = motor or DCMotor.regular()
        self.limits = limits or JointLimits.for_robot(robot)
        self.safety = SafetyMonitor(
            self.limits, period, overrun_burst, machine.calibrations.load_cells
        )
        self.alpha = 1.0 - np.exp(-2 * np.pi * velocity_cutoff_hz * period)
        self.start_guess = start_guess
        self.out_dir = out_dir
        self.timer = timer
        self.cycles = round(self.duration / period) + 1
        self.log = RunLog(robot, self.cycles, tuple(controller.log_fields))
        self.planar = robot.mechanism != "5bar"
        self.fds = TrackingFDS(robot)
        self.joint_names = tuple(robot.joints)
        self.actuated_index = np.array([self.joint_names.index(j) for j in robot.actuated])

    # -- helpers -----------------------------------------------------------------------
    def _fds(self, q: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        try:
            return self.fds.solve(q, near)
        except RPPMError as exc:
            raise SafetyTripError("fds_failure", str(exc)) from exc

    def _desired_joints(self, pose) -> np.ndarray:
        try:
            return self.robot.ik_array(pose)[self.actuated_index]
        except RPPMError as exc:
            raise SafetyTripError(
                "unreachable_reference", f"desired pose {pose} has no inverse solution: {exc}"
            ) from exc

    def _wrist_forces_global(self, cell_forces: np.ndarray, phi: float) -> np.ndarray:
        if not self.planar:
            return cell_forces
        c, s = np.cos(phi), np.sin(phi)
        return cell_forces @ np.array([[c, s], [-s, c]])  # rows: R(phi) f

    # -- the run -----------------------------------------------------------------------
    def run(self, progress: Callable[[int, int], None] | None = None) -> Run:
        """Activate, run every cycle, stop; returns the :class:`Run` whatever happened."""
        m, log, period = self.machine, self.log, self.period
        reason, detail, error = "completed", "", None
        gc_enabled = gc.isenabled()
        gc.collect()
        gc.disable()  # no collector pauses inside the cycles; reference counting frees all
        try:
            m.configure()
            m.activate()
            self._prepare()
            clock = PacedClock(period) if m.realtime else None
            for k in range(self.cycles):
                self._cycle(k)
                if progress is not None and k % 250 == 0:
                    progress(k, self.cycles)
                if k + 1 < self.cycles:
                    m.advance(period)
                    if clock is not None:
                        clock.wait()
            m.deactivate()
        except SafetyTripError as exc:
            m.stop()
            reason, detail = exc.reason, exc.detail
        except KeyboardInterrupt:
            m.stop()
            reason, detail = "interrupted", "Ctrl-C"
        except Exception as exc:  # the stop path is taken on every exception
            m.stop()
            reason, detail, error = "exception", f"{type(exc).__name__}: {exc}", exc
        if gc_enabled:
            gc.enable()
        if m.amplifiers_enabled:  # belt and braces: never leave the amplifiers on
            m.stop()
        if progress is not None:
            progress(log.rows, self.cycles)
        summary = summarize(
            log,
            stop_reason=reason,
            stop_detail=detail,
            overruns=self.safety.overruns,
            period_s=period,
            controller=self.controller.name,
            mechanism=self.robot.mechanism,
            actuated=list(self.robot.actuated),
            amplifiers_enabled_at_end=m.amplifiers_enabled,
            stop_path_errors=list(getattr(m, "stop_errors", [])),
        )
        try:  # the controller's own figures (the hybrid's distribution timings, ...)
            summary.update(self.controller.run_summary(log))
        except Exception as exc:  # a summary must never cost the log
            summary["controller_summary_error"] = repr(exc)
        run = Run(summary, log, error=error, machine=m)
        if self.out_dir is not None:
            run.paths = log.write(self.out_dir, summary)
        return run

    def _prepare(self) -> None:
        """First read at activation: initial FDS pose, trajectory rebased, filters primed."""
        r = self.machine.read()
        self.safety.check_reading(r)
        near = self.start_guess if self.start_guess is not None else self.trajectory.pose(0.0)
        sensed = dict(zip(self.robot.actuated, r.q.tolist(), strict=True))
        try:  # the first pose: every solution, the one nearest the start guess
            pose = self.robot.fk_nearest(sensed, near, tol=self.fds.fallback_tol)
        except RPPMError as exc:
            raise SafetyTripError("fds_failure", f"no pose at activation: {exc}") from exc
        self.trajectory = self.trajectory.starting_at(pose)
        self.t0 = r.t
        self.last_pose = np.array([pose.x, pose.y, pose.phi])
        self.q_prev = r.q.copy()
        self.qdot = np.zeros_like(r.q)
        qd = self._desired_joints(self.trajectory.pose(0.0))
        self.qd_prev = r.q + wrap_angle(qd - r.q)
        joints = self.robot.ik(pose)
        f = self._wrist_forces_global(r.cell_forces, pose.phi if self.planar else 0.0)
        state = ControlState(0.0, r.q.copy(), self.qdot.copy(), pose, f, joints)
        self.controller.configure(self.robot, self.period, self.motor)
        self.controller.reset(state)

    def _cycle(self, k: int) -> None:
        t_start = self.timer()
        m, log, g = self.machine, self.log, self.log.groups
        row = log.data[k]
        log.rows = k + 1
        r = m.read()
        t = r.t - self.t0
        row[0] = t
        row[g["q"]] = r.q
        row[g["cell"]] = r.cell_forces.ravel()
        if r.truth is not None:
            tp = r.truth["pose"]
            row[8 : 8 + tp.size] = tp
            if tp.size == 2:
                row[10] = 0.0
            row[g["q_true"]] = r.truth["q"]
            row[g["f_true"]] = r.truth["wrist_forces"].ravel()
        self.safety.check_reading(r)

        p, joint_values = self._fds(r.q, self.last_pose)
        self.last_pose = p
        phi = p[2] if self.planar else 0.0
        row[2:5] = (p[0], p[1], phi)
        pose = Pose(p[0], p[1], phi)
        joints = dict(zip(self.joint_names, joint_values.tolist(), strict=True))
        self.safety.check_joints(joints)
        self.qdot += self.alpha * ((r.q - self.q_prev) / self.period - self.qdot)
        self.q_prev[:] = r.q
        f = self._wrist_forces_global(r.cell_forces, phi)
        row[g["f"]] = f.ravel()
        row[g["qdot"]] = self.qdot

        pose_d = self.trajectory.pose(t)
        row[5:8] = (pose_d.x, pose_d.y, pose_d.phi if self.planar else 0.0)
        qd = self._desired_joints(pose_d)
        qd = self.qd_prev + wrap_angle(qd - self.qd_prev)
        qdotd = (qd - self.qd_prev) / self.period if k > 0 else np.zeros_like(qd)
        self.qd_prev = qd
        row[g["qd"]] = qd
        row[g["qdotd"]] = qdotd

        state = ControlState(t, r.q, self.qdot, pose, f, joints)
        desired = Desired(t, pose_d, qd, qdotd)
        ff = self.trajectory.feedforward(t)  # a table lookup (computed at activation)
        if ff is not None:
            desired.tau_ff, desired.wrench_ff = ff
        cmd = self.controller.compute(state, desired)
        if not np.all(np.isfinite(cmd.volts)):
            raise SafetyTripError("nonfinite_command", f"controller voltages {cmd.volts}")
        sent = m.write(cmd.volts)
        row[g["tau"]] = cmd.torques
        row[g["v"]] = sent
        if cmd.extras.size:
            row[g["extras"]] = cmd.extras
        compute = self.timer() - t_start
        row[1] = compute * 1e6
        self.safety.check_timing(compute, k)
