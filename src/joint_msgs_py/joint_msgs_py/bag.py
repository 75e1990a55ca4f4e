"""rosbag2 bags in MCAP storage: a crash-safe writer, readers, and a repair tool (no rclpy).

A bag is a folder ``<name>/`` holding ``metadata.yaml`` (rosbag2 version 9, storage ``mcap``)
and ``<name>.mcap`` (profile ``ros2``; one schema per type with encoding ``ros2msg`` and the full
message definition; channels with message encoding ``cdr`` and ``offered_qos_profiles`` /
``topic_type_hash`` metadata; chunk, message and metadata indexes; statistics; a ``rosbag2``
metadata record) -- the layout ``ros2 bag info/play``, Foxglove and PlotJuggler open.  An optional
``params.yaml`` holds the run's parameter file (rosbag2 tools ignore extra files).

Crash safety.  Messages are buffered in one open chunk that is written out whole and flushed to
the OS (``file.flush``, no fsync) when it reaches ``chunk_bytes`` or is ``flush_interval_s`` old
(checked on every write and by :meth:`BagWriter.flush_if_due`).  Schemas and channels go to the
file as soon as a topic is added, and ``metadata.yaml`` is replaced atomically at open, on every
new topic and at close.  A writer killed with SIGKILL therefore loses at most the open chunk (the
last ``flush_interval_s``); the file it leaves has no summary and footer, which the readers here
report as a :class:`BagError`, and :func:`reindex` (console script ``bag_reindex``) repairs it.
"""
from __future__ import annotations

import argparse
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
import os
from pathlib import Path
import re
import struct
import sys
import time
from typing import Any, BinaryIO
import zlib

from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message,
                          MessageIndex, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import TypesysError
from ruamel.yaml import YAMLError as RuamelYAMLError
import yaml
import zstandard

__all__ = ['BagError', 'BagInfo', 'BagWriter', 'ReindexResult', 'bag_info', 'message_definition',
           'main', 'qos_profiles', 'read_messages', 'read_params', 'reindex', 'reindex_main']

BAG_VERSION = 9
STORAGE_ID = 'mcap'
ROS_DISTRO = 'jazzy'
PARAMS_FILE = 'params.yaml'
DEFAULT_CHUNK_BYTES = 768 * 1024      # rosbag2's MCAP default chunk size
DEFAULT_FLUSH_INTERVAL_S = 0.25
_MAGIC = b'\x89MCAP0\r\n'
_LIBRARY = 'joint_msgs_py.bag (mcap records)'
_MSG_HEAD = struct.Struct('<BQHIQQ')  # opcode, record length, channel, sequence, log, publish
_OP_MESSAGE = 0x05
_RECORD_LIMIT = 1 << 31
_compress = zstandard.ZstdCompressor().compress


class BagError(RuntimeError):
    """A bag cannot be written, read or repaired; the message names the path and the problem."""


# ----------------------------------------------------------------------------- definitions
_UNKNOWN_TYPE = re.compile(r"Type '([^']+)' is unknown")


def _ament_msg_file(msgtype: str) -> Path | None:
    pkg, _, name = msgtype.partition('/msg/')
    for prefix in os.environ.get('AMENT_PREFIX_PATH', sys.prefix).split(os.pathsep):
        candidate = Path(prefix, 'share', pkg, 'msg', f'{name}.msg')
        if prefix and candidate.is_file():
            return candidate
    return None


def message_definition(msgtype: str, typestore: Any = None) -> tuple[str, str]:
    """Full ``ros2msg`` definition text and RIHS01 type hash of ``msgtype`` ('pkg/msg/Type').

    Looks in rosbags' Jazzy type store first, then for ``share/<pkg>/msg/<Type>.msg`` files under
    ``AMENT_PREFIX_PATH`` (for types the store lacks, and their dependencies).
    """
    if not re.fullmatch(r'[A-Za-z_][\w]*/msg/[A-Za-z_]\w*', msgtype):
        raise BagError(f"message type {msgtype!r} is not of the form 'pkg/msg/Type'")
    store = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
    for _ in range(100):
        try:
            text, _ = store.generate_msgdef(msgtype, ros_version=2)
            return text, store.hash_rihs01(msgtype)
        except TypesysError as err:
            match = _UNKNOWN_TYPE.search(str(err))
            missing = match.group(1) if match else msgtype
            path = _ament_msg_file(missing)
            if path is None:
                raise BagError(f'unknown message type {missing!r} (needed for {msgtype!r}): '
                               'not in the rosbags Jazzy type store nor under '
                               'AMENT_PREFIX_PATH') from err
            store.register(get_types_from_msg(path.read_text(), missing))
    raise BagError(f'message type {msgtype!r}: dependency resolution did not converge')


# ----------------------------------------------------------------------------- QoS
def _policy(value: Any, enum: type) -> Any:
    name = getattr(value, 'name', value)
    if isinstance(name, int):
        return enum(name)
    return enum.__members__[str(name).upper()]


def _qos_time(value: Any) -> QosTime:
    ns = int(getattr(value, 'nanoseconds', value or 0))
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _qos_of_profile(profile: Any) -> Qos:
    """rosbags ``Qos`` of an rclpy-like QoSProfile (read by attribute, rclpy is not imported)."""
    return Qos(_policy(profile.history, QosHistory), int(profile.depth),
               _policy(profile.reliability, QosReliability),
               _policy(profile.durability, QosDurability), _qos_time(profile.deadline),
               _qos_time(profile.lifespan), _policy(profile.liveliness, QosLiveliness),
               _qos_time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def qos_profiles(spec: Any) -> list[Qos]:
    """Offered QoS profiles (rosbags ``Qos``) of ``spec``.

    ``spec``: None, rosbag2 ``offered_qos_profiles`` YAML text, a dict, a rosbags ``Qos``, an
    rclpy ``QoSProfile`` or ``TopicEndpointInfo`` (read by attribute), or a list of those.
    """
    if spec is None:
        return []
    if isinstance(spec, Qos):
        return [spec]
    try:
        if isinstance(spec, str):
            return parse_qos(spec) if spec.strip() and spec.strip() != '[]' else []
        if isinstance(spec, dict):
            return parse_qos([spec])
        if isinstance(spec, (list, tuple)):
            return [q for item in spec for q in qos_profiles(item)]
        return [_qos_of_profile(getattr(spec, 'qos_profile', spec))]
    except (AttributeError, KeyError, TypeError, ValueError, yaml.YAMLError,
            RuamelYAMLError) as err:
        raise BagError(f'cannot read a QoS profile from {spec!r}: {err}') from err


def _qos_yaml(qos: list[Qos]) -> str:
    return yaml.safe_dump(dump_qos_v9(qos), default_flow_style=False, sort_keys=False).strip()


# ----------------------------------------------------------------------------- MCAP stream
class _McapStream:
    """Chunked MCAP writer that writes each chunk whole and flushes it to the OS."""

    def __init__(self, file: BinaryIO, chunk_bytes: int, flush_interval_s: float,
                 compression: str) -> None:
        self._file = file
        self._chunk_bytes = chunk_bytes
        self._interval_s = flush_interval_s
        self._compression = compression
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.t_min = self.t_max = 0
        self._chunk = bytearray()
        self._index: dict[int, list[tuple[int, int]]] = {}
        self._t0 = self._t1 = 0
        self._opened_at = 0.0
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        file.write(_MAGIC)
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

    def add_message(self, channel_id: int, t_ns: int, data: bytes) -> None:
        # the record is built first, so that bad input raises before any state changes
        record = _MSG_HEAD.pack(_OP_MESSAGE, 22 + len(data), channel_id, 0, t_ns, t_ns) + data
        chunk = self._chunk
        if not chunk:
            self._opened_at = time.monotonic()
            self._t0 = self._t1 = t_ns
        elif t_ns < self._t0:
            self._t0 = t_ns
        elif t_ns > self._t1:
            self._t1 = t_ns
        self._index.setdefault(channel_id, []).append((t_ns, len(chunk)))
        chunk += record
        self.counts[channel_id] += 1
        if (len(chunk) >= self._chunk_bytes
                or time.monotonic() - self._opened_at >= self._interval_s):
            self.flush()

    def flush_if_due(self) -> None:
        if self._chunk and time.monotonic() - self._opened_at >= self._interval_s:
            self.flush()

    def flush(self) -> None:
        """Write the open chunk and its message indexes, then flush the file to the OS."""
        if not self._chunk:
            return
        raw = bytes(self._chunk)
        data = _compress(raw) if self._compression == 'zstd' else raw
        t0, t1 = self._t0, self._t1
        if self._chunk_indexes:
            self.t_min, self.t_max = min(self.t_min, t0), max(self.t_max, t1)
        else:
            self.t_min, self.t_max = t0, t1
        start = self._file.tell()
        builder = RecordBuilder()
        Chunk(compression=self._compression, data=data, message_start_time=t0,
              message_end_time=t1, uncompressed_crc=zlib.crc32(raw),
              uncompressed_size=len(raw)).write(builder)
        chunk_length = builder.count
        offsets = {}
        for cid, entries in self._index.items():
            offsets[cid] = start + builder.count
            MessageIndex(channel_id=cid, records=entries).write(builder)
        index_length = builder.count - chunk_length
        self._file.write(builder.end())
        self._file.flush()
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=t1, chunk_start_offset=start,
            chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=index_length, compression=self._compression,
            compressed_size=len(data), uncompressed_size=len(raw)))
        self._chunk = bytearray()
        self._index = {}

    def finish(self, rosbag2_metadata: str) -> None:
        """Write the last chunk, the rosbag2 metadata record, summary and footer."""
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
            attachment_count=0, channel_count=len(self.channels),
            channel_message_counts=dict(self.counts), chunk_count=len(self._chunk_indexes),
            message_count=sum(self.counts.values()), message_end_time=self.t_max,
            message_start_time=self.t_min, metadata_count=len(self._metadata_indexes),
            schema_count=len(self.schemas))
        groups = [(0x03, list(self.schemas.values())), (0x04, list(self.channels.values())),
                  (0x0B, [stats]), (0x08, self._chunk_indexes), (0x0D, self._metadata_indexes)]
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
        self._file.write(data + builder.end() + _MAGIC)
        self._file.flush()


# ----------------------------------------------------------------------------- metadata
@dataclass(frozen=True)
class _Topic:
    name: str
    msgtype: str
    qos: list[Qos]
    digest: str
    channel_id: int
    serialization_format: str = 'cdr'


def _metadata(file_name: str, topics: Iterable[tuple[_Topic, int]], start_ns: int,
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


def _dump(data: Any) -> str:
    return yaml.safe_dump(data, default_flow_style=False, sort_keys=False)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(text, encoding='utf-8')
    os.replace(tmp, path)


# ----------------------------------------------------------------------------- writer
class BagWriter:
    """Write a rosbag2 MCAP bag (crash-safe: see the module docstring); not thread-safe.

    Parameters
    ----------
    path
        Bag folder to create (it may exist if empty); the data file is ``<path>/<name>.mcap``.
    params_yaml
        The run's parameter file (YAML text), written to ``<path>/params.yaml``.
    chunk_bytes
        Chunk size (bytes, uncompressed) at which a chunk is written out.
    flush_interval_s
        Age (s, wall clock) at which the open chunk is written out: the most a crash loses.
    compression
        Chunk compression: ``''`` (none, rosbag2's default) or ``'zstd'``.
    """

    def __init__(self, path: str | os.PathLike[str], *, params_yaml: str | None = None,
                 chunk_bytes: int = DEFAULT_CHUNK_BYTES,
                 flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
                 compression: str = '') -> None:
        path = Path(path)
        if compression not in ('', 'zstd'):
            raise BagError(f"{path}: compression must be '' or 'zstd', got {compression!r}")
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
        self.file_name = f'{path.resolve().name}.mcap'
        try:
            path.mkdir(parents=True, exist_ok=True)
            self._file = (path / self.file_name).open('xb')
        except OSError as err:
            raise BagError(f'{path}: cannot create the bag: {err}') from err
        self._store = get_typestore(Stores.ROS2_JAZZY)
        self._stream = _McapStream(self._file, chunk_bytes, flush_interval_s, compression)
        self._topics: dict[str, _Topic] = {}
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
            metadata={'offered_qos_profiles': _qos_yaml(profiles), 'topic_type_hash': digest}))
        self._topics[topic] = _Topic(topic, msgtype, profiles, digest, cid)
        self._channel_of[topic] = cid
        self._write_metadata()

    def write(self, topic: str, t_ns: int, data: bytes | bytearray | memoryview) -> None:
        """Append one message: ``data`` is its serialized CDR (as on the wire), ``t_ns`` >= 0."""
        try:
            cid = self._channel_of[topic]
        except KeyError:
            self._check_open()
            raise BagError(f'{self.path}: unknown topic {topic!r} (add_topic it first)') from None
        try:
            self._stream.add_message(cid, t_ns, data)
        except (struct.error, TypeError) as err:
            raise BagError(f'{self.path}: bad message for {topic}: t_ns={t_ns!r} (int ns >= 0), '
                           f'data of type {type(data).__name__} (bytes): {err}') from err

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
        _write_atomic(self.path / PARAMS_FILE, yaml_text)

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
        return _metadata(self.file_name,
                         [(t, s.counts[t.channel_id]) for t in self._topics.values()],
                         s.t_min, s.t_max - s.t_min)

    def _write_metadata(self) -> None:
        _write_atomic(self.path / 'metadata.yaml',
                      _dump({'rosbag2_bagfile_information': self._metadata()}))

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
            self._stream.finish(_dump(self._metadata()))
        finally:
            self._file.close()
        self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ----------------------------------------------------------------------------- readers
@dataclass(frozen=True)
class BagInfo:
    """What a bag holds, from its metadata.yaml."""

    path: Path
    storage: str
    topics: dict[str, tuple[str, int]]   # topic -> (message type, message count)
    message_count: int
    start_ns: int
    duration_ns: int

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message (s)."""
        return self.duration_ns * 1e-9


def _mcap_is_complete(file: Path) -> bool:
    size = file.stat().st_size
    if size < 8 + 9 + 37:
        return False
    with file.open('rb') as f:
        head = f.read(8)
        f.seek(-37, os.SEEK_END)
        tail = f.read(37)
    return head == _MAGIC and tail[-8:] == _MAGIC and tail[:9] == b'\x02\x14' + b'\x00' * 7


def _load_metadata(path: Path) -> dict[str, Any]:
    meta_path = path / 'metadata.yaml'
    if not meta_path.is_file():
        hint = (' (it has .mcap data: run `bag_reindex` on it)'
                if any(path.glob('*.mcap')) else '')
        raise BagError(f'{path}: not a rosbag2 bag, no metadata.yaml{hint}')
    try:
        info = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
        version = int(info['version'])
        storage = info['storage_identifier']
        files = [str(f) for f in info['relative_file_paths']]
        if not isinstance(info['topics_with_message_count'], list):
            raise TypeError('topics_with_message_count is not a list')
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise BagError(f'{meta_path}: corrupt rosbag2 metadata ({type(err).__name__}: {err}); '
                       'run `bag_reindex` to rebuild it') from err
    if version > BAG_VERSION or storage not in ('mcap', 'sqlite3') or not files:
        raise BagError(f'{meta_path}: unsupported metadata (version {version}, storage '
                       f'{storage!r}, files {files})')
    for name in files:
        file = path / Path(name).name
        if not file.is_file():
            raise BagError(f'{path}: storage file {file.name} listed in metadata.yaml is missing')
        if storage == 'mcap' and not _mcap_is_complete(file):
            raise BagError(f'{file}: truncated MCAP (no summary/footer: the writer did not close '
                           'it, e.g. it was killed); repair it with `bag_reindex '
                           f'{path}`')
    return info


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Topics (type, count), message count, start and duration of a rosbag2 bag."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: no such bag folder')
    info = _load_metadata(path)
    try:
        reader = Reader(path)
    except (ReaderError, OSError) as err:
        raise BagError(f'{path}: {err}') from err
    topics = {name: (t.msgtype or '', t.msgcount) for name, t in reader.topics.items()}
    return BagInfo(path, info['storage_identifier'], topics, int(info['message_count']),
                   int(info['starting_time']['nanoseconds_since_epoch']),
                   int(info['duration']['nanoseconds']))


def _deserialize(store: Any, raw: bytes, msgtype: str) -> object:
    """Decode CDR ``raw`` as ``msgtype``, accepting trailing padding bytes.

    rosbags' ``deserialize_cdr`` asserts on them, but rclpy's ``serialize_message`` (Fast DDS)
    can return a few more bytes than the message uses.
    """
    msgdef = store.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    message, pos = func(memoryview(raw)[4:], 0, msgdef.cls, store)
    if pos + 4 > len(raw):
        raise ValueError(f'message needs {pos + 4} bytes, has {len(raw)}')
    return message


def read_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None
                  ) -> Iterator[tuple[str, int, object]]:
    """Iterate ``(topic, log_time_ns, message)`` of a rosbag2 bag (MCAP or sqlite3) in time order.

    Messages are rosbags message objects built from the definitions stored in the bag.  The bag
    is checked at once (bad path, metadata, truncation, unknown topics raise :class:`BagError`);
    the file stays open until the iterator is exhausted or closed.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: no such bag folder')
    _load_metadata(path)
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except (AnyReaderError, ReaderError, OSError, TypesysError) as err:
        raise BagError(f'{path}: cannot open the bag: {err}') from err
    wanted = None if topics is None else list(topics)
    have = sorted(reader.topics)
    if wanted is not None and (unknown := sorted(set(wanted) - set(have))):
        reader.close()
        raise BagError(f'{path}: unknown topic(s) {unknown}; the bag has {have}')
    conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
    return _iterate(path, reader, conns)


def _iterate(path: Path, reader: AnyReader, conns: list) -> Iterator[tuple[str, int, object]]:
    try:
        if not conns:
            return
        for conn, t_ns, raw in reader.messages(connections=conns):
            try:
                msg = _deserialize(reader.typestore, raw, conn.msgtype)
            except (ValueError, IndexError, struct.error, TypesysError) as err:
                raise BagError(f'{path}: message on {conn.topic} at {t_ns} ns does not decode '
                               f'as {conn.msgtype}: {err}') from err
            yield conn.topic, t_ns, msg
    finally:
        reader.close()


def read_params(path: str | os.PathLike[str]) -> str | None:
    """The run's parameter file stored with the bag (YAML text), or None if it has none."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: no such bag folder')
    params = path / PARAMS_FILE
    return params.read_text(encoding='utf-8') if params.is_file() else None


# ----------------------------------------------------------------------------- repair
@dataclass(frozen=True)
class ReindexResult:
    """Outcome of :func:`reindex`."""

    info: BagInfo
    repaired: bool        # the .mcap was truncated and has been rewritten
    dropped_bytes: int    # bytes after the last complete record that were discarded


def _scan(file: BinaryIO, on_schema: Any, on_channel: Any, on_message: Any) -> int:
    """Feed the readable records of an MCAP stream to the callbacks.

    Returns the offset after the last complete record; a chunk counts only if it is complete
    and its CRC matches.
    """
    good = file.tell()
    reader = StreamReader(file, emit_chunks=True, record_size_limit=_RECORD_LIMIT)
    def dispatch(rec) -> None:
        if isinstance(rec, Message):
            on_message(rec)
        elif isinstance(rec, Schema):
            on_schema(rec)
        elif isinstance(rec, Channel):
            on_channel(rec)

    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                inner = breakup_chunk(record, validate_crc=True)
                if record.compression == '' and record.uncompressed_size != len(record.data):
                    break
                for rec in inner:
                    dispatch(rec)
            else:
                dispatch(record)
            good = file.tell()
    except (McapError, ValueError, struct.error, UnicodeDecodeError, zstandard.ZstdError,
            EOFError):
        pass
    return good


def _find_mcap(path: Path) -> Path:
    try:
        info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        files = [path / Path(str(f)).name for f in info['relative_file_paths']]
        if info.get('storage_identifier') == 'sqlite3':
            raise BagError(f'{path}: reindex repairs MCAP bags only (this one is sqlite3)')
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
        files = sorted(path.glob('*.mcap'))
    files = [f for f in files if f.is_file()]
    if len(files) != 1:
        raise BagError(f'{path}: expected one .mcap file to reindex, found '
                       f'{[f.name for f in files]}')
    return files[0]


def reindex(path: str | os.PathLike[str]) -> ReindexResult:
    """Repair a bag whose writer was killed, analogous to ``ros2 bag reindex``.

    The .mcap is scanned up to the last complete, CRC-valid chunk; if it lacks its summary and
    footer it is rewritten (atomically) with everything recovered plus a summary, footer and
    rosbag2 metadata record.  metadata.yaml is always rebuilt from the data.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: no such bag folder')
    file = _find_mcap(path)
    size = file.stat().st_size
    complete = _mcap_is_complete(file)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    times = [2**64, 0]

    def count(msg: Message) -> None:
        if msg.channel_id in channels:
            counts[msg.channel_id] += 1
            times[0], times[1] = min(times[0], msg.log_time), max(times[1], msg.log_time)

    tmp = file.with_name(file.name + '.reindex')
    out_file = None if complete else tmp.open('wb')
    out = None if out_file is None else _McapStream(out_file, DEFAULT_CHUNK_BYTES, float('inf'),
                                                    '')

    def on_schema(rec: Schema) -> None:
        if rec.id not in schemas:
            schemas[rec.id] = rec
            if out is not None:
                out.add_schema(rec)

    def on_channel(rec: Channel) -> None:
        if rec.id not in channels and rec.schema_id in schemas:
            channels[rec.id] = rec
            counts[rec.id] = 0
            if out is not None:
                out.add_channel(rec)

    def on_message(msg: Message) -> None:
        count(msg)
        if out is not None and msg.channel_id in channels:
            out.add_message(msg.channel_id, msg.log_time, msg.data)

    try:
        with file.open('rb') as src:
            good = _scan(src, on_schema, on_channel, on_message)
        if good <= len(_MAGIC):
            raise BagError(f'{file}: not an MCAP file (no valid header)')
        topics = []
        for cid, ch in channels.items():
            topics.append((_Topic(ch.topic, schemas[ch.schema_id].name,
                                  qos_profiles(ch.metadata.get('offered_qos_profiles', '')),
                                  ch.metadata.get('topic_type_hash', ''), cid,
                                  ch.message_encoding), counts[cid]))
        start = times[0] if any(counts.values()) else 0
        meta = _metadata(file.name, topics, start, times[1] - start)
        if out is not None:
            out.flush()
            out.finish(_dump(meta))
            out_file.close()
            os.replace(tmp, file)
    finally:
        if out_file is not None and not out_file.closed:
            out_file.close()
            tmp.unlink(missing_ok=True)
    _write_atomic(path / 'metadata.yaml', _dump({'rosbag2_bagfile_information': meta}))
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


reindex_main = main
