"""The crash-safe rosbag2 MCAP writer (no rclpy).

A bag is a folder ``<name>/`` holding ``metadata.yaml`` (rosbag2 version 9, storage ``mcap``)
and ``<name>_0.mcap`` (rosbag2's name for the first file, the one ``ros2 bag reindex`` looks for;
see :func:`joint_msgs_py.bag.layout.data_file_name`).  The MCAP file has profile ``ros2``; one
schema per type with encoding ``ros2msg`` and the full message definition; channels with message
encoding ``cdr`` and ``offered_qos_profiles`` / ``topic_type_hash`` metadata; zstd-compressed
chunks (``compression='none'`` for plain ones; a chunk that zstd cannot make smaller, a lone
tiny message, is stored plain), each in log-time order; message, chunk, attachment
and metadata indexes; statistics (channels without messages left out, as rosbag2 does); a
``rosbag2`` metadata record -- the layout ``ros2 bag info/play``, Foxglove and PlotJuggler open,
and that ``pymcap-cli doctor`` passes without a finding.  An optional ``params.yaml`` holds the
run's parameter file (rosbag2 tools ignore extra files); at close it is also attached to the
MCAP file (attachment ``params.yaml``), so that a bare ``.mcap`` carries it.

Times.  :meth:`BagWriter.write` takes the message's log time (the recorder gives its sample
time, see :mod:`joint_msgs_py.bag.stamps`) and optionally a publish time (default: the log time);
``sequence`` is the writer's arrival count, so the order in which the messages came is kept
although each chunk is sorted by log time.

Crash safety.  Messages are buffered in one open chunk that is written out whole and flushed to
the OS (``file.flush``, no fsync) when it reaches ``chunk_bytes`` or is ``flush_interval_s`` old
(checked on every write and by :meth:`BagWriter.flush_if_due`, against the writer's ``clock``;
with a ``reorder_window_s`` a message may wait for the next chunk, never longer than
``flush_interval_s`` after it came: see :class:`McapStream`).
Schemas and channels go to the file as soon as a topic is added, and ``metadata.yaml`` is
replaced atomically at open, on every new topic and at close.  A writer killed with SIGKILL
therefore loses at most the open chunk (the last ``flush_interval_s``); the file it leaves has no
summary and footer, which the readers report as a :class:`BagError`, and
:func:`joint_msgs_py.bag.reindex` (console script ``bag_reindex``) repairs it.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
import os
from pathlib import Path
import struct
import time
from typing import Any, BinaryIO
import zlib

from mcap.data_stream import RecordBuilder
from mcap.records import (
    Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header,
    MessageIndex, Metadata, MetadataIndex, Schema, Statistics, SummaryOffset,
)
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_typestore
import yaml
import zstandard

from joint_msgs_py.bag.definitions import message_definition
from joint_msgs_py.bag.layout import (
    BAG_VERSION, MCAP_MAGIC, METADATA_FILE, PARAMS_FILE, ROS_DISTRO, STORAGE_ID, BagError,
    data_file_name,
)
from joint_msgs_py.bag.qos import qos_profiles, qos_yaml

__all__ = ['COMPRESSIONS', 'DEFAULT_CHUNK_BYTES', 'DEFAULT_FLUSH_INTERVAL_S', 'BagWriter']

DEFAULT_CHUNK_BYTES = 768 * 1024      # rosbag2's MCAP default chunk size
DEFAULT_FLUSH_INTERVAL_S = 0.25
_LIBRARY = 'joint_msgs_py.bag (mcap records)'
_MSG_HEAD = struct.Struct('<BQHIQQ')  # opcode, record length, channel, sequence, log, publish
_OP_MESSAGE = 0x05
_compress = zstandard.ZstdCompressor().compress
#: the chunk compressions a writer takes -> the MCAP name ('' = none)
COMPRESSIONS = {'zstd': 'zstd', 'none': ''}
PARAMS_MEDIA_TYPE = 'application/yaml'


# ----------------------------------------------------------------------------- MCAP stream
class McapStream:
    """Chunked MCAP writer that writes each chunk whole, in log-time order, and flushes it.

    Messages wait in the open chunk until it is ``flush_interval_s`` old (by ``clock``, from
    the arrival of its oldest message) or ``chunk_bytes`` big; a chunk's records are then
    sorted by log time (ties: arrival), so each chunk and its message indexes are in log-time
    order.  With ``reorder_window_ns`` > 0 a due chunk keeps back the messages that came in
    the last half interval *and* lie within ``reorder_window_ns`` of the newest log time, so
    that a message that comes a little late (a slower publisher) still lands in log-time order
    in the next chunk; no message waits longer than ``flush_interval_s`` (plus the caller's
    polling), which is what a crash can lose.
    """

    def __init__(self, file: BinaryIO, chunk_bytes: int, flush_interval_s: float,
                 compression: str, clock: Callable[[], float] = time.monotonic,
                 reorder_window_ns: int = 0) -> None:
        self._file = file
        self._clock = clock
        self._chunk_bytes = chunk_bytes
        self._interval_s = flush_interval_s
        self._compression = compression
        self._window_ns = int(reorder_window_ns)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.t_min = self.t_max = 0
        #: open chunk: (log time, arrival number, arrival time, channel id, message record)
        self._pending: list[tuple[int, int, float, int, bytes]] = []
        self._pending_bytes = 0
        self._size_due = chunk_bytes
        self._arrivals = 0
        self._newest_ns = 0
        self._opened_at = 0.0
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        file.write(MCAP_MAGIC)
        self._put(Header(profile='ros2', library=_LIBRARY))

    def _put(self, *records: Any) -> int:
        """Write records at the top level of the data section and flush; return their offset."""
        offset = self._file.tell()
        builder = RecordBuilder()
        for record in records:
            record.write(builder)
        self._file.write(builder.end())
        self._file.flush()
        return offset

    def add_schema(self, schema: Schema) -> None:
        self.schemas[schema.id] = schema
        self._put(schema)

    def add_channel(self, channel: Channel) -> None:
        self.channels[channel.id] = channel
        self.counts.setdefault(channel.id, 0)
        self._put(channel)

    def add_attachment(self, attachment: Attachment) -> None:
        """Write an attachment record (outside the chunks) and remember its index."""
        builder = RecordBuilder()
        attachment.write(builder)
        offset = self._put(attachment)
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=builder.count, log_time=attachment.log_time,
            create_time=attachment.create_time, data_size=len(attachment.data),
            name=attachment.name, media_type=attachment.media_type))

    def add_message(self, channel_id: int, log_ns: int, data: bytes,
                    publish_ns: int | None = None, sequence: int | None = None) -> None:
        """Queue one message; ``sequence`` defaults to the arrival count (mod 2**32)."""
        # the record is built first, so that bad input raises before any state changes
        if channel_id not in self.counts:
            raise KeyError(channel_id)
        seq = self._arrivals & 0xFFFFFFFF if sequence is None else sequence
        record = _MSG_HEAD.pack(_OP_MESSAGE, 22 + len(data), channel_id, seq, log_ns,
                                log_ns if publish_ns is None else publish_ns) + data
        now = self._clock()
        if not self._pending:
            self._opened_at = now
        self._pending.append((log_ns, self._arrivals, now, channel_id, record))
        self._arrivals += 1
        self._pending_bytes += len(record)
        self._newest_ns = max(self._newest_ns, log_ns)
        self.counts[channel_id] += 1
        if self._pending_bytes >= self._size_due or now - self._opened_at >= self._interval_s:
            self.flush(hold=True)

    def flush_if_due(self) -> None:
        if self._pending and self._clock() - self._opened_at >= self._interval_s:
            self.flush(hold=True)

    def flush(self, hold: bool = False) -> None:
        """Write the open chunk and its message indexes, then flush the file to the OS.

        With ``hold`` (a due chunk) the late-arrival window of the class docstring applies;
        without it every queued message goes out.
        """
        if not self._pending:
            return
        ready, held = self._pending, []
        if hold and self._window_ns > 0:
            cut_ns = self._newest_ns - self._window_ns
            young = self._clock() - 0.5 * self._interval_s
            ready = [m for m in self._pending if m[0] <= cut_ns or m[2] <= young]
            if len(ready) < len(self._pending):
                held = [m for m in self._pending if not (m[0] <= cut_ns or m[2] <= young)]
        self._pending = held
        self._pending_bytes = sum(len(m[4]) for m in held)
        self._size_due = self._pending_bytes + self._chunk_bytes
        self._opened_at = min(m[2] for m in held) if held else 0.0
        if ready:
            self._write_chunk(sorted(ready, key=lambda m: (m[0], m[1])))

    def _write_chunk(self, items: list[tuple[int, int, float, int, bytes]]) -> None:
        index: dict[int, list[tuple[int, int]]] = {}
        pos = 0
        for t_ns, _n, _at, cid, record in items:
            index.setdefault(cid, []).append((t_ns, pos))
            pos += len(record)
        raw = b''.join(m[4] for m in items)
        compression = self._compression
        data = _compress(raw) if compression == 'zstd' else raw
        if len(data) >= len(raw):       # a lone tiny message: zstd's frame makes it bigger
            compression, data = '', raw
        t0, t1 = items[0][0], items[-1][0]
        if self._chunk_indexes:
            self.t_min, self.t_max = min(self.t_min, t0), max(self.t_max, t1)
        else:
            self.t_min, self.t_max = t0, t1
        start = self._file.tell()
        builder = RecordBuilder()
        Chunk(compression=compression, data=data, message_start_time=t0,
              message_end_time=t1, uncompressed_crc=zlib.crc32(raw),
              uncompressed_size=len(raw)).write(builder)
        chunk_length = builder.count
        offsets = {}
        for cid, entries in index.items():
            offsets[cid] = start + builder.count
            MessageIndex(channel_id=cid, records=entries).write(builder)
        index_length = builder.count - chunk_length
        self._file.write(builder.end())
        self._file.flush()
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=t1, chunk_start_offset=start,
            chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=index_length, compression=compression,
            compressed_size=len(data), uncompressed_size=len(raw)))

    def finish(self, rosbag2_metadata: str) -> None:
        """Write the last chunk, the rosbag2 metadata record, summary and footer.

        The statistics count messages per channel for the channels that have any (as rosbag2
        does: a channel without messages is left out of ``channel_message_counts``).
        """
        self.flush()
        meta = Metadata(name='rosbag2', metadata={'serialized_metadata': rosbag2_metadata})
        offset = self._file.tell()
        builder = RecordBuilder()
        meta.write(builder)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=builder.count,
                                                    name='rosbag2'))
        DataEnd(data_section_crc=0).write(builder)
        self._file.write(builder.end())
        summary_start = self._file.tell()
        stats = Statistics(
            attachment_count=len(self._attachment_indexes), channel_count=len(self.channels),
            channel_message_counts={cid: n for cid, n in self.counts.items() if n},
            chunk_count=len(self._chunk_indexes),
            message_count=sum(self.counts.values()), message_end_time=self.t_max,
            message_start_time=self.t_min, metadata_count=len(self._metadata_indexes),
            schema_count=len(self.schemas))
        groups = [(0x03, list(self.schemas.values())), (0x04, list(self.channels.values())),
                  (0x0B, [stats]), (0x08, self._chunk_indexes),
                  (0x0A, self._attachment_indexes), (0x0D, self._metadata_indexes)]
        summary = RecordBuilder()
        offsets = []
        for opcode, records in groups:
            begin = summary.count
            for record in records:
                record.write(summary)
            if summary.count > begin:
                offsets.append(SummaryOffset(group_opcode=opcode,
                                             group_start=summary_start + begin,
                                             group_length=summary.count - begin))
        offset_start = summary_start + summary.count
        for record in offsets:
            record.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack('<BQQQ', 0x02, 20, summary_start, offset_start),
                         zlib.crc32(data))
        builder = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=offset_start,
               summary_crc=crc).write(builder)
        self._file.write(data + builder.end() + MCAP_MAGIC)
        self._file.flush()


# ----------------------------------------------------------------------------- metadata
@dataclass(frozen=True)
class TopicEntry:
    """One topic of a bag as metadata.yaml lists it."""

    name: str
    msgtype: str
    qos: list[Qos]
    digest: str
    channel_id: int
    serialization_format: str = 'cdr'


def bag_metadata(file_name: str, topics: Iterable[tuple[TopicEntry, int]], start_ns: int,
                 duration_ns: int) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping (metadata version 9) of a one-file bag."""
    entries = [{'topic_metadata': {'name': t.name, 'type': t.msgtype,
                                   'serialization_format': t.serialization_format,
                                   'offered_qos_profiles': dump_qos_v9(t.qos),
                                   'type_description_hash': t.digest},
                'message_count': int(n)} for t, n in topics]
    count = sum(e['message_count'] for e in entries)
    start = int(start_ns) if count else 0
    duration = int(duration_ns) if count else 0
    return {'version': BAG_VERSION, 'storage_identifier': STORAGE_ID,
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count, 'topics_with_message_count': entries,
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [file_name],
            'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': {}, 'ros_distro': ROS_DISTRO}


def params_attachment(yaml_text: str, log_ns: int) -> Attachment:
    """The run's parameter file as the MCAP attachment ``params.yaml`` (log time ``log_ns``)."""
    return Attachment(create_time=time.time_ns(), log_time=log_ns, name=PARAMS_FILE,
                      media_type=PARAMS_MEDIA_TYPE, data=yaml_text.encode('utf-8'))


def dump_yaml(data: Any) -> str:
    """YAML text of ``data`` in block style, keys in their order."""
    return yaml.safe_dump(data, default_flow_style=False, sort_keys=False)


def write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` atomically (a reader sees the old or the new file)."""
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(text, encoding='utf-8')
    os.replace(tmp, path)


# ----------------------------------------------------------------------------- writer
class BagWriter:
    """Write a rosbag2 MCAP bag (crash-safe: see the module docstring); not thread-safe.

    Parameters
    ----------
    path
        Bag folder to create (it may exist if empty); the data file is ``<path>/<name>_0.mcap``.
    params_yaml
        The run's parameter file (YAML text), written to ``<path>/params.yaml``.
    chunk_bytes
        Chunk size (bytes, uncompressed) at which a chunk is written out.
    flush_interval_s
        Age (s, by ``clock``) at which the open chunk is written out: the most a crash loses.
    compression
        Chunk compression: ``'zstd'`` (default; about 4x smaller) or ``'none'`` (also ``''``).
    reorder_window_s
        Log-time span (s) behind the newest message within which a due chunk keeps back what
        came in the last half ``flush_interval_s``, so that late messages still land in
        log-time order (0: none; see :class:`McapStream`).
    clock
        Monotonic time source (s) the chunk age is measured with; tests pass a fake one.
    """

    def __init__(self, path: str | os.PathLike[str], *, params_yaml: str | None = None,
                 chunk_bytes: int = DEFAULT_CHUNK_BYTES,
                 flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
                 compression: str = 'zstd', reorder_window_s: float = 0.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        path = Path(path)
        if compression not in COMPRESSIONS and compression != '':
            raise BagError(f"{path}: compression must be 'zstd' or 'none', got {compression!r}")
        if not isinstance(reorder_window_s, (int, float)) or not 0 <= reorder_window_s < 3600:
            raise BagError(f'{path}: reorder_window_s must be in [0, 3600) s, got '
                           f'{reorder_window_s!r}')
        if not callable(clock):
            raise BagError(f'{path}: clock must be a callable returning seconds, got {clock!r}')
        if not chunk_bytes > 0 or not flush_interval_s > 0:
            raise BagError(f'{path}: chunk_bytes ({chunk_bytes}) and flush_interval_s '
                           f'({flush_interval_s} s) must be > 0')
        if params_yaml is not None and not isinstance(params_yaml, str):
            raise BagError(f'{path}: params_yaml must be YAML text, got {type(params_yaml)}')
        if path.exists() and not path.is_dir():
            raise BagError(f'{path}: exists and is not a folder')
        if path.is_dir() and any(path.iterdir()):
            raise BagError(f'{path}: folder exists and is not empty; not overwriting a bag')
        if not path.resolve().name:
            raise BagError(f'{path}: a bag needs a folder name')
        self.path = path
        self.file_name = data_file_name(path.resolve().name)
        try:
            path.mkdir(parents=True, exist_ok=True)
            self._file = (path / self.file_name).open('xb')
        except OSError as err:
            raise BagError(f'{path}: cannot create the bag: {err}') from err
        self._store = get_typestore(Stores.ROS2_JAZZY)
        self._stream = McapStream(self._file, chunk_bytes, flush_interval_s,
                                  COMPRESSIONS.get(compression, ''), clock,
                                  int(round(reorder_window_s * 1e9)))
        self._params: str | None = None
        self._topics: dict[str, TopicEntry] = {}
        self._channel_of: dict[str, int] = {}
        self._schema_of: dict[str, int] = {}
        self._closed = False
        if params_yaml is not None:
            self.set_params(params_yaml)
        self._write_metadata()

    # -- topics and messages
    def add_topic(self, topic: str, msgtype: str, qos: Any = None) -> None:
        """Register ``topic`` of type ``msgtype`` ('pkg/msg/Type') with its offered QoS.

        ``qos``: an rclpy ``QoSProfile`` (or a list of them, one per publisher), rosbag2
        ``offered_qos_profiles`` YAML text, or rosbags ``Qos`` objects.
        """
        self._check_open()
        if not isinstance(topic, str) or not topic.startswith('/'):
            raise BagError(f'{self.path}: topic name {topic!r} must be absolute (start with /)')
        if topic in self._topics:
            raise BagError(f'{self.path}: topic {topic} was already added '
                           f'(as {self._topics[topic].msgtype})')
        profiles = qos_profiles(qos)
        try:
            text, digest = message_definition(msgtype, self._store)
        except BagError as err:
            raise BagError(f'{self.path}: cannot add {topic}: {err}') from err
        if msgtype not in self._schema_of:
            self._schema_of[msgtype] = len(self._schema_of) + 1
            self._stream.add_schema(Schema(id=self._schema_of[msgtype], data=text.encode(),
                                           encoding='ros2msg', name=msgtype))
        cid = len(self._topics) + 1
        self._stream.add_channel(Channel(
            id=cid, topic=topic, message_encoding='cdr', schema_id=self._schema_of[msgtype],
            metadata={'offered_qos_profiles': qos_yaml(profiles), 'topic_type_hash': digest}))
        self._topics[topic] = TopicEntry(topic, msgtype, profiles, digest, cid)
        self._channel_of[topic] = cid
        self._write_metadata()

    def write(self, topic: str, t_ns: int, data: bytes | bytearray | memoryview,
              publish_ns: int | None = None) -> None:
        """Append one message: ``data`` is its serialized CDR (as on the wire).

        ``t_ns`` (>= 0) is its log time, ``publish_ns`` its publish time (default ``t_ns``).
        """
        try:
            cid = self._channel_of[topic]
        except KeyError:
            self._check_open()
            raise BagError(f'{self.path}: unknown topic {topic!r} (add_topic it first)') from None
        try:
            self._stream.add_message(cid, t_ns, data, publish_ns)
        except (struct.error, TypeError) as err:
            raise BagError(f'{self.path}: bad message for {topic}: t_ns={t_ns!r}, publish_ns='
                           f'{publish_ns!r} (int ns >= 0), data of type {type(data).__name__} '
                           f'(bytes): {err}') from err

    def flush(self) -> None:
        """Write out the open chunk now and flush the file to the OS."""
        self._check_open()
        self._stream.flush()

    def flush_if_due(self) -> None:
        """Write out the open chunk if it is older than ``flush_interval_s`` (call it often)."""
        if not self._closed:
            self._stream.flush_if_due()

    def set_params(self, yaml_text: str) -> None:
        """(Re)write ``params.yaml``, the run's parameter file."""
        self._check_open()
        if not isinstance(yaml_text, str):
            raise BagError(f'{self.path}: params must be YAML text, got {type(yaml_text)}')
        write_atomic(self.path / PARAMS_FILE, yaml_text)
        self._params = yaml_text

    # -- state
    @property
    def topics(self) -> dict[str, str]:
        """Topic -> message type of every added topic."""
        return {name: t.msgtype for name, t in self._topics.items()}

    @property
    def counts(self) -> dict[str, int]:
        """Topic -> number of messages written so far."""
        return {name: self._stream.counts[t.channel_id] for name, t in self._topics.items()}

    @property
    def duration_ns(self) -> int:
        """Time from the first to the last message written out so far (ns)."""
        return self._stream.t_max - self._stream.t_min

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def _metadata(self) -> dict[str, Any]:
        s = self._stream
        return bag_metadata(self.file_name,
                            [(t, s.counts[t.channel_id]) for t in self._topics.values()],
                            s.t_min, s.t_max - s.t_min)

    def _write_metadata(self) -> None:
        write_atomic(self.path / METADATA_FILE,
                     dump_yaml({'rosbag2_bagfile_information': self._metadata()}))

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'{self.path}: the bag writer is closed')

    def close(self) -> None:
        """Write the summary and footer, close the file and write the final metadata.yaml."""
        if self._closed:
            return
        self._closed = True
        self._channel_of = {}
        try:
            self._stream.flush()
            if self._params is not None:
                self._stream.add_attachment(params_attachment(self._params, self._stream.t_min))
            self._stream.finish(dump_yaml(self._metadata()))
        finally:
            self._file.close()
        self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

