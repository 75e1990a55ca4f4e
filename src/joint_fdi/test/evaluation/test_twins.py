"""Counterfactual twins (campaign_twins): the distance, the separation and the twins themselves.

The distance and the separation against hand-made residuals; the twin hooks against the
fault-free loop (no input: the same run bit for bit); each twin construction against the
physics it claims (the supply twin's reading equals the faulty reading, the load twin moves
the link-side balance as the torque reading error did); the command line against bad input.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from joint_faults.schedule import Schedule
from joint_fdi.core.signals import RESIDUAL_INDEX as RI
from joint_fdi.evaluation import twins as T
from joint_fdi.evaluation.campaign.scenarios import Scenario
from joint_sim.faults import Injector
from joint_sim.params import load_params
from joint_sim.simulate import simulate

ONSET_S = 0.6
DURATION_S = 1.4


def test_distance_is_each_run_in_its_own_thresholds():
    t = np.arange(6) * 0.1
    names = ('a', 'b', 'c')
    r_a = np.array([[9.0, 0.0, 0.0]] * 6)
    r_b = np.array([[9.0, 0.0, 0.0]] * 6)
    thr_a = np.ones((6, 3))
    thr_b = np.ones((6, 3))
    r_a[4, 1] = 1.5              # b differs at 0.4 s by 1.5 thresholds
    thr_b[5, 0] = 3.0            # a: 9/1 against 9/3 at 0.5 s
    d, idx = T.distance(t, 0.2, names, ('a', 'b'), r_a, thr_a, r_b, thr_b)
    assert d.shape == (4,)       # 0.2 .. 0.5 s
    np.testing.assert_allclose(d, [0.0, 0.0, 1.5, 6.0])
    assert [names[i] if i >= 0 else None for i in idx] == [None, None, 'b', 'a']


def test_distance_ignores_disabled_and_weighs_one_sided_checks():
    t = np.arange(4) * 0.1
    r_a = np.array([[0.0, 5.0]] * 4)
    r_b = np.array([[0.0, 0.0]] * 4)
    thr = np.ones((4, 2))
    d, _ = T.distance(t, 0.0, ('a', 'b'), ('a',), r_a, thr, r_b, thr)
    assert not d.any()                          # 'b' is not enabled
    r_a[:, 0] = 0.5
    r_b[:, 0] = 0.5
    r_b[2, 0] = np.nan                          # 'a' ran in one run only at 0.2 s: as far as
    r_a[3, 0], r_b[3, 0] = np.nan, -3.0         # the run that has it is from 0
    d, idx = T.distance(t, 0.0, ('a', 'b'), ('a',), r_a, thr, r_b, thr)
    np.testing.assert_allclose(d, [0.0, 0.0, 0.5, 3.0])
    assert list(idx[2:]) == [0, 0]


def test_separation_needs_more_than_half_the_window_together():
    t = np.arange(20) * 0.1                     # onset 1.0: window 1.0 s
    d = np.zeros(10)
    idx = np.full(10, -1)
    assert T.separation(t, 1.0, d, idx, ('a',))['indistinguishable']
    d[6], idx[6] = 2.0, 0                       # apart at 1.6 s: together 0.6 s
    s = T.separation(t, 1.0, d, idx, ('a',))
    assert s['together_s'] == pytest.approx(0.6) and s['apart_by'] == 'a'
    assert s['indistinguishable']
    d[4], idx[4] = 1.0, 0                       # apart at 1.4 s: together 0.4 s < 0.5
    s = T.separation(t, 1.0, d, idx, ('a',))
    assert s['together_s'] == pytest.approx(0.4) and not s['indistinguishable']


@pytest.fixture(scope='module')
def params():
    return load_params(overrides={'trajectory.kind': 'thesis', 'sim.seed': 3})


def _faulty(params, fault: dict):
    sched = Schedule.from_dict({'faults': [{'id': 'x', 'start_s': ONSET_S, **fault}]})
    return simulate(params, DURATION_S, faults=Injector(params, sched))


def _pair(params, fault: dict, pair: tuple[str, str]):
    """The faulty run, the fault-free run and the twin's inputs of ``pair`` for ``fault``."""
    sc = Scenario.from_dict({'fault': dict(fault, start_s=ONSET_S), 'onset_s': ONSET_S,
                             'duration_s': DURATION_S})
    faulty, free = _faulty(params, fault), simulate(params, DURATION_S)
    return faulty, free, T.TWINS[pair](sc, faulty, free)


def test_twin_hooks_without_inputs_are_the_fault_free_loop(params):
    free = simulate(params, 0.3)
    n = free.t.size
    twin = simulate(params, 0.3, faults=T.TwinHooks(params, T.TwinInputs(
        'nothing', reading_error={0: np.zeros(n)}, supply_delta_v=np.zeros(n))))
    for name, v in free.measured.items():
        np.testing.assert_array_equal(twin.measured[name], v, err_msg=name)


def test_bus_reading_error_as_supply_reproduces_the_reading(params):
    faulty, free, inputs = _pair(params, {'kind': 'sensor_offset', 'target': 'u_dc',
                                          'magnitude': 6.0},
                                 ('bus_voltage_sensor', 'power_source'))
    after = free.t >= ONSET_S
    np.testing.assert_allclose(inputs.supply_delta_v[after], 6.0, atol=0.05)
    assert np.all(inputs.supply_delta_v[~after] == 0.0)
    twin = simulate(params, DURATION_S, faults=T.TwinHooks(params, inputs))
    # the supply itself is where the faulty reading said; the reading agrees to the ADC's step
    np.testing.assert_allclose(twin.true['u_dc'][after], free.true['u_dc'][after] + 6.0,
                               atol=0.05)
    np.testing.assert_allclose(twin.measured['u_dc'], faulty.measured['u_dc'], atol=0.05)


def test_torque_reading_error_as_link_load_moves_the_link_balance_alike(params):
    faulty, free, inputs = _pair(params, {'kind': 'sensor_offset', 'target': 'tau_j',
                                          'magnitude': 12.0},
                                 ('torque_sensor', 'mechanics'))
    twin = simulate(params, DURATION_S, tau_ext_nm=inputs.tau_ext_nm,
                    faults=T.TwinHooks(params, inputs))
    out_a, thr_a, _ = T._fdi_run(faulty, 'full')
    out_b, thr_b, _ = T._fdi_run(twin, 'full')
    j = RI['obs_tau_ext']
    late = out_a.t >= ONSET_S + 0.3
    ra, rb = out_a.residuals[late, j] / thr_a[late, j], out_b.residuals[late, j] / thr_b[late, j]
    # the link-side balance sees the 12 N m beyond its threshold in both, and alike
    assert np.min(ra) > 1.0 and np.min(rb) > 1.0
    assert np.max(np.abs(ra - rb)) < 0.2
    # the real load deflects the spring: the true torque follows it (the reading's error did
    # not), and q^ = theta_m / N - tau_J / K against q sees the difference (the structure's
    # separation of the two, here at about one threshold)
    assert np.mean(twin.true['tau_j'][late] - free.true['tau_j'][late]) > 11.0
    assert abs(np.mean(faulty.true['tau_j'][late] - free.true['tau_j'][late])) < 0.5
    j = RI['obs_q']
    qa, qb = out_a.residuals[late, j] / thr_a[late, j], out_b.residuals[late, j] / thr_b[late, j]
    assert np.max(np.abs(qa - qb)) > 1.0 and np.max(np.abs(qb)) < 1.0


def test_a_line_twin_moves_the_other_line():
    from joint_sim.sensors import M_I2
    p = load_params(overrides={'sim.seed': 3})
    fault = {'kind': 'sensor_offset', 'target': 'i1', 'magnitude': 0.5}
    sc = Scenario.from_dict({'fault': dict(fault, start_s=ONSET_S), 'onset_s': ONSET_S,
                             'duration_s': DURATION_S})
    faulty, free = _faulty(p, fault), simulate(p, DURATION_S)
    inputs = T.TWINS[('current_sensor_1', 'current_sensor_2')](sc, faulty, free)
    assert set(inputs.reading_error) == {M_I2}
    after = free.t >= ONSET_S
    np.testing.assert_allclose(inputs.reading_error[M_I2][after], 0.5, atol=0.05)
    assert T.TWINS[('current_sensor_1', 'current_sensor_2')](
        Scenario.from_dict({'fault': dict(fault, target='tau_j', magnitude=1.0,
                                          start_s=ONSET_S), 'onset_s': ONSET_S}),
        faulty, free) is None


def test_an_encoder_twin_moves_the_spring_relation_alike(params):
    """A q offset, and theta_m erring by -N times it: theta_m/N - q moves alike in both
    runs (the readings as the FDI gets them), while the other reading stays true."""
    fault = {'kind': 'sensor_offset', 'target': 'q', 'magnitude': 0.002}
    faulty, free, inputs = _pair(params, fault, ('link_encoder', 'motor_encoder'))
    twin = simulate(params, DURATION_S, faults=T.TwinHooks(params, inputs))
    n = params.mechanics.gear_ratio
    after = free.t >= ONSET_S + 0.01
    spring = {name: res.measured['theta_m'] / n - res.measured['q']
              for name, res in (('faulty', faulty), ('twin', twin), ('free', free))}
    moved = spring['faulty'][after] - spring['free'][after]
    np.testing.assert_allclose(moved, -0.002, atol=2e-4)
    np.testing.assert_allclose(spring['twin'][after] - spring['free'][after], moved, atol=4e-4)
    # the twin's q is the plant's, its theta_m carries the error
    np.testing.assert_allclose(twin.measured['q'][after] - twin.true['q'][after],
                               free.measured['q'][after] - free.true['q'][after], atol=2e-4)
    back = T.TWINS[('motor_encoder', 'link_encoder')]
    fault_m = {'kind': 'sensor_offset', 'target': 'theta_m', 'magnitude': 0.32}
    sc = Scenario.from_dict({'fault': dict(fault_m, start_s=ONSET_S), 'onset_s': ONSET_S})
    faulty_m = _faulty(params, fault_m)
    from joint_sim.sensors import M_Q
    np.testing.assert_allclose(back(sc, faulty_m, free).reading_error[M_Q][after], -0.002,
                               atol=2e-4)


def test_compare_names_members_without_a_twin_and_simulates_nothing_for_them():
    sc = Scenario.from_dict({'fault': {'kind': 'sensor_offset', 'target': 'theta_m',
                                       'magnitude': 0.1, 'start_s': ONSET_S},
                             'onset_s': ONSET_S})
    assert T.compare(sc, 'motor_encoder', ('inverter_motor',)) == [
        {'member': 'inverter_motor', 'twin': None}]


def test_tally_counts_runs_whose_every_extra_member_is_a_twin():
    from collections import Counter
    rows = [
        {'truth': 'bus_voltage_sensor', 'plant': 'nominal',
         'members': [{'member': 'power_source', 'twin': 'x', 'indistinguishable': True}]},
        {'truth': 'torque_sensor', 'plant': 'nominal',
         'members': [{'member': 'mechanics', 'twin': 'x', 'indistinguishable': True},
                     {'member': 'inverter_motor', 'twin': None}]},
        {'truth': 'torque_sensor', 'plant': 'spread:3', 'error': 'boom'},
    ]
    counts = {'nominal': Counter({'class': 8, 'too wide': 2}),
              'spread': Counter({'class': 3, 'too wide': 1})}
    got = T.tally(rows, counts)
    nom = got['by_plant_axis']['nominal']
    assert nom['all_extra_indistinguishable'] == 1 and nom['compared'] == 2
    assert nom['to_class_pct'] == 80.0 and nom['to_class_at_size_pct'] == 90.0
    # both too-wide runs have an indistinguishable member: neither can go to the class
    assert nom['any_extra_indistinguishable'] == 2 and nom['class_ceiling_pct'] == 80.0
    assert got['by_plant_axis']['spread']['errors'] == 1
    assert got['pairs']['torque_sensor / inverter_motor'] == {'members': 1}
    assert got['pairs']['torque_sensor / mechanics'] == {'members': 1, 'twins': 1,
                                                         'indistinguishable': 1}


def test_narrowed_runs_take_the_class_verdicts_that_leave_a_twin_member_out(monkeypatch):
    from joint_fdi.evaluation.report import scenario_summary
    # detection and observability have their own tests: every run here counts as both
    monkeypatch.setattr(scenario_summary, 'observable', lambda s: True)
    monkeypatch.setattr(scenario_summary, 'detected_as_asked', lambda s: True)

    def run(kind, target, verdict, plant='nominal', fdi='nominal'):
        return {'id': f'{kind}-{target}-{plant}-{fdi}', 'status': 'ok', 'verdict': verdict,
                'scenario': {'fault': {'kind': kind, 'target': target, 'magnitude': 1.0},
                             'variant': 'full', 'plant': plant, 'fdi_model': fdi}}
    summaries = [run('sensor_drift', 'tau_j', 'torque_sensor'),
                 # too wide: the twins of campaign_twins without --narrowed
                 run('sensor_drift', 'tau_j', 'mechanics|torque_sensor|inverter_motor',
                     'spread:3'),
                 # the member is in the set: nothing left out
                 run('sensor_offset', 'u_dc', 'power_source|bus_voltage_sensor'),
                 run('sensor_offset', 'u_dc', 'bus_voltage_sensor', 'spread:2'),
                 # link friction has a twin, a blocked link has none
                 run('friction_gain', 'link', 'mechanics|inverter_motor'),
                 run('link_blocked', 'link', 'mechanics|inverter_motor'),
                 # the commissioned FDI is not the twins'
                 run('sensor_drift', 'tau_j', 'torque_sensor', 'spread:1', 'commissioned')]
    got = {s['id']: (truth, members) for s, truth, members in T.narrowed_runs(summaries)}
    assert got == {
        'sensor_drift-tau_j-nominal-nominal': ('torque_sensor', ('mechanics',)),
        'sensor_offset-u_dc-spread:2-nominal': ('bus_voltage_sensor', ('power_source',)),
        'friction_gain-link-nominal-nominal': ('mechanics', ('torque_sensor',))}


def test_tally_narrowed_counts_twins_whose_verdict_misses_their_own_truth():
    rows = [
        {'id': 'a', 'truth': 'torque_sensor', 'verdict': 'torque_sensor', 'plant': 'nominal',
         'members': [{'member': 'mechanics', 'twin': 'x',
                      'twin_verdict': 'mechanics|torque_sensor|inverter_motor'}]},
        {'id': 'b', 'truth': 'torque_sensor', 'verdict': 'torque_sensor', 'plant': 'spread:2',
         'members': [{'member': 'mechanics', 'twin': 'x', 'twin_verdict': 'torque_sensor'}]},
        {'id': 'c', 'truth': 'current_sensor_1', 'verdict': 'current_sensor_1',
         'plant': 'spread:4',
         'members': [{'member': 'current_sensor_2', 'twin': 'x', 'twin_verdict': ''},
                     {'member': 'current_sensor_3', 'twin': None}]},
        {'id': 'd', 'truth': 'link_encoder', 'plant': 'nominal', 'error': 'boom'},
    ]
    got = T.tally_narrowed(rows)
    assert got['by_plant_axis']['nominal'] == {'checked': 2, 'twins': 1, 'twin_wrong': 0,
                                               'twin_undetected': 0, 'errors': 1}
    assert got['by_plant_axis']['spread'] == {'checked': 2, 'twins': 2, 'twin_wrong': 1,
                                              'twin_undetected': 1, 'errors': 0}
    assert got['pairs']['torque_sensor / mechanics'] == {'twins': 2, 'twin_wrong': 1}
    assert got['wrong_runs'] == [{'id': 'b', 'verdict': 'torque_sensor', 'member': 'mechanics',
                                  'twin_verdict': 'torque_sensor'}]
    from joint_fdi.evaluation.report.sections import twins_section
    md = '\n'.join(twins_section({'limit': 1.0, 'by_plant_axis': {}, 'pairs': {},
                                   'narrowed': got}))
    assert '| spread | 2 | 2 | 1 | 1 |' in md
    assert "`b` (`torque_sensor`): its mechanics twin isolated as `torque_sensor`" in md


def test_cli_refuses_bad_input(tmp_path, capsys):
    assert T.main([str(tmp_path / 'none'), '--out', str(tmp_path / 'o.json')]) == 2
    assert 'cannot read' in capsys.readouterr().err
    assert T.main([str(tmp_path), '--out', str(tmp_path / 'o.json'), '--jobs', '0']) == 2
    assert not (tmp_path / 'o.json').exists()


def test_cli_on_a_folder_without_too_wide_runs_writes_an_empty_tally(tmp_path):
    (tmp_path / 'summaries.jsonl').write_text(json.dumps({'id': 'x', 'status': 'error'}) + '\n')
    assert T.main([str(tmp_path), '--out', str(tmp_path / 'o.json')]) == 0
    got = json.loads((tmp_path / 'o.json').read_text())
    assert got['runs'] == [] and got['by_plant_axis'] == {}
    assert 'narrowed' not in got
    assert T.main([str(tmp_path), '--out', str(tmp_path / 'o.json'), '--narrowed']) == 0
    got = json.loads((tmp_path / 'o.json').read_text())
    assert got['narrowed'] == {'by_plant_axis': {}, 'pairs': {}, 'wrong_runs': [], 'runs': []}


def test_report_renders_the_twins_and_refuses_other_json(tmp_path):
    from joint_fdi.evaluation.report.document import ReportError, load_twins
    from joint_fdi.evaluation.report.sections import twins_section
    doc = {'limit': 1.0, 'pairs': {'a / b': {'members': 3, 'twins': 2, 'indistinguishable': 1},
                                   'c / d': {'members': 1}},
           'by_plant_axis': {'nominal': {'detected': 10, 'to_class_pct': 80.0, 'too_wide': 2,
                                         'all_extra_indistinguishable': 1,
                                         'to_class_at_size_pct': 90.0,
                                         'any_extra_indistinguishable': 2,
                                         'class_ceiling_pct': 80.0}}}
    path = tmp_path / 'twins.json'
    path.write_text(json.dumps(doc))
    md = '\n'.join(twins_section(load_twins(path)))
    assert '| nominal | 10 | 80 % | 2 | 1 | 90 % | 2 | 80 % |' in md
    assert '| a / b | 3 | 2 | 1 |' in md and '`c / d`' in md
    assert twins_section(None) == []
    path.write_text(json.dumps({'rows': []}))
    with pytest.raises(ReportError, match='not the JSON of campaign_twins'):
        load_twins(path)
    path.write_text('{')
    with pytest.raises(ReportError, match='not JSON'):
        load_twins(path)
