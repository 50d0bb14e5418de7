"""Figures of the simulator's calibration against the lab: the force gain and clamp sweeps.

:func:`plot_kf_sweep` draws the hybrid run's largest joint error against the force gain
K_F, beside the thesis's figure at its K_F = 0.875; :func:`plot_clamp_sweep` draws each
figure of a thesis run as a ratio to the thesis against the clamp of its controller's
integral (the hybrid's force term or the PID's integral), with the seeds' range and the
agreement band. Both take the sweeps of :mod:`rppm_opt.studies.lab.calibrate` and return
the matplotlib figure.
"""

from __future__ import annotations

from rppm_opt.errors import require
from rppm_opt.runtime.control.hybrid import HybridGains
from rppm_opt.runtime.control.pid import PIDGains
from rppm_opt.studies.lab.calibrate import EXPERIMENTS, ClampSweep, KFSweep

__all__ = ["plot_clamp_sweep", "plot_kf_sweep"]


def plot_kf_sweep(sweep: KFSweep, ax=None):
    """The hybrid run's largest joint error against K_F, with the thesis's at K_F = 0.875."""
    plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(sweep.kf, 1e3 * sweep.joint_error, "o-", label=f"simulated machine (seed {sweep.seed})")
    ax.plot([0.875], [1e3 * sweep.thesis_joint_error], "k*", ms=10,
            label="thesis, K_F = 0.875")  # fmt: skip
    ax.axvline(1.0, color="tab:red", ls=":", label="thesis: errors grow large above ~1")
    ax.set_xscale("log")
    ax.set_xlabel("force gain K_F, 1/s")
    ax.set_ylabel("max joint error, mrad")
    ax.set_title("hybrid run (thesis trajectory) against its force gain", fontsize=9)
    ax.legend(fontsize=7)
    return ax.figure


def plot_clamp_sweep(sweep: ClampSweep, ax=None):
    """Each figure's ratio to the thesis against the clamp (seed mean, range as bars),
    with the experiment's agreement band."""
    plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 4))
    r, gm = sweep.ratios(), sweep.mean_ratios()
    for k, q in enumerate(sweep.quantities):
        mid, lo, hi = gm[:, k], r[:, :, k].min(axis=1), r[:, :, k].max(axis=1)
        ax.errorbar(sweep.clamps, mid, yerr=[mid - lo, hi - mid], marker="o", ms=3,
                    capsize=2, label=q.replace("_", " "))  # fmt: skip
    factor = EXPERIMENTS[sweep.experiment].factor
    hybrid = sweep.experiment == "hybrid"
    default = HybridGains.force_limit_nm if hybrid else PIDGains.integral_limit_nm
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.axhspan(1.0 / factor, factor, color="0.92", zorder=0, label=f"within x{factor:g}")
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.axvline(default, color="k", ls=":", lw=0.8, label=f"default clamp {default:g} N m")
    ax.set_xlabel("clamp of the force term |K_F I|, N m" if hybrid
                  else "clamp of the integral term |Ki I|, N m")  # fmt: skip
    ax.set_ylabel("simulated / thesis")
    ax.set_title(f"{sweep.experiment} run, {len(sweep.seeds)} seed(s)", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    return ax.figure
