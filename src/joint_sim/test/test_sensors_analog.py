"""Tests of the analog chain (noise, offset, ideal ADC) and the torque sensor.

References: the ideal ADC grid ``range_min + k LSB`` with ``k = clip(floor((x - range_min)
/ LSB + 1/2), 0, 2**bits - 1)`` (exact equality); Gaussian sample statistics with the
quantization variance LSB**2 / 12 (Sheppard), tolerances 3 sigma of the sample-size bound.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from joint_sim.sensors import (
    AnalogSensorParams, SensorParameterError, TorqueSensorParams, adc_code, adc_code_to_value,
    adc_quantize, analog_measure, torque_measure, torque_ripple,
)

TORQUE = AnalogSensorParams(range_min=-200.0, range_max=200.0, bits=16, noise_std=0.03)
CURRENT = AnalogSensorParams(range_min=-30.0, range_max=30.0, bits=12, noise_std=0.03)


def ref_adc(x: np.ndarray, p: AnalogSensorParams) -> np.ndarray:
    """Independent numpy implementation of the documented ideal ADC."""
    lsb = (p.range_max - p.range_min) / 2**p.bits
    k = np.clip(np.floor((np.asarray(x) - p.range_min) / lsb + 0.5), 0, 2**p.bits - 1)
    return p.range_min + k * lsb


def test_lsb_values_match_data_sheet_figures():
    assert TORQUE.lsb == 400.0 / 65536 == 0.006103515625  # 6.1 mN m
    assert CURRENT.lsb == 60.0 / 4096  # 14.6 mA
    kp = TORQUE.kernel()
    assert kp.lsb == TORQUE.lsb and kp.max_code == 65535.0


def test_quantization_staircase():
    kp = TORQUE.kernel()
    lsb = TORQUE.lsb
    x = np.linspace(-199.9, 199.9, 200001)
    q = np.array([adc_quantize(v, kp) for v in x])
    assert_array_equal(q, ref_adc(x, TORQUE))
    assert np.all(np.abs(q - x) <= lsb / 2)  # quantization error within half an LSB
    codes = (q - TORQUE.range_min) / lsb
    assert_array_equal(codes, np.round(codes))  # on the grid
    steps = np.diff(np.unique(q))
    assert_allclose(steps, lsb, rtol=1e-9)  # one LSB per step, no missing codes


def test_mid_tread_and_half_lsb_rounding():
    kp = TORQUE.kernel()
    lsb = TORQUE.lsb
    assert adc_quantize(0.0, kp) == 0.0  # zero is a code (mid-tread)
    assert adc_quantize(0.4999 * lsb, kp) == 0.0
    assert adc_quantize(0.5 * lsb, kp) == lsb  # transitions at half LSB, half-way rounds up
    assert adc_quantize(-0.5 * lsb, kp) == 0.0
    assert adc_quantize(-0.5001 * lsb, kp) == -lsb
    assert adc_code(0.0, kp) == 32768  # two's-complement code 0 as an offset-binary code


def test_saturation_at_range_limits():
    kp = CURRENT.kernel()
    lsb = CURRENT.lsb
    top = 30.0 - lsb  # highest code, as a 12-bit two's-complement ADC: +2047 LSB
    assert adc_quantize(30.0, kp) == top
    assert adc_quantize(29.99 + lsb, kp) == top
    assert adc_quantize(1e9, kp) == top and adc_quantize(math.inf, kp) == top
    assert adc_quantize(-30.0, kp) == -30.0  # -2048 LSB
    assert adc_quantize(-1e9, kp) == -30.0 and adc_quantize(-math.inf, kp) == -30.0
    assert adc_code(1e300, kp) == 4095 and adc_code(-1e300, kp) == 0
    assert adc_code_to_value(4095, kp) == top
    assert math.isnan(adc_quantize(math.nan, kp)) and adc_code(math.nan, kp) == -1
    assert math.isnan(analog_measure(math.nan, 0.0, kp))


def test_unsigned_and_shifted_ranges():
    udc = AnalogSensorParams(range_min=0.0, range_max=60.0, bits=12, noise_std=0.0)
    kp = udc.kernel()
    assert adc_quantize(48.0, kp) == round(48.0 / udc.lsb) * udc.lsb
    assert adc_quantize(-0.1, kp) == 0.0 and adc_quantize(60.0, kp) == 60.0 - udc.lsb
    shifted = AnalogSensorParams(range_min=10.0, range_max=20.0, bits=3, noise_std=0.0)
    ks = shifted.kernel()  # grid anchored at range_min: 10, 11.25, ..., 18.75
    x = np.linspace(5.0, 25.0, 4001)
    q = np.array([adc_quantize(v, ks) for v in x])
    assert_array_equal(q, ref_adc(x, shifted))
    assert set(np.unique(q)) == {10.0 + 1.25 * k for k in range(8)}


def test_offset_and_noise_enter_before_the_adc():
    p = AnalogSensorParams(range_min=-30.0, range_max=30.0, bits=12, noise_std=0.03, offset=0.25)
    kp = p.kernel()
    assert analog_measure(1.0, 0.0, kp) == ref_adc(1.25, p)
    assert analog_measure(1.0, 2.0, kp) == ref_adc(1.0 + 0.25 + 0.03 * 2.0, p)
    rng = np.random.default_rng(3)
    x = rng.uniform(-35.0, 35.0, 2000)
    n = rng.standard_normal(2000)
    got = np.array([analog_measure(a, b, kp) for a, b in zip(x, n)])
    assert_array_equal(got, ref_adc(x + 0.25 + 0.03 * n, p))


@pytest.mark.parametrize("params", [TORQUE, CURRENT], ids=["torque", "current"])
def test_noise_statistics(params):
    kp = params.kernel()
    n_draws = 100_000
    rng = np.random.default_rng(20240611)
    noise = rng.standard_normal(n_draws)
    true = 1.2345
    y = np.array([analog_measure(true, v, kp) for v in noise])
    sigma = math.sqrt(params.noise_std**2 + params.lsb**2 / 12.0)  # noise + quantization
    # 3-sigma bounds of the sample mean and of the sample standard deviation
    assert abs(y.mean() - true) <= 3.0 * sigma / math.sqrt(n_draws)
    assert abs(y.std(ddof=1) - sigma) <= 3.0 * sigma / math.sqrt(2.0 * (n_draws - 1))


def test_torque_ripple_shape():
    fine = AnalogSensorParams(range_min=-200.0, range_max=200.0, bits=24, noise_std=0.0)
    p = TorqueSensorParams(analog=fine, ripple_amplitude_nm=0.5, ripple_cycles_per_motor_rev=2.0)
    kp = p.kernel()
    theta = np.linspace(-2 * np.pi, 4 * np.pi, 6001)
    tau = 37.0
    y = np.array([torque_measure(tau, th, 0.0, kp) for th in theta])
    assert_array_equal(y, ref_adc(tau + 0.5 * np.sin(2.0 * theta), fine))
    assert np.all(np.abs(y - tau - 0.5 * np.sin(2.0 * theta)) <= fine.lsb / 2)
    assert_allclose(y.max() - y.min(), 1.0, atol=2 * fine.lsb)  # 0.5 N m amplitude
    # two cycles per motor revolution: period pi in theta_m
    r = np.array([torque_ripple(th, kp) for th in theta])
    r_shift = np.array([torque_ripple(th + np.pi, kp) for th in theta])
    assert_allclose(r, r_shift, atol=1e-12)
    assert torque_ripple(np.pi / 4, kp) == 0.5  # peak at a quarter period
    flat = TorqueSensorParams(analog=fine, ripple_amplitude_nm=0.0).kernel()
    assert torque_measure(tau, 1.0, 0.0, flat) == adc_quantize(tau, fine.kernel())


def test_torque_noise_is_after_ripple():
    p = TorqueSensorParams(analog=TORQUE).kernel()
    got = torque_measure(10.0, 0.3, -1.5, p)
    assert got == ref_adc(10.0 + 0.5 * math.sin(2.0 * 0.3) + 0.03 * -1.5, TORQUE)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"range_min": 1.0, "range_max": 1.0}, "range_max"),
        ({"range_min": 2.0, "range_max": -2.0}, "range_max"),
        ({"range_min": float("nan")}, "range_min"),
        ({"range_max": float("inf")}, "range_max"),
        ({"range_min": "0"}, "range_min"),
        ({"bits": 0}, "bits"),
        ({"bits": 33}, "bits"),
        ({"bits": 12.0}, "bits"),
        ({"bits": True}, "bits"),
        ({"noise_std": -0.01}, "noise_std"),
        ({"noise_std": float("nan")}, "noise_std"),
        ({"offset": float("inf")}, "offset"),
        ({"offset": None}, "offset"),
    ],
)
def test_bad_analog_parameters_raise(kwargs, field):
    base = {"range_min": -30.0, "range_max": 30.0, "bits": 12, "noise_std": 0.03}
    base.update(kwargs)
    with pytest.raises(SensorParameterError, match=f"AnalogSensorParams.{field}"):
        AnalogSensorParams(**base)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"analog": {"range_min": -1}}, "analog"),
        ({"ripple_amplitude_nm": -0.5}, "ripple_amplitude_nm"),
        ({"ripple_amplitude_nm": float("nan")}, "ripple_amplitude_nm"),
        ({"ripple_cycles_per_motor_rev": -2.0}, "ripple_cycles_per_motor_rev"),
        ({"ripple_cycles_per_motor_rev": "2"}, "ripple_cycles_per_motor_rev"),
    ],
)
def test_bad_torque_parameters_raise(kwargs, field):
    base = {"analog": TORQUE}
    base.update(kwargs)
    with pytest.raises(SensorParameterError, match=f"TorqueSensorParams.{field}"):
        TorqueSensorParams(**base)


def test_numpy_scalars_are_coerced_and_bad_ones_named():
    """numpy scalars from YAML/arrays become Python numbers; a bad one is a ValueError naming it."""
    with pytest.raises(ValueError, match=r'AnalogSensorParams\.bits'):
        AnalogSensorParams(range_min=-1, range_max=1, bits=np.float64(8.5), noise_std=0)
    p = AnalogSensorParams(range_min=-1, range_max=1, bits=np.int32(8), noise_std=0)
    assert type(p.range_min) is float and type(p.bits) is int
