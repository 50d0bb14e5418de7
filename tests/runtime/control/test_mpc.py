"""The MPC controller: its first input against an offline solve by another solver, its
constraints in joint space, the fallback to the computed-torque law (named, counted) and
bad settings."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

import rppm_opt as ro
from rppm_opt.errors import InvalidSettingError
from rppm_opt.models.drives import DCMotor
from rppm_opt.planning.trajectory import start_pose
from rppm_opt.runtime.control.base import ControlState, Desired
from rppm_opt.runtime.control.ctc import CTCController, CTCGains
from rppm_opt.runtime.control.mpc import FALLBACKS, MPCController
from rppm_opt.runtime.run import make_controller, simulate


@pytest.fixture(scope="module")
def robot():
    return ro.RPPM.preset("6bar")


def _cycles(ctrl, robot, cycles, offset=(0.0, 0.0, 0.0), twist_rate=0.0):
    """Drive ``ctrl.compute`` along a smooth desired motion with the pose held off it by
    ``offset``; yields ``(state, desired, command)``."""
    p0 = start_pose(robot)
    n = len(robot.actuated)
    for k in range(cycles):
        t = k * 1e-3
        pd = ro.Pose(p0.x + 0.02 * np.sin(3 * t), p0.y - 0.01 * (1 - np.cos(3 * t)),
                     p0.phi + 0.05 * np.sin(2 * t))  # fmt: skip
        ps = ro.Pose(pd.x + offset[0], pd.y + offset[1], pd.phi + offset[2])
        qdot = np.full(n, twist_rate)
        state = ControlState(t, np.zeros(n), qdot, ps, None, {})
        desired = Desired(t, pd, np.zeros(n), np.full(n, 0.05))
        yield state, desired, ctrl.compute(state, desired)


def _configured(robot, **kw):
    ctrl = MPCController(**kw)
    ctrl.configure(robot, 1e-3, DCMotor.regular())
    p0 = start_pose(robot)
    n = len(robot.actuated)
    ctrl.reset(ControlState(0.0, np.zeros(n), np.zeros(n), p0, None, {}))
    return ctrl


def _offline_first_input(ctrl, values):
    """The same QP from the stage data, condensed by hand here, solved by Clarabel."""
    qp = ctrl.qp
    m, K, Nc, n_st = ctrl.m, ctrl.K, ctrl.constrained_stages, ctrl.horizon
    G = values["G"].reshape(Nc, m, K).transpose(0, 2, 1)
    g = values["g"].reshape(Nc, K)
    nx = 2 * m
    # z_k = Ad^k z0 + sum_j Ad^(k-1-j) Bd nu_j, cost sum z'Qz + nu'Rnu + z_N' P z_N
    Phi = [np.linalg.matrix_power(qp.Ad, k) for k in range(n_st + 1)]
    Gam = np.zeros(((n_st + 1) * nx, n_st * m))
    for k in range(1, n_st + 1):
        for j in range(k):
            Gam[k * nx : (k + 1) * nx, j * m : (j + 1) * m] = Phi[k - 1 - j] @ qp.Bd
    Qb = np.zeros(((n_st + 1) * nx,) * 2)
    for k in range(n_st):
        Qb[k * nx : (k + 1) * nx, k * nx : (k + 1) * nx] = qp.Q
    Qb[n_st * nx :, n_st * nx :] = qp.P
    z0 = values["z0"]
    Phiz = np.concatenate([P @ z0 for P in Phi])
    H = 2 * (Gam.T @ Qb @ Gam + np.kron(np.eye(n_st), qp.R))
    f = 2 * Gam.T @ Qb @ Phiz
    Gin = np.zeros((Nc * K, n_st * m))
    for k in range(Nc):
        Gin[k * K : (k + 1) * K, k * m : (k + 1) * m] = G[k]
    nu = qpsolvers.solve_qp(0.5 * (H + H.T), f, Gin, g.reshape(-1), solver="clarabel",
                            tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)  # fmt: skip
    assert nu is not None
    return nu.reshape(n_st, m), G, g


def test_first_input_equals_clarabel_and_the_limits_hold(robot):
    """Small limits and a pose 4 mm off: the zonotope binds; the first input is Clarabel's
    to 1e-6, every stage's wrench is within its facets, and the drives' commands within
    their limits."""
    limits = 1.6  # bounds of the distributed torques 0.8 * 1.6 - 1.0 (Coulomb) = 0.28 N m
    ctrl = _configured(robot, limits=limits, budget_us=1e9)  # no deadline in a unit test
    eta = ctrl.dynamics.efficiency
    bound_lo, bound_hi = ctrl.ctc.bounds
    active_seen = 0
    for k, (_, _, cmd) in enumerate(_cycles(ctrl, robot, 40, offset=(4e-3, -3e-3, 0.02))):
        if k < 3:
            continue  # the desired motion's history fills first
        values = ctrl.stage_values
        nu0 = ctrl.last_input
        assert nu0 is not None, ctrl.events
        ref, G, g = _offline_first_input(ctrl, values)
        np.testing.assert_allclose(nu0, ref[0], atol=1e-6, rtol=0)
        lhs = np.einsum("nkm,nm->nk", G, ref[: ctrl.constrained_stages])
        active_seen += int(np.any(lhs > g - 1e-7))
        # stage 0's wrench in the zonotope: the distributed torques within their bounds
        x = dict(zip(ctrl.log_fields, cmd.extras, strict=True))
        tau_dist = np.array([x[f"tau_dist_{j}"] for j in robot.actuated])
        assert np.all(tau_dist >= bound_lo - 1e-9) and np.all(tau_dist <= bound_hi + 1e-9)
        assert np.all(np.abs(cmd.torques) <= limits + 1e-9)
        assert x["dist_ratio"] <= 1.0 + 1e-9
        # and that wrench is the one the distribution was given (A tau = w)
        A = values["A"].reshape(ctrl.m, ctrl.n, order="F")
        w = np.array([x["wrench_fx"], x["wrench_fy"], x["wrench_mz"]])
        np.testing.assert_allclose(A @ tau_dist, w, atol=1e-9 * (1 + np.abs(w).max()))
        # the command: drive friction and efficiency added, clipped into the limits (the
        # viscous share, beyond the Coulomb margin of the bounds, is the clip's)
        want = np.clip((tau_dist + values["tau_f"]) / eta, -limits, limits)
        np.testing.assert_allclose(cmd.torques, want, atol=1e-9)
    assert active_seen > 0  # the constraints were active in some cycles
    assert sum(ctrl.fallback_counts.values()) == 0


class _InfeasibleAt(MPCController):
    """Stage 3's rows made contradictory from the 5th cycle on (both signs of each normal
    bounded below zero): no wrench satisfies them."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.calls = 0

    def stage_data(self, out: dict) -> None:
        self.calls += 1
        if self.calls >= 5:
            K = self.K
            out["g"][3 * K : 4 * K] = -1.0


def _ctc_twin(robot, bandwidth):
    ctc = CTCController(CTCGains(bandwidth))
    ctc.configure(robot, 1e-3, DCMotor.regular())
    ctc.reset(ControlState(0.0, np.zeros(3), np.zeros(3), start_pose(robot), None, {}))
    return ctc


def test_infeasible_stage_is_named_counted_and_falls_back_to_ctc(robot):
    ctrl = _InfeasibleAt(budget_us=1e9)
    ctrl.configure(robot, 1e-3, DCMotor.regular())
    ctrl.reset(ControlState(0.0, np.zeros(3), np.zeros(3), start_pose(robot), None, {}))
    ctc = _ctc_twin(robot, ctrl.bandwidth_hz)
    fell = 0
    for k, (state, desired, cmd) in enumerate(_cycles(ctrl, robot, 12, offset=(1e-3, 0, 0))):
        ref = ctc.compute(state, desired)  # the computed-torque law on the same cycle
        x = dict(zip(ctrl.log_fields, cmd.extras, strict=True))
        if k >= 4:
            assert x["mpc_fallback"] == FALLBACKS.index("infeasible_stage") + 1
            assert x["mpc_stage"] == 3
            np.testing.assert_allclose(cmd.torques, ref.torques, atol=1e-9)
            np.testing.assert_allclose(cmd.volts, ref.volts, atol=1e-9)
            fell += 1
        else:
            assert x["mpc_fallback"] == 0
    assert ctrl.fallback_counts == {"deadline": 0, "not_converged": 0, "infeasible_stage": fell}
    assert "stage 3" in ctrl.events[0] and "infeasible_stage" in ctrl.events[0]


def test_missed_deadline_falls_back_and_counts(robot):
    ctrl = _configured(robot, budget_us=1e-3)  # no solve is that fast
    ctc = _ctc_twin(robot, ctrl.bandwidth_hz)
    for state, desired, cmd in _cycles(ctrl, robot, 6, offset=(1e-3, 0, 0)):
        ref = ctc.compute(state, desired)
        np.testing.assert_allclose(cmd.torques, ref.torques, atol=1e-9)
    assert ctrl.fallback_counts["deadline"] == 6
    assert "budget" in ctrl.events[0]


@pytest.mark.parametrize(
    ("kw", "text"),
    [
        ({"horizon": 0}, "horizon.*0"),
        ({"horizon": -2}, "horizon.*-2"),
        ({"bandwidth_hz": 0.0}, "bandwidth_hz.*0.0"),
        ({"bandwidth_hz": -5}, "bandwidth_hz.*-5"),
        ({"step": 0}, "step.*0"),
        ({"budget_us": -1}, "budget_us.*-1"),
        ({"constrained_stages": 11}, "constrained_stages.*11"),
        ({"solver": "hpipm-x"}, "'hpipm-x'"),
        ({"feedforward": "none"}, "'none'"),
        ({"friction_rate": "model"}, "friction_rate.*'model'"),
    ],
)
def test_bad_settings_name_the_value(kw, text):
    with pytest.raises(InvalidSettingError, match=text):
        MPCController(**kw)


def test_registered_and_runs_a_short_hold(robot):
    assert isinstance(make_controller("mpc"), MPCController)
    run = simulate(robot, controller="mpc", trajectory="hold", duration=0.05)
    s = run.summary
    assert s["stop_reason"] == "completed"
    assert set(s["mpc_fallback_cycles"]) == set(FALLBACKS)
    assert s["mpc_formulation"]["horizon"] == 10


def test_fused_cycle_gives_the_step_by_step_commands(robot):
    """The stage data fused into the cycle function, the QP in its Python part: the same
    commands as the step-by-step cycle over a short motion (no deadline: wall-clock free)."""
    from rppm_opt.planning.trajectory import WaypointTrajectory

    p0 = start_pose(robot)
    traj = WaypointTrajectory([p0, ro.Pose(p0.x + 0.004, p0.y - 0.003, p0.phi + 0.01)], [0.0, 0.15])
    runs = [
        simulate(robot, MPCController(budget_us=1e9), traj, duration=0.15, fused=fused,
                 overrun_burst=None)
        for fused in (False, True)
    ]  # fmt: skip
    assert [r.summary["cycle"] for r in runs] == ["python", "fused-casadi"]
    tau = [r.log_table.block("tau") for r in runs]
    np.testing.assert_allclose(tau[1], tau[0], atol=1e-9, rtol=0)
    assert np.max(np.abs(tau[0])) > 0.1  # the motion needs torque
