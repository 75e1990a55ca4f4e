"""The node graph as real processes: lock-step equals the offline core, counts, clean shutdown.

The lock-step run goes through every grouping of the nodes into processes (each node its own
process, and the closed loop in one ``joint_container``): the bag equals the offline run in each.
"""
from __future__ import annotations

import os

from mcap.reader import make_reader
import numpy as np
from numpy.testing import assert_array_equal
import pytest

from joint_bringup.launcher import GROUPINGS, LaunchError, run_graph
from joint_msgs_py import interface as itf
from joint_sim.bagdata import result_from_bag
from joint_sim.params import load_params
from joint_sim.simulate import simulate

DURATION = 1.0


def _domain(offset: int) -> int:
    return 150 + (os.getpid() + offset) % 80


@pytest.fixture(scope='module', params=sorted(GROUPINGS))
def lockstep_run(tmp_path_factory, request):
    bag = tmp_path_factory.mktemp('graph') / 'run'
    summary = run_graph(DURATION, 'lockstep', bag=bag, domain_id=_domain(5 + len(request.param)),
                        grouping=request.param)
    return summary, bag


def test_all_processes_end_cleanly(lockstep_run):
    summary, _ = lockstep_run
    assert summary.node_exit_codes == {'recorder': 0, 'fault_manager': 0, 'sensors': 0,
                                       'controller': 0, 'plant': 0, 'fdi': 0}
    assert summary.killed == []
    assert summary.misses == 0


def test_the_grouping_decides_the_processes(lockstep_run):
    """Each node runs once; the nodes of a group share one process, the others run alone."""
    summary, _ = lockstep_run
    procs = list(summary.exit_codes)
    nodes = [n for p in procs for n in p.split('+')]
    assert sorted(nodes) == sorted(set(nodes))
    grouped = [p for p in procs if '+' in p]
    assert all(set(p.split('+')) in [set(g) for gs in GROUPINGS.values() for g in gs]
               for p in grouped)


def test_an_unknown_grouping_is_refused(tmp_path):
    with pytest.raises(LaunchError, match='grouping must be one of'):
        run_graph(0.1, 'lockstep', bag=None, log_dir=tmp_path, grouping='bogus')


def test_message_counts_and_lossless(lockstep_run):
    summary, _ = lockstep_run
    n = int(DURATION * 1000)
    for topic in (itf.TOPIC_TRUE_SIGNALS, itf.TOPIC_DRIVE_STATE, itf.TOPIC_COMMAND,
                  itf.TOPIC_CLOCK, itf.TOPIC_SENSOR_FRAME, *itf.SENSOR_TOPICS):
        assert summary.published[topic] == n, topic
    assert summary.published[itf.TOPIC_RUN_PARAMETERS] == 1
    assert summary.lost == {}
    assert summary.recorded[itf.TOPIC_TRUE_SIGNALS] == n


def test_lockstep_bag_equals_offline_run(lockstep_run):
    """Same parameters and seed: the recorded run is bit-identical to the offline core run."""
    _, bag = lockstep_run
    rec = result_from_bag(bag)
    off = simulate(load_params(), DURATION)
    assert_array_equal(rec.t, off.t)
    for group in ('true', 'measured', 'command', 'period'):
        for name, arr in getattr(off, group).items():
            assert_array_equal(getattr(rec, group)[name], arr, err_msg=f'{group}/{name}')
    assert_array_equal(rec.duty_trace, off.duty_trace)     # the DSP's per-PWM switching states


SCENARIO = '''
faults:
  - {id: q_gain, kind: sensor_gain, target: q, magnitude: 1.5, start_s: 0.2, duration_s: 0.3}
  - {id: th_offset, kind: sensor_offset, target: theta_m, magnitude: 0.01, start_s: 0.3,
     duration_s: 0.2}
  - {id: enc_drop, kind: msg_drop, target: motor_encoder, magnitude: 0.3, start_s: 0.5,
     duration_s: 0.2}
  - {id: s2_open, kind: switch_open, target: s2, start_s: 0.4, duration_s: 0.3}
  - {id: late, kind: command_late, magnitude: 0.003, start_s: 0.7, duration_s: 0.1}
  - {id: fric, kind: friction_gain, target: motor, magnitude: 5.0, start_s: 0.6,
     profile: intermittent, on_s: 0.05, off_s: 0.05, seed: 2}
'''


def test_lockstep_with_faults_equals_offline_run(tmp_path):
    """Plant, sensor, message and command faults: the graph reproduces the offline run."""
    from joint_faults.schedule import Schedule
    from joint_sim.bagdata import faults_from_bag
    from joint_sim.faults import Injector
    scen = tmp_path / 'scenario.yaml'
    scen.write_text(SCENARIO)
    bag = tmp_path / 'faulty'
    summary = run_graph(DURATION, 'lockstep', bag=bag, domain_id=_domain(2), scenario=scen)
    assert summary.misses == 0 and summary.lost == {}
    sched = Schedule.load(scen)
    assert faults_from_bag(bag)[-1][1].faults == sched.faults      # ground truth recorded
    params = load_params()
    off = simulate(params, DURATION, faults=Injector(params, sched))
    rec = result_from_bag(bag)
    for group in ('true', 'command', 'period'):
        for name, arr in getattr(off, group).items():
            assert_array_equal(getattr(rec, group)[name], arr, err_msg=f'{group}/{name}')
    # measured values by stamp: messages of the dropped periods are missing (NaN) in the bag
    dropped = off.delivered['motor_encoder'] == 0
    assert 0 < dropped.sum() < 200
    assert np.all(np.isnan(rec.measured['theta_m'][dropped]))
    assert_array_equal(rec.measured['theta_m'][~dropped], off.measured['theta_m'][~dropped])
    assert_array_equal(rec.measured['q'], off.measured['q'])


def test_bag_has_rosbag2_mcap_schemas(lockstep_run):
    _, bag = lockstep_run
    files = sorted(bag.glob('*.mcap'))
    assert (bag / 'metadata.yaml').exists() and files
    with files[0].open('rb') as f:
        summary = make_reader(f).get_summary()
    topics = {c.topic: c for c in summary.channels.values()}
    for topic, msgtype in itf.TOPIC_TYPES.items():
        if topic in topics:
            ch = topics[topic]
            schema = summary.schemas[ch.schema_id]
            assert schema.name == msgtype
            assert schema.encoding == 'ros2msg' and schema.data
            assert ch.message_encoding == 'cdr'
    assert itf.TOPIC_TRUE_SIGNALS in topics and itf.TOPIC_COMMAND in topics


def test_no_process_left_behind(lockstep_run, tmp_path):
    """After a run, none of the graph's process groups exists any more."""
    summary = run_graph(0.2, 'lockstep', bag=None, domain_id=_domain(1), log_dir=tmp_path)
    assert set(summary.exit_codes.values()) == {0}
    out = os.popen('ps -eo pid,args').read()
    for name in ('joint_sim.nodes', '/plant --ros-args', '/sensors --ros-args',
                 '/controller --ros-args', 'joint_container'):
        assert not [ln for ln in out.splitlines() if name in ln and str(_domain(1)) in ln]


def test_realtime_mode_runs_and_counts_deadlines(tmp_path):
    bag = tmp_path / 'rt'
    summary = run_graph(2.0, 'realtime', bag=bag, domain_id=_domain(2))
    assert summary.node_exit_codes['plant'] == 0 and summary.killed == []
    assert summary.published[itf.TOPIC_TRUE_SIGNALS] == 2000
    assert summary.lost == {}
    assert 0 <= summary.misses <= 2000
    assert 'late_ticks' in summary.plant_line
    rec = result_from_bag(bag)
    # every period of the plant is in the bag, with its command where one arrived in time or
    # late; how well the joint tracks depends on the machine's load (late commands are held)
    assert rec.t.size == 2000 and np.all(np.isfinite(rec.true['q']))
    assert np.isfinite(rec.command['tau_m_des']).sum() > 1000


def test_bad_parameter_file_refused(tmp_path):
    bad = tmp_path / 'bad.yaml'
    text = open(load_params.__globals__['default_params_path']()).read()
    bad.write_text(text.replace('link_inertia_kgm2: 2.07', 'link_inertia_kgm2: -2.07'))
    with pytest.raises(ValueError, match='link_inertia_kgm2'):
        run_graph(0.1, 'lockstep', params_file=str(bad), bag=None, domain_id=_domain(3),
                  log_dir=tmp_path)



def test_a_fault_injected_by_service_is_flagged_and_timed(tmp_path):
    """graph_benchmark's injection probe on a running graph: the README's fault, injected by
    the service while the joint runs, is flagged by the FDI at or after its start; the probe
    gives the wall time from the call and the plant time from the fault's start."""
    from joint_bringup.graph_benchmark import run_with_injections
    summary, inj = run_with_injections(4.0, 'lockstep', tmp_path / 'inj', _domain(7), None, 1)
    assert summary.node_exit_codes['plant'] == 0 and summary.killed == []
    assert inj is not None and not inj.error and not inj.refused, inj
    assert inj.not_flagged == 0 and inj.skipped == 0
    assert len(inj.latencies_ms) == 1 and inj.latencies_ms[0] > 0.0
    # the flagged sample is the fault's own (not an older flag), within the 5 s wait
    assert len(inj.detection_ms) == 1 and 0.0 <= inj.detection_ms[0] < 5000.0
    # the schedule went out three times (empty, with the fault, cleared), all recorded
    assert summary.recorded[itf.TOPIC_FAULTS] == summary.published[itf.TOPIC_FAULTS] >= 3
