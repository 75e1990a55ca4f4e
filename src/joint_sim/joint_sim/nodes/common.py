"""The joint nodes' plumbing (:mod:`joint_msgs_py.node_tools`), joint_sim's parameter errors."""
from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node

from joint_msgs_py.node_tools import (
    REPEAT_S, Component, NodeFactory, ReadyAnnouncer, declare, steady_clock,
)
from joint_msgs_py.node_tools import run as _run
from joint_msgs_py.node_tools import declare_observers as _declare_observers
from joint_sim.params import JointParams, ParameterError

__all__ = ['REPEAT_S', 'ReadyAnnouncer', 'component', 'declare', 'declare_observers',
           'declare_spread', 'follow_faults', 'run', 'steady_clock']


def declare_observers(node: Node) -> int:
    """Declare ``observers`` (monitor nodes every publisher waits for); ParameterError if < 0."""
    try:
        return _declare_observers(node)
    except ValueError as err:
        raise ParameterError(str(err)) from None


def declare_spread(node: Node, params: JointParams) -> tuple[JointParams, dict[str, float]]:
    """Declare the read-only ``spread_seed`` and ``spread_envelope``; the plant they draw.

    ``spread_seed`` -1 (default) keeps ``params`` (the nominal joint); N >= 0 draws the plant
    from the envelope (:func:`joint_sim.spread.draw_plant`), the same draw in every node given
    the same seed.  Returns the parameters and the numbers drawn ({} for the nominal joint);
    ParameterError (EnvelopeError) for a bad seed or envelope file.
    """
    from joint_sim.spread import draw_plant, load_envelope
    try:
        seed = node.declare_parameter('spread_seed', -1, ParameterDescriptor(
            description='draw the plant from the parameter envelope with this seed; -1: the '
                        'nominal joint [-]', read_only=True,
            integer_range=[IntegerRange(from_value=-1, to_value=2 ** 31 - 1, step=1)])).value
        path = node.declare_parameter('spread_envelope', '', ParameterDescriptor(
            description='parameter envelope YAML of spread_seed ("" = the shipped '
                        'config/parameter_envelope.yaml)', read_only=True)).value
    except (InvalidParameterValueException, InvalidParameterTypeException) as err:
        raise ParameterError(f'spread_seed / spread_envelope: {err}') from None
    if seed < 0:
        if path:
            raise ParameterError('spread_envelope needs spread_seed >= 0 (the draw)')
        return params, {}
    return draw_plant(params, load_envelope(path or None), seed)


def follow_faults(node: Node, layers) -> None:
    """Subscribe ``node`` to the latched fault schedule; each valid one goes to every layer.

    A layer is anything with ``set_schedule(schedule)`` (joint_sim.faults); the node's
    ``schedule_seen`` becomes True at the first valid schedule; an invalid one is logged and
    ignored (the previous schedule stays).  A stream subscription: a fault injected while the
    graph runs reaches the plant and the sensors at once, not at the executor's next round of
    the other entities.
    """
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from joint_msgs_py.node_tools import stream_subscription

    from joint_faults.catalogue import FaultError
    from joint_faults.schedule import Schedule
    from joint_msgs_py import interface as itf

    def on_faults(data: bytes) -> None:
        try:
            sched = Schedule.from_yaml(deserialize_message(data, String).data)
        except FaultError as err:
            node.get_logger().error(f'fault schedule refused: {err}')
            return
        for layer in layers:
            layer.set_schedule(sched)
        node.schedule_seen = True
        node.get_logger().info(f'fault schedule revision {sched.revision}: '
                               f'{len(sched.faults)} fault(s)')

    node.schedule_seen = False
    stream_subscription(node, String, itf.TOPIC_FAULTS, on_faults, itf.QOS_LATCHED)


def component(make_node: NodeFactory, prog: str, **options: Any) -> Component:
    """A joint_sim node as a component: a ParameterError while building exits with code 2."""
    return Component(make_node, prog, (ParameterError,), **options)


def run(make_node: NodeFactory, argv: list[str] | None = None, **options: Any) -> int:
    """:func:`joint_msgs_py.node_tools.run`; a ParameterError while building exits with code 2."""
    return _run(make_node, argv, (ParameterError,), **options)
