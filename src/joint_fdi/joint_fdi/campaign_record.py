"""Campaign records: the summary of a run and its compact ``.npz`` record (see campaign)."""
from __future__ import annotations

import os
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from joint_fdi.signals import RESIDUAL_INDEX, RESIDUAL_NAMES, RESIDUALS
from joint_fdi.table import (
    NONE,
    classify,
)


from joint_fdi.campaign_scenarios import (MAX_CHANGES, CampaignError, Scenario, _RANK,
                                          _us)


def summarize(sc: Scenario, t: NDArray[np.float64], flags: NDArray[np.bool_],
              verdict: Sequence[str], comm_code: NDArray[np.int8], groups: Sequence[str],
              enabled: Sequence[str]) -> dict:
    """The summary of one run from its flags and verdicts (see :func:`run_scenario`).

    The window "after the onset" is ``t >= onset_s``; a fault-free run has none, so all of it
    counts as "before the onset" (every flag there is a false flag).
    """
    from joint_fdi.signals import GROUP_NAMES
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
    after_v = [v for v, a in zip(verdict, after) if a and v]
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
        'verdict': Counter(after_v).most_common(1)[0][0] if after_v else None,
        'verdict_changes': changes[:MAX_CHANGES],
        'verdict_changes_dropped': max(0, len(changes) - MAX_CHANGES),
        'comm_after': comm,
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
            schedule_yaml=str(d['schedule_yaml']))
    except KeyError as err:
        raise CampaignError(f'{path} is not a campaign record (no {err.args[0]!r})') from None


# ----------------------------------------------------------------------------- the campaign
