"""Isolate a finished campaign again from its records: ``campaign_reisolate SRC --out DST``.

The isolation (:class:`joint_fdi.core.isolation.Isolator`) uses only a run's flags, its
per-group validity and communication codes, its signal groups, the residuals that ran and
the line-current observer's residual values and the readings of theta_m, q and tau_J (the
angle bound, :mod:`joint_fdi.core.angle_bound`) -- all stored in the run's record
(``<id>.npz``; the FDI hands the isolator these values as the record keeps them, float32).
So a change of the isolation rules or of the structural ambiguity table is scored on the same
flags without simulating again: each summary of ``SRC/summaries.jsonl`` gets the verdict
fields that :func:`records.summarize` derives from the new verdicts (``verdict``,
``verdict_changes``, ``verdict_changes_dropped``); everything else (detection, delays,
observability, identification) is the flags', unchanged.

``DST`` gets ``summaries.jsonl`` (each ``record`` the absolute path of ``SRC``'s record) and
``campaign.json`` (``SRC``'s, with ``reisolated_from``), so ``campaign_report DST`` reports it.
With ``--check`` nothing is written: the command says how many verdicts the current rules
change (0 when the records were made by them).
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
import json
import os
from pathlib import Path
import sys

import numpy as np

from joint_fdi.evaluation.campaign.scenarios import SUMMARIES, CampaignError, Scenario

#: the summary fields the verdicts determine
VERDICT_FIELDS = ('verdict', 'verdict_changes', 'verdict_changes_dropped')


@lru_cache(maxsize=1)
def _shipped() -> tuple[tuple[str, ...], np.ndarray]:
    """The shipped FDI model's unfed readings and fixed thresholds (the campaign's FDI)."""
    from joint_fdi.core.isolation import unfed_readings
    from joint_fdi.core.params import load_fdi_params
    from joint_fdi.core.thresholds import Thresholds
    return unfed_readings(load_fdi_params()), Thresholds.load(None).fixed_mask()


@lru_cache(maxsize=4)
def _spring_tolerance(fdi_model: str) -> bool:
    """Whether the campaign's FDI of ``fdi_model`` widens its thresholds for the stiffness.

    The nominal FDI takes the shipped thresholds' tolerances; a commissioned one keeps only the
    drifting declared entries around its own model (``ModelTolerances.after_commissioning``).
    """
    from joint_fdi.core.isolation import STIFFNESS
    from joint_fdi.core.thresholds import Thresholds
    from joint_fdi.core.tolerances import ModelTolerances
    if fdi_model == 'commissioned':
        tol = ModelTolerances.load().after_commissioning(_shipped_params())[0]
    else:
        tol = Thresholds.load(None).tolerances
    return tol is not None and tol.covers(STIFFNESS)


@lru_cache(maxsize=1)
def _shipped_params():
    """The shipped FDI parameters (the campaign's nominal FDI model)."""
    from joint_fdi.core.params import load_fdi_params
    return load_fdi_params()


def record_verdicts(path: str | os.PathLike) -> tuple[list[str], dict]:
    """``(per-sample verdicts, verdict fields of the summary)`` of one record, isolated anew."""
    from joint_fdi.core.angle_bound import AngleBound
    from joint_fdi.core.detector import FdiCore
    from joint_fdi.core.isolation import Isolator
    from joint_fdi.core.signals import Availability
    from joint_fdi.evaluation.campaign.records import summarize
    try:
        with np.load(path, allow_pickle=False) as z:
            n_res = int(z['n_residuals'])
            t = z['t']
            flags = np.unpackbits(z['flags'], axis=1, count=n_res).astype(bool)
            residuals = z['residuals'] if 'residuals' in z.files else None
            u = z['u'] if 'u' in z.files else None
            names = tuple(str(n) for n in z['residual_names']) \
                if 'residual_names' in z.files else None
            valid, code = z['valid'], z['comm_code']
            groups = tuple(str(g) for g in z['groups'])
            enabled = tuple(str(g) for g in z['enabled'])
            sc = Scenario.from_yaml(str(z['scenario_yaml']))
    except (OSError, ValueError) as err:
        raise CampaignError(f'cannot read campaign record {path}: {err}') from None
    except KeyError as err:
        raise CampaignError(f'{path} is not a campaign record (no {err.args[0]!r})') from None
    flags = _by_name(flags, names, path)
    if residuals is not None:
        residuals = _by_name(residuals, names, path, fill=np.nan)
    # the motor current as the campaign's FDI takes it (current_source auto)
    current = 'line' if 'line_currents' in groups else 'iq' if 'i_q' in groups else ''
    # the campaign's FDI model (nominal or commissioned from it): the shipped parameters'
    # control structure and the shipped thresholds' fixed ones
    iso = Isolator(Availability(groups=groups, current=current, enabled=enabled, missing={}),
                   unfed=_shipped()[0], fixed=_shipped()[1],
                   spring_tolerance=_spring_tolerance(sc.fdi_model),
                   pole_pairs=_shipped_params().model.pole_pairs)
    bound = None
    if u is not None:
        params = _shipped_params()
        bound = AngleBound(params, params.bemf_table(), groups,
                           'obs_i1' in enabled).run(t, u, valid)
    verdict = iso.run(np.asarray(t, np.float64), flags, FdiCore._comm_ok(valid, code),
                      residuals, bound)
    s = summarize(sc, t, flags, verdict, code, groups, enabled)
    return verdict, {k: s[k] for k in VERDICT_FIELDS}


def _by_name(flags: np.ndarray, names: tuple[str, ...] | None, path,
             fill: float | bool = False) -> np.ndarray:
    """A record's flags (or residual values) in the current residual order.

    A record of an older residual set (a residual added since) is mapped by name: a residual it
    lacks did not run (it is not among the record's enabled ones): it never flags, its value is
    ``fill``.  One this FDI no longer has cannot be placed: an error.
    """
    from joint_fdi.core.signals import N_RES, RESIDUAL_INDEX, RESIDUAL_NAMES
    if names is None or names == RESIDUAL_NAMES:
        if flags.shape[1] != N_RES:
            raise CampaignError(f'{path}: {flags.shape[1]} residuals, this FDI has {N_RES}')
        return flags
    gone = [n for n in names if n not in RESIDUAL_INDEX]
    if gone:
        raise CampaignError(f'{path}: residual {gone[0]!r} is not one of this FDI\'s')
    if len(names) != flags.shape[1]:
        raise CampaignError(f'{path}: {len(names)} residual names for {flags.shape[1]} flags')
    out = np.full((flags.shape[0], N_RES), fill, dtype=flags.dtype)
    out[:, [RESIDUAL_INDEX[n] for n in names]] = flags
    return out


def _one(args: tuple[str, str]) -> tuple[str, dict | str]:
    sid, path = args
    try:
        return sid, record_verdicts(path)[1]
    except CampaignError as err:
        return sid, str(err)


def reisolate(src: str | os.PathLike, jobs: int = 1) -> tuple[list[dict], dict]:
    """The summaries of campaign folder ``src`` with verdicts from the current isolation.

    Returns ``(summaries, counts)``: ``counts`` has ``runs``, ``changed`` (runs whose verdict
    fields changed), ``skipped`` (summaries without a record: failed runs) and ``errors``
    (unreadable records, and lines of ``summaries.jsonl`` that are no summary: left out).
    """
    from joint_fdi.evaluation.campaign.runner import read_summaries
    src = Path(src)
    path = src / SUMMARIES
    if not path.is_file():
        raise CampaignError(f'cannot read {path}: no such file (run the campaign first)')
    summaries, unreadable = read_summaries(src)
    todo = [(s['id'], str((src / s['record']).resolve())) for s in summaries
            if s.get('status') == 'ok' and s.get('record')]
    if jobs > 1 and len(todo) > 1:
        with ProcessPoolExecutor(jobs) as ex:
            got = dict(ex.map(_one, todo, chunksize=16))
    else:
        got = dict(map(_one, todo))
    counts = {'runs': len(summaries), 'changed': 0, 'skipped': 0,
              'errors': [f'{path}: {unreadable} line(s) are no summary (left out)']
              if unreadable else []}
    out = []
    for s in summaries:
        # a failed run's line keeps its place (its scenario may have run again, later, with a
        # record of its own: that line gets the new verdicts)
        new = got.get(s.get('id')) if s.get('status') == 'ok' and s.get('record') else None
        if new is None:
            counts['skipped'] += 1
            out.append(s)
            continue
        if isinstance(new, str):
            counts['errors'].append(new)
            out.append(s)
            continue
        if any(s.get(k) != new[k] for k in VERDICT_FIELDS):
            counts['changed'] += 1
        out.append(dict(s, **new, record=str((src / s['record']).resolve())))
    return out, counts


def main(argv: Sequence[str] | None = None) -> int:
    doc = __doc__.split('\n')[0]
    ap = argparse.ArgumentParser(prog='campaign_reisolate', description=doc)
    ap.add_argument('src', help='a campaign folder (summaries.jsonl and the records)')
    ap.add_argument('--out', default=None, help='folder for the re-isolated summaries')
    ap.add_argument('--check', action='store_true',
                    help='write nothing; say how many verdicts change')
    ap.add_argument('--jobs', type=int, default=1, help='worker processes (default 1)')
    a = ap.parse_args(argv)
    if (a.out is None) == (not a.check):
        print('campaign_reisolate: give --out DST or --check', file=sys.stderr)
        return 2
    if a.jobs < 1:
        print('campaign_reisolate: --jobs must be >= 1', file=sys.stderr)
        return 2
    src = Path(a.src)
    if a.out is not None and Path(a.out).resolve() == src.resolve():
        print('campaign_reisolate: --out must not be the source folder', file=sys.stderr)
        return 2
    try:
        summaries, counts = reisolate(src, a.jobs)
    except CampaignError as err:
        print(f'campaign_reisolate: {err}', file=sys.stderr)
        return 2
    for e in counts['errors'][:5]:
        print(f'campaign_reisolate: {e}', file=sys.stderr)
    print(f"{counts['runs']} runs: {counts['changed']} verdicts changed, "
          f"{counts['skipped']} without a record, {len(counts['errors'])} unreadable")
    if a.check:
        return 1 if counts['errors'] else 0
    out = Path(a.out)
    try:
        meta = json.loads((src / 'campaign.json').read_text()) \
            if (src / 'campaign.json').exists() else {}
        meta['reisolated_from'] = str(src.resolve())
        out.mkdir(parents=True, exist_ok=True)
        (out / 'campaign.json').write_text(json.dumps(meta, indent=1))
        tmp = out / 'summaries.jsonl.tmp'
        tmp.write_text(''.join(json.dumps(s) + '\n' for s in summaries))
        os.replace(tmp, out / 'summaries.jsonl')
    except (OSError, json.JSONDecodeError) as err:
        print(f'campaign_reisolate: cannot write {out}: {err}', file=sys.stderr)
        return 2
    print(f'wrote {out / "summaries.jsonl"}')
    return 1 if counts['errors'] else 0


if __name__ == '__main__':
    sys.exit(main())
