"""Latched state topics give a late joiner the state now; their history topics give every change.

Real DDS (Fast DDS on a private domain): the publishers of :func:`node_tools.state_publishers`
publish five changes, then readers join with the QoS ``ros2 topic echo`` takes for a latched
topic (reliable, transient local, depth 10) and with the recorder's QoS.
"""
from __future__ import annotations

import os

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from joint_msgs_py import interface as itf
from joint_msgs_py.node_tools import state_publishers
from joint_msgs_py.testing.ros import private_context, spin_until

DOMAIN = 100 + os.getpid() % 40
#: what `ros2 topic echo` subscribes with to a topic whose publishers all offer transient local
ECHO_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def test_every_state_topic_has_a_latched_history_topic():
    assert set(itf.STATE_HISTORY) == {itf.TOPIC_FAULTS, itf.TOPIC_FDI_VERDICT,
                                      itf.TOPIC_FDI_ACTION}
    for state, history in itf.STATE_HISTORY.items():
        assert history == state + '/history'
        assert itf.TOPIC_TYPES[history] == itf.TOPIC_TYPES[state]
        assert itf.TOPIC_QOS[state].depth == 1
        assert itf.TOPIC_QOS[history].depth == itf.HISTORY_DEPTH > 100
        for t in (state, history):
            assert itf.TOPIC_QOS[t].durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_a_late_joiner_gets_the_state_now_and_the_history_every_change():
    with private_context(DOMAIN) as context:
        node = Node('state_topics_test', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            state, history = state_publishers(node, itf.String, itf.TOPIC_FDI_VERDICT)
            verdicts = ['', 'link_encoder', 'link_encoder|torque_sensor', 'mechanics', '']
            for i, v in enumerate(verdicts):
                history.publish(itf.fdi_verdict_msg(i, v, ['r_a', 'r_b'][:i % 3]))
                state.publish(itf.fdi_verdict_state_msg(i, v, i % 3))
            now, every, recorded = [], [], []
            node.create_subscription(itf.String, itf.TOPIC_FDI_VERDICT, now.append, ECHO_QOS)
            node.create_subscription(itf.String, itf.TOPIC_FDI_VERDICT_HISTORY, every.append,
                                     ECHO_QOS)
            node.create_subscription(itf.String, itf.TOPIC_FDI_VERDICT_HISTORY, recorded.append,
                                     itf.recorder_qos(itf.TOPIC_FDI_VERDICT_HISTORY))
            assert spin_until(executor, lambda: now and len(recorded) == 5, 10.0)
            spin_until(executor, lambda: False, 0.3)        # nothing more comes
        finally:
            executor.shutdown()
            node.destroy_node()
    assert [itf.fdi_verdict_values(m) for m in now] == [(4, '', 1)]
    assert [itf.fdi_verdict_values(m)[1] for m in recorded] == verdicts
    # an echo-depth reader of the history gets the newest ten changes, in order
    assert [itf.fdi_verdict_values(m)[0] for m in every] == list(range(5))


def test_the_verdict_state_is_one_short_line():
    """Under the 128 characters `ros2 topic echo` prints without --full-length."""
    msg = itf.fdi_verdict_state_msg(3_600_123_456_789, 'link_encoder|motor_encoder|torque_sensor',
                                    17)
    assert '\n' not in msg.data and len(msg.data) < 128
    assert itf.fdi_verdict_values(msg) == (3_600_123_456_789,
                                           'link_encoder|motor_encoder|torque_sensor', 17)
    full = itf.fdi_verdict_msg(5, 'mechanics', ['obs_tau_ext'])
    assert itf.fdi_verdict_values(full) == (5, 'mechanics', ['obs_tau_ext'])
