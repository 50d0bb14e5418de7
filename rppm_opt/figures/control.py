"""Figures of the controllers' comparison (:mod:`rppm_opt.studies.controllers`), matplotlib.

- :func:`plot_errors`: the platform's position and orientation error against time, one line
  per controller (the loop's own FDS pose, or the simulator's true pose);
- :func:`plot_torque_limits`: every drive's command against time with its limit;
- :func:`plot_preload`: the distributed torques of one joint with and without the internal
  preload near the zero crossings of the unpreloaded law (where a gear would cross its dead
  zone), with the preload's floor;
- :func:`plot_comparison`: the comparison table's settled errors as grouped bars.

Each takes run logs (pandas DataFrames, ``run.log``) or the study's rows and returns the
figure.
"""

from __future__ import annotations

import numpy as np

from rppm_opt.errors import InvalidInputError, require

plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

__all__ = ["plot_comparison", "plot_errors", "plot_preload", "plot_torque_limits"]


def _joints(log) -> list[str]:
    return [c[4:] for c in log.columns if c.startswith("tau_") and c[4:6] in
            ("s1", "e1", "s2", "e2", "s3", "e3") and len(c) == 6]  # fmt: skip


def plot_errors(logs: dict, true_pose: bool = False):
    """Position error (mm) and orientation error (mrad) against time, one line per log.

    Args:
        logs: ``{label: run log}``.
        true_pose: against the simulator's true pose instead of the loop's FDS pose.
    """
    if not logs:
        raise InvalidInputError("plot_errors needs at least one run log")
    sfx = "_true" if true_pose else ""
    fig, (a, b) = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True)
    for label, log in logs.items():
        ex, ey = log["x_d"] - log[f"x{sfx}"], log["y_d"] - log[f"y{sfx}"]
        a.plot(log.t, 1e3 * np.hypot(ex, ey), lw=0.8, label=label)
        b.plot(log.t, 1e3 * (log["phi_d"] - log[f"phi{sfx}"]), lw=0.8, label=label)
    which = "true" if true_pose else "FDS"
    a.set_ylabel(f"position error, {which} (mm)")
    b.set_ylabel(f"orientation error, {which} (mrad)")
    b.set_xlabel("t (s)")
    a.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def plot_torque_limits(log, limit: float = 4.2, title: str = ""):
    """Each drive's commanded torque (output shaft) against time, with ``+-limit``."""
    joints = _joints(log)
    fig, ax = plt.subplots(figsize=(11, 3.5))
    for j in joints:
        ax.plot(log.t, log[f"tau_{j}"], lw=0.8, label=j)
    for s in (1, -1):
        ax.axhline(s * limit, color="k", ls="--", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("drive command (N m)")
    ax.set_title(title or f"drive commands and the +-{limit:g} N m limit")
    ax.legend(loc="best", fontsize=8, ncol=len(joints))
    fig.tight_layout()
    return fig


def plot_preload(log_plain, log_preload, tau_min: float, joint: str | None = None,
                 window_s: float = 1.0):  # fmt: skip
    """A joint's distributed torque without and with the preload around the first zero
    crossing of the unpreloaded torque after motion starts (``window_s`` either side).

    ``joint``: the joint (default: the one whose unpreloaded torque crosses zero most often).
    The logs are a ``"ctc"`` and a ``"preload"`` run (their ``tau_dist_<joint>`` columns).
    """
    joints = [c[9:] for c in log_plain.columns if c.startswith("tau_dist_")]
    joints = [j for j in joints if np.isfinite(log_plain[f"tau_dist_{j}"]).any()]
    if not joints:
        raise InvalidInputError("the first log has no tau_dist columns (not a ctc run)")

    def crossings(j):
        v = np.asarray(log_plain[f"tau_dist_{j}"])
        return np.flatnonzero(np.sign(v[1:]) * np.sign(v[:-1]) < 0)

    if joint is None:
        joint = max(joints, key=lambda j: crossings(j).size)
    t = np.asarray(log_plain.t)
    cross = crossings(joint)
    cross = cross[t[cross] > 1.0]
    tc = float(t[cross[0]]) if cross.size else float(t[len(t) // 2])
    fig, ax = plt.subplots(figsize=(11, 3.5))
    for log, label in ((log_plain, "ctc"), (log_preload, "preload")):
        m = (log.t > tc - window_s) & (log.t < tc + window_s)
        ax.plot(log.t[m], log[f"tau_dist_{joint}"][m], lw=1.0, label=label)
    ax.axhline(0.0, color="k", lw=0.6)
    for s in (1, -1):
        ax.axhline(s * tau_min, color="C3", ls=":", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"{joint} distributed torque (N m)")
    ax.set_title(f"{joint} near a zero crossing: the preload keeps it >= {tau_min:g} N m off zero")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def plot_comparison(rows, key: str = "settled_orientation_error_rad", speeds=None):
    """The comparison's ``key`` as grouped bars: one group per (layout, speed), one bar per
    controller (rows of :func:`~rppm_opt.studies.controllers.controller_comparison`)."""
    rows = [r for r in rows if r.get(key) is not None and r.get("stop") != "not_applicable"]
    if speeds is not None:
        rows = [r for r in rows if r["speed"] in speeds]
    if not rows:
        raise InvalidInputError(f"no rows with {key!r}")
    groups = sorted({(r["layout"], r["speed"]) for r in rows})
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    width = 0.8 / len(ctrls)
    fig, ax = plt.subplots(figsize=(11, 4))
    for i, c in enumerate(ctrls):
        vals = []
        for g in groups:
            v = [r[key] for r in rows if (r["layout"], r["speed"]) == g and r["controller"] == c]
            vals.append(v[0] if v else np.nan)
        ax.bar(np.arange(len(groups)) + i * width, vals, width, label=c)
    ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2)
    ax.set_xticklabels([f"{lay}\n{s:g}x" for lay, s in groups], fontsize=8)
    ax.set_ylabel(key)
    ax.set_yscale("log")
    ax.legend(loc="best", fontsize=8, ncol=4)
    fig.tight_layout()
    return fig
