"""Plans and their check: :class:`Plan`, :class:`PlanCheck` and :func:`check_plan`.

A :class:`Plan` is what the planners return: the times, poses, twists, accelerations,
torques and voltages of a motion on its grid, its status and the solver's statistics; it is
a :class:`~rppm_opt.planning.trajectory.Trajectory` with exact twists and accelerations, so
the loop runs it with the model's feed-forward. :func:`check_plan` checks a plan
independently of the solver that made it, between its grid points: on a fine re-sampling
of the motion, the min-max distribution of the required wrench within the torque limits
(the exact zonotope's gauge), the voltages within range and the boundary poses met; a plan
passes when every ratio stays below ``1 + CHECK_TOL``.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rppm_opt.errors import (
    PlanningError,
)
from rppm_opt.planning.drive_limits import _dynamics, min_max_ratio, required_voltage
from rppm_opt.planning.path import Path, _count, _pose3
from rppm_opt.planning.trajectory import Trajectory
from rppm_opt.problems.limits import TorqueLimits
from rppm_opt.problems.topp import (
    SolverStats,
    VoltageRange,
)

__all__ = ["Plan", "PlanCheck", "check_plan"]

#: A plan passes :func:`check_plan` when its ratios stay below 1 + this: none, so that a plan
#: that passes is feasible under the model's own inverse dynamics (whose distribution
#: allows only rounding); the planners solve with their limits :data:`SOLVE_MARGIN` inside.
CHECK_TOL = 0.0
#: Relative margin inside the limits at which the planners solve (above the solvers'
#: tolerances), so that their plans land within the limits, not on them.
SOLVE_MARGIN = 1e-6
#: Most instants per grid interval :func:`check_plan` takes.
MAX_SAMPLES_PER_INTERVAL = 1000
#: Instants per grid interval of :func:`check_plan` by default (and of the planners' own
#: check); the ratio between them is bounded, so the result does not hang on their number.
DEFAULT_SAMPLES = 16
#: Instants per grid interval at which :func:`check_plan` checks the model's convention where
#: a joint's rate passes zero (its smooth Coulomb sign turns within a few
#: ``coulomb_velocity`` there).
FINE_SAMPLES = 256


# ----------------------------------------------------------------------------- plans
@dataclass(frozen=True, eq=False)
class PlanCheck:
    """:func:`check_plan`'s findings on a fine re-sampling of a plan.

    Attributes:
        samples: number of instants checked.
        max_torque_ratio: largest min-max torque ratio of the required wrench (<= 1 within
            the limits).
        worst_time: when it occurs, s.
        voltage_ok: every sample's wrench reachable with torques whose voltages are in range
            (True without a voltage range).
        max_voltage_ratio: largest voltage range the samples need (the smallest ``V`` with
            the wrench reachable by torques within the limits and ``|V_j| <= V``), over the
            range planned with (<= 1 within range; 0 without a range).
        boundary_error: largest pose / twist error at the start and goal.
        sampled_torque_ratio: the largest torque ratio at the samples themselves
            (``max_torque_ratio`` adds the bound between them).
        model_ratio: largest drive command ratio under the model's own convention (smooth
            friction, ``(tau + tau_f) / eta`` within the requested limits; what
            ``Dynamics.inverse_dynamics`` distributes), at the samples.
        interval_ratios: ``(N,)`` the torque ratio of each grid interval (bounded between
            samples), what a planner tightens its limits by where it exceeds 1.
        interval_worst: ``(N,)`` the time in each interval where that ratio is largest
            (the vertex of a parabola through the worst samples), s.
        interval_model_ratios: ``(N,)`` ``model_ratio`` of each grid interval.
    """

    samples: int
    max_torque_ratio: float
    worst_time: float
    voltage_ok: bool
    max_voltage_ratio: float
    boundary_error: float
    sampled_torque_ratio: float = float("nan")
    model_ratio: float = 0.0
    interval_ratios: np.ndarray | None = field(default=None, repr=False)
    interval_worst: np.ndarray | None = field(default=None, repr=False)
    interval_model_ratios: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return (
            self.max_torque_ratio <= 1 + CHECK_TOL
            and self.model_ratio <= 1 + CHECK_TOL
            and self.voltage_ok
            and self.boundary_error <= 1e-6
        )


@dataclass(frozen=True, eq=False)
class Plan(Trajectory):
    """A planned motion of a robot, and a runtime trajectory that follows it.

    ``simulate(robot, trajectory=plan, feedforward="model")`` runs it on the simulated
    machine with the model's feed-forward torques.

    Attributes:
        status: ``"optimal"``, ``"infeasible"``, ``"iteration_limit"`` or ``"solver_error"``.
        message: what went wrong and where (empty when optimal).
        kind: ``"path"`` or ``"move"``.
        duration: s (``inf`` unless optimal).
        t: ``(N + 1,)`` time grid.
        poses, twists, accels: ``(N + 1, k)`` motion at the grid (``k`` = DOF).
        torques: ``(N + 1, n)`` joint torques (``robot.actuated`` order), N m, without the
            drives' friction.
        voltages: ``(N + 1, n)`` motor law voltages of ``torques`` (with the Coulomb
            friction they compensate), V.
        limits: the torque limits the plan keeps (the requested ones less the drives'
            Coulomb friction); the solver saw them scaled by ``margin``.
        voltage: the voltage range the plan keeps (``None``: none), likewise.
        saturated: ``(N + 1,)`` per grid point, the joints at their limit in the min-max
            distribution of the required wrench (at the limits the solver saw; empty where
            the ratio is below 0.999 of them).
        torque_ratio: ``(N + 1,)`` min-max torque ratio of the required wrench.
        s, sdot, a: path parameter, speed and interval accelerations (paths only).
        limit_sdot: the limit curve (largest ``sdot`` the torque limits allow; paths only).
        infeasible_at: where (``s`` for paths, ``t`` for moves) it is infeasible.
        stats: solver statistics (the last solve).
        solve_time: wall time of every solve and check, s.
        check: :func:`check_plan`'s findings (optimal plans).
        margin: factor the limits were scaled by so that the plan passes the check.
        energy: copper loss, J (moves).
    """

    status: str
    message: str
    kind: str
    duration: float
    t: np.ndarray
    poses: np.ndarray
    twists: np.ndarray
    accels: np.ndarray
    torques: np.ndarray
    voltages: np.ndarray | None
    limits: TorqueLimits
    voltage: VoltageRange | None
    saturated: tuple[tuple[str, ...], ...]
    torque_ratio: np.ndarray
    robot: Any = field(repr=False, default=None)
    load: np.ndarray | None = None
    s: np.ndarray | None = None
    sdot: np.ndarray | None = None
    a: np.ndarray | None = None
    limit_sdot: np.ndarray | None = None
    infeasible_at: float | None = None
    stats: SolverStats | None = None
    solve_time: float = 0.0
    check: PlanCheck | None = None
    margin: float = 1.0
    energy: float = float("nan")
    path: Path | None = field(repr=False, default=None)
    params: Any = field(repr=False, default=None)
    viscous: np.ndarray | None = field(repr=False, default=None)
    friction: bool = False

    @property
    def ok(self) -> bool:
        return self.status == "optimal"

    def saturation_summary(self) -> list[tuple[str, float, float]]:
        """Runs of grid points where each joint saturates: ``(joint, t_from, t_to)``."""
        out = []
        names = sorted({q for sat in self.saturated for q in sat})
        for q in names:
            on = np.array([q in sat for sat in self.saturated])
            edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                out.append((q, float(self.t[a]), float(self.t[b - 1])))
        return sorted(out, key=lambda r: r[1])

    # ------------------------------------------------------------------ sampling
    def state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact pose, twist and acceleration of the planned motion at times ``t``.

        Paths: ``s`` is piecewise quadratic in time (constant ``sddot`` per interval);
        moves: the pose is the C2 cubic spline of the collocation.
        """
        t = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        tau = t - self.t[i]
        if self.kind == "path":
            sd0 = self.sdot[i]
            a = self.a[i]
            s = np.clip(self.s[i] + sd0 * tau + 0.5 * a * tau**2, 0.0, 1.0)
            sd = np.maximum(sd0 + a * tau, 0.0)
            x, dx, ddx = self.path(s)
            k = self.poses.shape[1]
            x, dx, ddx = x[:, :k], dx[:, :k], ddx[:, :k]
            return x, dx * sd[:, None], dx * a[:, None] + ddx * (sd**2)[:, None]
        h = (self.t[i + 1] - self.t[i])[:, None]
        tt = tau[:, None]
        x0, v0, u0, u1 = self.poses[i], self.twists[i], self.accels[i], self.accels[i + 1]
        jerk = (u1 - u0) / h
        x = x0 + v0 * tt + u0 * tt**2 / 2 + jerk * tt**3 / 6
        v = v0 + u0 * tt + jerk * tt**2 / 2
        u = u0 + jerk * tt
        return x, v, u

    # ------------------------------------------------------------------ trajectory
    # A plan is a runtime trajectory: the loop samples it, and the model's feed-forward
    # (``simulate(..., feedforward="model")``) tabulates its exact twist and acceleration.
    def sample(self, t: float) -> np.ndarray:
        """Desired ``(x, y, phi)`` at ``t`` (held at the ends)."""
        self._require_ok()
        return _full_pose(self.state(t)[0])[0]

    def velocity(self, t: float) -> np.ndarray:
        """Desired twist at ``t`` (exact; the boundary twists outside the motion)."""
        self._require_ok()
        return _full_pose(self.state(t)[1])[0]

    def acceleration(self, t: float) -> np.ndarray:
        """Desired acceleration at ``t`` (exact)."""
        self._require_ok()
        return _full_pose(self.state(t)[2])[0]

    def samples(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose, twist and acceleration at every time of ``t``, ``(K, 3)`` each (exact).

        What :meth:`sample`, :meth:`velocity` and :meth:`acceleration` give per instant, on
        a whole grid at once (the feed-forward table calls it).
        """
        self._require_ok()
        return tuple(_full_pose(z) for z in self.state(t))

    def trajectory(self) -> Plan:
        """The plan as a runtime trajectory (itself; raises unless it is optimal)."""
        self._require_ok()
        return self

    def _require_ok(self) -> None:
        if not self.ok:
            raise PlanningError(f"a {self.status} plan has no motion: {self.message}")


_MAPS: OrderedDict = OrderedDict()
_MAPS_KEPT = 64


def mapped(fn, N: int):
    """``fn.map(N)``, built once per function and size (the last :data:`_MAPS_KEPT` kept):
    a plan's check and its re-solves evaluate the same model functions on the same sample
    counts again and again, and building a map costs about as much as evaluating it."""
    key = (id(fn), int(N))
    hit = _MAPS.get(key)
    if hit is not None and hit[0] is fn:
        _MAPS.move_to_end(key)
        return hit[1]
    out = fn.map(int(N))
    _MAPS[key] = (fn, out)
    if len(_MAPS) > _MAPS_KEPT:
        _MAPS.popitem(last=False)
    return out


def stacked(out, N: int) -> np.ndarray:
    """``(N, r, c)`` matrices from a mapped CasADi function's ``(r, c N)`` output."""
    arr = np.asarray(out)
    r, cn = arr.shape
    return arr.reshape(r, cn // N, N, order="F").transpose(2, 0, 1)


def _full_pose(x: np.ndarray) -> np.ndarray:
    if x.shape[1] == 3:
        return x
    return np.hstack([x, np.zeros((x.shape[0], 3 - x.shape[1]))])


# ----------------------------------------------------------------------------- checks
def check_plan(plan: Plan, samples_per_interval: int = DEFAULT_SAMPLES, start=None, goal=None,
               between: bool = True) -> PlanCheck:  # fmt: skip
    """Check a plan independently on a fine re-sampling of its motion, and between samples.

    Every grid interval is sampled at ``samples_per_interval`` uniform instants and at its
    end (as the limit from inside the interval). At each sample the required wrench of the
    sampled motion, with every friction term of the planners (the bearings' Coulomb
    friction at the sampled motion's exact signs and their viscous friction, the drives'
    viscous torques shifted into the wrench, ``A (tau + b qdot) = w + A b qdot``), must have
    a min-max torque ratio within 1 on the plan's limits (the gauge of the exact wrench
    zonotope, which equals the optimum of the min-max LP of
    :func:`~rppm_opt.problems.distribute`). Between samples (``between``) each facet's
    ratio is bounded from the samples' second differences: on a sub-interval the ratio
    exceeds the larger end value by at most an eighth of its (concave) second difference,
    so ``max_torque_ratio`` does not depend on where the samples fall, in particular not
    on the points a margin re-solve settled on.

    The model's own convention is checked too (``model_ratio``): the required wrench with
    the model's smooth friction (``Dynamics.required_wrench``) and the drives' command
    ``(tau + tau_f(qdot)) / eta`` within the requested limits, what
    :meth:`~rppm_opt.models.dynamics.Dynamics.inverse_dynamics` distributes; in the
    intervals where a joint's rate passes zero (or comes within ``3 coulomb_velocity`` of
    it), where the smooth sign turns faster than the samples resolve, at
    :data:`FINE_SAMPLES` instants. (The planners take a bearing's friction at its exact
    sign; just after a reversal the model's smooth sign has not yet reached it, and where
    that friction helped, the model asks more.)

    With a voltage range, the smallest range at which the wrench is reachable by torques
    within the limits (bisection on the voltage-cut torque box) must not exceed the plan's
    (at the samples). The start and goal (the plan's own first and last pose by default)
    must be met at the planned speeds.

    Returns:
        A :class:`PlanCheck`; a plan that oversteps its limits is a finding (``ok``
        False), not an error.

    Raises:
        PlanningError: ``plan`` is not optimal (it has no motion to check).
        ShapeError, NonFiniteInputError: ``start`` or ``goal`` is not a finite pose.
        InvalidSettingError, NotNumericError: ``samples_per_interval`` is not an integer
            from 1 to :data:`MAX_SAMPLES_PER_INTERVAL` (2 with ``between``).
    """
    samples_per_interval = _count(
        samples_per_interval, "samples_per_interval", 2 if between else 1,
        MAX_SAMPLES_PER_INTERVAL,
    )  # fmt: skip
    if not plan.ok:
        raise PlanningError(f"only an optimal plan can be checked; this one is {plan.status}")
    robot = plan.robot
    dyn = _dynamics(robot, plan.params)
    f = dyn.functions
    K = samples_per_interval
    # K uniform instants per interval and its end, taken from inside the interval
    sub = np.append(np.arange(K) / K, 1.0 - 1e-9)
    h = np.diff(plan.t)
    t = (plan.t[:-1, None] + h[:, None] * sub[None, :]).ravel()
    x, v, u = plan.state(t)
    N = t.size
    W = np.asarray(mapped(f.rigid_wrench, N)(x.T, v.T, u.T)).T
    if plan.load is not None:
        W = W + plan.load
    A = stacked(mapped(f.wrench_matrix, N)(x.T), N)
    rates = np.asarray(mapped(f.actuated_rates, N)(x.T, v.T)).T
    vr = plan.voltage
    Wc = None
    # the direction of motion at each sample, from inside its interval (at a reversal the
    # twist vanishes and the acceleration gives the side), for the exact signs
    side = np.tile(np.append(np.ones(K), -1.0), h.size)[:, None]
    d = v + 1e-6 * side * u
    if plan.friction:  # the bearings' Coulomb (exact signs) and viscous friction
        Wc = dyn.bearing_coulomb_wrench(x, d)
        W = W + Wc + dyn.bearing_viscous_wrench(x, v)
    if plan.viscous is not None:  # the drives' viscous torques, shifted into the wrench
        W = W + np.einsum("nkj,nj->nk", A, plan.viscous * rates)
        if vr is not None:  # the range then acts on tau + tau_v: unfold its viscous share
            vr = VoltageRange(vr.volts_per_rad_s - vr.volts_per_nm * plan.viscous,
                              vr.volts_per_nm, vr.limit)  # fmt: skip
    ratios, _, Z = min_max_ratio(A, W, plan.limits)
    sampled = float(np.max(ratios))
    worst = int(np.argmax(ratios))
    bound = sampled
    per = K + 1
    sides = _sides(dyn, x, d, W, Wc, h.size, per) if between else None
    if between and np.isfinite(sampled):
        bound, at = _between(Z, W, h.size, per, sides)
        if bound > sampled:
            worst = at
        bound = max(bound, sampled)
    # the model's convention: smooth friction, the drive command within the requested limits
    if plan.friction:
        model_r = _model_ratios(plan, dyn, x, v, u, A, rates)
        model_int = np.max(model_r.reshape(h.size, per), axis=1)
        # where a joint's rate passes zero the model's smooth sign turns within a few
        # coulomb_velocity: those intervals again, at FINE_SAMPLES
        qp = np.concatenate([rates, _passive_rates(dyn, x, v)], axis=1).reshape(h.size, per, -1)
        vc = dyn.params.coulomb_velocity
        turn = np.any(np.diff(np.sign(qp), axis=1) != 0, axis=(1, 2))
        turn |= np.any(np.abs(qp) < 3 * vc, axis=(1, 2))
        if turn.any():
            fine = np.arange(FINE_SAMPLES) / FINE_SAMPLES
            tf = (plan.t[:-1][turn, None] + h[turn, None] * fine[None, :]).ravel()
            xf, vf, uf = plan.state(tf)
            Nf = tf.size
            Af = stacked(mapped(f.wrench_matrix, Nf)(xf.T), Nf)
            rf = np.asarray(mapped(f.actuated_rates, Nf)(xf.T, vf.T)).T
            mf = _model_ratios(plan, dyn, xf, vf, uf, Af, rf).reshape(-1, FINE_SAMPLES)
            model_int[turn] = np.maximum(model_int[turn], mf.max(axis=1))
    else:
        model_int = np.max(ratios.reshape(h.size, per), axis=1)
    model = float(np.max(model_int))
    v_ratio = 0.0
    if vr is not None:
        need = required_voltage(Z, W, plan.limits, vr, rates, ratios)
        v_ratio = float(np.max(need) / vr.limit)
    v_ok = v_ratio <= 1 + CHECK_TOL
    k = robot.dof
    x0 = plan.poses[0] if start is None else _pose3(start, "start")[:k]
    x1 = plan.poses[-1] if goal is None else _pose3(goal, "goal")[:k]
    xs, vs, _ = plan.state([0.0, plan.duration])
    berr = max(
        float(np.abs(xs[0] - x0).max()),
        float(np.abs(xs[1] - x1).max()),
        float(np.abs(vs[0] - plan.twists[0]).max()),
        float(np.abs(vs[1] - plan.twists[-1]).max()),
    )
    ir, t_worst = _interval_ratios(Z, W, h.size, per, between, t.reshape(h.size, per), sides)
    return PlanCheck(N, float(bound), float(t[worst]), v_ok, v_ratio, berr, sampled, model, ir,
                     t_worst, model_int)  # fmt: skip


def _passive_rates(dyn, x, v) -> np.ndarray:
    """``(N, p)`` rates of the passive joints."""
    N = x.shape[0]
    jp = np.asarray(mapped(dyn.functions.passive_jacobian, N)(x.T))
    jp = jp.reshape(len(dyn.passive), dyn.dof, N, order="F").transpose(2, 0, 1)
    return np.einsum("npm,nm->np", jp, v)


def _model_ratios(plan, dyn, x, v, u, A, rates) -> np.ndarray:
    """The drive command's min-max ratio under the model's own convention, per sample."""
    f = dyn.functions
    N = x.shape[0]
    fc = dyn.drive_coulomb
    W = np.asarray(mapped(f.required_wrench, N)(x.T, v.T, u.T)).T
    if plan.load is not None:
        W = W + plan.load
    tau_f = np.asarray(mapped(f.actuated_friction, N)(rates.T)).T
    W = W + np.einsum("nkj,nj->nk", A, tau_f)
    command = TorqueLimits(plan.limits.lo - fc, plan.limits.hi + fc)
    return min_max_ratio(A, W, command)[0]


def _facet_ratios(Z, W, intervals: int, per: int) -> np.ndarray:
    """``(intervals, per, facets)`` ratio of every facet at every sample (``-inf``: none)."""
    nw = np.einsum("nkm,nm->nk", Z.normals, W)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(Z.valid & (Z.offsets > 0), nw / Z.offsets, -np.inf)
    r = np.where(Z.ok[:, None], r, np.inf)
    return r.reshape(intervals, per, -1)


def _sides(dyn, x, v, W, Wc, intervals: int, per: int):
    """Where a bearing's exact-sign Coulomb friction flips between two samples: the wrench
    without it (smooth), and with each neighbour's signs at the other sample.

    Returns ``None`` without bearing friction, else ``(flip, W_smooth, W_next, W_prev)``:
    ``flip`` ``(intervals, per - 1)`` marks the sub-intervals with a flip; ``W_next[n]`` is
    the wrench at sample ``n`` with the signs of the motion at ``n + 1`` (``W_prev``: at
    ``n - 1``), each ``(intervals * per, k)``.
    """
    if Wc is None:
        return None
    xs = x.reshape(intervals, per, -1)
    vs = v.reshape(intervals, per, -1)
    k = xs.shape[-1]
    nxt = np.concatenate([vs[:, 1:], vs[:, -1:]], axis=1).reshape(-1, k)
    prv = np.concatenate([vs[:, :1], vs[:, :-1]], axis=1).reshape(-1, k)
    Wn = dyn.bearing_coulomb_wrench(x, nxt)
    Wp = dyn.bearing_coulomb_wrench(x, prv)
    scale = 1e-9 * max(float(np.abs(Wc).max()), 1e-12)
    flip = np.any(np.abs(Wn - Wc) > scale, axis=1).reshape(intervals, per)[:, :-1]
    if not flip.any():
        return None
    Ws = W - Wc
    return flip, Ws, Ws + Wn, Ws + Wp


def _bounds(r: np.ndarray, sides=None) -> np.ndarray:
    """``(intervals, per - 1)`` bound of the ratio on each sub-interval between samples.

    On ``[j, j + 1]`` a facet's ratio exceeds ``max(r_j, r_{j+1})`` by at most ``c / 8``,
    ``c`` its largest concave second difference at ``j`` or ``j + 1`` (exact for a quadratic;
    for a smooth ratio sampled finely, the next terms are a higher order smaller). Where a
    bearing's friction flips sign between two samples (``sides``: ratios ``(flip, r_smooth,
    r_next, r_prev)``) the ratio is smooth on either side of the flip: the ends are taken
    with either side's signs and the curvature from the wrench without that friction.
    """
    ends = np.maximum(r[:, :-1], r[:, 1:])
    d2_of = r
    if sides is not None:
        flip, r_s, r_n, r_p = sides
        alt = np.maximum(r_n[:, :-1], r_p[:, 1:])  # each end with the other end's signs
        ends = np.where(flip[:, :, None], np.maximum(ends, alt), ends)
        near = np.zeros(r.shape[:2], dtype=bool)  # samples next to a flip
        near[:, :-1] |= flip
        near[:, 1:] |= flip
        d2_of = np.where(near[:, :, None], r_s, r)
    r = d2_of
    finite = np.isfinite(r)
    with np.errstate(invalid="ignore"):
        d2 = -(r[:, :-2] - 2 * r[:, 1:-1] + r[:, 2:])
    ok = finite[:, :-2] & finite[:, 1:-1] & finite[:, 2:]
    d2 = np.where(ok, np.maximum(d2, 0.0), 0.0)  # (I, per - 2, F): at samples 1 .. per - 2
    c = np.zeros(ends.shape)
    if d2.shape[1]:
        c[:, 1:] = np.maximum(c[:, 1:], d2)  # sub-interval j + 1 starts at sample j + 1
        c[:, :-1] = np.maximum(c[:, :-1], d2)  # sub-interval j ends at sample j + 1
    with np.errstate(invalid="ignore"):
        b = np.where(np.isfinite(ends), ends + c / 8.0, ends)
    return np.max(b, axis=-1)


def _side_ratios(Z, sides, intervals: int, per: int):
    if sides is None:
        return None
    flip, *walls = sides
    return (flip, *(_facet_ratios(Z, w, intervals, per) for w in walls))


def _between(Z, W, intervals: int, per: int, sides=None) -> tuple[float, int]:
    """The largest bound between samples and the sample it starts at."""
    b = _bounds(_facet_ratios(Z, W, intervals, per), _side_ratios(Z, sides, intervals, per))
    i, j = np.unravel_index(int(np.argmax(b)), b.shape)
    return float(np.maximum(b[i, j], 0.0)), int(i * per + j)


def _interval_ratios(Z, W, intervals: int, per: int, between: bool, t: np.ndarray,
                     sides=None):  # fmt: skip
    """``(intervals,)`` largest ratio (bounded between samples) in each grid interval, and
    where it is: the vertex of the parabola through the worst facet's largest sample and
    its neighbours (``t``: ``(intervals, per)`` sample times)."""
    r = _facet_ratios(Z, W, intervals, per)
    if between:
        b = _bounds(r, _side_ratios(Z, sides, intervals, per))
    else:
        b = np.maximum(r[:, :-1], r[:, 1:]).max(axis=-1)
    rows = np.arange(intervals)
    rr = np.where(np.isfinite(r), r, -1e300)
    facet = np.argmax(rr.max(axis=1), axis=1)
    rf = rr[rows, :, facet]  # (intervals, per): the worst facet's samples
    j = np.clip(np.argmax(rf, axis=1), 1, per - 2)
    y0, y1, y2 = rf[rows, j - 1], rf[rows, j], rf[rows, j + 1]
    den = y0 - 2 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, 0.5 * (y0 - y2) / den, 0.0)
    off = np.clip(np.nan_to_num(off), -1.0, 1.0)
    step = np.where(off < 0, t[rows, j] - t[rows, j - 1], t[rows, j + 1] - t[rows, j])
    return np.maximum(b.max(axis=1), 0.0), t[rows, j] + off * step
