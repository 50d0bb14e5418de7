"""Rigid-body dynamics of the closed chain in task space: M(x), h(x, xdot) and friction.

The masses, inertias and friction it uses are a :class:`~rppm_opt.models.mass_params.MassParams`
(:mod:`rppm_opt.models.mass_params`).

The platform pose ``x`` ((x, y, phi); (x, y) for the 5-bar) is the set of generalised
coordinates: every joint of every present branch is a function ``q(x)`` of it (the IDS in the
branch's working mode), so the kinetic energy of the whole chain is a quadratic form in the
twist ``xdot``,

.. math::

    T(x, \\dot x) = \\tfrac12 \\dot x^T M(x) \\dot x, \\qquad
    M(x) = \\sum_b m_b J_b^T J_b + I_b \\omega_b^T \\omega_b
         + \\sum_{i \\in \\text{act}} J_{m,i} r_i^T r_i,

summed over the rigid bodies ``b`` (link 1 and link 2 of each branch, the elbow drive's
housing where it rides on link 1, the platform or the 5-bar's end point): ``J_b`` is the
Jacobian of the body's centre of mass, ``omega_b`` the row gradient of its angle, ``m_b``
and ``I_b`` its mass and inertia about its centre of mass. Each actuated joint adds its
rotor, ``J_m`` at its true angular velocity ``r_i xdot``: a shoulder drive sits on the base,
its rotor turns at ``N qdot_s`` (``r = N a``, ``a = dq/dx``); an elbow drive rides on link 1,
its rotor turns at ``omega_1 + N qdot_e`` (``r = N a + omega_1``; a planetary head turns its
output the way its motor turns). Expanded, an elbow rotor's share of ``M`` is the reflected
inertia ``N^2 J_m a^T a``, the rotor-link coupling ``N J_m (a^T omega_1 + omega_1^T a)`` (the
term ``N J_m omega_1 qdot_e`` of ``T``, ``2 omega_1 / (N qdot_e)`` of the reflected term's)
and ``J_m omega_1^T omega_1``. Measured against the energy summed link by link with the
rotors at their true rates (``tests/models/test_rotor_coupling.py``, ``MassParams.thesis()``),
a reflected-inertia model, which drops the last two, misses at most 0.39 % of the kinetic
energy along the thesis trajectory on the 6-bar e1 s2 e2 (0.33 % on the 1-DOR s1 e1 s2 e2,
0.31 % on the 8-bar with six drives; 0.15-0.28 % of the energy summed over the motion) and
up to 0.70 % at random states. MuJoCo's joint ``armature`` is a reflected inertia alone,
without this coupling (``tests/runtime/machines/test_plant_dynamics.py`` holds the plant
against this model). Passive shoulders and elbows carry their link inertia like the others.

Lagrange's equations with the actuator torques ``tau`` (output shaft) as generalised forces
``A(x) tau`` (power balance: ``A = (dq_a/dx)^T`` is the wrench matrix [$'*]) give

.. math::

    A(x)\\,\\tau = w = M(x)\\,\\ddot x + h(x, \\dot x) + w_f(x, \\dot x), \\qquad
    h = \\frac{\\partial (M \\dot x)}{\\partial x} \\dot x - \\frac{\\partial T}{\\partial x}^T,

with ``h`` quadratic in ``xdot`` (Coriolis and centrifugal terms; no gravity, the machine lies
flat). The model evaluates ``M xddot + h`` body by body (:meth:`Dynamics._rigid_wrench`: each
body's acceleration projected through the joint Jacobians, by CasADi's ``jacobian`` and
``jtimes``), which equals the Lagrange form above at an eighth of its symbolic size; ``M`` is
its Jacobian in ``xddot``. Nothing is differentiated by hand.

Friction (a design choice, kept consistent with the simulator):

- a gearhead's friction is a joint torque at its own actuated joint: the motor must supply
  ``tau + tau_f(qdot_a)``, ``tau_f = F_c sgn(qdot) + b qdot``, on top of the distributed
  torques ``tau`` (it does not enter the wrench);
- a passive joint's bearing friction (passive shoulders and elbows, the wrists, the 5-bar's
  end-point revolute) is a torque ``f_p`` opposing the joint's motion, so it enters the
  wrench the actuators must supply as ``w_f = J_p^T f_p`` with ``J_p = dq_p/dx``.

In the symbolic functions ``sgn(v)`` is ``tanh(v / v_c)`` with ``v_c =
MassParams.coulomb_velocity`` (smooth, for optimal control and feed-forward).

Path form (time-optimal planning along ``x(s)``): with ``x' = dx/ds``,

.. math:: w = M x' \\ddot s + (M x'' + h(x, x')) \\dot s^2 \\quad (+ w_f).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import casadi as ca
import numpy as np

from rppm_opt.errors import (
    InvalidInputError,
    InvalidSettingError,
    MassParamsError,
    NonFiniteInputError,
    RPPMError,
    ShapeError,
    SingularPoseError,
)
from rppm_opt.models.kinematics import rot
from rppm_opt.models.mass_params import BEARINGS, DRIVES, MassParams

__all__ = ["Dynamics", "DynamicsFunctions", "InverseDynamics"]

#: How :meth:`Dynamics.inverse_dynamics` distributes a wrench over the drives: a namespace
#: with ``distribute(A, w, (lo, hi), method, **options)``, ``torque_limits(limits, n)`` and
#: ``infeasible`` (the status of a wrench beyond reach). Models never import problems; the
#: package above both (``rppm_opt/__init__.py``) plugs :mod:`rppm_opt.problems` in here.
DISTRIBUTION = None


def use_distribution(distribute, torque_limits, infeasible) -> None:
    """Set the distribution :meth:`Dynamics.inverse_dynamics` calls (see ``DISTRIBUTION``)."""
    global DISTRIBUTION
    from types import SimpleNamespace

    DISTRIBUTION = SimpleNamespace(
        distribute=distribute, torque_limits=torque_limits, infeasible=infeasible
    )


# ---------------------------------------------------------------------------- dynamics
@dataclass(frozen=True)
class DynamicsFunctions:
    """The symbolic model as :class:`casadi.Function` (SX), callable on numbers, SX or MX.

    ``m`` is the DOF (3; 2 for the 5-bar), ``n`` the number of actuated joints. Inputs:
    ``pose`` (m), ``twist`` (m), ``accel`` (m), ``tau`` (n), ``qdot`` (n).

    Attributes:
        mass_matrix: ``pose -> M`` (m x m).
        kinetic_energy: ``(pose, twist) -> T``.
        velocity_terms: ``(pose, twist) -> h`` (m), quadratic in the twist.
        friction_wrench: ``(pose, twist) -> w_f`` (m), the passive joints' friction.
        required_wrench: ``(pose, twist, accel) -> w = M accel + h + w_f`` (m).
        rigid_wrench: ``(pose, twist, accel) -> M accel + h`` (frictionless).
        platform_wrench: ``(pose, twist, accel) -> w_p``: the wrench the branches apply to
            the platform (5-bar: the end point) alone for the motion, its own inertia's
            share of ``w`` (what the wrist load cells feel; moment about the centre).
        wrench_matrix: ``pose -> A`` (m x n), the robot's [$'*].
        actuated_jacobian: ``pose -> J_a = dq_a/dx`` (n x m); ``J_a^T = A``.
        actuated_rates: ``(pose, twist) -> qdot_a = J_a twist`` (n).
        actuated_bias: ``(pose, twist) -> Jdot_a twist`` (n), so
            ``qddot_a = J_a accel + Jdot_a twist``.
        actuated_friction: ``qdot -> tau_f`` (n), the drives' friction torque.
        forward_dynamics: ``(pose, twist, tau) -> accel`` with the drives' and bearings'
            friction.
        path_terms: ``(pose, dpose, ddpose) -> (a, b)``: the frictionless wrench along a path
            ``x(s)`` is ``a sdd + b sd^2`` with ``a = M x'`` and ``b = M x'' + h(x, x')``.
        passive_jacobian: ``pose -> J_p = dq_p/dx`` of the passive revolutes
            (:attr:`Dynamics.passive` order), so ``w_f = J_p^T f_p``.
    """

    mass_matrix: ca.Function
    kinetic_energy: ca.Function
    velocity_terms: ca.Function
    friction_wrench: ca.Function
    required_wrench: ca.Function
    rigid_wrench: ca.Function
    platform_wrench: ca.Function
    wrench_matrix: ca.Function
    actuated_jacobian: ca.Function
    actuated_rates: ca.Function
    actuated_bias: ca.Function
    actuated_friction: ca.Function
    forward_dynamics: ca.Function
    path_terms: ca.Function
    passive_jacobian: ca.Function


@dataclass(frozen=True)
class InverseDynamics:
    """Joint torques for a motion at one instant (``robot.actuated`` order, output shaft, N m).

    Attributes:
        tau: what each drive must deliver, ``tau_dynamic + tau_friction``.
        tau_dynamic: the distributed torques, ``A tau_dynamic = wrench`` (or the reachable
            fraction ``scale`` of it when the status is not OPTIMAL).
        tau_friction: the drives' own friction at the motion's joint rates.
        wrench: the required wrench ``M accel + h + w_f``.
        status: the distribution's status (``Status.OPTIMAL`` within the limits).
        scale: fraction of the wrench reached within the limits (1 when OPTIMAL).
        max_ratio: largest ``|command| / limit``.
        command: what each drive must be commanded, :meth:`Dynamics.drive_torque`
            (``tau / eta``; ``tau`` itself with ``friction=False``).
    """

    tau: np.ndarray
    tau_dynamic: np.ndarray
    tau_friction: np.ndarray
    wrench: np.ndarray
    status: Any
    scale: float
    max_ratio: float
    command: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return getattr(self.status, "value", self.status) == "optimal"


def _smooth_sign(v, scale: float):
    return ca.tanh(v / scale)


class Dynamics:
    """The dynamics of one :class:`~rppm_opt.models.robot.RPPM` with one :class:`MassParams`.

    Made by :meth:`RPPM.dynamics` (cached per parameter set). Everything symbolic is built
    once here (see the module docstring); the methods below only evaluate.

    Args:
        robot: the mechanism, layout and geometry.
        params: masses and friction (:meth:`MassParams.thesis` by default).

    Example:
        >>> import rppm_opt as ro
        >>> dyn = ro.RPPM.thesis().dynamics()
        >>> M = dyn.mass_matrix(ro.Pose(0.25, 0.18, -0.26))
    """

    def __init__(self, robot, params: MassParams | None = None) -> None:
        if params is not None and not isinstance(params, MassParams):
            raise MassParamsError(f"params must be a MassParams, got {type(params).__name__}")
        self.robot = robot
        self.params = params if params is not None else MassParams.thesis(robot.geometry)
        self.dof = robot.dof
        self.n = len(robot.actuated)
        self.functions = self._build()
        self._motion: ca.Function | None = None
        self._num = {f.name: getattr(self.functions, f.name) for f in fields(DynamicsFunctions)}

    # -- the symbolic model ------------------------------------------------------------
    def _build(self) -> DynamicsFunctions:
        robot, p = self.robot, self.params
        m = self.dof
        five = robot.mechanism == "5bar"
        x = ca.SX.sym("pose", m)
        xd = ca.SX.sym("twist", m)
        xdd = ca.SX.sym("accel", m)
        pose3 = ca.vertcat(x, 0.0) if five else x
        q_all = robot.functions.ik.function(pose3)[0]  # s_j, e_j, w_j per present branch
        angles = {}
        for k, j in enumerate(robot.branches):
            angles[f"s{j}"], angles[f"e{j}"] = q_all[3 * k], q_all[3 * k + 1]
        if five:
            a, b = robot.branches
            locked = robot.layout.locked or a
            other = b if locked == a else a
            ka, kb = robot.branches.index(other), robot.branches.index(locked)
            # the end-point revolute turns between the two forearms
            angles[f"w{other}"] = (q_all[3 * ka] + q_all[3 * ka + 1]) - (
                q_all[3 * kb] + q_all[3 * kb + 1]
            )
            M_p = p.end_point_mass * ca.DM.eye(m)  # the end point alone
        else:
            for k, j in enumerate(robot.branches):
                angles[f"w{j}"] = x[2] - q_all[3 * k] - q_all[3 * k + 1]
            jc = ca.jacobian(x[:2] + rot(x[2]) @ ca.DM(p.platform_com), x)
            M_p = p.platform_mass * (jc.T @ jc) + p.platform_inertia * ca.diag(ca.DM([0, 0, 1]))
        T_p = 0.5 * ca.dot(xd, M_p @ xd)
        w_plat = M_p @ xdd + ca.jtimes(M_p @ xd, x, xd) - ca.gradient(T_p, x)
        q_act = ca.vertcat(*[angles[q] for q in robot.actuated])
        ja = ca.jacobian(q_act, x)
        w_rigid = self._rigid_wrench(q_all, x, xd, xdd)
        # w_rigid = M xdd + h is affine in xdd: M is its Jacobian, h its value at xdd = 0
        M = ca.substitute(ca.jacobian(w_rigid, xdd), xd, ca.DM.zeros(m))
        M = 0.5 * (M + M.T)  # symmetric to the last bit
        h = ca.substitute(w_rigid, xdd, ca.DM.zeros(m))
        T = 0.5 * ca.dot(xd, M @ xd)
        # friction
        passive = [q for q in angles if q not in robot.actuated]
        self.passive = tuple(passive)
        q_pas = ca.vertcat(*[angles[q] for q in passive])
        jp = ca.jacobian(q_pas, x)
        qd_p = jp @ xd
        bc = ca.DM([p.bearing_coulomb[BEARINGS.index(q)] for q in passive])
        bv = ca.DM([p.bearing_viscous[BEARINGS.index(q)] for q in passive])
        vc = p.coulomb_velocity
        f_p = bc * _smooth_sign(qd_p, vc) + bv * qd_p
        w_f = jp.T @ f_p
        qd_a = ca.SX.sym("qdot", self.n)
        idx = [DRIVES.index(q) for q in robot.actuated]
        gc, gv = ca.DM(p.gear_coulomb[idx]), ca.DM(p.gear_viscous[idx])
        tau_f = gc * _smooth_sign(qd_a, vc) + gv * qd_a
        a_mat = ca.densify(robot.functions.wrench_matrix.function(pose3)[0])
        tau = ca.SX.sym("tau", self.n)
        rates = ja @ xd
        f_a = ca.substitute(tau_f, qd_a, rates)
        rhs = a_mat @ (tau - f_a) - h - w_f
        accel = ca.solve(M, rhs)
        dx, ddx = ca.SX.sym("dpose", m), ca.SX.sym("ddpose", m)
        M_fn = ca.Function("mass_matrix", [x], [M], ["pose"], ["M"])
        zero = ca.DM.zeros(m)
        pt_a = ca.substitute([w_rigid], [xd, xdd], [zero, dx])[0]  # M x'
        pt_b = ca.substitute([w_rigid], [xd, xdd], [dx, ddx])[0]  # M x'' + h(x, x')

        def fn(name, ins, outs, nin, nout):
            return ca.Function(name, ins, [ca.densify(o) for o in outs], nin, nout)

        return DynamicsFunctions(
            mass_matrix=M_fn,
            kinetic_energy=fn("kinetic_energy", [x, xd], [T], ["pose", "twist"], ["T"]),
            velocity_terms=fn("velocity_terms", [x, xd], [h], ["pose", "twist"], ["h"]),
            friction_wrench=fn("friction_wrench", [x, xd], [w_f], ["pose", "twist"], ["w_f"]),
            required_wrench=fn(
                "required_wrench", [x, xd, xdd], [w_rigid + w_f],
                ["pose", "twist", "accel"], ["w"],
            ),
            rigid_wrench=fn(
                "rigid_wrench", [x, xd, xdd], [w_rigid], ["pose", "twist", "accel"], ["w"]
            ),
            platform_wrench=fn(
                "platform_wrench", [x, xd, xdd], [w_plat], ["pose", "twist", "accel"], ["w_p"]
            ),
            wrench_matrix=fn("wrench_matrix", [x], [a_mat], ["pose"], ["A"]),
            actuated_jacobian=fn("actuated_jacobian", [x], [ja], ["pose"], ["J_a"]),
            actuated_rates=fn("actuated_rates", [x, xd], [rates], ["pose", "twist"], ["qdot"]),
            actuated_bias=fn(
                "actuated_bias", [x, xd], [ca.jtimes(rates, x, xd)], ["pose", "twist"], ["bias"]
            ),
            actuated_friction=fn("actuated_friction", [qd_a], [tau_f], ["qdot"], ["tau_f"]),
            forward_dynamics=fn(
                "forward_dynamics", [x, xd, tau], [accel], ["pose", "twist", "tau"], ["accel"]
            ),
            path_terms=fn(
                "path_terms", [x, dx, ddx], [pt_a, pt_b], ["pose", "dpose", "ddpose"], ["a", "b"]
            ),
            passive_jacobian=fn("passive_jacobian", [x], [jp], ["pose"], ["J_p"]),
        )  # fmt: skip

    def _rigid_wrench(self, q_all, x, xd, xdd):
        """``M(x) xdd + h(x, xd)`` body by body: each body's acceleration, projected.

        The branches form a tree in joint space (shoulder and relative elbow angle ``q`` per
        branch, the platform in ``x``): a body of mass ``m_b`` with centre ``c_b(q)`` and
        angle ``theta_b(q)`` needs the generalised force ``m_b J_c^T c'' + I_b J_th^T
        theta''`` (``c'' = J_c q'' + Jdot_c q'``), a rotor ``J_m J_r^T theta_r''`` with
        ``theta_r`` its absolute angle (``N q_s``; ``q_s + N q_e`` on link 1); the closed
        chain's task-space wrench is its projection ``J_q^T (.)`` through ``J_q = dq/dx``,
        with ``q' = J_q xd`` and ``q'' = J_q xdd + Jdot_q xd``. This is Lagrange's ``M xdd
        + h`` (d'Alembert: ``J^T`` times the acceleration, whose ``Jdot`` terms make ``h``)
        at about an eighth of the symbolic instructions of differentiating ``T`` twice.
        """
        robot, p, g = self.robot, self.params, self.robot.geometry
        nb = len(robot.branches)
        q = ca.SX.sym("q", 2 * nb)
        qd = ca.SX.sym("qd", 2 * nb)
        qdd = ca.SX.sym("qdd", 2 * nb)
        gen = ca.SX.zeros(2 * nb)
        for k, j in enumerate(robot.branches):
            t1, t2 = q[2 * k], q[2 * k + 1]
            base = ca.DM(g.bases[j - 1])
            l1 = float(g.links[j - 1, 0])
            elbow = base + l1 * ca.vertcat(ca.cos(t1), ca.sin(t1))
            b1, b2 = p.link_body(j, 1), p.link_body(j, 2)
            parts = [
                (b1.mass, base + rot(t1) @ ca.DM(b1.com), t1, b1.inertia),
                (b2.mass, elbow + rot(t1 + t2) @ ca.DM(b2.com), t1 + t2, b2.inertia),
            ]
            if f"e{j}" in robot.actuated:
                d = p.drive_body(j, l1)
                parts.append((d.mass, base + rot(t1) @ ca.DM(d.com), t1, d.inertia))
            # rotors (their mass is the drive's, on the axis): absolute angle = the housing's
            # (the base's 0 for a shoulder drive, link 1's t1 for an elbow drive) + N q
            for name, housing, joint in ((f"s{j}", 0.0, t1), (f"e{j}", t1, t2)):
                if name in robot.actuated:
                    i = DRIVES.index(name)
                    n_gear, j_m = float(p.gear_ratio[i]), float(p.rotor_inertia[i])
                    parts.append((0.0, base, housing + n_gear * joint, j_m))
            for mass, c, angle, inertia in parts:
                if mass > 0.0:
                    jc = ca.jacobian(c, q)
                    gen += mass * (jc.T @ (jc @ qdd + ca.jtimes(jc @ qd, q, qd)))
                if inertia > 0.0:
                    jw = ca.jacobian(angle, q)  # constant: the angle is linear in q
                    gen += inertia * (jw.T @ (jw @ qdd))
        q_x = ca.vertcat(*[q_all[3 * k + i] for k in range(nb) for i in (0, 1)])
        jq = ca.jacobian(q_x, x)
        qd_x = jq @ xd
        qdd_x = jq @ xdd + ca.jtimes(qd_x, x, xd)
        w = jq.T @ ca.substitute([gen], [q, qd, qdd], [q_x, qd_x, qdd_x])[0]
        if robot.mechanism == "5bar":
            return w + p.end_point_mass * xdd
        com = x[:2] + rot(x[2]) @ ca.DM(p.platform_com)
        jc = ca.jacobian(com, x)
        w += p.platform_mass * (jc.T @ (jc @ xdd + ca.jtimes(jc @ xd, x, xd)))
        return w + ca.vertcat(0.0, 0.0, p.platform_inertia * xdd[2])

    # -- the torque a drive must deliver -------------------------------------------------
    @property
    def efficiency(self) -> np.ndarray:
        """``(n,)`` gear efficiency of each actuated drive (``robot.actuated`` order)."""
        return self.params.gear_efficiency[[DRIVES.index(q) for q in self.robot.actuated]]

    @property
    def drive_coulomb(self) -> np.ndarray:
        """``(n,)`` Coulomb friction of each actuated drive at the output, N m."""
        return self.params.gear_coulomb[[DRIVES.index(q) for q in self.robot.actuated]]

    @property
    def drive_viscous(self) -> np.ndarray:
        """``(n,)`` viscous friction of each actuated drive at the output, N m s/rad."""
        return self.params.gear_viscous[[DRIVES.index(q) for q in self.robot.actuated]]

    def bearing_coulomb_wrench(self, poses, directions, rate_scale: float | None = None):
        """The passive bearings' Coulomb friction as a wrench, for motion along a direction.

        ``J_p^T (F_p sgn(J_p d))``, ``(N, m)`` for ``(N, m)`` poses and directions ``d`` (a
        twist, or ``dx/ds`` along a path travelled forwards): the exact sign, which the
        model's smooth ``tanh`` approaches once a bearing turns faster than
        ``coulomb_velocity``. The bearings' viscous share is :meth:`bearing_viscous_wrench`.
        ``rate_scale``: ``sgn(r)`` is ``tanh(r / rate_scale)`` instead (``d`` a twist; the
        model's own term is ``rate_scale = coulomb_velocity``).
        """
        x = np.atleast_2d(np.asarray(poses, dtype=float))
        d = np.atleast_2d(np.asarray(directions, dtype=float))
        if x.shape != d.shape or x.ndim != 2 or x.shape[1] < self.dof:
            raise ShapeError(
                f"poses and directions must both be (N, {self.dof}), got {x.shape} and {d.shape}"
            )
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(d))):
            raise NonFiniteInputError("poses or directions have non-finite values")
        x, d = x[:, : self.dof], d[:, : self.dof]
        fc = self.params.bearing_coulomb[[BEARINGS.index(q) for q in self.passive]]
        N = x.shape[0]
        jp = np.asarray(self.functions.passive_jacobian.map(N)(x.T))  # (p, m N)
        jp = jp.reshape(len(self.passive), self.dof, N, order="F").transpose(2, 0, 1)
        rates = np.einsum("npm,nm->np", jp, d)
        if rate_scale is None:
            sgn = np.sign(rates)
        elif rate_scale > 0:
            sgn = np.tanh(rates / rate_scale)
        else:
            raise InvalidSettingError(f"rate_scale must be positive, got {rate_scale!r} rad/s")
        return np.einsum("npm,np->nm", jp, fc * sgn)

    def bearing_viscous_wrench(self, poses, twists) -> np.ndarray:
        """The passive bearings' viscous friction as a wrench, ``J_p^T (b_p J_p xdot)``.

        ``(N, m)`` for ``(N, m)`` poses and twists: the viscous share of the model's
        ``friction_wrench`` (with :meth:`bearing_coulomb_wrench` at the model's smooth sign,
        the whole of it). Linear in the twist, so along a path ``x(s)`` it is this wrench
        of ``x'`` times ``sdot``.
        """
        x = np.atleast_2d(np.asarray(poses, dtype=float))
        d = np.atleast_2d(np.asarray(twists, dtype=float))
        if x.shape != d.shape or x.ndim != 2 or x.shape[1] < self.dof:
            raise ShapeError(
                f"poses and twists must both be (N, {self.dof}), got {x.shape} and {d.shape}"
            )
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(d))):
            raise NonFiniteInputError("poses or twists have non-finite values")
        x, d = x[:, : self.dof], d[:, : self.dof]
        bv = self.params.bearing_viscous[[BEARINGS.index(q) for q in self.passive]]
        N = x.shape[0]
        jp = np.asarray(self.functions.passive_jacobian.map(N)(x.T))
        jp = jp.reshape(len(self.passive), self.dof, N, order="F").transpose(2, 0, 1)
        rates = np.einsum("npm,nm->np", jp, d)
        return np.einsum("npm,np->nm", jp, bv * rates)

    def drive_torque(self, tau, qdot, smooth: bool = True) -> np.ndarray:
        """The torque each drive must be commanded: ``(tau + tau_f(qdot)) / eta``.

        The toolkit's one convention for what a torque limit bounds (the feed-forward, the
        planners and :meth:`inverse_dynamics` all use it): the command at the output shaft
        through a lossless gearhead, which is what the motor law turns into current and
        voltage. ``tau`` are the distributed torques (``A tau = w``) that must reach the
        links, ``tau_f = F_c sgn(qdot) + b qdot`` the drive's own friction, ``eta`` its gear
        efficiency (the motor's torque reaches the output as ``eta`` of it).

        Args:
            tau: ``(..., n)`` torques delivered to the links, N m.
            qdot: ``(..., n)`` actuated joint rates, rad/s.
            smooth: the model's ``tanh(qdot / v_c)`` for ``sgn`` (as in the feed-forward),
                else the exact sign.
        """
        tau = np.asarray(tau, dtype=float)
        qdot = np.asarray(qdot, dtype=float)
        sgn = np.tanh(qdot / self.params.coulomb_velocity) if smooth else np.sign(qdot)
        return (tau + self.drive_coulomb * sgn + self.drive_viscous * qdot) / self.efficiency

    def drive_limits(self, lo, hi, qdot=None) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on the distributed torques that keep :meth:`drive_torque` within ``[lo, hi]``.

        ``eta lo - tau_f <= tau <= eta hi - tau_f``. With ``qdot=None`` (a planner that does
        not know the rates' signs yet) the Coulomb term is taken at its worst for either
        sign and viscous friction is left out: ``eta lo + F_c <= tau <= eta hi - F_c``; a
        planner adds ``-b qdot`` itself where it knows ``qdot``.
        """
        eta = self.efficiency
        lo = eta * np.asarray(lo, dtype=float)
        hi = eta * np.asarray(hi, dtype=float)
        if qdot is None:
            return lo + self.drive_coulomb, hi - self.drive_coulomb
        qdot = np.asarray(qdot, dtype=float)
        sgn = np.tanh(qdot / self.params.coulomb_velocity)
        tau_f = self.drive_coulomb * sgn + self.drive_viscous * qdot
        return lo - tau_f, hi - tau_f

    def motion_terms(self) -> ca.Function:
        """One function for everything a feed-forward table needs at a sample (cached).

        ``(pose, twist, accel) -> (w, w_p, A, qdot_a, tau_f)``: the required wrench, the
        platform's share, the wrench matrix, the actuated joint rates and the drives'
        friction at those rates; the same values as the separate
        :class:`DynamicsFunctions`, with their common subexpressions (IK, Jacobians)
        computed once (``casadi.cse``). Map it over a whole trajectory:
        ``motion_terms().map(K)``.
        """
        if self._motion is None:
            f, m = self.functions, self.dof
            x, v, a = ca.SX.sym("pose", m), ca.SX.sym("twist", m), ca.SX.sym("accel", m)
            rates = f.actuated_rates(x, v)
            outs = [f.required_wrench(x, v, a), f.platform_wrench(x, v, a),
                    f.wrench_matrix(x), rates, f.actuated_friction(rates)]  # fmt: skip
            self._motion = ca.Function(
                "motion_terms", [x, v, a], ca.cse(outs), ["pose", "twist", "accel"],
                ["w", "w_p", "A", "qdot", "tau_f"],
            )  # fmt: skip
        return self._motion

    # -- numeric checks ----------------------------------------------------------------
    def _pose(self, pose) -> np.ndarray:
        from rppm_opt.models.pose import _pose_array

        p = _pose_array(pose)
        self.robot.ik_array(p)  # reach check (named error)
        return p[: self.dof]

    def _vec(self, name: str, value, size: int) -> np.ndarray:
        if value is None or isinstance(value, str | bytes):
            raise InvalidInputError(f"{name} must be {size} numbers, got {value!r}")
        try:
            v = np.asarray(value, dtype=float).ravel()
        except (TypeError, ValueError):
            raise InvalidInputError(f"{name} must be {size} numbers, got {value!r}") from None
        if v.size != size:
            raise ShapeError(f"{name} must have {size} values, got {v.size}")
        if not np.all(np.isfinite(v)):
            raise NonFiniteInputError(f"{name} has non-finite values: {v.tolist()}")
        return v

    def _call(self, name: str, *args) -> np.ndarray:
        out = self._num[name](*args)
        return np.array(out.full() if isinstance(out, ca.DM) else out, dtype=float)

    def _finite(self, what: str, arr: np.ndarray, pose: np.ndarray, **inputs) -> np.ndarray:
        """``arr``, or a named error: an overflow of finite ``inputs`` (rates, accelerations,
        torques too large for doubles at a pose where the model is bounded) is
        :class:`NonFiniteInputError` quoting them; otherwise the pose is singular."""
        if not np.all(np.isfinite(arr)):
            if inputs and np.all(np.isfinite(self._call("mass_matrix", pose))):
                given = ", ".join(f"{k} {np.asarray(v).tolist()}" for k, v in inputs.items())
                raise NonFiniteInputError(
                    f"overflow in the {what} at pose {tuple(np.round(pose, 6).tolist())} with "
                    f"{given}: the values are too large for the model in doubles"
                )
            raise SingularPoseError(
                f"the {what} is unbounded at pose {tuple(np.round(pose, 6).tolist())}: "
                "a branch is stretched or folded"
            )
        return arr

    # -- numeric wrappers --------------------------------------------------------------
    def mass_matrix(self, pose) -> np.ndarray:
        """Task-space mass matrix M(x), (m, m), symmetric positive definite.

        Raises:
            InvalidInputError, ShapeError, NonFiniteInputError: ``pose`` is not a pose
                (numbers or a :class:`~rppm_opt.models.pose.Pose`, 2 or 3 finite values).
            UnreachablePoseError: a branch cannot reach its wrist at ``pose``.
            SingularPoseError: a wrist on its base, or M unbounded (a branch stretched or
                folded).
        """
        p = self._pose(pose)
        return self._finite("mass matrix", self._call("mass_matrix", p), p)

    def kinetic_energy(self, pose, twist) -> float:
        """``T = twist . M twist / 2``, J.

        Raises:
            NonFiniteInputError: a twist so large that ``T`` overflows (or not finite).
        """
        p = self._pose(pose)
        v = self._vec("twist", twist, self.dof)
        T = self._call("kinetic_energy", p, v)
        return self._finite("kinetic energy", T, p, twist=v).item()

    def velocity_terms(self, pose, twist) -> np.ndarray:
        """h(x, xdot), (m,): the Coriolis and centrifugal wrench."""
        p = self._pose(pose)
        v = self._vec("twist", twist, self.dof)
        h = self._call("velocity_terms", p, v).ravel()
        return self._finite("velocity terms", h, p, twist=v)

    def required_wrench(self, pose, twist, accel, friction: bool = True) -> np.ndarray:
        """The wrench the actuators must apply to the platform for the motion, (m,).

        ``M accel + h (+ w_f)``, so that ``A(pose) tau = w``.
        """
        p = self._pose(pose)
        v = self._vec("twist", twist, self.dof)
        a = self._vec("accel", accel, self.dof)
        name = "required_wrench" if friction else "rigid_wrench"
        return self._finite("required wrench", self._call(name, p, v, a).ravel(), p, twist=v,
                            accel=a)  # fmt: skip

    def platform_wrench(self, pose, twist, accel) -> np.ndarray:
        """The wrench the branches apply to the platform alone for the motion, (m,)."""
        p = self._pose(pose)
        v = self._vec("twist", twist, self.dof)
        a = self._vec("accel", accel, self.dof)
        return self._finite("platform wrench", self._call("platform_wrench", p, v, a).ravel(),
                            p, twist=v, accel=a)  # fmt: skip

    def actuated_rates(self, pose, twist) -> np.ndarray:
        """``qdot_a = J_a(x) twist`` of the actuated joints, (n,)."""
        p = self._pose(pose)
        v = self._vec("twist", twist, self.dof)
        r = self._call("actuated_rates", p, v).ravel()
        return self._finite("joint rate", r, p, twist=v)

    def actuated_friction(self, qdot) -> np.ndarray:
        """The drives' friction torque at joint rates ``qdot`` (smooth Coulomb + viscous)."""
        qd = self._vec("qdot", qdot, self.n)
        tau_f = self._call("actuated_friction", qd).ravel()
        if not np.all(np.isfinite(tau_f)):
            raise NonFiniteInputError(f"the drives' friction overflows at qdot {qd.tolist()}")
        return tau_f

    def inverse_dynamics(
        self,
        pose,
        twist,
        accel,
        method: str = "minmax",
        limits=4.2,
        friction: bool = True,
        **options,
    ) -> InverseDynamics:
        """The drive torques for a motion (see :class:`InverseDynamics`).

        The required wrench is distributed over the actuators by the plugged-in
        distribution, :func:`rppm_opt.problems.distribute` (``"minmax"``, ``"qp"`` or
        ``"pinv"``; in a non-redundant layout every method gives ``A^-1 w``); the drives'
        friction is added.
        The distribution's limits are :meth:`drive_limits` at the motion's joint rates, so
        that the drive's command (:meth:`drive_torque`, friction and gear efficiency
        included) stays within ``limits``.

        Args:
            pose, twist, accel: the motion at this instant.
            method: distribution method.
            limits: torque limits (scalar, per joint or (lower, upper)), N m; the thesis's
                4.2 N m by default.
            friction: include the bearings' and drives' friction and the gear efficiency.
            options: passed on to :func:`~rppm_opt.problems.distribute`.

        Returns:
            The torques; torques the limits cannot carry are a status
            (``status`` INFEASIBLE, ``scale`` the reachable fraction), not an error.

        Raises:
            RPPMError: no distribution plugged in (``rppm_opt.models`` imported without
                ``rppm_opt``).
            InvalidSettingError: ``method`` other than ``"minmax"``, ``"qp"``, ``"pinv"``, or
                an option :func:`~rppm_opt.problems.distribute` refuses.
            InvalidInputError, ShapeError, NonFiniteInputError: ``pose`` is not a pose
                (numbers or a :class:`~rppm_opt.models.pose.Pose`, 2 or 3 finite values).
            UnreachablePoseError: a branch cannot reach its wrist at ``pose``.
            ShapeError, NonFiniteInputError: ``twist`` or ``accel`` not ``dof`` finite values
                (InvalidInputError: not numbers).
            SingularPoseError: the wrench matrix, the required wrench or a joint rate is
                unbounded at ``pose``.
            TorqueLimitError: invalid ``limits``.
            InfeasibleWrenchError, RankDeficientError, SolverError: only with
                ``strict=True`` in ``options``.
        """
        dist = DISTRIBUTION
        if dist is None:
            raise RPPMError("no distribution plugged in: import rppm_opt, not its models alone")
        if method not in ("minmax", "qp", "pinv"):
            raise InvalidSettingError(f"method must be 'minmax', 'qp' or 'pinv', not {method!r}")
        p = self._pose(pose)
        v = self._vec("twist", twist, self.dof)
        w = self.required_wrench(p, v, accel, friction=friction)
        A = self.robot.wrench_matrix(p if self.dof == 3 else np.append(p, 0.0))
        lim = dist.torque_limits(limits, self.n)
        if friction:
            qd = self.actuated_rates(p, v)
            tau_f = self.actuated_friction(qd)
            lo, hi = self.drive_limits(lim.lo, lim.hi, qd)
        else:
            qd, tau_f = None, np.zeros(self.n)
            lo, hi = lim.lo, lim.hi
        if np.any(lo > 0) or np.any(hi < 0):  # friction alone beyond a limit
            tau_d = np.zeros(self.n)
            status, scale = dist.infeasible, 0.0
        else:
            d = dist.distribute(A, w, (lo, hi), method, **options)
            tau_d, status, scale = d.tau, d.status, d.scale
        tau = tau_d + tau_f
        command = self.drive_torque(tau_d, qd) if friction else tau
        return InverseDynamics(tau, tau_d, tau_f, w, status, float(scale),
                               lim.ratio(command), command)  # fmt: skip

    def forward_dynamics(self, pose, twist, tau, friction: bool = True) -> np.ndarray:
        """The platform's acceleration under drive torques ``tau`` (output shaft), (m,).

        ``M accel = A (tau - tau_f) - h - w_f`` (``tau_f``, ``w_f`` dropped with
        ``friction=False``).

        Raises:
            InvalidInputError, ShapeError, NonFiniteInputError: ``pose`` is not a pose
                (numbers or a :class:`~rppm_opt.models.pose.Pose`, 2 or 3 finite values).
            UnreachablePoseError: a branch cannot reach its wrist at ``pose``.
            ShapeError, NonFiniteInputError: ``twist`` not ``dof`` or ``tau`` not ``n``
                finite values (InvalidInputError: not numbers).
            SingularPoseError: a wrist on its base, or the dynamics unbounded at ``pose``.
        """
        p = self._pose(pose)
        v = self._vec("twist", twist, self.dof)
        t = self._vec("tau", tau, self.n)
        if friction:
            acc = self._call("forward_dynamics", p, v, t).ravel()
        else:
            M = self.mass_matrix(p)
            A = self._call("wrench_matrix", p)
            h = self.velocity_terms(p, v)
            with np.errstate(over="ignore", invalid="ignore"):
                acc = np.linalg.solve(M, A @ t - h)
        return self._finite("acceleration", acc, p, twist=v, tau=t)

    def path_terms(self, pose, dpose, ddpose) -> tuple[np.ndarray, np.ndarray]:
        """``(a, b)`` with the frictionless wrench ``a sdd + b sd^2`` along a path ``x(s)``."""
        p = self._pose(pose)
        d1, d2 = self._vec("dpose", dpose, self.dof), self._vec("ddpose", ddpose, self.dof)
        a, b = self._num["path_terms"](p, d1, d2)
        a = self._finite("path term a", np.array(a).ravel(), p, dpose=d1)
        b = self._finite("path term b", np.array(b).ravel(), p, dpose=d1, ddpose=d2)
        return a, b

    def __repr__(self) -> str:
        return f"Dynamics({self.robot!r}, {self.params!r})"
