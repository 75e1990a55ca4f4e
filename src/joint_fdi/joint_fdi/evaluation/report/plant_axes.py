"""The campaign's mismatch axis in the report: the FDI's figures on plants it does not know.

A scenario's plant is ``'nominal'`` or ``'spread:<seed>'`` (drawn from the parameter envelope,
:mod:`joint_sim.spread`; the FDI keeps its nominal model and thresholds).  The report's other
figures are those of the nominal plants (:func:`split_plants`); this module adds, beside them,
per plant axis the fault-free runs with a false alarm and their minutes, the fault runs flagged
before the onset and the observable faults detected (:func:`plant_axis_rows`), the issue's
targets for the spread axis (:func:`mismatch_targets`: no false alarm in >= 60 fault-free
minutes, >= 90 % of the observable faults detected), and which residuals raise the false
alarms on which drawn numbers (:func:`false_alarm_factors`).
"""
from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from joint_fdi.evaluation.report.scenario_summary import (
    detected_as_asked, false_flags, fault_key, observable,
)

TARGET_SPREAD_FREE_MIN = 60.0
TARGET_SPREAD_DETECTED = 0.90
#: a drawn number "at one end" of its bounds in the alarm runs: mean position below / above
END_SHARE = 0.3
#: distinct plants a residual must have fired on before its drawn numbers are summarized
MIN_PLANTS = 3


def plant_axis(s: dict) -> str:
    """``'nominal'`` or ``'spread'``: the plant axis of a summary (old ones are nominal)."""
    plant = str((s.get('scenario') or {}).get('plant') or 'nominal')
    return 'nominal' if plant == 'nominal' else plant.split(':', 1)[0]


def fdi_model(s: dict) -> str:
    """``'nominal'`` (the shipped model and thresholds) or ``'commissioned'``."""
    return str((s.get('scenario') or {}).get('fdi_model') or 'nominal')


def variant(s: dict) -> str:
    """The signal variant of a summary (``'full'``, ``'prototype'``)."""
    return str((s.get('scenario') or {}).get('variant') or 'full')


def split_plants(summaries: Sequence[dict]) -> tuple[list[dict], list[dict]]:
    """The summaries of nominal plants watched by the nominal FDI, and the others."""
    def base(s):
        return plant_axis(s) == 'nominal' and fdi_model(s) == 'nominal'
    return [s for s in summaries if base(s)], [s for s in summaries if not base(s)]


def _pct(k: int, n: int) -> str:
    return f'{100.0 * k / n:.1f} % ({k} of {n})' if n else '-'


def _axis_figures(runs: Sequence[dict]) -> dict:
    free = [s for s in runs if fault_key(s) is None]
    faulty = [s for s in runs if fault_key(s) is not None]
    obs = [s for s in faulty if observable(s)]
    return {'n_free': len(free), 'free_alarm': sum(1 for s in free if false_flags(s)),
            'free_min': sum(float(s['scenario']['duration_s']) for s in free) / 60.0,
            'n_faulty': len(faulty), 'pre_onset': sum(false_flags(s) > 0 for s in faulty),
            'n_obs': len(obs), 'detected': sum(map(detected_as_asked, obs))}


def plant_axis_rows(summaries: Sequence[dict]) -> dict[tuple[str, str, str], dict]:
    """Per (plant axis, FDI model, variant), nominal first: the false-alarm and detection figures.

    With both variants, an ``'all'`` row of the pair comes first.
    """
    groups: dict[tuple[str, str, str], list[dict]] = defaultdict(list)
    for s in summaries:
        groups[(plant_axis(s), fdi_model(s), variant(s))].append(s)
    for a, m in {k[:2] for k in list(groups)}:
        parts = [groups[k] for k in list(groups) if k[:2] == (a, m)]
        if len(parts) > 1:
            groups[(a, m, 'all')] = [s for p in parts for s in p]
    order = sorted(groups, key=lambda k: (k[0] != 'nominal', k[0], k[1] != 'nominal', k[1],
                                          k[2] != 'all', k[2]))
    return {k: _axis_figures(groups[k]) for k in order}


def mismatch_targets(spread: Sequence[dict]) -> list[dict]:
    """The issue's targets of the spread plants (``{name, target, achieved, met}`` each)."""
    f = _axis_figures(spread)
    free_ok = f['n_free'] > 0 and f['free_min'] >= TARGET_SPREAD_FREE_MIN - 1e-9
    return [
        {'name': 'false alarms in the fault-free runs on spread plants (>= '
                 f'{TARGET_SPREAD_FREE_MIN:.0f} min, both trajectories, loads 0 and 5 N m)',
         'target': '0', 'achieved': f"{f['free_alarm']} of {f['n_free']} runs "
                                    f"({f['free_min']:.1f} min); {f['pre_onset']} fault runs "
                                    'flagged before their onset',
         'met': (f['free_alarm'] == 0 and f['pre_onset'] == 0 and free_ok)
         if f['n_free'] else None},
        {'name': 'observable faults detected on spread plants (steady flag; a transient '
                 'change: a short peak)', 'target': f'>= {100 * TARGET_SPREAD_DETECTED:.0f} %',
         'achieved': _pct(f['detected'], f['n_obs']),
         'met': (f['detected'] >= TARGET_SPREAD_DETECTED * f['n_obs']) if f['n_obs'] else None}]


@lru_cache(maxsize=1)
def _bounds() -> dict[str, tuple[float, float]]:
    """The shipped envelope's bounds per entry (the drawn numbers' scale)."""
    from joint_sim.spread import load_envelope
    return {e.name: (e.lo, e.hi) for e in load_envelope().entries}


def _position(name: str, x: float) -> float | None:
    lo, hi = _bounds().get(name, (None, None))
    if lo is None or hi <= lo:
        return None
    return (float(x) - lo) / (hi - lo)


def false_alarm_factors(spread_free: Sequence[dict]) -> list[dict]:
    """Which residuals raise false alarms in fault-free spread runs, on which drawn numbers.

    Per residual with a false alarm (most runs first): the runs it fired in, the runs it was
    evaluated in, the distinct plants it fired on, and -- when those are at least
    :data:`MIN_PLANTS` -- the envelope entries whose drawn numbers sit at one end of their
    bounds over those plants (mean position within ``[lo, hi]`` below :data:`END_SHARE` or
    above ``1 - END_SHARE``; over all plants it is about 0.5), with that mean position.
    """
    by_res: dict[str, list[dict]] = {}
    for s in spread_free:
        for name in (s.get('false_flags') or {}).get('residuals') or ():
            by_res.setdefault(name, []).append(s)
    rows = []
    for name, runs in sorted(by_res.items(), key=lambda kv: (-len(kv[1]), kv[0])):
        plants = {str(s['scenario'].get('plant')): s.get('plant_factors') or {} for s in runs}
        pos: dict[str, list[float]] = {}
        for factors in plants.values():
            for entry, x in factors.items():
                p = _position(entry, x)
                if p is not None:
                    pos.setdefault(entry, []).append(p)
        ends = {e: float(np.mean(v)) for e, v in pos.items()
                if abs(float(np.mean(v)) - 0.5) > 0.5 - END_SHARE}
        evaluated = sum(((s.get('residuals') or {}).get(name) or {}).get('class') != 'n/a'
                        for s in spread_free)
        rows.append({'residual': name, 'runs': len(runs), 'evaluated': evaluated,
                     'plants': len(plants),
                     'ends': dict(sorted(ends.items(), key=lambda kv: -abs(kv[1] - 0.5)))
                     if len(plants) >= MIN_PLANTS else {}})
    return rows


def mismatch_section(summaries: Sequence[dict]) -> list[str]:
    """Markdown: the plant axes side by side, the spread targets, the false alarms' factors."""
    _, others = split_plants(summaries)
    if not others:
        return []
    spread = [s for s in others if plant_axis(s) != 'nominal' and fdi_model(s) == 'nominal']
    out = ['## Mismatched plants (parameter spread)', '',
           'Plants drawn from the parameter envelope (`config/parameter_envelope.yaml` of '
           'joint_sim) while the FDI keeps its nominal model and thresholds (FDI `nominal`), '
           'or with the FDI commissioned (`fdi_commission`) on a fault-free 8 s run of each '
           "plant (FDI `commissioned`); the other sections of this report are the nominal "
           "plants' figures with the nominal FDI (the first rows here).", '',
           '| plant | FDI | variant | fault-free runs with a false alarm | fault-free minutes | '
           'fault runs flagged before the onset | observable faults detected |',
           '|---|---|---|---|---|---|---|']
    for (axis, model, var), f in plant_axis_rows(summaries).items():
        out.append(f"| {axis} | {model} | {var} | {f['free_alarm']} of {f['n_free']} | "
                   f"{f['free_min']:.1f} | {f['pre_onset']} of {f['n_faulty']} | "
                   f"{_pct(f['detected'], f['n_obs'])} |")
    out += ['', '| target (spread plants, nominal FDI) | required | achieved | |',
            '|---|---|---|---|']
    for t in mismatch_targets(spread):
        met = {True: 'met', False: '**not met**', None: 'no data'}[t['met']]
        out.append(f"| {t['name']} | {t['target']} | {t['achieved']} | {met} |")
    rows = false_alarm_factors([s for s in others if plant_axis(s) != 'nominal'
                                and fault_key(s) is None])
    if rows:
        out += ['', 'Residuals with false alarms in the fault-free spread runs, and the drawn '
                'numbers at one end of their bounds on the plants they fired on (mean position '
                f'in [lo, hi]: 0 = lo, 1 = hi; from {MIN_PLANTS} plants on):', '',
                '| residual | runs with a false alarm | plants | drawn numbers at one end |',
                '|---|---|---|---|']
        for r in rows:
            ends = ', '.join(f'`{e}` {p:.2f}' for e, p in r['ends'].items()) or '-'
            out.append(f"| `{r['residual']}` | {r['runs']} of {r['evaluated']} | "
                       f"{r['plants']} | {ends} |")
    return out + ['']
