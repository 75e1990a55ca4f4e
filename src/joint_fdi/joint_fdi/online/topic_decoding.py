"""The joint graph's topics as FDI inputs: message -> ``(group, stamp_ns, values)``.

Used by the FDI node (rclpy messages) and by the offline replay of our own bags (rosbags
messages: same field names), so both see the same values.  The FDI reads:

- ``/joint/sensors/link_encoder`` -> link_encoder (q), ``motor_encoder`` -> theta_m,
  ``joint_torque`` -> tau_J, ``line_currents`` -> i1, i2, i3, ``bus_voltage`` -> U_dc;
- ``/joint/drive/state`` -> switching (the DSP's period-mean duties of the three legs and, in
  the message's effort field, the duties of every PWM period -- the switching states of thesis
  Fig. 4.3 / eq. 5.25 -- which the aligner hands on as ``Sample.trace``) and i_q (the DSP's
  own d/q current, chapter 6); it does *not* read the plant-side fields of that message
  (tau_m_mean, shoot_through, leg_off_*), which only a simulation has;
- ``/joint/command`` -> command (tau_m,des).

The encoders' velocity fields are not used: the FDI differentiates the positions itself.
"""
from __future__ import annotations

from joint_fdi.core.signals import G_CMD, G_I, G_IQ, G_Q, G_SW, G_THM, G_TJ, G_UDC
from joint_msgs_py import interface as itf

#: topics the FDI subscribes to, with their message type
FDI_INPUT_TOPICS = {
    itf.TOPIC_LINK_ENCODER: itf.TOPIC_TYPES[itf.TOPIC_LINK_ENCODER],
    itf.TOPIC_MOTOR_ENCODER: itf.TOPIC_TYPES[itf.TOPIC_MOTOR_ENCODER],
    itf.TOPIC_JOINT_TORQUE: itf.TOPIC_TYPES[itf.TOPIC_JOINT_TORQUE],
    itf.TOPIC_LINE_CURRENTS: itf.TOPIC_TYPES[itf.TOPIC_LINE_CURRENTS],
    itf.TOPIC_BUS_VOLTAGE: itf.TOPIC_TYPES[itf.TOPIC_BUS_VOLTAGE],
    itf.TOPIC_DRIVE_STATE: itf.TOPIC_TYPES[itf.TOPIC_DRIVE_STATE],
    itf.TOPIC_COMMAND: itf.TOPIC_TYPES[itf.TOPIC_COMMAND],
}
#: the groups each topic feeds
TOPIC_GROUPS = {
    itf.TOPIC_LINK_ENCODER: ('link_encoder',), itf.TOPIC_MOTOR_ENCODER: ('motor_encoder',),
    itf.TOPIC_JOINT_TORQUE: ('joint_torque',), itf.TOPIC_LINE_CURRENTS: ('line_currents',),
    itf.TOPIC_BUS_VOLTAGE: ('bus_voltage',), itf.TOPIC_DRIVE_STATE: ('switching', 'i_q'),
    itf.TOPIC_COMMAND: ('command',),
}
DRIVE_FIELDS = ('duty_a', 'duty_b', 'duty_c', 'i_q_drive')


def _first(seq) -> float:
    return float(seq[0]) if len(seq) else float('nan')


def decode(topic: str, msg) -> list[tuple[int, int, tuple]]:
    """FDI inputs of one graph message: ``[(group index, stamp_ns, values), ...]``.

    A field that is absent (an empty array) decodes as NaN, which the aligner reports as a
    non-finite sample.  Raises :class:`joint_msgs_py.interface.InterfaceError` for a message
    that does not have the graph's layout.
    """
    stamp = itf.stamp_ns(msg.header.stamp)
    if topic == itf.TOPIC_LINK_ENCODER:
        return [(G_Q, stamp, (_first(msg.position),))]
    if topic == itf.TOPIC_MOTOR_ENCODER:
        return [(G_THM, stamp, (_first(msg.position),))]
    if topic == itf.TOPIC_JOINT_TORQUE:
        return [(G_TJ, stamp, (_first(msg.effort),))]
    if topic == itf.TOPIC_LINE_CURRENTS:
        v = msg.vector
        return [(G_I, stamp, (float(v.x), float(v.y), float(v.z)))]
    if topic == itf.TOPIC_BUS_VOLTAGE:
        return [(G_UDC, stamp, (float(msg.voltage),))]
    if topic == itf.TOPIC_DRIVE_STATE:
        vals = itf.named_vector_values(msg, DRIVE_FIELDS)
        sw = (float(vals[0]), float(vals[1]), float(vals[2]))
        trace = itf.duty_trace_values(msg)
        if trace is not None:
            sw = sw + tuple(trace.T.ravel().tolist())     # leg-major per-PWM duties
        return [(G_SW, stamp, sw), (G_IQ, stamp, (float(vals[3]),))]
    if topic == itf.TOPIC_COMMAND:
        return [(G_CMD, stamp, (float(itf.command_value(msg)),))]
    raise itf.InterfaceError(f'{topic} is not an FDI input topic')
