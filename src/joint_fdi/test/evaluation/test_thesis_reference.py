"""The thesis's detection tables as data: transcription, the tables' columns, the comparison."""
from __future__ import annotations

import pytest

from joint_fdi.core.signals import RESIDUAL_NAMES
from joint_fdi.evaluation.detection_tables import NONE, PEAK, STEADY
from joint_fdi.evaluation.fault_cases import PROTOTYPE_ROWS
from joint_fdi.evaluation.thesis_reference import (
    TABLES, THESIS_5_2, THESIS_5_3, THESIS_6_3, THESIS_6_4, THESIS_6_5, compare, row_name,
)


def test_thesis_tables_5_2_and_5_3_transcribed() -> None:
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
            assert set(names) <= set(RESIDUAL_NAMES)


@pytest.mark.parametrize('ours, thesis, binary, status', [
    (STEADY, STEADY, True, 'agree'), (PEAK, STEADY, True, 'agree'),
    (PEAK, STEADY, False, 'partial'), (NONE, NONE, False, 'agree'),
    (STEADY, NONE, True, 'ours_detects'), (NONE, PEAK, False, 'ours_misses')])
def test_thesis_compare(ours, thesis, binary, status) -> None:
    assert compare(ours, thesis, binary) == status
