"""Benchmark of the CANopen back-end: the loop's cycle over the virtual bus.

``run()`` runs the thesis layout (6-bar, e1 s2 e2) with PID, out and back over 4 cm in 3 s,
over python-can's virtual bus against the simulated CiA 402 drives and I/O nodes
(:mod:`rppm_opt.runtime.machines.canopen`), and on the direct simulated machine. It returns
the cycle time p50/p99 of both (read -> compute -> write, the machine's I/O included). On
the virtual bus the simulated nodes answer the SYNC inside the host's read, so their share
(``nodes``) is measured and taken off to give the host's own cycle (``host``: SYNC, TPDO
decoding, FDS, IDS, PID, volts -> torque, RPDOs). The bus budget of the layout (worst-case
bits against the 1 ms period) comes with it. The box is shared, so the p99 is the least
disturbed of ``repeat`` runs.

Run it directly: ``python benchmarks/bench_canopen.py``.
"""

from __future__ import annotations

import json
import time

import numpy as np

import rppm_opt as ro
from rppm_opt.runtime import WaypointTrajectory, run_on_bus, simulate, start_pose


def _trajectory(robot):
    s = start_pose(robot)
    far = ro.Pose(s.x - 0.03, s.y - 0.025, s.phi + 0.05)
    return WaypointTrajectory([s, far, s], [0.2, 1.6, 3.0])


def run(duration: float = 3.0, repeat: int = 2, preset: str = "6bar") -> dict:
    """Cycle compute p50/p99 (us) over the virtual bus (all, nodes, host) and direct."""
    robot = ro.RPPM.preset(preset)
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        bus = run_on_bus(robot, trajectory=_trajectory(robot), duration=duration)
        wall = time.perf_counter() - t0
        cycles = bus.summary["cycles"]
        log = bus.log
        compute = log.compute_us.to_numpy()
        if "read_us" in log:  # a loop that times the machine's read and write apart
            compute = compute + log.read_us.to_numpy() + log.write_us.to_numpy()
        pumps = np.array(bus.machine.bench.pump_s) * 1e6
        nodes = pumps[len(pumps) - cycles - 2 : len(pumps) - 2]  # the run's SYNCs
        host = compute - nodes
        figures = {
            "canopen_cycle_p50_us": float(np.percentile(compute, 50)),
            "canopen_cycle_p99_us": float(np.percentile(compute, 99)),
            "canopen_nodes_p50_us": float(np.percentile(nodes, 50)),
            "canopen_host_p50_us": float(np.percentile(host, 50)),
            "canopen_host_p99_us": float(np.percentile(host, 99)),
            "canopen_wall_s_per_sim_s": wall / duration,
            "canopen_stop": bus.summary["stop_reason"],
        }
        if best is None or figures["canopen_host_p99_us"] < best["canopen_host_p99_us"]:
            best = figures
            best["canopen_bus_budget"] = bus.summary["bus"]
    direct = simulate(robot, trajectory=_trajectory(robot), duration=duration)
    c = direct.summary["cycle_compute_us"]
    best["direct_cycle_p50_us"], best["direct_cycle_p99_us"] = c["p50"], c["p99"]
    best["canopen_layout"] = preset
    return best


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
