"""Plumbing shared by every node of the graph: the jazzy main() pattern and the start-up handshake.

Start-up (both modes): every node waits until each of its publishers is matched by its consumer
node(s) plus ``observers`` monitors (the recorder when one runs),
then announces itself on the latched ``/joint/ready`` topic, repeated every ``REPEAT_S`` until its
first input arrives.  The plant starts stepping only when
the nodes named in its ``wait_for`` parameter have announced themselves and its own publishers
are matched, so no sample of a run is published into the void.
"""
from __future__ import annotations

import signal
import sys
from typing import Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from joint_msgs_py.interface import QOS_LATCHED, TOPIC_READY


#: period of repeating the /joint/ready announcement until the run starts [s]
REPEAT_S = 0.25
#: how long a node at its end waits for each publisher's readers to acknowledge [s]
ACK_TIMEOUT_S = 5.0


def steady_clock() -> Clock:
    """A steady wall clock for start-up and watchdog timers (independent of /clock)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


def declare(node: Node, name: str, default, description: str):
    """Declare a node parameter with its description (unit in brackets) and return its value."""
    return node.declare_parameter(name, default, ParameterDescriptor(
        name=name, description=description)).value


def declare_observers(node: Node) -> int:
    """Declare ``observers``: monitor nodes (recorder) that must be matched on every topic."""
    n = declare(node, 'observers', 0, 'monitor nodes (recorder) every publisher waits for [-]')
    if n < 0:
        raise ValueError(f'observers must be >= 0, got {n}')
    return n


class ReadyAnnouncer:
    """Announce ``node`` on /joint/ready once its publishers have their readers matched.

    ``publishers`` is a list of ``(publisher, consumers)``: each needs ``consumers`` matched
    subscriptions of the graph's own nodes plus ``observers`` monitors (the recorder);
    every subscription in ``inputs`` needs a matched publisher; ``extra`` (optional) must
    return True as well (e.g. "the fault schedule has arrived").
    """

    def __init__(self, node: Node, publishers: list, observers: int,
                 inputs: list | None = None, extra: Callable[[], bool] | None = None) -> None:
        self._node = node
        self._extra = extra
        self._pubs = publishers
        self._observers = observers
        self._inputs = inputs or []
        self.ready = False
        self._pub = node.create_publisher(String, TOPIC_READY, QOS_LATCHED)
        # a steady (wall) timer: with use_sim_time nothing ticks before the plant's first /clock
        self._timer = node.create_timer(0.01, self._check, clock=steady_clock())

    def matched(self) -> bool:
        """True when every publisher has at least the expected number of subscriptions."""
        return all(p.get_subscription_count() >= n + self._observers for p, n in self._pubs) \
            and all(s.get_publisher_count() >= 1 for s in self._inputs) \
            and (self._extra is None or self._extra())

    def _check(self) -> None:
        if self.ready:
            # repeated: a TRANSIENT_LOCAL sample alone was seen to miss a reader that matched
            # in the same instant (Fast DDS 2.14), which then waited forever
            self._pub.publish(String(data=self._node.get_name()))
            return
        if not self.matched():
            return
        self.ready = True
        self._timer.cancel()
        self._pub.publish(String(data=self._node.get_name()))
        self._timer = self._node.create_timer(REPEAT_S, self._check, clock=steady_clock())
        self._node.get_logger().info('ready: all publishers matched')

    def stop_repeating(self) -> None:
        """The run has started (the node got its first input): no more announcements."""
        if self.ready and not self._timer.is_canceled():
            self._timer.cancel()


def run(make_node: Callable[[], Node], argv: list[str] | None = None,
        config_errors: tuple = (ValueError,)) -> int:
    """Jazzy main pattern with an EventsExecutor; returns the process exit code.

    ``config_errors`` raised while the node is built (bad parameters) end the process with
    exit code 2 and the reason on stderr.  SIGINT and SIGTERM end the spin loop (rclpy's own
    handler would tear the context down first); then every publisher of the node waits, bounded
    by ``ACK_TIMEOUT_S``, until its reliable readers acknowledged all it sent -- a reader that
    fell behind (a loaded recorder) still gets every sample before the writer goes away.
    """
    rclpy.init(args=argv if argv is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    stop: list = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = None
    code = 0
    try:
        node = make_node()
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
        executor.add_node(node)
        # spin_once in a loop: EventsExecutor.spin() / spin_until_future_complete() were seen to
        # hang here (no timers, SIGTERM not honoured) with rclpy 7.1 from the PyPI wheels
        while rclpy.ok() and not stop and not getattr(node, 'finished', False):
            executor.spin_once(timeout_sec=0.1)
        code = getattr(node, 'exit_code', 0)
        if rclpy.ok():
            for pub in list(node.publishers):
                pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
    except config_errors as err:
        print(f'{make_node.__name__}: invalid parameters: {err}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
