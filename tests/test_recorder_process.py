"""The ``recorder`` console script as a real process, fed by a real publisher process.

Every process runs in its own process group with a private ROS_DOMAIN_ID and localhost-only
discovery; each is stopped with a signal to its group (SIGKILL as the bounded fallback) and the
test checks that nothing of the group is left.
"""
from __future__ import annotations

from collections.abc import Iterator
import itertools
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import textwrap
import time

from mcap.reader import make_reader
import pytest
import yaml

from joint_msgs_py import bag
from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagError

pytestmark = pytest.mark.timeout(60)

TOPICS = [itf.TOPIC_CLOCK, itf.TOPIC_LINK_ENCODER, itf.TOPIC_LINE_CURRENTS,
          itf.TOPIC_BUS_VOLTAGE, itf.TOPIC_COMMAND]
EXTRA = '/test_recorder/extra'          # not in the interface: the recorder must discover it
PARAMS = 'recorder_test:\n  ros__parameters:\n    answer: 42\n'
START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 15.0

PUBLISHER = textwrap.dedent('''
    """Publish COUNT samples on TOPICS (+ EXTRA) at RATE_HZ with the interface QoS."""
    import importlib, json, sys, time
    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from std_msgs.msg import String
    from joint_msgs_py import interface as itf

    cfg = json.loads(sys.argv[1])
    rclpy.init()
    node = Node('test_publisher')
    pubs = []
    for topic in cfg['topics']:
        pkg, _, name = itf.TOPIC_TYPES[topic].partition('/msg/')
        cls = getattr(importlib.import_module(pkg + '.msg'), name)
        pubs.append((cls(), node.create_publisher(cls, topic, itf.TOPIC_QOS[topic])))
    if cfg['extra']:
        pubs.append((String(), node.create_publisher(String, cfg['extra'], itf.QOS_STREAM)))
    latched = node.create_publisher(String, itf.TOPIC_RUN_PARAMETERS, itf.QOS_LATCHED)
    latched.publish(itf.parameters_msg(cfg['params']))
    deadline = time.monotonic() + cfg['match_timeout_s']
    while any(p.get_subscription_count() < 1 for _, p in pubs):
        if time.monotonic() > deadline:
            sys.exit('publisher: the recorder did not subscribe in time')
        time.sleep(0.01)
    time.sleep(0.2)                          # let the readers' side of the match settle
    period = 1.0 / cfg['rate_hz']
    t0 = time.monotonic()
    print(json.dumps({'t0': t0}), flush=True)
    for k in range(cfg['count']):
        for msg, pub in pubs:
            if hasattr(msg, 'header'):
                msg.header.stamp = itf.time_msg(k)
            elif hasattr(msg, 'clock'):
                msg.clock = itf.time_msg(k)
            else:
                msg.data = str(k)
            pub.publish(msg)
        delay = t0 + (k + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    acked = all(p.wait_for_all_acked(Duration(seconds=10)) for _, p in pubs)
    print(json.dumps({'elapsed_s': time.monotonic() - t0, 'acked': acked}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
''')


_TEST_INDEX = itertools.count()


def _domain_id() -> str:
    """A private ROS_DOMAIN_ID in 1..99 for each test of this run (pid based)."""
    return str(1 + (os.getpid() * 7 + next(_TEST_INDEX) * 13) % 99)


class Procs:
    """Processes started in their own groups; all of them end when the test does."""

    def __init__(self, env: dict[str, str], cwd: Path) -> None:
        self.env, self.cwd, self.procs = env, cwd, []

    def start(self, *cmd: str) -> subprocess.Popen:
        proc = subprocess.Popen(cmd, env=self.env, cwd=self.cwd, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.procs.append(proc)
        return proc

    @staticmethod
    def stop(proc: subprocess.Popen, sig: int, timeout_s: float = STOP_TIMEOUT_S
             ) -> tuple[str, str]:
        """Signal the group, wait (bounded) for the exit, SIGKILL as the fallback."""
        if proc.poll() is None:
            os.killpg(proc.pid, sig)
        try:
            return proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate(timeout=timeout_s)
            pytest.fail(f'{proc.args[0]} ignored signal {sig}; killed\n{out}\n{err}')

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                self.stop(proc, signal.SIGKILL)
        for proc in self.procs:
            assert proc.poll() is not None
            with pytest.raises(ProcessLookupError):
                os.killpg(proc.pid, 0)               # the whole group is gone


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    env = dict(os.environ, ROS_DOMAIN_ID=_domain_id(),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    p = Procs(env, tmp_path)
    yield p
    p.close()


def _recorder_cmd(bag_path: Path, *extra: str) -> list[str]:
    exe = shutil.which('recorder') or str(Path(sys.executable).with_name('recorder'))
    return [exe, '--ros-args', '-p', f'bag_path:={bag_path}', *extra]


def _run_publisher(procs: Procs, tmp_path: Path, count: int, rate_hz: float,
                   extra: str | None = EXTRA) -> subprocess.Popen:
    script = tmp_path / 'publisher.py'
    script.write_text(PUBLISHER)
    cfg = {'topics': TOPICS, 'extra': extra, 'count': count, 'rate_hz': rate_hz,
           'params': PARAMS, 'match_timeout_s': START_TIMEOUT_S}
    return procs.start(sys.executable, str(script), json.dumps(cfg))


def _record(procs: Procs, tmp_path: Path, sig: int, count: int) -> tuple[Path, str, str]:
    bag_path = tmp_path / 'rec'
    params = tmp_path / 'run_params.yaml'
    params.write_text(PARAMS)
    recorder = procs.start(*_recorder_cmd(bag_path, '-p', f'params_file:={params}'))
    publisher = _run_publisher(procs, tmp_path, count, 1000.0)
    out, err = publisher.communicate(timeout=START_TIMEOUT_S + count / 1000.0 + 20.0)
    assert publisher.returncode == 0, err
    assert json.loads(out.splitlines()[-1])['acked']
    out, err = procs.stop(recorder, sig)
    assert recorder.returncode == 0, err
    return bag_path, out, err


def _check_lossless(bag_path: Path, out: str, count: int) -> None:
    expected = {t: count for t in [*TOPICS, EXTRA]}
    expected[itf.TOPIC_RUN_PARAMETERS] = 1
    printed = {}
    for line in out.splitlines():
        word, topic, n = line.split()
        assert word == 'recorded'
        printed[topic] = int(n)
    assert {t: printed[t] for t in expected} == expected
    info = bag.bag_info(bag_path)
    assert {t: info.topics[t][1] for t in expected} == expected
    assert info.topics[EXTRA][0] == 'std_msgs/msg/String'
    for topic in TOPICS:
        assert info.topics[topic][0] == itf.TOPIC_TYPES[topic]
    stamps = {t: [] for t in TOPICS}
    for topic, log_ns, msg in bag.read_messages(bag_path, TOPICS):
        assert msg.__msgtype__ == itf.TOPIC_TYPES[topic]
        stamp = msg.clock if topic == itf.TOPIC_CLOCK else msg.header.stamp
        stamps[topic].append(stamp.sec * 10**9 + stamp.nanosec)
        if stamps[topic][-1]:                       # log time = sample time (0: unset stamp)
            assert log_ns == stamps[topic][-1], (topic, log_ns, stamps[topic][-1])
    assert all(stamps[t] == list(range(count)) for t in TOPICS)       # each sample, in order
    with bag.mcap_file(bag_path).open('rb') as f:   # zstd; publish time = log time; sequence
        reader = make_reader(f)
        assert {c.compression for c in reader.get_summary().chunk_indexes} <= {'zstd', ''}
        assert 'zstd' in {c.compression for c in reader.get_summary().chunk_indexes}
        seqs = [m.sequence for _s, _c, m in reader.iter_messages() if m.publish_time == m.log_time]
    assert len(seqs) == info.message_count and len(set(seqs)) == len(seqs)
    summary = yaml.safe_load((bag_path / 'record_summary.yaml').read_text())
    assert {t: summary['topics'][t] for t in expected} == expected
    assert summary['duration_s'] == pytest.approx(info.duration_s)
    assert bag.read_params(bag_path) == PARAMS
    ((_, _, latched),) = bag.read_messages(bag_path, [itf.TOPIC_RUN_PARAMETERS])
    assert latched.data == PARAMS


def test_sigint_records_every_message(procs: Procs, tmp_path: Path) -> None:
    bag_path, out, _ = _record(procs, tmp_path, signal.SIGINT, 3000)
    _check_lossless(bag_path, out, 3000)


def test_sigterm_records_every_message(procs: Procs, tmp_path: Path) -> None:
    bag_path, out, _ = _record(procs, tmp_path, signal.SIGTERM, 1000)
    _check_lossless(bag_path, out, 1000)


def test_bad_compression_is_refused_with_the_reason(procs: Procs, tmp_path: Path) -> None:
    proc = procs.start(*_recorder_cmd(tmp_path / 'c', '-p', 'compression:=lz5'))
    _, err = proc.communicate(timeout=START_TIMEOUT_S)
    assert proc.returncode == 2 and "compression must be one of zstd, none, got 'lz5'" in err
    assert 'Traceback' not in err and not (tmp_path / 'c').exists()


def test_refuses_a_non_empty_bag_folder(procs: Procs, tmp_path: Path) -> None:
    (tmp_path / 'used').mkdir()
    (tmp_path / 'used' / 'keep.txt').write_text('x')
    proc = procs.start(*_recorder_cmd(tmp_path / 'used'))
    _, err = proc.communicate(timeout=START_TIMEOUT_S)
    assert proc.returncode == 2 and 'not empty' in err
    assert [p.name for p in (tmp_path / 'used').iterdir()] == ['keep.txt']


def test_sigkill_leaves_a_bag_that_reindexes(procs: Procs, tmp_path: Path) -> None:
    bag_path = tmp_path / 'killed'
    recorder = procs.start(*_recorder_cmd(bag_path, '-p', 'discover:=false'))
    publisher = _run_publisher(procs, tmp_path, 3000, 1000.0, extra=None)
    line = publisher.stdout.readline()                    # its first line: publishing starts
    assert line, procs.stop(publisher, signal.SIGINT)
    t0 = json.loads(line)['t0']
    time.sleep(max(0.0, t0 + 2.0 - time.monotonic()))      # ~2000 samples per topic sent
    kill_t = time.monotonic()
    procs.stop(recorder, signal.SIGKILL)
    assert recorder.returncode == -signal.SIGKILL
    procs.stop(publisher, signal.SIGINT)
    with pytest.raises(BagError, match='bag_reindex'):
        bag.bag_info(bag_path)
    result = bag.reindex(bag_path)
    assert result.repaired
    must_have = int((kill_t - 0.5 - t0) * 1000.0)          # sent more than 0.5 s before
    stamps = {t: [] for t in TOPICS}
    for topic, _, msg in bag.read_messages(bag_path, TOPICS):
        stamp = msg.clock if topic == itf.TOPIC_CLOCK else msg.header.stamp
        stamps[topic].append(stamp.sec * 10**9 + stamp.nanosec)
    for topic in TOPICS:
        n = len(stamps[topic])
        assert stamps[topic] == list(range(n)), topic     # a prefix, in order, intact
        assert must_have <= n < 3000, (topic, n, must_have)
    assert result.info.topics[itf.TOPIC_RUN_PARAMETERS][1] == 1
