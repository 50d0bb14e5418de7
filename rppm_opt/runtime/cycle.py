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
  (:class:`~rppm_opt.runtime.control.PIDController`), or the hybrid law
  (:class:`~rppm_opt.runtime.hybrid.HybridController`): the wrench matrix, its
  pseudo-inverse, the load-cell dropout counter, the sensed joint torques from the cells
  (the torque map), the warm facet check of the min-max distribution (the previous
  cycle's spanning joints, given as one-hot vectors; see :mod:`rppm_opt.problems.solver`),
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
show (:meth:`~rppm_opt.runtime.sim.SimulatedMachine.latch_times`); a cycle looks its row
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

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.errors import RPPMError, SafetyTripError
from rppm_opt.problems._minmax import COPLANAR_COS, RANGE_RTOL
from rppm_opt.problems.distribution import CHECK_RTOL, Status
from rppm_opt.problems.solver import DistributionSolver
from rppm_opt.runtime.calibration import SATURATION_MARGIN_V
from rppm_opt.runtime.control import PIDController
from rppm_opt.runtime.hybrid import (
    STATUS_CODES,
    X_WRENCH_D,
    X_WRENCH_M,
    HybridController,
    PinvSolver,
    X,
)
from rppm_opt.runtime.trajectory import Trajectory

__all__ = ["CycleFunction", "FusedCycle", "build_cycle", "supports_fused"]

_TWO_PI = 2.0 * math.pi
_OPTIMAL = STATUS_CODES[Status.OPTIMAL]

#: Tracking FDS steps inside the cycle function: one from the last pose and one that
#: confirms it settled cover nearly every cycle; the rest of ``TrackingFDS.max_iter`` runs
#: in a second function on the rare cycle that needs it (the same iteration, split).
TRACK_STEPS = 2
#: A travel margin below this (rad) sends the cycle to the exact joint check
#: (``JointLimits.first_violation``), so rounding never hides a violation.
MARGIN_FLAG = 1e-9
#: The bounds the cycle function's flags are checked against (its ``params`` input).
_LIMITS = ("saturation_v", "rate_step", "disagreement", "disagreement_step", "following")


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


class _Layout:
    """Named parts of one flat vector (the cycle's state, its desired values, ...)."""

    def __init__(self) -> None:
        self.slices: dict[str, slice] = {}
        self.size = 0

    def add(self, name: str, size: int) -> None:
        self.slices[name] = slice(self.size, self.size + size)
        self.size += size

    def split(self, v) -> dict:
        """The parts of the symbolic vector ``v``."""
        return {k: v[s] for k, s in self.slices.items()}

    def pack(self, parts: dict):
        """The symbolic vector of ``parts`` (every name, in layout order)."""
        return ca.vertcat(*[parts[k] for k in self.slices])

    def views(self, a: np.ndarray) -> _Names:
        """Views of the parts of the array ``a``, as attributes."""
        return _Names({k: a[s] for k, s in self.slices.items()})


@dataclass
class _Built:
    """The symbolic cycle of one robot and controller: its functions and layouts.

    ``cycle`` is the whole cycle; ``law`` the hybrid's law alone (for the cycles whose
    distribution the solver answers); ``track`` the tracking FDS's remaining steps (for
    the rare cycle the steps inside ``cycle`` do not settle). ``log`` pairs a slice of the
    log row with the output that fills it.
    """

    cycle: ca.Function
    law: ca.Function | None
    track: ca.Function | None
    state: _Layout
    desired: _Layout
    params: _Layout
    log: tuple[tuple[slice, str], ...]


# --------------------------------------------------------------------------- building
class _Geometry:
    """The robot's functions the cycle is made of, and the tracking FDS's steps."""

    def __init__(self, loop) -> None:
        robot, fds = loop.robot, loop.fds
        self.planar = robot.mechanism != "5bar"
        self.dof = robot.dof
        F = robot.functions
        self.ik, self.wm = F.ik.function, F.wrench_matrix.function
        self.tmap, self.points = F.torque_map.function, F.points.function
        nb = len(robot.branches)
        self.keep = [k for k in range(3 * nb) if self.planar or k % 3 != 2]  # no 5-bar wrists
        self.act = [int(i) for i in fds.idx]
        self.cols = list(robot._columns)
        self.sing_tol = robot.singular_tol
        self.fds = fds

    def joints_at(self, p):
        qa, c2 = self.ik(p)
        return qa[self.keep], c2

    @staticmethod
    def reach_bad(c2):
        return ca.mmax(ca.fabs(c2)) > 1.0 + 1e-12

    def steps(self, q, p, count: int, gate, done, bad):
        """``count`` Gauss-Newton steps of :class:`~rppm_opt.models.tracking.TrackingFDS`
        from ``p``, each taken while the iteration is live (``gate``, not done, not failed)."""
        fds, dof = self.fds, self.dof
        for _ in range(count):
            joints, c2 = self.joints_at(p)
            a, rel, _ = self.wm(p)
            r = _wrap(joints[self.act] - q)
            dp = ca.solve(a @ a.T, a @ r)
            size = ca.fabs(dp[0]) + ca.fabs(dp[1])
            if dof == 3:
                size = size + ca.fabs(dp[2]) * fds.scale
            live = gate * (1 - done) * (1 - bad)
            sing = 1 - (ca.mmin(ca.fabs(rel[self.cols])) >= self.sing_tol)
            fail = _or(_or(self.reach_bad(c2), sing), 1 - (size <= fds.jump))
            bad = _or(bad, live * fail)
            take = live * (1 - fail)
            p_next = ca.vertcat(p[:dof] - dp, p[dof:]) if dof < 3 else p - dp
            p = ca.if_else(take, p_next, p)
            done = _or(done, take * (size <= fds.step_tol))
        return p, done, bad


def _all_finite(v):
    return ca.mmin(ca.fabs(v) < ca.inf)


def _any_above(v, bound):
    return ca.mmax(v > bound)


def build_cycle(loop) -> _Built:
    """The fused cycle function (with the hybrid's law-only and the tracker's remaining
    steps) of ``loop``.

    Args:
        loop: a :class:`~rppm_opt.runtime.loop.ControlLoop` whose controller is configured.
    """
    robot, ctrl, fds = loop.robot, loop.controller, loop.fds
    geo = _Geometry(loop)
    n, nb = len(robot.actuated), len(robot.branches)
    nc = 2 * nb
    planar = geo.planar
    period = float(loop.period)
    hybrid = isinstance(ctrl, HybridController)
    model = ctrl.feedforward == "model"
    sym = ca.SX.sym

    # the layouts: state carried from cycle to cycle, desired values, parameters
    state = _Layout()
    for name, size in (("near", 3), ("q_prev", n), ("qdot", n), ("qd_prev", n), ("first", 1),
                       ("residual", n), ("rate_d", n)):  # fmt: skip
        state.add(name, size)
    if hybrid:
        for name, size in (("force_integral", n), ("start", 1), ("tau_des", n),
                           ("cells_prev", nc), ("stale", nc)):  # fmt: skip
            state.add(name, size)
    else:
        state.add("integral", n)
    desired = _Layout()
    desired.add("pose_d", 3)
    desired.add("tau_ff", n)
    if hybrid:
        desired.add("wrench", ctrl.m)
    params = _Layout()
    params.add("limits", len(_LIMITS))
    if hybrid:
        params.add("cell_zero", nc)

    q, cells, cell_volts = sym("q", n), sym("cells", nc), sym("cell_volts", nc)
    x_state, x_desired, x_params = (
        sym("state", state.size), sym("desired", desired.size), sym("params", params.size)
    )  # fmt: skip
    fixed = sym("fixed")
    S, D, P = state.split(x_state), desired.split(x_desired), params.split(x_params)
    lim = dict(zip(_LIMITS, ca.vertsplit(P["limits"]), strict=True))
    ins = {"q": q, "cells": cells, "cell_volts": cell_volts, "desired": x_desired,
           "state": x_state, "params": x_params, "fixed": fixed}  # fmt: skip

    # the reading's checks (SafetyMonitor.check_reading): flags, Python names the trip
    reading_alarm = _or(
        _or(1 - _all_finite(q), 1 - _all_finite(cell_volts)),
        _or(
            ca.mmax(ca.fabs(cell_volts) >= lim["saturation_v"]),
            _any_above(ca.fabs(_wrap(q - S["q_prev"])), lim["rate_step"]),
        ),
    )

    # tracking FDS: the first TRACK_STEPS steps here, the rest in `track` (rarely needed)
    total = max(fds.max_iter - 1, 0)
    here = min(TRACK_STEPS, total)
    p, done, bad = geo.steps(q, S["near"], here, 1 - fixed, ca.SX(0), ca.SX(0))
    live = (1 - fixed) * (1 - done) * (1 - bad)
    track = None
    if total > here:
        q_t, p_t = sym("q", n), sym("p", 3)
        p_end, done_t, bad_t = geo.steps(q_t, p_t, total - here, ca.SX(1), ca.SX(0), ca.SX(0))
        _, c2_end = geo.joints_at(p_end)
        track = ca.Function(
            f"rppm_track_{ctrl.name}", [q_t, p_t],
            [p_end, done_t * (1 - bad_t) * (1 - geo.reach_bad(c2_end))],
            ["q", "p"], ["pose", "converged"],
        )  # fmt: skip
    joints, c2 = geo.joints_at(p)
    reach_ok = 1 - geo.reach_bad(c2)
    converged = done * (1 - bad) * reach_ok

    # travel margins: |wrap(q - centre)| - half width, negative inside a blocked arc
    names, centres, halves = loop.limits._arrays
    jidx = [robot.joints.index(nm) for nm in names]
    margins = ca.vertcat(
        *[ca.fabs(_wrap(joints[i] - c)) - h for i, c, h in zip(jidx, centres, halves, strict=True)]
    )
    margin_min = ca.mmin(margins) if margins.numel() else ca.SX(1.0)

    # joint rates, wrist forces on global axes, desired joints and rates
    qdot_new = S["qdot"] + loop.alpha * ((q - S["q_prev"]) / period - S["qdot"])
    phi = p[2] if planar else ca.SX(0)
    cph, sph = ca.cos(phi), ca.sin(phi)
    cell_rows = ca.reshape(cells, 2, nb).T  # (nb, 2), rows (a, b)
    f = cell_rows @ ca.blockcat([[cph, sph], [-sph, cph]]) if planar else cell_rows
    pose_d = D["pose_d"]
    qd_raw, c2_d = geo.joints_at(pose_d)
    qd_prev = S["qd_prev"]
    qd = qd_prev + _wrap(qd_raw[geo.act] - qd_prev)
    first = S["first"]
    qdotd = ca.if_else(first, ca.SX.zeros(n), (qd - qd_prev) / period)
    rate_d_new = S["rate_d"] + ctrl._alpha * (qdotd - S["rate_d"]) if model else qdotd
    e, edot = qd - q, rate_d_new - qdot_new
    tau_ff = D["tau_ff"] if model else ca.SX.zeros(n)  # it enters only under "model"
    residual = _wrap(joints[geo.act] - q)
    reach_d_ok = 1 - geo.reach_bad(c2_d)

    # the checks after the FDS (joints, consistency, desired pose, following): flags
    consistency_alarm = _or(
        _any_above(ca.fabs(residual), lim["disagreement"]),
        (1 - first) * _any_above(ca.fabs(residual - S["residual"]), lim["disagreement_step"]),
    )
    following_alarm = _any_above(ca.fabs(e), lim["following"])
    pose_out = ca.vertcat(p[0], p[1], phi)
    outs = {
        "pose": pose_out, "converged": converged, "live": live, "p_track": p,
        "reach_ok": reach_ok, "joints": joints, "cos_t2": c2, "margin_min": margin_min,
        "reach_d_ok": reach_d_ok, "residual": residual, "following": e,
        "reading_alarm": reading_alarm, "consistency_alarm": consistency_alarm,
        "following_alarm": following_alarm,
    }  # fmt: skip
    logged = {
        "pose": pose_out, "pose_d": ca.vertcat(pose_d[0], pose_d[1], pose_d[2] if planar else 0),
        "q": q, "qd": qd, "qdot": qdot_new, "qdotd": qdotd, "f": ca.reshape(f.T, nc, 1),
        "cell": cells,
    }  # fmt: skip
    new_state = {
        "near": pose_out, "q_prev": q, "qdot": qdot_new, "qd_prev": qd, "first": ca.SX(0),
        "residual": residual, "rate_d": rate_d_new if model else S["rate_d"],
    }  # fmt: skip
    rate = qdot_new if ctrl.feedforward == "measured" else qdotd
    law_fn = None
    if hybrid:
        law_fn = _hybrid_symbols(
            loop, geo, ins, S, D, P, outs, new_state, p, f, e, edot, rate, tau_ff, cells
        )
    else:
        _pid_symbols(ctrl, S, outs, new_state, e, edot, rate, tau_ff)
    outs["volts_ok"] = _all_finite(outs["volts"])
    if hybrid:
        outs["hybrid_ok"] = outs["hybrid_ok"] * outs["volts_ok"]
    ok = (
        (1 - reading_alarm) * converged * (margin_min >= MARGIN_FLAG) * (1 - consistency_alarm)
        * reach_d_ok * (1 - following_alarm) * outs["volts_ok"]
    )  # fmt: skip
    outs["ok"] = ok * outs["hybrid_ok"] if hybrid else ok
    outs["state_new"] = state.pack(new_state)
    log = []
    for slot, name in _log_groups(loop.log.fields, logged):
        out = f"log_{name}"
        outs[out] = ca.vertcat(*[logged[k] for k in name.split("+")])
        log.append((slot, out))
    # one evaluation of each shared subexpression (the final pose's IDS, wrench matrix, ...)
    values = ca.cse([ca.densify(v) for v in outs.values()])
    cycle = ca.Function(
        f"rppm_cycle_{ctrl.name}", list(ins.values()), values, list(ins), list(outs)
    )
    return _Built(cycle, law_fn, track, state, desired, params, tuple(log))


def _log_groups(fields: dict[str, slice], logged: dict) -> list[tuple[slice, str]]:
    """The logged fields in runs of adjacent log columns: ``(slice, "a+b+...")`` each."""
    runs: list[list] = []
    for name in sorted(logged, key=lambda k: fields[k].start):
        sl = fields[name]
        if runs and runs[-1][0].stop == sl.start:
            runs[-1][0] = slice(runs[-1][0].start, sl.stop)
            runs[-1][1].append(name)
        else:
            runs.append([sl, [name]])
    return [(sl, "+".join(names)) for sl, names in runs]


def _pid_symbols(ctrl: PIDController, S, outs, new_state, e, edot, rate, tau_ff) -> None:
    """The PID law (:meth:`PIDController.position_torque`) and the motor law, symbolic."""
    g, law = ctrl.gains, ctrl.law
    integral = S["integral"]
    integral_new = _clip(integral + e * ctrl.period, float(ctrl._ilim)) if g.ki else integral
    tau = g.kp * e + g.kv * edot + g.ki * integral_new + tau_ff
    new_state["integral"] = integral_new
    outs["tau"] = tau
    outs["volts"] = law.volts_per_rad_s * rate + law.volts_per_nm * tau


def _hybrid_symbols(loop, geo, ins, S, D, P, outs, new_state, p, f, e, edot, rate, tau_ff, cells):
    """The hybrid's wrench matrix, sensed torques, stale cells, warm facet check, law and
    logged extras, symbolic.

    Returns the law-only function (distribution torques in, command out) for the cycles
    whose distribution the solver answers in Python.
    """
    ctrl: HybridController = loop.controller
    robot = loop.robot
    n, m = len(robot.actuated), ctrl.m
    nb = len(robot.branches)
    nc = 2 * nb
    planar = ctrl.planar
    sym = ca.SX.sym
    wrench = D["wrench"]
    facet = sym("facet", 2 * n + 1)  # one-hot spanning joints of the warm facet, and a flag
    ins["facet"] = facet
    e_i, e_j, has_pair = facet[:n], facet[n : 2 * n], facet[2 * n]
    pose = ca.vertcat(p[0], p[1], p[2] if planar else 0.0)
    A, rel, _ = geo.wm(pose)
    pinv = A.T @ ca.inv(A @ A.T)

    # a load-cell channel that stopped changing (HybridController._cells_stale_at)
    policy = ctrl.policy
    if policy.stale_cycles is None:
        stale = ca.SX(0)
        new_state["cells_prev"], new_state["stale"] = S["cells_prev"], S["stale"]
    else:
        moved = ca.fabs(cells - S["cells_prev"]) > policy.stale_tol_n
        stale_new = (S["stale"] + 1) * (1 - moved)
        stale = ca.mmax(stale_new >= policy.stale_cycles)
        new_state["cells_prev"], new_state["stale"] = cells, stale_new

    # sensed torques from the tared cells (HybridController._tared, sensed_joint_torques)
    zero_rows = ca.reshape(P["cell_zero"], 2, nb).T
    if planar:
        c, s = ca.cos(pose[2]), ca.sin(pose[2])
        f_t = f - zero_rows @ ca.blockcat([[c, s], [-s, c]])
    else:
        f_t = f - zero_rows
    M, _ = geo.tmap(pose)
    tau_sensed = (M @ ca.reshape(f_t.T, nc, 1))[geo.cols]
    fsum = ca.sum1(f_t).T
    if planar:
        w = geo.points(pose)[1] - ca.repmat(pose[:2].T, nb, 1)
        wrench_m = ca.vertcat(fsum, ca.sum1(w[:, 0] * f_t[:, 1] - w[:, 1] * f_t[:, 0]))
    else:
        wrench_m = fsum

    w_zero = 1
    for k in range(m):
        w_zero = w_zero * (wrench[k] == 0)
    A_ok = outs["reach_ok"] * (ca.mmin(ca.fabs(rel[geo.cols])) >= robot.singular_tol)
    pinv_ok = A_ok * ca.mmin(ca.fabs(pinv) < ca.inf)
    if ctrl.method == "pinv" and type(ctrl.solver) is PinvSolver:
        tau_dist = pinv @ wrench  # PinvSolver's answer where it is OPTIMAL
        ratio = _ratio_symbols(ctrl, tau_dist)
        hit, ratio_out = ratio <= 1.0 + 1e-9, ratio
    else:
        tau_facet, s_facet, ok_facet = _facet_symbols(ctrl, A, wrench, e_i, e_j)
        tau_dist = ca.if_else(w_zero, ca.SX.zeros(n), tau_facet)
        hit, ratio_out = _or(w_zero, has_pair * ok_facet), ca.if_else(w_zero, 0.0, s_facet)

    law = _hybrid_law(ctrl, n, m)
    start = S["start"]
    law_out = dict(zip(law.name_out(), law(
        tau_dist, ca.reshape(A, m * n, 1), ca.reshape(pinv, n * m, 1), e, edot, rate,
        tau_sensed, S["force_integral"], 1 - stale, start, tau_ff, 1,
    ), strict=True))  # fmt: skip
    new_state.update(
        force_integral=law_out["force_integral_new"], start=ca.SX(0), tau_des=law_out["tau_des"]
    )
    pinv_peak = ca.mmax(ca.fabs(pinv @ wrench))

    # the logged extras of a warm hit (HybridController.compute's), NaN where unset
    nan = ca.SX(np.nan)
    x = [nan] * len(ctrl.log_fields)
    x[X["dist_status"]], x[X["dist_ratio"]] = ca.SX(_OPTIMAL), ratio_out
    x[X["dist_scale"]], x[X["fault"]] = ca.SX(1.0), ca.SX(0.0)
    if ctrl.method != "pinv":
        x[X["pinv_peak_nm"]] = ca.if_else(pinv_ok, pinv_peak, nan)
    for k in range(m):
        x[X_WRENCH_D.start + k] = wrench[k]
        x[X_WRENCH_M.start + k] = ca.if_else(stale, nan, wrench_m[k])
    for name, value in (("tau_des", law_out["tau_des"]), ("tau_force", law_out["tau_force"]),
                        ("tau_sensed", tau_sensed)):  # fmt: skip
        for j, col in enumerate(ctrl._cols[name].tolist()):
            x[col] = value[j] if name != "tau_sensed" else ca.if_else(stale, nan, value[j])
    # (the wrench measured, the pseudo-inverse's peak, tau_des and tau_force reach Python in
    # the extras, the force integral and tau_des in the carried state)
    outs.update(
        A=ca.reshape(A, m * n, 1), relative_arms=rel, pinv=ca.reshape(pinv, n * m, 1),
        tau_sensed=tau_sensed, e=e, edot=edot, rate=rate, A_ok=A_ok, pinv_ok=pinv_ok,
        stale=stale, w_nonzero=1 - w_zero, dist_hit=pinv_ok * hit, extras=ca.vertcat(*x),
        tau=law_out["tau"], volts=law_out["volts"],
    )  # fmt: skip
    outs["hybrid_ok"] = pinv_ok * hit * (1 - stale)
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


def _ratio_symbols(ctrl: HybridController, tau):
    """The limits' gauge at ``tau`` (:meth:`~rppm_opt.problems.limits.TorqueLimits.ratio`):
    ``max |tau_i| / limit_i``, the limit ``hi_i`` for a positive torque and ``-lo_i`` for a
    negative one, infinite on the side of a zero limit, 0 for a zero torque."""
    lim = ctrl.torque_limits
    ratio = ca.SX(0.0)
    for k, (lo, hi) in enumerate(zip(lim.lo.tolist(), lim.hi.tolist(), strict=True)):
        t = tau[k]
        up = ca.fabs(t) / hi if hi > 0.0 else ca.SX(np.inf)
        down = ca.fabs(t) / -lo if -lo > 0.0 else ca.SX(np.inf)
        ratio = ca.fmax(ratio, ca.if_else(t == 0, 0.0, ca.if_else(t > 0, up, down)))
    return ratio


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

    Counters: ``fallbacks`` (cycles that took the exact FDS, ``robot.fk_nearest``),
    ``continued`` (cycles whose tracking needed the steps beyond the cycle function's),
    ``flagged`` (cycles on which a flag sent the cycle through the checks in Python),
    ``untabled`` (cycles whose desired values were computed in the cycle, not looked up).
    """

    def __init__(self, loop, backend: str = "casadi") -> None:
        from rppm_opt.runtime import codegen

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


# --------------------------------------------------------------------------- cache
_BUILT: dict[tuple, _Built] = {}


def _cache_key(loop) -> tuple:
    robot, ctrl, lim, fds = loop.robot, loop.controller, loop.limits, loop.fds
    g = robot.geometry
    fields = loop.log.fields
    common = (
        repr(robot), robot.singular_tol, g.bases.tobytes(), g.links.tobytes(),
        g.wrist_offsets.tobytes(), loop.period, loop.alpha, ctrl.name, ctrl.feedforward,
        repr(ctrl.law), repr(lim.blocked), fds.max_iter, fds.step_tol, fds.jump, fds.scale,
        float(ctrl._alpha), tuple((k, s.start, s.stop) for k, s in fields.items()),
    )  # fmt: skip
    if isinstance(ctrl, HybridController):
        return (
            *common, repr(ctrl.hybrid_gains), ctrl.method, ctrl.force_space,
            None if ctrl.internal is None else tuple(ctrl.internal.tolist()),
            tuple(ctrl.torque_limits.lo.tolist()), tuple(ctrl.torque_limits.hi.tolist()),
            ctrl.policy.stale_cycles, ctrl.policy.stale_tol_n, type(ctrl.solver).__qualname__,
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
