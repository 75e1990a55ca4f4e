"""The structural model of the joint: coverage of the catalogue, and detectability by sensor set.

The references are counted by hand from the physics (which relations the known signals give),
not read off the toolbox.
"""
from __future__ import annotations

import pytest

from joint_fdi.evaluation import structural_model as sm
from joint_fdi.evaluation.campaign.scenarios import VARIANTS
from joint_fdi.evaluation.report.scenario_summary import observable, structurally_detectable

PROTOTYPE = VARIANTS['prototype']


def _known(inputs):
    return tuple(sorted(sm.known_signals(inputs)))


def test_every_catalogue_fault_has_equations_or_is_a_comm_fault() -> None:
    from joint_faults.catalogue import KINDS
    from joint_fdi.evaluation.fault_cases import SOFTWARE_KINDS, SOFTWARE_TARGETS
    for kind in KINDS.values():
        for target in kind.targets:
            eqs = sm.fault_equations(kind.name, target)
            if kind.acts_in == 'comm':
                assert eqs is None, kind.name
            else:
                assert eqs and set(eqs) <= set(sm.EQUATIONS), (kind.name, target)
    for kind in SOFTWARE_KINDS:
        for target in SOFTWARE_TARGETS:
            assert set(sm.fault_equations(kind, target)) <= set(sm.EQUATIONS)
    n = sum(len(k.targets) for k in KINDS.values() if k.acts_in != 'comm')
    assert len(sm.catalogue_faults()) == n + len(SOFTWARE_KINDS) * len(SOFTWARE_TARGETS)


def test_unknown_faults_and_inputs_are_refused_by_name() -> None:
    with pytest.raises(sm.StructuralModelError, match="unknown fault kind 'sensor_melt'"):
        sm.fault_equations('sensor_melt', 'q')
    with pytest.raises(sm.StructuralModelError, match="no target 'x'"):
        sm.fault_equations('sensor_gain', 'x')
    with pytest.raises(sm.StructuralModelError, match="unknown FDI input 'speed'"):
        sm.known_signals(('q', 'speed'))


def test_redundancy_counted_from_the_physics() -> None:
    """Prototype (q, theta_m, tau_J, i_q): the spring, the link balance and the motor balance
    (with k_m i_q) -- three relations.  Every signal adds: the three line currents of two dq
    currents (1), the drive's i_q against them (1), the voltage equations in d and q with the
    duties and the bus known (2), the bus against its reading (1), the current loop against
    the command (1): nine."""
    assert sm.redundancy(_known(PROTOTYPE)) == 3
    assert sm.redundancy(_known(None)) == 9
    # without the torque sensor the spring and the two balances share tau_J as an unknown
    assert sm.redundancy(_known(('q', 'theta_m', 'i_q'))) == 2


def test_every_fault_is_detectable_with_every_signal() -> None:
    st = sm.analyse(_known(None))
    assert st.undetectable() == ()
    assert set(st.over_determined) == set(sm.EQUATIONS) | {
        f'{d} = d/dt {x}' for d, x in sm.DERIVATIVES}


def test_the_prototype_signals_cannot_see_the_drive() -> None:
    st = sm.analyse(_known(PROTOTYPE))
    und = set(st.undetectable())
    drive = {f for f in st.faults if f[0].startswith(('switch_', 'balanced_', 'bus_', 'command_'))
             or f[0] == 'inverter_shutdown' or f[1] == 'u_dc'}
    assert und == drive
    # what the four signals do see: the sensors, the drive's current ADCs (its i_q), a current
    # leaving the delta, the windings (the torque per current), the mechanics
    for f in (('sensor_offset', 'tau_j'), ('sensor_gain', 'q'), ('encoder_skip', 'theta_m'),
              ('sensor_offset', 'i1'), ('current_burned', 'i2'), ('side_current', 'a'),
              ('phase_break', 'ab'), ('winding_short', 'bc'), ('torque_ripple', 'motor'),
              ('gear_break', 'gear'), ('friction_gain', 'link'), ('software_gain', 'i_q')):
        assert st.detectable[f], f


def test_without_the_torque_sensor_its_faults_leave_the_model() -> None:
    st = sm.analyse(_known(('q', 'theta_m', 'i_q')))
    assert not st.detectable[('sensor_offset', 'tau_j')]
    assert st.detectable[('sensor_offset', 'q')]
    assert sm.detectable('msg_drop', 'link_encoder', None) is None


def _summary(kind, target, variant, moved=True):
    return {'scenario': {'fault': {'kind': kind, 'target': target}, 'variant': variant},
            'observability': {'observable': moved}}


def test_observable_needs_a_moved_signal_and_a_detectable_structure() -> None:
    assert observable(_summary('switch_open', 's1', 'full')) is True
    assert observable(_summary('switch_open', 's1', 'prototype')) is False
    assert structurally_detectable(_summary('switch_open', 's1', 'prototype')) is False
    assert observable(_summary('sensor_offset', 'tau_j', 'prototype')) is True
    assert observable(_summary('sensor_offset', 'tau_j', 'prototype', moved=False)) is False
    # outside the model (comm) or an unknown variant: the signals decide
    assert observable(_summary('msg_drop', 'link_encoder', 'prototype')) is True
    assert structurally_detectable(_summary('sensor_offset', 'q', 'other')) is None
    assert observable({'scenario': {}}) is None
