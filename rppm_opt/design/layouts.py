"""Actuation layouts ranked by their optimised capability.

:func:`rank_actuation` enumerates every choice of ``k`` actuated joints out of the six
shoulders and elbows of the 8-bar (the thesis presets among them), in the given working
modes (or all eight), optimises the geometry of each with :func:`optimize_geometry` and
ranks them by the optimised objective (best first).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

from rppm_opt.design.optimize import DesignResult, optimize_geometry
from rppm_opt.errors import InvalidSettingError, LayoutError, RPPMError
from rppm_opt.models import PRESETS, RPPM

__all__ = ["JOINTS", "LayoutRank", "layouts", "rank_actuation"]

#: The actuable joints of the 8-bar, in the thesis's column order.
JOINTS = ("s1", "s2", "s3", "e1", "e2", "e3")


@dataclass(frozen=True)
class LayoutRank:
    """One layout's design.

    Attributes:
        actuated, modes: The layout.
        preset: Its thesis preset name, if it is one.
        result: The design (``None`` when the layout could not be built).
        error: Why not (empty otherwise).
    """

    actuated: tuple[str, ...]
    modes: tuple[int, ...]
    preset: str
    result: DesignResult | None
    error: str = ""

    @property
    def before(self) -> float:
        return float("nan") if self.result is None else self.result.before

    @property
    def after(self) -> float:
        return float("nan") if self.result is None else self.result.objective


def _preset_name(actuated: tuple[str, ...]) -> str:
    for name, p in PRESETS.items():
        if p.mechanism == "8bar" and set(p.actuated) == set(actuated):
            return name
    return ""


def layouts(k: int, modes: Any = (-1, -1, -1)) -> list[tuple[tuple[str, ...], tuple[int, ...]]]:
    """Every ``(actuated, modes)`` with ``k`` of the six joints; ``modes="all"``: all eight."""
    if isinstance(k, bool) or not isinstance(k, int) or not 3 <= k <= 6:
        raise InvalidSettingError(f"the 8-bar takes 3 to 6 actuators, got k = {k!r}")
    if isinstance(modes, str) and modes == "all":
        mode_sets = list(itertools.product((-1, 1), repeat=3))
    else:
        mode_sets = [tuple(int(m) for m in modes)]
    return [(a, m) for a in itertools.combinations(JOINTS, k) for m in mode_sets]


def rank_actuation(k: int, modes: Any = (-1, -1, -1), objective: str = "worst_force",
                   **kwargs: Any) -> list[LayoutRank]:  # fmt: skip
    """Optimise and rank every 8-bar layout with ``k`` actuators (best first).

    Args:
        k: Number of actuators (3 to 6).
        modes: Working modes of the three branches, or ``"all"`` (each layout in all eight).
        objective: As :func:`optimize_geometry` (``"min_torque"`` ranks smallest first).
        **kwargs: Passed to :func:`optimize_geometry` (region, tau_max, bounds, ...).

    Layouts whose design does not end ``"optimal"`` rank last, with their status.
    """
    out = []
    for actuated, m in layouts(k, modes):
        try:
            robot = RPPM("8bar", actuated=actuated, modes=m)
            res = optimize_geometry(robot, objective=objective, **kwargs)
            out.append(LayoutRank(actuated, m, _preset_name(actuated), res))
        except (LayoutError, RPPMError) as exc:
            out.append(LayoutRank(actuated, m, _preset_name(actuated), None, str(exc)))
    sign = 1.0 if objective == "min_torque" else -1.0

    def key(r: LayoutRank):
        ok = r.result is not None and r.result.ok
        return (not ok, sign * r.after if ok else 0.0)

    return sorted(out, key=key)
