"""What the model's feed-forward buys: the thesis trajectory at 1x, 2x and 3x speed.

Runs the thesis's two experiments on the simulated machine (default plant and sensors:
homing errors, cell noise), each with the existing law and with ``feedforward="model"``:

- PID on the 6-bar (e1, s2, e2), Kp = 100, Kv = 20, Ki = 10;
- hybrid on the 1-DOR 6-bar (s1, e1, s2, e2), K_F = 0.875, zero desired wrench;

along the whole thesis trajectory compressed in time by 1, 2 and 3 (same path), and prints
the max joint, x, y and orientation errors, the max voltage and the feed-forward's peak
torque ratio. These are tracking figures, not timings, but a loaded machine does not change
them (the simulator is free-running).

Run it directly:
``python benchmarks/feedforward_speed.py [pid|hybrid] [--duration S] [--json PATH]``
(``--duration`` in trajectory time, 59 s by default: the whole trajectory).

``python benchmarks/feedforward_speed.py build [--repeats R] [--before REV]`` times instead
how long the feed-forward table of a whole 59 s thesis run takes to build (what
``simulate(..., feedforward="model")`` does at activation), for both layouts on the default
machine: p50 / min / max of R repeats. With ``--before REV`` the same tables are also built,
in the same process and alternating with the current code, by ``rppm_opt/models/dynamics.py``
and ``rppm_opt/runtime/feedforward.py`` as they were at git revision REV, and the largest
difference between the two tables is printed.
"""

from __future__ import annotations

import json
import sys

import rppm_opt as ro
from rppm_opt.runtime import HybridController, simulate

LAYOUTS = {"pid": ("e1", "s2", "e2"), "hybrid": ("s1", "e1", "s2", "e2")}
KEYS = (
    "max_joint_error_rad",
    "max_x_error_m",
    "max_y_error_m",
    "max_orientation_error_rad",
    "max_voltage_v",
    "max_wrist_force_n",
)


def run(
    controllers=("pid", "hybrid"),
    speeds=(1.0, 2.0, 3.0),
    seed: int = 0,
    duration: float = 59.0,
    report=None,
) -> list[dict]:
    """One row per (controller, speed, feed-forward); ``duration`` in trajectory time.

    ``report(row)`` is called as each row is ready.
    """
    rows = []
    for name in controllers:
        robot = ro.RPPM(mechanism="6bar", actuated=LAYOUTS[name])
        for speed in speeds:
            for ff in (None, "model"):
                hybrid = name == "hybrid"
                ctrl = HybridController(feedforward=ff or "desired") if hybrid else "pid"
                kw = {} if hybrid else {"feedforward": ff}
                r = simulate(robot, ctrl, "thesis", duration=duration, seed=seed, speed=speed,
                             overrun_burst=None, **kw)  # fmt: skip
                s = r.summary
                row = {"controller": name, "speed": speed, "feedforward": ff or "none",
                       "stop": s["stop_reason"]}  # fmt: skip
                row.update({k: s.get(k) for k in KEYS})
                row["feedforward_max_ratio"] = s.get("feedforward_max_ratio")
                rows.append(row)
                if report is not None:
                    report(row)
    return rows


def _load_revision(rev: str):
    """``(Dynamics, feedforward_table)`` from the sources of git revision ``rev``."""
    import importlib.util
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    mods = {}
    for name, path in (("dynamics", "rppm_opt/models/dynamics.py"),
                       ("feedforward", "rppm_opt/runtime/feedforward.py")):  # fmt: skip
        src = subprocess.run(["git", "-C", str(root), "show", f"{rev}:{path}"], check=True,
                             capture_output=True, text=True).stdout  # fmt: skip
        spec = importlib.util.spec_from_loader(f"_before_{name}", loader=None)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # dataclasses look their module up
        exec(compile(src, f"{rev}:{path}", "exec"), mod.__dict__)
        mods[name] = mod
    return mods["dynamics"], mods["feedforward"].feedforward_table


def build_times(repeats: int = 5, before: str | None = None) -> list[dict]:
    """Seconds to build the table of a whole thesis run, per layout (module docstring)."""
    import time
    from dataclasses import fields

    import numpy as np

    from rppm_opt.planning.feedforward import feedforward_table
    from rppm_opt.planning.trajectory import ThesisTrajectory, start_pose
    from rppm_opt.runtime import PlantParams

    mass = PlantParams().mass
    old = _load_revision(before) if before else None
    rows = []
    for name, layout in LAYOUTS.items():
        robot = ro.RPPM(mechanism="6bar", actuated=layout)
        traj = ThesisTrajectory(start_pose(robot))
        variants = {"now": (robot.dynamics(mass), feedforward_table)}
        if old is not None:
            mod, table = old
            params = mod.MassParams(**{f.name: getattr(mass, f.name) for f in fields(mass)})
            variants[before] = (mod.Dynamics(robot, params), table)
        times = {k: [] for k in variants}
        tabs = {}
        for _ in range(repeats):
            for key, (dyn, table) in variants.items():
                t0 = time.perf_counter()
                tabs[key] = table(dyn, traj, 1e-3, 59.0)
                times[key].append(time.perf_counter() - t0)
        for key, ts in times.items():
            row = {"controller": name, "layout": "-".join(layout), "code": key,
                   "repeats": repeats, "p50_s": float(np.median(ts)), "min_s": min(ts),
                   "max_s": max(ts), "samples": int(tabs[key].t.size)}  # fmt: skip
            if key != "now":
                row["max_abs_tau_difference_nm"] = float(
                    np.abs(tabs[key].tau - tabs["now"].tau).max()
                )
            rows.append(row)
    return rows


def main(argv: list[str]) -> None:
    if "build" in argv:
        reps = int(argv[argv.index("--repeats") + 1]) if "--repeats" in argv else 5
        rev = argv[argv.index("--before") + 1] if "--before" in argv else None
        for row in build_times(reps, rev):
            print(json.dumps(row), flush=True)
        return
    names = [a for a in argv if a in LAYOUTS] or list(LAYOUTS)
    duration = float(argv[argv.index("--duration") + 1]) if "--duration" in argv else 59.0
    head = ("controller", "speed", "feedforward", "stop", *KEYS)
    print(" | ".join(head), flush=True)

    def report(row):
        cells = (f"{row[k]:.4g}" if isinstance(row[k], float) else str(row[k]) for k in head)
        print(" | ".join(cells), flush=True)

    rows = run(tuple(names), duration=duration, report=report)
    if "--json" in argv:
        with open(argv[argv.index("--json") + 1], "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
