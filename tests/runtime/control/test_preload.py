"""The internal preload: the torques keep their sense, the check before the run, backlash."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.optimize import linprog

import rppm_opt as ro
from rppm_opt.errors import InfeasibleWrenchError, InvalidSettingError
from rppm_opt.models.mass_params import MassParams
from rppm_opt.planning.feedforward import trajectory_samples
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime import simulate
from rppm_opt.runtime.control.ctc import CTCController, PreloadController, PreloadSpec
from rppm_opt.runtime.machines.sim.plant import PlantParams
from rppm_opt.runtime.run import make_machine, make_trajectory


def _margin_lp(robot, dyn, lo, hi, sense, x, v, a) -> float:
    """max t s.t. A tau = w(x, v, a), sense_i tau_i >= t, lo <= tau <= hi (HiGHS)."""
    n = len(robot.actuated)
    A = robot.wrench_matrix(x)
    w = dyn.required_wrench(x, v, a)
    c = np.r_[np.zeros(n), -1.0]
    res = linprog(c, np.c_[-np.diag(sense), np.ones(n)], np.zeros(n), np.c_[A, np.zeros(3)], w,
                  bounds=[*zip(lo, hi, strict=True), (None, None)], method="highs")  # fmt: skip
    return -res.fun if res.status == 0 else -np.inf


def test_bad_preload_settings_are_named():
    with pytest.raises(InvalidSettingError, match=r"-0\.1"):
        PreloadSpec(tau_min=-0.1)
    with pytest.raises(InvalidSettingError, match="0"):
        PreloadSpec(tau_min=0.2, sense=(1, 0, 1, 1))
    with pytest.raises(InvalidSettingError, match="'up'"):
        PreloadSpec(sense="up")
    robot = ro.RPPM.preset("6bar")  # three drives, three wrench rows: no internal force
    with pytest.raises(InvalidSettingError, match="redundant"):
        PreloadController().configure(robot, 1e-3, make_machine(robot).motor)
    big = PreloadController(preload=PreloadSpec(tau_min=5.0))
    robot = ro.RPPM.preset("8bar-3dor")
    with pytest.raises(InvalidSettingError, match=r"5\.0"):
        big.configure(robot, 1e-3, make_machine(robot).motor)


def test_auto_sense_is_an_orthant_an_internal_force_reaches():
    """The automatic senses: some null vector of A at the start pose has exactly those
    signs (an LP finds one with every s_i z_i >= 0.05 max|z|)."""
    robot = ro.RPPM.preset("8bar-3dor")
    ctrl = PreloadController()
    ctrl.configure(robot, 1e-3, make_machine(robot).motor)
    A = robot.wrench_matrix(start_pose(robot))
    s, n = ctrl.sense, len(robot.actuated)
    res = linprog(np.zeros(n), np.diag(-s), -0.05 * np.ones(n), A, np.zeros(3),
                  bounds=[(-1, 1)] * n, method="highs")  # fmt: skip
    assert res.status == 0


def test_preload_torques_keep_their_sense_every_cycle():
    """The preload on the 8-bar's six drives along the thesis trajectory at 3x: every
    logged distributed torque is at least tau_min on its sense, and they still deliver the
    law's wrench (A tau = w at the FDS pose) wherever it is within reach."""
    robot = ro.RPPM.preset("8bar-3dor")
    tau_min = 0.2
    run = simulate(robot, PreloadController(preload=PreloadSpec(tau_min)), "thesis",
                   duration=12.0, speed=3.0, overrun_burst=None)  # fmt: skip
    assert run.stop_reason == "completed"
    L = run.log_table
    sense = np.array(run.summary["preload_sense"], dtype=float)
    tau = np.column_stack([L.column(f"tau_dist_{j}") for j in robot.actuated])
    assert np.all(sense * tau >= tau_min - 1e-9)
    ok = L.column("dist_status") == 0  # OPTIMAL; the rest: scaled into the box, still in sense
    assert ok.mean() > 0.9
    pose = L.block("pose")
    w = np.column_stack([L.column(c) for c in ("wrench_fx", "wrench_fy", "wrench_mz")])
    for k in np.flatnonzero(ok)[::157]:
        assert np.allclose(robot.wrench_matrix(pose[k]) @ tau[k], w[k], atol=1e-8)


def test_an_infeasible_preload_is_named_before_the_run():
    """On the 1-DOR 6-bar the internal force barely reaches e1; a 0.3 N m floor cannot be
    held everywhere along the thesis trajectory. simulate() refuses before the run, naming
    the time and a joint; an LP (HiGHS) on the same motion agrees: at the named instant no
    torques hold the floor within the bounds, at the sample before they do."""
    robot = ro.RPPM.preset("6bar-1dor")
    ctrl = PreloadController(preload=PreloadSpec(0.3))
    with pytest.raises(InfeasibleWrenchError, match="preload_infeasible") as info:
        simulate(robot, ctrl, "thesis", duration=59.0)
    msg = str(info.value)
    t = float(re.search(r"t = ([0-9.]+) s", msg).group(1))
    joint = re.search(r"joint (\w+)", msg).group(1)
    assert joint in robot.actuated
    start = start_pose(robot)
    traj = make_trajectory(robot, "thesis", start).starting_at(start)
    dyn = robot.dynamics(MassParams.calibrated(robot.geometry))
    n = len(robot.actuated)  # the drives' bounds, without the floor: the LP adds it
    lo, hi = dyn.drive_limits(np.full(n, -4.2), np.full(n, 4.2), None)
    x, v, a = (z[:, :3] for z in trajectory_samples(traj, np.array([t - 0.01, t])))
    before = _margin_lp(robot, dyn, lo, hi, ctrl.sense, x[0], v[0], a[0])
    at = _margin_lp(robot, dyn, lo, hi, ctrl.sense, x[1], v[1], a[1])
    assert before >= 0.3 - 1e-6 > at


@pytest.mark.slow
def test_preload_halves_the_pose_error_with_a_degree_of_play():
    """The data sheet's 1 deg of gear play on the 8-bar's six drives, thesis trajectory
    (first 20 s): with the preload (the play compensated) the true platform position and
    orientation errors are at most half those of the same law without it."""
    robot = ro.RPPM.preset("8bar-3dor")
    play = np.deg2rad(1.0)
    plant = PlantParams(backlash_rad=play)
    runs = [
        simulate(robot, CTCController(preload=pre), "thesis", duration=20.0, plant=plant,
                 overrun_burst=None)
        for pre in (None, PreloadSpec(0.2, play_rad=play))
    ]  # fmt: skip
    plain, pre = (r.summary for r in runs)
    assert plain["stop_reason"] == pre["stop_reason"] == "completed"
    assert pre["true_max_position_error_m"] <= 0.5 * plain["true_max_position_error_m"]
    assert pre["true_max_orientation_error_rad"] <= 0.5 * plain["true_max_orientation_error_rad"]
