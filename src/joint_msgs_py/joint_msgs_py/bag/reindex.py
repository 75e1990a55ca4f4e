"""Repair a bag: ``bag_reindex BAG_DIR...`` (like ``ros2 bag reindex``).

The .mcap file is scanned record by record through its data section, every chunk's size and
CRC checked (:func:`joint_msgs_py.bag.chunks.chunk_data`):

- a file cut off (a killed writer: no summary and footer) keeps everything up to its last
  complete record;
- a chunk that fails its check (flipped bytes, bad compressed data) is dropped, and the scan goes
  on behind it (the record's length still frames it): every message of the intact chunks is
  kept.  The loss is reported per chunk (:class:`LostChunk`: how many messages, from its
  message indexes, and their log-time range, from its header).

A file that is cut or has a damaged chunk is rewritten (atomically, the same name) with what was
recovered -- messages with their log and publish times and sequence numbers, attachments -- plus
a summary, footer and rosbag2 metadata record; ``metadata.yaml`` is always rebuilt from the
recovered data, so the two never contradict each other.  A complete, intact file is left as it
is.  Bad input raises :class:`~joint_msgs_py.bag.layout.BagError` and changes nothing.
"""
from __future__ import annotations

import argparse
from collections.abc import Iterator
from dataclasses import dataclass
import io
import os
import struct
import sys
from typing import Any, BinaryIO

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Schema
from mcap.data_stream import ReadDataStream
from mcap.stream_reader import StreamReader
import zstandard

from joint_msgs_py.bag.chunks import RECORD_LIMIT, chunk_data
from joint_msgs_py.bag.layout import (
    MCAP_MAGIC, METADATA_FILE, BagError, BagInfo, bag_info, find_mcap, mcap_is_complete,
    require_folder,
)
from joint_msgs_py.bag.qos import qos_profiles
from joint_msgs_py.bag.writer import (
    DEFAULT_CHUNK_BYTES, McapStream, TopicEntry, bag_metadata, dump_yaml, write_atomic,
)

__all__ = ['LostChunk', 'ReindexResult', 'main', 'reindex']

_PARSE_ERRORS = (McapError, ValueError, struct.error, UnicodeDecodeError, zstandard.ZstdError,
                 EOFError, KeyError, IndexError)
_RECORD_HEAD = struct.Struct('<BQ')
_OP_CHUNK, _OP_MESSAGE_INDEX = 0x06, 0x07


@dataclass(frozen=True)
class LostChunk:
    """A damaged chunk that :func:`reindex` dropped."""

    offset: int           # byte offset of the chunk record in the file
    messages: int         # messages it held (its message index entries)
    start_ns: int         # log time range of its messages (its header; ns)
    end_ns: int
    reason: str

    def describe(self) -> str:
        """One line: where, why, how many messages and which log times."""
        return (f'chunk at byte {self.offset} is damaged ({self.reason}): {self.messages} '
                f'messages lost, log time {self.start_ns * 1e-9:.6f} .. '
                f'{self.end_ns * 1e-9:.6f} s')


@dataclass(frozen=True)
class ReindexResult:
    """Outcome of :func:`reindex`."""

    info: BagInfo
    repaired: bool        # the .mcap was rewritten (it was cut off or had a damaged chunk)
    dropped_bytes: int    # bytes after the last complete record that were discarded
    lost: tuple[LostChunk, ...] = ()    # damaged chunks dropped, in file order

    @property
    def lost_messages(self) -> int:
        """Messages of the damaged chunks (not counting a cut-off tail)."""
        return sum(c.messages for c in self.lost)


class _Recovery:
    """What a scan recovers: schemas, channels (with a known schema), counts, time span.

    With ``out`` (a stream to the repaired file) every recovered record is copied to it.
    """

    def __init__(self, out: McapStream | None) -> None:
        self.out = out
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.t_min, self.t_max = 2**64, 0

    def take(self, rec: object) -> None:
        if isinstance(rec, Message):
            self._message(rec)
        elif isinstance(rec, Schema) and rec.id not in self.schemas:
            self.schemas[rec.id] = rec
            if self.out is not None:
                self.out.add_schema(rec)
        elif (isinstance(rec, Channel) and rec.id not in self.channels
              and rec.schema_id in self.schemas):
            self.channels[rec.id] = rec
            self.counts[rec.id] = 0
            if self.out is not None:
                self.out.add_channel(rec)
        elif isinstance(rec, Attachment) and self.out is not None:
            self.out.add_attachment(rec)

    def _message(self, msg: Message) -> None:
        if msg.channel_id not in self.channels:
            return
        self.counts[msg.channel_id] += 1
        self.t_min, self.t_max = min(self.t_min, msg.log_time), max(self.t_max, msg.log_time)
        if self.out is not None:
            self.out.add_message(msg.channel_id, msg.log_time, msg.data, msg.publish_time,
                                 msg.sequence)

    def metadata(self, file_name: str) -> dict:
        topics = []
        for cid, ch in self.channels.items():
            topics.append((TopicEntry(ch.topic, self.schemas[ch.schema_id].name,
                                      qos_profiles(ch.metadata.get('offered_qos_profiles', '')),
                                      ch.metadata.get('topic_type_hash', ''), cid,
                                      ch.message_encoding), self.counts[cid]))
        start = self.t_min if any(self.counts.values()) else 0
        return bag_metadata(file_name, topics, start, self.t_max - start)


def _top_records(file: BinaryIO) -> Iterator[tuple[int, bytes, int]]:
    """``(opcode, body, offset)`` of each complete top-level record after the magic.

    Stops at the end of the file or at the first record that is cut off or impossibly long.
    """
    while True:
        offset = file.tell()
        head = file.read(_RECORD_HEAD.size)
        if len(head) < _RECORD_HEAD.size:
            return
        opcode, length = _RECORD_HEAD.unpack(head)
        if length > RECORD_LIMIT:
            return
        body = file.read(length)
        if len(body) < length:
            return
        yield opcode, body, offset


def _parse(opcode: int, body: bytes) -> Any:
    """The mcap record of one top-level record (None for an unknown opcode)."""
    stream = io.BytesIO(_RECORD_HEAD.pack(opcode, len(body)) + body)
    return next(iter(StreamReader(stream, skip_magic=True, record_size_limit=None).records),
                None)


def _chunk_records(body: bytes) -> tuple[Chunk, list[Any]]:
    """A chunk record's header and the records in it, its size and CRC checked."""
    chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
    data = chunk_data(chunk)
    records, pos = [], 0
    while pos < len(data):
        if pos + _RECORD_HEAD.size > len(data):
            raise ValueError(f'record at byte {pos} of the chunk is cut off')
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        stop = pos + _RECORD_HEAD.size + length
        if stop > len(data):
            raise ValueError(f'record at byte {pos} runs past the end of the chunk')
        records.append(_parse(opcode, data[pos + _RECORD_HEAD.size:stop]))
        pos = stop
    return chunk, records


def _chunk_head(body: bytes) -> tuple[int, int]:
    """The log-time range a chunk's header declares (0, 0 if even that is unreadable)."""
    try:
        start, end = struct.unpack_from('<QQ', body, 0)
    except struct.error:
        return 0, 0
    return start, end


class _Scan:
    """One pass through a file's data section, feeding a :class:`_Recovery`."""

    def __init__(self, recovery: _Recovery) -> None:
        self.recovery = recovery
        self.good = len(MCAP_MAGIC)     # offset after the last complete record
        self.ended = False              # reached the data end (or the footer)
        self.lost: list[dict] = []
        self.compressions: set[str] = set()

    def run(self, file: BinaryIO) -> None:
        if file.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            self.good = 0
            return
        lost_open = None                # the lost chunk whose message indexes follow
        for opcode, body, offset in _top_records(file):
            if opcode == _OP_MESSAGE_INDEX and lost_open is not None:
                try:
                    lost_open['messages'] += len(MessageIndex.read(
                        ReadDataStream(io.BytesIO(body))).records)
                except _PARSE_ERRORS:
                    pass
                self.good = file.tell()
                continue
            lost_open = None
            if opcode == _OP_CHUNK:
                lost_open = self._chunk(body, offset)
            else:
                try:
                    rec = _parse(opcode, body)
                except _PARSE_ERRORS:
                    return              # a broken record outside a chunk: stop before it
                if isinstance(rec, (DataEnd, Footer)):
                    self.good, self.ended = file.tell(), True
                    return
                self.recovery.take(rec)
            self.good = file.tell()

    def _chunk(self, body: bytes, offset: int) -> dict | None:
        try:
            chunk, records = _chunk_records(body)
        except _PARSE_ERRORS as err:
            start, end = _chunk_head(body)
            reason = f'{type(err).__name__}: {err}' if str(err) else type(err).__name__
            self.lost.append({'offset': offset, 'messages': 0, 'start_ns': start,
                              'end_ns': end, 'reason': reason})
            return self.lost[-1]
        self.compressions.add(chunk.compression)
        for rec in records:
            self.recovery.take(rec)
        return None


def _rewrite(src: BinaryIO, file: os.PathLike, compression: str) -> tuple[_Recovery, _Scan]:
    """Copy what a scan of ``src`` recovers to a new file replacing ``file`` (atomically)."""
    tmp = f'{os.fspath(file)}.reindex'
    try:
        with open(tmp, 'wb') as out_file:
            recovery = _Recovery(McapStream(out_file, DEFAULT_CHUNK_BYTES, float('inf'),
                                            compression))
            scan = _Scan(recovery)
            src.seek(0)
            scan.run(src)
            meta = recovery.metadata(os.path.basename(file))
            recovery.out.finish(dump_yaml(meta))
        os.replace(tmp, file)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return recovery, scan


def reindex(path: str | os.PathLike[str]) -> ReindexResult:
    """Repair a bag (module docstring); metadata.yaml is always rebuilt from the data."""
    path = require_folder(path)
    file = find_mcap(path)
    size = file.stat().st_size
    complete = mcap_is_complete(file)
    with file.open('rb') as src:
        recovery = _Recovery(None)
        scan = _Scan(recovery)
        scan.run(src)
        if scan.good <= len(MCAP_MAGIC):
            raise BagError(f'{file}: not an MCAP file (no valid header)')
        repair = not (complete and scan.ended) or bool(scan.lost)
        if repair:
            compression = 'zstd' if 'zstd' in scan.compressions else ''
            recovery, scan = _rewrite(src, file, compression)
    meta = recovery.metadata(file.name)
    write_atomic(path / METADATA_FILE, dump_yaml({'rosbag2_bagfile_information': meta}))
    dropped = size - scan.good if not (complete and scan.ended) else 0
    lost = tuple(LostChunk(**c) for c in scan.lost)
    return ReindexResult(bag_info(path), repair, dropped, lost)


def main(argv: list[str] | None = None) -> int:
    """Console script ``bag_reindex BAG_DIR...``: repair cut or damaged bags."""
    parser = argparse.ArgumentParser(
        prog='bag_reindex', description='Repair rosbag2 MCAP bags whose writer was killed or '
        'whose chunks are damaged: keep every intact chunk, report what was lost, rewrite '
        'summary, footer and metadata.yaml.')
    parser.add_argument('bags', nargs='+', metavar='BAG_DIR', help='bag folder(s)')
    args = parser.parse_args(argv)
    status = 0
    for bag in args.bags:
        try:
            res = reindex(bag)
        except BagError as err:
            print(f'bag_reindex: {err}', file=sys.stderr)
            status = 1
            continue
        for chunk in res.lost:
            print(f'bag_reindex: {bag}: {chunk.describe()}', file=sys.stderr)
        if not res.repaired:
            state = 'complete, metadata.yaml rebuilt'
        else:
            parts = []
            if res.dropped_bytes:
                parts.append(f'dropped {res.dropped_bytes} bytes after the last complete chunk')
            if res.lost:
                parts.append(f'dropped {len(res.lost)} damaged chunk(s) with '
                             f'{res.lost_messages} messages')
            state = 'repaired, ' + ' and '.join(parts or ['summary and footer rewritten'])
        print(f'{bag}: {state}; {res.info.message_count} messages on {len(res.info.topics)} '
              f'topics, {res.info.duration_s:.3f} s')
    return status


if __name__ == '__main__':
    sys.exit(main())
