"""Benchmark of the pose sweep: >= 1e5 poses of the 8-bar with all six joints actuated.

The sweep computes, at every pose, the capacity along pure fx, fy and mz, the worst-case
force over every direction of the plane (mz = 0), the moment capacities, the conditioning,
the joint limits and the platform-base collision check. ``run()`` times

- the sweep in this process (``executor=None``), the headline poses per second and per
  minute, over :data:`REPEATS` runs (median, p99 and max of the wall time);
- the same sweep on the numpy path (``compiled=False``: the robot's functions mapped one
  by one and the vectorised reductions, as sweeps ran before the per-pose kernels), in the
  same process, beside it;
- the same sweep on a dask ``LocalCluster`` of 1 worker process and of 2 worker processes
  (one thread each), after a warm-up that builds the robot (and loads the kernels) in every
  worker, to report the speed-up of 2 workers over 1 measured in the same run;
- the CPU seconds of each (this process; the workers summed) and the load average, since
  on a shared machine the wall time also measures whatever else runs.

Which evaluation ran is ``sweep_backend`` (``numba`` or ``python``: without numba the
default path is the numpy one). Run it directly: ``python benchmarks/bench_sweep.py`` (or
``rppm-opt bench --only sweep``).
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from rppm_opt.problems.batch import PoseStatus
from rppm_opt.problems.kernels import backend
from rppm_opt.studies import sweep

#: 50 x 50 x 40 = 100,000 poses over the whole reach of the 8-bar.
GRID = {"x": "0.0:0.5:50", "y": "-0.1:0.45:50", "phi": "-1.0:1.0:40"}
CHUNK = 10_000
#: Timed runs of each local sweep, and of each cluster sweep.
REPEATS = 5
CLUSTER_REPEATS = 3


def _timed_sweep(executor=None, compiled=None) -> tuple[float, object]:
    t0 = time.perf_counter()
    ds = _sweep(executor, compiled)
    return time.perf_counter() - t0, ds


def _sweep(executor=None, compiled=None):
    return sweep(
        "8bar-3dor",
        executor=executor,
        chunk_size=CHUNK,
        progress=False,
        compiled=compiled,
        **GRID,
    )


def _cpu_timed_sweep(compiled=None) -> tuple[float, float, object]:
    """Wall and CPU seconds (this process) of one local sweep, and its dataset."""
    c0, t0 = time.process_time(), time.perf_counter()
    ds = _sweep(None, compiled)
    return time.perf_counter() - t0, time.process_time() - c0, ds


def _worker_cpu(client) -> float:
    """CPU seconds used so far by the cluster's worker processes, summed."""
    return float(sum(client.run(time.process_time).values()))


def _stats(prefix: str, seconds: list[float], n: int) -> dict:
    s = np.array(seconds)
    p50 = float(np.median(s))
    return {
        f"{prefix}_s": p50,
        f"{prefix}_s_p99": float(np.percentile(s, 99)),
        f"{prefix}_s_max": float(s.max()),
        f"{prefix}_poses_per_min": 60.0 * n / p50,
    }


def _cluster_times(n_workers: int, repeats: int) -> tuple[list[float], list[float]]:
    """Wall seconds of each timed sweep on the cluster, and its workers' CPU seconds."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        # warm-up: every worker builds the robot, its mapped functions and its kernels
        sweep(
            "8bar-3dor",
            x="0.1:0.4:100",
            y="0.0:0.3:100",
            phi=np.linspace(-0.1, 0.1, 2 * n_workers),
            chunk_size=CHUNK,
            executor=client,
            progress=False,
        )
        walls, cpus = [], []
        for _ in range(repeats):
            c0 = _worker_cpu(client)
            walls.append(_timed_sweep(client)[0])
            cpus.append(_worker_cpu(client) - c0)
        return walls, cpus


def run() -> dict:
    """Time the 1e5-pose sweep locally (kernels and numpy path) and on 1 and 2 workers.

    Besides wall times: CPU seconds (of this process locally, of the workers summed on a
    cluster) and the 1-minute load average before and after, since on a shared machine
    the wall time depends on what else runs.
    """
    load_before = os.getloadavg()[0]
    _timed_sweep()  # warm-up: builds the robot and the mapped functions of this process
    _timed_sweep(compiled=False)
    local, old, local_cpu, old_cpu = [], [], [], []
    for _ in range(REPEATS):  # interleaved, so that both see the same load
        seconds, cpu, ds = _cpu_timed_sweep()
        local.append(seconds)
        local_cpu.append(cpu)
        seconds, cpu, _ = _cpu_timed_sweep(compiled=False)
        old.append(seconds)
        old_cpu.append(cpu)
    n = int(ds.status.size)
    status = ds.status.values
    local_s = float(np.median(local))
    out = {
        "sweep_poses": n,
        "sweep_backend": backend(),
        "sweep_local_s": local_s,
        "sweep_local_poses_per_s": n / local_s,
        **_stats("sweep_local", local, n),
        "sweep_local_cpu_s": float(np.median(local_cpu)),
        **_stats("sweep_numpy_local", old, n),
        "sweep_numpy_local_cpu_s": float(np.median(old_cpu)),
        "sweep_speedup_vs_numpy": float(np.median(old)) / local_s,
        "sweep_ok_fraction": float(np.mean(status == PoseStatus.OK)),
        "sweep_unreachable_fraction": float(np.mean(status == PoseStatus.UNREACHABLE)),
        "sweep_under_60s": bool(local_s < 60.0),
    }
    try:
        one, one_cpu = _cluster_times(1, CLUSTER_REPEATS)
        two, two_cpu = _cluster_times(2, CLUSTER_REPEATS)
    except ImportError as exc:  # dask.distributed is a dev extra
        out["sweep_cluster"] = f"skipped: {exc}"
        out.update(
            sweep_load_average_before=load_before, sweep_load_average_after=os.getloadavg()[0]
        )
        return out
    one_s, two_s = float(np.median(one)), float(np.median(two))
    out.update(
        sweep_1_worker_s=one_s,
        sweep_2_workers_s=two_s,
        sweep_2_workers_poses_per_s=n / two_s,
        sweep_speedup_2_vs_1_workers=one_s / two_s,
    )
    for prefix, walls, cpus in (
        ("sweep_1_worker", one, one_cpu),
        ("sweep_2_workers", two, two_cpu),
    ):
        out.update({k: v for k, v in _stats(prefix, walls, n).items() if k != f"{prefix}_s"})
        out[f"{prefix}_cpu_s"] = float(np.median(cpus))
    out.update(sweep_load_average_before=load_before, sweep_load_average_after=os.getloadavg()[0])
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
