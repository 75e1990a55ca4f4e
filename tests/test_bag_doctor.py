"""The main job's bag (``run_graph --duration 3``, lock-step) against ``pymcap-cli doctor``.

doctor (pymcap-cli, pinned in requirements.txt) checks an MCAP file against the MCAP
specification and reports findings of three severities: errors (a conformant reader cannot read
the file correctly), warnings (indexed reads or decoding at risk) and info (valid but notable,
e.g. uncompressed chunks, all sequence numbers zero, log times that go back).  Its exit code is
1 if there is an error; ``--format jsonl`` prints one JSON object per finding and a summary.
The bag must have no error, no warning, and no info finding but one: MIXED_COMPRESSION_TYPES.
The writer flushes a chunk at the latest 0.25 s after its first message came (crash safety);
when the graph is quiet (the /joint/ready handshakes before and after the run) such a chunk holds
one 55-byte message, which zstd's frame would make bigger (doctor's CHUNK_COMPRESSION_INEFFICIENT
warning), so the writer stores it plain.  The same bag shows the log times: each stamped
message's log time is its header stamp (checked against the decoded message).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

from mcap.reader import make_reader
import pytest

from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagReader, bag_info, mcap_file

pytestmark = pytest.mark.timeout(400)

DURATION_S = 3.0        # the CI main job's run (.ci/main: run_graph --duration 3)
#: the one info finding the recorder's bags may have (see the module docstring)
ALLOWED_INFO = {'MIXED_COMPRESSION_TYPES'}


def _exe(name: str) -> str:
    return shutil.which(name) or str(Path(sys.executable).with_name(name))


@pytest.fixture(scope='module')
def main_bag(tmp_path_factory) -> Path:
    bag = tmp_path_factory.mktemp('doctor') / 'main'
    domain = 200 + os.getpid() % 16
    run = subprocess.run([_exe('run_graph'), '--duration', str(DURATION_S), '--bag', str(bag),
                          '--domain-id', str(domain), '--no-plots'],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert '(lossless)' in run.stdout
    return bag


def _doctor(file: Path) -> tuple[int, list[dict], dict]:
    """Exit code, findings and summary of ``pymcap-cli doctor --format jsonl file``."""
    run = subprocess.run([_exe('pymcap-cli'), 'doctor', str(file), '--format', 'jsonl'],
                         capture_output=True, text=True, timeout=300)
    lines = [json.loads(line) for line in run.stdout.splitlines() if line.startswith('{')]
    summaries = [line for line in lines if line['type'] == 'summary']
    assert len(summaries) == 1, run.stdout[-2000:] + run.stderr[-2000:]
    return run.returncode, [line for line in lines if line['type'] == 'finding'], summaries[0]


def test_doctor_finds_nothing_wrong_in_the_main_jobs_bag(main_bag: Path) -> None:
    file = mcap_file(main_bag)
    assert file.name == 'main_0.mcap'                       # rosbag2's name for the file
    code, findings, summary = _doctor(file)
    assert [f for f in findings if f['code'] not in ALLOWED_INFO] == []
    assert all(f['severity'] == 'info' for f in findings)
    assert code == 0 and summary['errors'] == summary['warnings'] == 0
    assert summary['complete'] and summary['messages'] == bag_info(main_bag).message_count
    # the start-up handshake is not recorded: its lone tiny chunks during a first start (the
    # kernels compiled) made the median chunk small (SMALL_CHUNKS)
    assert itf.TOPIC_READY not in bag_info(main_bag).topics


def test_doctor_reports_a_damaged_chunk(main_bag: Path, tmp_path: Path) -> None:
    """The check above can fail: a flipped byte in a chunk is an error, exit code 1."""
    file = mcap_file(main_bag)
    with file.open('rb') as f:
        chunk = max(make_reader(f).get_summary().chunk_indexes,
                    key=lambda c: c.compressed_size)
    data = bytearray(file.read_bytes())
    # inside the chunk's compressed data (its record ends with them)
    data[chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size // 2] ^= 0xFF
    bad = tmp_path / file.name
    bad.write_bytes(bytes(data))
    code, findings, summary = _doctor(bad)
    assert code == 1 and summary['errors'] >= 1
    assert {f['code'] for f in findings} & {'CHUNK_CRC_MISMATCH', 'CHUNK_DECOMPRESSION_FAILED'}


def test_log_time_is_the_header_stamp_and_chunks_are_zstd(main_bag: Path) -> None:
    checked, unstamped, clock = {}, [], {0}
    for m in BagReader(main_bag).messages():
        stamp = getattr(getattr(m.msg, 'header', None), 'stamp', None)
        if stamp is None and m.topic == itf.TOPIC_CLOCK:
            stamp = m.msg.clock
        if stamp is None:
            unstamped.append(m)
            continue
        t_ns = stamp.sec * 10**9 + stamp.nanosec
        assert m.log_time_ns == t_ns, m.topic           # sample 0 included (stamp 0)
        checked[m.topic] = checked.get(m.topic, 0) + 1
        if m.topic == itf.TOPIC_CLOCK:
            clock.add(t_ns)
    # no stamp (String topics): the run's time when taken, a /clock stamp
    assert unstamped and all(m.log_time_ns in clock for m in unstamped)
    for topic in (itf.TOPIC_CLOCK, itf.TOPIC_LINK_ENCODER, itf.TOPIC_JOINT_TORQUE,
                  itf.TOPIC_FDI_RESIDUALS):
        assert checked[topic] == DURATION_S * 1000
    with mcap_file(main_bag).open('rb') as f:
        mcap = make_reader(f)
        chunks = mcap.get_summary().chunk_indexes
        publish_is_log = all(msg.publish_time == msg.log_time
                             for _s, _c, msg in mcap.iter_messages())
    assert publish_is_log
    big = [c for c in chunks if c.uncompressed_size > 4096]
    assert big and {c.compression for c in big} == {'zstd'}
    assert sum(c.compressed_size for c in big) * 3 < sum(c.uncompressed_size for c in big)


def test_a_recorded_bag_with_a_damaged_chunk_is_repaired_consistently(main_bag: Path,
                                                                       tmp_path: Path) -> None:
    """8 bytes flipped in a chunk's zstd data: bag_reindex drops that chunk, says so, and the
    repaired .mcap, its statistics and metadata.yaml agree (and doctor passes it)."""
    case = tmp_path / 'main'
    shutil.copytree(main_bag, case)
    file = mcap_file(case)
    with file.open('rb') as f:
        summary = make_reader(f).get_summary()
    chunk = max(summary.chunk_indexes, key=lambda c: c.compressed_size)
    data = bytearray(file.read_bytes())
    at = chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size // 2
    data[at:at + 8] = bytes(b ^ 0xFF for b in data[at:at + 8])
    file.write_bytes(bytes(data))
    run = subprocess.run([_exe('bag_reindex'), str(case)], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    assert f'chunk at byte {chunk.chunk_start_offset} is damaged' in run.stderr
    lost = int(run.stdout.split('damaged chunk(s) with ')[1].split()[0])
    assert lost > 0
    info = bag_info(case)
    with file.open('rb') as f:
        stats = make_reader(f, validate_crcs=True).get_summary().statistics
    assert info.message_count == stats.message_count == summary.statistics.message_count - lost
    assert sum(1 for _ in BagReader(case).messages()) == info.message_count
    code, findings, doc = _doctor(file)
    assert code == 0 and doc['errors'] == doc['warnings'] == 0, findings
