"""Calibrations between the machine's raw signals and physical quantities.

Each calibration is a small frozen object with a forward and an inverse map, vectorised
over axes or channels:

- :class:`EncoderCalibration`: quadrature encoder counts <-> output-shaft joint angle.
  HEDS-5540: 512 counts per motor revolution, x4 quadrature, x134 gearhead = 274,432 counts
  per output revolution (2.289e-5 rad per count). The encoders are incremental, so the
  count at joint angle zero (the homing offset) is found by homing at every power-up.
- :class:`LoadCellCalibration`: A/D counts <-> conditioner volts <-> newtons. MLP-25 cells
  with a conditioner giving 0.75 V per 10 N (0 N = 0 V) that saturates at +-8 V (+-106.7 N),
  read by a 16-bit A/D on +-10 V (3.05e-4 V, 4.07e-3 N per count).
- :class:`VoltageSaturation`: the amplifiers' command range, +-12 V for the 3557 motors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rppm_opt.models.drives import GEAR_RATIO

__all__ = [
    "COUNTS_PER_REV",
    "SATURATION_MARGIN_V",
    "EncoderCalibration",
    "LoadCellCalibration",
    "VoltageSaturation",
]

TWO_PI = 2.0 * np.pi
#: Encoder counts per output revolution: the HEDS-5540's 512 per motor revolution, x4
#: quadrature, through the gearhead (:data:`~rppm_opt.models.drives.GEAR_RATIO`): 274,432.
COUNTS_PER_REV = 512 * 4 * round(GEAR_RATIO)
#: How far below the conditioner's limit a channel counts as saturated, V (the safety
#: check's and the fused cycle's flag alike).
SATURATION_MARGIN_V = 1e-3


def _frozen(values, dtype=float) -> np.ndarray:
    arr = np.array(values, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class EncoderCalibration:
    """Encoder counts <-> joint angle at the output shaft, one entry per axis.

    ``angle = sign * (counts - offset_counts) * 2 pi / counts_per_rev``.

    Attributes:
        offset_counts: count at joint angle zero, per axis (set by homing).
        counts_per_rev: counts per output revolution (512 x 4 x 134 = 274,432).
        sign: +1 or -1 per axis (direction of counting relative to the joint angle).
    """

    offset_counts: np.ndarray
    counts_per_rev: int = COUNTS_PER_REV
    sign: np.ndarray | None = None

    def __post_init__(self) -> None:
        offsets = _frozen(self.offset_counts, dtype=np.int64)
        object.__setattr__(self, "offset_counts", offsets)
        sign = np.ones(offsets.shape) if self.sign is None else self.sign
        object.__setattr__(self, "sign", _frozen(sign))

    @classmethod
    def zero(cls, n_axes: int, counts_per_rev: int = COUNTS_PER_REV) -> EncoderCalibration:
        """``n_axes`` axes homed so that count 0 is joint angle 0."""
        return cls(np.zeros(n_axes, dtype=np.int64), counts_per_rev)

    @property
    def resolution(self) -> float:
        """Joint angle of one count, rad."""
        return TWO_PI / self.counts_per_rev

    def to_angle(self, counts: np.ndarray) -> np.ndarray:
        """Joint angles (rad) from raw counts."""
        return self.sign * (np.asarray(counts) - self.offset_counts) * self.resolution

    def to_counts(self, angle: np.ndarray) -> np.ndarray:
        """Raw counts (int64) that an encoder shows at joint angles ``angle`` (rad)."""
        steps = np.rint(self.sign * np.asarray(angle) / self.resolution).astype(np.int64)
        return steps + self.offset_counts

    def homed(self, counts_at_home: np.ndarray, home_angle: np.ndarray) -> EncoderCalibration:
        """The calibration after homing: each axis read ``counts_at_home`` at ``home_angle``."""
        steps = np.rint(self.sign * np.asarray(home_angle) / self.resolution).astype(np.int64)
        return EncoderCalibration(
            np.asarray(counts_at_home, dtype=np.int64) - steps, self.counts_per_rev, self.sign
        )


@dataclass(frozen=True)
class LoadCellCalibration:
    """Load-cell channel: newtons <-> conditioner volts <-> 16-bit A/D counts.

    Attributes:
        volts_per_newton: conditioner gain (0.75 V per 10 N).
        conditioner_limit_v: conditioner output saturation (+-8 V).
        adc_range_v: A/D input range (+-10 V).
        adc_bits: A/D resolution.
        zero_v: conditioner output at 0 N per channel (taring); zero by default.
    """

    volts_per_newton: float = 0.075
    conditioner_limit_v: float = 8.0
    adc_range_v: float = 10.0
    adc_bits: int = 16
    zero_v: np.ndarray = field(default_factory=lambda: _frozen([]))

    @property
    def volts_per_count(self) -> float:
        return 2.0 * self.adc_range_v / 2**self.adc_bits

    @property
    def newtons_per_count(self) -> float:
        return self.volts_per_count / self.volts_per_newton

    @property
    def limit_n(self) -> float:
        """Largest force the conditioner passes before it saturates (106.7 N)."""
        return self.conditioner_limit_v / self.volts_per_newton

    def to_volts(self, counts: np.ndarray) -> np.ndarray:
        """Volts at the A/D input from counts (two's complement, 0 count = 0 V)."""
        return np.asarray(counts) * self.volts_per_count

    def to_counts(self, volts: np.ndarray) -> np.ndarray:
        """A/D counts (int64) for input volts, clipped to the converter's range."""
        top = 2 ** (self.adc_bits - 1)
        return np.clip(np.rint(np.asarray(volts) / self.volts_per_count), -top, top - 1).astype(
            np.int64
        )

    def to_newtons(self, volts: np.ndarray) -> np.ndarray:
        """Forces (N) from conditioner volts, after taring."""
        zero = self.zero_v if self.zero_v.size else 0.0
        return (np.asarray(volts) - zero) / self.volts_per_newton

    def conditioner_volts(self, newtons: np.ndarray) -> np.ndarray:
        """Conditioner output for forces ``newtons``, saturated at +-conditioner_limit_v."""
        v = np.asarray(newtons) * self.volts_per_newton
        return np.clip(v, -self.conditioner_limit_v, self.conditioner_limit_v)

    def saturated(self, volts: np.ndarray, margin_v: float = SATURATION_MARGIN_V) -> np.ndarray:
        """Channels at (or beyond) the conditioner's saturation."""
        return np.abs(np.asarray(volts)) >= self.conditioner_limit_v - margin_v


@dataclass(frozen=True)
class VoltageSaturation:
    """Amplifier command range: voltages clipped to +-limit_v (12 V motors)."""

    limit_v: float = 12.0

    def clip(self, volts: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        return np.clip(volts, -self.limit_v, self.limit_v, out=out)
