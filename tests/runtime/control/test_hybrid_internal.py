"""The hybrid law with its force loop on the internal forces only."""

from __future__ import annotations

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import InvalidSettingError
from rppm_opt.planning.trajectory import WaypointTrajectory, start_pose
from rppm_opt.runtime import simulate
from rppm_opt.runtime.control.hybrid import HybridController
from rppm_opt.runtime.control.hybrid_internal import HybridInternalController
from rppm_opt.runtime.run import make_controller, make_machine
from rppm_opt.studies.controllers import internal_force_hold, wrist_force_errors


def _null(robot, size=1.0):
    z = np.linalg.svd(robot.wrench_matrix(start_pose(robot)))[2][-1]
    return z / np.max(np.abs(z)) * size


def test_bad_settings_are_named():
    with pytest.raises(InvalidSettingError, match="-1"):
        HybridInternalController(ki=-1.0)
    with pytest.raises(InvalidSettingError, match=r"0\.0"):
        HybridInternalController(integral_limit_nm=0.0)
    robot = ro.RPPM.preset("5bar-1dor")
    with pytest.raises(InvalidSettingError, match="5-bar"):
        HybridInternalController().configure(robot, 1e-3, make_machine(robot).motor)
    assert isinstance(make_controller("hybrid-internal"), HybridInternalController)


def test_internal_loop_stays_in_the_null_space_and_holds_the_force():
    """Holding the 1-DOR 6-bar at rest with a commanded internal force: the law's internal
    torques (feed-forward plus integral) have no wrench (A tau_int = 0 at every logged FDS
    pose, A from the robot's own kinematics), and after 0.5 s the cells read the
    commanded force: the wrist-force error (one reference for both laws,
    :func:`wrist_force_errors`) is under half the thesis hybrid law's."""
    robot = ro.RPPM.preset("6bar-1dor")
    z = _null(robot)
    runs = {
        name: simulate(robot, ctrl, "hold", duration=2.0, overrun_burst=None)
        for name, ctrl in (("internal", HybridInternalController(internal=z)),
                           ("thesis", HybridController(internal=z)))
    }  # fmt: skip
    L = runs["internal"].log_table
    assert runs["internal"].stop_reason == "completed"
    t_int = np.column_stack([L.column(f"tau_internal_{j}") for j in robot.actuated])
    pose = L.block("pose")
    for k in range(0, L.rows, 50):
        A = robot.wrench_matrix(pose[k])
        assert np.allclose(A @ t_int[k], 0.0, atol=1e-9)
    ours = wrist_force_errors(robot, L, None, z)
    thesis = wrist_force_errors(robot, runs["thesis"].log_table, None, z)
    assert ours["max_wrist_force_error_n"] <= 0.5 * thesis["max_wrist_force_error_n"]


def test_fused_cycle_equals_step_by_step():
    """The fused law and compute() give the same commands over a move (to rounding)."""
    robot = ro.RPPM.preset("6bar-1dor")
    z = _null(robot)
    p0 = start_pose(robot)
    move = WaypointTrajectory([(p0.x, p0.y, p0.phi), (p0.x + 0.03, p0.y - 0.02, p0.phi + 0.1)],
                              [0.1, 0.6])  # fmt: skip
    runs = [
        simulate(robot, HybridInternalController(internal=z), move, duration=0.8, fused=f,
                 overrun_burst=None)
        for f in (False, True)
    ]  # fmt: skip
    assert [r.summary["cycle"] for r in runs] == ["python", "fused-casadi"]
    a, b = (r.log_table.block("v") for r in runs)
    assert np.allclose(a, b, rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_holds_internal_force_and_load_better_than_the_thesis_law():
    """Along the thesis trajectory (first 20 s), holding a commanded internal force and,
    separately, a 10 N / 0.2 N m platform load: the wrist-force error at most half the
    thesis hybrid law's, the settled pose errors no worse than the PID's with the model's
    feed-forward."""
    rows = internal_force_hold("6bar-1dor", "thesis", duration=20.0)
    for case in ("internal", "load"):
        by = {r["controller"]: r for r in rows if r["case"] == case}
        ours, thesis, pid = by["hybrid-internal"], by["hybrid"], by["pid+ff"]
        assert ours["stop"] == "completed"
        assert ours["max_wrist_force_error_n"] <= 0.5 * thesis["max_wrist_force_error_n"]
        for key in ("settled_x_error_m", "settled_y_error_m", "settled_orientation_error_rad"):
            assert ours[key] <= pid[key]
