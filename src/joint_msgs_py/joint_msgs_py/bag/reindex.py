"""Repair a bag whose writer was killed: ``bag_reindex BAG_DIR...`` (like ``ros2 bag reindex``)."""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import os
import struct
import sys
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
import zstandard

from joint_msgs_py.bag.chunks import file_records
from joint_msgs_py.bag.layout import (
    MCAP_MAGIC, METADATA_FILE, BagError, BagInfo, bag_info, find_mcap, mcap_is_complete,
    require_folder,
)
from joint_msgs_py.bag.qos import qos_profiles
from joint_msgs_py.bag.writer import (
    DEFAULT_CHUNK_BYTES, McapStream, TopicEntry, bag_metadata, dump_yaml, write_atomic,
)

__all__ = ['ReindexResult', 'main', 'reindex']

_SCAN_ERRORS = (McapError, ValueError, struct.error, UnicodeDecodeError, zstandard.ZstdError,
                EOFError)


@dataclass(frozen=True)
class ReindexResult:
    """Outcome of :func:`reindex`."""

    info: BagInfo
    repaired: bool        # the .mcap was truncated and has been rewritten
    dropped_bytes: int    # bytes after the last complete record that were discarded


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

    def _message(self, msg: Message) -> None:
        if msg.channel_id not in self.channels:
            return
        self.counts[msg.channel_id] += 1
        self.t_min, self.t_max = min(self.t_min, msg.log_time), max(self.t_max, msg.log_time)
        if self.out is not None:
            self.out.add_message(msg.channel_id, msg.log_time, msg.data)

    def metadata(self, file_name: str) -> dict:
        topics = []
        for cid, ch in self.channels.items():
            topics.append((TopicEntry(ch.topic, self.schemas[ch.schema_id].name,
                                      qos_profiles(ch.metadata.get('offered_qos_profiles', '')),
                                      ch.metadata.get('topic_type_hash', ''), cid,
                                      ch.message_encoding), self.counts[cid]))
        start = self.t_min if any(self.counts.values()) else 0
        return bag_metadata(file_name, topics, start, self.t_max - start)


def _scan(file: BinaryIO, recovery: _Recovery) -> int:
    """Feed the readable records of an MCAP stream to ``recovery``.

    Returns the offset after the last complete record; a chunk counts only if it is complete
    and its CRC matches.
    """
    good = file.tell()
    try:
        for records, end in file_records(file):
            for rec in records:
                recovery.take(rec)
            good = end
    except _SCAN_ERRORS:
        pass
    return good


def reindex(path: str | os.PathLike[str]) -> ReindexResult:
    """Repair a bag whose writer was killed, analogous to ``ros2 bag reindex``.

    The .mcap is scanned up to the last complete, CRC-valid chunk; if it lacks its summary and
    footer it is rewritten (atomically) with everything recovered plus a summary, footer and
    rosbag2 metadata record.  metadata.yaml is always rebuilt from the data.
    """
    path = require_folder(path)
    file = find_mcap(path)
    size = file.stat().st_size
    complete = mcap_is_complete(file)
    tmp = file.with_name(file.name + '.reindex')
    out_file = None if complete else tmp.open('wb')
    recovery = _Recovery(None if out_file is None
                         else McapStream(out_file, DEFAULT_CHUNK_BYTES, float('inf'), ''))
    try:
        with file.open('rb') as src:
            good = _scan(src, recovery)
        if good <= len(MCAP_MAGIC):
            raise BagError(f'{file}: not an MCAP file (no valid header)')
        meta = recovery.metadata(file.name)
        if recovery.out is not None:
            recovery.out.flush()
            recovery.out.finish(dump_yaml(meta))
            out_file.close()
            os.replace(tmp, file)
    finally:
        if out_file is not None and not out_file.closed:
            out_file.close()
            tmp.unlink(missing_ok=True)
    write_atomic(path / METADATA_FILE, dump_yaml({'rosbag2_bagfile_information': meta}))
    return ReindexResult(bag_info(path), not complete, 0 if complete else size - good)


def main(argv: list[str] | None = None) -> int:
    """Console script ``bag_reindex BAG_DIR...``: repair bags left by a killed writer."""
    parser = argparse.ArgumentParser(
        prog='bag_reindex', description='Repair rosbag2 MCAP bags whose writer was killed: '
        'recover every complete chunk, rewrite summary, footer and metadata.yaml.')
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
        state = (f'repaired, dropped {res.dropped_bytes} bytes after the last complete chunk'
                 if res.repaired else 'complete, metadata.yaml rebuilt')
        print(f'{bag}: {state}; {res.info.message_count} messages on {len(res.info.topics)} '
              f'topics, {res.info.duration_s:.3f} s')
    return status


if __name__ == '__main__':
    sys.exit(main())
