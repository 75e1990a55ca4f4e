"""Tests of the sensor bank: slot layout, equality with the single-sensor kernels,
determinism (Python call == njit-loop call, same seed == same arrays) and noise drawing."""

from __future__ import annotations

import numba
import numpy as np
from numpy.testing import assert_array_equal
import pytest

from joint_sim.sensors import (
    BANK_LINK_ENC, BANK_MOTOR_ENC, BANK_STATE_LEN, ENC_COUNT, ENC_LINK, ENC_MOTOR, ENC_POS,
    ENC_STATE_LEN, ENC_VEL, LINE_A, M_DQ, M_DTHETA_M, M_I1, M_I2, M_I3, M_Q, M_TAU_J, M_THETA_M,
    M_UDC, MEAS_NAMES, MEAS_UNITS, N_MEAS, N_NOISE, N_TRUE, NZ_I1, NZ_I2, NZ_I3, NZ_TAU_J, NZ_UDC,
    T_I1, T_I2, T_I3, T_Q, T_TAU_J, T_THETA_M, T_UDC, AnalogSensorParams, EncoderParams,
    SensorBankParams, SensorParameterError, analog_measure, bank_init, bank_sample,
    draw_sensor_noise, encoder_update, new_bank_state, new_encoder_state, no_enc_freeze,
    no_enc_line_force, torque_measure,
)

DT = 1e-3
N_GEAR = 160.0


def test_slot_layout():
    assert N_MEAS == 9 and N_TRUE == 7 and N_NOISE == 5
    assert [M_Q, M_DQ, M_THETA_M, M_DTHETA_M, M_TAU_J, M_I1, M_I2, M_I3, M_UDC] == list(range(9))
    assert [T_Q, T_THETA_M, T_TAU_J, T_I1, T_I2, T_I3, T_UDC] == list(range(7))
    assert [NZ_TAU_J, NZ_I1, NZ_I2, NZ_I3, NZ_UDC] == list(range(5))
    assert MEAS_NAMES == ("q", "dq", "theta_m", "dtheta_m", "tau_j", "i1", "i2", "i3", "u_dc")
    assert MEAS_UNITS == ("rad", "rad/s", "rad", "rad/s", "N m", "A", "A", "A", "V")
    assert BANK_STATE_LEN == 2 * ENC_STATE_LEN
    assert BANK_LINK_ENC == 0 and BANK_MOTOR_ENC == ENC_STATE_LEN
    assert (ENC_LINK, ENC_MOTOR) == (0, 1)


def test_reference_parameters():
    p = SensorBankParams.reference()
    assert p.link_encoder.counts_per_rev == 36000 and p.motor_encoder.counts_per_rev == 20000
    ta = p.torque.analog
    assert (ta.range_min, ta.range_max, ta.bits) == (-200.0, 200.0, 16)
    assert p.torque.analog.noise_std == 0.03
    assert (p.torque.ripple_amplitude_nm, p.torque.ripple_cycles_per_motor_rev) == (0.5, 2.0)
    c = p.current
    assert (c.range_min, c.range_max, c.bits, c.noise_std) == (-30.0, 30.0, 12, 0.03)
    assert p.bus_voltage.bits == 12


def _trajectory(n: int, seed: int = 11) -> np.ndarray:
    """True-signal rows: thesis trajectory q = 5 deg sin(pi t), motor ~ N q, currents, bus."""
    t = np.arange(1, n + 1) * DT
    rng = np.random.default_rng(seed)
    true = np.empty((n, N_TRUE))
    true[:, T_Q] = np.deg2rad(5.0) * np.sin(np.pi * t) - 0.01
    true[:, T_THETA_M] = N_GEAR * (true[:, T_Q] + 7.5e-4 * np.sin(2 * np.pi * 3 * t))
    true[:, T_TAU_J] = 37.0 * np.sin(np.pi * t) + 0.2 * rng.standard_normal(n)
    phase = 10 * true[:, T_THETA_M]
    for k, slot in enumerate((T_I1, T_I2, T_I3)):
        true[:, slot] = 2.2 * np.sin(phase - 2 * np.pi * k / 3)
    true[:, T_UDC] = 48.0 + 0.1 * np.sin(2 * np.pi * 50 * t)
    return true


def _faults(n: int) -> tuple[np.ndarray, np.ndarray]:
    force = np.full((n, 2, 3), -1, dtype=np.int64)
    force[200:300, ENC_LINK, LINE_A] = 0
    force[500:560, ENC_MOTOR, 1] = 1
    freeze = np.zeros((n, 2), dtype=np.int64)
    freeze[700:760, ENC_MOTOR] = 1
    freeze[800:820, ENC_LINK] = 1
    return force, freeze


@numba.njit
def _njit_run(state, kp, true, noise, force, freeze, out):
    for k in range(true.shape[0]):
        bank_sample(state, kp, true[k], noise[k], 1e-3, force[k], freeze[k], out[k])


def _python_run(kp, true, noise, force, freeze):
    state = new_bank_state(kp, 0.0 - 0.01, N_GEAR * -0.01)
    out = np.empty((true.shape[0], N_MEAS))
    for k in range(true.shape[0]):
        bank_sample(state, kp, true[k], noise[k], DT, force[k], freeze[k], out[k])
    return out, state


def test_bank_equals_individual_functions():
    p = SensorBankParams.reference()
    kp = p.kernel()
    n = 1000
    true = _trajectory(n)
    noise = draw_sensor_noise(np.random.default_rng(5), n)
    force, freeze = _faults(n)
    got, _ = _python_run(kp, true, noise, force, freeze)

    link = new_encoder_state(p.link_encoder, -0.01)
    motor = new_encoder_state(p.motor_encoder, N_GEAR * -0.01)
    for k in range(n):
        encoder_update(link, kp.link_encoder, true[k, T_Q], DT, force[k, 0], freeze[k, 0])
        encoder_update(motor, kp.motor_encoder, true[k, T_THETA_M], DT, force[k, 1], freeze[k, 1])
        expected = [
            link[ENC_POS],
            link[ENC_VEL],
            motor[ENC_POS],
            motor[ENC_VEL],
            torque_measure(true[k, T_TAU_J], true[k, T_THETA_M], noise[k, NZ_TAU_J], kp.torque),
            analog_measure(true[k, T_I1], noise[k, NZ_I1], kp.current),
            analog_measure(true[k, T_I2], noise[k, NZ_I2], kp.current),
            analog_measure(true[k, T_I3], noise[k, NZ_I3], kp.current),
            analog_measure(true[k, T_UDC], noise[k, NZ_UDC], kp.bus_voltage),
        ]
        assert_array_equal(got[k], expected)


def test_fault_routing_link_vs_motor():
    kp = SensorBankParams.reference().kernel()
    n = 1000
    true = _trajectory(n)
    noise = draw_sensor_noise(np.random.default_rng(5), n)
    no_freeze = np.zeros((n, 2), np.int64)
    clean, _ = _python_run(kp, true, noise, np.full((n, 2, 3), -1, dtype=np.int64), no_freeze)
    force = np.full((n, 2, 3), -1, dtype=np.int64)
    force[200:300, ENC_LINK, LINE_A] = 0  # link A lost only
    faulty, _ = _python_run(kp, true, noise, force, no_freeze)
    assert_array_equal(faulty[:, M_THETA_M:], clean[:, M_THETA_M:])
    assert np.any(faulty[:, M_Q] != clean[:, M_Q])
    assert_array_equal(faulty[:200, M_Q], clean[:200, M_Q])


def test_deterministic_and_njit_loop_identical():
    kp = SensorBankParams.reference().kernel()
    n = 1500
    true = _trajectory(n)
    force, freeze = _faults(n)
    noise_a = draw_sensor_noise(np.random.default_rng(42), n)
    noise_b = draw_sensor_noise(np.random.default_rng(42), n)
    out_a, st_a = _python_run(kp, true, noise_a, force, freeze)
    out_b, st_b = _python_run(kp, true, noise_b, force, freeze)
    assert_array_equal(out_a, out_b)
    assert_array_equal(st_a, st_b)

    state = np.zeros(BANK_STATE_LEN)
    bank_init(state, kp, -0.01, N_GEAR * -0.01)
    out_c = np.empty((n, N_MEAS))
    _njit_run(state, kp, true, noise_a, force, freeze, out_c)
    assert_array_equal(out_a, out_c)
    assert_array_equal(st_a, state)


def test_freeze_accepts_bool_arrays():
    kp = SensorBankParams.reference().kernel()
    n = 1000
    true = _trajectory(n)
    noise = draw_sensor_noise(np.random.default_rng(1), n)
    force, freeze = _faults(n)
    out_int, _ = _python_run(kp, true, noise, force, freeze)
    out_bool, _ = _python_run(kp, true, noise, force, freeze.astype(bool))
    assert_array_equal(out_int, out_bool)


def test_draw_noise_row_by_row_equals_block():
    rnd = np.random
    for bitgen in (rnd.PCG64, rnd.PCG64DXSM, rnd.Philox, rnd.SFC64, rnd.MT19937):
        block = draw_sensor_noise(np.random.Generator(bitgen(1234)), 777)
        rng = np.random.Generator(bitgen(1234))
        rows = np.vstack([draw_sensor_noise(rng, 1) for _ in range(777)])
        assert block.shape == (777, N_NOISE) and block.dtype == np.float64
        assert_array_equal(rows, block)
    # mixed chunk sizes draw the same stream too
    rng = np.random.default_rng(9)
    chunks = np.vstack([draw_sensor_noise(rng, m) for m in (3, 0, 1, 50, 7)])
    assert_array_equal(chunks, draw_sensor_noise(np.random.default_rng(9), 61))


def test_draw_noise_argument_errors():
    with pytest.raises(TypeError):
        draw_sensor_noise(np.random.RandomState(0), 3)  # legacy API: not a Generator
    with pytest.raises(ValueError):
        draw_sensor_noise(np.random.default_rng(0), -1)


def test_initial_sample_counts_home_position():
    kp = SensorBankParams.reference().kernel()
    state = new_bank_state(kp, 0.3, 48.0)
    out = np.empty(N_MEAS)
    true = np.array([0.3, 48.0, 0.0, 0.0, 0.0, 0.0, 48.0])
    bank_sample(state, kp, true, np.zeros(N_NOISE), DT, no_enc_line_force(), no_enc_freeze(), out)
    assert state[BANK_LINK_ENC + ENC_COUNT] == np.floor(0.3 * 36000 / (2 * np.pi))
    assert state[BANK_MOTOR_ENC + ENC_COUNT] == np.floor(48.0 * 20000 / (2 * np.pi))
    assert out[M_DQ] == 0.0 and out[M_DTHETA_M] == 0.0


def test_shape_errors():
    kp = SensorBankParams.reference().kernel()
    state = new_bank_state(kp, 0.0, 0.0)
    out = np.empty(N_MEAS)
    lf, fr = no_enc_line_force(), no_enc_freeze()
    with pytest.raises(ValueError):
        bank_sample(state, kp, np.zeros(3), np.zeros(N_NOISE), DT, lf, fr, out)
    with pytest.raises(ValueError):
        bank_sample(state[:5], kp, np.zeros(N_TRUE), np.zeros(N_NOISE), DT, lf, fr, out)


BANK_FIELDS = ("link_encoder", "motor_encoder", "torque", "current", "bus_voltage")


@pytest.mark.parametrize("field", BANK_FIELDS)
def test_bad_bank_parameters_raise(field):
    ref = SensorBankParams.reference()
    kwargs = {f: getattr(ref, f) for f in BANK_FIELDS}
    wrong = AnalogSensorParams(0, 1, 8, 0) if "encoder" in field else EncoderParams(4)
    kwargs[field] = wrong
    with pytest.raises(SensorParameterError, match=f"SensorBankParams.{field}"):
        SensorBankParams(**kwargs)
