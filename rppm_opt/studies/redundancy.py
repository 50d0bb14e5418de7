"""What redundancy buys: the minimum times of several actuation layouts side by side.

:func:`compare_layouts` plans, for each layout preset (:data:`~rppm_opt.models.PRESETS`),
the time-optimal traversal of the thesis path without its pauses
(:func:`~rppm_opt.planning.plan_path`) and, when asked, the minimum-time point-to-point moves
of :func:`~rppm_opt.planning.default_moves` (:class:`~rppm_opt.planning.MovePlanner`), under
the same torque limits (and voltage range), and returns one table row per layout: the times,
the joints that saturate and for what share of the motion, and the plans' status. It is the
study behind the notebook on redundancy; its table is a :class:`pandas.DataFrame` (the
``studies`` extra).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rppm_opt.errors import RPPMError, require
from rppm_opt.models import RPPM
from rppm_opt.planning.drive_limits import TAU_MAX
from rppm_opt.planning.path import Path
from rppm_opt.planning.plan import Plan
from rppm_opt.planning.point_to_point import MovePlanner, default_moves
from rppm_opt.planning.time_optimal import plan_path

__all__ = ["compare_layouts"]


# ----------------------------------------------------------------------------- studies
def compare_layouts(
    presets: Sequence[str],
    *,
    grid: int = 200,
    moves: bool = True,
    limits: Any = TAU_MAX,
    voltage: Any = None,
    intervals: int = 16,
):
    """What redundancy buys: the minimum times of each layout, and which joints saturate.

    For every preset: the time-optimal traversal of the thesis path (without its pauses)
    and, with ``moves``, the minimum-time point-to-point moves of :func:`default_moves`.

    Returns:
        A :class:`pandas.DataFrame`, one row per preset: ``preset``, ``mechanism``,
        ``actuators``, ``dor``, ``path_s`` (thesis path time), ``path_saturating`` (joints
        at their limit, by share of the time they are), ``moves`` (how many),
        ``moves_s`` (total of the moves),
        ``move_saturating``, ``status``.
    """
    pd = require("pandas", "studies", "compare_layouts' table")
    rows = []
    for name in presets:
        robot = RPPM.preset(name)
        plan = plan_path(robot, Path.thesis(robot), grid=grid, limits=limits, voltage=voltage)
        row = {
            "preset": name,
            "mechanism": robot.mechanism,
            "actuators": " ".join(robot.actuated),
            "dor": robot.dor,
            "path_s": plan.duration,
            "path_saturating": _share(plan),
            "status": plan.status,
        }
        if moves:
            planner = MovePlanner(robot, limits=limits, voltage=voltage, intervals=intervals)
            total, sat = 0.0, []
            for a, b in default_moves(robot):
                try:
                    mp = planner.plan(a, b)
                except RPPMError as exc:
                    row["status"] = f"move not posed: {exc}"
                    continue
                total += mp.duration
                sat.append(_share(mp))
                if not mp.ok:
                    row["status"] = f"move {mp.status}"
            row["moves"] = len(sat)
            row["moves_s"] = total
            row["move_saturating"] = "; ".join(sat)
        rows.append(row)
    return pd.DataFrame(rows)


def _share(plan: Plan) -> str:
    """The joints at their limit, with the share of grid points where each is."""
    if not plan.ok:
        return ""
    counts: dict[str, int] = {}
    for sat in plan.saturated:
        for q in sat:
            counts[q] = counts.get(q, 0) + 1
    n = max(len(plan.saturated), 1)
    return ", ".join(
        f"{q} {100 * c / n:.0f}%" for q, c in sorted(counts.items(), key=lambda kv: -kv[1])
    )
