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
(:mod:`rppm_opt.runtime.codegen`), the form a hard real-time target would run.

What the fused function computes, for readings ``q`` and the previous pose ``p_0``:

- the tracking FDS as a fixed number of Gauss-Newton steps
  ``[$'*] [$'*]^T dp = [$'*] r`` (``r`` the wrapped residual of the actuated joints), each
  step taken only while the iteration is live, with a ``converged`` flag that reproduces
  :class:`~rppm_opt.models.tracking.TrackingFDS` exactly (a step below ``step_tol`` ends it;
  out of reach, singular, a jump or a non-finite step fails it). On a miss the loop calls
  the exact fallback (``robot.fk_nearest``) and evaluates again with the pose fixed;
- every joint at that pose (IDS), the margins of the joint-travel check, the filtered joint
  rates, the wrist forces on global axes;
- the desired joints (IDS of the desired pose, kept continuous with the previous ones) and
  their finite-difference rates;
- the controller law, with the model's feed-forward torque ``tau_ff`` and the low-passed
  desired rate under ``feedforward="model"`` (the trajectory's table supplies tau_ff per
  cycle, an input of the function): PID
  (:class:`~rppm_opt.runtime.control.PIDController`), or the hybrid law
  (:class:`~rppm_opt.runtime.hybrid.HybridController`): the wrench matrix, its
  pseudo-inverse, the sensed joint torques from the cells (the torque map), the warm facet
  check of the min-max distribution (the previous cycle's spanning joints, given as one-hot
  vectors; see :mod:`rppm_opt.problems.solver`), the force integral and the motor law.

What stays in Python: the machine's read and write, the safety checks (the fused function
gives their inputs: the travel margins, the reach of the desired pose), the log, the FDS
fallback, and for the hybrid the wrench profile, the load-cell dropout counter, the
fault policy and the distribution solver on a warm-facet miss (about one cycle in a
hundred), after which a second, small function (the law alone) finishes the cycle.

The fused cycle gives the same commands as the step-by-step cycle (``fused=False``) to
rounding (``tests/runtime/test_cycle.py`` compares them over a run).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.errors import RPPMError, SafetyTripError
from rppm_opt.problems._minmax import COPLANAR_COS, RANGE_RTOL
from rppm_opt.problems.distribution import CHECK_RTOL, Status
from rppm_opt.problems.solver import DistributionSolver
from rppm_opt.runtime.control import PIDController
from rppm_opt.runtime.hybrid import STATUS_CODES, X_WRENCH_D, X_WRENCH_M, HybridController, X

__all__ = ["CycleFunction", "FusedCycle", "build_cycle", "supports_fused"]

_TWO_PI = 2.0 * math.pi
_OPTIMAL = STATUS_CODES[Status.OPTIMAL]


def _wrap(a):
    """Angle(s) wrapped to [-pi, pi) (symbolic :func:`~rppm_opt.models.geometry.wrap_angle`)."""
    return a - _TWO_PI * ca.floor((a + math.pi) / _TWO_PI)


def _clip(x, bound: float):
    return ca.fmin(ca.fmax(x, -bound), bound)


def _or(a, b):
    return ca.fmax(a, b)


def supports_fused(controller) -> bool:
    """True when ``controller``'s law can be fused: a PID or hybrid controller whose
    per-cycle ``compute`` is the library's own (a subclass that overrides it is run by the
    step-by-step cycle, so its override is honoured)."""
    if isinstance(controller, HybridController):
        return type(controller).compute is HybridController.compute
    if isinstance(controller, PIDController):
        return type(controller).compute is PIDController.compute
    return False


class CycleFunction:
    """A :class:`casadi.Function` of vectors evaluated through preallocated buffers.

    ``inputs[name]`` and ``outputs[name]`` are the flat float64 arrays the function reads
    and writes (matrices column-major); write the inputs in place, call, read the outputs.
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self.buffer, self._eval = function.buffer()
        self.inputs: dict[str, np.ndarray] = {}
        self.outputs: dict[str, np.ndarray] = {}
        for i in range(function.n_in()):
            a = np.zeros(function.nnz_in(i))
            self.buffer.set_arg(i, a)
            self.inputs[function.name_in(i)] = a
        for i in range(function.n_out()):
            a = np.zeros(function.nnz_out(i))
            self.buffer.set_res(i, a)
            self.outputs[function.name_out(i)] = a

    def __call__(self) -> None:
        self._eval()


class _Names:
    """A dict's values as attributes (one attribute load instead of a hash lookup)."""

    def __init__(self, d: dict) -> None:
        self.__dict__.update(d)


@dataclass
class _Built:
    """The symbolic cycle of one robot and controller: the functions and their options."""

    cycle: ca.Function
    law: ca.Function | None


# --------------------------------------------------------------------------- building
def build_cycle(loop) -> _Built:
    """The fused cycle function (and the hybrid's law-only function) of ``loop``.

    Args:
        loop: a :class:`~rppm_opt.runtime.loop.ControlLoop` whose controller is configured.
    """
    robot, ctrl, fds = loop.robot, loop.controller, loop.fds
    n = len(robot.actuated)
    nb = len(robot.branches)
    planar = robot.mechanism != "5bar"
    dof = robot.dof
    period = float(loop.period)
    F = robot.functions
    ik, wm, tmap, points = (
        F.ik.function,
        F.wrench_matrix.function,
        F.torque_map.function,
        F.points.function,
    )
    keep = [k for k in range(3 * nb) if planar or k % 3 != 2]  # the 5-bar has no wrists
    act = [int(i) for i in fds.idx]
    cols = list(robot._columns)
    sing_tol = robot.singular_tol

    sym = ca.SX.sym
    q, near, fixed = sym("q", n), sym("near", 3), sym("fixed")
    q_prev, qdot = sym("q_prev", n), sym("qdot", n)
    pose_d, qd_prev, first = sym("pose_d", 3), sym("qd_prev", n), sym("first")
    cells, tau_ff = sym("cells", 2 * nb), sym("tau_ff", n)

    def joints_at(p):
        qa, c2 = ik(p)
        return qa[keep], c2

    def reach_bad(c2):
        return ca.mmax(ca.fabs(c2)) > 1.0 + 1e-12

    # tracking FDS: the TrackingFDS iteration, unrolled, each step taken while live
    p = near
    done, bad, iters = ca.SX(0), ca.SX(0), ca.SX(0)
    live_gate = 1 - fixed
    for _ in range(fds.max_iter - 1):
        joints, c2 = joints_at(p)
        a, rel, _ = wm(p)
        r = _wrap(joints[act] - q)
        dp = ca.solve(a @ a.T, a @ r)
        size = ca.fabs(dp[0]) + ca.fabs(dp[1])
        if dof == 3:
            size = size + ca.fabs(dp[2]) * fds.scale
        live = live_gate * (1 - done) * (1 - bad)
        sing = 1 - (ca.mmin(ca.fabs(rel[cols])) >= sing_tol)
        fail = _or(_or(reach_bad(c2), sing), 1 - (size <= fds.jump))
        bad = _or(bad, live * fail)
        take = live * (1 - fail)
        p_next = ca.vertcat(p[:dof] - dp, p[dof:]) if dof < 3 else p - dp
        p = ca.if_else(take, p_next, p)
        iters = iters + take
        done = _or(done, take * (size <= fds.step_tol))
    joints, c2 = joints_at(p)
    reach_ok = 1 - reach_bad(c2)
    converged = done * (1 - bad) * reach_ok

    # travel margins: |wrap(q - centre)| - half width, negative inside a blocked arc
    names, centres, halves = loop.limits._arrays
    jidx = [robot.joints.index(nm) for nm in names]
    margins = ca.vertcat(
        *[ca.fabs(_wrap(joints[i] - c)) - h for i, c, h in zip(jidx, centres, halves, strict=True)]
    )
    margin_min = ca.mmin(margins) if margins.numel() else ca.SX(1.0)

    # joint rates, wrist forces on global axes, desired joints and rates
    qdot_new = qdot + loop.alpha * ((q - q_prev) / period - qdot)
    phi = p[2] if planar else ca.SX(0)
    cph, sph = ca.cos(phi), ca.sin(phi)
    cell_rows = ca.reshape(cells, 2, nb).T  # (nb, 2), rows (a, b)
    f = cell_rows @ ca.blockcat([[cph, sph], [-sph, cph]]) if planar else cell_rows
    qd_raw, c2_d = joints_at(pose_d)
    qd = qd_prev + _wrap(qd_raw[act] - qd_prev)
    qdotd = ca.if_else(first, ca.SX.zeros(n), (qd - qd_prev) / period)
    model = ctrl.feedforward == "model"
    rate_d = sym("rate_d", n)  # model feed-forward: the desired rate, low-passed as measured
    rate_d_new = rate_d + ctrl._alpha * (qdotd - rate_d) if model else qdotd
    e, edot = qd - q, rate_d_new - qdot_new
    tau_ff_used = tau_ff if model else ca.SX.zeros(n)  # it enters only under "model"

    ins = {
        "q": q, "near": near, "fixed": fixed, "q_prev": q_prev, "qdot": qdot,
        "pose_d": pose_d, "qd_prev": qd_prev, "first": first, "cells": cells, "tau_ff": tau_ff,
        "rate_d": rate_d,
    }  # fmt: skip
    outs = {
        "pose": ca.vertcat(p[0], p[1], phi), "converged": converged, "reach_ok": reach_ok,
        "iterations": iters, "joints": joints, "cos_t2": c2, "margin_min": margin_min,
        "qdot_new": qdot_new, "f": ca.reshape(f.T, 2 * nb, 1), "qd": qd, "qdotd": qdotd,
        "reach_d_ok": 1 - reach_bad(c2_d), "residual": _wrap(joints[act] - q), "following": e,
        "rate_d_new": rate_d_new,
    }  # fmt: skip
    rate = qdot_new if ctrl.feedforward == "measured" else qdotd
    law_fn = None
    if isinstance(ctrl, HybridController):
        law_fn = _hybrid_symbols(
            loop, ins, outs, p, f, e, edot, rate, tau_ff_used, tmap, points, wm
        )
    else:
        _pid_symbols(ctrl, ins, outs, e, edot, rate, tau_ff_used)
    # one evaluation of each shared subexpression (the final pose's IDS, wrench matrix, ...)
    values = ca.cse([ca.densify(v) for v in outs.values()])
    cycle = ca.Function(
        f"rppm_cycle_{ctrl.name}", list(ins.values()), values, list(ins), list(outs)
    )
    return _Built(cycle, law_fn)


def _pid_symbols(ctrl: PIDController, ins, outs, e, edot, rate, tau_ff) -> None:
    """The PID law (:meth:`PIDController.position_torque`) and the motor law, symbolic."""
    g, law = ctrl.gains, ctrl.law
    n = e.numel()
    integral = ca.SX.sym("integral", n)
    ins["integral"] = integral
    integral_new = _clip(integral + e * ctrl.period, float(ctrl._ilim)) if g.ki else integral
    tau = g.kp * e + g.kv * edot + g.ki * integral_new + tau_ff
    outs["integral_new"] = integral_new
    outs["tau"] = tau
    outs["volts"] = law.volts_per_rad_s * rate + law.volts_per_nm * tau


def _hybrid_symbols(loop, ins, outs, p, f, e, edot, rate, tau_ff, tmap, points, wm):
    """The hybrid's wrench matrix, sensed torques, warm facet check and law, symbolic.

    Returns the law-only function (distribution torques in, command out) for the cycles
    whose distribution the solver answers in Python.
    """
    ctrl: HybridController = loop.controller
    robot = loop.robot
    n, m = len(robot.actuated), ctrl.m
    nb = len(robot.branches)
    planar = ctrl.planar
    sym = ca.SX.sym
    wrench, cell_zero = sym("wrench", m), sym("cell_zero", 2 * nb)
    e_i, e_j, has_pair = sym("e_i", n), sym("e_j", n), sym("has_pair")
    force_integral, use_force, start = sym("force_integral", n), sym("use_force"), sym("start")
    ins.update(
        wrench=wrench, cell_zero=cell_zero, e_i=e_i, e_j=e_j, has_pair=has_pair,
        force_integral=force_integral, use_force=use_force, start=start,
    )  # fmt: skip
    pose = ca.vertcat(p[0], p[1], p[2] if planar else 0.0)
    A, rel, _ = wm(pose)
    pinv = A.T @ ca.inv(A @ A.T)

    # sensed torques from the tared cells (HybridController._tared, sensed_joint_torques)
    zero_rows = ca.reshape(cell_zero, 2, nb).T
    if planar:
        c, s = ca.cos(pose[2]), ca.sin(pose[2])
        f_t = f - zero_rows @ ca.blockcat([[c, s], [-s, c]])
    else:
        f_t = f - zero_rows
    M, _ = tmap(pose)
    tau_sensed = (M @ ca.reshape(f_t.T, 2 * nb, 1))[list(robot._columns)]
    fsum = ca.sum1(f_t).T
    if planar:
        w = points(pose)[1] - ca.repmat(pose[:2].T, nb, 1)
        wrench_m = ca.vertcat(fsum, ca.sum1(w[:, 0] * f_t[:, 1] - w[:, 1] * f_t[:, 0]))
    else:
        wrench_m = fsum

    tau_facet, s_facet, ok_facet = _facet_symbols(ctrl, A, wrench, e_i, e_j)
    w_zero = 1
    for k in range(m):
        w_zero = w_zero * (wrench[k] == 0)
    tau_dist = ca.if_else(w_zero, ca.SX.zeros(n), tau_facet)
    hit = _or(w_zero, has_pair * ok_facet)

    law = _hybrid_law(ctrl, n, m)
    law_out = law(
        tau_dist, ca.reshape(A, m * n, 1), ca.reshape(pinv, n * m, 1), e, edot, rate,
        tau_sensed, force_integral, use_force, start, tau_ff, 1,
    )  # fmt: skip
    outs.update(
        A=ca.reshape(A, m * n, 1), relative_arms=rel, pinv=ca.reshape(pinv, n * m, 1),
        tau_sensed=tau_sensed, wrench_m=wrench_m, pinv_peak=ca.mmax(ca.fabs(pinv @ wrench)),
        hit=hit, facet_ratio=ca.if_else(w_zero, 0.0, s_facet), e=e, edot=edot, rate=rate,
        A_ok=outs["reach_ok"] * (ca.mmin(ca.fabs(rel[list(robot._columns)])) >= robot.singular_tol),
        pinv_ok=ca.mmin(ca.fabs(pinv) < ca.inf),
    )  # fmt: skip
    for name, value in zip(law.name_out(), law_out, strict=True):
        outs[name] = value
    return law


def _hybrid_law(ctrl: HybridController, n: int, m: int) -> ca.Function:
    """``HybridController.compute``'s law from the distribution's torques to the volts."""
    g, law = ctrl.hybrid_gains, ctrl.law
    sym = ca.SX.sym
    tau_dist, A_v, pinv_v = sym("tau_dist", n), sym("A", m * n), sym("pinv", n * m)
    e, edot, rate, tau_sensed = sym("e", n), sym("edot", n), sym("rate", n), sym("tau_sensed", n)
    fi, use_force, start = sym("force_integral", n), sym("use_force"), sym("start")
    tau_ff, internal_on = sym("tau_ff", n), sym("internal_on")
    A, pinv = ca.reshape(A_v, m, n), ca.reshape(pinv_v, n, m)
    tau_des = tau_dist
    if ctrl.internal is not None:
        t_int = ca.DM(ctrl.internal)
        tau_des = tau_des + internal_on * (t_int - pinv @ (A @ t_int))
    err = tau_des - tau_sensed
    if ctrl.force_space == "internal":
        err = err - pinv @ (A @ err)
    flim = float(ctrl._flim)
    fi_new = ca.if_else(use_force, _clip(fi + err, flim), fi)
    pd = g.kp * e + g.kv * edot + 0.0 * fi  # the PD of PIDController with Ki = 0
    if g.kf > 0.0:
        st = -pd
        if ctrl.force_space == "internal":
            st = st - pinv @ (A @ st)
        fi_new = ca.if_else(start, _clip(st / g.kf, flim), fi_new)
    force_term = g.kf * fi_new
    if ctrl.force_space == "internal":
        force_term = force_term + tau_des
    tau = pd + force_term
    if ctrl.feedforward == "model":  # added last, as PIDController.command does
        tau = tau + tau_ff
    volts = law.volts_per_rad_s * rate + law.volts_per_nm * tau
    return ca.Function(
        f"rppm_law_{ctrl.name}",
        [tau_dist, A_v, pinv_v, e, edot, rate, tau_sensed, fi, use_force, start, tau_ff,
         internal_on],
        [tau_des, fi_new, force_term, tau, volts],
        ["tau_dist", "A", "pinv", "e", "edot", "rate", "tau_sensed", "force_integral",
         "use_force", "start", "tau_ff", "internal_on"],
        ["tau_des", "force_integral_new", "tau_force", "tau", "volts"],
    )  # fmt: skip


def _facet_symbols(ctrl: HybridController, A, w, e_i, e_j):
    """The warm facet check of the min-max solver (:func:`rppm_opt.problems._minmax.warm_answer`).

    The spanning joints come in as one-hot vectors ``e_i``, ``e_j`` (``e_j`` unused for a
    2-row matrix). Returns the torques, the ratio ``s`` and the flag ``ok`` that the facet
    is still optimal: the same tests and tolerances as the solver's warm answer (another
    column in the facet plane, a facet that does not face ``w``, a spanning joint out of
    its range: not ok), and ``s <= 1``, since a wrench beyond reach goes to the solver for
    its status and scaling. Locked joints (``lo = hi``) carry no torque; zero columns none.
    """
    lim = ctrl.torque_limits
    lo, hi = lim.lo.tolist(), lim.hi.tolist()
    n, m = len(lo), A.shape[0]
    if ctrl.method != "minmax":
        return ca.SX.zeros(n), ca.SX(0), ca.SX(0)
    moving = [k for k in range(n) if hi[k] > lo[k]]
    span = e_i + e_j if m == 3 else e_i
    a = A @ e_i
    if m == 3:
        b = A @ e_j
        nvec = ca.cross(a, b)
    else:
        nvec = ca.vertcat(-a[1], a[0])
    nw = ca.dot(nvec, w)
    flip = ca.if_else(nw < 0, -1.0, 1.0)
    nvec, nw = flip * nvec, flip * nw
    nn = ca.dot(nvec, nvec)
    cop = COPLANAR_COS * COPLANAR_COS * nn
    h, degenerate = ca.SX(0), ca.SX(0)
    proj = {}
    for k in moving:
        ck = A[:, k]
        pk = ca.dot(nvec, ck)
        cc = ca.dot(ck, ck)
        live = (1 - span[k]) * (cc != 0)
        proj[k] = (pk, live)
        degenerate = _or(degenerate, live * (pk * pk <= cop * cc))
        h = h + live * ca.if_else(pk > 0, hi[k] * pk, lo[k] * pk)
    s = nw / h
    tau_off = ca.SX.zeros(n)
    for k, (pk, live) in proj.items():
        tau_off[k] = live * s * ca.if_else(pk > 0, hi[k], lo[k])
    r = w - A @ tau_off
    tol = RANGE_RTOL * s * max(max(hi[k] for k in moving), -min(lo[k] for k in moving))
    ok = (1 - degenerate) * (h > 0) * (s <= 1.0 + CHECK_RTOL)
    if m == 3:
        alpha = flip * ca.dot(ca.cross(r, b), nvec) / nn
        beta = flip * ca.dot(ca.cross(a, r), nvec) / nn
        free = [(e_i, alpha), (e_j, beta)]
    else:
        free = [(e_i, ca.dot(a, r) / ca.dot(a, a))]
    tau = tau_off
    for e_k, t in free:
        hi_k, lo_k = s * ca.dot(e_k, ca.DM(hi)), s * ca.dot(e_k, ca.DM(lo))
        ok = ok * (t <= hi_k + tol) * (t >= lo_k - tol)
        tau = tau + e_k * ca.fmin(ca.fmax(t, lo_k), hi_k)
    return tau, s, ok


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
    """

    def __init__(self, loop, backend: str = "casadi") -> None:
        from rppm_opt.runtime import codegen

        self.loop = loop
        ctrl = loop.controller
        self.hybrid = isinstance(ctrl, HybridController)
        built = _cached_build(loop)
        self.symbolic = built
        self.backend = "casadi"
        cycle_fn, law_fn = built.cycle, built.law
        if backend in ("c", "auto"):
            loaded = codegen.load([f for f in (cycle_fn, law_fn) if f is not None])
            if loaded is not None:
                cycle_fn = loaded[0]
                law_fn = loaded[1] if law_fn is not None else None
                self.backend = "c"
        elif backend != "casadi":
            raise ValueError(f"backend must be 'casadi', 'c' or 'auto', not {backend!r}")
        self.f = CycleFunction(cycle_fn)
        self.law = CycleFunction(law_fn) if law_fn is not None else None
        # attribute access to the buffers and the log's fields: the cycle looks nothing up
        self._in = _Names(self.f.inputs)
        self._out = _Names(self.f.outputs)
        self._cols = _Names(loop.log.fields)
        self._integral = getattr(ctrl, "integral", None)
        i = self.f.inputs
        i["near"][:] = loop.last_pose
        loop.last_pose = i["near"]  # the FDS seed lives in the buffer from now on
        i["q_prev"][:] = loop.q_prev
        i["qdot"][:] = loop.qdot
        i["qd_prev"][:] = loop.qd_prev
        self.model = ctrl.feedforward == "model"
        i["rate_d"][:] = getattr(ctrl, "_rate_d", 0.0)
        self.fallbacks = 0
        if self.hybrid:
            self._prepare_hybrid(ctrl)
        else:
            i["integral"][:] = ctrl.integral

    def _prepare_hybrid(self, ctrl: HybridController) -> None:
        i = self.f.inputs
        i["cell_zero"][:] = ctrl.cell_zero.ravel()
        i["force_integral"][:] = ctrl.force_integral
        self._solver_facet = (
            isinstance(ctrl.solver, DistributionSolver)
            and ctrl.solver.backend == "zonotope"
            and ctrl.method == "minmax"
        )
        self._pair_seen = None
        self._law_out = _Names(self.law.outputs)
        self._x_sensed = ctrl._cols["tau_sensed"]
        self._x_des = ctrl._cols["tau_des"]
        self._x_force = ctrl._cols["tau_force"]

    # -- per cycle ---------------------------------------------------------------------
    def step(self, k: int) -> None:
        """One control cycle (same reads, checks, log and writes as the Python cycle)."""
        loop = self.loop
        timer = loop.timer
        t_start = timer()
        m, log = loop.machine, loop.log
        row = log.data[k]
        r = m.read()
        t_read = timer()
        t = r.t - loop.t0
        loop._log_reading(row, t, r)
        log.rows = k + 1
        loop.safety.check_reading(r)

        i, o = self._in, self._out
        i.q[:] = r.q
        i.cells[:] = r.cell_forces.ravel()
        pose_d = loop.trajectory.pose(t)
        pd_in = i.pose_d
        pd_in[0], pd_in[1], pd_in[2] = pose_d.x, pose_d.y, pose_d.phi
        i.first[0] = 1.0 if k == 0 else 0.0
        ff = loop.trajectory.feedforward(t) if self.model else None
        if self.model:
            if ff is None:
                raise ValueError(
                    "feedforward='model' needs Desired.tau_ff from the trajectory: use "
                    "simulate(..., feedforward='model') or a ModelFeedforward trajectory"
                )
            i.tau_ff[:] = ff[0]
        if self.hybrid:
            t_ctrl = time.perf_counter()
            self._hybrid_inputs(t, r.cell_forces, None if ff is None else ff[1])
        i.fixed[0] = 0.0
        self.f()
        if o.converged[0] == 0.0:
            self._fallback(r.q)
        c = self._cols  # logged before the checks: a trip leaves this cycle's values
        row[c.pose] = o.pose
        row[c.f] = o.f
        row[c.qdot] = o.qdot_new
        row[c.pose_d] = pd_in
        if not loop.planar:
            row[c.pose_d.stop - 1] = 0.0
        row[c.qd] = o.qd
        row[c.qdotd] = o.qdotd
        if o.reach_d_ok[0] == 0.0:
            loop._desired_joints(pose_d)  # raises the named trip
        if o.margin_min[0] < 0.0:
            joints = dict(zip(loop.joint_names, o.joints.tolist(), strict=True))
            loop.safety.check_joints(joints)
        if loop.redundant_sensing:
            loop.safety.check_consistency(o.residual, t)
        loop.safety.check_following(o.following, t)

        if self.hybrid:
            self._hybrid_finish(t, row, t_ctrl)
            tau, volts = self._tau, self._volts
        else:
            tau, volts = o.tau, o.volts
            i.integral[:] = o.integral_new
            self._integral[:] = o.integral_new
        if not np.isfinite(volts).all():
            raise SafetyTripError("nonfinite_command", f"controller voltages {volts}")
        t_write = timer()
        sent = m.write(volts)
        t_written = timer()

        # state for the next cycle, then the log
        i.near[:] = o.pose
        i.q_prev[:] = r.q
        i.qdot[:] = o.qdot_new
        i.qd_prev[:] = o.qd
        if self.model:
            i.rate_d[:] = o.rate_d_new
            loop.controller._rate_d[:] = o.rate_d_new
        c = self._cols
        row[c.tau] = tau
        row[c.v] = sent
        if self.hybrid:
            row[c.extras] = self.extras
        loop._log_times(row, k, t_start, t_read, t_write, t_written)

    def _fallback(self, q: np.ndarray) -> None:
        """The tracker missed: the exact nearest solution, then the cycle at that pose."""
        loop, i, o = self.loop, self.f.inputs, self.f.outputs
        self.fallbacks += 1
        loop.fds.fallbacks += 1
        robot = loop.robot
        sensed = dict(zip(robot.actuated, q.tolist(), strict=True))
        from rppm_opt.models import Pose

        try:
            pose = robot.fk_nearest(sensed, Pose(*i["near"]), tol=loop.fds.fallback_tol)
        except RPPMError as exc:
            raise SafetyTripError(
                "fds_failure", f"no forward solution near {tuple(i['near'])}: {exc}"
            ) from exc
        i["near"][:] = (pose.x, pose.y, pose.phi)
        i["fixed"][0] = 1.0
        self.f()
        if o["reach_ok"][0] == 0.0:
            try:
                robot.ik_array(i["near"])
            except RPPMError as exc:
                raise SafetyTripError("fds_failure", str(exc)) from exc

    # -- the hybrid's Python part --------------------------------------------------------
    def _hybrid_inputs(self, t: float, cells: np.ndarray, wrench_ff) -> None:
        ctrl: HybridController = self.loop.controller
        i = self._in
        x = ctrl._extras
        x[:] = np.nan
        wrench = ctrl._profile.sample(t, ctrl._wrench)
        if wrench_ff is not None:
            wrench = wrench + wrench_ff  # the platform's own inertia, felt by the cells
        x[X_WRENCH_D][: ctrl.m] = wrench
        i.wrench[:] = wrench
        stale = ctrl._cells_stale_at(cells.ravel())
        self._stale = stale
        i.use_force[0] = 0.0 if stale else 1.0
        i.start[0] = 0.0 if ctrl._started else 1.0
        pair = _warm_span(ctrl.solver) if self._solver_facet else None
        if pair != self._pair_seen:
            i.e_i[:] = 0.0
            i.e_j[:] = 0.0
            if pair is not None:
                i.e_i[pair[0]] = 1.0
                if len(pair) > 1:
                    i.e_j[pair[1]] = 1.0
            i.has_pair[0] = 1.0 if pair is not None else 0.0
            self._pair_seen = pair

    def _hybrid_finish(self, t: float, row: np.ndarray, t_ctrl: float) -> None:
        """Distribution (warm hit or the solver), faults, state and the extras."""
        ctrl: HybridController = self.loop.controller
        i, o = self._in, self._out
        x = ctrl._extras
        faults = set()
        A_ok = o.A_ok[0] == 1.0
        pinv_ok = A_ok and o.pinv_ok[0] == 1.0
        out = o
        if pinv_ok and o.hit[0] == 1.0:
            ctrl._pinv = None  # set on the cycles that need it (the solver's fallback)
            x[X["dist_solve_us"]] = (time.perf_counter() - t_ctrl) * 1e6
            x[X["dist_status"]] = _OPTIMAL
            x[X["dist_ratio"]] = o.facet_ratio[0]
            x[X["dist_scale"]] = 1.0
            if self._solver_facet and i.wrench.any():
                ctrl.solver.warm_hits += 1
        else:
            out = self._miss(ctrl, A_ok, pinv_ok, faults)
        ctrl._tau_des[:] = out.tau_des
        if pinv_ok and ctrl.method != "pinv":
            x[X["pinv_peak_nm"]] = o.pinv_peak[0]
        if self._stale:
            faults.add("load_cell_dropout")
            ctrl._last_error = "a load-cell channel has stopped changing (dropout)"
        else:
            x[self._x_sensed] = o.tau_sensed
            x[X_WRENCH_M][: ctrl.m] = o.wrench_m
        ctrl._started = True
        i.force_integral[:] = out.force_integral_new
        ctrl.force_integral[:] = out.force_integral_new
        x[self._x_des] = out.tau_des
        x[self._x_force] = out.tau_force
        ctrl._record_faults(faults, t)
        self._tau, self._volts = out.tau, out.volts
        x[X["hybrid_us"]] = (time.perf_counter() - t_ctrl) * 1e6
        self.extras = x

    def _miss(self, ctrl: HybridController, A_ok: bool, pinv_ok: bool, faults: set) -> _Names:
        """The cycles the fused check does not answer: the solver, then the law alone."""
        robot, o = self.loop.robot, self._out
        n, m = len(robot.actuated), ctrl.m
        if not A_ok:  # the reason, as the Python cycle gives it
            try:
                robot._check_reach(o.pose, o.cos_t2)
                robot._check_singular(o.pose, o.relative_arms)
            except RPPMError as exc:
                ctrl._last_error = f"no wrench matrix at {tuple(o.pose)}: {exc}"
        ctrl._pinv = o.pinv.reshape(n, m, order="F").copy() if pinv_ok else None
        A = o.A.reshape(m, n, order="F").copy() if A_ok else None
        fault = ctrl._distribute(A, self._in.wrench.copy(), ctrl._extras)
        if fault is not None:
            faults.add(fault)
        return self._law(ctrl, pinv_ok)

    def _law(self, ctrl: HybridController, internal_on: bool) -> _Names:
        """The law alone, for a cycle whose distribution the solver answered."""
        li, o = self.law.inputs, self.f.outputs
        li["tau_dist"][:] = ctrl._tau_des
        for name in ("A", "pinv", "e", "edot", "rate", "tau_sensed"):
            li[name][:] = o[name]
        i = self.f.inputs
        for name in ("force_integral", "use_force", "start", "tau_ff"):
            li[name][:] = i[name]
        li["internal_on"][0] = 1.0 if internal_on else 0.0
        self.law()
        return self._law_out


# --------------------------------------------------------------------------- cache
_BUILT: dict[tuple, _Built] = {}


def _cache_key(loop) -> tuple:
    robot, ctrl, lim, fds = loop.robot, loop.controller, loop.limits, loop.fds
    g = robot.geometry
    common = (
        repr(robot), robot.singular_tol, g.bases.tobytes(), g.links.tobytes(),
        g.wrist_offsets.tobytes(), loop.period, loop.alpha, ctrl.name, ctrl.feedforward,
        repr(ctrl.law), repr(lim.blocked), fds.max_iter, fds.step_tol, fds.jump, fds.scale,
        float(ctrl._alpha),
    )  # fmt: skip
    if isinstance(ctrl, HybridController):
        return (
            *common, repr(ctrl.hybrid_gains), ctrl.method, ctrl.force_space,
            None if ctrl.internal is None else tuple(ctrl.internal.tolist()),
            tuple(ctrl.torque_limits.lo.tolist()), tuple(ctrl.torque_limits.hi.tolist()),
        )  # fmt: skip
    return (*common, repr(ctrl.gains), ctrl.period, float(ctrl._ilim))


def _cached_build(loop) -> _Built:
    """:func:`build_cycle` once per robot and configuration (building takes ~0.1 s)."""
    key = _cache_key(loop)
    built = _BUILT.get(key)
    if built is None:
        built = build_cycle(loop)
        _BUILT[key] = built
    return built
