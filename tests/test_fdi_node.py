"""The FDI node as a process: in the graph (online == offline) and against bad messages."""
from __future__ import annotations

import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys

import numpy as np
from numpy.testing import assert_array_equal
import pytest
from rosbags.highlevel import AnyReader

from joint_bringup.launcher import run_graph
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.recording import COMM_EVENTS
from joint_fdi.core.signals import RESIDUAL_INDEX, RESIDUAL_NAMES, RESIDUALS, labelled_name
from joint_fdi.core.thresholds import TRACE_RESIDUALS, Thresholds
from joint_fdi.online.live_pipeline import LiveFdi, MalformedMessage
from joint_fdi.online.topic_decoding import FDI_INPUT_TOPICS
from joint_msgs_py import interface as itf
from joint_msgs_py.testing.ros import spin_until

DURATION = 1.5
DOMAIN_GRAPH = 201
DOMAIN_NODE = 202
DOMAIN_PLAY = 204


def _bag_messages(bag: Path) -> list:
    """``(topic, msg)`` of every message of the bag, in bag order."""
    with AnyReader([bag]) as reader:
        return [(c.topic, reader.deserialize(raw, c.msgtype))
                for c, _t, raw in reader.messages(connections=reader.connections)]


#: how often a run is repeated when the FDI node's deliveries were disturbed.  The FDI is not
#: in the lock-step loop: on a loaded 2-core machine a stalled topic can reach it tens of ms
#: after the others, which it rightly counts (``delayed``, ``missing``); the comparisons of
#: this file need a run the node saw undisturbed, and the last attempt is the one asserted on
ATTEMPTS = 3


def _fdi_figures(log: str) -> dict[str, str]:
    """The figures of the FDI node's closing ``fdi: ...`` line in ``log``."""
    line = re.search(r'^fdi: (.*)$', log, re.M)
    return dict(kv.split('=', 1) for kv in line.group(1).split()) if line else {}


def _undisturbed(figures: dict[str, str]) -> bool:
    """The node saw every message in time: no communication event, nothing malformed."""
    return bool(figures) and all(figures.get(e) == '0' for e in COMM_EVENTS + ('malformed',))


@pytest.fixture(scope='module')
def graph_run(tmp_path_factory):
    for attempt in range(ATTEMPTS):
        bag = tmp_path_factory.mktemp('fdi_graph') / 'run'
        summary = run_graph(DURATION, 'lockstep', bag=bag, domain_id=DOMAIN_GRAPH)
        log = Path(f'{bag}.logs') / 'fdi.log'
        if log.is_file() and _undisturbed(_fdi_figures(log.read_text())):
            break
        print(f'graph run {attempt + 1}: the FDI node saw disturbed deliveries '
              f'({_fdi_figures(log.read_text()) if log.is_file() else "no log"}); again')
    return summary, bag, _bag_messages(bag)


def test_graph_with_fdi_records_every_sample(graph_run):
    summary, _, msgs = graph_run
    n = int(round(DURATION * 1000))
    assert summary.node_exit_codes == {'recorder': 0, 'fdi': 0, 'fault_manager': 0,
                                       'sensors': 0, 'controller': 0, 'plant': 0}
    assert summary.killed == [] and summary.misses == 0 and summary.lost == {}
    assert summary.published[itf.TOPIC_FDI_RESIDUALS] == n
    assert summary.published[itf.TOPIC_FDI_FLAGS] == n
    res = [m for t, m in msgs if t == itf.TOPIC_FDI_RESIDUALS]
    assert [itf.stamp_ns(m.header.stamp) for m in res] == [k * 1_000_000 for k in range(n)]
    assert list(res[0].name) == [labelled_name(r) for r in RESIDUALS]
    # the thresholds applied: the line-current observer runs on the drive's duty trace from the
    # second sample on (the first one has no previous period)
    th = Thresholds.load()
    trace = [RESIDUAL_INDEX[n] for n in TRACE_RESIDUALS]
    first = np.asarray(res[0].velocity)
    assert_array_equal(first[trace], th.values_no_trace[trace])
    assert np.all(first <= th.values_no_trace)
    # then the applied ones: the fixed threshold or the operating-point envelope below it,
    # plus the model-tolerance term of the sample -- as the same FDI computes them offline
    from joint_fdi.offline.replay import replay
    last = np.asarray(res[-1].velocity)
    out = replay(graph_run[1]).output
    tol = out.tolerance[-1]
    np.testing.assert_allclose(last, out.applied[-1], rtol=1e-12)
    assert np.all(last - tol <= th.values * (1 + 1e-12))
    assert np.any(last - tol < th.values) == th.dynamic
    fixed_only = th.dyn_base == np.inf
    np.testing.assert_allclose((last - tol)[fixed_only], th.values[fixed_only], rtol=1e-12)
    topics = {t for t, _ in msgs}
    assert itf.TOPIC_FDI_VERDICT in topics and set(itf.FDI_DIAGNOSTIC_TOPICS) <= topics
    diag = [m for t, m in msgs if t == itf.TOPIC_DIAGNOSTICS]
    assert len(diag) >= DURATION * 10
    names = {s.name for s in diag[-1].status}
    assert {'joint_fdi/limits', 'joint_fdi/communication',
            'joint_fdi/parity/par_none', 'joint_fdi/isolation'} <= names
    iso = next(s for s in diag[-1].status if s.name == 'joint_fdi/isolation')
    assert {kv.key for kv in iso.values} == {'suspects (-)', 'set size (-)', 'verdict (-)'}
    fdi_log = (Path(f'{graph_run[1]}.logs') / 'fdi.log').read_text()
    assert re.search(rf'^fdi: samples={n} latency_p50_ms=\S+ p99_ms=\S+ .*cpu_s=', fdi_log,
                     re.M)
    # lock-step loses nothing: the node saw every message in time (its window is long enough)
    figures = _fdi_figures(fdi_log)
    assert _undisturbed(figures), figures


def test_offline_replay_equals_online(graph_run):
    """The recorded inputs through the same pipeline offline: identical residuals.

    The inputs go in bag order, stably sorted by header stamp: the recorder takes its
    subscriptions' queues in turns, so after a stall of the recorder its bag order can lag one
    topic behind the others by more than the alignment window (those messages would count as
    late offline although the node received them in time); by stamp, every slot is complete as
    it was for the node in lock-step.
    """
    _, _, msgs = graph_run
    live = LiveFdi(load_fdi_params(), Thresholds.load())
    inputs = [(t, m) for t, m in msgs if t in FDI_INPUT_TOPICS]
    inputs.sort(key=lambda tm: itf.stamp_ns(tm[1].header.stamp))
    outs = []
    for topic, msg in inputs:
        outs.extend(live.push(topic, msg))
    outs.extend(live.flush())
    assert all(c[e] == 0 for c in live.comm_counts().values() for e in c)
    recorded = [itf.fdi_residuals_values(m) for t, m in msgs if t == itf.TOPIC_FDI_RESIDUALS]
    assert len(outs) == len(recorded)
    assert_array_equal(np.stack([o.residuals for o in outs]), np.stack([r[1] for r in recorded]))
    assert_array_equal(np.stack([o.flags for o in outs]), np.stack([r[3] for r in recorded]))
    assert np.isfinite(recorded[-1][1]).sum() > len(RESIDUALS) // 2
    history = [itf.fdi_verdict_values(m) for t, m in msgs
               if t == itf.TOPIC_FDI_VERDICT_HISTORY]
    changes = [o for o in outs if o.verdict_changed]
    assert [h[1] for h in history] == [o.verdict for o in changes]
    assert [h[2] for h in history] == [[RESIDUAL_NAMES[i] for i in o.flags.nonzero()[0]]
                                       for o in changes]
    import yaml
    for t, m in msgs:
        if t == itf.TOPIC_FDI_VERDICT_HISTORY:
            d = yaml.safe_load(m.data)
            assert d['suspects'] == [s for s in d['suspect'].split('|') if s]
    # the state topic: one short line per change, the newest = the last change
    states = [m.data for t, m in msgs if t == itf.TOPIC_FDI_VERDICT]
    assert states and all('\n' not in s and len(s) < 128 for s in states)
    last = itf.fdi_verdict_values(itf.String(data=states[-1]))
    assert last == (history[-1][0], history[-1][1], len(history[-1][2]))


def test_replay_command_equals_online(graph_run, tmp_path):
    """``replay`` of the recorded bag (the users' offline path) gives the node's residuals."""
    from joint_fdi.offline.replay import replay
    _, bag, msgs = graph_run
    res = replay(bag, out_dir=tmp_path / 'replay', plots=False)
    assert res.exit_code == 0
    recorded = [itf.fdi_residuals_values(m) for t, m in msgs if t == itf.TOPIC_FDI_RESIDUALS]
    assert res.output.residuals.shape == (len(recorded), len(RESIDUALS))
    assert_array_equal(res.output.residuals, np.stack([r[1] for r in recorded]))
    assert_array_equal(res.output.flags, np.stack([r[3] for r in recorded]))
    # the thresholds published per sample are the ones replay applies
    assert_array_equal(res.output.applied, np.stack([r[2] for r in recorded]))


INPUTS = (itf.TOPIC_LINK_ENCODER, itf.TOPIC_MOTOR_ENCODER, itf.TOPIC_JOINT_TORQUE,
          itf.TOPIC_COMMAND)


def test_node_survives_nan_and_malformed_messages(tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_NODE))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    log = tmp_path / 'fdi.log'
    exe = Path(sys.executable).parent / 'fdi'
    with log.open('w') as fh:
        proc = subprocess.Popen([str(exe), '--ros-args', '-p', f'inputs:=[{",".join(INPUTS)}]',
                                 '-p', 'align_window_s:=0.1'], stdout=fh,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_NODE)
    node = Node('fdi_test_feeder', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        pubs = {t: node.create_publisher(itf.msg_class(itf.TOPIC_TYPES[t]), t, itf.QOS_STREAM)
                for t in INPUTS}
        ready: set = set()
        comm: list = []
        node.create_subscription(itf.String, itf.TOPIC_READY, lambda m: ready.add(m.data),
                                 itf.QOS_LATCHED)
        node.create_subscription(itf.DiagnosticArray,
                                 f'{itf.TOPIC_FDI_DIAGNOSTICS}/communication', comm.append,
                                 itf.QOS_STREAM)
        assert spin_until(executor, lambda: 'joint_fdi' in ready and all(
            p.get_subscription_count() >= 1 for p in pubs.values()), 60.0), log.read_text()
        n = 600
        for k in range(n):
            executor.spin_once(timeout_sec=0.0005)       # pace the stream a little
            t_ns = k * 1_000_000
            msgs = {itf.TOPIC_LINK_ENCODER: itf.joint_state_msg(t_ns, itf.JOINT_LINK, 0.0, 0.0),
                    itf.TOPIC_MOTOR_ENCODER: itf.joint_state_msg(t_ns, itf.JOINT_MOTOR, 0.0,
                                                                 0.0),
                    itf.TOPIC_JOINT_TORQUE: itf.joint_state_msg(
                        t_ns, itf.JOINT_LINK, effort=math.nan if k == 100 else 0.0),
                    itf.TOPIC_COMMAND: itf.command_msg(t_ns, 0.0)}
            if k == 250:
                del msgs[itf.TOPIC_LINK_ENCODER]                       # dropped
            if k == 150:                                               # no motor joint
                pubs[itf.TOPIC_COMMAND].publish(itf.joint_state_msg(t_ns, itf.JOINT_LINK))
            for t, m in msgs.items():
                pubs[t].publish(m)

        def counts():
            if not comm:
                return {}
            return {s.name.rsplit('/', 1)[1]: {kv.key: kv.value for kv in s.values}
                    for s in comm[-1].status[1:]}

        def reported():
            c = counts()
            return bool(c) and c['joint_torque']['non_finite (-)'] == '1' and \
                c['command']['malformed (-)'] == '1' and c['link_encoder']['missing (-)'] == '1'
        assert spin_until(executor, reported, 30.0), (counts(), log.read_text())
        assert proc.poll() is None, log.read_text()           # still running
        levels = {s.name: s.level for s in comm[-1].status}
        assert levels['joint_fdi/communication/link_encoder'] in (b'\x01', b'\x02')
        assert levels['joint_fdi/communication/motor_encoder'] == b'\x00'
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        try:
            code = proc.wait(timeout=30.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            code = proc.wait(timeout=5.0)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    out = log.read_text()
    assert code == 0, out
    assert f'published {itf.TOPIC_FDI_RESIDUALS} 600' in out, out
    assert re.search(r'^fdi: samples=600 .* malformed=1 missing=1 non_finite=1 ', out, re.M), out
    assert 'message skipped: /joint/command' in out


def test_malformed_message_is_counted_not_fatal():
    """The pure pipeline refuses a message without the graph's layout and keeps going."""
    live = LiveFdi(load_fdi_params(), Thresholds(values=np.full(len(RESIDUALS), np.inf)),
                   INPUTS)
    bad = itf.named_vector_msg(0, ['x'], [1.0])
    with pytest.raises(MalformedMessage):
        live.push(itf.TOPIC_COMMAND, bad)
    assert live.comm_counts()['command']['malformed'] == 1
    live.push(itf.TOPIC_COMMAND, itf.command_msg(0, 0.0))
    assert live.comm_counts()['command']['malformed'] == 1


def test_play_bad_bag_exits_2(tmp_path, capsys):
    from joint_fdi.nodes.play_node import main as play_main
    assert play_main(['play', str(tmp_path / 'nope')]) == 2
    assert 'no such bag' in capsys.readouterr().err


def _play_into_fdi(bag: Path, out: Path, expected: int) -> tuple[int, int, str, str, list]:
    """Play the inputs of ``bag`` in real time into a fresh FDI node; what came out.

    Returns ``(play exit code, fdi exit code, play log, fdi log, residual messages)``.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_PLAY))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_PLAY)
    node = Node('fdi_test_listener', context=ctx)
    got: list = []
    node.create_subscription(itf.JointState, itf.TOPIC_FDI_RESIDUALS, got.append,
                             itf.recorder_qos(itf.TOPIC_FDI_RESIDUALS))
    others = (itf.TOPIC_FDI_FLAGS, itf.TOPIC_FDI_VERDICT, itf.TOPIC_FDI_VERDICT_HISTORY,
              itf.TOPIC_DIAGNOSTICS,
              *itf.FDI_DIAGNOSTIC_TOPICS)
    for t in others:            # the FDI (observers:=1) waits for a reader on each output
        node.create_subscription(itf.msg_class(itf.TOPIC_TYPES[t]), t, lambda _: None,
                                 itf.recorder_qos(t))
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    bindir = Path(sys.executable).parent
    flog, plog = (out / 'fdi.log').open('w'), (out / 'play.log').open('w')
    fdi = subprocess.Popen([str(bindir / 'fdi'), '--ros-args', '-p', 'observers:=1'],
                           stdout=flog, stderr=subprocess.STDOUT, env=env,
                           start_new_session=True)
    play = subprocess.Popen([str(bindir / 'play'), str(bag), '--rate', '1.0', '--topics',
                             *FDI_INPUT_TOPICS, '--ros-args', '-p', 'observers:=1', '-p',
                             'wait_for:=[joint_fdi]'], stdout=plog, stderr=subprocess.STDOUT,
                            env=env, start_new_session=True)
    try:
        assert spin_until(executor, lambda: play.poll() is not None, 120.0)
        os.killpg(fdi.pid, signal.SIGINT)
        assert spin_until(executor, lambda: fdi.poll() is not None, 30.0)
        spin_until(executor, lambda: len(got) >= expected, 5.0)
    finally:
        for p in (play, fdi):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
                try:
                    p.wait(timeout=20.0)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait(timeout=5.0)
        flog.close()
        plog.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return (play.returncode, fdi.returncode, (out / 'play.log').read_text(),
            (out / 'fdi.log').read_text(), got)


def test_play_into_fdi_reproduces_recorded_residuals(graph_run, tmp_path):
    """``play`` of the graph's bag (inputs only, real time) into a fresh FDI node."""
    _, bag, msgs = graph_run
    recorded = np.stack([itf.fdi_residuals_values(m)[1] for t, m in msgs
                         if t == itf.TOPIC_FDI_RESIDUALS])
    for attempt in range(ATTEMPTS):     # real-time play: see ATTEMPTS
        play_code, fdi_code, play_out, fdi_log, got = _play_into_fdi(
            bag, tmp_path / f'attempt{attempt}', len(recorded))
        if _undisturbed(_fdi_figures(fdi_log)):
            break
    assert play_code == 0 and fdi_code == 0, play_out
    assert f'published {itf.TOPIC_MOTOR_ENCODER} {len(recorded)}' in play_out
    assert len(got) == len(recorded), fdi_log[-2000:]
    assert_array_equal(np.stack([np.asarray(m.position) for m in got]), recorded)
