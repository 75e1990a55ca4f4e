"""A message's sample time from its CDR bytes: the log time a recording gives it (no rclpy).

A message whose type starts with a stamp -- a ``std_msgs/Header`` (JointState, Vector3Stamped,
BatteryState, DiagnosticArray, Header itself, ...) or a ``builtin_interfaces/Time``
(``rosgraph_msgs/Clock``) -- carries its sample time right after the 4-byte CDR encapsulation:
int32 sec, uint32 nanosec, read without deserializing (as
:func:`joint_msgs_py.conversions.cdr_stamp_ns` does).  A negative stamp counts as none (MCAP
times are unsigned).  A zero stamp is the sample time 0 of a simulated run (the plant's first
period) while the run's time is within :data:`ZERO_STAMP_S` of zero; later it means "not set"
(the ROS convention of a recording from elsewhere) and counts as none.

:class:`SampleTimes` gives each message of a recording its log time: the sample time when it has
one, else the run's time the caller passes (the recorder: the newest /clock stamp, or its node
clock) -- so Foxglove, PlotJuggler and ``ros2 bag play``, which go by log time, see each sample
at its own time.
"""
from __future__ import annotations

import struct
from typing import Any

from rosbags.typesys import Stores, get_typestore

from joint_msgs_py.bag.definitions import message_definition
from joint_msgs_py.bag.layout import BagError

__all__ = ['STAMP_TYPE', 'ZERO_STAMP_S', 'SampleTimes', 'cdr_stamp', 'is_stamped']

STAMP_TYPE = 'builtin_interfaces/msg/Time'
_NS_PER_S = 1_000_000_000
#: a zero stamp taken while the run's time is at most this is the sample time 0 [s]
ZERO_STAMP_S = 1.0
_STAMP_LE, _STAMP_BE = struct.Struct('<iI'), struct.Struct('>iI')


def is_stamped(msgtype: str, typestore: Any = None) -> bool:
    """Whether messages of ``msgtype`` ('pkg/msg/Type') begin with a stamp (see the module).

    Follows the first field down (JointState -> header -> stamp); False for a type whose first
    field is not a message (``std_msgs/String``) or that is unknown.
    """
    store = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
    name = msgtype
    for _ in range(8):
        if name == STAMP_TYPE:
            return True
        if name not in store.fielddefs:
            try:
                message_definition(name, store)      # registers it from AMENT_PREFIX_PATH
            except BagError:
                return False
        fields = store.fielddefs[name][1]
        if not fields:
            return False
        kind, ref = fields[0][1]
        if getattr(kind, 'name', '') != 'NAME' or not isinstance(ref, str):
            return False
        name = ref
    return False


def cdr_stamp(data: bytes | bytearray | memoryview) -> int | None:
    """The leading stamp (ns) of a serialized stamped message; None if negative or not CDR.

    ``data`` is the message as on the wire: the encapsulation (``00 00`` CDR big-endian,
    ``00 01`` little-endian, two option bytes), then the stamp.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    sec, nsec = (_STAMP_LE if data[1] == 1 else _STAMP_BE).unpack_from(data, 4)
    if sec < 0 or nsec >= _NS_PER_S:
        return None
    return sec * _NS_PER_S + nsec


class SampleTimes:
    """Log time per message of a recording: its sample time, else the run's time.

    Topics are registered with their type (:meth:`add_topic`); :meth:`log_time` then costs a
    dict look-up and, for a stamped type, one ``struct`` unpack.
    """

    def __init__(self, typestore: Any = None) -> None:
        self._store = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self._stamped: dict[str, bool] = {}

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Register ``topic`` of type ``msgtype`` ('pkg/msg/Type')."""
        self._stamped[topic] = is_stamped(msgtype, self._store)

    def stamped(self, topic: str) -> bool:
        """Whether ``topic``'s messages carry their sample time (False if not registered)."""
        return self._stamped.get(topic, False)

    def log_time(self, topic: str, data: bytes | bytearray | memoryview, run_ns: int) -> int:
        """The message's stamp if its type has one that is set, else ``run_ns`` (ns).

        A zero stamp is set while ``run_ns`` is within :data:`ZERO_STAMP_S` of zero (see the
        module).
        """
        if self._stamped.get(topic):
            t_ns = cdr_stamp(data)
            if t_ns is not None and (t_ns > 0 or run_ns <= ZERO_STAMP_S * _NS_PER_S):
                return t_ns
        return run_ns
