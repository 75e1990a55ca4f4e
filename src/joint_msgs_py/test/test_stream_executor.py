"""The StreamExecutor: streams taken in rounds, deadlines, the other entities, polled streams."""
import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header

from joint_msgs_py import codec
from joint_msgs_py import interface as itf
from joint_msgs_py.node_tools import (
    OTHERS_SLACK_NS, POLL_SLICE, StreamExecutor, StreamGroup, add_deadline, add_round_end,
    stream_subscription,
)
from joint_msgs_py.testing.ros import private_context, spin_until

DOMAIN = 206


@pytest.fixture
def context():
    with private_context(DOMAIN) as ctx:
        yield ctx


def _pair(context, name, topics, got, period_s=None):
    """A writer node with a publisher per topic, a reader node with a stream per topic."""
    writer = Node(f'{name}_writer', context=context)
    reader = Node(f'{name}_reader', context=context)
    if period_s is not None:
        reader.stream_period_s = period_s
    pubs = {t: writer.create_publisher(Header, t, itf.QOS_STREAM) for t in topics}
    for t in topics:
        stream_subscription(reader, Header, t, lambda data, t=t: got.append(
            (t, deserialize_message(data, Header).frame_id)), itf.QOS_STREAM)
    deadline = time.monotonic() + 10.0
    while any(p.get_subscription_count() < 1 for p in pubs.values()):
        assert time.monotonic() < deadline, 'readers did not match'
        time.sleep(0.01)
    return writer, reader, pubs


def test_streams_are_taken_in_turn_one_message_of_each(context):
    got = []
    writer, reader, pubs = _pair(context, 'turns', ['/stream_a', '/stream_b'], got)
    for i in range(5):
        pubs['/stream_a'].publish(codec.header_bytes(i, f'a{i}'))
    for i in range(5):
        pubs['/stream_b'].publish(codec.header_bytes(i, f'b{i}'))
    time.sleep(0.2)                         # both backlogs queued before the first round
    ex = StreamExecutor(context=context)
    ex.add_node(reader)
    assert spin_until(ex, lambda: len(got) == 10, 5.0)
    # round robin: a sample's messages stay together although one topic queued first
    assert [f for _, f in got] == [x for i in range(5) for x in (f'a{i}', f'b{i}')]
    assert ex.taken == 10
    ex.shutdown()
    writer.destroy_node()
    reader.destroy_node()


def test_a_round_end_sees_the_whole_round_and_only_rounds_that_took_messages(context):
    """add_round_end: called once after every round that took messages, with all of them."""
    got, ends = [], []
    writer, reader, pubs = _pair(context, 'ends', ['/stream_e1', '/stream_e2'], got)
    assert add_round_end(reader, lambda: None) is False         # no StreamExecutor yet
    ex = StreamExecutor(context=context)
    ex.add_node(reader)
    assert add_round_end(reader, lambda: ends.append(len(got)))
    for i in range(4):
        pubs['/stream_e1'].publish(codec.header_bytes(i, f'x{i}'))
        pubs['/stream_e2'].publish(codec.header_bytes(i, f'y{i}'))
    time.sleep(0.2)                         # all eight queued before the first round
    assert spin_until(ex, lambda: len(got) == 8, 5.0)
    assert ends == [8]                      # one round took them all, then one call
    for _ in range(5):
        ex.spin_once(timeout_sec=0.01)      # rounds without messages: no call
    assert ends == [8]
    pubs['/stream_e1'].publish(codec.header_bytes(9, 'z'))
    assert spin_until(ex, lambda: len(ends) == 2, 5.0)
    assert ends == [8, 9]
    ex.remove_node(reader)                  # removed with its node
    assert ex._round_end == []
    ex.shutdown()
    writer.destroy_node()
    reader.destroy_node()


def test_a_stream_subscription_runs_under_any_executor_unless_claimed(context):
    got = []
    writer, reader, pubs = _pair(context, 'plain', ['/stream_plain'], got)
    group = next(s.callback_group for s in reader.subscriptions
                 if isinstance(s.callback_group, StreamGroup))
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(reader)
    assert not group.claimed
    pubs['/stream_plain'].publish(codec.header_bytes(1, 'x'))
    assert spin_until(ex, lambda: got == [('/stream_plain', 'x')], 5.0)
    ex.remove_node(reader)
    assert add_deadline(reader, lambda now: None, 0) is False      # no StreamExecutor
    sx = StreamExecutor(context=context)
    sx.add_node(reader)
    assert group.claimed
    sx.remove_node(reader)
    assert not group.claimed
    writer.destroy_node()
    reader.destroy_node()


def test_deadlines_run_at_or_after_their_absolute_time_and_in_order(context):
    node = Node('deadlines', context=context)
    ex = StreamExecutor(context=context)
    ex.add_node(node)
    calls = []
    period = 2_000_000
    t0 = time.monotonic_ns() + period

    def tick(now_ns):
        k = len(calls)
        calls.append((t0 + k * period, now_ns))
        return t0 + (k + 1) * period if k + 1 < 10 else None

    assert add_deadline(node, tick, t0)
    assert spin_until(ex, lambda: len(calls) == 10, 5.0)
    # never early; the next deadline is the absolute one returned (no drift from lateness)
    assert all(now >= due for due, now in calls)
    assert [due for due, _ in calls] == [t0 + k * period for k in range(10)]
    ex.spin_once(timeout_sec=0.02)
    assert len(calls) == 10                 # None ended it
    ex.shutdown()
    node.destroy_node()


def test_timers_and_services_still_run_beside_streams(context):
    from std_srvs.srv import Trigger
    got = []
    writer, reader, pubs = _pair(context, 'others', ['/stream_o'], got)
    ticks = []
    reader.create_timer(0.01, lambda: ticks.append(1))
    reader.create_service(Trigger, '/stream_trigger', lambda req, res: setattr(
        res, 'success', True) or res)
    client = writer.create_client(Trigger, '/stream_trigger')
    assert client.wait_for_service(timeout_sec=5.0)
    ex = StreamExecutor(context=context)
    ex.add_node(reader)
    future = client.call_async(Trigger.Request())
    wex = SingleThreadedExecutor(context=context)
    wex.add_node(writer)

    def both():
        wex.spin_once(timeout_sec=0)
        return future.done() and len(ticks) >= 3
    assert spin_until(ex, both, 5.0)
    assert future.result().success
    pubs['/stream_o'].publish(codec.header_bytes(2, 'y'))
    assert spin_until(ex, lambda: got == [('/stream_o', 'y')], 5.0)
    ex.shutdown()
    wex.shutdown()
    writer.destroy_node()
    reader.destroy_node()


def test_polled_streams_are_emptied_in_one_round_per_period(context):
    got = []
    writer, reader, pubs = _pair(context, 'polled', ['/stream_p', '/stream_q'], got,
                                 period_s=0.5)
    ex = StreamExecutor(context=context)
    ex.add_node(reader)
    ex.spin_once(timeout_sec=0.01)          # the first round (nothing queued yet)
    rounds = ex.rounds
    for i in range(20):
        pubs['/stream_p'].publish(codec.header_bytes(i, f'p{i}'))
        pubs['/stream_q'].publish(codec.header_bytes(i, f'q{i}'))
    assert spin_until(ex, lambda: len(got) == 40, 5.0)
    # slices of POLL_SLICE from one poll tick (or two), not a round per message
    assert ex.rounds - rounds <= 2 * (40 // POLL_SLICE + 1)
    assert [f for t, f in got if t == '/stream_p'] == [f'p{i}' for i in range(20)]
    ex.shutdown()
    writer.destroy_node()
    reader.destroy_node()


def test_the_collector_runs_in_the_executor_while_automatic_collection_is_off(context):
    import gc
    from joint_msgs_py.node_tools import GC_ALLOCATIONS
    node = Node('gc_probe', context=context)      # no streams: the generic executor's path
    ex = StreamExecutor(context=context)
    ex.add_node(node)
    gc.disable()
    try:
        gc.collect()
        for _ in range(GC_ALLOCATIONS + 10):      # cycles: only a collection frees them
            cycle = []
            cycle.append(cycle)
        del cycle
        ex.spin_once(timeout_sec=0.01)
        assert ex.gc_runs == 1
        assert gc.get_count()[0] < GC_ALLOCATIONS
    finally:
        gc.enable()
        ex.shutdown()
        node.destroy_node()


def _busy_loop(node, ex, period_ns: int, busy_ns: int, calls: list) -> None:
    """A deadline every ``period_ns`` that works ``busy_ns`` of it: never OTHERS_SLACK_NS left."""
    t0 = time.monotonic_ns() + period_ns

    def tick(now_ns):
        calls.append(now_ns)
        end = time.monotonic_ns() + busy_ns
        while time.monotonic_ns() < end:
            pass
        return t0 + len(calls) * period_ns
    assert add_deadline(node, tick, t0)


def test_parameter_services_are_answered_beside_a_loop_without_slack(context):
    """The `ros2 param list` of a real-time loop: answered although the slack never comes.

    The loop's deadline callback leaves 0.4 ms of each 1 ms period, less than the
    OTHERS_SLACK_NS a round of the other entities waits for; held off OTHERS_STARVE_NS, the
    services are answered anyway, straight from the cheap wait (without the generic round).
    """
    from rcl_interfaces.srv import GetParameters, ListParameters
    assert OTHERS_SLACK_NS > 400_000
    node = Node('busy_loop', context=context, parameter_overrides=[])
    node.declare_parameter('gain', 2.5)
    ex = StreamExecutor(context=context)
    ex.add_node(node)
    calls = []
    _busy_loop(node, ex, 1_000_000, 600_000, calls)
    client_node = Node('param_client', context=context)
    cex = SingleThreadedExecutor(context=context)
    cex.add_node(client_node)
    lister = client_node.create_client(ListParameters, '/busy_loop/list_parameters')
    getter = client_node.create_client(GetParameters, '/busy_loop/get_parameters')
    assert lister.wait_for_service(timeout_sec=5.0) and getter.wait_for_service(timeout_sec=5.0)
    spin_until(ex, lambda: False, 0.2)      # the loop under way, its start's slack long gone
    before = len(calls)
    listed = lister.call_async(ListParameters.Request())
    got = getter.call_async(GetParameters.Request(names=['gain']))

    def answered():
        cex.spin_once(timeout_sec=0)
        return listed.done() and got.done()
    assert spin_until(ex, answered, 10.0)
    assert 'gain' in listed.result().result.names
    assert got.result().values[0].double_value == 2.5
    assert before > 100 and len(calls) > before     # the loop ran on beside the services
    ex.shutdown()
    cex.shutdown()
    client_node.destroy_node()
    node.destroy_node()


def test_a_loop_without_slack_does_not_spin_between_its_deadlines(context):
    """Other entities due but no slack: the executor waits for the next deadline.

    Counted, not timed: about one spin_once call per deadline (the wait sleeps until it).  A
    wait with no timeout came back at once and polled until the deadline: about four calls
    per period here, more on a faster machine.
    """
    node = Node('no_spin', context=context)
    ex = StreamExecutor(context=context)
    ex.add_node(node)
    calls = []
    _busy_loop(node, ex, 2_000_000, 1_500_000, calls)
    spins = 0
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
        spins += 1
    assert len(calls) > 20
    assert spins < 2 * len(calls), (spins, len(calls))
    ex.shutdown()
    node.destroy_node()
