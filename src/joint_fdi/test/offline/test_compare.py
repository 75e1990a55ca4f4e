"""Tests of joint_fdi.offline.compare against closed-form figures, simulated runs and the CLI."""
from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
import pytest
import yaml

from joint_fdi.core.recording import from_signals
from joint_fdi.offline.compare import ComparisonError, common_time_base, compare, main

DT = 1e-3


def _rec(f, n: int = 3000, t0: float = 0.0, source: str = ''):
    t = t0 + np.arange(n) * DT
    return from_signals(t, {'q': f(t), 'tau_j': 5.0 * np.cos(2 * np.pi * 0.9 * t)},
                        source=source)


def _q(t):
    return 0.2 * np.sin(2 * np.pi * 0.8 * t) + 0.05 * np.sin(2 * np.pi * 3.1 * t)


def test_self_comparison_is_exact():
    r = _rec(_q)
    c = compare(r, r)
    assert c.lag_s == pytest.approx(0.0, abs=1e-6)
    for s in c.signals.values():
        assert s.rms_error == pytest.approx(0.0, abs=1e-9)
        assert s.correlation == pytest.approx(1.0, abs=1e-9)
    assert set(c.signals) == {'q', 'tau_j'}


def test_offset_gives_rms_equal_offset():
    """proto = sim + c: RMS error = mean error = max |error| = c, correlation 1."""
    c0 = 0.01
    sim, proto = _rec(_q), _rec(lambda t: _q(t) + c0)
    s = compare(sim, proto, signals=['q'], max_lag_s=0.0)['q']
    assert_allclose([s.rms_error, s.mean_error, s.max_abs_error], c0, rtol=1e-9)
    assert_allclose(s.correlation, 1.0, atol=1e-12)
    assert_allclose(s.nrms, c0 / np.sqrt(np.mean(proto.signal('q') ** 2)), rtol=1e-9)


def test_gain_closed_form():
    """proto = g sim: RMS error = |g - 1| rms(sim), nRMS = |g - 1| / g, correlation 1."""
    g = 1.2
    sim, proto = _rec(_q), _rec(lambda t: g * _q(t))
    s = compare(sim, proto, signals=['q'], max_lag_s=0.0)['q']
    assert_allclose(s.rms_error, (g - 1) * np.sqrt(np.mean(sim.signal('q') ** 2)), rtol=1e-9)
    assert_allclose(s.nrms, (g - 1) / g, rtol=1e-9)
    assert_allclose(s.correlation, 1.0, atol=1e-12)


def test_lag_is_found_and_removed():
    """proto(t) = sim(t - L) with L = 12.4 ms: lag found to 0.05 ms, residual error tiny."""
    lag = 0.0124
    sim = _rec(_q)
    proto = from_signals(sim.t, {'q': _q(sim.t - lag),
                                 'tau_j': 5.0 * np.cos(2 * np.pi * 0.9 * (sim.t - lag))})
    c = compare(sim, proto, max_lag_s=0.05)
    assert_allclose(c.lag_s, lag, atol=5e-5)
    assert c['q'].nrms < 1e-3
    # without the lag search the error is the closed form of a shifted sine pair (first order)
    c0 = compare(sim, proto, max_lag_s=0.0)
    assert c0['q'].nrms > 10 * c['q'].nrms


def test_different_time_bases_use_overlap():
    sim = _rec(_q, n=3000)
    t = 0.5 + np.arange(1000) * 2e-3
    proto = from_signals(t, {'q': _q(t)})
    c = compare(sim, proto, max_lag_s=0.0)
    assert c.t_start_s == pytest.approx(0.5)
    assert c.sample_period_s == pytest.approx(2e-3)
    assert list(c.signals) == ['q']
    assert c['q'].nrms < 1e-4


def test_common_time_base_spans_the_overlap_at_the_coarser_period():
    """1 ms over 0 .. 2.999 s and 2 ms over 0.5 .. 2.498 s: 2 ms from 0.5 s, 1000 points."""
    t_sim = np.arange(3000) * DT
    t_proto = 0.5 + np.arange(1000) * 2e-3
    tg, dt = common_time_base(t_sim, t_proto)
    assert dt == pytest.approx(2e-3)
    assert_allclose(tg, 0.5 + np.arange(1000) * 2e-3, rtol=0, atol=1e-12)
    # the last point is clipped to the earlier end, never beyond it
    tg, _ = common_time_base(t_sim, np.arange(2000) * 1.2e-3 + 0.0001)
    assert tg[0] == pytest.approx(0.0001) and tg[-1] <= t_sim[-1]
    assert_allclose(np.diff(tg[:-1]), 1.2e-3, rtol=1e-9)
    with pytest.raises(ComparisonError, match=r'overlap only over 0\.009 s'):
        common_time_base(t_sim, 2.99 + np.arange(100) * 1e-3)


def test_sim_vs_sim_other_seed_small_nrms():
    """Two fault-free thesis runs differing only in noise seed: nRMS of q, theta_m < 1 %,
    tau_j < 10 %."""
    from joint_fdi.evaluation.simulated_runs import recording_from_sim
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate
    recs = [recording_from_sim(simulate(load_params(overrides={'sim.seed': s}), 3.0),
                               inputs=['q', 'theta_m', 'tau_j', 'i_q']) for s in (0, 1)]
    c = compare(*recs)
    assert c['q'].nrms < 0.01 and c['theta_m'].nrms < 0.01
    assert c['tau_j'].nrms < 0.10
    assert c['q'].correlation > 0.999
    assert abs(c.lag_s) <= 2e-3


def test_errors():
    r = _rec(_q)
    with pytest.raises(ComparisonError, match='overlap'):
        compare(r, _rec(_q, t0=10.0))
    with pytest.raises(ComparisonError, match='not in both'):
        compare(r, r, signals=['i_q'])
    with pytest.raises(ComparisonError, match='unknown signal'):
        compare(r, r, signals=['bogus'])
    other = from_signals(r.t, {'theta_m': r.signal('q')})
    with pytest.raises(ComparisonError, match='share no signal'):
        compare(r, other)
    with pytest.raises(ComparisonError, match='too short'):
        compare(r, _rec(_q, n=5))


def test_cli_on_two_recorded_bags_writes_yaml_and_plots(tmp_path, capsys):
    """``compare <bag> <bag>``: two seeds of one trajectory agree closely, per signal."""
    from joint_fdi.evaluation.simulated_runs import write_graph_bag
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate
    bags = [write_graph_bag(tmp_path / f'seed{s}', simulate(load_params(
        overrides={'sim.seed': s}), 1.5)) for s in (0, 1)]
    out = tmp_path / 'cmp'
    assert main([str(bags[0]), str(bags[1]), '--out', str(out), '--signals', 'q', 'theta_m',
                 'tau_j']) == 0
    doc = yaml.safe_load((out / 'comparison.yaml').read_text())
    for name in ('q', 'theta_m'):
        assert doc['signals'][name]['correlation'] > 0.999
    assert sorted(p.name for p in out.glob('*.png')) == ['compare_q.png', 'compare_tau_j.png',
                                                         'compare_theta_m.png']
    assert 'rms err' in capsys.readouterr().out


def test_cli_bad_input_exit_2(tmp_path, capsys):
    out = tmp_path / 'cmp'
    assert main([str(tmp_path / 'a.csv'), str(tmp_path / 'b.csv'), '--out', str(out)]) == 2
    assert 'does not exist' in capsys.readouterr().err
    assert not out.exists()


def _log(path, t, q, thm):
    """A CSV log of q and a link-side theta_m (rad) at the times ``t`` (s)."""
    np.savetxt(path, np.column_stack([t, q, thm]), delimiter=',', fmt='%.17g',
               header='time,q_1,m_1', comments='')
    return path


def _mapping(path, side='motor', column='m_{joint}'):
    path.write_text(yaml.safe_dump({'fdi_mapping': {
        'time_column': 'time', 'motor_angle_side': side, 'inputs': {
            'q': {'column': 'q_{joint}'}, 'theta_m': {'column': column}}}}))
    return path


def test_cli_compares_logs_of_other_rates_with_params_and_joint(tmp_path, capsys):
    """A 100 Hz log (10.067 ms clock) against a 1 kHz one, link-side motor angle, --joint."""
    from joint_fdi.core.params import dump_fdi_params, load_fdi_params, replace_model
    t_slow = np.arange(300) * 0.010067
    t_fast = np.arange(3000) * 0.001
    a = _log(tmp_path / 'a.csv', t_slow, _q(t_slow), _q(t_slow))
    b = _log(tmp_path / 'b.csv', t_fast, _q(t_fast), _q(t_fast))
    params = tmp_path / 'p.yaml'
    dump_fdi_params(replace_model(load_fdi_params(), gear_ratio=4.0), params)
    m = _mapping(tmp_path / 'm.yaml', side='link')
    out = tmp_path / 'cmp'
    assert main([str(a), str(b), '--mapping-sim', str(m), '--mapping-proto', str(m),
                 '--params', str(params), '--joint', '1', '--out', str(out), '--no-plots',
                 '--max-lag-s', '0']) == 0
    text = capsys.readouterr().out
    assert 'sim: timing: 99.33' in text and 'proto: timing: 1000 Hz' in text
    doc = yaml.safe_load((out / 'comparison.yaml').read_text())
    assert doc['timing']['sim']['period_s'] == pytest.approx(0.010067, rel=1e-6)
    assert doc['sample_period_s'] == pytest.approx(0.010067, rel=1e-6)
    for name in ('q', 'theta_m'):
        assert doc['signals'][name]['correlation'] > 0.9999
    # both link-side motor angles are multiplied by the same gear ratio
    assert doc['signals']['theta_m']['rms_proto'] == pytest.approx(
        4.0 * doc['signals']['q']['rms_proto'], rel=1e-3)


@pytest.mark.parametrize('case, match', [
    ('no-joint', 'give the joint'),
    ('joint-unused', 'neither mapping has a {joint} placeholder'),
    ('bad-column', "no column 'motor_1' (input theta_m; similar: 'm_1'"),
    ('params', 'p.yaml: missing parameter processing'),
    ('rate', 'outside the FDI\'s range'),
])
def test_cli_bad_input_names_it_and_exits_2(tmp_path, capsys, case, match):
    t = np.arange(100) * (2.0 if case == 'rate' else 0.01)
    a = _log(tmp_path / 'a.csv', t, np.sin(t), np.sin(t))
    m = _mapping(tmp_path / 'm.yaml', column='motor_{joint}' if case == 'bad-column'
                 else 'm_{joint}')
    argv = [str(a), str(a), '--mapping-sim', str(m), '--mapping-proto', str(m), '--out',
            str(tmp_path / 'cmp')]
    if case == 'joint-unused':
        plain = tmp_path / 'plain.yaml'
        plain.write_text(m.read_text().replace('{joint}', '1'))
        argv[3] = argv[5] = str(plain)
    if case != 'no-joint':
        argv += ['--joint', '1']
    if case == 'params':
        bad = tmp_path / 'p.yaml'
        bad.write_text('/**:\n  ros__parameters:\n    model: {gear_ratio: x}\n')
        argv += ['--params', str(bad)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith('compare: error: ') and match in err and 'Traceback' not in err
    assert not (tmp_path / 'cmp').exists()
