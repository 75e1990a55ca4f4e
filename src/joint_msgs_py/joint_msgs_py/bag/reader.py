"""The bag reader: rosbag2 bags (MCAP, CRC-checked; sqlite3 and split bags) and bare MCAP files.

:class:`BagReader` reads

- a complete single-file MCAP through its summary (``mode == 'mcap'``, :attr:`BagReader.indexed`)
  in log-time order, every chunk CRC-checked; it also offers the chunks themselves
  (:meth:`BagReader.chunks`, :meth:`BagReader.raw_chunks`, :attr:`BagReader.channels`,
  :attr:`BagReader.message_counts`) for vectorized readers;
- a truncated MCAP (no footer, see :func:`joint_msgs_py.bag.layout.mcap_is_complete`) or one
  without chunk indexes record by record in file order (``'stream'``) up to its last complete,
  CRC-valid chunk, then raises a *partial* :class:`BagError`;
- sqlite3 and split bags through rosbags' AnyReader (``'any'``, log-time order).

A bag that breaks off (a cut file, a chunk whose CRC does not match, a message that does not
decode) yields every message before the break and then raises :class:`BagError` with
``partial=True`` and ``messages_read``.  :func:`read_messages` is the strict form for bag folders:
a truncated bag is refused at once (``bag_reindex`` repairs it).
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
import heapq
import os
from pathlib import Path
from typing import Any, BinaryIO

from mcap.reader import SeekingReader
from mcap.records import Channel, Footer, Message, Schema
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from joint_msgs_py.bag.chunks import (
    ChunkInfo, RawChunk, chunk_messages, file_records, read_chunk, read_message_index,
)
from joint_msgs_py.bag.definitions import Decoder
from joint_msgs_py.bag.layout import (
    BagError, load_metadata, locate_bag, mcap_is_complete, require_folder,
)

__all__ = ['BagMessage', 'BagReader', 'ChannelInfo', 'read_messages']


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag: topic, type, log time (ns), serialized CDR and decoded message."""

    topic: str
    msgtype: str
    log_time_ns: int
    raw: bytes
    msg: Any


@dataclass(frozen=True)
class ChannelInfo:
    """One channel of an MCAP file: its topic, message type and the schema's definition."""

    id: int
    topic: str
    msgtype: str
    message_encoding: str          # 'cdr' for rosbag2
    schema_encoding: str           # 'ros2msg' for rosbag2
    definition: str                # the schema's full message definition text

    @classmethod
    def of(cls, channel: Channel, schema: Schema) -> ChannelInfo:
        """The info of an mcap channel record and its schema record."""
        return cls(channel.id, channel.topic, schema.name, channel.message_encoding,
                   schema.encoding, schema.data.decode(errors='replace'))


class _Progress:
    """Messages delivered so far and the last log time, for partial-read errors."""

    def __init__(self) -> None:
        self.n = 0
        self.last_ns: int | None = None

    def add(self, t_ns: int) -> None:
        self.n, self.last_ns = self.n + 1, t_ns

    def where(self) -> str:
        return (f', the last at log time {self.last_ns * 1e-9:.6f} s'
                if self.last_ns is not None else '')


class BagReader:
    """A rosbag2 bag (MCAP or sqlite3) or a bare MCAP file, read in bag order.

    Parameters
    ----------
    path
        Bag folder, its ``.mcap``/``.db3`` file, or a bare ``.mcap`` file.

    ``topics`` (topic -> message type) is known after construction; :meth:`messages` yields
    :class:`BagMessage`.  The reading modes are described in :mod:`joint_msgs_py.bag.reader`.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        location = locate_bag(self.path)
        self.folder = location.folder
        mcaps = [f for f in location.files if f.suffix == '.mcap']
        #: the MCAP file of a one-file MCAP bag (None: sqlite3 or split, read by AnyReader)
        self.file: Path | None = mcaps[0] if len(location.files) == 1 and mcaps else None
        self.truncated = False
        self.mode = 'any' if self.file is None else 'stream'
        #: channel id -> :class:`ChannelInfo` of an MCAP file (empty for an 'any' bag)
        self.channels: dict[int, ChannelInfo] = {}
        #: channel id -> message count from the MCAP statistics (empty if there are none)
        self.message_counts: dict[int, int] = {}
        self._chunks: list[ChunkInfo] = []
        self._any: AnyReader | None = None
        if self.file is not None and mcap_is_complete(self.file):
            self._read_summary()
        elif self.file is not None:
            self.truncated = True
        if self.mode == 'stream':
            self.channels = self._scan_channels()
        elif self.mode == 'any':
            self._open_any()
        self.topics: dict[str, str] = (
            {ch.topic: ch.msgtype for ch in self.channels.values()} if self._any is None
            else {c.topic: c.msgtype for c in self._any.connections})

    @property
    def indexed(self) -> bool:
        """Whether the bag is one complete MCAP file read through its chunk indexes."""
        return self.mode == 'mcap'

    # -- opening
    def _read_summary(self) -> None:
        try:
            with self.file.open('rb') as f:
                summary = SeekingReader(f, validate_crcs=True).get_summary()
        except Exception as err:       # mcap raises many kinds on bad files
            raise BagError(f'{self.file}: corrupt MCAP summary: {type(err).__name__}: '
                           f'{err}') from err
        if summary is None or not summary.chunk_indexes:
            return
        self.mode = 'mcap'
        self.channels = {cid: ChannelInfo.of(ch, summary.schemas[ch.schema_id])
                         for cid, ch in summary.channels.items()
                         if ch.schema_id in summary.schemas}
        if summary.statistics is not None:
            self.message_counts = dict(summary.statistics.channel_message_counts)
        self._chunks = sorted((ChunkInfo.of_index(c) for c in summary.chunk_indexes),
                              key=lambda c: (c.message_start_time_ns, c.offset))

    def _scan_channels(self) -> dict[int, ChannelInfo]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        with self.file.open('rb') as f:
            try:
                for records, _end in file_records(f):
                    for rec in records:
                        if isinstance(rec, Schema):
                            schemas.setdefault(rec.id, rec)
                        elif isinstance(rec, Channel):
                            channels.setdefault(rec.id, rec)
            except Exception as err:   # a later break is reported by messages()
                if not channels:
                    raise BagError(f'{self.file}: truncated or corrupt MCAP: no readable '
                                   f'channel before the data broke off '
                                   f'({type(err).__name__}: {err})') from err
        return {cid: ChannelInfo.of(ch, schemas[ch.schema_id])
                for cid, ch in channels.items() if ch.schema_id in schemas}

    def _open_any(self) -> None:
        try:
            self._any = AnyReader([self.folder],
                                  default_typestore=get_typestore(Stores.ROS2_JAZZY))
            self._any.open()
        except Exception as err:       # rosbags raises many kinds on bad bags
            raise BagError(f'{self.folder}: cannot open the bag: '
                           f'{type(err).__name__}: {err}') from err

    # -- messages
    def check_topics(self, wanted: Iterable[str]) -> None:
        """Raise :class:`BagError` listing the bag's topics if one of ``wanted`` is absent."""
        missing = sorted(set(wanted) - set(self.topics))
        if missing:
            raise BagError(f'{self.path}: the bag has no topic {", ".join(missing)}; '
                           f'it has {sorted(self.topics)}')

    def decoder(self) -> Decoder:
        """A CDR decoder that knows the message definitions stored in the bag."""
        if self._any is not None:
            return Decoder(self._any.typestore)
        decode = Decoder()
        for ch in self.channels.values():
            if ch.schema_encoding == 'ros2msg':
                decode.register(ch.msgtype, ch.definition)
        return decode

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages on ``topics`` (default: all) in bag order; see the module docstring."""
        wanted = None if topics is None else set(topics)
        if wanted is not None:
            self.check_topics(wanted)
        if self.mode == 'mcap':
            return self._indexed_messages(wanted)
        if self.mode == 'stream':
            return self._stream_messages(wanted)
        return self._any_messages(wanted)

    def _channel_ids(self, wanted: set[str] | None) -> set[int]:
        return {cid for cid, ch in self.channels.items() if wanted is None or ch.topic in wanted}

    def _message(self, decode: Decoder, ch: ChannelInfo, t_ns: int, raw: bytes,
                 progress: _Progress) -> BagMessage:
        try:
            msg = decode(raw, ch.msgtype)
        except Exception as err:       # deserializers raise many kinds
            raise BagError(f'{self.path}: message on {ch.topic} at log time {t_ns} ns does not '
                           f'decode as {ch.msgtype}: {type(err).__name__}: {err}',
                           partial=True, messages_read=progress.n) from err
        progress.add(t_ns)
        return BagMessage(ch.topic, ch.msgtype, t_ns, raw, msg)

    def _indexed_messages(self, wanted: set[str] | None) -> Iterator[BagMessage]:
        """Indexed read in log-time order (ties: chunk offset, then offset in the chunk).

        The order of mcap's ``iter_messages(log_time_order=True)``, merged with a heap of plain
        tuples: a chunk's messages are released once the next chunk starts later.
        """
        decode, ids, progress = self.decoder(), self._channel_ids(wanted), _Progress()
        chunks = self.chunks(ids)
        heap: list[tuple[int, int, int, int, bytes]] = []
        with self.file.open('rb') as f:
            for j, info in enumerate(chunks):
                try:
                    records = self._chunk_messages(f, info)
                except BagError as err:
                    yield from self._release(heap, None, decode, progress)
                    raise BagError(f'{self.file}: corrupt MCAP: reading failed after '
                                   f'{progress.n} messages{progress.where()}: {err}',
                                   partial=True, messages_read=progress.n) from err
                for offset, cid, t_ns, raw in records:
                    if cid in ids:
                        heapq.heappush(heap, (t_ns, info.offset, offset, cid, raw))
                bound = chunks[j + 1].message_start_time_ns if j + 1 < len(chunks) else None
                yield from self._release(heap, bound, decode, progress)

    def _release(self, heap: list, bound: int | None, decode: Decoder,
                 progress: _Progress) -> Iterator[BagMessage]:
        while heap and (bound is None or heap[0][0] < bound):
            t_ns, _chunk, _offset, cid, raw = heapq.heappop(heap)
            yield self._message(decode, self.channels[cid], t_ns, raw, progress)

    def _stream_messages(self, wanted: set[str] | None) -> Iterator[BagMessage]:
        decode, ids, progress = self.decoder(), self._channel_ids(wanted), _Progress()
        failure, footer = None, False
        with self.file.open('rb') as f:
            records = file_records(f)
            while True:
                try:
                    top, _end = next(records)
                except StopIteration:
                    break
                except Exception as err:   # mcap raises many kinds
                    failure = f'{type(err).__name__}: {err}' if str(err) else type(err).__name__
                    break
                for rec in top:
                    footer = footer or isinstance(rec, Footer)
                    if isinstance(rec, Message) and rec.channel_id in ids:
                        yield self._message(decode, self.channels[rec.channel_id], rec.log_time,
                                            bytes(rec.data), progress)
        if failure is not None or not footer:
            raise BagError(f'{self.file}: truncated or corrupt MCAP: read {progress.n} messages'
                           f'{progress.where()} before the data broke off '
                           f'({failure or "no footer"}); the rest is lost (`bag_reindex` '
                           'repairs the file)', partial=True, messages_read=progress.n)

    def _any_messages(self, wanted: set[str] | None) -> Iterator[BagMessage]:
        reader = self._any
        decode, progress = Decoder(reader.typestore), _Progress()
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        chans = {c.id: ChannelInfo(c.id, c.topic, c.msgtype, 'cdr', 'ros2msg', '') for c in conns}
        try:
            if not conns:
                return
            it = reader.messages(connections=conns)
            while True:
                try:
                    conn, t_ns, raw = next(it)
                except StopIteration:
                    break
                except Exception as err:   # rosbags raises many kinds
                    where = f' after {progress.last_ns * 1e-9:.6f} s' if progress.n else ''
                    raise BagError(f'{self.folder}: corrupt bag: reading failed after '
                                   f'{progress.n} messages{where}: {type(err).__name__}: '
                                   f'{err}', partial=True, messages_read=progress.n) from err
                yield self._message(decode, chans[conn.id], t_ns, bytes(raw), progress)
        finally:
            reader.close()

    # -- chunks
    def chunks(self, channel_ids: Iterable[int] | None = None) -> list[ChunkInfo]:
        """The chunks holding messages of ``channel_ids`` (default: all) in bag order.

        Bag order is (message start time, file offset); only for an :attr:`indexed` bag.
        """
        self._require_indexed()
        if channel_ids is None:
            return list(self._chunks)
        ids = set(channel_ids)
        return [c for c in self._chunks if ids & set(c.message_index_offsets)]

    def raw_chunks(self, channel_ids: Iterable[int] | None = None, *,
                   message_indexes: bool = False) -> Iterator[RawChunk]:
        """The chunks of :meth:`chunks`, decompressed and CRC-checked, in bag order.

        With ``message_indexes`` each :class:`RawChunk` carries the message index entries of
        the requested channels (all channels if ``channel_ids`` is None).  Raises
        :class:`BagError` for a chunk or index that is corrupt.
        """
        wanted = None if channel_ids is None else set(channel_ids)
        infos = self.chunks(wanted)
        with self.file.open('rb') as f:
            for info in infos:
                try:
                    data = read_chunk(f, info)
                    entries = ({cid: read_message_index(f, info, cid)
                                for cid in info.message_index_offsets
                                if wanted is None or cid in wanted}
                               if message_indexes else {})
                except Exception as err:   # mcap raises many kinds on corrupt data
                    raise BagError(f'{self.file}: corrupt MCAP: chunk at byte {info.offset}: '
                                   f'{type(err).__name__}: {err}') from err
                yield RawChunk(info, data, entries)

    def _chunk_messages(self, f: BinaryIO, info: ChunkInfo) -> list:
        try:
            return list(chunk_messages(read_chunk(f, info)))
        except Exception as err:       # mcap raises many kinds on corrupt data
            raise BagError(f'chunk at byte {info.offset}: {type(err).__name__}: '
                           f'{err}') from err

    def _require_indexed(self) -> None:
        if not self.indexed:
            raise BagError(f'{self.path}: the chunks are read only from a complete, indexed MCAP '
                           f'file (this bag is read in mode {self.mode!r})')


def read_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None
                  ) -> Iterator[tuple[str, int, object]]:
    """Iterate ``(topic, log_time_ns, message)`` of a rosbag2 bag (MCAP or sqlite3) in time order.

    Messages are rosbags message objects (rosbags' Jazzy type store, plus the bag's own
    definitions of types the store lacks), read by :class:`BagReader`.  The bag is checked at
    once (bad path, metadata, truncation, unknown topics raise :class:`BagError`);
    a chunk that fails its CRC check raises a partial :class:`BagError` when reading reaches it.
    The file stays open until the iterator is exhausted or closed.
    """
    path = require_folder(path)
    load_metadata(path)
    reader = BagReader(path)
    return ((m.topic, m.log_time_ns, m.msg) for m in reader.messages(topics))
