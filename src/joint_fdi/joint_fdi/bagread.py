"""Reading rosbag2 bags message by message: MCAP (CRC-checked, truncated files up to the break)
and sqlite3 / split bags through rosbags' AnyReader (see :mod:`joint_fdi.sources`).
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from joint_msgs_py import interface as itf

if TYPE_CHECKING:
    from joint_fdi.recording import Recording

_MAGIC = b'\x89MCAP0\r\n'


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
