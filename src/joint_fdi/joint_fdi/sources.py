"""Recordings of any kind as FDI input: graph bags, foreign bags through a mapping, CSV logs.

Three kinds of source become one :class:`joint_fdi.recording.Recording`, always through the same
path as the live FDI node: messages in bag order -> ``(group, stamp_ns, values)`` ->
:class:`joint_fdi.comm.Aligner` -> aligned samples.

- **Graph bags** (a rosbag2 folder, ``.mcap`` or ``.db3``, with the joint graph's topics):
  :func:`joint_fdi.topics.decode` on the messages as rosbags decodes them (same field values as
  the rclpy messages the node receives; with the drive's per-PWM duty trace, ``Recording.trace``,
  when the drive-state messages carry it); the groups are the union of
  :data:`joint_fdi.topics.TOPIC_GROUPS` over the input topics the bag has.
- **Foreign bags** (a prototype's ``/joint_states`` etc.) through a topic-mapping YAML (see
  ``config/mapping_prototype_joint_states.yaml``): per FDI input a topic, a field path
  (``position[1]``, ``vector.x``, ``data``, ``position[name=motor]``), ``scale``/``offset`` to
  SI and the stamp source (``header`` or ``log_time``).  **All inputs of one signal group must
  come from one topic** (and one stamp source): a group is one message stream, as in the graph,
  so a group is valid exactly when its message is (checked when the mapping is loaded).
- **CSV logs** (``.csv``) through a column mapping (``config/mapping_csv_example.yaml``): a
  ``time_column`` (times ``time_scale`` gives s) or a ``sample_rate_hz``, per input a
  ``column`` with ``scale``/``offset``.  Each row is one message per group stamped with the row
  time; a NaN or empty cell makes that group's sample invalid.

Foreign bags and CSV logs carry the period-mean duties only (no per-PWM trace): the line-current
observer then uses the mean duties, as the core does for any sample without a trace.

A graph bag that is a complete, indexed MCAP file is read by the vectorized path of
:mod:`joint_fdi.fastread` (the same recording, bit for bit, ~15x faster); any other bag, and any
bag that path has a doubt about, goes message by message as described above.

Bad input raises :class:`SourceError` naming the file and the problem.  A bag that breaks off
(truncated or corrupt MCAP) still yields every message before the break, then raises
:class:`SourceError` with ``partial`` set: :func:`load_recording` attaches the recording of what
was read so far (``err.recording``).
"""
from __future__ import annotations

import csv
import math
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from joint_fdi.comm import Aligner, AlignError
from joint_fdi.params import FdiParams, load_fdi_params
from joint_fdi.recording import COMM_OK, Recording
from joint_fdi.signals import GROUP_INPUTS, GROUP_NAMES, INPUT_GROUP, INPUT_NAMES, N_GROUPS, N_IN
from joint_fdi import topics as fdi_topics
from joint_msgs_py import interface as itf

#: rate mismatch (relative) between a CSV log and the FDI sample period that is refused
RATE_TOLERANCE = 0.01
_MAGIC = b'\x89MCAP0\r\n'
_FIELD_STEP = re.compile(r'([A-Za-z_]\w*)(?:\[(?:(\d+)|name=([^\]]+))\])?$')
_MAPPING_KEYS = {'description', 'stamp', 'inputs', 'time_column', 'time_scale',
                 'sample_rate_hz', 'delimiter'}
_ENTRY_KEYS = {'topic', 'field', 'scale', 'offset', 'stamp', 'column'}
STAMP_SOURCES = ('header', 'log_time')


class SourceError(ValueError):
    """A recording or mapping cannot be read; the message names the file and the problem.

    ``partial`` is True when the source broke off after some messages (truncated or corrupt
    bag): ``messages_read`` of them were delivered, and :func:`load_recording` sets
    ``recording`` to the recording of those.
    """

    def __init__(self, message: str, partial: bool = False, messages_read: int = 0) -> None:
        super().__init__(message)
        self.partial = partial
        self.messages_read = messages_read
        self.recording: Recording | None = None


# ============================================================================== bag reading
@dataclass(frozen=True)
class BagMessage:
    """One message of a bag: topic, type, log time (ns), serialized CDR and decoded message."""

    topic: str
    msgtype: str
    log_time_ns: int
    raw: bytes
    msg: Any


class _Decoder:
    """CDR -> message: rosbags' typestore (the bag's own definitions), else rclpy's classes.

    Both give the same field values (CDR float64 either way); rosbags is about twice as fast.
    """

    def __init__(self, typestore: Any = None) -> None:
        from rosbags.typesys import Stores, get_typestore
        self.store = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self._cls: dict[str, Any] = {}

    def register(self, msgtype: str, msgdef: str) -> None:
        """Make ``msgtype`` known to the typestore from its ros2msg definition text."""
        from rosbags.typesys import get_types_from_msg
        if msgtype in self.store.fielddefs:
            return
        try:
            self.store.register(get_types_from_msg(msgdef, msgtype))
        except Exception:       # noqa: BLE001 -- then rclpy's class, or the decode error
            pass

    def __call__(self, raw: bytes, msgtype: str) -> Any:
        if msgtype in self.store.fielddefs:
            msgdef = self.store.get_msgdef(msgtype)
            func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
            msg, pos = func(memoryview(raw)[4:], 0, msgdef.cls, self.store)
            if pos + 4 > len(raw):
                raise ValueError(f'message needs {pos + 4} bytes, has {len(raw)}')
            return msg
        if msgtype not in self._cls:
            self._cls[msgtype] = itf.msg_class(msgtype)
        from rclpy.serialization import deserialize_message
        return deserialize_message(bytes(raw), self._cls[msgtype])


def _locate_bag(path: Path) -> tuple[Path | None, Path | None]:
    """``(rosbag2 folder, None)`` or ``(None, bare .mcap file)`` for a bag path."""
    if not path.exists():
        raise SourceError(f'{path}: no such recording')
    if path.is_dir():
        if (path / 'metadata.yaml').is_file():
            return path, None
        mcaps = sorted(path.glob('*.mcap'))
        if len(mcaps) == 1:
            return None, mcaps[0]
        raise SourceError(f'{path}: not a rosbag2 bag (no metadata.yaml and '
                          f'{len(mcaps)} .mcap files)')
    if path.suffix == '.mcap':
        if (path.parent / 'metadata.yaml').is_file():
            return path.parent, None
        return None, path
    if path.suffix == '.db3':
        if (path.parent / 'metadata.yaml').is_file():
            return path.parent, None
        raise SourceError(f'{path}: a sqlite3 bag needs its folder with metadata.yaml')
    raise SourceError(f'{path}: unknown recording kind (want a bag folder, .mcap, .db3 or .csv)')


def _mcap_complete(file: Path) -> bool:
    with file.open('rb') as f:
        head = f.read(8)
        f.seek(0, 2)
        if f.tell() < 16:
            return False
        f.seek(-8, 2)
        return head == _MAGIC and f.read(8) == _MAGIC


class BagReader:
    """A rosbag2 bag (MCAP or sqlite3) or a bare MCAP file, read in bag order.

    ``topics`` (topic -> message type) is known after construction; :meth:`messages` yields
    :class:`BagMessage`.  A complete single-file MCAP is read with mcap's indexed reader in
    log-time order *with chunk CRCs checked* (rosbags' MCAP reader does not check them, so a
    corrupt chunk would silently become garbage samples); sqlite3 and split bags with rosbags'
    AnyReader (log-time order); a truncated MCAP, or one without summary, record by record
    (file order) up to its last complete, CRC-valid chunk.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.folder, self.file = _locate_bag(self.path)
        self.topics: dict[str, str] = {}
        self.truncated = False
        self.mode = 'stream'
        if self.folder is not None:
            files = self._storage_files()
            mcaps = [f for f in files if f.suffix == '.mcap']
            if len(files) == 1 and mcaps:
                self.file = mcaps[0]
            else:
                self.mode = 'any'
        if self.file is not None and _mcap_complete(self.file):
            self.mode = 'mcap'
            self._summary = self._read_summary()
            if self._summary is None or not self._summary.chunk_indexes:
                self.mode = 'stream'
        elif self.file is not None:
            self.truncated = True
        if self.mode == 'mcap':
            self._schemas, self._channels = self._summary.schemas, self._summary.channels
        elif self.mode == 'stream':
            self._schemas, self._channels = self._scan_channels()
        if self.mode in ('mcap', 'stream'):
            self.topics = {ch.topic: self._schemas[ch.schema_id].name
                           for ch in self._channels.values() if ch.schema_id in self._schemas}
        else:
            from rosbags.highlevel import AnyReader
            from rosbags.typesys import Stores, get_typestore
            try:
                self._reader = AnyReader([self.folder],
                                         default_typestore=get_typestore(Stores.ROS2_JAZZY))
                self._reader.open()
            except Exception as err:   # noqa: BLE001 -- rosbags raises many kinds on bad bags
                raise SourceError(f'{self.folder}: cannot open the bag: '
                                  f'{type(err).__name__}: {err}') from err
            self.topics = {c.topic: c.msgtype for c in self._reader.connections}

    def _read_summary(self):
        from mcap.reader import SeekingReader
        try:
            with self.file.open('rb') as f:
                return SeekingReader(f, validate_crcs=True).get_summary()
        except Exception as err:       # noqa: BLE001 -- mcap raises many kinds on bad files
            raise SourceError(f'{self.file}: corrupt MCAP summary: {type(err).__name__}: '
                              f'{err}') from err

    def _storage_files(self) -> list[Path]:
        meta = self.folder / 'metadata.yaml'
        try:
            info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
            files = [self.folder / Path(str(f)).name for f in info['relative_file_paths']]
        except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
            raise SourceError(f'{meta}: corrupt rosbag2 metadata: {err}') from err
        for f in files:
            if not f.is_file():
                raise SourceError(f'{self.folder}: storage file {f.name} listed in '
                                  'metadata.yaml is missing')
        return files

    def _records(self, file_obj) -> Iterator[Any]:
        """Records of an MCAP stream, chunks opened (CRC-checked); stops at the break."""
        from mcap.records import Chunk
        from mcap.stream_reader import StreamReader, breakup_chunk
        reader = StreamReader(file_obj, emit_chunks=True, record_size_limit=1 << 31)
        for record in reader.records:
            if isinstance(record, Chunk):
                if record.compression == '' and record.uncompressed_size != len(record.data):
                    raise ValueError('chunk shorter than its declared size')
                yield from breakup_chunk(record, validate_crc=True)
            else:
                yield record

    def _scan_channels(self) -> tuple[dict, dict]:
        from mcap.records import Channel, Schema
        schemas, channels = {}, {}
        with self.file.open('rb') as f:
            try:
                for rec in self._records(f):
                    if isinstance(rec, Schema):
                        schemas.setdefault(rec.id, rec)
                    elif isinstance(rec, Channel):
                        channels.setdefault(rec.id, rec)
            except Exception as err:   # noqa: BLE001 -- a later break is reported by messages()
                if not channels:
                    raise SourceError(f'{self.file}: truncated or corrupt MCAP: no readable '
                                      f'channel before the data broke off '
                                      f'({type(err).__name__}: {err})') from err
        return schemas, channels

    def check_topics(self, wanted: Iterable[str]) -> None:
        """Raise :class:`SourceError` listing the bag's topics if one of ``wanted`` is absent."""
        missing = sorted(set(wanted) - set(self.topics))
        if missing:
            raise SourceError(f'{self.path}: the bag has no topic {", ".join(missing)}; '
                              f'it has {sorted(self.topics)}')

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages on ``topics`` (default: all) in bag order; see the class docstring."""
        wanted = None if topics is None else set(topics)
        if wanted is not None:
            self.check_topics(wanted)
        if self.mode == 'mcap':
            yield from self._mcap_messages(wanted)
        elif self.mode == 'stream':
            yield from self._stream_messages(wanted)
        else:
            yield from self._any_messages(wanted)

    def _registered_decoder(self) -> _Decoder:
        decode = _Decoder()
        for ch in self._channels.values():
            sch = self._schemas.get(ch.schema_id)
            if sch is not None and sch.encoding == 'ros2msg':
                decode.register(sch.name, sch.data.decode(errors='replace'))
        return decode

    def _mcap_messages(self, wanted: set | None) -> Iterator[BagMessage]:
        """Indexed read in log-time order (ties: chunk offset, then position in the chunk).

        The order of mcap's ``iter_messages(log_time_order=True)``, with a heap of plain tuples
        instead of its Python-level comparisons (4x faster on graph bags).
        """
        import heapq
        from mcap.data_stream import ReadDataStream
        from mcap.records import Chunk, Message
        from mcap.stream_reader import breakup_chunk
        decode = self._registered_decoder()
        ids = {cid for cid, ch in self._channels.items() if wanted is None or ch.topic in wanted}
        chunks = sorted((c for c in self._summary.chunk_indexes
                         if ids & set(c.message_index_offsets)),
                        key=lambda c: (c.message_start_time, c.chunk_start_offset))
        heap: list = []
        n, last = 0, None

        def emit(item) -> BagMessage:
            t_ns, _off, _i, cid, data = item
            ch = self._channels[cid]
            msgtype = self.topics[ch.topic]
            return BagMessage(ch.topic, msgtype, t_ns, data,
                              self._decode(decode, data, msgtype, ch.topic, t_ns, n))

        with self.file.open('rb') as f:
            for j, ci in enumerate(chunks):
                try:
                    f.seek(ci.chunk_start_offset + 1 + 8)
                    chunk = Chunk.read(ReadDataStream(f))
                    records = breakup_chunk(chunk, validate_crc=True)
                except Exception as err:   # noqa: BLE001 -- mcap raises many kinds
                    while heap:                       # what was read before the break
                        m = emit(heapq.heappop(heap))
                        yield m
                        n, last = n + 1, m.log_time_ns
                    where = (f', the last at log time {last * 1e-9:.6f} s'
                             if last is not None else '')
                    raise SourceError(f'{self.file}: corrupt MCAP: reading failed after {n} '
                                      f'messages{where}: chunk at byte {ci.chunk_start_offset}: '
                                      f'{type(err).__name__}: {err}',
                                      partial=True, messages_read=n) from err
                off = ci.chunk_start_offset
                for i, rec in enumerate(records):
                    if isinstance(rec, Message) and rec.channel_id in ids:
                        heapq.heappush(heap, (rec.log_time, off, i, rec.channel_id,
                                              bytes(rec.data)))
                bound = chunks[j + 1].message_start_time if j + 1 < len(chunks) else None
                while heap and (bound is None or heap[0][0] < bound):
                    m = emit(heapq.heappop(heap))
                    yield m
                    n, last = n + 1, m.log_time_ns

    def _any_messages(self, wanted: set | None) -> Iterator[BagMessage]:
        reader = self._reader
        decode = _Decoder(reader.typestore)
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        n, last = 0, None
        try:
            if not conns:
                return
            it = reader.messages(connections=conns)
            while True:
                try:
                    conn, t_ns, raw = next(it)
                except StopIteration:
                    break
                except Exception as err:   # noqa: BLE001 -- rosbags raises many kinds
                    where = f' after {last * 1e-9:.6f} s' if last is not None else ''
                    raise SourceError(f'{self.folder}: corrupt bag: reading failed after {n} '
                                      f'messages{where}: {type(err).__name__}: {err}',
                                      partial=True, messages_read=n) from err
                yield BagMessage(conn.topic, conn.msgtype, t_ns, bytes(raw),
                                 self._decode(decode, raw, conn.msgtype, conn.topic, t_ns, n))
                n, last = n + 1, t_ns
        finally:
            reader.close()

    def _decode(self, decode: _Decoder, raw, msgtype: str, topic: str, t_ns: int, n: int):
        try:
            return decode(bytes(raw), msgtype)
        except Exception as err:       # noqa: BLE001 -- deserializers raise many kinds
            raise SourceError(f'{self.path}: message on {topic} at log time {t_ns} ns does not '
                              f'decode as {msgtype}: {type(err).__name__}: {err}',
                              partial=True, messages_read=n) from err

    def _stream_messages(self, wanted: set | None) -> Iterator[BagMessage]:
        from mcap.records import Footer, Message
        decode = self._registered_decoder()
        n, last, failure, footer = 0, None, None, False
        with self.file.open('rb') as f:
            records = self._records(f)
            while True:
                try:
                    rec = next(records)
                except StopIteration:
                    break
                except Exception as err:   # noqa: BLE001 -- mcap raises many kinds
                    failure = f'{type(err).__name__}: {err}' if str(err) else type(err).__name__
                    break
                if isinstance(rec, Footer):
                    footer = True
                if not isinstance(rec, Message):
                    continue
                ch = self._channels.get(rec.channel_id)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                msgtype = self.topics[ch.topic]
                yield BagMessage(ch.topic, msgtype, rec.log_time, bytes(rec.data),
                                 self._decode(decode, rec.data, msgtype, ch.topic,
                                              rec.log_time, n))
                n, last = n + 1, rec.log_time
        if failure is not None or not footer:
            where = f', the last at log time {last * 1e-9:.6f} s' if last is not None else ''
            what = failure or 'no footer'
            raise SourceError(f'{self.file}: truncated or corrupt MCAP: read {n} messages{where} '
                              f'before the data broke off ({what}); the rest is lost '
                              '(`bag_reindex` repairs the file)', partial=True, messages_read=n)


def load_messages(path: str | Path, mapping: 'SourceMapping | str | Path | None' = None
                  ) -> Iterator[tuple[str, int, Any]]:
    """Yield ``(topic, log_time_ns, msg)`` of a rosbag2 bag (MCAP or sqlite3) in bag order.

    Parameters
    ----------
    path
        Bag folder, its ``.mcap``/``.db3`` file, or a bare ``.mcap`` file.
    mapping
        Optional topic mapping (:class:`SourceMapping` or its YAML file): only its topics are
        read, and a topic the bag lacks raises :class:`SourceError` listing the bag's topics.

    Raises
    ------
    SourceError
        Missing path, unreadable bag; a bag that breaks off raises after yielding every message
        before the break, with ``partial=True``.
    """
    reader = BagReader(path)
    topics = None
    if mapping is not None:
        topics = sorted(load_mapping(mapping).topics)
    for m in reader.messages(topics):
        yield m.topic, m.log_time_ns, m.msg


# ============================================================================== mappings
@dataclass(frozen=True)
class InputMap:
    """One FDI input: topic + field path or a CSV column; SI = scale x + offset."""

    name: str
    topic: str = ''
    field: str = ''
    column: str = ''
    scale: float = 1.0
    offset: float = 0.0
    stamp: str = 'header'
    steps: tuple = ()


@dataclass(frozen=True)
class SourceMapping:
    """A validated mapping file: ``kind`` 'bag' (topics) or 'csv' (columns)."""

    kind: str
    inputs: dict
    source: str = '<mapping>'
    time_column: str = ''
    time_scale: float = 1.0
    sample_rate_hz: float = 0.0
    delimiter: str = ','
    description: str = ''

    @property
    def topics(self) -> set:
        """Topics the mapping reads."""
        return {e.topic for e in self.inputs.values() if e.topic}

    @property
    def groups(self) -> tuple:
        """Group names the mapping provides (complete groups only; checked at load)."""
        have = {INPUT_GROUP[INPUT_NAMES.index(n)] for n in self.inputs}
        return tuple(GROUP_NAMES[g] for g in sorted(have))


def _parse_field(path: str, where: str) -> tuple:
    steps = []
    for part in path.split('.'):
        m = _FIELD_STEP.match(part.strip())
        if not m:
            raise SourceError(f'{where}: bad field path {path!r} (want e.g. position[1], '
                              'vector.x, data or position[name=motor])')
        steps.append((m.group(1), None if m.group(2) is None else int(m.group(2)), m.group(3)))
    return tuple(steps)


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SourceError(f'{where} must be a finite number, got {v!r}')
    return float(v)


def load_mapping(spec: 'SourceMapping | str | Path | Mapping') -> SourceMapping:
    """Read and validate a mapping (YAML file path, parsed mapping, or a SourceMapping).

    Every problem raises :class:`SourceError` naming the file and the entry: unknown keys or
    input names, entries without topic/field or column, bad field paths, non-numeric scales,
    groups given only in part or spread over several topics.
    """
    if isinstance(spec, SourceMapping):
        return spec
    src = '<mapping>'
    if isinstance(spec, (str, Path)):
        src = str(spec)
        try:
            doc = yaml.safe_load(Path(spec).read_text())
        except OSError as err:
            raise SourceError(f'{src}: cannot read the mapping file: {err}') from err
        except yaml.YAMLError as err:
            raise SourceError(f'{src}: not YAML: {err}') from err
    else:
        doc = spec
    body = doc.get('fdi_mapping') if isinstance(doc, Mapping) else None
    if not isinstance(body, Mapping):
        raise SourceError(f'{src}: expected a top-level mapping "fdi_mapping"')
    unknown = sorted(set(body) - _MAPPING_KEYS)
    if unknown:
        raise SourceError(f'{src}: unknown key fdi_mapping.{unknown[0]} '
                          f'(known: {sorted(_MAPPING_KEYS)})')
    inputs = body.get('inputs')
    if not isinstance(inputs, Mapping) or not inputs:
        raise SourceError(f'{src}: fdi_mapping.inputs must be a non-empty mapping of FDI inputs '
                          f'({", ".join(INPUT_NAMES)})')
    is_csv = 'time_column' in body or 'sample_rate_hz' in body
    default_stamp = body.get('stamp', 'header')
    if default_stamp not in STAMP_SOURCES:
        raise SourceError(f'{src}: fdi_mapping.stamp must be one of {STAMP_SOURCES}, '
                          f'got {default_stamp!r}')
    entries = {}
    for name, ent in inputs.items():
        where = f'{src}: input {name!r}'
        if name not in INPUT_NAMES:
            raise SourceError(f'{where}: unknown FDI input (known: {", ".join(INPUT_NAMES)})')
        if not isinstance(ent, Mapping):
            raise SourceError(f'{where}: must be a mapping with '
                              f'{"column" if is_csv else "topic and field"}')
        bad = sorted(set(ent) - _ENTRY_KEYS)
        if bad:
            raise SourceError(f'{where}: unknown key {bad[0]!r} (known: {sorted(_ENTRY_KEYS)})')
        scale = _number(ent.get('scale', 1.0), f'{where}: scale')
        if scale == 0.0:
            raise SourceError(f'{where}: scale must not be 0')
        offset = _number(ent.get('offset', 0.0), f'{where}: offset')
        if is_csv:
            if 'topic' in ent or 'field' in ent:
                raise SourceError(f'{where}: a CSV mapping (time_column / sample_rate_hz) takes '
                                  '"column", not topic/field')
            col = ent.get('column')
            if not isinstance(col, str) or not col:
                raise SourceError(f'{where}: missing "column" (the CSV column name)')
            entries[name] = InputMap(name, column=col, scale=scale, offset=offset)
            continue
        if 'column' in ent:
            raise SourceError(f'{where}: "column" needs fdi_mapping.time_column or '
                              'sample_rate_hz (a CSV mapping)')
        topic, fpath = ent.get('topic'), ent.get('field')
        if not isinstance(topic, str) or not topic.startswith('/'):
            raise SourceError(f'{where}: missing "topic" (an absolute topic name), got {topic!r}')
        if not isinstance(fpath, str) or not fpath:
            raise SourceError(f'{where}: missing "field" (e.g. position[name=motor])')
        stamp = ent.get('stamp', default_stamp)
        if stamp not in STAMP_SOURCES:
            raise SourceError(f'{where}: stamp must be one of {STAMP_SOURCES}, got {stamp!r}')
        entries[name] = InputMap(name, topic=topic, field=fpath, scale=scale, offset=offset,
                                 stamp=stamp, steps=_parse_field(fpath, where))
    for g, ins in GROUP_INPUTS.items():
        names = [INPUT_NAMES[i] for i in ins]
        given = [n for n in names if n in entries]
        if given and len(given) != len(names):
            raise SourceError(f'{src}: group {GROUP_NAMES[g]} needs all of {names}; the mapping '
                              f'gives only {given}')
        if given and not is_csv:
            origins = {(entries[n].topic, entries[n].stamp) for n in names}
            if len(origins) > 1:
                raise SourceError(f'{src}: the inputs {names} of group {GROUP_NAMES[g]} must come '
                                  f'from one topic with one stamp source, got {sorted(origins)}')
    if is_csv:
        has_t, has_rate = 'time_column' in body, 'sample_rate_hz' in body
        if has_t == has_rate:
            raise SourceError(f'{src}: give exactly one of time_column and sample_rate_hz')
        tcol = body.get('time_column', '')
        if has_t and (not isinstance(tcol, str) or not tcol):
            raise SourceError(f'{src}: time_column must be a column name, got {tcol!r}')
        rate = _number(body['sample_rate_hz'], f'{src}: sample_rate_hz') if has_rate else 0.0
        if has_rate and rate <= 0.0:
            raise SourceError(f'{src}: sample_rate_hz must be > 0 Hz, got {rate!r}')
        tscale = _number(body.get('time_scale', 1.0), f'{src}: time_scale')
        if tscale <= 0.0:
            raise SourceError(f'{src}: time_scale must be > 0, got {tscale!r}')
        delim = body.get('delimiter', ',')
        if not isinstance(delim, str) or len(delim) != 1:
            raise SourceError(f'{src}: delimiter must be one character, got {delim!r}')
        return SourceMapping('csv', entries, src, time_column=tcol, time_scale=tscale,
                             sample_rate_hz=rate, delimiter=delim,
                             description=str(body.get('description', '')))
    if 'time_scale' in body or 'delimiter' in body:
        raise SourceError(f'{src}: time_scale/delimiter belong to CSV mappings (time_column or '
                          'sample_rate_hz)')
    return SourceMapping('bag', entries, src, description=str(body.get('description', '')))


def _extract(msg: Any, steps: tuple, ent: InputMap, topic_type: str) -> float:
    """The value at ``ent``'s field path in ``msg`` (NaN for an empty array)."""
    obj = msg
    for attr, index, lookup in steps:
        parent = obj
        try:
            obj = getattr(obj, attr)
        except AttributeError:
            fields = [f for f in dir(parent) if not f.startswith('_') and not callable(
                getattr(parent, f, None))]
            raise SourceError(f'mapping input {ent.name!r}: {ent.topic} ({topic_type}) has no '
                              f'field {attr!r} in {ent.field!r} (fields: {fields})') from None
        if lookup is not None:
            names = list(getattr(parent, 'name', None) or [])
            if lookup not in names:
                raise SourceError(f'mapping input {ent.name!r}: {ent.topic} names {names} lack '
                                  f'{lookup!r} (field {ent.field!r})')
            index = names.index(lookup)
        if index is not None:
            if len(obj) == 0:
                return math.nan
            if index >= len(obj):
                raise SourceError(f'mapping input {ent.name!r}: {ent.topic} field {attr} has '
                                  f'{len(obj)} values, no [{index}] (field {ent.field!r})')
            obj = obj[index]
    try:
        return float(obj)
    except (TypeError, ValueError):
        raise SourceError(f'mapping input {ent.name!r}: {ent.topic} field {ent.field!r} is not '
                          f'a number ({type(obj).__name__})') from None


class ForeignDecoder:
    """Foreign messages -> ``(group, stamp_ns, values)`` through a bag mapping."""

    def __init__(self, mapping: SourceMapping, topic_types: Mapping[str, str],
                 groups: Iterable[str] | None = None) -> None:
        self.topic_types = dict(topic_types)
        keep = set(mapping.groups if groups is None else groups)
        self.plan: dict[str, list] = {}
        for g, ins in GROUP_INPUTS.items():
            if GROUP_NAMES[g] not in keep:
                continue
            ents = [mapping.inputs[INPUT_NAMES[i]] for i in ins]
            self.plan.setdefault(ents[0].topic, []).append((g, ents))

    def __call__(self, topic: str, log_time_ns: int, msg: Any) -> list[tuple[int, int, tuple]]:
        out = []
        for g, ents in self.plan.get(topic, ()):
            if ents[0].stamp == 'header':
                try:
                    stamp = itf.stamp_ns(msg.header.stamp)
                except AttributeError:
                    raise SourceError(f'mapping input {ents[0].name!r}: {topic} '
                                      f'({self.topic_types.get(topic)}) has no header; use '
                                      'stamp: log_time') from None
            else:
                stamp = int(log_time_ns)
            vals = tuple(e.scale * _extract(msg, e.steps, e, self.topic_types.get(topic, '?'))
                         + e.offset for e in ents)
            out.append((g, stamp, vals))
        return out


# ============================================================================== recordings
@dataclass
class SourceData:
    """What a source gave: the recording, its kind, the raw bag messages kept, the break."""

    recording: Recording
    kind: str                      # 'graph', 'foreign' or 'csv'
    #: the FDI input messages of a graph bag in bag order (BagMessage, or fastread.RawMessage
    #: with the same fields; ``msg`` decoded on access), when asked for with ``keep_raw``
    raw: list = field(default_factory=list)
    error: SourceError | None = None


class _Collector:
    """Aligner + the released samples stacked into arrays."""

    def __init__(self, params: FdiParams, groups: Iterable[str]) -> None:
        self.groups = tuple(g for g in GROUP_NAMES if g in set(groups))
        self.aligner = Aligner(period_s=params.processing.sample_period_s,
                               window_s=params.processing.align_window_s, expected=self.groups)
        self.samples: list = []

    def push(self, group: int, stamp_ns: int, values) -> None:
        if GROUP_NAMES[group] in self.groups:
            self.samples.extend(self.aligner.push(group, stamp_ns, values))

    def recording(self, source: str) -> Recording:
        self.samples.extend(self.aligner.flush())
        s = self.samples
        n = len(s)
        t = np.fromiter((x.t for x in s), np.float64, n)
        u = np.stack([x.u for x in s]) if n else np.zeros((0, N_IN))
        valid = np.stack([x.valid for x in s]) if n else np.zeros((0, N_GROUPS), np.uint8)
        code = np.stack([x.code for x in s]) if n else np.zeros((0, N_GROUPS), np.int8)
        period_ns = self.aligner.period_ns
        k = np.fromiter((x.k for x in s), np.int64, n)
        widths = {x.trace.shape[0] for x in s if x.trace is not None}
        trace = None
        if widths:
            width = max(widths)                  # samples with another width: no trace (NaN)
            trace = np.full((n, width), np.nan)
            for i, x in enumerate(s):
                if x.trace is not None and x.trace.shape[0] == width:
                    trace[i] = x.trace
        return Recording(t=t, u=u, valid=valid, groups=self.groups, source=source,
                         comm=self.aligner.summary(), comm_code=code,
                         extra={'stamp_ns': k * period_ns}, trace=trace)


def _restrict(groups: Iterable[str], inputs: Iterable[str] | None) -> tuple:
    groups = tuple(groups)
    if inputs is None:
        return groups
    inputs = [s.strip() for s in inputs if s.strip()]
    unknown = sorted(set(inputs) - set(INPUT_NAMES))
    if unknown:
        raise SourceError(f'--inputs: unknown input {unknown[0]!r} '
                          f'(known: {", ".join(INPUT_NAMES)})')
    keep = []
    for g, ins in GROUP_INPUTS.items():
        names = [INPUT_NAMES[i] for i in ins]
        chosen = [n for n in names if n in inputs]
        if chosen and len(chosen) != len(names):
            raise SourceError(f'--inputs: group {GROUP_NAMES[g]} needs all of {names}, got '
                              f'{chosen}')
        if chosen:
            if GROUP_NAMES[g] not in groups:
                raise SourceError(f'--inputs: the recording has no {", ".join(names)} '
                                  f'(its signal groups: {", ".join(groups) or "none"})')
            keep.append(GROUP_NAMES[g])
    return tuple(keep)


def _read_bag(path: Path, mapping: SourceMapping | None, params: FdiParams,
              inputs: Iterable[str] | None, keep_raw: bool) -> SourceData:
    reader = BagReader(path)
    if mapping is None:
        in_topics = [t for t in fdi_topics.FDI_INPUT_TOPICS if t in reader.topics]
        if not in_topics:
            raise SourceError(f'{path}: no FDI input topic of the joint graph '
                              f'({", ".join(fdi_topics.FDI_INPUT_TOPICS)}); the bag has '
                              f'{sorted(reader.topics)} -- give a --mapping for a foreign bag')
        groups = _restrict({g for t in in_topics for g in fdi_topics.TOPIC_GROUPS[t]}, inputs)
        in_topics = [t for t in in_topics if set(fdi_topics.TOPIC_GROUPS[t]) & set(groups)]

        def decode(m: BagMessage):
            try:
                return fdi_topics.decode(m.topic, m.msg)
            except (itf.InterfaceError, AttributeError, TypeError, ValueError, IndexError,
                    OverflowError):
                # as the FDI node does: count the malformed message and skip it
                for g in fdi_topics.TOPIC_GROUPS[m.topic]:
                    malformed[g] = malformed.get(g, 0) + 1
                return []
        kind = 'graph'
    else:
        if mapping.kind != 'bag':
            raise SourceError(f'{mapping.source}: a CSV mapping cannot read the bag {path}')
        reader.check_topics(mapping.topics)
        groups = _restrict(mapping.groups, inputs)
        fdec = ForeignDecoder(mapping, reader.topics, groups)
        in_topics = sorted(fdec.plan)

        def decode(m: BagMessage):
            return fdec(m.topic, m.log_time_ns, m.msg)
        kind = 'foreign'
    if kind == 'graph' and reader.mode == 'mcap':
        # vectorized path for complete indexed MCAP files (bit-identical; None: not applicable)
        from joint_fdi import fastread
        fast = fastread.read_graph_bag(reader, in_topics,
                                       tuple(g for g in GROUP_NAMES if g in set(groups)),
                                       params, keep_raw, str(path))
        if fast is not None:
            rec, raw, malformed = fast
            for g in rec.comm:
                rec.comm[g]['malformed'] = malformed.get(g, 0)
            return SourceData(rec, kind, raw)
    col = _Collector(params, groups)
    raw, error = [], None
    malformed: dict[str, int] = {}
    pending: list = []
    try:
        for m in reader.messages(in_topics):
            if keep_raw and kind == 'graph':
                raw.append(m)
            for g, stamp, vals in decode(m):
                pending.append((stamp, g, vals, m.topic, m.log_time_ns))
    except SourceError as err:
        if not err.partial:
            raise
        error = err
    # in stamp order (stable): a recorder takes its topics' queues in turns, so the bag's
    # interleaving of topics is not the order in which the FDI node received them; within one
    # stamp the bag order is kept.  A message the node got later than the alignment window (a
    # delay fault) is therefore counted 'late' live but used here -- the only difference.
    pending.sort(key=lambda item: item[0])
    for stamp, g, vals, topic, log_ns in pending:
        try:
            col.push(g, stamp, vals)
        except AlignError as err:
            raise SourceError(f'{path}: message on {topic} at log time {log_ns} ns: '
                              f'{err}') from err
    rec = col.recording(str(path))
    for g in rec.comm:
        rec.comm[g]['malformed'] = malformed.get(g, 0)
    return SourceData(rec, kind, raw, error)


def _cell(text: str, row: int, column: str, path: Path) -> float:
    s = text.strip()
    if not s or s.lower() in ('nan', 'na', 'null'):
        return math.nan
    try:
        return float(s)
    except ValueError:
        raise SourceError(f'{path}: row {row}, column {column!r}: not a number: '
                          f'{text!r}') from None


def _read_csv(path: Path, mapping: SourceMapping, params: FdiParams,
              inputs: Iterable[str] | None) -> SourceData:
    if mapping.kind != 'csv':
        raise SourceError(f'{mapping.source}: a topic mapping cannot read the CSV log {path}; '
                          'give time_column or sample_rate_hz and columns')
    try:
        with path.open(newline='') as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as err:
        raise SourceError(f'{path}: cannot read: {err}') from err
    rows = csv.reader(text.splitlines(), delimiter=mapping.delimiter)
    header = next(rows, None)
    if not header:
        raise SourceError(f'{path}: empty CSV (no header row)')
    header = [h.strip() for h in header]
    want = [e.column for e in mapping.inputs.values()]
    if mapping.time_column:
        want.insert(0, mapping.time_column)
    missing = [c for c in want if c not in header]
    if missing:
        raise SourceError(f'{path}: no column {", ".join(repr(c) for c in missing)}; the file '
                          f'has {header}')
    idx = {c: header.index(c) for c in want}
    groups = _restrict(mapping.groups, inputs)
    plan = [(g, [mapping.inputs[INPUT_NAMES[i]] for i in GROUP_INPUTS[g]])
            for g in range(N_GROUPS) if GROUP_NAMES[g] in groups]
    col = _Collector(params, groups)
    period = params.processing.sample_period_s
    t_prev, dts = None, []
    for r, row in enumerate(rows):
        line = r + 2                                     # 1-based, after the header
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise SourceError(f'{path}: row {line} has {len(row)} cells, the header '
                              f'{len(header)}')
        if mapping.time_column:
            t = _cell(row[idx[mapping.time_column]], line, mapping.time_column, path)
            if not math.isfinite(t):
                raise SourceError(f'{path}: row {line}: time {mapping.time_column!r} is not '
                                  'finite')
            t *= mapping.time_scale
        else:
            t = r / mapping.sample_rate_hz
        if t_prev is not None:
            if not t > t_prev:
                raise SourceError(f'{path}: row {line}: time {t!r} s does not increase (previous '
                                  f'row {t_prev!r} s)')
            if len(dts) < 1000:
                dts.append(t - t_prev)
            if len(dts) == 20:
                _check_rate(path, float(np.median(dts)), period)
        t_prev = t
        stamp = int(round(t * 1e9))
        for g, ents in plan:
            vals = tuple(e.scale * _cell(row[idx[e.column]], line, e.column, path) + e.offset
                         for e in ents)
            col.push(g, stamp, vals)
    if 1 <= len(dts) < 20:
        _check_rate(path, float(np.median(dts)), period)
    return SourceData(col.recording(str(path)), 'csv')


def _check_rate(path: Path, dt: float, period: float) -> None:
    if abs(dt - period) > RATE_TOLERANCE * period:
        raise SourceError(f'{path}: the log is sampled every {dt:.6g} s but the FDI runs every '
                          f'{period:.6g} s (processing.sample_period_s); use FDI parameters '
                          'with the log\'s period')


def read_source(path: str | Path, mapping: 'SourceMapping | str | Path | Mapping | None' = None,
                params: FdiParams | None = None, inputs: Iterable[str] | None = None,
                keep_raw: bool = False) -> SourceData:
    """Read any recording into a :class:`SourceData` (see :func:`load_recording`).

    A bag that breaks off does not raise here: ``SourceData.error`` holds the
    :class:`SourceError` and ``recording`` what was read before.  ``keep_raw`` keeps the input
    messages of a graph bag (for re-writing them unchanged).
    """
    p = Path(path)
    params = params if params is not None else load_fdi_params()
    m = None if mapping is None else load_mapping(mapping)
    if p.suffix.lower() == '.csv':
        if not p.is_file():
            raise SourceError(f'{p}: no such recording')
        if m is None:
            raise SourceError(f'{p}: a CSV log needs a column mapping (--mapping, see '
                              'config/mapping_csv_example.yaml)')
        return _read_csv(p, m, params, inputs)
    return _read_bag(p, m, params, inputs, keep_raw)


def load_recording(path: str | Path, mapping: 'SourceMapping | str | Path | Mapping | None' = None,
                   params: FdiParams | None = None, inputs: Iterable[str] | None = None
                   ) -> Recording:
    """Any recording as a :class:`Recording` on the FDI's sample grid, with comm counts.

    Parameters
    ----------
    path
        A bag folder, ``.mcap`` or ``.db3`` (a bag; graph topics unless ``mapping`` is given)
        or a ``.csv`` log (needs ``mapping``).
    mapping
        Topic or column mapping: a YAML file, its parsed mapping or a :class:`SourceMapping`.
    params
        FDI parameters (sample period and alignment window); default: the shipped file.
    inputs
        Restrict to these FDI inputs (whole groups, e.g. ``q, theta_m, tau_j, i_q``).

    Raises
    ------
    SourceError
        Names the file and the problem.  For a bag that breaks off, ``err.partial`` is True and
        ``err.recording`` holds the recording of everything read before the break.
    """
    data = read_source(path, mapping, params, inputs)
    if data.error is not None:
        data.error.recording = data.recording
        raise data.error
    return data.recording


def comm_invalid(rec: Recording) -> np.ndarray:
    """Per sample: whether any available group was not valid (a communication flag)."""
    av = [GROUP_NAMES.index(g) for g in rec.groups]
    if not av:
        return np.zeros(rec.n, dtype=bool)
    return np.any(rec.comm_code[:, av] != COMM_OK, axis=1)


__all__ = ['BagMessage', 'BagReader', 'ForeignDecoder', 'InputMap', 'SourceData', 'SourceError',
           'SourceMapping', 'comm_invalid', 'load_mapping', 'load_messages', 'load_recording',
           'read_source']
