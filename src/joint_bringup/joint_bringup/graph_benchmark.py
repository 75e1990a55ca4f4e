"""Benchmark of the node graph: lock-step speed, real-time deadlines, CPU per node, recorder.

Runs the real processes (as ``run_graph`` does): a recorded lock-step run, the same without the
recorder, and a recorded real-time run, and prints the figures (CPU seconds include each
process's start-up, about 1.5 s).  Asserts nothing (benchmarks are scripts, not tests).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import sys
import tempfile

from joint_bringup.launcher import LaunchError, run_graph


def _report(name: str, s) -> None:
    rec = sum(s.recorded.values())
    print(f'[{name}] {s.sim_s:.1f} s simulated in {s.wall_s:.2f} s wall: '
          f'{s.sim_s / s.wall_s:.2f} sim s per wall s')
    print(f'[{name}] CPU s per simulated s: ' +
          ', '.join(f'{k} {v / s.sim_s:.2f}' for k, v in s.cpu_s.items()))
    print(f'[{name}] recorder: {rec} messages, {rec / s.wall_s:.0f} msg/s, lost '
          f'{sum(s.lost.values()) if s.lost else 0}')


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``graph_benchmark``."""
    ap = argparse.ArgumentParser(prog='graph_benchmark', description=__doc__.splitlines()[0])
    ap.add_argument('--lockstep-duration', type=float, default=10.0)
    ap.add_argument('--realtime-duration', type=float, default=60.0)
    ap.add_argument('--domain-id', type=int, default=None)
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix='graph_bench_'))
    try:
        ls = run_graph(args.lockstep_duration, 'lockstep', bag=tmp / 'lockstep',
                       domain_id=args.domain_id)
        _report('lockstep', ls)
        chain = run_graph(args.lockstep_duration, 'lockstep', bag=None, domain_id=args.domain_id)
        print(f'[lockstep, no recorder] {chain.sim_s / chain.wall_s:.2f} sim s per wall s '
              '(the plant -> sensors -> controller -> plant chain alone)')
        rt = run_graph(args.realtime_duration, 'realtime', bag=tmp / 'realtime',
                       domain_id=args.domain_id)
        periods = int(round(rt.sim_s * 1000))
        hit = 1.0 - rt.misses / periods if periods else float('nan')
        print(f'[realtime] {periods} periods, {rt.misses} deadline misses: '
              f'{100 * hit:.3f} % of 1 ms deadlines met (target >= 99.9 %); {rt.plant_line}')
        _report('realtime', rt)
    except LaunchError as err:
        print(f'graph_benchmark: {err} (kept {tmp})', file=sys.stderr)
        return 1
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
