"""Calibrate the simulated machine against the thesis's PID runs and validate on the hybrid.

Usage (from the repository root)::

    python benchmarks/calibrate_machine.py [--cache benchmarks/calibration] [--figures DIR]

Runs :func:`rppm_opt.studies.lab.calibrate.calibrate` (every run's figures cached as JSON in the
cache directory, so a second call costs nothing), then the hybrid validation run and the
K_F sweep on the calibrated machine, and prints the thesis-vs-simulation table with the time
of each maximum. With ``--figures`` it writes the K_F sweep plot there.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rppm_opt.figures.lab import plot_kf_sweep
from rppm_opt.studies.lab.calibrate import (
    cached_figures,
    calibrate,
    compare,
    kf_sweep,
    machine_params,
)


def _table(rows) -> str:
    out = [
        f"{'experiment':10s} {'quantity':18s} {'thesis':>9s} {'at s':>5s} {'where':6s} "
        f"{'sim':>9s} {'at s':>5s} {'where':6s} {'ratio':>6s}  within"
    ]
    for r in rows:
        out.append(
            f"{r.experiment:10s} {r.quantity:18s} {r.thesis:9.4g} {r.thesis_at_s:5.0f} "
            f"{r.thesis_where:6s} {r.sim:9.4g} {r.sim_at_s:5.1f} {r.sim_where:6s} "
            f"{r.ratio:6.2f}  {'yes' if r.within else 'NO'} (x{r.factor:g})"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="benchmarks/calibration")
    ap.add_argument("--figures", default=None)
    ap.add_argument("--skip-sweep", action="store_true")
    args = ap.parse_args()

    def progress(stage, cand, cost):
        print(f"stage {stage} {cand} cost {cost:.3f}", flush=True)

    result = calibrate(cache_dir=args.cache, progress=progress)
    print("best", result.best, f"cost {result.cost:.3f}")
    best = {"backlash_rad": 0.0, "wrist_coulomb": 0.0, **result.best}
    plant = machine_params(**best)
    hybrid = compare("hybrid", cached_figures("hybrid", plant, cache_dir=args.cache))
    print(_table(result.rows + hybrid))
    if not args.skip_sweep:
        sweep = kf_sweep(plant=plant)
        for kf, osc, reason in zip(sweep.kf, sweep.oscillation_nm, sweep.stop_reasons, strict=True):
            print(f"K_F {kf:5.3f}  max |dtau_F| {osc:7.3f} N m  {reason}")
        print(f"K_F boundary {sweep.boundary:g}")
        if args.figures:
            Path(args.figures).mkdir(parents=True, exist_ok=True)
            plot_kf_sweep(sweep).savefig(Path(args.figures) / "kf_sweep.png", dpi=120)


if __name__ == "__main__":
    main()
