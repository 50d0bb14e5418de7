"""Benchmark of the loop's controllers side by side: per-cycle compute of each law.

``run()`` simulates the 8-bar with all six joints actuated (the thesis's layout, redundant,
so that the preload and the internal-force law apply) along the thesis trajectory at 3x
its speed, the first ``duration`` seconds of the trajectory's time (the pause and the start
of the first line), once per controller (``pid`` with the model's feed-forward, ``ctc``,
``preload``, ``hybrid-internal``, ``mpc``; a name the registry does not know is reported as
skipped) and per cycle kind:

- ``python``: the step-by-step cycle (``fused=False``);
- ``fused``: the fused cycle evaluated in-process (CasADi's virtual machine);
- ``c``: the fused cycle as generated C (in-process without a C compiler).

Per run (one run each, no best-of; ``overrun_burst=None`` so that a slow run completes):
the cycle's compute time (everything but the machine's read and write) p50 / p99 / max,
the controller's own time where it logs one (``ctc_us``, ``hi_us``, ``mpc_us``) p50 /
p99 / max, the overruns of the 1 ms period and the stop reason; for the MPC also the QP
solve's p50 / p99 / max and its fallback counts (deadline, not converged, infeasible stage).
Keys are ``<controller>_<kind>_<figure>``.

Run it directly: ``python benchmarks/bench_control.py [--quick]``.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

import rppm_opt as ro
from rppm_opt.errors import InvalidSettingError
from rppm_opt.runtime import simulate
from rppm_opt.runtime.run import make_controller

#: The controllers, with the feed-forward each runs with (None: its own default).
CONTROLLERS = {
    "pid": "model",
    "ctc": None,
    "preload": None,
    "hybrid-internal": None,
    "mpc": None,
}
KINDS = {"python": {"fused": False}, "fused": {}, "c": {"cycle_backend": "c"}}
OWN_TIME = {"ctc": "ctc_us", "preload": "ctc_us", "hybrid-internal": "hi_us", "mpc": "mpc_us"}


def _pct(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "max": float(np.max(x))}  # fmt: skip


def _one(robot, name: str, ff, duration: float, speed: float, **kw) -> dict:
    ctrl = make_controller(name, ff)
    t0 = time.perf_counter()
    run_ = simulate(robot, ctrl, "thesis", duration=duration, speed=speed, overrun_burst=None,
                    **kw)  # fmt: skip
    wall = time.perf_counter() - t0
    s = run_.summary
    log = run_.log
    out = {
        "stop_reason": s["stop_reason"],
        "cycle_kind": s.get("cycle"),
        "compute_p50_us": s["cycle_compute_us"]["p50"],
        "compute_p99_us": s["cycle_compute_us"]["p99"],
        "compute_max_us": s["cycle_compute_us"]["max"],
        "overruns": s["overruns"],
        "cycles": s["cycles"],
        "wall_s_per_sim_s": wall * speed / duration,
    }
    col = OWN_TIME.get(name)
    if col is not None and col in log.columns:
        own = _pct(log[col].to_numpy(dtype=float))
        out.update({f"law_{k}_us": v for k, v in own.items()})
    if name == "mpc":
        qp = _pct(log["mpc_qp_us"].to_numpy(dtype=float))
        out.update({f"qp_{k}_us": v for k, v in qp.items()})
        for reason, count in s["mpc_fallback_cycles"].items():
            out[f"fallback_{reason}"] = count
    return out


def run(duration: float = 10.0, speed: float = 3.0, kinds=tuple(KINDS)) -> dict:
    """Figures of every controller and cycle kind (see the module docstring)."""
    robot = ro.RPPM.thesis()
    out: dict = {}
    for name, ff in CONTROLLERS.items():
        try:
            make_controller(name, ff)
        except InvalidSettingError as exc:
            out[f"{name}_skipped"] = str(exc)
            continue
        for kind in kinds:
            try:
                res = _one(robot, name, ff, duration, speed, **KINDS[kind])
            except InvalidSettingError as exc:  # e.g. a law that cannot be fused
                out[f"{name}_{kind}_skipped"] = str(exc)
                continue
            out.update({f"{name}_{kind}_{k}": v for k, v in res.items()})
    return out


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(json.dumps(run(duration=9.0 if quick else 10.0), indent=2))
