"""Bag reader: messages, the one completeness check, chunk CRCs, the raw-chunk API, bad input."""
from __future__ import annotations

import importlib.util
from pathlib import Path
import shutil
import struct

from mcap.reader import make_reader
import pytest
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer
import yaml

from joint_msgs_py import bag
from joint_msgs_py import interface as itf
from joint_msgs_py.bag import MESSAGE_DATA_OFFSET, BagError, BagReader, BagWriter
from joint_msgs_py.bag.layout import MCAP_MAGIC

_spec = importlib.util.spec_from_file_location('joint_msgs_py_test_bags',
                                               Path(__file__).with_name('bags.py'))
bags = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bags)
TOPICS, N, PARAMS, TS = bags.TOPICS, bags.N, bags.PARAMS, bags.TS
FOOTER_BYTES = 1 + 8 + 20 + len(MCAP_MAGIC)      # footer record and the closing magic


@pytest.fixture
def written(tmp_path: Path) -> tuple[Path, dict[str, list[bytes]]]:
    path = tmp_path / 'run1'
    return path, bags.write_bag(path, chunk_bytes=3000)


def _copy_with(src: Path, dst: Path, data: bytes) -> Path:
    """A copy of bag ``src`` (folder ``run1``) whose .mcap holds ``data``."""
    shutil.copytree(src, dst)
    (dst / 'run1_0.mcap').write_bytes(data)
    return dst


def _chunk_indexes(file: Path) -> list:
    with file.open('rb') as f:
        return make_reader(f).get_summary().chunk_indexes


def _in_bag_order(raws: dict[str, list[bytes]]) -> list[tuple[str, int, bytes]]:
    """What :func:`bags.write_bag` wrote, in log-time order (ties: the order written)."""
    out = []
    for k in range(N):
        for topic in TOPICS:
            if topic != itf.TOPIC_RUN_PARAMETERS or not k:
                out.append((topic, k * 1_000_000, raws[topic][k]))
    return out


def test_read_messages_and_bag_info(written) -> None:
    path, raws = written
    info = bag.bag_info(path)
    assert info.storage == 'mcap'
    assert info.topics == {t: (TOPICS[t], len(raws[t])) for t in TOPICS}
    assert info.message_count == bags.total(raws)
    assert info.duration_s == pytest.approx((N - 1) * 1e-3)
    got = list(bag.read_messages(path, [itf.TOPIC_LINE_CURRENTS]))
    assert [t for t, _, _ in got] == [itf.TOPIC_LINE_CURRENTS] * N
    assert [m.vector.z for _, _, m in got] == [-3.0 * k for k in range(N)]
    assert list(bag.read_messages(path, [])) == []
    assert len(list(bag.read_messages(path))) == info.message_count


def test_the_reader_gives_bag_order_raw_bytes_and_decoded_messages(written) -> None:
    path, raws = written
    for where in (path, bag.mcap_file(path)):
        reader = BagReader(where)
        assert reader.indexed and not reader.truncated and reader.topics == TOPICS
        got = list(reader.messages())
        assert [(m.topic, m.log_time_ns, m.raw) for m in got] == _in_bag_order(raws)
        assert {m.msgtype for m in got} == set(TOPICS.values())
        link = [m.msg.position[0] for m in got if m.topic == itf.TOPIC_LINK_ENCODER]
        assert link == [0.001 * k for k in range(N)]
    bare = path.parent / 'bare.mcap'                    # a bare file, no metadata.yaml
    shutil.copy(bag.mcap_file(path), bare)
    assert [m.raw for m in BagReader(bare).messages([itf.TOPIC_CLOCK])] == raws[itf.TOPIC_CLOCK]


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


def test_sqlite3_bags_read_too(tmp_path: Path) -> None:
    path = tmp_path / 'db'
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conn = writer.add_connection(itf.TOPIC_CLOCK, TOPICS[itf.TOPIC_CLOCK], typestore=TS)
        for k in range(10):
            writer.write(conn, k, bags.cdr(itf.TOPIC_CLOCK, k))
    assert bag.bag_info(path).topics == {itf.TOPIC_CLOCK: (TOPICS[itf.TOPIC_CLOCK], 10)}
    assert [t for _, t, _ in bag.read_messages(path)] == list(range(10))
    reader = BagReader(next(path.glob('*.db3')))
    assert reader.mode == 'any' and not reader.indexed and reader.channels == {}
    assert [m.raw for m in reader.messages()] == [bags.cdr(itf.TOPIC_CLOCK, k) for k in range(10)]
    with pytest.raises(BagError, match='complete, indexed MCAP'):
        reader.chunks()


# ----------------------------------------------------------------------------- completeness
def test_one_completeness_check_for_cut_footerless_and_complete_files(written, tmp_path) -> None:
    path, raws = written
    data = (bag.mcap_file(path)).read_bytes()
    assert data[-FOOTER_BYTES] == 0x02                   # the footer record
    cases = {'complete': data, 'cut': data[:len(data) // 2],
             # both magics there, the footer gone: a check of the magic bytes alone passes it
             'no_footer': data[:-FOOTER_BYTES] + MCAP_MAGIC,
             'no_head': b'\x00' * len(MCAP_MAGIC) + data[len(MCAP_MAGIC):]}
    for name, content in cases.items():
        case = _copy_with(path, tmp_path / name, content)
        complete = bag.mcap_is_complete(case / 'run1_0.mcap')
        assert complete == (name == 'complete'), name
        if name == 'no_head':
            with pytest.raises(BagError, match='no_head/run1_0.mcap: truncated or corrupt MCAP'):
                BagReader(case)
        else:
            reader = BagReader(case)
            assert reader.truncated == (not complete) and reader.indexed == complete, name
        if not complete:                                 # the strict readers refuse it at once
            with pytest.raises(BagError, match='truncated MCAP.*bag_reindex'):
                bag.read_messages(case)
            with pytest.raises(BagError, match='truncated MCAP'):
                bag.bag_info(case)
    no_footer = BagReader(tmp_path / 'no_footer')        # every message is there, then the break
    got = []
    with pytest.raises(BagError, match='truncated or corrupt MCAP: read 1501 messages') as info:
        got.extend(no_footer.messages())
    assert info.value.partial and info.value.messages_read == len(got) == bags.total(raws)
    assert [(m.topic, m.log_time_ns, m.raw) for m in got] == _in_bag_order(raws)
    assert bag.reindex(tmp_path / 'no_footer').repaired
    assert bag.mcap_is_complete(bag.mcap_file(tmp_path / 'no_footer'))


def test_a_cut_file_is_read_up_to_the_break_with_a_partial_error(written, tmp_path) -> None:
    path, raws = written
    data = (bag.mcap_file(path)).read_bytes()
    chunks = _chunk_indexes(bag.mcap_file(path))
    cut_at = chunks[len(chunks) // 2].chunk_start_offset + 100      # inside a chunk
    case = _copy_with(path, tmp_path / 'cut', data[:cut_at])
    reader = BagReader(case)
    assert reader.mode == 'stream' and reader.truncated
    got = []
    with pytest.raises(BagError, match=r'cut/run1_0\.mcap: truncated or corrupt MCAP: read '
                                       r'\d+ messages, the last at log time .* s before the data '
                                       r'broke off.*bag_reindex') as info:
        got.extend(reader.messages())
    assert info.value.partial and info.value.messages_read == len(got)
    complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut_at]
    want = _in_bag_order(raws)
    assert [(m.topic, m.log_time_ns, m.raw) for m in got] == want[:len(got)]    # a prefix
    assert got[-1].log_time_ns == complete[-1].message_end_time


# ----------------------------------------------------------------------------- chunk CRCs
@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_the_crc_check_catches_a_flipped_byte_in_a_chunk(tmp_path, compression) -> None:
    path = tmp_path / compression / 'run1'
    raws = bags.write_bag(path, compression=compression, chunk_bytes=3000)
    # plain chunks: the CRC tells; zstd ones: the decompression or the CRC
    why = 'CRC mismatch' if compression == 'none' else '(CRC mismatch|data does not decompress)'
    data = bytearray((bag.mcap_file(path)).read_bytes())
    chunks = _chunk_indexes(bag.mcap_file(path))
    assert len(chunks) > 5
    bad = chunks[len(chunks) // 2]
    data[bad.chunk_start_offset + bad.chunk_length - 10] ^= 0x01     # in a message's payload
    case = _copy_with(path, tmp_path / 'flipped', bytes(data))
    assert bag.mcap_is_complete(case / 'run1_0.mcap')     # complete: only the CRC tells
    before = sum(1 for _, t, _ in _in_bag_order(raws) if t < bad.message_start_time)
    reader = BagReader(case)
    got = []
    with pytest.raises(BagError, match=rf'flipped/run1_0\.mcap: corrupt MCAP: reading failed after '
                                       rf'\d+ messages.*chunk at byte {bad.chunk_start_offset}: '
                                       rf'ValueError: chunk {why}') as info:
        got.extend(reader.messages())
    assert info.value.partial and info.value.messages_read == len(got) >= before
    assert [(m.topic, m.log_time_ns, m.raw) for m in got] == _in_bag_order(raws)[:len(got)]
    with pytest.raises(BagError, match=f'chunk at byte {bad.chunk_start_offset}.*{why}'):
        list(reader.raw_chunks())
    with pytest.raises(BagError, match=why) as info:     # the strict reader too
        list(bag.read_messages(case))
    assert info.value.partial
    (case / 'run1_0.mcap').write_bytes(bytes(data[:-FOOTER_BYTES]))   # read record by record
    with pytest.raises(BagError, match='truncated or corrupt MCAP.*(CRC|ecompress|orrupt)') as info:
        list(BagReader(case).messages())
    assert info.value.messages_read >= before


# ----------------------------------------------------------------------------- raw chunks
def _messages_of_raw_chunks(reader: BagReader, channel_ids=None) -> list:
    """``(log time, chunk offset, offset, topic, data)`` read through the raw-chunk API."""
    out = []
    for chunk in reader.raw_chunks(channel_ids, message_indexes=True):
        for cid, entries in chunk.message_indexes.items():
            for log_ns, offset in struct.iter_unpack('<QQ', entries):
                opcode, length, channel = struct.unpack_from('<BQH', chunk.data, offset)
                assert opcode == 0x05 and channel == cid
                assert struct.unpack_from('<Q', chunk.data, offset + 15)[0] == log_ns
                out.append((log_ns, chunk.info.offset, offset, reader.channels[cid].topic,
                            chunk.data[offset + MESSAGE_DATA_OFFSET:offset + 9 + length]))
    return sorted(out)


@pytest.mark.parametrize('compression', ['', 'zstd'])
def test_raw_chunks_give_the_messages_of_message_iteration(tmp_path, compression) -> None:
    path = tmp_path / 'raw'
    raws = bags.write_bag(path, chunk_bytes=3000, compression=compression)
    reader = BagReader(path)
    assert reader.indexed and len(reader.chunks()) > 5
    assert {ch.topic: ch.msgtype for ch in reader.channels.values()} == TOPICS
    assert {ch.schema_encoding for ch in reader.channels.values()} == {'ros2msg'}
    assert all('MSG: std_msgs/Header' in ch.definition for ch in reader.channels.values()
               if ch.msgtype == 'sensor_msgs/msg/JointState')
    want = [(m.topic, m.log_time_ns, m.raw) for m in reader.messages()]
    got = _messages_of_raw_chunks(reader)
    assert [(topic, t, raw) for t, _c, _o, topic, raw in got] == want
    cid = {ch.topic: i for i, ch in reader.channels.items()}[itf.TOPIC_LINE_CURRENTS]
    assert reader.message_counts[cid] == N
    one = _messages_of_raw_chunks(reader, [cid])
    assert [raw for *_, raw in one] == raws[itf.TOPIC_LINE_CURRENTS]
    assert len(reader.chunks([cid])) <= len(reader.chunks())
    assert all(set(c.message_indexes) == {cid} for c in reader.raw_chunks([cid],
                                                                         message_indexes=True))
    assert all(c.message_indexes == {} for c in reader.raw_chunks([cid]))


# ----------------------------------------------------------------------------- bad input
def test_bad_reader_inputs_raise_bag_errors(tmp_path: Path, written) -> None:
    path, _ = written
    for func in (bag.bag_info, bag.read_messages, bag.read_params):
        with pytest.raises(BagError, match='no such bag folder'):
            func(tmp_path / 'nope')
    with pytest.raises(BagError, match='nope: no such bag'):
        BagReader(tmp_path / 'nope')
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(BagError, match='no metadata.yaml'):
        bag.bag_info(empty)
    with pytest.raises(BagError, match=r'not a rosbag2 bag \(no metadata.yaml and 0 .mcap'):
        BagReader(empty)
    (tmp_path / 'notes.txt').write_text('x')
    with pytest.raises(BagError, match='notes.txt: not a bag'):
        BagReader(tmp_path / 'notes.txt')
    broken = tmp_path / 'broken'
    shutil.copytree(path, broken)
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
    with pytest.raises(BagError, match='corrupt rosbag2 metadata'):
        bag.read_messages(broken)
    with pytest.raises(BagError, match='corrupt rosbag2 metadata'):
        BagReader(broken)
    (broken / 'metadata.yaml').write_text('{{{: not yaml')
    with pytest.raises(BagError, match='corrupt rosbag2 metadata'):
        bag.bag_info(broken)
    missing = tmp_path / 'missing'
    shutil.copytree(path, missing)
    (missing / 'run1_0.mcap').rename(missing / 'other.mcap')
    with pytest.raises(BagError, match='run1_0.mcap .*missing'):
        bag.bag_info(missing)
    with pytest.raises(BagError, match='run1_0.mcap .*missing'):
        BagReader(missing)
    with pytest.raises(BagError, match=r"no topic /nope; it has \['/clock', "):
        bag.read_messages(path, ['/nope', itf.TOPIC_CLOCK])
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='garbage.mcap: truncated or corrupt MCAP: no readable'):
        BagReader(garbage)
