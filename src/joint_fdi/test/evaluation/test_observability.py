"""Observability (faulty run against its fault-free twin) and the peak ratios, closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest

from joint_fdi.core.signals import (
    GROUP_NAMES, IN_Q, IN_TAU_J, N_GROUPS, N_IN, N_RES, RESIDUAL_INDEX,
)
from joint_fdi.evaluation.detection_tables import NONE, PEAK, STEADY
from joint_fdi.evaluation.observability import (
    OBSERVABLE_FACTOR, deviations, peak_ratios, signal_levels,
)


def _pair(n=2000, onset_k=1000):
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(0)
    twin = np.zeros((n, N_IN))
    twin[:, IN_Q] = np.round(np.sin(t) / 1e-4) * 1e-4            # a quantized reading
    twin[:, IN_TAU_J] = 10.0 + 0.03 * rng.standard_normal(n)     # a noisy one
    valid = np.ones((n, N_GROUPS), dtype=np.uint8)
    code = np.zeros((n, N_GROUPS), dtype=np.int8)
    return t, twin, valid, code, t[onset_k]


LEVELS = {'q': 1e-4, 'theta_m': 1e-4, 'tau_j': 0.03, 'i1': 0.03, 'i2': 0.03, 'i3': 0.03,
          'i_q': 0.03, 'u_dc': 0.02}
GROUPS = ('link_encoder', 'joint_torque', 'motor_encoder')


def test_observability_on_a_synthetic_pair() -> None:
    t, twin, valid, code, onset = _pair()
    after = t >= onset
    # a step of 10 counts on q from the onset: observable, lasting, from the onset
    u = twin.copy()
    u[after, IN_Q] += 10e-4
    d = deviations(t, onset, GROUPS, u, valid, code, twin, valid, code, LEVELS)
    assert d['signals']['q']['ratio'] == pytest.approx(10.0)
    assert d['signals']['q']['first_s'] == pytest.approx(onset)
    assert d['signals']['tau_j']['ratio'] == 0.0 and d['strongest'] == 'q'
    assert d['observable'] and d['change'] == STEADY
    assert d['first_change_s'] == pytest.approx(onset)
    assert d['changed_s'] == pytest.approx(after.sum() * 1e-3)
    assert 'i1' not in d['signals']                  # not a group of this recording
    # a change before the onset does not count
    u = twin.copy()
    u[:900, IN_Q] += 1.0
    assert not deviations(t, onset, GROUPS, u, valid, code, twin, valid, code,
                          LEVELS)['observable']
    # one sample of 20 counts: observable, but a transient change
    u = twin.copy()
    u[1500, IN_Q] += 20e-4
    d = deviations(t, onset, GROUPS, u, valid, code, twin, valid, code, LEVELS)
    assert d['observable'] and d['change'] == PEAK and d['changed_s'] == pytest.approx(1e-3)
    # a held noisy reading differs from the live one by noise only: below 5 levels
    u = twin.copy()
    u[after, IN_TAU_J] = twin[1000, IN_TAU_J]
    d = deviations(t, onset, GROUPS, u, valid, code, twin, valid, code, LEVELS)
    assert 2.0 < d['signals']['tau_j']['ratio'] < OBSERVABLE_FACTOR and not d['observable']
    assert d['change'] == NONE
    # messages missing after the onset: observable through the communication state, and the
    # missing samples' values are not compared
    v = valid.copy()
    c = code.copy()
    g = GROUP_NAMES.index('link_encoder')
    v[1200:1300, g] = 0
    c[1200:1300, g] = 1
    u = twin.copy()
    u[1200:1300, IN_Q] = np.nan
    d = deviations(t, onset, GROUPS, u, v, c, twin, valid, code, LEVELS)
    assert d['comm'] == {'link_encoder': pytest.approx(0.1)} and d['observable']
    assert d['signals']['q']['max_dev'] == 0.0 and d['first_change_s'] == pytest.approx(1.2)
    with pytest.raises(ValueError, match='differ in shape'):
        deviations(t, onset, GROUPS, u[:10], v, c, twin, valid, code, LEVELS)


def test_signal_levels_from_the_sensor_parameters() -> None:
    from joint_sim.sensors import SensorBankParams
    lv = signal_levels(SensorBankParams.reference())
    assert lv['q'] == pytest.approx(2 * math.pi / 36000)
    assert lv['theta_m'] == pytest.approx(2 * math.pi / 20000)
    assert lv['tau_j'] == pytest.approx(0.03)                  # noise above the 16-bit lsb
    assert lv['i1'] == lv['i_q'] == pytest.approx(0.03)
    assert lv['u_dc'] == pytest.approx(0.05)                   # reference bus ADC noise


def test_peak_ratios_closed_form() -> None:
    t = np.arange(10) * 1e-3
    r = np.full((10, N_RES), np.nan)
    i, j = RESIDUAL_INDEX['obs_q'], RESIDUAL_INDEX['par_none']
    r[:, i] = [0.1, -0.2, 0.1, 0.1, 0.1, 0.4, -0.6, 0.1, 0.2, 0.1]
    r[:5, j] = 0.05
    thr = np.full((10, N_RES), 0.2)
    thr[7:, i] = 0.1                                      # a dynamic threshold drops
    fixed = np.full(N_RES, 0.2)
    out = peak_ratios(t, r, thr, 0.005, ('obs_q', 'par_none'), fixed)
    assert out['obs_q'] == pytest.approx([3.0, 1.0, 3.0])
    assert out['par_none'] == [None, 0.25, None]           # never evaluated after the onset
    free = peak_ratios(t, r, thr, None, ('obs_q',))
    assert free['obs_q'] == [None, pytest.approx(3.0)]
