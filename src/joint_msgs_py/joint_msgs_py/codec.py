"""CDR bytes <-> the graph's hot messages without rclpy's Python message objects.

At 1 kHz a Python node spends most of its time moving messages: building an rclpy message and
serializing it, or taking one typed (CDR -> Python object), costs several times what the
numba kernels cost per period.  This module writes and reads the plain CDR (XCDR1, the
encapsulation rmw_fastrtps uses) of the five message types the graph sends per sample,

- ``sensor_msgs/JointState`` (joint states, named vectors, commands, residual vectors),
- ``geometry_msgs/Vector3Stamped`` (line currents),
- ``sensor_msgs/BatteryState`` (bus voltage),
- ``std_msgs/Header`` (the sensor-bus frame),
- ``rosgraph_msgs/Clock``,

with ``struct`` and numpy: a :class:`Template` serializes a message once and then only patches
the stamp and the value arrays in place (the names, frame ids and sizes stay), and
:func:`decode` turns received bytes (a ``raw=True`` subscription) into a light *view* with the
field names of the message class (``view.header.stamp.sec``, ``view.name``, ``view.position``,
``view.vector.x``, ``view.voltage``, ...), so that every conversion of
:mod:`joint_msgs_py.conversions` reads a view as it reads the message.  The wire types stay the
common_interfaces types; a reader with rclpy, rosbags or a bag viewer sees no difference.

Byte equality: the bytes of :meth:`Template.encode` equal ``rclpy.serialization.
serialize_message`` of the same message on every byte CDR defines.  CDR leaves the alignment
padding undefined and rmw_fastrtps leaves it (and a few bytes past the end, from its size
estimate) uninitialised; the codec writes zero padding and ends at the message's last byte.
``test_codec.py`` checks both, for every topic that uses the codec, and the round trips.

Pure Python + numpy: no rclpy import (the cores and the bag tools may use it).
"""
from __future__ import annotations

from collections.abc import Sequence
import math
import struct

import numpy as np

from joint_msgs_py.conversions import InterfaceError, frame_text
from joint_msgs_py.names import (
    FRAME_ID, JOINT_LINK, JOINT_MOTOR, NS_PER_S, TOPIC_BUS_VOLTAGE, TOPIC_JOINT_TORQUE,
    TOPIC_LINE_CURRENTS, TOPIC_LINK_ENCODER, TOPIC_MOTOR_ENCODER,
)

#: the 4-byte encapsulation headers: CDR big-endian, CDR little-endian
_CDR_BE, _CDR_LE = b'\x00\x00\x00\x00', b'\x00\x01\x00\x00'
#: the types this codec writes and reads
CODEC_TYPES = ('sensor_msgs/msg/JointState', 'geometry_msgs/msg/Vector3Stamped',
               'sensor_msgs/msg/BatteryState', 'std_msgs/msg/Header', 'rosgraph_msgs/msg/Clock')
#: how many JointState layouts (names + array sizes) a decoder remembers
LAYOUT_CACHE = 16


# ----------------------------------------------------------------------------- views
class Stamp:
    """``builtin_interfaces/Time`` of a view."""

    __slots__ = ('sec', 'nanosec')

    def __init__(self, sec: int, nanosec: int) -> None:
        self.sec = sec
        self.nanosec = nanosec


class HeaderView:
    """``std_msgs/Header`` of a view: ``stamp`` and ``frame_id``."""

    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp: Stamp, frame_id: str) -> None:
        self.stamp = stamp
        self.frame_id = frame_id


class JointStateView:
    """``sensor_msgs/JointState`` as decoded.

    ``name`` is a tuple; the arrays are float64 tuples or, long ones, numpy arrays.
    """

    __slots__ = ('header', 'name', 'position', 'velocity', 'effort')

    def __init__(self, header, name, position, velocity, effort) -> None:
        self.header = header
        self.name = name
        self.position = position
        self.velocity = velocity
        self.effort = effort


class Vector3View:
    """``geometry_msgs/Vector3``."""

    __slots__ = ('x', 'y', 'z')

    def __init__(self, x: float, y: float, z: float) -> None:
        self.x, self.y, self.z = x, y, z


class Vector3StampedView:
    """``geometry_msgs/Vector3Stamped``."""

    __slots__ = ('header', 'vector')

    def __init__(self, header, vector) -> None:
        self.header = header
        self.vector = vector


class BatteryStateView:
    """``sensor_msgs/BatteryState``: the header and the float fields the graph uses."""

    __slots__ = ('header', 'voltage', 'temperature', 'current', 'charge', 'capacity',
                 'design_capacity', 'percentage', 'present')

    def __init__(self, header, values: tuple, present: bool) -> None:
        self.header = header
        (self.voltage, self.temperature, self.current, self.charge, self.capacity,
         self.design_capacity, self.percentage) = values
        self.present = present


class ClockView:
    """``rosgraph_msgs/Clock``."""

    __slots__ = ('clock',)

    def __init__(self, clock: Stamp) -> None:
        self.clock = clock


# ----------------------------------------------------------------------------- reading
class _Reader:
    """Sequential CDR reader; alignment is relative to the payload (after the 4-byte header)."""

    __slots__ = ('data', 'pos', 'e', 'n')

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1) or data[2:4] != b'\x00\x00':
            raise InterfaceError(f'not a plain CDR message ({len(data)} bytes, header '
                                 f'{bytes(data[:4]).hex()})')
        self.data = data
        self.pos = 4
        self.e = '<' if data[1] == 1 else '>'
        self.n = len(data)

    def align(self, size: int) -> None:
        rem = (self.pos - 4) % size
        if rem:
            self.pos += size - rem

    def unpack(self, fmt: str, size: int, align: int) -> tuple:
        self.align(align)
        end = self.pos + size
        if end > self.n:
            raise InterfaceError(f'CDR message truncated at byte {self.pos} of {self.n}')
        out = struct.unpack_from(self.e + fmt, self.data, self.pos)
        self.pos = end
        return out

    def u32(self) -> int:
        return self.unpack('I', 4, 4)[0]

    def string(self) -> str:
        n = self.u32()
        end = self.pos + n
        if n == 0 or end > self.n:
            raise InterfaceError(f'CDR string of {n} bytes at byte {self.pos} of {self.n}')
        raw = bytes(self.data[self.pos:end - 1])
        self.pos = end
        try:
            return raw.decode()
        except UnicodeDecodeError as err:
            raise InterfaceError(f'CDR string is not UTF-8: {err}') from None

    def count(self, item_size: int) -> int:
        n = self.u32()
        if n * item_size > self.n - self.pos:
            raise InterfaceError(f'CDR sequence of {n} items does not fit the message')
        return n

    def doubles(self, n: int) -> tuple:
        return self.unpack(f'{n}d', 8 * n, 8) if n else ()

    def header(self) -> HeaderView:
        sec, nsec = self.unpack('iI', 8, 4)
        return HeaderView(Stamp(sec, nsec), self.string())


class _Layout:
    """Where a JointState's arrays lie, for messages with the same names and sizes."""

    __slots__ = ('prefix', 'end', 'frame_id', 'name', 'counts', 'offsets', 'checks', 'fmt',
                 'little')

    def __init__(self, data: bytes, prefix_end: int, frame_id: str, name: tuple, counts,
                 offsets) -> None:
        self.prefix = bytes(data[12:prefix_end])    # frame id and names (the payload from 8)
        self.end = prefix_end
        self.frame_id = frame_id
        self.name = name
        self.counts = counts
        self.offsets = offsets      # (count offset, data offset) per array
        self.checks = tuple((o[0], bytes(data[o[0]:o[0] + 4])) for o in offsets)
        self.little = data[1] == 1
        self.fmt = tuple(('<' if self.little else '>') + f'{n}d' for n in counts)


class JointStateDecoder:
    """Decode JointState bytes; remembers the layouts it has seen (names, sizes).

    A message whose frame id, names and array sizes equal a remembered layout is read at its
    offsets (the names are not parsed again, and ``view.name`` is the same tuple object);
    any other is parsed field by field.
    """

    #: arrays longer than this come back as numpy arrays (shorter: tuples, faster to index)
    ARRAY_MIN = 8

    def __init__(self) -> None:
        self._layouts: dict[int, list[_Layout]] = {}

    def __call__(self, data: bytes) -> JointStateView:
        for lay in self._layouts.get(len(data), ()):
            c0, c1, c2 = lay.checks
            if (data[1] == 1) == lay.little and data[12:lay.end] == lay.prefix and \
                    data[c0[0]:c0[0] + 4] == c0[1] and data[c1[0]:c1[0] + 4] == c1[1] and \
                    data[c2[0]:c2[0] + 4] == c2[1]:
                sec, nsec = struct.unpack_from(lay.fmt[0][0] + 'iI', data, 4)
                f, n, o = lay.fmt, lay.counts, lay.offsets
                return JointStateView(HeaderView(Stamp(sec, nsec), lay.frame_id), lay.name,
                                      self._array(data, f[0], n[0], o[0][1]),
                                      self._array(data, f[1], n[1], o[1][1]),
                                      self._array(data, f[2], n[2], o[2][1]))
        try:
            return self._parse(data)
        except struct.error as err:
            raise InterfaceError(f'malformed JointState: {err}') from None

    def _array(self, data: bytes, fmt: str, n: int, offset: int):
        if n >= self.ARRAY_MIN:
            return np.frombuffer(data, dtype=fmt[0] + 'f8', count=n, offset=offset).astype(
                np.float64)
        return struct.unpack_from(fmt, data, offset) if n else ()

    def _parse(self, data: bytes) -> JointStateView:
        r = _Reader(data)
        header = r.header()
        name = tuple(r.string() for _ in range(r.count(5)))
        counts, offsets, arrays = [], [], []
        prefix_end = r.pos
        for _ in range(3):
            count_at = _aligned(r.pos, 4)
            n = r.count(8)
            data_at = _aligned(r.pos, 8) if n else r.pos
            counts.append(n)
            offsets.append((count_at, data_at))
            arrays.append(r.doubles(n))
        lay = _Layout(data, prefix_end, header.frame_id, name, tuple(counts), tuple(offsets))
        bucket = self._layouts.setdefault(len(data), [])
        if sum(len(b) for b in self._layouts.values()) < LAYOUT_CACHE:
            bucket.append(lay)
        return JointStateView(header, name, *(
            self._array(data, f, n, o[1]) for f, n, o in zip(lay.fmt, counts, offsets)))


def _aligned(pos: int, size: int) -> int:
    rem = (pos - 4) % size
    return pos + (size - rem if rem else 0)


def decode_vector3_stamped(data: bytes) -> Vector3StampedView:
    """Vector3Stamped bytes -> view."""
    r = _Reader(data)
    header = r.header()
    return Vector3StampedView(header, Vector3View(*r.unpack('3d', 24, 8)))


def decode_battery_state(data: bytes) -> BatteryStateView:
    """BatteryState bytes -> view of its header, float fields and ``present``."""
    r = _Reader(data)
    header = r.header()
    values = r.unpack('7f', 28, 4)
    _status, _health, _tech, present = r.unpack('4B', 4, 1)
    return BatteryStateView(header, values, bool(present))


def decode_header(data: bytes) -> HeaderView:
    """Header bytes -> view."""
    return _Reader(data).header()


def decode_clock(data: bytes) -> ClockView:
    """Clock bytes -> view."""
    sec, nsec = _Reader(data).unpack('iI', 8, 4)
    return ClockView(Stamp(sec, nsec))


class Decoders:
    """One decoder per message type (``decode(type_string, data)``), with JointState layouts."""

    def __init__(self) -> None:
        self.joint_state = JointStateDecoder()
        self._by_type = {
            'sensor_msgs/msg/JointState': self.joint_state,
            'geometry_msgs/msg/Vector3Stamped': decode_vector3_stamped,
            'sensor_msgs/msg/BatteryState': decode_battery_state,
            'std_msgs/msg/Header': decode_header,
            'rosgraph_msgs/msg/Clock': decode_clock,
        }

    def for_type(self, type_string: str):
        """The decoding function of ``type_string`` (KeyError: not a codec type)."""
        return self._by_type[type_string]

    def decode(self, type_string: str, data: bytes):
        """``data`` of a ``type_string`` message -> its view (InterfaceError: malformed)."""
        try:
            fn = self._by_type[type_string]
        except KeyError:
            raise InterfaceError(f'{type_string} is not a codec type (known: '
                                 f'{", ".join(CODEC_TYPES)})') from None
        try:
            return fn(data)
        except struct.error as err:
            raise InterfaceError(f'malformed {type_string}: {err}') from None


# ----------------------------------------------------------------------------- writing
class _Writer:
    """Little-endian CDR writer with zero padding."""

    def __init__(self) -> None:
        self.buf = bytearray(_CDR_LE)
        self.padding: list[tuple[int, int]] = []     # [start, end) of each alignment gap

    def align(self, size: int) -> None:
        rem = (len(self.buf) - 4) % size
        if rem:
            self.padding.append((len(self.buf), len(self.buf) + size - rem))
            self.buf += bytes(size - rem)

    def pack(self, fmt: str, align: int, *values) -> int:
        self.align(align)
        at = len(self.buf)
        self.buf += struct.pack('<' + fmt, *values)
        return at

    def string(self, s: str) -> None:
        raw = s.encode() + b'\x00'
        self.pack('I', 4, len(raw))
        self.buf += raw

    def doubles(self, values) -> int:
        """A sequence<float64>; returns the offset of its data (of where it would be if empty)."""
        vals = [float(v) for v in values]
        self.pack('I', 4, len(vals))
        if not vals:
            return len(self.buf)
        return self.pack(f'{len(vals)}d', 8, *vals)

    def header(self, t_ns: int, frame_id: str) -> None:
        self.pack('iI', 4, *_sec_nsec(t_ns))
        self.string(frame_id)


def _sec_nsec(t_ns: int) -> tuple[int, int]:
    if t_ns < 0:
        raise InterfaceError(f'stamp must be >= 0 ns, got {t_ns}')
    return int(t_ns // NS_PER_S), int(t_ns % NS_PER_S)


class Template:
    """A message serialized once; :meth:`encode` patches its stamp and value arrays.

    Built by the ``*_template`` functions below.  ``arrays`` maps a field name to a writable
    float64 numpy view on the message bytes; :meth:`encode` writes the given fields there and
    returns the bytes to publish (``publisher.publish(bytes)``).
    """

    #: arrays at least this long are written through a numpy view, shorter ones with struct
    VIEW_MIN = 8

    def __init__(self, type_string: str, buf: bytearray, stamp_at: int,
                 arrays: dict[str, tuple[int, int]], padding=()) -> None:
        self.type_string = type_string
        #: ``[start, end)`` of the alignment padding (zero here; undefined in CDR)
        self.padding = tuple(padding)
        self._buf = buf
        self._stamp_at = stamp_at
        self.arrays = {k: np.frombuffer(buf, dtype='<f8', count=n, offset=o)
                       for k, (o, n) in arrays.items()}
        self._slots = {k: (o, n, f'<{n}d', n >= self.VIEW_MIN) for k, (o, n) in arrays.items()}

    def encode(self, t_ns: int, **values) -> bytes:
        """The message stamped ``t_ns`` with ``values`` (field -> array) written in."""
        buf = self._buf
        if t_ns < 0:
            raise InterfaceError(f'stamp must be >= 0 ns, got {t_ns}')
        struct.pack_into('<iI', buf, self._stamp_at, t_ns // NS_PER_S, t_ns % NS_PER_S)
        for field, v in values.items():
            if v is None:
                continue
            off, n, fmt, view = self._slots[field]
            try:
                if view:
                    self.arrays[field][...] = v
                else:
                    struct.pack_into(fmt, buf, off, *v)
            except (ValueError, struct.error, TypeError) as err:
                raise InterfaceError(f'{field}: {n} slots, got {v!r:.80}: {err}') from None
        return bytes(buf)

    def __len__(self) -> int:
        return len(self._buf)


def joint_state_bytes(t_ns: int, frame_id: str, names: Sequence[str], position=(),
                      velocity=(), effort=()) -> tuple[bytearray, dict, list]:
    """A JointState's CDR bytes, its arrays' ``{field: (offset, n)}`` and its padding."""
    w = _Writer()
    w.header(t_ns, frame_id)
    w.pack('I', 4, len(names))
    for n in names:
        w.string(n)
    arrays = {}
    for field, vals in (('position', position), ('velocity', velocity), ('effort', effort)):
        vals = list(vals)
        arrays[field] = (w.doubles(vals), len(vals))
    return w.buf, arrays, w.padding


def joint_state_template(names: Sequence[str], frame_id: str, position=(), velocity=(),
                         effort=()) -> Template:
    """Template of a JointState with these names and the given (initial) arrays."""
    buf, arrays, padding = joint_state_bytes(0, frame_id, names, position, velocity, effort)
    return Template('sensor_msgs/msg/JointState', buf, 4, arrays, padding)


def vector3_stamped_template(frame_id: str) -> Template:
    """Template of a Vector3Stamped: field ``xyz`` (3 values)."""
    w = _Writer()
    w.header(0, frame_id)
    at = w.pack('3d', 8, 0.0, 0.0, 0.0)
    return Template('geometry_msgs/msg/Vector3Stamped', w.buf, 4, {'xyz': (at, 3)}, w.padding)


class BatteryTemplate(Template):
    """Template of a BatteryState whose ``voltage`` (float32) changes per message."""

    def __init__(self, frame_id: str, *, temperature: float = 0.0, current: float = math.nan,
                 charge: float = math.nan, capacity: float = math.nan,
                 design_capacity: float = math.nan, percentage: float = math.nan,
                 present: bool = True) -> None:
        w = _Writer()
        w.header(0, frame_id)
        self._voltage_at = w.pack('7f', 4, 0.0, temperature, current, charge, capacity,
                                  design_capacity, percentage)
        w.pack('4B', 1, 0, 0, 0, 1 if present else 0)
        w.pack('I', 4, 0)               # cell_voltage
        w.pack('I', 4, 0)               # cell_temperature
        w.string('')                    # location
        w.string('')                    # serial_number
        super().__init__('sensor_msgs/msg/BatteryState', w.buf, 4, {}, w.padding)

    def encode(self, t_ns: int, voltage: float = 0.0) -> bytes:   # type: ignore[override]
        """The message stamped ``t_ns`` with ``voltage`` [V] (float32 on the wire)."""
        struct.pack_into('<f', self._buf, self._voltage_at, voltage)
        return super().encode(t_ns)


def header_bytes(t_ns: int, frame_id: str) -> bytes:
    """A ``std_msgs/Header`` (the sensor-bus frame) as CDR bytes (a Header has no padding)."""
    w = _Writer()
    w.header(t_ns, frame_id)
    return bytes(w.buf)


def frame_bytes(t_ns: int, counts: dict) -> bytes:
    """The sensor-bus frame (:func:`joint_msgs_py.conversions.frame_msg`) as CDR bytes."""
    return header_bytes(t_ns, frame_text(counts))


def diagnostics_bytes(t_ns: int, statuses, hardware_id: str = 'joint',
                      padding: list | None = None) -> bytes:
    """:func:`joint_msgs_py.conversions.diagnostics_msg` as CDR bytes, without its objects.

    ``statuses``: ``(name, level, message, {key: value})`` tuples (values as ``str(value)``).
    ``serialize_message`` of the built message took 9 ms for the FDI's eight diagnostic
    messages (every 100 ms: a stall of the FDI each time); this writes the bytes directly.
    ``padding``, if given, receives the ``[start, end)`` ranges of the alignment gaps.
    """
    w = _Writer()
    w.header(t_ns, '')
    w.pack('I', 4, len(statuses))
    buf, pack, gaps = w.buf, struct.pack, w.padding
    hw = hardware_id.encode() + b'\x00'

    def u32(n: int) -> None:                        # 4-aligned, as every length is
        rem = (len(buf) - 4) % 4
        if rem:
            gaps.append((len(buf), len(buf) + 4 - rem))
            buf.extend(bytes(4 - rem))
        buf.extend(pack('<I', n))

    def text(raw: bytes) -> None:
        u32(len(raw))
        buf.extend(raw)
    for name, level, message, values in statuses:
        buf.append(int(level) & 0xFF)
        text(name.encode() + b'\x00')
        text(message.encode() + b'\x00')
        text(hw)
        u32(len(values))
        for key, value in values.items():
            text(key.encode() + b'\x00')
            text(str(value).encode() + b'\x00')
    if padding is not None:
        padding.extend(w.padding)
    return bytes(buf)


def clock_template() -> Template:
    """Template of a ``rosgraph_msgs/Clock``."""
    w = _Writer()
    w.pack('iI', 4, 0, 0)
    return Template('rosgraph_msgs/msg/Clock', w.buf, 4, {})


class SensorEncoder:
    """The five sensor topics' messages as bytes.

    The layout of :func:`joint_msgs_py.conversions.sensor_msgs_of`; the values in the order of
    :func:`~joint_msgs_py.conversions.sensor_values`.
    """

    def __init__(self, frame_id: str = FRAME_ID) -> None:
        #: the template of each sensor topic
        self.templates = {
            TOPIC_LINK_ENCODER: joint_state_template([JOINT_LINK], frame_id, [0.0], [0.0]),
            TOPIC_MOTOR_ENCODER: joint_state_template([JOINT_MOTOR], frame_id, [0.0], [0.0]),
            TOPIC_JOINT_TORQUE: joint_state_template([JOINT_LINK], frame_id, effort=[0.0]),
            TOPIC_LINE_CURRENTS: vector3_stamped_template(frame_id),
            TOPIC_BUS_VOLTAGE: BatteryTemplate(frame_id)}
        tpl = self.templates
        self._fn = {
            TOPIC_LINK_ENCODER: lambda t_ns, v: tpl[TOPIC_LINK_ENCODER].encode(
                t_ns, position=v[:1], velocity=v[1:]),
            TOPIC_MOTOR_ENCODER: lambda t_ns, v: tpl[TOPIC_MOTOR_ENCODER].encode(
                t_ns, position=v[:1], velocity=v[1:]),
            TOPIC_JOINT_TORQUE: lambda t_ns, v: tpl[TOPIC_JOINT_TORQUE].encode(t_ns, effort=v),
            TOPIC_LINE_CURRENTS: lambda t_ns, v: tpl[TOPIC_LINE_CURRENTS].encode(t_ns, xyz=v),
            TOPIC_BUS_VOLTAGE: lambda t_ns, v: tpl[TOPIC_BUS_VOLTAGE].encode(t_ns, voltage=v[0]),
        }

    def encode(self, topic: str, t_ns: int, values: Sequence[float]) -> bytes:
        """The message of sensor ``topic`` stamped ``t_ns`` carrying ``values``."""
        try:
            fn = self._fn[topic]
        except KeyError:
            raise InterfaceError(f'{topic} is not a sensor topic') from None
        return fn(t_ns, values)


__all__ = ['BatteryStateView', 'BatteryTemplate', 'CODEC_TYPES', 'ClockView', 'Decoders',
           'diagnostics_bytes',
           'HeaderView', 'JointStateDecoder', 'JointStateView', 'LAYOUT_CACHE', 'SensorEncoder',
           'Stamp', 'Template', 'Vector3StampedView', 'Vector3View', 'clock_template',
           'decode_battery_state', 'decode_clock', 'decode_header', 'decode_vector3_stamped',
           'frame_bytes', 'header_bytes', 'joint_state_bytes', 'joint_state_template',
           'vector3_stamped_template']
