"""Calibrate the simulated machine against the thesis's PID runs and validate on the hybrid.

Usage (from the repository root)::

    python benchmarks/calibrate_machine.py [--cache benchmarks/calibration] [--seeds 0 1 2 3]
        [--sweep-seeds 0] [--no-sweeps] [--no-feedforward] [--figures DIR]

Runs :func:`rppm_opt.studies.lab.calibrate.calibrate` (every run's figures cached as JSON in
the cache directory, so a second call costs nothing) and writes its whole search, every
candidate with its cost, stage and pass, to ``<cache>/search.md``. Then, on the calibrated
machine: the three thesis experiments on each of ``--seeds`` (the thesis-vs-simulator table
with the seed spread), every parameter with its source, the K_F sweep (the hybrid run's
largest joint error per force gain), the sweeps of the PID's and the hybrid's integral
clamps, and the feed-forward comparison (PID and hybrid at 1x, 2x, 3x). Everything is
written as markdown to ``<cache>/report.md`` (the README's and the guide's tables are
copied from it) and printed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rppm_opt.runtime.control.hybrid import HybridGains
from rppm_opt.runtime.control.pid import PIDGains
from rppm_opt.runtime.machines.sim.machine import SensorParams
from rppm_opt.runtime.machines.sim.plant import PlantParams
from rppm_opt.studies.lab.calibrate import (
    EXPERIMENTS,
    FF_KEYS,
    cached_figures,
    calibrate,
    clamp_sweep,
    compare,
    feedforward_comparison,
    kf_sweep,
    machine_params,
)

#: Display names of the figures.
NAMES = {
    "joint_error": ("joint error", "rad", 1.0),
    "voltage": ("voltage", "V", 1.0),
    "x_error": ("x error", "mm", 1e3),
    "y_error": ("y error", "mm", 1e3),
    "orientation_error": ("orientation error", "rad", 1.0),
    "wrist_force": ("wrist force", "N", 1.0),
    "sensed_torque": ("sensed torque", "N m", 1.0),
}
ROLE = {"actuators": "PID, actuators alone", "pid": "PID on the RPPM", "hybrid": "hybrid"}


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def search_markdown(result) -> str:
    """Every candidate of the search, in order, with its pass, stage and cost."""
    keys = ["gear_coulomb", "gear_viscous", "backlash_rad", "wrist_coulomb", "passive_coulomb"]
    best = {k: result.best.get(k) for k in keys}
    out = [
        "# The calibration's search, every candidate",
        "",
        "Written by `python benchmarks/calibrate_machine.py` from "
        "`rppm_opt.studies.lab.calibrate.calibrate` (the two PID runs only; the hybrid run is "
        "never scored). Cost: the sum of `log(sim / thesis)^2` over the figures scored "
        "(stage 1: the actuators-only run's four figures; stage 2: those plus the 6-bar PID "
        "run's six). Units: N m, N m s/rad, rad. The stage-1 candidates hold the backlash of "
        "the pass (and a wrist friction the bare actuators do not have).",
        "",
        f"Chosen: {best}, cost {result.cost:.4f}.",
        "",
        grid_markdown(result),
        "",
        "Every candidate, in the order scored:",
        "",
        "| # | pass | stage | gear Coulomb | gear viscous | backlash | wrist Coulomb | "
        "passive Coulomb | cost |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for i, (p, stage, cand, cost) in enumerate(result.trail, start=1):
        cells = [_fmt(cand[k]) if cand.get(k) is not None else "" for k in keys]
        if stage == 1:
            cells[3] = cells[4] = ""  # no wrists on the bare actuators
        mark = " **(chosen)**" if stage == 2 and all(cand.get(k) == best[k] for k in keys) else ""
        out.append(f"| {i} | {p} | {stage} | " + " | ".join(cells) + f" | {cost:.4f}{mark} |")
    return "\n".join(out) + "\n"


def grid_markdown(result) -> str:
    """The search as grids: each pass's stage 1 (Coulomb x viscous, the pass's backlash) and
    the last pass's stage 2 (backlash x wrist at plain passive bearings, then the probes)."""
    passes = sorted({p for p, *_ in result.trail})
    out = []
    for last in passes:
        one = {(c["gear_coulomb"], c["gear_viscous"]): (cost, c["backlash_rad"])
               for p, st, c, cost in result.trail if p == last and st == 1}  # fmt: skip
        held = next(iter(one.values()))[1]
        out += [f"Stage 1 of pass {last} (actuators-only run, backlash {held:g} rad; cost of "
                "its four figures):", ""]  # fmt: skip
        cs, vs = sorted({k[0] for k in one}), sorted({k[1] for k in one})
        out += ["| Coulomb (N m) \\ viscous (N m s/rad) | " + " | ".join(f"{v:g}" for v in vs)
                + " |", "| --- |" + " --- |" * len(vs)]  # fmt: skip
        for c in cs:
            cells = [f"{one[(c, v)][0]:.3f}" if (c, v) in one else "" for v in vs]
            out.append(f"| {c:g} | " + " | ".join(cells) + " |")
        out.append("")
    last = passes[-1]
    two = {(c["backlash_rad"], c["wrist_coulomb"], c["passive_coulomb"]): cost
           for p, st, c, cost in result.trail if p == last and st == 2}  # fmt: skip
    plain = min(k[2] for k in two)
    bs, ws = sorted({k[0] for k in two}), sorted({k[1] for k in two if k[2] == plain})
    out += [f"Stage 2 of pass {last} (both PID runs' ten figures), passive bearings "
            f"{plain:g} N m:", "",
            "| backlash (rad) \\ wrist (N m) | " + " | ".join(f"{w:g}" for w in ws) + " |",
            "| --- |" + " --- |" * len(ws)]  # fmt: skip
    for b in bs:
        cells = [f"{two[(b, w, plain)]:.3f}" if (b, w, plain) in two else "" for w in ws]
        out.append(f"| {b:g} | " + " | ".join(cells) + " |")
    probes = sorted((k, v) for k, v in two.items() if k[2] != plain)
    if probes:
        out += ["", "Passive-shoulder probes (rigid gears): " + "; ".join(
            f"wrist {k[1]:g}, passive {k[2]:g} N m: {v:.3f}" for k, v in probes)]  # fmt: skip
    return "\n".join(out) + "\n"


def validation(plant, seeds, cache):
    """Per experiment, per figure: the thesis row and the simulated rows of every seed."""
    out = {}
    for name in EXPERIMENTS:
        duration = 40.0 if name == "actuators" else 59.0
        per_seed = [compare(name, cached_figures(name, plant, None, duration, s, cache_dir=cache))
                    for s in seeds]  # fmt: skip
        out[name] = per_seed
    return out


def validation_markdown(table, seeds) -> str:
    s = f"{seeds[0]}-{seeds[-1]}" if list(seeds) == list(range(seeds[0], seeds[-1] + 1)) else seeds
    out = [
        f"| experiment | figure | thesis (at s) | simulated, seeds {s}: min-max (seed 0 at s) "
        "| ratio min-max | within on every seed |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, per_seed in table.items():
        exp = EXPERIMENTS[name]
        for k, r0 in enumerate(per_seed[0]):
            label, unit, scale = NAMES[r0.quantity]
            sims = np.array([rows[k].sim for rows in per_seed]) * scale
            ratios = np.array([rows[k].ratio for rows in per_seed])
            ok = all(rows[k].within for rows in per_seed)
            n_ok = sum(rows[k].within for rows in per_seed)
            verdict = f"yes (x{exp.factor:g})" if ok else f"**no**: {n_ok}/{len(per_seed)}"
            out.append(
                f"| {ROLE[name]} | {label} ({unit}) | {_fmt(r0.thesis * scale)} "
                f"({r0.thesis_at_s:g}) | {_fmt(sims.min())}-{_fmt(sims.max())} "
                f"({r0.sim_at_s:.1f}) | {ratios.min():.2f}-{ratios.max():.2f} | {verdict} |"
            )
    return "\n".join(out)


def parameters_markdown(result) -> str:
    """Every simulator parameter with its value and source (the calibrated ones name the run
    they were fitted to)."""
    p, s = PlantParams(), SensorParams()
    m = p.mass
    b = result.best
    rows = [
        ("link, drive and platform masses and inertias", "`MassParams.thesis()`",
         "thesis (docs/reference.md; `MassParams.thesis`)"),
        ("motor constants K_T, R_A, L", f"{p.motor.k_t:g} N m/A, "
         f"{p.motor.resistance:g} ohm, {p.motor.inductance * 1e3:g} mH",
         "Micro-Mo 3557 table (docs/reference.md section 6)"),
        ("gear ratio, efficiency", f"{m.gear_ratio[0]:g}, {m.gear_efficiency[0]:g}",
         "thesis Ch. 2; data-sheet class"),
        ("drive Coulomb friction (output)", f"**{b['gear_coulomb']:g} N m**",
         "**fitted**: actuators-only PID run (stage 1)"),
        ("drive viscous friction (output)", f"**{b['gear_viscous']:g} N m s/rad**",
         "**fitted**: actuators-only PID run (stage 1)"),
        ("wrist Coulomb friction", f"**{b['wrist_coulomb']:g} N m**",
         "**fitted**: 6-bar PID run (stage 2)"),
        ("passive shoulder/elbow Coulomb friction", f"**{b['passive_coulomb']:g} N m**",
         "**fitted**: 6-bar PID run (stage 2; s1 of that layout)"),
        ("gear backlash (full width)", f"**{b['backlash_rad']:g} rad**",
         "**fitted**: 6-bar PID run (stage 2), weakly resolved; data-sheet bound 1.75e-2 rad"),
        ("bearing viscous friction", f"{m.bearing_viscous[0]:g} N m s/rad",
         "assumption (small ball bearings)"),
        ("gear contact time constant", f"{p.gear_timeconst * 1e3:g} ms",
         "assumption (a stiff gear; only with backlash > 0)"),
        ("hub of a bare actuator", f"{p.hub_inertia:g} kg m^2", "assumption"),
        ("amplifier range", f"+-{p.amplifier_limit_v:g} V", "motor rating (section 6)"),
        ("load-cell conditioner filter", f"2-pole Butterworth, DC-{s.cell_filter_hz:g} Hz",
         "conditioner data sheet, thesis hardware appendix (section 6); not fitted"),
        ("read-write latency", f"{s.latency_cycles} cycle", "lab boards (section 6)"),
        ("homing error", f"+-{s.homing_error_rad:g} rad uniform", "IR sensor mounting (Ch. 2)"),
        ("cell noise / offset / gain error",
         f"{s.cell_noise_n:g} N / +-{s.cell_offset_n:g} N / +-{s.cell_gain_error:.0%}",
         "assumption: an order below the +-2.24 N cell budget (section 6)"),
        ("PID gains Kp, Kv, Ki", f"{PIDGains.kp:g}, {PIDGains.kv:g}, {PIDGains.ki:g}",
         "thesis Ch. 3 (units read at the output shaft)"),
        ("PID integral clamp", f"{PIDGains.integral_limit_nm:g} N m",
         "**assumption** (the thesis states none); clamp sweep below"),
        ("hybrid gains Kp, Kv, K_F", f"{HybridGains.kp:g}, {HybridGains.kv:g}, "
         f"{HybridGains.kf:g} 1/s", "thesis Ch. 3, Eq. 3.14 read with its dt"),
        ("hybrid force-term clamp", f"{HybridGains.force_limit_nm:g} N m",
         "**assumption** (the thesis states none); clamp sweep below"),
    ]  # fmt: skip
    out = ["| parameter | value | source |", "| --- | --- | --- |"]
    out += [f"| {a} | {v} | {src} |" for a, v, src in rows]
    return "\n".join(out)


def kf_markdown(sweep) -> str:
    head = "| K_F (1/s) | " + " | ".join(f"{k:g}" for k in sweep.kf) + " |"
    sep = "| --- |" + " --- |" * len(sweep.kf)
    je = "| max joint error (rad) | " + " | ".join(f"{v:.4f}" for v in sweep.joint_error) + " |"
    fig = {q: sweep.figure(q) for q in ("x_error", "orientation_error", "voltage")}
    x = "| max x error (mm) | " + " | ".join(f"{1e3 * v:.2f}" for v in fig["x_error"]) + " |"
    o = "| max orientation error (rad) | " + " | ".join(
        f"{v:.4f}" for v in fig["orientation_error"]) + " |"  # fmt: skip
    v = "| max voltage (V) | " + " | ".join(f"{v:.2f}" for v in fig["voltage"]) + " |"
    st = "| run | " + " | ".join(r if r != "completed" else "ok" for r in sweep.stop_reasons) + " |"
    return "\n".join([head, sep, je, x, o, v, st])


def clamp_markdown(sweep) -> str:
    r = sweep.ratios()
    qs = sweep.quantities
    head = "| clamp (N m) | " + " | ".join(NAMES[q][0] for q in qs) + " | seeds all within |"
    sep = "| --- |" + " --- |" * (len(qs) + 1)
    out = [head, sep]
    within = sweep.within().sum(axis=1)
    default = HybridGains.force_limit_nm if sweep.experiment == "hybrid" else (
        PIDGains.integral_limit_nm)  # fmt: skip
    for i, c in enumerate(sweep.clamps):
        cells = []
        for k in range(len(qs)):
            lo, hi = r[i, :, k].min(), r[i, :, k].max()
            cells.append(f"{lo:.2f}" if lo == hi else f"{lo:.2f}-{hi:.2f}")
        tag = " (default)" if c == default else ""
        out.append(f"| {c:g}{tag} | " + " | ".join(cells) + f" | {within[i]}/{r.shape[1]} |")
    return "\n".join(out)


def feedforward_markdown(rows) -> str:
    out = ["| controller | speed | feed-forward | joint (rad) | x (mm) | y (mm) | "
           "orientation (rad) | voltage (V) | run |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in rows:
        j, x, y, o, v = (r[k] for k in FF_KEYS)
        out.append(
            f"| {r['controller']} | {r['speed']:g}x | {r['feedforward']} | {j:.4f} | "
            f"{1e3 * x:.2f} | {1e3 * y:.2f} | {o:.4f} | {v:.2f} | {r['stop']} |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="benchmarks/calibration")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--sweep-seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--no-sweeps", action="store_true")
    ap.add_argument("--no-feedforward", action="store_true")
    ap.add_argument("--figures", default=None, help="write the sweeps' figures here")
    args = ap.parse_args()
    cache = Path(args.cache)

    def progress(stage, cand, cost):
        print(f"stage {stage} {cand} cost {cost:.4f}", flush=True)

    result = calibrate(cache_dir=cache, progress=progress)
    (cache / "search.md").write_text(search_markdown(result))
    print("best", result.best, f"cost {result.cost:.4f}", flush=True)
    plant = machine_params(**result.best)
    if plant != PlantParams():
        print(
            "NOTE: the search's best is not the default machine (update MassParams.calibrated "
            "and CALIBRATED_BACKLASH_RAD); the tables below are of the search's best"
        )
    seeds = tuple(args.seeds)
    parts = [
        "# The simulated machine against the thesis",
        "",
        "Written by `python benchmarks/calibrate_machine.py` (cached runs in this folder).",
        "",
        f"Calibration (two PID runs, seed 0): {result.best}, cost {result.cost:.4f}; "
        f"{len(result.trail)} candidates scored, every one in `search.md`.",
        "",
        "## Thesis against the calibrated machine",
        "",
        validation_markdown(validation(plant, seeds, cache), seeds),
        "",
        "## Every parameter and its source",
        "",
        parameters_markdown(result),
    ]
    print("\n".join(parts), flush=True)
    if not args.no_sweeps:
        kf = kf_sweep(plant=plant, cache_dir=cache)
        parts += ["", "## K_F sweep (hybrid run, seed 0)", "", kf_markdown(kf)]
        print("\n".join(parts[-4:]), flush=True)
        sweeps = {}
        for name in ("pid", "hybrid"):
            sw = clamp_sweep(plant=plant, seeds=tuple(args.sweep_seeds), cache_dir=cache,
                             experiment=name)  # fmt: skip
            sweeps[name] = sw
            what = "PID integral clamp, 6-bar PID run" if name == "pid" else (
                "hybrid force-term clamp, hybrid run")  # fmt: skip
            parts += ["", f"## {what}: simulated / thesis, seeds {sw.seeds}", "",
                      clamp_markdown(sw)]  # fmt: skip
            print("\n".join(parts[-4:]), flush=True)
        if args.figures:
            from rppm_opt.figures.lab import plot_clamp_sweep, plot_kf_sweep

            out = Path(args.figures)
            out.mkdir(parents=True, exist_ok=True)
            plot_kf_sweep(kf).savefig(out / "kf_sweep.png", dpi=120)
            for name, sw in sweeps.items():
                plot_clamp_sweep(sw).savefig(out / f"clamp_sweep_{name}.png", dpi=120)
    if not args.no_feedforward:
        rows = feedforward_comparison("pid", cache_dir=cache)
        rows += feedforward_comparison("hybrid", cache_dir=cache)
        parts += ["", "## Feed-forward (seed 0, whole run)", "", feedforward_markdown(rows)]
        print("\n".join(parts[-4:]), flush=True)
    (cache / "report.md").write_text("\n".join(parts) + "\n")


if __name__ == "__main__":
    main()
