"""The codec against rclpy's serialization, for every topic that publishes or takes through it.

Byte equality on every byte CDR defines: rmw_fastrtps leaves the alignment padding and a few
bytes past the message's end uninitialised (its size estimate), the codec writes zeros there
and ends at the last byte; the padding positions are the codec's own (``Template.padding``),
so a layout error still shows as a byte that differs.  Round trips both ways.
"""
import math
import struct

from builtin_interfaces.msg import Time
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from joint_msgs_py import codec
from joint_msgs_py import conversions as cv
from joint_msgs_py import interface as itf

T_NS = 12 * itf.NS_PER_S + 345_678_901
TRUE_NAMES = ('q', 'dq', 'theta_m', 'dtheta_m', 'tau_j', 'tau_d', 'tau_m', 'tau_f', 'i_a',
              'i_b', 'i_c')        # the plant's signal names have the same shape
RNG = np.random.default_rng(7)


def _same_defined_bytes(ours: bytes, ref: bytes, padding) -> None:
    assert len(ref) >= len(ours)
    ref = bytearray(ref[:len(ours)])
    for a, b in padding:
        ref[a:b] = bytes(b - a)
    assert bytes(ref) == ours


def _state_cases():
    """(label, template, encode kwargs, the message conversions build) for each JointState."""
    tr = RNG.normal(size=len(TRUE_NAMES))
    n_sub = 4
    period = RNG.normal(size=6)
    trace = RNG.uniform(size=(n_sub, 3))
    drive_names = ('duty_a', 'duty_b', 'duty_c', 'tau_m_mean', 'shoot_through', 'i_q_drive')
    drive_ref = cv.set_duty_trace(cv.named_vector_msg(T_NS, drive_names, period), trace)
    res = RNG.normal(size=9)
    res[3] = math.nan                                  # not evaluated
    thr = RNG.uniform(size=9)
    flags = RNG.uniform(size=9) > 0.5
    res_names = [f'r{i} (N m)' for i in range(9)]
    cmd = (1.25, 0.5, -0.25, 3.0)
    return [
        ('true signals', codec.joint_state_template(TRUE_NAMES, itf.FRAME_ID,
                                                     np.zeros(len(TRUE_NAMES))),
         {'position': tr}, cv.named_vector_msg(T_NS, TRUE_NAMES, tr)),
        ('drive state', codec.joint_state_template(drive_names, itf.FRAME_ID, np.zeros(6),
                                                    effort=np.zeros(3 * n_sub)),
         {'position': period, 'effort': trace.T.ravel()}, drive_ref),
        ('command', codec.joint_state_template((itf.JOINT_MOTOR, itf.JOINT_LINK), itf.FRAME_ID,
                                               [0.0] * 2, [0.0] * 2, [0.0] * 2),
         {'position': (math.nan, cmd[1]), 'velocity': (math.nan, cmd[2]),
          'effort': (cmd[0], cmd[3])}, cv.command_msg(T_NS, *cmd)),
        ('residuals', codec.joint_state_template(res_names, itf.FRAME_ID, [0.0] * 9, thr,
                                                 [0.0] * 9),
         {'position': res, 'velocity': thr, 'effort': flags},
         cv.fdi_residuals_msg(T_NS, res_names, res, thr, flags.astype(float))),
        ('flags', codec.joint_state_template(('a', 'b', 'c'), itf.FRAME_ID, [0.0] * 3),
         {'position': np.array([1.0, 0.0, 1.0])}, cv.named_vector_msg(T_NS, 'abc', [1, 0, 1])),
    ]


@pytest.mark.parametrize('case', _state_cases(), ids=lambda c: c[0])
def test_joint_state_templates_serialize_as_rclpy_does(case):
    _, tpl, values, ref_msg = case
    ours = tpl.encode(T_NS, **values)
    _same_defined_bytes(ours, serialize_message(ref_msg), tpl.padding)
    back = deserialize_message(ours, JointState)
    assert back.header == ref_msg.header and back.name == ref_msg.name
    for field in ('position', 'velocity', 'effort'):
        np.testing.assert_array_equal(getattr(back, field), getattr(ref_msg, field))


@pytest.mark.parametrize('case', _state_cases(), ids=lambda c: c[0])
def test_joint_state_decoder_reads_what_rclpy_wrote(case):
    ref_msg = case[3]
    dec = codec.JointStateDecoder()
    for _ in range(2):                          # parsed, then through the remembered layout
        view = dec(serialize_message(ref_msg))
        assert view.name == tuple(ref_msg.name)
        assert cv.stamp_ns(view.header.stamp) == T_NS and view.header.frame_id == itf.FRAME_ID
        for field in ('position', 'velocity', 'effort'):
            np.testing.assert_array_equal(np.asarray(getattr(view, field), dtype=float),
                                          np.asarray(getattr(ref_msg, field), dtype=float))


def test_a_view_reads_through_the_conversions_as_the_message_does():
    dec = codec.JointStateDecoder()
    msg = cv.command_off_msg(T_NS, 0.5, -0.25, 3.0)
    view = dec(serialize_message(msg))
    assert cv.command_value(view) == cv.command_value(msg)
    assert cv.command_drive_enabled(view) is False
    assert cv.command_reference(view) == cv.command_reference(msg)
    tr = RNG.normal(size=len(TRUE_NAMES))
    view = dec(serialize_message(cv.named_vector_msg(T_NS, TRUE_NAMES, tr)))
    np.testing.assert_array_equal(cv.named_vector_values(view, TRUE_NAMES), tr)
    np.testing.assert_array_equal(cv.named_vector_values(view, TRUE_NAMES[::-1]), tr[::-1])


@pytest.mark.parametrize('topic', itf.SENSOR_TOPICS)
def test_sensor_messages_serialize_as_rclpy_does_and_read_back(topic):
    values = cv.sensor_values(topic, cv.sensor_msgs_of(T_NS, 0.1, 0.2, 0.3, 0.4, 5.5, 1.0, -2.0,
                                                       1.0, 48.25)[topic])
    ref = cv.sensor_msgs_of(T_NS, 0.1, 0.2, 0.3, 0.4, 5.5, 1.0, -2.0, 1.0, 48.25)[topic]
    enc = codec.SensorEncoder()
    ours = enc.encode(topic, T_NS, values)
    _same_defined_bytes(ours, serialize_message(ref), enc.templates[topic].padding)
    back = deserialize_message(ours, type(ref))
    assert cv.sensor_values(topic, back) == values
    view = codec.Decoders().decode(itf.TOPIC_TYPES[topic], serialize_message(ref))
    assert cv.sensor_values(topic, view) == values
    assert cv.stamp_ns(view.header.stamp) == T_NS


def test_frame_and_clock_serialize_as_rclpy_does_and_read_back():
    counts = {itf.TOPIC_MOTOR_ENCODER: 1, itf.TOPIC_LINK_ENCODER: 0, itf.TOPIC_BUS_VOLTAGE: 2}
    ours = codec.frame_bytes(T_NS, counts)
    ref = cv.frame_msg(T_NS, counts)
    _same_defined_bytes(ours, serialize_message(ref), ())
    assert deserialize_message(ours, Header) == ref
    assert cv.frame_counts(codec.decode_header(serialize_message(ref))) == cv.frame_counts(ref)
    tpl = codec.clock_template()
    ours = tpl.encode(T_NS)
    _same_defined_bytes(ours, serialize_message(cv.clock_msg(T_NS)), tpl.padding)
    assert deserialize_message(ours, Clock).clock == Time(sec=12, nanosec=345_678_901)
    assert cv.stamp_ns(codec.decode_clock(ours).clock) == T_NS


def test_big_endian_cdr_is_read_too():
    # a Header in CDR big-endian: encapsulation 00 00, sec, nanosec, frame id "ab"
    data = b'\x00\x00\x00\x00' + struct.pack('>iII', 12, 345_678_901, 3) + b'ab\x00'
    view = codec.decode_header(data)
    assert cv.stamp_ns(view.stamp) == T_NS and view.frame_id == 'ab'


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00\x00', b'\x01\x01\x00\x00' + bytes(40),
                                  None], ids=['empty', 'no body', 'bad header', 'truncated'])
def test_malformed_bytes_are_an_interface_error(data):
    if data is None:
        data = serialize_message(cv.command_msg(T_NS, 1.0))[:30]
    with pytest.raises(itf.InterfaceError):
        codec.Decoders().decode('sensor_msgs/msg/JointState', data)
    with pytest.raises(itf.InterfaceError):
        codec.decode_vector3_stamped(data)


def test_a_template_refuses_a_wrong_length_and_a_negative_stamp():
    tpl = codec.joint_state_template(('a', 'b'), itf.FRAME_ID, [0.0, 0.0])
    with pytest.raises(itf.InterfaceError, match='position'):
        tpl.encode(0, position=[1.0, 2.0, 3.0])
    with pytest.raises(itf.InterfaceError, match='stamp'):
        tpl.encode(-1)
    with pytest.raises(itf.InterfaceError, match='not a codec type'):
        codec.Decoders().decode('std_msgs/msg/String', b'')


@pytest.mark.parametrize('n_status', [0, 1, 5])
def test_diagnostics_serialize_as_rclpy_does(n_status):
    """diagnostics_bytes = serialize_message(diagnostics_msg(...)): names of every length
    (each alignment), levels 0-2, values of every type, an empty status and key list."""
    from diagnostic_msgs.msg import DiagnosticArray
    statuses = []
    for i in range(n_status):
        values = {f'k{"x" * j} (-)': v for j, v in enumerate([1, 2.5, 'txt', True][:i])}
        statuses.append((f'joint_fdi/{"n" * i}', i % 3, 'm' * (2 * i + 1), values))
    statuses.append(('é unicode', 1, '', {'ü (m)': 'ø'}))
    padding: list = []
    ours = codec.diagnostics_bytes(T_NS, statuses, padding=padding)
    ref = cv.diagnostics_msg(T_NS, statuses)
    _same_defined_bytes(ours, serialize_message(ref), padding)
    assert deserialize_message(ours, DiagnosticArray) == ref
