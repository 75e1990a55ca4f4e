"""Closed-loop runs: tracking, determinism, line currents, outputs, trajectories, tables."""
from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from joint_sim.params import load_params
from joint_sim.plant.tables import TableError, bemf_tables, cogging_table
from joint_sim.simulate import SimulationError, simulate, tracking_summary
from joint_sim.trajectories import reference, trajectory_kernel


@pytest.fixture(scope='module')
def run3():
    return simulate(load_params(), 3.0)


def test_thesis_trajectory_tracked_a_little_behind(run3):
    """q* follows q_id = 5 deg sin(pi t): rms error < 0.3 deg, lagging by 1..50 ms (Fig. 4.8)."""
    s = tracking_summary(run3)
    assert s['rms_error_rad'] < math.radians(0.3)
    assert 0.001 <= s['lag_s'] <= 0.05
    # after removing the lag the residual error is small compared with the amplitude
    assert s['rms_error_after_lag_rad'] < 0.02 * math.radians(5.0)
    # motor position in link coordinates stays close to q (Fig. 4.8: almost equal)
    n = run3.params.mechanics.gear_ratio
    assert np.max(np.abs(run3.true['theta_m'] / n - run3.true['q'])) < 2e-3


def test_true_line_currents_sum_to_zero(run3):
    """Eq. 4.3: i1 + i2 + i3 = 0 exactly (to round-off, 1e-12 A)."""
    tot = run3.true['i1'] + run3.true['i2'] + run3.true['i3']
    assert np.max(np.abs(tot)) < 1e-12
    assert np.max(np.abs(run3.true['i1'])) > 0.3


def test_measured_signals_close_to_true(run3):
    """Sensor outputs differ from the true signals by noise/quantization only (bounds in SI)."""
    tr, me = run3.true, run3.measured
    assert np.max(np.abs(me['q'] - tr['q'])) <= 2 * math.pi / 36000 + 1e-12
    assert np.max(np.abs(me['theta_m'] - tr['theta_m'])) <= 2 * math.pi / 20000 + 1e-12
    assert np.std(me['tau_j'] - tr['tau_j']) < 0.6          # 0.5 N m ripple + 0.03 noise
    assert np.std(me['i1'] - tr['i1']) < 0.05


def test_outputs_have_names_and_units(run3):
    for group in (run3.true, run3.measured, run3.command, run3.period):
        for name, arr in group.items():
            assert arr.shape == run3.t.shape
            assert name in run3.units
            assert np.all(np.isfinite(arr))
    for name in ('q', 'theta_m', 'tau_j', 'i1', 'i2', 'i3', 'tau_m', 'tau_f', 'tau_d'):
        assert name in run3.true
    for name in ('duty_a', 'duty_b', 'duty_c'):
        d = run3.period[name]
        assert np.all((d >= 0.0) & (d <= 1.0))


def test_same_seed_identical_other_seed_different():
    p = load_params(overrides={'sim.seed': 7})
    a = simulate(p, 0.3)
    b = simulate(p, 0.3)
    for group in ('true', 'measured', 'command', 'period'):
        for name in getattr(a, group):
            assert_array_equal(getattr(a, group)[name], getattr(b, group)[name])
    c = simulate(load_params(overrides={'sim.seed': 8}), 0.3)
    assert not np.array_equal(a.measured['tau_j'], c.measured['tau_j'])


def test_prototype_trajectory_reaches_each_waypoint():
    p = load_params(overrides={'trajectory.kind': 'prototype'})
    tk = trajectory_kernel(p.trajectory)
    seg = p.trajectory.move_time_s + p.trajectory.dwell_time_s
    for j, wp in enumerate(p.trajectory.waypoints_rad):
        q, dq, ddq = reference(tk, j * seg + p.trajectory.move_time_s + 1e-9)
        assert_allclose(q, wp, atol=1e-9)
        assert abs(dq) < 1e-6
    res = simulate(p, 2.5 * 3)
    q_end = res.true['q'][-1]
    assert abs(q_end - p.trajectory.waypoints_rad[-1]) < math.radians(0.5)


def test_tables_from_csv(tmp_path):
    th = np.linspace(0, 2 * math.pi, 721)[:-1]
    shape = np.sin(th) + 0.1 * np.sin(5 * th)
    f = tmp_path / 'bemf.csv'
    np.savetxt(f, np.column_stack([th, shape]), delimiter=',', header='theta_e_rad,lambda_ab')
    tab = bemf_tables(str(f))
    assert tab.shape[0] == 3
    assert_allclose(tab[0][::100], (np.sin(th) + 0.1 * np.sin(5 * th))[::20][:tab[0][::100].size],
                    atol=2e-3)
    g = tmp_path / 'cog.csv'
    np.savetxt(g, np.column_stack([th, 0.01 * np.cos(th)]), delimiter=',')
    assert_allclose(cogging_table(0.0, 0, str(g))[0], 0.01, rtol=1e-6)
    bad = tmp_path / 'bad.csv'
    bad.write_text('0,1\n0.5,2\n0.4,3\n1.0,0\n')
    with pytest.raises(TableError, match='strictly increasing'):
        bemf_tables(str(bad))
    with pytest.raises(TableError, match='cannot read'):
        cogging_table(0.0, 0, str(tmp_path / 'missing.csv'))


def test_bad_duration_refused():
    with pytest.raises(SimulationError, match='duration_s'):
        simulate(load_params(), -1.0)
