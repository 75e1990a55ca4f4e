"""Vectorized fast path for graph bags: raw MCAP messages -> numpy -> aligned Recording.

:func:`joint_fdi.sources.load_recording` on a graph bag spends ~25 us of Python per message
(CDR decoding, :func:`joint_fdi.topics.decode`, :class:`joint_fdi.comm.Aligner`).  For a
*complete, indexed* MCAP file this module does the same in numpy and gives a bit-identical
:class:`joint_fdi.recording.Recording`:

1. **Raw read** (:func:`read_raw`): per chunk (CRC-checked like the normal reader) the message
   index records give every message's offset in the chunk (16-byte entries, read with
   ``np.frombuffer``); the message records' headers are checked against them, and the bag's
   statistics must count the same number of messages per channel.  The bag order is the one of
   :meth:`joint_fdi.sources.BagReader.messages` (log time, chunk offset, position in the chunk).
2. **Vectorized decoding** (:func:`_decode_topic`): a topic whose messages all have one byte
   length L and identical *structural* bytes (encapsulation header, string contents, sequence
   lengths, padding -- everything but the numeric fields, found by walking the CDR of the first
   message along the bag's own message definition) has one layout; its stamps and values are
   read from the ``(n, L)`` byte matrix at fixed offsets.  The offsets are then checked: a sample
   of messages (first, last, random) is decoded the normal way (rosbags CDR + ``topics.decode``)
   and must give exactly the same events.  Any other topic is decoded message by message (the
   normal path, per topic).
3. **Alignment** (:func:`align_sorted`): on stamp-sorted input the Aligner reduces to a join by
   slot, computed with array operations (see its docstring).

Whenever something is not as expected (not a complete indexed MCAP, a CRC or index mismatch, a
message that does not decode, a verification mismatch) :func:`read_graph_bag` returns ``None``
and the caller uses the normal path, which also reports the problem.

``ENABLED = False`` switches the fast path off (tests compare both).
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from joint_fdi import topics as fdi_topics
from joint_fdi.comm import Aligner
from joint_fdi.recording import COMM_EVENTS, COMM_MISSING, COMM_NONFINITE, COMM_OK, Recording
from joint_fdi.signals import (G_CMD, G_I, G_IQ, G_Q, G_SW, G_THM, G_TJ, G_UDC, GROUP_INPUTS,
                               GROUP_NAMES, N_GROUPS, N_IN)
from joint_msgs_py import interface as itf

#: module switch: False forces the normal (per-message) path
ENABLED = True
#: messages per topic checked against the normal decoder (plus the first and last ones)
N_VERIFY = 24
#: what the last :func:`read_graph_bag` did (per topic 'vector' or 'per-message: why', or
#: 'fallback' with the reason) -- for tests and diagnostics
LAST_INFO: dict = {}

_OP_MESSAGE, _OP_MESSAGE_INDEX = 0x05, 0x07
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4
_PRIM = {'bool': '<u1', 'byte': '<u1', 'char': '<u1', 'int8': '<i1', 'uint8': '<u1',
         'int16': '<i2', 'uint16': '<u2', 'int32': '<i4', 'uint32': '<u4', 'int64': '<i8',
         'uint64': '<u8', 'float32': '<f4', 'float64': '<f8'}
_DECODE_ERRORS = (itf.InterfaceError, AttributeError, TypeError, ValueError, IndexError,
                  OverflowError)


class _NoFastPath(Exception):
    """The fast path does not apply; the normal path reads the bag."""


# ============================================================================== raw reading
@dataclass
class RawTopic:
    """The messages of one channel: log times, bag positions, bytes (matrix or list)."""

    topic: str
    msgtype: str
    log_ns: np.ndarray          # (n,) int64
    key: np.ndarray             # (n, 2) int64: chunk offset, offset in the chunk (bag order)
    lengths: np.ndarray         # (n,) int64
    chunks: list                # per chunk: (chunk index, data offsets (int64), chunk bytes)

    @property
    def n(self) -> int:
        return int(self.log_ns.shape[0])

    def matrix(self) -> np.ndarray:
        """(n, L) uint8 of the message bytes (all of one length L)."""
        L = int(self.lengths[0])
        parts = []
        cols = np.arange(L, dtype=np.int64)
        for _ci, offs, buf in self.chunks:
            arr = np.frombuffer(buf, np.uint8)
            if len(offs) > 1 and offs[1] > offs[0] and np.all(np.diff(offs) == offs[1] - offs[0]):
                step = int(offs[1] - offs[0])
                view = np.lib.stride_tricks.as_strided(arr[int(offs[0]):], (len(offs), L),
                                                       (step, 1), writeable=False)
                parts.append(view)
            else:
                parts.append(arr[offs[:, None] + cols])
        return np.concatenate(parts) if len(parts) != 1 else np.array(parts[0])

    def raw_list(self) -> list[bytes]:
        out: list[bytes] = []
        for _ci, offs, buf in self.chunks:
            mv = memoryview(buf)
            lens = self.lengths[len(out):len(out) + len(offs)]
            out.extend(bytes(mv[o:o + n]) for o, n in zip(offs.tolist(), lens.tolist()))
        return out


def _chunk_bytes(f, ci) -> bytes:
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk
    f.seek(ci.chunk_start_offset + 1 + 8)
    chunk = Chunk.read(ReadDataStream(f))
    if chunk.compression == 'zstd':
        import zstandard
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == 'lz4':
        import lz4.frame
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == '':
        data = chunk.data
    else:
        raise _NoFastPath(f'chunk compression {chunk.compression!r}')
    if len(data) != chunk.uncompressed_size:
        raise _NoFastPath('chunk size differs from its header')
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise _NoFastPath('chunk CRC mismatch')
    return bytes(data)


def _u64(buf: np.ndarray, offs: np.ndarray) -> np.ndarray:
    b = buf[offs[:, None] + np.arange(8)]
    return np.ascontiguousarray(b).view('<u8').ravel().astype(np.int64)


def read_raw(reader: Any, topics: Iterable[str]) -> dict[str, RawTopic]:
    """Raw messages of ``topics`` of a complete indexed MCAP (``BagReader`` in mode 'mcap')."""
    if reader.mode != 'mcap':
        raise _NoFastPath(f'bag read in mode {reader.mode!r}')
    summary = reader._summary
    by_topic = {ch.topic: cid for cid, ch in reader._channels.items()}
    wanted = {by_topic[t]: t for t in topics}
    if len(wanted) != len(set(topics)) or len(by_topic) != len(reader._channels):
        raise _NoFastPath('a topic on several channels')
    stats = summary.statistics
    if stats is None:
        raise _NoFastPath('no statistics')
    chunks = sorted((c for c in summary.chunk_indexes
                     if set(wanted) & set(c.message_index_offsets)),
                    key=lambda c: (c.message_start_time, c.chunk_start_offset))
    per: dict[int, list] = {cid: [] for cid in wanted}
    with reader.file.open('rb') as f:
        for j, ci in enumerate(chunks):
            data = _chunk_bytes(f, ci)
            buf = np.frombuffer(data, np.uint8)
            for cid, idx_off in ci.message_index_offsets.items():
                if cid not in wanted:
                    continue
                f.seek(idx_off)
                op = f.read(1)
                if op != bytes([_OP_MESSAGE_INDEX]):
                    raise _NoFastPath('message index record expected')
                f.read(8)
                head = f.read(6)
                ch_id = int.from_bytes(head[:2], 'little')
                nbytes = int.from_bytes(head[2:6], 'little')
                if ch_id != cid or nbytes % 16:
                    raise _NoFastPath('bad message index')
                ent = np.frombuffer(f.read(nbytes), '<u8').reshape(-1, 2).astype(np.int64)
                if ent.shape[0] == 0:
                    continue
                offs = ent[:, 1]
                if offs.min() < 0 or offs.max() + 31 > len(data):
                    raise _NoFastPath('message index offset outside the chunk')
                if not np.all(buf[offs] == _OP_MESSAGE):
                    raise _NoFastPath('message index does not point at messages')
                rec_len = _u64(buf, offs + 1)
                chan = buf[offs + 9].astype(np.int64) | (buf[offs + 10].astype(np.int64) << 8)
                log = _u64(buf, offs + 15)
                if (np.any(chan != cid) or np.any(log != ent[:, 0]) or np.any(rec_len < 22)
                        or np.any(offs + 9 + rec_len > len(data))):
                    raise _NoFastPath('message index disagrees with the messages')
                if log.min() < ci.message_start_time:
                    raise _NoFastPath('chunk start time after one of its messages')
                order = np.argsort(offs, kind='stable')
                per[cid].append((j, ci.chunk_start_offset, offs[order], log[order],
                                 rec_len[order] - 22, data))
    out: dict[str, RawTopic] = {}
    for cid, parts in per.items():
        topic = wanted[cid]
        n = sum(len(p[2]) for p in parts)
        if n != stats.channel_message_counts.get(cid, 0):
            raise _NoFastPath(f'{topic}: the index lists {n} messages, the statistics '
                              f'{stats.channel_message_counts.get(cid, 0)}')
        if parts:
            log = np.concatenate([p[3] for p in parts])
            key = np.concatenate([np.stack([np.full(len(p[2]), p[1], np.int64), p[2]], axis=1)
                                  for p in parts])
            lens = np.concatenate([p[4] for p in parts])
        else:
            log, key, lens = (np.zeros(0, np.int64), np.zeros((0, 2), np.int64),
                              np.zeros(0, np.int64))
        out[topic] = RawTopic(topic, reader.topics[topic], log, key, lens,
                              [(p[0], p[2] + 31, p[5]) for p in parts])
    return out


# ============================================================================== CDR layout
def _layout(store: Any, msgtype: str, raw: bytes) -> tuple[dict, np.ndarray]:
    """``({leaf path: (offset in raw, dtype)}, structural mask)`` of one message's CDR bytes.

    Structural bytes fix the layout: the encapsulation kind, string lengths and contents,
    sequence lengths.  Numeric fields and padding (serializers leave it uninitialized) are not.
    """
    L = len(raw)
    leaves: dict[str, tuple[int, str]] = {}
    mask = np.zeros(L, dtype=bool)
    mask[:2] = True
    base = 4

    def u32(pos: int) -> int:
        if base + pos + 4 > L:
            raise _NoFastPath('layout runs past the message')
        return int.from_bytes(raw[base + pos:base + pos + 4], 'little')

    def align(pos: int, size: int) -> int:
        return pos + (-pos) % size

    def base_value(typ: str, path: str, pos: int) -> int:
        if typ == 'string':
            pos = align(pos, 4)
            end = pos + 4 + u32(pos)
            if base + end > L:
                raise _NoFastPath('layout runs past the message')
            mask[base + pos:base + end] = True
            return end
        if typ not in _PRIM:
            raise _NoFastPath(f'field type {typ!r}')
        size = np.dtype(_PRIM[typ]).itemsize
        pos = align(pos, size)
        if base + pos + size > L:
            raise _NoFastPath('layout runs past the message')
        leaves[path] = (base + pos, _PRIM[typ])
        return pos + size

    def node(nodetype: int, desc: Any, path: str, pos: int) -> int:
        if nodetype == _BASE:
            return base_value(desc[0], path, pos)
        if nodetype == _NAME:
            return walk(desc, path + '.', pos)
        if nodetype in (_ARRAY, _SEQUENCE):
            (sub_type, sub_desc), count = desc
            if nodetype == _SEQUENCE:
                pos = align(pos, 4)
                count = u32(pos)
                mask[base + pos:base + pos + 4] = True
                pos += 4
                if count > L:
                    raise _NoFastPath('sequence longer than the message')
            for i in range(count):
                pos = node(sub_type, sub_desc, f'{path}[{i}]', pos)
            return pos
        raise _NoFastPath(f'node type {nodetype!r}')

    def walk(t: str, prefix: str, pos: int) -> int:
        _consts, fields = store.fielddefs[t]
        for name, (nodetype, desc) in fields:
            pos = node(int(nodetype), desc, prefix + name, pos)
        return pos

    if L < 4 or raw[:2] != b'\x00\x01':
        raise _NoFastPath('not little-endian CDR')
    end = walk(msgtype, '', 0)
    if base + end > L:
        raise _NoFastPath('layout runs past the message')
    root = 'header.stamp.'
    if root + 'sec' not in leaves or root + 'nanosec' not in leaves:
        raise _NoFastPath('no header stamp')
    return {k.rstrip('.'): v for k, v in leaves.items()}, mask


def _plan(topic: str, msg: Any) -> list[tuple[int, list[str]]]:
    """Per group fed by ``topic``: the leaf paths of its values, as ``topics.decode`` reads them.

    Raises :class:`_NoFastPath` for a message whose layout the vector path does not cover
    (then the topic is decoded message by message).
    """
    def first(field: str) -> str:
        if len(getattr(msg, field)) == 0:
            raise _NoFastPath(f'empty {field}')
        return f'{field}[0]'
    if topic == itf.TOPIC_LINK_ENCODER:
        return [(G_Q, [first('position')])]
    if topic == itf.TOPIC_MOTOR_ENCODER:
        return [(G_THM, [first('position')])]
    if topic == itf.TOPIC_JOINT_TORQUE:
        return [(G_TJ, [first('effort')])]
    if topic == itf.TOPIC_LINE_CURRENTS:
        return [(G_I, ['vector.x', 'vector.y', 'vector.z'])]
    if topic == itf.TOPIC_BUS_VOLTAGE:
        return [(G_UDC, ['voltage'])]
    if topic == itf.TOPIC_DRIVE_STATE:
        names = list(msg.name)
        index = {n: i for i, n in enumerate(names)}
        if len(msg.position) != len(names) or any(n not in index
                                                  for n in fdi_topics.DRIVE_FIELDS):
            raise _NoFastPath('drive state without the named duties')
        if len(msg.effort) % 3:
            raise _NoFastPath('duty trace not a multiple of 3')
        pos = [f'position[{index[n]}]' for n in fdi_topics.DRIVE_FIELDS]
        return [(G_SW, pos[:3] + [f'effort[{j}]' for j in range(len(msg.effort))]),
                (G_IQ, pos[3:])]
    if topic == itf.TOPIC_COMMAND:
        names = list(msg.name)
        if itf.JOINT_MOTOR not in names or len(msg.effort) != len(names):
            raise _NoFastPath('command without a motor effort')
        return [(G_CMD, [f'effort[{names.index(itf.JOINT_MOTOR)}]'])]
    raise _NoFastPath(f'{topic} is not an FDI input topic')


@dataclass
class _Events:
    """Decoded messages of one group: stamp, bag position (message rank, sub index), values."""

    stamp: np.ndarray     # (m,) int64
    rank: np.ndarray      # (m,) int64 rank of the message in bag order
    sub: int              # position of the group in the decode list of its message
    values: np.ndarray    # (m, n_values) float64


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-equal, with any NaN equal to any NaN."""
    if a.shape != b.shape:
        return False
    a64, b64 = a.view(np.int64), b.view(np.int64)
    return bool(np.all((a64 == b64) | (np.isnan(a) & np.isnan(b))))


def _decode_topic(raw: RawTopic, ranks: np.ndarray, decoder: Any, store: Any, malformed: dict,
                  info: dict) -> list[_Events]:
    """Events of one topic: vectorized when the topic has one layout, else message by message."""
    n = raw.n
    if n == 0:
        return []
    try:
        return _vector_topic(raw, ranks, decoder, store, malformed)
    except _NoFastPath as why:
        info[raw.topic] = f'per-message: {why}'
    return _message_topic(raw, ranks, decoder, malformed)


def _normal(decoder: Any, raw: bytes, raw_topic: RawTopic) -> list | None:
    """``topics.decode`` of one message as the normal path does it (None: malformed)."""
    try:
        msg = decoder(raw, raw_topic.msgtype)
    except Exception as err:   # noqa: BLE001 -- the normal path reports the bag as broken
        raise _Fallback(f'{raw_topic.topic}: a message does not decode: {err}') from err
    try:
        return fdi_topics.decode(raw_topic.topic, msg)
    except _DECODE_ERRORS:
        return None


class _Fallback(Exception):
    """The whole bag goes through the normal path."""


def _vector_topic(raw: RawTopic, ranks: np.ndarray, decoder: Any, store: Any,
                  malformed: dict) -> list[_Events]:
    n = raw.n
    L = int(raw.lengths[0])
    if np.any(raw.lengths != L):
        raise _NoFastPath('messages of different lengths')
    if raw.msgtype not in store.fielddefs:
        raise _NoFastPath(f'type {raw.msgtype} not in the typestore')
    mat = raw.matrix()
    first = bytes(mat[0])
    leaves, mask = _layout(store, raw.msgtype, first)
    if not np.all(mat[:, mask] == mat[0, mask]):
        raise _NoFastPath('structural bytes differ between messages')
    plan = _plan(raw.topic, decoder(first, raw.msgtype))

    def col(path: str) -> np.ndarray:
        if path not in leaves:
            raise _NoFastPath(f'no field {path}')
        off, dt = leaves[path]
        size = np.dtype(dt).itemsize
        return np.ascontiguousarray(mat[:, off:off + size]).view(dt).ravel()

    sec = col('header.stamp.sec').astype(np.int64)
    nsec = col('header.stamp.nanosec').astype(np.int64)
    stamp = sec * itf.NS_PER_S + nsec
    keep = np.ones(n, dtype=bool)
    events = []
    for sub, (g, paths) in enumerate(plan):
        vals = np.stack([col(p).astype(np.float64) for p in paths], axis=1)
        if g == G_CMD:                       # command_value refuses a non-finite torque
            keep = np.isfinite(vals[:, 0])
        events.append((g, sub, vals))
    # verify against the normal decoder on a sample of messages
    rng = np.random.default_rng(n)
    check = np.unique(np.concatenate([np.arange(min(n, 8)), np.arange(max(0, n - 8), n),
                                      rng.integers(0, n, min(n, N_VERIFY))]))
    for i in check.tolist():
        want = _normal(decoder, bytes(mat[i]), raw)
        if want is None:
            if keep[i]:
                raise _NoFastPath(f'message {i} is malformed for the normal decoder')
            continue
        if not keep[i] or len(want) != len(events):
            raise _NoFastPath(f'message {i} decodes differently')
        for (g, st, vals), (g2, _sub, arr) in zip(want, events):
            if g != g2 or st != int(stamp[i]) or not _same(np.array(vals, np.float64), arr[i]):
                raise _NoFastPath(f'message {i} decodes differently')
    bad = int(n - keep.sum())
    if bad:
        for g in fdi_topics.TOPIC_GROUPS[raw.topic]:
            malformed[g] = malformed.get(g, 0) + bad
    return [(g, _Events(stamp[keep], ranks[keep], sub, vals[keep])) for g, sub, vals in events]


def _message_topic(raw: RawTopic, ranks: np.ndarray, decoder: Any,
                   malformed: dict) -> list:
    per: dict[int, tuple[list, list, list, int]] = {}
    for i, data in enumerate(raw.raw_list()):
        out = _normal(decoder, data, raw)
        if out is None:
            for g in fdi_topics.TOPIC_GROUPS[raw.topic]:
                malformed[g] = malformed.get(g, 0) + 1
            continue
        for sub, (g, st, vals) in enumerate(out):
            st_l, rk_l, v_l, _ = per.setdefault(g, ([], [], [], sub))
            st_l.append(st)
            rk_l.append(int(ranks[i]))
            v_l.append(vals)
    res = []
    for g, (st_l, rk_l, v_l, sub) in per.items():
        widths = {len(v) for v in v_l}
        if len(widths) != 1:
            raise _Fallback(f'{raw.topic}: group {GROUP_NAMES[g]} with varying value counts')
        res.append((g, _Events(np.array(st_l, np.int64), np.array(rk_l, np.int64), sub,
                               np.array(v_l, np.float64).reshape(len(v_l), -1))))
    return res


# ============================================================================== alignment
def align_sorted(period_ns: int, window: int, expected: Iterable[int],
                 events: Iterable[tuple[int, np.ndarray, np.ndarray, np.ndarray]]) -> dict:
    """What :class:`joint_fdi.comm.Aligner` releases for messages pushed in stamp order.

    ``events``: per group ``(group, stamp_ns (m,), order (m,), values (m, n_values))`` where
    ``order`` is the (strictly increasing within equal stamps, globally unique) push position
    among messages of equal stamp -- the push order is sorted by ``(stamp, order)``.  Groups
    not in ``expected`` are ignored, as :class:`joint_fdi.sources._Collector` drops them.

    On that input every slot from the first to the last is emitted; per group and slot the
    first message is the one used; nothing is out of order or delayed.  A later message of a
    slot is a ``duplicate`` if it arrives before the slot is released, else ``late``: slot k is
    releasable once all expected groups delivered for it (completion), every group missing in
    it delivered slot ``k + 2`` or later (moved on), or a message of slot ``k + window`` or newer
    arrived, and slots are released in order, so its release happens at the running maximum of
    the earliest of those positions over the slots up to k.  A slot without the
    group's message is ``missing``; a first message with a non-finite input is ``non_finite``;
    ``u`` forward-fills the last valid values (zeros before); the trace comes with the valid
    switching message.

    Returns ``k``, ``t``, ``u``, ``valid``, ``code``, ``trace`` (None if no message had one)
    and ``counts`` (the Aligner's ``summary()``).
    """
    expected = sorted(set(int(g) for g in expected))
    evs = [(int(g), np.asarray(s, np.int64), np.asarray(o, np.int64),
            np.asarray(v, np.float64)) for g, s, o, v in events]
    evs = [e for e in evs if e[0] in expected]
    counts = {GROUP_NAMES[g]: {e: 0 for e in COMM_EVENTS} for g in expected}
    if not any(len(s) for _g, s, _o, _v in evs):
        return {'k': np.zeros(0, np.int64), 't': np.zeros(0), 'u': np.zeros((0, N_IN)),
                'valid': np.zeros((0, N_GROUPS), np.uint8),
                'code': np.zeros((0, N_GROUPS), np.int8), 'trace': None, 'counts': counts}
    # global push rank: sort every event by (stamp, order)
    all_st = np.concatenate([s for _g, s, _o, _v in evs])
    all_or = np.concatenate([o for _g, s, o, _v in evs])
    perm = np.lexsort((all_or, all_st))
    rank = np.empty(len(perm), np.int64)
    rank[perm] = np.arange(len(perm))
    all_k = (all_st + period_ns // 2) // period_ns
    k0, k1 = int(all_k.min()), int(all_k.max())
    n = k1 - k0 + 1
    k_sorted = all_k[perm]                    # slots in push order (non-decreasing)
    BIG = np.int64(len(perm) + 1)
    complete = np.zeros(n, np.int64)          # push rank completing each slot (BIG: never)
    per_group = []
    start = 0
    for g, s, _o, v in evs:
        m = len(s)
        r, kk = rank[start:start + m], all_k[start:start + m]
        start += m
        o = np.argsort(r, kind='stable')
        r, kk, v = r[o], kk[o], v[o]
        firstm = np.ones(m, bool)
        firstm[1:] = kk[1:] != kk[:-1]
        per_group.append((g, r, kk, v, firstm))
    have = {g for g, *_ in per_group}
    for g in expected:
        if g not in have:
            complete[:] = BIG
    for g, r, kk, v, firstm in per_group:
        fr = np.full(n, BIG, np.int64)
        fr[kk[firstm] - k0] = r[firstm]
        np.maximum(complete, fr, out=complete)
    # first push of a message of slot >= k + window
    w = np.searchsorted(k_sorted, np.arange(k0, k1 + 1) + window, side='left').astype(np.int64)
    w[w >= len(perm)] = BIG
    # every group delivered k or moved on: the first of its push for k and its first push of a
    # slot >= k + 2 (in stamp order the former comes first where it exists)
    moved = np.zeros(n, np.int64)
    for g in expected:
        if g not in have:
            moved[:] = BIG
    for g, r, kk, v, firstm in per_group:
        ks, rs = kk[firstm], r[firstm]          # the group's slots and first push ranks (rising)
        j = np.searchsorted(ks, np.arange(k0, k1 + 1) + 2, side='left')
        on = np.where(j < len(ks), rs[np.minimum(j, len(ks) - 1)], BIG)
        on[ks - k0] = rs                         # delivered k: from its first message on
        np.maximum(moved, on, out=moved)
    release = np.maximum.accumulate(np.minimum(np.minimum(complete, w), moved))
    u = np.zeros((n, N_IN))
    valid = np.zeros((n, N_GROUPS), np.uint8)
    code = np.full((n, N_GROUPS), COMM_MISSING, np.int8)
    trace = None
    for g, r, kk, v, firstm in per_group:
        name = GROUP_NAMES[g]
        ins = list(GROUP_INPUTS[g])
        n_in = len(ins)
        dup = ~firstm
        late = dup & (r > release[kk - k0])
        counts[name]['late'] = int(late.sum())
        counts[name]['duplicate'] = int((dup & ~late).sum())
        slots = kk[firstm] - k0
        vals = v[firstm]
        fin = np.all(np.isfinite(vals[:, :n_in]), axis=1)
        counts[name]['missing'] = int(n - len(slots))
        counts[name]['non_finite'] = int((~fin).sum())
        code[slots[~fin], g] = COMM_NONFINITE
        code[slots[fin], g] = COMM_OK
        valid[slots[fin], g] = 1
        rows = np.full(n, -1, np.int64)
        rows[slots[fin]] = np.flatnonzero(fin)
        fill = np.maximum.accumulate(rows)
        held = np.vstack([np.zeros((1, n_in)), vals[:, :n_in]])   # row 0: before any valid
        u[:, ins] = held[fill + 1]
        if g == G_SW and vals.shape[1] > n_in and fin.any():
            trace = np.full((n, vals.shape[1] - n_in), np.nan)
            trace[slots[fin]] = vals[fin, n_in:]
    for g in expected:
        if g not in have:
            counts[GROUP_NAMES[g]]['missing'] = n
    k = np.arange(k0, k1 + 1, dtype=np.int64)
    return {'k': k, 't': (k * period_ns) * 1e-9, 'u': u, 'valid': valid, 'code': code,
            'trace': trace, 'counts': counts}


# ============================================================================== the fast path
class RawMessage:
    """A kept input message (``topic``, ``msgtype``, ``log_time_ns``, ``raw``; ``msg`` decoded
    on first access), standing in for :class:`joint_fdi.sources.BagMessage`."""

    __slots__ = ('topic', 'msgtype', 'log_time_ns', 'raw', '_decoder', '_msg')

    def __init__(self, topic: str, msgtype: str, log_time_ns: int, raw: bytes,
                 decoder: Any) -> None:
        self.topic, self.msgtype, self.log_time_ns, self.raw = topic, msgtype, log_time_ns, raw
        self._decoder, self._msg = decoder, None

    @property
    def msg(self) -> Any:
        if self._msg is None:
            self._msg = self._decoder(self.raw, self.msgtype)
        return self._msg


def read_graph_bag(reader: Any, in_topics: list, groups: tuple, params: Any, keep_raw: bool,
                   source: str) -> tuple[Recording, list, dict] | None:
    """``(recording, raw messages, malformed counts)`` of a graph bag, or None (normal path).

    ``groups`` as :class:`joint_fdi.sources._Collector` keeps them (GROUP_NAMES order).
    """
    LAST_INFO.clear()
    if not ENABLED:
        LAST_INFO['fallback'] = 'disabled'
        return None
    try:
        return _read(reader, in_topics, groups, params, keep_raw, source)
    except (_NoFastPath, _Fallback) as why:
        LAST_INFO['fallback'] = str(why)
        return None
    except Exception as err:   # noqa: BLE001 -- any doubt: the normal path decides
        LAST_INFO['fallback'] = f'{type(err).__name__}: {err}'
        return None


def _read(reader, in_topics, groups, params, keep_raw, source):
    raws = read_raw(reader, in_topics)
    decoder = reader._registered_decoder()
    store = decoder.store
    # bag order of all messages: (log time, chunk offset, offset in the chunk)
    tops = [raws[t] for t in in_topics]
    log = np.concatenate([r.log_ns for r in tops]) if tops else np.zeros(0, np.int64)
    key = np.concatenate([r.key for r in tops]) if tops else np.zeros((0, 2), np.int64)
    perm = np.lexsort((key[:, 1], key[:, 0], log))
    ranks = np.empty(len(perm), np.int64)
    ranks[perm] = np.arange(len(perm))
    malformed: dict[str, int] = {}
    events = []
    start = 0
    for r in tops:
        rk = ranks[start:start + r.n]
        start += r.n
        for g, ev in _decode_topic(r, rk, decoder, store, malformed, LAST_INFO):
            LAST_INFO.setdefault(r.topic, 'vector')
            # push order within a stamp: bag order, then the decode list
            events.append((g, ev.stamp, ev.rank * 2 + ev.sub, ev.values))
    probe = Aligner(period_s=params.processing.sample_period_s,
                    window_s=params.processing.align_window_s, expected=groups)
    exp = sorted(probe.expected)
    for g, _s, _o, v in events:
        if g == G_SW:
            extra = v.shape[1] - 3
            if extra < 0 or extra % 3:
                raise _Fallback('switching values of a bad width')
        elif v.shape[1] != len(GROUP_INPUTS[g]):
            raise _Fallback(f'group {GROUP_NAMES[g]} of a bad width')
    out = align_sorted(probe.period_ns, probe.window, exp, events)
    rec = Recording(t=out['t'], u=out['u'], valid=out['valid'], groups=groups, source=source,
                    comm=out['counts'], comm_code=out['code'],
                    extra={'stamp_ns': out['k'] * probe.period_ns}, trace=out['trace'])
    raw_msgs: list = []
    if keep_raw:
        items = []
        for r in tops:
            items.extend(zip(r.raw_list(), r.log_ns.tolist(), [r] * r.n))
        order = np.empty(len(perm), np.int64)
        order[ranks] = np.arange(len(perm))          # order[rank] = item index
        raw_msgs = [RawMessage(items[i][2].topic, items[i][2].msgtype, items[i][1],
                               items[i][0], decoder) for i in order.tolist()]
    return rec, raw_msgs, malformed


__all__ = ['ENABLED', 'LAST_INFO', 'RawMessage', 'RawTopic', 'align_sorted', 'read_graph_bag',
           'read_raw']
