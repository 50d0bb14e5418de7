"""Benchmark of the pose sweep: >= 1e5 poses of the 8-bar with all six joints actuated.

The sweep computes, at every pose, the capacity along pure fx, fy and mz, the worst-case
force over every direction of the plane (mz = 0), the moment capacities, the conditioning,
the joint limits and the platform-base collision check. ``run()`` times

- the sweep in this process (``executor=None``), the headline poses per second;
- the same sweep on a dask ``LocalCluster`` of 1 worker process and of 2 worker processes
  (one thread each), after a warm-up that builds the robot in every worker, to report the
  speed-up of 2 workers over 1 measured in the same run.

Run it directly: ``python benchmarks/bench_sweep.py`` (or ``rppm-opt bench --only sweep``).
"""

from __future__ import annotations

import json
import time

import numpy as np

from rppm_opt.problems.batch import PoseStatus
from rppm_opt.studies import sweep

#: 50 x 50 x 40 = 100,000 poses over the whole reach of the 8-bar.
GRID = {"x": "0.0:0.5:50", "y": "-0.1:0.45:50", "phi": "-1.0:1.0:40"}
CHUNK = 10_000


def _timed_sweep(executor=None) -> tuple[float, object]:
    t0 = time.perf_counter()
    ds = sweep("8bar-3dor", executor=executor, chunk_size=CHUNK, progress=False, **GRID)
    return time.perf_counter() - t0, ds


def _cluster_time(n_workers: int) -> float:
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        # warm-up: every worker builds the robot and its chunk-sized mapped functions
        sweep(
            "8bar-3dor",
            x="0.1:0.4:100",
            y="0.0:0.3:100",
            phi=np.linspace(-0.1, 0.1, 2 * n_workers),
            chunk_size=CHUNK,
            executor=client,
            progress=False,
        )
        seconds, _ = _timed_sweep(client)
    return seconds


def run() -> dict:
    """Time the 1e5-pose sweep locally and on 1 and 2 local dask workers."""
    _timed_sweep()  # warm-up: builds the robot and the mapped functions of this process
    local_s, ds = _timed_sweep()
    n = int(ds.status.size)
    status = ds.status.values
    out = {
        "sweep_poses": n,
        "sweep_local_s": local_s,
        "sweep_local_poses_per_s": n / local_s,
        "sweep_ok_fraction": float(np.mean(status == PoseStatus.OK)),
        "sweep_unreachable_fraction": float(np.mean(status == PoseStatus.UNREACHABLE)),
        "sweep_under_60s": bool(local_s < 60.0),
    }
    try:
        one = _cluster_time(1)
        two = _cluster_time(2)
    except ImportError as exc:  # dask.distributed is a dev extra
        out["sweep_cluster"] = f"skipped: {exc}"
        return out
    out.update(
        sweep_1_worker_s=one,
        sweep_2_workers_s=two,
        sweep_2_workers_poses_per_s=n / two,
        sweep_speedup_2_vs_1_workers=one / two,
    )
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
