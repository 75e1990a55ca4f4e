"""What ``ros2 param list`` / ``ros2 param get`` meet on a running graph: each node's answer time.

:class:`ParamProbe` joins the graph's domain with a node of its own (its own context, an
executor spinning in a thread) and, for every node of the graph it discovers, calls the node's
``list_parameters`` service and then ``get_parameters`` of every parameter listed, as the two CLI
verbs do, and times each call from the request to the answer.  Each round uses fresh clients
(a CLI call is a new process with new clients); ``rounds`` rounds are made while the graph runs.

Console script ``param_probe``: ``param_probe --domain-id N [--rounds R] [--nodes a b ...]``
against a graph already running (``run_graph``, ``ros2 launch``) prints per node the median and
the worst answer time of both services; ``graph_benchmark`` runs it during its runs.  Asserts
nothing (a benchmark prints figures).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import statistics
import sys
import threading
import time

from joint_bringup.graph_probe import GraphProbe
from joint_msgs_py import interface as itf
from joint_msgs_py.cli import fail

#: how long to wait for the graph's nodes to appear, for a service, for an answer [s]
DISCOVER_TIMEOUT_S, SERVICE_TIMEOUT_S, CALL_TIMEOUT_S = 60.0, 30.0, 30.0
#: the node set must not change for this long before it counts as discovered [s]
SETTLE_S = 2.0
#: nodes of the probe itself and of the tools, never probed
OWN_PREFIXES = ('joint_param_probe', 'joint_injection_probe', '_ros2cli')


@dataclass
class ParamTimes:
    """Answer times of one node's parameter services [ms]; failures with their reason."""

    list_ms: list = field(default_factory=list)
    get_ms: list = field(default_factory=list)
    #: per call: from the client's creation until the service is discovered [ms]
    discover_ms: list = field(default_factory=list)
    parameters: int = 0
    failures: list = field(default_factory=list)

    def line(self, node: str) -> str:
        """``<node>: list p50 .. max .. ms, get p50 .. max .. ms (<n> parameters)``."""
        def cell(xs):
            return (f'p50 {statistics.median(xs):7.1f} max {max(xs):7.1f} ms' if xs
                    else 'no answer')
        text = (f'{node:24s} list {cell(self.list_ms)}, get {cell(self.get_ms)}, '
                f'service found {cell(self.discover_ms)} ({self.parameters} parameters)')
        return text + (f'; failed: {"; ".join(self.failures)}' if self.failures else '')


class ParamProbe(GraphProbe):
    """Call the parameter services of the graph of ``domain_id``."""

    def __init__(self, domain_id: int) -> None:
        super().__init__(domain_id, 'joint_param_probe')
        self._running = threading.Event()
        # the plant's status (about 1 Hz of plant time; the first at tick 0): the run is on
        self.node.create_subscription(itf.DiagnosticArray, itf.TOPIC_PLANT_STATUS,
                                      lambda _m: self._running.set(), itf.QOS_STREAM)
        self.start()

    def nodes(self, wanted: list[str] | None = None,
              timeout_s: float = DISCOVER_TIMEOUT_S) -> list[str]:
        """The graph's nodes with parameter services (not the tools'), once discovery settled.

        With ``wanted``: once all of them are seen.  Otherwise once the set has not changed for
        ``SETTLE_S`` (discovery announces the nodes one by one).
        """
        deadline = time.monotonic() + timeout_s
        last, since = None, time.monotonic()
        while True:
            services = {name for name, _ in self.node.get_service_names_and_types()}
            # as `ros2 param list`: the nodes with parameter services (not the helper nodes)
            seen = sorted({n for n, _ns in self.node.get_node_names_and_namespaces()
                           if not n.startswith(OWN_PREFIXES)
                           and f'/{n}/list_parameters' in services})
            now = time.monotonic()
            if seen != last:
                last, since = seen, now
            if wanted is not None and set(wanted) <= set(seen):
                return list(wanted)
            if wanted is None and seen and now - since >= SETTLE_S:
                return seen
            if now > deadline:
                missing = sorted(set(wanted or []) - set(seen)) or ['any node']
                raise TimeoutError(f'not discovered within {timeout_s:.0f} s: '
                                   f'{", ".join(missing)}')
            time.sleep(0.1)

    def wait_for_run(self, timeout_s: float = DISCOVER_TIMEOUT_S) -> None:
        """Wait until the plant's run has started (its first status message)."""
        if not self._running.wait(timeout_s):
            raise TimeoutError(f'no {itf.TOPIC_PLANT_STATUS} within {timeout_s:.0f} s: '
                               'the plant has not started its run')

    def _call(self, srv_type, name: str, request, times: ParamTimes):
        """``(answer, ms)``: a fresh client (as a CLI call), the time from request to answer."""
        t0 = time.perf_counter()
        cli = self.node.create_client(srv_type, name)
        try:
            if not cli.wait_for_service(timeout_sec=SERVICE_TIMEOUT_S):
                raise TimeoutError(f'{name}: no service within {SERVICE_TIMEOUT_S:.0f} s')
            times.discover_ms.append((time.perf_counter() - t0) * 1e3)
            t0 = time.perf_counter()
            future = cli.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            if not done.wait(CALL_TIMEOUT_S):
                raise TimeoutError(f'{name}: no answer within {CALL_TIMEOUT_S:.0f} s')
            return future.result(), (time.perf_counter() - t0) * 1e3
        finally:
            self.node.destroy_client(cli)

    def measure(self, nodes: list[str], rounds: int = 3,
                stop: threading.Event | None = None) -> dict[str, ParamTimes]:
        """``rounds`` rounds of list + get on every node of ``nodes`` (until ``stop`` is set)."""
        from rcl_interfaces.srv import GetParameters, ListParameters
        out = {n: ParamTimes() for n in nodes}
        for _ in range(rounds):
            for n in nodes:
                if stop is not None and stop.is_set():
                    return out
                t = out[n]
                try:
                    answer, ms = self._call(ListParameters, f'/{n}/list_parameters',
                                            ListParameters.Request(), t)
                    t.list_ms.append(ms)
                    names = list(answer.result.names)
                    t.parameters = len(names)
                    _, ms = self._call(GetParameters, f'/{n}/get_parameters',
                                       GetParameters.Request(names=names), t)
                    t.get_ms.append(ms)
                except TimeoutError as err:
                    t.failures.append(str(err))
        return out


def run_with_probe(duration_s: float, mode: str, bag, domain_id: int, grouping: str | None,
                   rounds: int, nodes: list[str] | None = None):
    """``run_graph`` with ``rounds`` rounds of the probe while it runs (from its tick 0 on).

    Returns ``(summary, times, during)``: the run's summary, the answer times per node and
    whether the probe was done before the run ended (else its answers may have come after the
    plant had stopped).  A discovery that times out leaves ``times`` empty.
    """
    from joint_bringup.launcher import run_graph
    probe = ParamProbe(domain_id)
    done = threading.Event()
    out: dict = {}
    finished = threading.Event()

    def measure():
        try:
            wanted = probe.nodes(nodes)
            probe.wait_for_run()
            out.update(probe.measure(wanted, rounds, stop=done))
        except TimeoutError:
            pass
        if not done.is_set():
            finished.set()
    worker = threading.Thread(target=measure, daemon=True)
    worker.start()
    try:
        summary = run_graph(duration_s, mode, bag=bag, domain_id=domain_id, grouping=grouping)
    finally:
        done.set()
        worker.join(timeout=DISCOVER_TIMEOUT_S + SERVICE_TIMEOUT_S + CALL_TIMEOUT_S)
        probe.close()
    return summary, out, finished.is_set()


def report(times: dict[str, ParamTimes]) -> str:
    """One line per node (:meth:`ParamTimes.line`)."""
    return '\n'.join(t.line(n) for n, t in times.items())


def main(argv: list[str] | None = None) -> int:
    """``param_probe``: the parameter services' answer times of a running graph."""
    ap = argparse.ArgumentParser(prog='param_probe', description=__doc__.split('\n\n')[0])
    ap.add_argument('--domain-id', type=int, required=True,
                    help='ROS_DOMAIN_ID of the running graph (0-232)')
    ap.add_argument('--rounds', type=int, default=3, help='rounds of list + get per node')
    ap.add_argument('--nodes', nargs='+', default=None,
                    help='node names to probe (default: every node discovered)')
    args = ap.parse_args(argv)
    if not 0 <= args.domain_id <= 232:
        return fail('param_probe', ValueError(f'--domain-id must be 0..232 (Fast DDS), '
                                              f'got {args.domain_id}'))
    if args.rounds < 1:
        return fail('param_probe', ValueError(f'--rounds must be >= 1, got {args.rounds}'))
    probe = ParamProbe(args.domain_id)
    try:
        nodes = probe.nodes(args.nodes)
        print(report(probe.measure(nodes, args.rounds)), flush=True)
    except TimeoutError as err:
        return fail('param_probe', err)
    finally:
        probe.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
