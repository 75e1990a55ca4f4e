"""Benchmark of the FDI node as a process: ``play`` a recorded bag into ``fdi`` and print figures.

    fdi_node_benchmark [--bag BAG] [--duration 5] [--rate 1.0] [--domain-id 203]

Without ``--bag`` it first records a fault-free lock-step run of the graph (without the FDI).
Then it starts the FDI node and the player (``play --topics <FDI inputs>``, ``observers:=1``,
``wait_for:=[joint_fdi]``) on a private ROS_DOMAIN_ID, plays the recording at ``--rate`` (1.0 =
1 kHz real time) and once at ``--baseline-rate`` (default 2x real time), stops
the node with SIGINT and prints, per run, the samples processed, the node's CPU use while it
ran (core-seconds per simulated second, from the node's exit line; the whole process from
/proc as well), the added latency p50/p99/max (receive of the completing message ->
publish) and the messages the node counted missing/late (non-zero: the node or the transport
did not keep up, those samples were released by the alignment window).  It prints figures
only; it asserts nothing.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import time

from joint_bringup.launcher import cpu_seconds
from joint_fdi.online.topic_decoding import FDI_INPUT_TOPICS

_EXIT = re.compile(r'^fdi: (.*)$', re.M)


def _exe(name: str) -> str:
    return str(Path(sys.executable).parent / name)


def _stop(p: subprocess.Popen, timeout_s: float = 30.0) -> int:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
    try:
        return p.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        return p.wait(timeout=5.0)


def bench_once(bag: Path, rate: float, env: dict, log_dir: Path, tag: str) -> dict:
    """One play of ``bag`` into a fresh FDI node; returns the node's exit figures."""
    flog, plog = log_dir / f'fdi_{tag}.log', log_dir / f'play_{tag}.log'
    with flog.open('w') as fh:
        fdi = subprocess.Popen([_exe('fdi'), '--ros-args', '-p', 'observers:=0'], stdout=fh,
                               stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        with plog.open('w') as fh:
            play = subprocess.Popen([_exe('play'), str(bag), '--rate', str(rate), '--topics',
                                     *FDI_INPUT_TOPICS, '--ros-args', '-p', 'observers:=1',
                                     '-p', 'wait_for:=[joint_fdi]'], stdout=fh,
                                    stderr=subprocess.STDOUT, env=env, start_new_session=True)
        try:
            play_code = play.wait(timeout=600.0)
        finally:
            _stop(play)
        time.sleep(0.5)
        cpu_proc = cpu_seconds(fdi.pid)
    finally:
        code = _stop(fdi)
    m = _EXIT.search(flog.read_text())
    if play_code != 0 or code != 0 or m is None:
        raise SystemExit(f'fdi_node_benchmark: run {tag} failed (play {play_code}, fdi {code});'
                         f' logs: {flog}, {plog}')
    out = dict(kv.split('=', 1) for kv in m.group(1).split())
    out = {k: float(v) for k, v in out.items()}
    out['proc_cpu_s'] = cpu_proc
    pm = re.search(r'wall_s=(\S+)', plog.read_text())
    out['play_wall_s'] = float(pm.group(1)) if pm else float('nan')
    return out


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``fdi_node_benchmark``."""
    ap = argparse.ArgumentParser(prog='fdi_node_benchmark', description=__doc__.splitlines()[0])
    ap.add_argument('--bag', help='recorded bag to play (default: record one first)')
    ap.add_argument('--duration', type=float, default=5.0, help='simulated s to record')
    ap.add_argument('--rate', type=float, default=1.0, help='play speed (1.0 = real time)')
    ap.add_argument('--baseline-rate', type=float, default=2.0,
                    help='second run, for comparison (0 = as fast as possible)')
    ap.add_argument('--domain-id', type=int, default=203, help='private ROS_DOMAIN_ID')
    ap.add_argument('--work-dir', help='where bag and logs go (default: a temporary folder)')
    args = ap.parse_args(argv)
    work = Path(args.work_dir or tempfile.mkdtemp(prefix='fdi_node_bench_'))
    work.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    bag = Path(args.bag) if args.bag else work / 'run'
    if not args.bag:
        from joint_bringup.launcher import run_graph
        print(f'recording {args.duration:g} s lock-step (no FDI) into {bag} ...', flush=True)
        s = run_graph(args.duration, 'lockstep', bag=bag, domain_id=args.domain_id, fdi=False,
                      log_dir=work / 'graph_logs')
        if s.lost or any(c not in (0, None) for c in s.exit_codes.values()):
            raise SystemExit(f'fdi_node_benchmark: recording failed: {s.exit_codes} {s.lost}')
    print(f'bag: {bag}; logs: {work}')
    print(f'{"run":>10s} {"samples":>8s} {"sim_s":>7s} {"cpu_s":>7s} {"cpu/sim_s":>9s} '
          f'{"proc_cpu":>8s} {"p50_ms":>7s} {"p99_ms":>7s} {"max_ms":>7s} {"kHz":>7s} '
          f'{"missing":>7s} {"late":>6s}')
    rows = {}
    tags = (f'rate {args.rate:g}', f'rate {args.baseline_rate:g}')
    for tag, rate in zip(tags, (args.rate, args.baseline_rate)):
        r = bench_once(bag, rate, env, work, tag.replace(' ', '_'))
        sim = r['samples'] * 1e-3
        rows[tag] = r
        khz = r['samples'] / r['play_wall_s'] * 1e-3 if r['play_wall_s'] > 0 else float('nan')
        print(f'{tag:>10s} {int(r["samples"]):8d} {sim:7.2f} {r["run_cpu_s"]:7.2f} '
              f'{r["run_cpu_s"] / sim:9.3f} {r["proc_cpu_s"]:8.2f} '
              f'{r["latency_p50_ms"]:7.3f} {r["p99_ms"]:7.3f} {r["max_ms"]:7.3f} {khz:7.2f} '
              f'{int(r.get("missing", -1)):7d} {int(r.get("late", -1)):6d}',
              flush=True)
    base, fast = rows[tags[0]], rows[tags[1]]
    print(f'cpu/sim_s at rate {args.rate:g} vs rate {args.baseline_rate:g}: '
          f'{(base["run_cpu_s"] / base["samples"]) / (fast["run_cpu_s"] / fast["samples"]):.2f}x')
    print('cpu/sim_s: core-seconds the node used per simulated second between its first input '
          'and its last output; proc_cpu: the whole process incl. start-up; latency: receive of '
          'the message completing a sample -> its outputs published; kHz: samples per wall '
          'second of the player')
    return 0


if __name__ == '__main__':
    sys.exit(main())
