"""How the parameter-change test behaves on simulated joints: its false alarms and its power.

``python -m joint_fdi.evaluation.parameter_change_check [--plants 0-2] [--fault none|link|motor]
[--magnitude 2] [--duration-s 8]``

Per plant of the parameter spread (``spread:<k>``), trajectory (thesis, prototype), load (0,
5 N m) and variant (full, prototype inputs): the FDI is commissioned on a fault-free run (as
the campaign's ``--fdi-model commissioned`` does), a second run with another noise seed -- with
the link's or the motor's friction times ``--magnitude`` from the start, or fault-free -- is
identified the same way, and :func:`joint_fdi.offline.parameter_change.compare_parameters`
judges it.  Prints every run with a fault or a condition and the counts.
"""
from __future__ import annotations

import argparse
import collections
import sys

import numpy as np


TRAJECTORIES = ('thesis', 'prototype')
LOADS_NM = (0.0, 5.0)
VARIANT_NAMES = ('full', 'prototype')
SEED0 = 300


def plant_list(text: str) -> list[int]:
    """``'0-2,5'`` -> ``[0, 1, 2, 5]`` (ValueError naming the bad part)."""
    out = []
    for part in (p.strip() for p in text.split(',')):
        a, sep, b = part.partition('-')
        if not (a.isdigit() and (not sep or b.isdigit())):
            raise ValueError(f'bad plant {part!r} in {text!r} (e.g. 0-2,5)')
        out += list(range(int(a), int(b) + 1)) if sep else [int(a)]
    return out


def run(plants, fault: str, magnitude: float, duration_s: float, echo=print) -> dict:
    """The counts over every plant, trajectory, load and variant."""
    from joint_faults.schedule import Schedule
    from joint_fdi.core.tolerances import ModelTolerances
    from joint_fdi.evaluation.campaign import worker
    from joint_fdi.evaluation.campaign.scenarios import VARIANTS
    from joint_fdi.evaluation.simulated_runs import recording_from_sim, simulate_plant
    from joint_fdi.offline.commission_fit import fit_model
    from joint_fdi.offline.model_regressions import ModelIdentificationError
    from joint_fdi.offline.parameter_change import compare_parameters, estimates_doc
    tol = ModelTolerances.load()
    sched = None if fault == 'none' else Schedule.from_dict({'faults': [{
        'id': 'check', 'kind': 'friction_gain', 'target': fault, 'magnitude': magnitude,
        'start_s': 0.0}]})
    cnt = collections.Counter()
    zmax = []
    for k in plants:
        plant, seed = f'spread:{k}', SEED0 + k
        for traj in TRAJECTORIES:
            for load in LOADS_NM:
                for var in VARIANT_NAMES:
                    c = worker.commissioned(traj, seed, load, plant, var)
                    res, _ = simulate_plant(worker._sim_params(traj, seed, load), plant,
                                            duration_s, sched)
                    rec = recording_from_sim(res, inputs=VARIANTS[var])
                    try:
                        fit = fit_model([rec], c.params, False, c.lost_motion_rad)
                    except ModelIdentificationError as err:
                        cnt['not identified'] += 1
                        echo(f'{plant} {traj} {load:g} N m {var}: not identified: {err}')
                        continue
                    ch = compare_parameters(estimates_doc(c.model.estimates), fit.estimates, tol)
                    judged = [x for x in ch if x.verdict in ('fault', 'condition')]
                    cnt['runs'] += 1
                    cnt['with a fault'] += any(x.verdict == 'fault' for x in ch)
                    cnt['with a condition'] += any(x.verdict == 'condition' for x in ch)
                    zmax.append(max((abs(x.z) for x in ch if x.verdict != 'not judged'),
                                    default=0.0))
                    if judged:
                        echo(f'{plant} {traj} {load:g} N m {var}: '
                             + '; '.join(x.describe() for x in judged))
    out = dict(cnt)
    if zmax:
        out['median_max_abs_z'] = float(np.median(zmax))
        out['max_abs_z'] = float(np.max(zmax))
    return out


def main(argv=None) -> int:
    """Console entry point: print the runs and the counts."""
    ap = argparse.ArgumentParser(prog='parameter_change_check', description=__doc__.split('\n')[0])
    ap.add_argument('--plants', default='0-2', help='spread plants, e.g. 0-9 (default 0-2)')
    ap.add_argument('--fault', choices=('none', 'link', 'motor'), default='none',
                    help='friction_gain on the link or the motor from the start (default none)')
    ap.add_argument('--magnitude', type=float, default=2.0, help='friction factor (default 2)')
    ap.add_argument('--duration-s', type=float, default=8.0, help='run length (default 8 s)')
    a = ap.parse_args(argv)
    try:
        plants = plant_list(a.plants)
    except ValueError as err:
        print(f'parameter_change_check: --plants: {err}', file=sys.stderr)
        return 2
    if not (a.magnitude >= 0.0 and a.duration_s > 1.0 and np.isfinite(a.magnitude)
            and np.isfinite(a.duration_s)):
        print('parameter_change_check: --magnitude must be >= 0 and --duration-s > 1 s',
              file=sys.stderr)
        return 2
    counts = run(plants, a.fault, a.magnitude, a.duration_s)
    print(f'fault {a.fault}' + (f' x{a.magnitude:g}' if a.fault != 'none' else '') + ': '
          + ', '.join(f'{k} {v:.3g}' if isinstance(v, float) else f'{k} {v}'
                      for k, v in counts.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
