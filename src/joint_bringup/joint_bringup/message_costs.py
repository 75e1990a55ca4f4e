"""What one message costs in rclpy + Fast DDS, in this process: the graph's per-message budget.

Measured on a ``sensor_msgs/JointState`` with two joints (the shape of the sensor topics), in a
private context on its own ROS domain, one process, ``n`` messages per figure (the median of
``repeats`` rounds, microseconds per message):

- ``publish(msg)`` and ``publish(bytes)`` (the message serialized once) with two local readers;
- ``take`` typed (CDR -> Python message) and raw (the bytes only), from a deep reader queue;
- the dispatch of one message to its callback by ``SingleThreadedExecutor.spin_once`` and by
  ``rclpy.experimental.EventsExecutor.spin_once``;
- a ping-pong round trip between two nodes of the process, with each executor.

Prints a table; asserts nothing (a benchmark, not a test).
"""
from __future__ import annotations

import argparse
from collections.abc import Callable
import statistics
import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from joint_msgs_py import interface as itf

TOPIC = '/message_costs/state'
DOMAIN_ID = 229
#: the executors whose dispatch and round trip are measured
EXECUTORS = (('SingleThreadedExecutor', SingleThreadedExecutor),
             ('EventsExecutor', EventsExecutor))


def _qos(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _message() -> JointState:
    msg = itf.joint_state_msg(0, 'link', position=0.1, velocity=0.2, effort=0.3)
    msg.name.append('motor')
    msg.position.append(1.0)
    msg.velocity.append(2.0)
    msg.effort.append(3.0)
    return msg


def _per_message_us(run: Callable[[], None], n: int, repeats: int) -> float:
    """Median over ``repeats`` of the time ``run()`` takes, per message (``n`` each) [us]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(times)


def _matched(pub, count: int, context: Context, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while pub.get_subscription_count() < count:
        if time.monotonic() > deadline:
            raise RuntimeError(f'{pub.topic_name}: {count} reader(s) did not match in '
                               f'{timeout_s} s')
        time.sleep(0.01)


def measure(n: int = 2000, repeats: int = 5, domain_id: int = DOMAIN_ID) -> list[tuple[str, float]]:
    """``[(operation, us per message)]`` of the operations listed in the module docstring."""
    if n < 1 or repeats < 1:
        raise ValueError('n and repeats must be >= 1')
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    nodes: list[Node] = []
    try:
        def node(name):
            nodes.append(Node(name, context=context, start_parameter_services=False,
                              enable_rosout=False))
            return nodes[-1]
        msg, rows = _message(), []
        data = serialize_message(msg)
        writer = node('cost_writer')
        pub = writer.create_publisher(JointState, TOPIC, _qos(n))
        readers = [node(f'cost_reader_{i}').create_subscription(
            JointState, TOPIC, lambda _m: None, _qos(n), raw=i == 1) for i in range(2)]
        _matched(pub, 2, context)
        rows.append(('publish(msg), two local readers',
                     _per_message_us(lambda: [pub.publish(msg) for _ in range(n)], n, repeats)))
        rows.append(('publish(bytes) (pre-serialized CDR), two local readers',
                     _per_message_us(lambda: [pub.publish(data) for _ in range(n)], n, repeats)))

        for label, sub, raw in (('take, typed (CDR -> Python message)', readers[0], False),
                                ('take, raw (bytes only)', readers[1], True)):
            rows.append((label, statistics.median(
                _take_us(pub, data, sub, raw, n) for _ in range(repeats))))
        for n_ in nodes[1:]:
            n_.destroy_node()
        del nodes[1:]
        rows += _dispatch(context, pub, data, n, repeats, node)
        rows += _ping_pong(context, node, max(n // 10, 1), repeats)
        return rows
    finally:
        for n_ in nodes:
            n_.destroy_node()
        rclpy.try_shutdown(context=context)


def _take_us(pub, data: bytes, sub, raw: bool, n: int) -> float:
    """Publish ``n``, let them arrive, take all of them from ``sub``: us per message taken."""
    for _ in range(n):
        pub.publish(data)
    time.sleep(0.05)                    # let the middleware deliver them
    got = 0
    t0 = time.perf_counter()
    with sub.handle:
        while sub.handle.take_message(sub.msg_type, raw) is not None:
            got += 1
    return (time.perf_counter() - t0) / max(got, 1) * 1e6


def _dispatch(context, pub, data, n, repeats, node) -> list[tuple[str, float]]:
    rows = []
    for name, cls in EXECUTORS:
        got = []
        reader = node(f'cost_dispatch_{name}')
        reader.create_subscription(JointState, TOPIC, got.append, _qos(n))
        ex = cls(context=context)
        ex.add_node(reader)
        _matched(pub, 1, context)
        vals = []
        for _ in range(repeats):
            got.clear()
            for _ in range(n):
                pub.publish(data)
            time.sleep(0.05)
            t0 = time.perf_counter()
            while len(got) < n:
                ex.spin_once(timeout_sec=1.0)
            vals.append((time.perf_counter() - t0) / n * 1e6)
        rows.append((f'callback dispatch, {name}.spin_once', statistics.median(vals)))
        ex.shutdown()
        reader.destroy_node()
    return rows


def _ping_pong(context, node, n, repeats) -> list[tuple[str, float]]:
    rows = []
    for name, cls in EXECUTORS:
        a, b = node(f'cost_ping_{name}'), node(f'cost_pong_{name}')
        pong = b.create_publisher(JointState, '/message_costs/pong', _qos(10))
        b.create_subscription(JointState, '/message_costs/ping', pong.publish, _qos(10))
        got = []
        ping = a.create_publisher(JointState, '/message_costs/ping', _qos(10))
        a.create_subscription(JointState, '/message_costs/pong', got.append, _qos(10))
        ex = cls(context=context)
        ex.add_node(a)
        ex.add_node(b)
        _matched(ping, 1, context)
        _matched(pong, 1, context)
        rows.append((f'ping-pong round trip, two nodes, {name}', _per_message_us(
            lambda ex=ex, ping=ping, got=got: _round_trips(ex, ping, got, n), n, repeats)))
        ex.shutdown()
    return rows


def _round_trips(ex, ping, got: list, n: int) -> None:
    """``n`` pings, each answered (the pong spun in) before the next goes out."""
    msg = _message()
    for k in range(n):
        ping.publish(msg)
        while len(got) <= k:
            ex.spin_once(timeout_sec=1.0)
    got.clear()


def print_table(rows: list[tuple[str, float]]) -> None:
    """The figures as a Markdown table."""
    print('| operation (JointState, two joints, one process) | us per message |')
    print('|---|---|')
    for label, us in rows:
        print(f'| {label} | {us:.1f} |')


def main(argv: list[str] | None = None) -> int:
    """``python -m joint_bringup.message_costs``: print the per-message cost table."""
    ap = argparse.ArgumentParser(prog='message_costs', description=__doc__.splitlines()[0])
    ap.add_argument('--n', type=int, default=2000, help='messages per figure (default 2000)')
    ap.add_argument('--repeats', type=int, default=5, help='rounds per figure (median)')
    ap.add_argument('--domain-id', type=int, default=DOMAIN_ID)
    a = ap.parse_args(argv)
    try:
        print_table(measure(a.n, a.repeats, a.domain_id))
    except (ValueError, RuntimeError) as err:
        print(f'message_costs: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
