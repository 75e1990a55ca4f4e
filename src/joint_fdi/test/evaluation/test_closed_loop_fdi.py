"""The FDI and the supervisor in the offline closed loop: the open loop until the first action."""
from __future__ import annotations

import json
import math

import numpy as np
from numpy.testing import assert_array_equal
import pytest

from joint_faults.schedule import Schedule
from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.evaluation.closed_loop import (
    BENCH_FAULTS, ClosedLoopError, main, markdown, reaction_benchmark, run_closed_loop,
)
from joint_fdi.evaluation.simulated_runs import recording_from_sim
from joint_fdi.online.fault_management import load_policy
from joint_sim.controller import MODE_NORMAL, MODE_TOLERANT
from joint_sim.faults import Injector
from joint_sim.params import load_params
from joint_sim.simulate import simulate

ONSET_S = 0.8
DUR_S = 1.6


@pytest.fixture(scope='module')
def params():
    return load_params(None, {'sim.duration_s': DUR_S})


def _sched(kind: str, target: str, **kw) -> Schedule:
    return Schedule.from_dict({'faults': [dict(kw, id='f', kind=kind, target=target,
                                               start_s=ONSET_S)]})


def _offline(res):
    """The existing offline pipeline on a finished run (what the campaign does)."""
    rec = recording_from_sim(res)
    return FdiCore(load_fdi_params(), Thresholds.load(), rec.groups).run_recording(rec)


def _same_rows(a, b):
    return np.all((a == b) | (np.isnan(a) & np.isnan(b)), axis=1)


@pytest.mark.parametrize('kind, target', [('sensor_zero', 'theta_m'),
                                          ('cable_break', 'motor_encoder')])
def test_reaction_off_is_the_open_loop_with_its_offline_residuals(params, kind, target):
    sched = _sched(kind, target)
    cl = run_closed_loop(params, sched, None, DUR_S)
    plain = simulate(params, DUR_S, faults=Injector(params, sched))
    for name, arr in plain.true.items():
        assert_array_equal(cl.sim.true[name], arr, err_msg=name)
    assert_array_equal(cl.sim.command['tau_m_des'], plain.command['tau_m_des'])
    off = _offline(plain)
    assert_array_equal(cl.residuals, off.residuals)
    assert_array_equal(cl.flags, off.flags)
    assert cl.verdict == off.verdict
    assert cl.changes == [] and set(cl.requested) == {'none'}
    # the fault is seen (otherwise the comparison says little)
    assert any(v for v in cl.verdict[int(ONSET_S * 1000):])


def test_reaction_on_equals_the_open_loop_until_its_first_action(params):
    sched = _sched('sensor_zero', 'theta_m')
    off = run_closed_loop(params, sched, None, DUR_S)
    on = run_closed_loop(params, sched, load_policy(), DUR_S)
    first = on.first_action
    assert first is not None
    k, period, action, verdict = first
    assert (action, verdict) == ('tolerate_motor_encoder', 'motor_encoder')
    assert ONSET_S * 1000 <= k < ONSET_S * 1000 + 50 and period == k
    same = _same_rows(on.residuals, off.residuals)
    # every sample up to the one the action was decided on; the command changes from k + 1 on
    assert same[:k + 1].all()
    assert not same[k + 1:].all()
    assert_array_equal(on.sim.mode[:k + 1], MODE_NORMAL)
    assert_array_equal(on.sim.mode[k + 1:], MODE_TOLERANT)
    assert on.requested[k] == 'none' and on.requested[k + 1] == action
    q_d = off.sim.command['q_d']
    dev_on = np.max(np.abs(on.sim.true['q'] - q_d)[k:])
    dev_off = np.max(np.abs(off.sim.true['q'] - q_d)[k:])
    assert dev_on < math.radians(1.0) < math.radians(30.0) < dev_off


def test_a_silent_stream_is_acted_on_after_the_alignment_window(params):
    """A cable break: the samples wait for the window, so does the action (as in the graph)."""
    cl = run_closed_loop(params, _sched('cable_break', 'motor_encoder'), load_policy(), DUR_S)
    k, period, action, verdict = cl.first_action
    assert (action, verdict) == ('tolerate_motor_encoder', 'comm:motor_encoder')
    window = int(round(load_fdi_params().processing.align_window_s * 1000))
    assert period - k >= window - 1
    assert_array_equal(cl.sim.mode[period + 1:], MODE_TOLERANT)


def test_unknown_input_is_refused(params):
    with pytest.raises(ClosedLoopError, match='unknown FDI input'):
        run_closed_loop(params, None, None, 0.01, inputs=['q', 'x'])


def test_reaction_benchmark_scores_on_the_true_signals():
    faults = [f for f in BENCH_FAULTS if f[0] in ('sensor_zero theta_m', 'no fault')]
    out = reaction_benchmark(faults, (('thesis', 0.5, 1.0),))
    assert [r['fault'] for r in out['rows']] == ['sensor_zero theta_m', 'no fault']
    zero, free = out['rows']
    assert zero['on']['first_action'] == 'tolerate_motor_encoder'
    assert 0.0 < zero['on']['action_delay_s'] < 0.05
    assert zero['on']['max_dev_rad'] < 0.1 * zero['off']['max_dev_rad']
    assert zero['on']['finite'] and zero['off']['finite']
    assert zero['on']['final_mode'] == 'tolerant' and zero['off']['final_mode'] == 'normal'
    assert free['on']['first_action'] == 'none' and free['on'] == {
        **free['off'], 'wall_s': free['on']['wall_s']}
    table = markdown(out)
    assert '| sensor_zero theta_m | thesis | motor_encoder -> tolerate_motor_encoder |' in table
    assert '| no fault | thesis | - (none) |' in table


def test_benchmark_command_writes_json(tmp_path, capsys):
    path = tmp_path / 'b.json'
    assert main(['--faults', 'no fault', '--trajectories', 'thesis', '--json', str(path)]) == 0
    data = json.loads(path.read_text())
    assert len(data['rows']) == 1 and data['rows'][0]['trajectory'] == 'thesis'
    assert '| no fault | thesis |' in capsys.readouterr().out
    assert main(['--faults', 'nothing like it']) == 2
    assert main(['--trajectories', 'moon']) == 2
    assert main(['--policy', str(tmp_path / 'none.yaml')]) == 2
