"""The issue's targets: the figure achieved for each, and whether it is met.

- no false alarm in the fault-free runs (and no fault run flagged before its onset);
- >= 95 % of the observable faults detected as asked (a steady flag where the change lasts);
- >= 90 % of those isolated to the right component;
- median detection delay <= 20 ms;
- the faults no method can see listed with their reason;
- 500 scenarios x 3 s in < 3 min on 2 cores (:func:`wall_projection`).
"""
from __future__ import annotations

import math

import numpy as np

from joint_fdi.evaluation.report.scenario_summary import (
    delays, detected_as_asked, detected_steady, expected_component, false_flags, fault_key,
    isolated_right, observable, refined_verdict,
)

TARGET_DETECTED = 0.95
TARGET_ISOLATED = 0.90
TARGET_DELAY_S = 0.020
TARGET_WALL = (500, 3.0, 180.0, 2)      # scenarios, s each, wall s, cores


def wall_projection(runs: list[dict], meta: dict) -> dict:
    """The campaign's wall time and the projection to the target (500 scenarios x 3 s, 2 cores).

    ``500 x`` the mean CPU time of the 3 s fault scenarios ``/ 2`` -- what the work costs on
    two free cores; on a shared machine their wall time also holds the waiting (given beside
    it, ``500 x`` mean worker wall time ``/ min(jobs, 2)``).
    """
    n_target, dur, limit, cores = TARGET_WALL
    three = [s for s in runs
             if abs(float((s.get('scenario') or {}).get('duration_s', 0)) - dur) < 1e-9]
    worker = [float(s['wall_s']) for s in three if s.get('wall_s') is not None]
    cpu = [float(s['cpu_s']) for s in three if s.get('cpu_s') is not None]
    done = [r for r in meta.get('runs', []) if r.get('n_run')]
    last = done[-1] if done else None
    jobs = (last or {}).get('jobs') or cores
    out = {'n_worker': len(worker), 'n_cpu': len(cpu), 'last_run': last,
           'runs': meta.get('runs', [])}
    if worker:
        out['mean_worker_s'] = float(np.mean(worker))
        out['projected_wall_s'] = n_target * out['mean_worker_s'] / min(jobs, cores)
    if cpu:
        out['mean_cpu_s'] = float(np.mean(cpu))
        out['projected_s'] = n_target * out['mean_cpu_s'] / cores
    elif worker:
        out['projected_s'] = out['projected_wall_s']
    return out


def _pct(k: int, n: int) -> str:
    return f'{100.0 * k / n:.1f} % ({k} of {n})' if n else '-'


def _false_alarm_target(runs: list[dict], fault_free: list[dict]) -> dict:
    n_ff_alarm = sum(1 for s in fault_free if false_flags(s))
    n_pre = sum(false_flags(s) > 0 for s in runs)
    ff_min = sum(float(s['scenario']['duration_s']) for s in fault_free) / 60.0
    return {'name': 'false alarms in the fault-free runs', 'target': '0',
            'achieved': f'{n_ff_alarm} of {len(fault_free)} runs ({ff_min:.1f} min); '
                        f'{n_pre} fault runs flagged before their onset',
            'met': (n_ff_alarm == 0 and n_pre == 0) if fault_free else None}


def _detection_target(known: list[dict], obs: list[dict], det: list[dict]) -> dict:
    strict = [s for s in obs if detected_steady(s)]
    note = (f'{len(obs)} of {len(known)} fault runs observable; strictly steady: '
            f'{_pct(len(strict), len(obs))}' if known else
            'no observability in these summaries (campaign run before it was recorded)')
    return {'name': 'observable faults detected (steady flag; a transient change: a '
                    'short peak)', 'target': f'>= {100 * TARGET_DETECTED:.0f} %',
            'achieved': _pct(len(det), len(obs)),
            'met': (len(det) >= TARGET_DETECTED * len(obs)) if obs else None,
            'note': note}


def _right(s: dict) -> bool:
    return isolated_right(expected_component(*fault_key(s)), s.get('verdict') or '')


def _refined_right(s: dict) -> bool:
    return isolated_right(expected_component(*fault_key(s)), refined_verdict(s))


def _isolation_target(runs: list[dict], det: list[dict]) -> dict:
    iso = [s for s in det if _right(s)]
    return {'name': 'detected observable faults isolated to the right component',
            'target': f'>= {100 * TARGET_ISOLATED:.0f} %',
            'achieved': _pct(len(iso), len(det)),
            'met': (len(iso) >= TARGET_ISOLATED * len(det)) if det else None,
            'note': f'of all fault runs: {_pct(sum(map(_right, runs)), len(runs))}; with '
                    f'the fault identification as a second stage (offline): '
                    f'{_pct(sum(map(_refined_right, det)), len(det))}'}


def _delay_target(det: list[dict]) -> dict:
    d = [min(delays(s)) for s in det if delays(s)]
    med = float(np.median(d)) if d else math.nan
    return {'name': 'median detection delay (first residual flag, detected observable '
                    'faults)', 'target': f'<= {1e3 * TARGET_DELAY_S:.0f} ms',
            'achieved': f'{1e3 * med:.1f} ms over {len(d)} runs' if d else '-',
            'met': (med <= TARGET_DELAY_S) if d else None}


def _wall_target(runs: list[dict], meta: dict) -> dict:
    w = wall_projection(runs, meta)
    n_t, dur, limit, cores = TARGET_WALL
    if 'projected_s' in w:
        last = w['last_run'] or {}
        if 'mean_cpu_s' in w:
            achieved = (f"{w['projected_s']:.0f} s projected from CPU time ({w['mean_cpu_s']:.2f} "
                        f"s per {dur:g} s scenario over {w['n_cpu']} runs; from their wall time "
                        f"{w['projected_wall_s']:.0f} s)")
        else:
            achieved = (f"{w['projected_s']:.0f} s projected ({w['mean_worker_s']:.2f} s per "
                        f"{dur:g} s scenario over {w['n_worker']} runs)")
        if last:
            load = last.get('load_avg_end') or [None]
            achieved += (f"; this campaign: {last['n_run']} scenarios in {last['wall_s']:.0f} s "
                         f"with {last.get('jobs')} jobs"
                         + (f', load average {load[0]:.1f}' if load[0] is not None else ''))
        met = w['projected_s'] < limit
    else:
        achieved, met = '-', None
    return {'name': f'campaign wall time: {n_t} scenarios x {dur:g} s on {cores} cores',
            'target': f'< {limit / 60:.0f} min', 'achieved': achieved, 'met': met}


def targets(runs: list[dict], fault_free: list[dict], meta: dict) -> list[dict]:
    """The issue's targets: ``{name, target, achieved, met, note}`` each (met None: no data)."""
    known = [s for s in runs if observable(s) is not None]
    obs = [s for s in known if observable(s)]
    det = [s for s in obs if detected_as_asked(s)]
    n_unobs = len(known) - len(obs)
    unobservable = {'name': 'faults no method can see: listed with the physical reason',
                    'target': 'listed', 'achieved': f'{n_unobs} fault runs, see below',
                    'met': True if known else None}
    return [_false_alarm_target(runs, fault_free), _detection_target(known, obs, det),
            _isolation_target(runs, det), _delay_target(det), unobservable,
            _wall_target(runs, meta)]
