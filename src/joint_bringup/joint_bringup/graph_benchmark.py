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
k+1) and the FDI's latency from each sample's stamp to its flags' publish.  Asserts nothing
(benchmarks are scripts, not tests).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import sys
import tempfile

import os

from joint_bringup import message_costs
from joint_bringup.launcher import GROUPINGS, LaunchError, run_graph
from joint_msgs_py.node_tools import BUDGET_ENV, BUDGET_PARTS


def _report(name: str, s) -> None:
    rec = sum(s.recorded.values())
    print(f'[{name}] {s.sim_s:.1f} s simulated in {s.wall_s:.2f} s wall: '
          f'{s.sim_s / s.wall_s:.2f} sim s per wall s')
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
    wall_us = s.wall_s / periods * 1e6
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
    print(f'[lockstep, {g}, no recorder] {chain.sim_s / chain.wall_s:.2f} sim s per '
          'wall s (with the FDI and the fault service)')
    print_budget(f'lockstep, {g}, no recorder', chain)
    rt = run_graph(args.realtime_duration, 'realtime', bag=tmp / f'realtime_{g}',
                   domain_id=args.domain_id, grouping=g)
    periods = int(round(rt.sim_s * 1000))
    hit = 1.0 - rt.misses / periods if periods else float('nan')
    lat = rt.fdi_latency or {'p50_ms': float('nan'), 'p99_ms': float('nan'),
                             'max_ms': float('nan')}
    print(f'[realtime, {g}] {periods} periods, {rt.misses} deadline misses: '
          f'{100 * hit:.3f} % of 1 ms deadlines met (target >= 99.9 %); FDI latency '
          f'from the stamp p50 {lat["p50_ms"]:.3f} / p99 {lat["p99_ms"]:.3f} / max '
          f'{lat["max_ms"]:.3f} ms; {rt.plant_line}')
    _report(f'realtime, {g}', rt)
    return (g, ls.sim_s / ls.wall_s, chain.sim_s / chain.wall_s, 100 * hit,
            lat['p50_ms'], lat['p99_ms'], sum(ls.cpu_s.values()) / ls.sim_s)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``graph_benchmark``."""
    ap = argparse.ArgumentParser(prog='graph_benchmark', description=__doc__.splitlines()[0])
    ap.add_argument('--lockstep-duration', type=float, default=10.0)
    ap.add_argument('--realtime-duration', type=float, default=60.0)
    ap.add_argument('--domain-id', type=int, default=None)
    ap.add_argument('--groupings', nargs='+', choices=tuple(GROUPINGS), default=list(GROUPINGS),
                    help='groupings of the nodes into processes to measure (default: all)')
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
          'real-time deadlines met | FDI latency p50 / p99 (ms) | CPU s per simulated s '
          '(lock-step, recorded, all processes) |')
    print('|---|---|---|---|---|---|')
    for g, ls, chain, hit, p50, p99, cpu in rows:
        print(f'| {g} | {ls:.2f} | {chain:.2f} | {hit:.3f} % | {p50:.2f} / {p99:.2f} | '
              f'{cpu:.2f} |')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
