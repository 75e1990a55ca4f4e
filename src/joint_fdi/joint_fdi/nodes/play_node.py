"""Play node ``play``: republish a recorded bag on the graph's topics at the recording's timing.

    play <bag> [--rate 1.0] [--topics T ...] [--ros-args -p observers:=1 -p wait_for:=[joint_fdi]]

Every message goes out unchanged (the recorded CDR bytes) with the topic's QoS of
:mod:`joint_msgs_py.interface`, in sample-time order and at its sample time -- the header stamp
(a Clock's ``clock``), else its log time (messages without a stamp; ties in bag order) --
relative to the first one, divided by ``rate`` (1.0 = real time, 0 = as fast as possible). The
recorder writes that sample time as the log time, so the order is the bag's log-time order;
older bags, whose log times were the recorder's take times, play in the same sample order.
Before the first message the node waits until each publisher is matched by ``observers`` readers
and the nodes of ``wait_for`` have announced themselves on /joint/ready, so nothing is lost;
then a steady timer publishes every message that is due. At the end it waits (bounded) for the
acks and prints ``published <topic> <n>`` lines and a ``play:`` line. A missing or unreadable
bag exits with 2, readers that never come with 1.
"""
from __future__ import annotations

import argparse
import functools
from pathlib import Path
import sys
import time

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagError, BagReader, SampleTimes
from joint_msgs_py.node_tools import declare_observers, run, steady_clock

#: never replayed by default: the live FDI's outputs and the start-up handshake
NOT_REPLAYED = (itf.TOPIC_READY, itf.TOPIC_DIAGNOSTICS, itf.TOPIC_FDI_RESIDUALS,
                itf.TOPIC_FDI_FLAGS, itf.TOPIC_FDI_VERDICT, itf.TOPIC_FDI_VERDICT_HISTORY,
                *itf.FDI_DIAGNOSTIC_TOPICS)
#: period of the publishing timer [s]: each tick publishes every message due by then
TICK_S = 0.001
#: messages published per tick at most (``rate`` 0), so that a stop request is seen in time
BURST = 1000
#: how long the publishers wait at the end for their readers' acknowledgements [s]
ACK_TIMEOUT_S = 10.0


class PlayError(ValueError):
    """The bag cannot be played as asked (missing, unreadable, topic not in it)."""


def load_bag(path: str, topics=None) -> tuple[list, dict]:
    """``([(time_ns, topic, raw cdr), ...] by time, {topic: type})`` of a bag."""
    p = Path(path)
    if not p.exists():
        raise PlayError(f'{p}: no such bag')
    try:
        reader = BagReader(p)
        have = reader.topics
        wanted = list(topics) if topics else [t for t in have if t in itf.TOPIC_TYPES
                                              and t not in NOT_REPLAYED]
        lacking = [t for t in wanted if t not in have]
        if lacking:
            raise PlayError(f'{p}: no topic {lacking[0]} (has {", ".join(sorted(have))})')
        times = SampleTimes()
        for topic in wanted:
            times.add_topic(topic, have[topic])
        items = [(times.log_time(m.topic, m.raw, m.log_time_ns), m.topic, bytes(m.raw))
                 for m in reader.messages(wanted)]
    except BagError as err:
        raise PlayError(f'{p}: cannot read the bag: {err}') from err
    # by sample time, ties in bag order (a bag of this recorder is in that order already; an
    # older one, stamped at take time, can lag one topic behind the others after a stall)
    items.sort(key=lambda x: x[0])
    return items, {t: have[t] for t in wanted}


class PlayNode(Node):
    """Publishers for the recorded topics, the start-up wait and the timed publishing.

    ``items`` are the messages ``(time_ns, topic, raw cdr)`` by time, ``types`` the type of each
    topic; the node plays them once its readers are there (at most ``start_timeout_s`` of wall
    time after it was built; later it ends with ``exit_code`` 1) and sets ``finished`` after
    the last one.
    """

    def __init__(self, items: list, types: dict, rate: float, start_timeout_s: float = 60.0, *,
                 context: Context | None = None, node_name: str = itf.NODE_PLAY,
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        self.rate = self.declare_parameter('rate', float(rate), ParameterDescriptor(
            description='playback speed factor [-]: 1.0 real time, 0 as fast as possible',
            read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e4)])).value
        self.observers = declare_observers(self)
        self.wait_for = set(self.declare_parameter('wait_for', Parameter.Type.STRING_ARRAY,
                                                   ParameterDescriptor(
                                                       description='nodes that must announce '
                                                       '/joint/ready first',
                                                       read_only=True)).value or [])
        self.pubs = {t: self.create_publisher(itf.msg_class(ty), t, itf.TOPIC_QOS.get(
            t, itf.QOS_STREAM)) for t, ty in types.items()}
        self.counts = {t: 0 for t in types}
        self.ready_nodes: set[str] = set()
        self.create_subscription(itf.String, itf.TOPIC_READY,
                                 lambda m: self.ready_nodes.add(m.data), itf.QOS_READY_READER)
        self.items = items
        self.start_timeout_s = start_timeout_s
        self.wall_s = 0.0
        self.finished = False
        self.exit_code = 0
        self._next = 0                  # index of the next item to publish
        self._t0 = 0.0
        self._deadline = time.monotonic() + start_timeout_s
        self._timer = self.create_timer(0.05, self._wait_for_readers, clock=steady_clock())

    def matched(self) -> bool:
        """Every publisher has its readers and the awaited nodes have announced themselves."""
        return self.wait_for <= self.ready_nodes and all(
            p.get_subscription_count() >= self.observers for p in self.pubs.values())

    def _wait_for_readers(self) -> None:
        if self.matched():
            self._timer.cancel()
            self._t0 = time.perf_counter()
            self._timer = self.create_timer(TICK_S, self._tick, clock=steady_clock())
            self._tick()
        elif time.monotonic() > self._deadline:
            self._timer.cancel()
            print(f'play: readers not matched within {self.start_timeout_s} s '
                  f'(observers {self.observers}, wait_for {sorted(self.wait_for)})',
                  file=sys.stderr)
            self.exit_code = 1
            self.finished = True

    def due_until(self, elapsed_s: float) -> int:
        """Index after the last item due ``elapsed_s`` of wall time after the first one."""
        if self.rate <= 0.0:
            return min(self._next + BURST, len(self.items))
        s0 = self.items[0][0]
        n = self._next
        while n < len(self.items) and (self.items[n][0] - s0) * 1e-9 / self.rate <= elapsed_s:
            n += 1
        return n

    def _tick(self) -> None:
        """Publish every message that is due now (scaled by ``rate``)."""
        end = self.due_until(time.perf_counter() - self._t0) if self.items else 0
        for _, topic, raw in self.items[self._next:end]:
            self.pubs[topic].publish(raw)
            self.counts[topic] += 1
        self._next = end
        if end >= len(self.items):
            self._timer.cancel()
            self.wall_s = time.perf_counter() - self._t0
            self.finished = True

    def close(self) -> None:
        """Print the published counts and the ``play:`` line (read by the benchmark, tests)."""
        for topic in sorted(self.counts):
            print(f'published {topic} {self.counts[topic]}')
        print(f'play: messages={sum(self.counts.values())} of {len(self.items)} '
              f'wall_s={self.wall_s:.3f} rate={self.rate:g}', flush=True)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``play``; returns 2 for a bad bag, 1 if the readers never came."""
    argv = list(sys.argv if argv is None else argv)
    ap = argparse.ArgumentParser(prog='play', description=__doc__.splitlines()[0])
    ap.add_argument('bag', help='bag folder (rosbag2 MCAP or sqlite3)')
    ap.add_argument('--rate', type=float, default=1.0,
                    help='speed factor: 1.0 real time (default), 0 as fast as possible')
    ap.add_argument('--topics', nargs='+', help='topics to play (default: every graph topic '
                    'but the FDI outputs and /joint/ready)')
    ap.add_argument('--start-timeout', type=float, default=60.0,
                    help='wait at most this long for the readers [s]')
    args = ap.parse_args(remove_ros_args(argv)[1:])
    if not args.rate >= 0.0:
        print(f'play: --rate must be >= 0, got {args.rate}', file=sys.stderr)
        return 2
    try:
        items, types = load_bag(args.bag, args.topics)
    except PlayError as err:
        print(f'play: {err}', file=sys.stderr)
        return 2
    make_node = functools.partial(PlayNode, items, types, args.rate, args.start_timeout)
    return run(make_node, argv, prog='play', ack_timeout_s=ACK_TIMEOUT_S)


if __name__ == '__main__':
    raise SystemExit(main())
