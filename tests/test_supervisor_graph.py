"""Fault management in the graph: FDI verdict -> supervisor action -> controller mode.

A lock-step run with a dead motor encoder (``sensor_zero`` on theta_m, from a scenario file):
the FDI isolates the motor encoder, the supervisor asks for tolerance, the controller switches
to the estimate theta_m^ = N (q + tau_J / K) and the link stays on its reference, where the
same fault without the reaction throws it tens of degrees off.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
import re
import subprocess
import sys

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from joint_bringup.launcher import LaunchError, run_graph
from joint_faults.schedule import Schedule
from joint_msgs_py import interface as itf
from joint_sim.bagdata import result_from_bag
from joint_sim.faults import Injector
from joint_sim.params import load_params
from joint_sim.simulate import simulate

# long enough for the link to come back from the latest switch test_motor_encoder_... allows
# (ONSET_S + 0.5 s): offline, a switch 0.5 s late brings the link back within 1 deg in 0.59 s
DURATION = 3.0
ONSET_S = 1.0
# Fast DDS derives its ports from the domain id: ids above 232 do not work with its defaults
DOMAIN_GRAPH = 230
DOMAIN_NODE = 231
SCENARIO = f"""faults:
  - {{id: enc_dead, kind: sensor_zero, target: theta_m, start_s: {ONSET_S}}}
"""


def _bag_messages(bag: Path, topics: set) -> list:
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        return [(c.topic, reader.deserialize(raw, c.msgtype))
                for c, _t, raw in reader.messages(connections=conns)]


@pytest.fixture(scope='module')
def graph_run(tmp_path_factory):
    base = tmp_path_factory.mktemp('supervisor_graph')
    scenario = base / 'encoder_dead.yaml'
    scenario.write_text(SCENARIO)
    bag = base / 'run'
    summary = run_graph(DURATION, 'lockstep', bag=bag, domain_id=DOMAIN_GRAPH,
                        scenario=scenario, reaction=True)
    return summary, bag, scenario


def test_graph_with_supervisor_runs_lossless(graph_run):
    summary, bag, _ = graph_run
    assert summary.node_exit_codes == {'recorder': 0, 'fdi': 0, 'supervisor': 0,
                                       'fault_manager': 0, 'sensors': 0, 'controller': 0,
                                       'plant': 0}
    assert summary.killed == [] and summary.lost == {} and summary.misses == 0
    assert summary.published[itf.TOPIC_FDI_ACTION] >= 2        # the initial none + tolerate
    assert summary.published[itf.TOPIC_FDI_ACTION_HISTORY] == \
        summary.published[itf.TOPIC_FDI_ACTION]
    assert summary.published[itf.TOPIC_COMMAND] == int(DURATION * 1000)


def test_motor_encoder_fault_switches_the_controller_to_the_estimate(graph_run):
    summary, bag, _ = graph_run
    msgs = _bag_messages(bag, {itf.TOPIC_FDI_ACTION_HISTORY, itf.TOPIC_DIAGNOSTICS})
    actions = [itf.fdi_action_values(m) for t, m in msgs
               if t == itf.TOPIC_FDI_ACTION_HISTORY]
    assert actions[0][1] == 'none'
    tol = [a for a in actions if a[1] == 'tolerate_motor_encoder']
    assert tol, actions
    stamp_ns, _, verdict, since_ns, stop = tol[0]
    assert verdict == 'motor_encoder'
    assert ONSET_S * 1e9 <= since_ns <= stamp_ns < (ONSET_S + 0.2) * 1e9
    assert set(stop) == {'brake_s', 'ramp_s', 'brake_torque_nm'}
    assert all(a[1] != 'safe_stop' for a in actions)
    log = summary.node_log('controller').read_text()
    m = re.search(r'^controller: modes normal@0 tolerant@(\d+)$', log, re.M)
    assert m, log[-2000:]
    switched_ns = int(m.group(1))
    assert stamp_ns < switched_ns < (ONSET_S + 0.5) * 1e9
    statuses = {s.name: s for t, arr in msgs if t == itf.TOPIC_DIAGNOSTICS for s in arr.status}
    assert statuses['joint_controller/mode'].message == 'tolerant'
    sup = statuses['joint_fdi/supervisor']
    assert sup.level == 1 and sup.message.startswith('tolerate_motor_encoder')
    log = summary.node_log('supervisor').read_text()
    assert re.search(r'^supervisor: action=tolerate_motor_encoder verdict=motor_encoder ', log,
                     re.M)


def test_link_stays_on_its_reference_where_the_open_loop_loses_it(graph_run):
    """Scored on the recorded true signals; the offline run without reaction for comparison."""
    summary, bag, scenario = graph_run
    res = result_from_bag(bag)
    k0 = int(ONSET_S * 1000)
    dev = np.abs(res.true['q'] - res.command['q_d'])
    p = load_params(None, {'sim.duration_s': DURATION})
    plain = simulate(p, faults=Injector(p, Schedule.load(scenario)))
    dev_plain = np.abs(plain.true['q'] - plain.command['q_d'])
    assert np.max(dev_plain[k0:]) > math.radians(30.0)
    # how far the link gets before the switch depends on how fast the action crosses the graph
    # (scheduling on a loaded machine: tens to hundreds of ms of plant time), so the test takes
    # the switch's sample from the controller's log: up to it the graph and the offline loop
    # without reaction run the same lock-step loop (same seed, same fault); from it on the link,
    # still moving off, is braked and brought back -- at most half as far off as the open loop
    # gets from the same state -- and ends on its reference (the tight, deterministic figures:
    # test_closed_loop_fdi.py)
    log = summary.node_log('controller').read_text()
    m = re.search(r'^controller: modes normal@0 tolerant@(\d+)$', log, re.M)
    assert m, log[-2000:]
    ks = int(m.group(1)) // 1_000_000           # the first sample of the tolerant mode
    assert k0 < ks < k0 + 500
    np.testing.assert_array_equal(res.true['q'][:ks], plain.true['q'][:ks])
    assert np.max(dev[ks:]) < 0.5 * np.max(dev_plain[ks:])
    assert np.max(dev[-300:]) < math.radians(1.0)
    assert np.max(dev_plain[-300:]) > math.radians(30.0)


def test_supervisor_refuses_a_bad_policy(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('fdi_reactions: {rules: {motor_encoder: {action: reboot}}, default: warn}\n')
    exe = Path(sys.executable).parent / 'supervisor'
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_NODE))
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', f'reactions_file:={bad}'], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.send_signal(2)
        try:
            proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
        pytest.fail('the supervisor did not exit on a bad policy')
    assert proc.returncode == 2
    assert 'rules.motor_encoder: action' in err


def test_launcher_refuses_inconsistent_reaction_options(tmp_path):
    with pytest.raises(LaunchError, match='needs the FDI'):
        run_graph(0.1, bag=None, fdi=False, reaction=True, log_dir=tmp_path)
    with pytest.raises(LaunchError, match='does not exist'):
        run_graph(0.1, bag=None, reaction=True, reactions_file=tmp_path / 'x.yaml',
                  log_dir=tmp_path)
