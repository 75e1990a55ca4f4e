"""Slow drifts as conditions: estimates on plants whose parameters moved, within or beyond."""
from __future__ import annotations

import math

import pytest

from joint_fdi.core.conditions import DRIFT_TIME_S, track_conditions
from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.core.tolerances import ModelTolerances
from joint_fdi.evaluation.simulated_runs import recording_from_sim
from joint_sim.params import load_params
from joint_sim.simulate import simulate

FP = load_fdi_params()
R, KE, KT = (FP.model.resistance_ohm, 0.1437, FP.model.torque_constant_nm_per_a)
TAU_S = 2.0                 # a short averaging time: 8 s runs settle


def _conditions(overrides: dict, inputs=None, trajectory: str = 'thesis'):
    p = load_params(overrides={'trajectory.kind': trajectory, 'sim.seed': 3, **overrides})
    rec = recording_from_sim(simulate(p, 8.0), inputs=inputs)
    core = FdiCore(FP, Thresholds.load(), rec.groups)
    out = core.run_recording(rec)
    return out, track_conditions(core, rec, out, time_constant_s=TAU_S)


@pytest.fixture(scope='module')
def nominal():
    return _conditions({})[1]


def test_nominal_plant_is_within_every_tolerance(nominal):
    assert DRIFT_TIME_S >= 50 * FP.processing.glr_window_s
    for name in ('bus_voltage', 'winding_resistance', 'magnet_constant', 'motor_friction'):
        c = nominal[name]
        assert math.isfinite(c.estimate) and c.within is True, (name, c)
    assert nominal['winding_resistance'].estimate == pytest.approx(R, rel=0.05)
    assert nominal['magnet_constant'].estimate == pytest.approx(KT, rel=0.01)
    assert nominal['bus_voltage'].estimate == pytest.approx(48.0, abs=0.05)
    doc = nominal.summary()
    assert doc['time_constant_s'] == TAU_S and doc['fault_window_s'] == 0.128
    entry = doc['conditions']['winding_resistance']
    assert entry['within_tolerance'] is True and entry['unit'] == 'ohm'
    assert 'winding_resistance' in nominal.report()


def test_warm_winding_weak_magnet_and_low_battery_are_estimated_not_flagged():
    out, c = _conditions({'motor.resistance_ohm': 1.2 * R,
                          'motor.bemf_constant_vs_per_rad': 0.96 * KE,
                          'inverter.bus_voltage_v': 44.0})
    assert not out.flags.any()
    assert c['winding_resistance'].estimate == pytest.approx(1.2 * R, rel=0.04)
    assert c['magnet_constant'].estimate == pytest.approx(0.96 * KT, rel=0.01)
    assert c['bus_voltage'].estimate == pytest.approx(44.0, abs=0.05)
    assert all(c[n].within is True for n in ('winding_resistance', 'magnet_constant',
                                             'bus_voltage'))
    # a drift: the estimate moves by a small share of its tolerance per second
    assert c['winding_resistance'].max_rate_per_s < 0.25 * 0.25 * R


def test_beyond_the_tolerance_the_condition_says_so():
    _, c = _conditions({'motor.resistance_ohm': 1.45 * R, 'inverter.bus_voltage_v': 39.0})
    assert c['winding_resistance'].estimate == pytest.approx(1.45 * R, rel=0.05)
    assert c['winding_resistance'].within is False
    assert c['bus_voltage'].within is False and c['bus_voltage'].hi < 42.0


def test_friction_level_and_what_cannot_be_estimated():
    _, base = _conditions({}, inputs=('q', 'theta_m', 'tau_j', 'i_q'))
    _, warm = _conditions({'motor_friction.coulomb_nm': 1.5 * 0.077,
                           'motor_friction.static_nm': 1.5 * 0.10},
                          inputs=('q', 'theta_m', 'tau_j', 'i_q'))
    ratio = warm['motor_friction'].estimate / base['motor_friction'].estimate
    assert 1.3 < ratio < 1.55
    # the prototype's signals carry no line currents, bus voltage or command
    for name in ('winding_resistance', 'magnet_constant', 'bus_voltage'):
        assert math.isnan(base[name].estimate) and base[name].within is None
        assert base[name].note.startswith('needs')
    # without a declared tolerance: estimated, no judgement
    rec_core = FdiCore(FP, Thresholds.load(), ('link_encoder', 'motor_encoder', 'joint_torque',
                                                'i_q'), tolerances=ModelTolerances())
    assert rec_core.propagation is None
