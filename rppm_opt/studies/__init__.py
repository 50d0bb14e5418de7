"""Studies: pose sweeps, the thesis's Chapter 5, the lab experiments and the calibration.

Everything here returns data (datasets, rows, results); the figures of each study are in
:mod:`rppm_opt.figures` and the command line prints them (:mod:`rppm_opt.cli`).

- :mod:`.sweeps`: capability, reachability and conditioning over a pose grid, workspaces
  (:func:`sweep`, :func:`workspace`, :func:`save_sweep`, :func:`load_sweep`).
- :mod:`.chapter5`: the thesis's capability tables and torque curves reproduced.
- :mod:`.redundancy`: what redundant actuation buys on a planned motion
  (:func:`~rppm_opt.studies.redundancy.compare_layouts`).
- :mod:`.demo`: the hybrid run of ``rppm-opt demo``.
- :mod:`.lab`: the thesis's lab experiments as data and the simulated machine's
  calibration against them.

The package needs the ``studies`` extra (xarray and the netCDF engine for the sweeps, pandas
for the tables; the lab experiments, the calibration and the demo run the simulated
machine). The sweeps' names below are imported on first use, so that :mod:`.chapter5`
imports with the core alone.
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rppm_opt.studies.sweeps import (
        DEFAULT_DIRECTIONS,
        SweepCase,
        evaluate_poses,
        grid_axis,
        load_sweep,
        save_sweep,
        sweep,
        workspace,
    )

#: The names of :mod:`.sweeps` this package gives, imported on first use (xarray).
_SWEEPS = ("DEFAULT_DIRECTIONS", "SweepCase", "evaluate_poses", "grid_axis", "load_sweep",
           "save_sweep", "sweep", "workspace")  # fmt: skip


def __getattr__(name: str):
    if name not in _SWEEPS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from rppm_opt.studies import sweeps

    value = getattr(sweeps, name)
    globals()[name] = value
    return value


__all__ = [
    "DEFAULT_DIRECTIONS",
    "SweepCase",
    "evaluate_poses",
    "grid_axis",
    "load_sweep",
    "save_sweep",
    "sweep",
    "workspace",
]
