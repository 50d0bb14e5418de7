"""Property-based checks of the planning entry points over paths, grids, loads and durations.

Every example either raises a named :class:`~rppm_opt.errors.RPPMError` or gives a result
that passes a check written here, independent of the code under test:

- :func:`plan_path` (ideal drives): an optimal plan passes :func:`check_plan` at 20
  samples per interval (not the planner's own 16, whose ratio it bounds between them), and
  at its grid points the model's inverse dynamics (the required wrench of the planned
  motion plus the load) distributed by an LP (HiGHS) is within ``1 + 1e-6`` of the limits;
  the plan starts and ends on the path's ends, at rest;
- :class:`Path`: the first and second derivatives match central differences of the poses;
- trajectories (:class:`WaypointTrajectory`, :class:`TimeScaled`): the pose at the start
  and at the end is the motion's first and last pose;
- :class:`~rppm_opt.models.dynamics.Dynamics`: a kinetic energy is finite and equals
  ``v M v / 2`` of the mass matrix, or the call names the overflow;
- :class:`MovePlanner` with random intervals and durations: an optimal move passes its own
  check and the check at 20 samples per interval, and meets its start and goal;
- three coarse plans that used to overstep between the planner's check points (when it
  checked at 8 samples and settled on them) pass at 20.

The examples are derandomized (the same each run). Example counts:
``RPPM_HYPOTHESIS_EXAMPLES`` scales the default counts (1 = as written); the ``slow``
copy of the path planner's property runs 200 examples.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import rppm_opt as ro
from rppm_opt.errors import NonFiniteInputError, RPPMError
from rppm_opt.planning import MovePlanner, Path, TimeScaled, WaypointTrajectory, check_plan
from rppm_opt.planning import plan_path as plan_path_
from rppm_opt.problems import distribute

FACTOR = float(os.environ.get("RPPM_HYPOTHESIS_EXAMPLES", "1"))
TAU = 4.2
START = (0.30, 0.22, 0.0)  # the 6-bar's start pose

COMMON = {
    "deadline": None,
    "derandomize": True,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large],
}


def examples(n: int) -> int:
    return max(1, int(n * FACTOR))


@pytest.fixture(scope="module")
def six():
    return ro.RPPM.preset("6bar")


SIX = ro.RPPM.preset("6bar")

# ----------------------------------------------------------------------------- strategies


def mostly(good, bad, one_in: int = 5):
    """``good`` but one example in ``one_in`` from ``bad``."""
    return st.integers(0, one_in - 1).flatmap(lambda k: bad if k == 0 else good)


offsets = mostly(
    st.tuples(st.floats(-0.04, 0.04), st.floats(-0.04, 0.04), st.floats(-0.2, 0.2)),
    st.sampled_from([(0.0, 0.0, 0.0), (1e-9, 0.0, 0.0), (0.0, 0.0, 1e-8)]),
    8,
)
grids = mostly(
    st.integers(2, 40),
    st.integers(-2, 1) | st.sampled_from([1.5, "20", None, 10**6, float("nan")]),
)
loads = mostly(
    st.none() | st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.1, 0.1)),
    st.lists(st.floats(-3.0, 3.0), min_size=0, max_size=4) | st.just("1,2,3"),
)


@st.composite
def paths(draw):
    """A line or a spline through three poses around the start pose (or a bad one)."""
    a = np.add(START, draw(offsets))
    b = np.add(START, draw(offsets))
    if draw(st.booleans()):
        return ("line", a, b)
    c = np.add(START, draw(offsets))
    return ("waypoints", a, c, b)


def build(spec) -> Path:
    kind, *pts = spec
    return Path.line(*pts) if kind == "line" else Path.waypoints(pts)


# ----------------------------------------------------------------------------- plan_path
def _check_path_plan(spec, grid, load):
    try:
        path = build(spec)
        plan = plan_path_(SIX, path, grid=grid, load=load, friction=False)
    except RPPMError as exc:
        event(f"named: {type(exc).__name__} {str(exc)[:30]}")
        return
    event(f"plan: {plan.status}")
    if not plan.ok:  # a status (infeasible, ...), with its reason
        assert plan.status in ("infeasible", "iteration_limit", "solver_error")
        assert plan.message
        assert not np.isfinite(plan.duration)
        return
    assert 0 < plan.duration < 60
    assert plan.check.ok  # the planner's own check (16 samples per interval, bounded between)
    chk = check_plan(plan, 20, between=False)
    assert chk.ok and chk.boundary_error <= 1e-6, chk
    # the ends: on the path's ends, at rest
    x, v, _ = plan.state([0.0, plan.duration])
    ends = path.poses([0.0, 1.0])
    assert np.allclose(x, ends, atol=1e-9)
    assert np.allclose(v, 0.0, atol=1e-9)
    # the model's inverse dynamics at the grid points, distributed by an LP
    dyn = SIX.dynamics()
    w_load = np.zeros(3) if load is None else np.asarray(load, float)
    for k in range(plan.t.size):
        w = dyn.required_wrench(plan.poses[k], plan.twists[k], plan.accels[k], friction=False)
        d = distribute(SIX.wrench_matrix(plan.poses[k]), w + w_load, TAU, backend="highs")
        assert d.max_ratio <= 1 + 1e-6, (k, d.max_ratio)


@settings(max_examples=examples(40), **COMMON)
@given(paths(), grids, loads)
def test_plan_path_passes_its_checks_or_names_the_fault(spec, grid, load):
    _check_path_plan(spec, grid, load)


@pytest.mark.slow
@settings(max_examples=200, **COMMON)
@given(paths(), grids, loads)
def test_plan_path_passes_its_checks_or_names_the_fault_slow(spec, grid, load):
    _check_path_plan(spec, grid, load)


# ----------------------------------------------------------------------------- paths
@st.composite
def any_path(draw):
    kind = draw(st.sampled_from(["line", "arc", "waypoints"]))
    if kind == "arc":
        return (kind, draw(st.floats(-0.1, 0.1)), draw(st.floats(-1.0, 1.0)),
                (draw(st.floats(-3.0, 3.0)), draw(st.floats(-3.0, 3.0))),
                (draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0))))  # fmt: skip
    if kind == "line":
        return (kind, np.add(START, draw(offsets)), np.add(START, draw(offsets)))
    n = draw(st.integers(0, 5))
    return (kind, [np.add(START, draw(offsets)) for _ in range(n)])


@settings(max_examples=examples(150), **COMMON)
@given(any_path(), st.floats(0.05, 0.95))
def test_path_derivatives_match_finite_differences(spec, s):
    kind = spec[0]
    try:
        if kind == "arc":
            _, r, _, angles, phi = spec
            path = Path.arc((0.3, 0.2), r, angles, phi)
        elif kind == "line":
            path = Path.line(spec[1], spec[2])
        else:
            path = Path.waypoints(spec[1])
    except RPPMError:
        return
    h = 1e-5
    x, dx, ddx = path([s - h, s, s + h])
    scale = 1.0 + np.abs(dx[1]).max()
    assert np.allclose((x[2] - x[0]) / (2 * h), dx[1], atol=1e-6 * scale)
    scale2 = 1.0 + np.abs(ddx[1]).max()
    assert np.allclose((dx[2] - dx[0]) / (2 * h), ddx[1], atol=1e-5 * scale2)
    ends = path.poses([0.0, 1.0])
    assert np.all(np.isfinite(ends))


# ----------------------------------------------------------------------------- trajectories
times = st.lists(st.floats(-2.0, 10.0) | st.sampled_from([float("nan"), 0.0]),
                 min_size=0, max_size=4)  # fmt: skip
speeds = st.floats(-1.0, 1e7) | st.sampled_from([0.0, 1e-300, 1e300, "2", float("inf")])


@settings(max_examples=examples(150), **COMMON)
@given(st.lists(offsets, min_size=0, max_size=4), times, speeds)
def test_trajectory_ends_are_its_first_and_last_pose(offs, ts, speed):
    poses = [np.add(START, o) for o in offs]
    try:
        traj = WaypointTrajectory(poses, ts)
    except RPPMError:
        return
    T = traj.duration
    assert T > 0 and np.isfinite(T)
    assert np.array_equal(traj.sample(0.0), poses[0])
    assert np.array_equal(traj.sample(T), poses[-1])
    try:
        fast = TimeScaled(traj, speed)
    except RPPMError:
        return
    assert fast.duration == pytest.approx(T / speed, rel=1e-12)
    assert np.array_equal(fast.sample(0.0), poses[0])
    assert np.allclose(fast.sample(fast.duration), poses[-1], atol=1e-12)
    assert np.all(np.isfinite(fast.acceleration(0.5 * fast.duration)))


# ----------------------------------------------------------------------------- dynamics
magnitudes = st.floats(-3.0, 300.0).map(lambda e: 10.0**e)


@settings(max_examples=examples(100), **COMMON)
@given(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), magnitudes)
def test_kinetic_energy_is_finite_and_exact_or_names_the_overflow(direction, size):
    dyn = SIX.dynamics()
    v = np.asarray(direction) * size
    try:
        T = dyn.kinetic_energy(START, v)
    except NonFiniteInputError as exc:
        assert "e+" in str(exc)  # the twist is quoted
        return
    assert np.isfinite(T) and T >= 0
    M = dyn.mass_matrix(START)
    with np.errstate(over="ignore", invalid="ignore"):
        ref = 0.5 * float(v @ M @ v)
    assert np.isfinite(ref)
    assert pytest.approx(ref, rel=1e-9, abs=1e-300) == T


# ----------------------------------------------------------------------------- moves
@settings(max_examples=examples(12), **COMMON)
@given(
    mostly(st.integers(3, 12), st.integers(-2, 0) | st.sampled_from([2.5, "10"])),
    mostly(
        st.none() | st.floats(0.3, 2.0),
        st.floats(-1.0, 0.0) | st.sampled_from([float("nan"), 1e300, "1"]),
    ),
    offsets,
)
def test_moves_pass_their_checks_or_name_the_fault(six, intervals, duration, off):
    start = (0.28, 0.22, 0.0)
    goal = np.add(start, off)
    try:
        planner = MovePlanner(six, "time" if duration is None else "energy", intervals=intervals)
        plan = planner.plan(start, goal, duration=duration)
    except RPPMError as exc:
        event(f"named: {type(exc).__name__}")
        return
    event(f"move: {plan.status}")
    if not plan.ok:
        assert plan.message and not np.isfinite(plan.duration)
        return
    assert plan.check.ok  # the planner's own check (16 samples per interval, bounded between)
    chk = check_plan(plan, 20, start=start, goal=goal, between=False)
    assert chk.ok and chk.boundary_error <= 1e-6, chk
    x, v, _ = plan.state([0.0, plan.duration])
    assert np.allclose(x, [start, goal], atol=1e-6)
    assert np.allclose(v, 0.0, atol=1e-6)
    if duration is not None:
        assert plan.duration == pytest.approx(duration, rel=1e-6)


def test_coarse_move_between_check_points(six):
    """Overstepped by 1.2e-4 between the 8 samples its planner checked at, before."""
    start = (0.28, 0.22, 0.0)
    goal = (0.28, 0.22, 0.1875)
    plan = MovePlanner(six, intervals=5).plan(start, goal)
    assert plan.ok
    assert check_plan(plan, 20, start=start, goal=goal, between=False).ok


def test_coarse_path_between_check_points(six):
    """Out and back along a spline in 4 intervals: overstepped by 4.5e-6 before."""
    path = Path.waypoints([(0.3, 0.22, 0.0), (0.3, 0.25125, 0.0), (0.3, 0.22, 0.0)])
    plan = plan_path_(six, path, grid=4, friction=False)
    assert plan.ok
    assert check_plan(plan, 20, between=False).ok


def test_coarse_spline_plan(six):
    """A 7-interval spline plan: overstepped by 0.35 % before (found by the slow profile)."""
    pts = [(0.3, 0.22, 0.0), (0.3, 0.235625, 0.0), (0.3, 0.22, 0.03125)]
    plan = plan_path_(six, Path.waypoints(pts), grid=7, friction=False)
    assert plan.ok
    assert check_plan(plan, 20, between=False).ok
