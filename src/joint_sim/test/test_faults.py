"""Every fault kind of the catalogue, injected into the offline closed loop, shows its signature.

The signatures are thesis section 4.2's (and chapter 3's where 4.2 has none).  Each test runs the
closed loop with one fault and compares with the fault-free run of the same seed.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from joint_faults.catalogue import KINDS
from joint_faults.schedule import Schedule
from joint_sim.faults import CommandFaults, CommFaults, Injector
from joint_sim.params import load_params
from joint_sim.plant.core import (
    PF_RATCHET_EVENTS, PF_WEAR_NM, PF_WEAR_ORDER, no_plant_faults, wear_torque,
)
from joint_sim.simulate import simulate

DUR = 1.5
T0 = 0.3
K0 = int(round(T0 * 1000))


@pytest.fixture(scope='module')
def params():
    return load_params(None, {'sim.duration_s': DUR})


@pytest.fixture(scope='module')
def base(params):
    return simulate(params, faults=Injector(params, Schedule()))


def run(params, **fault):
    fault.setdefault('start_s', T0)
    return simulate(params, faults=Injector(params, Schedule.from_dict({'faults': [fault]})))


def after(arr, dt_s=0.0):
    return arr[K0 + int(round(dt_s * 1000)):]


def test_empty_schedule_is_bit_identical_to_fault_free(params, base):
    clean = simulate(params)
    for group in ('true', 'measured', 'command', 'period'):
        for name, arr in getattr(clean, group).items():
            np.testing.assert_array_equal(getattr(base, group)[name], arr, err_msg=name)


# ----------------------------------------------------------------------------- sensor faults
# the controller reads only theta_m: faults on q, tau_J, i_k leave the plant untouched, so the
# faulty output is an exact function of the fault-free one
def test_sensor_gain(params, base):
    r = run(params, kind='sensor_gain', target='q', magnitude=2.0, duration_s=0.5)
    np.testing.assert_array_equal(r.measured['q'][K0:K0 + 500],
                                  2 * base.measured['q'][K0:K0 + 500])
    np.testing.assert_array_equal(r.measured['q'][K0 + 500:], base.measured['q'][K0 + 500:])
    np.testing.assert_array_equal(r.true['q'], base.true['q'])


def test_sensor_offset(params, base):
    r = run(params, kind='sensor_offset', target='tau_j', magnitude=1.5)
    np.testing.assert_allclose(after(r.measured['tau_j'] - base.measured['tau_j']), 1.5,
                               atol=1e-12)
    np.testing.assert_array_equal(r.measured['tau_j'][:K0], base.measured['tau_j'][:K0])


def test_sensor_noise(params, base):
    r = run(params, kind='sensor_noise', target='i2', magnitude=0.5)
    d = after(r.measured['i2'] - base.measured['i2'])
    assert abs(np.std(d) - 0.5) < 0.05 and abs(np.mean(d)) < 0.05


def test_sensor_hold_and_zero(params, base):
    r = run(params, kind='sensor_hold', target='q', duration_s=0.25)
    held = r.measured['q'][K0:K0 + 250]
    assert np.all(held == base.measured['q'][K0 - 1])
    assert np.all(r.measured['dq'][K0:K0 + 250] == base.measured['dq'][K0 - 1])
    np.testing.assert_array_equal(r.measured['q'][K0 + 250:], base.measured['q'][K0 + 250:])
    z = run(params, kind='sensor_zero', target='i3', duration_s=0.25)
    assert np.all(z.measured['i3'][K0:K0 + 250] == 0.0)


def test_single_sample_peak(params, base):
    r = run(params, kind='sensor_peak', target='tau_j', magnitude=50.0, duration_s=0.5)
    d = r.measured['tau_j'] - base.measured['tau_j']
    assert np.flatnonzero(d).tolist() == [K0] and d[K0] == pytest.approx(50.0)


def test_intermittent_peaks_fire_once_per_on_interval(params, base):
    r = run(params, kind='sensor_peak', target='tau_j', magnitude=50.0, profile='intermittent',
            on_s=0.05, off_s=0.05)
    hits = np.flatnonzero(r.measured['tau_j'] != base.measured['tau_j'])
    # on-intervals start every 0.1 s (edges summed in floating point: +-1 sample)
    assert np.all(np.abs(hits - (K0 + 100 * np.arange(hits.size))) <= 1)
    assert hits.size == 12


def test_sensor_drift_and_position_shift(params, base):
    t = base.t
    r = run(params, kind='sensor_drift', target='i1', magnitude=2.0)
    np.testing.assert_allclose(after(r.measured['i1'] - base.measured['i1']),
                               after(2.0 * (t - T0)), atol=1e-9)
    s = run(params, kind='position_shift', target='q', magnitude=0.01)
    np.testing.assert_allclose(after(s.measured['q'] - base.measured['q']),
                               after(0.01 * (t - T0)), atol=1e-12)


def test_drift_profile_ramps_to_the_magnitude(params, base):
    r = run(params, kind='sensor_offset', target='tau_j', magnitude=2.0, profile='drift',
            rate=4.0)
    d = r.measured['tau_j'] - base.measured['tau_j']
    np.testing.assert_allclose(d[K0:K0 + 500], 4.0 * (base.t[K0:K0 + 500] - T0), atol=1e-9)
    np.testing.assert_allclose(d[K0 + 500:], 2.0, atol=1e-9)


def test_calibration_fault(params, base):
    r = run(params, kind='sensor_calibration', target='tau_j', magnitude=1.1,
            aux={'offset': 0.3})
    np.testing.assert_allclose(after(r.measured['tau_j']),
                               after(1.1 * base.measured['tau_j'] + 0.3), atol=1e-12)


def test_adc_bit_stuck_high_and_low(params, base):
    cur = params.sensors.current
    lsb = (cur.range_max - cur.range_min) / 2 ** cur.bits
    for level in (1, 0):
        r = run(params, kind='adc_bit_stuck', target='i1', aux={'bit': 9, 'level': level})
        codes = np.rint((after(r.measured['i1']) - cur.range_min) / lsb).astype(np.int64)
        assert np.all(((codes >> 9) & 1) == level)
        base_codes = np.rint((after(base.measured['i1']) - cur.range_min) / lsb).astype(int)
        np.testing.assert_array_equal(codes, (base_codes | 512) if level else
                                      (base_codes & ~512))


def test_current_sensor_burned(params, base):
    r = run(params, kind='current_burned', target='i2')
    assert np.all(after(r.measured['i2']) == 0.0)
    np.testing.assert_array_equal(r.measured['i1'], base.measured['i1'])


def test_encoder_skip_offset_vanishes_at_the_index(params, base):
    r = run(params, kind='encoder_skip', target='q', start_s=0.25, duration_s=0.25)
    err = r.measured['q'] - r.true['q']
    assert abs(err[450]) > 1e-3                  # frozen while q moves
    cpr = params.sensors.link_encoder.counts_per_rev
    # q = 5 deg sin(pi t) passes the index (q = 0) at t = 1 s: the offset is gone after it
    assert np.all(np.abs(err[1050:]) <= 2 * 2 * math.pi / cpr)


def test_encoder_line_loss_gives_a_persistent_offset(params, base):
    r = run(params, kind='encoder_line_loss', target='q', start_s=0.25, duration_s=0.25,
            aux={'line': 0})
    err = r.measured['q'] - r.true['q']
    cpr = params.sensors.link_encoder.counts_per_rev
    assert abs(err[490]) > 10 * 2 * math.pi / cpr
    # after A returns the offset stays (until an index flank, with index correction on)
    np.testing.assert_allclose(err[520:950], err[520], atol=2 * 2 * math.pi / cpr)


def test_torque_sensor_positioning_and_overrange(params, base):
    r = run(params, kind='torque_positioning', magnitude=0.3)
    np.testing.assert_allclose(after(r.measured['tau_j']),
                               after(math.cos(0.3) * base.measured['tau_j']), atol=1e-12)
    o = run(params, kind='torque_overrange', magnitude=2.0, aux={'range': 1.0, 'gain': 1.2})
    first = K0 + int(np.argmax(np.abs(after(base.true['tau_j'])) > 1.0))
    np.testing.assert_array_equal(o.measured['tau_j'][:first], base.measured['tau_j'][:first])
    np.testing.assert_allclose(o.measured['tau_j'][first:],
                               1.2 * base.measured['tau_j'][first:] + 2.0, atol=1e-9)


# ----------------------------------------------------------------------------- inverter
def test_inverter_shutdown_bemf_only_link_settles(params, base):
    r = run(params, kind='inverter_shutdown')
    assert np.max(np.abs(after(r.true['tau_m'], 0.05))) < 0.1 * np.max(np.abs(base.true['tau_m']))
    assert np.all(after(r.period['leg_off_a']) == 1.0)
    assert np.max(np.abs(r.true['dq'][-100:])) < 1e-3          # settled


@pytest.mark.parametrize('kind,target', [('switch_closed', 's1'), ('switch_short', 's4'),
                                         ('balanced_closed', 'odd'), ('balanced_short', 'even')])
def test_closed_switches_shoot_through_and_deviate(params, base, kind, target):
    r = run(params, kind=kind, target=target)
    assert np.max(after(r.period['shoot_through'])) > 0.0
    assert np.max(base.period['shoot_through']) == 0.0
    assert np.sqrt(np.mean(after(r.true['i1'] - base.true['i1']) ** 2)) > 1e-3
    assert np.all(np.isfinite(r.true['q']))


@pytest.mark.parametrize('kind', ['switch_open', 'switch_idle'])
def test_open_high_side_switch_blocks_sourcing_current(params, base, kind):
    r = run(params, kind=kind, target='s1')
    # leg a cannot source current through its high side any more
    assert np.max(after(r.true['i1'], 0.02)) < 0.5 * np.max(after(base.true['i1'], 0.02)) or \
        np.sqrt(np.mean(after(r.true['i1'] - base.true['i1']) ** 2)) > 0.05
    assert np.sqrt(np.mean(after(r.true['tau_m'] - base.true['tau_m']) ** 2)) > 1e-3


# ----------------------------------------------------------------------------- motor
def test_break_of_phase_zero_current(params, base):
    r = run(params, kind='phase_break', target='ab')
    assert np.max(np.abs(after(r.true['i_ab'], 0.002))) < 1e-4
    assert np.max(np.abs(base.true['i_ab'])) > 0.5


def test_phase_to_phase_short_current_only_from_bemf(params, base):
    r = run(params, kind='phase_short', target='ab')
    # v_ab = 0: the ab winding is driven by its BEMF alone, the motor torque fluctuates and the
    # link is no longer controlled (thesis Figs. 4.29-4.31)
    assert np.std(np.diff(after(r.true['tau_m']))) > 3 * np.std(np.diff(after(base.true['tau_m'])))
    assert np.max(np.abs(r.true['q'] - base.true['q'])) > 0.01


def test_winding_short_changes_the_phase(params, base):
    r = run(params, kind='winding_short', target='bc', magnitude=0.5)
    assert np.sqrt(np.mean(after(r.true['i_bc'] - base.true['i_bc']) ** 2)) > 0.05


def test_side_current_breaks_the_current_sum(params, base):
    r = run(params, kind='side_current', target='a', magnitude=10.0)
    s = r.true['i1'] + r.true['i2'] + r.true['i3']
    assert np.max(np.abs(s[:K0])) < 1e-9
    assert np.mean(np.abs(after(s, 0.01))) > 0.1
    assert np.mean(np.abs(after(r.measured['i1'] + r.measured['i2'] + r.measured['i3'],
                                0.01))) > 0.1


# ----------------------------------------------------------------------------- mechanics
def test_gear_break_decouples(params, base):
    r = run(params, kind='gear_break')
    assert np.all(after(r.true['tau_j'], 0.001) == 0.0)
    assert np.all(after(r.true['tau_d'], 0.001) == 0.0)
    assert np.max(np.abs(after(r.true['dq']))) > 0.05          # the link swings freely


def test_blocked_link(params, base):
    r = run(params, kind='link_blocked')
    assert np.all(after(r.true['dq'], 0.001) == 0.0)
    assert np.max(np.abs(r.true['tau_j'])) > 5 * np.max(np.abs(base.true['tau_j']))


def test_blocked_motor(params, base):
    r = run(params, kind='motor_blocked')
    assert np.all(after(r.true['dtheta_m'], 0.001) == 0.0)
    assert np.max(np.abs(after(r.true['dq'], 0.001))) > 0.0    # the link still oscillates


def test_friction_gain(params, base):
    r = run(params, kind='friction_gain', target='motor', magnitude=100.0)
    rms = lambda a: np.sqrt(np.mean(after(a) ** 2))                # noqa: E731
    # the motor has to produce far more torque for the motion (thesis Fig. 4.38), which suffers
    assert rms(r.true['tau_f']) > 5 * rms(base.true['tau_f'])
    assert rms(r.true['tau_m']) > 5 * rms(base.true['tau_m'])
    assert np.max(np.abs(r.true['q'] - base.true['q'])) > 0.01


def test_torque_ripple_only_inside_its_window(params, base):
    pos, width = 1.0, 0.8
    r = run(params, kind='torque_ripple', magnitude=20.0, aux={'position': pos, 'width': width})
    dev = np.flatnonzero(np.abs(r.true['tau_f'] - base.true['tau_f']) > 1e-12)
    assert dev.size and dev[0] >= K0
    # the runs part where the motor angle first enters the ripple window (mod 2 pi)
    d = (base.true['theta_m'][dev[0] - 1:dev[0] + 1] - pos) % (2 * math.pi)
    d = np.where(d > math.pi, d - 2 * math.pi, d)
    assert np.any(np.abs(d) < width / 2)
    th = (base.true['theta_m'][K0:dev[0] - 1] - pos) % (2 * math.pi)
    th = np.where(th > math.pi, th - 2 * math.pi, th)
    assert np.all(np.abs(th) >= width / 2 - 1e-3)     # outside the window: no effect


def test_bearing_wear_periodic_torque(params, base):
    r = run(params, kind='bearing_wear', magnitude=0.3, aux={'order': 7.0})
    pf = no_plant_faults()
    pf[PF_WEAR_NM], pf[PF_WEAR_ORDER] = 0.3, 7.0
    wear = np.array([wear_torque(th, pf) for th in after(r.true['theta_m'])])
    extra = after(r.true['tau_f']) - wear
    assert np.max(np.abs(wear)) == pytest.approx(0.3, rel=1e-2)
    assert np.corrcoef(after(r.true['tau_f']), wear)[0, 1] > np.corrcoef(extra, wear)[0, 1]


def test_ratcheting_releases_torque(params, base):
    limit = 0.6 * np.max(np.abs(after(base.true['tau_j'])))
    inj = Injector(params, Schedule.from_dict({'faults': [dict(
        kind='ratcheting', magnitude=float(limit), start_s=T0, aux={'step': 0.0005})]}))
    r = simulate(params, faults=inj)
    tj = after(r.true['tau_j'])
    drops = np.flatnonzero(np.abs(np.diff(tj)) > 5 * np.max(np.abs(np.diff(after(
        base.true['tau_j'])))))
    assert drops.size > 0 and inj.plant_faults.pf[PF_RATCHET_EVENTS] > 0
    # the first release comes once the torque has reached the limit; releases lower |tau_J|
    assert np.max(np.abs(tj[:drops[0] + 1])) >= 0.9 * limit
    assert np.mean(np.abs(tj[drops + 1]) < np.abs(tj[drops])) > 0.5


# ----------------------------------------------------------------------------- power source
def test_bus_faults(params, base):
    u = params.inverter.bus_voltage_v
    d = run(params, kind='bus_drop', magnitude=0.3)
    np.testing.assert_allclose(after(d.true['u_dc']), 0.7 * u)
    n = run(params, kind='bus_noise', magnitude=2.0)
    assert abs(np.std(after(n.true['u_dc'])) - 2.0) < 0.25
    s = run(params, kind='bus_shutdown')
    assert np.all(after(s.true['u_dc']) == 0.0)
    assert np.max(np.abs(after(s.true['i_ab'], 0.1))) < 0.1 * np.max(np.abs(base.true['i_ab']))


# ----------------------------------------------------------------------------- communication
def test_cable_break_on_motor_encoder_leaves_controller_blind(params, base):
    r = run(params, kind='cable_break', target='motor_encoder', duration_s=0.2)
    flags = r.delivered['motor_encoder']
    assert np.all(flags[K0:K0 + 200] == 0) and np.all(flags[:K0] == 1)
    assert np.all(flags[K0 + 200:] == 1)
    assert np.max(np.abs(r.true['q'] - base.true['q'])) > 1e-3


def test_msg_drop_rate(params, base):
    r = run(params, kind='msg_drop', target='link_encoder', magnitude=0.3, aux={'seed': 4})
    assert abs(1.0 - np.mean(after(r.delivered['link_encoder'])) - 0.3) < 0.05
    np.testing.assert_array_equal(r.true['q'], base.true['q'])   # controller does not read q


def comm(kind, magnitude=1.0, **extra):
    sched = Schedule.from_dict({'faults': [dict(kind=kind, target='joint_torque',
                                                magnitude=magnitude, start_s=0.003,
                                                duration_s=0.004, **extra)]})
    c = CommFaults(0.001, sched)
    return [c.deliver(k, k * 0.001, 'joint_torque', (float(k),)) for k in range(10)]


def test_comm_faults_message_level():
    stamps = lambda out: [[m[0] for m in o] for o in out]          # noqa: E731
    assert stamps(comm('cable_break')) == [[0], [1], [2], [], [], [], [], [7], [8], [9]]
    assert stamps(comm('msg_stale')) == [[0], [1], [2], [2], [2], [2], [2], [7], [8], [9]]
    assert stamps(comm('msg_reorder')) == [[0], [1], [2], [], [4, 3], [], [6, 5], [7], [8],
                                           [9]]
    # in transit when the fault ends: delivered when due, after the undelayed newer ones
    assert stamps(comm('msg_delay', 0.002)) == [[0], [1], [2], [], [], [3], [4], [5, 7], [6, 8],
                                                [9]]


def test_command_faults():
    sched = Schedule.from_dict({'faults': [
        dict(kind='command_late', magnitude=0.002, start_s=0.002, duration_s=0.003),
        dict(kind='command_missing', start_s=0.006, duration_s=0.002)]})
    c = CommandFaults(0.001, sched)
    out = [c.apply(k, k * 0.001, float(k)) for k in range(10)]
    assert out == [0.0, 1.0, 0.0, 1.0, 2.0, 5.0, 5.0, 5.0, 8.0, 9.0]


def test_every_kind_has_a_signature_test():
    """Guard: adding a kind to the catalogue needs a test here."""
    import inspect
    import sys
    src = inspect.getsource(sys.modules[__name__])
    missing = [k for k in KINDS if f"'{k}'" not in src]
    assert missing == []


def test_every_catalogue_kind_has_its_action():
    """A new plant or sensor fault kind in the catalogue fails here until the injector acts."""
    from joint_faults.catalogue import KINDS
    from joint_sim.faults.plant import _PLANT_ACTIONS
    from joint_sim.faults.sensors import _SENSOR_ACTIONS
    plant = {k for k, spec in KINDS.items() if spec.acts_in == 'plant'}
    sensors = {k for k, spec in KINDS.items() if spec.acts_in == 'sensors'}
    assert set(_PLANT_ACTIONS) == plant
    # the encoder faults act inside the encoder model (SensorFaults.encoders), not on outputs
    assert set(_SENSOR_ACTIONS) == sensors - {'encoder_skip', 'encoder_line_loss'}
