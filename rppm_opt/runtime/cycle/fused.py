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
- the controller law, with the model's feed-forward torque ``tau_ff`` and the low-passed
  desired rate under ``feedforward="model"``: PID
  (:class:`~rppm_opt.runtime.control.pid.PIDController`), or the hybrid law
  (:class:`~rppm_opt.runtime.control.hybrid.HybridController`): the wrench matrix, its
  pseudo-inverse, the load-cell dropout counter, the sensed joint torques from the cells
  (the torque map), the warm facet check of the min-max distribution (the previous
  cycle's spanning joints, given as one-hot vectors; see :mod:`rppm_opt.problems.distribution_solver`),
  the force integral, the motor law and the controller's logged extras;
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
show (:meth:`~rppm_opt.runtime.machines.sim.machine.SimulatedMachine.latch_times`); a cycle looks its row
up only when its reading carries exactly that time, and computes the values otherwise
(hardware, whose clock is the wall's).

What stays in Python: the machine's read and write, the trips named when a flag is set,
the log's slice assignments, the FDS fallback, and for the hybrid the fault policy and the
distribution solver on a warm-facet miss (about one cycle in a hundred), after which a
second, small function (the law alone) finishes the cycle.

The fused cycle gives the same commands as the step-by-step cycle (``fused=False``) to
rounding (``tests/runtime/test_cycle.py`` compares them over a run).
"""

from __future__ import annotations

import time

import numpy as np

from rppm_opt.errors import RPPMError, SafetyTripError
from rppm_opt.planning.trajectory import Trajectory
from rppm_opt.problems.distribution_solver import DistributionSolver
from rppm_opt.runtime.control.hybrid import (
    HybridController,
    X,
)
from rppm_opt.runtime.control.pid import PIDController
from rppm_opt.runtime.cycle.build import (
    _LIMITS,
    MARGIN_FLAG,
    CycleFunction,
    _Built,
    _cached_build,
    _Names,
)
from rppm_opt.runtime.machines.scaling import SATURATION_MARGIN_V

__all__ = ["FusedCycle", "supports_fused"]


def supports_fused(controller) -> bool:
    """True when ``controller``'s law can be fused: a PID or hybrid controller whose
    per-cycle ``compute`` is the library's own (a subclass that overrides it is run by the
    step-by-step cycle, so its override is honoured)."""
    if isinstance(controller, HybridController):
        return type(controller).compute is HybridController.compute
    if isinstance(controller, PIDController):
        return type(controller).compute is PIDController.compute
    return False


def _warm_span(solver) -> tuple[int, ...] | None:
    """The spanning joints (``robot.actuated`` indices) of the solver's warm facet."""
    facet = getattr(solver, "_facet", None)
    if facet is None:
        return None
    moving = solver._moving
    return tuple(moving[k] for k in facet)


# --------------------------------------------------------------------------- running
class FusedCycle:
    """The loop's cycle with its mathematics in one evaluation (see the module docstring).

    Built by :meth:`ControlLoop._prepare` after the controller is configured and reset;
    :meth:`step` replaces the step-by-step cycle.

    Args:
        loop: the :class:`~rppm_opt.runtime.loop.ControlLoop`.
        backend: ``"casadi"`` (the SX virtual machine, in-process), ``"c"`` (generated C,
            compiled and loaded; falls back to ``"casadi"`` without a C compiler) or
            ``"auto"`` (``"c"`` where a compiled library is cached or a compiler exists).

    Counters: ``fallbacks`` (cycles that took the exact FDS, ``robot.fk_nearest``),
    ``continued`` (cycles whose tracking needed the steps beyond the cycle function's),
    ``flagged`` (cycles on which a flag sent the cycle through the checks in Python),
    ``untabled`` (cycles whose desired values were computed in the cycle, not looked up).
    """

    def __init__(self, loop, backend: str = "casadi") -> None:
        from rppm_opt.runtime.cycle import codegen

        self.loop = loop
        ctrl = loop.controller
        self.hybrid = isinstance(ctrl, HybridController)
        built = _cached_build(loop)
        self.symbolic = built
        self.backend = "casadi"
        functions = [fn for fn in (built.cycle, built.law, built.track) if fn is not None]
        if backend in ("c", "auto"):
            loaded = codegen.load(functions)
            if loaded is not None:
                functions = loaded
                self.backend = "c"
        elif backend != "casadi":
            raise ValueError(f"backend must be 'casadi', 'c' or 'auto', not {backend!r}")
        functions = iter(functions)
        self.f = CycleFunction(next(functions))
        self.law = CycleFunction(next(functions)) if built.law is not None else None
        self.track = CycleFunction(next(functions)) if built.track is not None else None
        self.fallbacks = self.continued = self.flagged = self.untabled = 0
        # attribute access to the buffers and the state's parts: the cycle looks nothing up
        i = self.f.inputs
        self._in, self._out = _Names(i), _Names(self.f.outputs)
        self._state = built.state.views(i["state"])
        self._desired = built.desired.views(i["desired"])
        self._log = tuple((sl, self.f.outputs[name]) for sl, name in built.log)
        self._eval = self.f._eval
        self._prime(loop, ctrl, built)
        table = self._desired_table(loop)
        self._table, self._times = (None, []) if table is None else table
        self._n_table = len(self._times)
        self._period = loop.period

    def counters(self) -> dict[str, int]:
        """The counters (see the class docstring), for the run's summary."""
        return {
            "flagged": self.flagged, "continued": self.continued, "fallbacks": self.fallbacks,
            "untabled": self.untabled,
        }  # fmt: skip

    def _prime(self, loop, ctrl, built: _Built) -> None:
        """The state, parameters and the controller's memory, from the prepared loop."""
        st, i = self._state, self.f.inputs
        st.near[:] = loop.last_pose
        loop.last_pose = st.near  # the FDS seed lives in the buffer from now on
        st.q_prev[:] = loop.q_prev
        st.qdot[:] = loop.qdot
        st.qd_prev[:] = loop.qd_prev
        st.first[0] = 1.0
        self.model = ctrl.feedforward == "model"
        self._missed = False
        if self.model:
            st.rate_d[:] = ctrl._rate_d
            ctrl._rate_d = st.rate_d
        params = built.params.views(i["params"])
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
        params.limits[:] = [np.inf if bounds[k] is None else bounds[k] for k in _LIMITS]
        fields = loop.log.fields
        self._f_q, self._f_cell = fields["q"], fields["cell"]
        self._f_tau, self._f_v = fields["tau"], fields["v"]
        self._f_truth = (fields["pose_true"], fields["q_true"], fields["f_true"])
        ix = loop.log.index
        self._i_t, self._i_cycle, self._i_read = ix["t"], ix["cycle_us"], ix["read_us"]
        self._i_write, self._i_compute = ix["write_us"], ix["compute_us"]
        if not self.hybrid:
            st.integral[:] = ctrl.integral
            ctrl.integral = st.integral  # the controller's memory is the state's
            return
        params.cell_zero[:] = ctrl.cell_zero.ravel()
        st.force_integral[:] = ctrl.force_integral
        st.start[0] = 0.0 if ctrl._started else 1.0
        st.tau_des[:] = ctrl._tau_des
        st.cells_prev[:] = ctrl._cells_prev
        st.stale[:] = ctrl._stale
        ctrl.force_integral, ctrl._tau_des = st.force_integral, st.tau_des
        ctrl._cells_prev, ctrl._stale = st.cells_prev, st.stale
        self._solver_facet = (
            isinstance(ctrl.solver, DistributionSolver)
            and ctrl.solver.backend == "zonotope"
            and ctrl.method == "minmax"
        )
        self._pair_seen = ()
        self._set_pair()
        self._law_out = _Names(self.law.outputs)
        self._f_extras = fields["extras"]
        x0 = fields["extras"].start
        self._i_dist_us, self._i_hybrid_us = x0 + X["dist_solve_us"], x0 + X["hybrid_us"]
        self._faults_live = False

    # -- the desired values --------------------------------------------------------------
    def _desired_into(self, t: float, out: _Names) -> None:
        """This cycle's desired pose, feed-forward torque and (hybrid) wrench into ``out``."""
        pose = self.loop.trajectory.pose(t)
        pd = out.pose_d
        pd[0], pd[1], pd[2] = pose.x, pose.y, pose.phi
        self._desired_rest(t, out)

    def _desired_rest(self, t: float, out: _Names) -> None:
        """The feed-forward torque and the hybrid's desired wrench at ``t`` into ``out``."""
        loop = self.loop
        ff = loop.trajectory.feedforward(t) if self.model else None
        if self.model:
            if ff is None:
                raise ValueError(
                    "feedforward='model' needs Desired.tau_ff from the trajectory: use "
                    "simulate(..., feedforward='model') or a ModelFeedforward trajectory"
                )
            out.tau_ff[:] = ff[0]
        if self.hybrid:
            ctrl = loop.controller
            wrench = ctrl._profile.sample(t, ctrl._wrench)
            if ff is not None and ff[1] is not None:
                wrench = wrench + ff[1]  # the platform's own inertia, felt by the cells
            out.wrench[:] = wrench

    def _desired_table(self, loop) -> tuple[np.ndarray, list[float]] | None:
        """The desired values of every cycle, computed now: the machine's latch times
        (a simulator's clock is known in advance) with the trajectory's values at them.

        A cycle looks its row up only when its reading's time is exactly the row's, so the
        values are those the cycle would compute; None where the machine cannot say
        (hardware) or the trajectory has no feed-forward where one is needed.
        """
        latch_times = getattr(loop.machine, "latch_times", None)
        if latch_times is None or (self.model and loop.trajectory.feedforward(0.0) is None):
            return None
        times = latch_times(loop.period, loop.cycles)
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
        if self.model or self.hybrid:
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
        t_ctrl = time.perf_counter()
        self._eval()
        if o.ok[0] != 1.0:
            self._checks(r, t, row)  # raises a trip, or the cycle goes on as computed
        for sl, out in self._log:
            row[sl] = out
        if self.hybrid:
            tau, volts = self._hybrid_step(t, row, t_ctrl)
        else:
            tau, volts = o.tau, o.volts
        t_write = timer()
        sent = m.write(volts)
        t_written = timer()
        i.state[:] = o.state_new  # the state for the next cycle
        if self.hybrid and self._missed:
            self._state.force_integral[:] = self._law_out.force_integral_new
            self._state.tau_des[:] = self._law_out.tau_des
        row[self._f_tau] = tau
        row[self._f_v] = sent
        end = timer()
        row[self._i_cycle] = (end - t_start) * 1e6
        row[self._i_read] = (t_read - t_start) * 1e6
        row[self._i_write] = (t_written - t_write) * 1e6
        row[self._i_compute] = ((end - t_start) - (t_read - t_start) - (t_written - t_write)) * 1e6
        safety = loop.safety
        if end - t_start > self._period or safety._consecutive:  # else check_timing is a no-op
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
        safety._q_last = self._state.q_prev.copy()  # the last reading, kept in the state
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
            safety._residual_last = None if st.first[0] else st.residual.copy()
            safety.check_consistency(o.residual, t)
        if o.reach_d_ok[0] == 0.0:
            loop._desired_joints(loop.trajectory.pose(t))  # raises the named trip
        if o.following_alarm[0] != 0.0:
            safety.check_following(o.following, t)
        if not self.hybrid and o.volts_ok[0] == 0.0:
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
        from rppm_opt.models import Pose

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

    # -- the hybrid's Python part --------------------------------------------------------
    def _set_pair(self) -> None:
        """The solver's warm facet (its spanning joints) as the cycle function's input."""
        ctrl = self.loop.controller
        pair = _warm_span(ctrl.solver) if self._solver_facet else None
        if pair == self._pair_seen:
            return
        n = len(self.loop.robot.actuated)
        facet = self._in.facet
        facet[:] = 0.0
        if pair is not None:
            facet[pair[0]] = 1.0
            if len(pair) > 1:
                facet[n + pair[1]] = 1.0
            facet[2 * n] = 1.0
        self._pair_seen = pair

    def _hybrid_step(self, t: float, row: np.ndarray, t_ctrl: float):
        """The logged extras, faults and command of the hybrid: a warm hit needs no more than
        its extras; otherwise the solver, the law alone and the fault policy."""
        ctrl: HybridController = self.loop.controller
        o = self._out
        self._missed = False
        if o.hybrid_ok[0] == 1.0 and not self._faults_live:
            row[self._f_extras] = o.extras
            ctrl._pinv = None
            ctrl._started = True
            if self._solver_facet and o.w_nonzero[0] != 0.0:
                ctrl.solver.warm_hits += 1
            row[self._i_dist_us] = row[self._i_hybrid_us] = (time.perf_counter() - t_ctrl) * 1e6
            return o.tau, o.volts
        x = ctrl._extras  # logged once the cycle has its command, as the Python cycle does
        x[:] = o.extras
        faults: set[str] = set()
        out = o
        if o.dist_hit[0] == 1.0:
            ctrl._pinv = None
            x[X["dist_solve_us"]] = (time.perf_counter() - t_ctrl) * 1e6
            if self._solver_facet and o.w_nonzero[0] != 0.0:
                ctrl.solver.warm_hits += 1
        else:
            out = self._miss(ctrl, x, faults)
        if o.stale[0] != 0.0:
            faults.add("load_cell_dropout")
            ctrl._last_error = "a load-cell channel has stopped changing (dropout)"
        ctrl._started = True
        ctrl._record_faults(faults, t)
        self._faults_live = any(ctrl._fault_run.values())
        x[X["hybrid_us"]] = (time.perf_counter() - t_ctrl) * 1e6
        if not np.isfinite(out.volts).all():
            raise SafetyTripError("nonfinite_command", f"controller voltages {out.volts}")
        row[self._f_extras] = x
        return out.tau, out.volts

    def _miss(self, ctrl: HybridController, x: np.ndarray, faults: set) -> _Names:
        """The cycles the fused check does not answer: the solver, then the law alone."""
        robot, o = self.loop.robot, self._out
        n, m = len(robot.actuated), ctrl.m
        A_ok, pinv_ok = o.A_ok[0] == 1.0, o.pinv_ok[0] == 1.0
        for name in ("dist_solve_us", "dist_status", "dist_ratio", "dist_scale"):
            x[X[name]] = np.nan  # the solver's figures, where it gives them
        if not A_ok:  # the reason, as the Python cycle gives it
            try:
                robot._check_reach(o.pose, o.cos_t2)
                robot._check_singular(o.pose, o.relative_arms)
            except RPPMError as exc:
                ctrl._last_error = f"no wrench matrix at {tuple(o.pose)}: {exc}"
        ctrl._pinv = o.pinv.reshape(n, m, order="F").copy() if pinv_ok else None
        A = o.A.reshape(m, n, order="F").copy() if A_ok else None
        fault = ctrl._distribute(A, self._desired.wrench.copy(), x)
        if fault is not None:
            faults.add(fault)
        self._set_pair()
        out = self._law(ctrl, pinv_ok)
        x[ctrl._cols["tau_des"]] = out.tau_des
        x[ctrl._cols["tau_force"]] = out.tau_force
        self._missed = True
        return out

    def _law(self, ctrl: HybridController, internal_on: bool) -> _Names:
        """The law alone, for a cycle whose distribution the solver answered."""
        li, o, st = self.law.inputs, self.f.outputs, self._state
        li["tau_dist"][:] = ctrl._tau_des
        for name in ("A", "pinv", "e", "edot", "rate", "tau_sensed"):
            li[name][:] = o[name]
        li["force_integral"][:] = st.force_integral
        li["use_force"][0] = 1.0 - o["stale"][0]
        li["start"][0] = st.start[0]
        li["tau_ff"][:] = self._desired.tau_ff
        li["internal_on"][0] = 1.0 if internal_on else 0.0
        self.law()
        return self._law_out
