"""The campaign report: aggregation against hand-counted summaries, Markdown/HTML, CLI."""
from __future__ import annotations

import json

import pytest

from joint_fdi.report import (ReportError, analyse, expected_component, load_summaries, main,
                              render_markdown)
from joint_fdi.signals import RESIDUAL_NAMES


def _summary(kind, target, marks, delay=None, verdict='', false_flags=0, onset=1.5,
             duration=3.0, comm=None):
    res = {n: {'class': '-', 'first_flag_s': None, 'delay_s': None, 'flagged_s': 0.0}
           for n in RESIDUAL_NAMES}
    for name, mark in marks.items():
        res[name] = {'class': mark, 'first_flag_s': onset + (delay or 0.0),
                     'delay_s': delay, 'flagged_s': 0.5}
    fault = None if kind is None else {'kind': kind, 'target': target}
    return {'id': f'{kind}-{target}', 'status': 'ok',
            'scenario': {'fault': fault, 'onset_s': None if kind is None else onset,
                         'duration_s': duration},
            'residuals': res, 'false_flags': {'count': false_flags}, 'verdict': verdict,
            'comm_after': comm or {}}


def test_aggregation_closed_form():
    s = [_summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.010, 'link_encoder'),
         _summary('sensor_offset', 'q', {'obs_q': '✓*'}, 0.030, 'link_encoder'),
         _summary('sensor_offset', 'q', {}, None, ''),
         _summary('cable_break', 'motor_encoder', {}, None, 'comm:motor_encoder',
                  comm={'motor_encoder': 1.0}),
         _summary(None, None, {}, duration=1800.0),
         _summary(None, None, {}, duration=1800.0, false_flags=3),
         {'id': 'broken', 'status': 'error', 'error': 'refused'}]
    a = analyse(s)
    assert a['n_faulty'] == 4 and a['n_fault_free'] == 2 and len(a['errors']) == 1
    assert a['fault_free_hours'] == pytest.approx(1.0)
    assert a['fault_free_alarm_runs'] == 1                 # -> 1 false alarm per hour
    cell = a['matrix'][('sensor_offset', 'q')]['obs_q']
    assert cell['mark'] == '✓*' and cell['detected_share'] == pytest.approx(2 / 3)
    assert a['delays'][('sensor_offset', 'q')] == pytest.approx([0.010, 0.030])
    assert a['steady_share'] == pytest.approx(2 / 4)      # one steady flag + the comm fault
    assert a['isolated_share'] == pytest.approx(3 / 4)
    assert a['median_delay_s'] == pytest.approx(0.020)
    md = render_markdown(a)
    assert '| false alarms per fault-free hour | 1.00 (1 runs with a flag) |' in md
    assert '`broken`: refused' in md


def test_expected_components():
    assert expected_component('sensor_gain', 'i2') == 'current_sensor_2'
    assert expected_component('switch_open', 's1') == 'inverter_motor'
    assert expected_component('msg_drop', 'link_encoder') == 'comm:link_encoder'
    assert expected_component('friction_gain', 'motor') == 'mechanics'


def test_cli_writes_markdown_and_html(tmp_path, capsys):
    lines = [_summary('sensor_offset', 'q', {'obs_q': '✓'}, 0.01, 'link_encoder'),
             _summary(None, None, {}, duration=8.0)]
    (tmp_path / 'summaries.jsonl').write_text('\n'.join(json.dumps(x) for x in lines) + '\n')
    assert main([str(tmp_path)]) == 0
    html = (tmp_path / 'report.html').read_text()
    assert html.startswith('<!DOCTYPE html>') and 'data:image/png;base64,' in html
    assert '## Isolation confusion matrix' in (tmp_path / 'report.md').read_text()
    assert main([str(tmp_path / 'nowhere')]) == 2
    assert 'no such file' in capsys.readouterr().err
    (tmp_path / 'summaries.jsonl').write_text('{not json\n')
    assert main([str(tmp_path)]) == 2
    assert 'summaries.jsonl:1: not a JSON summary' in capsys.readouterr().err
    with pytest.raises(ReportError, match='no such file'):
        load_summaries(tmp_path / 'absent.jsonl')
