"""The loop over CANopen on python-can's virtual bus, against the simulated nodes.

A listener on the bus decodes the traffic with canopen's own classes (BaseNode402 for the
drives, PDO maps, NMT heartbeats) independently of the host's transport.
"""

import itertools
import json
import threading

import can
import canopen
import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

import rppm_opt as ro
from rppm_opt.errors import HardwareError
from rppm_opt.runtime import (
    DCMotor,
    Faults,
    Hold,
    LoadCellCalibration,
    SensorParams,
    WaypointTrajectory,
    run_on_bus,
    simulate,
    start_pose,
)
from rppm_opt.runtime.machines.canopen import (
    LAB_CONFIG,
    BusConfig,
    BusFaults,
    make_bus_machine,
)
from rppm_opt.runtime.machines.canopen.transport import DRIVE_EDS
from rppm_opt.runtime.machines.sim.plant import PlantParams

# end to end over python-can's virtual bus, decoded by canopen's own classes
pytestmark = pytest.mark.integration

_channel = itertools.count()
# The bus samples the cells at every SYNC, activation included, so its noise draws are not
# the direct run's: a peak wrist force may differ by two channels' noise bound (5 sigma plus
# one A/D count each, combined as the magnitude of the wrist's two cells).
_CHANNEL_NOISE_N = 5 * SensorParams().cell_noise_n + LoadCellCalibration().newtons_per_count
WRIST_FORCE_TOL_N = float(np.hypot(_CHANNEL_NOISE_N, _CHANNEL_NOISE_N))
FIGURES = (
    "max_joint_error_rad",
    "max_x_error_m",
    "max_y_error_m",
    "max_orientation_error_rad",
    "max_wrist_force_n",
    "max_voltage_v",
)


class Trace:
    """Every frame of a run, decoded by canopen: drive states, controlwords, SYNCs, beats."""

    def __init__(self, config: BusConfig) -> None:
        self.config = config
        self.bus = can.Bus(interface="virtual", channel=config.bus.channel)
        self.net = canopen.Network()
        self.sync = 0
        self.events: list[tuple] = []
        self.drives: dict[int, BaseNode402] = {}
        for a in config.axes:
            node = BaseNode402(a.node_id, str(DRIVE_EDS))
            self.net.add_node(node)
            tp, rp = node.tpdo[1], node.rpdo[1]
            tp.clear()
            for index in (0x6041, 0x6064, 0x6077, 0x606C):  # the documented FD mapping
                tp.add_variable(index)
            rp.clear()
            rp.add_variable(0x6040)
            rp.add_variable(0x6071)
            for pdo, cob in ((tp, 0x180), (rp, 0x200)):
                pdo.cob_id, pdo.enabled, pdo.trans_type = cob + a.node_id, True, 1
            node.setup_pdos(upload=False)
            rp.subscribe()
            tp.add_callback(lambda p, n=node: self._status(n, p))
            rp.add_callback(lambda p, n=node: self._command(n, p))
            node.nmt.add_heartbeat_callback(lambda s, i=a.node_id: self._log("hb", i, s))
            self.drives[a.node_id] = node
        for nid in (config.cells.node_id, config.io.node_id):
            nmt = canopen.nmt.NmtMaster(nid)
            nmt.network = self.net
            self.net.subscribe(0x700 + nid, nmt.on_heartbeat)
            nmt.add_heartbeat_callback(lambda s, i=nid: self._log("hb", i, s))
        self.net.subscribe(0x080, lambda *a: self._sync())

    def _log(self, kind, node_id, *values):
        self.events.append((self.sync, kind, node_id, *values))

    def _sync(self):
        self.sync += 1
        self._log("sync", 0)

    def _status(self, node, pdo):
        self._log("state", node.id, node.state, pdo[0x6077].raw, pdo[0x606C].raw)

    def _command(self, node, pdo):
        self._log("cw", node.id, pdo[0x6040].raw, pdo[0x6071].raw)

    def collect(self):
        """Decode every frame received so far (in bus order), then leave the bus."""
        while (msg := self.bus.recv(0.0)) is not None:
            if not msg.is_error_frame:
                self.net.notify(msg.arbitration_id, msg.data, msg.timestamp)
        self.bus.shutdown()
        return self

    def of(self, kind, node_id=None):
        return [e for e in self.events if e[1] == kind and (node_id is None or e[2] == node_id)]


def _config(robot, **bus) -> BusConfig:
    return BusConfig.virtual(robot, channel=f"test-bus-{next(_channel)}", **bus)


def _traced_run(robot, **kw):
    config = _config(robot, **kw.pop("bus", {}))
    trace = Trace(config)
    run = run_on_bus(robot, config=config, **kw)
    return run, trace.collect()


def _out_and_back(robot):
    s = start_pose(robot)
    far = ro.Pose(s.x - 0.02, s.y - 0.015, s.phi + 0.05)
    return WaypointTrajectory([s, far, s], [0.1, 0.45, 0.8])


@pytest.fixture(scope="module")
def pid_move():
    """The thesis 6-bar moving out and back (0.8 s) over the bus, traced, and directly.

    Both on the uncalibrated plant (rigid gears, no read-write latency of the simulated
    boards), so that the one period the bus adds is the only difference between them.
    """
    robot = ro.RPPM.preset("6bar")
    threads = threading.active_count()
    machine = {"plant": PlantParams.ideal(), "sensors": SensorParams.uncalibrated()}
    traj = _out_and_back(robot)
    run, trace = _traced_run(robot, trajectory=traj, duration=0.8, seed=3, **machine)
    direct = simulate(robot, trajectory=_out_and_back(robot), duration=0.8, seed=3, **machine)
    return robot, run, trace, direct, threads


def test_run_completes_and_leaves_no_thread_behind(pid_move):
    """The bus run completes, every drive ends disabled and no notifier thread survives."""
    _, run, _, _, threads = pid_move
    assert run.summary["stop_reason"] == "completed"
    assert run.summary["stop_path_errors"] == []
    assert not run.summary["amplifiers_enabled_at_end"]
    assert threading.active_count() <= threads
    assert {d.state for d in run.machine.bench.drives} == {"SWITCH ON DISABLED"}


def test_state_machine_transitions_at_activation_and_stop(pid_move):
    """canopen's CiA 402 decoding sees SOD -> RTSO -> SO -> OE on 06/07/0F, then 06/00 back."""
    trace = pid_move[2]
    for nid in trace.drives:
        states = [e[3] for e in trace.of("state", nid)]
        changes = [s for k, s in enumerate(states) if k == 0 or s != states[k - 1]]
        assert changes == [
            "SWITCH ON DISABLED",
            "READY TO SWITCH ON",
            "SWITCHED ON",
            "OPERATION ENABLED",
            "READY TO SWITCH ON",
            "SWITCH ON DISABLED",
        ]
        words = [e[3] for e in trace.of("cw", nid)]
        distinct = [w for k, w in enumerate(words) if k == 0 or w != words[k - 1]]
        assert distinct == [0x00, 0x06, 0x07, 0x0F, 0x06, 0x00]


def test_every_cycle_carries_sync_tpdo_and_rpdo(pid_move):
    """One SYNC per cycle; between two SYNCs of the run each drive sends one TPDO and gets one
    RPDO; the log's time steps by the SYNC period."""
    _, run, trace, _, _ = pid_move
    cycles = run.summary["cycles"]
    t = run.log.t.to_numpy()
    assert np.allclose(np.diff(t), trace.config.bus.period)
    syncs = [e[0] for e in trace.of("sync")]
    assert syncs == list(range(1, trace.sync + 1))
    enabled_at = min(e[0] for e in trace.of("state") if e[3] == "OPERATION ENABLED")
    # SYNC e + 1: the loop's first read; e + 2 ... e + 1 + cycles: one read and one command
    # per cycle (the last followed by the shutdown); two SYNCs at the stop. The reads with no
    # command of the loop before them (SYNCs e + 1 and e + 2) carry the standing one
    # (enable operation, torque 0), so that no drive's RPDO deadline monitoring sees a gap.
    last = enabled_at + 1 + cycles
    for nid in trace.drives:
        per_sync = np.bincount([e[0] for e in trace.of("state", nid)], minlength=trace.sync + 1)
        assert set(per_sync[1:]) == {1}
        cw = np.bincount([e[0] for e in trace.of("cw", nid)], minlength=trace.sync + 1)
        standing = [e[3:] for e in trace.of("cw", nid) if e[0] in (enabled_at, enabled_at + 1)]
        assert standing == [(0x0F, 0), (0x0F, 0)]
        assert set(cw[enabled_at + 2 : last]) == {1}
        assert cw[last] == 2
    assert trace.sync == last + 2


def test_target_torque_is_the_motor_law_voltage_through_the_armature(pid_move):
    """Decoded target torque = K_T (V - N K_emf qdot) / R / rated, per mille, with V the
    logged voltage and qdot the velocity actual decoded from the same cycle's TPDO."""
    robot, run, trace, _, _ = pid_move
    motor = DCMotor.regular()
    cpr = 274_432
    log = run.log
    for nid, j in zip(trace.drives, robot.actuated, strict=True):
        states = trace.of("state", nid)
        cws = {}
        for e in trace.of("cw", nid):
            cws.setdefault(e[0], e[4])  # the cycle's command, not the shutdown after it
        first = min(e[0] for e in states if e[3] == "OPERATION ENABLED") + 2  # cycle 0
        v = log[f"v_{j}"].to_numpy()
        vel = {e[0]: e[5] for e in states}
        qdot = np.array([vel[first + i] for i in range(len(v))]) * 2 * np.pi / cpr
        tau_m = motor.k_t * (v - 134 * motor.k_emf * qdot) / motor.resistance
        expected = np.rint(1000 * tau_m / 0.115)
        sent = np.array([cws[first + i] for i in range(len(v))])
        assert np.array_equal(sent, expected), j
        assert np.abs(sent).max() > 20  # the move commands real torque (> 0.25 N m)


def test_drives_apply_the_target_one_sync_later(pid_move):
    """Torque actual in the TPDO after SYNC k+1 is the target sent after SYNC k (the bus's
    one-period latency)."""
    _, _, trace, _, _ = pid_move
    for nid in trace.drives:
        sent = {e[0]: e[4] for e in trace.of("cw", nid) if e[3] == 0x0F}
        actual = {e[0]: e[4] for e in trace.of("state", nid) if e[3] == "OPERATION ENABLED"}
        pairs = [(sent[k], actual[k + 1]) for k in sent if k + 1 in actual]
        assert len(pairs) > 700
        assert all(a == s for s, a in pairs)


def test_heartbeats_at_the_producer_time_in_operational_state(pid_move):
    """Every node beats once per heartbeat_ms of bus time, NMT state 5 (operational) in the run."""
    _, run, trace, _, _ = pid_move
    every = trace.config.bus.heartbeat_ms  # in SYNC periods of 1 ms
    ids = [*trace.drives, trace.config.cells.node_id, trace.config.io.node_id]
    for nid in ids:
        beats = [e for e in trace.of("hb", nid) if e[3] != 0]  # not the boot-up message
        gaps = np.diff([e[0] for e in beats])
        assert set(gaps) == {every}
        assert {e[3] for e in beats if e[0] > every} == {5}
    assert len(beats) >= run.summary["cycles"] // every


def _assert_same_figures(bus, direct, figures=FIGURES):
    """10 % on errors and voltage; the peak wrist force within the cells' noise bound."""
    for key in figures:
        tol = dict(abs=WRIST_FORCE_TOL_N) if key == "max_wrist_force_n" else dict(rel=0.10)
        assert bus.summary[key] == pytest.approx(direct.summary[key], **tol), key


def test_bus_figures_match_the_direct_machine(pid_move):
    """The move's figures over the bus equal the direct simulated machine's (the bus's one
    period of latency and 1 per mille torque steps; tolerances in docs/guide/canopen.md)."""
    _, run, _, direct, _ = pid_move
    _assert_same_figures(run, direct)


def test_on_the_calibrated_machine_the_bus_delay_replaces_the_boards_latch():
    """On the default (calibrated) machine the direct run has the lab boards' one-cycle latch
    latency and the bus run the bus's one period instead, so their figures agree as on the
    uncalibrated plant (stacking both delays made the bus run's voltage 1.35x and its peak
    wrist force 2.1x the direct run's on this move)."""
    robot = ro.RPPM.preset("6bar")
    config = _config(robot)
    bus = run_on_bus(robot, trajectory=_out_and_back(robot), duration=0.8, seed=3, config=config)
    direct = simulate(robot, trajectory=_out_and_back(robot), duration=0.8, seed=3)
    assert direct.machine.sensors.latency_cycles == 1  # the calibrated boards latch a cycle late
    _assert_same_figures(bus, direct)


def test_the_models_feedforward_reaches_the_drives_over_the_bus(tmp_path):
    """simulate()'s feed-forward runs over the bus too: the model's torques cut the move's
    joint error (0.0167 -> 0.0101 rad measured), and summary.json names the machine and bus."""
    robot = ro.RPPM.preset("6bar")
    runs = {
        ff: run_on_bus(robot, trajectory=_out_and_back(robot), duration=0.8, seed=3,
                       feedforward=ff, config=_config(robot), out_dir=tmp_path / str(ff))
        for ff in (None, "model")
    }  # fmt: skip
    errors = {ff: r.summary["max_joint_error_rad"] for ff, r in runs.items()}
    assert errors["model"] < 0.8 * errors[None]
    on_disk = json.loads((tmp_path / "model" / "summary.json").read_text())
    assert on_disk["machine"] == "canopen-virtual" and on_disk["feedforward_status"] == "ok"
    assert "against a 1000 us period" in on_disk["bus"]  # the bus budget of the run


# -- faults ----------------------------------------------------------------------------------


def _fault_run(tmp_path, *, faults=None, bus_faults=None, **bus):
    robot = ro.RPPM.preset("6bar")
    threads = threading.active_count()
    run, trace = _traced_run(
        robot,
        trajectory=Hold(None),
        duration=0.15,
        faults=faults,
        bus_faults=bus_faults,
        out_dir=tmp_path,
        bus=bus,
    )
    assert (tmp_path / "log.parquet").exists() and (tmp_path / "summary.json").exists()
    assert threading.active_count() <= threads
    assert not run.summary["amplifiers_enabled_at_end"]
    assert not run.machine.bench.sim.safety_io.amplifiers_enabled()  # enable output off
    for nid in trace.drives:  # every drive: quick stop then disable voltage, seen on the bus
        words = [e[3] for e in trace.of("cw", nid)]
        assert words[-2:] == [0x02, 0x00], (nid, words[-4:])
    assert {d.state for d in run.machine.bench.drives} <= {"SWITCH ON DISABLED", "FAULT"}
    return run, trace


def test_drive_fault_emcy_stops_by_name(tmp_path):
    """A drive's EMCY 0x2310 (over-current) is decoded and stops the run as drive_fault."""
    run, _ = _fault_run(tmp_path, bus_faults=BusFaults(drive_fault_at=0.05, drive_fault_node=2))
    assert run.stop_reason == "drive_fault"
    assert "drive 2 (s2)" in run.summary["stop_detail"]
    assert "0x2310" in run.summary["stop_detail"] and "Current" in run.summary["stop_detail"]
    assert run.log.t.dropna().iloc[-1] == pytest.approx(0.05, abs=2e-3)


def test_heartbeat_lost_within_three_periods(tmp_path):
    """A drive whose heartbeat stops (1 ms producer) is named within 3 heartbeat periods."""
    run, _ = _fault_run(
        tmp_path,
        bus_faults=BusFaults(heartbeat_stop_at=0.05, heartbeat_node=3),
        heartbeat_ms=1,
    )
    assert run.stop_reason == "heartbeat_lost"
    assert "drive 3 (e2)" in run.summary["stop_detail"]
    assert 0.05 < run.log.t.dropna().iloc[-1] <= 0.05 + 3e-3 + 1e-9


def test_estop_from_the_io_node(tmp_path):
    """The E-stop input of the digital I/O node stops the run as estop."""
    run, _ = _fault_run(tmp_path, faults=Faults(estop_at=0.05))
    assert run.stop_reason == "estop"


def test_silent_load_cell_node(tmp_path):
    """An analog-input node that stops sending its TPDOs is named at the first SYNC it misses."""
    run, _ = _fault_run(tmp_path, bus_faults=BusFaults(silent_at=0.05, silent_node=40))
    assert run.stop_reason == "cell_node_silent"
    assert "load-cell node 40" in run.summary["stop_detail"]


def test_drive_that_refuses_to_enable(tmp_path):
    """A drive stuck in SWITCHED ON at activation is named (enable_refused); no cycle runs."""
    run, _ = _fault_run(tmp_path, bus_faults=BusFaults(refuse_enable_node=2))
    assert run.stop_reason == "enable_refused"
    assert "drive 2 (s2) in SWITCHED ON" in run.summary["stop_detail"]
    assert run.summary["cycles"] == 0


def test_bus_error_frame(tmp_path):
    """An error frame on the bus stops the run as bus_error."""
    run, _ = _fault_run(tmp_path, bus_faults=BusFaults(error_frame_at=0.05))
    assert run.stop_reason == "bus_error"
    assert "error frame" in run.summary["stop_detail"]


def test_a_real_bus_that_is_not_there_is_a_named_error():
    """machine='canopen' with lab.toml on a host without can0: HardwareError naming it."""
    m = make_bus_machine(ro.RPPM.preset("6bar"), "canopen", LAB_CONFIG)
    with pytest.raises(HardwareError, match=r"socketcan.*can0"):
        m.configure()
    m.stop()
    assert m.stop_errors == []


# -- the thesis experiments (slow) -------------------------------------------------------------


# The hybrid's force integral sees the sensed torque one cycle late over the bus (the drives
# apply a target at the next SYNC): its characteristic polynomial becomes z^2 - z + K_F
# instead of z - (1 - K_F) (runtime/control/hybrid.py), poles of radius sqrt(0.875) = 0.94 that ring
# for ~16 cycles, so the force-driven figures (sensed torque, the y error the force loop
# steers) differ in kind, not by the latency's small-signal share: measured -30 % (y error),
# +31 % (sensed torque) on the 59 s run. The position loop's figures are compared.
HYBRID_FIGURES = tuple(k for k in FIGURES if k != "max_y_error_m")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("controller", "actuated", "figures"),
    [
        ("pid", ("e1", "s2", "e2"), FIGURES),
        ("hybrid", ("s1", "e1", "s2", "e2"), HYBRID_FIGURES),
    ],
)
def test_thesis_runs_over_the_bus_match_the_direct_machine(controller, actuated, figures):
    """The 59 s thesis PID and hybrid runs over the bus give the direct machine's figures
    (both on the uncalibrated plant: the bus's period of latency is the one difference)."""
    robot = ro.RPPM(mechanism="6bar", actuated=actuated)
    machine = {"plant": PlantParams.ideal(), "sensors": SensorParams.uncalibrated()}
    bus = run_on_bus(robot, controller=controller, seed=0, **machine)
    direct = simulate(robot, controller=controller, seed=0, overrun_burst=None, **machine)
    assert bus.stop_reason == direct.stop_reason == "completed"
    _assert_same_figures(bus, direct, figures)


def test_a_drive_booting_in_fault_is_reset_at_activation():
    """A drive that boots in FAULT (EMCY 0x5530) gets the fault-reset edge 0x80, clears its
    EMCY (code 0x0000) and enables; the run completes."""
    robot = ro.RPPM.preset("6bar")
    run, trace = _traced_run(
        robot, trajectory=Hold(None), duration=0.02, bus_faults=BusFaults(boot_fault_node=2)
    )
    assert run.stop_reason == "completed"
    node = trace.drives[2]
    assert [e.code for e in node.emcy.log] == [0x5530, 0x0000]
    states = [e[3] for e in trace.of("state", 2)]
    assert states[0] == "FAULT" and "OPERATION ENABLED" in states
    words = [e[3] for e in trace.of("cw", 2)]
    assert words[: words.index(0x80) + 1][-1] == 0x80
    assert words.index(0x80) < words.index(0x06)
