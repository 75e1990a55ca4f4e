"""Bag layer: rosbag2 MCAP layout, round trips through rosbags and mcap, crash safety, errors."""
from __future__ import annotations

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
import numpy as np
from numpy.testing import assert_allclose
import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
import yaml

from joint_msgs_py import bag, interface as itf
from joint_msgs_py.bag import BagError, BagWriter

TS = get_typestore(Stores.ROS2_JAZZY)
TOPICS = {
    itf.TOPIC_LINK_ENCODER: 'sensor_msgs/msg/JointState',
    itf.TOPIC_LINE_CURRENTS: 'geometry_msgs/msg/Vector3Stamped',
    itf.TOPIC_CLOCK: 'rosgraph_msgs/msg/Clock',
    itf.TOPIC_RUN_PARAMETERS: 'std_msgs/msg/String',
}
N = 500
PARAMS = 'joint:\n  ros__parameters:\n    gear_ratio: 100.0\n'


def _cdr(topic: str, k: int) -> bytes:
    """Exact CDR (rosbags) of sample ``k`` on ``topic``."""
    t = TS.types['builtin_interfaces/msg/Time'](sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
    header = TS.types['std_msgs/msg/Header'](stamp=t, frame_id='joint')
    typ = TOPICS[topic]
    if typ == 'sensor_msgs/msg/JointState':
        msg = TS.types[typ](header=header, name=['link'], position=np.array([0.001 * k]),
                            velocity=np.array([-0.5 * k]), effort=np.array([], dtype=float))
    elif typ == 'geometry_msgs/msg/Vector3Stamped':
        msg = TS.types[typ](header=header, vector=TS.types['geometry_msgs/msg/Vector3'](
            x=1.0 * k, y=2.0 * k, z=-3.0 * k))
    elif typ == 'rosgraph_msgs/msg/Clock':
        msg = TS.types[typ](clock=t)
    else:
        msg = TS.types[typ](data=PARAMS)
    return bytes(TS.serialize_cdr(msg, typ))


def _write_bag(path: Path, **kwargs) -> dict[str, list[bytes]]:
    """Interleaved samples on TOPICS (the String once), log time = k ms; returns the raw data."""
    raws: dict[str, list[bytes]] = {t: [] for t in TOPICS}
    with BagWriter(path, params_yaml=PARAMS, **kwargs) as writer:
        for topic, typ in TOPICS.items():
            writer.add_topic(topic, typ, itf.TOPIC_QOS[topic])
        for k in range(N):
            for topic in TOPICS:
                if topic == itf.TOPIC_RUN_PARAMETERS and k:
                    continue
                raws[topic].append(_cdr(topic, k))
                writer.write(topic, k * 1_000_000, raws[topic][-1])
    return raws


@pytest.fixture
def written(tmp_path: Path) -> tuple[Path, dict[str, list[bytes]]]:
    path = tmp_path / 'run1'
    return path, _write_bag(path)


def test_metadata_yaml_is_rosbag2_v9_mcap(written) -> None:
    path, raws = written
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run1.mcap']
    assert info['message_count'] == sum(map(len, raws.values()))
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
    with (path / 'run1.mcap').open('rb') as f:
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
        assert stats.message_count == sum(map(len, raws.values()))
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
    with (path / 'run1.mcap').open('rb') as f:   # sequential read with every CRC checked
        assert sum(1 for _ in StreamReader(f, validate_crcs=True).records) > 0


def test_read_messages_and_bag_info(written) -> None:
    path, raws = written
    info = bag.bag_info(path)
    assert info.storage == 'mcap'
    assert info.topics == {t: (TOPICS[t], len(raws[t])) for t in TOPICS}
    assert info.message_count == sum(map(len, raws.values()))
    assert info.duration_s == pytest.approx((N - 1) * 1e-3)
    got = list(bag.read_messages(path, [itf.TOPIC_LINE_CURRENTS]))
    assert [t for t, _, _ in got] == [itf.TOPIC_LINE_CURRENTS] * N
    assert [m.vector.z for _, _, m in got] == [-3.0 * k for k in range(N)]
    assert list(bag.read_messages(path, [])) == []
    assert len(list(bag.read_messages(path))) == info.message_count


def test_rclpy_serialized_messages_round_trip(tmp_path: Path) -> None:
    """rclpy's serialize_message may add padding bytes; read_messages still decodes them."""
    path = tmp_path / 'rclpy_bag'
    msgs = [itf.joint_state_msg(k * 1000, itf.JOINT_LINK, position=0.1 * k) for k in range(50)]
    msgs += [itf.vector3_msg(7, 1.0, 2.0, 3.0), itf.clock_msg(123)]
    with BagWriter(path) as writer:
        writer.add_topic('/js', 'sensor_msgs/msg/JointState', itf.QOS_STREAM)
        writer.add_topic('/v', 'geometry_msgs/msg/Vector3Stamped', [itf.QOS_STREAM] * 2)
        writer.add_topic('/c', 'rosgraph_msgs/msg/Clock', itf.QOS_CLOCK)
        for k, msg in enumerate(msgs[:50]):
            writer.write('/js', k, serialize_message(msg))
        writer.write('/v', 60, serialize_message(msgs[50]))
        writer.write('/c', 61, serialize_message(msgs[51]))
    got = list(bag.read_messages(path))
    assert [m.position[0] for t, _, m in got if t == '/js'] == [0.1 * k for k in range(50)]
    assert [(m.vector.x, m.header.stamp.nanosec) for t, _, m in got if t == '/v'] == [(1.0, 7)]
    assert [m.clock.nanosec for t, _, m in got if t == '/c'] == [123]
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in info['topics_with_message_count']}
    assert len(qos['/v']) == 2 and qos['/c'][0]['depth'] == itf.QOS_CLOCK.depth
    assert bag.read_params(path) is None


def test_zstd_chunks_and_small_chunks(tmp_path: Path) -> None:
    raws = _write_bag(tmp_path / 'z', compression='zstd', chunk_bytes=4096)
    with (tmp_path / 'z' / 'z.mcap').open('rb') as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) > 5
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    got = list(bag.read_messages(tmp_path / 'z', [itf.TOPIC_CLOCK]))
    assert len(got) == len(raws[itf.TOPIC_CLOCK]) == N


def test_sqlite3_bags_read_too(tmp_path: Path) -> None:
    path = tmp_path / 'db'
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conn = writer.add_connection(itf.TOPIC_CLOCK, TOPICS[itf.TOPIC_CLOCK], typestore=TS)
        for k in range(10):
            writer.write(conn, k, _cdr(itf.TOPIC_CLOCK, k))
    assert bag.bag_info(path).topics == {itf.TOPIC_CLOCK: (TOPICS[itf.TOPIC_CLOCK], 10)}
    assert [t for _, t, _ in bag.read_messages(path)] == list(range(10))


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


def test_a_chunk_reaches_the_file_within_the_flush_interval(tmp_path: Path) -> None:
    """While the writer is open, a copy of the bag repairs to what was written > interval ago."""
    path = tmp_path / 'open'
    writer = BagWriter(path, flush_interval_s=0.05)
    writer.add_topic(itf.TOPIC_CLOCK, TOPICS[itf.TOPIC_CLOCK], itf.QOS_CLOCK)
    for k in range(10):
        writer.write(itf.TOPIC_CLOCK, k, _cdr(itf.TOPIC_CLOCK, k))
    time.sleep(0.06)                     # let the open chunk grow older than the interval
    writer.flush_if_due()                # what the recorder's poll timer calls
    writer.write(itf.TOPIC_CLOCK, 10, _cdr(itf.TOPIC_CLOCK, 10))   # still in the open chunk
    copy = tmp_path / 'copy'
    shutil.copytree(path, copy)
    with pytest.raises(BagError, match='truncated.*bag_reindex'):
        bag.bag_info(copy)
    result = bag.reindex(copy)
    assert result.repaired and result.dropped_bytes == 0
    assert [t for _, t, _ in bag.read_messages(copy)] == list(range(10))
    writer.close()
    assert bag.bag_info(path).message_count == 11
    assert not bag.reindex(path).repaired           # complete: metadata rebuilt only
    assert bag.bag_info(path).message_count == 11


def test_reindex_recovers_a_prefix_wherever_the_file_is_cut(tmp_path: Path) -> None:
    path = tmp_path / 'full'
    raws = _write_bag(path, chunk_bytes=3000)
    data = (path / 'full.mcap').read_bytes()
    with (path / 'full.mcap').open('rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 10
    step = len(data) // 17 + 1
    for cut in sorted({9, 100, *range(200, len(data), step), len(data) - 40, len(data) - 1}):
        case = tmp_path / f'cut{cut}'
        shutil.copytree(path, case)
        (case / 'full.mcap').write_bytes(data[:cut])
        with pytest.raises(BagError, match='truncated'):
            bag.read_messages(case)
        if cut == 9:
            with pytest.raises(BagError, match='not an MCAP file'):
                bag.reindex(case)
            continue
        result = bag.reindex(case)
        assert result.repaired and result.dropped_bytes >= 0
        got: dict[str, list[bytes]] = {t: [] for t in TOPICS}
        with AnyReader([case], default_typestore=TS) as reader:
            for conn, _, raw in reader.messages():
                got[conn.topic].append(raw)
        for topic in TOPICS:
            assert got[topic] == raws[topic][:len(got[topic])], (cut, topic)   # a prefix
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        if complete:        # everything logged before the last complete chunk's end is back
            t_end = complete[-1].message_end_time
            expected = sum(1 for k in range(N) if k * 1_000_000 < t_end) * 3 + 1
            assert sum(map(len, got.values())) >= expected, cut
        assert result.info.message_count == sum(map(len, got.values()))
        assert len(list(bag.read_messages(case))) == result.info.message_count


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


def test_sigkilled_writer_leaves_a_repairable_bag(tmp_path: Path) -> None:
    path = tmp_path / 'crash'
    proc = subprocess.Popen([sys.executable, '-c', CHILD, str(path)], stdout=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30.0)
        assert ready and proc.stdout.readline().strip() == 'ready'
        time.sleep(1.5)                                  # let it write for a while
        kill_t = time.monotonic()
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)                           # nothing of the group is left
    written = {}
    for line in out.splitlines(keepends=True):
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


def test_bad_inputs_raise_bag_errors(tmp_path: Path, written) -> None:
    path, _ = written
    for func in (bag.bag_info, bag.read_messages, bag.read_params, bag.reindex):
        with pytest.raises(BagError, match='no such bag folder'):
            func(tmp_path / 'nope')
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(BagError, match='no metadata.yaml'):
        bag.bag_info(empty)
    broken = tmp_path / 'broken'
    shutil.copytree(path, broken)
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
    with pytest.raises(BagError, match='corrupt rosbag2 metadata'):
        bag.read_messages(broken)
    (broken / 'metadata.yaml').write_text('{{{: not yaml')
    with pytest.raises(BagError, match='corrupt rosbag2 metadata'):
        bag.bag_info(broken)
    assert bag.reindex(broken).info.message_count == bag.bag_info(path).message_count
    missing = tmp_path / 'missing'
    shutil.copytree(path, missing)
    (missing / 'run1.mcap').rename(missing / 'other.mcap')
    with pytest.raises(BagError, match='run1.mcap .*missing'):
        bag.bag_info(missing)
    with pytest.raises(BagError, match=r"unknown topic\(s\) \['/nope'\]"):
        bag.read_messages(path, ['/nope', itf.TOPIC_CLOCK])

    before = sorted(p.name for p in path.iterdir())
    with pytest.raises(BagError, match='not empty'):
        BagWriter(path)
    assert sorted(p.name for p in path.iterdir()) == before          # nothing written
    with pytest.raises(BagError, match='not a folder'):
        BagWriter(path / 'metadata.yaml')
    with pytest.raises(BagError, match='compression'):
        BagWriter(tmp_path / 'c', compression='lz5')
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
            writer.write('/s', -1, _cdr(itf.TOPIC_RUN_PARAMETERS, 0))
        with pytest.raises(BagError, match='data of type str'):
            writer.write('/s', 0, 'text')
        writer.write('/s', 5, _cdr(itf.TOPIC_RUN_PARAMETERS, 0))
    with pytest.raises(BagError, match='closed'):
        writer.write('/s', 6, b'')
    assert bag.bag_info(new).topics == {'/s': ('std_msgs/msg/String', 1)}


def test_bag_reindex_console_script(tmp_path: Path) -> None:
    path = tmp_path / 'run1'
    raws = _write_bag(path, chunk_bytes=3000)
    data = (path / 'run1.mcap').read_bytes()
    (path / 'run1.mcap').write_bytes(data[:len(data) // 2])
    exe = Path(sys.executable).with_name('bag_reindex')
    run = [str(exe)] if exe.exists() else [sys.executable, '-c',
                                           'import sys; from joint_msgs_py.bag import '
                                           'reindex_main; sys.exit(reindex_main())']
    ok = subprocess.run([*run, str(path)], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert 'repaired' in ok.stdout
    assert 0 < bag.bag_info(path).message_count < sum(map(len, raws.values()))
    bad = subprocess.run([*run, str(tmp_path / 'nope')], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 1 and 'no such bag folder' in bad.stderr
