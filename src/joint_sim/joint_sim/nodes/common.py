"""The joint nodes' plumbing (:mod:`joint_msgs_py.node_tools`), joint_sim's parameter errors."""
from __future__ import annotations

from typing import Any

from rclpy.node import Node

from joint_msgs_py.node_tools import REPEAT_S, NodeFactory, ReadyAnnouncer, declare, steady_clock
from joint_msgs_py.node_tools import declare_observers as _declare_observers
from joint_msgs_py.node_tools import run as _run
from joint_sim.params import ParameterError

__all__ = ['REPEAT_S', 'ReadyAnnouncer', 'declare', 'declare_observers', 'follow_faults', 'run',
           'steady_clock']


def declare_observers(node: Node) -> int:
    """Declare ``observers`` (monitor nodes every publisher waits for); ParameterError if < 0."""
    try:
        return _declare_observers(node)
    except ValueError as err:
        raise ParameterError(str(err)) from None


def follow_faults(node: Node, layers) -> None:
    """Subscribe ``node`` to the latched fault schedule; each valid one goes to every layer.

    A layer is anything with ``set_schedule(schedule)`` (joint_sim.faults); the node's
    ``schedule_seen`` becomes True at the first valid schedule; an invalid one is logged and
    ignored (the previous schedule stays).
    """
    from std_msgs.msg import String

    from joint_faults.catalogue import FaultError
    from joint_faults.schedule import Schedule
    from joint_msgs_py import interface as itf

    def on_faults(msg: String) -> None:
        try:
            sched = Schedule.from_yaml(msg.data)
        except FaultError as err:
            node.get_logger().error(f'fault schedule refused: {err}')
            return
        for layer in layers:
            layer.set_schedule(sched)
        node.schedule_seen = True
        node.get_logger().info(f'fault schedule revision {sched.revision}: '
                               f'{len(sched.faults)} fault(s)')

    node.schedule_seen = False
    node.create_subscription(String, itf.TOPIC_FAULTS, on_faults, itf.QOS_LATCHED)


def run(make_node: NodeFactory, argv: list[str] | None = None, **options: Any) -> int:
    """:func:`joint_msgs_py.node_tools.run`; a ParameterError while building exits with code 2."""
    return _run(make_node, argv, (ParameterError,), **options)
