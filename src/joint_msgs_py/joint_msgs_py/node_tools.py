"""Plumbing shared by every node of the graph: the jazzy main() pattern and the start-up handshake.

Start-up (both modes): every node waits until each of its publishers is matched by its consumer
node(s) plus ``observers`` monitors (the recorder when one runs),
then announces itself on the latched ``/joint/ready`` topic, repeated every ``REPEAT_S`` until its
first input arrives.  The plant starts stepping only when
the nodes named in its ``wait_for`` parameter have announced themselves and its own publishers
are matched, so no sample of a run is published into the void.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import signal
import sys

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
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


#: what :func:`run` calls to build the node: a node class or any callable taking ``context=``
NodeFactory = Callable[..., Node]
#: a drain hook: called as ``drain(node, executor)`` once the spin loop has ended
DrainHook = Callable[[Node, Executor], object]


@dataclass(frozen=True)
class Component:
    """One node of a process: how to build it and end it (what :func:`run_many` takes).

    ``make_node`` is called as ``make_node(context=context)``; ``config_errors`` raised while it
    builds are a configuration error (exit code 2 with ``<prog>: invalid parameters: ...``);
    ``drain(node, executor)`` runs after the spin loop has ended, while the context is valid;
    ``executor`` is the executor class the node needs (the process takes the first one that
    is not the EventsExecutor, if any).
    """

    make_node: NodeFactory
    prog: str
    config_errors: tuple[type[Exception], ...] = (ValueError,)
    drain: DrainHook | None = None
    executor: Callable[..., Executor] = EventsExecutor


def run(make_node: NodeFactory, argv: list[str] | None = None,
        config_errors: tuple[type[Exception], ...] = (ValueError,), *, prog: str | None = None,
        executor: Callable[..., Executor] = EventsExecutor, drain: DrainHook | None = None,
        ack_timeout_s: float = ACK_TIMEOUT_S) -> int:
    """The main loop of every node of the graph (jazzy main pattern); returns the exit code.

    Parameters
    ----------
    make_node : callable
        Builds the node; called as ``make_node(context=context)`` with the context this call
        initialises (``--ros-args`` of ``argv`` apply to it).
    argv : list of str, optional
        The command line (default ``sys.argv``).
    config_errors : tuple of exception types
        Raised while the node is built (bad parameters, a bad file): exit code 2 and
        ``<prog>: invalid parameters: <reason>`` on stderr; rclpy's ParameterException too
        (and unknown ``--ros-args`` or an unreadable ``--params-file``: exit code 2).
    prog : str, optional
        The program name of that message (default: the name of ``make_node``).
    executor : callable
        The executor class (or factory taking ``context=``): EventsExecutor by default.
    drain : callable, optional
        Called as ``drain(node, executor)`` after the loop has ended, while the context is still
        valid: take what is still queued, flush, publish the last outputs.
    ack_timeout_s : float
        How long each publisher then waits for its reliable readers' acknowledgements [s].

    The loop spins until SIGINT or SIGTERM (handled here, so that rclpy does not tear the
    context down before the drain), until the node sets ``finished`` or until the context is
    shut down.  Then the drain hook runs and every publisher of the node waits, bounded by
    ``ack_timeout_s``, until its readers acknowledged all it sent -- a reader that fell behind
    (a loaded recorder) still gets every sample before the writer goes away.  Last, the node's
    ``close()`` (if it has one) prints its figures, the node is destroyed and the context shut
    down.  The exit code is the node's ``exit_code`` (default 0).
    """
    comp = Component(make_node, prog or getattr(make_node, '__name__', 'node'),
                     tuple(config_errors), drain, executor)
    return run_many([comp], argv, ack_timeout_s=ack_timeout_s)


def run_many(components: Sequence[Component], argv: list[str] | None = None, *,
             prog: str | None = None, ack_timeout_s: float = ACK_TIMEOUT_S) -> int:
    """Several nodes in one process, one executor spinning them all (a component container).

    As :func:`run` for each node, with one context: ``--ros-args`` of ``argv`` apply to every
    node (a parameter a node does not declare is ignored by it).  The loop ends at SIGINT or
    SIGTERM or when any node sets ``finished`` (the plant ending the run ends its process);
    then every node's drain hook runs, every publisher waits for its acknowledgements, and each
    node is closed and destroyed, in order.  The exit code is the first non-zero ``exit_code``
    of the nodes (2 if one cannot be built: the ones built before are destroyed).
    """
    if not components:
        raise ValueError('run_many needs at least one component')
    prog = prog or components[0].prog
    stop: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, _frame: stop.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    context = Context()
    nodes: list[Node] = []
    try:
        try:
            rclpy.init(args=argv if argv is not None else sys.argv, context=context,
                       signal_handler_options=SignalHandlerOptions.NO)
        except (_rclpy.UnknownROSArgsError, _rclpy.RCLError) as err:
            print(f'{prog}: invalid ROS arguments: {err}', file=sys.stderr)
            return 2
        for comp in components:
            try:
                nodes.append(comp.make_node(context=context))
            except (*comp.config_errors, ParameterException) as err:
                print(f'{comp.prog}: invalid parameters: {err}', file=sys.stderr)
                return 2
        kinds = [c.executor for c in components if c.executor is not EventsExecutor]
        executor = (kinds[0] if kinds else EventsExecutor)(context=context)
        return _spin(nodes, [c.drain for c in components], context, executor, stop,
                     ack_timeout_s)
    except (KeyboardInterrupt, ExternalShutdownException):
        return _exit_code(nodes)
    finally:
        for node in nodes:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _exit_code(nodes: Sequence[Node]) -> int:
    """The first non-zero ``exit_code`` of ``nodes`` (0 if none)."""
    return next((c for c in (getattr(n, 'exit_code', 0) for n in nodes) if c), 0)


def _spin(nodes: Sequence[Node], drains: Sequence[DrainHook | None], context: Context,
          executor: Executor, stop: list[int], ack_timeout_s: float) -> int:
    """Spin ``nodes`` until a stop, drain them, wait for the acks; return the exit code."""
    for node in nodes:
        executor.add_node(node)
    # spin_once in a loop: EventsExecutor.spin() / spin_until_future_complete() were seen to
    # hang here (no timers, SIGTERM not honoured) with rclpy 7.1 from the PyPI wheels
    while context.ok() and not stop and not any(getattr(n, 'finished', False) for n in nodes):
        executor.spin_once(timeout_sec=0.1)
    if context.ok():
        for node, drain in zip(nodes, drains):
            if drain is not None:
                drain(node, executor)
        for node in nodes:
            for pub in list(node.publishers):
                pub.wait_for_all_acked(Duration(seconds=ack_timeout_s))
    return _exit_code(nodes)
