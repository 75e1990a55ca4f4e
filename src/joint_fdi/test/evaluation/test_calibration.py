"""Threshold calibration: closed-form thresholds, input checks and the fdi_calibrate CLI."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from joint_fdi.core.signals import (
    CHANGE_SLICE, N_RES, RESIDUAL_INDEX, RESIDUAL_NAMES, RESIDUALS, availability,
)
from joint_fdi.core.thresholds import ThresholdError, Thresholds
from joint_fdi.core.tolerances import ModelTolerances
from joint_fdi.evaluation.calibration import (
    CalibrationError, calibrate_from_runs, fault_free_outputs, fault_free_residuals, main,
    parse_seeds, simulated_run_labels,
)
from joint_fdi.evaluation.simulated_runs import recording_from_sim
from joint_sim.params import load_params
from joint_sim.simulate import simulate

NOT_CHANGE = np.ones(N_RES, dtype=bool)
NOT_CHANGE[CHANGE_SLICE] = False


def _runs(rng: np.random.Generator) -> list[tuple[str, np.ndarray]]:
    a = rng.normal(size=(50, N_RES))
    b = 3.0 * rng.normal(size=(80, N_RES))
    a[:, 0] = np.nan                  # residual 0 never evaluated
    b[:, 0] = np.nan
    a[:10, 1] = np.nan                # residual 1 partly not evaluated
    b[:, 2] = np.nan                  # residual 2 only in run a
    return [('a', a), ('b', b)]


def test_threshold_is_margin_times_fault_free_max() -> None:
    runs = _runs(np.random.default_rng(1))
    th = calibrate_from_runs(runs, margin=1.7, extra_sources=('command: x',))
    peak = np.nanmax(np.abs(np.vstack([r for _, r in runs])[:, 1:]), axis=0)
    keep = NOT_CHANGE[1:]
    np.testing.assert_allclose(th.values[1:][keep], 1.7 * peak[keep], rtol=0, atol=0)
    np.testing.assert_allclose(th.fault_free_max[1:], peak, rtol=0, atol=0)
    # plain residual arrays: the fixed thresholds alone, the change tests off
    assert np.all(np.isinf(th.values[CHANGE_SLICE])) and not th.dynamic
    # residual 2 only seen in run a
    assert th.values[2] == 1.7 * np.max(np.abs(runs[0][1][:, 2]))
    assert th.values[0] == math.inf and math.isnan(th.fault_free_max[0])
    assert th.margin == 1.7
    assert th.sources == ('command: x', 'a', 'b')


def test_constant_residual_closed_form() -> None:
    r = np.tile(np.linspace(-2.0, 1.0, N_RES + 1)[:N_RES], (20, 1))   # -2 .. 0.89
    r[:, 3] = 0.0                                   # always exactly zero
    th = calibrate_from_runs([('c', r)], margin=1.5)
    expect = 1.5 * np.abs(r[0])
    expect[expect == 0.0] = 1e-12                   # a threshold must be > 0
    expect[CHANGE_SLICE] = np.inf                   # fixed thresholds: no change tests
    # the bus fit's shares are no finer than the bus check
    lim = expect[RESIDUAL_INDEX['lim_u_dc']]
    for name in ('est_u_dc', 'est_u_bus'):
        i = RESIDUAL_INDEX[name]
        expect[i] = max(expect[i], lim)
    assert th.values[RESIDUAL_INDEX['est_u_dc']] == lim    # (their value here is the smaller)
    np.testing.assert_allclose(th.values, expect, rtol=1e-15, atol=0)


def test_bad_input_raises_threshold_error() -> None:
    with pytest.raises(ThresholdError, match='at least one'):
        calibrate_from_runs([])
    with pytest.raises(ThresholdError, match='shape'):
        calibrate_from_runs([('x', np.zeros((10, N_RES - 1)))])
    with pytest.raises(ThresholdError, match='shape'):
        calibrate_from_runs([('x', np.zeros(N_RES))])
    with pytest.raises(ThresholdError, match='margin'):
        calibrate_from_runs([('x', np.ones((3, N_RES)))], margin=0.5)
    assert issubclass(ThresholdError, ValueError)


def test_parse_seeds() -> None:
    assert parse_seeds('0-4') == (0, 1, 2, 3, 4)
    assert parse_seeds('0,2,5') == (0, 2, 5)
    assert parse_seeds('0-1,7') == (0, 1, 7)
    for bad in ('3-1', 'x', '', '1,,2', '-1'):
        with pytest.raises(CalibrationError):
            parse_seeds(bad)


def test_run_grid_is_validated() -> None:
    grid = simulated_run_labels((0, 1), ('thesis',), (1.0,), (0.0, 5.0), ('full', 'prototype'))
    assert len(grid) == 8
    for kw in ({'trajectories': ('circle',)}, {'variants': ('half',)}, {'durations_s': (0.0,)},
               {'loads_nm': (math.nan,)}, {'seeds': (-1,)}, {'seeds': ()}):
        args = {'seeds': (0,), 'trajectories': ('thesis',), 'durations_s': (1.0,),
                'loads_nm': (0.0,), 'variants': ('full',)}
        args.update(kw)
        with pytest.raises(CalibrationError):
            simulated_run_labels(**args)
    assert issubclass(CalibrationError, ValueError)


def test_fault_free_residuals_variants() -> None:
    runs = fault_free_residuals((0,), ('thesis',), (0.6,), (0.0,), ('full', 'prototype'))
    assert [lbl for lbl, _ in runs] == ['sim:thesis:seed=0:load=0Nm:0.6s:full',
                                        'sim:thesis:seed=0:load=0Nm:0.6s:prototype']
    full, proto = runs[0][1], runs[1][1]
    assert full.shape == proto.shape == (600, N_RES)
    # warm-up (0.3 s): nothing evaluated; afterwards every residual of the variant is
    # (the direct quotients est_k / est_n are NaN where the deflection is exactly zero)
    assert np.all(np.isnan(full[:299]))
    # (but the order spectra: their first window needs 8 motor revolutions)
    quick = [i for i, r in enumerate(RESIDUALS) if r.method != 'signal']
    assert np.all(np.mean(np.isfinite(full[310:, quick]), axis=0) > 0.99)
    proto_enabled = availability(('link_encoder', 'motor_encoder', 'joint_torque',
                                  'i_q')).enabled
    assert 'obs_q' in proto_enabled and 'obs_i1' not in proto_enabled
    for name in RESIDUAL_NAMES:
        col = proto[310:, RESIDUAL_INDEX[name]]
        if name in proto_enabled and RESIDUALS[RESIDUAL_INDEX[name]].method != 'signal':
            assert np.mean(np.isfinite(col)) > 0.99, name
        elif name in proto_enabled:
            continue
        else:
            assert np.all(np.isnan(col)), name


def test_cli_writes_a_file_thresholds_load_reads(tmp_path, capsys) -> None:
    out = tmp_path / 'th.yaml'
    argv = ['--simulate', '--seeds', '0', '--trajectories', 'thesis', '--duration-s', '0.6',
            '--loads', '0', '--variants', 'full,prototype', '--margin', '2', '--out', str(out)]
    assert main(argv) == 0
    th = Thresholds.load(out)
    tol = ModelTolerances.load()
    ref = calibrate_from_runs(fault_free_outputs((0,), ('thesis',), (0.6,), (0.0,),
                                                 ('full', 'prototype'), tolerances=tol),
                              margin=2.0, tolerances=tol)
    np.testing.assert_array_equal(th.values, ref.values)
    np.testing.assert_array_equal(th.dyn_base, ref.dyn_base)
    np.testing.assert_array_equal(th.dyn_slopes, ref.dyn_slopes)
    assert th.margin == 2.0 and th.tolerances == tol
    assert th.sources[0] == 'command: fdi_calibrate ' + ' '.join(argv)
    assert th.sources[1:] == ref.sources
    text = capsys.readouterr().out
    assert 'obs_q' in text and 'threshold' in text


@pytest.mark.parametrize('argv, message', [
    ([], 'nothing to calibrate'),
    (['--simulate', '--seeds', '4-2'], '--seeds'),
    (['--simulate', '--trajectories', 'circle'], 'trajectory'),
    (['--simulate', '--variants', 'half'], 'variant'),
    (['--simulate', '--margin', '0.5'], '--margin'),
    (['--simulate', '--duration-s', 'abc'], '--duration-s'),
    (['/nonexistent/bag'], 'bag'),
    (['--simulate', '--tolerances', '/nonexistent/tol.yaml'], 'tolerances file'),
    (['--simulate', '--fdi-params', '/nonexistent/p.yaml'], 'FDI parameter file'),
])
def test_cli_bad_input_exit_2_nothing_written(tmp_path, capsys, argv, message) -> None:
    out = tmp_path / 'th.yaml'
    assert main(argv + ['--out', str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_check_mode_validates_shipped_thresholds_and_catches_tight_ones(tmp_path, capsys):
    """``--check``: a held-out fault-free run passes the shipped file; halved thresholds fail."""
    run = ['--simulate', '--seeds', '13', '--trajectories', 'thesis', '--duration-s', '2',
           '--loads', '0', '--variants', 'full,full_no_trace']
    assert main(run + ['--check']) == 0
    out = capsys.readouterr().out
    assert 'false alarms: 0 flagged samples, 0 samples with a verdict, in 2 runs' in out
    th = Thresholds.load()
    tight = Thresholds(values=th.values * 0.5, values_no_trace=th.values_no_trace * 0.5)
    tight.save(tmp_path / 'tight.yaml')
    assert main(run + ['--check', str(tmp_path / 'tight.yaml')]) == 1
    assert 'false alarms: 0 flagged' not in capsys.readouterr().out


# ----------------------------------------------------------------------------- issue 13 bugs
SHORT = ['--simulate', '--seeds', '0,1', '--trajectories', 'thesis,prototype', '--duration-s',
         '1,2', '--loads', '0', '--variants', 'full,prototype,full_no_trace']


def _flagged(capsys) -> str:
    return next(line for line in capsys.readouterr().out.splitlines()
                if line.startswith('false alarms:'))


def test_check_on_the_calibration_runs_flags_nothing_by_construction(tmp_path, capsys):
    """Issue 13: calibrating and then --check on the same runs flagged samples (the envelope
    was fitted on block maxima only).  With a margin of 1 nothing may be left to chance."""
    out = tmp_path / 'th.yaml'
    assert main(SHORT + ['--margin', '1', '--out', str(out)]) == 0
    capsys.readouterr()
    assert main(SHORT + ['--margin', '1', '--check', str(out)]) == 0
    assert _flagged(capsys) == ('false alarms: 0 flagged samples, 0 samples with a verdict, '
                                'in 24 runs')


def test_fixed_thresholds_turn_the_change_tests_off(tmp_path, capsys):
    """Issue 13: --fixed wrote change-test thresholds of 1e-12, whose check then flagged."""
    out = tmp_path / 'fixed.yaml'
    assert main(SHORT + ['--fixed', '--out', str(out)]) == 0
    th = Thresholds.load(out)
    assert not th.dynamic and np.all(np.isinf(th.values[CHANGE_SLICE]))
    capsys.readouterr()
    assert main(SHORT + ['--check', str(out)]) == 0
    assert _flagged(capsys).startswith('false alarms: 0 flagged samples, 0 samples')


def test_tolerances_are_written_or_left_out(tmp_path):
    run = ['--simulate', '--seeds', '0', '--trajectories', 'thesis', '--duration-s', '0.6',
           '--loads', '0', '--variants', 'full']
    assert main(run + ['--out', str(tmp_path / 'a.yaml')]) == 0
    assert Thresholds.load(tmp_path / 'a.yaml').tolerances == ModelTolerances.load()
    assert main(run + ['--tolerances', 'none', '--out', str(tmp_path / 'b.yaml')]) == 0
    bare = Thresholds.load(tmp_path / 'b.yaml')
    assert bare.tolerances is None
    custom = ModelTolerances((ModelTolerances.load()['bus_voltage'],))
    custom.save(tmp_path / 'tol.yaml')
    assert main(run + ['--tolerances', str(tmp_path / 'tol.yaml'), '--out',
                       str(tmp_path / 'c.yaml')]) == 0
    assert Thresholds.load(tmp_path / 'c.yaml').tolerances == custom
    # the tolerance terms widen the thresholds: the change tests see the residuals beyond them
    th = Thresholds.load(tmp_path / 'a.yaml')
    assert np.all(th.values[CHANGE_SLICE][np.isfinite(th.values[CHANGE_SLICE])] > 0.0)


def _csv(path: Path, period_s: float, seed: int) -> Path:
    """A prototype-signal CSV log of a simulated run, every ``period_s`` (from 1 kHz)."""
    res = simulate(load_params(overrides={'trajectory.kind': 'prototype', 'sim.seed': seed}),
                   4.0)
    rec = recording_from_sim(res, inputs=('q', 'theta_m', 'tau_j', 'i_q'))
    step = int(round(period_s / 1e-3))
    rows = np.column_stack([rec.t[::step], rec.u[::step, :3], rec.u[::step, 6]])
    np.savetxt(path, rows, delimiter=',', header='t,q,theta_m,tau_j,i_q', comments='')
    return path


def _mapping(path: Path) -> Path:
    path.write_text(yaml.safe_dump({'fdi_mapping': {
        'time_column': 't', 'inputs': {n: {'column': n} for n in ('q', 'theta_m', 'tau_j',
                                                                  'i_q')}}}))
    return path


def test_logs_of_another_rate_calibrate_and_check_on_their_own_grid(tmp_path, capsys):
    """A 200 Hz log: processed as replay does (its own grid, for_period); check: nothing."""
    logs = [str(_csv(tmp_path / f'log{k}.csv', 5e-3, k)) for k in (0, 1)]
    m = str(_mapping(tmp_path / 'map.yaml'))
    out = tmp_path / 'th.yaml'
    assert main(logs + ['--mapping', m, '--out', str(out)]) == 0, capsys.readouterr().err
    th = Thresholds.load(out)
    assert th.sources[1:] == tuple(f'bag:{p}' for p in logs)
    capsys.readouterr()
    assert main(logs + ['--mapping', m, '--check', str(out)]) == 0
    assert _flagged(capsys).startswith('false alarms: 0 flagged samples, 0 samples')
    # one calibration, one rate; a simulation is at the FDI's own 1 kHz
    other = str(_csv(tmp_path / 'fast.csv', 2e-3, 2))
    assert main([logs[0], other, '--mapping', m, '--out', str(tmp_path / 'x.yaml')]) == 2
    err = capsys.readouterr().err
    assert 'fast.csv' in err and 'calibrate each rate on its own' in err
    assert main([logs[0], '--simulate', '--mapping', m, '--out', str(tmp_path / 'x.yaml')]) == 2
    assert 'calibrate them separately' in capsys.readouterr().err
    assert not (tmp_path / 'x.yaml').exists()


def test_unreadable_logs_exit_2_naming_the_file(tmp_path, capsys):
    bad = tmp_path / 'bad.csv'
    bad.write_text('t,q\n0,abc\n')
    m = str(_mapping(tmp_path / 'map.yaml'))
    assert main([str(bad), '--mapping', m, '--out', str(tmp_path / 'o.yaml')]) == 2
    assert 'bad.csv' in capsys.readouterr().err
    assert main([str(bad), '--out', str(tmp_path / 'o.yaml')]) == 2
    assert 'bad.csv' in capsys.readouterr().err
    assert not (tmp_path / 'o.yaml').exists()
