"""The FDI core's disabled residuals: not evaluated, never flag, reported with their reason."""
from __future__ import annotations

import numpy as np
import pytest

from joint_fdi.core.detector import FdiCore, FdiError, disabled_with_change_tests
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.recording import from_signals
from joint_fdi.core.signals import N_RES, RESIDUAL_INDEX
from joint_fdi.core.thresholds import Thresholds

FP = load_fdi_params()
T = np.arange(1500) * 1e-3


def _rec():
    m = FP.model
    q = 0.1 * np.sin(2.0 * np.pi * 0.7 * T)
    tau_j = 8.0 + 5.0 * np.sin(2.0 * np.pi * 1.3 * T)
    return from_signals(T, dict(q=q, theta_m=m.gear_ratio * (q + tau_j / m.stiffness_nm_per_rad),
                                tau_j=tau_j, i_q=0.5 * np.cos(2.0 * np.pi * 0.9 * T)))


def test_disabled_residuals_do_not_run_and_say_why():
    rec = _rec()
    tiny = Thresholds(values=np.full(N_RES, 1e-9))          # everything evaluated flags
    why = {'obs_q': 'stiffness not identified', 'spec_pos_amp': 'rate too low',
           'glr_par_none': 'not wanted'}
    core = FdiCore(FP, tiny, rec.groups, disabled=why)
    out = core.run_recording(rec)
    av = core.availability
    off = ['obs_q', 'cusum_obs_q', 'glr_obs_q', 'spec_pos_amp', 'glr_par_none']
    for name in off:
        i = RESIDUAL_INDEX[name]
        assert np.all(np.isnan(out.residuals[:, i])) and not out.flags[:, i].any(), name
        assert name not in av.enabled and name in av.missing, name
    assert av.missing['obs_q'] == 'disabled: stiffness not identified'
    assert av.missing['cusum_obs_q'] == ('disabled: its base residual obs_q is disabled: '
                                         'stiffness not identified')
    assert 'not evaluated: glr_obs_q: disabled' in av.report()
    # the others still run (and flag, with these thresholds); cusum_par_none keeps running
    for name in ('obs_tau_ext', 'par_none', 'cusum_par_none', 'spec_dir_amp'):
        assert name in av.enabled and np.isfinite(out.residuals[:, RESIDUAL_INDEX[name]]).any()
    # a residual lacking its signal keeps that reason first
    core2 = FdiCore(FP, tiny, rec.groups, disabled={'obs_i1': 'rate'})
    assert core2.availability.missing['obs_i1'].startswith('needs')
    # live and offline agree
    core.reset()
    for k in range(rec.n):
        r, f, v = core.step(rec.t[k], rec.u[k], rec.valid[k])
        np.testing.assert_array_equal(r, out.residuals[k])
        np.testing.assert_array_equal(f, out.flags[k])
        assert v == out.verdict[k]


def test_disabling_everything_or_unknown_names_is_an_error():
    rec = _rec()
    th = Thresholds(values=np.full(N_RES, np.inf))
    with pytest.raises(FdiError, match="disabled: unknown residual 'obs_x'"):
        FdiCore(FP, th, rec.groups, disabled={'obs_x': 'typo'})
    everything = {n: 'off' for n in FdiCore(FP, th, rec.groups).availability.enabled}
    with pytest.raises(FdiError, match='no residual can run'):
        FdiCore(FP, th, rec.groups, disabled=everything)
    assert disabled_with_change_tests(None) == {}
    assert set(disabled_with_change_tests({'lim_u_dc': 'x'})) == {
        'lim_u_dc', 'cusum_lim_u_dc', 'glr_lim_u_dc'}
