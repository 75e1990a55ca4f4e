"""The campaign's target figures as numbers (``targets.json``), with isolation to the class.

Per group of runs -- the nominal plants with the nominal FDI, and each (plant axis, FDI model)
of the mismatch axis -- :func:`figures` gives the fault-free runs with a false alarm, the
observable faults detected, and how the detected ones were isolated:

- *to the component*: the verdict names the faulty component
  (:func:`joint_fdi.evaluation.report.scenario_summary.isolated_right`);
- *to the class*: the verdict's set of components (a generic verdict such as
  ``position_torque_sensors`` is its members, :data:`joint_fdi.core.isolation.GENERIC`)
  holds the faulty component and no component the structure can tell it from: it lies within
  the faulty component's ambiguity set for the run's signals
  (:meth:`joint_fdi.evaluation.isolability.Isolability.ambiguity`);
- *wrong*: the verdict's set does not hold the faulty component (no verdict is not wrong,
  only not isolated);

and the median detection delay.  Percentages are of the detected observable faults.  These
score the verdict a run held longest after its onset (what a field engineer reads off the
run); the verdict topic and the supervisor see every set on the way to it, so
:func:`wrong_moments` also counts the runs with a wrong set *at some moment* after the onset
and how long it stood (``wrong_at_a_moment_pct``, ``wrong_moment_median_ms``,
``wrong_moment_max_ms``).
"""
from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
import math

import numpy as np

from joint_fdi.evaluation.report.plant_axes import fdi_model, plant_axis, variant
from joint_fdi.evaluation.report.scenario_summary import (
    CURRENT_TARGETS, delays, detected_as_asked, expected_component, false_flags, fault_key,
    isolated_right, observable,
)

#: a truth that is a class of components (the DSP's i_q: any line-current sensor)
_TRUTH_CLASS = {'current_sensor': {'current_sensor', *CURRENT_TARGETS.values()}}


def verdict_set(verdict: str) -> frozenset:
    """The components a verdict names (empty: no verdict; ``unknown``: every component)."""
    from joint_fdi.core.isolation import GENERIC, members
    out: set[str] = set()
    for m in members(verdict or ''):
        out |= GENERIC.get(m, {m})
    return frozenset(out)


def _ambiguity(truth: str, var: str) -> set:
    """The components a fault of ``truth`` cannot be told from with the variant's signals."""
    from joint_fdi.evaluation.isolability import VARIANT_INPUTS, isolability
    own = set(_TRUTH_CLASS.get(truth, {truth}))
    if var not in VARIANT_INPUTS:
        return own
    iso = isolability(var)
    return own | (set(iso.ambiguity(truth)) if truth in iso.components else set())


def isolation_class(truth: str, verdict: str, var: str) -> str:
    """How a verdict isolates the faulty component ``truth`` with variant ``var``'s signals.

    ``'class'`` (holds the truth, within its ambiguity set), ``'wrong'`` (does not hold it),
    ``'too wide'`` (holds it and components the structure tells it from) or ``'none'``.
    """
    v = verdict_set(verdict)
    if not v:
        return 'none'
    if not v & _TRUTH_CLASS.get(truth, {truth}):
        return 'wrong'
    return 'class' if v <= _ambiguity(truth, var) else 'too wide'


def _pct(k: int, n: int) -> float | None:
    return round(100.0 * k / n, 2) if n else None


def wrong_moments(s: dict) -> float:
    """Seconds after the onset that a run's verdict was a set without the faulty component.

    From the summary's ``verdict_changes`` (time, verdict) up to the run's end; 0 for a run
    whose every set held the truth (an empty verdict is not wrong).
    """
    truth = expected_component(*fault_key(s))
    own = _TRUTH_CLASS.get(truth, {truth})
    sc = s.get('scenario') or {}
    onset, end = float(sc.get('onset_s', 0.0)), float(sc.get('duration_s', 0.0))
    changes = s.get('verdict_changes') or []
    wrong = 0.0
    for i, (t, v) in enumerate(changes):
        t1 = changes[i + 1][0] if i + 1 < len(changes) else end
        if v and not verdict_set(v) & own:
            wrong += max(0.0, min(t1, end) - max(t, onset))
    return wrong


def figures(runs: Sequence[dict]) -> dict:
    """The target figures of one group of summaries (fault-free and fault runs)."""
    free = [s for s in runs if fault_key(s) is None]
    faulty = [s for s in runs if fault_key(s) is not None]
    obs = [s for s in faulty if observable(s)]
    det = [s for s in obs if detected_as_asked(s)]
    cls = defaultdict(int)
    comp = 0
    for s in det:
        truth = expected_component(*fault_key(s))
        verdict = s.get('verdict') or ''
        comp += isolated_right(truth, verdict)
        cls[isolation_class(truth, verdict, variant(s))] += 1
    d = [min(delays(s)) for s in det if delays(s)]
    med = float(np.median(d)) if d else math.nan
    moments = [w for w in (wrong_moments(s) for s in det) if w > 0.0]
    return {
        'fault_free_runs': len(free),
        'fault_free_minutes': round(sum(float(s['scenario']['duration_s']) for s in free)
                                    / 60.0, 2),
        'false_alarm_runs': sum(1 for s in free if false_flags(s)),
        'fault_runs_flagged_before_onset': sum(false_flags(s) > 0 for s in faulty),
        'fault_runs': len(faulty), 'observable': len(obs), 'detected': len(det),
        'detected_pct': _pct(len(det), len(obs)),
        'isolated_to_component_pct': _pct(comp, len(det)),
        'isolated_to_class_pct': _pct(cls['class'], len(det)),
        'wrong_verdict_pct': _pct(cls['wrong'], len(det)),
        'too_wide_verdict_pct': _pct(cls['too wide'], len(det)),
        'no_verdict_pct': _pct(cls['none'], len(det)),
        'median_delay_ms': round(1e3 * med, 3) if d else None,
        'wrong_at_a_moment_pct': _pct(len(moments), len(det)),
        'wrong_moment_median_ms': round(1e3 * float(np.median(moments)), 1) if moments else None,
        'wrong_moment_max_ms': round(1e3 * max(moments), 1) if moments else None,
    }


def target_figures(summaries: Sequence[dict]) -> dict:
    """``{group: figures}``, each also split by variant.

    ``nominal``: nominal plants, nominal FDI; then each other ``<plant axis>/<FDI model>``
    of the mismatch axis.
    """
    groups: dict[str, list[dict]] = defaultdict(list)
    for s in summaries:
        a, m = plant_axis(s), fdi_model(s)
        key = 'nominal' if (a, m) == ('nominal', 'nominal') else f'{a}/{m}'
        groups[key].append(s)
    out = {}
    for key in sorted(groups, key=lambda k: (k != 'nominal', k)):
        runs = groups[key]
        f = figures(runs)
        by_var = defaultdict(list)
        for s in runs:
            by_var[variant(s)].append(s)
        if len(by_var) > 1:
            f['by_variant'] = {v: figures(r) for v, r in sorted(by_var.items())}
        out[key] = f
    return out
