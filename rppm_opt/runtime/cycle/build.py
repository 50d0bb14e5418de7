"""TODO docstring (split from runtime/cycle/fused.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.problems.distribution import CHECK_RTOL, Status
from rppm_opt.problems.minmax import COPLANAR_COS, RANGE_RTOL
from rppm_opt.runtime.control.hybrid import (
    STATUS_CODES,
    X_WRENCH_D,
    X_WRENCH_M,
    HybridController,
    PinvSolver,
    X,
)
from rppm_opt.runtime.control.pid import PIDController

__all__ = ["CycleFunction", "build_cycle"]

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
    """The warm facet check of the min-max solver (:func:`rppm_opt.problems.minmax.warm_answer`).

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
