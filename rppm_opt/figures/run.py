"""Figures of a run, like the thesis's Figures 3.3-3.16 (matplotlib).

Each function takes a run log (a pandas DataFrame, ``run.log``) and returns the figure;
:func:`plot_run` writes them all as PNG files.
"""

from __future__ import annotations

from pathlib import Path

from rppm_opt.errors import require

plt = require("matplotlib.pyplot", "figures", "rppm_opt's figures (rppm_opt.figures)")

__all__ = [
    "plot_hybrid",
    "plot_joints",
    "plot_pose",
    "plot_run",
    "plot_voltages",
    "plot_wrist_forces",
]


def _joints(log) -> list[str]:
    return [c[2:] for c in log.columns if c.startswith("q_") and not c.startswith("q_true")]


def plot_joints(log):
    """Desired vs sensed angle of each actuated joint, and the error (Figs. 3.3-3.8)."""
    joints = _joints(log)
    fig, axes = plt.subplots(len(joints), 2, figsize=(11, 2.2 * len(joints)), squeeze=False)
    for k, j in enumerate(joints):
        a, b = axes[k]
        a.plot(log.t, log[f"qd_{j}"], label="desired")
        a.plot(log.t, log[f"q_{j}"], "--", label="sensed")
        a.set_ylabel(f"{j} (rad)")
        b.plot(log.t, log[f"qd_{j}"] - log[f"q_{j}"], color="C3")
        b.set_ylabel(f"{j} error (rad)")
    axes[0, 0].legend(loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def plot_voltages(log):
    """Motor voltage of each actuated joint (Figs. 3.9-3.11)."""
    fig, ax = plt.subplots(figsize=(11, 3.5))
    for j in _joints(log):
        ax.plot(log.t, log[f"v_{j}"], label=j)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("voltage (V)")
    ax.legend(loc="best")
    fig.tight_layout()
    return fig


def plot_pose(log):
    """Platform x, y, phi: desired, FDS and (simulator) true (Figs. 3.12-3.14)."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    for ax, c, unit in zip(axes, ("x", "y", "phi"), ("m", "m", "rad"), strict=True):
        ax.plot(log.t, log[f"{c}_d"], label="desired")
        ax.plot(log.t, log[c], "--", label="FDS")
        if log[f"{c}_true"].notna().any():
            ax.plot(log.t, log[f"{c}_true"], ":", label="true (sim)")
        ax.set_ylabel(f"{c} ({unit})")
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def plot_wrist_forces(log):
    """Measured wrist forces, global x and y, per wrist (Figs. 3.15-3.16)."""
    wrists = sorted({c.split("_")[1] for c in log.columns if c.startswith("fx_w")})
    fig, axes = plt.subplots(len(wrists), 1, figsize=(11, 2.5 * len(wrists)), squeeze=False)
    for ax, w in zip(axes[:, 0], wrists, strict=True):
        ax.plot(log.t, log[f"fx_{w}"], label="fx")
        ax.plot(log.t, log[f"fy_{w}"], label="fy")
        ax.set_ylabel(f"{w} force (N)")
        ax.legend(loc="best")
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def _joint_plot(log, joints, kind: str, ylabel: str, title: str, limit=None):
    fig, ax = plt.subplots(figsize=(10, 4))
    for j in joints:
        ax.plot(log.t, log[f"{kind}_{j}"], label=j)
    if limit is not None:
        for s in (1, -1):
            ax.axhline(s * limit, color="k", ls="--", lw=1)
        ax.text(log.t.iloc[0], limit * 0.93, f"limit +-{limit:g} N m", va="top")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="best", ncol=len(joints))
    fig.tight_layout()
    return fig


def plot_hybrid(log, limit: float | None = None) -> dict:
    """The figures of a hybrid (force-controlled) run, by name.

    - ``hybrid_sensed_torques``: joint torques sensed through the wrist cells (like thesis
      Figure 3.24);
    - ``hybrid_distribution``: the distribution's torques per cycle against the torque limit
      ``limit`` (N m, drawn when given), with the pseudo-inverse's peak for comparison;
    - ``hybrid_wrench``: the platform wrench the cells measure against the requested one.

    Args:
        log: The run log of a :class:`~rppm_opt.runtime.control.hybrid.HybridController` run.
        limit: The symmetric torque limit to draw, N m.

    Returns:
        ``{name: matplotlib Figure}``.
    """
    joints = _joints(log)
    figures = {
        "hybrid_sensed_torques": _joint_plot(
            log, joints, "tau_sensed", "sensed torque (N m)",
            "Joint torques sensed through the wrist cells (cf. thesis Fig. 3.24)",
        ),
        "hybrid_distribution": _joint_plot(
            log, joints, "tau_des", "tau_des (N m)",
            "Min-max distribution of the held load, per cycle, against the limits", limit,
        ),
    }  # fmt: skip
    ax = figures["hybrid_distribution"].axes[0]
    ax.plot(log.t, log.pinv_peak_nm, "k:", label="pinv peak |tau|")
    ax.legend(loc="best", ncol=len(joints) + 1)
    fig, axes = plt.subplots(3, 1, figsize=(10, 6), sharex=True)
    for a, c, unit in zip(axes, ("fx", "fy", "mz"), ("N", "N", "N m"), strict=True):
        a.plot(log.t, log[f"wrench_m_{c}"], label="measured (cells)")
        a.plot(log.t, log[f"wrench_d_{c}"], "--", label="requested")
        a.set_ylabel(f"{c} ({unit})")
    axes[0].legend(loc="best")
    axes[0].set_title("Platform wrench of the branches: measured vs requested (-load)")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    figures["hybrid_wrench"] = fig
    return figures


def plot_run(run, out_dir: Path | str) -> list[Path]:
    """Write joints.png, voltages.png, pose.png and wrist_forces.png; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log = run.log if hasattr(run, "log") else run
    paths = []
    for name, fn in (
        ("joints", plot_joints),
        ("voltages", plot_voltages),
        ("pose", plot_pose),
        ("wrist_forces", plot_wrist_forces),
    ):
        fig = fn(log)
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
