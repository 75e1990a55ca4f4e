"""Order-spectrum detector (core.spectral) against closed-form cases and one simulated run.

Synthetic cases feed the detector residual rows whose motor-side torque balance
``obs_tau_f - par_none + obs_tau_d / N`` carries a known order component, passed through the
kernel's model filter where the compensation is on; the end-to-end case builds consistent joint
signals (as test_kernel does) and runs them through FdiCore first.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params, replace_model
from joint_fdi.core.recording import from_signals
from joint_fdi.core.residual_kernel import svf_coefficients
from joint_fdi.core.signals import GROUP_NAMES, IN_THETA_M, INPUT_NAMES, N_RES
from joint_fdi.core.signals import RESIDUAL_INDEX as RI
from joint_fdi.core.spectral import (
    NAMES, RESIDUAL_OUTPUTS, UNITS, SpectralDetector, filter_response, interpolation_response,
)
from joint_fdi.core.spectral_params import SpectralParameterError, SpectralParams
from joint_fdi.core.thresholds import Thresholds

T = 1e-3
FP = load_fdi_params()


def model_filter(x: np.ndarray, fp=FP) -> np.ndarray:
    """The kernel's model filter (kernel.svf): exact ZOH state update, mean of the period."""
    a00, a01, a10, a11, b0, b1, _ = svf_coefficients(fp.processing.model_filter_hz,
                                                     fp.processing.sample_period_s)
    y = np.empty_like(x)
    p, v = x[0], 0.0
    for k, u in enumerate(x):
        p1 = a00 * p + a01 * v + b0 * u
        v = a10 * p + a11 * v + b1 * u
        y[k] = 0.5 * (p + p1)
        p = p1
    return y


def rows(theta: np.ndarray, torque: np.ndarray):
    """Inputs, validity and residual rows whose torque balance is ``torque``."""
    n = theta.size
    u = np.zeros((n, len(INPUT_NAMES)))
    u[:, IN_THETA_M] = theta
    valid = np.ones((n, len(GROUP_NAMES)), dtype=np.uint8)
    r = np.full((n, N_RES), np.nan)
    r[:, RI['obs_tau_f']] = torque
    r[:, RI['par_none']] = 0.0
    r[:, RI['obs_tau_d']] = 0.0
    return u, valid, r


def amplitude_at(det: SpectralDetector, order: float):
    orders, pos, dirl = det.spectrum()
    i = int(np.argmin(np.abs(orders - order)))
    assert orders[i] == pytest.approx(order)
    return pos[i], dirl[i]


def test_names_units_and_defaults():
    det = SpectralDetector(FP)
    assert det.names == NAMES and len(NAMES) == len(UNITS) == 3
    assert RESIDUAL_OUTPUTS == NAMES[:2] and UNITS == ('N m', 'N m', '-')
    o = det.orders
    assert o[0] == 1.0 and o[-1] == 20.0 and np.allclose(np.diff(o), 0.25)


@pytest.mark.parametrize('hz', [5.0, 40.0, 110.0])
def test_filter_response_is_the_kernel_filter_on_a_sine(hz):
    """Steady state of the kernel's filter on sin(w t): Re H sin(w t) + Im H cos(w t)."""
    w = 2 * np.pi * hz
    t = np.arange(6000) * T
    y = model_filter(np.sin(w * t))[3000:]
    basis = np.column_stack([np.sin(w * t[3000:]), np.cos(w * t[3000:])])
    re, im = np.linalg.lstsq(basis, y, rcond=None)[0]
    h = filter_response(FP, np.array([w]))[0]
    assert re == pytest.approx(h.real, abs=1e-9) and im == pytest.approx(h.imag, abs=1e-9)
    assert filter_response(FP, np.array([0.0]))[0] == pytest.approx(1.0)


def test_interpolation_response_is_sinc_squared():
    w = np.array([0.0, np.pi / T, 2 * np.pi / T])       # half-angle 0, pi/2, pi
    np.testing.assert_allclose(interpolation_response(T, w), [1.0, 4.0 / np.pi ** 2, 0.0],
                               atol=1e-15)


@pytest.mark.parametrize('compensate', [False, True])
def test_constant_speed_order_amplitude(compensate):
    # 40 rad/s: order 7 at 44.6 Hz, where the 25 Hz model filter passes only ~30 %
    t = np.arange(3000) * T
    theta = 0.3 + 40.0 * t
    a = 0.04
    raw = a * np.sin(7.0 * theta + 0.4) + 0.08 + 0.01 * np.sin(2.0 * math.pi * 0.3 * t)
    torque = model_filter(raw) if compensate else raw
    det = SpectralDetector(FP, SpectralParams(compensate_filter=compensate))
    y = det.run(t, *rows(theta, torque))
    late = y[-500:]
    assert np.all(np.isfinite(late[:, :2]))
    np.testing.assert_allclose(late[:, 0], a, rtol=0.01)
    # one direction only: the direction-locked spectrum is the same numbers, no share
    np.testing.assert_allclose(late[:, 1], late[:, 0], rtol=1e-12)
    assert np.all(np.isnan(late[:, 2]))
    pos7, _ = amplitude_at(det, 7.0)
    assert pos7 == pytest.approx(a, rel=0.01)
    # the slow offset drift does not leak into the other orders
    _, pos, _ = det.spectrum()
    others = np.delete(pos, np.argmin(np.abs(det.orders - 7.0)))
    assert np.nanmax(others) < 0.05 * a


def test_uncompensated_filter_loses_the_amplitude():
    """Without the compensation the filtered line reads |H| of its size (why it is needed)."""
    t = np.arange(3000) * T
    theta = 40.0 * t
    torque = model_filter(0.04 * np.sin(7.0 * theta))
    det = SpectralDetector(FP, SpectralParams(compensate_filter=False))
    y = det.run(t, *rows(theta, torque))
    assert y[-1, 0] < 0.5 * 0.04


def test_varying_speed_position_and_direction_locked_components():
    # back and forth over 6 revolutions per stroke, up to 57 rad/s: speed varies and reverses
    t = np.arange(6000) * T
    theta = 18.0 * np.sin(math.pi * t) + 1.0
    w = 18.0 * math.pi * np.cos(math.pi * t)
    friction = 0.08 * np.tanh(w / 0.5) + 0.0005 * w
    a_pos, a_dir = 0.03, 0.02
    raw = friction + a_pos * np.sin(7.0 * theta) + a_dir * np.tanh(w / 0.5) * np.cos(4.0 * theta)
    det = SpectralDetector(FP)
    y = det.run(t, *rows(theta, model_filter(raw)))
    late = t >= 3.0
    assert np.all(np.isfinite(y[late]))
    np.testing.assert_allclose(y[late, 0], a_pos, rtol=0.05)
    np.testing.assert_allclose(y[late, 1], a_dir, rtol=0.05)
    pos7, dir7 = amplitude_at(det, 7.0)
    pos4, dir4 = amplitude_at(det, 4.0)
    assert pos7 == pytest.approx(a_pos, rel=0.05) and dir4 == pytest.approx(a_dir, rel=0.05)
    # each kind stays out of the other spectrum; friction (0.08 N m, sign changes) is removed
    assert dir7 < 0.05 * a_pos and pos4 < 0.05 * a_dir
    # the strongest line (order 7) is position-locked: its direction share is ~0
    assert np.all(y[late, 2] < 0.01)


def _consistent_joint(duration=4.0, a_wear=0.03, k_wear=7.0, a_rip=0.02, k_rip=4.0):
    """Signals of a joint that obeys the FDI model, motor friction with two order components."""
    fp = replace_model(FP, gravity_mass_length_kgm=0.0, stiffness_a2_nm_per_rad3=0.0,
                       stiffness_a3_nm_per_rad5=0.0)
    m = fp.model
    t = np.arange(round(duration / T)) * T
    w0 = math.pi
    q = 0.12 * np.sin(w0 * t)
    dq = 0.12 * w0 * np.cos(w0 * t)
    ddq = -0.12 * w0 ** 2 * np.sin(w0 * t)
    tau_j = 20.0 * np.sin(w0 * t + 0.3) + 5.0
    dtau_j = 20.0 * w0 * np.cos(w0 * t + 0.3)
    ddtau_j = -20.0 * w0 ** 2 * np.sin(w0 * t + 0.3)
    k, n = m.stiffness_nm_per_rad, m.gear_ratio
    theta = n * (q + tau_j / k)
    w = n * (dq + dtau_j / k)
    acc = n * (ddq + ddtau_j / k)
    tau_d = m.damping_nms_per_rad * (w / n - dq)
    tau_f = (0.08 * np.tanh(w / 0.5) + a_wear * np.sin(k_wear * theta)
             + a_rip * np.tanh(w / 0.5) * np.sin(k_rip * theta + 1.0))
    iq = (m.motor_inertia_kgm2 * acc + (tau_j + tau_d) / n + tau_f) / m.torque_constant_nm_per_a
    th_e = m.pole_pairs * theta
    i_ab, i_bc, i_ca = (iq * np.sin(th_e - ph) for ph in (0.0, 2 * math.pi / 3, -2 * math.pi / 3))
    sig = {'q': q, 'theta_m': theta, 'tau_j': tau_j, 'i1': i_ab - i_ca, 'i2': i_bc - i_ab,
           'i3': i_ca - i_bc}
    return fp, t, sig


def test_end_to_end_through_the_kernel_residuals():
    fp, t, sig = _consistent_joint()
    rec = from_signals(t, sig)
    r = FdiCore(fp, Thresholds(values=np.full(N_RES, np.inf)), rec.groups).run(
        rec.t, rec.u, rec.valid).residuals
    det = SpectralDetector(fp)
    y = det.run(rec.t, rec.u, rec.valid, r)
    late = t >= 2.5
    assert np.all(np.isfinite(y[late, :2]))
    np.testing.assert_allclose(y[late, 0], 0.03, rtol=0.08)
    np.testing.assert_allclose(y[late, 1], 0.02, rtol=0.08)
    # uncompensated, the 25 Hz model filter would have taken most of the order-7 line
    det = SpectralDetector(fp, SpectralParams(compensate_filter=False))
    assert np.nanmax(det.run(rec.t, rec.u, rec.valid, r)[late, 0]) < 0.6 * 0.03


def _noisy_case(seed=1, n=5000):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    theta = 15.0 * np.sin(0.9 * math.pi * t)
    raw = 0.05 * np.sin(5.0 * theta) + 0.07 * np.sign(np.cos(0.9 * math.pi * t))
    u, valid, r = rows(theta, model_filter(raw) + 0.002 * rng.standard_normal(n))
    # gaps: invalid motor encoder, NaN residuals (recovering), a non-finite angle
    valid[1200:1230, GROUP_NAMES.index('motor_encoder')] = 0
    r[2500:2600, RI['par_none']] = np.nan
    u[3100, IN_THETA_M] = np.nan
    return t, u, valid, r


def test_step_equals_run_bit_for_bit():
    t, u, valid, r = _noisy_case()
    det = SpectralDetector(FP)
    y_run = det.run(t, u, valid, r)
    det.reset()
    y_step = np.array([det.step(t[j], u[j], valid[j], r[j]) for j in range(t.size)])
    np.testing.assert_array_equal(y_step, y_run)
    assert np.isfinite(y_run).sum() > 2000
    det.reset()
    np.testing.assert_array_equal(det.run(t, u, valid, r), y_run)


def test_not_evaluable_samples_are_nan():
    t, u, valid, r = _noisy_case()
    y = SpectralDetector(FP).run(t, u, valid, r)
    first = np.flatnonzero(np.isfinite(y[:, 0]))[0]
    # the first window (8 revolutions of travel) must be full
    assert t[first] > 0.3
    assert np.all(np.isnan(y[:first]))
    assert np.all(np.isnan(y[1200:1230]))          # motor encoder invalid
    assert np.all(np.isnan(y[2500:2600]))          # a residual NaN
    assert np.all(np.isnan(y[3100]))               # non-finite angle
    assert np.all(np.isfinite(y[3200:]))


def test_stale_window_turns_nan_when_the_motor_stops():
    t = np.arange(9000) * T
    theta = np.where(t < 2.0, 40.0 * t, 80.0)      # 12.7 revolutions, then standstill
    raw = 0.03 * np.sin(6.0 * theta)
    det = SpectralDetector(FP, SpectralParams(max_window_s=3.0))
    y = det.run(t, *rows(theta, model_filter(raw)))
    # held while the window is younger than max_window_s ...
    assert np.all(np.isfinite(y[(t > 2.0) & (t < 3.6), :2]))
    assert y[3500, 0] == pytest.approx(0.03, rel=0.02)
    # ... its oldest data (from t = 0.67..0.74 s) are older than 3 s from t ~ 3.7 s on
    assert np.all(np.isnan(y[t > 3.8]))


def test_no_interpolation_across_an_invalid_sample():
    # theta jumps by 30 rad while the encoder is invalid; the line is a function of the angle,
    # so the spectrum is unchanged only if nothing was filled in across the gap
    t = np.arange(4000) * T
    theta = 40.0 * t + np.where(t >= 1.5, 30.0, 0.0)
    u, valid, r = rows(theta, 0.03 * np.sin(6.0 * theta))
    valid[1499:1501, GROUP_NAMES.index('motor_encoder')] = 0
    det = SpectralDetector(FP, SpectralParams(compensate_filter=False))
    y = det.run(t, u, valid, r)
    # (uncompensated: linear interpolation at 38 Hz keeps sinc^2 = 99.5 % of the line)
    np.testing.assert_allclose(y[-300:, 0], 0.03, rtol=1e-2)
    np.testing.assert_allclose(y[2000, 0], 0.03, rtol=1e-2)
    # with the gap bridged (valid), the 30 rad of interpolated grid points (at an implausible
    # 30000 rad/s, which no order accepts) fill 60 % of the window: no order is covered enough
    valid[:] = 1
    det.reset()
    y2 = det.run(t, u, valid, r)
    assert np.isnan(y2[2000, 0]) and np.isfinite(y2[-1, 0])


def test_run_checks_shapes():
    det = SpectralDetector(FP)
    with pytest.raises(ValueError, match='same n'):
        det.run(np.zeros(3), np.zeros((3, len(INPUT_NAMES))),
                np.ones((2, len(GROUP_NAMES)), np.uint8), np.zeros((3, N_RES)))


# ----------------------------------------------------------------------------- parameters
def test_detector_refuses_an_uncompensable_frequency_limit():
    with pytest.raises(SpectralParameterError, match='0.4 x the sample rate'):
        SpectralDetector(FP, SpectralParams(max_frequency_hz=450.0))
    slow = load_fdi_params(overrides={'processing.model_filter_hz': 5.0})
    with pytest.raises(SpectralParameterError, match='passes less than'):
        SpectralDetector(slow, SpectralParams(max_frequency_hz=300.0))
    with pytest.raises(SpectralParameterError, match='must be SpectralParams'):
        SpectralDetector(FP, {'window_rev': 8})


# ----------------------------------------------------------------------------- simulated
def test_simulated_bearing_wear_separates_from_fault_free():
    """Thesis trajectory, 5 s: fault-free vs bearing wear at 1/3 of the table's 0.2 N m."""
    from joint_faults.schedule import Schedule
    from joint_fdi.evaluation.simulated_runs import recording_from_sim
    from joint_sim.faults import Injector
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate

    p = load_params(overrides={'trajectory.kind': 'thesis', 'sim.seed': 0})
    wear = {'id': 'w', 'kind': 'bearing_wear', 'target': 'motor', 'magnitude': 0.2 / 3,
            'start_s': 0.5, 'aux': {'order': 7.0}}
    out = {}
    for label, faults in (('free', None),
                          ('wear', Injector(p, Schedule.from_dict({'faults': [wear]})))):
        rec = recording_from_sim(simulate(p, 5.0, faults=faults))
        r = FdiCore(FP, Thresholds(values=np.full(N_RES, np.inf)), rec.groups).run_recording(
            rec).residuals
        out[label] = (rec.t, SpectralDetector(FP).run(rec.t, rec.u, rec.valid, r))
    t, free = out['free']
    _, wear_y = out['wear']
    assert np.isfinite(free[t > 2.5, :2]).all() and np.isfinite(wear_y[t > 2.5, :2]).all()
    ff_max = np.nanmax(free[:, :2], axis=0)
    late = t >= 3.0               # the window (8 revolutions: ~2 s here) is past the onset
    # the wear line is measured at its size (order 7 passes the model filter only ~40 %) ...
    np.testing.assert_allclose(wear_y[late, 0], 0.2 / 3, rtol=0.1)
    # ... far above the fault-free spectrum, whose largest line is the torque sensor's
    # 2-per-revolution ripple (0.5 N m / N = 0.003 N m)
    assert wear_y[late, 0].min() > 5.0 * ff_max[0]
    assert ff_max[0] < 0.0068 and ff_max[1] < 0.0063       # the suggested thresholds
    # a position-locked fault: the direction-locked spectrum stays smaller, and the line at the
    # peak order has (almost) no direction-locked part
    assert np.nanmax(wear_y[late, 1]) < 0.3 * wear_y[late, 0].min()
    assert np.nanmax(wear_y[late, 2]) < 0.05
