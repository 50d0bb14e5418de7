"""The wrench matrix [$'*]: closed forms, power balance, reciprocity, frames."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.models import PRESETS
from rppm_opt.models.screws import LIPKIN_D, reciprocal_product
from tests.conftest import random_poses


def test_column_norms_match_closed_forms(thesis_robot, thesis_pose):
    """|column| = 1/(l sin t2) for shoulders and 1/(l |sin(t2/2)|) for elbows (equal links)."""
    a = thesis_robot.wrench_matrix(thesis_pose)
    q = thesis_robot.ik(thesis_pose)
    l = 0.2
    for k, name in enumerate(thesis_robot.actuated):
        t2 = q["e" + name[1]]
        expect = 1 / (l * abs(np.sin(t2))) if name[0] == "s" else 1 / (l * abs(np.sin(t2 / 2)))
        assert np.hypot(a[0, k], a[1, k]) == pytest.approx(expect, rel=1e-12)


def _ik_jacobian(robot, pose, frame="global", h=1e-6):
    """d(actuated joints)/d(pose) by central differences of the IDS (not the screw formulas)."""
    p = pose.as_array()
    idx = [robot.joints.index(q) for q in robot.actuated]
    ndof = robot.dof
    jac = np.empty((len(idx), ndof))
    for k in range(ndof):
        d = np.zeros(3)
        d[k] = h
        if frame == "platform" and k < 2:
            c, s = np.cos(p[2]), np.sin(p[2])
            d[:2] = np.array([[c, -s], [s, c]]) @ d[:2]
        qp, qm = robot.ik_array(p + d)[idx], robot.ik_array(p - d)[idx]
        jac[:, k] = np.arctan2(np.sin(qp - qm), np.cos(qp - qm)) / (2 * h)
    return jac


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_power_balance_every_preset(name):
    """F . V = tau . qdot at random poses: A^T equals the IDS Jacobian of the actuated joints."""
    robot = ro.RPPM.preset(name)
    rng = np.random.default_rng(1)
    for pose in random_poses(robot, 10, seed=2):
        a = robot.wrench_matrix(pose)
        jac = _ik_jacobian(robot, pose)
        tau = rng.normal(size=a.shape[1])
        v = rng.normal(size=a.shape[0])
        power_platform = (a @ tau) @ v
        power_joints = tau @ (jac @ v)
        assert power_platform == pytest.approx(power_joints, rel=1e-6, abs=1e-8)
        np.testing.assert_allclose(a.T, jac, rtol=1e-6, atol=1e-6 * np.abs(a).max())


def test_platform_frame_power_balance(thesis_robot):
    """In the platform frame, A^T maps the platform-axes twist to joint rates."""
    for pose in random_poses(thesis_robot, 10, seed=4):
        a = thesis_robot.wrench_matrix(pose, frame="platform")
        jac = _ik_jacobian(thesis_robot, pose, frame="platform")
        np.testing.assert_allclose(a.T, jac, rtol=1e-6, atol=1e-6 * np.abs(a).max())


def test_reciprocity_and_weights(thesis_robot):
    """Each associated-reciprocal screw is reciprocal to the other joints of its branch only."""
    for pose in random_poses(thesis_robot, 10, seed=6):
        s = thesis_robot.screws(pose)
        for b in range(3):
            joints = s.joint[:, 3 * b : 3 * b + 3]
            for i in range(2):
                ars = s.reciprocal[:, 2 * b + i]
                for k in range(3):
                    prod = reciprocal_product(joints[:, k], ars)
                    if k == i:
                        assert abs(prod) > 1e-3
                        # weight = 1 / ($ (x) $') and equals the Lipkin form $^T D $'
                        assert s.weights[2 * b + i] == pytest.approx(1 / prod, rel=1e-12)
                        assert joints[:, k] @ LIPKIN_D @ ars == pytest.approx(prod, rel=1e-12)
                    else:
                        assert abs(prod) < 1e-12


def test_positive_torque_gives_positive_moment_about_its_joint(thesis_robot, thesis_pose):
    """A unit joint torque's wrench has moment +1 about that joint's own axis."""
    a = thesis_robot.wrench_matrix(thesis_pose)
    g = thesis_robot.geometry
    elbows = thesis_robot.elbows(thesis_pose)
    c = np.array([thesis_pose.x, thesis_pose.y])
    for k, name in enumerate(thesis_robot.actuated):
        j = int(name[1])
        axis = g.bases[j - 1] if name[0] == "s" else elbows[j - 1]
        fx, fy, mz = a[:, k]
        # moment about the axis = mz about the centre + (c - axis) x f
        r = c - axis
        assert mz + r[0] * fy - r[1] * fx == pytest.approx(1.0, rel=1e-12)


def test_thesis_capacity_scaling_figures(thesis_pose):
    """The scaling-factor capacities at the thesis pose match Table 5.1 within 0.3 %."""
    shoulders = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"))
    a3 = shoulders.wrench_matrix(thesis_pose)
    a6 = ro.RPPM.thesis().wrench_matrix(thesis_pose)
    tau_max = 4.2
    for d, nr, pi in (((1, 0, 0), 34.7, 63.5), ((0, 1, 0), 36.8, 74.9)):
        cap_nr = tau_max / np.abs(np.linalg.solve(a3, d)).max()
        cap_pi = tau_max / np.abs(np.linalg.pinv(a6) @ d).max()
        assert cap_nr == pytest.approx(nr, rel=3e-3)
        assert cap_pi == pytest.approx(pi, rel=3e-3)


def test_joint_torques_reproduce_the_wrist_forces():
    """Branch torques from wrist forces, pushed back through [$'*], give those forces back."""
    robot = ro.RPPM.preset("8bar-3dor")
    rng = np.random.default_rng(8)
    for pose in random_poses(robot, 8, seed=12):
        forces = rng.normal(size=(3, 2))
        tau = robot.joint_torques(pose, forces)
        a = robot.wrench_matrix(pose)
        wrists = robot.wrists(pose)
        c = np.array([pose.x, pose.y])
        for k, j in enumerate((1, 2, 3)):
            cols = [robot.actuated.index(f"s{j}"), robot.actuated.index(f"e{j}")]
            w = a[:, cols] @ [tau[f"s{j}"], tau[f"e{j}"]]
            f = forces[k]
            r = wrists[k] - c
            np.testing.assert_allclose(w, [f[0], f[1], r[0] * f[1] - r[1] * f[0]], atol=1e-12)
        act = robot.actuated_joint_torques(pose, forces)
        np.testing.assert_array_equal(act, [tau[q] for q in robot.actuated])
