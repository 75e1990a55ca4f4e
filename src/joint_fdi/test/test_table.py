"""The detection-table generator: classification (closed form), coverage, a few real runs."""
from __future__ import annotations

import numpy as np
import pytest
from joint_faults.catalogue import KINDS, make_spec
from joint_fdi.signals import IN_IQ, IN_Q, IN_THETA_M, N_IN
from joint_fdi.table import (
    MARK_END,
    MARK_START,
    NONE,
    PEAK,
    PROTOTYPE_INPUTS,
    PROTOTYPE_ROWS,
    SOFTWARE_KINDS,
    STEADY,
    Case,
    TableError,
    apply_software_fault,
    catalogue_cases,
    classify,
    main,
    markdown,
    prototype_cases,
    replace_between_markers,
    run_case,
)

DT = 1e-3
T = np.arange(3000) * DT          # 3 s at 1 kHz
ONSET = 1.5


def _flags(*windows: tuple[float, float]) -> np.ndarray:
    f = np.zeros(T.size, dtype=bool)
    for a, b in windows:
        f[int(round(a / DT)):int(round(b / DT))] = True
    return f


@pytest.mark.parametrize('windows, mark', [
    ((), NONE),
    (((0.5, 1.4),), NONE),                         # before the onset only
    (((1.6, 1.65),), PEAK),                        # 50 ms burst
    (((1.6, 1.699),), PEAK),                       # 99 ms: below 0.1 s total, span < 0.2 s
    (((1.6, 1.7),), STEADY),                       # 100 ms in total
    (((1.6, 1.61), (1.75, 1.76)), PEAK),           # spans 0.16 s, 20 ms in total
    (((1.6, 1.61), (1.79, 1.80)), STEADY),         # spans 0.2 s
    (((1.6, 1.61), (2.5, 2.51)), STEADY),          # flags again 0.9 s later: not a single peak
    (((1.0, 1.55),), PEAK),                        # only 50 ms of it after the onset
    (((2.0, 3.0),), STEADY),                       # to the end
    (((2.99, 3.0),), PEAK),                        # last sample only
])
def test_classify_closed_form(windows, mark) -> None:
    assert classify(_flags(*windows), T, ONSET) == mark


def test_classify_window_end_and_thresholds() -> None:
    f = _flags((2.0, 3.0))
    assert classify(f, T, ONSET, end_s=1.9) == NONE
    assert classify(f, T, ONSET, end_s=2.05) == PEAK
    assert classify(_flags((1.6, 1.65)), T, ONSET, steady_total_s=0.05) == STEADY
    with pytest.raises(TableError):
        classify(np.zeros(5, bool), T, ONSET)
    with pytest.raises(TableError):
        classify(np.zeros(1, bool), T[:1], ONSET)


def test_every_catalogue_kind_has_a_valid_row() -> None:
    cases = catalogue_cases()
    assert {c.kind for c in cases} == set(KINDS)
    for c in cases:
        make_spec(c.spec(1.5))                     # raises FaultError if invalid
    targets = {(c.kind, c.target) for c in cases}
    for kind in ('sensor_gain', 'sensor_offset', 'sensor_zero', 'sensor_noise'):
        for s in ('q', 'theta_m', 'tau_j', 'i1'):
            assert (kind, s) in targets
    for kind in ('msg_drop', 'msg_delay', 'msg_stale', 'msg_reorder', 'cable_break'):
        assert {(kind, 'motor_encoder'), (kind, 'link_encoder')} <= targets
    assert len({(c.kind, c.target) for c in cases}) == len(cases)


def test_prototype_rows_follow_thesis_table_6_2() -> None:
    cases = prototype_cases()
    assert len(cases) == len(PROTOTYPE_ROWS) == 16
    # Table 6.2: shutdown / amplify / offset of the four signals in software, unplug of the
    # three sensors and the friction gain in hardware
    soft = {(c.kind, c.target) for c in cases if c.kind in SOFTWARE_KINDS}
    assert soft == {(k, s) for k in SOFTWARE_KINDS for s in ('q', 'theta_m', 'tau_j', 'i_q')}
    hard = {(c.kind, c.target) for c in cases if c.kind not in SOFTWARE_KINDS}
    assert hard == {('cable_break', 'link_encoder'), ('cable_break', 'motor_encoder'),
                    ('cable_break', 'joint_torque'), ('friction_gain', 'motor')}
    by = {c.label: c for c in cases}
    assert by['amplify i_q'].magnitude == 1.5 and by['offset i_q'].magnitude == 0.5
    assert by['offset q'].magnitude == 0.02 and by['shutdown tau_J'].magnitude is None
    for _, _, lim, obs, par in PROTOTYPE_ROWS:
        assert len(lim) == 4 and len(obs) == 5 and len(par) == 4


def test_software_fault_acts_from_the_onset_on_one_input() -> None:
    u = np.tile(np.arange(1.0, 1.0 + N_IN), (T.size, 1))
    before = u.copy()
    apply_software_fault(T, u, 'software_gain', 'i_q', 3.0, ONSET)
    after = T >= ONSET
    np.testing.assert_array_equal(u[~after], before[~after])
    np.testing.assert_array_equal(u[after, IN_IQ], 3.0 * before[after, IN_IQ])
    others = [i for i in range(N_IN) if i != IN_IQ]
    np.testing.assert_array_equal(u[:, others], before[:, others])
    apply_software_fault(T, u, 'software_offset', 'theta_m', 0.3, ONSET)
    np.testing.assert_allclose(u[after, IN_THETA_M], before[after, IN_THETA_M] + 0.3)
    apply_software_fault(T, u, 'software_zero', 'q', None, ONSET)
    assert not u[after, IN_Q].any() and (u[~after, IN_Q] == before[~after, IN_Q]).all()
    with pytest.raises(TableError, match='acts on one of'):
        apply_software_fault(T, u, 'software_gain', 'i1', 2.0, ONSET)
    with pytest.raises(TableError, match='finite magnitude'):
        apply_software_fault(T, u, 'software_offset', 'q', None, ONSET)
    with pytest.raises(TableError, match='unknown software fault'):
        apply_software_fault(T, u, 'software_drift', 'q', 1.0, ONSET)


@pytest.fixture(scope='module')
def real() -> dict:
    cases = {'offset_q': Case('sensor_offset q', 'sensor_offset', 'q', 0.02, 'rad'),
             'zero_i1': Case('sensor_zero i1', 'sensor_zero', 'i1', None, '-'),
             'unplug_q': Case('unplug q', 'cable_break', 'link_encoder', None, '-')}
    out = {k: run_case(c) for k, c in cases.items()}
    out['iq_gain'] = run_case(Case('amplify i_q', 'software_gain', 'i_q', 3.0, '-'),
                              trajectory='prototype', inputs=PROTOTYPE_INPUTS)
    return out


def test_real_pipeline_marks(real) -> None:
    m = real['offset_q'].marks
    assert m['obs_q'] == STEADY                    # thesis Table 5.3: q^ sees every fault of q
    assert m['par_iso_q'] == NONE                  # isolating q: quiet for faults of q
    assert real['offset_q'].comm == NONE
    assert real['offset_q'].verdict == 'link_encoder'
    z = real['zero_i1'].marks
    assert z['lim_i_sum'] == STEADY                # thesis Table 5.2: sum of line currents
    assert z['obs_q'] == NONE
    u = real['unplug_q']
    assert u.comm.startswith('link_encoder 100')
    assert u.marks['obs_q'] == NONE and u.marks['lim_dq'] == NONE    # not evaluated
    g = real['iq_gain'].marks
    assert g['lim_i1'] == 'n/a' and g['obs_i1'] == 'n/a'
    assert g['obs_tau_cmd'] == 'n/a'
    assert g['obs_q'] == NONE                      # i_q does not enter q^
    assert g['par_none'] in (STEADY, PEAK)         # thesis Table 6.5: amplify i_q


def test_markdown_and_readme_markers(real, tmp_path) -> None:
    full = [real['offset_q'], real['zero_i1'], real['unplug_q']]
    proto = [real['iq_gain']]
    proto[0].case = next(c for c in prototype_cases() if c.label == 'amplify i_q')
    md = markdown(full, proto)
    for title in ('Table A', 'Table B', 'Table C', 'Table D', 'Table E1', 'Table E2',
                  'Table E3'):
        assert f'**{title}' in md
    assert '| `sensor_offset` | `q` | 0.02 rad |' in md
    text = f'intro\n{MARK_START}\nold\n{MARK_END}\noutro\n'
    new = replace_between_markers(text, md)
    assert new.startswith(f'intro\n{MARK_START}\n') and new.endswith(f'{MARK_END}\noutro\n')
    assert '\nold\n' not in new and md in new
    assert replace_between_markers(new, 'x\n') == f'intro\n{MARK_START}\nx\n{MARK_END}\noutro\n'
    with pytest.raises(TableError, match='fdi-table:start'):
        replace_between_markers('no markers', md)


def test_cli_without_markers_exits_2_and_leaves_readme(tmp_path, capsys) -> None:
    readme = tmp_path / 'README.md'
    readme.write_text('# title\n')
    assert main(['--readme', str(readme)]) == 2
    assert MARK_START in capsys.readouterr().err
    assert readme.read_text() == '# title\n'
    assert main(['--jobs', '0']) == 2


# ----------------------------------------------------------------------------- thesis tables
def test_thesis_tables_5_2_and_5_3_transcribed() -> None:
    from joint_fdi.thesis_tables import THESIS_5_2, THESIS_5_3, row_name
    # Table 5.2: dq detects noise gain, amplification, offset, shutdown of q -- not its hold
    for kind in ('sensor_noise', 'sensor_gain', 'sensor_offset', 'sensor_zero'):
        assert THESIS_5_2[(kind, 'q')]['dq'] == STEADY
        assert THESIS_5_2[(kind, 'theta_m')]['dtheta_m'] == STEADY
        assert THESIS_5_2[(kind, 'q')]['dtheta_m'] == NONE
    assert THESIS_5_2[('sensor_hold', 'q')]['dq'] == NONE
    assert THESIS_5_2[('link_blocked', 'link')]['tau_J'] == STEADY
    assert all(m['i_line'] == NONE for m in THESIS_5_2.values())        # no reliable detection
    assert {k for k, m in THESIS_5_2.items() if m['sum i_line'] == STEADY} == {
        (k, 'i1') for k in ('sensor_gain', 'sensor_offset', 'sensor_noise', 'sensor_hold',
                            'sensor_zero')}
    # Table 5.3: tau_m, tau_f nothing; q^ every fault of both position sensors, no tau_J fault
    assert all(m['tau_m'] == NONE and m['tau_f'] == NONE for m in THESIS_5_3.values())
    for kind in ('sensor_hold', 'encoder_skip', 'encoder_line_loss'):
        assert THESIS_5_3[(kind, 'theta_m')]['q'] == STEADY
        assert THESIS_5_3[(kind, 'q')]['tau_D'] == STEADY
    assert all(THESIS_5_3[(k, 'tau_j')][c] == NONE for k in ('sensor_gain', 'sensor_offset')
               for c in THESIS_5_3[(k, 'tau_j')])
    assert THESIS_5_3[('gear_break', 'gear')]['tau_D'] == STEADY
    assert THESIS_5_3[('gear_break', 'gear')]['q'] == NONE
    assert THESIS_5_3[('switch_open', '*')]['i_line'] == STEADY
    assert THESIS_5_3[('phase_short', '*')]['i_line'] == STEADY
    assert THESIS_5_3[('friction_gain', 'motor')]['i_line'] == NONE
    assert row_name(('switch_open', 's4')) == 'inverter: single open'
    assert row_name(('sensor_drift', 'q')) == ''                      # not simulated there


def test_thesis_tables_6_3_to_6_5_follow_the_rows() -> None:
    from joint_fdi.thesis_tables import THESIS_6_3, THESIS_6_4, THESIS_6_5, TABLES, row_name
    assert THESIS_6_3[('cable_break', 'joint_torque')] == {'dq': NONE, 'dtheta_m': NONE,
                                                           'tau_J': STEADY, 'i_q': NONE}
    assert THESIS_6_4[('software_gain', 'q')]['tau_ext'] == PEAK
    assert THESIS_6_4[('cable_break', 'motor_encoder')]['tau_D'] == PEAK
    assert THESIS_6_5[('software_gain', 'i_q')] == dict.fromkeys(
        ('no isolation', 'isolating q', 'isolating theta_m', 'isolating tau_J'), STEADY)
    assert THESIS_6_5[('cable_break', 'link_encoder')]['no isolation'] == NONE
    assert row_name(('software_offset', 'theta_m')) == 'offset theta_m'
    for table in TABLES:
        assert set(table.marks) >= ({r[1] for r in PROTOTYPE_ROWS}
                                    if table.variant == 'prototype' else set())
        for marks in table.marks.values():
            assert set(marks) == {c for c, _ in table.columns}
            assert set(marks.values()) <= {STEADY, PEAK, NONE}
        for _, names in table.columns:
            from joint_fdi.signals import RESIDUAL_NAMES
            assert set(names) <= set(RESIDUAL_NAMES)


@pytest.mark.parametrize('ours, thesis, binary, status', [
    (STEADY, STEADY, True, 'agree'), (PEAK, STEADY, True, 'agree'),
    (PEAK, STEADY, False, 'partial'), (NONE, NONE, False, 'agree'),
    (STEADY, NONE, True, 'ours_detects'), (NONE, PEAK, False, 'ours_misses')])
def test_thesis_compare(ours, thesis, binary, status) -> None:
    from joint_fdi.thesis_tables import compare
    assert compare(ours, thesis, binary) == status
