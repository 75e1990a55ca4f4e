"""The tolerance terms: closed forms of linear residuals, offsets, friction; live = offline."""
from __future__ import annotations

import math

import numpy as np
import pytest

from joint_fdi.core import residual_kernel as kn
from joint_fdi.core.detector import FdiCore, FdiError
from joint_fdi.core.params import load_fdi_params, replace_model
from joint_fdi.core.recording import from_signals
from joint_fdi.core.signals import GROUP_NAMES, N_RES, RESIDUAL_INDEX
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.core.tolerance_propagation import (
    FP_GAIN, FP_L, FP_LEVEL, FP_REL, FP_RHO, FP_T, FS_D, FS_LEVEL, N_FP, N_FS, STICK_S,
    _friction_parameters, _friction_term, _hysteresis, perturbations,
)
from joint_fdi.core.tolerances import ModelTolerances, Tolerance, ToleranceError

FP = load_fdi_params()
#: a linear spring: an offset of tau_J then moves the deflection by a constant
FP_LIN = replace_model(FP, stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
INF = np.full(N_RES, np.inf)
T = np.arange(2000) * 1e-3


def _rec(with_bus: bool = False):
    """A smooth two-mass motion: q, theta_m, tau_J, i_q (and a measured bus)."""
    m = FP.model
    q = 0.1 * np.sin(2.0 * np.pi * 0.7 * T)
    tau_j = 8.0 + 5.0 * np.sin(2.0 * np.pi * 1.3 * T)
    theta_m = m.gear_ratio * (q + tau_j / m.stiffness_nm_per_rad)
    sig = dict(q=q, theta_m=theta_m, tau_j=tau_j, i_q=0.5 * np.cos(2.0 * np.pi * 0.9 * T))
    if with_bus:
        sig['u_dc'] = 50.0 + 7.0 * np.sin(2.0 * np.pi * 0.2 * T)    # 43 .. 57 V
    return from_signals(T, sig)


def _only(*names: str) -> ModelTolerances:
    full = ModelTolerances.load()
    return ModelTolerances(tuple(full[n] for n in names))


def _run(rec, tol, params=FP):
    return FdiCore(params, Thresholds(values=INF, tolerances=tol),
                   rec.groups).run_recording(rec)


def test_absolute_range_must_hold_the_model_value():
    tol = ModelTolerances((Tolerance('bus', 'absolute', 50.0, 54.0, fields=('bus_voltage_v',)),))
    with pytest.raises(ToleranceError, match="bus_voltage_v = 48 lies outside"):
        perturbations(tol, FP, kn.CURRENT_LINE)
    rec = _rec()
    with pytest.raises(FdiError, match='model tolerances: .*outside'):
        FdiCore(FP, Thresholds(values=INF, tolerances=tol), rec.groups)


def test_linear_residuals_widen_by_regressor_times_tolerance():
    """tau_m^ - tau_m,des = k_m i_q,f - ...: the term is 5 % of |k_m i_q,f| (magnet -5..+2 %);
    tau_ext^ = ... - M ddq^: 15 % of |M ddq^| (link inertia +-15 %)."""
    rec = _rec()
    out = _run(rec, _only('magnet_constant'))
    tm = out.residuals[:, RESIDUAL_INDEX['obs_tau_m']]
    ok = np.isfinite(tm)
    assert ok.sum() > 1500
    np.testing.assert_allclose(out.tolerance[ok, RESIDUAL_INDEX['obs_tau_m']],
                               0.05 * np.abs(tm[ok]), rtol=1e-9, atol=1e-15)
    out = _run(rec, _only('link_inertia'))
    ok = np.isfinite(out.residuals[:, RESIDUAL_INDEX['obs_tau_ext']])
    np.testing.assert_allclose(out.tolerance[ok, RESIDUAL_INDEX['obs_tau_ext']],
                               0.15 * FP.model.link_inertia_kgm2 * out.op[ok, 1],
                               rtol=1e-9, atol=1e-12)
    # the term is in the applied threshold, nothing else changed
    assert np.all(out.applied == INF)
    assert np.all(out.tolerance[:, RESIDUAL_INDEX['obs_q']] == 0.0)


def test_offsets_and_absolute_ranges_closed_form():
    rec = _rec(with_bus=True)
    out = _run(rec, _only('torque_sensor_offset', 'bus_voltage'), FP_LIN)
    i = RESIDUAL_INDEX['obs_tau_ext']
    ok = np.isfinite(out.residuals[:, i])
    assert ok.sum() > 1500
    # tau_J +- 0.1 N m passes the (linear) model filter unchanged, and moves the linear
    # spring's deflection by a constant (no acceleration): the term is 0.1 N m
    np.testing.assert_allclose(out.tolerance[ok, i], 0.1, rtol=1e-6)
    # |U_dc - U_nom| with U_nom at 42 or 54 V instead of 48 V: it moves by 6 V at any U_dc
    j = RESIDUAL_INDEX['lim_u_dc']
    ok = np.isfinite(out.residuals[:, j])
    assert ok.sum() > 1500 and np.nanmax(out.residuals[:, j]) > 6.0   # beyond 54 V too
    np.testing.assert_allclose(out.tolerance[ok, j], 6.0, rtol=1e-12)


def test_step_and_run_give_identical_terms_and_applied_thresholds():
    rec = _rec()
    th = Thresholds.load()
    core = FdiCore(FP, th, rec.groups)
    assert core.tolerances == th.tolerances and core.propagation.n_copies > 10
    out = core.run_recording(rec)
    core.reset()
    for k in range(rec.n):
        r, f, _ = core.step(rec.t[k], rec.u[k], rec.valid[k])
        np.testing.assert_array_equal(r, out.residuals[k])
        np.testing.assert_array_equal(core.last_thresholds, out.applied[k])
        np.testing.assert_array_equal(core.last_tolerance, out.tolerance[k])
        np.testing.assert_array_equal(f, out.flags[k])
    base = th.applied(out.used_trace, out.op)
    np.testing.assert_array_equal(out.applied, base + out.tolerance)
    # the order spectra: the friction's relative share of themselves
    spec = [RESIDUAL_INDEX['spec_pos_amp'], RESIDUAL_INDEX['spec_dir_amp']]
    ok = np.isfinite(out.residuals[:, spec])
    assert ok.sum() > 100 and core.spectral_tolerance == pytest.approx(1.0 / 0.7 - 1.0)
    np.testing.assert_allclose(out.tolerance[:, spec][ok],
                               core.spectral_tolerance * np.abs(out.residuals[:, spec][ok]))
    # no tolerances: the terms are zero and the thresholds the calibrated ones
    bare = FdiCore(FP, th, rec.groups, tolerances=ModelTolerances()).run_recording(rec)
    assert not bare.tolerance.any()
    np.testing.assert_array_equal(bare.applied, base)


def test_friction_term_follows_the_observer_closed_form():
    """The level times the sign of the last motion (held while the motor sticks) through the
    kernel's discrete friction observer; the reversal window after a motion stops."""
    fr = ModelTolerances.load()['motor_friction']
    fp = _friction_parameters(fr, FP)
    assert fp[FP_GAIN] == pytest.approx(0.5) and fp[FP_LEVEL] == fr.level_nm == 0.09
    assert fp[FP_REL] == pytest.approx(1.0 / 0.7 - 1.0)
    tracked = _friction_parameters(Tolerance('f', 'friction', -0.3, 0.5), FP)
    assert tracked[FP_GAIN] == tracked[FP_REL] and tracked[FP_LEVEL] == 0.0
    fs = np.zeros(N_FS)
    r = np.full(N_RES, np.nan)
    v_rest = FP.processing.rest_speed_rad_s
    # moving +, sticking 0.2 s, breaking away -
    w = np.concatenate([np.full(50, 0.1), np.zeros(200), np.full(100, -0.1)])
    level = fr.level_nm
    e = f = sign = 0.0
    rest = 0
    for wk in w:
        low, reversal = _friction_term(fp, fs, r, wk)
        if abs(math.tanh(wk / v_rest)) > 0.9:
            if sign == 0.0:
                e, f = level / fp[FP_L], level
            sign, rest = math.copysign(1.0, wk), 0
        else:
            rest += 1
        e += fp[FP_T] * (level * sign - f)
        f = fp[FP_L] * e
        assert low == pytest.approx(f, abs=1e-15)
        assert reversal == (0 < rest <= round(STICK_S / 1e-3))
    assert f == pytest.approx(-level, rel=0.02) and fs[FS_LEVEL] == level


def test_friction_widens_tau_f_and_the_parity_equations_at_reversals_only():
    t = np.arange(3000) * 1e-3
    m = FP.model
    q = 0.05 * np.sin(2.0 * np.pi * 0.5 * t)
    tau_j = 2.0 * np.sin(2.0 * np.pi * 0.5 * t)
    rec = from_signals(t, dict(q=q, theta_m=m.gear_ratio * (q + tau_j / m.stiffness_nm_per_rad),
                               tau_j=tau_j, i_q=0.3 * np.sign(np.cos(np.pi * t))))
    out = _run(rec, _only('motor_friction'))
    par = [RESIDUAL_INDEX[n] for n in ('par_none', 'par_iso_q', 'par_iso_theta_m',
                                       'par_iso_tau_j')]
    r, tol = out.residuals[:, par], out.tolerance[:, par]
    # the link reverses at 0.5 s, 1.5 s, 2.5 s: in the window after, the relative gain times
    # each parity residual's own magnitude; elsewhere nothing
    rel = 1.0 / 0.7 - 1.0
    window = (tol > 0.0).any(axis=1)
    assert window.any() and not window[out.t < 0.45].any()
    ok = window[:, None] & np.isfinite(r)
    np.testing.assert_allclose(tol[ok], rel * np.abs(r[ok]), rtol=1e-12)
    starts = out.t[1:][window[1:] & ~window[:-1]]
    np.testing.assert_allclose(starts, [0.5, 1.5, 2.5], atol=0.02)
    assert np.all(np.diff(np.flatnonzero(window))[np.diff(np.flatnonzero(window)) > 1] > 500)
    assert window.sum() <= 3 * round(STICK_S / 1e-3)
    # tau_f^: half the level (friction +-50 %) while the motor moves, from its first motion on
    f = out.tolerance[:, RESIDUAL_INDEX['obs_tau_f']]
    assert f.max() == pytest.approx(0.5 * 0.09, rel=1e-6)
    others = [i for i in range(N_RES) if i not in par + [RESIDUAL_INDEX['obs_tau_f']]]
    assert not out.tolerance[:, others].any()


def test_every_group_set_builds_its_copies():
    for groups in (GROUP_NAMES, ('link_encoder', 'motor_encoder', 'joint_torque', 'i_q')):
        pert = perturbations(ModelTolerances.load(), FP, kn.CURRENT_IQ, groups)
        assert pert.pvs.shape[0] == pert.owner.shape[0] == pert.offsets.shape[0]
        assert set(pert.owner.tolist()) == set(range(len(pert.names) - 1))   # friction: none


def test_hysteresis_operator_closed_form_and_its_lost_motion():
    """Dahl's operator: H turns to the sign of the deflection's motion over rho of travel."""
    lm = ModelTolerances.load()['lost_motion']
    assert lm.kind == 'hysteresis' and lm.input == 'q' and lm.relaxation_rad == 2.5e-4
    fp = np.zeros(N_FP)
    fp[FP_RHO] = lm.relaxation_rad
    fs = np.zeros(N_FS)
    assert _hysteresis(fp, fs, math.nan) == 0.0          # before the kernel started
    assert _hysteresis(fp, fs, 0.0) == 0.0               # the first deflection: the origin
    h = 0.0
    for d in np.concatenate([np.linspace(0.0, 1e-3, 101)[1:], np.linspace(1e-3, 0.9e-3, 11)[1:]]):
        prev = fs[FS_D]
        got = _hysteresis(fp, fs, d)
        s = math.copysign(1.0, d - prev)
        h = s + (h - s) * math.exp(-abs(d - prev) / lm.relaxation_rad)
        assert got == pytest.approx(h, abs=1e-15)
    # after 1 mrad one way (4 rho) and 0.1 mrad back: 1 - e^-4, then towards -1 by 1 - e^-0.4
    up = 1.0 - math.exp(-4.0)
    assert h == pytest.approx(-1.0 + (up + 1.0) * math.exp(-0.4), rel=1e-9)
    # on the FDI: q^ - q is linear in q: its term is the band times |H|; a long one-way
    # deflection takes it near the band, a reversal back through zero
    t = np.arange(3000) * 1e-3
    tau_j = np.interp(t, [0.0, 0.4, 1.4, 2.4, 3.0], [0.0, 0.0, 40.0, -40.0, -40.0])
    m = FP_LIN.model
    rec = from_signals(t, dict(q=np.zeros_like(t), theta_m=m.gear_ratio * tau_j /
                               m.stiffness_nm_per_rad, tau_j=tau_j))
    out = _run(rec, _only('lost_motion'), FP_LIN)
    tol = out.tolerance[:, RESIDUAL_INDEX['obs_q']]
    assert np.all(tol <= 1.5e-4 + 1e-12) and tol[(t > 1.3) & (t < 1.4)].min() > 0.99 * 1.5e-4
    flip = (t > 1.4) & (t < 1.6)
    assert tol[flip].min() < 0.1e-4 and tol[(t > 2.3) & (t < 2.4)].min() > 0.99 * 1.5e-4
