"""The FDI's processing derived from a sample rate: unchanged at its own, limits elsewhere."""
from __future__ import annotations

import dataclasses
import math

from numpy.testing import assert_allclose
import pytest

from joint_fdi.core import rate
from joint_fdi.core.change_detection import change_parameters
from joint_fdi.core.params import FdiParameterError, load_fdi_params
from joint_fdi.core.rate import NOISE_MOTION_GAIN, NOISE_RESIDUALS, RateError, for_period
from joint_fdi.core.residual_kernel import P_WARMUP_N, parameter_vector, svf_coefficients
from joint_fdi.core.spectral import SpectralDetector
from joint_fdi.core.spectral_params import SpectralParams

RATES_HZ = (50.0, 99.3253, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0)


@pytest.fixture(scope='module')
def shipped():
    return load_fdi_params()


def test_shipped_params_at_their_own_rate_come_back_unchanged(shipped):
    assert shipped.processing.sample_period_s == 0.001
    a = for_period(shipped, 0.001)
    assert a.params is shipped and a.params == shipped
    assert a.spectral == SpectralParams()
    assert a.disabled == {} and a.notes == () and a.report() == ''
    sp = SpectralParams(window_rev=4.0)
    assert for_period(shipped, 0.001, sp).spectral is sp
    # a period within float noise of the parameters' own is the same rate
    assert for_period(shipped, 0.001 * (1 + 1e-12)).params is shipped


@pytest.mark.parametrize('rate_hz', RATES_HZ)
def test_derived_processing_respects_the_rate(shipped, rate_hz):
    period = 1.0 / rate_hz
    a = for_period(shipped, period)
    pr, pr0 = a.params.processing, shipped.processing
    assert pr.sample_period_s == period and a.period_s == period
    assert a.params.model == shipped.model
    # filters below 0.2 fs, or as shipped if that is lower
    for name in ('velocity_filter_hz', 'model_filter_hz'):
        assert getattr(pr, name) == min(getattr(pr0, name), rate.FILTER_MAX_SHARE * rate_hz)
    # forward-Euler observers: gain x T <= 0.5
    for name in ('friction_gain_per_s', 'momentum_gain_per_s'):
        assert getattr(pr, name) == min(getattr(pr0, name), rate.OBSERVER_MAX_GAIN_T / period)
    # RLS: the same memory in seconds, lambda^(1/T) kept
    assert_allclose(math.log(pr.rls_forgetting) / period,
                    math.log(pr0.rls_forgetting) / pr0.sample_period_s, rtol=1e-12)
    # warm-up: 5 time constants of the slowest filter / observer, 10 samples
    tau = max(1.0 / (rate._ZETA * 2 * math.pi * pr.velocity_filter_hz),
              1.0 / (rate._ZETA * 2 * math.pi * pr.model_filter_hz),
              1.0 / pr.friction_gain_per_s, 1.0 / pr.momentum_gain_per_s)
    assert pr.warmup_s >= max(5.0 * tau, 10 * period) - 1e-12
    assert pr.warmup_s >= pr0.warmup_s
    # seconds stay seconds
    assert (pr.recovery_s, pr.align_window_s) == (pr0.recovery_s, pr0.align_window_s)
    assert pr.glr_window_s == max(pr0.glr_window_s, 4 * period)
    assert change_parameters(a.params)[1][0] == 4
    # the duty trace exists at the graph's 1 kHz only
    assert pr.pwm_steps_per_sample == (20 if rate_hz == 1000.0 else 0)
    # the kernel takes it: warm-up in samples, stable filters (|eigenvalues| < 1)
    pv = parameter_vector(a.params, 2.0)
    assert pv[P_WARMUP_N] == round(pr.warmup_s / period)
    a00, a01, a10, a11, *_ = svf_coefficients(pr.model_filter_hz, period)
    det, trace = a00 * a11 - a01 * a10, a00 + a11
    assert 0.0 < det < 1.0 and abs(trace) < 1.0 + det


@pytest.mark.parametrize('rate_hz', RATES_HZ)
def test_order_spectra_below_0_4_fs_and_accepted_by_the_detector(shipped, rate_hz):
    a = for_period(shipped, 1.0 / rate_hz)
    assert a.spectral is not None
    assert a.spectral.max_frequency_hz < 0.4 * rate_hz
    assert a.spectral.max_frequency_hz == min(120.0, rate.SPECTRAL_MAX_SHARE * rate_hz)
    SpectralDetector(a.params, a.spectral)           # raises on a band it cannot compensate
    assert 'spec_pos_amp' not in a.disabled
    # the shipped settings at this rate are refused by the detector (the traceback)
    if 120.0 >= 0.4 * rate_hz:
        with pytest.raises(ValueError, match='must be below 0.4 x the sample rate'):
            SpectralDetector(a.params, SpectralParams())


def test_order_spectra_disabled_where_their_band_vanishes(shipped):
    a = for_period(shipped, 1.0)                      # 1 Hz: band below 0.35 Hz
    assert a.spectral is None
    for name in ('spec_pos_amp', 'spec_dir_amp'):
        assert 'lowest one' in a.disabled[name] and '1 Hz' in a.disabled[name]
    # a detector that needs higher speeds has no band at 10 Hz either; lower ones do
    fast = SpectralParams(min_speed_rad_s=100.0)      # order 1 at 15.9 Hz > 3.5 Hz
    assert for_period(shipped, 0.1, fast).spectral is None
    assert for_period(shipped, 0.1).spectral is not None


def test_line_current_observer_disabled_beyond_the_electrical_time_constant(shipped):
    m = shipped.model
    tau_el = (m.inductance_h - m.mutual_inductance_h) / m.resistance_ohm
    assert 0.002 < tau_el < 0.005
    assert set(for_period(shipped, 0.002).disabled) <= set(NOISE_RESIDUALS)
    a = for_period(shipped, 0.01)
    assert set(a.disabled) - set(NOISE_RESIDUALS) == {
        'obs_i1', 'obs_i2', 'obs_i3', 'cusum_obs_i1', 'glr_obs_i1', 'cusum_obs_i2',
        'glr_obs_i2', 'cusum_obs_i3', 'glr_obs_i3'}
    assert 'electrical time constant' in a.disabled['obs_i1']
    assert f'{tau_el * 1e3:.3g} ms' in a.disabled['obs_i1']
    assert 'base obs_i2' in a.disabled['glr_obs_i2']
    slow = dataclasses.replace(shipped, model=dataclasses.replace(m, inductance_h=0.02))
    assert 'obs_i1' not in for_period(slow, 0.01).disabled


def test_every_change_is_noted_once_and_adaptation_is_idempotent(shipped):
    a = for_period(shipped, 0.01)
    changed = [f.name for f in dataclasses.fields(a.params.processing)
               if getattr(a.params.processing, f.name) != getattr(shipped.processing, f.name)]
    assert changed and all(sum(n.startswith(name) for n in a.notes) == 1 for name in changed)
    assert any(n.startswith('spectral max_frequency_hz') for n in a.notes)
    assert a.report().splitlines()[0].startswith('rate 100 Hz: ')
    again = for_period(a.params, 0.01, a.spectral)
    assert again.params == a.params and again.spectral == a.spectral and again.notes == ()


@pytest.mark.parametrize('period', [0.0, -0.01, math.nan, math.inf, 2.0, 1e-6, True, '0.01'])
def test_unusable_periods_are_refused_by_name(shipped, period):
    with pytest.raises(RateError, match='sample period') as info:
        for_period(shipped, period)
    assert isinstance(info.value, FdiParameterError)


def test_noise_checks_run_while_third_differences_see_the_sensor_not_the_motion(shipped):
    """(2 sin(pi f T))^3 at the model filter's cut-off <= NOISE_MOTION_GAIN: 25 Hz -> 1.7 ms."""
    f = shipped.processing.model_filter_hz
    t_max = math.asin(NOISE_MOTION_GAIN ** (1.0 / 3.0) / 2.0) / (math.pi * f)
    assert 1.5e-3 < t_max < 2.0e-3
    for period in (2e-4, 1e-3, 0.99 * t_max):
        assert not set(NOISE_RESIDUALS) & set(for_period(shipped, period).disabled)
    for period in (1.01 * t_max, 0.01):
        off = for_period(shipped, period).disabled
        assert set(NOISE_RESIDUALS) <= set(off)
        assert 'cannot be told from the motion' in off['sig_noise_tau_j']
    assert set(NOISE_RESIDUALS) == {'sig_noise_tau_j', 'sig_noise_u_dc', 'sig_jump_tau_j',
                                    'sig_jump_u_dc'}
