"""Where the fields of one CDR message lie: leaf offsets and the structural bytes.

:func:`cdr_layout` walks the little-endian CDR bytes of one message along its definition in a
rosbags typestore.  The vectorized graph-bag path (:mod:`joint_fdi.io.fast_bag`) then reads
every message of a topic whose structural bytes equal the first one's at those offsets.
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ['LayoutError', 'cdr_layout']

#: CDR primitive -> numpy dtype (little-endian)
PRIMITIVES = {'bool': '<u1', 'byte': '<u1', 'char': '<u1', 'int8': '<i1', 'uint8': '<u1',
              'int16': '<i2', 'uint16': '<u2', 'int32': '<i4', 'uint32': '<u4',
              'int64': '<i8', 'uint64': '<u8', 'float32': '<f4', 'float64': '<f8'}
# rosbags' field node types
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4
_HEADER = 4                      # the CDR encapsulation header


class LayoutError(ValueError):
    """The message's layout is not one the vectorized path covers."""


def _align(pos: int, size: int) -> int:
    return pos + (-pos) % size


class _Walker:
    """One walk over a message's CDR bytes, collecting leaves and the structural mask."""

    def __init__(self, store: Any, raw: bytes) -> None:
        self.store = store
        self.raw = raw
        self.size = len(raw)
        self.leaves: dict[str, tuple[int, str]] = {}
        self.mask = np.zeros(self.size, dtype=bool)
        self.mask[:2] = True                       # the encapsulation kind

    def need(self, end: int) -> None:
        if _HEADER + end > self.size:
            raise LayoutError('layout runs past the message')

    def _u32(self, pos: int) -> int:
        self.need(pos + 4)
        return int.from_bytes(self.raw[_HEADER + pos:_HEADER + pos + 4], 'little')

    def _structural(self, start: int, end: int) -> None:
        self.mask[_HEADER + start:_HEADER + end] = True

    def _base(self, typ: str, path: str, pos: int) -> int:
        if typ == 'string':
            pos = _align(pos, 4)
            end = pos + 4 + self._u32(pos)
            self.need(end)
            self._structural(pos, end)
            return end
        if typ not in PRIMITIVES:
            raise LayoutError(f'field type {typ!r}')
        size = np.dtype(PRIMITIVES[typ]).itemsize
        pos = _align(pos, size)
        self.need(pos + size)
        self.leaves[path] = (_HEADER + pos, PRIMITIVES[typ])
        return pos + size

    def _sequence_length(self, pos: int) -> tuple[int, int]:
        pos = _align(pos, 4)
        count = self._u32(pos)
        self._structural(pos, pos + 4)
        if count > self.size:
            raise LayoutError('sequence longer than the message')
        return count, pos + 4

    def node(self, nodetype: int, desc: Any, path: str, pos: int) -> int:
        if nodetype == _BASE:
            return self._base(desc[0], path, pos)
        if nodetype == _NAME:
            return self.walk(desc, path + '.', pos)
        if nodetype not in (_ARRAY, _SEQUENCE):
            raise LayoutError(f'node type {nodetype!r}')
        (sub_type, sub_desc), count = desc
        if nodetype == _SEQUENCE:
            count, pos = self._sequence_length(pos)
        for i in range(count):
            pos = self.node(sub_type, sub_desc, f'{path}[{i}]', pos)
        return pos

    def walk(self, msgtype: str, prefix: str, pos: int) -> int:
        _consts, fields = self.store.fielddefs[msgtype]
        for name, (nodetype, desc) in fields:
            pos = self.node(int(nodetype), desc, prefix + name, pos)
        return pos


def cdr_layout(store: Any, msgtype: str, raw: bytes) -> tuple[dict, np.ndarray]:
    """``({leaf path: (offset in raw, dtype)}, structural mask)`` of one message's CDR bytes.

    Structural bytes fix the layout: the encapsulation kind, string lengths and contents,
    sequence lengths.  Numeric fields and padding (serializers leave it uninitialized) are not.
    Leaf paths read like ``header.stamp.sec``, ``position[0]``, ``vector.x``.  Raises
    :class:`LayoutError` for big-endian CDR, a message without a header stamp, or bytes that
    do not follow the definition.
    """
    if len(raw) < _HEADER or raw[:2] != b'\x00\x01':
        raise LayoutError('not little-endian CDR')
    walker = _Walker(store, raw)
    walker.need(walker.walk(msgtype, '', 0))
    root = 'header.stamp.'
    if root + 'sec' not in walker.leaves or root + 'nanosec' not in walker.leaves:
        raise LayoutError('no header stamp')
    return {k.rstrip('.'): v for k, v in walker.leaves.items()}, walker.mask
