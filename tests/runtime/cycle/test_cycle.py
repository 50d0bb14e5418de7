"""The fused cycle against the step-by-step Python cycle, the LP, and its generated C."""

from __future__ import annotations

import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import linprog

import rppm_opt as ro
from rppm_opt.models.drives import MotorLaw
from rppm_opt.planning.trajectory import WaypointTrajectory, start_pose
from rppm_opt.problems.distribution_solver import DistributionSolver
from rppm_opt.problems.minmax import warm_facet_check
from rppm_opt.runtime import simulate
from rppm_opt.runtime.control.base import Command, Controller, CycleLayout, SymbolicLaw
from rppm_opt.runtime.control.hybrid import FaultPolicy, HybridController
from rppm_opt.runtime.control.pid import PIDController
from rppm_opt.runtime.control.wrench_profile import WrenchProfile
from rppm_opt.runtime.cycle import codegen, supports_fused
from rppm_opt.runtime.loop import ControlLoop
from rppm_opt.runtime.machines.sim.machine import SimulatedMachine

LOAD = np.array([20.0, 0.0, 0.5])
#: pinv beyond the limits (scaled into them), the fault held off for the comparison
BEYOND = {
    "wrench": WrenchProfile.hold(4 * LOAD),
    "method": "pinv",
    "policy": FaultPolicy(grace_cycles=10**6),
}
TIMINGS = ("cycle_us", "compute_us", "read_us", "write_us", "dist_solve_us", "hybrid_us")


def _move(robot, dx=-0.03, dy=-0.02, dphi=0.08, t=0.8):
    """Out and back from the start pose, moving from the first cycle."""
    p0 = start_pose(robot)
    p1 = (p0.x + dx, p0.y + dy, p0.phi + (dphi if robot.mechanism != "5bar" else 0.0))
    return WaypointTrajectory([p0, p1, p0], [0.0, t, 2 * t])


def _pair(robot, make, trajectory, duration, **kw):
    """The same run (machine, seed) with the Python cycle and with the fused cycle."""
    logs, sums = [], []
    for fused in (False, True):
        run = simulate(
            robot, make(), trajectory, duration=duration, overrun_burst=None, fused=fused, **kw
        )
        assert run.summary["stop_reason"] == "completed", run.summary["stop_detail"]
        logs.append(run.log)
        sums.append(run.summary)
    assert sums[0]["cycle"] == "python" and sums[1]["cycle"] == "fused-casadi"
    return logs, sums


def _assert_same(a, b, volts_tol=1e-9):
    volts = [c for c in a.columns if c.startswith("v_")]
    assert np.max(np.abs(a[volts].to_numpy() - b[volts].to_numpy())) <= volts_tol
    cols = [c for c in a.columns if c not in TIMINGS and "true" not in c]
    np.testing.assert_allclose(b[cols].to_numpy(), a[cols].to_numpy(), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("preset", ["6bar", "5bar"])
def test_fused_pid_gives_the_python_cycles_commands(preset):
    """PID: every logged value and every voltage of the fused cycle equals the Python cycle's."""
    robot = ro.RPPM.preset(preset)
    (a, b), _ = _pair(robot, PIDController, _move(robot, t=0.5), 1.0)
    assert np.ptp(a["x"]) > 0.02  # the run moves
    _assert_same(a, b)


def test_fused_hybrid_with_a_load_gives_the_python_cycles_commands():
    """Hybrid min-max under load (8-bar, all six): the fused facet check answers nearly
    every cycle, and the commands equal the Python cycle's (the solver's warm path)."""
    robot = ro.RPPM.thesis()

    def make():
        return HybridController(wrench=WrenchProfile.hold(LOAD), force_space="internal")

    (a, b), (sa, sb) = _pair(robot, make, _move(robot, t=0.4), 0.8, external_wrench=LOAD)
    assert sb["dist_warm_hits"] >= 0.95 * sb["cycles"]
    assert sa["dist_warm_hits"] == sb["dist_warm_hits"]
    _assert_same(a, b)


@pytest.mark.parametrize(
    ("preset", "kw"),
    [
        ("6bar-1dor", {}),  # the thesis hybrid: zero desired wrench, joint-space integral
        ("5bar-2dor", {"wrench": WrenchProfile.hold(np.array([5.0, -3.0]))}),
        ("8bar-3dor", {"wrench": WrenchProfile.hold(LOAD), "method": "qp"}),
        ("8bar-3dor", {"wrench": WrenchProfile.hold(LOAD), "method": "pinv"}),
        ("8bar-3dor", BEYOND),  # beyond the limits: scaled into them
        ("8bar-3dor", {"wrench": WrenchProfile.hold(LOAD), "internal": np.full(6, 0.3)}),
    ],
)
def test_fused_hybrid_variants_give_the_python_cycles_commands(preset, kw):
    """The hybrid variants (2-row facets, the QP through the solver, the pseudo-inverse in
    the cycle function and, beyond the limits, scaled by its solver; internal torques)."""
    robot = ro.RPPM.preset(preset)
    (a, b), _ = _pair(robot, lambda: HybridController(**kw), _move(robot, t=0.25), 0.5)
    _assert_same(a, b)


def test_fused_tracking_falls_back_like_the_python_tracker():
    """With the tracker allowed no step (max_iter = 1) every cycle takes the exact
    fallback (fk_nearest); the fused cycle then matches the Python cycle too."""
    robot = ro.RPPM.preset("6bar")
    logs, fallbacks = [], []
    for fused in (False, True):
        machine = SimulatedMachine(robot, start_pose(robot), seed=0)
        loop = ControlLoop(
            robot, machine, PIDController(), _move(robot), duration=0.3,
            overrun_burst=None, start_guess=start_pose(robot), fused=fused,
        )  # fmt: skip
        loop.fds.max_iter = 1
        run = loop.run()
        assert run.summary["stop_reason"] == "completed"
        logs.append(run.log)
        fallbacks.append(loop.fds.fallbacks)
    assert fallbacks[0] == fallbacks[1] == 301
    _assert_same(*logs)


def _loop_run(robot, ctrl, traj, duration, fused):
    machine = SimulatedMachine(robot, start_pose(robot), seed=0)
    loop = ControlLoop(
        robot, machine, ctrl, traj, duration=duration, overrun_burst=None,
        start_guess=start_pose(robot), fused=fused,
    )  # fmt: skip
    run = loop.run()
    assert run.summary["stop_reason"] == "completed", run.summary["stop_detail"]
    return run


def test_fused_feedforward_adds_tau_ff_before_the_motor_law():
    """Model feed-forward: a trajectory's tau_ff reaches both cycles the same way; on the
    first cycle (same readings with and without it) the torque differs by exactly tau_ff."""
    robot = ro.RPPM.preset("6bar")
    ff = np.array([0.05, -0.02, 0.03])

    class WithFF(WaypointTrajectory):
        def feedforward(self, t):
            return ff * np.cos(5 * t), None

    p0 = start_pose(robot)
    waypoints = ([p0, (p0.x - 0.02, p0.y, p0.phi)], [0.0, 0.5])
    a, b = (
        _loop_run(robot, PIDController(feedforward="model"), WithFF(*waypoints), 0.5, f).log
        for f in (False, True)
    )
    _assert_same(a, b)
    plain = _loop_run(robot, PIDController(), WaypointTrajectory(*waypoints), 0.5, True).log
    tau = [c for c in a.columns if c.startswith("tau_")]
    np.testing.assert_allclose(b[tau].iloc[0] - plain[tau].iloc[0], ff, atol=1e-12)


@pytest.mark.parametrize("controller", ["pid", "hybrid"])
def test_fused_model_feedforward_gives_the_python_cycles_commands(controller):
    """The model's feed-forward (tau_ff and, for the hybrid, the inertial wrench) at 2x
    speed: the fused cycle gives the Python cycle's commands."""
    robot = ro.RPPM.preset("6bar" if controller == "pid" else "6bar-1dor")
    make = PIDController if controller == "pid" else HybridController
    (a, b), _ = _pair(robot, lambda: make(feedforward="model"), _move(robot, t=0.5), 1.0, speed=2.0)
    _assert_same(a, b)


def test_subclass_with_its_own_compute_runs_in_python():
    """A controller overriding compute() is not fused (its override must run)."""

    class Custom(PIDController):
        def compute(self, state, desired):
            return super().compute(state, desired)

    assert supports_fused(PIDController()) and supports_fused(HybridController())
    assert not supports_fused(Custom())
    run = simulate(ro.RPPM.preset("6bar"), Custom(), "hold", duration=0.05)
    assert run.summary["cycle"] == "python"
    with pytest.raises(ValueError, match="own compute"):
        robot = ro.RPPM.preset("6bar")
        ControlLoop(robot, SimulatedMachine(robot, start_pose(robot)), Custom(), _move(robot),
                    fused=True)  # fmt: skip


@pytest.mark.integration
def test_warm_facet_answer_is_the_lp_optimum():
    """When the fused facet check accepts, its torques reach the wrench and their largest
    ratio to the limits is the LP optimum (HiGHS), including locked and one-sided joints."""
    rng = np.random.default_rng(3)
    robot = ro.RPPM.thesis()
    lo = np.array([-4.2, -3.0, -4.2, 0.0, -2.0, 0.0])
    hi = np.array([4.2, 3.0, 0.0, 4.2, 2.0, 0.0])  # s3 one-sided, e3 locked, e1 one-sided
    A_s, w_s = ca.SX.sym("A", 3, 6), ca.SX.sym("w", 3)
    e_i, e_j = ca.SX.sym("e_i", 6), ca.SX.sym("e_j", 6)
    check = warm_facet_check(A_s, w_s, e_i, e_j, lo, hi)
    f = ca.Function("facet", [A_s, w_s, e_i, e_j], list(check))
    solver = DistributionSolver(6, (lo, hi))
    accepted = 0
    for _ in range(60):
        pose = ro.Pose(0.25 + rng.uniform(-0.03, 0.03), 0.18 + rng.uniform(-0.03, 0.03), -0.26)
        A = robot.wrench_matrix(pose)
        w = rng.normal(size=3) * np.array([8.0, 8.0, 0.4])
        solver.reset()
        solver.solve(A, w)  # the cold solve leaves the spanning joints
        span = solver.warm_span
        if not span:
            continue
        onehot = np.eye(6)
        tau, s, ok = (np.asarray(v).ravel() for v in f(A, w, onehot[span[0]], onehot[span[1]]))
        if not ok[0]:
            continue
        accepted += 1
        # LP: min t  s.t.  A tau = w,  t lo <= tau <= t hi
        c = np.r_[np.zeros(6), 1.0]
        G = np.block([[np.eye(6), -hi[:, None]], [-np.eye(6), lo[:, None]]])
        res = linprog(c, A_ub=G, b_ub=np.zeros(12), A_eq=np.c_[A, np.zeros(3)], b_eq=w,
                      bounds=[(None, None)] * 6 + [(0, None)], method="highs")  # fmt: skip
        assert res.status == 0
        assert s[0] == pytest.approx(res.fun, rel=1e-8)
        np.testing.assert_allclose(A @ tau, w, atol=1e-9)
        assert np.all(tau <= s[0] * hi + 1e-9) and np.all(tau >= s[0] * lo - 1e-9)
        assert tau[5] == 0.0
    assert accepted >= 20


def test_log_fields_partition_the_columns_and_times_add_up():
    """Every column belongs to exactly one named field; read + write + compute = cycle."""
    run = simulate(ro.RPPM.preset("6bar"), "pid", "hold", duration=0.05)
    log = run.log_table
    owner = np.zeros(len(log.columns), dtype=int)
    for sl in log.fields.values():
        owner[sl] += 1
    assert np.all(owner == 1)
    assert log.columns[log.fields["pose"]] == ("x", "y", "phi")
    df = run.log
    total = df["read_us"] + df["write_us"] + df["compute_us"]
    np.testing.assert_allclose(total, df["cycle_us"], rtol=1e-9)
    assert (df["read_us"] > 0).all() and (df["write_us"] > 0).all()
    assert set(run.summary["machine_read_us"]) == {"p50", "p99", "p99.9", "max"}


def _compiler_or_skip():
    if codegen.compiler() is None:
        pytest.skip("no C compiler")


@pytest.mark.parametrize("controller", ["pid", "hybrid"])
def test_generated_c_gives_identical_commands(tmp_path, monkeypatch, controller):
    """The cycle as compiled C (cached on disk) gives the in-process cycle's commands and
    logged values (the hybrid: min-max under a load; its first cycle is the solver's)."""
    _compiler_or_skip()
    monkeypatch.setenv("RPPM_OPT_CACHE", str(tmp_path))
    if controller == "pid":
        robot, make, kw = ro.RPPM.preset("6bar"), PIDController, {}
    else:
        robot, kw = ro.RPPM.thesis(), {"external_wrench": LOAD}

        def make():
            return HybridController(wrench=WrenchProfile.hold(LOAD), force_space="internal")

    traj = _move(robot, t=0.2)
    runs = [
        simulate(robot, make(), traj, duration=0.4, overrun_burst=None, cycle_backend=b, **kw)
        for b in ("casadi", "c")
    ]
    assert [r.summary["cycle"] for r in runs] == ["fused-casadi", "fused-c"]
    assert len(list(tmp_path.glob("*/*.so"))) == 1  # the library is cached
    a, b = (r.log for r in runs)
    volts = [c for c in a.columns if c.startswith("v_")]
    np.testing.assert_allclose(b[volts], a[volts], rtol=0, atol=1e-12)
    cols = [c for c in a.columns if c not in TIMINGS]
    np.testing.assert_allclose(b[cols].to_numpy(), a[cols].to_numpy(), rtol=1e-12, atol=1e-12)


def _spied_cycle(robot, ctrl, duration=0.01):
    """The loop of a short simulated run of ``ctrl`` along a move, after the run (its cycle
    function built by the loop's own preparation)."""
    captured = {}

    class Spy(ControlLoop):
        def _prepare(self):
            super()._prepare()
            captured["loop"] = self

    machine = SimulatedMachine(robot, start_pose(robot), seed=0)
    Spy(robot, machine, ctrl, _move(robot), duration=duration, overrun_burst=None).run()
    return captured["loop"]


def test_c_harness_runs_the_cycle_without_python(tmp_path):
    """The stand-alone C harness prints the outputs of the in-process evaluation."""
    _compiler_or_skip()
    if shutil.which("make") is None:
        pytest.skip("no make")
    robot = ro.RPPM.preset("6bar")
    cyc = _spied_cycle(robot, PIDController(), duration=0.2).cycle
    inputs = {k: v.copy() for k, v in cyc.f.inputs.items()}
    cyc.f()
    expected = {k: v.copy() for k, v in cyc.f.outputs.items()}
    codegen.write_harness(cyc.symbolic.cycle, inputs, tmp_path)
    subprocess.run(["make", "-s", "cycle_harness"], cwd=tmp_path, check=True, timeout=300)
    out = subprocess.run(
        ["./cycle_harness", "2000"], cwd=tmp_path, check=True, capture_output=True, text=True
    ).stdout.splitlines()
    got = {ln.split()[0]: np.array(ln.split()[1:], dtype=float) for ln in out[1:-1]}
    assert set(got) == set(expected)
    for k, v in expected.items():
        np.testing.assert_allclose(got[k], v, rtol=0, atol=1e-12)
    assert out[-1].startswith("timing_us cycles 2000 p50")


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pid", "hybrid"])
def test_fused_cycle_gives_the_same_commands_over_a_whole_thesis_run(controller):
    """The thesis experiments (59 s, seed 0): fused and Python cycles agree within 1e-9 V."""
    robot = ro.RPPM.preset("6bar" if controller == "pid" else "6bar-1dor")
    make = PIDController if controller == "pid" else HybridController
    (a, b), _ = _pair(robot, make, "thesis", 59.0)
    _assert_same(a, b)


def test_fused_tracking_beyond_the_functions_steps_continues_like_the_python_tracker():
    """A step tolerance that takes the tracker a third Gauss-Newton step, one more than the
    cycle function holds: those cycles continue in the second function, no cycle takes the
    exact fallback, and the commands equal the Python tracker's."""
    robot = ro.RPPM.preset("6bar")
    logs, loops = [], []
    for fused in (False, True):
        machine = SimulatedMachine(robot, start_pose(robot), seed=0)
        loop = ControlLoop(
            robot, machine, PIDController(), _move(robot, t=0.3), duration=0.3,
            overrun_burst=None, start_guess=start_pose(robot), fused=fused,
        )  # fmt: skip
        loop.fds.step_tol = 1e-13
        run = loop.run()
        assert run.summary["stop_reason"] == "completed"
        logs.append(run.log)
        loops.append(loop)
    assert loops[0].fds.fallbacks == loops[1].fds.fallbacks == 0
    assert loops[1].cycle.continued > 100
    _assert_same(*logs)


def test_simulated_runs_look_every_desired_value_up():
    """The simulator's latch times, given before the run, are the times its readings carry,
    so every cycle of a simulated run finds its desired values in the table."""
    robot = ro.RPPM.preset("6bar")
    machine = SimulatedMachine(robot, start_pose(robot), seed=0)
    predicted = machine.latch_times(1e-3, 400)
    seen = []
    for _ in range(400):
        seen.append(machine.read().t)
        machine.advance(1e-3)
    assert predicted.tolist() == seen
    cyc = _spied_cycle(robot, PIDController(), duration=0.5).cycle
    assert cyc.untabled == 0 and cyc.flagged == 0


def test_reading_flags_are_set_whenever_the_safety_monitor_trips():
    """Readings around every bound of SafetyMonitor.check_reading (rate, saturation, NaN,
    infinity): wherever the monitor trips, the cycle function's flag is set (so the trip is
    never missed), and at the rate bound the flag is set at most a hair early."""
    from rppm_opt.errors import SafetyTripError
    from rppm_opt.runtime.machines.base import Reading, SafetyInputs

    robot = ro.RPPM.preset("6bar")
    loop = _spied_cycle(robot, PIDController())
    cyc, safety = loop.cycle, loop.safety
    i, o = cyc.f.inputs, cyc.f.outputs
    rng = np.random.default_rng(5)
    limit = safety.load_cells.conditioner_limit_v - 1e-3
    n, nc = i["q"].size, i["cell_volts"].size
    trips = flags = early = 0
    for _ in range(3000):
        q_prev = rng.uniform(-np.pi, np.pi, n)
        step = safety.max_step * (1.0 + rng.choice([-1, 1]) * 10.0 ** rng.uniform(-16, -5))
        q = q_prev.copy()
        k = rng.integers(n)
        q[k] = q_prev[k] + rng.choice([-1, 1]) * step + rng.choice([0, 2 * np.pi, -2 * np.pi])
        volts = rng.uniform(-1, 1, nc)
        kind = rng.integers(4)
        if kind == 1:
            volts[rng.integers(nc)] = rng.choice([-1, 1]) * np.nextafter(limit, rng.choice([0, 9]))
        elif kind == 2:
            q[rng.integers(n)] = np.nan
        elif kind == 3:
            volts[rng.integers(nc)] = rng.choice([np.inf, -np.inf, np.nan])
        cyc._state.q_prev[:] = q_prev
        i["q"][:] = q
        i["cell_volts"][:] = volts
        cyc.f()
        flag = o["reading_alarm"][0] != 0.0
        safety._q_last = q_prev.copy()
        reading = Reading(0.0, q, volts, np.zeros((nc // 2, 2)), np.zeros(n, bool), SafetyInputs())
        try:
            safety.check_reading(reading)
            tripped = False
        except SafetyTripError:
            tripped = True
        trips += tripped
        flags += flag
        assert flag or not tripped
        if flag and not tripped:
            early += 1
            moved = np.abs(np.remainder(q - q_prev + np.pi, 2 * np.pi) - np.pi).max()
            assert moved >= safety.max_step * (1 - 2e-6)  # only at the rate bound
    assert trips > 1000 and flags - early == trips


class _JointPD(Controller):
    """A joint-space PD with a stiffness of its own, written outside the package: its law
    once step by step and once in the cycle's symbols, through the public interface only."""

    name = "joint_pd"
    feedforward = "desired"

    def __init__(self, kp: float = 60.0, kv: float = 8.0) -> None:
        self.kp, self.kv = kp, kv

    def configure(self, robot, period, motor) -> None:
        self.law = MotorLaw.of(motor)
        self.peak = np.zeros(len(robot.actuated))

    def reset(self, state) -> None:
        self.peak[:] = 0.0

    def compute(self, state, desired) -> Command:
        tau = self.kp * (desired.q - state.q) + self.kv * (desired.qdot - state.qdot)
        np.maximum(self.peak, np.abs(tau), out=self.peak)
        return Command(tau, self.law.voltage(desired.qdot, tau))

    def cycle_layout(self, robot) -> CycleLayout:
        return CycleLayout(state=(("peak", len(robot.actuated)),))

    def symbolic_law(self, c) -> SymbolicLaw:
        tau = self.kp * c.e + self.kv * (c.qdotd - c.qdot)
        volts = self.law.volts_per_rad_s * c.qdotd + self.law.volts_per_nm * tau
        peak = ca.fmax(c.state["peak"], ca.fabs(tau))
        return SymbolicLaw(outputs={"tau": tau, "volts": volts}, state={"peak": peak})

    def fused_key(self) -> tuple:
        return (self.name, self.kp, self.kv, repr(self.law))

    def fused_start(self, io) -> None:
        io.state.peak[:] = self.peak

    def fused_end(self, io) -> None:
        self.peak[:] = io.state.peak


def test_a_controller_of_ones_own_fuses_through_the_public_interface():
    """A controller defined outside the package runs in the fused cycle (its cycle function
    named for it) and gives its step-by-step commands; its carried state comes back."""
    robot = ro.RPPM.preset("6bar")
    made = []

    def make():
        made.append(_JointPD())
        return made[-1]

    (a, b), (_, sb) = _pair(robot, make, _move(robot, t=0.5), 0.6)
    assert supports_fused(made[1]) and sb["cycle"] == "fused-casadi"
    _assert_same(a, b)
    tau = b[[f"tau_{j}" for j in robot.actuated]].to_numpy()
    np.testing.assert_allclose(made[1].peak, np.abs(tau).max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(made[1].peak, made[0].peak, rtol=1e-9, atol=1e-12)
