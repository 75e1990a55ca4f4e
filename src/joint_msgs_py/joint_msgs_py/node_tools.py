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
import gc
import heapq
import inspect
import os
import signal
import sys
import time
import weakref

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import InvalidHandle, ParameterException
from rclpy.executors import (
    ConditionReachedException, Executor, ExternalShutdownException, ShutdownException,
    SingleThreadedExecutor, TimeoutException,
)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from joint_msgs_py.interface import (
    QOS_HISTORY, QOS_LATCHED, STATE_HISTORY, TOPIC_READY, use_fastdds_profiles,
)

#: period of repeating the /joint/ready announcement until the run starts [s]
REPEAT_S = 0.25
#: how long a node at its end waits for each publisher's readers to acknowledge [s]
ACK_TIMEOUT_S = 5.0


def steady_clock() -> Clock:
    """A steady wall clock for start-up and watchdog timers (independent of /clock)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


def declare(node: Node, name: str, default, description: str):
    """Declare a node parameter with its description (unit in brackets) and return its value.

    Read-only: the nodes read these once, when they are built, so a change at run time
    (``ros2 param set``) would say "successful" and do nothing; it is refused instead.
    """
    return node.declare_parameter(name, default, ParameterDescriptor(
        name=name, description=description, read_only=True)).value


def state_publishers(node: Node, msg_type, topic: str):
    """``(state, history)``: the publishers of the latched state ``topic`` and of its history.

    The state topic (``QOS_LATCHED``, depth 1) gives a late joiner the state now; the history
    topic (:data:`joint_msgs_py.names.STATE_HISTORY`, ``QOS_HISTORY``) every change.  Publish
    each change on both, the history first.
    """
    return (node.create_publisher(msg_type, topic, QOS_LATCHED),
            node.create_publisher(msg_type, STATE_HISTORY[topic], QOS_HISTORY))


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


# ----------------------------------------------------------------------------- streams
def _add_entered(entities, add: Callable, entered: list) -> None:
    """Enter each entity's handle (held while the wait uses it) and ``add`` it to a wait set.

    A handle already destroyed is skipped; the caller exits every handle in ``entered``.
    """
    for e in entities:
        try:
            e.handle.__enter__()
        except InvalidHandle:
            continue
        entered.append(e.handle)
        add(e.handle)


def _call_timers(timers: list, ready: set) -> None:
    """Call the ready timers as the generic machinery would, without its round.

    Timers alone were ready (the recorder's flush check, a watchdog): ``call_timer``, then the
    callback.
    """
    for t in timers:
        if t.handle.pointer not in ready or t.is_canceled():
            continue
        try:
            with t.handle:
                if not t.handle.is_timer_ready():
                    continue
                t.handle.call_timer()
        except InvalidHandle:
            continue
        t.callback()


def _serve_services(services: list, ready: set) -> bool:
    """Answer the ready services' requests as the generic machinery would, without its round.

    The parameter services (``ros2 param ...``) and the fault services: take the request, call
    the callback, send the response -- about what a service call costs, where the generic round
    rebuilds a wait set of every entity (~20 ms in a container of four nodes).  A coroutine
    callback is left to the generic round: returns True when there is one.
    """
    generic = False
    for srv in services:
        if srv.handle.pointer not in ready:
            continue
        if inspect.iscoroutinefunction(srv.callback):
            generic = True
            continue
        try:
            with srv.handle:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
        except InvalidHandle:
            continue
        if header is None:
            continue
        srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
    return generic


#: how often a StreamExecutor serves the nodes' other entities (timers, services, parameters,
#: plain subscriptions) while its streams keep it busy or it waits on them [s]; what must
#: reach a node at once (commands, fault schedules, actions) is a stream
OTHERS_PERIOD_S = 0.02
#: messages taken from one stream subscription per round at most (fairness under a flood)
STREAM_BURST = 256
#: polled streams: messages taken per slice at most (a tick never waits for a whole backlog)
POLL_SLICE = 16
#: ... and a slice is taken only when the next deadline is at least this far [ns]
SLICE_SLACK_NS = 300_000
#: a round of the other entities waits until the next deadline is at least this far [ns] ...
OTHERS_SLACK_NS = 600_000
#: ... or until it has been held off this long (a loop that never has the slack would starve
#: the parameter services: `ros2 param list` took 28 s on the real-time graph) [ns]
OTHERS_STARVE_NS = 100_000_000
#: set (to anything but "" or "0") in a node's environment: its StreamExecutor keeps the time
#: budget (waiting, taking, publishing, computing, the other entities) and prints it at the end
BUDGET_ENV = 'JOINT_GRAPH_BUDGET'
#: the parts of the budget, in the order printed
BUDGET_PARTS = ('wait', 'take', 'publish', 'compute', 'others')
#: how often a StreamExecutor rebuilds the list of the other entities it checks [ns]
REFRESH_NS = 100_000_000
#: how often it runs the generic round regardless of readiness (QoS events) [ns]; that round
#: rebuilds a wait set with every publisher's and subscription's event handlers: ~20 ms in a
#: container of four nodes
GENERIC_NS = 1_000_000_000
#: the run holds the garbage collector off; in the generic round it collects once this many
#: objects were allocated since the last collection (everything built at start is frozen, so
#: a collection only visits what the run created: short, counted and timed)
GC_ALLOCATIONS = 50_000


class StreamGroup(ReentrantCallbackGroup):
    """The callback group of a node's stream subscriptions (raw, one per hot topic).

    Any executor runs them as usual; a :class:`StreamExecutor` *claims* them: it waits on them
    itself and takes every queued message in one round, and its generic wait skips them.
    """

    def __init__(self) -> None:
        super().__init__()
        self.claimed = False

    def can_execute(self, entity) -> bool:
        return not self.claimed

    def beginning_execution(self, entity) -> bool:
        return not self.claimed


def stream_subscription(node: Node, msg_type, topic: str, callback: Callable[[bytes], None],
                        qos):
    """A raw subscription of ``node`` on a hot topic: ``callback(bytes)`` per message.

    Decode the bytes with :mod:`joint_msgs_py.codec`.  Under a :class:`StreamExecutor` the
    messages are taken in batches from one wait set (no executor dispatch per message).
    """
    group = getattr(node, '_joint_stream_group', None)
    if group is None:
        group = StreamGroup()
        node._joint_stream_group = group
    return node.create_subscription(msg_type, topic, callback, qos, raw=True,
                                    callback_group=group)


def add_deadline(node: Node, callback: Callable[[int], int | None], first_ns: int) -> bool:
    """Run ``callback(now_ns)`` at the absolute CLOCK_MONOTONIC time ``first_ns`` [ns].

    The callback returns its next deadline (absolute, so that no drift accumulates) or None
    to stop.  Only a :class:`StreamExecutor` runs deadlines (it sleeps in its wait until the
    earliest one); returns False if ``node`` is not spun by one (then use a timer).
    """
    executor = _stream_executor(node)
    if executor is None:
        return False
    executor.add_deadline(callback, first_ns)
    return True


def add_round_end(node: Node, callback: Callable[[], None]) -> bool:
    """Call ``callback()`` after every round in which ``node``'s executor took stream messages.

    A node that queues what its stream callbacks receive can evaluate the queue there, in
    one batch (the FDI: one compiled loop over every sample a round released).  Only a
    :class:`StreamExecutor` runs these; returns False if ``node`` is not spun by one (then
    evaluate in the callback itself).
    """
    executor = _stream_executor(node)
    if executor is None:
        return False
    executor.add_round_end(node, callback)
    return True


def _stream_executor(node: Node):
    """The StreamExecutor spinning ``node`` (None: none does)."""
    ref = getattr(node, '_joint_stream_executor', None)
    return ref() if ref is not None else None


class StreamExecutor(SingleThreadedExecutor):
    """A single-threaded executor for 1 kHz nodes: streams in batches, deadlines on time.

    - **Streams** (:func:`stream_subscription`): one persistent rcl wait set holds every stream
      subscription of the executor's nodes; when it wakes, every ready one is emptied (raw
      takes, up to ``STREAM_BURST`` each) and its callback called per message.  That costs a
      few microseconds per message instead of a wait-set rebuild and a dispatch per message
      (measured: ``python -m joint_bringup.message_costs``).
    - **Deadlines** (:func:`add_deadline`): absolute CLOCK_MONOTONIC times; the wait's timeout
      ends at the earliest, so a periodic loop does not drift.  They run before the streams.
    - **Everything else** (timers, services, parameters, plain subscriptions): the generic
      SingleThreadedExecutor machinery, every ``OTHERS_PERIOD_S`` when a cheap non-blocking
      wait on those entities finds one ready, and every ``GENERIC_NS`` regardless (at once, if
      the executor has no streams and no deadlines) -- with ``OTHERS_SLACK_NS`` to spare
      before the next deadline.  Services (parameters, faults) and timers are served straight
      from the cheap wait, and also without that slack once it has been missing for
      ``OTHERS_STARVE_NS``.
    - **Round ends** (:func:`add_round_end`): called after every round that took messages,
      so that a node can work on its batch once.
    - **Polled streams**: a node with a ``stream_period_s`` attribute > 0 (the recorder) has
      its streams emptied every that many seconds instead of waited on: no wait per message,
      taken ``POLL_SLICE`` messages per spin so that the other nodes' streams and deadlines
      never wait for a whole backlog (a recorder beside the loop in one process).
    """

    def __init__(self, *, context: Context | None = None,
                 others_period_s: float = OTHERS_PERIOD_S) -> None:
        super().__init__(context=context)
        self._others_ns = int(others_period_s * 1e9)
        self._others_due = 0
        self._others_ran = 0
        self._streams: list = []
        self._deadlines: list[tuple[int, int, Callable]] = []
        self._round_end: list[tuple[Node, Callable[[], None]]] = []
        self._seq = 0
        self._wait_set = None
        self._sig = -1
        self._others_stale = True       # rebuild the lists of the other entities
        self._refresh_due = 0
        self._generic_due = 0
        self._poll_due = 0
        self._poll_ns = 0
        self._poll_pending = False
        self._pending_since = 0
        self._polled: list = []
        self._events: list = []
        self._others = ([], [], [], [], [])
        self._others_ws = None
        self.rounds = 0
        self.taken = 0
        self.gc_runs = 0
        self.gc_max_s = 0.0
        self.published = 0
        #: seconds per part of BUDGET_PARTS (kept when BUDGET_ENV is set): "compute" is the
        #: callbacks' time (decoding, the cores, encoding) less their publishing
        self.budget = dict.fromkeys(BUDGET_PARTS, 0.0) if os.environ.get(
            BUDGET_ENV, '') not in ('', '0') else None

    # ------------------------------------------------------------------ membership
    def add_node(self, node: Node) -> bool:
        added = super().add_node(node)
        node._joint_stream_executor = weakref.ref(self)
        if self.budget is not None:
            self._time_publishers(node)
        group = getattr(node, '_joint_stream_group', None)
        if group is not None:
            group.claimed = True
        self._wait_set = None
        return added

    def _time_publishers(self, node: Node) -> None:
        """Budget: every publish of ``node`` (now and created later) timed."""
        budget, clock = self.budget, time.perf_counter

        def timed(publish):
            def run(msg):
                t0 = clock()
                publish(msg)
                budget['publish'] += clock() - t0
                self.published += 1
            return run
        for pub in node.publishers:
            if not getattr(pub, '_joint_timed', False):
                pub.publish = timed(pub.publish)
                pub._joint_timed = True
        create = node.create_publisher

        def create_timed(*args, **kwargs):
            pub = create(*args, **kwargs)
            pub.publish = timed(pub.publish)
            pub._joint_timed = True
            return pub
        node.create_publisher = create_timed

    def budget_line(self) -> str:
        """``budget: wait_s .. take_s .. publish_s .. compute_s .. others_s .. taken ..``."""
        b = self.budget or dict.fromkeys(BUDGET_PARTS, float('nan'))
        return 'budget: ' + ' '.join(f'{k}_s {b[k]:.4f}' for k in BUDGET_PARTS) + \
            f' taken {self.taken} published {self.published}'

    def remove_node(self, node: Node) -> None:
        group = getattr(node, '_joint_stream_group', None)
        if group is not None:
            group.claimed = False
        node._joint_stream_executor = None
        self._wait_set = None
        self._round_end = [(n, cb) for n, cb in self._round_end if n is not node]
        super().remove_node(node)

    def add_deadline(self, callback: Callable[[int], int | None], first_ns: int) -> None:
        """See :func:`add_deadline`."""
        self._seq += 1
        heapq.heappush(self._deadlines, (int(first_ns), self._seq, callback))

    def add_round_end(self, node: Node, callback: Callable[[], None]) -> None:
        """See :func:`add_round_end`."""
        self._round_end.append((node, callback))

    def _stream_subs(self) -> list:
        out = []
        for node in self.get_nodes():
            group = getattr(node, '_joint_stream_group', None)
            if group is not None:
                out.extend(s for s in node.subscriptions if s.callback_group is group)
        return out

    # ------------------------------------------------------------------ spinning
    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Run what is due: deadlines, ready streams, and the other entities when due."""
        now = time.monotonic_ns()
        self._run_deadlines(now)
        subs = self._current_streams()
        if not subs and not self._deadlines:
            # nothing of ours: the generic executor (and the collector, held off by run_many)
            if now >= self._refresh_due:
                self._refresh_due = now + REFRESH_NS
                self._collect_if_due()
            super().spin_once(timeout_sec)
            return
        if now >= self._others_due:
            self._serve_others(now)
        end = self._others_due
        if end <= now:
            # overdue for want of slack: the next chance is after the next deadline's work
            # (waiting with no timeout until then would spin a core)
            end = now + self._others_ns
        if self._deadlines:
            end = min(end, self._deadlines[0][0])
        if timeout_sec is not None and timeout_sec >= 0:
            end = min(end, now + int(timeout_sec * 1e9))
        polled, events = self._polled, self._events
        if polled:
            # polled streams (the recorder's): from each poll tick on, taken a slice at a time
            # after the event streams and only with time to spare before the next deadline,
            # so that neither a tick nor the loop's own messages wait for a backlog
            if now >= self._poll_due:
                self._poll_due = max(self._poll_due + self._poll_ns, now)
                if not self._poll_pending:
                    self._pending_since = now
                self._poll_pending = True
            slice_now = self._poll_pending and self._slack_for_poll(now)
            end = min(end, now if slice_now else self._poll_due)
        ready = self._wait(events, max(end - time.monotonic_ns(), 0))
        self._run_deadlines(time.monotonic_ns())
        if ready:
            self._take(events, ready)
        if polled and self._poll_pending and self._slack_for_poll(time.monotonic_ns()):
            # in slices only where a deadline is waiting; else all of it (the event streams
            # of a lock-step loop never pause, and a slice per round would starve the poll)
            limit = POLL_SLICE if self._deadlines else None
            n = self._take(polled, None, limit)
            self._poll_pending = limit is not None and n >= limit

    def _serve_others(self, now: int) -> None:
        """The other entities' round, when due: with slack, or held off too long."""
        slack = self._slack(OTHERS_SLACK_NS)
        if not slack and now - self._others_ran < OTHERS_STARVE_NS:
            return
        budget = self.budget
        t_others = time.perf_counter() if budget is not None else 0.0
        if not slack:
            # held off too long (a loop without the slack): the services and timers only,
            # answered directly (cheap); the generic round waits for slack
            self._others_ready()
        else:
            if now >= self._refresh_due:
                # the entity lists again (new timers, services), and the collector if due
                self._refresh_due = now + REFRESH_NS
                self._others_stale = True
                self._collect_if_due()
            if now >= self._generic_due:
                # the generic round regardless (QoS events are not in the cheap check)
                self._generic_due = now + GENERIC_NS
                self._spin_others()
            elif self._others_ready():
                self._spin_others()
        self._others_ran = now
        self._others_due = time.monotonic_ns() + self._others_ns
        if budget is not None:
            budget['others'] += time.perf_counter() - t_others

    def _slack_for_poll(self, now: int) -> bool:
        """Slack for a slice of the polled streams, or a backlog older than two poll periods.

        Such a backlog is taken regardless: a recorder that never gets its turn would lose
        messages once the writers' histories overflow.
        """
        return self._slack() or now - self._pending_since > 2 * self._poll_ns

    def _slack(self, margin_ns: int = 0) -> bool:
        """Whether the next deadline is far enough for background work.

        ``margin_ns`` (default SLICE_SLACK_NS): a slice of the polled streams or a round of
        the other entities runs only with that much time before the next deadline.
        """
        return not self._deadlines or \
            self._deadlines[0][0] - time.monotonic_ns() > (margin_ns or SLICE_SLACK_NS)

    def _current_streams(self) -> list:
        # a node may add stream subscriptions while it runs (the recorder's discovery)
        sig = sum(1 for n in self.get_nodes() for _ in n.subscriptions)
        if self._wait_set is None or sig != self._sig:
            self._sig = sig
            self._streams = self._stream_subs()
            # a node with a stream_period_s > 0 has its streams polled, the others are waited on
            polled_nodes = [n for n in self.get_nodes()
                            if (getattr(n, 'stream_period_s', 0.0) or 0.0) > 0]
            polled_ids = {id(sub) for n in polled_nodes for sub in n.subscriptions}
            self._polled = [s for s in self._streams if id(s) in polled_ids]
            self._events = [s for s in self._streams if id(s) not in polled_ids]
            self._poll_ns = int(min((n.stream_period_s for n in polled_nodes), default=0.0)
                                * 1e9)
            with self._context.handle:
                self._wait_set = _rclpy.WaitSet(len(self._events), 1, 0, 0, 0, 0,
                                                self._context.handle)
        return self._streams

    def _wait(self, subs: list, timeout_ns: int) -> set:
        if self.budget is None:
            return self._wait_untimed(subs, timeout_ns)
        t0 = time.perf_counter()
        try:
            return self._wait_untimed(subs, timeout_ns)
        finally:
            self.budget['wait'] += time.perf_counter() - t0

    def _wait_untimed(self, subs: list, timeout_ns: int) -> set:
        ws = self._wait_set
        entered: list = []
        try:
            ws.clear_entities()
            _add_entered(subs, ws.add_subscription, entered)
            with self._guard.handle:
                ws.add_guard_condition(self._guard.handle)
                with self._context.handle:
                    ws.wait(timeout_ns)
            return set(ws.get_ready_entities('subscription'))
        finally:
            for h in entered:
                h.__exit__(None, None, None)

    def _take(self, subs: list, ready: set | None, limit: int | None = None) -> int:
        """Empty the ready subscriptions, one message of each in turn (round robin).

        Round robin keeps the messages of one sample together when a node has fallen behind
        by several samples (taking one topic's backlog before the next would make every other
        topic's messages look delayed to the FDI's aligner).  After the first round every
        subscription takes part: one that was empty at the wait may have messages now.
        ``ready`` None: all of ``subs``; ``limit``: stop after that many messages.  Returns
        how many were taken.
        """
        self.rounds += 1
        n = 0
        active = subs if ready is None else [s for s in subs if s.handle.pointer in ready]
        budget = self.budget
        if budget is not None:
            t_pub = budget['publish']
            t_cb = 0.0
            t0 = time.perf_counter()
        for _ in range(STREAM_BURST):
            if not active:
                break
            still = False
            for sub in active:
                handle = sub.handle
                try:
                    with handle:
                        taken = handle.take_message(sub.msg_type, True)
                except InvalidHandle:
                    continue
                if taken is None:
                    continue
                self.taken += 1
                n += 1
                still = True
                if budget is None:
                    sub.callback(taken[0])
                else:
                    t1 = time.perf_counter()
                    sub.callback(taken[0])
                    t_cb += time.perf_counter() - t1
            active = subs if still and (limit is None or n < limit) else None
        if n:
            for _node, callback in self._round_end:
                if budget is None:
                    callback()
                else:
                    t1 = time.perf_counter()
                    callback()
                    t_cb += time.perf_counter() - t1
        if budget is not None:
            total = time.perf_counter() - t0
            budget['take'] += total - t_cb
            budget['compute'] += t_cb - (budget['publish'] - t_pub)
        return n

    def _run_deadlines(self, now: int) -> None:
        dl = self._deadlines
        while dl and dl[0][0] <= now:
            _, seq, cb = heapq.heappop(dl)
            if self.budget is None:
                nxt = cb(now)
            else:
                t_pub, t0 = self.budget['publish'], time.perf_counter()
                nxt = cb(now)
                self.budget['compute'] += time.perf_counter() - t0 - (
                    self.budget['publish'] - t_pub)
            if nxt is not None:
                heapq.heappush(dl, (int(nxt), seq, cb))
            now = time.monotonic_ns()

    def _others_ready(self) -> bool:
        """Whether a timer, service, client, guard or plain subscription is ready now.

        A non-blocking rcl wait on those entities alone (the lists refreshed every
        ``REFRESH_NS``): the generic machinery, which rebuilds its wait set with every QoS
        event handler of every publisher, runs only when it has work, and every
        ``GENERIC_NS`` regardless.  (A QoS event alone -- an incompatible QoS, say -- waits for
        that round; a timer created since the last refresh for the next refresh.)  Ready
        services are answered here (:func:`_serve_services`), and ready timers called when
        nothing else is ready (:func:`_call_timers`).
        """
        if self._others_stale:
            nodes = self.get_nodes()
            self._others_stale = False
            self._others = (
                [s for n in nodes for s in n.subscriptions
                 if not isinstance(s.callback_group, StreamGroup)],
                [t for n in nodes for t in n.timers],
                [v for n in nodes for v in n.services],
                [c for n in nodes for c in n.clients],
                [g for n in nodes for g in n.guards])
            subs, timers, services, clients, guards = self._others
            with self._context.handle:
                self._others_ws = _rclpy.WaitSet(len(subs), len(guards), len(timers),
                                                 len(clients), len(services), 0,
                                                 self._context.handle)
        subs, timers, services, clients, guards = self._others
        if any(g._executor_triggered for g in guards):
            return True
        ws = self._others_ws
        entered = []
        try:
            ws.clear_entities()
            _add_entered(subs, ws.add_subscription, entered)
            _add_entered([t for t in timers if not t.is_canceled()], ws.add_timer, entered)
            _add_entered(services, ws.add_service, entered)
            _add_entered(clients, ws.add_client, entered)
            _add_entered(guards, ws.add_guard_condition, entered)
            with self._context.handle:
                ws.wait(0)
            ready = any(ws.get_ready_entities(kind) for kind in ('subscription', 'client'))
            ready_services = set(ws.get_ready_entities('service'))
            ready_timers = set(ws.get_ready_entities('timer'))
            ready_guards = set(ws.get_ready_entities('guard_condition'))
        finally:
            for h in entered:
                h.__exit__(None, None, None)
        for g in guards:
            if g.handle.pointer in ready_guards:
                g._executor_triggered = True    # as the generic wait does: auto-taken
                ready = True
        if ready_services:
            ready = _serve_services(services, ready_services) or ready
        if ready_timers and not ready:
            _call_timers(timers, ready_timers)
            return False
        return ready or bool(ready_timers)

    def _collect_if_due(self) -> None:
        if gc.isenabled() or gc.get_count()[0] < GC_ALLOCATIONS:
            return
        t0 = time.perf_counter()
        gc.collect()
        dt = time.perf_counter() - t0
        self.gc_runs += 1
        self.gc_max_s = max(self.gc_max_s, dt)

    def _spin_others(self, limit: int = 64) -> None:
        """Serve the ready timers, services and plain subscriptions (at most ``limit``)."""
        for _ in range(limit):
            try:
                handler, _entity, _node = self.wait_for_ready_callbacks(timeout_sec=0)
            except (TimeoutException, ShutdownException, ConditionReachedException):
                return
            handler()
            if handler.exception() is not None:
                raise handler.exception()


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
    is not the StreamExecutor, if any).
    """

    make_node: NodeFactory
    prog: str
    config_errors: tuple[type[Exception], ...] = (ValueError,)
    drain: DrainHook | None = None
    executor: Callable[..., Executor] = StreamExecutor


def run(make_node: NodeFactory, argv: list[str] | None = None,
        config_errors: tuple[type[Exception], ...] = (ValueError,), *, prog: str | None = None,
        executor: Callable[..., Executor] = StreamExecutor, drain: DrainHook | None = None,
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
        The executor class (or factory taking ``context=``): StreamExecutor by default.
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
    if _asks_for_help(sys.argv if argv is None else argv):
        print(_usage(prog, components))
        return 0
    stop: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, _frame: stop.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    use_fastdds_profiles()      # before the middleware reads it (at init)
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
        kinds = [c.executor for c in components if c.executor is not StreamExecutor]
        executor = (kinds[0] if kinds else StreamExecutor)(context=context)
        if isinstance(executor, StreamExecutor):
            # no collection pauses in the loop: what start-up built is frozen, and the
            # executor collects the rest in its generic round (GC_ALLOCATIONS)
            gc.collect()
            gc.freeze()
            gc.disable()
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
        gc.enable()


def _asks_for_help(argv: Sequence[str]) -> bool:
    """``-h`` / ``--help`` among the program's own arguments (before ``--ros-args``)."""
    own = list(argv[1:])
    if '--ros-args' in own:
        own = own[:own.index('--ros-args')]
    return '-h' in own or '--help' in own


def _usage(prog: str, components: Sequence[Component]) -> str:
    """What ``<node executable> --help`` prints: the ROS arguments and what each node does."""
    lines = [f'usage: {prog} [--ros-args [--params-file FILE] [-p NAME:=VALUE] '
             '[-r FROM:=TO] ...]', '']
    for comp in components:
        module = sys.modules.get(getattr(comp.make_node, '__module__', ''))
        doc = ((module.__doc__ if module is not None else '') or '').strip()
        lines.append(doc.split('\n\n')[0] if doc else comp.prog)
        lines.append('')
    lines.append('A ROS 2 node: its parameters, with types, units and which are read-only, are '
                 'listed by `ros2 param describe <node> <name>` while it runs, and in its '
                 "package's README.")
    return '\n'.join(lines)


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
    if getattr(executor, 'budget', None) is not None:
        print(executor.budget_line(), flush=True)
    if context.ok():
        for node, drain in zip(nodes, drains):
            if drain is not None:
                drain(node, executor)
        for node in nodes:
            for pub in list(node.publishers):
                pub.wait_for_all_acked(Duration(seconds=ack_timeout_s))
    return _exit_code(nodes)
