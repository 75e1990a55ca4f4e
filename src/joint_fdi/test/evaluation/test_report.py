"""The campaign report: aggregation against hand-counted summaries, targets, observability,
the thesis tables beside ours with reasons, identification, fault management, Markdown/HTML,
CLI.  The curated reasons themselves: test_explanations.py."""
from __future__ import annotations

import base64
import itertools
import json

import pytest

from joint_fdi.core.signals import RESIDUAL_NAMES
from joint_fdi.evaluation.report.document import (
    ReportError, analyse, load_summaries, main, render_markdown,
)
from joint_fdi.evaluation.report.html_page import render_html
from joint_fdi.evaluation.report.scenario_summary import (
    expected_component, isolated_right, refined_verdict,
)

_IDS = itertools.count()


def _obs(strongest='q', ratio=100.0, dev=0.02, change='✓', comm=None):
    observable = ratio > 5.0 or bool(comm)
    return {'signals': {strongest: {'max_dev': dev, 'level': dev / ratio if ratio else 1.0,
                                    'ratio': ratio, 'first_s': 1.5 if observable else None}},
            'comm': comm or {}, 'strongest': strongest, 'max_ratio': ratio,
            'observable': observable, 'factor': 5.0, 'change': change,
            'changed_s': 1.5 if change == '✓' else 0.001, 'first_change_s': 1.5}


def _summary(kind, target, marks, delay=None, verdict='', false_flags=0, onset=1.5,
             duration=3.0, comm=None, variant='full', obs=None, ratios=None, magnitude=None,
             wall_s=0.3, **extra):
    res = {n: {'class': '-', 'first_flag_s': None, 'delay_s': None, 'flagged_s': 0.0}
           for n in RESIDUAL_NAMES}
    for name, mark in marks.items():
        res[name] = {'class': mark, 'first_flag_s': None if mark == 'n/a' else
                     onset + (delay or 0.0), 'delay_s': None if mark == 'n/a' else delay,
                     'flagged_s': 0.5}
    fault = None if kind is None else {'kind': kind, 'target': target}
    if fault is not None and magnitude is not None:
        fault['magnitude'] = magnitude
    s = {'id': f'{kind}-{target}-{next(_IDS)}', 'status': 'ok',
         'scenario': {'fault': fault, 'onset_s': None if kind is None else onset,
                      'duration_s': duration, 'variant': variant},
         'residuals': res, 'false_flags': {'count': false_flags}, 'verdict': verdict,
         'comm_after': comm or {}, 'wall_s': wall_s,
         'peak_ratio': {n: list(v) for n, v in (ratios or {}).items()}}
    if obs is not None:
        s['observability'] = obs
    s.update(extra)
    return s


def test_aggregation_closed_form():
    s = [_summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.010, 'link_encoder'),
         _summary('sensor_offset', 'q', {'obs_q': '✓*'}, 0.030, 'link_encoder', onset=1.0),
         _summary('sensor_offset', 'q', {}, None, '', onset=2.0),
         _summary('cable_break', 'motor_encoder', {}, None, 'comm:motor_encoder',
                  comm={'motor_encoder': 1.0}),
         _summary(None, None, {}, duration=1800.0),
         _summary(None, None, {}, duration=1800.0, false_flags=3),
         {'id': 'broken', 'status': 'error', 'error': 'refused'}]
    a = analyse(s)
    assert a['n_faulty'] == 4 and a['n_fault_free'] == 2 and len(a['errors']) == 1
    assert a['fault_free_hours'] == pytest.approx(1.0)
    assert a['fault_free_alarm_runs'] == 1                 # -> 1 false alarm per hour
    cell = a['matrix']['full'][('sensor_offset', 'q')]['obs_q']
    assert cell['mark'] == '✓*' and cell['detected_share'] == pytest.approx(2 / 3)
    assert sorted(a['delays'][('sensor_offset', 'q')]) == pytest.approx([0.010, 0.030])
    assert a['steady_share'] == pytest.approx(2 / 4)      # one steady flag + the comm fault
    assert a['isolated_share'] == pytest.approx(3 / 4)
    assert a['median_delay_s'] == pytest.approx(0.020)
    md = render_markdown(a)
    assert '| false alarms per fault-free hour | 1.00 (1 runs with a flag) |' in md
    assert '`broken`: refused' in md
    # a fault-free run with a flag misses the false-alarm target
    assert a['targets'][0]['met'] is False


def test_a_resumed_campaign_counts_each_scenario_once():
    one = _summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.01, 'link_encoder')
    a = analyse([dict(one, verdict=''), one])                # same id: the newer line counts
    assert a['n_faulty'] == 1 and a['isolated_share'] == 1.0


def test_expected_components():
    assert expected_component('sensor_gain', 'i2') == 'current_sensor_2'
    assert expected_component('switch_open', 's1') == 'inverter_motor'
    assert expected_component('msg_drop', 'link_encoder') == 'comm:link_encoder'
    assert expected_component('friction_gain', 'motor') == 'mechanics'
    assert expected_component('software_offset', 'theta_m') == 'motor_encoder'
    assert expected_component('bus_drop', 'bus') == 'power_source'
    assert expected_component('command_late', 'command') == 'command'
    # the DSP's i_q is a current measurement: any current-sensor verdict names it
    assert isolated_right(expected_component('software_gain', 'i_q'), 'current_sensor_2')
    assert not isolated_right(expected_component('software_gain', 'i_q'), 'mechanics')


def test_targets_from_observability_closed_form():
    fault_runs = [
        # observable, steady, isolated, 4 ms
        _summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.004, 'link_encoder', obs=_obs()),
        # observable, steady, wrongly isolated, 30 ms
        _summary('sensor_gain', 'q', {'obs_q': '✓'}, 0.030, 'mechanics', obs=_obs()),
        # observable, a transient change (a one-sample peak) met by a short peak: detected
        _summary('sensor_peak', 'i1', {'lim_i_sum': '✓*'}, 0.001, 'current_sensor_1',
                 obs=_obs('i1', 160.0, 5.0, change='✓*')),
        # observable, lasting change, only a peak: not detected as asked
        _summary('sensor_offset', 'tau_j', {'obs_tau_ext': '✓*'}, 0.002, '',
                 obs=_obs('tau_j', 160.0, 5.0)),
        # not observable
        _summary('sensor_hold', 'u_dc', {}, None, '', obs=_obs('u_dc', 3.7, 0.07)),
        # observable only by the communication state, seen by the checks
        _summary('cable_break', 'link_encoder', {}, None, 'comm:link_encoder',
                 comm={'link_encoder': 1.0}, obs=_obs(None, 0.0, 0.0,
                                                       comm={'link_encoder': 1.0})),
    ]
    free = [_summary(None, None, {}, duration=8.0) for _ in range(3)]
    meta = {'runs': [{'n_run': 9, 'wall_s': 3.0, 'jobs': 2, 'n_scenarios': 9}]}
    a = analyse(fault_runs + free, meta)
    t = {x['name'].split(' (')[0].split(':')[0]: x for x in a['targets']}
    assert t['false alarms in the fault-free runs']['met'] is True
    det = t['observable faults detected']
    assert det['achieved'].startswith('80.0 % (4 of 5)') and det['met'] is False
    assert 'strictly steady: 60.0 % (3 of 5)' in det['note']
    iso = t['detected observable faults isolated to the right component']
    assert iso['achieved'].startswith('75.0 % (3 of 4)') and iso['met'] is False
    delay = t['median detection delay']
    assert delay['achieved'].startswith('4.0 ms over 3 runs') and delay['met'] is True
    assert t['faults no method can see']['achieved'].startswith('1 fault runs')
    wall = t['campaign wall time']
    # 500 x 0.3 s / 2 workers = 75 s
    assert wall['achieved'].startswith('75 s projected (0.30 s per 3 s scenario over 6 runs)')
    assert wall['met'] is True
    # with the CPU time per scenario the projection rests on it: 500 x 0.8 s / 2 = 200 s
    slow = analyse([dict(s, cpu_s=0.8) for s in fault_runs] + free, meta)
    wall = next(x for x in slow['targets'] if x['name'].startswith('campaign wall time'))
    assert wall['achieved'].startswith('200 s projected from CPU time (0.80 s per 3 s scenario')
    assert 'from their wall time 75 s' in wall['achieved'] and wall['met'] is False
    md = render_markdown(a)
    assert '## Faults no method can see' in md and '## Observable faults the FDI misses' in md
    unobs = md.split('## Faults no method can see')[1].split('## Observable')[0]
    assert '`sensor_hold` | `u_dc`' in unobs and 'the bus voltage is constant' in unobs
    missed = md.split('## Observable faults the FDI misses')[1].split('![')[0]
    assert '`sensor_offset` | `tau_j`' in missed and 'link-encoder counts' in missed
    assert '`sensor_peak`' not in missed and '`sensor_gain` | `q`' not in missed


def test_thesis_table_beside_ours_with_reasons():
    runs = [
        # Table 5.2: a shutdown of q seen by the dq limit, as in the thesis
        _summary('sensor_zero', 'q', {'lim_dq': '✓*'}, 0.002, 'link_encoder'),
        # a theta_m shutdown the controller acts on: ours flags tau_J, the thesis did not
        _summary('sensor_zero', 'theta_m', {'lim_tau_j': '✓', 'lim_dtheta_m': '✓*'}, 0.007,
                 'motor_encoder', ratios={'lim_tau_j': (3.77, 0.6, 3.77)}),
        # Table 6.3: the unplugged torque sensor is a silent stream here
        _summary('cable_break', 'joint_torque', {'lim_tau_j': '-'}, None,
                 'comm:joint_torque', variant='prototype', comm={'joint_torque': 1.0},
                 ratios={'lim_dq': (0.5, 0.5, 0.5)}),
    ]
    md = render_markdown(analyse(runs))
    t52 = md.split('### Thesis Table 5.2')[1].split('### ')[0]
    assert '| shutdown (sensor q) | `sensor_zero q` | 1 | ✓* / ✓ |' in t52     # agrees
    assert '**✓ / -**' in t52
    why = next(line for line in t52.splitlines()
               if line.startswith('- shutdown (sensor theta_m)') and ', tau_J:' in line)
    assert 'ours: `lim_tau_j` steady in 1/1 runs, first flag 7 ms' in why
    assert 'max |r|/threshold 3.77' in why
    legend = t52.split('Reasons shared')[-1] if 'Reasons shared' in t52 else why
    assert 'motor-position PD' in why + legend                 # the controller reacts
    assert '### Thesis Table 5.3' in md and '### Thesis Table 6.3' in md
    t63 = md.split('### Thesis Table 6.3')[1].split('### ')[0]
    row = next(line for line in t63.splitlines() if line.startswith('| unplug tau_J'))
    assert row.endswith('| - / - | - / - | **- / ✓** | - / - |')
    why = next(line for line in t63.splitlines() if line.startswith('- unplug tau_J'))
    assert 'the `joint_torque` stream is missing in 100 %' in why
    assert 'comm:joint_torque' in why and 'open analog input' in why
    assert '6 ours misses' not in t63 and '1 ours misses what the thesis detected' in t63
    html = render_html(md, {})
    assert '<b class="d">- / ✓</b>' in html


def test_identification_and_reactions_sections(tmp_path):
    ident = {'estimate': {'component': 'link_encoder', 'target': 'q', 'fault_class': 'offset',
                          'size': 0.021, 'size_unit': 'rad', 'onset_s': 1.503},
             'truth': {'kind': 'sensor_offset', 'target': 'q', 'magnitude': 0.02,
                       'unit': 'rad', 'onset_s': 1.5},
             'onset_error_s': 0.003, 'size_error_rel': 0.05, 'class_match': True,
             'target_match': 'exact', 'bound_ok': None}
    wrong = dict(ident, estimate=dict(ident['estimate'], target='theta_m'), class_match=True,
                 target_match='wrong', size_error_rel=None, onset_error_s=-0.001)
    runs = [_summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.004, 'link_encoder',
                     magnitude=0.02, identification=ident),
            _summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.004, 'motor_encoder',
                     magnitude=0.04, identification=wrong),
            _summary('switch_open', 's1', {'obs_i1': '✓'}, 0.004, 'inverter_motor',
                     identification={'error': 'ValueError: no'}),
            _summary(None, None, {}, duration=8.0)]
    (tmp_path / 'summaries.jsonl').write_text('\n'.join(json.dumps(x) for x in runs) + '\n')
    fig = {'off': {'max_dev_rad': 0.1, 'rms_dev_rad': 0.05, 'peak_tau_j_nm': 40.0,
                   'peak_i_line_a': 9.0, 'finite': True, 'first_action': 'none',
                   'first_verdict': '', 'action_delay_s': float('nan'), 'early_actions': 0,
                   'final_mode': 'normal'},
           'on': {'max_dev_rad': 0.01, 'rms_dev_rad': 0.005, 'peak_tau_j_nm': 20.0,
                  'peak_i_line_a': 5.0, 'finite': True, 'first_action': 'hold_position',
                  'first_verdict': 'link_encoder', 'action_delay_s': 0.012,
                  'early_actions': 0, 'final_mode': 'safe'}}
    react = {'policy': {'link_encoder': 'hold_position'}, 'seed': 0, 'wall_s': 12.5,
             'rows': [{'fault': 'offset q', 'trajectory': 'thesis', 'onset_s': 1.5,
                       'duration_s': 3.0, **fig}]}
    (tmp_path / 'react.json').write_text(json.dumps(react))
    assert main([str(tmp_path), '--reactions', str(tmp_path / 'react.json')]) == 0
    md = (tmp_path / 'report.md').read_text()
    sec = md.split('## Fault identification')[1].split('## ')[0]
    assert ('2 runs: no estimate in 0; class right in 2 of 2 with a known class; target exact '
            'in 1, ambiguous (among equally good alternatives) in 0, wrong in 1; median |onset '
            'error| 2 ms; median |size error| 5.0 %.') in sec
    # one row per fault case: runs, estimated, the most frequent estimate, class right,
    # target exact, median |size error|, median |onset error|
    assert ('| `sensor_offset` | `q` | full | 0.02 | 1 | 1 | q: offset 0.021 rad | 1/1 | 1/1 | '
            '5.0 % | 3 |') in sec, sec
    assert '| 0.04 | 1 | 1 | theta_m: offset 0.021 rad | 1/1 | 0/1 | - | 1 |' in sec, sec
    assert '1 identification(s) failed' in sec
    fm = md.split('## Fault management')[1].split('## ')[0]
    assert 'offset q' in fm and 'link_encoder -> hold_position' in fm and '12' in fm
    assert 'policy.link_encoder | hold_position' in fm
    (tmp_path / 'bad.json').write_text('{not json')
    assert main([str(tmp_path), '--reactions', str(tmp_path / 'bad.json')]) == 2


def test_cli_writes_markdown_and_html(tmp_path, capsys):
    lines = [_summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.01, 'link_encoder', obs=_obs()),
             _summary(None, None, {}, duration=8.0)]
    (tmp_path / 'summaries.jsonl').write_text('\n'.join(json.dumps(x) for x in lines) + '\n')
    (tmp_path / 'campaign.json').write_text(json.dumps(
        {'runs': [{'started_utc': '2026-01-01T00:00:00Z', 'n_scenarios': 2, 'n_run': 2,
                   'n_already_done': 0, 'n_failed': 0, 'jobs': 2, 'wall_s': 1.5,
                   'worker_s_run': 0.6, 'load_avg_start': [1.0, 1, 1],
                   'load_avg_end': [2.0, 1, 1]}]}))
    assert main([str(tmp_path)]) == 0
    html = (tmp_path / 'report.html').read_text()
    assert html.startswith('<!DOCTYPE html>') and html.count('data:image/png;base64,') == 2
    md = (tmp_path / 'report.md').read_text()
    assert '## Isolation confusion matrix' in md and '## Targets' in md
    iso = md.split('## Structural isolability beside the achieved')[1].split('\n## ')[0]
    assert 'To the component 100.0 %, to the class 100.0 %, wrong 0.0 %' in iso
    assert '- mechanics: {inverter_motor, mechanics}' in iso     # the full set's one ambiguity
    assert '| 2026-01-01T00:00:00Z | 2 | 2 | 0 | 0 | 2 | 1.5 | 1.33 | 0.30 | - | 1.0 / 2.0 |' in md
    png = (tmp_path / 'observability.png').read_bytes()
    assert png.startswith(b'\x89PNG\r\n\x1a\n')          # a PNG, embedded in the page
    assert base64.b64encode(png).decode() in html
    assert main([str(tmp_path / 'nowhere')]) == 2
    assert 'no such file' in capsys.readouterr().err
    (tmp_path / 'summaries.jsonl').write_text('{not json\n')
    assert main([str(tmp_path)]) == 2
    assert 'summaries.jsonl:1: not a JSON summary' in capsys.readouterr().err
    with pytest.raises(ReportError, match='no such file'):
        load_summaries(tmp_path / 'absent.jsonl')


def test_refined_verdict_takes_the_identified_component_of_a_class_only():
    ident = {'estimate': {'component': 'torque_sensor'}}
    assert refined_verdict({'verdict': 'mechanics', 'identification': ident}) == 'torque_sensor'
    assert refined_verdict({'verdict': 'position_torque_sensors',
                            'identification': ident}) == 'torque_sensor'
    # a specific verdict stays; no estimate or a class estimate changes nothing
    assert refined_verdict({'verdict': 'link_encoder', 'identification': ident}) == 'link_encoder'
    assert refined_verdict({'verdict': 'mechanics', 'identification': None}) == 'mechanics'
    assert refined_verdict({'verdict': 'mechanics', 'identification': {
        'estimate': {'component': 'position_torque_sensors'}}}) == 'mechanics'
    assert refined_verdict({'verdict': None}) == ''


def test_isolation_to_the_class_and_wrong_verdicts():
    from joint_fdi.evaluation.report.target_figures import isolation_class, verdict_set
    assert verdict_set('') == frozenset() and verdict_set('none') == frozenset()
    assert verdict_set('position_torque_sensors') == {'link_encoder', 'motor_encoder',
                                                      'torque_sensor'}
    # every signal: a link encoder is isolable from the other position sensors
    assert isolation_class('link_encoder', 'link_encoder', 'full') == 'class'
    assert isolation_class('link_encoder', 'motor_encoder', 'full') == 'wrong'
    assert isolation_class('link_encoder', 'position_torque_sensors', 'full') == 'too wide'
    assert isolation_class('link_encoder', '', 'full') == 'none'
    # the DSP's i_q is met by any current sensor; a motor-side friction named as a current
    # sensor on the prototype is inside its ambiguity set but does not hold it: wrong
    assert isolation_class('current_sensor', 'current_sensor_2', 'prototype') == 'class'
    assert isolation_class('mechanics', 'current_sensor_1', 'prototype') == 'wrong'
    assert isolation_class('mechanics', 'unknown', 'prototype') == 'too wide'


def test_wrong_moments_sum_the_time_a_set_without_the_truth_stood_after_the_onset():
    from joint_fdi.evaluation.report.target_figures import figures, wrong_moments
    obs = _obs()
    # onset 1.5 s, end 3.0 s: a wrong set 1.4-1.6 s counts from the onset (0.1 s), one
    # 2.0-2.25 s (0.25 s); the truth's own sets, an empty verdict and a class member do not
    s = _summary('sensor_offset', 'q', {'obs_q': '\u2713'}, 0.004, 'link_encoder', obs=obs,
                 verdict_changes=[[1.4, 'mechanics'], [1.6, 'link_encoder|motor_encoder'],
                                  [1.8, ''], [2.0, 'motor_encoder|mechanics'],
                                  [2.25, 'link_encoder']])
    assert wrong_moments(s) == pytest.approx(0.35)
    # the last set stands to the run's end
    late = _summary('sensor_offset', 'q', {'obs_q': '\u2713'}, 0.004, 'link_encoder', obs=obs,
                    verdict_changes=[[1.5, 'link_encoder'], [2.9, 'torque_sensor']])
    assert wrong_moments(late) == pytest.approx(0.1)
    # the DSP's i_q: any line-current sensor holds the truth
    iq = _summary('sensor_offset', 'i_q', {'obs_q': '\u2713'}, 0.004, 'current_sensor_2',
                  obs=obs, verdict_changes=[[1.5, 'current_sensor_2|inverter_motor']])
    assert wrong_moments(iq) == 0.0
    right = _summary('sensor_offset', 'q', {'obs_q': '\u2713'}, 0.004, 'link_encoder', obs=obs,
                     verdict_changes=[[1.5, 'link_encoder']])
    f = figures([s, late, right])
    assert f['wrong_at_a_moment_pct'] == pytest.approx(66.67)
    assert (f['wrong_moment_median_ms'], f['wrong_moment_max_ms']) == (225.0, 350.0)


def test_target_figures_closed_form(tmp_path):
    from joint_fdi.evaluation.report.target_figures import target_figures
    obs = _obs()
    runs = [_summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.004, 'link_encoder', obs=obs),
            _summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.008, 'motor_encoder', obs=obs),
            _summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.012, 'position_torque_sensors',
                     obs=obs),
            _summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.002, '', obs=obs),
            _summary('sensor_offset', 'q', {}, None, '', obs=obs),          # missed
            _summary(None, None, {}, duration=60.0),
            _summary(None, None, {}, duration=60.0, false_flags=2)]
    spread = _summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.004, 'link_encoder', obs=obs)
    spread['scenario']['plant'] = 'spread:3'
    f = target_figures(runs + [spread])
    assert sorted(f) == ['nominal', 'spread/nominal']
    n = f['nominal']
    assert (n['fault_free_runs'], n['false_alarm_runs'], n['fault_free_minutes']) == (2, 1, 2.0)
    assert (n['observable'], n['detected'], n['detected_pct']) == (5, 4, 80.0)
    assert n['isolated_to_component_pct'] == n['isolated_to_class_pct'] == 25.0
    assert (n['wrong_verdict_pct'], n['too_wide_verdict_pct'], n['no_verdict_pct']) == \
        (25.0, 25.0, 25.0)
    assert n['median_delay_ms'] == pytest.approx(6.0)
    # no summary here has verdict changes: no wrong moment
    assert (n['wrong_at_a_moment_pct'], n['wrong_moment_median_ms']) == (0.0, None)
    assert f['spread/nominal']['isolated_to_class_pct'] == 100.0
    # campaign_report writes them
    (tmp_path / 'summaries.jsonl').write_text('\n'.join(json.dumps(x) for x in runs) + '\n')
    assert main([str(tmp_path)]) == 0
    doc = json.loads((tmp_path / 'targets.json').read_text())
    assert doc['groups']['nominal'] == n
