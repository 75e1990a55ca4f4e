"""cdr_stamp_ns: the stamp of a serialized message, against rclpy's own serialization."""
from __future__ import annotations

import struct

import pytest
from rclpy.serialization import serialize_message

from joint_msgs_py import interface as itf


@pytest.mark.parametrize('t_ns', [0, 1_000_000, 2_999_000_000, 123_456_789_012])
def test_the_stamp_of_every_stamped_wire_type_is_read_from_its_bytes(t_ns):
    msgs = [itf.named_vector_msg(t_ns, ['a', 'b'], [1.0, 2.0]), itf.clock_msg(t_ns),
            itf.vector3_msg(t_ns, 1.0, 2.0, 3.0), itf.bus_voltage_msg(t_ns, 48.0),
            itf.frame_msg(t_ns, {'motor_encoder': 1}),
            itf.status_msg(t_ns, 'x', 0, 'ok', {'k': 'v'}),
            itf.command_msg(t_ns, 0.1)]
    for msg in msgs:
        assert itf.cdr_stamp_ns(serialize_message(msg)) == t_ns, type(msg).__name__


def test_big_endian_cdr_is_read_too():
    data = bytes([0, 0, 0, 0]) + struct.pack('>iI', 3, 250)
    assert itf.cdr_stamp_ns(data) == 3_000_000_250


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00\x00\x01', b'\x01\x01\x00\x00' + bytes(8),
                                  b'\x00\x07\x00\x00' + bytes(8)])
def test_bytes_that_are_not_stamped_cdr_are_refused(data):
    with pytest.raises(itf.InterfaceError, match='not a CDR message'):
        itf.cdr_stamp_ns(data)
