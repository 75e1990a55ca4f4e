"""Bag writer: rosbag2 MCAP layout, round trips via rosbags and mcap, time flush, crash safety."""
from __future__ import annotations

import importlib.util
import os
from pathlib import Path
import select
import shutil
import signal
import subprocess
import sys
import textwrap
import time

from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from numpy.testing import assert_allclose
import pytest
from rosbags.highlevel import AnyReader
import yaml

from joint_msgs_py import bag
from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagError, BagWriter

_spec = importlib.util.spec_from_file_location('joint_msgs_py_test_bags',
                                               Path(__file__).with_name('bags.py'))
bags = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bags)
TOPICS, N, PARAMS, TS = bags.TOPICS, bags.N, bags.PARAMS, bags.TS


@pytest.fixture
def written(tmp_path: Path) -> tuple[Path, dict[str, list[bytes]]]:
    path = tmp_path / 'run1'
    return path, bags.write_bag(path)


def test_metadata_yaml_is_rosbag2_v9_mcap(written) -> None:
    path, raws = written
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run1_0.mcap']
    assert info['message_count'] == bags.total(raws)
    assert info['duration']['nanoseconds'] == (N - 1) * 1_000_000
    by_name = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(by_name) == set(TOPICS)
    for topic, entry in by_name.items():
        meta = entry['topic_metadata']
        assert entry['message_count'] == len(raws[topic])
        assert meta['type'] == TOPICS[topic]
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'].startswith('RIHS01_')
        (qos,) = meta['offered_qos_profiles']
        assert qos['reliability'] == 'reliable'
        assert qos['durability'] == ('transient_local' if topic == itf.TOPIC_RUN_PARAMETERS
                                     else 'volatile')
    assert bag.read_params(path) == PARAMS


def test_anyreader_reads_counts_types_values(written) -> None:
    path, raws = written
    with AnyReader([path]) as reader:
        assert {t: (i.msgtype, i.msgcount) for t, i in reader.topics.items()} == {
            t: (TOPICS[t], len(raws[t])) for t in TOPICS}
        seen = {t: 0 for t in TOPICS}
        last_t = -1
        for conn, t_ns, raw in reader.messages():
            k = seen[conn.topic]
            assert raw == raws[conn.topic][k]             # bytes stored unchanged
            assert t_ns == k * 1_000_000 and t_ns >= last_t
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == itf.TOPIC_LINK_ENCODER:
                assert_allclose([msg.position[0], msg.velocity[0]], [0.001 * k, -0.5 * k])
            elif conn.topic == itf.TOPIC_LINE_CURRENTS:
                assert (msg.vector.x, msg.vector.y, msg.vector.z) == (k, 2.0 * k, -3.0 * k)
            elif conn.topic == itf.TOPIC_CLOCK:
                assert msg.clock.sec * 10**9 + msg.clock.nanosec == k * 1_000_000
            else:
                assert msg.data == PARAMS
            seen[conn.topic] += 1
            last_t = t_ns
    assert seen == {t: len(v) for t, v in raws.items()}


def test_mcap_layout_schemas_channels_summary(written) -> None:
    path, raws = written
    with bag.mcap_file(path).open('rb') as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == set(TOPICS.values())
        for schema in schemas.values():
            assert schema.encoding == 'ros2msg'
            assert schema.data.decode().strip()
        assert 'MSG: std_msgs/Header' in schemas['sensor_msgs/msg/JointState'].data.decode()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(TOPICS)
        for topic, channel in channels.items():
            assert channel.message_encoding == 'cdr'
            assert summary.schemas[channel.schema_id].name == TOPICS[topic]
            (qos,) = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            assert qos['history'] == 'keep_last' and qos['reliability'] == 'reliable'
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        stats = summary.statistics
        assert stats.message_count == bags.total(raws)
        assert {channels[t].id: len(raws[t]) for t in TOPICS} == stats.channel_message_counts
        assert summary.chunk_indexes and all(c.message_index_length for c in
                                            summary.chunk_indexes)
        got: dict[str, list[bytes]] = {t: [] for t in TOPICS}
        for _, channel, message in reader.iter_messages(log_time_order=True):
            got[channel.topic].append(message.data)
            decoded = TS.deserialize_cdr(message.data, TOPICS[channel.topic])
            assert decoded is not None
        assert got == raws
        (meta,) = list(reader.iter_metadata())
        assert meta.name == 'rosbag2'
        assert yaml.safe_load(meta.metadata['serialized_metadata'])['version'] == 9
    with bag.mcap_file(path).open('rb') as f:   # sequential read with every CRC checked
        assert sum(1 for _ in StreamReader(f, validate_crcs=True).records) > 0


def test_zstd_chunks_and_small_chunks(tmp_path: Path) -> None:
    raws = bags.write_bag(tmp_path / 'z', compression='zstd', chunk_bytes=4096)
    with bag.mcap_file(tmp_path / 'z').open('rb') as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) > 5
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    got = list(bag.read_messages(tmp_path / 'z', [itf.TOPIC_CLOCK]))
    assert [t for _, t, _ in got] == [k * 1_000_000 for k in range(N)]
    assert len(raws[itf.TOPIC_CLOCK]) == N


def test_types_outside_the_store_come_from_ament_share(tmp_path: Path, monkeypatch) -> None:
    msg_dir = tmp_path / 'prefix/share/my_msgs/msg'
    msg_dir.mkdir(parents=True)
    (msg_dir / 'Pair.msg').write_text('std_msgs/Header header\nmy_msgs/Item[] items\n')
    (msg_dir / 'Item.msg').write_text('string name\nfloat64 value_nm\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', f"{tmp_path / 'prefix'}{os.pathsep}{sys.prefix}")
    text, digest = bag.message_definition('my_msgs/msg/Pair')
    assert 'MSG: my_msgs/Item' in text and 'MSG: std_msgs/Header' in text
    assert digest.startswith('RIHS01_')
    with pytest.raises(BagError, match="unknown message type 'my_msgs/msg/Missing'"):
        bag.message_definition('my_msgs/msg/Missing')


def _recovered(path: Path, copy: Path) -> list[int]:
    """Log times a copy of the open bag ``path`` repairs to (what reached the file)."""
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(path, copy)
    with pytest.raises(BagError, match='truncated.*bag_reindex'):
        bag.bag_info(copy)
    result = bag.reindex(copy)
    assert result.repaired and result.dropped_bytes == 0
    return [t for _, t, _ in bag.read_messages(copy)]


def test_the_open_chunk_reaches_the_file_when_the_clock_says_it_is_due(tmp_path: Path) -> None:
    """The chunk goes out once ``flush_interval_s`` old by the injected clock, not before."""
    clock = bags.FakeClock()
    path, copy = tmp_path / 'open', tmp_path / 'copy'
    writer = BagWriter(path, flush_interval_s=0.25, clock=clock)
    writer.add_topic(itf.TOPIC_CLOCK, TOPICS[itf.TOPIC_CLOCK], itf.QOS_CLOCK)
    for k in range(10):
        writer.write(itf.TOPIC_CLOCK, k, bags.cdr(itf.TOPIC_CLOCK, k))
    assert _recovered(path, copy) == []              # all in the open chunk
    clock.advance(0.1875)                           # (binary fractions: exact sums)
    writer.flush_if_due()                            # what the recorder's poll timer calls
    assert _recovered(path, copy) == []              # not yet due
    clock.advance(0.0625)
    writer.flush_if_due()
    assert _recovered(path, copy) == list(range(10))
    writer.write(itf.TOPIC_CLOCK, 10, bags.cdr(itf.TOPIC_CLOCK, 10))    # opens a new chunk
    clock.advance(0.125)
    writer.write(itf.TOPIC_CLOCK, 11, bags.cdr(itf.TOPIC_CLOCK, 11))
    assert _recovered(path, copy) == list(range(10))
    clock.advance(0.125)                             # a write checks the age too
    writer.write(itf.TOPIC_CLOCK, 12, bags.cdr(itf.TOPIC_CLOCK, 12))
    assert _recovered(path, copy) == list(range(13))
    writer.close()
    assert bag.bag_info(path).message_count == 13
    assert not bag.reindex(path).repaired           # complete: metadata rebuilt only
    assert bag.bag_info(path).message_count == 13


def test_a_full_chunk_goes_out_whatever_the_clock(tmp_path: Path) -> None:
    clock = bags.FakeClock()
    path = tmp_path / 'full'
    writer = BagWriter(path, chunk_bytes=2000, flush_interval_s=1e9, clock=clock)
    writer.add_topic(itf.TOPIC_CLOCK, TOPICS[itf.TOPIC_CLOCK], itf.QOS_CLOCK)
    for k in range(200):
        writer.write(itf.TOPIC_CLOCK, k, bags.cdr(itf.TOPIC_CLOCK, k))
    got = _recovered(path, tmp_path / 'copy')
    assert 0 < len(got) < 200 and got == list(range(len(got)))
    writer.close()


CHILD = textwrap.dedent('''
    import sys, time
    from rosbags.typesys import Stores, get_typestore
    from joint_msgs_py.bag import BagWriter
    ts = get_typestore(Stores.ROS2_JAZZY)
    String, JointState = ts.types['std_msgs/msg/String'], ts.types['sensor_msgs/msg/JointState']
    Header, Time = ts.types['std_msgs/msg/Header'], ts.types['builtin_interfaces/msg/Time']
    import numpy as np
    w = BagWriter(sys.argv[1])
    w.add_topic('/seq', 'std_msgs/msg/String', None)
    w.add_topic('/js', 'sensor_msgs/msg/JointState', None)
    print('ready', flush=True)
    k = 0
    while True:
        now = time.monotonic()
        w.write('/seq', k, ts.serialize_cdr(String(data=f'{k} {now!r}'), 'std_msgs/msg/String'))
        js = JointState(header=Header(stamp=Time(sec=0, nanosec=k), frame_id=''), name=['link'],
                        position=np.array([float(k)]), velocity=np.array([], dtype=float),
                        effort=np.array([], dtype=float))
        w.write('/js', k, ts.serialize_cdr(js, 'sensor_msgs/msg/JointState'))
        print(k, repr(time.monotonic()), flush=True)   # written (returned) at this time
        k += 1
        time.sleep(0.0005)
''')
RUN_S = 1.5          # how long the child writes before it is killed (by its own reports)


def _lines_until(proc: subprocess.Popen, run_s: float) -> list[str]:
    """The child's report lines until it reports writing for ``run_s`` (bounded wait)."""
    lines, first = [], None
    deadline = time.monotonic() + 60.0
    while True:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
        assert ready, 'the writer stopped reporting'
        lines.append(proc.stdout.readline())
        t = float(lines[-1].split()[1])
        first = t if first is None else first
        if t - first >= run_s:
            return lines


def test_sigkilled_writer_leaves_a_repairable_bag(tmp_path: Path) -> None:
    path = tmp_path / 'crash'
    proc = subprocess.Popen([sys.executable, '-c', CHILD, str(path)], stdout=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30.0)
        assert ready and proc.stdout.readline().strip() == 'ready'
        lines = _lines_until(proc, RUN_S)
        kill_t = time.monotonic()
        os.killpg(proc.pid, signal.SIGKILL)
        lines += proc.stdout.read().splitlines(keepends=True)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)                           # nothing of the group is left
    written = {}
    for line in lines:
        if line.endswith('\n'):                          # the kill may cut the last line
            k, t = line.split()
            written[int(k)] = float(t)
    must_have = {k for k, t in written.items() if t < kill_t - 0.5}
    assert len(must_have) > 200
    with pytest.raises(BagError, match='bag_reindex'):
        bag.read_messages(path)
    result = bag.reindex(path)
    assert result.repaired
    seq = [(t_ns, m.data) for topic, t_ns, m in bag.read_messages(path) if topic == '/seq']
    js = [m.position[0] for topic, _, m in bag.read_messages(path, ['/js'])]
    got = [int(data.split()[0]) for _, data in seq]
    assert got == list(range(len(got)))                  # in order, nothing skipped
    assert must_have <= set(got)
    assert [t_ns for t_ns, _ in seq] == got
    assert js[:len(got)] == [float(k) for k in got[:len(js)]] and len(js) >= len(got) - 1
    for _, data in seq:                                  # intact: payload as written
        k, t = data.split()
        assert float(t) <= written.get(int(k), float('inf'))


def test_bad_writer_inputs_raise_bag_errors(tmp_path: Path, written) -> None:
    path, _ = written
    before = sorted(p.name for p in path.iterdir())
    with pytest.raises(BagError, match='not empty'):
        BagWriter(path)
    assert sorted(p.name for p in path.iterdir()) == before          # nothing written
    with pytest.raises(BagError, match='not a folder'):
        BagWriter(path / 'metadata.yaml')
    with pytest.raises(BagError, match='compression'):
        BagWriter(tmp_path / 'c', compression='lz5')
    with pytest.raises(BagError, match='clock must be a callable'):
        BagWriter(tmp_path / 'c', clock=0.0)
    assert not (tmp_path / 'c').exists()

    new = tmp_path / 'new'
    with BagWriter(new) as writer:
        with pytest.raises(BagError, match="unknown message type 'nope_msgs/msg/Nope'"):
            writer.add_topic('/x', 'nope_msgs/msg/Nope')
        with pytest.raises(BagError, match='pkg/msg/Type'):
            writer.add_topic('/x', 'JointState')
        with pytest.raises(BagError, match='absolute'):
            writer.add_topic('x', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='QoS'):
            writer.add_topic('/x', 'std_msgs/msg/String', 42)
        writer.add_topic('/s', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='already added'):
            writer.add_topic('/s', 'std_msgs/msg/String')
        with pytest.raises(BagError, match="unknown topic '/x'"):
            writer.write('/x', 0, b'')
        with pytest.raises(BagError, match='t_ns=-1'):
            writer.write('/s', -1, bags.cdr(itf.TOPIC_RUN_PARAMETERS, 0))
        with pytest.raises(BagError, match='data of type str'):
            writer.write('/s', 0, 'text')
        writer.write('/s', 5, bags.cdr(itf.TOPIC_RUN_PARAMETERS, 0))
    with pytest.raises(BagError, match='closed'):
        writer.write('/s', 6, b'')
    assert bag.bag_info(new).topics == {'/s': ('std_msgs/msg/String', 1)}
