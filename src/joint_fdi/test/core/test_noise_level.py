"""Noise-level checks (core.noise_level) against closed-form cases and through FdiCore.

White noise of a known standard deviation on top of a smooth signal gives the log ratio to the
reference; a frozen reading gives the clipped minimum; a gap restarts the estimate; step and
run agree bit for bit; the isolation names the sensor whose noise left its band.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from joint_fdi.core.detector import FdiCore
from joint_fdi.core.isolation import suspect
from joint_fdi.core.noise_level import (
    CLIP, HUBER, JUMP_N, MIN_WINDOW, N_NOISE, NoiseDetector, references, window_samples,
)
from joint_fdi.core.params import (
    FdiParameterError, fdi_params_from_mapping, load_fdi_params, replace_model,
)
from joint_fdi.core.signals import (
    GROUP_NAMES, INPUT_NAMES, N_GROUPS, N_IN, N_RES, NOISE_SENSORS, R_NOISE0, RESIDUAL_INDEX,
)
from joint_fdi.core.thresholds import Thresholds
from joint_msgs_py.typed_params import to_dict

FP = load_fdi_params()
T = FP.processing.sample_period_s
J_TJ = [s for s, _g in NOISE_SENSORS].index('tau_j')
J_UDC = [s for s, _g in NOISE_SENSORS].index('u_dc')


def _inputs(n: int, seed: int = 0, sigma_tj: float = 0.03):
    """Smooth joint-like readings plus white noise (tau_J: of the given standard deviation)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    u = np.zeros((n, N_IN))
    u[:, INPUT_NAMES.index('tau_j')] = 20.0 * np.sin(2 * np.pi * 2.0 * t) \
        + rng.normal(0.0, sigma_tj, n)
    for k, name in enumerate(('i1', 'i2', 'i3')):
        u[:, INPUT_NAMES.index(name)] = 3.0 * np.sin(2 * np.pi * 30.0 * t - 2 * np.pi * k / 3) \
            + rng.normal(0.0, 0.03, n)
    u[:, INPUT_NAMES.index('u_dc')] = 48.0 + rng.normal(0.0, 0.02, n)
    u[:, INPUT_NAMES.index('i_q')] = 1.0 + rng.normal(0.0, 0.003, n)
    return t, u, np.ones((n, N_GROUPS), dtype=np.uint8)


def test_white_noise_gives_the_log_ratio_to_the_reference():
    _, u, v = _inputs(20000, sigma_tj=0.09)
    r = NoiseDetector(FP).run(u, v)
    # third differences remove the sine (a (2 pi f T)^3 << sigma): ln(sigma / sigma_ref)
    assert np.nanmedian(r[:, J_TJ]) == pytest.approx(math.log(3.0), abs=0.06)
    assert abs(np.nanmedian(r[:, J_UDC])) < 0.05
    # the estimate's spread follows its window (n_w samples of a chi-square)
    n_w = window_samples(FP)
    assert np.nanstd(r[:, J_TJ]) < 3.0 / math.sqrt(n_w)


def test_frozen_reading_gives_the_clipped_minimum_and_a_gap_restarts():
    _, u, v = _inputs(3000)
    j_in = INPUT_NAMES.index('tau_j')
    u[1500:, j_in] = u[1499, j_in]                     # hold
    v[1000:1010, GROUP_NAMES.index('joint_torque')] = 0
    r = NoiseDetector(FP).run(u, v)
    n_w = window_samples(FP)
    assert np.all(np.isnan(r[1000:1010 + n_w + 2, J_TJ]))
    assert np.isfinite(r[1010 + n_w + 3, J_TJ])
    # the mean square decays as exp(-k / n_w): the log ratio falls by 1 / (2 n_w) per sample
    assert np.all(np.diff(r[1503:, J_TJ]) < 0.0)
    assert np.all(r[1500 + 4 * n_w:, J_TJ] < -1.5)
    assert np.all(r[1500 + 12 * n_w:, J_TJ] < -5.0)
    assert np.all(r[:, J_TJ][np.isfinite(r[:, J_TJ])] >= -CLIP)
    # the other readings are not touched by the torque stream's gap
    assert np.all(np.isfinite(r[1000:1010 + n_w + 2, J_UDC]))


def test_warm_up_and_window_follow_the_rate():
    pr = FP.processing
    _, u, v = _inputs(2000)
    r = NoiseDetector(FP).run(u, v)
    warm = int(round(pr.warmup_s / T))
    assert np.all(np.isnan(r[:warm])) and np.all(np.isfinite(r[warm + 1:, J_TJ]))
    d = to_dict(FP)
    d['processing']['sample_period_s'] = 0.01
    slow = fdi_params_from_mapping(d)
    assert window_samples(slow) == MIN_WINDOW        # 0.05 s at 100 Hz: 5 samples -> 16
    assert window_samples(FP) == int(round(pr.noise_window_s / T))


def test_step_and_run_are_bit_identical():
    _, u, v = _inputs(1500, seed=3)
    v[700:705, GROUP_NAMES.index('joint_torque')] = 0
    a = NoiseDetector(FP)
    b = NoiseDetector(FP)
    run = a.run(u, v)
    step = np.array([b.step(u[i], v[i]).copy() for i in range(u.shape[0])])
    np.testing.assert_array_equal(run, step)


def test_references_come_from_the_model_and_are_validated():
    ref = references(FP)
    assert ref.shape == (N_NOISE,) and np.all(ref > 0.0)
    assert NoiseDetector(FP).run(np.zeros((3, N_IN)), np.ones((3, N_GROUPS), np.uint8)).shape \
        == (3, 2 * N_NOISE)
    assert ref[J_TJ] == FP.model.tau_j_noise_std_nm
    with pytest.raises(FdiParameterError, match='tau_j_noise_std_nm'):
        replace_model(FP, tau_j_noise_std_nm=0.0)


def test_fdi_core_flags_extra_noise_and_names_the_sensor():
    t, u, v = _inputs(4000)
    groups = ('joint_torque', 'bus_voltage')
    thr = np.full(N_RES, np.inf)
    thr[R_NOISE0:R_NOISE0 + N_NOISE] = 0.6
    core = FdiCore(FP, Thresholds(thr), groups)
    j_in = INPUT_NAMES.index('tau_j')
    u[2000:, j_in] += np.random.default_rng(9).normal(0.0, 0.3, 2000)
    out = core.run(t, u, v)
    k = RESIDUAL_INDEX['sig_noise_tau_j']
    assert not out.flags[:2000].any()
    assert out.flags[2100:, k].all()
    assert suspect(out.flags[-1]) == 'torque_sensor'
    # a signal group that is not there leaves its check unevaluated
    core = FdiCore(FP, Thresholds(thr), ('joint_torque',))
    assert np.all(np.isnan(core.run(t, u, v).residuals[:, RESIDUAL_INDEX['sig_noise_u_dc']]))


def test_a_jump_or_a_peak_barely_moves_the_level_but_extra_noise_does():
    """Robust (Huber) level: an abrupt offset or one spike of 100 sigma is the model residuals'
    business; 0.5 N m of extra noise on 0.03 N m crosses 0.6 within 20 samples."""
    _, u, v = _inputs(3000, seed=5)
    j_in = INPUT_NAMES.index('tau_j')
    base = NoiseDetector(FP).run(u, v)[:, J_TJ]
    jumped = u.copy()
    jumped[1500:, j_in] += 3.0                           # offset step of 100 sigma
    jumped[2200, j_in] += 3.0                            # a single spike
    r = NoiseDetector(FP).run(jumped, v)[:, J_TJ]
    # a spike makes 4 third differences large, each enters at most HUBER^2 x the level:
    # ln sigma^ rises by at most 4/2 ln(1 + (HUBER^2 - 1) / n_w)
    bound = 2.0 * math.log(1.0 + (HUBER ** 2 - 1.0) / window_samples(FP))
    assert np.nanmax(np.abs(r - base)) < bound + 0.02 < 0.6
    noisy = u.copy()
    noisy[1500:, j_in] += np.random.default_rng(1).normal(0.0, 0.5, 1500)
    r = NoiseDetector(FP).run(noisy, v)[:, J_TJ]
    assert np.all(r[1500:1500 + 2] < 0.6) and np.all(r[1500 + 20:] > 0.6)
    assert np.nanmedian(r[2000:]) == pytest.approx(math.log(0.5 / 0.03), abs=0.1)


def test_jump_check_flags_a_spike_once_its_whole_pattern_is_in_the_window():
    _, u, v = _inputs(3000, seed=2)
    j_in = INPUT_NAMES.index('tau_j')
    clean = NoiseDetector(FP).run(u, v)[:, N_NOISE + J_TJ]
    assert np.nanmax(clean) < 6.0                      # white noise: about 1
    u[2000, j_in] += 1.0                               # a spike of 33 sigma
    r = NoiseDetector(FP).run(u, v)[:, N_NOISE + J_TJ]
    big = np.flatnonzero(r > 6.0)
    # its third differences (a, -3a, 3a, -a) at 2000..2003 are all in the window from 2003
    # on, and their largest in its middle five until 2008
    assert big.min() == 2003 and big.max() <= 2000 + JUMP_N - 1
    # the largest third difference of a spike a is 3 a; sum and moment vanish: against the
    # level sqrt(20) sigma
    assert np.nanmax(r) == pytest.approx(3.0 / (math.sqrt(20.0) * 0.03), rel=0.25)


def test_jump_check_flags_an_offset_step_by_twice_its_size():
    _, u, v = _inputs(3000, seed=3)
    j_in = INPUT_NAMES.index('tau_j')
    u[2000:, j_in] += 1.0                              # an offset of 33 sigma
    r = NoiseDetector(FP).run(u, v)[:, N_NOISE + J_TJ]
    big = np.flatnonzero(r > 6.0)
    # (a, -2a, a) at 2000..2002: whole in the window from 2002 on (its middle holds a), with
    # -2a in the middle from 2003
    assert big.min() >= 2002 and big.max() <= 2000 + JUMP_N - 1
    assert r[2002] == pytest.approx(1.0 / (math.sqrt(20.0) * 0.03), rel=0.4)
    assert np.nanmax(r) == pytest.approx(2.0 / (math.sqrt(20.0) * 0.03), rel=0.25)


@pytest.mark.parametrize('phi', [0.0, 0.3, 0.77])
@pytest.mark.parametrize('order', [1, 2])
def test_a_kink_of_the_motion_is_no_jump_of_the_reading(order, phi):
    """The joint's torque changes its slope (link friction that sticks: the deflection ramps)
    or its curvature (a load that starts) within a sample: third differences as large as a
    step's, which the bare check flagged; sum and moment take them back to the noise."""
    _, u, v = _inputs(3000, seed=4)
    j_in = INPUT_NAMES.index('tau_j')
    t = np.arange(3000) - 2000.0 - phi
    # 1.7 N m per sample (57 sigma), or 6 N m per sample squared
    u[:, j_in] += 1.7 * np.maximum(t, 0.0) if order == 1 else 3.0 * np.maximum(t, 0.0) ** 2
    d3 = np.abs(np.diff(u[:, j_in], 3))
    assert d3[1990:2010].max() / (math.sqrt(20.0) * 0.03) > 6.0     # the bare check flags
    r = NoiseDetector(FP).run(u, v)[:, N_NOISE + J_TJ]
    assert np.nanmax(r[1000:]) < 6.0


def test_isolation_names_a_noisy_reading_only_while_the_model_residuals_are_quiet():
    """A drive or encoder fault makes the joint vibrate: the torque sensor then rightly sees
    noise, and the model rules decide."""
    def flags(*names):
        f = np.zeros(N_RES, dtype=bool)
        for n in names:
            f[RESIDUAL_INDEX[n]] = True
        return f
    assert suspect(flags('sig_noise_tau_j')) == 'torque_sensor'
    assert suspect(flags('sig_jump_tau_j')) == 'torque_sensor'
    # the observer consistent: the bus -- or a reading noise the windings filter out
    assert suspect(flags('sig_noise_u_dc')) == 'power_source|bus_voltage_sensor'
    assert suspect(flags('sig_noise_u_dc', 'obs_i1', 'obs_i2')) == 'bus_voltage_sensor'
    # with the motor balance failing the signal checks do not decide
    assert suspect(flags('sig_noise_tau_j', 'par_none', 'par_iso_q', 'par_iso_tau_j',
                         'par_iso_theta_m')) == 'mechanics'
    assert suspect(flags('sig_noise_tau_j', 'obs_q', 'par_none', 'par_iso_q',
                         'par_iso_tau_j')) == 'motor_encoder'
