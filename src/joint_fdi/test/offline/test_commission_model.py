"""The commissioning's regressions against a synthetic joint with known parameters."""
from __future__ import annotations

import math

import numpy as np
import pytest

from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.rate import for_period
from joint_fdi.core.recording import Recording
from joint_fdi.core.signals import (
    G_IQ, G_Q, G_THM, G_TJ, GROUP_NAMES, IN_IQ, IN_Q, IN_TAU_J, IN_THETA_M, N_GROUPS, N_IN,
)
from joint_fdi.offline.commission_fit import fit_model
from joint_fdi.offline.model_regressions import ModelIdentificationError

TRUE = {'N': 1.003, 'K': 20000.0, 'M': 0.8, 'A': 12.0, 'phi': 0.4, 'k_m': 3.0, 'B_m': 0.05,
        'F_c': 1.5, 'F_v': 2.0, 'b': 0.3}
GROUPS = ('link_encoder', 'motor_encoder', 'joint_torque', 'i_q')


def _joint(period_s: float, duration_s: float, offset_rad: float = 2e-4, seed: int = 0,
           noise: float = 1e-3) -> Recording:
    """A joint whose measured signals satisfy the commissioning's three equations exactly."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, period_s)
    q = 0.6 * np.sin(2 * math.pi * 0.7 * t) + 0.2 * np.sin(2 * math.pi * 1.9 * t + 1.0)
    dq = np.gradient(q, period_s)
    ddq = np.gradient(dq, period_s)
    vs = 0.02 * np.max(np.abs(dq))
    tau = TRUE['M'] * ddq + TRUE['A'] * np.sin(q + TRUE['phi']) + 0.5 * np.tanh(dq / vs)
    theta = TRUE['N'] * (q + tau / TRUE['K']) + offset_rad
    dth = np.gradient(theta / TRUE['N'], period_s)
    ddth = np.gradient(dth, period_s)
    iq = (tau + TRUE['B_m'] * ddth + TRUE['F_c'] * np.tanh(dth / vs) + TRUE['F_v'] * dth
          + TRUE['b']) / TRUE['k_m']
    u = np.full((t.size, N_IN), np.nan)
    u[:, IN_Q], u[:, IN_THETA_M] = q, theta
    u[:, IN_TAU_J] = tau + noise * rng.standard_normal(t.size)
    u[:, IN_IQ] = iq
    v = np.zeros((t.size, N_GROUPS), np.uint8)
    v[:, [G_Q, G_THM, G_TJ, G_IQ]] = 1
    return Recording(t=t, u=u, valid=v, groups=GROUPS, source='synthetic')


@pytest.mark.parametrize('period_s', [0.01, 0.001])
def test_parameters_are_recovered(period_s):
    """k_m, N, K, M and the gravity harmonic come back within a few standard errors."""
    base = for_period(load_fdi_params(), period_s).params
    mf = fit_model([_joint(period_s, 4.0)], base, True, 5.8e-4)
    e = mf.estimates
    assert e['N'].value == pytest.approx(TRUE['N'], rel=1e-4)
    assert e['K'].value == pytest.approx(TRUE['K'], rel=0.05)
    assert e['k_m'].value == pytest.approx(TRUE['k_m'], rel=0.05)
    assert e['M'].value == pytest.approx(TRUE['M'], rel=0.1)
    assert e['m l'].value * 9.81 == pytest.approx(TRUE['A'], rel=0.05)
    assert mf.params.model.gravity_angle_offset_rad == pytest.approx(TRUE['phi'], abs=0.05)
    for name in ('N', 'K', 'k_m', 'M'):
        assert e[name].identifiable, e[name]


def test_one_offset_per_recording():
    """Two recordings with different spring zeros: one offset each, the same stiffness."""
    base = for_period(load_fdi_params(), 0.01).params
    a, b = _joint(0.01, 3.0, 2e-4, seed=1), _joint(0.01, 3.0, -3e-4, seed=2)
    mf = fit_model([a, b], base, True, 5.8e-4)
    off = np.array(mf.spring_offsets_rad) / TRUE['N']
    assert off[0] - off[1] == pytest.approx(5e-4, rel=0.05)
    assert mf.estimates['K'].value == pytest.approx(TRUE['K'], rel=0.05)


def test_unexcited_parameters_disable_their_residuals():
    """A joint at rest identifies nothing it needs motion for; never the reference's values."""
    base = for_period(load_fdi_params(), 0.01).params
    rec = _joint(0.01, 2.0)
    rec.u[:, IN_Q] = 0.3
    rec.u[:, IN_THETA_M] = 0.3 * TRUE['N']
    rec.u[:, IN_TAU_J] = 1.0 + 1e-3 * np.random.default_rng(3).standard_normal(rec.n)
    rec.u[:, IN_IQ] = 0.5 + 1e-3 * np.random.default_rng(4).standard_normal(rec.n)
    with pytest.raises(ModelIdentificationError, match='not excited|usable samples'):
        fit_model([rec], base, True, 5.8e-4)


def test_short_recording_is_refused_with_the_reason():
    """Too few samples for the filter: the error says how many are needed."""
    base = for_period(load_fdi_params(), 0.01).params
    with pytest.raises(ModelIdentificationError, match='long enough|usable samples'):
        fit_model([_joint(0.01, 0.15)], base, True, 5.8e-4)


def test_fold_blocks_outlast_the_estimators_memory_where_the_recording_allows():
    """Blocks of twice the RLS memory (0.5 s at forgetting 0.998 and 1 kHz), never below 0.2 s,
    and short enough that each of the three folds still gets two blocks."""
    from joint_fdi.offline import commissioning as cm
    fp = load_fdi_params()
    memory = fp.processing.sample_period_s / (1.0 - fp.processing.rls_forgetting)
    assert memory == pytest.approx(0.5)
    assert cm.fold_block_s(8.0, memory) == pytest.approx(1.0)
    assert cm.fold_block_s(3.0, memory) == pytest.approx(0.5)        # 3 s / 6 blocks
    assert cm.fold_block_s(1.0, memory) == pytest.approx(cm.FOLD_BLOCK_S)
    # the masks: one 8 s recording at 1 kHz, blocks of 1000 samples dealt in turn
    n = 8000
    rec = Recording(t=np.arange(n) * 1e-3, u=np.zeros((n, N_IN)),
                    valid=np.ones((n, N_GROUPS), dtype=np.uint8), groups=GROUP_NAMES)
    masks = cm._fold_masks([rec], cm.FOLDS, fp)
    assert [int(m[0].sum()) for m in masks] == [3000, 3000, 2000]
    assert masks[0][0][:1000].all() and masks[1][0][1000:2000].all()
    assert sum(m[0].astype(int) for m in masks).max() == 1


def test_link_balance_is_widened_at_rest_by_the_link_friction():
    """At rest (nearness 1) the link-side balance's threshold grows by F_c,l; moving (0) it
    stays; other residuals and an unidentified friction (0) change nothing."""
    from joint_fdi.core import residual_kernel as kn
    from joint_fdi.core.signals import N_RES, RESIDUAL_INDEX
    from joint_fdi.core.thresholds import Thresholds
    from joint_fdi.offline.commissioning import LINK_BALANCE, _with_link_rest_band
    thr = Thresholds(values=np.full(N_RES, 3.0), dyn_base=np.ones(N_RES),
                     dyn_slopes=np.zeros((N_RES, kn.N_OP)))
    assert _with_link_rest_band(thr, 0.0) is thr
    wide = _with_link_rest_band(thr, 1.5)
    rest, moving = np.zeros(kn.N_OP), np.zeros(kn.N_OP)
    rest[kn.OP_NAMES.index('near_rest')] = 1.0
    for name in LINK_BALANCE:
        i = RESIDUAL_INDEX[name]
        assert wide.applied(True, rest)[i] == pytest.approx(2.5)
        assert wide.applied(True, moving)[i] == pytest.approx(1.0)
    other = RESIDUAL_INDEX['obs_q']
    assert wide.applied(True, rest)[other] == thr.applied(True, rest)[other] == 1.0


def test_jump_checks_keep_at_least_the_shipped_threshold():
    """The jump statistic is normalized by the reading's own noise: a commissioning's seconds
    of data do not show its tail, so its threshold never drops below the shipped one -- and a
    larger one from the data stays; nothing else changes."""
    from joint_fdi.core import residual_kernel as kn
    from joint_fdi.core.signals import N_RES, RESIDUAL_INDEX
    from joint_fdi.core.thresholds import Thresholds
    from joint_fdi.offline.commissioning import JUMP_CHECKS, _with_jump_floor
    shipped = Thresholds.load()
    op = np.zeros(kn.N_OP)
    for own in (0.5, 100.0):
        thr = Thresholds(values=np.full(N_RES, own))
        got = _with_jump_floor(thr, shipped)
        for name in JUMP_CHECKS:
            i = RESIDUAL_INDEX[name]
            assert got.applied(True, op)[i] == max(own, shipped.values[i])
            assert got.applied(False, op)[i] == max(own, shipped.values_no_trace[i])
        other = RESIDUAL_INDEX['sig_noise_tau_j']
        assert got.applied(True, op)[other] == own
