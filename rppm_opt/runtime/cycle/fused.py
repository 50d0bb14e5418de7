"""The fused control cycle: the cycle's mathematics as one CasADi function, built once.

A control cycle (:mod:`rppm_opt.runtime.loop`) is a chain of small numeric steps: the
tracking FDS (Gauss-Newton on the actuated joints), IDS at the found pose, the joint-rate
filter, IDS of the desired pose, the wrench matrix, the controller law and the motor law.
Called one by one from Python each step costs a few microseconds of interpreter and array
overhead for a fraction of a microsecond of arithmetic. :class:`FusedCycle` builds all of
it, before the first cycle, as one :class:`casadi.Function` of plain vectors (SX, so the
whole cycle is one flat instruction list) and evaluates it through preallocated buffers
(``Function.buffer()``): per cycle the loop copies the readings in, triggers one evaluation,
and reads the answers out. Optionally the function is generated as C, compiled and loaded
(:mod:`rppm_opt.runtime.cycle.codegen`), the form a hard real-time target would run.

What the fused function computes, for readings ``q`` and the previous pose ``p_0``:

- the reading's checks of :meth:`~rppm_opt.runtime.safety.SafetyMonitor.check_reading`
  (finite angles and cell volts, no saturated channel, no joint faster than the rate
  bound) as a flag;
- the tracking FDS as Gauss-Newton steps ``[$'*] [$'*]^T dp = [$'*] r`` (``r`` the
  wrapped residual of the actuated joints), each step taken only while the iteration is
  live, with a ``converged`` flag that reproduces
  :class:`~rppm_opt.models.tracking.TrackingFDS` exactly (a step below ``step_tol`` ends
  it; out of reach, singular, a jump or a non-finite step fails it). The function holds
  the first :data:`TRACK_STEPS` steps (a cycle's motion needs one, and one more shows it
  settled); the rare cycle still iterating after them continues in a second function
  (``track``, the remaining steps of ``max_iter``), and a cycle that fails there too takes
  the exact fallback (``robot.fk_nearest``); either way the cycle is then evaluated again
  with the pose given;
- every joint at that pose (IDS), the margins of the joint-travel check, the filtered joint
  rates, the wrist forces on global axes, the residual of redundant sensing;
- the desired joints (IDS of the desired pose, kept continuous with the previous ones) and
  their finite-difference rates;
- the controller's law, as the controller states it in symbols
  (:meth:`~rppm_opt.runtime.control.base.Controller.symbolic_law`, beside its ``compute``):
  the PID (:mod:`rppm_opt.runtime.control.pid`) with the model's feed-forward torque
  ``tau_ff`` and the low-passed desired rate under ``feedforward="model"``, or the hybrid
  law (:mod:`rppm_opt.runtime.control.hybrid`: the wrench matrix, its pseudo-inverse, the
  load-cell dropout counter, the sensed joint torques, the warm facet check of the min-max
  distribution, the force integral), the motor law and the law's logged extras;
- flags for every check after the FDS (travel, sensor consistency, reach of the desired
  pose, following error, finite command) and one ``ok`` flag that is set when nothing
  needs Python; the state for the next cycle as one vector (``state_new``), and the logged
  values in runs of adjacent log columns, so that a few slice assignments log them.

A flag is set wherever the check it stands for would trip (exactly the same comparison,
or a hair earlier where the fused arithmetic rounds apart from numpy's: the rate bound and
the travel margins); only then does the cycle call the check itself, which raises the
same named trip with the same message as the Python cycle (or lets the cycle go on).

The desired values (pose, feed-forward torque, the hybrid's desired wrench) of a run on
a simulator are computed before its first cycle, at the times the machine's clock will
show (:meth:`~rppm_opt.runtime.machines.sim.machine.SimulatedMachine.latch_times`); a
cycle looks its row up only when its reading carries exactly that time, and computes the
values otherwise (hardware, whose clock is the wall's).

What stays in Python: the machine's read and write, the trips named when a flag is set,
the log's slice assignments, the FDS fallback, and the law's own Python part where it has
one (:meth:`~rppm_opt.runtime.control.base.Controller.fused_finish`; for the hybrid the
fault policy and the distribution solver on a warm-facet miss, about one cycle in a
hundred, after which a second, small function, the law alone, finishes the cycle).

The fused cycle gives the same commands as the step-by-step cycle (``fused=False``) to
rounding (``tests/runtime/cycle/test_cycle.py`` compares them over a run).
"""

from __future__ import annotations

import time

import numpy as np

from rppm_opt.errors import InvalidInputError, InvalidSettingError, RPPMError, SafetyTripError
from rppm_opt.models.pose import Pose
from rppm_opt.planning.trajectory import Trajectory
from rppm_opt.runtime.control.base import FusedIO, NamedArrays
from rppm_opt.runtime.cycle import codegen
from rppm_opt.runtime.cycle.build import (
    LIMITS,
    MARGIN_FLAG,
    Built,
    CycleFunction,
    cached_build,
    supports_fused,
)
from rppm_opt.runtime.machines.scaling import SATURATION_MARGIN_V

__all__ = ["BACKENDS", "FusedCycle", "supports_fused"]

#: Where the cycle function is evaluated (see :class:`FusedCycle`).
BACKENDS = ("casadi", "c", "auto")


class FusedCycle:
    """The loop's cycle with its mathematics in one evaluation (see the module docstring).

    Built by the loop before the machine is activated, once the controller is configured
    (the functions built, the compiled library loaded and verified: everything that can
    fail); :meth:`start` primes it after the first reading and the controller's reset,
    :meth:`step` replaces the step-by-step cycle, :meth:`end` hands the carried state back
    to the controller. ``warnings`` says what the compiled cycle's cache met (a library
    rebuilt or bypassed).

    Args:
        loop: the :class:`~rppm_opt.runtime.loop.ControlLoop`.
        backend: ``"casadi"`` (the SX virtual machine, in-process), ``"c"`` (generated C,
            compiled and loaded; falls back to ``"casadi"`` without a C compiler) or
            ``"auto"`` (``"c"`` where a compiled library is cached or a compiler exists).

    Raises:
        InvalidSettingError: ``backend`` is none of :data:`BACKENDS`.

    Counters: ``fallbacks`` (cycles that took the exact FDS, ``robot.fk_nearest``),
    ``continued`` (cycles whose tracking needed the steps beyond the cycle function's),
    ``flagged`` (cycles on which a flag sent the cycle through the checks in Python),
    ``untabled`` (cycles whose desired values were computed in the cycle, not looked up).
    """

    def __init__(self, loop, backend: str = "casadi") -> None:
        if backend not in BACKENDS:
            raise InvalidSettingError(f"backend must be one of {BACKENDS}, not {backend!r}")
        self.loop = loop
        ctrl = loop.controller
        self.controller = ctrl
        built = cached_build(loop)
        self.symbolic = built
        self.backend = "casadi"
        functions = built.all_functions
        self.warnings: list[str] = []
        if backend in ("c", "auto"):
            loaded = codegen.load(functions)
            self.warnings = loaded.warnings
            if loaded.functions is not None:
                functions = loaded.functions
                self.backend = "c"
        functions = iter(functions)
        self.f = CycleFunction(next(functions))
        law_functions = {name: CycleFunction(next(functions)) for name in built.functions}
        self.track = CycleFunction(next(functions)) if built.track is not None else None
        self.fallbacks = self.continued = self.flagged = self.untabled = 0
        # attribute access to the buffers and the state's parts: the cycle looks nothing up
        i, o = self.f.inputs, self.f.outputs
        self._in, self._out = NamedArrays(i), NamedArrays(o)
        self._state = built.state.views(i["state"])
        self._desired = built.desired.views(i["desired"])
        self.io = FusedIO(
            outputs=self._out, inputs=self._in, state=self._state,
            state_new=built.state.views(o["state_new"]), desired=self._desired,
            params=built.params.views(i["params"]), functions=law_functions,
        )  # fmt: skip
        self._log = tuple((sl, o[name]) for sl, name in built.log)
        self._eval = self.f.evaluate
        self._law_checks = built.law_ok is not None  # its Python part checks its command
        self._period = loop.period
        self.started = False

    def start(self) -> None:
        """The run starts: the state, parameters and the controller's memory from the
        prepared loop (after its first reading and the controller's reset), and the
        desired values of every cycle where the machine knows its clock in advance."""
        loop = self.loop
        self.started = True
        self._prime(loop, self.controller, self.symbolic)
        table = self._desired_table(loop)
        self._table, self._times = (None, []) if table is None else table
        self._n_table = len(self._times)

    def counters(self) -> dict[str, int]:
        """The counters (see the class docstring), for the run's summary."""
        return {
            "flagged": self.flagged, "continued": self.continued, "fallbacks": self.fallbacks,
            "untabled": self.untabled,
        }  # fmt: skip

    def end(self) -> None:
        """The run is over: the controller's memory from the carried state (if it began)."""
        if self.started:
            self.controller.fused_end(self.io)

    def _prime(self, loop, ctrl, built: Built) -> None:
        """The state, parameters and the controller's memory, from the prepared loop."""
        st = self._state
        st.near[:] = loop.last_pose
        st.q_prev[:] = loop.q_prev
        st.qdot[:] = loop.qdot
        st.qd_prev[:] = loop.qd_prev
        st.first[0] = 1.0
        self.model = ctrl.feedforward == "model"
        safety = loop.safety
        sat = safety.load_cells.conditioner_limit_v - SATURATION_MARGIN_V
        bounds = {
            "saturation_v": sat,
            "rate_step": safety.max_step,
            "disagreement": safety.max_disagreement if loop.redundant_sensing else None,
            "disagreement_step": safety.max_residual_step if loop.redundant_sensing else None,
            "following": safety.max_following_error,
        }
        if bounds["rate_step"] is not None:  # the fused wrap rounds apart from numpy's
            bounds["rate_step"] *= 1.0 - 1e-6
        self.io.params.limits[:] = [np.inf if bounds[k] is None else bounds[k] for k in LIMITS]
        fields = loop.log.fields
        self._f_q, self._f_cell = fields["q"], fields["cell"]
        self._f_tau, self._f_v = fields["tau"], fields["v"]
        self._f_truth = (fields["pose_true"], fields["q_true"], fields["f_true"])
        self._f_extras = fields.get("extras")
        ix = loop.log.index
        self._i_t, self._i_cycle, self._i_read = ix["t"], ix["cycle_us"], ix["read_us"]
        self._i_write, self._i_compute = ix["write_us"], ix["compute_us"]
        ctrl.fused_start(self.io)

    # -- the desired values --------------------------------------------------------------
    def _desired_into(self, t: float, out: NamedArrays) -> None:
        """This cycle's desired pose, feed-forward torque and the law's own into ``out``."""
        pose = self.loop.trajectory.pose(t)
        pd = out.pose_d
        pd[0], pd[1], pd[2] = pose.x, pose.y, pose.phi
        self._desired_rest(t, out)

    def _desired_rest(self, t: float, out: NamedArrays) -> None:
        """The feed-forward torque and the law's desired values at ``t`` into ``out``."""
        ff = self.loop.trajectory.feedforward(t) if self.model else None
        if self.model:
            if ff is None:
                raise InvalidInputError(
                    "feedforward='model' needs Desired.tau_ff from the trajectory: use "
                    "simulate(..., feedforward='model') or a ModelFeedforward trajectory"
                )
            out.tau_ff[:] = ff[0]
        self.controller.fused_desired(t, None if ff is None else ff[1], out)

    def _desired_table(self, loop) -> tuple[np.ndarray, list[float]] | None:
        """The desired values of every cycle, computed now: the machine's latch times
        (a simulator's clock is known in advance) with the trajectory's values at them.

        A cycle looks its row up only when its reading's time is exactly the row's, so the
        values are those the cycle would compute; None where the machine cannot say
        (hardware) or the trajectory has no feed-forward where one is needed.
        """
        if self.model and loop.trajectory.feedforward(0.0) is None:
            return None
        times = loop.machine.latch_times(loop.period, loop.cycles)
        if times is None:
            return None
        times = (np.asarray(times, dtype=float) - loop.t0).tolist()
        layout, traj = self.symbolic.desired, loop.trajectory
        table = np.zeros((len(times), layout.size))
        if type(traj).pose is Trajectory.pose:  # pose(t) is sample(t) as floats
            sample = traj.sample
            table[:, layout.slices["pose_d"]] = [sample(t) for t in times]
        else:
            table[:, layout.slices["pose_d"]] = [
                (pose.x, pose.y, pose.phi) for pose in map(traj.pose, times)
            ]
        if self.model or len(layout.slices) > 2:  # feed-forward, or the law's own values
            for row, t in zip(table, times, strict=True):
                self._desired_rest(t, layout.views(row))
        return table, times

    # -- per cycle ---------------------------------------------------------------------
    def step(self, k: int) -> None:
        """One control cycle (same reads, checks, log and writes as the Python cycle)."""
        loop = self.loop
        timer = loop.timer
        t_start = timer()
        m, log = loop.machine, loop.log
        r = m.read()
        t_read = timer()
        t = r.t - loop.t0
        row = log.data[k]
        row[self._i_t] = t
        log.rows = k + 1  # counted once it has its time: a stop during read() leaves none
        truth = r.truth
        if truth is not None:
            self._log_truth(row, truth)
        s = r.safety
        if s.estop or s.watchdog or s.amplifier_fault or s.limit_latched:
            self._check_reading(row, r)  # raises the named trip
        i, o = self._in, self._out
        i.q[:] = r.q
        i.cells[:] = r.cell_forces.reshape(-1)
        i.cell_volts[:] = r.cell_volts
        if k < self._n_table and t == self._times[k]:
            i.desired[:] = self._table[k]
        else:
            self.untabled += 1
            self._desired_into(t, self._desired)
        t_law = time.perf_counter()
        self._eval()
        if o.ok[0] != 1.0:
            self._checks(r, t, row)  # raises a trip, or the cycle goes on as computed
        for sl, out in self._log:
            row[sl] = out
        tau, volts, extras = self.controller.fused_finish(self.io, t, t_law)
        if extras is not None:
            row[self._f_extras] = extras
        t_write = timer()
        sent = m.write(volts)
        t_written = timer()
        i.state[:] = o.state_new  # the state for the next cycle
        row[self._f_tau] = tau
        row[self._f_v] = sent
        end = timer()
        row[self._i_cycle] = (end - t_start) * 1e6
        row[self._i_read] = (t_read - t_start) * 1e6
        row[self._i_write] = (t_written - t_write) * 1e6
        row[self._i_compute] = ((end - t_start) - (t_read - t_start) - (t_written - t_write)) * 1e6
        safety = loop.safety
        if end - t_start > self._period or safety.overrunning:  # else check_timing is a no-op
            safety.check_timing(end - t_start, k)

    def _log_truth(self, row: np.ndarray, truth: dict) -> None:
        """The simulator's truth: pose (the 5-bar's orientation 0), joints, wrist forces."""
        f_pose, f_q, f_f = self._f_truth
        tp = truth["pose"]
        if len(tp) == 3:
            row[f_pose] = tp
        else:
            pose_true = row[f_pose]
            pose_true[: tp.size] = tp
            pose_true[tp.size :] = 0.0
        row[f_q] = truth["q"]
        row[f_f] = truth["wrist_forces"].reshape(-1)

    def _check_reading(self, row: np.ndarray, r) -> None:
        """A flagged reading: logged, then SafetyMonitor.check_reading names the trip (or
        lets it pass, a flag being a hair more cautious than the check)."""
        row[self._f_q] = r.q
        row[self._f_cell] = r.cell_forces.reshape(-1)
        safety = self.loop.safety
        safety.resume_rate_check(self._state.q_prev)  # the last reading, kept in the state
        safety.check_reading(r)

    def _checks(self, r, t: float, row: np.ndarray) -> None:
        """A flagged cycle: each check the flags point to, in the Python cycle's order."""
        self.flagged += 1
        loop, o, st = self.loop, self._out, self._state
        safety = loop.safety
        if o.reading_alarm[0] != 0.0:
            self._check_reading(row, r)
        if o.converged[0] == 0.0:
            self._track_on(r.q)
        for sl, out in self._log:  # logged before the checks: a trip leaves these values
            row[sl] = out
        if o.margin_min[0] < MARGIN_FLAG:
            safety.check_joints(dict(zip(loop.joint_names, o.joints.tolist(), strict=True)))
        if loop.redundant_sensing and o.consistency_alarm[0] != 0.0:
            safety.resume_consistency_check(None if st.first[0] else st.residual)
            safety.check_consistency(o.residual, t)
        if o.reach_d_ok[0] == 0.0:
            loop.desired_joints(loop.trajectory.pose(t))  # raises the named trip
        if o.following_alarm[0] != 0.0:
            safety.check_following(o.following, t)
        if not self._law_checks and o.volts_ok[0] == 0.0:
            raise SafetyTripError("nonfinite_command", f"controller voltages {o.volts}")

    def _track_on(self, q: np.ndarray) -> None:
        """The tracker has not settled in the cycle function's steps: its remaining steps,
        and where they fail too, the exact nearest solution; then the cycle at that pose."""
        o = self._out
        if self.track is not None and o.live[0] == 1.0:
            self.continued += 1
            ti, to = self.track.inputs, self.track.outputs
            ti["q"][:] = q
            ti["p"][:] = o.p_track
            self.track()
            if to["converged"][0] == 1.0:
                self._at_pose(to["pose"])
                return
        self._fallback(q)

    def _at_pose(self, pose) -> None:
        """The cycle again with the FDS pose given (no tracking steps)."""
        i = self.f.inputs
        self._state.near[:] = pose
        i["fixed"][0] = 1.0
        self.f()
        i["fixed"][0] = 0.0

    def _fallback(self, q: np.ndarray) -> None:
        """The tracker missed: the exact nearest solution, then the cycle at that pose."""
        loop, near, o = self.loop, self._state.near, self.f.outputs
        self.fallbacks += 1
        loop.fds.fallbacks += 1
        robot = loop.robot
        sensed = dict(zip(robot.actuated, q.tolist(), strict=True))
        try:
            pose = robot.fk_nearest(sensed, Pose(*near), tol=loop.fds.fallback_tol)
        except RPPMError as exc:
            raise SafetyTripError(
                "fds_failure", f"no forward solution near {tuple(near)}: {exc}"
            ) from exc
        self._at_pose((pose.x, pose.y, pose.phi))
        if o["reach_ok"][0] == 0.0:
            try:
                robot.ik_array(near)
            except RPPMError as exc:
                raise SafetyTripError("fds_failure", str(exc)) from exc
