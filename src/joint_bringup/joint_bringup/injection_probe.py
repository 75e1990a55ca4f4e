"""Fault injection by service into a running graph: wall time until the FDI flags it.

:class:`InjectionProbe` joins the graph's domain with a node of its own (its own context and a
StreamExecutor spinning in a thread), waits until the FDI's ``/joint/fdi/flags`` flow, and then,
``n`` times: calls ``/joint/faults/inject`` (the README's fault, a 0.02 rad offset of the link
encoder, starting now), takes the wall time of the call, and waits for the first flags message
with a model flag set (any method flag; the communication flag is not one).  The latency is
from the moment the call is sent to the moment the flags message is received here; beside it,
the plant time from the fault's start (the fault service's schedule) to the flagged sample,
the FDI's own detection delay.  Then it
clears the faults (``/joint/faults/clear``) and waits until the flags have been quiet for
``QUIET_S`` before the next injection.  ``graph_benchmark`` runs it during its real-time run.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import threading
import time

from joint_bringup.graph_probe import GraphProbe
from joint_msgs_py import codec
from joint_msgs_py import interface as itf
from joint_msgs_py.node_tools import stream_subscription

#: the fault injected (the README's example)
FAULT = '{kind: sensor_offset, target: q, magnitude: 0.02}'
#: the flags must have been quiet this long (plant time of their stamps) before an injection [s]
QUIET_S = 1.0
#: how long to wait for the flags to flow, for a flag, for quiet flags [s]
START_TIMEOUT_S, FLAG_TIMEOUT_S, QUIET_TIMEOUT_S = 60.0, 5.0, 10.0


@dataclass
class InjectionResult:
    """What the probe measured."""

    latencies_ms: list = field(default_factory=list)    # call sent -> flags received, per fault
    #: per flagged fault: plant time from the fault's start to the first flagged sample [ms]
    #: (the FDI's detection delay, which no speed of the graph shortens)
    detection_ms: list = field(default_factory=list)
    not_flagged: int = 0                                 # injections the FDI did not flag
    skipped: int = 0                                     # flags never quiet: not injected
    refused: list = field(default_factory=list)          # reasons of refused requests
    error: str = ''


class InjectionProbe(GraphProbe):
    """Inject faults into the graph of ``domain_id`` and time the FDI's flags."""

    def __init__(self, domain_id: int) -> None:
        from rcl_interfaces.srv import SetParameters
        from std_srvs.srv import Trigger
        super().__init__(domain_id, 'joint_injection_probe')
        self.inject_cli = self.node.create_client(SetParameters, itf.SERVICE_FAULT_INJECT)
        self.clear_cli = self.node.create_client(Trigger, itf.SERVICE_FAULT_CLEAR)
        self._srv = (SetParameters, Trigger)
        self._decode = codec.Decoders().for_type(itf.TOPIC_TYPES[itf.TOPIC_FDI_FLAGS])
        self._lock = threading.Lock()
        #: while armed: (perf_counter, plant time [s]) of every flags message with a model flag
        self.flag_events: list[tuple[float, float]] = []
        self.starts: dict[str, float] = {}       # fault id -> start [s] in the newest schedule
        self.last_flag_t = -1.0                   # plant time of the newest model flag [s]
        self.newest_t = -1.0                      # plant time of the newest flags message [s]
        self.messages = 0
        self._armed = False
        stream_subscription(self.node, itf.msg_class(itf.TOPIC_TYPES[itf.TOPIC_FDI_FLAGS]),
                            itf.TOPIC_FDI_FLAGS, self._on_flags,
                            itf.recorder_qos(itf.TOPIC_FDI_FLAGS))
        self.node.create_subscription(itf.String, itf.TOPIC_FAULTS, self._on_schedule,
                                      itf.QOS_LATCHED)
        self.start()

    def _on_flags(self, data: bytes) -> None:
        now = time.perf_counter()
        msg = self._decode(data)
        t = itf.stamp_ns(msg.header.stamp) * 1e-9
        model = any(v > 0.0 for v in list(msg.position)[:-1])
        with self._lock:
            self.messages += 1
            self.newest_t = max(self.newest_t, t)
            if model:
                self.last_flag_t = max(self.last_flag_t, t)
                if self._armed and len(self.flag_events) < 100_000:
                    self.flag_events.append((now, t))

    def _on_schedule(self, msg) -> None:
        """The latched schedule, parsed once per revision: each fault's start."""
        from joint_faults.catalogue import FaultError
        from joint_faults.schedule import Schedule
        try:
            starts = {f.id: f.start_s for f in Schedule.from_yaml(msg.data).faults}
        except FaultError:
            return
        with self._lock:
            self.starts = starts

    def _start_of(self, fault_id: str) -> float | None:
        """The start of ``fault_id`` once its schedule arrived (within 1 s), else None."""
        self._wait(lambda: fault_id in self.starts, 1.0)
        with self._lock:
            return self.starts.get(fault_id)

    def _call(self, client, request, timeout_s: float = 5.0):
        if not client.wait_for_service(timeout_sec=timeout_s):
            return None
        fut = client.call_async(request)
        end = time.perf_counter() + timeout_s
        while not fut.done() and time.perf_counter() < end:
            time.sleep(0.001)
        return fut.result() if fut.done() else None

    def _wait(self, cond, timeout_s: float) -> bool:
        end = time.perf_counter() + timeout_s
        while time.perf_counter() < end:
            with self._lock:
                if cond():
                    return True
            time.sleep(0.001)
        return False

    def measure(self, n: int, stop: threading.Event | None = None) -> InjectionResult:
        """``n`` injections (fewer if ``stop`` is set meanwhile: the run ended)."""
        from joint_faults.client import _param
        out = InjectionResult()
        if not self._wait(lambda: self.messages > 0, START_TIMEOUT_S):
            out.error = f'no {itf.TOPIC_FDI_FLAGS} within {START_TIMEOUT_S:g} s'
            return out
        set_params, trigger = self._srv
        for _ in range(n):
            if stop is not None and stop.is_set():
                break
            if not self._wait(lambda: self.newest_t - self.last_flag_t >= QUIET_S,
                              QUIET_TIMEOUT_S):
                out.skipped += 1
                continue
            with self._lock:
                self.flag_events, self._armed = [], True
            request = set_params.Request(parameters=[_param('fault', FAULT)])
            t_call = time.perf_counter()
            resp = self._call(self.inject_cli, request)
            if resp is None or not all(r.successful for r in resp.results):
                out.refused.append('no answer' if resp is None else
                                   '; '.join(r.reason for r in resp.results))
                with self._lock:
                    self._armed = False
                continue
            fault_id = resp.results[0].reason.removeprefix('injected ').strip()
            start = self._start_of(fault_id)
            # the first flagged sample of the fault (an older sample's flag is not its own)
            first: list = []

            def flagged(start=start, first=first):
                hit = next((e for e in self.flag_events
                            if start is None or e[1] >= start - 1e-9), None)
                if hit is not None:
                    first.append(hit)
                return hit is not None
            if self._wait(flagged, FLAG_TIMEOUT_S):
                out.latencies_ms.append((first[0][0] - t_call) * 1e3)
                if start is not None:
                    out.detection_ms.append((first[0][1] - start) * 1e3)
            else:
                out.not_flagged += 1
            with self._lock:
                self._armed = False
            self._call(self.clear_cli, trigger.Request())
        return out
