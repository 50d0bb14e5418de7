"""Property-based kinematics suite (hypothesis): ik against each branch's forward
kinematics written here, fk(ik(pose)) against the pose, FDS solution counts against a
multi-start least-squares search, and junk inputs against named errors.

Example counts: ``RPPM_PROPERTY_EXAMPLES`` (default 100) for ik/fk per property, a fifth
of it for the multi-start search (30 starts each); ten times those under ``-m slow``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

import rppm_opt as ro
from rppm_opt.errors import RPPMError, SingularPoseError, UnreachablePoseError
from rppm_opt.models import PRESETS

EXAMPLES = int(os.environ.get("RPPM_PROPERTY_EXAMPLES", "100"))
ROBOTS = {}


def _robot(name: str, modes: tuple[int, ...]) -> ro.RPPM:
    key = (name, modes)
    if key not in ROBOTS:
        nb = 3 if PRESETS[name].mechanism == "8bar" else 2
        ROBOTS[key] = ro.RPPM.preset(name, modes=modes[:nb])
    return ROBOTS[key]


def _settings(n):
    return settings(max_examples=n, deadline=None, suppress_health_check=[HealthCheck.too_slow])


robots = st.builds(
    _robot,
    st.sampled_from(sorted(PRESETS)),
    st.tuples(*[st.sampled_from([-1, 1])] * 3),
)
poses = st.tuples(st.floats(-0.1, 0.6), st.floats(-0.2, 0.6), st.floats(-np.pi, np.pi))


def _wrists(robot: ro.RPPM, pose) -> dict[int, np.ndarray]:
    """Where each branch must put its wrist (the 5-bar: the end point)."""
    x, y, phi = pose
    c, s = np.cos(phi), np.sin(phi)
    out = {}
    for j in robot.branches:
        off = np.zeros(2) if robot.mechanism == "5bar" else robot.geometry.wrist_offsets[j - 1]
        out[j] = np.array([x, y]) + np.array([[c, -s], [s, c]]) @ off
    return out


def _branch_fk(robot: ro.RPPM, j: int, t1: float, t2: float) -> np.ndarray:
    l1, l2 = robot.geometry.links[j - 1]
    b = robot.geometry.bases[j - 1]
    return (
        b
        + l1 * np.array([np.cos(t1), np.sin(t1)])
        + l2 * np.array([np.cos(t1 + t2), np.sin(t1 + t2)])
    )


def _sensing_residual(robot, sensed, pose) -> np.ndarray:
    """What each sensed joint says about its wrist, as residuals (m), at ``pose``."""
    pose = (pose[0], pose[1], 0.0 if robot.mechanism == "5bar" else pose[2])
    out = []
    for j, w in _wrists(robot, pose).items():
        b = robot.geometry.bases[j - 1]
        l1, l2 = robot.geometry.links[j - 1]
        for k in sorted(sensed):
            if k == f"s{j}":  # wrist on the circle of radius l2 about the elbow
                e = b + l1 * np.array([np.cos(sensed[k]), np.sin(sensed[k])])
                out.append(np.linalg.norm(w - e) - l2)
            elif k == f"e{j}":  # wrist on the circle |l1 + l2 e^{i t2}| about the base
                out.append(np.linalg.norm(w - b) - abs(l1 + l2 * np.exp(1j * sensed[k])))
    return np.array(out)


def _check_ik(robot, pose):
    if robot.mechanism == "5bar":
        pose = (pose[0], pose[1], 0.0)
    try:
        q = robot.ik(pose)
    except UnreachablePoseError:
        # the test's own reach test: some wrist outside [|l1 - l2|, l1 + l2] of its base
        g = robot.geometry
        dist = [np.linalg.norm(w - g.bases[j - 1]) for j, w in _wrists(robot, pose).items()]
        reach = [(abs(np.subtract(*g.links[j - 1])), g.links[j - 1].sum()) for j in robot.branches]
        assert any(
            not lo - 1e-12 <= d <= hi + 1e-12 for d, (lo, hi) in zip(dist, reach, strict=True)
        )
        return None
    except SingularPoseError as exc:
        assert "wrist on its base" in str(exc)
        return None
    for j, w in _wrists(robot, pose).items():
        t1, t2 = q[f"s{j}"], q[f"e{j}"]
        assert np.max(np.abs(_branch_fk(robot, j, t1, t2) - w)) < 1e-12
        assert np.sign(t2) in (robot.layout.mode_of(j), 0.0)
        if robot.mechanism != "5bar":  # the wrist angle closes the loop onto phi
            assert np.angle(np.exp(1j * (t1 + t2 + q[f"w{j}"] - pose[2]))) == pytest.approx(
                0.0, abs=1e-12
            )
    return q


def _check_fk_contains(robot, pose):
    if robot.mechanism == "5bar":
        pose = (pose[0], pose[1], 0.0)
    q = _check_ik(robot, pose)
    if q is None:
        return
    sensed = {k: q[k] for k in robot.actuated}
    try:
        sols = robot.fk(sensed)
    except RPPMError as exc:  # only a pose beyond the FDS's reach: near a fold
        pytest.fail(f"fk of ik({pose}) raised {exc!r}")
    length = robot.characteristic_length
    dist = min(s.distance(ro.Pose(*pose), length) for s in sols)
    # near a fold the pose is known to sqrt(eps) only; elsewhere to ~1e-9
    assert dist < 1e-6
    for s in sols:  # every solution satisfies each sensed joint's constraint (any mode)
        assert np.max(np.abs(_sensing_residual(robot, sensed, s))) < 1e-10


@_settings(EXAMPLES)
@given(robot=robots, pose=poses)
def test_ik_equals_branch_forward_kinematics(robot, pose):
    """ik puts every wrist where the pose needs it (branch FK written here, 1e-12 m), in
    the branch's working mode, or names the unreachable branch / wrist on its base."""
    _check_ik(robot, pose)


@_settings(EXAMPLES)
@given(robot=robots, pose=poses)
def test_fk_of_ik_contains_the_pose(robot, pose):
    """fk of the actuated joints of ik(pose) contains the pose (1e-6; at a fold, a double
    root, a pose is determined to sqrt(eps) only), and every solution it returns puts each
    wrist where its sensed joint allows (1e-10 m, the test's own circle equations)."""
    _check_fk_contains(robot, pose)


@pytest.mark.slow
@_settings(10 * EXAMPLES)
@given(robot=robots, pose=poses)
def test_ik_fk_many(robot, pose):
    """The ik and fk properties with ten times the examples."""
    _check_fk_contains(robot, pose)


def _same_root(res, x, y) -> bool:
    """Two least-squares solutions are one root when they are within 1e-6 or, at a fold
    where a double root spreads the solutions over ~sqrt(eps), when the pose halfway
    between them satisfies the sensing as tightly (1e-10)."""
    dphi = np.angle(np.exp(1j * (x[2] - y[2])))
    if np.max(np.abs(np.r_[x[:2] - y[:2], dphi])) <= 1e-6:
        return True
    mid = np.r_[(x[:2] + y[:2]) / 2, y[2] + dphi / 2]
    return bool(np.max(np.abs(res(mid))) <= 1e-10)


def _multistart_count(robot, sensed, starts: int, seed: int) -> int:
    """Distinct poses a least-squares search from random starts finds for ``sensed``."""
    rng = np.random.default_rng(seed)

    def res(x):
        return _sensing_residual(robot, sensed, (x[0], x[1], x[2]))

    found: list[np.ndarray] = []
    for _ in range(starts):
        x0 = np.r_[rng.uniform(-0.1, 0.6), rng.uniform(-0.2, 0.6), rng.uniform(-np.pi, np.pi)]
        sol = least_squares(res, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        if np.max(np.abs(sol.fun)) > 1e-10:
            continue
        x = sol.x.copy()
        x[2] = np.angle(np.exp(1j * x[2]))
        if robot.mechanism == "5bar":
            x[2] = 0.0
        # a multi-start solution only counts when it is a valid configuration of the
        # layout: each sensed branch in its working mode
        try:
            q = robot.ik(tuple(x))
        except RPPMError:
            continue
        if any(abs(np.angle(np.exp(1j * (q[k] - v)))) > 1e-7 for k, v in sensed.items()):
            continue
        if not any(_same_root(res, x, y) for y in found):
            found.append(x)
    return len(found)


@_settings(max(EXAMPLES // 5, 5))
@given(
    name=st.sampled_from(["8bar-a", "8bar-b", "8bar-c", "6bar", "5bar"]),
    modes=st.tuples(*[st.sampled_from([-1, 1])] * 3),
    pose=poses,
    seed=st.integers(0, 1000),
)
def test_fk_solution_count_against_multistart_search(name, modes, pose, seed):
    """For minimal sensing, fk returns exactly the poses a 30-start least-squares search
    finds (within its reach: fk may find more, never fewer)."""
    robot = _robot(name, modes)
    if robot.mechanism == "5bar":
        pose = (pose[0], pose[1], 0.0)
    try:
        q = robot.ik(pose)
    except RPPMError:
        return
    sensed = {k: q[k] for k in robot.actuated}
    sols = robot.fk(sensed)
    assert len(sols) >= _multistart_count(robot, sensed, 30, seed)


JUNK = st.one_of(
    st.none(),
    st.text(max_size=4),
    st.floats(allow_nan=True, allow_infinity=True),
    st.lists(st.one_of(st.floats(allow_nan=True), st.text(max_size=2), st.none()), max_size=5),
    st.lists(st.lists(st.floats(-1, 1), max_size=3), max_size=3),
    st.dictionaries(st.sampled_from(["s1", "s2", "s3", "e1", "x"]),
                    st.one_of(st.floats(allow_nan=True), st.none(), st.text(max_size=2))),
)  # fmt: skip


@_settings(EXAMPLES)
@given(junk=JUNK, what=st.sampled_from(["ik", "fk", "wrench_matrix", "modes", "actuated",
                                        "singular_tol", "mechanism"]))  # fmt: skip
def test_any_input_gives_a_result_or_a_named_error(junk, what):
    """Whatever a user passes to ik, fk, wrench_matrix or the constructor: a result or a
    named rppm_opt error, never a raw numpy/Python exception."""
    robot = _robot("8bar-a", (-1, -1, -1))
    try:
        if what in ("ik", "wrench_matrix"):
            getattr(robot, what)(junk)
        elif what == "fk":
            robot.fk(junk)
        else:
            ro.RPPM(**{what: junk})
    except RPPMError:
        pass
