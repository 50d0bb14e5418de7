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

Steps 2-4 run by default as one fused CasADi function built before the first cycle
(:mod:`rppm_opt.runtime.cycle.fused`; ``fused=False`` runs them step by step in Python, the
reference the fused cycle is tested against). Every cycle logs its times with
``time.perf_counter``: the whole cycle, the machine's read and write, and the compute
(everything else), which is the controller's own cost.
Hardware (``machine.realtime``) is paced against the wall clock (:class:`PacedClock`:
a sleep to just before each 1 ms tick, then a spin on the clock; missed ticks and the
lateness of each wake-up go into the summary); a simulator is free-running: after each
cycle ``machine.advance(period)`` integrates the plant for one period. Nothing is built
inside the cycle: the robot's CasADi functions and the controller's solvers exist before
the first cycle.

Every way out of :meth:`ControlLoop.run` goes through a stop: normal end
(``machine.deactivate()``), a safety trip, an exception, Ctrl-C or a termination signal
(SIGTERM, SIGHUP: ``machine.stop()``, which cannot raise); the log is then summarised and,
with ``out_dir``, written. With ``out_dir`` the directory is checked before the machine is
touched, and the log is streamed there in blocks during the run
(:class:`rppm_opt.runtime.log.LogStream`), so even a process killed outright leaves its
cycles up to the last block on disk. Once the cycles end, further signals are held off
until the log is written.
"""

from __future__ import annotations

import contextlib
import gc
import math
import numbers
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rppm_opt.errors import InvalidSettingError, RPPMError, SafetyTripError
from rppm_opt.models import Pose
from rppm_opt.models.drives import DCMotor
from rppm_opt.models.geometry import wrap_angle
from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.models.tracking import TrackingFDS
from rppm_opt.planning.trajectory import Trajectory
from rppm_opt.runtime.clock import PacedClock
from rppm_opt.runtime.control.base import Controller, ControlState, Desired
from rppm_opt.runtime.cycle import FusedCycle, supports_fused
from rppm_opt.runtime.cycle.fused import BACKENDS as CYCLE_BACKENDS
from rppm_opt.runtime.log import LogStream, RunLog, check_log_dir, percentiles, summarize
from rppm_opt.runtime.safety import SafetyMonitor

__all__ = ["ControlLoop", "Run", "StopSignal"]


class StopSignal(BaseException):
    """A termination signal (SIGTERM, SIGHUP) received while the cycles run.

    A ``BaseException`` like ``KeyboardInterrupt``, so that no ``except Exception`` in a
    controller or driver swallows it on its way to the loop's stop path.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


class _SignalGuard:
    """Turns SIGTERM/SIGHUP (and Ctrl-C) into exceptions while armed; holds them off after.

    Installed only in the main thread (Python delivers signals there). While ``armed`` a
    signal raises in the cycle that is running; once the cycles have ended (the stop path,
    summarising, writing the log) a signal is only remembered, so nothing interrupts the
    writing of the log. The previous handlers come back on exit.
    """

    SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))

    def __init__(self) -> None:
        self.armed = True
        self.held: list[int] = []

    def _handler(self, signum, frame) -> None:
        if not self.armed:
            self.held.append(signum)
            return
        self.armed = False
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise StopSignal(signum)

    @contextlib.contextmanager
    def installed(self) -> Iterator[_SignalGuard]:
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {}
        for sig in self.SIGNALS:
            previous[sig] = signal.signal(sig, self._handler)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._handler)
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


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
        machine: a :class:`rppm_opt.runtime.machines.base.Machine` (simulated or real).
        controller: a :class:`rppm_opt.runtime.control.base.Controller`.
        trajectory: the desired motion; ``trajectory.starting_at(pose)`` rebases it on the
            pose measured at activation.
        duration: run length, s (default: the trajectory's).
        period: control period, s.
        motor: motor constants the controller's motor law uses.
        limits: joint travel checked every cycle (default: the lab machine's).
        overrun_burst: consecutive overruns that trip the loop (None: never).
        velocity_cutoff_hz: first-order low-pass on the finite-difference joint rates.
        start_guess: pose near which the first FDS solution is picked.
        out_dir: where to stream the log during the run and write it with the summary at
            the stop (None: keep in memory). Checked here: an unwritable directory raises
            :class:`rppm_opt.errors.LogDirectoryError` before the machine is touched.
        timer: clock for the compute-time measurement.
        fused: run the cycle's mathematics as one fused CasADi function
            (:mod:`rppm_opt.runtime.cycle.fused`); None (default): where the controller allows
            it (the library's PID and hybrid controllers); False: the step-by-step cycle.
        cycle_backend: how the fused function is evaluated: ``"casadi"`` (in-process),
            ``"c"`` (generated C, compiled and cached; in-process without a C compiler)
            or ``"auto"`` (C where possible).
        max_joint_rate: fastest plausible joint reading change, rad/s (default twice the
            motor's no-load output speed); a faster one trips ``implausible_reading``.
        max_disagreement: redundant sensing: largest residual of a sensed joint at the FDS
            pose, rad, before ``sensor_disagreement`` trips (None: no check).
        max_disagreement_rate: redundant sensing: fastest change of that residual, rad/s
            (None: no check). See :mod:`rppm_opt.runtime.safety`.
        max_following_error: largest |q_d - q| of an actuated joint, rad, before
            ``following_error`` trips (None: no check).
        stream_every: cycles per block streamed to ``out_dir`` during the run.
        paced_spin_s: hardware pacing: the sleep to the next tick ends this long before it
            and the loop spins on the clock for the rest (:class:`PacedClock`).
        annotate: ``callback(loop) -> dict`` of the caller's own entries for the run's
            summary (the seed, the machine, ...), merged in before the summary is written,
            so ``summary.json`` has them too.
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
        fused: bool | None = None,
        cycle_backend: str = "casadi",
        max_joint_rate: float | None = None,
        max_disagreement: float | None = 0.06,
        max_disagreement_rate: float | None = 5.0,
        max_following_error: float | None = 0.3,
        stream_every: int = 250,
        paced_spin_s: float = 2e-4,
        annotate: Callable[[ControlLoop], dict] | None = None,
    ) -> None:
        self.annotate = annotate
        self.robot = robot
        self.machine = machine
        self.controller = controller
        self.trajectory = trajectory
        if not (isinstance(period, numbers.Real) and math.isfinite(period) and period > 0):
            raise InvalidSettingError(f"period must be a positive time in s, not {period!r}")
        self.duration = trajectory.duration if duration is None else duration
        if not np.isfinite(self.duration):
            raise InvalidSettingError(
                f"give a duration for a trajectory without an end (duration {self.duration!r})"
            )
        self.period = period
        self.motor = motor or DCMotor.regular()
        self.limits = limits or JointLimits.for_robot(robot)
        if max_joint_rate is None:
            max_joint_rate = 2.0 * self.motor.no_load_speed
        self.redundant_sensing = len(robot.actuated) > robot.dof
        self.safety = SafetyMonitor(
            self.limits,
            period,
            overrun_burst,
            machine.calibrations.load_cells,
            max_joint_rate=max_joint_rate,
            max_disagreement=max_disagreement,
            max_disagreement_rate=max_disagreement_rate,
            max_following_error=max_following_error,
            joints=tuple(robot.actuated),
        )
        self.alpha = 1.0 - np.exp(-2 * np.pi * velocity_cutoff_hz * period)
        self.start_guess = start_guess
        self.out_dir = None if out_dir is None else check_log_dir(out_dir)
        self.timer = timer
        self.cycles = round(self.duration / period) + 1
        self.log = RunLog(robot, self.cycles, tuple(controller.log_fields))
        self.stream = None if out_dir is None else LogStream(self.log, out_dir, stream_every)
        self.planar = robot.mechanism != "5bar"
        self.fds = TrackingFDS(robot)
        self.joint_names = tuple(robot.joints)
        self.actuated_index = np.array([self.joint_names.index(j) for j in robot.actuated])
        if fused and not supports_fused(controller):
            raise InvalidSettingError(
                f"the controller {type(controller).__name__} has its own compute(): it runs "
                "in the step-by-step cycle (fused=False)"
            )
        self.fused = supports_fused(controller) if fused is None else bool(fused)
        if cycle_backend not in CYCLE_BACKENDS:
            raise InvalidSettingError(
                f"cycle_backend must be one of {CYCLE_BACKENDS}, not {cycle_backend!r}"
            )
        self.cycle_backend = cycle_backend
        self.cycle: FusedCycle | None = None
        self.clock: PacedClock | None = None
        self.paced_spin_s = paced_spin_s

    # -- helpers -----------------------------------------------------------------------
    def _fds(self, q: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        try:
            return self.fds.solve(q, near)
        except RPPMError as exc:
            raise SafetyTripError("fds_failure", str(exc)) from exc

    def desired_joints(self, pose) -> np.ndarray:
        """The actuated joints of the desired ``pose`` (IDS).

        Raises:
            SafetyTripError: ``unreachable_reference``, the pose has no inverse solution.
        """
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
        guard = _SignalGuard()
        with guard.installed():
            return self._run(progress, guard)

    def _run(self, progress, guard: _SignalGuard) -> Run:
        m, log, period, stream = self.machine, self.log, self.period, self.stream
        reason, detail, error = "completed", "", None
        gc_enabled = gc.isenabled()
        gc.collect()
        gc.disable()  # no collector pauses inside the cycles; reference counting frees all
        try:
            try:
                if stream is not None:
                    stream.open()
                m.configure()
                self._build()  # everything that can fail, before the amplifiers come on
                m.activate()
                self._prepare()
                self.clock = clock = (
                    PacedClock(period, self.paced_spin_s, self.cycles) if m.realtime else None
                )
                for k in range(self.cycles):
                    self._cycle(k)
                    if stream is not None and stream.due():
                        stream.flush()  # between cycles: outside the cycle's timing
                    if progress is not None and k % 250 == 0:
                        progress(k, self.cycles)
                    if k + 1 < self.cycles:
                        m.advance(period)
                        if clock is not None:
                            clock.wait()
                guard.armed = False
                m.deactivate()
            finally:
                guard.armed = False  # from here on, signals wait until the log is written
        except SafetyTripError as exc:
            m.stop()
            reason, detail = exc.reason, exc.detail
        except KeyboardInterrupt:
            m.stop()
            reason, detail = "interrupted", "Ctrl-C"
        except StopSignal as exc:
            m.stop()
            reason, detail = "terminated", f"{exc} received"
        except Exception as exc:  # the stop path is taken on every exception
            m.stop()
            reason, detail, error = "exception", f"{type(exc).__name__}: {exc}", exc
        finally:
            if gc_enabled:
                gc.enable()
        if self.cycle is not None:
            try:  # the controller's memory as after the same cycles step by step
                self.cycle.end()
            except Exception as exc:  # never at the cost of the stop path or the log
                detail = detail or f"fused cycle end: {exc!r}"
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
            stop_path_errors=list(m.stop_errors),
            cycle="python" if self.cycle is None else f"fused-{self.cycle.backend}",
            **({"missed_ticks": None} if self.clock is None else self.clock.summary()),
            **({} if self.cycle is None else {"fused_cycle": self.cycle.counters()}),
            **(
                {"cycle_warnings": self.cycle.warnings}
                if self.cycle and self.cycle.warnings
                else {}
            ),
        )
        try:  # the controller's own figures (the hybrid's distribution timings, ...)
            summary.update(self.controller.run_summary(log))
        except Exception as exc:  # a summary must never cost the log
            summary["controller_summary_error"] = repr(exc)
        if self.annotate is not None:
            try:
                summary.update(self.annotate(self))
            except Exception as exc:
                summary["annotate_error"] = repr(exc)
        if guard.held:  # in summary.json too
            summary["signals_held_during_stop"] = [signal.Signals(s).name for s in guard.held]
        run = Run(summary, log, error=error, machine=m)
        if self.out_dir is not None:
            self._write(run, stream)
        return run

    def _write(self, run: Run, stream: LogStream | None) -> None:
        """Every row on disk: the stream brought up to date, then Parquet + summary."""
        summary = run.summary
        if stream is not None:
            try:
                stream.flush()
            except OSError as exc:
                summary["log_stream_error"] = f"{type(exc).__name__}: {exc}"
            stream.close()
            if stream.flush_s:
                summary["log_flush_us"] = percentiles(np.asarray(stream.flush_s) * 1e6)
        run.paths = run.log_table.write_safely(self.out_dir, summary)
        if stream is not None and "log_write_error" not in summary:
            stream.remove()  # the Parquet log holds every row now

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
        qd = self.desired_joints(self.trajectory.pose(0.0))
        self.qd_prev = r.q + wrap_angle(qd - r.q)
        joints = self.robot.ik(pose)
        f = self._wrist_forces_global(r.cell_forces, pose.phi if self.planar else 0.0)
        state = ControlState(0.0, r.q.copy(), self.qdot.copy(), pose, f, joints)
        self.controller.reset(state)
        if self.cycle is not None:
            self.cycle.start()

    def _build(self) -> None:
        """Before activation: the controller configured (its solvers built) and the fused
        cycle built, its compiled library loaded and verified."""
        self.controller.configure(self.robot, self.period, self.motor)
        self.cycle = FusedCycle(self, self.cycle_backend) if self.fused else None

    def _cycle(self, k: int) -> None:
        if self.cycle is not None:
            self.cycle.step(k)
        else:
            self._reference_cycle(k)

    def _reference_cycle(self, k: int) -> None:
        """One cycle in Python, step by step (``fused=False``; the fused cycle's reference)."""
        timer = self.timer
        t_start = timer()
        m, log, f_ = self.machine, self.log, self.log.fields
        row = log.data[k]
        r = m.read()
        t_read = timer()
        t = r.t - self.t0
        self._log_reading(row, t, r)
        log.rows = k + 1  # counted once it has its time: a stop during read() leaves none
        self.safety.check_reading(r)

        p, joint_values = self._fds(r.q, self.last_pose)
        self.last_pose = p
        phi = p[2] if self.planar else 0.0
        row[f_["pose"]] = (p[0], p[1], phi)
        pose = Pose(p[0], p[1], phi)
        joints = dict(zip(self.joint_names, joint_values.tolist(), strict=True))
        self.safety.check_joints(joints)
        if self.redundant_sensing:
            self.safety.check_consistency(
                wrap_angle(joint_values[self.actuated_index] - r.q), r.t - self.t0
            )
        self.qdot += self.alpha * ((r.q - self.q_prev) / self.period - self.qdot)
        self.q_prev[:] = r.q
        f = self._wrist_forces_global(r.cell_forces, phi)
        row[f_["f"]] = f.ravel()
        row[f_["qdot"]] = self.qdot

        pose_d = self.trajectory.pose(t)
        row[f_["pose_d"]] = (pose_d.x, pose_d.y, pose_d.phi if self.planar else 0.0)
        qd = self.desired_joints(pose_d)
        qd = self.qd_prev + wrap_angle(qd - self.qd_prev)
        qdotd = (qd - self.qd_prev) / self.period if k > 0 else np.zeros_like(qd)
        self.qd_prev = qd
        row[f_["qd"]] = qd
        row[f_["qdotd"]] = qdotd
        self.safety.check_following(qd - r.q, t)

        state = ControlState(t, r.q, self.qdot, pose, f, joints)
        desired = Desired(t, pose_d, qd, qdotd)
        ff = self.trajectory.feedforward(t)  # a table lookup (computed at activation)
        if ff is not None:
            desired.tau_ff, desired.wrench_ff = ff
        cmd = self.controller.compute(state, desired)
        if not np.all(np.isfinite(cmd.volts)):
            raise SafetyTripError("nonfinite_command", f"controller voltages {cmd.volts}")
        t_write = timer()
        sent = m.write(cmd.volts)
        t_written = timer()
        row[f_["tau"]] = cmd.torques
        row[f_["v"]] = sent
        if cmd.extras.size:
            row[f_["extras"]] = cmd.extras
        self._log_times(row, k, t_start, t_read, t_write, t_written)

    def _log_reading(self, row: np.ndarray, t: float, r) -> None:
        """The reading's columns: time, sensed joints, the cells, the simulator's truth."""
        f_ = self.log.fields
        row[f_["t"]] = t
        row[f_["q"]] = r.q
        row[f_["cell"]] = r.cell_forces.ravel()
        if r.truth is not None:
            tp = r.truth["pose"]
            pose_true = row[f_["pose_true"]]
            pose_true[: tp.size] = tp
            pose_true[tp.size :] = 0.0  # the 5-bar has no orientation
            row[f_["q_true"]] = r.truth["q"]
            row[f_["f_true"]] = r.truth["wrist_forces"].ravel()

    def _log_times(
        self, row: np.ndarray, k: int, start: float, read: float, write: float, written: float
    ) -> None:
        """The cycle's times (us): whole, machine read, machine write, and the rest (compute);
        then the overrun check on the whole cycle."""
        end = self.timer()
        i = self.log.index
        row[i["cycle_us"]] = (end - start) * 1e6
        row[i["read_us"]] = (read - start) * 1e6
        row[i["write_us"]] = (written - write) * 1e6
        row[i["compute_us"]] = ((end - start) - (read - start) - (written - write)) * 1e6
        self.safety.check_timing(end - start, k)
