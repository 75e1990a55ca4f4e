"""Recorder node: every subscribed topic, serialized and unchanged, into a rosbag2 MCAP bag.

The subscriptions (raw bytes; deep, reliable, TRANSIENT_LOCAL where latched) are stream
subscriptions (:func:`joint_msgs_py.node_tools.stream_subscription`): the process's
StreamExecutor empties all of them every ``poll_period_s`` in one round, without an executor
dispatch or a wait per message.

The start-up handshake ``/joint/ready`` is not recorded (:data:`NOT_RECORDED`; name it in
``topics`` to record it).

Log time = the message's sample time: its ``header.stamp`` (a Clock's ``clock``), read from the
recorded bytes (:class:`joint_msgs_py.bag.SampleTimes`), so a 1 kHz topic has 1 kHz log times
and viewers that plot by log time (Foxglove, PlotJuggler) and ``ros2 bag play`` see each sample
at its own time.  A message without a stamp (std_msgs/String topics such as /joint/faults/active,
/joint/fdi/verdict, or a zero stamp) gets the run's time when it is taken: while
/clock is recorded the newest /clock stamp taken so far (the plant time; 0 before the first) --
no /clock subscription of rclpy's time source, which would cost a dispatch per period --
otherwise the node clock (system time, or sim time with ``use_sim_time:=true``).  The MCAP
publish time equals the log time (rosbag2 writes the receive time as log time and the earlier
send time as publish time; a publish time after the log time is what ``pymcap-cli doctor``
warns about), and the MCAP ``sequence`` is the recorder's take count, which keeps the order in
which the messages came.  Chunks are zstd-compressed (parameter ``compression``), each sorted by
log time; ``reorder_window_s`` lets a chunk wait for slightly late messages (see
:class:`joint_msgs_py.bag.writer.McapStream`).  The bag layer (``joint_msgs_py.bag``) writes a
message out at most 0.25 s after it came, so a killed recorder leaves a bag that ``bag_reindex``
repairs.  On SIGINT/SIGTERM the node takes what the middleware
already holds (the drain hook of :func:`joint_msgs_py.node_tools.run`), closes the bag, prints
``recorded <topic> <count>`` per topic and writes ``<bag>/record_summary.yaml``.
"""
from __future__ import annotations

import importlib
from pathlib import Path
import sys
import time

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
import yaml

from joint_msgs_py import interface
from joint_msgs_py.bag import BagError, BagWriter, SampleTimes
from joint_msgs_py.bag.writer import COMPRESSIONS
from joint_msgs_py.node_tools import Component, run_many, stream_subscription

DISCOVERY_PERIOD_S = 0.5
#: never picked up by discovery (name them in ``topics`` to record them anyway)
#: graph plumbing, not recorded unless named in ``topics``: the start-up handshake, whose
#: announcements repeat every 0.25 s until the run starts (during a first start that compiles
#: the kernels, a minute of lone tiny chunks: pymcap-cli doctor's SMALL_CHUNKS)
NOT_RECORDED = (interface.TOPIC_READY,)
DISCOVERY_EXCLUDED = ('/rosout', '/parameter_events', *NOT_RECORDED)
DRAIN_LIMIT = interface.QOS_RECORDER_DEPTH   # messages taken per poll at most
DRAIN_IDLE_S = 0.5      # at the end: record until no stream message came for this long [s]
DRAIN_LIMIT_S = 8.0     # ... and for this long at most [s]
REORDER_WINDOW_MAX_S = 2.0


def _msg_class(msgtype: str) -> type:
    """Message class of 'pkg/msg/Type'."""
    pkg, _, name = msgtype.partition('/msg/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


class RecorderNode(Node):
    """Record the interface topics, and discovered ones, into a bag."""

    def __init__(self, *, context: Context | None = None,
                 node_name: str = interface.NODE_RECORDER,
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)

        def declare(name: str, default, text: str, **extra):
            return self.declare_parameter(name, default, ParameterDescriptor(
                description=text, read_only=True, **extra)).value
        bag_path = declare('bag_path', '', 'bag folder to create (must not exist or be empty)')
        topics = declare('topics', [t for t in interface.TOPIC_TYPES if t not in NOT_RECORDED],
                         'topics to record (default: every topic of joint_msgs_py.interface '
                         'but the start-up handshake /joint/ready)')
        self._discover = declare('discover', True, 'also record every other topic that appears '
                                 f'in the graph (polled every {DISCOVERY_PERIOD_S} s)')
        params_file = declare('params_file', '', "path of the run's parameter file, stored as "
                              'params.yaml in the bag ("" = none)')
        self.stream_period_s = declare(
            'poll_period_s', 0.01, 'period (s, steady clock) of taking the received messages, '
            'every subscription emptied in one round (0: each message at once; log-time '
            'resolution vs. CPU)', floating_point_range=[
                FloatingPointRange(from_value=0.0, to_value=0.1)])
        compression = declare('compression', 'zstd', 'chunk compression of the bag: '
                              f'{" or ".join(COMPRESSIONS)} (zstd: about 4x smaller)')
        reorder_s = declare(
            'reorder_window_s', 0.2, 'log-time span (s) behind the newest message within which '
            'a chunk waits (at most its 0.25 s) for late messages, so that chunks stay in '
            'log-time order (0: no wait)', floating_point_range=[
                FloatingPointRange(from_value=0.0, to_value=REORDER_WINDOW_MAX_S)])
        if not bag_path:
            raise BagError('parameter bag_path is required (the bag folder to create)')
        if compression not in COMPRESSIONS:
            raise BagError(f'parameter compression must be one of {", ".join(COMPRESSIONS)}, '
                           f'got {compression!r}')
        try:
            params_yaml = Path(params_file).read_text() if params_file else None
        except OSError as err:
            raise BagError(f'params_file {params_file}: {err}') from err
        self._bag = BagWriter(bag_path, params_yaml=params_yaml, compression=compression,
                              reorder_window_s=reorder_s)
        self._times = SampleTimes()
        self._subs: list = []
        self._clock_ns: int | None = None   # the newest /clock stamp taken (log time)
        self._volatile: set[str] = set()    # topics whose messages are a stream
        self._streamed = 0                  # messages of those recorded so far
        self._wanted = set(topics)
        self._skipped: set[str] = set()
        self._drained = 0               # messages taken by the drain hook at shutdown
        for topic in topics:
            if topic in interface.TOPIC_TYPES:      # others wait for discovery to know the type
                self._subscribe(topic, interface.TOPIC_TYPES[topic], interface.recorder_qos(topic),
                                interface.TOPIC_QOS[topic])
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # an idle bag still gets its last chunk out in time
        self.create_timer(0.05, self._bag.flush_if_due, clock=steady)
        self.create_timer(DISCOVERY_PERIOD_S, self._discover_topics, clock=steady)
        self.get_logger().info(f'recording {len(self._subs)} topics to {bag_path}')

    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile, offered) -> None:
        try:
            cls = _msg_class(msgtype)
            self._bag.add_topic(topic, msgtype, offered)
            self._times.add_topic(topic, msgtype)
        except (ImportError, AttributeError, BagError) as err:
            self._skipped.add(topic)
            self.get_logger().warning(f'not recording {topic} ({msgtype}): {err}')
            return
        sub = stream_subscription(self, cls, topic, lambda data, t=topic: self._write(t, data),
                                  qos)
        if qos.durability == DurabilityPolicy.VOLATILE:
            self._volatile.add(topic)
        self._subs.append((sub, topic))

    def _run_time_ns(self) -> int:
        """The run's time now: the newest /clock stamp while /clock is recorded, else the clock."""
        if self._clock_ns is not None or interface.TOPIC_CLOCK in self._bag.topics:
            return self._clock_ns or 0
        return self.get_clock().now().nanoseconds

    def _write(self, topic: str, data: bytes) -> None:
        if topic == interface.TOPIC_CLOCK:
            try:
                self._clock_ns = max(self._clock_ns or 0, interface.cdr_stamp_ns(data))
            except interface.InterfaceError:
                pass        # recorded as it came; the run's time stays
        self._bag.write(topic, self._times.log_time(topic, data, self._run_time_ns()), data)
        if topic in self._volatile:
            self._streamed += 1

    def _discover_topics(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._bag.topics or topic in self._skipped or not (
                    topic in self._wanted or self._discover and topic not in DISCOVERY_EXCLUDED
                    and not topic_or_service_is_hidden(topic)):
                continue
            offered = [p.qos_profile for p in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue        # only subscribers so far: wait for a publisher and its QoS
            if len(types) != 1:
                self._skipped.add(topic)
                self.get_logger().warning(f'not recording {topic}: several types {types}')
                continue
            qos = interface.recorder_qos(topic)     # match every publisher
            if any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered):
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
            latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
            qos.durability = (DurabilityPolicy.TRANSIENT_LOCAL if latched
                              else DurabilityPolicy.VOLATILE)
            self._subscribe(topic, types[0], qos, offered)

    def drain(self, executor: Executor | None = None) -> None:
        """The drain hook at the end: record until the graph has been quiet, then take the rest.

        Alone, the recorder is stopped last and the graph is quiet already (one idle period).
        Beside the plant in one process (``loop_recorder``), the plant's end ends the spin
        while the FDI may still be evaluating its backlog: its last outputs are recorded here,
        for as long as they keep coming (up to ``DRAIN_LIMIT_S``).
        """
        if executor is not None and self.context.ok():
            # quiet: no message on a stream topic (the latched ones, /joint/ready say, repeat)
            t0 = last = time.perf_counter()
            seen = self._streamed
            while self.context.ok() and time.perf_counter() - last < DRAIN_IDLE_S and \
                    time.perf_counter() - t0 < DRAIN_LIMIT_S:
                executor.spin_once(timeout_sec=0.02)
                if self._streamed != seen:
                    seen, last = self._streamed, time.perf_counter()
        self._drained += self.take_all()

    def take_all(self) -> int:
        """Take and write whatever the subscriptions hold now (works after rclpy shut down)."""
        taken_n, busy = 0, True
        while busy and taken_n < DRAIN_LIMIT:
            busy = False
            for sub, topic in self._subs:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
                if taken is not None:
                    self._write(topic, taken[0])
                    taken_n += 1
                    busy = True
        return taken_n

    def close(self) -> None:
        """Drain, close the bag, print one line per topic and write record_summary.yaml."""
        if self._bag.closed:
            return
        try:
            drained = self._drained + self.take_all()
        finally:
            self._bag.close()
        counts = self._bag.counts
        # after an external shutdown the context is gone: log without the node's /rosout
        logger = self.get_logger() if self.context.ok() else rclpy.logging.get_logger(
            f'{self.get_name()}.shutdown')
        logger.info(f'closed {self._bag.path}: {sum(counts.values())} messages '
                    f'({drained} taken at shutdown)')
        for topic, count in counts.items():
            print(f'recorded {topic} {count}')
        sys.stdout.flush()
        summary = {'bag': str(self._bag.path), 'duration_s': self._bag.duration_ns * 1e-9,
                   'message_count': sum(counts.values()), 'topics': counts}
        (self._bag.path / 'record_summary.yaml').write_text(
            yaml.safe_dump(summary, sort_keys=False))


#: the node as a component (``joint_container recorder`` runs it beside others)
COMPONENT = Component(RecorderNode, 'recorder', (BagError,), drain=RecorderNode.drain)


def main(argv: list[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM; returns the exit code (2: bad parameters or bag path)."""
    return run_many([COMPONENT], argv)


if __name__ == '__main__':
    sys.exit(main())
