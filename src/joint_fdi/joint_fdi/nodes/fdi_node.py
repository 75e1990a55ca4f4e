"""FDI node ``joint_fdi``: measured signals in; residuals, flags, verdict, diagnostics out.

Subscribes (deep, reliable) to the FDI input topics (``inputs``), runs
:class:`joint_fdi.online.live_pipeline.LiveFdi` on every message and publishes, per released
sample, the residual vector and the method flags, the verdict when it changes (latched: one
short line on ``/joint/fdi/verdict``, the full change on ``/joint/fdi/verdict/history``) and,
every 0.1 s of plant time and on every level change, the DiagnosticArrays of
``/joint/fdi/diagnostics/<group>`` and ``/diagnostics``. Dropped, late, duplicate and NaN
messages are counted (communication diagnostics); a malformed message is logged (throttled),
counted and skipped. On SIGINT/SIGTERM it takes what is still queued, flushes the aligner,
publishes the rest (its drain hook of :func:`joint_msgs_py.node_tools.run`), waits (bounded) for
its readers' acks and prints ``published <topic> <n>`` lines and ``fdi: samples=..
latency_p50_ms=.. p99_ms=.. cpu_s=..`` (from the receipt of the message that completed a sample
to its flags' publish).  In a real-time run it also reads the plant's tick 0 from
``/joint/plant/status`` and prints ``fdi: stamp_latency n=.. p50_ms=.. p99_ms=.. max_ms=..``:
from each sample's stamp (its nominal tick, CLOCK_MONOTONIC) to its flags' publish.

The inputs are stream subscriptions (raw CDR, :mod:`joint_msgs_py.codec` views) and the
residuals and flags go out as CDR templates: no rclpy message object on the hot path.
"""
from __future__ import annotations

from array import array
from dataclasses import replace
import time

import numpy as np

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter

from joint_fdi.core.detector import FdiError
from joint_fdi.core.isolation import members
from joint_fdi.core.params import FdiParameterError, load_fdi_params
from joint_fdi.core.rate import for_period
from joint_fdi.core.recording import COMM_EVENTS
from joint_fdi.core.signals import RESIDUAL_NAMES
from joint_fdi.core.thresholds import ThresholdError, Thresholds
from joint_fdi.io.commissioning_folder import CommissioningError, load_commissioning
from joint_fdi.online.live_pipeline import (
    DIAGNOSTIC_GROUPS, FLAG_NAMES, LiveError, LiveFdi, MalformedMessage, isolation_status,
)
from joint_fdi.online.topic_decoding import FDI_INPUT_TOPICS
from joint_msgs_py import codec
from joint_msgs_py import interface as itf
from joint_msgs_py.node_tools import (
    Component, ReadyAnnouncer, add_round_end, declare_observers, run_many, state_publishers,
    stream_subscription,
)

DRAIN_IDLE_S = 0.3      # at exit: stop taking messages after this long without one [s]
DRAIN_LIMIT_S = 8.0     # ... and after this long in any case [s]


class FdiNodeError(ValueError):
    """A parameter of the FDI node is invalid (bad file, unknown input topic)."""


def _live_fdi(pfile: str, tfile: str, cfolder: str, over: dict | None, inputs) -> LiveFdi:
    """The live FDI of the shipped or given files, or of a commissioning folder."""
    if not cfolder:
        return LiveFdi(load_fdi_params(pfile or None, over), Thresholds.load(tfile or None),
                       inputs)
    if pfile or tfile:
        raise FdiNodeError('commissioning brings its own parameters and thresholds: leave '
                           'params_file and thresholds_file empty')
    comm = load_commissioning(cfolder)
    params = comm.params
    if over:
        params = replace(params, processing=replace(params.processing,
                                                    align_window_s=over[
                                                        'processing.align_window_s']))
    adapt = for_period(params, params.processing.sample_period_s)
    adapt.disabled.update(comm.disabled)
    return LiveFdi(adapt.params, comm.thresholds, inputs, spectral=adapt.spectral,
                   disabled=adapt.disabled)


class FdiNode(Node):
    """Thin node around :class:`LiveFdi`."""

    def __init__(self, *, context: Context | None = None, node_name: str = itf.NODE_FDI,
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)

        def declare(name, default, text):
            return self.declare_parameter(name, default, ParameterDescriptor(
                description=text, read_only=True)).value
        pfile = declare('params_file', '', 'FDI parameter YAML ("" = the shipped one)')
        tfile = declare('thresholds_file', '', 'thresholds YAML ("" = the shipped one)')
        cfolder = declare('commissioning', '', 'commissioning folder of a real joint '
                          '(fdi_commission --out): its parameters, thresholds and disabled '
                          'residuals; excludes params_file and thresholds_file')
        inputs = declare('inputs', list(FDI_INPUT_TOPICS), 'input topics (subset of the '
                         'FDI input topics; decides which residuals run)')
        self.wait_for = set(declare('wait_for', Parameter.Type.STRING_ARRAY, 'nodes that must '
                                    'announce /joint/ready before this one does') or [])
        window = self.declare_parameter('align_window_s', -1.0, ParameterDescriptor(
            description='alignment window [s] overriding processing.align_window_s of the '
            'params file (-1: keep it)', read_only=True, floating_point_range=[
                FloatingPointRange(from_value=-1.0, to_value=10.0)])).value
        observers = declare_observers(self)
        try:
            over = {'processing.align_window_s': window} if window >= 0.0 else None
            self.live = _live_fdi(pfile, tfile, cfolder, over, inputs)
        except (FdiParameterError, ThresholdError, LiveError, FdiError,
                CommissioningError) as err:
            raise FdiNodeError(str(err)) from None
        self.get_logger().info('availability:\n' + self.live.core.availability.report())
        pub = self.create_publisher
        self.pub_res = pub(itf.JointState, itf.TOPIC_FDI_RESIDUALS, itf.QOS_STREAM)
        self.pub_flags = pub(itf.JointState, itf.TOPIC_FDI_FLAGS, itf.QOS_STREAM)
        # the verdict now (latched, depth 1, one short line) and every change (its history
        # topic: a verdict that changes quickly must not overwrite changes a slow reader, the
        # recorder or the supervisor, has not acknowledged yet)
        self.pub_verdict, self.pub_verdict_history = state_publishers(
            self, itf.String, itf.TOPIC_FDI_VERDICT)
        self.pub_diag = {g: pub(itf.DiagnosticArray, f'{itf.TOPIC_FDI_DIAGNOSTICS}/{g}',
                                itf.QOS_STREAM) for g in DIAGNOSTIC_GROUPS}
        self.pub_all = pub(itf.DiagnosticArray, itf.TOPIC_DIAGNOSTICS, itf.QOS_STREAM)
        self.pubs = [self.pub_res, self.pub_flags, self.pub_verdict, self.pub_verdict_history,
                     *self.pub_diag.values(), self.pub_all]
        self.counts = {p.topic_name: 0 for p in self.pubs}
        # the per-sample outputs as CDR templates (joint_msgs_py.codec; the layouts of
        # fdi_residuals_msg and named_vector_msg)
        n = len(RESIDUAL_NAMES)
        self.tpl_res = codec.joint_state_template(self.live.names, itf.FRAME_ID, [0.0] * n,
                                                  self.live.thresholds, [0.0] * n)
        self.tpl_flags = codec.joint_state_template(FLAG_NAMES, itf.FRAME_ID,
                                                    [0.0] * len(FLAG_NAMES))
        subs = [stream_subscription(self, itf.msg_class(itf.TOPIC_TYPES[t]), t,
                                    lambda data, t=t: self._on_msg(t, data), itf.recorder_qos(t))
                for t in self.live.topics]
        self.ready_nodes: set[str] = set()
        if self.wait_for:
            self.create_subscription(itf.String, itf.TOPIC_READY,
                                     lambda m: self.ready_nodes.add(m.data), itf.QOS_READY_READER)
        self.ready = ReadyAnnouncer(self, [(p, 0) for p in self.pubs], observers, subs,
                                    extra=lambda: self.wait_for <= self.ready_nodes)
        # real time: the plant's tick 0 (CLOCK_MONOTONIC, from its status), so that the latency
        # from each sample's stamp (its nominal tick) to the flags' publish can be measured
        self.tick0_s: float | None = None
        self.stamp_latency = array('d')
        self.create_subscription(itf.DiagnosticArray, itf.TOPIC_PLANT_STATUS, self._on_plant,
                                 itf.QOS_STREAM)
        self.last_rx = 0.0
        self._batched: bool | None = None
        self.batches = 0
        self.batch_max = 0
        self.cpu0: float | None = None
        self.cpu1 = 0.0

    def _on_msg(self, topic: str, data: bytes) -> None:
        recv = time.perf_counter()
        self.last_rx = recv
        if self.cpu0 is None:
            self.cpu0 = time.process_time()
            self.ready.stop_repeating()
        try:
            self.live.accept_cdr(topic, data, recv)
        except MalformedMessage as err:
            self.get_logger().warning(f'message skipped: {err}', throttle_duration_sec=1.0)
            return
        if self._batched is None:
            # under a StreamExecutor the samples of a round are evaluated at its end, in one
            # batch (a graph faster than real time, or a stall, is caught up at the batch cost)
            self._batched = add_round_end(self, self._evaluate)
        if not self._batched:
            self._evaluate()

    def _evaluate(self) -> None:
        if self.live.pending:
            outs = self.live.evaluate()
            self.batches += 1
            self.batch_max = max(self.batch_max, len(outs))
            self._publish(outs)

    def _on_plant(self, msg) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if values.get('mode') == 'realtime' and 'tick 0 monotonic (ns)' in values:
                try:
                    tick0 = int(values['tick 0 monotonic (ns)'])
                except ValueError:
                    continue
                if tick0 > 0:
                    self.tick0_s = tick0 * 1e-9

    def _send(self, pub, msg) -> None:
        pub.publish(msg)
        self.counts[pub.topic_name] += 1

    def _publish(self, outs) -> None:
        for o in outs:
            self._send(self.pub_res, self.tpl_res.encode(
                o.stamp_ns, position=o.residuals, velocity=o.thresholds, effort=o.flags))
            self._send(self.pub_flags, self.tpl_flags.encode(o.stamp_ns,
                                                             position=o.method_flags))
            if o.verdict_changed:
                flagged = [RESIDUAL_NAMES[i] for i in o.flags.nonzero()[0]]
                self._send(self.pub_verdict_history, itf.fdi_verdict_msg(
                    o.stamp_ns, o.verdict, flagged, members(o.verdict)))
                self._send(self.pub_verdict, itf.fdi_verdict_state_msg(
                    o.stamp_ns, o.verdict, len(flagged)))
            if o.diag_due:
                diag = self.live.diagnostics(o.t, o)
                # as bytes (codec): serialize_message of the eight messages took 9 ms
                for g, statuses in diag.items():
                    self._send(self.pub_diag[g], codec.diagnostics_bytes(o.stamp_ns, statuses))
                self._send(self.pub_all, codec.diagnostics_bytes(
                    o.stamp_ns, [isolation_status(o.verdict)]
                    + [s for g in DIAGNOSTIC_GROUPS for s in diag[g]]))
        now = time.perf_counter()
        self.live.mark_published(outs, now)
        if self.tick0_s is not None:
            for o in outs:
                self.stamp_latency.append(now - self.tick0_s - o.stamp_ns * 1e-9)
        self.cpu1 = time.process_time()

    def drain(self, executor: Executor) -> None:
        """The drain hook at shutdown: take what is still queued, flush the aligner, publish."""
        t_stop = time.perf_counter()
        while self.context.ok() and time.perf_counter() - t_stop < DRAIN_LIMIT_S and \
                time.perf_counter() - max(self.last_rx, t_stop) < DRAIN_IDLE_S:
            executor.spin_once(timeout_sec=0.05)
        if not self.context.ok():
            return
        outs = self.live.flush()
        if outs:
            self._publish(outs)

    def close(self) -> None:
        """Print the published counts and the figures (read by the launcher / benchmark)."""
        for topic in sorted(self.counts):
            print(f'published {topic} {self.counts[topic]}')
        lat = self.live.latency()
        comm = self.live.comm_counts()
        run_cpu = self.cpu1 - self.cpu0 if self.cpu0 is not None else 0.0
        print(f'fdi: samples={self.live.samples} latency_p50_ms={lat["p50_ms"]:.3f} '
              f'p99_ms={lat["p99_ms"]:.3f} max_ms={lat["max_ms"]:.3f} '
              f'cpu_s={time.process_time():.3f} run_cpu_s={run_cpu:.3f} '
              f'malformed={sum(self.live.malformed.values())} ' + ' '.join(
                  f'{e}={sum(c[e] for c in comm.values())}' for e in COMM_EVENTS)
              + f' batches={self.batches} batch_max={self.batch_max}', flush=True)
        if self.stamp_latency:
            x = np.frombuffer(self.stamp_latency, dtype=np.float64) * 1e3
            print(f'fdi: stamp_latency n={x.size} p50_ms={np.percentile(x, 50):.3f} '
                  f'p99_ms={np.percentile(x, 99):.3f} max_ms={x.max():.3f}', flush=True)


#: the node as a component (``joint_container fdi`` runs it beside others)
COMPONENT = Component(FdiNode, 'fdi', drain=FdiNode.drain)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``fdi`` (SIGINT/SIGTERM end the spin, then the node drains)."""
    return run_many([COMPONENT], argv)


if __name__ == '__main__':
    raise SystemExit(main())
