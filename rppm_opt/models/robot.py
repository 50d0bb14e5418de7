"""The RPPM as one object: layout, compiled CasADi functions and numeric wrappers.

Construction builds, once, SX expressions of the pose (x, y, phi) for every present branch
(IDS in its working mode, elbow and wrist positions, joint screws, associated-reciprocal
screws and their weights) and compiles them into :class:`casadi.Function` objects. The
numeric methods (:meth:`RPPM.ik`, :meth:`RPPM.wrench_matrix`, ...) only call those
functions and check the answers: nothing symbolic is built per call.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np

from rppm_opt.errors import (
    InvalidInputError,
    LayoutError,
    NonFiniteInputError,
    SensingError,
    ShapeError,
    SingularPoseError,
    UnknownJointError,
    UnreachablePoseError,
)
from rppm_opt.models.geometry import Geometry
from rppm_opt.models.kinematics import (
    BranchConstraint,
    branch_ik,
    rot,
    solve_platform,
    solve_point,
)
from rppm_opt.models.layout import PRESETS, Layout, parse_joint
from rppm_opt.models.pose import Pose, _fmt_pose, _pose_array
from rppm_opt.models.screws import force_screw, planar_wrench, reciprocal_product, revolute_screw

__all__ = ["RPPM", "Conditioning", "Screws"]


class Conditioning(NamedTuple):
    """How far a pose is from a singularity (1 is far, 0 is singular).

    Attributes:
        inverse_condition: smallest over largest singular value of the wrench matrix with
            its moment row divided by the platform's characteristic length (parallel,
            "type II" singularities; 0 when the platform gains a free motion).
        branch_sine: smallest |sin t2| over the present branches (a branch stretched or
            folded: serial, "type I" singularities, where shoulder weights blow up).
    """

    inverse_condition: float
    branch_sine: float


@dataclass(frozen=True)
class Screws:
    """Screws of every present branch at one pose (6-D Plücker columns, about the origin).

    Attributes:
        joints: names of the columns of ``joint``: s_j, e_j, w_j of each branch.
        joint: (6, 3 nb) unit joint screws.
        reciprocal: (6, 2 nb) unit associated-reciprocal screws of s_j and e_j.
        weights: (2 nb,) 1 / (joint screw (x) its associated-reciprocal screw).
    """

    joints: tuple[str, ...]
    joint: np.ndarray
    reciprocal: np.ndarray
    weights: np.ndarray


#: A wrist closer to its base than this fraction of the branch's reach makes the shoulder
#: angle undetermined (its rounding error grows as eps over this ratio; the distance is
#: computed from cos t2, whose rounding limits it to about 1e-8 of the reach).
WRIST_ON_BASE_RTOL = 1e-7


class RPPM:
    """The Reconfigurable Planar Parallel Manipulator in one mechanism and actuation layout.

    Args:
        mechanism: ``"8bar"``, ``"6bar"`` or ``"5bar"``.
        actuated: actuated joint names (column order of the wrench matrix), e.g.
            ``("s1", "s2", "s3")``. At least as many as the DOF; wrists are passive.
        modes: working mode of each present branch, the sign of its elbow angle (-1, the
            thesis's assembly, by default, or +1); a single int applies to all.
        geometry: dimensions; :meth:`Geometry.thesis` by default.
        branches: the two branches of a 6-bar or 5-bar; by default those the actuated
            joints use, else (1, 2).
        locked: 5-bar only: the branch whose forearm is locked to the platform (the first
            by default). Its forearm and the platform act as one link of length
            ``geometry.links[locked - 1, 1]`` reaching the other branch's wrist, which is
            the end point.
        singular_tol: an actuated joint whose associated-reciprocal moment arm, divided by
            its link length, falls below this is treated as singular.

    Example:
        >>> robot = RPPM.thesis()
        >>> A = robot.wrench_matrix(Pose(0.25, 0.18, -np.pi / 12))
    """

    def __init__(
        self,
        mechanism: str = "8bar",
        actuated=("s1", "s2", "s3"),
        modes=None,
        geometry: Geometry | None = None,
        branches=None,
        locked: int | None = None,
        singular_tol: float = 1e-6,
    ) -> None:
        self.layout = Layout.build(mechanism, actuated, modes, branches, locked)
        self.geometry = geometry if geometry is not None else Geometry.thesis()
        try:
            tol = float(singular_tol)
        except (TypeError, ValueError):
            tol = math.nan
        if not (math.isfinite(tol) and 0.0 <= tol < 1.0):
            raise InvalidInputError(
                f"singular_tol must be a number in [0, 1) (a moment arm over a link length); "
                f"got {singular_tol!r}"
            )
        self.singular_tol = tol
        self._columns = self._actuated_columns()
        self._links = np.array([self.geometry.links[j - 1] for j in self.branches], dtype=float)
        self._build()

    # ------------------------------------------------------------------ construction
    @classmethod
    def thesis(cls, **kwargs) -> RPPM:
        """The thesis's Chapter 5 machine: 8-bar, all six joints actuated, modes -1.

        Columns of the wrench matrix in the thesis's order (s1, s2, s3, e1, e2, e3).
        """
        kwargs.setdefault("actuated", ("s1", "s2", "s3", "e1", "e2", "e3"))
        return cls(mechanism="8bar", **kwargs)

    @classmethod
    def preset(cls, name: str, **kwargs) -> RPPM:
        """A named thesis layout (see :data:`rppm_opt.models.PRESETS`)."""
        if name not in PRESETS:
            raise LayoutError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
        p = PRESETS[name]
        if p.branches is not None:
            kwargs.setdefault("branches", p.branches)
        return cls(mechanism=p.mechanism, actuated=p.actuated, **kwargs)

    def _actuated_columns(self) -> list[int]:
        # index of each actuated joint among (s_j, e_j) of the present branches
        cols = []
        for q in self.actuated:
            kind, j = parse_joint(q)
            cols.append(2 * self.branches.index(j) + (0 if kind == "s" else 1))
        return cols

    def _end_points(self, pose_sx):
        """Symbolic target point of each present branch (wrist, or the 5-bar end point)."""
        c = pose_sx[:2]
        if self.mechanism == "5bar":
            return [c for _ in self.branches]
        r = rot(pose_sx[2])
        return [c + r @ ca.DM(self.geometry.wrist_offsets[j - 1]) for j in self.branches]

    def _build(self) -> None:
        g = self.geometry
        pose = ca.SX.sym("pose", 3)
        centre = pose[:2]
        q, cos2, elbows, wrists = [], [], [], []
        jscrews, rscrews, arms = [], [], []
        for j, w in zip(self.branches, self._end_points(pose), strict=True):
            base = ca.DM(g.bases[j - 1])
            l1, l2 = g.links[j - 1]
            t1, t2, c2 = branch_ik(base, l1, l2, w, self.layout.mode_of(j))
            e = base + l1 * ca.vertcat(ca.cos(t1), ca.sin(t1))
            q += [t1, t2, ca.atan2(ca.sin(pose[2] - t1 - t2), ca.cos(pose[2] - t1 - t2))]
            cos2.append(c2)
            elbows.append(e)
            wrists.append(w)
            s_screw, e_screw, w_screw = revolute_screw(base), revolute_screw(e), revolute_screw(w)
            jscrews += [s_screw, e_screw, w_screw]
            u_s = (w - e) / l2
            u_e = (w - base) / ca.norm_2(w - base)
            r_s, r_e = force_screw(u_s, w), force_screw(u_e, w)
            rscrews += [r_s, r_e]
            arms += [reciprocal_product(s_screw, r_s), reciprocal_product(e_screw, r_e)]
        arms_v = ca.vertcat(*arms)
        weights = 1.0 / arms_v
        rmat = ca.horzcat(*rscrews)
        cols_global, cols_platform = [], []
        rt = rot(pose[2]).T
        for k in self._columns:
            wr = planar_wrench(rmat[:, k], centre) * weights[k]
            if self.mechanism == "5bar":
                cols_global.append(wr[:2])
                cols_platform.append(wr[:2])
            else:
                cols_global.append(wr)
                cols_platform.append(ca.vertcat(rt @ wr[:2], wr[2]))
        a_global = ca.horzcat(*cols_global)
        a_platform = ca.horzcat(*cols_platform)
        qv, c2v = ca.vertcat(*q), ca.vertcat(*cos2)
        # wrist forces -> (s_j, e_j) torques: tau_s = (w - b) x F, tau_e = (w - e) x F
        nb = len(self.branches)
        torque_map = ca.SX.zeros(2 * nb, 2 * nb)
        for k, j in enumerate(self.branches):
            rb, re = wrists[k] - ca.DM(g.bases[j - 1]), wrists[k] - elbows[k]
            torque_map[2 * k, 2 * k : 2 * k + 2] = ca.horzcat(-rb[1], rb[0])
            torque_map[2 * k + 1, 2 * k : 2 * k + 2] = ca.horzcat(-re[1], re[0])
        arm_scale = ca.DM([g.links[j - 1, k] for j in self.branches for k in (0, 1)])
        self.functions = _Functions(
            ik=_compiled("ik", [pose], [qv, c2v], ["pose"], ["q", "cos_t2"]),
            wrench_matrix=_compiled(
                "wrench_matrix",
                [pose],
                [a_global, arms_v / arm_scale, c2v],
                ["pose"],
                ["A", "relative_arms", "cos_t2"],
            ),
            wrench_matrix_platform=_compiled(
                "wrench_matrix_platform",
                [pose],
                [a_platform, arms_v / arm_scale, c2v],
                ["pose"],
                ["A", "relative_arms", "cos_t2"],
            ),
            points=_compiled(
                "points",
                [pose],
                [ca.horzcat(*elbows).T, ca.horzcat(*wrists).T],
                ["pose"],
                ["elbows", "wrists"],
            ),
            torque_map=_compiled(
                "torque_map", [pose], [torque_map, c2v], ["pose"], ["M", "cos_t2"]
            ),
            screws=_compiled(
                "screws",
                [pose],
                [ca.horzcat(*jscrews), rmat, weights],
                ["pose"],
                ["joint", "reciprocal", "weights"],
            ),
        )

    # ------------------------------------------------------------------ layout
    @property
    def mechanism(self) -> str:
        return self.layout.mechanism

    @property
    def branches(self) -> tuple[int, ...]:
        return self.layout.branches

    @property
    def actuated(self) -> tuple[str, ...]:
        """Actuated joints: the column order of the wrench matrix."""
        return self.layout.actuated

    @property
    def joints(self) -> tuple[str, ...]:
        """Every joint of the present branches, in the order of :meth:`ik_array`."""
        return self.layout.joints

    @property
    def modes(self) -> tuple[int, ...]:
        return self.layout.modes

    @property
    def dof(self) -> int:
        return self.layout.dof

    @property
    def dor(self) -> int:
        return self.layout.dor

    @property
    def characteristic_length(self) -> float:
        """Platform circumradius (the 5-bar: link length): scales moments against forces."""
        if self.mechanism == "5bar":
            return float(self.geometry.links[self.branches[0] - 1, 0])
        off = self.geometry.wrist_offsets
        return float(np.mean(np.linalg.norm(off - off.mean(axis=0), axis=1)))

    def __repr__(self) -> str:
        return (
            f"RPPM(mechanism={self.mechanism!r}, actuated={self.actuated}, "
            f"modes={self.modes}, branches={self.branches})"
        )

    @property
    def actuated_columns(self) -> tuple[int, ...]:
        """Index of each actuated joint among the (s_j, e_j) columns of the present
        branches (the columns of the torque map and of the relative moment arms)."""
        return tuple(self._columns)

    def explain_wrench_matrix(self, pose, cos2: np.ndarray, rel_arms: np.ndarray) -> None:
        """Raise the error that says why ``pose`` has no wrench matrix, given its IDS's
        ``cos t2`` and the relative moment arms (the values a compiled cycle computed);
        return quietly when it has one.

        Raises:
            UnreachablePoseError: a branch does not close at ``pose``.
            SingularPoseError: an actuated joint's weight is unbounded there.
        """
        p = np.asarray(pose, dtype=float)
        self._check_reach(p, np.asarray(cos2, dtype=float))
        self._check_singular(p, np.asarray(rel_arms, dtype=float))

    # ------------------------------------------------------------------ checks
    def _check_reach(self, pose: np.ndarray, cos2: np.ndarray) -> None:
        if np.abs(cos2).max() <= 1.0 + 1e-12:
            return
        bad = np.flatnonzero(np.abs(cos2) > 1.0 + 1e-12)
        wrists = self.functions.points(pose)[1]
        msgs = []
        for k in bad:
            j = self.branches[k]
            inner, outer = self.geometry.reach(j)
            dist = float(np.linalg.norm(wrists[k] - self.geometry.bases[j - 1]))
            if dist > outer:
                msgs.append(
                    f"branch {j} is {dist - outer:.4g} m out of reach "
                    f"(wrist {dist:.4g} m from its base, reach {outer:.4g} m)"
                )
            else:
                msgs.append(
                    f"branch {j} wrist is {inner - dist:.4g} m inside its inner "
                    f"reach radius {inner:.4g} m"
                )
        raise UnreachablePoseError(f"pose {_fmt_pose(pose)} unreachable: " + "; ".join(msgs))

    def _check_wrist_on_base(self, pose: np.ndarray, cos2: np.ndarray) -> None:
        # |w - b|^2 = l1^2 + l2^2 + 2 l1 l2 cos t2: zero only for l1 = l2, folded; there the
        # shoulder angle atan2(0, 0) is any angle at all
        links = self._links
        dist2 = links[:, 0] ** 2 + links[:, 1] ** 2 + 2.0 * links[:, 0] * links[:, 1] * cos2
        if dist2.min() > (WRIST_ON_BASE_RTOL * links.sum(axis=1)).max() ** 2:
            return
        k = int(np.argmin(dist2))
        j = self.branches[k]
        raise SingularPoseError(
            f"branch {j} has its wrist on its base at pose {_fmt_pose(pose)} "
            f"({math.sqrt(max(float(dist2[k]), 0.0)):.3g} m away): its shoulder angle is "
            "undetermined"
        )

    def _check_singular(self, pose: np.ndarray, rel_arms: np.ndarray) -> None:
        if np.abs(rel_arms[self._columns]).min() >= self.singular_tol:  # NaN fails this
            return
        for q, k in zip(self.actuated, self._columns, strict=True):
            if not abs(rel_arms[k]) >= self.singular_tol:  # NaN too: wrist on its base
                raise SingularPoseError(
                    f"joint {q} is singular at pose {_fmt_pose(pose)}: its "
                    f"associated-reciprocal moment arm is {rel_arms[k]:.3g} of its link "
                    "length, so its weight is unbounded (branch stretched or folded)"
                )

    # ------------------------------------------------------------------ kinematics
    def ik_array(self, pose) -> np.ndarray:
        """IDS: every joint of :attr:`joints` at ``pose`` (raises when out of reach)."""
        p = _pose_array(pose)
        q, cos2 = self.functions.ik(p)
        self._check_reach(p, cos2)
        self._check_wrist_on_base(p, cos2)
        if self.mechanism == "5bar":
            q = np.delete(q, np.arange(2, q.size, 3))
        return q

    def ik(self, pose) -> dict[str, float]:
        """IDS: ``{joint name: angle}`` for every joint of the present branches.

        Raises:
            InvalidInputError: ``pose`` is not numbers or a :class:`Pose` (None, text).
            ShapeError: ``pose`` has neither 2 nor 3 values.
            NonFiniteInputError: NaN or infinity in ``pose``.
            UnreachablePoseError: a branch cannot reach its wrist at ``pose`` (it names the
                branch and the distance).
            SingularPoseError: a branch has its wrist on its base (its shoulder angle is
                undetermined).
        """
        return dict(zip(self.joints, self.ik_array(pose).tolist(), strict=True))

    def elbows(self, pose) -> np.ndarray:
        """(nb, 2) elbow positions at ``pose``."""
        p = _pose_array(pose)
        self.ik_array(p)
        return self.functions.points(p)[0]

    def wrists(self, pose) -> np.ndarray:
        """(nb, 2) wrist positions (the 5-bar: the end point, once per branch)."""
        p = _pose_array(pose)
        return self.functions.points(p)[1]

    def _constraints(self, sensed: dict[str, float]) -> list[BranchConstraint]:
        g = self.geometry
        per_branch: dict[int, dict[str, float]] = {}
        for name, value in sensed.items():
            kind, j = parse_joint(name)
            if value is None or isinstance(value, str | bytes):
                raise InvalidInputError(f"sensed joint {name} must be an angle; got {value!r}")
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise InvalidInputError(
                    f"sensed joint {name} must be an angle; got {value!r}"
                ) from None
            if j not in self.branches:
                raise UnknownJointError(
                    f"joint {name} is not in the {self.mechanism} with branches {self.branches}"
                )
            if kind == "w":
                raise SensingError(f"wrist {name} has no encoder: sense shoulders and elbows")
            v = float(value)
            if not np.isfinite(v):
                raise NonFiniteInputError(f"sensed joint {name} = {value}")
            per_branch.setdefault(j, {})[kind] = v
        cons = []
        for j, kv in sorted(per_branch.items()):
            base = g.bases[j - 1]
            l1, l2 = g.links[j - 1]
            if "s" in kv:
                elbow = base + l1 * np.array([np.cos(kv["s"]), np.sin(kv["s"])])
                if "e" in kv:
                    t = kv["s"] + kv["e"]
                    cons.append(BranchConstraint(j, elbow + l2 * np.array([np.cos(t), np.sin(t)])))
                else:
                    cons.append(BranchConstraint(j, elbow, float(l2)))
            else:
                r = float(np.abs(l1 + l2 * np.exp(1j * kv["e"])))
                cons.append(BranchConstraint(j, base.copy(), r))
        return cons

    def fk(self, sensed: dict[str, float], tol: float = 1e-6) -> list[Pose]:
        """FDS: every pose consistent with the sensed joint angles.

        Args:
            sensed: ``{joint: angle}`` for sensed shoulders and elbows (e.g. the actuated
                joints). Minimal sensing gives every real solution (up to 2 for the 5- and
                6-bar, up to 6 for the 8-bar with one joint per branch); redundant sensing
                gives the unique least-squares pose.
            tol: largest constraint residual (m) a solution may have. Loosen it for noisy
                redundant measurements.

        Raises:
            InvalidInputError: ``sensed`` is not a mapping, a sensed value is not an angle,
                or ``tol`` is not a positive length.
            UnknownJointError: a joint name that is not in the robot's branches.
            NonFiniteInputError: a NaN or infinite sensed angle (it names the joint).
            SensingError: no joint sensed, a wrist sensed, too few sensed joints to
                determine the pose, or no pose consistent with them within ``tol``.
        """
        if not isinstance(sensed, Mapping):
            raise InvalidInputError(
                f"sensed joints are a mapping {{joint: angle}}, e.g. {{'s1': 0.1, ...}}; "
                f"got {sensed!r}"
            )
        if not sensed:
            raise SensingError("no sensed joints given")
        try:
            tol = float(tol)
        except (TypeError, ValueError):
            tol = math.nan
        if not (math.isfinite(tol) and tol > 0.0):
            raise InvalidInputError(f"the FDS tolerance must be a positive length; got {tol!r}")
        cons = self._constraints(sensed)
        try:
            if self.mechanism == "5bar":
                sols = [np.append(p, 0.0) for p in solve_point(cons, tol)]
            else:
                offsets = {j: self.geometry.wrist_offsets[j - 1] for j in self.branches}
                sols = solve_platform(offsets, cons, tol)
        except ValueError as exc:
            raise SensingError(
                f"sensed joints {sorted(sensed)} do not determine the pose "
                f"of the {self.mechanism}: {exc}"
            ) from None
        if not sols:
            raise SensingError(
                f"no pose of the {self.mechanism} is consistent with the "
                f"sensed joints {sensed} (tolerance {tol:g} m)"
            )
        return [Pose(*map(float, s)) for s in sols]

    def fk_nearest(self, sensed: dict[str, float], near, tol: float = 1e-6) -> Pose:
        """The FDS solution nearest ``near`` (the control loop's choice).

        Raises:
            InvalidInputError, ShapeError, NonFiniteInputError: ``near`` is not a pose
                (as :meth:`ik`'s ``pose``), or as :meth:`fk` for ``sensed`` and ``tol``.
            UnknownJointError, SensingError: as :meth:`fk`.
        """
        near = Pose(*_pose_array(near))
        sols = self.fk(sensed, tol=tol)
        length = self.characteristic_length
        return min(sols, key=lambda p: p.distance(near, length))

    # ------------------------------------------------------------------ statics
    def wrench_matrix(self, pose, frame: str = "global") -> np.ndarray:
        """``[$'*]``: the platform wrench per unit torque of each actuated joint.

        Args:
            pose: platform pose.
            frame: ``"global"`` (force on global axes, the default and the frame of the
                thesis's tables) or ``"platform"`` (force on platform axes). The moment is
                about the platform centre in both. The 5-bar has rows (fx, fy) at the end
                point.

        Returns:
            (3, n) array ((2, n) for the 5-bar), columns in :attr:`actuated` order.

        Raises:
            InvalidInputError: ``frame`` is neither ``"global"`` nor ``"platform"``, or
                ``pose`` is not numbers or a :class:`Pose`.
            ShapeError: ``pose`` has neither 2 nor 3 values.
            NonFiniteInputError: NaN or infinity in ``pose``.
            UnreachablePoseError: a branch cannot reach its wrist at ``pose``.
            SingularPoseError: an actuated joint's weight is unbounded there (a branch
                stretched or folded, a wrist on its base).
        """
        if frame == "global":
            f = self.functions.wrench_matrix
        elif frame == "platform":
            f = self.functions.wrench_matrix_platform
        else:
            raise InvalidInputError(f"frame must be 'global' or 'platform', got {frame!r}")
        p = _pose_array(pose)
        a, rel_arms, cos2 = f(p)
        self._check_reach(p, cos2)
        self._check_singular(p, rel_arms)
        return a

    def screws(self, pose) -> Screws:
        """Joint screws, associated-reciprocal screws and weights of every branch at ``pose``."""
        p = _pose_array(pose)
        self.ik_array(p)
        joint, recip, weights = self.functions.screws(p)
        names = tuple(f"{k}{j}" for j in self.branches for k in "sew")
        return Screws(names, joint, recip, weights)

    def joint_torques(self, pose, wrist_forces) -> dict[str, float]:
        """Shoulder and elbow torques that make each branch push its wrist with a given force.

        Args:
            pose: platform pose.
            wrist_forces: (nb, 2) force each branch exerts on the platform at its wrist
                (global axes). For the 5-bar, each branch's force at the end point.

        Returns:
            ``{joint: torque}`` for s_j and e_j of every present branch:
            ``tau_s = (w - b) x F`` and ``tau_e = (w - e) x F``.
        """
        tau = self._torques(pose, wrist_forces)
        names = [f"{k}{j}" for j in self.branches for k in "se"]
        return dict(zip(names, tau.tolist(), strict=True))

    def actuated_joint_torques(self, pose, wrist_forces) -> np.ndarray:
        """:meth:`joint_torques` of the actuated joints, in :attr:`actuated` order (an array).

        What the control loop reads off the wrist load cells (one compiled call).
        """
        return self._torques(pose, wrist_forces)[self._columns]

    def _torques(self, pose, wrist_forces) -> np.ndarray:
        forces = np.asarray(wrist_forces, dtype=float)
        if forces.shape != (len(self.branches), 2):
            raise ShapeError(
                f"wrist_forces must have shape ({len(self.branches)}, 2), got shape "
                f"{forces.shape}: {forces.tolist()!r}"
            )
        if not np.all(np.isfinite(forces)):
            raise NonFiniteInputError(f"wrist forces have non-finite values: {forces.tolist()}")
        p = _pose_array(pose)
        m, cos2 = self.functions.torque_map(p)
        self._check_reach(p, cos2)
        return m @ forces.ravel()

    def dynamics(self, params=None):
        """The closed chain's dynamics with ``params`` (:class:`MassParams`; thesis values
        by default), built once per parameter set and cached
        (:class:`rppm_opt.models.dynamics.Dynamics`)."""
        from rppm_opt.models.dynamics import Dynamics
        from rppm_opt.models.mass_params import MassParams

        if params is None:
            params = MassParams.thesis(self.geometry)
        cache = self.__dict__.setdefault("_dynamics", {})
        if params not in cache:
            cache[params] = Dynamics(self, params)
        return cache[params]

    def conditioning(self, pose) -> Conditioning:
        """How close ``pose`` is to a singularity (see :class:`Conditioning`)."""
        p = _pose_array(pose)
        a, _, cos2 = self.functions.wrench_matrix(p)
        self._check_reach(p, cos2)
        branch_sine = float(np.min(np.sqrt(np.clip(1.0 - cos2**2, 0.0, 1.0))))
        a = a.copy()
        if a.shape[0] == 3:
            a[2] /= self.characteristic_length
        if not np.all(np.isfinite(a)):
            return Conditioning(0.0, branch_sine)
        sv = np.linalg.svd(a, compute_uv=False)
        inv_cond = float(sv[-1] / sv[0]) if sv[0] > 0 and a.shape[1] >= a.shape[0] else 0.0
        return Conditioning(inv_cond, branch_sine)


class CompiledFunction:
    """A :class:`casadi.Function` evaluated through its zero-allocation buffer interface.

    Calling it copies the inputs into pre-allocated arrays, evaluates, and returns copies
    of the outputs shaped as the function declares them (about 1 us for the wrench matrix,
    against about 20 us for an ordinary call). The CasADi function itself is
    :attr:`function`, for symbolic use (derivatives, code generation, ...).
    """

    def __init__(self, function: ca.Function) -> None:
        if function.n_in() != 1:
            raise InvalidInputError(
                f"a CompiledFunction takes one vector input; {function.name()!r} has "
                f"{function.n_in()} inputs"
            )
        self.function = function
        self._buffer, self._eval = function.buffer()
        self._arg = np.zeros(function.nnz_in(0))
        self._buffer.set_arg(0, self._arg)
        self._res = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        for i, r in enumerate(self._res):
            self._buffer.set_res(i, r)
        # column-major views of the result buffers, shaped as the function declares
        self._views = [
            r.reshape(function.size_out(i), order="F") if function.size2_out(i) > 1 else r
            for i, r in enumerate(self._res)
        ]

    def __call__(self, x) -> tuple[np.ndarray, ...]:
        self._arg[:] = x
        self._eval()
        return tuple([v.copy() for v in self._views])


def _compiled(name: str, inputs, outputs, names_in, names_out) -> CompiledFunction:
    dense = [ca.densify(o) for o in outputs]
    return CompiledFunction(ca.Function(name, inputs, dense, names_in, names_out))


@dataclass(frozen=True)
class _Functions:
    """The compiled CasADi functions of one robot (input: pose = (x, y, phi))."""

    ik: CompiledFunction
    wrench_matrix: CompiledFunction
    wrench_matrix_platform: CompiledFunction
    points: CompiledFunction
    torque_map: CompiledFunction
    screws: CompiledFunction
