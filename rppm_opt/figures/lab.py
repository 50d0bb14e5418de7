"""Figures of the simulator's calibration against the lab: the force gain and clamp sweeps.

:func:`plot_kf_sweep` draws the hybrid force term's cycle-to-cycle oscillation against the
force gain K_F with the instability threshold, the boundary the sweep found and the
thesis's stable and unstable gains; :func:`plot_clamp_sweep` draws each hybrid figure's
ratio to the thesis against the clamp of the force term, with the seeds' range and the
factor-2 band. Both take the sweeps of :mod:`rppm_opt.studies.lab.calibrate` and return the
matplotlib figure.
"""

from __future__ import annotations

import numpy as np

from rppm_opt.errors import require
from rppm_opt.runtime.control.hybrid import HybridGains
from rppm_opt.studies.lab.calibrate import ClampSweep, KFSweep

__all__ = ["plot_clamp_sweep", "plot_kf_sweep"]


def plot_kf_sweep(sweep: KFSweep, ax=None):
    """The force term's cycle-to-cycle oscillation against K_F, the threshold and boundary."""
    plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogy(sweep.kf, sweep.oscillation_nm, "o-", label="simulated machine")
    ax.axhline(sweep.threshold_nm, color="0.5", ls="--", label="instability threshold")
    ax.axvline(0.875, color="tab:green", ls=":", label="thesis K_F = 0.875 (stable)")
    ax.axvline(1.0, color="tab:red", ls=":", label="thesis: unstable above ~1")
    if np.isfinite(sweep.boundary):
        ax.axvline(sweep.boundary, color="k", lw=0.8, label=f"boundary {sweep.boundary:g}")
    ax.set_xlabel("force gain K_F (per cycle)")
    ax.set_ylabel("max |Delta tau_F| per cycle, N m")
    ax.legend(fontsize=7)
    return ax.figure


def plot_clamp_sweep(sweep: ClampSweep, ax=None):
    """Each hybrid figure's ratio to the thesis against the clamp (seed mean, range as bars),
    with the factor-2 band."""
    plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 4))
    r, gm = sweep.ratios(), sweep.mean_ratios()
    for k, q in enumerate(sweep.quantities):
        mid, lo, hi = gm[:, k], r[:, :, k].min(axis=1), r[:, :, k].max(axis=1)
        ax.errorbar(sweep.clamps, mid, yerr=[mid - lo, hi - mid], marker="o", ms=3,
                    capsize=2, label=q.replace("_", " "))  # fmt: skip
    ax.set_yscale("log")
    ax.axhspan(0.5, 2.0, color="0.92", zorder=0, label="within x2")
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.axvline(HybridGains.force_limit_nm, color="k", ls=":", lw=0.8,
               label=f"default clamp {HybridGains.force_limit_nm:g} N m")  # fmt: skip
    ax.set_xlabel("clamp of the force term |K_F I|, N m")
    ax.set_ylabel("simulated / thesis")
    ax.set_title(f"hybrid validation run, {len(sweep.seeds)} seed(s)", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    return ax.figure
