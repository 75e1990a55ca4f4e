"""Why a fault is or is not detected: evidence from the campaign runs plus the physics.

Two kinds of reasons are put together for the report (:mod:`joint_fdi.evaluation.report.sections`):

- **evidence**, computed from the summaries of the fault's runs (:func:`evidence`): which
  residual flagged, how steadily, from when; how close the others came to their thresholds
  (max |r|/threshold after the onset); whether a residual could run at all (a missing stream,
  a signal the variant lacks); whether the change detection saw what the fixed thresholds
  missed; how far the fault moved the measured signals (noise levels,
  :mod:`joint_fdi.evaluation.observability`);
- **physics**, the curated reasons of the known systematic causes, with their numbers computed
  from the FDI's model (K, N, k_m), the shipped thresholds and the sensors' resolution
  (:func:`physics_context`): e.g. a tau_J fault enters the redundancy only as tau_J/K in q^
  (5 N m = 1.7e-4 rad, one link-encoder count), or the thesis's own slips (eq. 5.23 divides
  tau_J by N, eq. 5.46 by K; eq. 6.1 prints k_m dq for k_m i_q).

The prose is data: ``explanations.yaml`` beside this module holds every sentence with named
placeholders, and the rules that say when a reason applies (thesis table, column, fault kind
and target as ``fnmatch`` patterns, ``|`` between alternatives, and the kind of disagreement).
This module computes the fields (:data:`CONTEXT_FIELDS`, :data:`RUN_FIELDS`,
:data:`FIELD_SETS`, :data:`EVIDENCE_FIELDS`) and picks the texts;
:mod:`joint_fdi.evaluation.report.explanation_texts` loads, checks and fills them.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
import math
from pathlib import Path

import numpy as np

from joint_fdi.core.signals import RESIDUAL_NAMES, RESIDUALS
from joint_fdi.evaluation.report.explanation_texts import (
    Rule, Texts, Vocabulary, load_texts, render,
)
from joint_fdi.evaluation.report.scenario_summary import (
    comm_seen, detected_any, magnitude, observable, peak_ratio, residual_class,
)

Ctx = dict
Ev = dict


# ----------------------------------------------------------------------------- context
def physics_context(levels: dict | None = None) -> Ctx:
    """Numbers the reasons quote: FDI model, shipped thresholds, sensor levels.

    ``levels``: the noise / resolution level per measured signal the campaign used
    (``campaign.json``); the reference sensors' values when absent.
    """
    from joint_fdi.core.params import load_fdi_params
    from joint_fdi.core.thresholds import Thresholds
    fp = load_fdi_params()
    m = fp.model
    thr = Thresholds.load()
    lv = {'q': 2 * math.pi / 36000, 'theta_m': 2 * math.pi / 20000, 'tau_j': 0.03,
          'i1': 0.03, 'i_q': 0.03, 'u_dc': 0.02}
    lv.update(levels or {})
    src = list(thr.sources)
    n_runs = len(src) - 1 if src and str(src[0]).startswith('command') else len(src)
    return {'K': float(m.stiffness_nm_per_rad), 'N': float(m.gear_ratio),
            'k_m': float(m.torque_constant_nm_per_a), 'd': float(m.damping_nms_per_rad),
            'f_vel': float(fp.processing.velocity_filter_hz), 'margin': float(thr.margin),
            'n_calib': n_runs, 'dynamic': bool(getattr(thr, 'dynamic', False)),
            'align_window_s': float(fp.processing.align_window_s),
            'u_dc_v': float(m.bus_voltage_v),
            'thr': {n: float(thr.values[i]) for i, n in enumerate(RESIDUAL_NAMES)},
            'ffm': {n: float(thr.fault_free_max[i]) for i, n in enumerate(RESIDUAL_NAMES)},
            'levels': lv}


# ----------------------------------------------------------------------------- evidence
def column_class(s: dict, names: Sequence[str]) -> str:
    """The class of a thesis column (residuals ``names``) in one run: the best of them."""
    cls = [residual_class(s, n) for n in names]
    if all(c == 'n/a' for c in cls):
        return 'n/a'
    for c in ('steady', 'peak'):
        if c in cls:
            return c
    return 'none'


def _fixed_ratio(s: dict, name: str) -> float | None:
    """Max |r| / fixed threshold after the onset (None: not recorded)."""
    v = (s.get('peak_ratio') or {}).get(name)
    return v[2] if v and len(v) > 2 else None


def _first_flag(s: dict, names: Sequence[str]) -> tuple[str, float] | None:
    best = None
    for n in names:
        d = ((s.get('residuals') or {}).get(n) or {}).get('delay_s')
        if d is not None and (best is None or d < best[1]):
            best = (n, float(d))
    return best


def _med(xs: Sequence[float]) -> float | None:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.median(xs)) if xs else None


def most_common(xs: Sequence):
    """The most frequent element (None for none)."""
    xs = [x for x in xs if x is not None]
    return Counter(xs).most_common(1)[0][0] if xs else None


def format_or_dash(x: float | None, spec: str = '.3g') -> str:
    """``x`` formatted with ``spec``, ``-`` for a figure the runs do not give (None)."""
    return '-' if x is None else format(x, spec)


def change_residuals(base: str) -> tuple[str, ...]:
    """The change-detection statistics (method ``change``) watching residual ``base``."""
    return tuple(r.name for r in RESIDUALS if r.method == 'change'
                 and r.name.split('_', 1)[-1] == base)


def _steady_seen(classes: Sequence[str]) -> tuple[int, int]:
    """Runs with a steady flag, runs with any flag."""
    return sum(x == 'steady' for x in classes), sum(x in ('steady', 'peak') for x in classes)


def _change_counts(runs: Sequence[dict], names: Sequence[str]) -> dict[str, tuple[int, int]]:
    """Per change-detection statistic watching ``names``: steady and flagged runs."""
    change = {}
    for n in names:
        for c in change_residuals(n):
            k = [residual_class(s, c) for s in runs]
            if any(x != 'n/a' for x in k):
                change[c] = _steady_seen(k)
    return change


def _signal_changes(obs: Sequence[dict]) -> dict[str, tuple[float | None, float | None]]:
    """Per measured signal the median largest change (signal unit) and its noise ratio."""
    sig_dev: dict[str, list] = {}
    for o in obs:
        for name, e in (o.get('signals') or {}).items():
            if e.get('ratio') is not None:
                sig_dev.setdefault(name, []).append((e['max_dev'], e['ratio']))
    return {k: (_med([d for d, _ in v]), _med([r for _, r in v])) for k, v in sig_dev.items()}


def evidence(runs: Sequence[dict], names: Sequence[str]) -> Ev:
    """What the runs of one fault show about the residuals ``names`` (one thesis column)."""
    cls = [column_class(s, names) for s in runs]
    firsts = [f for f in (_first_flag(s, names) for s in runs) if f]
    ratios = [max((peak_ratio(s, n) for n in names if peak_ratio(s, n) is not None),
                  default=None) for s in runs]
    fixed = [max((_fixed_ratio(s, n) for n in names if _fixed_ratio(s, n) is not None),
                 default=None) for s in runs]
    dyn_only = sum(1 for c, fx in zip(cls, fixed) if fx is not None and fx <= 1.0
                   and c in ('steady', 'peak'))
    by_res = {n: _steady_seen([residual_class(s, n) for s in runs]) for n in names}
    comm: dict[str, float] = {}
    for s in runs:
        for g, share in (s.get('comm_after') or {}).items():
            comm[g] = max(comm.get(g, 0.0), float(share))
    obs = [s.get('observability') for s in runs if isinstance(s.get('observability'), dict)]
    return {
        'n': len(runs), 'steady': sum(c == 'steady' for c in cls),
        'seen': sum(c in ('steady', 'peak') for c in cls), 'na': all(c == 'n/a' for c in cls),
        'residual': max(names, key=lambda n: by_res[n]) if names else None,
        'by_residual': by_res,
        'delay_ms': None if not firsts else 1e3 * float(np.median([d for _, d in firsts])),
        'first_residual': most_common([n for n, _ in firsts]),
        'ratio_med': _med([r for r in ratios if r is not None]),
        'ratio_max': max((r for r in ratios if r is not None), default=None),
        'fixed_ratio_max': max((r for r in fixed if r is not None), default=None),
        'dyn_only': dyn_only,
        'change': _change_counts(runs, names), 'comm': comm,
        'comm_seen': sum(comm_seen(s) for s in runs),
        'observable': sum(bool(observable(s)) for s in runs), 'n_obs_known': len(obs),
        'strongest': most_common([o.get('strongest') for o in obs if o.get('strongest')]),
        'signal': _signal_changes(obs),
        'magnitude': most_common([magnitude(s) for s in runs if magnitude(s) is not None]),
        'detected_any': sum(detected_any(s) for s in runs),
    }


# ----------------------------------------------------------------------------- the fields
#: the signals whose noise / resolution level the texts may quote (``level_<signal>``)
LEVEL_SIGNALS = ('q', 'theta_m', 'tau_j', 'i1', 'i_q', 'u_dc')
_DEFAULT_LEVEL = {'u_dc': 0.02}
#: fields of the physics context every reason may quote, name -> type
CONTEXT_FIELDS: dict[str, type] = {
    'stiffness_nm_per_rad': float, 'gear_ratio': float, 'torque_constant_nm_per_a': float,
    'damping_nms_per_rad': float, 'velocity_filter_hz': float, 'margin': float,
    'n_calibration_runs': int, 'align_window_s': float, 'bus_voltage_v': float,
    **{f'threshold_{n}': float for n in RESIDUAL_NAMES},
    **{f'fault_free_max_{n}': float for n in RESIDUAL_NAMES},
    **{f'level_{s}': float for s in LEVEL_SIGNALS}}
#: figures of the runs every reason may quote
RUN_FIELDS: dict[str, type] = {'n_runs': int, 'dyn_only_runs': int, 'ratio_max': float,
                               'ratio_median': float, 'fixed_ratio_max': float}


def context_fields(c: Ctx) -> dict:
    """The :data:`CONTEXT_FIELDS` of a :func:`physics_context`."""
    out = {'stiffness_nm_per_rad': c['K'], 'gear_ratio': c['N'],
           'torque_constant_nm_per_a': c['k_m'], 'damping_nms_per_rad': c['d'],
           'velocity_filter_hz': c['f_vel'], 'margin': c['margin'],
           'n_calibration_runs': c['n_calib'], 'align_window_s': c['align_window_s'],
           'bus_voltage_v': c['u_dc_v']}
    out.update({f'threshold_{n}': v for n, v in c['thr'].items()})
    out.update({f'fault_free_max_{n}': v for n, v in c['ffm'].items()})
    out.update({f'level_{s}': c['levels'].get(s, _DEFAULT_LEVEL.get(s))
                for s in LEVEL_SIGNALS})
    return out


def run_fields(ev: Ev) -> dict:
    """The :data:`RUN_FIELDS` of an :func:`evidence`."""
    return {'n_runs': ev['n'], 'dyn_only_runs': ev.get('dyn_only', 0),
            'ratio_max': ev.get('ratio_max'), 'ratio_median': ev.get('ratio_med'),
            'fixed_ratio_max': ev.get('fixed_ratio_max')}


def _dev(ev: Ev, signal: str) -> float | None:
    """Median over the runs of the largest change of ``signal`` (signal unit)."""
    d = ev['signal'].get(signal, (None, None))[0]
    if d is None and isinstance(ev.get('magnitude'), (int, float)) and \
            ev.get('kind', '').endswith('offset'):
        return float(ev['magnitude'])
    return d


def _tau_j_change(ev: Ev, c: Ctx) -> dict | None:
    dev = _dev(ev, 'tau_j')
    if dev is None:
        return None
    return {'tau_j_change_nm': dev, 'q_hat_change_rad': dev / c['K'],
            'q_hat_change_counts': dev / c['K'] / c['levels']['q'],
            'motor_balance_change_nm': dev / c['N']}


def _i_q_change(ev: Ev, c: Ctx) -> dict | None:
    dev = _dev(ev, 'i_q')
    return None if dev is None else {'i_q_change_a': dev, 'motor_torque_change_nm': c['k_m'] * dev}


def _q_hat_scale(ev: Ev, c: Ctx) -> dict:
    return {'k_over_n': c['K'] / c['N'], 'q_hat_per_nm_over_n_rad': 1 / c['N'],
            'q_hat_per_nm_over_k_rad': 1 / c['K']}


def _friction_factor(ev: Ev, c: Ctx) -> dict | None:
    mag = ev.get('magnitude')
    return {'friction_factor': mag} if isinstance(mag, (int, float)) else None


def _damping_at_motor(ev: Ev, c: Ctx) -> dict:
    return {'balance_per_dq_nms_per_rad': c['d'] / c['N']}


def _link_count_at_motor(ev: Ev, c: Ctx) -> dict:
    return {'link_count_at_motor_rad': c['N'] * c['levels']['q']}


def _dynamic_flags(ev: Ev, c: Ctx) -> dict | None:
    """Nothing to add; None (the reason is left out) unless a flag came from it alone."""
    return {} if ev.get('dyn_only') else None


def _strongest_signal(ev: Ev, c: Ctx) -> dict | None:
    s = ev['strongest']
    if not s:
        return None
    dev, r = ev['signal'].get(s, (None, None))
    return {'signal': s, 'signal_change': dev, 'signal_ratio': r}


@dataclass(frozen=True)
class FieldSet:
    """Extra fields a reason may quote: their types and the code computing them.

    ``compute`` returns None where the runs do not give them: the reason's fallback is used.
    """

    fields: Mapping[str, type]
    compute: Callable[[Ev, Ctx], dict | None]


#: the field sets a reason of ``explanations.yaml`` may name (``fields:``)
FIELD_SETS: dict[str, FieldSet] = {
    'tau_j_change': FieldSet({'tau_j_change_nm': float, 'q_hat_change_rad': float,
                              'q_hat_change_counts': float,
                              'motor_balance_change_nm': float}, _tau_j_change),
    'i_q_change': FieldSet({'i_q_change_a': float, 'motor_torque_change_nm': float},
                           _i_q_change),
    'q_hat_scale': FieldSet({'k_over_n': float, 'q_hat_per_nm_over_n_rad': float,
                             'q_hat_per_nm_over_k_rad': float}, _q_hat_scale),
    'friction_factor': FieldSet({'friction_factor': float}, _friction_factor),
    'damping_at_motor': FieldSet({'balance_per_dq_nms_per_rad': float}, _damping_at_motor),
    'link_count_at_motor': FieldSet({'link_count_at_motor_rad': float}, _link_count_at_motor),
    'dynamic_flags': FieldSet({}, _dynamic_flags),
    'strongest_signal': FieldSet({'signal': str, 'signal_change': float,
                                  'signal_ratio': float}, _strongest_signal),
}
#: the evidence sentences the code picks from, and their fields
EVIDENCE_SENTENCES = ('detected_steady', 'detected_peak', 'partial_few_steady', 'not_evaluated',
                      'stream_missing', 'peak_only', 'missed', 'change_detection_sees',
                      'nothing_moved')
EVIDENCE_FIELDS: dict[str, type] = {
    'residual': str, 'first_residual': str, 'stream': str, 'statistic': str,
    'flag_class': str, 'signal': str, 'n_runs': int, 'steady_runs': int, 'seen_runs': int,
    'peak_runs': int, 'comm_seen_runs': int, 'flagged_runs': int, 'delay_ms': float,
    'ratio_max': float, 'ratio_median': float, 'missing_percent': float,
    'signal_ratio': float}


def vocabulary() -> Vocabulary:
    """What ``explanations.yaml`` may use: the fields above, the thesis tables, the kinds."""
    from joint_faults.catalogue import KINDS
    from joint_fdi.evaluation.fault_cases import SOFTWARE_KINDS
    from joint_fdi.evaluation.thesis_reference import TABLES
    return Vocabulary(
        evidence_sentences=EVIDENCE_SENTENCES, evidence_fields=EVIDENCE_FIELDS,
        common_fields={**CONTEXT_FIELDS, **RUN_FIELDS},
        field_sets={k: v.fields for k, v in FIELD_SETS.items()},
        tables=tuple(t.number for t in TABLES),
        columns=tuple(dict.fromkeys(c for t in TABLES for c, _ in t.columns)),
        kinds=tuple(sorted(KINDS)) + tuple(SOFTWARE_KINDS))


def texts_path() -> Path:
    """The shipped ``explanations.yaml`` (package data beside this module)."""
    return Path(str(resources.files('joint_fdi.evaluation.report') / 'explanations.yaml'))


@lru_cache(maxsize=1)
def curated_texts() -> Texts:
    """The shipped texts, loaded and checked once per process."""
    return load_texts(texts_path(), vocabulary())


# ----------------------------------------------------------------------------- the texts
def _detected_key(status: str, steady: int, n: int) -> str:
    if status == 'partial' and steady and steady * 2 < n:
        return 'partial_few_steady'
    return 'detected_steady' if steady else 'detected_peak'


def evidence_text(status: str, ev: Ev) -> str:
    """One sentence of evidence for a cell where ours and the thesis differ."""
    sentences = curated_texts().evidence
    n, res = ev['n'], ev['residual']
    st, se = ev['by_residual'].get(res, (0, 0))
    f = {'n_runs': n, 'residual': res, 'steady_runs': st, 'seen_runs': se, 'peak_runs': se - st,
         'first_residual': ev['first_residual'] or res, 'delay_ms': ev['delay_ms'],
         'ratio_max': ev['ratio_max'], 'ratio_median': ev['ratio_med'],
         'comm_seen_runs': ev['comm_seen']}
    if status in ('ours_detects', 'partial'):
        return render(sentences[_detected_key(status, st, n)], f)
    if ev['na']:
        return render(sentences['not_evaluated'], f)
    missing = {g: v for g, v in ev['comm'].items() if v >= 0.5}
    if missing:
        g, v = max(missing.items(), key=lambda kv: kv[1])
        parts = [render(sentences['stream_missing'], dict(f, stream=g, missing_percent=100 * v))]
    else:
        parts = [render(sentences['peak_only' if se else 'missed'], f)]
    for c, (st_c, se_c) in ev['change'].items():
        if se_c:
            parts.append(render(sentences['change_detection_sees'], dict(
                f, statistic=c, flag_class='steady' if st_c else 'peak',
                flagged_runs=max(st_c, se_c))))
            break
    if ev['n_obs_known'] and not ev['observable']:
        s = ev['strongest']
        r = ev['signal'].get(s, (None, None))[1] if s else None
        parts.append(render(sentences['nothing_moved'], dict(f, signal=s, signal_ratio=r)))
    return ' '.join(parts)


def reason_text(name: str, ev: Ev, ctx: Ctx) -> str | None:
    """The curated reason ``name`` filled for this evidence (None: it has nothing to say)."""
    reason = curated_texts().reasons[name]
    values = {**context_fields(ctx), **run_fields(ev)}
    if reason.fields is not None:
        extra = FIELD_SETS[reason.fields].compute(ev, ctx)
        if extra is None:
            return None if reason.fallback is None else render(reason.fallback, values)
        values.update(extra)
    return render(reason.text, values)


def rules(name: str) -> tuple[Rule, ...]:
    """The rules ``thesis_cells``, ``unobservable`` or ``undetected`` of the texts."""
    return curated_texts().rules[name]


def cell_reasons(table: str, column: str, key: tuple[str, str], status: str, ev: Ev,
                 ctx: Ctx, limit: int = 3) -> tuple[str, list[str]]:
    """The evidence sentence and up to ``limit`` curated reasons for one differing cell."""
    ev = dict(ev, kind=key[0])
    out = []
    for rule in rules('thesis_cells'):
        if len(out) >= limit:
            break
        if rule.applies(table, column, key, status):
            text = reason_text(rule.reason, ev, ctx)
            if text is not None:
                out.append(text)
    return evidence_text(status, ev), out


def _fault_reason(which: str, key: tuple[str, str], ev: Ev, ctx: Ctx,
                  variant: str = '*') -> str:
    ev = dict(ev, kind=key[0])
    for rule in rules(which):
        if rule.applies('*', '*', key, '*', variant):
            text = reason_text(rule.reason, ev, ctx)
            if text is not None:
                return text
    return ''


def fixed_reason(which: str, key: tuple[str, str], variant: str = '*') -> str:
    """The first ``which`` reason for ``key`` that quotes no run figures ('' if none)."""
    texts = curated_texts()
    for rule in rules(which):
        if rule.applies('*', '*', key, '*', variant):
            r = texts.reasons[rule.reason]
            return '' if r.fields or '{' in r.text else r.text
    return ''


def unobservable_reason(key: tuple[str, str], ev: Ev, ctx: Ctx, variant: str = '*') -> str:
    """Why no method can see the fault ``key`` (the first ``unobservable`` rule that applies)."""
    return _fault_reason('unobservable', key, ev, ctx, variant)


def undetected_reason(key: tuple[str, str], ev: Ev, ctx: Ctx, variant: str = '*') -> str:
    """Why the FDI misses the observable fault ``key`` (the first ``undetected`` rule)."""
    return _fault_reason('undetected', key, ev, ctx, variant)
