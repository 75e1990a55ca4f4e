"""Play node ``play``: republish a recorded bag on the graph's topics at the recording's timing.

    play <bag> [--rate 1.0] [--topics T ...] [--ros-args -p observers:=1 -p wait_for:=[joint_fdi]]

Every message goes out unchanged (the recorded CDR bytes) with the topic's QoS of
:mod:`joint_msgs_py.interface`, ordered by and at its header stamp (log time for messages
without a header; ties in bag order) relative to the first one, divided by ``rate`` (1.0 = real
time, 0 = as fast as possible). Before the first message the node waits until each publisher is
matched by ``observers`` readers and the nodes of ``wait_for`` have announced themselves on
/joint/ready, so nothing is lost. At the end it waits (bounded) for the acks and prints
``published <topic> <n>`` lines and a ``play:`` line. A missing or unreadable bag exits with 2.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from joint_msgs_py import interface as itf
from joint_msgs_py.node_tools import declare_observers

#: never replayed by default: the live FDI's outputs and the start-up handshake
NOT_REPLAYED = (itf.TOPIC_READY, itf.TOPIC_DIAGNOSTICS, itf.TOPIC_FDI_RESIDUALS,
                itf.TOPIC_FDI_FLAGS, itf.TOPIC_FDI_VERDICT, *itf.FDI_DIAGNOSTIC_TOPICS)


class PlayError(ValueError):
    """The bag cannot be played as asked (missing, unreadable, topic not in it)."""


def load_bag(path: str, topics=None) -> tuple[list, dict]:
    """``([(time_ns, topic, raw cdr), ...] by time, {topic: type})`` of a bag."""
    from rosbags.highlevel import AnyReader
    p = Path(path)
    if not p.exists():
        raise PlayError(f'{p}: no such bag')
    try:
        with AnyReader([p]) as reader:
            have = {c.topic: c.msgtype for c in reader.connections}
            wanted = list(topics) if topics else [t for t in have if t in itf.TOPIC_TYPES
                                                  and t not in NOT_REPLAYED]
            lacking = [t for t in wanted if t not in have]
            if lacking:
                raise PlayError(f'{p}: no topic {lacking[0]} (has {", ".join(sorted(have))})')
            conns = [c for c in reader.connections if c.topic in wanted]
            items = []
            for c, log_ns, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, c.msgtype)
                st = getattr(getattr(msg, 'header', None), 'stamp', None) or \
                    getattr(msg, 'clock', None)
                t_ns = int(st.sec) * itf.NS_PER_S + int(st.nanosec) if st is not None else log_ns
                items.append((t_ns, c.topic, bytes(raw)))
        # by time, ties in bag order: the recorder takes its queues in turns, so after a stall
        # its bag order can lag one topic behind the others; the graph sent them by stamp
        items.sort(key=lambda x: x[0])
    except PlayError:
        raise
    except Exception as err:            # rosbags raises its own error types per storage
        raise PlayError(f'{p}: cannot read the bag: {err}') from err
    return items, {t: have[t] for t in wanted}


class PlayNode(Node):
    """Publishers for the recorded topics and the start-up wait."""

    def __init__(self, types: dict, rate: float) -> None:
        super().__init__('joint_play')
        self.rate = self.declare_parameter('rate', float(rate), ParameterDescriptor(
            description='playback speed factor [-]: 1.0 real time, 0 as fast as possible',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e4)])).value
        self.observers = declare_observers(self)
        self.wait_for = set(self.declare_parameter('wait_for', Parameter.Type.STRING_ARRAY,
                                                   ParameterDescriptor(
                                                       description='nodes that must announce '
                                                       '/joint/ready first')).value or [])
        self.pubs = {t: self.create_publisher(itf.msg_class(ty), t, itf.TOPIC_QOS.get(
            t, itf.QOS_STREAM)) for t, ty in types.items()}
        self.counts = {t: 0 for t in types}
        self.ready_nodes: set[str] = set()
        self.create_subscription(itf.String, itf.TOPIC_READY,
                                 lambda m: self.ready_nodes.add(m.data), itf.QOS_LATCHED)
        self.wall_s = 0.0

    def matched(self) -> bool:
        """Every publisher has its readers and the awaited nodes have announced themselves."""
        return self.wait_for <= self.ready_nodes and all(
            p.get_subscription_count() >= self.observers for p in self.pubs.values())

    def play(self, items: list) -> None:
        """Publish every message at its time (scaled by ``rate``)."""
        if not items:
            return
        t0, s0 = time.perf_counter(), items[0][0]
        for t_ns, topic, raw in items:
            if self.rate > 0.0:
                delay = t0 + (t_ns - s0) * 1e-9 / self.rate - time.perf_counter()
                if delay > 0.0:
                    time.sleep(delay)
            self.pubs[topic].publish(raw)
            self.counts[topic] += 1
        self.wall_s = time.perf_counter() - t0
        for p in self.pubs.values():
            p.wait_for_all_acked(Duration(seconds=10.0))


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
    rclpy.init(args=argv)
    node = None
    code = 0
    try:
        try:
            node = PlayNode(types, args.rate)
        except (ValueError, ParameterException) as err:
            print(f'play: invalid parameters: {err}', file=sys.stderr)
            return 2
        executor = EventsExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + args.start_timeout
        while rclpy.ok() and not node.matched() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if node.matched():
            node.play(items)
        else:
            print(f'play: readers not matched within {args.start_timeout} s '
                  f'(observers {node.observers}, wait_for {sorted(node.wait_for)})',
                  file=sys.stderr)
            code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            for topic in sorted(node.counts):
                print(f'published {topic} {node.counts[topic]}')
            print(f'play: messages={sum(node.counts.values())} of {len(items)} '
                  f'wall_s={node.wall_s:.3f} rate={node.rate:g}', flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    raise SystemExit(main())
