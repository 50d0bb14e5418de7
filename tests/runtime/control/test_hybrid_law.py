"""The hybrid law's force term read as the thesis's Eq. 3.14 writes it, with its ``dt``."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models.drives import DCMotor
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime.control.base import ControlState, Desired
from rppm_opt.runtime.control.hybrid import FaultPolicy, HybridController, HybridGains


def _at_rest(period: float, gains: HybridGains):
    """A hybrid controller configured on the 1-DOR 6-bar at its start pose, with the state
    and reference of a machine at rest exactly where it is told to be (the PD gives 0)."""
    robot = ro.RPPM(mechanism="6bar", actuated=("s1", "e1", "s2", "e2"))
    pose = start_pose(robot)
    ctrl = HybridController(gains, policy=FaultPolicy(stale_cycles=None))
    ctrl.configure(robot, period, DCMotor.regular())
    q = np.array([robot.ik(pose)[j] for j in robot.actuated])
    joints = robot.ik(pose)

    def state(t, forces):
        return ControlState(t, q, np.zeros(q.size), pose, forces, joints)

    desired = Desired(0.0, pose, q, np.zeros(q.size))
    ctrl.reset(state(0.0, np.zeros((2, 2))))
    ctrl.compute(state(0.0, np.zeros((2, 2))), desired)  # the bumpless start: I = 0
    return robot, pose, ctrl, state, desired


@pytest.mark.parametrize("period", [1e-3, 2.5e-3])
def test_force_term_is_kf_times_the_time_integral_of_the_torque_error(period):
    """With zero desired wrench (tau_des = 0) and the PD at zero, the force term after k
    cycles is ``K_F * sum_k (0 - tau_sensed_k) * period``: the integral with its dt. The
    torques come from the statics of the cells' forces (``actuated_joint_torques``), the
    sum from numpy; a constant error grows the term by ``K_F tau_err dt`` per cycle."""
    kf = 0.875
    robot, pose, ctrl, state, desired = _at_rest(period, HybridGains(kf=kf))
    rng = np.random.default_rng(3)
    forces = [rng.uniform(-5.0, 5.0, size=(2, 2)) for _ in range(20)]
    forces += [forces[-1]] * 10  # then held constant
    expected_integral = np.zeros(4)
    previous = None
    for k, f in enumerate(forces, start=1):
        cmd = ctrl.compute(state(k * period, f), desired)
        tau_err = -robot.actuated_joint_torques(pose, f)
        expected_integral += tau_err * period
        assert np.allclose(cmd.torques, kf * expected_integral, rtol=1e-12, atol=1e-14)
        if k > 20:  # constant error: a step of K_F tau_err dt each cycle
            assert np.allclose(cmd.torques - previous, kf * tau_err * period, rtol=1e-9, atol=1e-15)
        previous = cmd.torques.copy()
    assert np.max(np.abs(cmd.torques)) < 1.0  # far inside the clamp: nothing was clipped


def test_force_term_stops_at_its_clamp():
    """A constant error drives ``K_F I`` to ``force_limit_nm`` in the number of cycles the
    ramp of slope ``K_F tau_err / period`` needs, and no further."""
    period, kf, limit = 1e-3, 0.875, 0.05
    robot, pose, ctrl, state, desired = _at_rest(period, HybridGains(kf=kf, force_limit_nm=limit))
    f = np.array([[4.0, -3.0], [2.0, 1.0]])
    tau_err = -robot.actuated_joint_torques(pose, f)
    step = kf * np.abs(tau_err) * period
    cycles = int(np.ceil(limit / step.max())) + 5
    for k in range(1, cycles + 1):
        cmd = ctrl.compute(state(k * period, f), desired)
    expected = np.sign(tau_err) * np.minimum(limit, step * cycles)
    assert np.allclose(cmd.torques, expected, rtol=1e-12, atol=1e-15)
    assert np.isclose(np.max(np.abs(cmd.torques)), limit, rtol=1e-12)
