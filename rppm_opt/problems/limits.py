"""Joint torque limits: one normal form for the three ways a user can state them.

A layout with ``n`` actuated joints accepts

- a scalar ``t``: every joint in ``[-t, t]``;
- a list or 1-D array of ``n`` values ``t_i``: joint ``i`` in ``[-t_i, t_i]``;
- a ``(lower, upper)`` tuple, each a scalar or ``n`` values, or a ``(2, n)`` array:
  joint ``i`` in ``[lower_i, upper_i]``.

With ``n == 2`` a tuple of two numbers is read as per-joint symmetric limits; pass a
``(2, n)`` array or :meth:`TorqueLimits.from_bounds` for a scalar ``(lower, upper)`` pair.

Everything downstream works with :class:`TorqueLimits` (arrays ``lo`` and ``hi``). Its
:meth:`TorqueLimits.ratio` is the gauge (Minkowski functional) of the box,

    ratio(tau) = min {s >= 0 : s * lo <= tau <= s * hi} = max_i max(tau_i / hi_i, tau_i / lo_i),

which is ``max_i |tau_i| / t_i`` for symmetric limits: the "largest torque ratio" that the
min-max distribution minimises. It needs ``lo <= 0 <= hi`` (zero torque allowed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from rppm_opt.errors import TorqueLimitError

__all__ = ["TorqueLimits", "torque_limits"]


@dataclass(frozen=True, eq=False)
class TorqueLimits:
    """Box ``lo <= tau <= hi`` of joint torques (N m), one entry per actuated joint.

    Attributes:
        lo: Lower bounds, shape ``(n,)``.
        hi: Upper bounds, shape ``(n,)``.
    """

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        lo = _numeric(self.lo, "lower").reshape(-1) + 0.0  # + 0.0 turns -0.0 into 0.0
        hi = _numeric(self.hi, "upper").reshape(-1) + 0.0
        if lo.shape != hi.shape:
            raise TorqueLimitError(
                f"lower and upper torque limits differ in length: {lo.size} vs {hi.size}"
            )
        bad = ~(np.isfinite(lo) & np.isfinite(hi))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise TorqueLimitError(f"torque limit of joint {i} is not finite: [{lo[i]}, {hi[i]}]")
        inverted = lo > hi
        if inverted.any():
            i = int(np.flatnonzero(inverted)[0])
            raise TorqueLimitError(
                f"torque limits of joint {i} are inverted: lower {lo[i]} > upper {hi[i]}"
            )
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @classmethod
    def from_bounds(cls, lower: Any, upper: Any, n: int) -> TorqueLimits:
        """Limits from a lower and an upper bound, each a scalar or ``n`` values."""
        return cls(_per_joint(lower, n, "lower"), _per_joint(upper, n, "upper"))

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.lo.size

    @property
    def centre(self) -> np.ndarray:
        """Mid-point of each joint's range, ``(lo + hi) / 2``."""
        return 0.5 * (self.lo + self.hi)

    @property
    def half_range(self) -> np.ndarray:
        """Half-width of each joint's range, ``(hi - lo) / 2``."""
        return 0.5 * (self.hi - self.lo)

    @property
    def symmetric(self) -> bool:
        """True when every joint's range is ``[-t_i, t_i]``."""
        return bool(np.array_equal(self.lo, -self.hi))

    @property
    def contains_zero(self) -> bool:
        """True when zero torque is within every joint's range."""
        return bool(np.all(self.lo <= 0.0) and np.all(self.hi >= 0.0))

    @property
    def magnitude(self) -> np.ndarray:
        """Largest torque magnitude of each joint, ``max(|lo_i|, |hi_i|)``."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def require_zero(self) -> None:
        """Raise :class:`TorqueLimitError` unless ``lo <= 0 <= hi`` for every joint."""
        if not self.contains_zero:
            i = int(np.flatnonzero((self.lo > 0.0) | (self.hi < 0.0))[0])
            raise TorqueLimitError(
                f"torque ratios need zero torque within the limits; joint {i} has "
                f"[{self.lo[i]}, {self.hi[i]}]"
            )

    def ratio(self, tau: np.ndarray) -> float:
        """Gauge of the box at ``tau``: the smallest ``s >= 0`` with ``s lo <= tau <= s hi``.

        Args:
            tau: Joint torques, shape ``(n,)``.

        Returns:
            ``max_i |tau_i| / limit_i`` where the limit is ``hi_i`` for a positive torque and
            ``-lo_i`` for a negative one; ``inf`` if a joint with a zero limit on that side
            carries torque.
        """
        return float(np.max(self.ratios(tau), initial=0.0))

    def ratio_symbolic(self, tau: ca.SX) -> ca.SX:
        """:meth:`ratio` of a symbolic ``tau`` (CasADi SX, for a compiled cycle): the same
        gauge, ``inf`` on the side of a zero limit, 0 for a zero torque."""
        ratio = ca.SX(0.0)
        for k, (lo, hi) in enumerate(zip(self.lo.tolist(), self.hi.tolist(), strict=True)):
            t = tau[k]
            up = ca.fabs(t) / hi if hi > 0.0 else ca.SX(np.inf)
            down = ca.fabs(t) / -lo if -lo > 0.0 else ca.SX(np.inf)
            ratio = ca.fmax(ratio, ca.if_else(t == 0, 0.0, ca.if_else(t > 0, up, down)))
        return ratio

    def ratios(self, tau: np.ndarray) -> np.ndarray:
        """Per-joint torque ratios whose maximum is :meth:`ratio`."""
        tau = np.asarray(tau, dtype=float)
        limit = np.where(tau > 0.0, self.hi, -self.lo)
        positive = limit > 0.0
        with np.errstate(over="ignore"):
            r = np.abs(tau) / np.where(positive, limit, 1.0)
        # a torque on the side of a zero limit is infinitely far outside the box
        return np.where(tau == 0.0, 0.0, np.where(positive, r, np.inf))

    def at_limit(self, tau: np.ndarray, scale: float = 1.0, rtol: float = 1e-7) -> np.ndarray:
        """Indices of joints whose torque is at ``scale`` times a bound (within ``rtol``)."""
        tau = np.asarray(tau, dtype=float)
        tol = rtol * max(float(np.max(np.abs(tau), initial=0.0)), 1e-300)
        upper = (self.hi > 0.0) & (np.abs(tau - scale * self.hi) <= tol)
        lower = (self.lo < 0.0) & (np.abs(tau - scale * self.lo) <= tol)
        return np.flatnonzero(upper | lower)


def _numeric(value: Any, what: str) -> np.ndarray:
    if isinstance(value, (str, bytes)) or value is None:
        raise TorqueLimitError(f"{what} torque limits must be numbers, got {value!r}")
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TorqueLimitError(f"{what} torque limits are not numeric: {value!r}") from exc


def _per_joint(value: Any, n: int, what: str) -> np.ndarray:
    arr = _numeric(value, what)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise TorqueLimitError(
            f"{what} torque limits must be a scalar or {n} values (one per actuated joint), "
            f"got shape {arr.shape}"
        )
    return arr.copy()


def torque_limits(limits: Any, n: int) -> TorqueLimits:
    """Normalise user torque limits for ``n`` joints (see the module docstring).

    Args:
        limits: A :class:`TorqueLimits`, a scalar, ``n`` values, a ``(lower, upper)`` pair
            or a ``(2, n)`` array.
        n: Number of actuated joints (columns of the wrench matrix).

    Returns:
        The limits as a :class:`TorqueLimits` of length ``n``.

    Raises:
        TorqueLimitError: A negative symmetric limit, a non-finite value, an inverted pair
            or a length that does not match ``n``.
    """
    if isinstance(limits, TorqueLimits):
        if limits.n != n:
            raise TorqueLimitError(f"torque limits are for {limits.n} joints, need {n}")
        return limits
    if (
        isinstance(limits, tuple)
        and len(limits) == 2
        and (n != 2 or any(np.ndim(x) > 0 for x in limits))
    ):
        return TorqueLimits.from_bounds(limits[0], limits[1], n)
    arr = _numeric(limits, "the")
    if arr.ndim == 2:
        if arr.shape != (2, n):
            raise TorqueLimitError(
                f"a torque limit array must have shape (2, {n}) (lower; upper), got {arr.shape}"
            )
        return TorqueLimits(arr[0], arr[1])
    t = _per_joint(arr, n, "symmetric")
    if np.isnan(t).any():
        raise TorqueLimitError(f"torque limit is NaN: {t.tolist()}")
    if np.isinf(t).any():
        raise TorqueLimitError(f"torque limit is not finite: {t.tolist()}")
    if (t < 0.0).any():
        i = int(np.flatnonzero(t < 0.0)[0])
        raise TorqueLimitError(
            f"symmetric torque limit of joint {i} is negative ({t[i]}); give a magnitude, "
            "or a (lower, upper) pair"
        )
    return TorqueLimits(-t, t)
