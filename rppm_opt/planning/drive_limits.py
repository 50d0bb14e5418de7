"""The drives' limits a plan keeps: torque limits with friction, the voltage range, checks.

:data:`TAU_MAX` is the thesis's torque limit and :func:`voltage_range` the amplifiers' range
through the motor law (:class:`~rppm_opt.models.drives.MotorLaw`). The planners' shared
helpers live here: the limits on the distributed torques under the drive convention of the
dynamics (the command ``(tau + tau_f) / eta`` within the limits, Coulomb friction at its
worst sign), the checks of a boundary pose (reach, singularity margin, joint travel), and
the exact measures on the wrench zonotope that :mod:`rppm_opt.planning.plan` and the
planners use: :func:`min_max_ratio` (the min-max torque ratio of each wrench, closed form
and batched), :func:`required_voltage` (the smallest voltage range at which a wrench is
reachable) and the joints at their limit at each grid point.
"""

from __future__ import annotations

import numpy as np

from rppm_opt.errors import (
    InvalidSettingError,
    PlanningError,
    SingularPoseError,
    UnreachablePoseError,
)
from rppm_opt.models.drives import DCMotor, MotorLaw
from rppm_opt.models.joint_limits import JointLimits
from rppm_opt.planning.path import _pose3, _real
from rppm_opt.problems.capability import zonotope_batch
from rppm_opt.problems.limits import TorqueLimits, torque_limits
from rppm_opt.problems.topp import (
    VoltageRange,
)

__all__ = ["voltage_range"]

#: The thesis's torque limit, N m (Chapter 5).
TAU_MAX = 4.2


#: Smallest inverse condition of the wrench matrix at a move's start and goal.
PARALLEL_MARGIN = 1e-3


# ----------------------------------------------------------------------------- helpers
def _dynamics(robot, params=None):
    """The robot's dynamics with ``params`` (built once per parameter set by the robot)."""
    return robot.dynamics(params)


def voltage_range(robot, voltage, motor: DCMotor | None = None) -> VoltageRange | None:
    """The amplifiers' range: ``None``, a limit in volts (motor law of ``motor``, the
    regular 3557 by default) or a :class:`VoltageRange`."""
    if voltage is None or voltage is False:
        return None
    if isinstance(voltage, VoltageRange):
        return voltage
    law = MotorLaw.of(motor or DCMotor.regular())
    limit = 12.0 if voltage is True else _real(voltage, "the voltage range (V)")
    if not limit > 0:
        raise InvalidSettingError(f"the voltage range must be positive, got {voltage!r} V")
    return VoltageRange.uniform(law.volts_per_rad_s, law.volts_per_nm, limit, len(robot.actuated))


def _plan_limits(robot, limits, dyn, friction: bool) -> tuple[TorqueLimits, np.ndarray]:
    """Limits on the distributed torques: the drive convention of the dynamics.

    ``Dynamics.drive_limits``: the command ``(tau + tau_f) / eta`` within ``limits`` with
    the Coulomb friction at its worst sign (viscous friction enters the solvers, which know
    the rates); without ``friction`` an ideal drive (``tau`` within ``limits``).
    """
    lim = torque_limits(limits, len(robot.actuated))
    if not friction:
        return lim, np.zeros(lim.n)
    fc = dyn.drive_coulomb
    lo, hi = dyn.drive_limits(lim.lo, lim.hi)
    if np.any(lo > 0) or np.any(hi < 0):
        i = int(np.flatnonzero((lo > 0) | (hi < 0))[0])
        raise PlanningError(
            f"the torque limits of {robot.actuated[i]} ({lim.lo[i]}, {lim.hi[i]}) N m, times "
            f"the gear efficiency {dyn.efficiency[i]:g}, do not exceed its drive's Coulomb "
            f"friction {fc[i]} N m"
        )
    return TorqueLimits(lo, hi), fc


def _drive_voltage(vr: VoltageRange | None, dyn, friction: bool) -> VoltageRange | None:
    """The voltage range on the distributed torques under the drive convention.

    ``V = k_v qdot + k_t (tau + F_c sgn(qdot) + b qdot) / eta``: the viscous share is
    linear in the rate (folded into ``k_v``), the Coulomb share is taken off the range.
    """
    if vr is None or not friction:
        return vr
    eta, fc, bv = dyn.efficiency, dyn.drive_coulomb, dyn.drive_viscous
    kt = vr.volts_per_nm / eta
    return VoltageRange(vr.volts_per_rad_s + kt * bv, kt, vr.limit - float(np.max(kt * fc)))


def _scale(lim: TorqueLimits, f: float) -> TorqueLimits:
    c = lim.centre
    return TorqueLimits(c + (lim.lo - c) * f, c + (lim.hi - c) * f)


def _check_pose(robot, pose, what: str, min_sine: float, travel: JointLimits | None) -> None:
    """Reach, singularity and joint travel of a boundary pose, as named errors."""
    p = _pose3(pose, what)
    try:
        robot.wrench_matrix(p)
        cond = robot.conditioning(p)
    except (UnreachablePoseError, SingularPoseError) as exc:
        raise type(exc)(f"{what}: {exc}") from None
    if cond.branch_sine < min_sine:
        raise SingularPoseError(
            f"{what} {tuple(np.round(p, 4).tolist())} is within the singularity margin: "
            f"smallest branch |sin t2| = {cond.branch_sine:.3g} < {min_sine:g}"
        )
    if cond.inverse_condition < PARALLEL_MARGIN:
        raise SingularPoseError(
            f"{what} {tuple(np.round(p, 4).tolist())} is at a parallel singularity of this "
            f"layout: the wrench matrix's inverse condition is {cond.inverse_condition:.3g} "
            f"< {PARALLEL_MARGIN:g}"
        )
    if travel is not None:
        bad = travel.first_violation(robot.ik(p))
        if bad:
            raise PlanningError(
                f"{what} {tuple(np.round(p, 4).tolist())} is outside the joint travel: {bad}"
            )


def min_max_ratio(A: np.ndarray, W: np.ndarray, lim: TorqueLimits):
    """Min-max torque ratio of each wrench ``W[k]`` on ``A[k]`` and the facet attaining it.

    The gauge of the exact wrench zonotope (closed form, batched): equal to the optimum of
    the min-max LP ``min max_i ratio_i(tau)`` s.t. ``A tau = w``. ``inf`` at a degenerate
    (rank-deficient) matrix.
    """
    Z = zonotope_batch(A, lim, compiled=True)
    nw = np.einsum("nkm,nm->nk", Z.normals, W)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(Z.valid & (Z.offsets > 0), nw / Z.offsets, -np.inf)
    facet = np.argmax(r, axis=1)
    ratio = np.maximum(r[np.arange(len(W)), facet], 0.0)
    return np.where(Z.ok, ratio, np.inf), facet, Z


def required_voltage(Z, W, lim: TorqueLimits, voltage: VoltageRange, rates, ratio=None,
                     iterations=40):  # fmt: skip
    """Smallest voltage range at which each wrench ``W[k]`` is reachable (bisection).

    The torques allowed at range ``V`` form the box of :func:`torque_box`; the wrench is
    reachable when it satisfies every facet of that box's zonotope (the facet normals of
    ``Z``, offsets recomputed for the box). Where the torque limits alone fall short (min-max
    ratio ``ratio[k] > 1``) they are widened by that ratio, so that the voltage's own share
    is measured.
    """
    N = len(W)
    widen = np.ones(N) if ratio is None else np.maximum(np.nan_to_num(ratio, posinf=1.0), 1.0)
    c = lim.centre
    lim_lo = c + (lim.lo - c) * widen[:, None]
    lim_hi = c + (lim.hi - c) * widen[:, None]
    proj = Z.normals @ Z.matrices
    nw = np.einsum("nkm,nm->nk", Z.normals, W)
    tol = 1e-9 * np.maximum(np.abs(Z.offsets), 1e-9)

    def inside(vmax):
        lo, hi = _box(vmax)
        empty = np.any(lo > hi, axis=1)
        h = np.sum(np.maximum(hi[:, None, :] * proj, lo[:, None, :] * proj), axis=-1)
        ok = np.all(~Z.valid | (nw <= h + tol), axis=1)
        return ok & ~empty

    def _box(vmax):
        v = vmax[:, None]
        emf = voltage.volts_per_rad_s * rates
        lo = np.maximum(lim_lo, (-v - emf) / voltage.volts_per_nm)
        hi = np.minimum(lim_hi, (v - emf) / voltage.volts_per_nm)
        return lo, hi

    hi_v = np.full(N, 1e4)
    lo_v = np.zeros(N)
    reach = inside(hi_v)
    for _ in range(iterations):
        mid = 0.5 * (lo_v + hi_v)
        ok = inside(mid)
        hi_v = np.where(ok, mid, hi_v)
        lo_v = np.where(ok, lo_v, mid)
    return np.where(reach, hi_v, np.inf)


def _saturation(robot, A: np.ndarray, W: np.ndarray, lim: TorqueLimits):
    """Min-max torque ratio and the joints at their limit, per grid point."""
    ratios, facet, Z = min_max_ratio(A, W, lim)
    N = len(W)
    normal = Z.normals[np.arange(N), facet]
    proj = np.einsum("nm,nmj->nj", normal, Z.matrices)
    tol = 1e-10 * np.linalg.norm(Z.matrices, axis=1)
    at = (np.abs(proj) > tol) & (ratios >= 0.999)[:, None] & np.isfinite(ratios)[:, None]
    sat = tuple(tuple(robot.actuated[j] for j in np.flatnonzero(row)) for row in at)
    return ratios, sat
