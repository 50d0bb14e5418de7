"""Pose sweeps of the RPPM: capability maps, reachability with joint limits, workspaces.

This is the robot-facing half of the sweeps; the array maths (batched wrench zonotopes and
the chunk runner) lives in :mod:`rppm_opt.problems.batch`, which knows nothing of robots.

For every layout (a :class:`SweepCase`: mechanism, actuated joints, working modes, torque
limits) and every pose of a grid or list, :func:`sweep` evaluates the robot's compiled
CasADi functions batched over a chunk of poses (``casadi.Function.map`` through its buffer
interface: the same SX expressions that :meth:`RPPM.wrench_matrix` and :meth:`RPPM.ik`
evaluate one pose at a time, first ``cos t2`` alone to find the poses in reach, then the
rest at those poses only), then the capability of every pose with the per-pose kernels of
:mod:`rppm_opt.problems.batch` (numba when installed; the vectorised numpy path
otherwise, or with ``compiled=False``), and reports, as an :class:`xarray.Dataset`:

- ``status``: ok / unreachable / singular / degenerate
  (:class:`~rppm_opt.problems.batch.PoseStatus`); capability values are NaN exactly where
  ``status != 0``;
- ``capacity`` along each requested direction (pure fx, fy, mz by default), the
  worst-case force ``worst_force`` (the largest force magnitude reachable in every
  direction of the plane at ``mz = 0``), the pure-moment capacity and the largest moment
  anywhere in the wrench set, each sign;
- conditioning (``inverse_condition``, ``branch_sine``, as :meth:`RPPM.conditioning`);
- reachability with the hardware's joint limits (``within_joint_limits``, with
  ``blocked_joints`` saying which joint is blocked) and platform-base collisions
  (``collision_free``).

Joint limits: :class:`rppm_opt.models.JointLimits` (docs/reference.md section 6; where each
blocked interval sits is documented there). A pose also collides when a base (a shoulder
axis of a present branch) is inside the platform triangle or within ``base_clearance`` of
it (0.02 m by default: a motor housing radius, an assumption).

:func:`workspace` gives the kinematic workspace area against the platform orientation
(thesis Figures 2.2 and 2.3) with and without joint limits. :func:`save_sweep` /
:func:`load_sweep` store a dataset as netCDF-4 (the h5netcdf engine on h5py) with its
parameters in the attributes. The module needs xarray, h5netcdf and h5py: the ``studies``
extra. :func:`sweep_command` is the
``rppm-opt sweep`` command.
"""

from __future__ import annotations

import functools
import json
import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

import rppm_opt
from rppm_opt.errors import InvalidInputError, LayoutError, ShapeError, require
from rppm_opt.models import RPPM, Geometry
from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.models.layout import parse_joint
from rppm_opt.problems.batch import (
    STATUS_ATTRS,
    PoseStatus,
    batch_capability,
    batch_inverse_condition,
    capability_arrays,
    inverse_condition_arrays,
    map_chunks,
)
from rppm_opt.problems.kernels import COMPILED, kernel
from rppm_opt.problems.limits import torque_limits

xr = require("xarray", "studies", "the pose sweeps (rppm_opt.studies.sweeps)")

__all__ = [
    "SweepCase",
    "evaluate_poses",
    "grid_axis",
    "load_sweep",
    "save_sweep",
    "sweep",
    "workspace",
]

#: Pure fx, fy and mz: the default capacity directions (N, N, N m).
DEFAULT_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "fx": (1.0, 0.0, 0.0),
    "fy": (0.0, 1.0, 0.0),
    "mz": (0.0, 0.0, 1.0),
}


#: cos t2 beyond 1 by more than this is out of reach (as RPPM.wrench_matrix decides).
REACH_TOL = 1e-12


# ---------------------------------------------------------------------- cases
def _limits_key(limits: Any, n: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    lim = torque_limits(limits, n)
    return tuple(map(float, lim.lo)), tuple(map(float, lim.hi))


@dataclass(frozen=True)
class SweepCase:
    """One layout to sweep: a robot (mechanism, actuation, modes, geometry) and its limits.

    Attributes:
        label: Name along the dataset's ``layout`` dimension.
        mechanism, actuated, modes, branches, locked, singular_tol: As :class:`RPPM`.
        torque_lo, torque_hi: Per-joint torque limits (N m), in ``actuated`` order.
        geometry: Dimensions (thesis geometry by default).
    """

    label: str
    mechanism: str
    actuated: tuple[str, ...]
    modes: tuple[int, ...]
    branches: tuple[int, ...]
    torque_lo: tuple[float, ...]
    torque_hi: tuple[float, ...]
    geometry: Geometry = field(default_factory=Geometry.thesis)
    locked: int | None = None
    singular_tol: float = 1e-6

    @classmethod
    def from_robot(cls, robot: RPPM, tau_max: Any = 4.2, label: str | None = None) -> SweepCase:
        """The case of an :class:`RPPM` with torque limits ``tau_max`` (any limit form)."""
        if robot.mechanism == "5bar":
            raise LayoutError(
                "sweeps need a 3-DOF platform (6-bar or 8-bar); the 5-bar has no moment"
            )
        lo, hi = _limits_key(tau_max, len(robot.actuated))
        return cls(
            label=label if label is not None else " ".join(robot.actuated),
            mechanism=robot.mechanism,
            actuated=robot.actuated,
            modes=robot.modes,
            branches=robot.branches,
            torque_lo=lo,
            torque_hi=hi,
            geometry=robot.geometry,
            locked=robot.layout.locked,
            singular_tol=robot.singular_tol,
        )

    @classmethod
    def preset(
        cls, name: str, tau_max: Any = 4.2, modes: Any = None, label: str | None = None, **kw
    ) -> SweepCase:
        """A named preset (:data:`rppm_opt.models.PRESETS`) labelled by its name."""
        try:
            key = tuple(modes) if isinstance(modes, list | tuple) else modes
            robot = _preset_robot(name, key, **kw)
        except TypeError:  # an unhashable argument: build it afresh
            robot = RPPM.preset(name, modes=modes, **kw)
        return cls.from_robot(robot, tau_max, label if label is not None else name)

    @classmethod
    def of(cls, item: Any, tau_max: Any = 4.2) -> SweepCase:
        """A case from a preset name, an :class:`RPPM` or a :class:`SweepCase`."""
        if isinstance(item, SweepCase):
            return item
        if isinstance(item, RPPM):
            return cls.from_robot(item, tau_max)
        if isinstance(item, str):
            return cls.preset(item, tau_max)
        raise InvalidInputError(
            f"cannot make a sweep case of {item!r}: give a preset name or an RPPM"
        )

    def robot(self) -> RPPM:
        """The :class:`RPPM` (built once per process)."""
        return _evaluator(_robot_key(self)).robot

    @property
    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Torque limits as ``(lower, upper)`` arrays."""
        return np.array(self.torque_lo), np.array(self.torque_hi)

    def describe(self) -> dict[str, Any]:
        """The case as JSON-ready data."""
        return {
            "label": self.label,
            "mechanism": self.mechanism,
            "actuated": list(self.actuated),
            "modes": list(self.modes),
            "branches": list(self.branches),
            "torque_lo": list(self.torque_lo),
            "torque_hi": list(self.torque_hi),
            "singular_tol": self.singular_tol,
        }


@functools.lru_cache(maxsize=32)
def _preset_robot(name: str, modes: Any, **kw) -> RPPM:
    """The robot of a preset, built once per process (a case only reads its layout)."""
    return RPPM.preset(name, modes=modes, **kw)


def _robot_key(case: SweepCase) -> tuple:
    """What the robot of ``case`` is built from (the key of :func:`_evaluator`'s cache)."""
    return (
        case.mechanism,
        case.actuated,
        case.modes,
        case.branches,
        case.locked,
        case.geometry,
        case.singular_tol,
    )


class _Evaluator:
    """A robot and its compiled functions mapped over blocks of poses.

    :meth:`kinematics` evaluates, through CasADi's buffer interface (no conversion of
    CasADi matrices), one function of the pose whose outputs are the robot's own
    ``wrench_matrix`` and ``ik`` expressions with their common subexpressions shared
    (``casadi.cse``: the same operations on the same values, so the same numbers), mapped
    over :attr:`BLOCK` poses at a time (one mapped function and its buffers per thread);
    :meth:`reach` does the same for ``cos t2`` alone. :meth:`mapped` is the robot's
    functions mapped one by one over a whole chunk (cached per size: the numpy path of
    :func:`evaluate_poses`, as sweeps ran before the kernels).
    """

    #: Poses per mapped call of :meth:`kinematics` and :meth:`reach`.
    BLOCK = 1024

    def __init__(self, key: tuple) -> None:
        mechanism, actuated, modes, branches, locked, geometry, tol = key
        self.robot = RPPM(
            mechanism=mechanism,
            actuated=actuated,
            modes=modes,
            geometry=geometry,
            branches=branches,
            locked=locked,
            singular_tol=tol,
        )
        r = self.robot
        self.columns = np.array(
            [
                2 * r.branches.index(parse_joint(q)[1]) + (0 if q[0] == "s" else 1)
                for q in r.actuated
            ]
        )
        self._maps: dict[tuple[str, int], Any] = {}
        pose = ca.SX.sym("pose", 3)
        a_mat, arms, cos2 = r.functions.wrench_matrix.function(pose)
        q = r.functions.ik.function(pose)[0]
        outs = ca.cse([ca.densify(o) for o in (a_mat, arms, cos2, q)])
        self.kinematics_function = ca.Function(
            "sweep_kinematics", [pose], outs, ["pose"], ["A", "relative_arms", "cos_t2", "q"]
        )
        #: ``cos_t2`` alone (the same expressions): which poses are in reach at all.
        self.reach_function = ca.Function(
            "sweep_reach", [pose], [ca.densify(cos2)], ["pose"], ["cos_t2"]
        )
        self._local = threading.local()

    def mapped(self, name: str, n: int):
        key = (name, n)
        if key not in self._maps:
            self._maps[key] = getattr(self.robot.functions, name).function.map(n)
        return self._maps[key]

    def _blocks(self, name: str) -> tuple[Any, np.ndarray, list[np.ndarray]]:
        """This thread's ``(run, arg, results)`` of ``name`` mapped over :attr:`BLOCK`."""
        blocks = getattr(self._local, "blocks", None)
        if blocks is None:
            blocks = self._local.blocks = {}
        if name not in blocks:
            f = getattr(self, name).map(self.BLOCK)
            buf, run = f.buffer()
            arg = np.zeros(f.nnz_in(0))
            res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
            buf.set_arg(0, memoryview(arg))
            for i, r in enumerate(res):
                buf.set_res(i, memoryview(r))
            blocks[name] = (buf, run, arg, res)
        return blocks[name][1:]

    def _evaluate(self, name: str, poses: np.ndarray, widths: tuple[int, ...]):
        """Outputs of ``name`` at ``poses`` ``(3, N)``, block by block: ``(N, width)``
        arrays (the last block is padded with its first pose and the padding dropped)."""
        run, arg, res = self._blocks(name)
        n, B = poses.shape[1], self.BLOCK
        outs = [np.empty((n, w)) for w in widths]
        flat = np.ascontiguousarray(poses.T)  # one pose after the other: column-major (3, N)
        for a in range(0, n, B):
            b = min(a + B, n)
            block = arg.reshape(B, 3)
            block[: b - a] = flat[a:b]
            block[b - a :] = flat[a]
            run()
            for o, r, w in zip(outs, res, widths, strict=True):
                o[a:b] = r.reshape(B, w)[: b - a]
        return outs

    def reach(self, poses: np.ndarray) -> np.ndarray:
        """``cos_t2`` ``(N, nb)`` at ``poses`` ``(3, N)`` (:attr:`reach_function`)."""
        return self._evaluate("reach_function", poses, (len(self.robot.branches),))[0]

    def kinematics(self, poses: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(cols, arms, cos2, q)`` at ``poses`` ``(3, N)``: the wrench matrices' columns
        ``(N, n, 3)`` (``A`` with its last two axes swapped), ``relative_arms`` ``(N, 2 nb)``,
        ``cos_t2`` ``(N, nb)`` and the joint angles ``(N, 3 nb)``, all new arrays."""
        r = self.robot
        n_act, nb = len(r.actuated), len(r.branches)
        cols, arms, cos2, q = self._evaluate(
            "kinematics_function", poses, (3 * n_act, 2 * nb, nb, len(r.joints))
        )
        return cols.reshape(-1, n_act, 3), arms, cos2, q


@functools.lru_cache(maxsize=32)
def _evaluator(key: tuple) -> _Evaluator:
    return _Evaluator(key)


# ---------------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class _Options:
    directions: tuple[tuple[float, float, float], ...]
    joint_limits: JointLimits
    base_clearance: float | None
    capability: bool = True
    compiled: bool | None = None


def _point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance from a point ``p`` (2,) to each triangle ``tri`` (N, 3, 2); 0 inside."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]

    def cross(u, v):
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    d1, d2, d3 = cross(b - a, p - a), cross(c - b, p - b), cross(a - c, p - c)
    inside = ((d1 >= 0) & (d2 >= 0) & (d3 >= 0)) | ((d1 <= 0) & (d2 <= 0) & (d3 <= 0))

    def seg(u, v):
        uv = v - u
        t = np.clip(np.sum((p - u) * uv, axis=1) / np.sum(uv * uv, axis=1), 0.0, 1.0)
        return np.linalg.norm(p - (u + t[:, None] * uv), axis=1)

    dist = np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a))
    return np.where(inside, 0.0, dist)


@kernel
def _collision_free_kernel(poses, offsets, bases, clearance, out):  # pragma: no cover
    """``out[p]`` &= every base is at least ``clearance`` from the platform triangle of
    pose ``p`` (outside it): :func:`_point_triangle_distance` one pose at a time."""
    N = poses.shape[1]
    tx = np.empty(3)
    ty = np.empty(3)
    for p in range(N):
        c = math.cos(poses[2, p])
        s = math.sin(poses[2, p])
        for k in range(3):
            tx[k] = poses[0, p] + c * offsets[k, 0] - s * offsets[k, 1]
            ty[k] = poses[1, p] + s * offsets[k, 0] + c * offsets[k, 1]
        for j in range(bases.shape[0]):
            px = bases[j, 0]
            py = bases[j, 1]
            n_pos = 0
            n_neg = 0
            dist = np.inf
            for k in range(3):
                ux = tx[k]
                uy = ty[k]
                vx = tx[(k + 1) % 3]
                vy = ty[(k + 1) % 3]
                ex = vx - ux
                ey = vy - uy
                wx = px - ux
                wy = py - uy
                cr = ex * wy - ey * wx
                if cr >= 0.0:
                    n_pos += 1
                if cr <= 0.0:
                    n_neg += 1
                t = (wx * ex + wy * ey) / (ex * ex + ey * ey)
                t = min(max(t, 0.0), 1.0)
                dx = px - (ux + t * ex)
                dy = py - (uy + t * ey)
                dist = min(dist, math.sqrt(dx * dx + dy * dy))
            if n_pos == 3 or n_neg == 3:
                dist = 0.0
            if not dist >= clearance:
                out[p] = False


def evaluate_poses(case: SweepCase, poses: np.ndarray, options: _Options) -> dict[str, np.ndarray]:
    """Every sweep quantity at ``poses`` ``(3, N)`` for one case (the chunk function).

    Never raises for a bad pose: unreachable, singular and degenerate poses get a status
    code and NaN values. ``options.compiled`` (None: whether numba is installed,
    :data:`rppm_opt.problems.kernels.COMPILED`) chooses between two evaluations that give
    the same values to rounding:

    - the kernels: ``cos t2`` alone at every pose (which poses are in reach), then one
      mapped CasADi function for the wrench matrix, arms and joint angles at the poses in
      reach only, then the per-pose kernels
      (:func:`~rppm_opt.problems.batch.capability_arrays`,
      :func:`~rppm_opt.problems.batch.inverse_condition_arrays`, the collision check);
    - the numpy path (False): the robot's functions mapped one by one over every pose,
      then :func:`~rppm_opt.problems.batch.batch_capability`'s vectorised reductions.
    """
    ev = _evaluator(_robot_key(case))
    poses = np.ascontiguousarray(poses, dtype=float)
    if COMPILED if options.compiled is None else options.compiled:
        return _evaluate_kernels(ev, case, poses, options)
    return _evaluate_numpy(ev, case, poses, options)


_SCALARS = ("worst_force", "moment_ccw", "moment_cw", "max_moment_ccw", "max_moment_cw")


def _evaluate_kernels(
    ev: _Evaluator, case: SweepCase, poses: np.ndarray, options: _Options
) -> dict[str, np.ndarray]:
    robot = ev.robot
    n_pose = poses.shape[1]
    unreachable = np.any(np.abs(ev.reach(poses)) > 1.0 + REACH_TOL, axis=1)
    idx = np.flatnonzero(~unreachable)
    sub = np.ascontiguousarray(poses[:, idx])
    cols, arms, cos2, q = ev.kinematics(sub)
    n = len(idx)
    act_arms = arms[:, ev.columns]
    singular = np.any(np.abs(act_arms) < robot.singular_tol, axis=1) | ~np.all(
        np.isfinite(act_arms), axis=1
    )
    status = np.where(singular, PoseStatus.SINGULAR, PoseStatus.OK).astype(np.int8)
    # conditioning, as RPPM.conditioning
    with np.errstate(invalid="ignore"):
        sine = np.min(np.sqrt(np.clip(1.0 - cos2**2, 0.0, 1.0)), axis=1)
    ic = inverse_condition_arrays(
        cols, robot.characteristic_length, np.ones(n, np.bool_), np.zeros(n)
    )
    # joint limits
    blocked = options.joint_limits.blocked_mask(robot.joints, q)
    within = ~blocked.any(axis=1)
    blocked_bits = (blocked * (1 << np.arange(len(robot.joints)))).sum(axis=1)
    # platform-base collision
    clear = np.ones(n, dtype=bool)
    if options.base_clearance is not None:
        g = robot.geometry
        bases = np.ascontiguousarray(g.bases[[j - 1 for j in robot.branches]], dtype=float)
        offsets = np.ascontiguousarray(g.wrist_offsets, dtype=float)
        _collision_free_kernel(sub, offsets, bases, options.base_clearance, clear)
    # capability
    dirs = np.array(options.directions)
    if options.capability:
        lo, hi = case.limits
        cap, values, degenerate = capability_arrays(cols, lo, hi, dirs, status == PoseStatus.OK)
        status[degenerate] = PoseStatus.DEGENERATE
    else:
        cap, values = np.full((n, len(dirs)), np.nan), np.full((n, len(_SCALARS)), np.nan)

    def spread(values: np.ndarray, fill: Any, dtype: Any = float) -> np.ndarray:
        full = np.full((n_pose, *values.shape[1:]), fill, dtype=dtype)
        full[idx] = values
        return full

    out = {
        "branch_sine": spread(sine, np.nan),
        "inverse_condition": spread(ic, np.nan),
        "within_joint_limits": spread(within, False, bool),
        "blocked_joints": spread(blocked_bits, 0, np.int16),
        "collision_free": spread(clear, False, bool),
        "capacity": spread(cap, np.nan),
    }
    for i, k in enumerate(_SCALARS):
        out[k] = spread(values[:, i], np.nan)
    out["status"] = spread(status, PoseStatus.UNREACHABLE, np.int8)
    return out


def _evaluate_numpy(
    ev: _Evaluator, case: SweepCase, poses: np.ndarray, options: _Options
) -> dict[str, np.ndarray]:
    robot = ev.robot
    n_pose = poses.shape[1]
    n_act = len(robot.actuated)
    a_flat, arms, cos2 = ev.mapped("wrench_matrix", n_pose)(poses)
    A = np.asarray(a_flat).reshape(3, n_pose, n_act).transpose(1, 0, 2)
    arms = np.asarray(arms).T
    cos2 = np.asarray(cos2).T
    unreachable = np.any(np.abs(cos2) > 1.0 + REACH_TOL, axis=1)
    act_arms = arms[:, ev.columns]
    singular = ~unreachable & (
        np.any(np.abs(act_arms) < robot.singular_tol, axis=1)
        | ~np.all(np.isfinite(act_arms), axis=1)
    )
    status = np.full(n_pose, PoseStatus.OK, dtype=np.int8)
    status[unreachable] = PoseStatus.UNREACHABLE
    status[singular] = PoseStatus.SINGULAR
    reach = ~unreachable

    out: dict[str, np.ndarray] = {}
    # conditioning, as RPPM.conditioning (defined wherever the pose is reachable)
    with np.errstate(invalid="ignore"):
        sine = np.min(np.sqrt(np.clip(1.0 - cos2**2, 0.0, 1.0)), axis=1)
    out["branch_sine"] = np.where(reach, sine, np.nan)
    ic = np.full(n_pose, np.nan)
    if reach.any():
        ic[reach] = batch_inverse_condition(A[reach], robot.characteristic_length, False)
    out["inverse_condition"] = ic

    # joint limits
    q = np.asarray(ev.mapped("ik", n_pose)(poses)[0]).T
    blocked = options.joint_limits.blocked_mask(robot.joints, q) & reach[:, None]
    out["within_joint_limits"] = reach & ~blocked.any(axis=1)
    out["blocked_joints"] = (
        (blocked * (1 << np.arange(len(robot.joints)))).sum(axis=1).astype(np.int16)
    )

    # platform-base collision
    g = robot.geometry
    c, s = np.cos(poses[2]), np.sin(poses[2])
    off = g.wrist_offsets
    tri = np.stack(
        [
            poses[0][:, None] + c[:, None] * off[:, 0] - s[:, None] * off[:, 1],
            poses[1][:, None] + s[:, None] * off[:, 0] + c[:, None] * off[:, 1],
        ],
        axis=-1,
    )
    clear = np.ones(n_pose, dtype=bool)
    if options.base_clearance is not None:
        for j in robot.branches:
            clear &= _point_triangle_distance(g.bases[j - 1], tri) >= options.base_clearance
    out["collision_free"] = clear & reach

    # capability
    n_dir = len(options.directions)
    names = ("worst_force", "moment_ccw", "moment_cw", "max_moment_ccw", "max_moment_cw")
    cap = np.full((n_pose, n_dir), np.nan)
    scalars = {k: np.full(n_pose, np.nan) for k in names}
    if options.capability:
        ok = status == PoseStatus.OK
        if ok.any():
            bc = batch_capability(A[ok], case.limits, np.array(options.directions), False)
            idx = np.flatnonzero(ok)
            status[idx[bc.degenerate]] = PoseStatus.DEGENERATE
            cap[ok] = bc.capacity
            for k in names:
                scalars[k][ok] = getattr(bc, k)
    out["capacity"] = cap
    out.update(scalars)
    out["status"] = status
    return out


def _evaluate_chunk(job: tuple[SweepCase, _Options, np.ndarray]) -> dict[str, np.ndarray]:
    case, options, poses = job
    return evaluate_poses(case, poses, options)


# ---------------------------------------------------------------------- datasets
_VAR_ATTRS: dict[str, dict[str, str]] = {
    "capacity": {
        "long_name": "capacity along the direction",
        "units": "N for a force direction, N m for a moment direction (per unit direction)",
    },
    "worst_force": {
        "long_name": "worst-case force capacity (largest force reachable in every direction "
        "of the plane at mz = 0)",
        "units": "N",
    },
    "moment_ccw": {"long_name": "pure-moment capacity, counter-clockwise", "units": "N m"},
    "moment_cw": {"long_name": "pure-moment capacity, clockwise", "units": "N m"},
    "max_moment_ccw": {
        "long_name": "largest counter-clockwise moment anywhere in the wrench set",
        "units": "N m",
    },
    "max_moment_cw": {
        "long_name": "largest clockwise moment anywhere in the wrench set",
        "units": "N m",
    },
    "inverse_condition": {
        "long_name": "inverse condition number of [$'*] (moment row / platform circumradius)",
        "units": "1",
    },
    "branch_sine": {"long_name": "smallest |sin t2| over the branches", "units": "1"},
    "within_joint_limits": {"long_name": "reachable with every joint outside its blocked range"},
    "collision_free": {"long_name": "reachable without a base inside or near the platform"},
}


def grid_axis(spec: str | Sequence[float] | float) -> np.ndarray:
    """An axis from ``"start:stop:num"`` (inclusive, like ``linspace``), a list or a number.

    Raises:
        InvalidInputError: text that is neither ``"start:stop:num"`` nor comma-separated
            numbers.
    """
    if isinstance(spec, str):
        parts = spec.split(":")
        try:
            if len(parts) == 3:
                return np.linspace(float(parts[0]), float(parts[1]), int(parts[2]))
            return np.array([float(v) for v in spec.split(",")])
        except ValueError:
            raise InvalidInputError(
                f"a grid axis is 'start:stop:num' or comma-separated numbers, got {spec!r}"
            ) from None
    return np.atleast_1d(np.asarray(spec, dtype=float))


def _directions(directions: Any) -> tuple[list[str], np.ndarray]:
    if directions is None:
        directions = DEFAULT_DIRECTIONS
    if isinstance(directions, Mapping):
        names = [str(k) for k in directions]
        d = np.array([directions[k] for k in directions], dtype=float)
    else:
        d = np.atleast_2d(np.asarray(directions, dtype=float))
        names = [f"d{k}" for k in range(len(d))]
    if d.ndim != 2 or d.shape[1] != 3:
        raise ShapeError(
            f"directions must be (D, 3) wrench directions, got shape {d.shape}: {d.tolist()}"
        )
    return names, d


def sweep(
    layouts: Any = "8bar-3dor",
    x: Any = None,
    y: Any = None,
    phi: Any = 0.0,
    poses: Any = None,
    directions: Any = None,
    tau_max: Any = 4.2,
    joint_limits: JointLimits | None = None,
    base_clearance: float | None = 0.02,
    capability: bool = True,
    chunk_size: int = 20_000,
    executor: Any = None,
    progress: Callable[[int, int], Any] | None = None,
    compiled: bool | None = None,
) -> xr.Dataset:
    """Sweep capability, reachability and conditioning over poses for one or more layouts.

    Args:
        layouts: A preset name, an :class:`RPPM`, a :class:`SweepCase`, or a list of them
            (different layouts, modes or torque limits: one entry each).
        x, y, phi: Grid axes (m, m, rad; arrays, numbers or ``"start:stop:num"``); the grid
            is their outer product. ``x``/``y`` default to 0..0.5 and -0.1..0.45 by 0.01 m.
        poses: Instead of a grid, an ``(N, 3)`` list of poses (dimension ``pose``).
        directions: Capacity directions: ``{name: (fx, fy, mz)}`` or a ``(D, 3)`` array;
            pure fx, fy and mz by default.
        tau_max: Torque limits for layouts given by name or robot (any limit form).
        joint_limits: Blocked joint ranges (:meth:`JointLimits.thesis` by default; pass
            :meth:`JointLimits.none` for none).
        base_clearance: Smallest allowed distance between a base and the platform (m);
            None skips the collision check.
        capability: Compute the capability variables (False: kinematics only, faster).
        chunk_size: Poses per chunk (the unit of work and of progress).
        executor: None (run here), a :class:`concurrent.futures.Executor` or a
            ``dask.distributed.Client``; chunks of every layout are spread over it.
        progress: ``progress(done, total)`` in poses, or None (see
            :func:`~rppm_opt.problems.batch.map_chunks`).
        compiled: How each chunk is evaluated (see :func:`evaluate_poses`): None, the
            per-pose kernels where numba is installed (decided in the process that runs the
            chunk) and the numpy path elsewhere; False, the numpy path; True, the kernels
            (as plain Python, slowly, without numba). The values agree to rounding.

    Returns:
        A dataset with dimensions ``layout`` and ``(phi, y, x)`` (grid) or ``pose`` (list),
        plus ``direction`` for ``capacity``; the parameters are in its attributes. Poses
        out of reach, singular or degenerate are values in it (NaN, ``reachable`` False),
        not errors.

    Raises:
        InvalidInputError: a layout that is neither a preset name, an :class:`RPPM` nor a
            :class:`SweepCase`; two layouts with the same label; an axis text that is not
            ``"start:stop:num"`` or numbers; no pose to sweep.
        LayoutError: an unknown preset, or a 5-bar (a sweep needs a 3-DOF platform).
        TorqueLimitError: invalid ``tau_max``.
        ShapeError: ``poses`` not ``(N, 3)``, ``directions`` not ``(D, 3)``.
    """
    if isinstance(layouts, (str, RPPM, SweepCase)):
        layouts = [layouts]
    cases = [SweepCase.of(item, tau_max) for item in layouts]
    labels = [c.label for c in cases]
    if len(set(labels)) != len(labels):
        raise InvalidInputError(f"layout labels must be distinct, got {labels}")
    jl = joint_limits if joint_limits is not None else JointLimits.thesis(cases[0].geometry)
    dir_names, dirs = _directions(directions)
    clearance = None if base_clearance is None else float(base_clearance)
    options = _Options(
        tuple(tuple(map(float, d)) for d in dirs),
        jl,
        clearance,
        capability,
        None if compiled is None else bool(compiled),
    )

    if poses is not None:
        P = np.atleast_2d(np.asarray(poses, dtype=float))
        if P.shape[1] != 3:
            raise ShapeError(f"poses must have shape (N, 3), got {P.shape}")
        pose_dims: tuple[str, ...] = ("pose",)
        shape: tuple[int, ...] = (len(P),)
        coords: dict[str, Any] = {
            "x": ("pose", P[:, 0]),
            "y": ("pose", P[:, 1]),
            "phi": ("pose", P[:, 2]),
        }
        flat = P.T
    else:
        xs = grid_axis(x if x is not None else "0:0.5:51")
        ys = grid_axis(y if y is not None else "-0.1:0.45:56")
        ps = grid_axis(phi)
        pose_dims = ("phi", "y", "x")
        shape = (len(ps), len(ys), len(xs))
        coords = {"phi": ps, "y": ys, "x": xs}
        PP, YY, XX = np.meshgrid(ps, ys, xs, indexing="ij")
        flat = np.stack([XX.ravel(), YY.ravel(), PP.ravel()])
    n = flat.shape[1]
    if n == 0:
        raise InvalidInputError(
            f"no poses to sweep: the {'list of poses' if poses is not None else 'grid'} "
            f"has shape {shape}"
        )
    step = max(1, int(chunk_size))
    bounds = [(i, min(i + step, n)) for i in range(0, n, step)]
    jobs = [(c, options, flat[:, a:b]) for c in cases for a, b in bounds]
    results = map_chunks(
        _evaluate_chunk,
        jobs,
        executor=executor,
        progress=progress,
        weights=[b - a for _ in cases for a, b in bounds],
    )
    per_case = [results[k * len(bounds) : (k + 1) * len(bounds)] for k in range(len(cases))]
    merged = {
        key: np.stack([np.concatenate([r[key] for r in chunks]) for chunks in per_case])
        for key in results[0]
    }

    data_vars: dict[str, Any] = {}
    for key, arr in merged.items():
        if key == "capacity":
            arr = np.moveaxis(arr, 2, 1).reshape(len(cases), len(dirs), *shape)
            dims = ("layout", "direction", *pose_dims)
        else:
            arr = arr.reshape(len(cases), *shape)
            dims = ("layout", *pose_dims)
        data_vars[key] = (dims, arr, dict(_VAR_ATTRS.get(key, {})))
    data_vars["status"][2].update(STATUS_ATTRS)
    robots = [c.robot() for c in cases]
    data_vars["blocked_joints"][2].update(
        {
            "long_name": "blocked joints as a bit mask",
            "description": "bit k set when joint k of the layout's 'joints' coordinate is "
            "inside its blocked range",
        }
    )
    ds = xr.Dataset(data_vars, coords=coords)
    ds = ds.assign_coords(
        layout=labels,
        direction=dir_names,
        direction_wrench=(("direction", "component"), dirs),
        component=["fx", "fy", "mz"],
        actuated=("layout", [" ".join(c.actuated) for c in cases]),
        modes=("layout", [" ".join(str(m) for m in c.modes) for c in cases]),
        joints=("layout", [" ".join(r.joints) for r in robots]),
        dor=("layout", np.array([r.dor for r in robots], dtype=np.int16)),
        torque_lo=(("layout", "actuator"), _pad([c.torque_lo for c in cases])),
        torque_hi=(("layout", "actuator"), _pad([c.torque_hi for c in cases])),
    )
    ds["x"].attrs.update(long_name="platform centre x", units="m")
    ds["y"].attrs.update(long_name="platform centre y", units="m")
    ds["phi"].attrs.update(long_name="platform orientation phi", units="rad")
    ds["torque_lo"].attrs.update(units="N m", description="NaN past the layout's actuators")
    ds["torque_hi"].attrs.update(units="N m", description="NaN past the layout's actuators")
    g = cases[0].geometry
    ds.attrs.update(
        title="RPPM pose sweep",
        software=f"rppm_opt {rppm_opt.__version__}",
        cases=json.dumps([c.describe() for c in cases]),
        geometry=json.dumps(
            {
                "links": g.links.tolist(),
                "bases": g.bases.tolist(),
                "wrist_offsets": g.wrist_offsets.tolist(),
            }
        ),
        joint_limits=json.dumps(jl.to_dict()),
        base_clearance_m=np.nan if clearance is None else clearance,
        worst_force_mz=0.0,
        moment_reference="platform centre",
        force_axes="global",
        reach_tol=REACH_TOL,
        capability_computed=int(bool(capability)),
    )
    return ds


def _pad(rows: Sequence[Sequence[float]]) -> np.ndarray:
    width = max(len(r) for r in rows)
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


# ---------------------------------------------------------------------- workspace
def workspace(
    layout: Any = "8bar-3dor",
    phi: Any = "-1.5708:1.5708:37",
    resolution: float = 0.005,
    x: Any = None,
    y: Any = None,
    joint_limits: JointLimits | None = None,
    base_clearance: float | None = 0.02,
    executor: Any = None,
    progress: Callable[[int, int], Any] | None = None,
) -> xr.Dataset:
    """Kinematic workspace against platform orientation, with and without joint limits.

    The reachable set at each ``phi`` is sampled on a square grid of spacing ``resolution``
    covering every base's reach disc; its area is the number of reachable cells times the
    cell area (thesis Figures 2.2 and 2.3).

    Returns:
        Dataset over ``(phi, y, x)``: ``reachable`` (every branch reaches, no limits),
        ``reachable_limited`` (also inside the joint limits and collision-free), and over
        ``phi``: ``area`` and ``area_limited`` (m^2).
    """
    case = SweepCase.of(layout)
    g = case.geometry
    robot = case.robot()
    if x is None or y is None:
        reach = max(g.reach(j)[1] for j in robot.branches)
        lo = g.bases.min(axis=0) - reach
        hi = g.bases.max(axis=0) + reach
        n_x = int(np.ceil((hi[0] - lo[0]) / resolution)) + 1
        n_y = int(np.ceil((hi[1] - lo[1]) / resolution)) + 1
        x = np.linspace(lo[0], lo[0] + (n_x - 1) * resolution, n_x) if x is None else x
        y = np.linspace(lo[1], lo[1] + (n_y - 1) * resolution, n_y) if y is None else y
    ds = sweep(
        case,
        x=x,
        y=y,
        phi=phi,
        joint_limits=joint_limits,
        base_clearance=base_clearance,
        capability=False,
        executor=executor,
        progress=progress,
    ).isel(layout=0)
    xs, ys = ds["x"].values, ds["y"].values
    cell = float(np.mean(np.diff(xs)) * np.mean(np.diff(ys)))
    reachable = ds["status"] != PoseStatus.UNREACHABLE
    limited = reachable & ds["within_joint_limits"] & ds["collision_free"]
    out = xr.Dataset(
        {
            "reachable": reachable,
            "reachable_limited": limited,
            "area": reachable.sum(("x", "y")) * cell,
            "area_limited": limited.sum(("x", "y")) * cell,
        },
        attrs={**ds.attrs, "title": "RPPM kinematic workspace", "cell_area_m2": cell},
    )
    out["area"].attrs.update(long_name="reachable area, no joint limits", units="m^2")
    out["area_limited"].attrs.update(
        long_name="reachable area within joint limits, collision-free", units="m^2"
    )
    out["reachable"].attrs.update(long_name="every branch reaches its wrist")
    out["reachable_limited"].attrs.update(
        long_name="reachable within the joint limits and without platform-base collision"
    )
    return out


# ---------------------------------------------------------------------- storage
#: netCDF-4 (HDF5) through h5netcdf and h5py, both in the ``studies`` extra.
NETCDF_ENGINE = "h5netcdf"


def save_sweep(ds: xr.Dataset, path: str | Path) -> Path:
    """Write a sweep dataset as netCDF-4; returns the path.

    Raises:
        MissingExtraError: h5netcdf or h5py is not installed (the ``studies`` extra).
    """
    _require_netcdf()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ds.to_netcdf(path, engine=NETCDF_ENGINE)
    return path


def load_sweep(path: str | Path) -> xr.Dataset:
    """Read a dataset written by :func:`save_sweep` (into memory; the file is closed).

    Raises:
        MissingExtraError: h5netcdf or h5py is not installed (the ``studies`` extra).
    """
    _require_netcdf()
    return xr.load_dataset(path, engine=NETCDF_ENGINE)


def _require_netcdf() -> None:
    require("h5py", "studies", "a sweep's netCDF file")
    require("h5netcdf", "studies", "a sweep's netCDF file")
