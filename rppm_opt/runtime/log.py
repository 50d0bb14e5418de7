"""The run log: pre-allocated in memory during the run, written at every stop.

One row per control cycle, one float64 column per logged quantity, allocated before the
run starts (thesis: data kept in pre-allocated memory and written at shutdown). Written as
Parquet (``log.parquet``, pandas-readable) plus ``summary.json``.

Columns (``j`` an actuated joint, ``w`` a present branch's wrist):
``t, compute_us, x, y, phi`` (FDS pose), ``x_d, y_d, phi_d`` (desired), ``x_true, y_true,
phi_true`` (simulator ground truth, NaN on hardware), ``q_j, qd_j, qdot_j, qdotd_j, tau_j,
v_j, q_true_j``, ``fx_w, fy_w`` (measured wrist force, global axes), ``cell_w_a, cell_w_b``
(the two cells, platform frame), ``fx_true_w, fy_true_w``, then the controller's extras.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["RunLog", "nanmax", "percentiles", "summarize"]


class RunLog:
    """A (capacity x columns) float64 table filled row by row.

    Args:
        robot: gives the actuated joints and the present branches.
        capacity: number of rows to allocate (cycles of the run).
        extras: names of the controller's extra columns.
    """

    def __init__(self, robot, capacity: int, extras: tuple[str, ...] = ()) -> None:
        self.joints = tuple(robot.actuated)
        self.wrists = tuple(f"w{j}" for j in robot.branches)
        cols: list[str] = ["t", "compute_us", "x", "y", "phi", "x_d", "y_d", "phi_d"]
        cols += ["x_true", "y_true", "phi_true"]
        self.groups: dict[str, slice] = {}

        def group(key: str, names: list[str]) -> None:
            self.groups[key] = slice(len(cols), len(cols) + len(names))
            cols.extend(names)

        for key in ("q", "qd", "qdot", "qdotd", "tau", "v", "q_true"):
            group(key, [f"{key}_{j}" for j in self.joints])
        group("f", [f"f{a}_{w}" for w in self.wrists for a in "xy"])
        group("cell", [f"cell_{w}_{a}" for w in self.wrists for a in "ab"])
        group("f_true", [f"f{a}_true_{w}" for w in self.wrists for a in "xy"])
        group("extras", list(extras))
        self.groups["pose"] = slice(2, 5)
        self.groups["pose_d"] = slice(5, 8)
        self.groups["pose_true"] = slice(8, 11)
        self.columns = tuple(cols)
        self.data = np.full((capacity, len(cols)), np.nan)
        self.rows = 0

    def column(self, name: str) -> np.ndarray:
        """The filled part of one column."""
        return self.data[: self.rows, self.columns.index(name)]

    def block(self, key: str) -> np.ndarray:
        """The filled part of a column group (``"q"``, ``"v"``, ``"f"``, ``"pose"``, ...)."""
        return self.data[: self.rows, self.groups[key]]

    def frame(self):
        """The filled rows as a pandas DataFrame."""
        import pandas as pd

        return pd.DataFrame(self.data[: self.rows], columns=list(self.columns))

    def write(self, out_dir: Path | str, summary: dict) -> dict[str, Path]:
        """Write ``log.parquet`` and ``summary.json`` to ``out_dir``; returns the paths."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"log": out / "log.parquet", "summary": out / "summary.json"}
        self.frame().to_parquet(paths["log"], index=False)
        paths["summary"].write_text(json.dumps(summary, indent=2, default=_jsonable))
        return paths


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def nanmax(a: np.ndarray, axis=None):
    """Largest finite value (a list along ``axis``); NaN (or ``[]``) when there is none."""
    a = np.asarray(a, dtype=float)
    if a.size == 0 or not np.isfinite(a).any():
        return float("nan") if axis is None else []
    r = np.nanmax(a, axis=axis)
    return float(r) if axis is None else r.tolist()


def percentiles(a: np.ndarray) -> dict[str, float]:
    """``{"p50", "p99", "max"}`` of the finite values of ``a`` (NaN when there are none)."""
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def summarize(log: RunLog, *, stop_reason: str, stop_detail: str, overruns: int, **extra) -> dict:
    """The run's figures of merit from its log (the thesis's Figures 3.3-3.16 quantities).

    Joint and pose errors are what the loop itself sees (desired vs sensed / FDS); the
    ``true_*`` entries compare the desired values with the simulator's ground truth.
    Wrist force = magnitude of the two cells' reading at a wrist.
    """
    e = log.block("qd") - log.block("q")
    pose_e = log.block("pose_d") - log.block("pose")
    true_e = log.block("pose_d") - log.block("pose_true")
    f = log.block("f").reshape(log.rows, len(log.wrists), 2)
    summary = {
        "stop_reason": stop_reason,
        "stop_detail": stop_detail,
        "cycles": int(log.rows),
        "duration_s": nanmax(log.column("t")),
        "max_joint_error_rad": nanmax(np.abs(e)),
        "max_joint_error_by_joint_rad": {
            j: nanmax(np.abs(e[:, k])) for k, j in enumerate(log.joints)
        },
        "max_position_error_m": nanmax(np.hypot(pose_e[:, 0], pose_e[:, 1])),
        "max_x_error_m": nanmax(np.abs(pose_e[:, 0])),
        "max_y_error_m": nanmax(np.abs(pose_e[:, 1])),
        "max_orientation_error_rad": nanmax(np.abs(pose_e[:, 2])),
        "max_wrist_force_n": nanmax(np.hypot(f[..., 0], f[..., 1])),
        "max_cell_force_n": nanmax(np.abs(log.block("cell"))),
        "max_voltage_v": nanmax(np.abs(log.block("v"))),
        "max_torque_nm": nanmax(np.abs(log.block("tau"))),
        "cycle_compute_us": percentiles(log.column("compute_us")),
        "overruns": int(overruns),
        "true_max_joint_error_rad": nanmax(np.abs(log.block("qd") - log.block("q_true"))),
        "true_max_position_error_m": nanmax(np.hypot(true_e[:, 0], true_e[:, 1])),
        "true_max_orientation_error_rad": nanmax(np.abs(true_e[:, 2])),
    }
    summary.update(extra)
    return summary
