"""Every FDI method against closed-form cases (thesis ch. 5), on synthetic consistent signals.

The synthetic joint obeys the FDI's own model exactly: link motion q(t), a joint torque tau_J(t),
theta_m = N (q + D(tau_J)) with D the inverse spring, damping, a known friction tau_f(t) and the
motor torque that balances the motor side (5.37); line currents of that torque at theta_e.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from joint_fdi.core import residual_kernel as kn
from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params, replace_model
from joint_fdi.core.recording import from_signals
from joint_fdi.core.signals import N_RES
from joint_fdi.core.signals import RESIDUAL_INDEX as RI
from joint_fdi.core.thresholds import Thresholds

INF = Thresholds(values=np.full(N_RES, np.inf))
T = 1e-3


def _params(**model):
    fp = load_fdi_params()
    base = dict(gravity_mass_length_kgm=0.0)
    base.update(model)
    return replace_model(fp, **base)


def line_currents(iq: np.ndarray, theta_e: np.ndarray):
    """Line currents of a pure q current (i_d = 0) at theta_e (inverse of the d/q transform)."""
    ph = [iq * np.sin(theta_e - phi) for phi in (0.0, 2 * math.pi / 3, -2 * math.pi / 3)]
    i_ab, i_bc, i_ca = ph
    return i_ab - i_ca, i_bc - i_ab, i_ca - i_bc


def synthetic(fp, duration=3.0, tau_f=lambda w: 0.05 * np.tanh(w / 0.5), extra=None):
    """Consistent signals for the FDI model ``fp`` (no noise)."""
    m = fp.model
    t = np.arange(int(round(duration / T))) * T
    w0 = math.pi
    q = 0.08 * np.sin(w0 * t)
    dq = 0.08 * w0 * np.cos(w0 * t)
    ddq = -0.08 * w0 ** 2 * np.sin(w0 * t)
    tau_j = 20.0 * np.sin(w0 * t + 0.3) + 5.0
    dtau_j = 20.0 * w0 * np.cos(w0 * t + 0.3)
    ddtau_j = -20.0 * w0 ** 2 * np.sin(w0 * t + 0.3)
    k = m.stiffness_nm_per_rad
    assert m.stiffness_a2_nm_per_rad3 == 0.0     # linear spring: D = tau / K analytically
    theta_m = m.gear_ratio * (q + tau_j / k)
    w = m.gear_ratio * (dq + dtau_j / k)
    acc = m.gear_ratio * (ddq + ddtau_j / k)
    tau_d = m.damping_nms_per_rad * (w / m.gear_ratio - dq)
    tau_m = m.motor_inertia_kgm2 * acc + (tau_j + tau_d) / m.gear_ratio + tau_f(w)
    iq = tau_m / m.torque_constant_nm_per_a
    i1, i2, i3 = line_currents(iq, m.pole_pairs * theta_m)
    sig = dict(q=q, theta_m=theta_m, tau_j=tau_j, i1=i1, i2=i2, i3=i3)
    sig.update(extra or {})
    return t, sig, dict(tau_d=tau_d, tau_m=tau_m, tau_f=tau_f(w), w=w, dq=dq, iq=iq)


def run(fp, t, sig):
    rec = from_signals(t, sig)
    return FdiCore(fp, INF, rec.groups).run(rec.t, rec.u, rec.valid).residuals


def test_limit_checks_are_the_absolute_values():
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    t, sig, truth = synthetic(fp)
    r = run(fp, t, sig)
    ok = ~np.isnan(r[:, RI['lim_i1']])
    assert ok.sum() > 2500
    np.testing.assert_allclose(r[ok, RI['lim_i1']], np.abs(sig['i1'][ok]), rtol=0, atol=0)
    np.testing.assert_allclose(r[ok, RI['lim_tau_j']], np.abs(sig['tau_j'][ok]), atol=0)
    np.testing.assert_allclose(r[ok, RI['lim_i_sum']],
                               np.abs(sig['i1'] + sig['i2'] + sig['i3'])[ok], atol=0)
    # i_q of the line currents (5.19 + d/q) is the q current the currents were built from
    np.testing.assert_allclose(r[ok, RI['lim_i_q']], np.abs(truth['iq'][ok]), atol=1e-12)


def test_velocity_limit_of_a_ramp_is_its_slope():
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    t = np.arange(2000) * T
    sig = dict(q=0.2 * t, theta_m=-30.0 * t, tau_j=np.zeros_like(t))
    r = run(fp, t, sig)
    # the low-pass differentiator of a ramp settles to the exact slope
    np.testing.assert_allclose(r[-500:, RI['lim_dq']], 0.2, rtol=1e-9)
    np.testing.assert_allclose(r[-500:, RI['lim_dtheta_m']], 30.0, rtol=1e-9)


def test_parameter_estimates_of_a_consistent_joint_are_exact():
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    t, sig, _ = synthetic(fp)
    r = run(fp, t, sig)
    ok = ~np.isnan(r[:, RI['est_k']])
    k, n = fp.model.stiffness_nm_per_rad, fp.model.gear_ratio
    # direct quotients 5.13 / 5.14 are exact without noise
    np.testing.assert_allclose(r[ok, RI['est_k']], 0.0, atol=1e-6 * k)
    np.testing.assert_allclose(r[ok, RI['est_n']], 0.0, atol=1e-9 * n)
    # RLS (2.23) converges to the true values
    np.testing.assert_allclose(r[-200:, RI['est_k_rls']], 0.0, atol=1e-4 * k)
    np.testing.assert_allclose(r[-200:, RI['est_n_rls']], 0.0, atol=1e-6 * n)


def _with_processing(fp, **kw):
    import dataclasses
    return dataclasses.replace(fp, processing=dataclasses.replace(fp.processing, **kw))


def _softened(fp):
    """The synthetic joint getting 20 % softer at 2 s: tau_J stays, theta_m deflects more."""
    t, sig, _ = synthetic(fp, duration=4.0)
    k = fp.model.stiffness_nm_per_rad
    soft = t >= 2.0
    sig['theta_m'] = np.where(soft, fp.model.gear_ratio * (sig['q'] + sig['tau_j'] / (0.8 * k)),
                              sig['theta_m'])
    return t, sig


def test_rls_tracks_a_stiffness_change_the_quotient_sees_too():
    fp = _with_processing(_params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0),
                          rls_confidence_sigmas=0.0)
    t, sig = _softened(fp)
    r = run(fp, t, sig)
    # 2 s after the change the data before it still weighs lambda^2000 = 1.8 % (forgetting 0.998)
    lam_weight = fp.processing.rls_forgetting ** 2000
    k = fp.model.stiffness_nm_per_rad
    np.testing.assert_allclose(r[-100:, RI['est_k_rls']], -0.2 * k, rtol=1.5 * lam_weight)


def test_rls_deviation_is_read_beyond_the_estimates_confidence_interval():
    """With 3 standard errors (the default), the stiffness change reads as the raw deviation
    less the interval: the same sign, a little smaller, and exactly the raw one with 0."""
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    assert fp.processing.rls_confidence_sigmas == 3.0
    t, sig = _softened(fp)
    ci = run(fp, t, sig)[-100:, RI['est_k_rls']]
    raw = run(_with_processing(fp, rls_confidence_sigmas=0.0), t, sig)[-100:, RI['est_k_rls']]
    assert np.all(raw < ci) and np.all(ci < 0.9 * raw)


def test_rls_start_within_its_confidence_interval_is_no_deviation():
    """A joint 0.3 rad from zero with a motor encoder 0.05 rad off (an offset the estimator's
    bias term has to learn): its first samples cannot tell the gear ratio from the offset.
    The raw estimate of N jumps by 0.06 before it settles; that jump lies within its
    confidence interval, and the residual stays 0 while the estimate converges."""
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    t, sig, _ = synthetic(fp)
    sig['q'] = 0.3 + sig['q']
    m = fp.model
    sig['theta_m'] = m.gear_ratio * (sig['q'] + sig['tau_j'] / m.stiffness_nm_per_rad) + 0.05
    raw = run(_with_processing(fp, rls_confidence_sigmas=0.0), t, sig)[:, RI['est_n_rls']]
    ci = run(fp, t, sig)[:, RI['est_n_rls']]
    assert np.nanmax(np.abs(raw)) > 0.05
    assert abs(raw[-1]) < 1e-3
    np.testing.assert_array_equal(ci[~np.isnan(raw)], 0.0)


def _at_rest_after_motion(fp):
    """1.5 s of the synthetic joint, then 2.5 s at rest with a noisy torque reading."""
    t, sig, _ = synthetic(fp, duration=4.0)
    rest = t >= 1.5
    k0 = int(np.argmax(rest))
    rng = np.random.default_rng(3)
    for name in sig:
        sig[name] = np.where(rest, sig[name][k0], sig[name])
    sig['tau_j'] = sig['tau_j'] + np.where(rest, 0.5 * rng.standard_normal(t.size), 0.0)
    return t, sig, rest


def test_rls_estimators_learn_only_while_the_joint_moves():
    """At rest (constant regressor) the gated estimates stay where the motion left them; with
    the gate off, the noise of the held joint walks them along the direction rest does not
    excite (forgetting 0.998: a memory of 0.5 s)."""
    fp = _with_processing(_params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0),
                          rls_confidence_sigmas=0.0)     # the raw estimates
    t, sig, rest = _at_rest_after_motion(fp)
    assert fp.processing.rls_min_speed_rad_s > 0.0
    r = run(fp, t, sig)
    k0 = int(np.argmax(rest)) + 100           # the velocity filters have seen the stop
    for name in ('est_k_rls', 'est_n_rls'):
        np.testing.assert_array_equal(r[k0:, RI[name]], r[k0, RI[name]])
    ungated = _with_processing(fp, rls_min_speed_rad_s=0.0)
    r0 = run(ungated, t, sig)
    wander = np.ptp(r0[k0:, RI['est_n_rls']])
    assert wander > 1e-3
    assert abs(r[-1, RI['est_n_rls']]) < 0.1 * wander


def test_nonlinear_spring_inverse_and_quotient():
    fp = load_fdi_params()
    m = fp.model
    for tau in (-150.0, -30.0, -1e-3, 0.0, 2.0, 40.0, 170.0):
        d = kn.deflection(tau, m.stiffness_nm_per_rad, m.stiffness_a2_nm_per_rad3,
                          m.stiffness_a3_nm_per_rad5, m.stiffness_valid_deflection_rad)
        back = kn.spring(d, m.stiffness_nm_per_rad, m.stiffness_a2_nm_per_rad3,
                         m.stiffness_a3_nm_per_rad5, m.stiffness_valid_deflection_rad)
        assert back == pytest.approx(tau, abs=1e-9)


def test_damping_and_motor_torque_observers():
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    t, sig, truth = synthetic(fp)
    r = run(fp, t, sig)
    sl = slice(1000, None)
    # the observers see the model filter's (25 Hz) output; compare after the same filter
    scale = np.max(np.abs(truth['tau_d']))
    lagged = _filtered(fp, truth['tau_d'])
    np.testing.assert_allclose(r[sl, RI['obs_tau_d']], lagged[sl], atol=1e-3 * scale)
    lagged = _filtered(fp, truth['tau_m'])
    np.testing.assert_allclose(r[sl, RI['obs_tau_m']], lagged[sl],
                               atol=1e-3 * np.max(np.abs(truth['tau_m'])))


def _filtered(fp, x):
    """x through the kernel's model filter (mean over each period, as the kernel reports)."""
    pv = kn.parameter_vector(fp, kn.CURRENT_LINE)
    st = kn.new_state()
    kn.svf_reset(st, 0, x[0])
    return np.array([kn.svf(st, 0, pv, kn.P_MF_A00, v)[0] for v in x])


def test_output_observer_is_zero_for_consistent_sensors():
    fp = load_fdi_params()
    m = fp.model
    t = np.arange(2000) * T
    q = 0.1 * np.sin(3 * t)
    tau_j = 60.0 * np.sin(2 * t)
    defl = np.array([kn.deflection(x, m.stiffness_nm_per_rad, m.stiffness_a2_nm_per_rad3,
                                   m.stiffness_a3_nm_per_rad5, m.stiffness_valid_deflection_rad)
                     for x in tau_j])
    sig = dict(q=q, theta_m=m.gear_ratio * (q + defl), tau_j=tau_j)
    r = run(fp, t, sig)
    ok = ~np.isnan(r[:, RI['obs_q']])
    np.testing.assert_allclose(r[ok, RI['obs_q']], 0.0, atol=1e-12)
    # an offset of the link encoder appears 1:1 (thesis 5.24)
    sig['q'] = q + 0.01
    r = run(fp, t, sig)
    np.testing.assert_allclose(r[ok, RI['obs_q']], -0.01, atol=1e-12)


def test_friction_observer_converges_and_parity_balances():
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    t, sig, truth = synthetic(fp, duration=4.0, tau_f=lambda w: 0.02 + 2e-3 * w)
    r = run(fp, t, sig)
    sl = slice(1500, None)
    tf = _filtered(fp, truth['tau_f'])
    # d tau_f^/dt = L_f (tau_f - tau_f^): a first-order lag of the (filtered) friction
    lag = np.empty_like(tf)
    lag[0] = tf[0]
    a = fp.processing.friction_gain_per_s * T
    for j in range(1, tf.size):
        lag[j] = lag[j - 1] + a * (tf[j] - lag[j - 1])
    err = r[sl, RI['obs_tau_f']] - lag[sl]
    assert np.max(np.abs(err)) < 0.01 * np.max(np.abs(truth['tau_f']))
    # the parity equations (5.38 and all isolations) balance to a small fraction of tau_m
    scale = np.max(np.abs(truth['tau_m']))
    for name in ('par_none', 'par_iso_i1', 'par_iso_i2', 'par_iso_i3', 'par_iso_q',
                 'par_iso_theta_m', 'par_iso_tau_j'):
        assert np.max(np.abs(r[sl, RI[name]])) < 0.03 * scale, name


@pytest.mark.parametrize('sensor, residual', [
    ('q', 'par_iso_q'), ('theta_m', 'par_iso_theta_m'), ('tau_j', 'par_iso_tau_j'),
    ('i1', 'par_iso_i1'), ('i2', 'par_iso_i2'), ('i3', 'par_iso_i3')])
def test_isolating_parity_equation_ignores_its_sensor(sensor, residual):
    """A residual replacing a sensor by its analytical redundancy (5.40-5.54) is blind to it."""
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    t, sig, _ = synthetic(fp)
    base = run(fp, t, sig)
    bad = dict(sig)
    bad[sensor] = sig[sensor] * 1.3 + 0.05 * np.sign(sig[sensor])
    r = run(fp, t, bad)
    np.testing.assert_array_equal(r[:, RI[residual]], base[:, RI[residual]])
    assert np.nanmax(np.abs(r[:, RI['par_none']] - base[:, RI['par_none']])) > 1e-3


def test_line_current_observer_settles_on_the_dc_current():
    """Constant duties, motor at rest: i_ph = v_ph / R (5.27-5.35 in steady state)."""
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    m = fp.model
    t = np.arange(1500) * T
    duty = np.array([0.55, 0.5, 0.48])
    v = duty * m.bus_voltage_v
    v_ph = np.array([v[0] - v[1], v[1] - v[2], v[2] - v[0]])
    i_ph = v_ph / m.resistance_ohm
    line = [i_ph[0] - i_ph[2], i_ph[1] - i_ph[0], i_ph[2] - i_ph[1]]
    z = np.zeros_like(t)
    sig = dict(q=z, theta_m=z, tau_j=z, i1=z + line[0], i2=z + line[1], i3=z + line[2],
               duty_a=z + duty[0], duty_b=z + duty[1], duty_c=z + duty[2])
    r = run(fp, t, sig)
    for name in ('obs_i1', 'obs_i2', 'obs_i3'):
        np.testing.assert_allclose(r[-100:, RI[name]], 0.0, atol=1e-9)
    # a sensor offset shows 1:1 in its own residual only
    sig['i2'] = sig['i2'] + 0.3
    r = run(fp, t, sig)
    np.testing.assert_allclose(r[-100:, RI['obs_i2']], -0.3, atol=1e-9)
    np.testing.assert_allclose(r[-100:, RI['obs_i1']], 0.0, atol=1e-9)


def _bus_case(fp, true_bus, reading, resistance_ohm=None):
    """At rest, constant duties: line currents that follow the averaged inverter exactly on the
    bus ``true_bus`` (one value per sample, the period's), with the bus reading ``reading``
    (``resistance_ohm``: the winding's, if not the FDI model's)."""
    m = fp.model
    pv = kn.parameter_vector(fp, kn.CURRENT_LINE)
    oa, ob = pv[kn.P_OBS_A], pv[kn.P_OBS_B]
    res = m.resistance_ohm if resistance_ohm is None else resistance_ohm
    if resistance_ohm is not None:
        oa = math.exp(-res * T / (m.inductance_h - m.mutual_inductance_h))
        ob = (1.0 - oa) / res
    duty = np.array([0.55, 0.5, 0.48])
    dv = np.array([duty[0] - duty[1], duty[1] - duty[2], duty[2] - duty[0]])
    n = true_bus.size
    ph = np.empty((n, 3))
    ph[0] = dv * true_bus[0] / res
    for k in range(1, n):
        ph[k] = oa * ph[k - 1] + ob * dv * true_bus[k - 1]
    z = np.zeros(n)
    sig = dict(q=z, theta_m=z, tau_j=z, i1=ph[:, 0] - ph[:, 2], i2=ph[:, 1] - ph[:, 0],
               i3=ph[:, 2] - ph[:, 1], duty_a=z + duty[0], duty_b=z + duty[1],
               duty_c=z + duty[2], u_dc=reading)
    return run(fp, np.arange(n) * T, sig), pv


def _deviation_rms(pv, reading):
    """The bus fit's RMS deviation of the reading from its reference, by its definition."""
    ref, d2, out = reading[0], 0.0, np.empty(reading.size)
    for k in range(reading.size):
        # the value the observer used for the period that ended at sample k
        used = reading[k - 1] if k else reading[0]
        dev = used - ref
        d2 += pv[kn.P_BUS_A] * (dev * dev - d2)
        out[k] = math.sqrt(d2)
        ref += pv[kn.P_BUS_REF_A] * (reading[k] - ref)
    return out


@pytest.mark.parametrize('share, w, lo, kept', [
    (1.0, 0.05, 0.0, True),       # the bus changed as read
    (0.0, 0.05, 0.0, True),       # the reading is wrong
    (1.12, 0.15, 0.0, True),      # beyond 1 within the spread
    (-0.9, 0.11, 0.0, False),     # the currents moved against the change: a model error
    (1.8, 0.2, 0.0, True),        # further than the change: all of it (clipped later)
    (-0.3, 0.05, -0.33, True),    # a reading error the reference has taken a quarter of
    (-0.3, 0.05, -0.1, False),
])
def test_a_bus_share_counts_only_as_a_mix_of_the_two_hypotheses(share, w, lo, kept):
    """A bus that changed as read gives the share 1, a reading error lo <= 0 (the part of it
    the slow reference has taken up since the reading last stood at it): a fit whose share
    lies below lo by more than its spread decides nothing (spread inf)."""
    got_share, got_w = kn._mixing(share, w, lo)
    assert got_share == share
    assert (got_w == w) if kept else math.isinf(got_w)


def test_bus_fit_tells_a_real_bus_drop_from_a_reading_error():
    """The bus drops 6 V and the reading follows: the currents confirm all of it (est_u_bus is
    the deviation, est_u_dc 0).  The bus stays and the reading is 6 V off: the currents show
    none of it (est_u_dc the deviation, est_u_bus 0).  Before either: both 0."""
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    u0 = fp.model.bus_voltage_v
    n, k0 = 1500, 800
    step = np.where(np.arange(n) >= k0, -6.0, 0.0)
    r, pv = _bus_case(fp, u0 + step, u0 + step)
    rms = _deviation_rms(pv, u0 + step)
    after = slice(k0 + 200, n)
    np.testing.assert_allclose(r[after, RI['est_u_bus']], rms[after], rtol=1e-6)
    assert rms[-1] == pytest.approx(6.0, rel=0.1)
    np.testing.assert_allclose(r[after, RI['est_u_dc']], 0.0, atol=1e-9)
    warm = int(round(fp.processing.warmup_s / T))
    np.testing.assert_allclose(r[warm:k0, [RI['est_u_dc'], RI['est_u_bus']]], 0.0, atol=1e-12)
    # the reading 6 V off the bus: the reference drifts toward it (10 s), so the currents show
    # slightly less than none of it -- a share clipped at all of the deviation
    r, pv = _bus_case(fp, np.full(n, u0), u0 + step)
    rms = _deviation_rms(pv, u0 + step)
    np.testing.assert_allclose(r[after, RI['est_u_dc']], rms[after], rtol=0.02)
    np.testing.assert_allclose(r[after, RI['est_u_bus']], 0.0, atol=1e-12)


@pytest.mark.parametrize('step_v', [-6.0, 6.0])
def test_bus_fit_tells_a_reading_error_from_a_warm_winding(step_v):
    """At rest the currents are duty x U / R: a winding 25 % warmer than the FDI's model makes
    the observer's currents 25 % too large all the time, which is the very shape of a bus
    response -- a reading error of -12 V would be one.  A constant resistance cannot change
    with the reading, so the fit takes the currents' error before the deviation as the
    model's: a reading that steps off a steady bus is the reading (est_u_dc the deviation,
    est_u_bus 0) in either direction, and a real step of the bus is the bus."""
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    u0 = fp.model.bus_voltage_v
    n, k0 = 1500, 800
    step = np.where(np.arange(n) >= k0, step_v, 0.0)
    warm = 1.25 * fp.model.resistance_ohm
    after = slice(k0 + 200, n)
    r, pv = _bus_case(fp, np.full(n, u0), u0 + step, resistance_ohm=warm)
    rms = _deviation_rms(pv, u0 + step)
    np.testing.assert_allclose(r[after, RI['est_u_dc']], rms[after], rtol=0.02)
    np.testing.assert_allclose(r[after, RI['est_u_bus']], 0.0, atol=1e-12)
    # (the winding's time constant is not the model's either: a share of 1 % is left)
    r, pv = _bus_case(fp, u0 + step, u0 + step, resistance_ohm=warm)
    np.testing.assert_allclose(r[after, RI['est_u_bus']], rms[after], rtol=0.02)
    assert np.all(r[after, RI['est_u_dc']] < 0.01 * rms[after])


def test_bus_fit_resolves_a_noisy_bus_on_a_warm_winding():
    """The winding 25 % warmer than the FDI's model: the currents are 20 % off the observer's
    all the time, far more than their response to 2 V of bus noise, so the fit of the levels
    leaves no share to tell.  The fit of the increments does (the model error is smooth, the
    noise is not): a noisy bus that the reading follows is the bus (est_u_bus most of the
    deviation, est_u_dc 0), a noisy reading of a steady bus is the reading."""
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    u0 = fp.model.bus_voltage_v
    n, k0 = 1500, 800
    noise = np.where(np.arange(n) >= k0, np.random.default_rng(3).normal(0.0, 2.0, n), 0.0)
    warm = 1.25 * fp.model.resistance_ohm
    after = slice(k0 + 200, n)
    r, pv = _bus_case(fp, u0 + noise, u0 + noise, resistance_ohm=warm)
    rms = _deviation_rms(pv, u0 + noise)
    assert np.all(r[after, RI['est_u_bus']] > 0.6 * rms[after])
    np.testing.assert_allclose(r[after, RI['est_u_dc']], 0.0, atol=1e-12)
    r, pv = _bus_case(fp, np.full(n, u0), u0 + noise, resistance_ohm=warm)
    assert np.all(r[after, RI['est_u_dc']] > 0.6 * rms[after])
    np.testing.assert_allclose(r[after, RI['est_u_bus']], 0.0, atol=1e-12)


def test_missing_samples_switch_off_dependent_residuals_only():
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    t, sig, _ = synthetic(fp)
    q = sig['q'].copy()
    q[1500:1510] = np.nan
    sig['q'] = q
    r = run(fp, t, sig)
    rec_n = int(round(fp.processing.recovery_s / T))
    off = slice(1500, 1510 + rec_n)
    assert np.all(np.isnan(r[off, RI['obs_q']]))
    assert np.all(np.isnan(r[off, RI['lim_dq']]))
    assert not np.any(np.isnan(r[off, RI['lim_i1']]))        # does not use q
    assert not np.any(np.isnan(r[off, RI['par_iso_q']]))     # q isolated
    assert not np.isnan(r[1510 + rec_n + 1, RI['obs_q']])
    warm = int(round(fp.processing.warmup_s / T))
    assert np.all(np.isnan(r[:warm])) and not np.any(np.isnan(r[warm + 1:1400, RI['obs_q']]))


def test_step_and_run_are_bit_identical():
    fp = _params(stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
    t, sig, _ = synthetic(fp, duration=1.0)
    sig['q'][600:605] = np.nan
    rec = from_signals(t, sig)
    thr = Thresholds(values=np.full(N_RES, 1e-3))
    a = FdiCore(fp, thr, rec.groups)
    out = a.run(rec.t, rec.u, rec.valid)
    b = FdiCore(fp, thr, rec.groups)
    rows = [b.step(rec.t[j], rec.u[j], rec.valid[j]) for j in range(rec.n)]
    np.testing.assert_array_equal(np.array([x[0] for x in rows]), out.residuals)
    np.testing.assert_array_equal(np.array([x[1] for x in rows]), out.flags)
    assert [x[2] for x in rows] == out.verdict
