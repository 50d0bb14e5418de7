"""Calibrations and motor constants against the numbers of docs/reference.md sections 6-7."""

import numpy as np
import pytest

from rppm_opt.runtime import DCMotor, EncoderCalibration, LoadCellCalibration, MotorLaw


def test_encoder_counts_per_output_revolution():
    """512 counts x4 quadrature x134 gearhead = one output revolution, 2.289e-5 rad a count."""
    cal = EncoderCalibration.zero(1)
    assert cal.counts_per_rev == 512 * 4 * 134
    assert cal.resolution == pytest.approx(2.289e-5, rel=1e-3)
    assert cal.to_angle(np.array([274_432]))[0] == pytest.approx(2 * np.pi)


def test_encoder_homing_offset_round_trip():
    """After homing at a known angle, counts map back to angles within half a count."""
    cal = EncoderCalibration.zero(3).homed(np.array([1000, -52, 7]), np.array([0.3, -1.2, 2.0]))
    angles = np.array([0.31, -1.0, 2.5])
    back = cal.to_angle(cal.to_counts(angles))
    assert np.max(np.abs(back - angles)) <= cal.resolution / 2 + 1e-15
    assert cal.to_angle(np.array([1000, -52, 7])) == pytest.approx([0.3, -1.2, 2.0], abs=1e-4)


def test_load_cell_scale_and_saturation():
    """0.75 V per 10 N, 4.07e-3 N per count on a 16-bit +-10 V A/D, saturation at +-8 V."""
    cal = LoadCellCalibration()
    assert cal.conditioner_volts(np.array([10.0]))[0] == pytest.approx(0.75)
    assert cal.volts_per_count == pytest.approx(3.05e-4, rel=2e-3)
    assert cal.newtons_per_count == pytest.approx(4.07e-3, rel=2e-3)
    assert cal.limit_n == pytest.approx(106.7, abs=0.1)
    assert cal.conditioner_volts(np.array([200.0]))[0] == 8.0
    f = np.array([-3.3, 0.0, 41.7])
    back = cal.to_newtons(cal.to_volts(cal.to_counts(cal.conditioner_volts(f))))
    assert np.max(np.abs(back - f)) <= cal.newtons_per_count / 2 + 1e-12


@pytest.mark.parametrize(("name", "k", "r"), [("regular", 0.0239, 2.49), ("supra", 0.0212, 1.38)])
def test_motor_constants_from_the_table(name, k, r):
    """K = 12 V / no-load speed and R = 12 V / stall current give docs/reference.md's values."""
    m = DCMotor.named(name)
    assert m.k_emf == pytest.approx(k, rel=3e-3)
    assert m.resistance == pytest.approx(r, rel=5e-3)


@pytest.mark.parametrize(("name", "watts"), [("regular", 14.5), ("supra", 26.1)])
def test_motor_model_delivers_the_catalogue_power(name, watts):
    """The catalogue's power rating, a figure the constants were not derived from: the
    model's peak mechanical power at 12 V (scanned over speed) is 14.5 W / 26.1 W."""
    m = DCMotor.named(name, gear_efficiency=1.0)
    w_out = np.linspace(0.0, 12.0 / (m.k_emf * m.gear_ratio), 200_001)  # output rad/s
    power = m.output_torque(m.steady_current(12.0, w_out)) * w_out
    assert power.max() == pytest.approx(watts, rel=4e-3)


def test_motor_law_is_the_steady_dc_motor():
    """The thesis's motor law inverts the steady DC motor: the current it asks for gives tau."""
    m = DCMotor.regular()
    law = MotorLaw.of(m)
    qdot, tau = np.array([0.4, -1.1]), np.array([1.5, -0.2])
    v = law.voltage(qdot, tau)
    assert m.output_torque(m.steady_current(v, qdot)) == pytest.approx(tau, rel=1e-12)
    # Thesis-sized voltages: 2.5 N m at 0.5 rad/s is a few volts.
    assert 2.0 < law.voltage(0.5, 2.5) < 5.0
