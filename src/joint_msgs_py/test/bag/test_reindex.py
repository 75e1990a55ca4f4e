"""bag_reindex: a prefix recovered wherever the file is cut, the console script, bad input."""
from __future__ import annotations

import importlib.util
from pathlib import Path
import shutil
import subprocess
import sys

from mcap.reader import make_reader
import pytest
from rosbags.highlevel import AnyReader

from joint_msgs_py import bag
from joint_msgs_py.bag import BagError

_spec = importlib.util.spec_from_file_location('joint_msgs_py_test_bags',
                                               Path(__file__).with_name('bags.py'))
bags = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bags)
TOPICS, N, TS = bags.TOPICS, bags.N, bags.TS


def test_reindex_recovers_a_prefix_wherever_the_file_is_cut(tmp_path: Path) -> None:
    path = tmp_path / 'full'
    raws = bags.write_bag(path, chunk_bytes=3000)
    data = bag.mcap_file(path).read_bytes()
    with bag.mcap_file(path).open('rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 10
    step = len(data) // 17 + 1
    for cut in sorted({9, 100, *range(200, len(data), step), len(data) - 40, len(data) - 1}):
        case = tmp_path / f'cut{cut}'
        shutil.copytree(path, case)
        (case / 'full_0.mcap').write_bytes(data[:cut])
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


def test_reindex_rebuilds_lost_or_corrupt_metadata(tmp_path: Path) -> None:
    path = tmp_path / 'run1'
    raws = bags.write_bag(path)
    for text in ('rosbag2_bagfile_information: {version: 9}\n', '{{{: not yaml'):
        (path / 'metadata.yaml').write_text(text)
        result = bag.reindex(path)
        assert not result.repaired and result.dropped_bytes == 0
        assert result.info.message_count == bags.total(raws)
        assert bag.bag_info(path).topics == {t: (TOPICS[t], len(raws[t])) for t in TOPICS}


def test_bag_reindex_console_script(tmp_path: Path) -> None:
    path = tmp_path / 'run1'
    raws = bags.write_bag(path, chunk_bytes=3000)
    data = bag.mcap_file(path).read_bytes()
    bag.mcap_file(path).write_bytes(data[:len(data) // 2])
    exe = Path(sys.executable).with_name('bag_reindex')
    run = [str(exe)] if exe.exists() else [sys.executable, '-m', 'joint_msgs_py.bag.reindex']
    ok = subprocess.run([*run, str(path)], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.startswith(f'{path}: repaired, dropped ')
    assert 0 < bag.bag_info(path).message_count < bags.total(raws)
    again = subprocess.run([sys.executable, '-m', 'joint_msgs_py.bag.reindex', str(path)],
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and 'complete, metadata.yaml rebuilt' in again.stdout
    bad = subprocess.run([*run, str(tmp_path / 'nope')], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 1 and 'no such bag folder' in bad.stderr


def test_bad_reindex_inputs_raise_bag_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match='no such bag folder'):
        bag.reindex(tmp_path / 'nope')
    two = tmp_path / 'two'
    two.mkdir()
    (two / 'a.mcap').write_bytes(b'')
    (two / 'b.mcap').write_bytes(b'')
    with pytest.raises(BagError, match=r"expected one .mcap file to reindex, found \['a.mcap', "):
        bag.reindex(two)


def _in_chunk(file: Path, chunk) -> list[tuple[int, int]]:
    """``(channel id, log time)`` of every message its message indexes list for ``chunk``."""
    with file.open('rb') as f:
        out = []
        for cid, offset in chunk.message_index_offsets.items():
            f.seek(offset + 11)                 # opcode, length, channel id
            n = int.from_bytes(f.read(4), 'little') // 16
            entries = f.read(16 * n)
            out += [(cid, int.from_bytes(entries[16 * i:16 * i + 8], 'little')) for i in range(n)]
    return out


def test_a_damaged_chunk_is_dropped_and_reported_and_the_rest_kept(tmp_path: Path) -> None:
    """8 bytes flipped in a complete file's chunk data: repaired, the loss counted and dated."""
    path = tmp_path / 'run1'
    raws = bags.write_bag(path, chunk_bytes=3000)          # zstd chunks (the default)
    file = bag.mcap_file(path)
    with file.open('rb') as f:
        summary = make_reader(f).get_summary()
    bad = summary.chunk_indexes[len(summary.chunk_indexes) // 2]
    assert bad.compression == 'zstd'
    lost = _in_chunk(file, bad)
    data = bytearray(file.read_bytes())
    at = bad.chunk_start_offset + bad.chunk_length - bad.compressed_size // 2
    data[at:at + 8] = bytes(b ^ 0xFF for b in data[at:at + 8])
    file.write_bytes(bytes(data))
    assert bag.mcap_is_complete(file)                       # complete: only the check tells
    exe = Path(sys.executable).with_name('bag_reindex')
    run = [str(exe)] if exe.exists() else [sys.executable, '-m', 'joint_msgs_py.bag.reindex']
    out = subprocess.run([*run, str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert f'chunk at byte {bad.chunk_start_offset} is damaged' in out.stderr
    assert f'{len(lost)} messages lost, log time {bad.message_start_time * 1e-9:.6f}' in out.stderr
    assert f'dropped 1 damaged chunk(s) with {len(lost)} messages' in out.stdout
    kept = bags.total(raws) - len(lost)
    # the .mcap and metadata.yaml agree, and hold every message of the intact chunks
    info = bag.bag_info(path)
    with file.open('rb') as f:
        stats = make_reader(f, validate_crcs=True).get_summary().statistics
    assert info.message_count == stats.message_count == kept
    got: dict[str, list[bytes]] = {t: [] for t in TOPICS}
    for m in bag.BagReader(path).messages():
        got[m.topic].append(m.raw)
    assert sum(map(len, got.values())) == kept
    with file.open('rb') as f:
        channels = {c.id: c.topic for c in make_reader(f).get_summary().channels.values()}
    gone = {(channels[cid], t_ns) for cid, t_ns in lost}
    for topic in TOPICS:
        want = [r for k, r in enumerate(raws[topic]) if (topic, k * 1_000_000) not in gone]
        assert got[topic] == want, topic
    again = bag.reindex(path)                               # now intact: nothing to do
    assert not again.repaired and again.lost == () and again.info.message_count == kept
