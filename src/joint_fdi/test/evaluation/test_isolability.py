"""Structural isolability of the components and the sensor advice, against the physics.

The references follow from which relations each fault enters (counted by hand), not from the
toolbox's output.
"""
from __future__ import annotations

import pytest

from joint_fdi.evaluation import isolability as iso
from joint_fdi.evaluation import structural_model as sm

PROTO_LOOP = ('current_sensor', 'current_sensor_1', 'current_sensor_2', 'current_sensor_3',
              'inverter_motor', 'mechanics')


def test_a_component_is_never_isolable_from_itself():
    for v in ('full', 'prototype'):
        r = iso.isolability(v)
        assert all(r.not_isolable[i][i] for i in range(len(r.components)))
        # the classes partition the components
        flat = [c for cls in r.classes for c in cls]
        assert sorted(flat) == sorted(r.components)


def test_every_signal_isolates_every_component_but_two_pairs():
    """With every signal each component has a relation of its own, with two exceptions.

    - The motor side's mechanical faults (a blocked motor, its friction, a bearing, a torque
      ripple) move only the tests through the motor balance and the motor's torque, and a
      winding fault enters the torque equation too -- so they cannot be told from a winding
      fault.  A winding fault also moves the voltage equations, which no mechanical fault
      enters: the reverse holds.
    - A current leaving the delta at a terminal (between the sensor and the motor) and an ADC
      error of that line's reading enter every relation as their sum: a current sensor and
      the inverter / motor cannot be told apart, both ways.
    """
    r = iso.isolability('full')
    assert not r.undetectable
    currents = ('current_sensor_1', 'current_sensor_2', 'current_sensor_3')
    for c in r.components:
        want = {'mechanics': ('inverter_motor', 'mechanics'),
                'inverter_motor': (*currents, 'inverter_motor')}.get(
            c, (c, 'inverter_motor') if c in currents else (c,))
        assert r.ambiguity(c) == want, c
    assert (*currents, 'inverter_motor') in r.classes
    assert [cls for cls in r.classes if len(cls) > 1] == [(*currents, 'inverter_motor')]
    side = set(r.confused_faults('inverter_motor'))
    assert side == {('side_current', t) for t in 'abc'}


def test_the_prototype_confuses_what_only_the_motor_balance_sees():
    """On q, theta_m, tau_J and i_q the drive's i_q (and the ADCs it is computed from), the
    windings and the mechanics' motor-side faults all enter only the motor-side balance
    ``k_m i_q = ...`` (the one relation holding i_q): one class.  The encoders and the torque
    sensor each break their own pair of the three relations (spring, link and motor balance)."""
    r = iso.isolability('prototype')
    assert PROTO_LOOP in r.classes
    for c in ('link_encoder', 'motor_encoder', 'torque_sensor'):
        assert r.ambiguity(c) == (c,) and (c,) in r.classes
    for c in PROTO_LOOP:
        assert r.ambiguity(c) == PROTO_LOOP
    # the drive's faults are not detectable on these four signals at all
    comps = {sm.fault_name(*f) for f in r.undetectable}
    assert 'f_inverter_shutdown_inverter' in comps and 'f_bus_drop_bus' in comps
    assert 'bus_voltage_sensor' not in r.components and 'power_source' not in r.components


def test_line_currents_take_the_current_sensors_out_of_the_prototypes_class():
    """The drive's i_q is the Park transform of the line currents it measures: logged, they
    give each current sensor its own relation (shared only with a side current on that line);
    the windings and the mechanics still share the motor balance without the phase voltages
    (the duties and the bus are not logged)."""
    advice = dict(iso.sensor_advice('prototype'))
    got = {c: after[0] for c, _before, after in advice[('line_currents',)]}
    for k in ('current_sensor_1', 'current_sensor_2', 'current_sensor_3'):
        assert got[k] == (k, 'inverter_motor')         # a side current on that line
    assert got['inverter_motor'] == ('current_sensor_1', 'current_sensor_2', 'current_sensor_3',
                                     'inverter_motor', 'mechanics')
    # the bus voltage alone adds a relation of the bus only, which no prototype fault enters
    assert advice[('u_dc',)] == []
    # candidates the variant already has are not offered
    assert ('line_currents',) not in dict(iso.sensor_advice('full'))


def test_a_motor_torque_sensor_leaves_only_the_ripple_with_the_windings():
    """Measured, the motor's torque makes the motor balance a test without the torque
    equation: a blocked motor, its friction and a bearing no longer look like a winding fault.
    The ripple lies in the torque equation itself, which the windings enter too."""
    base = iso.isolability('full')
    assert len(base.confused_faults('mechanics')) == 4
    (shrunk,) = dict(iso.sensor_advice('full'))[('motor_torque',)]
    comp, (amb0, conf0), (amb1, conf1) = shrunk
    assert comp == 'mechanics' and amb0 == amb1 == ('inverter_motor', 'mechanics')
    assert len(conf0) == 4 and conf1 == (('torque_ripple', 'motor'),)
    assert dict(iso.sensor_advice('full'))[('link_velocity',)] == []


def test_a_new_sensor_comes_with_a_fault_of_its_own():
    known = tuple(sorted(sm.known_signals(('q', 'theta_m', 'tau_j', 'i_q'))))
    st = sm.analyse(known, with_isolability=True, added=('wq',))
    n = len(st.faults)
    assert len(st.isolable) == n + 1      # the added sensor's fault after the catalogue's
    with pytest.raises(sm.StructuralModelError, match="cannot add a sensor on 'y_q'"):
        sm.diagnosis_model(known, added=('y_q',))


def test_bad_variants_and_sensors_are_refused_by_name(capsys, tmp_path):
    with pytest.raises(iso.IsolabilityError, match="unknown variant 'half'"):
        iso.isolability('half')
    with pytest.raises(iso.IsolabilityError, match="unknown candidate sensor 'lidar'"):
        iso.isolability('full', ('lidar',))
    with pytest.raises(iso.IsolabilityError, match="'power_source' is no component"):
        iso.isolability('prototype').ambiguity('power_source')
    assert iso.main(['--variants', 'full,half', '--out', str(tmp_path / 'x')]) == 2
    assert "unknown variant 'half'" in capsys.readouterr().err
    assert not (tmp_path / 'x').exists()


def test_the_report_is_written(tmp_path):
    assert iso.main(['--variants', 'prototype', '--out', str(tmp_path)]) == 0
    text = (tmp_path / 'isolability.md').read_text()
    assert '## prototype (q, theta_m, tau_j, i_q)' in text
    assert '| line_currents | current_sensor:' in text
    assert 'mechanics: {' + ', '.join(PROTO_LOOP) + '}' in text


def test_the_shipped_ambiguity_table_is_the_toolboxs():
    """``config/fdi_isolability.yaml`` (what the core widens its verdicts with) is what a fresh
    analysis of the declared model gives: regenerate it with ``fdi_isolability --config``."""
    import yaml

    from joint_fdi.core.isolation import load_ambiguity
    shipped = load_ambiguity()
    fresh = yaml.safe_load(iso.config_text())
    from joint_fdi.core.isolation import AmbiguityTable
    assert AmbiguityTable.from_dict(fresh) == shipped
    # the variants' groups are the recordings': the prototype's four streams
    assert shipped.signal_sets['prototype'][0] == ('link_encoder', 'motor_encoder',
                                                   'joint_torque', 'i_q')


def test_the_config_is_written_and_a_bad_path_is_refused(tmp_path, capsys):
    out = tmp_path / 'amb.yaml'
    assert iso.main(['--config', str(out)]) == 0
    assert out.read_text() == iso.config_text()
    assert iso.main(['--config', str(tmp_path / 'no' / 'such' / 'x.yaml')]) == 2
    assert 'cannot write' in capsys.readouterr().err


def test_every_residual_is_a_test_of_the_model():
    """Each model-based residual's equations over-determine their unknowns (redundancy >= 1)
    and hold an MSO set: it is a test of the declared model, not an estimate."""
    from joint_fdi.evaluation.residual_structure import residual_structure
    for v in ('full', 'prototype'):
        rs = residual_structure(v)
        assert rs.residuals and all(r >= 1 for r in rs.redundancy), v
        assert all(m >= 1 for m in rs.n_mso), v
        assert not rs.unseen, v          # every fault the model detects moves some residual
    full = residual_structure('full')
    sens = dict(zip(full.residuals, full.sensitive))
    # the spring relation sees the torque sensor and the gear, not a load on the link
    assert ('sensor_offset', 'tau_j') in sens['obs_q'] and ('gear_break', 'gear') in sens['obs_q']
    assert ('link_blocked', 'link') not in sens['obs_q']
    # the parity equation with tau_J replaced is blind to the torque sensor (5.54)
    assert ('sensor_offset', 'tau_j') not in sens['par_iso_tau_j']
    assert ('sensor_offset', 'q') not in sens['par_iso_q']


def test_the_residuals_reach_what_the_model_allows_but_the_named_gaps():
    """The FDI's residual set against the model: the component pairs the model tells apart and
    the residuals do not are exactly the ones with a named missing test (the link-side balance
    with q, theta_m or tau_J replaced; the observer on the nominal bus; the drive's i_q against
    the line currents; the command and current checks without the motor encoder's angle)."""
    from joint_fdi.evaluation.residual_structure import MISSING_TESTS, residual_structure
    for v in ('full', 'prototype'):
        rs = residual_structure(v)
        assert set(rs.missing) == set(MISSING_TESTS[v]), v
        base = iso.isolability(v)
        # never finer than the model: every pair the model confuses, the residuals confuse
        for a in base.components:
            for b in base.components:
                if base.not_isolable[base.components.index(a)][base.components.index(b)]:
                    assert rs.not_isolable[rs.components.index(a)][rs.components.index(b)]
    assert 'torque-sensor fault does not' in MISSING_TESTS['full'][('mechanics', 'torque_sensor')]
