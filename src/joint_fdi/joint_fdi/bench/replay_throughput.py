"""Benchmark of the FDI replay: samples per second and real-time factor (``fdi_benchmark``).

Simulates the reference joint once (fault-free, thesis trajectory), turns it into the FDI's
recording (every signal, and the prototype's q, theta_m, tau_J, i_q), replicates the arrays to
``--duration`` seconds and times :meth:`joint_fdi.core.detector.FdiCore.run` on them (compiled
kernel + flags + isolation), best of ``--repeat`` runs, pinned to one core after a warm-up that
loads the compiled kernel.  As a baseline in the same run it times the live path
(:meth:`FdiCore.step`, one Python call per sample) on a shorter stretch.  End to end it times,
on a graph bag (``--bag``, or one written from a ``--bag-duration`` simulation), reading it
into a recording (:func:`joint_fdi.io.sources.load_recording`), ``replay`` without an output
folder (read + FDI + summary) and ``replay`` writing its output bag.  Prints figures; asserts
nothing (benchmarks are scripts, not tests).
"""
from __future__ import annotations

import argparse
from collections.abc import Callable
import math
import os
import sys
import time

import numpy as np

SAMPLE_RATE_HZ = 1000.0
TARGET_FACTOR = 200.0


def _tile(rec, n: int):
    """``rec`` repeated to ``n`` samples on a continuous time base."""
    from joint_fdi.core.recording import Recording
    reps = int(np.ceil(n / rec.n))
    u = np.tile(rec.u, (reps, 1))[:n]
    valid = np.tile(rec.valid, (reps, 1))[:n]
    dt = float(np.median(np.diff(rec.t)))
    out = Recording(t=np.arange(n) * dt, u=u, valid=valid, groups=rec.groups,
                    source=f'{rec.source} x{reps}')
    trace = getattr(rec, 'trace', None)
    if trace is not None:
        out.trace = np.tile(trace, (reps, 1))[:n]
    return out


def _best(fn: Callable[[], object], repeat: int) -> float:
    walls = []
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return min(walls)


def _end_to_end(args, fp, th) -> None:
    """Reading, replay without and with the output bag, on a graph bag; prints the figures."""
    from pathlib import Path
    import shutil
    import tempfile

    from joint_fdi.io.sources import load_recording
    from joint_fdi.offline.replay import replay
    tmp = Path(tempfile.mkdtemp(prefix='fdi_benchmark_'))
    try:
        if args.bag:
            bag = Path(args.bag)
        else:
            from joint_fdi.evaluation.simulated_runs import write_graph_bag
            from joint_sim.params import load_params
            from joint_sim.simulate import simulate
            bag = write_graph_bag(tmp / 'graph_bag', simulate(load_params(), args.bag_duration))
        rec = load_recording(bag, params=fp)
        span = float(rec.t[-1] - rec.t[0]) if rec.n > 1 else float('nan')
        runs = {'read (load_recording)': lambda: load_recording(bag, params=fp),
                'replay, no output folder': lambda: replay(bag, params=fp, thresholds=th,
                                                           plots=False),
                'replay, output bag + summary': lambda: replay(
                    bag, params=fp, thresholds=th, out_dir=_fresh(tmp / 'out'), plots=False)}
        print(f'end to end on {bag} ({rec.n} samples, {span:.1f} s), best of {args.repeat}:')
        for name, fn in runs.items():
            wall = _best(fn, args.repeat)
            print(f'  {name:30s} {wall:7.3f} s -> {rec.n / wall:>10,.0f} samples/s = '
                  f'{span / wall:7,.1f}x real time')
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _fresh(path):
    import shutil
    shutil.rmtree(path, ignore_errors=True)
    return path


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``fdi_benchmark``."""
    ap = argparse.ArgumentParser(prog='fdi_benchmark', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=60.0,
                    help='replayed data in s (replicated from one simulation)')
    ap.add_argument('--sim-duration', type=float, default=6.0,
                    help='simulated s that are replicated')
    ap.add_argument('--step-duration', type=float, default=5.0,
                    help='s of data for the per-sample (live path) baseline')
    ap.add_argument('--repeat', type=int, default=3, help='timed runs (best is reported)')
    ap.add_argument('--bag', help='graph bag for the end-to-end figures (default: one written '
                                  'from a simulation)')
    ap.add_argument('--bag-duration', type=float, default=10.0,
                    help='s of the simulated graph bag written when --bag is not given')
    args = ap.parse_args(argv)
    durations = (args.duration, args.sim_duration, args.step_duration, args.bag_duration)
    if not all(math.isfinite(d) and d > 0 for d in durations):
        print('fdi_benchmark: error: durations must be finite and > 0 s', file=sys.stderr)
        return 2
    if args.repeat < 1:
        print('fdi_benchmark: error: --repeat must be >= 1', file=sys.stderr)
        return 2
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        pinned = 'pinned to one core'
    except (AttributeError, OSError):
        pinned = 'not pinned'
    t0 = time.perf_counter()
    from joint_fdi.core.detector import FdiCore
    from joint_fdi.core.params import load_fdi_params
    from joint_fdi.core.thresholds import Thresholds
    from joint_fdi.evaluation.calibration import VARIANTS
    from joint_fdi.evaluation.simulated_runs import recording_from_sim
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate
    fp = load_fdi_params()
    try:
        th = Thresholds.load()
        th_note = 'shipped thresholds'
    except ValueError:
        from joint_fdi.evaluation.calibration import infinite_thresholds
        th = infinite_thresholds()
        th_note = 'infinite thresholds (no shipped file)'
    res = simulate(load_params(overrides={'trajectory.kind': 'thesis'}), args.sim_duration)
    n = int(round(args.duration * SAMPLE_RATE_HZ))
    n_step = int(round(args.step_duration * SAMPLE_RATE_HZ))
    print(f'FDI replay benchmark: {args.duration:g} s of data at {SAMPLE_RATE_HZ:g} Hz '
          f'({n} samples, {args.sim_duration:g} s simulated and replicated), {th_note}, '
          f'{pinned}, best of {args.repeat}')
    for variant, inputs in VARIANTS.items():
        rec = _tile(recording_from_sim(res, inputs=inputs), n)
        core = FdiCore(fp, th, rec.groups)
        core.run_recording(rec.slice(0, 200))                      # load the compiled kernel
        if variant == 'full':
            print(f'import + simulation + kernel load: {time.perf_counter() - t0:.2f} s')

        def run(core=core, rec=rec):
            core.reset()
            return core.run_recording(rec)
        wall = _best(run, args.repeat)
        trace = getattr(rec, 'trace', None)

        def step(core=core, rec=rec, trace=trace):
            core.reset()
            for i in range(n_step):
                if trace is None:
                    core.step(rec.t[i], rec.u[i], rec.valid[i])
                else:
                    core.step(rec.t[i], rec.u[i], rec.valid[i], trace=trace[i])
        wall_step = _best(step, 1)
        rate, rate_step = n / wall, n_step / wall_step
        ok = 'meets' if rate / SAMPLE_RATE_HZ >= TARGET_FACTOR else 'BELOW'
        print(f'{variant:>9} ({len(core.availability.enabled)} residuals): FdiCore.run '
              f'{wall:.3f} s -> {rate:,.0f} samples/s = {rate / SAMPLE_RATE_HZ:,.0f}x real time '
              f'at 1 kHz ({ok} the {TARGET_FACTOR:g}x target); per-sample FdiCore.step '
              f'baseline {rate_step:,.0f} samples/s = {rate_step / SAMPLE_RATE_HZ:,.1f}x; '
              f'ratio {rate / rate_step:,.0f}')
    _end_to_end(args, fp, th)
    return 0


if __name__ == '__main__':
    sys.exit(main())
