"""MCAP records and chunks as the readers see them, every chunk's CRC checked.

A chunk record holds (compressed) message, schema and channel records back to back.  Its
uncompressed data is checked against the chunk's declared size and CRC-32 before anything in
it is used (mcap's and rosbags' indexed readers do not check it, so a corrupt chunk would
silently become wrong messages).  Two ways through a file:

- indexed (a complete file): the summary's chunk indexes (:class:`ChunkInfo`) locate each chunk;
  :func:`read_chunk` gives its data, :func:`chunk_messages` the message records in it, and
  :func:`read_message_index` a channel's message index entries for the chunk;
- sequential (any file, e.g. one cut off): :func:`file_records` reads record by record up to the
  first incomplete or corrupt one.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
import struct
from typing import Any, BinaryIO
import zlib

from mcap.data_stream import ReadDataStream
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk
import zstandard

__all__ = ['MESSAGE_DATA_OFFSET', 'ChunkInfo', 'RawChunk', 'chunk_data', 'chunk_messages',
           'file_records', 'read_chunk', 'read_message_index']

#: records larger than this (bytes) are refused as corrupt
RECORD_LIMIT = 1 << 31
#: offset of a message's serialized data from the start of its message record
MESSAGE_DATA_OFFSET = 31
_OP_MESSAGE, _OP_MESSAGE_INDEX = 0x05, 0x07
_RECORD_HEAD = struct.Struct('<BQ')          # opcode, record length
_MESSAGE_HEAD = struct.Struct('<HIQQ')       # channel id, sequence, log time, publish time
_INDEX_HEAD = struct.Struct('<BQHI')         # opcode, record length, channel id, entries bytes


@dataclass(frozen=True)
class ChunkInfo:
    """One chunk of an indexed MCAP file, from its chunk index record."""

    offset: int                     # byte offset of the chunk record in the file
    length: int                     # bytes of the chunk record
    message_start_time_ns: int
    message_end_time_ns: int
    compression: str
    #: channel id -> byte offset in the file of the channel's message index record for the chunk
    message_index_offsets: dict[int, int]

    @classmethod
    def of_index(cls, index: Any) -> ChunkInfo:
        """The info of an mcap ``ChunkIndex`` record."""
        return cls(index.chunk_start_offset, index.chunk_length, index.message_start_time,
                   index.message_end_time, index.compression, dict(index.message_index_offsets))


@dataclass(frozen=True)
class RawChunk:
    """A chunk's records, decompressed and CRC-checked, with message index entries if asked.

    ``data`` holds the records back to back.  A message record at ``offset`` in it (opcode
    0x05 at ``data[offset]``) has its record length at ``offset + 1`` (u64), its channel id at
    ``offset + 9`` (u16), its log time at ``offset + 15`` (u64, ns) and its serialized message
    from ``offset + MESSAGE_DATA_OFFSET`` to ``offset + 9 + record length``; all little-endian.
    ``message_indexes``: channel id -> the channel's message index entries for this chunk,
    packed little-endian ``(log_time_ns: u64, offset: u64)`` pairs (16 bytes each).
    """

    info: ChunkInfo
    data: bytes
    message_indexes: dict[int, bytes]


def chunk_data(chunk: Chunk) -> bytes:
    """Uncompressed data of a chunk; ValueError unless it decompresses and size and CRC match."""
    try:
        if chunk.compression == 'zstd':
            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        elif chunk.compression == 'lz4':
            import lz4.frame
            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == '':
            data = chunk.data
        else:
            raise ValueError(f'chunk compression {chunk.compression!r} is not supported')
    except (zstandard.ZstdError, RuntimeError) as err:    # lz4 raises RuntimeError
        raise ValueError(f'chunk data does not decompress ({chunk.compression}: {err})') from err
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f'chunk holds {len(data)} bytes, its header says '
                         f'{chunk.uncompressed_size}')
    crc = zlib.crc32(data)
    if chunk.uncompressed_crc != 0 and crc != chunk.uncompressed_crc:
        raise ValueError(f'chunk CRC mismatch: stored {chunk.uncompressed_crc:#010x}, data '
                         f'{crc:#010x}')
    return bytes(data)


def read_chunk(file: BinaryIO, info: ChunkInfo) -> bytes:
    """The checked uncompressed data of the chunk ``info`` locates in ``file``."""
    file.seek(info.offset + _RECORD_HEAD.size)
    return chunk_data(Chunk.read(ReadDataStream(file)))


def read_message_index(file: BinaryIO, info: ChunkInfo, channel_id: int) -> bytes:
    """Packed ``(log_time_ns, offset)`` u64 pairs of ``channel_id``'s messages in chunk ``info``.

    Empty if the chunk has no message of the channel; ValueError if the record is not the
    channel's message index.
    """
    offset = info.message_index_offsets.get(channel_id)
    if offset is None:
        return b''
    file.seek(offset)
    head = file.read(_INDEX_HEAD.size)
    if len(head) != _INDEX_HEAD.size:
        raise ValueError(f'message index at byte {offset} runs past the file')
    opcode, length, cid, nbytes = _INDEX_HEAD.unpack(head)
    if opcode != _OP_MESSAGE_INDEX or cid != channel_id or nbytes % 16 or length != 6 + nbytes:
        raise ValueError(f'no message index of channel {channel_id} at byte {offset}')
    entries = file.read(nbytes)
    if len(entries) != nbytes:
        raise ValueError(f'message index at byte {offset} runs past the file')
    return entries


def chunk_messages(data: bytes) -> Iterator[tuple[int, int, int, bytes]]:
    """``(offset, channel id, log_time_ns, message data)`` of each message record in ``data``.

    ``data`` is a chunk's uncompressed records; ValueError if one runs past its end.
    """
    pos, end = 0, len(data)
    while pos < end:
        if pos + _RECORD_HEAD.size > end:
            raise ValueError(f'record at byte {pos} of the chunk is cut off')
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        stop = pos + _RECORD_HEAD.size + length
        if stop > end:
            raise ValueError(f'record at byte {pos} runs past the end of the chunk')
        if opcode == _OP_MESSAGE:
            if length < MESSAGE_DATA_OFFSET - _RECORD_HEAD.size:
                raise ValueError(f'message record at byte {pos} is shorter than its header')
            channel_id, _seq, log_time, _pub = _MESSAGE_HEAD.unpack_from(data,
                                                                         pos + _RECORD_HEAD.size)
            yield pos, channel_id, log_time, data[pos + MESSAGE_DATA_OFFSET:stop]
        pos = stop


def file_records(file: BinaryIO) -> Iterator[tuple[list[Any], int]]:
    """Top-level records of an MCAP stream in file order, each with the offset after it.

    A chunk gives the records it holds (its size and CRC checked); any other record gives
    itself.  Raises (mcap, ValueError, ...) at the first record that is cut off or corrupt;
    nothing of a bad chunk is given.
    """
    reader = StreamReader(file, emit_chunks=True, record_size_limit=RECORD_LIMIT)
    for record in reader.records:
        if isinstance(record, Chunk):
            if record.compression == '' and record.uncompressed_size != len(record.data):
                raise ValueError('chunk shorter than its declared size')
            yield breakup_chunk(record, validate_crc=True), file.tell()
        else:
            yield [record], file.tell()
