"""Hypotheses of the fault identification: deviation signals and single fits, closed form."""
from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
import pytest

from joint_fdi.core.params import load_fdi_params, replace_model
from joint_fdi.core.signals import IN_I1, IN_Q, IN_TAU_J, IN_THETA_M, N_IN, N_RES, RESIDUAL_INDEX
from joint_fdi.offline.fault_hypotheses import Hypothesis, fit_hypothesis, sensor_hypotheses

LINEAR = replace_model(load_fdi_params(), stiffness_a2_nm_per_rad3=0.0,
                       stiffness_a3_nm_per_rad5=0.0)
DT = 1e-3
N = 1000
T = np.arange(N) * DT
J0 = 500                    # change sample (0.5 s)
I_FIRST = 550               # first flag (0.55 s)
SD = 0.01


def _hypothesis(e, y) -> Hypothesis:
    return Hypothesis('link_encoder', 'q', 'obs_q', 'obs_q', 'rad', e, y, y - e)


def test_sensor_deviations_follow_the_output_observer():
    """q: e = -obs_q; theta_m: e = N obs_q; tau_J: e = tau_J - K (theta_m/N - q); currents: sum."""
    rng = np.random.default_rng(0)
    u = rng.normal(size=(50, N_IN))
    res = np.full((50, N_RES), np.nan)
    res[:, RESIDUAL_INDEX['obs_q']] = 1e-3
    res[:, RESIDUAL_INDEX['lim_i_sum']] = 0.0
    hyps = {h.target: h for h in sensor_hypotheses(['q', 'theta_m', 'tau_j', 'i2'], u, res,
                                                   LINEAR)}
    m = LINEAR.model
    assert_allclose(hyps['q'].e, -1e-3)
    assert_allclose(hyps['theta_m'].e, m.gear_ratio * 1e-3)
    tau_hat = m.stiffness_nm_per_rad * (u[:, IN_THETA_M] / m.gear_ratio - u[:, IN_Q])
    assert_allclose(hyps['tau_j'].e, u[:, IN_TAU_J] - tau_hat, rtol=1e-12)
    assert_allclose(hyps['i2'].e, u[:, IN_I1:IN_I1 + 3].sum(axis=1), rtol=1e-12)
    assert [hyps[k].relation for k in ('q', 'theta_m', 'tau_j', 'i2')] == [
        'obs_q', 'obs_q', 'obs_q', 'i_sum']
    assert [hyps[k].component for k in ('q', 'tau_j', 'i2')] == [
        'link_encoder', 'torque_sensor', 'current_sensor_2']
    # the common unit of the relation: obs_q for the position sensors
    assert_allclose(hyps['q'].common * hyps['q'].e, 1e-3)
    assert_allclose(hyps['theta_m'].common * hyps['theta_m'].e, 1e-3)


@pytest.mark.parametrize('cls, size, e_of', [
    ('offset', 0.2, lambda y: np.full(N, 0.2)),
    ('drift', 0.8, lambda y: 0.8 * (T - T[J0])),
    ('gain', 1.25, lambda y: (1.0 - 1.0 / 1.25) * y),
])
def test_a_fault_model_and_its_change_time_are_recovered(cls, size, e_of):
    """e = fault after J0 + white noise: the class, its size and the onset sample."""
    rng = np.random.default_rng(1)
    y = 0.5 + np.sin(2 * np.pi * 2.0 * T)
    fault = e_of(y)
    fault[:J0] = 0.0
    e = fault + SD * rng.standard_normal(N)
    r = fit_hypothesis(_hypothesis(e, y), T, None, 0, I_FIRST, N - 1)
    assert r.cls == cls
    assert r.size == pytest.approx(size, abs=5.0 * r.se)
    assert 0.0 < r.se < 0.01 * size
    assert abs(r.onset_s - T[J0]) <= 1.5 * DT              # within a sample
    assert r.interval[0] <= r.onset_s <= r.interval[1]
    assert r.evidence > 10.0 and r.explained > 0.95 and not r.definite


def test_no_change_is_no_decisive_evidence():
    e = SD * np.random.default_rng(2).standard_normal(N)
    r = fit_hypothesis(_hypothesis(e, 0.5 + np.sin(2 * np.pi * 2.0 * T)), T, None, 0, I_FIRST,
                       N - 1)
    assert r is None or r.evidence < 10.0


def test_a_frozen_output_is_a_hold_at_its_value():
    """The sensor repeats sample J0 - 1 from J0 on while its redundant estimate moves on."""
    motion = np.sin(2 * np.pi * 1.0 * T)
    y = motion.copy()
    y[J0:] = y[J0 - 1]
    r = fit_hypothesis(_hypothesis(y - motion, y), T, None, 0, I_FIRST, N - 1)
    assert (r.cls, r.definite) == ('hold', 2)
    assert r.size == y[J0 - 1]
    assert r.onset_s == pytest.approx(T[J0])


def test_too_short_a_window_gives_none():
    """Fewer than MIN_PRE + MIN_POST + 2 = 32 usable samples: no fit."""
    e = np.zeros(N)
    e[20:] = 1.0
    assert fit_hypothesis(_hypothesis(e, np.ones(N)), T, None, 0, 20, 30) is None
    assert fit_hypothesis(_hypothesis(e, np.ones(N)), T, None, 0, 20, 31) is not None
