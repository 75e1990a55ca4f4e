"""The plant node's stepping: the schedules against hand-computed timelines, the stepper offline."""
from __future__ import annotations

import numpy as np
from numpy.testing import assert_array_equal
import pytest

from joint_faults.schedule import Schedule
from joint_sim.faults import Injector
from joint_sim.params import load_params
from joint_sim.plant.core import PERIOD_NAMES, TRUE_NAMES
from joint_sim.simulate import simulate
from joint_sim.stepping import (
    CommandBuffer, Lockstep, Period, PlantStepper, Realtime, SteppingError, make_schedule,
)

MS = 1_000_000          # one 1 kHz control period [ns]


def test_command_buffer_takes_its_own_command_and_forgets_older_ones():
    buf = CommandBuffer()
    for stamp, tau in ((0, 1.0), (MS, 2.0), (2 * MS, 3.0)):
        buf.put(stamp, tau)
    assert buf.take(MS) == (2.0, False)
    assert len(buf) == 1                    # the command of t = 0 came too late: dropped
    assert buf.take(2 * MS) == (3.0, False)
    assert len(buf) == 0


def test_command_buffer_holds_the_newest_older_command_on_a_miss():
    buf = CommandBuffer()
    assert buf.take(0) == (0.0, True)       # nothing ever arrived: zero torque
    buf.put(MS, 0.4)
    buf.put(2 * MS, 0.6)
    assert buf.take(4 * MS) == (0.6, True)  # t_4 missing: the newest older one (t_2)
    assert len(buf) == 0
    assert buf.take(5 * MS) == (0.6, True)  # and it stays held
    buf.put(6 * MS, -0.2)
    assert buf.take(6 * MS) == (-0.2, False)


def test_lockstep_timeline():
    """Three periods, the second one released by the watchdog after 0.5 s without command."""
    ls = Lockstep(MS, 3, timeout_s=0.5)
    assert ls.start(10.0) == 0
    assert ls.on_command(MS, 0.2, 10.001) is None          # not the awaited stamp
    assert ls.on_command(0, 0.1, 10.001) == Period(0, 0.1, False, 1)
    assert ls.on_watchdog(10.3) is None                    # 0.299 s < timeout
    assert ls.on_watchdog(10.45) is None                   # 0.449 s: still within
    assert ls.on_watchdog(10.6) == Period(1, 0.1, True, 2)  # the last command held
    assert (ls.k, ls.misses) == (2, 1)
    assert ls.on_command(MS, 0.2, 10.61) is None           # late command of the held period
    assert ls.on_watchdog(11.0) is None                    # the wait restarted at 10.6
    assert ls.on_command(2 * MS, 0.3, 11.05) == Period(2, 0.3, False, None)
    assert ls.done and ls.k == 3
    assert ls.on_command(3 * MS, 0.4, 11.1) is None
    assert ls.on_watchdog(20.0) is None
    assert (ls.late_ticks, ls.max_lateness_s) == (0, 0.0)


def test_lockstep_without_periods_and_stopped():
    assert Lockstep(MS, 0, 1.0).start(0.0) is None
    ls = Lockstep(MS, 5, 1.0)
    assert ls.start(0.0) == 0
    ls.stop()
    assert ls.done
    assert ls.on_command(0, 1.0, 0.1) is None and ls.on_watchdog(5.0) is None


def test_realtime_timeline():
    """Tick k is due at t0 + k ms and advances period k-1 with the command of t_{k-1}."""
    rt = Realtime(MS, 3)
    assert rt.start(100.0) == 0
    rt.put(0, 0.5)
    assert rt.next_period(100.0009) is None                 # tick 1 is due at 100.001
    assert rt.next_period(100.0012) == Period(0, 0.5, False, 1)
    assert rt.next_period(100.0012) is None                 # tick 2 is due at 100.002
    # no command for t_1: tick 2, 0.8 ms late (a late tick), holds 0.5
    assert rt.next_period(100.0028) == Period(1, 0.5, True, 2)
    assert (rt.misses, rt.late_ticks) == (1, 1)
    rt.put(MS, 0.6)                                         # t_1's command after its tick
    rt.put(2 * MS, 0.8)
    assert rt.next_period(100.0031) == Period(2, 0.8, False, None)
    assert rt.done and rt.k == 3 and len(rt.commands) == 0
    assert rt.next_period(200.0) is None
    assert rt.max_lateness_s == pytest.approx(0.0008)
    assert (rt.misses, rt.late_ticks) == (1, 1)


def test_realtime_runs_every_tick_that_is_due():
    rt = Realtime(MS, 5)
    rt.start(0.0)
    for k in range(5):
        rt.put(k * MS, float(k))
    got = []
    while (p := rt.next_period(0.0034)) is not None:       # the timer fired 3.4 ms late
        got.append(p)
    assert got == [Period(0, 0.0, False, 1), Period(1, 1.0, False, 2), Period(2, 2.0, False, 3)]
    assert rt.late_ticks == 2                               # 2.4 and 1.4 ms late; 0.4 ms is not
    assert rt.max_lateness_s == pytest.approx(0.0024)
    rt.stop()
    assert rt.next_period(1.0) is None


@pytest.mark.parametrize(('args', 'message'), [
    (('fast', 1000.0, 1.0, 1.0), "mode must be 'lockstep' or 'realtime'"),
    (('lockstep', 1000.0, -1.0, 1.0), 'duration_s must be >= 0 s'),
    (('lockstep', 1000.0, float('nan'), 1.0), 'duration_s must be >= 0 s'),
    (('realtime', 1000.0, 1.0, 0.0), 'command_timeout_s must be > 0 s'),
    (('lockstep', 3.0, 1.0, 1.0), 'integer dividing 1e9'),
    (('lockstep', 1000.5, 1.0, 1.0), 'integer dividing 1e9'),
    (('lockstep', 0.2, 1.0, 1.0), 'integer dividing 1e9'),
])
def test_make_schedule_refuses(args, message):
    with pytest.raises(SteppingError, match=message):
        make_schedule(*args)


def test_make_schedule_modes_and_sizes():
    ls = make_schedule('lockstep', 1000.0, 2.5, 0.7)
    assert isinstance(ls, Lockstep)
    assert (ls.period_ns, ls.n_periods, ls.timeout_s) == (MS, 2500, 0.7)
    rt = make_schedule('realtime', 2000.0, 0.0, 1.0)
    assert isinstance(rt, Realtime) and (rt.period_ns, rt.n_periods) == (500_000, 0)


def _step_like_the_node(stepper: PlantStepper, tau_nm: np.ndarray):
    """Sample and advance every period as the node does; the true signals, drive, trace."""
    true, period, trace = [], [], []
    for k, tau in enumerate(tau_nm):
        true.append(stepper.sample(k).copy())
        assert stepper.advance(k, float(tau))
        period.append(stepper.period.copy())
        trace.append(stepper.trace.copy())
    return np.array(true), np.array(period), np.array(trace)


def _check_equal(off, true, period, trace) -> None:
    assert_array_equal(true, np.column_stack([off.true[n] for n in TRUE_NAMES]))
    assert_array_equal(period, np.column_stack([off.period[n] for n in PERIOD_NAMES]))
    assert_array_equal(trace, off.duty_trace)


def test_stepper_reproduces_the_offline_run():
    """The offline run's commands through the stepper: its true signals, bit for bit."""
    params = load_params()
    off = simulate(params, 0.05)
    _check_equal(off, *_step_like_the_node(PlantStepper(params), off.command['tau_m_des']))


def test_stepper_with_plant_and_command_faults_reproduces_the_offline_run():
    params = load_params()
    sched = Schedule.from_yaml('''
faults:
  - {id: s2_open, kind: switch_open, target: s2, start_s: 0.01, duration_s: 0.02}
  - {id: late, kind: command_late, magnitude: 0.003, start_s: 0.03, duration_s: 0.01}
  - {id: fric, kind: friction_gain, target: motor, magnitude: 5.0, start_s: 0.02}
''')
    off = simulate(params, 0.05, faults=Injector(params, sched))
    stepper = PlantStepper(params)
    stepper.plant_faults.set_schedule(sched)
    stepper.command_faults.set_schedule(sched)
    _check_equal(off, *_step_like_the_node(stepper, off.command['tau_m_des']))
    fault_free = simulate(params, 0.05)
    assert not np.array_equal(off.true['i1'], fault_free.true['i1'])   # the faults acted
