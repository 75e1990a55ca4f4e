"""Counterfactual twins: could the sensors tell a verdict's extra member from the truth.

``campaign_twins DIR --out twins.json`` takes the *too wide* verdicts of a campaign (the set holds
the faulty component and a component the structure tells it from) and asks, per extra member,
whether the FDI could have told them apart *at this fault's size, on this trajectory*.

For a member ``M`` beside the faulty component ``T`` it builds the **twin**: the same run
(plant, trajectory, load, noise seed, duration) with no fault of ``T`` but a fault of ``M``
that reproduces what ``T``'s fault did to the signal the two share.  The twin is simulated in
the closed loop (the controller reacts to it) and seen by the same FDI.  Pairs with a twin:

=======================  ====================  =============================================
faulty component         member                the twin
=======================  ====================  =============================================
``bus_voltage_sensor``   ``power_source``      the supply itself moves by the reading's error
``power_source``         ``bus_voltage_sensor`` the supply stays; the reading moves as it did
``torque_sensor``        ``mechanics``         a link load equal to the reading's error
``mechanics``            ``torque_sensor``     (link friction) the reading errs by the extra
                                               link friction torque
``current_sensor_k``     ``current_sensor_j``  line j's reading errs as line k's did
``link_encoder``         ``motor_encoder``     theta_m errs by -N times q's error (the spring
                                               relation theta_m/N - q moves alike)
``motor_encoder``        ``link_encoder``      q errs by -1/N times theta_m's error
=======================  ====================  =============================================

The reading's error is the evaluation's (the plant's true signals of the faulty run and of the
fault-free run with the same noise), never the FDI's.  The two runs are then compared residual
by residual after the onset, each residual in its own run's thresholds (the FDI's resolution:
calibrated on fault-free runs, widened by the model's tolerances where the motion does not
resolve them): the **distance** at a sample is the largest ``|r_fault / thr_fault -
r_twin / thr_twin|`` over the enabled residuals.  While it stays below 1 no residual differs
between the two runs by a threshold, so no test of the FDI (a residual against its threshold)
tells them apart.  The pair is **indistinguishable at this size** when that lasts for more than
half of the window after the onset (:func:`separation`): the campaign scores the verdict held
longest, so an isolation on the tests' flags that is never wrong on the twin names both in its
scored verdict, whatever the structure allows for larger faults or richer motion.

That is the resolution of the FDI's tests, not a bound on every isolator: once a fault is
detected, differences below the thresholds can still decide between the members where the
model errors are common to both.  The current sum's line is one
(:data:`joint_fdi.core.isolation.SUM_LINE_SHARE`: the three observer residuals sum to minus
the measured sum exactly, so the line that carries it is named from sub-threshold values):
before that rule, 4 of the 18 line twins were indistinguishable here, and the rule named the
right line in them.

A verdict counts *to the class at the fault's size* when every member outside the structural
class is such an indistinguishable twin.  Members without a twin construction (e.g. the drive
beside a torque reading) are never counted so.

``--narrowed`` asks the opposite question of the verdicts that left a twin out: for each
verdict to the class that does not hold a member the truth has a twin with, the twin run is
isolated too.  Its truth is that member, so where its verdict does not hold it, the isolation
that narrowed the fault's verdict would be **wrong on the twin**: it narrowed on a pattern the
twin shares.  The campaign only holds the catalogue's faults; this puts every narrowing rule
against a second fault of another component that moves the shared signal alike, closed loop,
on the same plant (``narrowed`` in the JSON: per plant axis the verdicts checked, the twins
run, their verdicts wrong and the twins the FDI did not detect).
"""
from __future__ import annotations

import argparse
from collections import Counter, defaultdict
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import sys

import numpy as np

from joint_fdi.evaluation.campaign.scenarios import SUMMARIES, CampaignError, Scenario

#: a residual differs between fault and twin when |r_fault - r_twin| reaches this many thresholds
DISTANCE_LIMIT = 1.0
_LINES = {'current_sensor_1': 'i1', 'current_sensor_2': 'i2', 'current_sensor_3': 'i3'}


@dataclass
class TwinInputs:
    """What the twin run gets instead of the fault: per control period, shape (n,) each."""

    how: str
    #: measured slot (joint_sim.sensors.M_*) -> error added to the reading
    reading_error: dict[int, np.ndarray] = field(default_factory=dict)
    #: bus voltage deviation of the supply itself [V]
    supply_delta_v: np.ndarray | None = None
    #: external link torque [N m] (positive opposes the motion, joint_sim.plant.mechanics)
    tau_ext_nm: np.ndarray | None = None


class TwinHooks:
    """The offline loop's fault hooks of a twin: no catalogue fault, the twin's inputs instead.

    An :class:`joint_sim.faults.Injector` of an empty schedule (the fault-free run, period by
    period) with the supply deviation added to the plant's bus and the reading errors added to
    the measured signals before the controller reads them.
    """

    def __init__(self, params, inputs: TwinInputs) -> None:
        from joint_faults.schedule import Schedule
        from joint_sim.faults import Injector
        self._inner = Injector(params, Schedule())
        self._dt = params.dt_control_s
        self._in = inputs
        self.message_log = self._inner.message_log

    def _k(self, t: float) -> int:
        return int(round(t / self._dt))

    def plant(self, t: float):
        from joint_sim.plant.core import PF_UDC_DELTA
        pk, health, enabled, pf = self._inner.plant(t)
        if self._in.supply_delta_v is not None:
            pf[PF_UDC_DELTA] += self._in.supply_delta_v[self._k(t)]
        return pk, health, enabled, pf

    def encoders(self, t: float):
        return self._inner.encoders(t)

    def sensors(self, t: float, meas: np.ndarray, true_vec: np.ndarray) -> None:
        self._inner.sensors(t, meas, true_vec)
        k = self._k(t)
        for slot, err in self._in.reading_error.items():
            meas[slot] += err[k]

    def controller_view(self, k: int, t: float, meas: np.ndarray, view: np.ndarray) -> dict:
        return self._inner.controller_view(k, t, meas, view)

    def command(self, k: int, t: float, tau: float) -> float:
        return self._inner.command(k, t, tau)


def reading_error(faulty, free, name: str) -> np.ndarray:
    """The error a fault put on the reading ``name``: (measured - true), less the noise's.

    ``faulty`` and ``free`` are :class:`joint_sim.simulate.SimResult` of the same noise seed, so
    their sensor noise is the same sample for sample and the difference is the fault's.
    """
    e = (faulty.measured[name] - faulty.true[name]) - (free.measured[name] - free.true[name])
    return np.nan_to_num(e, nan=0.0, posinf=0.0, neginf=0.0)


def _bus_as_supply(sc, faulty, free) -> TwinInputs:
    return TwinInputs('the supply moves by the reading error',
                      supply_delta_v=reading_error(faulty, free, 'u_dc'))


def _supply_as_bus(sc, faulty, free) -> TwinInputs:
    from joint_sim.sensors import M_UDC
    d = np.nan_to_num(faulty.true['u_dc'] - free.true['u_dc'])
    return TwinInputs('the bus reading errs by the supply change', reading_error={M_UDC: d})


def _torque_as_load(sc, faulty, free) -> TwinInputs:
    return TwinInputs('a link load equal to the torque reading error',
                      tau_ext_nm=reading_error(faulty, free, 'tau_j'))


def _friction_as_torque(sc, faulty, free) -> TwinInputs | None:
    from joint_sim.sensors import M_TAU_J
    if (sc.fault or {}).get('kind') != 'friction_gain' or sc.fault.get('target') != 'link':
        return None
    d = np.nan_to_num(faulty.true['tau_f_link'] - free.true['tau_f_link'])
    return TwinInputs('the torque reading errs by the extra link friction',
                      reading_error={M_TAU_J: d})


def _line_as_line(member: str) -> Callable:
    def build(sc, faulty, free) -> TwinInputs | None:
        from joint_sim import sensors
        src = (sc.fault or {}).get('target')
        if src not in _LINES.values():
            return None
        slot = getattr(sensors, 'M_' + _LINES[member].upper())
        return TwinInputs(f'line {_LINES[member]} errs as {src} did',
                          reading_error={slot: reading_error(faulty, free, src)})
    return build


def _encoder_as_encoder(member: str) -> Callable:
    """The other encoder errs so that the spring relation theta_m/N - q moves alike.

    A q error ``e`` moves theta_m/N - q by ``-e``; a theta_m error of ``-N e`` does the same
    (and the speeds likewise).  The controller and the motor-side balances see the two
    differently: what that changes is what the twin measures.
    """
    def build(sc, faulty, free) -> TwinInputs | None:
        from joint_sim.sensors import M_DQ, M_DTHETA_M, M_Q, M_THETA_M
        n = float(faulty.params.mechanics.gear_ratio)
        if member == 'motor_encoder':
            return TwinInputs('theta_m errs by -N times the q reading error', reading_error={
                M_THETA_M: -n * reading_error(faulty, free, 'q'),
                M_DTHETA_M: -n * reading_error(faulty, free, 'dq')})
        return TwinInputs('q errs by -1/N times the theta_m reading error', reading_error={
            M_Q: -reading_error(faulty, free, 'theta_m') / n,
            M_DQ: -reading_error(faulty, free, 'dtheta_m') / n})
    return build


#: (faulty component, member) -> the twin's inputs from the faulty and fault-free runs
TWINS: dict[tuple[str, str], Callable] = {
    ('bus_voltage_sensor', 'power_source'): _bus_as_supply,
    ('power_source', 'bus_voltage_sensor'): _supply_as_bus,
    ('torque_sensor', 'mechanics'): _torque_as_load,
    ('mechanics', 'torque_sensor'): _friction_as_torque,
    **{(a, b): _line_as_line(b) for a in _LINES for b in _LINES if a != b},
    ('link_encoder', 'motor_encoder'): _encoder_as_encoder('motor_encoder'),
    ('motor_encoder', 'link_encoder'): _encoder_as_encoder('link_encoder'),
}


def _fdi_run(res, variant: str):
    """The shipped FDI on a simulated run: (output, per-sample thresholds, enabled names)."""
    from joint_fdi.core.detector import FdiCore
    from joint_fdi.evaluation.campaign.scenarios import VARIANTS
    from joint_fdi.evaluation.campaign.worker import _fdi_setup
    from joint_fdi.evaluation.observability import applied_thresholds
    from joint_fdi.evaluation.simulated_runs import recording_from_sim
    params, thresholds = _fdi_setup()
    rec = recording_from_sim(res, inputs=VARIANTS[variant])
    core = FdiCore(params, thresholds, rec.groups)
    out = core.run_recording(rec)
    return out, applied_thresholds(thresholds, out, out.t.size), tuple(core.availability.enabled)


def distance(t: np.ndarray, onset_s: float, names: Sequence[str], enabled: Sequence[str],
             r_a: np.ndarray, thr_a: np.ndarray, r_b: np.ndarray, thr_b: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Per sample after the onset, the largest |r_a / thr_a - r_b / thr_b| and its residual.

    Each run's residual in its own thresholds (the dynamic ones and the model tolerances of
    that run, as the FDI flags it), over the residuals in ``enabled`` with finite positive
    thresholds in both runs at the sample.  A residual evaluated in one run and not in the
    other (a check whose own conditions held in one run only) counts as far as the evaluated
    one is from 0: what that run saw, against nothing seen.  Returns ``(distance, index into
    names)``, both of the samples ``t >= onset_s`` (distance 0 and index -1 where nothing is
    compared).
    """
    after = t >= onset_s - 1e-12
    cols = [j for j, name in enumerate(names) if name in enabled]
    n = int(after.sum())
    if not cols or n == 0:
        return np.zeros(n), np.full(n, -1)
    a, b = r_a[after][:, cols].astype(float), r_b[after][:, cols].astype(float)
    ta, tb = thr_a[after][:, cols], thr_b[after][:, cols]
    ok = np.isfinite(ta) & (ta > 0) & np.isfinite(tb) & (tb > 0)
    fa, fb = np.isfinite(a), np.isfinite(b)
    with np.errstate(invalid='ignore', divide='ignore'):
        ra, rb = a / np.where(ok, ta, 1.0), b / np.where(ok, tb, 1.0)
        d = np.where(ok & fa & fb, np.abs(ra - rb), 0.0)
        one = np.where(fa, np.abs(ra), np.abs(rb))
    d = np.where(ok & (fa != fb), one, d)
    j = np.argmax(d, axis=1)
    best = d[np.arange(n), j]
    return best, np.where(best > 0, np.asarray(cols)[j], -1)


def separation(t: np.ndarray, onset_s: float, d: np.ndarray, idx: np.ndarray,
               names: Sequence[str]) -> dict:
    """When fault and twin come apart: the first sample at :data:`DISTANCE_LIMIT` or beyond.

    ``together_s``: from the onset to that sample (the whole window when never);
    ``window_s``: from the onset to the end; ``indistinguishable``: together for more than
    half the window.  The campaign scores the verdict held longest after the onset
    (:func:`joint_fdi.evaluation.campaign.records.summarize`), so for such a pair an
    isolation on the tests' flags that is never wrong on the twin holds a set with both for
    most of the window, and its scored verdict names both.
    """
    tt = t[t >= onset_s - 1e-12]
    if tt.size == 0:
        return {'distance': 0.0, 'apart_by': None, 'together_s': 0.0, 'window_s': 0.0,
                'indistinguishable': False}
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    window = float(tt[-1] - onset_s + dt)
    hit = np.flatnonzero(d >= DISTANCE_LIMIT)
    together = float(tt[hit[0]] - onset_s) if hit.size else window
    k = int(hit[0]) if hit.size else int(np.argmax(d))
    peak = float(np.max(d))
    return {'distance': round(peak, 4) if np.isfinite(peak) else 'inf',
            'apart_by': names[int(idx[k])] if idx[k] >= 0 else None,
            'together_s': round(together, 6), 'window_s': round(window, 6),
            'indistinguishable': bool(together > 0.5 * window)}


def compare(sc: Scenario, truth: str, members: Sequence[str]) -> list[dict]:
    """Simulate ``sc``, its fault-free run and one twin per member; the distance of each."""
    from joint_faults.schedule import Schedule
    from joint_fdi.core.signals import RESIDUAL_NAMES
    from joint_fdi.evaluation.campaign.worker import _sim_params
    from joint_fdi.evaluation.simulated_runs import plant_params
    from joint_sim.faults import Injector
    from joint_sim.simulate import simulate
    if not any((truth, m) in TWINS for m in members):
        return [{'member': m, 'twin': None} for m in members]
    nominal = _sim_params(sc.trajectory, sc.seed, sc.load_nm)
    params, drawn = plant_params(nominal, sc.plant)
    ctrl = nominal if drawn else None

    def sim(faults, tau_ext=None):
        return simulate(params, sc.duration_s, faults=faults, tau_ext_nm=tau_ext,
                        controller_params=ctrl)

    faulty = sim(Injector(params, Schedule.from_dict(sc.schedule_dict())))
    free = sim(None)
    out_a, thr_a, enabled = _fdi_run(faulty, sc.variant)
    rows = []
    for m in members:
        build = TWINS.get((truth, m))
        inputs = None if build is None else build(sc, faulty, free)
        if inputs is None:
            rows.append({'member': m, 'twin': None})
            continue
        twin = sim(TwinHooks(params, inputs), inputs.tau_ext_nm)
        out_b, thr_b, enabled_b = _fdi_run(twin, sc.variant)
        d, idx = distance(out_a.t, sc.onset_s, RESIDUAL_NAMES, set(enabled) & set(enabled_b),
                          out_a.residuals, thr_a, out_b.residuals, thr_b)
        after = out_a.t >= sc.onset_s - 1e-12
        sig_a = sorted(n for j, n in enumerate(RESIDUAL_NAMES) if out_a.flags[after, j].any())
        sig_b = sorted(n for j, n in enumerate(RESIDUAL_NAMES) if out_b.flags[after, j].any())
        rows.append({'member': m, 'twin': inputs.how,
                     **separation(out_a.t, sc.onset_s, d, idx, RESIDUAL_NAMES),
                     'same_flags': sig_a == sig_b, 'twin_verdict': _held(out_b, sc.onset_s)})
    return rows


def _held(out, onset_s: float) -> str:
    """The verdict held longest after the onset (as the campaign scores it), '' for none."""
    from joint_fdi.evaluation.campaign.records import held_verdict
    return held_verdict(out.verdict, np.asarray(out.t) >= onset_s - 1e-12) or ''


def _one(job: tuple[dict, str, tuple[str, ...]]) -> dict:
    s, truth, members = job
    try:
        sc = Scenario.from_dict(s['scenario'])
        return {'id': s['id'], 'truth': truth, 'verdict': s.get('verdict'),
                'kind': sc.fault['kind'], 'target': sc.fault['target'],
                'magnitude': sc.fault.get('magnitude'), 'plant': sc.plant,
                'trajectory': sc.trajectory, 'members': compare(sc, truth, members)}
    except Exception as err:  # noqa: BLE001 -- one failed twin is reported, not raised
        return {'id': s.get('id'), 'truth': truth, 'error': f'{type(err).__name__}: {err}'}


def _scored(summaries: Sequence[dict]):
    """``(summary, truth, isolation class)`` per detected observable fault of the nominal FDI."""
    from joint_fdi.evaluation.report.plant_axes import fdi_model, variant
    from joint_fdi.evaluation.report.scenario_summary import (
        detected_as_asked, expected_component, fault_key, observable,
    )
    from joint_fdi.evaluation.report.target_figures import isolation_class
    for s in summaries:
        if s.get('status') != 'ok' or fault_key(s) is None or fdi_model(s) != 'nominal':
            continue
        if not (observable(s) and detected_as_asked(s)):
            continue
        truth = expected_component(*fault_key(s))
        yield s, truth, isolation_class(truth, s.get('verdict') or '', variant(s))


def wide_runs(summaries: Sequence[dict]) -> tuple[list[tuple[dict, str, tuple[str, ...]]],
                                                  dict[str, Counter]]:
    """The too-wide verdicts of the nominal FDI, and per plant axis how the detected were isolated.

    Returns ``[(summary, truth, members outside its class)]`` and ``{axis: Counter}`` of the
    detected observable faults by isolation class (``class``, ``too wide``, ``wrong``, ...).
    """
    from joint_fdi.evaluation.report.plant_axes import plant_axis, variant
    from joint_fdi.evaluation.report.target_figures import _ambiguity, verdict_set
    jobs = []
    counts: dict[str, Counter] = defaultdict(Counter)
    for s, truth, c in _scored(summaries):
        counts[plant_axis(s)][c] += 1
        if c != 'too wide':
            continue
        extra = verdict_set(s.get('verdict') or '') - _ambiguity(truth, variant(s))
        jobs.append((s, truth, tuple(sorted(extra))))
    return jobs, counts


def narrowed_runs(summaries: Sequence[dict]) -> list[tuple[dict, str, tuple[str, ...]]]:
    """The verdicts of the nominal FDI to the class that leave out a member with a twin.

    Returns ``[(summary, truth, members with a twin construction not in the verdict)]``.
    """
    from joint_fdi.evaluation.report.target_figures import verdict_set
    jobs = []
    for s, truth, c in _scored(summaries):
        if c != 'class':
            continue
        left = verdict_set(s.get('verdict') or '')
        out = tuple(sorted(m for t, m in TWINS if t == truth and m not in left))
        if out and _twin_possible(s['scenario'].get('fault') or {}, truth):
            jobs.append((s, truth, out))
    return jobs


def _twin_possible(fault: Mapping, truth: str) -> bool:
    """Whether the twin constructions of ``truth`` take this fault (their own conditions)."""
    if truth == 'mechanics':
        return fault.get('kind') == 'friction_gain' and fault.get('target') == 'link'
    if truth in _LINES:
        return fault.get('target') in _LINES.values()
    return True


def tally_narrowed(rows: Sequence[dict]) -> dict:
    """Per plant axis and per (truth, member) pair: the twins of narrowed verdicts.

    A twin run whose verdict does not hold its own truth (the member) is *wrong*: the
    narrowing that left the member out would name the faulty run's component for the twin
    too.  ``wrong_runs`` lists them (the run's id, the member, the twin's verdict).
    """
    from joint_fdi.evaluation.report.plant_axes import plant_axis
    from joint_fdi.evaluation.report.target_figures import verdict_set
    empty = {'checked': 0, 'twins': 0, 'twin_wrong': 0, 'twin_undetected': 0, 'errors': 0}
    per: dict[str, dict] = {}
    pairs: dict[str, Counter] = defaultdict(Counter)
    wrong = []
    for r in rows:
        g = per.setdefault(plant_axis({'scenario': {'plant': r.get('plant')}}), dict(empty))
        g['checked'] += 1
        if 'error' in r:
            g['errors'] += 1
            continue
        for m in r['members']:
            if m['twin'] is None:
                continue
            key = f"{r['truth']} / {m['member']}"
            g['twins'] += 1
            pairs[key]['twins'] += 1
            v = m.get('twin_verdict') or ''
            if not v:
                g['twin_undetected'] += 1
                pairs[key]['twin_undetected'] += 1
            elif m['member'] not in verdict_set(v):
                g['twin_wrong'] += 1
                pairs[key]['twin_wrong'] += 1
                wrong.append({'id': r['id'], 'verdict': r.get('verdict'),
                              'member': m['member'], 'twin_verdict': v})
    return {'by_plant_axis': per, 'pairs': {k: dict(v) for k, v in sorted(pairs.items())},
            'wrong_runs': wrong}


def tally(rows: Sequence[dict], counts: Mapping[str, Counter]) -> dict:
    """Per plant axis the class figure beside the class figure at the fault's size.

    Too-wide runs whose every extra member is an indistinguishable twin count to the class at
    the fault's size.  A run with *any* extra member an indistinguishable twin stays too wide
    for an isolation on the tests' flags that is never wrong on the twin:
    ``class_ceiling_pct`` is the class figure with every other too-wide and no wrong verdict
    fixed -- the ceiling of such an isolation (members without a twin construction may
    be indistinguishable too), which rules on sub-threshold values may pass.  Per (truth,
    member) pair: the members, twins tried and indistinguishable.
    """
    from joint_fdi.evaluation.report.plant_axes import plant_axis
    per: dict[str, dict] = {}
    for axis, c in counts.items():
        per[axis] = {'detected': sum(c.values()), 'to_class': c['class'],
                     'too_wide': c['too wide'], 'wrong': c['wrong'], 'compared': 0,
                     'all_extra_indistinguishable': 0, 'any_extra_indistinguishable': 0,
                     'errors': 0}
    pairs: dict[str, Counter] = defaultdict(Counter)
    for r in rows:
        g = per.setdefault(plant_axis({'scenario': {'plant': r.get('plant')}}),
                           {'detected': 0, 'to_class': 0, 'too_wide': 0, 'wrong': 0,
                            'compared': 0, 'all_extra_indistinguishable': 0,
                            'any_extra_indistinguishable': 0, 'errors': 0})
        g['compared'] += 1
        if 'error' in r:
            g['errors'] += 1
            continue
        ms = r['members']
        if ms and all(m.get('indistinguishable') for m in ms):
            g['all_extra_indistinguishable'] += 1
        if any(m.get('indistinguishable') for m in ms):
            g['any_extra_indistinguishable'] += 1
        for m in ms:
            key = f"{r['truth']} / {m['member']}"
            pairs[key]['members'] += 1
            if m['twin'] is not None:
                pairs[key]['twins'] += 1
                pairs[key]['indistinguishable'] += bool(m['indistinguishable'])
    for g in per.values():
        n = g['detected']
        g['to_class_pct'] = round(100.0 * g['to_class'] / n, 2) if n else None
        g['to_class_at_size_pct'] = round(
            100.0 * (g['to_class'] + g['all_extra_indistinguishable']) / n, 2) if n else None
        g['class_ceiling_pct'] = round(
            100.0 * (n - g['wrong'] - g['any_extra_indistinguishable']) / n, 2) if n else None
    return {'limit': DISTANCE_LIMIT, 'by_plant_axis': per,
            'pairs': {k: dict(v) for k, v in sorted(pairs.items())}}


def _compare_all(jobs: list, limit: int | None, workers: int) -> list[dict]:
    """:func:`_one` of the first ``limit`` jobs (all: None), in ``workers`` processes."""
    jobs = jobs if limit is None else jobs[:limit]
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(workers) as ex:
            return list(ex.map(_one, jobs, chunksize=2))
    return list(map(_one, jobs))


def main(argv: Sequence[str] | None = None) -> int:
    doc = __doc__.split('\n')[0]
    ap = argparse.ArgumentParser(prog='campaign_twins', description=doc)
    ap.add_argument('src', help='a campaign folder (summaries.jsonl)')
    ap.add_argument('--out', required=True, help='JSON file for the twins and their tally')
    ap.add_argument('--jobs', type=int, default=1, help='worker processes (default 1)')
    ap.add_argument('--limit', type=int, default=None,
                    help='compare only the first N too-wide runs (a quick look)')
    ap.add_argument('--narrowed', action='store_true',
                    help='also isolate the twins of the verdicts to the class that leave a '
                         'twin member out (does the narrowing name the twin wrongly?)')
    a = ap.parse_args(argv)
    if a.jobs < 1 or (a.limit is not None and a.limit < 1):
        print('campaign_twins: --jobs and --limit must be >= 1', file=sys.stderr)
        return 2
    path = Path(a.src) / SUMMARIES
    try:
        summaries = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except (OSError, json.JSONDecodeError) as err:
        print(f'campaign_twins: cannot read {path}: {err}', file=sys.stderr)
        return 2
    try:
        jobs, counts = wide_runs(summaries)
    except CampaignError as err:
        print(f'campaign_twins: {err}', file=sys.stderr)
        return 2
    rows = _compare_all(jobs, a.limit, a.jobs)
    result = {'source': str(Path(a.src).resolve()), **tally(rows, counts), 'runs': rows}
    if a.narrowed:
        rows_n = _compare_all(narrowed_runs(summaries), a.limit, a.jobs)
        result['narrowed'] = {**tally_narrowed(rows_n), 'runs': rows_n}
    try:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(str(a.out) + '.tmp')
        tmp.write_text(json.dumps(result, indent=1))
        os.replace(tmp, a.out)
    except OSError as err:
        print(f'campaign_twins: cannot write {a.out}: {err}', file=sys.stderr)
        return 2
    for axis, g in result['by_plant_axis'].items():
        print(f"{axis}: {g['detected']} detected, to the class {g['to_class_pct']} %, "
              f"{g['compared']} too wide compared, {g['all_extra_indistinguishable']} with every "
              f"extra member an indistinguishable twin: {g['to_class_at_size_pct']} % to the "
              f"class at the fault's size; {g['any_extra_indistinguishable']} with one: at most "
              f"{g['class_ceiling_pct']} % to the class; {g['errors']} failed")
    for key, c in result['pairs'].items():
        print(f"  {key}: {c.get('members', 0)} members, {c.get('twins', 0)} twins, "
              f"{c.get('indistinguishable', 0)} indistinguishable")
    narrowed = result.get('narrowed', {}).get('by_plant_axis', {})
    for axis, g in narrowed.items():
        print(f"{axis}: {g['checked']} verdicts to the class without a twin member, "
              f"{g['twins']} twins: {g['twin_wrong']} named wrongly, {g['twin_undetected']} "
              f"undetected; {g['errors']} failed")
    for w in result.get('narrowed', {}).get('wrong_runs', []):
        print(f"  wrong on the twin: {w['id']} ({w['verdict']}): the {w['member']} twin "
              f"isolated as {w['twin_verdict']}")
    print(f'wrote {a.out}')
    failed = [*result['by_plant_axis'].values(), *narrowed.values()]
    return 1 if any(g['errors'] for g in failed) else 0


if __name__ == '__main__':
    sys.exit(main())
