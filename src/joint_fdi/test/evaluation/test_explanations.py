"""The report's curated reasons: explanations.yaml checked when it loads, and the reasons and
evidence sentences rendered for constructed evidence with the computed figures and the cause."""
from __future__ import annotations

import copy
import json
import re

import pytest
import yaml

from joint_fdi.evaluation.report import explanations as explain
from joint_fdi.evaluation.report.document import main as campaign_report
from joint_fdi.evaluation.report.explanation_texts import (
    ExplanationsError, check_texts, load_texts, render,
)

MARK = {'steady': '✓', 'peak': '✓*', 'none': '-', 'n/a': 'n/a'}


def _run(kind='sensor_offset', target='q', classes=None, *, delay_s=None, peaks=None,
         signals=None, strongest=None, observable=True, comm=None, magnitude=None) -> dict:
    """A scenario summary as the campaign writes it (only the fields the evidence reads).

    ``classes``: residual -> 'steady' / 'peak' / 'none' / 'n/a'; ``peaks``: residual ->
    (max |r|/thr after, before, max |r|/fixed thr after); ``signals``: measured signal ->
    (largest change, in noise levels).
    """
    fault = {'kind': kind, 'target': target}
    if magnitude is not None:
        fault['magnitude'] = magnitude
    s = {'scenario': {'fault': fault, 'onset_s': 1.5, 'duration_s': 3.0, 'variant': 'full'},
         'residuals': {n: {'class': MARK[c], 'delay_s': delay_s if c in ('steady', 'peak')
                           else None} for n, c in (classes or {}).items()},
         'peak_ratio': {n: list(v) for n, v in (peaks or {}).items()},
         'comm_after': comm or {}}
    if signals is not None:
        s['observability'] = {
            'signals': {n: {'max_dev': d, 'ratio': r} for n, (d, r) in signals.items()},
            'strongest': strongest, 'observable': observable}
    return s


@pytest.fixture(scope='module')
def ctx() -> dict:
    return explain.physics_context()


@pytest.fixture()
def shipped() -> dict:
    return yaml.safe_load(explain.texts_path().read_text(encoding='utf-8'))


# ----------------------------------------------------------------------------- reasons
def test_tau_j_reason_quotes_the_model_and_the_thresholds(ctx) -> None:
    runs = [_run('sensor_offset', 'tau_j', {'obs_q': 'peak'}, delay_s=0.01,
                 peaks={'obs_q': (1.2, 0.5, 0.9)}, signals={'tau_j': (5.0, 166.7)},
                 strongest='tau_j')]
    text = explain.undetected_reason(('sensor_offset', 'tau_j'), explain.evidence(runs, ()), ctx)
    k, n, count = ctx['K'], ctx['N'], ctx['levels']['q']
    # 5 N m over the stiffness is a bit less than one link-encoder count
    assert f'moves q^ by {5.0 / k:.2e} rad = {5.0 / k / count:.2f} link-encoder counts' in text
    assert '1.66e-04 rad = 0.95 link-encoder counts' in text
    assert f'the motor balance by {5.0 / n:.3g} N m' in text and '0.0312 N m' in text
    assert f'q^ - q threshold {ctx["thr"]["obs_q"]:.2e} rad' in text
    assert f'parity threshold {ctx["thr"]["par_none"]:.3g} N m' in text
    assert text.endswith('the controller does not read tau_J, so nothing else changes.')
    # without the twin the offset's injected size stands in for the change
    sized = [_run('sensor_offset', 'tau_j', magnitude=5.0)]
    assert explain.undetected_reason(('sensor_offset', 'tau_j'),
                                     explain.evidence(sized, ()), ctx) == text
    # no size known: the physics without figures
    bare = explain.evidence([_run('sensor_gain', 'tau_j')], ())
    assert explain.undetected_reason(('sensor_gain', 'tau_j'), bare, ctx) == (
        'physics: tau_J enters the redundancy only as tau_J/K in q^ and tau_J/N in the motor '
        'balance.')


def test_i_q_reason_converts_the_current_into_motor_torque(ctx) -> None:
    runs = [_run('software_gain', 'i_q', signals={'i_q': (0.5, 16.7)}, strongest='i_q')]
    text = explain.undetected_reason(('software_gain', 'i_q'), explain.evidence(runs, ()), ctx)
    assert text.startswith(f'physics: i_q enters only tau_m^ = k_m i_q: its change of 0.5 A is '
                           f'{ctx["k_m"] * 0.5:.3g} N m of motor torque')
    assert f'the tau_m^ threshold {ctx["thr"]["obs_tau_m"]:.3g} N m (the largest fault-free ' \
           f'torque x {ctx["margin"]:g})' in text


def test_unplugged_torque_sensor_cell_gives_the_missing_stream_and_its_causes(ctx) -> None:
    runs = [_run('cable_break', 'joint_torque', {'lim_tau_j': 'none'},
                 peaks={'lim_tau_j': (0.2, 0.3, 0.2)}, comm={'joint_torque': 1.0})]
    ev = explain.evidence(runs, ('lim_tau_j',))
    text, why = explain.cell_reasons('6.3', 'tau_J', ('cable_break', 'joint_torque'),
                                     'ours_misses', ev, ctx)
    assert text == ('ours: the `joint_torque` stream is missing in 100 % of the samples after '
                    'the onset; the residuals that need it are not evaluated meanwhile and the '
                    'communication check reports `comm:joint_torque` (1/1 runs).')
    # the specific rule first (the thesis's limit read the open input), then the general one
    assert len(why) == 2
    assert why[0].startswith("the thesis's tau_J limit flagged the unplugged torque sensor")
    assert why[1].startswith('unplugged here = a silent stream: the FDI never reads a missing '
                             'signal as a value')


def test_cell_reasons_keep_the_rule_order_and_the_limit(ctx) -> None:
    runs = [_run('friction_gain', 'motor', {'obs_tau_f': 'steady'}, delay_s=0.02,
                 peaks={'obs_tau_f': (4.0, 0.5, 4.0)}, magnitude=20.0)]
    ev = explain.evidence(runs, ('obs_tau_f',))
    _, why = explain.cell_reasons('6.4', 'tau_f', ('friction_gain', 'motor'), 'ours_detects',
                                  ev, ctx)
    assert [w.split(' ', 3)[:3] for w in why] == [['ours:', 'the', 'friction'],
                                                 ['a', 'blocked', 'link'],
                                                 ['ours', 'multiplies', 'the']]
    assert f'a fault-free peak of {ctx["ffm"]["obs_tau_f"]:.3g} N m' in why[0]
    assert 'the motor friction by x 20 from the onset' in why[2]
    _, one = explain.cell_reasons('6.4', 'tau_f', ('friction_gain', 'motor'), 'ours_detects',
                                  ev, ctx, limit=1)
    assert one == why[:1]
    unsized = explain.evidence([_run('friction_gain', 'motor', {'obs_tau_f': 'steady'})],
                               ('obs_tau_f',))
    _, why = explain.cell_reasons('6.4', 'tau_f', ('friction_gain', 'motor'), 'ours_detects',
                                  unsized, ctx)
    assert 'the motor friction by a fixed factor from the onset' in why[2]


def test_dynamic_threshold_reason_only_where_the_fixed_threshold_was_not_crossed(ctx) -> None:
    key, args = ('sensor_offset', 'q'), ('5.3', 'q')
    below = explain.evidence([_run(classes={'obs_q': 'steady'}, delay_s=0.004,
                                   peaks={'obs_q': (1.5, 0.4, 0.9)})], ('obs_q',))
    _, why = explain.cell_reasons(*args, key, 'ours_detects', below, ctx)
    assert why[0] == ('in 1/1 runs the flag came only from the operating-point threshold '
                      '(beyond the thesis, outlook 7.2): against the fixed threshold alone -- '
                      "the thesis's rule -- the residual peaked at 0.90.")
    above = explain.evidence([_run(classes={'obs_q': 'steady'}, delay_s=0.004,
                                   peaks={'obs_q': (1.5, 0.4, 1.4)})], ('obs_q',))
    _, why = explain.cell_reasons(*args, key, 'ours_detects', above, ctx)
    assert not any('operating-point threshold' in w for w in why)


def test_unobservable_reasons(ctx) -> None:
    ev = explain.evidence([_run('msg_reorder', 'link_encoder', signals={}, observable=False)],
                          ())
    assert f'within the alignment window ({ctx["align_window_s"]:g} s)' in \
        explain.unobservable_reason(('msg_reorder', 'link_encoder'), ev, ctx)
    noisy = explain.physics_context({'u_dc': 0.05})
    ev = explain.evidence([_run('sensor_hold', 'u_dc', signals={'u_dc': (0.07, 1.4)},
                                strongest='u_dc', observable=False)], ())
    assert explain.unobservable_reason(('sensor_hold', 'u_dc'), ev, noisy).startswith(
        f'the bus voltage is constant ({ctx["u_dc_v"]:g} V): a held reading differs from the '
        'live one by the sensor noise only (0.05 V)')
    ev = explain.evidence([_run('sensor_drift', 'q', signals={'q': (5e-4, 2.9)}, strongest='q',
                                observable=False)], ())
    assert explain.unobservable_reason(('sensor_drift', 'q'), ev, ctx) == (
        'the largest change of a measured signal is `q` by 0.0005 (2.9 x its noise / resolution '
        'level): at this size and operating point the fault does not reach what the FDI '
        'measures.')
    nothing = explain.evidence([_run('sensor_drift', 'q', signals={}, observable=False)], ())
    assert explain.unobservable_reason(('sensor_drift', 'q'), nothing, ctx) == \
        'the fault changed none of the signals the FDI reads.'


def test_undetected_generic_reason_with_and_without_a_moved_signal(ctx) -> None:
    names = ('obs_q', 'par_none')
    runs = [_run('bearing_wear', 'motor', {'obs_q': 'none', 'par_none': 'none'},
                 peaks={'obs_q': (0.3, 0.2, 0.3), 'par_none': (0.8, 0.5, 0.8)},
                 signals={'tau_j': (0.6, 20.0)}, strongest='tau_j')]
    assert explain.undetected_reason(('bearing_wear', 'motor'), explain.evidence(runs, names),
                                     ctx) == (
        '`tau_j` moved by 0.6 (20 x its level), but no residual reacts beyond its threshold: '
        'the closest came to 0.80 of it.')
    comm = [_run('msg_delay', 'link_encoder', signals={}, comm={'link_encoder': 0.1})]
    assert explain.undetected_reason(('msg_delay', 'link_encoder'),
                                     explain.evidence(comm, names), ctx) == (
        'the communication state changed, but no residual reacts beyond its threshold: the '
        'closest came to - of it.')


def test_drive_faults_on_the_prototype_inputs_get_their_own_reason(ctx) -> None:
    """A drive fault on the prototype's four signals is explained as not observable on them
    (the structure leaves it out of every redundancy relation); the same fault in the full
    variant gets no such reason (there the command, duties and currents see it)."""
    from joint_fdi.evaluation.campaign.scenarios import VARIANTS
    from joint_fdi.evaluation.report.explanation_texts import VARIANTS as RULE_VARIANTS
    assert set(RULE_VARIANTS) == set(VARIANTS)
    names = ('obs_q', 'par_none')
    runs = [_run('inverter_shutdown', 'inverter', {'obs_q': 'none', 'par_none': 'none'},
                 peaks={'obs_q': (0.3, 0.2, 0.3), 'par_none': (0.6, 0.5, 0.6)},
                 signals={'theta_m': (27.5, 8.7e4)}, strongest='theta_m')]
    ev = explain.evidence(runs, names)
    proto = explain.unobservable_reason(('inverter_shutdown', 'inverter'), ev, ctx, 'prototype')
    full = explain.unobservable_reason(('inverter_shutdown', 'inverter'), ev, ctx, 'full')
    assert 'still satisfy every relation of these four signals' in proto
    assert 'these four signals' not in full
    missed = explain.undetected_reason(('inverter_shutdown', 'inverter'), ev, ctx, 'full')
    assert missed.startswith('`theta_m` moved by 27.5')


# ----------------------------------------------------------------------------- evidence
def test_evidence_sentences_of_detected_cells() -> None:
    steady = [_run(classes={'obs_q': 'steady'}, delay_s=d, peaks={'obs_q': (p, 0.1, p)})
              for d, p in ((0.004, 3.0), (0.006, 5.0))]
    assert explain.evidence_text('ours_detects', explain.evidence(steady, ('obs_q',))) == (
        'ours: `obs_q` steady in 2/2 runs, first flag 5 ms after the onset (first: `obs_q`), '
        'max |r|/threshold 5.')
    mixed = [_run(classes={'obs_q': c}, delay_s=0.01, peaks={'obs_q': (2.0, 0.1, 2.0)})
             for c in ('steady', 'peak', 'peak')]
    assert explain.evidence_text('partial', explain.evidence(mixed, ('obs_q',))) == (
        'ours: `obs_q` steady in only 1/3 (a short peak in 2) runs, first flag 10 ms after the '
        'onset (first: `obs_q`), max |r|/threshold 2.')
    peaks = [_run(classes={'obs_q': 'peak'}, delay_s=0.003, peaks={'obs_q': (1.3, 0.1, 1.3)})]
    assert explain.evidence_text('ours_detects', explain.evidence(peaks, ('obs_q',))) \
        .startswith('ours: `obs_q` a short peak in 1/1 runs, first flag 3 ms')


def test_evidence_sentences_of_missed_cells() -> None:
    statistic = explain.change_residuals('obs_q')[0]
    runs = [_run(classes={'obs_q': 'none', statistic: c}, peaks={'obs_q': (p, 0.1, p)},
                 signals={'q': (1e-4, 2.0)}, strongest='q', observable=False)
            for c, p in (('peak', 0.4), ('none', 0.6))]
    assert explain.evidence_text('ours_misses', explain.evidence(runs, ('obs_q',))) == (
        'ours misses: max |r|/threshold = 0.50 (largest 0.60) after the onset. The change '
        f'detection `{statistic}` does see it (peak in 1/2 runs). No measured signal moved '
        'beyond noise (largest: `q` 2 x its level).')
    na = [_run(classes={'obs_q': 'n/a'})]
    assert explain.evidence_text('ours_misses', explain.evidence(na, ('obs_q',))) == \
        'ours: not evaluated on these signals (the variant lacks a stream it needs).'


def test_render_prints_a_missing_figure_as_a_dash() -> None:
    assert render('{ratio:.2f} of {n} runs, `{signal}`', {'ratio': None, 'n': 3,
                                                         'signal': 'q'}) == '- of 3 runs, `q`'


# ----------------------------------------------------------------------------- the data file
def test_shipped_texts_name_every_reason_in_a_rule() -> None:
    texts = explain.curated_texts()
    named = {r.reason for rules in texts.rules.values() for r in rules}
    assert named == set(texts.reasons)
    assert set(texts.evidence) == set(explain.EVIDENCE_SENTENCES)


def _broken(doc: dict, path: tuple, value=None, delete: bool = False) -> dict:
    doc = copy.deepcopy(doc)
    node = doc
    for k in path[:-1]:
        node = node[k]
    if delete:
        del node[path[-1]]
    elif callable(value):
        node[path[-1]] = value(node[path[-1]])
    else:
        node[path[-1]] = value
    return doc


@pytest.mark.parametrize('path, value, delete, message', [
    (('colour',), 'red', False, "unknown key 'colour'"),
    (('reasons', 'iso_quiet', 'txt'), 'x', False, "reasons.iso_quiet: unknown key 'txt'"),
    (('reasons', 'iso_quiet', 'text'), None, True, "reasons.iso_quiet: missing key 'text'"),
    (('reasons', 'iso_quiet', 'text'), 5, False, 'reasons.iso_quiet.text: expected a text'),
    (('reasons', 'reorder', 'text'), lambda t: t + ' {window_ms}', False,
     'reasons.reorder.text: no code fills the placeholder {window_ms}'),
    (('reasons', 'iso_quiet', 'text'), lambda t: t + ' {tau_j_change_nm:.3g}', False,
     'no code fills the placeholder {tau_j_change_nm}'),
    (('reasons', 'tau_j_small', 'fallback'), lambda t: t + ' {tau_j_change_nm}', False,
     'reasons.tau_j_small.fallback: no code fills the placeholder {tau_j_change_nm}'),
    (('reasons', 'generic_unobservable', 'text'), '`{signal:.2f}`', False,
     "{signal:.2f}: Unknown format code 'f'"),
    (('reasons', 'reorder', 'text'), '{margin!r}', False, 'no conversion'),
    (('reasons', 'reorder', 'text'), '{margin.real}', False, 'is not a field name'),
    (('reasons', 'reorder', 'text'), 'a {margin', False, 'reasons.reorder.text'),
    (('reasons', 'iso_quiet', 'fields'), 'tau_change', False, "unknown field set 'tau_change'"),
    (('reasons', 'iso_quiet', 'fallback'), 'x', False, 'a fallback needs a field set'),
    (('reasons', 'orphan'), {'text': 'no rule names me'}, False,
     'reasons.orphan: no rule names this reason'),
    (('evidence', 'missed'), None, True, "evidence: missing key 'missed'"),
    (('evidence', 'extra'), 'x', False, "evidence: unknown key 'extra'"),
    (('evidence', 'missed'), lambda t: t + ' {K}', False, 'evidence.missed: no code fills'),
    (('rules', 'undetected', 0, 'reason'), 'tau_small', False, "unknown reason 'tau_small'"),
    (('rules', 'unobservable', 0, 'kinds'), 'msg_reoder', False, "'msg_reoder' matches none"),
    (('rules', 'thesis_cells', 0, 'columns'), 'tau_j', False, "'tau_j' matches none"),
    (('rules', 'thesis_cells', 0, 'status'), 'ours_miss', False, "'ours_miss' matches none"),
    (('rules', 'thesis_cells', 0, 'tables'), 6.3, False, 'expected a pattern text'),
    (('rules', 'unobservable', 0, 'tables'), '5.2', False,
     "rules.unobservable[0]: unknown key 'tables'"),
    (('rules', 'undetected'), [], False, 'rules.undetected: expected a list of rules'),
])
def test_a_broken_texts_file_is_refused_with_its_place(shipped, path, value, delete,
                                                       message) -> None:
    with pytest.raises(ExplanationsError, match=re.escape(message)):
        check_texts(_broken(shipped, path, value, delete), explain.vocabulary())


def test_an_unreadable_texts_file_names_the_file(tmp_path) -> None:
    bad = tmp_path / 'explanations.yaml'
    bad.write_text('reasons: [unclosed\n')
    with pytest.raises(ExplanationsError, match=re.escape(f'{bad}: not valid YAML')):
        load_texts(bad, explain.vocabulary())
    with pytest.raises(ExplanationsError, match='cannot read the texts'):
        load_texts(tmp_path / 'absent.yaml', explain.vocabulary())


@pytest.fixture()
def fresh_texts():
    explain.curated_texts.cache_clear()
    yield
    explain.curated_texts.cache_clear()


def test_campaign_report_exits_2_on_a_broken_texts_file(shipped, tmp_path, monkeypatch,
                                                        capsys, fresh_texts) -> None:
    bad = tmp_path / 'explanations.yaml'
    bad.write_text(yaml.safe_dump(_broken(shipped, ('reasons', 'reorder', 'text'),
                                          lambda t: t + ' {window_ms}')))
    monkeypatch.setattr(explain, 'texts_path', lambda: bad)
    run = dict(_run('msg_reorder', 'link_encoder', signals={}, observable=False),
               id='reorder', status='ok', verdict='', false_flags={'count': 0})
    (tmp_path / 'summaries.jsonl').write_text(json.dumps(run) + '\n')
    assert campaign_report([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f'campaign_report: error: {bad}: reasons.reorder.text: no code fills '
                          'the placeholder {window_ms}')
    assert 'Traceback' not in err and not (tmp_path / 'report.md').exists()
