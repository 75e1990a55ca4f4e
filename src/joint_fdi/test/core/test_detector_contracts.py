"""Contracts of the FDI core: availability, parameters, thresholds, isolation, independence."""
from __future__ import annotations

import numpy as np
import pytest

from joint_fdi.core.detector import FdiCore, FdiError
from joint_fdi.core.isolation import Isolator, members, suspect
from joint_fdi.core.params import FdiParameterError, dump_fdi_params, load_fdi_params
from joint_fdi.core.signals import (
    GROUP_NAMES, N_RES, PROTOTYPE_RESIDUALS, RESIDUAL_INDEX, RESIDUAL_NAMES, RESIDUALS,
    availability, labelled_name,
)
from joint_fdi.core.thresholds import ThresholdError, Thresholds, calibrate


def test_full_signal_set_runs_every_residual():
    av = availability(GROUP_NAMES)
    assert av.enabled == RESIDUAL_NAMES and not av.missing and av.current == 'line'


def test_prototype_variant_runs_on_iq_and_says_what_cannot_run():
    av = availability(('link_encoder', 'motor_encoder', 'joint_torque', 'i_q'))
    assert av.current == 'iq'
    # everything but the line-current, bus-voltage and command residuals (and their tests)
    lacking = {'line_currents', 'switching', 'bus_voltage', 'command'}
    expect = {r.name for r in RESIDUALS if r.name in PROTOTYPE_RESIDUALS
              and not lacking & set(r.needs)}
    assert set(av.enabled) == expect and 'obs_tau_cmd' not in expect
    assert {'obs_momentum', 'cusum_obs_q', 'glr_par_iso_tau_j'} <= expect
    assert av.missing['obs_i1'] == 'needs line_currents, switching'
    assert av.missing['par_iso_i2'] == 'needs line_currents'
    assert 'obs_tau_cmd' in av.missing and 'command' in av.missing['obs_tau_cmd']
    report = av.report()
    assert 'not evaluated: lim_i_sum: needs line_currents' in report


def test_encoders_only():
    av = availability(('link_encoder', 'motor_encoder'))
    assert set(av.enabled) == {'lim_dq', 'lim_dtheta_m', 'obs_tau_d'}
    with pytest.raises(FdiError, match='no residual can run'):
        FdiCore(load_fdi_params(), Thresholds(values=np.ones(N_RES)), ('switching',))
    with pytest.raises(ValueError, match='unknown signal group'):
        availability(('gyro',))


def test_labelled_names_carry_units():
    assert labelled_name(RESIDUALS[RESIDUAL_INDEX['obs_q']]) == 'obs_q_rad'
    assert labelled_name(RESIDUALS[RESIDUAL_INDEX['par_none']]) == 'par_none_nm'
    assert labelled_name(RESIDUALS[RESIDUAL_INDEX['est_k']]) == 'est_k_nm_per_rad'
    assert labelled_name(RESIDUALS[RESIDUAL_INDEX['est_n']]) == 'est_n'
    assert labelled_name(RESIDUALS[RESIDUAL_INDEX['lim_dq']]) == 'lim_dq_rad_s'


def test_parameters_round_trip_and_refuse_bad_values(tmp_path):
    fp = load_fdi_params()
    dump_fdi_params(fp, tmp_path / 'p.yaml')
    assert load_fdi_params(tmp_path / 'p.yaml') == fp
    for dotted, value, match in (
            ('model.gear_ratio', 0.0, 'gear_ratio'),
            ('model.resistance_ohm', -1.0, 'resistance_ohm'),
            ('processing.current_source', 'both', 'current_source'),
            ('processing.rls_forgetting', 1.5, 'rls_forgetting'),
            ('model.inductance_h', float('nan'), 'inductance_h'),
            ('model.mutual_inductance_h', 0.001, 'inductance_h - mutual')):
        with pytest.raises(FdiParameterError, match=match):
            load_fdi_params(overrides={dotted: value})
    with pytest.raises(FdiParameterError, match='unknown FDI parameter'):
        load_fdi_params(overrides={'model.colour': 1})
    with pytest.raises(FdiParameterError, match='cannot read'):
        load_fdi_params(tmp_path / 'absent.yaml')


def test_thresholds_round_trip_and_errors(tmp_path):
    runs = [np.vstack([np.full(N_RES, 1.0), np.full(N_RES, -2.0)]), np.full((3, N_RES), 0.5)]
    runs[1][:, 0] = np.nan
    runs[0][:, 0] = np.nan
    thr = calibrate(runs, margin=1.5, sources=['a', 'b'])
    assert np.isinf(thr.values[0])                          # never evaluated: never flags
    np.testing.assert_allclose(thr.values[1:], 3.0)         # 1.5 x max |r| = 1.5 x 2
    thr.save(tmp_path / 't.yaml')
    back = Thresholds.load(tmp_path / 't.yaml')
    np.testing.assert_array_equal(back.values, thr.values)
    assert back.sources == ('a', 'b')
    (tmp_path / 'bad.yaml').write_text('fdi_thresholds: {residuals: {obs_q: {threshold: -1}}}')
    with pytest.raises(ThresholdError, match='missing threshold|must be > 0'):
        Thresholds.load(tmp_path / 'bad.yaml')
    with pytest.raises(ThresholdError):
        calibrate([])
    f = thr.flags(np.array([np.nan] + [3.5] * (N_RES - 1)))
    assert not f[0] and f[1:].all()


def _flags(*names):
    f = [False] * N_RES
    for n in names:
        f[RESIDUAL_INDEX[n]] = True
    return tuple(f)


@pytest.mark.parametrize('names, expected', [
    ((), ''),
    (('lim_i_sum', 'obs_i2'), 'current_sensor_2'),
    (('lim_i_sum', 'par_none', 'par_iso_i1', 'par_iso_i2'), 'current_sensor_3'),
    (('lim_i_sum', 'obs_i1', 'obs_i2', 'obs_i3'), 'inverter_motor'),
    (('obs_q', 'par_none', 'par_iso_theta_m', 'par_iso_tau_j'), 'link_encoder'),
    (('obs_q', 'par_none', 'par_iso_q', 'par_iso_tau_j'), 'motor_encoder'),
    (('obs_q', 'par_none', 'par_iso_q', 'par_iso_theta_m'), 'torque_sensor'),
    # q^ alone: one of its three readings, or the spring / gear itself
    (('obs_q',), 'position_torque_sensors|mechanics'),
    (('lim_dq',), 'mechanics'),
    (('obs_i1', 'obs_i3'), 'inverter_motor'),
    (('obs_tau_cmd',), 'command'),       # currents consistent with the switching: the command
    (('obs_tau_cmd', 'obs_i2'), 'inverter_motor'),
    # the link balance alone: a load, or a reading it is computed from (the torque, the
    # velocities and q^ of its damping and inertia terms)
    (('obs_tau_ext', 'lim_tau_j'), 'mechanics|torque_sensor|link_encoder|motor_encoder'),
    (('obs_momentum',), 'mechanics|torque_sensor|link_encoder|motor_encoder'),
    (('chg_obs_momentum',), 'mechanics|torque_sensor|link_encoder|motor_encoder'),
    (('obs_tau_ext', 'par_none', 'par_iso_q', 'par_iso_tau_j'), 'mechanics'),
    # the bus out of band, the observer consistent: the bus, or a reading error it misses
    (('lim_u_dc',), 'power_source|bus_voltage_sensor'),
    (('lim_u_dc', 'obs_i1', 'obs_i2', 'obs_i3'), 'bus_voltage_sensor'),
    (('cusum_obs_q', 'par_none', 'par_iso_q', 'par_iso_theta_m'), 'torque_sensor'),
    (('glr_lim_i_sum', 'cusum_obs_i2'), 'current_sensor_2'),
    # the sum flags with two observer residuals and no parity pattern: the first of them
    (('lim_i_sum', 'obs_i1', 'obs_i3'), 'current_sensor_1'),
    # the sum alone: one of its readings, or a current leaving the delta
    (('lim_i_sum',), 'current_sensor_1|current_sensor_2|current_sensor_3|inverter_motor'),
    # the observer takes the rotor angle from theta_m: with q^ and the motor-side balance
    # failing but 5.49 (theta_m replaced) quiet, the motor encoder; with 5.49 too, the drive
    (('obs_i1', 'obs_i2', 'obs_q', 'par_none'), 'motor_encoder'),
    (('obs_i1', 'obs_i2', 'obs_q', 'par_none', 'par_iso_theta_m'), 'inverter_motor'),
    # q^ with the motor speed out of range but not the link's: the motor encoder jumped
    (('obs_q', 'lim_dtheta_m'), 'motor_encoder'),
    (('lim_dtheta_m',), 'mechanics'),
    # only the estimators of K and N: they fit the spring relation with all three readings
    (('est_n_rls',), 'position_torque_sensors|mechanics'),
    (('glr_est_n_rls',), 'position_torque_sensors|mechanics'),
    (('est_k_rls',), 'position_torque_sensors|mechanics'),
    (('est_n_rls', 'obs_tau_d'), 'mechanics'),
    # a missed command with theta_m's parity equation failing is still the command path
    (('obs_tau_cmd', 'par_iso_theta_m'), 'command'),
    (('obs_tau_cmd', 'obs_q'), 'position_torque_sensors|mechanics'),
    # an encoder's parity pattern with the joint torque jumping: the gear (a ratchet) too
    (('obs_q', 'par_none', 'par_iso_q', 'par_iso_tau_j', 'lim_tau_j'), 'motor_encoder|mechanics'),
    (('obs_q', 'par_none', 'par_iso_theta_m', 'par_iso_tau_j', 'sig_jump_tau_j'),
     'link_encoder|mechanics'),
    (('obs_q', 'par_none', 'par_iso_q', 'par_iso_theta_m', 'lim_tau_j'), 'torque_sensor'),
    (('obs_i2',), 'current_sensor_2|bus_voltage_sensor|motor_encoder'),
    # a balance through the measured tau_J fails, the one with tau_J replaced holds, and the
    # reading jumped or left its range: the torque sensor too, not the mechanics alone
    (('par_iso_q', 'lim_tau_j', 'sig_jump_tau_j'), 'mechanics|torque_sensor'),
    (('par_iso_q', 'lim_tau_j'), 'mechanics|torque_sensor'),
    (('par_iso_q', 'par_iso_tau_j', 'lim_tau_j'), 'mechanics'),
    (('par_iso_q',), 'mechanics'),
    # the bus fit: the currents show none of the reading's deviation, or all of it; the
    # reading's own checks need not flag (the fit resolves a tenth of a volt)
    (('lim_u_dc', 'est_u_dc'), 'bus_voltage_sensor'),
    (('est_u_dc',), 'bus_voltage_sensor'),
    (('lim_u_dc', 'est_u_bus'), 'power_source'),
    (('est_u_bus', 'obs_i1', 'obs_i2'), 'power_source'),
    (('sig_noise_u_dc', 'est_u_bus'), 'power_source'),
    (('lim_u_dc', 'est_u_dc', 'est_u_bus'), 'power_source|bus_voltage_sensor'),
    (('lim_u_dc', 'est_u_dc', 'est_u_bus', 'obs_i1', 'obs_i2'), 'power_source|bus_voltage_sensor'),
    # only the relations through the spring fail: tau_J does not enter 5.54, the FDI has no
    # link-side test to tell a position reading from the spring or gear
    (('obs_q', 'par_iso_tau_j'), 'link_encoder|motor_encoder|mechanics'),
    (('par_iso_tau_j',), 'link_encoder|motor_encoder|mechanics'),
    (('par_iso_tau_j', 'est_n_rls', 'obs_tau_d'), 'link_encoder|motor_encoder|mechanics'),
    (('par_iso_tau_j', 'par_none'), 'mechanics'),
    (('spec_dir_amp',), 'mechanics'),
    (('lim_i_q',), 'inverter_motor'),
    (('est_k',), 'unknown'),
])
def test_isolation_rules(names, expected):
    assert suspect(_flags(*names)) == expected


def test_the_bus_fit_exonerates_the_bus_reading_where_it_runs():
    # one observer current off, the bus fit quiet: not the bus reading (the fit resolves a
    # tenth of a volt of it, the observer volts); without the fit it stays a suspect
    assert suspect(_flags('obs_i2')) == 'current_sensor_2|bus_voltage_sensor|motor_encoder'
    assert suspect(_flags('obs_i2', 'est_u_dc')) == 'bus_voltage_sensor'
    av = availability(set(GROUP_NAMES))
    assert 'est_u_dc' in av.enabled and Isolator(av)._bus_fit
    # the isolator exonerates only without a bus flag in the hold: a spike of the reading
    # (its jump check) kicks the observer of one line for a few winding time constants
    one = np.array(_flags('obs_i2'))
    iso = Isolator(av, hold_s=0.5)
    # (the observer takes theta_m's angle; the structure adds a side current)
    assert iso.step(1.0, one) == 'current_sensor_2|motor_encoder|inverter_motor'
    iso = Isolator(av, hold_s=0.5)
    assert iso.step(1.0, np.array(_flags('sig_jump_u_dc'))) == 'power_source|bus_voltage_sensor'
    assert iso.step(1.003, one) == 'bus_voltage_sensor'
    assert iso.step(2.0, one).startswith('current_sensor_2|')
    assert not Isolator(availability({'link_encoder', 'motor_encoder', 'joint_torque',
                                      'i_q'}))._bus_fit


def test_isolation_without_line_observer_names_the_drive():
    # the prototype variant: no line-current observer, a drive missing its command is the drive
    assert suspect(_flags('obs_tau_cmd'), line_observer=False) == 'inverter_motor'
    assert suspect(_flags('obs_tau_cmd', 'par_iso_theta_m'), line_observer=False) == \
        'inverter_motor'


def test_verdict_is_held_then_cleared():
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    f = np.array(_flags('obs_q'))
    z = np.zeros(N_RES, dtype=bool)
    # q^ alone: its three readings or the spring, and the structure adds the windings
    pts = 'link_encoder|motor_encoder|torque_sensor|mechanics|inverter_motor'
    assert iso.step(1.0, f) == pts
    assert iso.step(1.4, z) == pts
    assert iso.step(1.51, z) == ''
    t = np.array([1.0, 1.4, 1.51, 1.6])
    iso2 = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert iso2.run(t, np.vstack([f, z, z, f])) == [pts, pts, '', pts]
    # a specific verdict (from the onset's transient) survives the generic pattern that follows
    onset = np.array(_flags('obs_q', 'par_none', 'par_iso_theta_m', 'par_iso_tau_j'))
    iso3 = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    t = np.array([1.0, 1.3, 1.7, 2.1, 2.7])
    rows = np.vstack([onset, f, f, f, z])
    assert iso3.run(t, rows) == ['link_encoder'] * 4 + ['']      # cleared 0.5 s after
    iso4 = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert [iso4.step(a, b) for a, b in zip(t, rows)] == ['link_encoder'] * 4 + ['']


def test_verdict_sets_read_and_write():
    from joint_fdi.core.isolation import is_verdict, members, verdict_of
    assert members('') == () and members('none') == ()
    assert members('mechanics|torque_sensor') == ('mechanics', 'torque_sensor')
    assert members('position_torque_sensors|mechanics') == (
        'link_encoder', 'motor_encoder', 'torque_sensor', 'mechanics')
    assert verdict_of(['torque_sensor', 'mechanics', 'torque_sensor']) == \
        'torque_sensor|mechanics'
    assert is_verdict('comm:i_q') and is_verdict('power_source|bus_voltage_sensor')
    assert not is_verdict('gearbox') and not is_verdict('mechanics|gearbox')


def test_the_structure_widens_a_verdict_and_the_signals_pick_the_table():
    from joint_fdi.core.isolation import AmbiguityTable, load_ambiguity, widen
    table = load_ambiguity()
    full = table.for_groups(GROUP_NAMES)
    proto = table.for_groups(('link_encoder', 'motor_encoder', 'joint_torque', 'i_q'))
    assert widen('current_sensor_2', full) == 'current_sensor_2|inverter_motor'
    assert widen('link_encoder', full) == 'link_encoder'
    assert widen('comm:i_q', full) == 'comm:i_q' and widen('unknown', full) == 'unknown'
    assert set(widen('mechanics', proto).split('|')) == {
        'mechanics', 'inverter_motor', 'current_sensor_1', 'current_sensor_2',
        'current_sensor_3'}
    assert widen('mechanics', proto).startswith('mechanics|')      # the rule's first stays
    # fewer signals than any stored set: the coarsest (the prototype's)
    assert table.for_groups(('link_encoder', 'joint_torque')) == proto
    # the prototype's streams plus the bus: still the prototype's table, not the full one
    assert table.for_groups(('link_encoder', 'motor_encoder', 'joint_torque', 'i_q',
                             'bus_voltage')) == proto
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert iso.step(1.0, np.array(_flags('lim_i_sum', 'obs_i2'))) == \
        'current_sensor_2|inverter_motor'
    bare = Isolator(availability(GROUP_NAMES), hold_s=0.5, ambiguity=AmbiguityTable({}))
    assert bare.step(1.0, np.array(_flags('lim_i_sum', 'obs_i2'))) == 'current_sensor_2'


@pytest.mark.parametrize('data, words', [
    ({}, 'needs fdi_isolability.signal_sets'),
    ({'fdi_isolability': {'signal_sets': {'x': {'groups': ['q']}}}}, 'exactly groups'),
    ({'fdi_isolability': {'signal_sets': {'x': {'groups': ['gps'], 'ambiguity': {}}}}},
     'groups must be'),
    ({'fdi_isolability': {'signal_sets': {'x': {'groups': [], 'ambiguity': {
        'gear': ['mechanics']}}}}}, "'gear' is no component"),
    ({'fdi_isolability': {'signal_sets': {'x': {'groups': [], 'ambiguity': {
        'mechanics': 'inverter_motor'}}}}}, 'is no component'),
])
def test_a_bad_ambiguity_table_is_refused(data, words):
    from joint_fdi.core.isolation import AmbiguityTable, IsolabilityTableError
    with pytest.raises(IsolabilityTableError, match=words):
        AmbiguityTable.from_dict(data, 'x.yaml')


def test_a_wider_verdict_keeps_the_narrower_one_held():
    """A set that holds the held verdict and more (the evidence weaker later) keeps it."""
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    sensor = np.array(_flags('lim_u_dc', 'obs_i1', 'obs_i2', 'obs_i3'))
    weak = np.array(_flags('lim_u_dc'))
    t = [1.0, 1.2, 1.4, 2.0]
    assert [iso.step(a, r) for a, r in zip(t, [sensor, weak, weak, weak])] == [
        'bus_voltage_sensor'] * 3 + ['power_source|bus_voltage_sensor']


def test_a_set_is_written_in_braces_for_tables():
    from joint_fdi.core.isolation import braces
    assert braces('mechanics|torque_sensor') == '{mechanics, torque_sensor}'
    assert braces('link_encoder') == 'link_encoder' and braces('') == ''
    assert braces('position_torque_sensors') == 'position_torque_sensors'


def test_two_evidence_sets_in_a_row_narrow_to_what_they_share():
    """The bus out of band (the bus or its reading), then one observer current off (a current
    reading or the bus reading the observer predicts from): one fault explains both -- the bus
    reading.  Sets the structure adds are no evidence and are not intersected.  (With the bus
    fit disabled, as a commissioning may: running, it exonerates the reading itself.)"""
    from joint_fdi.core.detector import _without
    no_fit = _without(availability(GROUP_NAMES), {'est_u_dc': 'x', 'est_u_bus': 'x'})
    iso = Isolator(no_fit, hold_s=0.5)
    bus = np.array(_flags('lim_u_dc'))
    one = np.array(_flags('obs_i2'))
    assert iso.step(1.0, bus) == 'power_source|bus_voltage_sensor'
    assert iso.step(1.1, one) == 'bus_voltage_sensor'
    # after a pause longer than the hold, the second set stands alone (widened)
    iso2 = Isolator(no_fit, hold_s=0.5)
    iso2.step(1.0, bus)
    assert iso2.step(2.0, one) == 'current_sensor_2|bus_voltage_sensor|motor_encoder|inverter_motor'
    # a structural widening is no evidence: a current sensor (with the side current the
    # structure adds), then the mechanics (with the windings it adds) -- no intersection
    iso3 = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert iso3.step(1.0, np.array(_flags('lim_i_sum', 'obs_i2'))) == \
        'current_sensor_2|inverter_motor'
    assert iso3.step(1.1, np.array(_flags('par_none', 'par_iso_q', 'par_iso_tau_j',
                                          'par_iso_theta_m'))) != 'inverter_motor'


def test_one_line_then_another_is_the_drive_or_the_encoder_never_the_encoder_alone():
    """A phase break: one observer current off, then the other line of that winding.  Each
    line's pattern is also the drive's (the structure adds a current that leaves by its
    terminal), so what they share holds it too (the rules' sets alone narrowed to the motor
    encoder: a wrong verdict)."""
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    iso.step(1.0, np.array(_flags('obs_i2')))
    v = iso.step(1.01, np.array(_flags('obs_i1')))
    assert {'inverter_motor', 'motor_encoder'} <= set(members(v))


def test_a_current_limit_without_the_motor_balance_keeps_the_mechanics():
    """A current limit alone is the drive where the motor-side balance runs (a motor that
    sticks or drags would fail it first); where a commissioning disabled it, a blocked motor
    pushes the current up as a drive fault does: both stay suspects."""
    from joint_fdi.core.detector import _without
    limit = np.array(_flags('lim_i1'))
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert 'mechanics' not in members(iso.step(1.0, limit))
    no_balance = _without(availability(GROUP_NAMES), {'par_none': 'x'})
    iso = Isolator(no_balance, hold_s=0.5)
    assert members(iso.step(1.0, limit))[:2] == ('inverter_motor', 'mechanics')


def test_one_line_then_the_spring_relation_is_the_motor_encoder():
    """A drifting theta_m: the observer takes its angle, so one line moves first; then q^ - q
    fails without a parity pattern (the spring relation's readings, or the spring).  Of the
    first set only the motor encoder breaks the spring relation: one fault explains both."""
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert 'inverter_motor' in members(iso.step(1.0, np.array(_flags('obs_i1'))))
    assert iso.step(1.05, np.array(_flags('obs_q'))) == 'motor_encoder'
    # the spring relation alone names what the tests cannot tell apart: no intersection
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    iso.step(1.0, np.array(_flags('obs_i1')))
    assert iso.step(1.05, np.array(_flags('par_iso_tau_j'))) != 'motor_encoder'


def test_the_spectra_after_a_motor_encoder_spike_stay_its_consequence():
    """The order spectra hold up to max_window_s of the past: flagging alone after a sensor
    that reaches them whole (theta_m) was isolated, they still see its spike -- while a torque
    sensor named first (its reading enters the spectra divided by N) does not keep them."""
    av = availability(GROUP_NAMES)
    spike = np.array(_flags('obs_q', 'lim_dtheta_m'))
    spectra = np.array(_flags('spec_pos_amp', 'spec_dir_amp'))
    z = np.zeros(N_RES, dtype=bool)
    iso = Isolator(av, hold_s=0.5, spectral_window_s=5.0)
    t = [1.0, 1.7, 2.2, 5.9, 6.5]
    assert [iso.step(a, r) for a, r in zip(t, [spike, z, spectra, spectra, z])] == [
        'motor_encoder', '', 'motor_encoder', 'motor_encoder', '']
    # beyond the window the spectra hold only what came since: the mechanics
    iso = Isolator(av, hold_s=0.5, spectral_window_s=5.0)
    iso.step(1.0, spike)
    assert iso.step(6.1, spectra).startswith('mechanics')
    # a line current's spike reaches them whole too (its verdict with the side current)
    iso = Isolator(av, hold_s=0.5, spectral_window_s=5.0)
    assert iso.step(1.0, np.array(_flags('lim_i_sum', 'obs_i2'))) == \
        'current_sensor_2|inverter_motor'
    assert iso.step(1.7, spectra) == 'current_sensor_2|inverter_motor'
    # a torque-sensor pattern first: the spectra that follow are not its consequence
    iso = Isolator(av, hold_s=0.5, spectral_window_s=5.0)
    assert iso.step(1.0, np.array(_flags('obs_q', 'par_none', 'par_iso_q',
                                         'par_iso_theta_m'))) == 'torque_sensor'
    assert iso.step(1.7, spectra).startswith('mechanics')


def test_the_spring_relation_alone_without_a_jolt_names_the_link_encoder():
    """Only the spring relation fails and the link side stays still (no torque jolt, no
    link-balance flag since the flags began): not the gear (which loads the spring), and with
    the line currents' Park transform not theta_m -- the link encoder.  With the drive's i_q,
    both encoders; a jolt first keeps the gear in the set."""
    spring = np.array(_flags('par_iso_tau_j', 'obs_q'))
    full = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert full.step(1.0, spring) == 'link_encoder'
    proto = Isolator(availability({'link_encoder', 'motor_encoder', 'joint_torque', 'i_q'}),
                     hold_s=0.5)
    assert proto.step(1.0, spring) == 'link_encoder|motor_encoder'
    jolt = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    jolt.step(1.0, np.array(_flags('sig_jump_tau_j')))
    # the torque reading jumped: the spring's torque cannot, an encoder's fault cannot make
    # it -- the gear (a break, a slip over a tooth) is what is left of the spring's set
    assert members(jolt.step(1.01, spring)) == ('mechanics', 'inverter_motor')
    shake = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    shake.step(1.0, np.array(_flags('sig_noise_tau_j')))
    assert shake.step(1.01, spring).startswith('link_encoder|motor_encoder|mechanics')
    load = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    load.step(1.0, np.array(_flags('chg_obs_momentum')))
    assert 'mechanics' in load.step(1.01, spring)
    # after the flags stopped for longer than the hold, a new episode starts still
    jolt.step(3.0, spring)
    assert jolt.step(3.01, spring) == 'link_encoder'
    # a verdict without the link encoder held: the spring pattern is its tail
    held = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert held.step(1.0, np.array(_flags('obs_q', 'par_none', 'par_iso_q',
                                          'par_iso_tau_j'))) == 'motor_encoder'
    assert held.step(1.1, spring) == 'motor_encoder'


def test_a_torque_reading_that_shakes_alone_keeps_the_joint_where_no_motor_balance_runs():
    """The torque reading's own checks alone name the torque sensor only while the motor-side
    balance that would see the joint itself jolt or shake runs; disabled (as a commissioning
    may), the joint stays a suspect."""
    from joint_fdi.core.detector import _without
    shake = np.array(_flags('sig_noise_tau_j'))
    assert Isolator(availability(GROUP_NAMES), hold_s=0.5).step(1.0, shake) == 'torque_sensor'
    off = _without(availability(GROUP_NAMES), {'par_none': 'commissioning'})
    assert Isolator(off, hold_s=0.5).step(1.0, shake).startswith('torque_sensor|mechanics')
    # a model residual flagging with it: the rules decide as before
    assert Isolator(off, hold_s=0.5).step(1.0, np.array(_flags('sig_noise_tau_j', 'obs_q'))) \
        == Isolator(availability(GROUP_NAMES), hold_s=0.5).step(
            1.0, np.array(_flags('sig_noise_tau_j', 'obs_q')))


def _episode(iso, flags, t0=1.0, dt=1e-3, n=1):
    """Step ``iso`` with ``flags`` for ``n`` samples from ``t0``; the last verdict."""
    v = ''
    for k in range(n):
        v = iso.step(t0 + k * dt, np.array(flags))
    return v


def test_two_line_currents_off_for_long_and_the_third_never_is_not_a_balanced_error():
    """A rotor-angle (theta_m) or bus-reading error turns with the electrical angle and reaches
    all three lines; two lines off for UNBALANCED_S with the third quiet since the flags began
    drop the motor encoder (and the bus reading) from a drive-side set -- not before, and not
    when the third line flagged once."""
    from joint_fdi.core.isolation import UNBALANCED_S
    one = _flags('obs_i2')          # one line: the line's sensor, the bus reading, theta_m
    two = _flags('obs_i1', 'obs_i2')
    n = int(round(UNBALANCED_S / 1e-3))
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert 'motor_encoder' in _episode(iso, one)
    assert 'motor_encoder' not in (v := _episode(iso, two, 1.001, n=n + 2))
    assert set(members(v)) <= {'current_sensor_1', 'current_sensor_2', 'current_sensor_3',
                               'inverter_motor'} and 'inverter_motor' in members(v)
    # the one-line pattern after it stays without the motor encoder
    assert 'motor_encoder' not in _episode(iso, one, 1.2)
    # shorter than UNBALANCED_S: the motor encoder stays a suspect
    short = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    _episode(short, one)
    assert 'motor_encoder' in _episode(short, two, 1.001, n=n // 2)
    # the third line flagged once: balanced, nothing is dropped
    bal = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    _episode(bal, one)
    _episode(bal, _flags('obs_i3'), 1.001)
    assert 'motor_encoder' in _episode(bal, two, 1.002, n=n + 2) + _episode(bal, one, 1.2)


def _line_episode(iso, lines, speed, flags, t0=1.0, dt=1e-3, n=400):
    """Step ``iso`` with ``flags`` and the line residuals ``lines(t)`` (3 values, A) at the
    motor speed ``speed`` (rad/s) for ``n`` samples; every verdict."""
    r = np.zeros(N_RES)
    out = []
    for k in range(n):
        t = t0 + k * dt
        r[[RESIDUAL_INDEX[f'obs_i{j}'] for j in (1, 2, 3)]] = lines(t)
        r[RESIDUAL_INDEX['lim_dtheta_m']] = speed
        out.append(iso.step(t, np.array(flags), None, r))
    return out


def test_line_residuals_unequal_over_whole_electrical_turns_are_not_a_balanced_error():
    """A rotor-angle or bus-reading error is a balanced three-phase error: over whole turns of
    the electrical angle its RMS is the same on the three lines.  One line flagging, the three
    residuals' RMS apart by more than BALANCE_RATIO after BALANCE_TRAVEL_RAD and UNBALANCED_S:
    the motor encoder (and the bus reading) leave the drive-side set -- not at rest (no turn),
    not for balanced values, and not without the pole pairs (the test is off)."""
    from joint_fdi.core.isolation import BALANCE_RATIO, BALANCE_TRAVEL_RAD, UNBALANCED_S
    p, w_m = 10, 30.0                   # pole pairs; motor speed (rad/s): 300 rad/s electrical
    one = _flags('obs_i2')
    av = availability(GROUP_NAMES)

    def balanced(t):
        th = p * w_m * t
        return 2.0 * np.sin(th - 2.0 * np.pi / 3.0 * np.arange(3))

    def one_winding(t):                 # a fault of winding ab: lines 1 and 2, line 3 quiet
        a = 2.0 * np.sin(p * w_m * t)
        return np.array([a, -a, 0.02 * np.cos(p * w_m * t)])

    n = int(round(UNBALANCED_S / 1e-3)) + 60
    assert UNBALANCED_S * p * w_m > BALANCE_TRAVEL_RAD and 0.02 / 2.0 < BALANCE_RATIO
    v = _line_episode(Isolator(av, hold_s=0.5, pole_pairs=p), one_winding, w_m, one, n=n)
    assert 'motor_encoder' in members(v[0]) and 'bus_voltage_sensor' not in members(v[0])
    assert 'motor_encoder' not in members(v[-1]) and 'inverter_motor' in members(v[-1])
    k = next(i for i, x in enumerate(v) if 'motor_encoder' not in members(x))
    assert k >= UNBALANCED_S / 1e-3 - 1          # not before UNBALANCED_S
    for iso, lines, speed in ((Isolator(av, hold_s=0.5, pole_pairs=p), balanced, w_m),
                              (Isolator(av, hold_s=0.5, pole_pairs=p), one_winding, 0.0),
                              (Isolator(av, hold_s=0.5), one_winding, w_m)):
        assert all('motor_encoder' in members(x)
                   for x in _line_episode(iso, lines, speed, one, n=n))


def test_a_reading_no_control_loop_uses_is_exonerated_by_a_residual_it_cannot_move():
    """With model.control_reads_joint_torque / _link_position false, a current-limit flag
    (fixed threshold) exonerates the torque sensor and a residual that does not read q the link
    encoder, for the rest of the flags' run; with them true (the default), nothing changes."""
    from joint_fdi.core.isolation import LINK_SIDE
    link = _flags('obs_momentum')
    assert suspect(np.array(link)) == LINK_SIDE
    av = availability(GROUP_NAMES)
    fixed = Thresholds.load().fixed_mask()
    iso = Isolator(av, hold_s=0.5, unfed=('torque_sensor', 'link_encoder'), fixed=fixed)
    assert 'torque_sensor' in _episode(iso, link)
    v = _episode(iso, _flags('obs_momentum', 'lim_i_q'), 1.001)
    assert 'torque_sensor' not in members(v) and 'link_encoder' not in members(v)
    assert 'mechanics' in members(v)
    assert 'torque_sensor' not in members(_episode(iso, link, 1.002))   # still this run
    # a new run of flags after the hold: the torque sensor is a suspect again
    assert 'torque_sensor' in members(_episode(iso, link, 3.0))
    # the readings fed back (the default), or a limit check whose threshold is not fixed
    for other in (Isolator(av, hold_s=0.5, fixed=fixed),
                  Isolator(av, hold_s=0.5, unfed=('torque_sensor',),
                           fixed=np.zeros(N_RES, dtype=bool))):
        _episode(other, link)
        assert 'torque_sensor' in members(_episode(other, _flags('obs_momentum', 'lim_i_q'),
                                                   1.001))
    # a residual that reads the reading (the link-side balance reads tau_J) exonerates nothing
    quiet = Isolator(av, hold_s=0.5, unfed=('torque_sensor',), fixed=fixed)
    assert 'torque_sensor' in members(_episode(quiet, link, n=50))
    with pytest.raises(ValueError, match='not a reading'):
        Isolator(av, unfed=('motor_encoder',))


def test_the_link_side_balance_alone_for_long_is_neither_encoder():
    """A position error that moves the link-side balance takes q^ - q past its threshold
    within tens of ms: the link-side balance alone for LINK_SIDE_S, with q^, the parity
    equations and the speed limits quiet since the flags began, drops both encoders -- not
    when a position test flagged first."""
    from joint_fdi.core.isolation import LINK_SIDE_S
    link = _flags('chg_obs_momentum')
    n = int(round(LINK_SIDE_S / 1e-3))
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert 'motor_encoder' in _episode(iso, link, n=n // 2)
    v = _episode(iso, link, 1.0 + (n // 2) * 1e-3, n=n)
    assert 'motor_encoder' not in members(v) and 'link_encoder' not in members(v)
    assert {'mechanics', 'torque_sensor'} <= set(members(v))
    pos = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    _episode(pos, _flags('obs_q'))
    assert 'motor_encoder' in members(_episode(pos, link, 1.001, n=2 * n))


def test_the_link_side_balance_and_the_spring_relation_failing_alone_is_the_torque_reading():
    """A load or link friction leaves the spring relation, a spring or gear fault the link-side
    balance, and neither relation reads the drive: the link-side balance, then the estimator of
    N (theta_m = N (q + tau_J/K)), with every position test and the drive's quiet since the flags
    began, is the torque reading once the encoders are out -- not where a drive test flagged
    first, nor where q^ does not run (a commissioning that disabled it), nor where the
    thresholds carry no tolerance of the stiffness (a load on a spring that differs from the
    model moves N's estimate too)."""
    from joint_fdi.core.isolation import LINK_SIDE_S
    link = _flags('chg_obs_momentum')
    both = _flags('chg_obs_momentum', 'est_n_rls')
    n = int(round(LINK_SIDE_S / 1e-3))
    av = availability(GROUP_NAMES)
    iso = Isolator(av, hold_s=0.5, spring_tolerance=True)
    v = _episode(iso, link, n=n + 2)
    assert {'mechanics', 'torque_sensor'} <= set(members(v))
    assert _episode(iso, both, 1.0 + (n + 2) * 1e-3, n=5) == 'torque_sensor'
    # the estimator before the encoders are out: the torque reading and the encoders
    early = Isolator(av, hold_s=0.5, spring_tolerance=True)
    _episode(early, link, n=5)
    v = _episode(early, both, 1.005, n=5)
    assert set(members(v)) == {'torque_sensor', 'link_encoder', 'motor_encoder'}
    # a drive test flagged since the flags began: the joint and the drive stay suspects
    drive = Isolator(av, hold_s=0.5, spring_tolerance=True)
    _episode(drive, _flags('chg_obs_momentum', 'lim_i_q'), n=2)
    _episode(drive, link, 1.002, n=n + 2)
    assert 'mechanics' in members(_episode(drive, both, 1.0 + (n + 4) * 1e-3, n=5))
    # q^ does not run: its silence exonerates nothing
    from joint_fdi.core.detector import _without
    blind = Isolator(_without(av, {n: 'commissioning' for n in ('obs_q', 'cusum_obs_q',
                                                                'glr_obs_q')}), hold_s=0.5,
                     spring_tolerance=True)
    _episode(blind, link, n=n + 2)
    v = _episode(blind, both, 1.0 + (n + 2) * 1e-3, n=5)
    assert {'mechanics', 'motor_encoder'} <= set(members(v))
    # no stiffness tolerance in the thresholds (a commissioned FDI): the joint stays
    trusting = Isolator(av, hold_s=0.5)
    _episode(trusting, link, n=n + 2)
    assert 'mechanics' in members(_episode(trusting, both, 1.0 + (n + 2) * 1e-3, n=5))


def test_a_missed_command_at_the_current_limit_keeps_the_mechanics():
    """The drive misses its command (obs_tau_cmd) while a current is at its limit and the line
    observer agrees with the currents: a motor that sticks or a bearing that drags asks for
    more current than the limit gives, as a weak drive would -- both stay; with an observer
    line off, or no limit reached, it is the drive's."""
    from joint_fdi.core.isolation import _suspect, effective
    def rule(*names):
        f = np.array(_flags(*names))
        return _suspect(effective(f), (False, False, False), True)
    motor = ('par_none', 'par_iso_i1', 'par_iso_i2', 'par_iso_i3', 'par_iso_q')
    assert rule('obs_tau_cmd', 'lim_i_q', *motor) == 'inverter_motor|mechanics'
    assert rule('obs_tau_cmd', 'lim_i3', *motor) == 'inverter_motor|mechanics'
    assert rule('obs_tau_cmd', *motor) == 'inverter_motor'
    assert rule('obs_tau_cmd', 'lim_i_q', 'obs_i1', *motor) == 'inverter_motor'


def test_the_fdi_tells_its_isolator_whether_its_thresholds_cover_the_stiffness():
    """The shipped thresholds carry the declared stiffness tolerance; a commissioned FDI keeps
    only the drifting tolerances (a warm winding, a battery bus, ...), not the stiffness."""
    from joint_fdi.core.tolerances import ModelTolerances
    params, thr = load_fdi_params(), Thresholds.load()
    assert FdiCore(params, thr, GROUP_NAMES).isolator._spring_tolerance
    kept, _ = ModelTolerances.load().after_commissioning(params)
    assert not kept.covers('stiffness_nm_per_rad') and kept.entries
    assert not FdiCore(params, thr, GROUP_NAMES, tolerances=kept).isolator._spring_tolerance


def test_a_reading_named_alone_and_proven_innocent_leaves_the_joint():
    """The motor-side balances' torque-sensor pattern (5.54) after a current limit flagged, with
    the torque reading unused by the control: the reading cannot have moved the currents, so the
    verdict is the joint itself; with the reading fed back (the default) it stays the sensor."""
    pattern = _flags('par_none', 'par_iso_q', 'par_iso_theta_m')
    assert suspect(np.array(pattern)) == 'torque_sensor'
    av, fixed = availability(GROUP_NAMES), Thresholds.load().fixed_mask()
    iso = Isolator(av, hold_s=0.5, unfed=('torque_sensor', 'link_encoder'), fixed=fixed)
    _episode(iso, _flags('lim_i_q'))
    assert members(_episode(iso, pattern, 1.001)) == ('mechanics', 'inverter_motor')
    fed = Isolator(av, hold_s=0.5, fixed=fixed)
    _episode(fed, _flags('lim_i_q'))
    assert _episode(fed, pattern, 1.001) == 'torque_sensor'
    # exonerated only by likelihood (a torque jump for the encoders): a sensor named alone stays
    jump = Isolator(av, hold_s=0.5, unfed=('torque_sensor', 'link_encoder'), fixed=fixed)
    _episode(jump, _flags('sig_jump_tau_j'))
    assert _episode(jump, _flags('obs_q', 'par_none', 'par_iso_q', 'par_iso_tau_j'),
                    1.001) == 'motor_encoder'


def _sum_episode(lines, n, t0=1.0, dt=1e-3):
    """Flags and residual rows of the current sum alone, the observer residuals ``lines``."""
    t = t0 + dt * np.arange(n)
    flags = np.tile(np.array(_flags('lim_i_sum')), (n, 1))
    r = np.zeros((n, N_RES))
    r[:, [RESIDUAL_INDEX[k] for k in ('obs_i1', 'obs_i2', 'obs_i3')]] = lines
    r[:, RESIDUAL_INDEX['lim_i_sum']] = abs(sum(lines))
    return t, flags, r


@pytest.mark.parametrize('lines, expected', [
    # the three observer residuals sum to minus the measured sum: one line carries it
    ((-0.2, 0.01, -0.01), 'current_sensor_1|inverter_motor'),
    ((0.003, 0.25, -0.02), 'current_sensor_2|inverter_motor'),
    ((0.0, 0.05, 0.12), 'current_sensor_3|inverter_motor'),
    # spread over two lines, or a share against the sum beside it: no line named
    ((0.1, 0.1, 0.0), 'current_sensor_1|current_sensor_2|current_sensor_3|inverter_motor'),
    ((0.2, -0.08, 0.0), 'current_sensor_1|current_sensor_2|current_sensor_3|inverter_motor'),
])
def test_the_line_that_carries_the_current_sum_is_named(lines, expected):
    from joint_fdi.core.isolation import SUM_LINE_S
    n = int(round(SUM_LINE_S / 1e-3)) + 5
    t, flags, r = _sum_episode(lines, n)
    av = availability(GROUP_NAMES)
    iso = Isolator(av, hold_s=0.5)
    got = [iso.step(ti, f, None, ri) for ti, f, ri in zip(t, flags, r)]
    assert got[-1] == expected
    # before SUM_LINE_S of the sum's flags: the sum's four members
    assert got[0] == 'current_sensor_1|current_sensor_2|current_sensor_3|inverter_motor'
    # run() gives step()'s verdicts; without the residual values the flags alone decide
    assert Isolator(av, hold_s=0.5).run(t, flags, None, r) == got
    assert Isolator(av, hold_s=0.5).run(t, flags)[-1] == \
        'current_sensor_1|current_sensor_2|current_sensor_3|inverter_motor'
    # a sum that stops and starts again begins a new count (the history resets)
    iso.step(t[-1] + 1.0, np.array(_flags()))
    assert iso.step(t[-1] + 1.0 + 1e-3, flags[0], None, r[0]) == \
        'current_sensor_1|current_sensor_2|current_sensor_3|inverter_motor'


def test_the_current_sum_of_a_simulated_line_offset_names_its_line():
    """End to end: a 0.25 A offset of line 2's reading (the sum flags, no observer residual)
    is named line 2 and its terminal's current; the FDI's verdicts equal a re-isolation from
    the residuals as a campaign record keeps them."""
    from joint_faults.schedule import Schedule
    from joint_fdi.evaluation.simulated_runs import recording_from_sim, simulate_plant
    from joint_sim.params import load_params
    p = load_params(overrides={'trajectory.kind': 'prototype', 'sim.seed': 2})
    sched = Schedule.from_dict({'faults': [{'id': 'x', 'kind': 'sensor_offset', 'target': 'i2',
                                            'magnitude': 0.25, 'start_s': 0.5}]})
    res, _ = simulate_plant(p, 'nominal', 1.2, sched)
    rec = recording_from_sim(res)
    core = FdiCore(load_fdi_params(), Thresholds.load(), rec.groups)
    out = core.run_recording(rec)
    after = [v for t, v in zip(out.t, out.verdict) if t > 0.5 and v]
    assert after and max(set(after), key=after.count) == 'current_sensor_2|inverter_motor'
    iso = Isolator(core.availability, spectral_window_s=core.isolator.spectral_window_s)
    assert iso.run(out.t, out.flags, FdiCore._comm_ok(rec.valid, rec.comm_code),
                   out.residuals.astype(np.float32)) == list(out.verdict)
