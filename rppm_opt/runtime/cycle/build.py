"""Building the fused cycle: the control cycle's mathematics as symbolic CasADi functions.

:func:`build_cycle` assembles, once per robot and controller before the first cycle, the
functions that :class:`~rppm_opt.runtime.cycle.fused.FusedCycle` evaluates every cycle (what
they compute is listed in :mod:`rppm_opt.runtime.cycle.fused`): the whole cycle (the
reading's checks, the tracking FDS steps, IDS, the filtered rates, the desired joints, the
controller's law, the safety flags, the state for the next cycle and the logged values),
the law's further functions (the hybrid's law alone, for the cycles whose distribution the
solver answers), and the tracking FDS's remaining steps for the rare cycle that needs
them.

The controller's law comes from the controller itself, through its public symbolic
interface (:mod:`rppm_opt.runtime.control.base`): :meth:`~rppm_opt.runtime.control.base.
Controller.cycle_layout` names the parts it adds to the cycle's vectors, and
:meth:`~rppm_opt.runtime.control.base.Controller.symbolic_law` writes the law in the
cycle's symbols. This module knows no controller by name. Its layouts name the parts of
the flat state, desired, parameter and input vectors, and :class:`CycleFunction`
evaluates a :class:`casadi.Function` of vectors through preallocated buffers; built
functions are cached by the loop's configuration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.errors import CycleBuildError
from rppm_opt.runtime.control.base import Controller, CycleSymbols, NamedArrays

__all__ = ["CycleFunction", "build_cycle", "supports_fused"]

_TWO_PI = 2.0 * math.pi

#: Tracking FDS steps inside the cycle function: one from the last pose and one that
#: confirms it settled cover nearly every cycle; the rest of ``TrackingFDS.max_iter`` runs
#: in a second function on the rare cycle that needs it (the same iteration, split).
TRACK_STEPS = 2

#: A travel margin below this (rad) sends the cycle to the exact joint check
#: (``JointLimits.first_violation``), so rounding never hides a violation.
MARGIN_FLAG = 1e-9

#: The bounds the cycle function's flags are checked against (its ``params`` input).
LIMITS = ("saturation_v", "rate_step", "disagreement", "disagreement_step", "following")

#: The state every cycle carries, whatever its controller (the law's parts follow).
_STATE = (("near", 3), "q_prev", "qdot", "qd_prev", ("first", 1), "residual")


def supports_fused(controller) -> bool:
    """True when ``controller``'s law can be fused: its class (or a base) states the law
    in symbols (:meth:`~rppm_opt.runtime.control.base.Controller.symbolic_law`) and its
    per-cycle ``compute`` is that class's own (a subclass that overrides ``compute`` is run
    by the step-by-step cycle, so its override is honoured)."""
    cls = type(controller)
    for klass in cls.__mro__:
        if "symbolic_law" in vars(klass):
            return klass is not Controller and cls.compute is klass.compute
    return False


def _wrap(a):
    """Angle(s) wrapped to [-pi, pi) (symbolic :func:`~rppm_opt.models.geometry.wrap_angle`)."""
    return a - _TWO_PI * ca.floor((a + math.pi) / _TWO_PI)


def _or(a, b):
    return ca.fmax(a, b)


class CycleFunction:
    """A :class:`casadi.Function` of vectors evaluated through preallocated buffers.

    ``inputs[name]`` and ``outputs[name]`` are the flat float64 arrays the function reads
    and writes (matrices column-major); write the inputs in place, call, read the outputs.
    ``evaluate`` is the call itself, without the method's frame (for the cycle's hot path).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self.buffer, self.evaluate = function.buffer()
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
        self.evaluate()


class Layout:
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

    def views(self, a: np.ndarray) -> NamedArrays:
        """Views of the parts of the array ``a``, as attributes."""
        return NamedArrays({k: a[s] for k, s in self.slices.items()})


@dataclass
class Built:
    """The symbolic cycle of one robot and controller: its functions and layouts.

    ``cycle`` is the whole cycle; ``functions`` the law's further functions by name (the
    hybrid's law alone); ``track`` the tracking FDS's remaining steps (for the rare cycle
    the steps inside ``cycle`` do not settle). ``log`` pairs a slice of the log row with the
    output that fills it. ``law_ok`` names the law's own flag output (None: the law has no
    Python part).
    """

    cycle: ca.Function
    functions: dict[str, ca.Function]
    track: ca.Function | None
    state: Layout
    desired: Layout
    params: Layout
    log: tuple[tuple[slice, str], ...]
    law_ok: str | None

    @property
    def all_functions(self) -> list[ca.Function]:
        """Every function, in the order they are compiled and cached (cycle, law's, track)."""
        return [self.cycle, *self.functions.values(), *([self.track] if self.track else [])]


# --------------------------------------------------------------------------- building
class _Geometry:
    """The robot's functions the cycle is made of, and the tracking FDS's steps."""

    def __init__(self, loop) -> None:
        robot, fds = loop.robot, loop.fds
        self.planar = robot.mechanism != "5bar"
        self.dof = robot.dof
        F = robot.functions
        self.ik, self.wm = F.ik.function, F.wrench_matrix.function
        nb = len(robot.branches)
        self.keep = [k for k in range(3 * nb) if self.planar or k % 3 != 2]  # no 5-bar wrists
        self.act = [int(i) for i in fds.idx]
        self.cols = list(robot.actuated_columns)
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


def build_cycle(loop) -> Built:
    """The fused cycle function (with the law's further functions and the tracker's
    remaining steps) of ``loop``.

    Args:
        loop: a :class:`~rppm_opt.runtime.loop.ControlLoop` whose controller is configured.
    """
    robot, ctrl, fds = loop.robot, loop.controller, loop.fds
    geo = _Geometry(loop)
    n, nb = len(robot.actuated), len(robot.branches)
    nc = 2 * nb
    planar = geo.planar
    period = float(loop.period)
    model = ctrl.feedforward == "model"
    spec = ctrl.cycle_layout(robot)
    sym = ca.SX.sym

    # the layouts: state carried from cycle to cycle, desired values, parameters
    state = Layout()
    for part in _STATE:
        name, size = part if isinstance(part, tuple) else (part, n)
        state.add(name, size)
    for name, size in spec.state:
        state.add(name, size)
    desired = Layout()
    desired.add("pose_d", 3)
    desired.add("tau_ff", n)
    for name, size in spec.desired:
        desired.add(name, size)
    params = Layout()
    params.add("limits", len(LIMITS))
    for name, size in spec.params:
        params.add(name, size)

    q, cells, cell_volts = sym("q", n), sym("cells", nc), sym("cell_volts", nc)
    x_state, x_desired, x_params = (
        sym("state", state.size), sym("desired", desired.size), sym("params", params.size)
    )  # fmt: skip
    fixed = sym("fixed")
    S, D, P = state.split(x_state), desired.split(x_desired), params.split(x_params)
    lim = dict(zip(LIMITS, ca.vertsplit(P["limits"]), strict=True))
    ins = {"q": q, "cells": cells, "cell_volts": cell_volts, "desired": x_desired,
           "state": x_state, "params": x_params, "fixed": fixed}  # fmt: skip
    extra_inputs = {name: sym(name, size) for name, size in spec.inputs}
    ins.update(extra_inputs)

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
    names, centres, halves = loop.limits.arrays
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
    e = qd - q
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
        "residual": residual,
    }  # fmt: skip

    # the controller's law, from the controller (its public symbolic interface)
    law = ctrl.symbolic_law(CycleSymbols(
        robot=robot, period=period, p=p, pose=pose_out, q=q, qdot=qdot_new, qd=qd,
        qdotd=qdotd, e=e, tau_ff=tau_ff, wrist_forces=f, cells=cells, reach_ok=reach_ok,
        state=S, desired=D, params=P, inputs=extra_inputs,
    ))  # fmt: skip
    missing = [k for k in ("tau", "volts") if k not in law.outputs]
    missing += [k for k, _ in spec.state if k not in law.state]
    if missing:
        raise CycleBuildError(f"{type(ctrl).__name__}.symbolic_law gives no {', '.join(missing)}")
    outs.update(law.outputs)
    new_state.update(law.state)
    law_ok = None if law.ok is None else f"{ctrl.name}_ok"
    if law_ok is not None:
        outs[law_ok] = law.ok
    outs["volts_ok"] = _all_finite(outs["volts"])
    ok = (
        (1 - reading_alarm) * converged * (margin_min >= MARGIN_FLAG) * (1 - consistency_alarm)
        * reach_d_ok * (1 - following_alarm) * outs["volts_ok"]
    )  # fmt: skip
    if law_ok is not None:
        outs[law_ok] = outs[law_ok] * outs["volts_ok"]
        ok = ok * outs[law_ok]
    outs["ok"] = ok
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
    return Built(cycle, dict(law.functions), track, state, desired, params, tuple(log), law_ok)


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


# --------------------------------------------------------------------------- cache
_BUILT: dict[tuple, Built] = {}


def _cache_key(loop) -> tuple:
    robot, ctrl, lim, fds = loop.robot, loop.controller, loop.limits, loop.fds
    g = robot.geometry
    fields = loop.log.fields
    return (
        repr(robot), robot.singular_tol, g.bases.tobytes(), g.links.tobytes(),
        g.wrist_offsets.tobytes(), loop.period, loop.alpha, repr(lim.blocked), fds.max_iter,
        fds.step_tol, fds.jump, fds.scale, tuple((k, s.start, s.stop) for k, s in fields.items()),
        ctrl.fused_key(),
    )  # fmt: skip


def cached_build(loop) -> Built:
    """:func:`build_cycle` once per robot and configuration (building takes ~0.1 s)."""
    key = _cache_key(loop)
    built = _BUILT.get(key)
    if built is None:
        built = build_cycle(loop)
        _BUILT[key] = built
    return built
