"""Benchmark of the offline plant: simulated seconds per wall second and peak memory.

Runs the closed loop (plant at the PWM rate + sensors + controller) for 10 s at the default
rates, pinned to one core, after one short warm-up run that loads/compiles the kernels.  Prints
the figures; asserts nothing (benchmarks are scripts, not tests).
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``benchmark``."""
    ap = argparse.ArgumentParser(prog='benchmark', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=10.0, help='simulated s per run')
    ap.add_argument('--repeat', type=int, default=3, help='timed runs (best is reported)')
    args = ap.parse_args(argv)
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass
    t0 = time.perf_counter()
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate
    params = load_params()
    simulate(params, 0.05)
    warm = time.perf_counter() - t0
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    walls = []
    for _ in range(max(1, args.repeat)):
        t = time.perf_counter()
        res = simulate(params, args.duration)
        walls.append(time.perf_counter() - t)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    best = min(walls)
    steps = args.duration * params.drive.pwm_frequency_hz
    print(f'rates: PWM/electrical {params.drive.pwm_frequency_hz:.0f} Hz, sensors/controller '
          f'{params.controller.rate_hz:.0f} Hz; one core')
    print(f'import + kernel load/compile + warm-up: {warm:.2f} s')
    print(f'{args.duration:.1f} s simulated: wall best {best:.3f} s, median '
          f'{float(np.median(walls)):.3f} s over {len(walls)} runs')
    print(f'real-time factor: {args.duration / best:.1f}x (target >= 100x); '
          f'{best / steps * 1e9:.0f} ns per PWM step')
    print(f'peak RSS: {rss / 1024:.1f} MiB (after warm-up {rss0 / 1024:.1f} MiB); '
          f'{res.t.size} samples per signal')
    return 0


if __name__ == '__main__':
    sys.exit(main())
