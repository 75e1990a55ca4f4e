"""The bound on a rotor-angle error's line-current observer residual, and what it exonerates.

Against the arithmetic of :mod:`joint_fdi.core.angle_bound` (4 K_e max|table| |w| / R times the
margin, |w| the largest motor speed over the window, bounded through the spring without
theta_m), the isolator's use of it, and one simulated drive fault and one theta_m fault.
"""
from __future__ import annotations

import numpy as np
import pytest

from joint_fdi.core import angle_bound as ab
from joint_fdi.core.isolation import Isolator, members
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.signals import (
    GROUP_NAMES, IN_Q, IN_TAU_J, IN_THETA_M, N_GROUPS, N_IN, N_RES, RESIDUAL_INDEX, availability,
)

DT = 1e-3


@pytest.fixture(scope='module')
def params():
    return load_fdi_params()


def _bound(params, groups=GROUP_NAMES, line_observer=True):
    return ab.AngleBound(params, params.bemf_table(), groups, line_observer)


def _inputs(n, theta_m=0.0, q=0.0, tau_j=0.0):
    u = np.zeros((n, N_IN))
    u[:, IN_THETA_M], u[:, IN_Q], u[:, IN_TAU_J] = theta_m, q, tau_j
    return u


def test_the_bound_is_the_largest_current_an_angle_error_makes_at_the_motor_speed(params):
    m = params.model
    coef = ab.MARGIN * 4.0 * m.bemf_constant_vs_per_rad / m.resistance_ohm
    n = 40
    t = DT * np.arange(n)
    valid = np.ones((n, N_GROUPS), np.uint8)
    # theta_m turns at 2 rad/s, q and tau_J agree with it (theta_m / N = q + tau_J / K)
    u = _inputs(n, theta_m=2.0 * t, q=2.0 * t / m.gear_ratio)
    b = _bound(params).run(t, u, valid)
    assert np.isinf(b[0])                           # no speed before a second sample
    np.testing.assert_allclose(b[20:], coef * 2.0, rtol=1e-4)
    # theta_m frozen (a wrong reading) while the spring says the motor turns: the spring's
    # speed bounds it
    frozen = _inputs(n, theta_m=0.0, q=2.0 * t / m.gear_ratio)
    np.testing.assert_allclose(_bound(params).run(t, frozen, valid)[20:], coef * 2.0,
                               rtol=1e-4)
    # a torque change is a motor motion against the link: 100 N m/s through K
    spring = _inputs(n, tau_j=100.0 * t)
    np.testing.assert_allclose(_bound(params).run(t, spring, valid)[20:],
                               coef * m.gear_ratio * 100.0 / m.stiffness_nm_per_rad,
                               rtol=1e-3)


def test_the_window_forgets_a_fast_moment_and_a_gap_resets(params):
    m = params.model
    window = ab.WINDOW_TAUS * m.inductance_h / m.resistance_ohm
    n = 100
    t = DT * np.arange(n)
    th = np.zeros(n)
    th[30:] = 0.05                                  # one jump of 50 rad/s at 30 ms
    valid = np.ones((n, N_GROUPS), np.uint8)
    b = _bound(params).run(t, _inputs(n, theta_m=th), valid)
    coef = ab.MARGIN * 4.0 * m.bemf_constant_vs_per_rad / m.resistance_ohm
    # the first sample has no speed: infinite until the window forgets it
    assert np.all(np.isinf(b[:int(window / DT)])) and b[25] == 0.0
    k_end = int(np.ceil((0.030 + window) / DT)) + 1
    np.testing.assert_allclose(b[30:k_end - 1], coef * 50.0, rtol=1e-4)
    assert np.all(b[k_end + 1:] == 0.0)             # at rest: any residual beyond the floor
    valid[60, GROUP_NAMES.index('link_encoder')] = 0
    b = _bound(params).run(t, _inputs(n, theta_m=th), valid)
    assert np.isinf(b[60]) and np.isinf(b[61]) and b[25] == 0.0


def test_step_equals_run_and_missing_readings_exclude_nothing(params):
    n = 30
    t = DT * np.arange(n)
    rng = np.random.default_rng(1)
    u = _inputs(n, theta_m=np.cumsum(rng.normal(0, 1e-3, n)), q=np.cumsum(rng.normal(0, 1e-5, n)),
                tau_j=rng.normal(0, 0.03, n))
    valid = np.ones((n, N_GROUPS), np.uint8)
    live = _bound(params)
    assert [live.step(ti, ui, vi) for ti, ui, vi in zip(t, u, valid)] == \
        list(_bound(params).run(t, u, valid))
    no_torque = [g for g in GROUP_NAMES if g != 'joint_torque']
    assert np.all(np.isinf(_bound(params, no_torque).run(t, u, valid)))
    assert np.all(np.isinf(_bound(params, line_observer=False).run(t, u, valid)))


def _flags(*names):
    f = np.zeros(N_RES, bool)
    for name in names:
        f[RESIDUAL_INDEX[name]] = True
    return f


def test_a_residual_beyond_the_bound_exonerates_the_motor_encoder():
    av = availability(GROUP_NAMES)
    f = _flags('obs_i2')              # one line off: its sensor, the bus reading, theta_m
    r = np.zeros(N_RES)
    r[RESIDUAL_INDEX['obs_i2']] = 5.0
    assert 'motor_encoder' in members(Isolator(av, hold_s=0.5).step(1.0, f, None, r, 6.0))
    assert 'motor_encoder' in members(Isolator(av, hold_s=0.5).step(1.0, f, None, r))
    # below the floor the bound does not count
    small = r.copy()
    small[RESIDUAL_INDEX['obs_i2']] = 0.8
    assert 'motor_encoder' in members(Isolator(av, hold_s=0.5).step(1.0, f, None, small, 0.0))
    iso = Isolator(av, hold_s=0.5)
    v = iso.step(1.0, f, None, r, 2.0)
    assert 'motor_encoder' not in members(v) and 'current_sensor_2' in members(v)
    # for the rest of the flags' run
    assert 'motor_encoder' not in members(iso.step(1.001, f, None, r, 50.0))
    # the rule named theta_m alone: the line currents' other sources, the drive first
    enc = _flags('obs_i1', 'obs_i2', 'obs_q', 'par_none')
    assert Isolator(av, hold_s=0.5).step(1.0, enc, None, r) == 'motor_encoder'
    v = Isolator(av, hold_s=0.5).step(1.0, enc, None, r, 2.0)
    assert members(v)[0] == 'inverter_motor' and 'motor_encoder' not in members(v)


@pytest.mark.parametrize('fault, trajectory, encoder_kept', [
    ({'kind': 'balanced_closed', 'target': 'odd'}, 'prototype', False),
    ({'kind': 'sensor_offset', 'target': 'theta_m', 'magnitude': 0.6}, 'thesis', True),
])
def test_simulated_drive_and_encoder_faults(fault, trajectory, encoder_kept):
    from collections import Counter
    from joint_faults.schedule import Schedule
    from joint_fdi.core.detector import FdiCore
    from joint_fdi.core.thresholds import Thresholds
    from joint_fdi.evaluation.simulated_runs import recording_from_sim, simulate_plant
    from joint_sim.params import load_params
    p = load_params(overrides={'trajectory.kind': trajectory, 'sim.seed': 0})
    sched = Schedule.from_dict({'faults': [{'id': 'x', 'start_s': 1.5, **fault}]})
    res, _ = simulate_plant(p, 'nominal', 2.5, sched)
    out = FdiCore(load_fdi_params(), Thresholds.load(),
                  recording_from_sim(res).groups).run_recording(recording_from_sim(res))
    after = [v for t, v in zip(out.t, out.verdict) if t >= 1.5 and v]
    held = Counter(after).most_common(1)[0][0]
    assert ('motor_encoder' in members(held)) == encoder_kept, held
