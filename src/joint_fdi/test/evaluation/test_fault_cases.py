"""The fault cases: one valid row per catalogue kind, thesis Table 6.2, software faults."""
from __future__ import annotations

import numpy as np
import pytest

from joint_faults.catalogue import KINDS, make_spec
from joint_fdi.core.signals import IN_IQ, IN_Q, IN_THETA_M, N_IN
from joint_fdi.evaluation.fault_cases import (
    PROTOTYPE_ROWS, SOFTWARE_KINDS, FaultCaseError, apply_software_fault, catalogue_cases,
    prototype_cases,
)

T = np.arange(3000) * 1e-3          # 3 s at 1 kHz
ONSET = 1.5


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
    # one thesis mark per column of Tables 6.3 (4 limit checks), 6.4 (5 observers), 6.5 (4
    # parity equations): X detected, * short peak, - not
    for _, _, lim, obs, par in PROTOTYPE_ROWS:
        assert (len(lim), len(obs), len(par)) == (4, 5, 4)
        assert set(lim + obs + par) <= set('X*-')
    assert PROTOTYPE_ROWS[0] == ('shutdown q', ('software_zero', 'q'), '*---', '--XXX', '*-XX')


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
    with pytest.raises(FaultCaseError, match='acts on one of'):
        apply_software_fault(T, u, 'software_gain', 'i1', 2.0, ONSET)
    with pytest.raises(FaultCaseError, match='finite magnitude'):
        apply_software_fault(T, u, 'software_offset', 'q', None, ONSET)
    with pytest.raises(FaultCaseError, match='unknown software fault'):
        apply_software_fault(T, u, 'software_drift', 'q', 1.0, ONSET)
