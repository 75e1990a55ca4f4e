"""The regressions of the model identification against closed-form references."""
from __future__ import annotations

import math
import re

import numpy as np
from numpy.testing import assert_allclose
import pytest

from scipy.signal import butter, sosfiltfilt

from joint_fdi.core.recording import from_signals
from joint_fdi.offline.commission_model import segment
from joint_fdi.offline.model_regressions import (
    FilteredRun, ModelIdentificationError, combined_damping, filtered_run, least_squares,
    link_regression, logged_derivative, motor_regression, residual_correlation_length,
    spring_regression,
)

DT = 1e-3


def test_least_squares_fits_an_exact_line():
    x = np.linspace(-1.0, 2.0, 200)
    psi = np.column_stack([x, np.ones_like(x)])
    theta, cov, reg = least_squares(psi, 2.0 * x + 3.0, 'line', 'y = a x + b', 1.0)
    assert_allclose(theta, [2.0, 3.0], rtol=1e-12)
    assert_allclose(cov, 0.0, atol=1e-24)
    assert (reg.name, reg.equation, reg.n_samples) == ('line', 'y = a x + b', 200)
    assert reg.r2 == pytest.approx(1.0, abs=1e-12)
    assert reg.residual_rms == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('n_per_eff, inflation', [(4.0, 2.0), (0.5, 1.0)])
def test_least_squares_standard_error_of_a_mean(n_per_eff, inflation):
    """One constant regressor: theta = mean(y), var = s^2 / n times max(1, n / n_eff)."""
    y = np.random.default_rng(0).normal(5.0, 0.3, 400)
    theta, cov, reg = least_squares(np.ones((400, 1)), y, 'mean', 'y = c', n_per_eff)
    s2 = float(np.var(y, ddof=1))
    assert_allclose(theta, [y.mean()], rtol=1e-12)
    assert_allclose(cov, [[inflation ** 2 * s2 / 400]], rtol=1e-10)
    assert reg.se_inflation == inflation
    assert reg.condition == pytest.approx(1.0)
    assert reg.residual_rms == pytest.approx(np.std(y), rel=1e-10)
    assert reg.r2 == pytest.approx(0.0, abs=1e-12)      # the constant explains nothing


def test_least_squares_refuses_unexcited_regressions():
    x = np.linspace(0.0, 1.0, 100)
    with pytest.raises(ModelIdentificationError, match='only 12 usable samples for 3'):
        least_squares(np.ones((12, 3)), np.ones(12), 'spring', '', 1.0)
    with pytest.raises(ModelIdentificationError, match='regressor 1 is identically zero'):
        least_squares(np.column_stack([x, 0 * x]), x, 'motor', '', 1.0)
    with pytest.raises(ModelIdentificationError, match='link regression is singular'):
        least_squares(np.column_stack([x, 2 * x]), x, 'link', '', 1.0)


def test_residual_correlation_length_of_a_sine_white_noise_and_a_constant():
    """A sine of period P: autocorrelation cos(2 pi k / P), below 0.05 from k = 97 at P = 400."""
    k = np.arange(40000)
    assert residual_correlation_length(np.sin(2 * np.pi * k / 400)) == 96
    white = np.random.default_rng(1).standard_normal(10000)
    assert residual_correlation_length(white) == 0
    assert residual_correlation_length(np.full(100, 2.0)) == 0


def test_combined_damping_is_inverse_variance_weighted():
    d = combined_damping((10.0, 1.0), (20.0, 2.0))
    assert d.value == pytest.approx((10.0 + 20.0 / 4.0) / 1.25)
    assert d.std_error == pytest.approx(math.sqrt(1.0 / 1.25))
    assert (d.name, d.unit, d.regression, d.model_field) == ('d', 'N m s/rad', 'both',
                                                            'damping_nms_per_rad')
    assert d.note == 'motor 10 +- 1, link 20 +- 2'


def test_filtered_run_differentiates_a_sine_and_leaves_out_the_margins():
    """1 Hz sine through the 20 Hz zero-phase low-pass: amplitude 1 / (1 + (f/fc)^4)."""
    t = np.arange(4000) * DT
    w = 2 * np.pi
    q = np.sin(w * t)
    ok = np.ones(t.size, bool)
    ok[2000] = False
    q_gap = np.where(ok, q, np.nan)
    run = filtered_run(q_gap, 160.0 * q, 3.0 * q, 0.5 * q, ok, 20.0, DT)
    pad = 150                                          # ceil(3 / (20 Hz x 1 ms))
    expect = np.ones(t.size, bool)
    expect[:pad] = expect[-pad:] = False
    expect[2000 - pad:2000 + pad + 1] = False
    np.testing.assert_array_equal(run.use, expect)
    gain = 1.0 / (1.0 + (1.0 / 20.0) ** 4)
    u = run.use
    assert_allclose(run.q[u], gain * q[u], atol=1e-4)
    assert_allclose(run.dq[u], gain * w * np.cos(w * t[u]), atol=1e-3)
    assert_allclose(run.ddq[u], -gain * w * w * q[u], atol=1e-2)
    assert_allclose(run.dtheta_m[u], 160.0 * run.dq[u], rtol=1e-9, atol=1e-9)
    assert run.n_per_eff == pytest.approx(25.0)
    with pytest.raises(ModelIdentificationError, match='only 50 samples remain'):
        filtered_run(q[:350], q[:350], q[:350], q[:350], ok[:350], 20.0, DT)


def _run(n: int = 3000) -> FilteredRun:
    """Smooth, mutually independent signals (rad, N m, A) and consistent derivatives."""
    t = np.arange(n) * DT
    q = 0.4 * np.sin(2 * np.pi * 0.6 * t) + 0.1 * np.sin(2 * np.pi * 2.9 * t)
    dq = np.gradient(q, DT)
    thm = 150.0 * q + 0.02 * np.sin(2 * np.pi * 7.3 * t)
    dthm = np.gradient(thm, DT)
    i_q = 2.0 * np.cos(2 * np.pi * 1.7 * t) + 0.3 * np.sin(2 * np.pi * 11.0 * t)
    return FilteredRun(q, thm, np.zeros(n), i_q, dq, np.gradient(dq, DT), dthm,
                       np.gradient(dthm, DT), np.ones(n, bool), 1.0)


def test_spring_regression_recovers_n_k_and_the_angle_offset():
    base = _run()
    tau = 20.0 * np.sin(2 * np.pi * 1.3 * np.arange(base.q.size) * DT)
    n_gear, k = 150.0, 25000.0
    run = FilteredRun(**{**vars(base), 'tau_j': tau,
                         'theta_m': n_gear * base.q + n_gear / k * tau + 0.05})
    est, reg = spring_regression(run)
    assert_allclose([est['N'].value, est['K'].value, est['theta_m0'].value],
                    [n_gear, k, 0.05], rtol=1e-9)
    assert [e.model_field for e in est.values()] == ['gear_ratio', 'stiffness_nm_per_rad', '']
    assert reg.r2 == pytest.approx(1.0)


def test_motor_and_link_regressions_recover_their_coefficients():
    """tau_J built from each side's equation with known coefficients (the docstring's signs)."""
    run, n_gear = _run(), 150.0
    dr = run.dtheta_m / n_gear - run.dq
    k_m, b_m, d, fc, fv = 0.2, 2e-4, 15.0, 0.3, 0.01
    tau_m = n_gear * (k_m * run.i_q - b_m * run.ddtheta_m - d * dr / n_gear
                      - fc * np.sign(run.dtheta_m) - fv * run.dtheta_m)
    est, _reg, (d_m, _se) = motor_regression(FilteredRun(**{**vars(run), 'tau_j': tau_m}),
                                             n_gear, 0.5)
    assert_allclose([est[n].value for n in ('k_m', 'B_m', 'F_c,m', 'F_v,m')] + [d_m],
                    [k_m, b_m, fc, fv, d], rtol=1e-6)
    m, mgl, off, fcl, fvl = 2.0, 35.0, 0.1, 1.5, 4.0
    tau_l = (m * run.ddq + mgl * np.sin(run.q + off) + fcl * np.sign(run.dq) + fvl * run.dq
             - d * dr)
    est, _reg, (d_l, _se) = link_regression(FilteredRun(**{**vars(run), 'tau_j': tau_l}),
                                            n_gear, off, 0.01)
    assert_allclose([est[n].value for n in ('M', 'm g l_c', 'F_c,l', 'F_v,l')] + [d_l],
                    [m, mgl, fcl, fvl, d], rtol=1e-6)
    assert est['m g l_c'].note == 'gravity offset 0.1 rad taken from the base parameters'


def _sine(period_s=0.01, n=600, w=2.0 * math.pi * 0.7):
    t = np.arange(n) * period_s
    sos = butter(2, 10.0, fs=1.0 / period_s, output='sos')
    use = np.zeros(n, dtype=bool)
    use[30:-30] = True
    return t, np.sin(w * t), w * np.cos(w * t), sos, use


@pytest.mark.parametrize('use_logged', [False, True])
def test_a_logged_velocity_that_agrees_is_used_when_asked_for(use_logged):
    t, pos, vel, sos, use = _sine()
    ok = np.ones(t.size, dtype=bool)
    pos_f = sosfiltfilt(sos, pos)
    v, a, note = logged_derivative(pos_f, vel, ok, use, sos, None, 0.01, 'dq', use_logged)
    want = sosfiltfilt(sos, vel) if use_logged else np.gradient(pos_f, 0.01)
    assert_allclose(v, want, rtol=0, atol=1e-12)
    assert_allclose(a, np.gradient(want, 0.01), rtol=0, atol=1e-9)
    assert ('logged dq used' in note) == use_logged
    gain, shift_ms = (float(x) for x in re.search(r'gain (\S+), shift (\S+) ms', note).groups())
    assert abs(gain - 1.0) < 0.01 and abs(shift_ms) < 0.1
    assert ('agrees' in note) == (not use_logged)


@pytest.mark.parametrize('vel_of, why', [
    (lambda v: v * 180.0 / math.pi, 'check its unit and scale'),      # deg/s given as rad/s
    (lambda v: np.roll(v, 3), 'lags or leads the position by more than a sample'),
    (lambda v: v + np.random.default_rng(0).normal(0.0, 2.0, v.size), 'does not follow'),
])
def test_a_logged_velocity_that_disagrees_is_not_used(vel_of, why):
    t, pos, vel, sos, use = _sine()
    ok = np.ones(t.size, dtype=bool)
    pos_f = sosfiltfilt(sos, pos)
    v, _a, note = logged_derivative(pos_f, vel_of(vel), ok, use, sos, None, 0.01, 'dq', True)
    assert_allclose(v, np.gradient(pos_f, 0.01), rtol=0, atol=1e-12)
    assert 'does not agree' in note and why in note, note


def test_no_or_sparse_logged_velocity():
    t, pos, vel, sos, use = _sine()
    ok = np.ones(t.size, dtype=bool)
    pos_f = sosfiltfilt(sos, pos)
    assert logged_derivative(pos_f, None, ok, use, sos, None, 0.01, 'dq', True)[2] == ''
    half = np.where(t < t[-1] / 2, vel, np.nan)
    note = logged_derivative(pos_f, half, ok, use, sos, None, 0.01, 'dq', True)[2]
    assert 'not checked: it covers' in note
    still = np.zeros(t.size)
    note = logged_derivative(still, vel, ok, use, sos, None, 0.01, 'dq', True)[2]
    assert 'does not move' in note


def test_the_commissioning_segment_reads_the_velocity_use_of_the_recording():
    t, pos, vel, _sos, _use = _sine(n=1000)
    sig = {'q': pos, 'theta_m': 100.0 * pos, 'tau_j': np.cos(t), 'i_q': np.sin(2 * t)}
    for use, used in (('check', False), ('identification', True)):
        extra = {'velocity': np.column_stack([vel, 100.0 * vel]), 'velocity_use': use}
        rec = from_signals(t, sig, extra=extra)
        seg = segment(rec, 10.0, 0.01)
        assert ('used' in seg.velocity_notes['dq']) == used, seg.velocity_notes
        assert ('used' in seg.velocity_notes['dtheta_m']) == used
        # the recording's plain values survive slicing
        assert rec.slice(10, 500).extra['velocity_use'] == use


def test_identify_filtered_run_takes_the_logged_velocities():
    t, pos, vel, _sos, _use = _sine(period_s=1e-3, n=4000, w=2.0 * math.pi * 1.5)
    ok = np.ones(t.size, dtype=bool)
    args = (pos, 50.0 * pos, np.cos(t), np.sin(t), ok, 20.0, 1e-3)
    logged = np.column_stack([vel, np.full(t.size, np.nan)])
    plain = filtered_run(*args)
    run = filtered_run(*args, velocity=logged, use_logged=True)
    assert plain.velocity_notes == {}
    assert list(run.velocity_notes) == ['dq'] and 'logged dq used' in run.velocity_notes['dq']
    # the filtered logged velocity is the filtered position's derivative up to the difference
    assert np.max(np.abs(run.dq - plain.dq)[run.use]) < 1e-3 * np.max(np.abs(vel))
    assert_allclose(run.dtheta_m, plain.dtheta_m, rtol=0, atol=0)
