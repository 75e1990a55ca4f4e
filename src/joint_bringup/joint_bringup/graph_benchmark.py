"""Benchmark of the node graph: lock-step speed, real-time deadlines, CPU per node, recorder.

Runs the real processes (as ``run_graph`` does), per grouping of the nodes into processes
(``--groupings``, default every one of ``run_graph``'s): a recorded lock-step run, the same
without the recorder, and a recorded real-time run, and prints the figures (CPU seconds include
each process's start-up, about 1.5 s) and a table of them per grouping; first, the per-message
cost table of rclpy + Fast DDS in this process (:mod:`joint_bringup.message_costs`).

Every process runs with ``JOINT_GRAPH_BUDGET`` set, so each run also prints the per-period
budget of every process: the microseconds per control period its StreamExecutor spent waiting,
taking messages, publishing, computing (the callbacks: decoding, the numba cores, encoding) and
serving the other entities (timers, services, parameters) -- where each microsecond goes.
The real-time row gives the deadlines met (the command of period k at the plant before tick
k+1), the FDI's latency from each sample's stamp to its flags' publish, and the wall time from
a fault injection by service to the FDI's flag (:mod:`joint_bringup.injection_probe`,
``--injections`` per run).  Asserts nothing
(benchmarks are scripts, not tests).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import sys
import tempfile
import threading

import os

from joint_bringup import injection_probe, message_costs
from joint_bringup.launcher import GROUPINGS, LaunchError, run_graph
from joint_msgs_py.node_tools import BUDGET_ENV, BUDGET_PARTS


def _report(name: str, s) -> None:
    rec = sum(s.recorded.values())
    print(f'[{name}] {s.sim_s:.1f} s simulated in {s.run_s:.2f} s wall: '
          f'{s.factor:.2f} sim s per wall s (then {s.wall_s - s.run_s:.2f} s until every '
          'reader acknowledged the last samples)')
    print(f'[{name}] CPU s per simulated s: ' +
          ', '.join(f'{k} {v / s.sim_s:.2f}' for k, v in s.cpu_s.items()))
    print(f'[{name}] recorder: {rec} messages, {rec / s.wall_s:.0f} msg/s, lost '
          f'{sum(s.lost.values()) if s.lost else 0}')
    print_budget(name, s)


def print_budget(name: str, s) -> None:
    """The per-period budget of every process: us per control period, per part."""
    if not s.budget:
        return
    periods = max(int(round(s.sim_s * 1000)), 1)
    wall_us = s.run_s / periods * 1e6
    print(f'[{name}] per-period budget (us per period; wall {wall_us:.0f} us per period):')
    print('| process | ' + ' | '.join(BUDGET_PARTS) + ' | busy | messages taken / '
          'published per period |')
    print('|---|' + '---|' * (len(BUDGET_PARTS) + 2))
    for proc, b in s.budget.items():
        busy = sum(b[k] for k in BUDGET_PARTS if k != 'wait')
        print(f'| {proc} | ' + ' | '.join(f'{b[k] / periods * 1e6:.0f}' for k in BUDGET_PARTS)
              + f' | {busy / periods * 1e6:.0f} | {b["taken"] / periods:.1f} / '
              f'{b["published"] / periods:.1f} |')


def _grouping(g: str, args, tmp: Path) -> tuple:
    """The three runs of grouping ``g``; its row of the summary table."""
    ls = run_graph(args.lockstep_duration, 'lockstep', bag=tmp / f'lockstep_{g}',
                   domain_id=args.domain_id, grouping=g)
    _report(f'lockstep, {g}', ls)
    chain = run_graph(args.lockstep_duration, 'lockstep', bag=None,
                      domain_id=args.domain_id, grouping=g)
    print(f'[lockstep, {g}, no recorder] {chain.factor:.2f} sim s per '
          'wall s (with the FDI and the fault service)')
    print_budget(f'lockstep, {g}, no recorder', chain)
    rt, inj = run_with_injections(args.realtime_duration, 'realtime', tmp / f'realtime_{g}',
                                  args.domain_id, g, args.injections)
    periods = int(round(rt.sim_s * 1000))
    hit = 1.0 - rt.misses / periods if periods else float('nan')
    lat = rt.fdi_latency or {'p50_ms': float('nan'), 'p99_ms': float('nan'),
                             'max_ms': float('nan')}
    print(f'[realtime, {g}] {periods} periods, {rt.misses} deadline misses: '
          f'{100 * hit:.3f} % of 1 ms deadlines met (target >= 99.9 %); FDI latency '
          f'from the stamp p50 {lat["p50_ms"]:.3f} / p99 {lat["p99_ms"]:.3f} / max '
          f'{lat["max_ms"]:.3f} ms; {rt.plant_line}')
    _report(f'realtime, {g}', rt)
    inj_text = _injection_text(inj)
    print(f'[realtime, {g}] fault injection by service ({injection_probe.FAULT}), call -> '
          f'first flags message with a model flag: {inj_text}')
    return (g, ls.factor, chain.factor, 100 * hit,
            lat['p50_ms'], lat['p99_ms'], sum(ls.cpu_s.values()) / ls.sim_s,
            _injection_cell(inj))


def run_with_injections(duration_s: float, mode: str, bag: Path | None, domain_id: int | None,
                        grouping: str | None, injections: int):
    """``run_graph`` with ``injections`` faults injected by service while it runs.

    Returns the run's summary and the :class:`injection_probe.InjectionResult` (None when
    ``injections`` is 0).
    """
    domain = domain_id if domain_id is not None else 100 + os.getpid() % 100
    probe = injection_probe.InjectionProbe(domain) if injections > 0 else None
    done = threading.Event()
    result: list = []

    def inject():
        result.append(probe.measure(injections, stop=done))
    worker = threading.Thread(target=inject, daemon=True) if probe is not None else None
    if worker is not None:
        worker.start()
    try:
        rt = run_graph(duration_s, mode, bag=bag, domain_id=domain, grouping=grouping)
    finally:
        done.set()
        if worker is not None:
            worker.join(timeout=injection_probe.FLAG_TIMEOUT_S + 10.0)
            probe.close()
    return rt, (result[0] if result else None)


def _injection_text(inj) -> str:
    if inj is None:
        return 'not measured'
    if inj.error:
        return inj.error
    x = sorted(inj.latencies_ms)
    text = f'{len(x)} flagged' + (
        f', latency min {x[0]:.1f} / median {x[len(x) // 2]:.1f} / max {x[-1]:.1f} ms '
        f'({sum(v <= 20.0 for v in x)} within 20 ms)' if x else '')
    d = sorted(inj.detection_ms)
    if d:
        text += (f'; of it the FDI\'s detection delay in plant time (fault start -> flagged '
                 f'sample) min {d[0]:.1f} / median {d[len(d) // 2]:.1f} / max {d[-1]:.1f} ms')
    for what, count in (('not flagged within 5 s', inj.not_flagged),
                        ('not injected (flags never quiet)', inj.skipped),
                        ('refused', len(inj.refused))):
        if count:
            text += f'; {count} {what}'
    return text


def _injection_cell(inj) -> str:
    if inj is None or inj.error or not inj.latencies_ms:
        return '-'
    x = sorted(inj.latencies_ms)
    return f'{x[len(x) // 2]:.1f} / {x[-1]:.1f} ({len(x)})'



def main(argv: list[str] | None = None) -> int:
    """Console entry point ``graph_benchmark``."""
    ap = argparse.ArgumentParser(prog='graph_benchmark', description=__doc__.splitlines()[0])
    ap.add_argument('--lockstep-duration', type=float, default=10.0)
    ap.add_argument('--realtime-duration', type=float, default=60.0)
    ap.add_argument('--domain-id', type=int, default=None)
    ap.add_argument('--groupings', nargs='+', choices=tuple(GROUPINGS), default=list(GROUPINGS),
                    help='groupings of the nodes into processes to measure (default: all)')
    ap.add_argument('--injections', type=int, default=5,
                    help='faults injected by service during each real-time run (default 5)')
    ap.add_argument('--costs-only', action='store_true',
                    help='print the per-message cost table only (a few seconds)')
    args = ap.parse_args(argv)
    try:
        message_costs.print_table(message_costs.measure(
            domain_id=args.domain_id if args.domain_id is not None else message_costs.DOMAIN_ID))
    except RuntimeError as err:
        print(f'graph_benchmark: per-message costs: {err}', file=sys.stderr)
        return 1
    if args.costs_only:
        return 0
    os.environ[BUDGET_ENV] = '1'        # the processes inherit it: their budget lines
    tmp = Path(tempfile.mkdtemp(prefix='graph_bench_'))
    rows = []
    failed = []
    for g in args.groupings:
        try:
            rows.append(_grouping(g, args, tmp))
        except LaunchError as err:          # reported; the other groupings still run
            print(f'graph_benchmark: {g}: {err} (kept {tmp})', file=sys.stderr)
            failed.append(g)
    if not failed:
        shutil.rmtree(tmp, ignore_errors=True)
    print('\n| grouping | lock-step, recorded (sim s / wall s) | lock-step, no recorder | '
          'real-time deadlines met | FDI latency p50 / p99 (ms) | injection -> flag, median '
          '/ max (ms) (faults) | CPU s per simulated s (lock-step, recorded, all processes) |')
    print('|---|---|---|---|---|---|---|')
    for g, ls, chain, hit, p50, p99, cpu, inj in rows:
        print(f'| {g} | {ls:.2f} | {chain:.2f} | {hit:.3f} % | {p50:.2f} / {p99:.2f} | '
              f'{inj} | {cpu:.2f} |')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
