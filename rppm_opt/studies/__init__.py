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
"""

from rppm_opt.studies.sweeps import (
    SweepCase,
    evaluate_poses,
    grid_axis,
    load_sweep,
    save_sweep,
    sweep,
    workspace,
)

__all__ = [
    "SweepCase",
    "evaluate_poses",
    "grid_axis",
    "load_sweep",
    "save_sweep",
    "sweep",
    "workspace",
]
