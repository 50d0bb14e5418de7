"""Bad input to the planners, the paths, the trajectories and the dynamics: a named error.

Each case asserts the specific class, that it is an :class:`~rppm_opt.errors.RPPMError` and
that the message quotes the value at fault: never a made-up duration, a singularity at an
absurd time, a silent broadcast of a load or a NaN energy.
"""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import (
    InvalidSettingError,
    NonFiniteInputError,
    NotNumericError,
    PathError,
    PlanningError,
    RPPMError,
    ShapeError,
)
from rppm_opt.planning import (
    MovePlanner,
    Path,
    ThesisTrajectory,
    TimeScaled,
    WaypointTrajectory,
    check_plan,
    feedforward_table,
    path_dynamics,
    plan_move,
    plan_path,
)
from rppm_opt.planning.path import MAX_GRID_INTERVALS

P0 = (0.28, 0.22, 0.0)
P1 = (0.31, 0.22, 0.0)
HUGE = [1e300, 1e300, 1e300]


@pytest.fixture(scope="module")
def six():
    return ro.RPPM.preset("6bar")


@pytest.fixture(scope="module")
def dyn(six):
    return six.dynamics()


@pytest.fixture(scope="module")
def line():
    return Path.line(P0, P1)


@pytest.fixture(scope="module")
def small_plan(six, line):
    return plan_path(six, line, grid=10)


def raises(cls, quoted, fn):
    """``fn()`` raises ``cls`` (an RPPMError) whose message contains ``quoted``."""
    with pytest.raises(cls) as info:
        fn()
    assert isinstance(info.value, RPPMError)
    assert quoted in str(info.value), str(info.value)
    return info.value


# ----------------------------------------------------------------------------- grids
@pytest.mark.parametrize("grid", [1, 0, -1, -5, MAX_GRID_INTERVALS + 1, 10**9])
def test_plan_path_grid_out_of_range(six, line, grid):
    err = raises(InvalidSettingError, repr(grid), lambda: plan_path(six, line, grid=grid))
    assert str(MAX_GRID_INTERVALS) in str(err)


@pytest.mark.parametrize("grid", [1.5, float("nan"), float("inf")])
def test_plan_path_grid_not_an_integer(six, line, grid):
    raises(InvalidSettingError, repr(grid), lambda: plan_path(six, line, grid=grid))


@pytest.mark.parametrize("grid", ["100", None])
def test_plan_path_grid_not_a_number(six, line, grid):
    raises(NotNumericError, repr(grid), lambda: plan_path(six, line, grid=grid))


def test_grid_bounds_are_the_command_lines():
    """The CLI's --grid bound is the API's: one past it is refused by name, with the bound."""
    from typer.testing import CliRunner

    from rppm_opt.cli import app

    res = CliRunner().invoke(app, ["plan", "--grid", str(MAX_GRID_INTERVALS + 1)])
    assert res.exit_code == 2
    assert "--grid" in res.output and str(MAX_GRID_INTERVALS) in res.output


@pytest.mark.parametrize("grid", [1, 0, "10", 2.5])
def test_path_grid_bad_count(line, grid):
    cls = NotNumericError if isinstance(grid, str) else InvalidSettingError
    raises(cls, repr(grid), lambda: line.grid(grid))


@pytest.mark.parametrize(
    ("grid", "cls", "quoted"),
    [
        ([0.5], ShapeError, "0.5"),
        ([], ShapeError, "[]"),
        ("0,1", NotNumericError, "'0,1'"),
        ([0.0, 0.5, 0.5, 1.0], PathError, "0.5, 0.5"),
        ([0.0, 2.0], PathError, "2.0"),
    ],
)
def test_path_dynamics_bad_grid(six, line, grid, cls, quoted):
    raises(cls, quoted, lambda: path_dynamics(six, line, grid))


# ----------------------------------------------------------------------------- intervals
@pytest.mark.parametrize("n", [0, -1, -20, MAX_GRID_INTERVALS + 1])
def test_move_planner_intervals_out_of_range(six, n):
    raises(InvalidSettingError, repr(n), lambda: MovePlanner(six, intervals=n))


@pytest.mark.parametrize(("n", "cls"), [(2.7, InvalidSettingError), ("20", NotNumericError)])
def test_move_planner_intervals_not_an_integer(six, n, cls):
    raises(cls, repr(n), lambda: MovePlanner(six, intervals=n))


# ----------------------------------------------------------------------------- durations
@pytest.mark.parametrize(
    ("duration", "cls"),
    [
        (-1.0, InvalidSettingError),
        (0.0, InvalidSettingError),
        (1e300, InvalidSettingError),
        (float("nan"), NonFiniteInputError),
        (float("inf"), NonFiniteInputError),
        ("2", NotNumericError),
    ],
)
def test_move_duration(six, duration, cls):
    planner = MovePlanner(six, "energy")
    raises(cls, repr(duration), lambda: planner.plan((0.27, 0.22, 0.0), P1, duration=duration))


def test_negative_duration_of_a_time_optimal_move(six):
    raises(InvalidSettingError, "-1.0",
           lambda: plan_move(six, (0.27, 0.22, 0.0), P1, duration=-1.0))  # fmt: skip


@pytest.mark.parametrize(
    ("times", "cls", "quoted"),
    [
        ([-2.0, -1.0], PathError, "-2.0"),
        ([0.0, float("nan")], NonFiniteInputError, "nan"),
        ("01", NotNumericError, "'01'"),
    ],
)
def test_waypoint_times(times, cls, quoted):
    raises(cls, quoted, lambda: WaypointTrajectory([P0, P1], times))


@pytest.mark.parametrize(
    ("speed", "cls"),
    [(1e-300, PathError), (1e300, PathError), ("2", NotNumericError), (-1.0, PathError)],
)
def test_time_scaled_speed(six, speed, cls):
    traj = ThesisTrajectory.for_robot(six)
    raises(cls, repr(speed), lambda: traj.scaled(speed))
    raises(cls, repr(speed), lambda: TimeScaled(traj, speed))


@pytest.mark.parametrize(
    ("period", "cls"),
    [
        (0.0, InvalidSettingError),
        (-1e-3, InvalidSettingError),
        (float("nan"), InvalidSettingError),
        ("0.001", NotNumericError),
        (1e-12, InvalidSettingError),
    ],
)
def test_feedforward_period(dyn, period, cls):
    traj = WaypointTrajectory([P0, P1], [0.0, 1.0])
    raises(cls, repr(period), lambda: feedforward_table(dyn, traj, period))


@pytest.mark.parametrize(
    ("duration", "cls"),
    [(-1.0, InvalidSettingError), ("1", NotNumericError), (1e12, InvalidSettingError)],
)
def test_feedforward_duration(dyn, duration, cls):
    traj = WaypointTrajectory([P0, P1], [0.0, 1.0])
    raises(cls, repr(duration), lambda: feedforward_table(dyn, traj, 1e-3, duration))


# ----------------------------------------------------------------------------- zero length
@pytest.mark.parametrize(
    "make",
    [
        lambda: Path.line(P0, P0),
        lambda: Path.line(P0, (P0[0] + 1e-14, P0[1], P0[2])),
        lambda: Path.arc((0.28, 0.22), 0.02, (0.3, 0.3)),
        lambda: Path.waypoints([P0, P0, P0]),
    ],
    ids=["line", "line-1e-14", "arc", "waypoints"],
)
def test_zero_length_path(six, make):
    raises(PathError, "0.28", lambda: plan_path(six, make(), grid=20))


def test_move_to_its_own_start(six):
    raises(PlanningError, "0.28", lambda: plan_move(six, P0, P0))


# ----------------------------------------------------------------------------- loads
@pytest.mark.parametrize(
    ("load", "cls", "quoted"),
    [
        ([1.0], ShapeError, "[1.0]"),
        ([1.0, 2.0], ShapeError, "[1.0, 2.0]"),
        ([1, 2, 3, 4], ShapeError, "[1, 2, 3, 4]"),
        ([[1, 2, 3], [1, 2, 3]], ShapeError, "[[1, 2, 3], [1, 2, 3]]"),
        ("1,2,3", NotNumericError, "'1,2,3'"),
        ([float("nan")] * 3, NonFiniteInputError, "nan"),
    ],
)
def test_load_of_the_wrong_kind(six, line, load, cls, quoted):
    raises(cls, quoted, lambda: plan_path(six, line, grid=20, load=load))
    raises(cls, quoted, lambda: path_dynamics(six, line, np.linspace(0, 1, 5), load=load))
    raises(cls, quoted, lambda: plan_move(six, (0.27, 0.22, 0.0), P1, load=load))


def test_five_bar_load_may_carry_a_zero_moment():
    five = ro.RPPM.preset("5bar")
    path = Path.line((0.29, 0.25), (0.31, 0.25))
    pd2 = path_dynamics(five, path, np.linspace(0, 1, 5), load=[1.0, 0.5])
    pd3 = path_dynamics(five, path, np.linspace(0, 1, 5), load=[1.0, 0.5, 0.0])
    assert np.array_equal(pd2.g, pd3.g)
    grid = np.linspace(0, 1, 5)
    raises(ShapeError, "0.2", lambda: path_dynamics(five, path, grid, load=[1.0, 0.5, 0.2]))


# ----------------------------------------------------------------------------- checks
@pytest.mark.parametrize(
    ("n", "cls"),
    [
        (0, InvalidSettingError),
        (-1, InvalidSettingError),
        (-8, InvalidSettingError),
        (2.5, InvalidSettingError),
        ("8", NotNumericError),
        (10**9, InvalidSettingError),
    ],
)
def test_check_plan_samples(small_plan, n, cls):
    raises(cls, repr(n), lambda: check_plan(small_plan, n))


@pytest.mark.parametrize(
    ("option", "value", "cls"),
    [
        ("sdot_start", 1e300, NonFiniteInputError),
        ("sdot_start", "0", NotNumericError),
        ("margin_iterations", -1, InvalidSettingError),
        ("min_branch_sine", -1.0, InvalidSettingError),
        ("min_branch_sine", float("nan"), NonFiniteInputError),
        ("voltage", "12", NotNumericError),
    ],
)
def test_plan_path_options(six, line, option, value, cls):
    raises(cls, repr(value) if option != "sdot_start" or isinstance(value, str) else "1e+300",
           lambda: plan_path(six, line, grid=20, **{option: value}))  # fmt: skip


# ----------------------------------------------------------------------------- dynamics
@pytest.mark.parametrize(
    "call",
    [
        lambda d: d.kinetic_energy(P0, HUGE),
        lambda d: d.kinetic_energy(P0, [1e160] * 3),
        lambda d: d.velocity_terms(P0, HUGE),
        lambda d: d.required_wrench(P0, HUGE, [0, 0, 0]),
        lambda d: d.required_wrench(P0, [0, 0, 0], [1e308] * 3),
        lambda d: d.inverse_dynamics(P0, HUGE, [0, 0, 0]),
        lambda d: d.forward_dynamics(P0, HUGE, [0, 0, 0]),
        lambda d: d.forward_dynamics(P0, [0, 0, 0], [1e308] * 3),
        lambda d: d.forward_dynamics(P0, HUGE, [0, 0, 0], friction=False),
        lambda d: d.actuated_rates(P0, [1e308] * 3),
        lambda d: d.path_terms(P0, HUGE, HUGE),
    ],
)
def test_overflowing_rates_are_named(dyn, call):
    """Finite but huge rates overflow the model: NonFiniteInputError quoting them, not a
    NaN or inf result and not a singular pose."""
    err = raises(NonFiniteInputError, "e+", lambda: call(dyn))
    assert "(0.28, 0.22, 0.0)" in str(err)


def test_a_singular_pose_is_still_a_singular_pose(dyn):
    """Ordinary rates at a pose where the model is bounded give a finite energy."""
    T = dyn.kinetic_energy(P0, [0.1, 0.0, 0.2])
    M = dyn.mass_matrix(P0)
    v = np.array([0.1, 0.0, 0.2])
    assert pytest.approx(0.5 * v @ M @ v, rel=1e-12) == T


# ----------------------------------------------------------------------------- text
@pytest.mark.parametrize(
    ("call", "quoted"),
    [
        (lambda six: Path.line("0.2,0.1", P1), "'0.2,0.1'"),
        (lambda six: Path.waypoints(["0.28,0.22", "0.31,0.22"]), "'0.28,0.22'"),
        (lambda six: plan_path(six, "0.2,0.1"), "'0.2,0.1'"),
        (lambda six: plan_move(six, "0.27,0.22,0", P1), "'0.27,0.22,0'"),
        (lambda six: Path.arc((0.28, 0.22), "0.02", (0, 1)), "'0.02'"),
        (lambda six: Path.arc("0.28,0.22", 0.02, (0, 1)), "'0.28,0.22'"),
        (lambda six: WaypointTrajectory(["0.28,0.22,0", "0.31,0.22,0"], [0, 1]), "'0.28"),
        (lambda six: Path.line(P0, P1)("0.5"), "'0.5'"),
    ],
)
def test_text_where_numbers_belong(six, call, quoted):
    raises(NotNumericError, quoted, lambda: call(six))


def test_check_plan_start_as_text(small_plan):
    raises(NotNumericError, "'0.28,0.22,0'", lambda: check_plan(small_plan, start="0.28,0.22,0"))
