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


def main(argv: list[str]) -> None:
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
