"""Tests of offline.model_identification: closed-form references, a simulated run and the CLI."""
from __future__ import annotations

import sys
import types

import numpy as np
from numpy.testing import assert_allclose
import pytest

from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.recording import from_signals
from joint_fdi.offline.model_identification import ModelIdentificationError, identify, main

N_TRUE, K_TRUE = 160.0, 30200.0


@pytest.fixture(scope='module')
def sim_run():
    """Fault-free prototype-trajectory run, 8 s, seed 0, and its prototype-input recording."""
    from joint_fdi.evaluation.simulated_runs import recording_from_sim
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate
    p = load_params(overrides={'trajectory.kind': 'prototype', 'sim.seed': 0})
    res = simulate(p, 8.0)
    return res, recording_from_sim(res, inputs=['q', 'theta_m', 'tau_j', 'i_q'])


@pytest.fixture(scope='module')
def sim_ident(sim_run):
    return identify(sim_run[1])


def _synthetic(n: int = 4000, dt: float = 1e-3, excite: bool = True):
    """Closed form: q a sum of sines, tau_J = K D exactly, theta_m = N q + N tau/K."""
    t = np.arange(n) * dt
    amp = 1.0 if excite else 0.0
    q = amp * (0.3 * np.sin(2 * np.pi * 0.7 * t) + 0.1 * np.sin(2 * np.pi * 2.3 * t + 0.4))
    tau = 8.0 * np.sin(2 * np.pi * 1.1 * t) + 3.0 * np.cos(2 * np.pi * 3.7 * t) + 1.0
    thm = N_TRUE * q + N_TRUE * tau / K_TRUE
    # motor: B_m ddth = k_m i_q - tau/N  =>  i_q = (B_m ddth + tau/N) / k_m (closed form)
    ddq = -amp * ((2 * np.pi * 0.7) ** 2 * 0.3 * np.sin(2 * np.pi * 0.7 * t)
                  + (2 * np.pi * 2.3) ** 2 * 0.1 * np.sin(2 * np.pi * 2.3 * t + 0.4))
    i_q = (2e-4 * N_TRUE * ddq + tau / N_TRUE) / 0.2 + 0.01 * np.sin(2 * np.pi * 5.3 * t)
    return t, {'q': q, 'theta_m': thm, 'tau_j': tau, 'i_q': i_q}


def test_synthetic_closed_form_recovers_n_and_k():
    """theta_m = N q + N tau_J / K exactly: N and K to 1e-6 relative."""
    t, sig = _synthetic()
    idn = identify(from_signals(t, sig))
    assert_allclose(idn['N'].value, N_TRUE, rtol=1e-6)
    assert_allclose(idn['K'].value, K_TRUE, rtol=1e-6)
    assert idn['K'].identifiable and idn['N'].identifiable
    assert idn.regressions['spring'].r2 > 1.0 - 1e-12


def test_simulated_run_recovers_parameters(sim_run, sim_ident):
    """Prototype run, seed 0, 8 s, drive i_q.  Tolerances: N 0.5 %, K 10 % of the run's secant
    stiffness (least-squares slope of the true tau_J on the true deflection, with intercept),
    k_m 5 %, M 10 %, B_m 25 % or 3 standard errors, m g l_c 10 %, d: the true value within 3
    standard errors or flagged not identifiable."""
    res, _ = sim_run
    idn = sim_ident
    tr = res.true
    defl = tr['theta_m'] / N_TRUE - tr['q']
    k_secant = np.linalg.lstsq(np.column_stack([defl, np.ones_like(defl)]), tr['tau_j'],
                               rcond=None)[0][0]
    assert k_secant > K_TRUE   # the stiffening spring: secant above a1
    assert_allclose(idn['N'].value, 160.0, rtol=0.005)
    assert_allclose(idn['K'].value, k_secant, rtol=0.10)
    assert_allclose(idn['k_m'].value, 1.5 * 0.1437, rtol=0.05)
    assert_allclose(idn['M'].value, 2.07, rtol=0.10)
    bm = idn['B_m']
    assert abs(bm.value - 1.94e-4) <= max(0.25 * 1.94e-4, 3.0 * bm.std_error)
    assert_allclose(idn['m g l_c'].value, 3.53 * 9.81, rtol=0.10)
    d = idn['d']
    assert abs(d.value - 20.0) <= 3.0 * d.std_error or not d.identifiable
    for name in ('N', 'K', 'k_m', 'M', 'B_m', 'm g l_c'):
        assert idn[name].identifiable, name
        assert idn[name].std_error > 0.0


def test_unidentifiable_parameter_is_reported_with_warning(sim_ident):
    """d (tiny deflection rate) is reported with its large uncertainty and a warning."""
    d = sim_ident['d']
    if d.identifiable:
        pytest.skip('d identifiable in this run')
    assert d.rel_std_error > 0.25
    assert any(w.startswith('d = ') for w in sim_ident.warnings)
    rep = sim_ident.report()
    assert 'NOT IDENTIFIABLE' in rep and 'WARNING' in rep


def test_line_currents_give_same_torque_constant(sim_run):
    """i_q from i1..i3 at theta_e = p theta_m: k_m within 5 % as with the drive's i_q."""
    from joint_fdi.evaluation.simulated_runs import recording_from_sim
    rec = recording_from_sim(sim_run[0], inputs=['q', 'theta_m', 'tau_j', 'i1', 'i2', 'i3'])
    idn = identify(rec, current='line')
    assert 'line' in idn.current_source
    assert_allclose(idn['k_m'].value, 0.21555, rtol=0.05)


def test_report_and_to_params(sim_ident):
    base = load_fdi_params()
    out = sim_ident.to_params(base)
    assert_allclose(out.model.gear_ratio, sim_ident['N'].value)
    assert_allclose(out.model.stiffness_nm_per_rad, sim_ident['K'].value)
    assert out.model.stiffness_a2_nm_per_rad3 == 0.0
    assert_allclose(out.model.gravity_mass_length_kgm * out.model.gravity_m_s2,
                    sim_ident['m g l_c'].value)
    if not sim_ident['d'].identifiable:
        assert out.model.damping_nms_per_rad == base.model.damping_nms_per_rad
    assert out.processing == base.processing
    # the link bearing's friction: the regression's where identified and positive, else 0
    for name, field in (('F_c,l', 'link_coulomb_friction_nm'),
                        ('F_v,l', 'link_viscous_friction_nms_per_rad')):
        e = sim_ident[name]
        want = e.value if e.identifiable and e.value > 0.0 else 0.0
        assert getattr(out.model, field) == want, (name, e)
    assert 0.9 < out.model.link_coulomb_friction_nm < 1.5     # the plant's LuGre: 1.0 / 1.3 N m
    lf = sim_ident.to_params(base, set_friction_gain=True).processing.friction_gain_per_s
    assert_allclose(lf, 2 * np.pi * base.processing.model_filter_hz / 3.0)
    rep = sim_ident.report()
    for name in ('N', 'K', 'B_m', 'M', 'd', 'k_m', 'm g l_c', 'L_f', 'R^2'):
        assert name in rep


def test_missing_signal_raises():
    t, sig = _synthetic()
    del sig['tau_j']
    with pytest.raises(ModelIdentificationError, match='tau_j'):
        identify(from_signals(t, sig))


def test_missing_current_raises():
    t, sig = _synthetic()
    del sig['i_q']
    with pytest.raises(ModelIdentificationError, match='torque current'):
        identify(from_signals(t, sig))


def test_too_short_raises():
    t, sig = _synthetic(n=300)
    with pytest.raises(ModelIdentificationError, match='too short'):
        identify(from_signals(t, sig))


def test_no_excitation_raises():
    t, sig = _synthetic(excite=False)
    with pytest.raises(ModelIdentificationError, match='no excitation'):
        identify(from_signals(t, sig))


def test_bad_current_choice_raises():
    t, sig = _synthetic()
    with pytest.raises(ModelIdentificationError, match='current'):
        identify(from_signals(t, sig), current='bogus')


def _fake_sources(monkeypatch, rec):
    mod = types.ModuleType('joint_fdi.io.sources')
    period = float(np.median(np.diff(rec.t)))

    def read_source(path, mapping=None, params=None, inputs=None, keep_raw=False, joint=None,
                    period_s=None):
        return types.SimpleNamespace(recording=rec, error=None,
                                     timing=types.SimpleNamespace(period_s=period))
    mod.read_source = read_source
    monkeypatch.setitem(sys.modules, 'joint_fdi.io.sources', mod)


def test_cli_on_a_recorded_bag_writes_a_loadable_parameter_file(tmp_path, capsys, sim_run):
    """``identify <graph bag>``: a file load_fdi_params reads back, with the run's N and k_m."""
    from joint_fdi.evaluation.simulated_runs import write_graph_bag
    bag = write_graph_bag(tmp_path / 'run', sim_run[0])
    out = tmp_path / 'fdi_params_identified.yaml'
    assert main([str(bag), '--out', str(out), '--current', 'iq']) == 0
    p = load_fdi_params(out)
    assert_allclose(p.model.gear_ratio, 160.0, rtol=0.005)
    assert_allclose(p.model.torque_constant_nm_per_a, 0.21555, rtol=0.05)
    printed = capsys.readouterr().out.splitlines()
    assert printed[1].split()[:3] == ['parameter', 'value', 'std.err']
    assert [row.split()[0] for row in printed[2:4]] == ['N', 'K']
    assert printed[-1] == f'wrote {out}'


def test_cli_missing_file_exit_2(tmp_path, capsys):
    out = tmp_path / 'x.yaml'
    assert main([str(tmp_path / 'nope.mcap'), '--out', str(out)]) == 2
    assert 'does not exist' in capsys.readouterr().err
    assert not out.exists()


def test_cli_bad_recording_exit_2(tmp_path, monkeypatch, capsys):
    t, sig = _synthetic()
    del sig['q']
    _fake_sources(monkeypatch, from_signals(t, sig))
    src = tmp_path / 'run.csv'
    src.write_text('placeholder\n')
    out = tmp_path / 'x.yaml'
    assert main([str(src), '--out', str(out)]) == 2
    assert 'lacks q' in capsys.readouterr().err
    assert not out.exists()
