"""The detection-table generator: classification (closed form), a few real runs, Markdown, CLI."""
from __future__ import annotations

import numpy as np
import pytest

from joint_fdi.evaluation.detection_tables import (
    MARK_END, MARK_START, NONE, PEAK, STEADY, TableError, classify, main, markdown,
    replace_between_markers, run_case,
)
from joint_fdi.evaluation.fault_cases import PROTOTYPE_INPUTS, Case, prototype_cases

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


def test_a_verdict_set_keeps_the_markdown_row_whole() -> None:
    """A set verdict 'a|b' is written {a, b}: a bare | would split the table's cell."""
    from joint_fdi.evaluation.detection_tables import CaseResult, _result_rows
    case = Case('sensor_hold u_dc', 'sensor_hold', 'u_dc', None, '-')
    res = CaseResult(case, marks={'lim_u_dc': '-'}, comm='-',
                     verdict='power_source|bus_voltage_sensor')
    row = _result_rows([res], ['lim_u_dc'])[0]
    assert row[-1] == '{power_source, bus_voltage_sensor}'
    assert not any('|' in cell for cell in row)
