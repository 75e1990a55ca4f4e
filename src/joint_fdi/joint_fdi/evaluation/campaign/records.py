"""Campaign records: the summary of a run and its compact ``.npz`` record (see campaign)."""
from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
import dataclasses
from dataclasses import dataclass
import json
import os

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.signals import RESIDUAL_INDEX, RESIDUAL_NAMES, RESIDUALS
from joint_fdi.evaluation.campaign.scenarios import CampaignError, Scenario
from joint_fdi.evaluation.detection_tables import NONE, PEAK, STEADY, classify

_RANK = {NONE: 0, PEAK: 1, STEADY: 2}
#: the verdict changes a summary lists (the rest are counted)
MAX_CHANGES = 100


def _us(x: float) -> float:
    """A time in s rounded to 1 us (summaries carry no float noise like 1.5090000000000001)."""
    return round(float(x), 6)


def held_verdict(verdict: Sequence[str], after) -> str | None:
    """The verdict held longest where ``after`` is true (how the campaign scores a run)."""
    after_v = [v for v, a in zip(verdict, after) if a and v]
    return Counter(after_v).most_common(1)[0][0] if after_v else None


def summarize(sc: Scenario, t: NDArray[np.float64], flags: NDArray[np.bool_],
              verdict: Sequence[str], comm_code: NDArray[np.int8], groups: Sequence[str],
              enabled: Sequence[str], plant_factors: Mapping[str, float] | None = None) -> dict:
    """The summary of one run from its flags and verdicts.

    Written by :func:`joint_fdi.evaluation.campaign.worker.run_scenario` for each scenario.
    ``plant_factors``: the numbers drawn for a ``spread:<seed>`` plant (entry name -> factor
    or value, :func:`joint_sim.spread.draw_plant`), recorded as ``plant_factors``.

    The window "after the onset" is ``t >= onset_s``; a fault-free run has none, so all of it
    counts as "before the onset" (every flag there is a false flag).
    """
    from joint_fdi.core.signals import GROUP_NAMES
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    after = (t >= sc.onset_s - 1e-12) if sc.onset_s is not None else np.zeros(t.size, bool)
    residuals: dict[str, dict] = {}
    for name in RESIDUAL_NAMES:
        if name not in enabled:
            residuals[name] = {'class': 'n/a', 'first_flag_s': None, 'delay_s': None,
                               'flagged_s': 0.0}
            continue
        f = flags[:, RESIDUAL_INDEX[name]]
        fa = f & after
        first = _us(t[int(np.argmax(fa))]) if fa.any() else None
        residuals[name] = {
            'class': classify(f, t, sc.onset_s) if sc.onset_s is not None else NONE,
            'first_flag_s': first,
            'delay_s': None if first is None else _us(first - sc.onset_s),
            'flagged_s': _us(float(fa.sum()) * dt)}
    methods: dict[str, dict] = {}
    for r in RESIDUALS:
        e = residuals[r.name]
        if e['class'] == 'n/a':
            continue
        m = methods.setdefault(r.method, {'class': NONE, 'first_flag_s': None})
        if _RANK[e['class']] > _RANK[m['class']]:
            m['class'] = e['class']
        if e['first_flag_s'] is not None and (m['first_flag_s'] is None
                                              or e['first_flag_s'] < m['first_flag_s']):
            m['first_flag_s'] = e['first_flag_s']
    before = ~after
    any_before = flags[before].any(axis=1)
    false_names = [n for n in enabled if flags[before, RESIDUAL_INDEX[n]].any()]
    changes: list[list] = []
    prev = ''
    for ti, v in zip(t, verdict):
        if v != prev:
            changes.append([_us(ti), v])
            prev = v
    comm = {}
    if after.any():
        for g in groups:
            share = float(np.mean(comm_code[after, GROUP_NAMES.index(g)] != 0))
            if share > 0.0:
                comm[g] = share
    return {
        'id': sc.id, 'status': 'ok', 'scenario': sc.to_dict(), 'residuals': residuals,
        'methods': methods,
        'false_flags': {'count': int(any_before.sum()),
                        'first_s': _us(t[before][np.argmax(any_before)])
                        if any_before.any() else None,
                        'residuals': false_names},
        'verdict': held_verdict(verdict, after),
        'verdict_changes': changes[:MAX_CHANGES],
        'verdict_changes_dropped': max(0, len(changes) - MAX_CHANGES),
        'comm_after': comm,
        'plant': sc.plant,
        'plant_factors': {str(k): float(v) for k, v in (plant_factors or {}).items()},
    }


@dataclass(frozen=True)
class Record:
    """A reopened campaign cell: the scenario and the arrays of its run (one row per sample)."""

    scenario: Scenario
    t: NDArray[np.float64]             # s
    u: NDArray[np.float32]             # (n, N_IN) FDI inputs, signals.INPUT_NAMES units
    valid: NDArray[np.uint8]           # (n, N_GROUPS)
    comm_code: NDArray[np.int8]        # (n, N_GROUPS)
    residuals: NDArray[np.float32]     # (n, N_RES), NaN where not evaluated
    flags: NDArray[np.bool_]           # (n, N_RES)
    verdict: tuple                     # per sample, '' = none
    used_trace: NDArray[np.bool_]      # (n,)
    groups: tuple
    enabled: tuple
    residual_names: tuple
    schedule_yaml: str
    #: the numbers drawn for a spread plant (entry name -> factor or value); {} for nominal
    plant_factors: dict = dataclasses.field(default_factory=dict)


def load_record(path: str | os.PathLike) -> Record:
    """Reopen ``<id>.npz`` written by :func:`run_scenario` (CampaignError if unreadable)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        raise CampaignError(f'cannot read campaign record {path}: {err}') from err
    try:
        n_res = int(d['n_residuals'])
        vocab = [str(v) for v in d['verdicts']]
        return Record(
            scenario=Scenario.from_yaml(str(d['scenario_yaml'])), t=d['t'], u=d['u'],
            valid=d['valid'], comm_code=d['comm_code'], residuals=d['residuals'],
            flags=np.unpackbits(d['flags'], axis=1, count=n_res).astype(bool),
            verdict=tuple(vocab[i] for i in d['verdict']), used_trace=d['used_trace'],
            groups=tuple(str(g) for g in d['groups']),
            enabled=tuple(str(g) for g in d['enabled']),
            residual_names=tuple(str(g) for g in d['residual_names']),
            schedule_yaml=str(d['schedule_yaml']),
            plant_factors=json.loads(str(d['plant_factors_json']))
            if 'plant_factors_json' in d else {})
    except KeyError as err:
        raise CampaignError(f'{path} is not a campaign record (no {err.args[0]!r})') from None
    except json.JSONDecodeError as err:
        raise CampaignError(f'{path}: plant_factors_json is not JSON: {err}') from None


# ----------------------------------------------------------------------------- identification
#: fault classes the identification may answer for each catalogue kind (a stuck motor bounds
#: its friction factor from below); kinds not listed have no class it knows
_ID_CLASS = {'sensor_offset': ('offset',), 'sensor_gain': ('gain',),
             'sensor_drift': ('drift',), 'position_shift': ('drift',),
             'friction_gain': ('friction_factor', 'stuck'), 'sensor_hold': ('hold',),
             'sensor_zero': ('zero',), 'current_burned': ('zero',), 'encoder_skip': ('hold',),
             'msg_drop': ('message_loss',), 'cable_break': ('message_loss',)}


def summarize_identification(sc: Scenario, t: NDArray[np.float64], u: NDArray[np.float64],
                             valid: NDArray[np.uint8], residuals: NDArray[np.float64],
                             flags: NDArray[np.bool_], verdict: Sequence[str],
                             params) -> dict | None:
    """The fault identification of one run, scored against the scenario's fault.

    The identification is :func:`joint_fdi.offline.fault_identification.identify_fault`; the
    result is JSON-serializable.

    Returns None for a fault-free run without an estimate (nothing to report); otherwise
    ``{'estimate': FaultEstimate.to_dict() or None, 'truth': {'kind', 'target', 'magnitude',
    'unit', 'onset_s'} or None, 'onset_error_s', 'size_error_rel', 'class_match',
    'target_match', 'bound_ok'}``:

    - ``onset_error_s``: estimated minus true onset (s);
    - ``size_error_rel``: (estimated - true size) / |true size - healthy value| (offsets and
      drifts: relative to the size, gains and friction factors: to their deviation from 1);
      None unless the class matches and the size is an estimate (not a bound);
    - ``class_match``: the estimated class is the one the kind produces (None: the kind has no
      class the identification knows, e.g. an inverter fault);
    - ``target_match``: ``'exact'``, ``'ambiguous'`` (the true target is among the equally
      good alternatives: the size error is then the alternative's) or ``'wrong'``;
    - ``bound_ok``: for a lower bound (a stuck motor), whether it holds.
    """
    from joint_faults.catalogue import KINDS
    from joint_fdi.offline.fault_identification import identify_fault

    est = identify_fault(t, u, valid, residuals, flags, verdict, params)
    if sc.fault is None:
        if est is None:
            return None
        return {'estimate': est.to_dict(), 'truth': None, 'onset_error_s': None,
                'size_error_rel': None, 'class_match': None, 'target_match': None,
                'bound_ok': None}
    kind = KINDS[sc.fault['kind']]
    target = str(sc.fault.get('target', ''))
    mag = sc.fault.get('magnitude')
    truth = {'kind': kind.name, 'target': target,
             'magnitude': None if mag is None else float(mag),
             'unit': kind.magnitude_unit(target) if target in kind.targets else kind.unit,
             'onset_s': sc.onset_s}
    out = {'estimate': None if est is None else est.to_dict(), 'truth': truth,
           'onset_error_s': None, 'size_error_rel': None, 'class_match': None,
           'target_match': None, 'bound_ok': None}
    if est is None:
        return out
    out['onset_error_s'] = _us(est.onset_s - sc.onset_s)
    want = _ID_CLASS.get(kind.name)
    # the candidates for the true target: the estimate itself, then its alternatives
    cands = [(est.target, est.fault_class, est.size, est.bound)] + [
        (a[1], a[2], a[3], '') for a in est.alternatives]
    same = [c for c in cands if c[0] == target]
    if est.target:
        out['target_match'] = ('exact' if est.target == target else
                               'ambiguous' if same else 'wrong')
    if want is None:
        return out
    hit = [c for c in same if c[1] in want]
    out['class_match'] = bool(hit) if same else est.fault_class in want
    if not hit or mag is None or hit[0][2] is None:
        return out
    size, bound = hit[0][2], hit[0][3]
    if bound == 'lower':
        out['bound_ok'] = bool(size <= float(mag) * (1.0 + 1e-9))
    elif abs(float(mag) - kind.healthy) > 0.0:
        out['size_error_rel'] = round((size - float(mag)) / abs(float(mag) - kind.healthy), 6)
    return out
