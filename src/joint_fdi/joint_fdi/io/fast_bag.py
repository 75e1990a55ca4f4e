"""Vectorized fast path for graph bags: raw MCAP messages -> numpy -> aligned Recording.

:func:`joint_fdi.io.sources.load_recording` on a graph bag spends ~25 us of Python per message
(CDR decoding, :func:`joint_fdi.online.topic_decoding.decode`,
:class:`joint_fdi.core.alignment.Aligner`).  For a *complete, indexed* MCAP file this module
does the same in numpy and gives a bit-identical :class:`joint_fdi.core.recording.Recording`:

1. **Raw read** (:func:`read_raw`): through the bag reader's raw-chunk API
   (:meth:`joint_msgs_py.bag.BagReader.raw_chunks`, chunks CRC-checked like every read) the
   message index entries give every message's offset in its chunk (16-byte entries, read with
   ``np.frombuffer``); the message records' headers are checked against them, and the bag's
   statistics must count the same number of messages per channel.  The bag order is the one of
   :meth:`joint_msgs_py.bag.BagReader.messages` (log time, chunk offset, position in the chunk).
2. **Vectorized decoding** (:func:`_decode_topic`): a topic whose messages all have one byte
   length L and identical *structural* bytes (encapsulation header, string contents, sequence
   lengths, padding -- everything but the numeric fields, found by
   :func:`joint_fdi.io.cdr_layout.cdr_layout` along the bag's own message definition) has one
   layout; its stamps and values are read from the ``(n, L)`` byte matrix at fixed offsets.
   The offsets are then checked: a sample of messages (first, last, random) is decoded the
   normal way (rosbags CDR + ``topics.decode``) and must give exactly the same events.  Any
   other topic is decoded message by message (the normal path, per topic).
3. **Alignment** (:func:`joint_fdi.io.fast_align.align_sorted`): on stamp-sorted input the
   Aligner reduces to a join by slot, computed with array operations (see its docstring).
   Messages after the recording's end (a cut bag: :func:`joint_fdi.io.fast_align.end_slot`)
   are left out first, as the normal path does: the end of a recording is not a
   communication loss.

Whenever something is not as expected (not a complete indexed MCAP, a CRC or index mismatch, a
message that does not decode, a verification mismatch) :func:`read_graph_bag` returns ``None``
and the caller uses the normal path, which also reports the problem.

``ENABLED = False`` switches the fast path off (tests compare both).
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from joint_fdi.core.alignment import Aligner
from joint_fdi.core.recording import Recording
from joint_fdi.core.signals import (
    G_CMD, G_I, G_IQ, G_Q, G_SW, G_THM, G_TJ, G_UDC, GROUP_INPUTS, GROUP_NAMES,
)
from joint_fdi.io.cdr_layout import LayoutError, cdr_layout
from joint_fdi.io.fast_align import align_sorted, trim_to_end
from joint_fdi.online import topic_decoding as fdi_topics
from joint_msgs_py import interface as itf
from joint_msgs_py.bag import MESSAGE_DATA_OFFSET, BagError, BagReader, RawChunk

__all__ = ['ENABLED', 'LAST_INFO', 'RawMessage', 'RawTopic', 'read_graph_bag', 'read_raw']

#: module switch: False forces the normal (per-message) path
ENABLED = True
#: messages per topic checked against the normal decoder (plus the first and last ones)
N_VERIFY = 24
#: what the last :func:`read_graph_bag` did (per topic 'vector' or 'per-message: why', or
#: 'fallback' with the reason) -- for tests and diagnostics
LAST_INFO: dict = {}

_OP_MESSAGE = 0x05
_MESSAGE_HEAD_BYTES = MESSAGE_DATA_OFFSET - 9     # channel, sequence, log and publish time
_DECODE_ERRORS = (itf.InterfaceError, AttributeError, TypeError, ValueError, IndexError,
                  OverflowError)


class _NoFastPath(Exception):
    """The fast path does not apply (to a topic, or to the bag); the normal path reads it."""


class _Fallback(Exception):
    """The whole bag goes through the normal path."""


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
        """Number of messages."""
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
        """The message bytes, one ``bytes`` per message."""
        out: list[bytes] = []
        for _ci, offs, buf in self.chunks:
            mv = memoryview(buf)
            lens = self.lengths[len(out):len(out) + len(offs)]
            out.extend(bytes(mv[o:o + n]) for o, n in zip(offs.tolist(), lens.tolist()))
        return out


def _u64(buf: np.ndarray, offs: np.ndarray) -> np.ndarray:
    b = buf[offs[:, None] + np.arange(8)]
    return np.ascontiguousarray(b).view('<u8').ravel().astype(np.int64)


def _indexed_messages(chunk: RawChunk, cid: int) -> tuple | None:
    """``(record offsets, log times, data lengths)`` of channel ``cid`` in ``chunk``, by offset.

    The message index entries are checked against the message records they point at.
    """
    ent = np.frombuffer(chunk.message_indexes[cid], '<u8').reshape(-1, 2).astype(np.int64)
    if ent.shape[0] == 0:
        return None
    size = len(chunk.data)
    buf = np.frombuffer(chunk.data, np.uint8)
    offs = ent[:, 1]
    if offs.min() < 0 or offs.max() + MESSAGE_DATA_OFFSET > size:
        raise _NoFastPath('message index offset outside the chunk')
    if not np.all(buf[offs] == _OP_MESSAGE):
        raise _NoFastPath('message index does not point at messages')
    rec_len = _u64(buf, offs + 1)
    chan = buf[offs + 9].astype(np.int64) | (buf[offs + 10].astype(np.int64) << 8)
    log = _u64(buf, offs + 15)
    if (np.any(chan != cid) or np.any(log != ent[:, 0]) or np.any(rec_len < _MESSAGE_HEAD_BYTES)
            or np.any(offs + 9 + rec_len > size)):
        raise _NoFastPath('message index disagrees with the messages')
    if log.min() < chunk.info.message_start_time_ns:
        raise _NoFastPath('chunk start time after one of its messages')
    order = np.argsort(offs, kind='stable')
    return offs[order], log[order], rec_len[order] - _MESSAGE_HEAD_BYTES


def _raw_topic(topic: str, msgtype: str, parts: list) -> RawTopic:
    """The RawTopic of its per-chunk parts.

    A part is ``(chunk index, chunk offset, record offsets, log times, lengths, chunk bytes)``.
    """
    if not parts:
        return RawTopic(topic, msgtype, np.zeros(0, np.int64), np.zeros((0, 2), np.int64),
                        np.zeros(0, np.int64), [])
    log = np.concatenate([p[3] for p in parts])
    key = np.concatenate([np.stack([np.full(len(p[2]), p[1], np.int64), p[2]], axis=1)
                          for p in parts])
    lens = np.concatenate([p[4] for p in parts])
    return RawTopic(topic, msgtype, log, key, lens,
                    [(p[0], p[2] + MESSAGE_DATA_OFFSET, p[5]) for p in parts])


def read_raw(reader: BagReader, topics: Iterable[str]) -> dict[str, RawTopic]:
    """Raw messages of ``topics`` of a complete indexed MCAP (``reader.indexed``)."""
    if not reader.indexed:
        raise _NoFastPath(f'bag read in mode {reader.mode!r}')
    topics = list(topics)
    by_topic = {ch.topic: cid for cid, ch in reader.channels.items()}
    wanted = {by_topic[t]: t for t in topics}
    if len(wanted) != len(set(topics)) or len(by_topic) != len(reader.channels):
        raise _NoFastPath('a topic on several channels')
    if not reader.message_counts:
        raise _NoFastPath('no statistics')
    per: dict[int, list] = {cid: [] for cid in wanted}
    for j, chunk in enumerate(reader.raw_chunks(wanted, message_indexes=True)):
        for cid in chunk.message_indexes:
            found = _indexed_messages(chunk, cid)
            if found is not None:
                per[cid].append((j, chunk.info.offset, *found, chunk.data))
    out: dict[str, RawTopic] = {}
    for cid, parts in per.items():
        topic = wanted[cid]
        n = sum(len(p[2]) for p in parts)
        if n != reader.message_counts.get(cid, 0):
            raise _NoFastPath(f'{topic}: the index lists {n} messages, the statistics '
                              f'{reader.message_counts.get(cid, 0)}')
        out[topic] = _raw_topic(topic, reader.topics[topic], parts)
    return out


# ============================================================================== decoding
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
    if raw.n == 0:
        return []
    try:
        return _vector_topic(raw, ranks, decoder, store, malformed)
    except (_NoFastPath, LayoutError) as why:
        info[raw.topic] = f'per-message: {why}'
    return _message_topic(raw, ranks, decoder, malformed)


def _normal(decoder: Any, raw: bytes, raw_topic: RawTopic) -> list | None:
    """``topics.decode`` of one message as the normal path does it (None: malformed)."""
    try:
        msg = decoder(raw, raw_topic.msgtype)
    except Exception as err:   # any error: the normal path reports the bag as broken
        raise _Fallback(f'{raw_topic.topic}: a message does not decode: {err}') from err
    try:
        return fdi_topics.decode(raw_topic.topic, msg)
    except _DECODE_ERRORS:
        return None


def _uniform_matrix(raw: RawTopic, store: Any) -> tuple[np.ndarray, dict]:
    """The ``(n, L)`` message bytes and the leaf offsets, if all messages share one layout."""
    L = int(raw.lengths[0])
    if np.any(raw.lengths != L):
        raise _NoFastPath('messages of different lengths')
    if raw.msgtype not in store.fielddefs:
        raise _NoFastPath(f'type {raw.msgtype} not in the typestore')
    mat = raw.matrix()
    leaves, mask = cdr_layout(store, raw.msgtype, bytes(mat[0]))
    if not np.all(mat[:, mask] == mat[0, mask]):
        raise _NoFastPath('structural bytes differ between messages')
    return mat, leaves


def _column(mat: np.ndarray, leaves: dict, path: str) -> np.ndarray:
    """Values of leaf ``path`` of every message (its dtype)."""
    if path not in leaves:
        raise _NoFastPath(f'no field {path}')
    off, dt = leaves[path]
    size = np.dtype(dt).itemsize
    return np.ascontiguousarray(mat[:, off:off + size]).view(dt).ravel()


def _verify(raw: RawTopic, decoder: Any, mat: np.ndarray, stamp: np.ndarray, keep: np.ndarray,
            events: list) -> None:
    """Raise unless a sample of messages decodes the normal way to exactly ``events``."""
    n = raw.n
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


def _vector_topic(raw: RawTopic, ranks: np.ndarray, decoder: Any, store: Any,
                  malformed: dict) -> list[_Events]:
    mat, leaves = _uniform_matrix(raw, store)
    plan = _plan(raw.topic, decoder(bytes(mat[0]), raw.msgtype))
    sec = _column(mat, leaves, 'header.stamp.sec').astype(np.int64)
    nsec = _column(mat, leaves, 'header.stamp.nanosec').astype(np.int64)
    stamp = sec * itf.NS_PER_S + nsec
    keep = np.ones(raw.n, dtype=bool)
    events = []
    for sub, (g, paths) in enumerate(plan):
        vals = np.stack([_column(mat, leaves, p).astype(np.float64) for p in paths], axis=1)
        if g == G_CMD:                       # command_value refuses a non-finite torque
            keep = np.isfinite(vals[:, 0])
        events.append((g, sub, vals))
    _verify(raw, decoder, mat, stamp, keep, events)
    bad = int(raw.n - keep.sum())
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


# ============================================================================== the fast path
class RawMessage:
    """A kept input message, standing in for :class:`joint_msgs_py.bag.BagMessage`.

    ``topic``, ``msgtype``, ``log_time_ns``, ``raw``; ``msg`` is decoded on first access.
    """

    __slots__ = ('topic', 'msgtype', 'log_time_ns', 'raw', '_decoder', '_msg')

    def __init__(self, topic: str, msgtype: str, log_time_ns: int, raw: bytes,
                 decoder: Any) -> None:
        self.topic, self.msgtype, self.log_time_ns, self.raw = topic, msgtype, log_time_ns, raw
        self._decoder, self._msg = decoder, None

    @property
    def msg(self) -> Any:
        """The decoded message."""
        if self._msg is None:
            self._msg = self._decoder(self.raw, self.msgtype)
        return self._msg


def read_graph_bag(reader: BagReader, in_topics: list, groups: tuple, params: Any,
                   keep_raw: bool, source: str) -> tuple[Recording, list, dict] | None:
    """``(recording, raw messages, malformed counts)`` of a graph bag, or None (normal path).

    ``groups`` as :class:`joint_fdi.io.sources._Collector` keeps them (GROUP_NAMES order).
    """
    LAST_INFO.clear()
    if not ENABLED:
        LAST_INFO['fallback'] = 'disabled'
        return None
    try:
        return _read(reader, in_topics, groups, params, keep_raw, source)
    except (_NoFastPath, _Fallback, BagError) as why:
        LAST_INFO['fallback'] = str(why)
        return None
    except Exception as err:   # any doubt: the normal path decides
        LAST_INFO['fallback'] = f'{type(err).__name__}: {err}'
        return None


def _bag_ranks(tops: list[RawTopic]) -> np.ndarray:
    """Rank of every message (topics concatenated) in bag order: log time, chunk, offset."""
    log = np.concatenate([r.log_ns for r in tops]) if tops else np.zeros(0, np.int64)
    key = np.concatenate([r.key for r in tops]) if tops else np.zeros((0, 2), np.int64)
    perm = np.lexsort((key[:, 1], key[:, 0], log))
    ranks = np.empty(len(perm), np.int64)
    ranks[perm] = np.arange(len(perm))
    return ranks


def _events(tops: list[RawTopic], ranks: np.ndarray, decoder: Any, malformed: dict) -> list:
    """``(group, stamps, push order, values)`` of every topic, for :func:`align_sorted`."""
    events = []
    start = 0
    for r in tops:
        rk = ranks[start:start + r.n]
        start += r.n
        for g, ev in _decode_topic(r, rk, decoder, decoder.store, malformed, LAST_INFO):
            LAST_INFO.setdefault(r.topic, 'vector')
            # push order within a stamp: bag order, then the decode list
            events.append((g, ev.stamp, ev.rank * 2 + ev.sub, ev.values))
    for g, _s, _o, v in events:
        if g == G_SW:
            extra = v.shape[1] - 3
            if extra < 0 or extra % 3:
                raise _Fallback('switching values of a bad width')
        elif v.shape[1] != len(GROUP_INPUTS[g]):
            raise _Fallback(f'group {GROUP_NAMES[g]} of a bad width')
    return events


def _raw_messages(tops: list[RawTopic], ranks: np.ndarray, decoder: Any) -> list[RawMessage]:
    """The input messages in bag order, their ``msg`` decoded on access."""
    items = []
    for r in tops:
        items.extend(zip(r.raw_list(), r.log_ns.tolist(), [r] * r.n))
    order = np.empty(len(ranks), np.int64)
    order[ranks] = np.arange(len(ranks))          # order[rank] = item index
    return [RawMessage(items[i][2].topic, items[i][2].msgtype, items[i][1], items[i][0],
                       decoder) for i in order.tolist()]


def _read(reader: BagReader, in_topics: list, groups: tuple, params: Any, keep_raw: bool,
          source: str) -> tuple[Recording, list, dict]:
    raws = read_raw(reader, in_topics)
    decoder = reader.decoder()
    tops = [raws[t] for t in in_topics]
    ranks = _bag_ranks(tops)
    malformed: dict[str, int] = {}
    events = _events(tops, ranks, decoder, malformed)
    probe = Aligner(period_s=params.processing.sample_period_s,
                    window_s=params.processing.align_window_s, expected=groups)
    # the recording's end (a cut bag) is not a communication loss
    events = trim_to_end(probe.period_ns, probe.window, probe.expected, events)
    out = align_sorted(probe.period_ns, probe.window, sorted(probe.expected), events)
    rec = Recording(t=out['t'], u=out['u'], valid=out['valid'], groups=groups, source=source,
                    comm=out['counts'], comm_code=out['code'],
                    extra={'stamp_ns': out['k'] * probe.period_ns}, trace=out['trace'])
    return rec, _raw_messages(tops, ranks, decoder) if keep_raw else [], malformed
