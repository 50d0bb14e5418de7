"""``rppm-opt calibrate``: the simulated machine against the thesis's experiments.

Runs :func:`rppm_opt.studies.lab.calibrate.calibrate` (the PID experiments, every run's figures
cached in ``--cache``), the hybrid validation run and, unless ``--no-sweep``, the K_F sweep;
prints the thesis's figures beside the simulated ones with the time of each maximum.
``--clamp-sweep`` adds the hybrid validation run against the clamp of its force term
(:func:`rppm_opt.studies.lab.calibrate.clamp_sweep`, four seeds, cached like the rest).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rppm_opt.cli._common import MACHINE, app, console, err_console, fail
from rppm_opt.cli.run import print_thesis_figures

__all__ = ["calibrate"]


@app.command(rich_help_panel=MACHINE)
def calibrate(
    cache: Annotated[Path, typer.Option(help="folder caching each run's figures")] = Path(
        "benchmarks/calibration"
    ),
    sweep: Annotated[bool, typer.Option(help="run the hybrid K_F sweep too")] = True,
    png: Annotated[Path | None, typer.Option(help="write the K_F sweep figure here")] = None,
    clamp_sweep: Annotated[
        bool, typer.Option(help="the hybrid run against its force term's clamp (4 seeds)")
    ] = False,
    clamp_png: Annotated[
        Path | None, typer.Option(help="write the clamp sweep's figure here")
    ] = None,
) -> None:
    """Calibrate the simulated machine on the thesis's PID runs; validate on the hybrid."""
    from rppm_opt.studies.lab import calibrate as cal

    def progress(stage, cand, cost):
        err_console.print(f"stage {stage}: {cand} cost {cost:.3f}", markup=False)

    try:
        result = cal.calibrate(cache_dir=cache, progress=progress)
        plant = cal.machine_params(**result.best)
        hybrid = cal.compare("hybrid", cal.cached_figures("hybrid", plant, cache_dir=cache))
    except (ValueError, RuntimeError) as exc:
        raise fail(exc) from None
    runs = {tuple(sorted(c.items())) for c, _ in result.candidates}  # a pass may repeat one
    console.print(
        f"best of {len(runs)} candidate runs: {result.best} (cost {result.cost:.3f})",
        markup=False,
    )
    for name, exp in cal.EXPERIMENTS.items():
        rows = [r for r in result.rows + hybrid if r.experiment == name]
        bad = [r.quantity for r in rows if not r.within]
        console.print(
            f"\n{name} ({exp.role}, asked within x{exp.factor:g}): "
            + (f"outside: {', '.join(bad)}" if bad else "all within"),
            markup=False,
        )
        print_thesis_figures(rows, console)
    if sweep:
        s = cal.kf_sweep(plant=plant)
        for kf, osc, reason in zip(s.kf, s.oscillation_nm, s.stop_reasons, strict=True):
            console.print(f"K_F {kf:5.3f}: max |dtau_F| {osc:.3f} N m ({reason})", markup=False)
        console.print(f"K_F boundary: {s.boundary:g}", markup=False)
        if png is not None:
            cal.plot_kf_sweep(s).savefig(png, dpi=120)
            console.print(f"wrote {png}", markup=False)
    if clamp_sweep:
        _print_clamp_sweep(cal, plant, cache, clamp_png)


def _print_clamp_sweep(cal, plant, cache: Path, png: Path | None) -> None:
    """Each hybrid figure's simulated / thesis ratio per clamp (geometric mean over the
    seeds, their range beneath), and on how many seeds every figure is within x2."""
    from rich.table import Table

    sweep = cal.clamp_sweep(plant=plant, seeds=(0, 1, 2, 3), cache_dir=cache)
    r, gm = sweep.ratios(), sweep.mean_ratios()
    lo, hi = r.min(axis=1), r.max(axis=1)
    t = Table(
        title=f"hybrid run against the clamp of |K_F I| (simulated / thesis; seeds "
        f"{', '.join(map(str, sweep.seeds))}: geometric mean, range)",
        title_justify="left",
    )
    t.add_column("clamp (N m)", justify="right")
    for q in sweep.quantities:
        t.add_column(q.replace("_error", "").replace("_", " "), justify="right")
    t.add_column("seeds all within x2", justify="right")
    within = sweep.within().sum(axis=1)
    for i, c in enumerate(sweep.clamps):
        cells = [f"{gm[i, k]:.2f}\n{lo[i, k]:.2f}-{hi[i, k]:.2f}" for k in range(r.shape[2])]
        t.add_row(f"{c:g}", *cells, f"{within[i]}/{r.shape[1]}")
    console.print(t)
    slope, intercept = sweep.joint_error_fit()
    thesis = next(f.value for f in cal.EXPERIMENTS["hybrid"].figures if f.quantity == "joint_error")
    console.print(
        f"max joint error = {slope:.4f} rad/N m x clamp + {intercept:.4f} rad (clamps from 1 N m, "
        f"every seed; the PD balancing a clamped integral gives 1/Kp = 0.01); the thesis's "
        f"{thesis:g} rad reads as a clamp of {(thesis - intercept) / slope:.2f} N m, a reading "
        "of the validation run, not a calibration",
        markup=False,
    )
    if png is not None:
        cal.plot_clamp_sweep(sweep).savefig(png, dpi=120)
        console.print(f"wrote {png}", markup=False)
