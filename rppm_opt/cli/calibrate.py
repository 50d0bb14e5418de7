"""``rppm-opt calibrate``: the simulated machine against the thesis's experiments.

Runs :func:`rppm_opt.studies.lab.calibrate.calibrate` (the PID experiments, every run's figures
cached in ``--cache``), the hybrid validation run and, unless ``--no-sweep``, the K_F sweep;
prints the thesis's figures beside the simulated ones with the time of each maximum.
``--clamp-sweep`` adds the 6-bar PID run against its integral's clamp and the hybrid
validation run against its force term's clamp (two values the thesis does not state;
:func:`rppm_opt.studies.lab.calibrate.clamp_sweep`, four seeds, cached like the rest).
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
    sweep: Annotated[
        bool, typer.Option(help="the hybrid run's joint error against K_F too")
    ] = True,
    png: Annotated[Path | None, typer.Option(help="write the K_F sweep figure here")] = None,
    clamp_sweep: Annotated[
        bool, typer.Option(help="the PID and hybrid runs against their clamps (4 seeds)")
    ] = False,
    clamp_png: Annotated[
        Path | None, typer.Option(help="write the clamp sweep's figure here")
    ] = None,
) -> None:
    """Calibrate the simulated machine on the thesis's PID runs; validate on the hybrid."""
    from rppm_opt.figures.lab import plot_kf_sweep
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
        s = cal.kf_sweep(plant=plant, cache_dir=cache)
        console.print(
            f"\nhybrid run against K_F (seed {s.seed}; thesis at 0.875: "
            f"{s.thesis_joint_error:g} rad):",
            markup=False,
        )
        for kf, err, reason in zip(s.kf, s.joint_error, s.stop_reasons, strict=True):
            console.print(f"K_F {kf:6.3f} 1/s: max joint error {err:.4f} rad ({reason})",
                          markup=False)  # fmt: skip
        if png is not None:
            plot_kf_sweep(s).savefig(png, dpi=120)
            console.print(f"wrote {png}", markup=False)
    if clamp_sweep:
        for name in ("pid", "hybrid"):
            out = None if clamp_png is None else clamp_png.with_name(
                f"{clamp_png.stem}_{name}{clamp_png.suffix}")  # fmt: skip
            _print_clamp_sweep(cal, plant, cache, out, name)


def _print_clamp_sweep(cal, plant, cache: Path, png: Path | None, experiment: str) -> None:
    """Each figure's simulated / thesis ratio per clamp (geometric mean over the seeds,
    their range beneath), and on how many seeds every figure is within its factor."""
    from rich.table import Table

    from rppm_opt.figures.lab import plot_clamp_sweep

    sweep = cal.clamp_sweep(plant=plant, seeds=(0, 1, 2, 3), cache_dir=cache,
                            experiment=experiment)  # fmt: skip
    r, gm = sweep.ratios(), sweep.mean_ratios()
    lo, hi = r.min(axis=1), r.max(axis=1)
    what = "|K_F I| (hybrid run)" if experiment == "hybrid" else "|Ki I| (6-bar PID run)"
    factor = cal.EXPERIMENTS[experiment].factor
    t = Table(
        title=f"{what} against its clamp (simulated / thesis; seeds "
        f"{', '.join(map(str, sweep.seeds))}: geometric mean, range)",
        title_justify="left",
    )
    t.add_column("clamp (N m)", justify="right")
    for q in sweep.quantities:
        t.add_column(q.replace("_error", "").replace("_", " "), justify="right")
    t.add_column(f"seeds all within x{factor:g}", justify="right")
    within = sweep.within().sum(axis=1)
    for i, c in enumerate(sweep.clamps):
        cells = [f"{gm[i, k]:.2f}\n{lo[i, k]:.2f}-{hi[i, k]:.2f}" for k in range(r.shape[2])]
        t.add_row(f"{c:g}", *cells, f"{within[i]}/{r.shape[1]}")
    console.print(t)
    if png is not None:
        plot_clamp_sweep(sweep).savefig(png, dpi=120)
        console.print(f"wrote {png}", markup=False)
