"""The thesis's lab experiments as data: every figure it reports, where and when.

The thesis ran three experiments on the 6-bar of branches 1 and 2 along its test
trajectory (docs/reference.md sections 7 and 8), each reported as a handful of maxima with the
joint or wrist and the time at which they occur. This module is their one source:
:mod:`rppm_opt.studies.lab.calibrate` calibrates and validates the simulated machine against
them, and :data:`THESIS_PID` / :data:`THESIS_HYBRID` (the same figures keyed as a run's
summary) are what ``rppm-opt run`` and the tests print and compare beside a run.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "EXPERIMENTS",
    "QUANTITIES",
    "THESIS_HYBRID",
    "THESIS_PID",
    "Experiment",
    "ThesisFigure",
    "thesis_maxima",
]


@dataclass(frozen=True)
class ThesisFigure:
    """One maximum the thesis reports: its value, where and when (docs/reference.md section 8)."""

    quantity: str
    value: float
    at_s: float
    where: str
    unit: str


@dataclass(frozen=True)
class Experiment:
    """One of the thesis's experiments: layout, controller, machine variant, its figures."""

    name: str
    actuated: tuple[str, ...]
    controller: str
    coupled: bool
    figures: tuple[ThesisFigure, ...]
    role: str  # "calibration" or "validation"
    factor: float  # the agreement asked for: within [1/factor, factor] of the thesis


#: Each figure's unit and the key of the same maximum in a run's summary.
QUANTITIES = {
    "joint_error": ("rad", "max_joint_error_rad"),
    "voltage": ("V", "max_voltage_v"),
    "x_error": ("m", "max_x_error_m"),
    "y_error": ("m", "max_y_error_m"),
    "orientation_error": ("rad", "max_orientation_error_rad"),
    "wrist_force": ("N", "max_wrist_force_n"),
    "sensed_torque": ("N m", "max_sensed_torque_nm"),
}


def _experiment(name, actuated, controller, coupled, role, factor, figures) -> Experiment:
    """An :class:`Experiment` from ``figures = {quantity: (value, at_s, where)}``."""
    figs = tuple(ThesisFigure(q, v, t, w, QUANTITIES[q][0]) for q, (v, t, w) in figures.items())
    return Experiment(name, tuple(actuated.split()), controller, coupled, figs, role, factor)


#: The thesis's three experiments with every figure it reports (docs/reference.md section 8):
#: value, time of the maximum (s into the trajectory), joint or wrist.
EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        _experiment("actuators", "e1 s2 e2", "pid", False, "calibration", 1.5, {
            "joint_error": (0.02, 34.0, "e2"), "voltage": (4.4, 8.0, "e1"),
            "x_error": (0.003, 34.0, ""), "orientation_error": (0.025, 34.0, ""),
        }),
        _experiment("pid", "e1 s2 e2", "pid", True, "calibration", 1.5, {
            "joint_error": (0.025, 34.0, "e2"), "voltage": (4.0, 8.0, "e1"),
            "x_error": (0.0045, 34.0, ""), "y_error": (0.006, 58.0, ""),
            "orientation_error": (0.045, 57.0, ""), "wrist_force": (4.0, 41.0, "w2 x"),
        }),
        _experiment("hybrid", "s1 e1 s2 e2", "hybrid", True, "validation", 2.0, {
            "joint_error": (0.035, 46.0, "e2"), "voltage": (2.7, 59.0, "e1"),
            "x_error": (0.004, 50.0, ""), "y_error": (0.007, 58.0, ""),
            "orientation_error": (0.04, 45.0, ""), "wrist_force": (3.0, 58.0, "w1 x"),
            "sensed_torque": (0.52, 13.0, "e2"),
        }),
    )
}  # fmt: skip


def thesis_maxima(name: str) -> dict[str, float]:
    """The thesis's figures of experiment ``name`` keyed as a run's summary
    (``max_joint_error_rad``, ...)."""
    return {QUANTITIES[f.quantity][1]: f.value for f in EXPERIMENTS[name].figures}


#: The thesis's PID results on the 6-bar (e1, s2, e2), keyed as a run's summary.
THESIS_PID = thesis_maxima("pid")

#: The thesis's hybrid results on the 1-DOR 6-bar (s1, e1, s2, e2), keyed as a run's summary.
THESIS_HYBRID = thesis_maxima("hybrid")
