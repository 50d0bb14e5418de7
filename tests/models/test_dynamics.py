"""The closed chain's dynamics against physics it must obey, independently of its formulas.

The independent reference is :class:`EnergyFD`: the kinetic energy summed body by body from
finite-difference velocities of the kinematics (the robot's IDS angles and elbow/wrist
points along a motion), each rotor at its true rate, its housing's plus N times its joint's.
Three kinds of test hold the model against it:

- the energy itself, ``v.M(x)v / 2`` (``test_mass_matrix_symmetric_positive_definite_and_energy``);
- the whole wrench ``M a + h``, against Lagrange's equations of that energy by differences
  (``test_rigid_wrench_equals_lagrange_equations_of_the_link_by_link_energy``);
- the power balance ``tau . qdot = dT/dt``, which sees only the wrench's projection on the
  velocity (``test_power_balance_..._velocity_projection``).

``test_rigid_wrench_and_lagrange_form_of_the_model_energy_self_consistent`` is not one of
them: it builds h from the model's own M and checks that the two forms agree.
"""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import MassParamsError, NonFiniteInputError, ShapeError
from rppm_opt.models.geometry import wrap_angle
from rppm_opt.models.mass_params import DRIVES, MassParams
from tests.conftest import random_poses

LAYOUTS = [
    ("8bar", ("s1", "s2", "s3", "e1", "e2", "e3")),
    ("8bar", ("s1", "s2", "s3")),
    ("8bar", ("e1", "e2", "e3")),
    ("8bar", ("s1", "e2", "s3", "e3")),
    ("6bar", ("e1", "s2", "e2")),
    ("6bar", ("s1", "e1", "s2", "e2")),
    ("5bar", ("s1", "s2")),
    ("5bar", ("e1", "s2", "e2")),
]
N_STATES = 200
#: one layout per mechanism runs in the default suite; the rest are marked slow
FAST = {LAYOUTS[0], LAYOUTS[4], LAYOUTS[6]}
CASES = [
    pytest.param(m, a, id=f"{m}-{'-'.join(a)}", marks=() if (m, a) in FAST else pytest.mark.slow)
    for m, a in LAYOUTS
]


def _robot(mech, act):
    return ro.RPPM(mechanism=mech, actuated=act)


class EnergyFD:
    """Kinetic energy of the chain from finite differences of its kinematics only."""

    def __init__(self, robot, params: MassParams) -> None:
        self.r, self.p = robot, params
        self.joints = robot.joints
        self.m = robot.dof

    def _config(self, x):
        """Centre-of-mass positions and angles of every body at pose ``x``."""
        r, p, g = self.r, self.p, self.r.geometry
        pose = ro.Pose(*(list(x) + [0.0] * (3 - len(x))))
        q = dict(zip(self.joints, r.ik_array(pose), strict=True))
        elbows = r.elbows(pose)
        wrists = r.wrists(pose)
        bodies = []  # (mass, com, angle, inertia)
        for k, j in enumerate(r.branches):
            b = g.bases[j - 1]
            t1 = q[f"s{j}"]
            u1 = (elbows[k] - b) / np.linalg.norm(elbows[k] - b)
            u2 = (wrists[k] - elbows[k]) / np.linalg.norm(wrists[k] - elbows[k])
            n1, n2 = np.array([-u1[1], u1[0]]), np.array([-u2[1], u2[0]])
            c1, c2 = p.link_com[j - 1, 0], p.link_com[j - 1, 1]
            a2 = np.arctan2(u2[1], u2[0])
            bodies.append((p.link_mass[j - 1, 0], b + c1[0] * u1 + c1[1] * n1, t1,
                           p.link_inertia[j - 1, 0]))  # fmt: skip
            bodies.append((p.link_mass[j - 1, 1], elbows[k] + c2[0] * u2 + c2[1] * n2, a2,
                           p.link_inertia[j - 1, 1]))  # fmt: skip
            if f"e{j}" in r.actuated:
                i = DRIVES.index(f"e{j}")
                bodies.append((p.drive_mass[i], elbows[k], t1, p.drive_inertia[i]))
        if r.mechanism == "5bar":
            bodies.append((p.end_point_mass, np.asarray(x[:2]), 0.0, 0.0))
        else:
            c, s = np.cos(x[2]), np.sin(x[2])
            com = np.asarray(x[:2]) + np.array([[c, -s], [s, c]]) @ p.platform_com
            bodies.append((p.platform_mass, com, x[2], p.platform_inertia))
        qa = np.array([q[n] for n in r.actuated])
        # each rotor turns with its housing (the base, or link 1 for an elbow drive) plus N
        # times its joint: (housing angle, joint angle) per actuated joint
        housing = np.array([q[f"s{n[1]}"] if n[0] == "e" else 0.0 for n in r.actuated])
        return bodies, qa, housing

    def energy_and_rates(self, path, t, h=1e-5):
        """T and the actuated joint rates at time ``t`` of ``path`` (central differences)."""
        ahead, _ = self._config(path(t + h)), None
        behind = self._config(path(t - h))
        ahead2, behind2 = self._config(path(t + 2 * h)), self._config(path(t - 2 * h))
        T = 0.0
        for b1, b0, b2, bm in zip(ahead[0], behind[0], ahead2[0], behind2[0], strict=True):
            v = (8 * (b1[1] - b0[1]) - (b2[1] - bm[1])) / (12 * h)
            w = (8 * wrap_angle(b1[2] - b0[2]) - wrap_angle(b2[2] - bm[2])) / (12 * h)
            T += 0.5 * b1[0] * float(v @ v) + 0.5 * b1[3] * float(w) ** 2

        def rate(i):
            return (8 * wrap_angle(ahead[i] - behind[i]) - wrap_angle(ahead2[i] - behind2[i])) / (
                12 * h
            )

        qd, housing = rate(1), rate(2)
        for name, q_rate, h_rate in zip(self.r.actuated, qd, housing, strict=True):
            k = DRIVES.index(name)
            rotor = h_rate + self.p.gear_ratio[k] * q_rate  # the rotor's absolute rate
            T += 0.5 * self.p.rotor_inertia[k] * rotor**2
        return T, qd

    def energy(self, x, v):
        """T at pose ``x`` and twist ``v`` (the bodies' velocities along ``x + v t``)."""
        return self.energy_and_rates(lambda t: x + v * t, 0.0)[0]

    def mass_matrix(self, x):
        """M(x) from the energy alone, by polarisation: ``M_ij = T(e_i + e_j) - T(e_i) -
        T(e_j)`` (unit twists)."""
        e = np.eye(self.m)
        t = [self.energy(x, e[i]) for i in range(self.m)]
        M = np.diag(2.0 * np.array(t))
        for i in range(self.m):
            for j in range(i + 1, self.m):
                M[i, j] = M[j, i] = self.energy(x, e[i] + e[j]) - t[i] - t[j]
        return M

    def lagrange_wrench(self, x, v, a, H=1e-4):
        """Lagrange's equations of this energy, ``d/dt(dT/dv) - dT/dx = M a + Mdot v -
        grad_x(v.Mv)/2``, by 4th-order differences of :meth:`mass_matrix` and :meth:`energy`
        (no formula of the model's)."""

        def d(f):  # d/de f(e) at e = 0
            return (8 * (f(H) - f(-H)) - (f(2 * H) - f(-2 * H))) / (12 * H)

        m_dot = d(lambda e: self.mass_matrix(x + e * v))
        grad = [d(lambda e, k=k: self.energy(x + e * np.eye(self.m)[k], v)) for k in range(self.m)]
        return self.mass_matrix(x) @ a + m_dot @ v - np.array(grad)

    def power_balance(self, x, v, a, H=1e-4):
        """(dT/dt, qdot_a) at t = 0 along x(t) = x + v t + a t^2 / 2."""

        def path(t):
            return x + v * t + 0.5 * a * t * t

        e = [self.energy_and_rates(path, k * H)[0] for k in (-2, -1, 1, 2)]
        dT = (8 * (e[2] - e[1]) - (e[3] - e[0])) / (12 * H)
        _, qd = self.energy_and_rates(path, 0.0)
        return dT, qd


def _states(robot, n, seed):
    rng = np.random.default_rng(seed)
    poses = random_poses(robot, n, seed=seed, min_sine=0.25, min_inv_cond=0.05)
    m = robot.dof
    for pose in poses:
        x = pose.as_array()[:m]
        scale = np.array([0.3, 0.3, 1.5])[:m]  # m/s, m/s, rad/s
        yield x, rng.normal(size=m) * scale, rng.normal(size=m) * 3 * scale


@pytest.mark.parametrize(("mech", "act"), CASES)
def test_power_balance_inverse_dynamics_velocity_projection(mech, act):
    """tau . qdot = dT/dt at 200 random states: inverse-dynamics torques, frictionless machine.

    The power sees only ``w . xdot``, the wrench's projection on the velocity; the whole wrench
    is held by ``test_rigid_wrench_equals_lagrange_equations_of_the_link_by_link_energy``."""
    robot = _robot(mech, act)
    params = MassParams.thesis().frictionless()
    dyn = robot.dynamics(params)
    fd = EnergyFD(robot, params)
    worst = 0.0
    for k, (x, v, a) in enumerate(_states(robot, N_STATES, seed=len(act) + len(mech))):
        method = "minmax" if k % 4 == 0 else "pinv"  # any torques with A tau = w do
        res = dyn.inverse_dynamics(x, v, a, method=method, limits=1e3, friction=False)
        assert res.ok
        dT, qd = fd.power_balance(x, v, a)
        power = float(res.tau @ qd)
        scale = np.abs(res.tau) @ np.abs(qd) + 1e-3
        worst = max(worst, abs(power - dT) / scale)
    # finite differences of the kinematics: 4th-order stencils, errors ~1e-8 of the power
    assert worst < 1e-5


@pytest.mark.parametrize(
    ("mech", "act"), LAYOUTS[::2], ids=[f"{m}-{'-'.join(a)}" for m, a in LAYOUTS[::2]]
)
def test_power_balance_forward_dynamics_velocity_projection(mech, act):
    """Under random torques, forward_dynamics' acceleration keeps tau . qdot = dT/dt (the
    projection on the velocity only, as above)."""
    robot = _robot(mech, act)
    params = MassParams.thesis().frictionless()
    dyn = robot.dynamics(params)
    fd = EnergyFD(robot, params)
    rng = np.random.default_rng(7)
    worst = 0.0
    for x, v, _ in _states(robot, 50, seed=11):
        tau = rng.uniform(-2, 2, size=len(act))
        a = dyn.forward_dynamics(x, v, tau, friction=False)
        dT, qd = fd.power_balance(x, v, a)
        worst = max(worst, abs(tau @ qd - dT) / (np.abs(tau) @ np.abs(qd) + 1e-3))
    assert worst < 1e-5


def test_wrench_matrix_is_transposed_joint_jacobian():
    """A = (dq_a/dx)^T: the wrench matrix is the transpose of the actuated-joint Jacobian (FD)."""
    for mech, act in LAYOUTS:
        robot = _robot(mech, act)
        m = robot.dof
        idx = [robot.joints.index(q) for q in robot.actuated]
        for pose in random_poses(robot, 5, seed=3):
            x = pose.as_array()
            jac = np.zeros((len(act), m))
            for k in range(m):
                dx = np.zeros(3)
                dx[k] = 1e-6
                qp, qm = robot.ik_array(x + dx)[idx], robot.ik_array(x - dx)[idx]
                jac[:, k] = wrap_angle(qp - qm) / 2e-6
            np.testing.assert_allclose(robot.wrench_matrix(pose), jac.T, atol=1e-6, rtol=1e-6)


def test_mass_matrix_symmetric_positive_definite_and_energy():
    """M is symmetric positive definite and T = v.Mv/2 equals the body-by-body FD energy."""
    for mech, act in LAYOUTS:
        robot = _robot(mech, act)
        params = MassParams.thesis()
        dyn = robot.dynamics(params)
        fd = EnergyFD(robot, params)
        rng = np.random.default_rng(1)
        for pose in random_poses(robot, 10, seed=5):
            x = pose.as_array()[: robot.dof]
            M = dyn.mass_matrix(x)
            np.testing.assert_allclose(M, M.T, atol=1e-12)
            assert np.linalg.eigvalsh(M).min() > 0
            v = rng.normal(size=robot.dof) * 0.2
            T_fd, _ = fd.energy_and_rates(lambda t, x=x, v=v: x + v * t, 0.0)
            assert dyn.kinetic_energy(x, v) == pytest.approx(T_fd, rel=1e-8)


def test_velocity_terms_quadratic_in_twist():
    """h(x, c v) = c^2 h(x, v) and h(x, 0) = 0 (no gravity on the flat machine)."""
    robot = ro.RPPM.thesis()
    dyn = robot.dynamics()
    rng = np.random.default_rng(2)
    for pose in random_poses(robot, 5, seed=2):
        v = rng.normal(size=3) * 0.2
        h = dyn.velocity_terms(pose, v)
        np.testing.assert_allclose(dyn.velocity_terms(pose, 3 * v), 9 * h, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(dyn.velocity_terms(pose, -v), h, rtol=1e-10, atol=1e-14)
        assert np.all(dyn.velocity_terms(pose, np.zeros(3)) == 0)


def lagrange_wrench_of_model_energy(dyn, friction: bool = False):
    """``(pose, twist, accel) -> M a + h`` (``+ w_f`` with ``friction``) with h from Lagrange's
    equations of the model's own kinetic energy, ``d/dt(dT/dxdot) - dT/dx``, differentiated
    by CasADi. T is ``xdot' M xdot / 2`` with the model's M, so this is the model in another
    form, not a reference: it shows that the body-by-body h is the one M implies (its
    Christoffel terms). The physics is held by :class:`EnergyFD`."""
    import casadi as ca

    f, m = dyn.functions, dyn.dof
    x, v, a = ca.SX.sym("x", m), ca.SX.sym("v", m), ca.SX.sym("a", m)
    T = f.kinetic_energy(x, v)
    p = ca.gradient(T, v)
    w = ca.jacobian(p, v) @ a + ca.jtimes(p, x, v) - ca.gradient(T, x)
    if friction:
        w = w + f.friction_wrench(x, v)
    return ca.Function("w_lagrange", [x, v, a], [w])


@pytest.mark.parametrize("mech, act", [LAYOUTS[0], LAYOUTS[5], LAYOUTS[7]])
def test_rigid_wrench_and_lagrange_form_of_the_model_energy_self_consistent(mech, act):
    """Self-consistency of two forms of the model: M a + h (a body-by-body projection of
    accelerations) equals Lagrange's equations applied to the model's own kinetic energy
    (:func:`lagrange_wrench_of_model_energy`), to rounding."""
    robot = _robot(mech, act)
    dyn = robot.dynamics()
    m = dyn.dof
    lagrange = lagrange_wrench_of_model_energy(dyn)
    rng = np.random.default_rng(9)
    for pose in random_poses(robot, 40, seed=9):
        s = pose.as_array()[:m]
        vv, aa = rng.normal(size=m) * 0.5, rng.normal(size=m)
        ref = np.array(lagrange(s, vv, aa)).ravel()
        got = dyn.required_wrench(s, vv, aa, friction=False)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * max(1.0, abs(ref).max()))


@pytest.mark.parametrize(("mech", "act"), LAYOUTS, ids=[f"{m}-{'-'.join(a)}" for m, a in LAYOUTS])
def test_rigid_wrench_equals_lagrange_equations_of_the_link_by_link_energy(mech, act):
    """The whole wrench M a + h against physics: Lagrange's equations of the kinetic energy
    summed link by link (rotors at their true rates) from finite-difference velocities of the
    kinematics (:meth:`EnergyFD.lagrange_wrench`), at 12 random states."""
    robot = _robot(mech, act)
    params = MassParams.thesis()
    dyn = robot.dynamics(params)
    fd = EnergyFD(robot, params)
    rng = np.random.default_rng(9)
    worst = 0.0
    for pose in random_poses(robot, 12, seed=9, min_sine=0.25, min_inv_cond=0.05):
        x = pose.as_array()[: robot.dof]
        v, a = rng.normal(size=robot.dof) * 0.5, rng.normal(size=robot.dof)
        ref = fd.lagrange_wrench(x, v, a)
        got = dyn.required_wrench(x, v, a, friction=False)
        worst = max(worst, np.abs(got - ref).max() / np.abs(ref).max())
    # nested 4th-order differences: ~1e-7 of the wrench
    assert worst < 1e-5


def test_path_terms_match_time_parametrisation():
    """w = M x' sdd + (M x'' + h(x, x')) sd^2 equals the rigid wrench of the timed motion."""
    robot = ro.RPPM(mechanism="6bar", actuated=("e1", "s2", "e2"))
    dyn = robot.dynamics()
    rng = np.random.default_rng(4)
    for pose in random_poses(robot, 5, seed=4):
        x = pose.as_array()
        dx, ddx = rng.normal(size=3) * 0.2, rng.normal(size=3)
        sd, sdd = 0.7, -1.3
        a, b = dyn.path_terms(x, dx, ddx)
        w = dyn.required_wrench(x, dx * sd, ddx * sd**2 + dx * sdd, friction=False)
        np.testing.assert_allclose(a * sdd + b * sd**2, w, rtol=1e-10, atol=1e-12)


def test_friction_dissipates():
    """Friction only takes power: tau_f . qdot_a + w_f . xdot >= 0 along any motion."""
    robot = ro.RPPM(mechanism="6bar", actuated=("e1", "s2", "e2"))
    dyn = robot.dynamics()
    rng = np.random.default_rng(6)
    for pose in random_poses(robot, 20, seed=6):
        v = rng.normal(size=3) * 0.2
        w_f = np.array(dyn.functions.friction_wrench(pose.as_array(), v)).ravel()
        qd = dyn.actuated_rates(pose, v)
        assert dyn.actuated_friction(qd) @ qd + w_f @ v >= 0


def test_dynamics_cached_per_params():
    """robot.dynamics() returns the same object for equal parameters, a new one otherwise."""
    robot = ro.RPPM(mechanism="5bar", actuated=("s1", "s2"))
    assert robot.dynamics() is robot.dynamics(MassParams.thesis())
    assert robot.dynamics() is not robot.dynamics(MassParams.thesis(platform_mass=0.5))


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("link_mass", -0.1, "link_mass must be positive"),
        ("platform_inertia", 0.0, "platform_inertia must be positive"),
        ("link_inertia", [[1e-4, -1e-4], [1e-4, 1e-4], [1e-4, 1e-4]], "branch 1 link 2"),
        ("gear_efficiency", 1.2, "gear_efficiency must be in"),
        ("gear_coulomb", float("nan"), "non-finite"),
        ("rotor_inertia", [1e-6, 1e-6, -1e-6, 1e-6, 1e-6, 1e-6], "s2 = -1e-06"),
        ("link_com", [0.1, 0.0, 0.0], "shape"),
        ("motors", "turbo", "regular"),
    ],
)
def test_impossible_parameters_raise(field, value, match):
    """Impossible mass parameters raise MassParamsError naming the field and the value."""
    with pytest.raises(MassParamsError, match=match):
        MassParams.thesis(**{field: value})


def test_bad_states_raise():
    """NaN states and misshapen twists are named errors, not NaN results."""
    dyn = ro.RPPM.thesis().dynamics()
    pose = ro.Pose(0.25, 0.18, -0.26)
    with pytest.raises(NonFiniteInputError):
        dyn.mass_matrix((0.25, np.nan, 0.0))
    with pytest.raises(NonFiniteInputError, match="twist"):
        dyn.velocity_terms(pose, [0.0, np.nan, 0.0])
    with pytest.raises(ShapeError, match="accel"):
        dyn.required_wrench(pose, np.zeros(3), np.zeros(2))
    with pytest.raises(ro.errors.UnreachablePoseError):
        dyn.mass_matrix((2.0, 2.0, 0.0))


def test_torque_limit_beyond_reach_is_a_status():
    """An acceleration beyond the torque limits gives an INFEASIBLE status within limits."""
    robot = ro.RPPM(mechanism="6bar", actuated=("e1", "s2", "e2"))
    dyn = robot.dynamics()
    pose = ro.Pose(0.30, 0.22, 0.0)
    res = dyn.inverse_dynamics(pose, np.zeros(3), [200.0, 0.0, 0.0], limits=4.2)
    assert not res.ok and res.status.value == "infeasible"
    assert 0 < res.scale < 1
    assert res.max_ratio <= 1 + 1e-9


def test_drive_convention_and_bearing_wrench_against_the_smooth_model():
    """drive_torque inverts drive_limits (a command at a limit maps to that bound), the
    bearings' Coulomb wrench equals the model's smooth friction wrench at high rates
    (bearings' viscous friction off), and misshapen input is a ShapeError."""
    robot = _robot("6bar", ("e1", "s2", "e2"))
    params = MassParams.thesis(gear_coulomb=1.5, gear_viscous=0.3, bearing_viscous=0.0,
                               bearing_coulomb=0.1, gear_efficiency=0.7)  # fmt: skip
    dyn = robot.dynamics(params)
    rng = np.random.default_rng(12)
    qd = rng.normal(size=(20, 3))
    lo, hi = dyn.drive_limits(-4.2, 4.2, qd)
    np.testing.assert_allclose(dyn.drive_torque(hi, qd), 4.2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dyn.drive_torque(lo, qd), -4.2, rtol=0, atol=1e-12)
    # by hand for one joint: (tau + F_c tanh(qd / v_c) + b qd) / eta
    t = (0.5 + 1.5 * np.tanh(qd[0, 0] / 0.01) + 0.3 * qd[0, 0]) / 0.7
    assert dyn.drive_torque(np.full(3, 0.5), qd[0])[0] == pytest.approx(t, rel=1e-14)
    poses = np.array([p.as_array() for p in random_poses(robot, 10, seed=12)])
    d = rng.normal(size=(10, 3)) * 0.2
    smooth = np.array([np.array(dyn.functions.friction_wrench(x, 1e4 * v)).ravel()
                       for x, v in zip(poses, d, strict=True)])  # fmt: skip
    np.testing.assert_allclose(dyn.bearing_coulomb_wrench(poses, d), smooth, atol=1e-9)
    with pytest.raises(ShapeError):
        dyn.bearing_coulomb_wrench(poses, d[:3])
