"""Inverse and forward displacement solutions of every mechanism, layout and mode."""

from __future__ import annotations

import itertools
import zlib

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

import rppm_opt as ro
from rppm_opt.errors import SensingError, UnreachablePoseError
from rppm_opt.models import PRESETS
from tests.conftest import random_poses

# docs/reference.md section 5: (shoulder, elbow) per branch at the thesis pose, modes -1
THESIS_ANGLES = {
    "s1": 1.8607,
    "e1": -2.0699,
    "s2": -2.6087,
    "e2": -2.1233,
    "s3": -0.1617,
    "e3": -2.4018,
}


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def test_thesis_ik_angles(thesis_robot, thesis_pose):
    """IDS at the thesis pose gives the thesis's joint angles (mod 2 pi, 4 decimals)."""
    q = thesis_robot.ik(thesis_pose)
    for name, ref in THESIS_ANGLES.items():
        assert abs(_wrap(q[name] - ref)) < 1e-4, name


def _branch_wrist(geometry, j, t1, t2):
    b = geometry.bases[j - 1]
    l1, l2 = geometry.links[j - 1]
    return (
        b
        + l1 * np.array([np.cos(t1), np.sin(t1)])
        + l2 * np.array([np.cos(t1 + t2), np.sin(t1 + t2)])
    )


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(0.05, 0.45),
    y=st.floats(0.0, 0.35),
    phi=st.floats(-1.2, 1.2),
    modes=st.tuples(*[st.sampled_from((-1, 1))] * 3),
)
def test_ik_closes_every_branch(x, y, phi, modes):
    """Branch FK of the IDS angles puts each wrist at its platform vertex, in the asked mode."""
    robot = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"), modes=modes)
    pose = ro.Pose(x, y, phi)
    try:
        q = robot.ik(pose)
    except UnreachablePoseError:
        assume(False)
    g = robot.geometry
    for j in (1, 2, 3):
        w = _branch_wrist(g, j, q[f"s{j}"], q[f"e{j}"])
        c, s = np.cos(phi), np.sin(phi)
        target = np.array([x, y]) + np.array([[c, -s], [s, c]]) @ g.wrist_offsets[j - 1]
        np.testing.assert_allclose(w, target, atol=1e-12)
        assert np.sign(q[f"e{j}"]) in (modes[j - 1], 0.0)
        # the wrist angle is the platform orientation relative to link 2
        assert abs(_wrap(q[f"s{j}"] + q[f"e{j}"] + q[f"w{j}"] - phi)) < 1e-12


def _sensing_sets(robot):
    """The actuated joints, and for 3-DOF robots also a minimal set per branch."""
    yield robot.actuated
    if robot.mechanism == "8bar":
        yield ("s1", "s2", "s3")
        yield ("e1", "e2", "e3")
        yield ("s1", "e2", "s3")


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_round_trip_every_preset_and_mode(name):
    """The true pose is among fk(sensed joints of ik(pose)) in every preset, mode and sensing."""
    nb = 3 if PRESETS[name].mechanism == "8bar" else 2
    for modes in itertools.product((-1, 1), repeat=nb):
        robot = ro.RPPM.preset(name, modes=modes)
        for pose in random_poses(robot, 4, seed=zlib.crc32(f"{name}{modes}".encode()) % 1000):
            q = robot.ik(pose)
            for sensed in _sensing_sets(robot):
                sols = robot.fk({k: q[k] for k in sensed})
                d = min(p.distance(pose) for p in sols)
                assert d < 1e-8, (name, modes, sensed, pose, sols)


@pytest.mark.parametrize("modes", list(itertools.product((-1, 1), repeat=3)))
def test_round_trip_every_mode(modes):
    """Round trips hold in every working mode of the 8-bar, minimal and redundant sensing."""
    robot = ro.RPPM(mechanism="8bar", actuated=("s1", "e2", "s3", "e3"), modes=modes)
    for pose in random_poses(robot, 6, seed=sum(modes) + 7):
        q = robot.ik(pose)
        for sensed in (("s1", "e2", "s3"), robot.actuated, ("s1", "e1", "s2", "e2")):
            sols = robot.fk({k: q[k] for k in sensed})
            assert min(p.distance(pose) for p in sols) < 1e-8
        near = robot.fk_nearest(
            {k: q[k] for k in ("s1", "e2", "s3")}, ro.Pose(pose.x + 1e-3, pose.y, pose.phi + 1e-3)
        )
        assert near.distance(pose) < 1e-8


@pytest.mark.parametrize(
    ("mechanism", "modes"),
    [("6bar", (-1, -1)), ("6bar", (1, -1)), ("5bar", (-1, 1)), ("5bar", (1, 1))],
)
def test_two_branch_minimal_sensing_gives_both_circle_solutions(mechanism, modes):
    """Minimal sensing of the 6- and 5-bar yields the two circle intersections, both exact."""
    act = ("e1", "s2", "e2") if mechanism == "6bar" else ("s1", "s2")
    robot = ro.RPPM(mechanism=mechanism, actuated=act, modes=modes)
    for pose in random_poses(robot, 6, seed=3):
        q = robot.ik(pose)
        sensed = {k: q[k] for k in act}
        sols = robot.fk(sensed)
        assert len(sols) == 2
        # each solution reproduces the sensed angles in some working mode
        for s in sols:
            for m in itertools.product((-1, 1), repeat=2):
                other = ro.RPPM(mechanism=mechanism, actuated=act, modes=m)
                try:
                    qs = other.ik(s)
                except UnreachablePoseError:
                    continue
                if all(abs(_wrap(qs[k] - v)) < 1e-7 for k, v in sensed.items()):
                    break
            else:
                pytest.fail(f"solution {s} does not reproduce the sensed joints")


def _brute_force_three_circles(robot, sensed, n_starts=400, seed=0):
    """Distinct poses solving the three circle equations, from many least-squares starts
    (residuals and their exact Jacobian in closed form, all circles at once)."""
    g = robot.geometry
    cons = robot._constraints(sensed)
    offsets = np.array([g.wrist_offsets[k.branch - 1] for k in cons])  # (3, 2)
    centres = np.array([k.centre for k in cons])
    radii = np.array([k.radius for k in cons])

    def wrists(x):
        c, s = np.cos(x[2]), np.sin(x[2])
        rotated = offsets @ np.array([[c, s], [-s, c]])  # each row R(phi) o_k
        return x[:2] + rotated - centres, rotated

    def residual(x):
        d, _ = wrists(x)
        return np.hypot(d[:, 0], d[:, 1]) - radii

    def jacobian(x):
        d, rotated = wrists(x)
        u = d / np.hypot(d[:, 0], d[:, 1])[:, None]
        turned = np.c_[-rotated[:, 1], rotated[:, 0]]  # d(R(phi) o_k)/dphi
        return np.c_[u, np.sum(u * turned, axis=1)]

    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    for _ in range(n_starts):
        x0 = [rng.uniform(-0.2, 0.7), rng.uniform(-0.3, 0.7), rng.uniform(-np.pi, np.pi)]
        sol = least_squares(
            residual, x0, jac=jacobian, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15
        )
        if np.max(np.abs(sol.fun)) < 1e-10:
            x = sol.x.copy()
            x[2] = _wrap(x[2])
            if all(np.max(np.abs(np.r_[x[:2] - y[:2], _wrap(x[2] - y[2])])) > 1e-6 for y in found):
                found.append(x)
    return found


@pytest.mark.parametrize(
    "sensed_names", [("s1", "s2", "s3"), ("e1", "e2", "e3"), ("s1", "e2", "s3")]
)
def test_minimal_8bar_solution_count_matches_brute_force(sensed_names):
    """The degree-6 FDS finds exactly the solutions a multi-start numerical search finds."""
    robot = ro.RPPM(mechanism="8bar", actuated=sensed_names)
    counts = []
    for pose in random_poses(robot, 5, seed=11):
        q = robot.ik(pose)
        sensed = {k: q[k] for k in sensed_names}
        sols = robot.fk(sensed)
        brute = _brute_force_three_circles(robot, sensed)
        assert len(sols) == len(brute), (pose, sols, brute)
        for b in brute:
            assert min(p.distance(ro.Pose(*b)) for p in sols) < 1e-7
        counts.append(len(sols))
    assert max(counts) >= 2


def test_six_real_solutions_exist_and_match_brute_force():
    """Sensed shoulders with six real assembly modes exist; brute force finds the same six."""
    robot = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"))
    rng = np.random.default_rng(5)
    for _ in range(2000):
        sensed = {f"s{j}": rng.uniform(-np.pi, np.pi) for j in (1, 2, 3)}
        try:
            sols = robot.fk(sensed)
        except ro.RPPMError:
            continue
        assert len(sols) <= 6
        if len(sols) == 6:
            break
    else:
        pytest.fail("no six-solution configuration sampled")
    brute = _brute_force_three_circles(robot, sensed, n_starts=600)
    assert len(brute) == 6
    for b in brute:
        assert min(p.distance(ro.Pose(*b)) for p in sols) < 1e-7


# s1, s2 of the thesis pose and the s3 at which two FDS solutions of the minimally
# sensed 8-bar meet (a fold: the wrist-3 circle becomes tangent), found by bisection.
FOLD_S3 = 0.09621727209870645


def _fold_sensed(dv: float) -> dict[str, float]:
    robot = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"))
    q = robot.ik(ro.Pose(0.25, 0.18, -np.pi / 12))
    return {"s1": q["s1"], "s2": q["s2"], "s3": FOLD_S3 + dv}


@pytest.mark.parametrize("dv", [1e-10, 1e-9, 1e-8, 1e-7, 0.0, -1e-10, -1e-8, -1e-6])
def test_fds_near_a_fold_returns_only_true_poses(dv):
    """Near a double root every returned pose reproduces the sensed angles through the
    IDS to 1e-12 rad (no ghost pose from a complex pair near the unit circle)."""
    robot = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"))
    sensed = _fold_sensed(dv)
    try:
        poses = robot.fk(sensed)
    except SensingError:
        return
    for p in poses:
        q = robot.ik(p)
        for k, v in sensed.items():
            assert abs(np.angle(np.exp(1j * (q[k] - v)))) < 1e-12


def test_fds_fold_separation_follows_square_root_law():
    """Approaching a fold the two poses close as sqrt(distance to the fold) (a double
    root), and at the fold itself they are one pose, not two a few micrometres apart."""
    robot = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"))
    seps = []
    for dv in (-1e-6, -1e-8):
        a, b = robot.fk(_fold_sensed(dv))
        seps.append(np.max(np.abs(a.as_array() - b.as_array())))
    assert seps[1] / seps[0] == pytest.approx(0.1, rel=0.05)
    # at 1e-17 from the fold the square-root law puts them ~5e-9 apart: one pose
    for dv in (0.0, 1e-12):
        poses = robot.fk(_fold_sensed(dv))
        assert (
            len(poses) <= 1
            or min(
                np.max(np.abs(a.as_array() - b.as_array()))
                for i, a in enumerate(poses)
                for b in poses[i + 1 :]
            )
            > 1e-4
        )
