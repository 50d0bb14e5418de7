"""The thesis's Chapter 5 study as data: force capability at the thesis pose, four ways.

One place computes what the demo prints, the notebook shows and the tests check: the
capacities of Tables 5.1 and 5.2 (pure fx, pure fy and moment) for the non-redundant
layout (three shoulders), the pseudo-inverse and the p-norm BFGS (all six joints), each
beside the exact min-max value, and the joint torques versus load angle of Figures
5.3-5.7.

The thesis's moment figures are read off a sampled shading of the force polygon, so they
sit between two exact quantities that this module reports: the pure-moment capacity
(fx = fy = 0) and the largest |mz| anywhere in the capability set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from rppm_opt.errors import InvalidSettingError
from rppm_opt.models import RPPM, Pose
from rppm_opt.problems.capability import (
    capacity,
    capacity_scaling,
    max_moment,
    moment_capacity,
)
from rppm_opt.problems.distribution import distribute
from rppm_opt.problems.limits import torque_limits

__all__ = [
    "THESIS_POSE",
    "THESIS_TABLE",
    "THESIS_TAU_MAX",
    "CapacityRow",
    "chapter5_robots",
    "chapter5_rows",
    "method_capacity",
    "torques_vs_angle",
]

THESIS_POSE = Pose(0.25, 0.18, -np.pi / 12)
THESIS_TAU_MAX = 4.2

#: Tables 5.1 and 5.2: (quantity, method) -> the thesis's figure.
THESIS_TABLE: dict[tuple[str, str], float] = {
    ("fx", "nonredundant"): 34.7,
    ("fy", "nonredundant"): 36.8,
    ("mz", "nonredundant"): 5.54,
    ("fx", "pinv"): 63.5,
    ("fy", "pinv"): 74.9,
    ("mz", "pinv"): 7.68,
    ("fx", "pnorm_bfgs"): 76.1,
    ("fy", "pnorm_bfgs"): 83.3,
    ("mz", "pnorm_bfgs"): 8.86,
}

_DIRECTIONS = {"fx": (1.0, 0.0, 0.0), "fy": (0.0, 1.0, 0.0), "mz": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class CapacityRow:
    """One line of the side-by-side table.

    Attributes:
        quantity: ``"fx"``, ``"fy"`` (N) or ``"mz"`` (N m).
        method: ``"nonredundant"``, ``"pinv"``, ``"pnorm_bfgs"`` or ``"minmax"``.
        thesis: the thesis's figure (None where it gives none).
        value: rppm_opt's value of the same quantity by the same method.
        note: what the value is, where it is not the plain capacity.
    """

    quantity: str
    method: str
    thesis: float | None
    value: float
    note: str = ""

    @property
    def relative_difference(self) -> float | None:
        return None if self.thesis is None else self.value / self.thesis - 1.0


def chapter5_robots() -> tuple[RPPM, RPPM]:
    """The non-redundant layout (s1, s2, s3) and the thesis machine (all six joints)."""
    return RPPM(mechanism="8bar", actuated=("s1", "s2", "s3")), RPPM.thesis()


def method_capacity(A: np.ndarray, limits, direction, method: str, **kwargs) -> float:
    """Capacity along ``direction`` with a distribution method's torques for it.

    ``"nonredundant"`` and ``"pinv"`` use the thesis's scaling factors; ``"pnorm_bfgs"``
    scales the BFGS torques of the unit direction (the thesis's procedure); ``"minmax"``
    is the exact capacity of the wrench set.
    """
    if method in ("nonredundant", "pinv"):
        return capacity_scaling(A, limits, direction, method)
    if method == "minmax":
        return capacity(A, limits, direction)
    if method == "pnorm_bfgs":
        d = distribute(A, direction, limits, method="pnorm_bfgs", **kwargs)
        return 1.0 / d.max_ratio
    raise InvalidSettingError(
        f"unknown method {method!r}: choose 'nonredundant', 'pinv', 'minmax' or 'pnorm_bfgs'"
    )


def chapter5_rows(pose: Pose = THESIS_POSE, tau_max: float = THESIS_TAU_MAX) -> list[CapacityRow]:
    """Tables 5.1 and 5.2 recomputed, each thesis figure beside rppm_opt's value."""
    nonred, full = chapter5_robots()
    a3, a6 = nonred.wrench_matrix(pose), full.wrench_matrix(pose)
    rows: list[CapacityRow] = []
    for q in ("fx", "fy"):
        d = _DIRECTIONS[q]
        for method, a in (("nonredundant", a3), ("pinv", a6), ("pnorm_bfgs", a6)):
            rows.append(
                CapacityRow(
                    q, method, THESIS_TABLE[(q, method)], method_capacity(a, tau_max, d, method)
                )
            )
        rows.append(
            CapacityRow(
                q, "minmax", None, capacity(a6, tau_max, d), "exact capacity, all six joints"
            )
        )
    d = _DIRECTIONS["mz"]
    for method, a in (("nonredundant", a3), ("pinv", a6), ("pnorm_bfgs", a6)):
        rows.append(
            CapacityRow(
                "mz",
                method,
                THESIS_TABLE[("mz", method)],
                method_capacity(a, tau_max, d, method),
                "pure moment (fx = fy = 0)",
            )
        )
    rows.append(
        CapacityRow(
            "mz",
            "minmax",
            None,
            min(moment_capacity(a6, tau_max)),
            "exact pure moment, both senses, all six joints",
        )
    )
    for method, a in (("nonredundant", a3), ("pinv", a6), ("pnorm_bfgs", a6)):
        big = pinv_max_moment(a, tau_max) if method == "pinv" else min(max_moment(a, tau_max))
        rows.append(
            CapacityRow(
                "mz",
                method,
                THESIS_TABLE[("mz", method)],
                big,
                "largest |mz| anywhere in the method's capability set"
                + (" (exact set, as min-max)" if method == "pnorm_bfgs" else ""),
            )
        )
    return rows


def pinv_max_moment(A: np.ndarray, limits) -> float:
    """Largest |mz| (both senses) of a wrench whose pseudo-inverse torques are within limits.

    The pseudo-inverse's capability set is ``{w : lo <= A^+ w <= hi}``; its extreme moment
    is one LP per sense (HiGHS).
    """
    lim = torque_limits(limits, A.shape[1])
    p = np.linalg.pinv(A)
    out = []
    for sense in (1.0, -1.0):
        res = linprog(
            c=[0.0, 0.0, -sense],
            A_ub=np.vstack([p, -p]),
            b_ub=np.concatenate([lim.hi, -lim.lo]),
            bounds=[(None, None)] * 3,
            method="highs",
        )
        out.append(-res.fun)
    return float(min(out))


def torques_vs_angle(
    A: np.ndarray, limits, method: str, angles: np.ndarray, mz: float = 0.0, **kwargs
) -> tuple[np.ndarray, np.ndarray]:
    """Joint torques at the method's capacity along each load angle (thesis Figs 5.3-5.7).

    For each angle the force direction is (cos a, sin a) with moment ``mz`` scaled along;
    the wrench is the method's capacity times that direction and the torques are the
    method's torques for it, so at least one joint sits at its limit everywhere.

    Returns:
        ``(capacities (k,), torques (k, n))``.
    """
    lim = torque_limits(limits, A.shape[1])
    caps = np.empty(len(angles))
    taus = np.empty((len(angles), A.shape[1]))
    for k, a in enumerate(angles):
        d = np.array([np.cos(a), np.sin(a), mz][: A.shape[0]])
        # the thesis's procedure for every method: torques for the unit direction, scaled
        # until the most loaded joint reaches its limit (the torque ratio is homogeneous)
        unit = distribute(A, d, lim, method=method, **kwargs)
        caps[k] = 1.0 / unit.max_ratio
        taus[k] = caps[k] * unit.tau
    return caps, taus
