"""Benchmark of the model-tolerance terms: their extra cost per sample.

``python -m joint_fdi.bench.tolerance_cost`` simulates the reference joint once (fault-free,
thesis trajectory), and times :meth:`joint_fdi.core.detector.FdiCore.run` (offline, the
compiled loop) and :meth:`FdiCore.step` (live, one call per sample) with the shipped thresholds,
once with their model tolerances (:mod:`joint_fdi.core.tolerances`: one perturbed kernel copy
per bound) and once without (the baseline in the same run), for every signal and for the
prototype's q, theta_m, tau_J, i_q.  Best of ``--repeat`` runs after a warm-up, pinned to one
core.  Prints figures; asserts nothing (benchmarks are scripts, not tests).
"""
from __future__ import annotations

import argparse
import os
import sys
import time


def _best(fn, repeat: int) -> float:
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _figures(core, rec, n_step: int, repeat: int) -> tuple[float, float]:
    """(run, step) seconds per sample of ``core`` on ``rec``."""
    def run():
        core.reset()
        core.run_recording(rec)

    def step():
        core.reset()
        for k in range(n_step):
            core.step(rec.t[k], rec.u[k], rec.valid[k], None if rec.trace is None
                      else rec.trace[k])
    run()
    return _best(run, repeat) / rec.n, _best(step, repeat) / n_step


def main(argv: list[str] | None = None) -> int:
    """Print the cost per sample with and without the tolerance terms."""
    ap = argparse.ArgumentParser(prog='tolerance_cost', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=8.0, help='simulated s timed offline')
    ap.add_argument('--step-duration', type=float, default=2.0,
                    help='s of it timed through the live path')
    ap.add_argument('--repeat', type=int, default=3, help='timed runs (best is reported)')
    args = ap.parse_args(argv)
    if not (args.duration > 0 and 0 < args.step_duration <= args.duration
            and args.repeat >= 1):
        print('tolerance_cost: error: need durations > 0 s (step <= duration), repeat >= 1',
              file=sys.stderr)
        return 2
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        pinned = 'pinned to one core'
    except (AttributeError, OSError):
        pinned = 'not pinned'
    from joint_fdi.core.detector import FdiCore
    from joint_fdi.core.params import load_fdi_params
    from joint_fdi.core.thresholds import Thresholds
    from joint_fdi.core.tolerances import ModelTolerances
    from joint_fdi.evaluation.simulated_runs import recording_from_sim
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate
    fp = load_fdi_params()
    th = Thresholds.load()
    res = simulate(load_params(overrides={'trajectory.kind': 'thesis'}), args.duration)
    n_step = int(round(args.step_duration / fp.processing.sample_period_s))
    print(f'tolerance_cost: {args.duration:g} s at 1 kHz offline, {args.step_duration:g} s '
          f'live, best of {args.repeat}, {pinned}; tolerances: '
          f'{", ".join(th.tolerances.names) if th.tolerances else "none"}')
    print(f'{"signals":10s} {"copies":>6s} {"run us/sample":>14s} {"(without)":>10s} '
          f'{"extra":>8s} {"step us/sample":>15s} {"(without)":>10s} {"extra":>8s}')
    for label, inputs in (('full', None), ('prototype', ('q', 'theta_m', 'tau_j', 'i_q'))):
        rec = recording_from_sim(res, inputs=inputs)
        with_tol = FdiCore(fp, th, rec.groups)
        bare = FdiCore(fp, th, rec.groups, tolerances=ModelTolerances())
        run_t, step_t = _figures(with_tol, rec, n_step, args.repeat)
        run_b, step_b = _figures(bare, rec, n_step, args.repeat)
        copies = with_tol.propagation.n_copies if with_tol.propagation else 0
        print(f'{label:10s} {copies:6d} {run_t * 1e6:14.2f} {run_b * 1e6:10.2f} '
              f'{(run_t - run_b) * 1e6:8.2f} {step_t * 1e6:15.2f} {step_b * 1e6:10.2f} '
              f'{(step_t - step_b) * 1e6:8.2f}')
    print('extra: the tolerance terms (perturbed kernel copies, friction term, change-test '
          'dead zone); at 1 kHz live, 1 us/sample is 0.1 % of a core')
    return 0


if __name__ == '__main__':
    sys.exit(main())
