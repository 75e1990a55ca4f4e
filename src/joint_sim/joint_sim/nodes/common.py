"""The joint nodes' plumbing (:mod:`joint_msgs_py.node_tools`) with joint_sim's parameter errors."""
from __future__ import annotations

from typing import Callable

from rclpy.node import Node

from joint_msgs_py.node_tools import REPEAT_S, ReadyAnnouncer, declare, steady_clock
from joint_msgs_py.node_tools import declare_observers as _declare_observers
from joint_msgs_py.node_tools import run as _run
from joint_sim.params import ParameterError

__all__ = ['REPEAT_S', 'ReadyAnnouncer', 'declare', 'declare_observers', 'run', 'steady_clock']


def declare_observers(node: Node) -> int:
    """Declare ``observers`` (monitor nodes every publisher waits for); ParameterError if < 0."""
    try:
        return _declare_observers(node)
    except ValueError as err:
        raise ParameterError(str(err)) from None


def run(make_node: Callable[[], Node], argv: list[str] | None = None) -> int:
    """Jazzy main pattern; a ParameterError while building the node exits with code 2."""
    return _run(make_node, argv, (ParameterError,))
