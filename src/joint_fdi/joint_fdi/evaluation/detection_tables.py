"""The detection tables of the FDI (thesis Tables 5.2, 5.3 and 6.3-6.5): ``fdi_table``.

Every kind of the fault catalogue (for kinds with several targets one representative target per
sensor / component type, :func:`joint_fdi.evaluation.fault_cases.catalogue_cases`) is injected
once into the offline closed loop -- abrupt, permanent, onset 1.5 s, thesis trajectory, 3 s,
seed 0 -- with a magnitude that changes a measured signal clearly beyond its noise, and the FDI
(every signal, shipped thresholds) classifies each residual over [onset, end]
(:func:`classify`):

- ``✓`` steady: flags spanning >= 0.2 s (first to last flag), or >= 0.1 s in total;
- ``✓*`` short peak(s) only, then no flag;
- ``-`` never flagged.

The ``comm`` column lists the signal groups whose messages were missing after the onset (a
communication fault makes the residuals that need the group *not evaluated*, so it shows here,
not as a residual flag); ``verdict`` is the most frequent non-empty isolation verdict after the
onset.

Table E repeats the prototype experiment of chapter 6 (inputs q, theta_m, tau_J and the DSP's
i_q; prototype trajectory; the faults of thesis Table 6.2) beside the thesis's marks.  As on the
prototype (Table 6.2 "software", Fig. 6.3: "those manipulated readings are not fed back to the
controller"), shutdown, amplification and offset of q, theta_m, tau_J and i_q are applied to the
recorded FDI inputs after the simulation (kinds
:data:`joint_fdi.evaluation.fault_cases.SOFTWARE_KINDS`), so they never reach the controller;
"unplug" (hardware) is a ``cable_break`` of the sensor's topic and the friction gain a plant
fault, both of which the controller does feel.

This module runs simulations; like :mod:`joint_fdi.evaluation.simulated_runs` it is an
evaluation tool, never part of the FDI core.
"""
from __future__ import annotations

import argparse
from collections import Counter
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import math
from pathlib import Path
import sys

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.isolation import braces
from joint_fdi.core.signals import RESIDUAL_INDEX, RESIDUAL_NAMES
from joint_fdi.evaluation.fault_cases import (
    PROTOTYPE_INPUTS, PROTOTYPE_ROWS, SOFTWARE_KINDS, Case, apply_software_fault, catalogue_cases,
    prototype_cases,
)

STEADY = '✓'
PEAK = '✓*'
NONE = '-'
ONSET_S = 1.5
DURATION_S = 3.0
STEADY_SPAN_S = 0.2
STEADY_TOTAL_S = 0.1
MARK_START = '<!-- fdi-table:start -->'
MARK_END = '<!-- fdi-table:end -->'


class TableError(ValueError):
    """Bad input to the table generator (flags, options, README markers)."""


# ----------------------------------------------------------------------------- classification
def classify(flags: NDArray[np.bool_], t: NDArray[np.float64], onset_s: float,
             end_s: float | None = None, steady_span_s: float = STEADY_SPAN_S,
             steady_total_s: float = STEADY_TOTAL_S) -> str:
    """Mark of one residual's flags over ``onset_s <= t <= end_s``.

    Parameters
    ----------
    flags
        Flags of one residual, shape (n,).
    t
        Sample times in s, shape (n,), increasing.
    onset_s, end_s
        The window in s (``end_s`` None: to the last sample).
    steady_span_s, steady_total_s
        A flag is steady when the flagged samples span ``>= steady_span_s`` (first to last
        flagged sample, gaps included: the residual keeps crossing its threshold) or add up to
        ``>= steady_total_s`` (each flagged sample counts one sample period, the median
        spacing of ``t``); otherwise the flags are a short peak.

    Returns
    -------
    str
        ``'✓'`` steady, ``'✓*'`` short peak(s) only, ``'-'`` never flagged.
    """
    f = np.asarray(flags, dtype=bool)
    t = np.asarray(t, dtype=np.float64)
    if f.ndim != 1 or t.shape != f.shape:
        raise TableError(f'flags and t must be 1-D of the same length, got {f.shape} and '
                         f'{t.shape}')
    if t.size < 2:
        raise TableError('need at least two samples to know the sample period')
    dt = float(np.median(np.diff(t)))
    if not dt > 0.0:
        raise TableError('t must increase')
    end = math.inf if end_s is None else end_s
    sel = f[(t >= onset_s - 1e-12) & (t <= end + 1e-12)]
    if not sel.any():
        return NONE
    total = float(sel.sum()) * dt
    idx = np.flatnonzero(sel)
    span = float(idx[-1] - idx[0] + 1) * dt
    eps = 1e-9
    if span >= steady_span_s - eps or total >= steady_total_s - eps:
        return STEADY
    return PEAK


# ----------------------------------------------------------------------------- running
@dataclass
class CaseResult:
    """Marks of one row: per residual name, plus the comm column and the verdict."""

    case: Case
    marks: dict = field(default_factory=dict)
    comm: str = NONE
    verdict: str = NONE
    error: str = ''


def _comm_text(rec, onset_s: float) -> str:
    from joint_fdi.core.signals import GROUP_NAMES
    after = rec.t >= onset_s
    parts = []
    for g in rec.groups:
        gi = GROUP_NAMES.index(g)
        share = float(np.mean(rec.comm_code[after, gi] != 0)) if after.any() else 0.0
        if share > 0.0:
            parts.append(f'{g} {100.0 * share:.0f} %')
    return ', '.join(parts) or NONE


def run_case(case: Case, seed: int = 0, trajectory: str = 'thesis',
             inputs: Sequence[str] | None = None, onset_s: float = ONSET_S,
             duration_s: float = DURATION_S, thresholds_path: str | None = None
             ) -> CaseResult:
    """Simulate one fault, run the FDI with the shipped thresholds and classify every residual."""
    from joint_faults.schedule import Schedule
    from joint_fdi.core.detector import FdiCore
    from joint_fdi.core.params import load_fdi_params
    from joint_fdi.core.thresholds import Thresholds
    from joint_fdi.evaluation.simulated_runs import recording_from_sim
    from joint_sim.faults import Injector
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate

    p = load_params(overrides={'trajectory.kind': trajectory, 'sim.seed': seed})
    try:
        if case.kind in SOFTWARE_KINDS:
            res = simulate(p, duration_s)
        else:
            sched = Schedule.from_dict({'faults': [case.spec(onset_s)]})
            res = simulate(p, duration_s, faults=Injector(p, sched))
    except (ValueError, RuntimeError) as err:
        return CaseResult(case, error=f'simulation failed: {err}')
    rec = recording_from_sim(res, inputs=inputs)
    if case.kind in SOFTWARE_KINDS:
        from joint_fdi.core.signals import GROUP_NAMES, INPUT_GROUP, INPUT_NAMES
        group = GROUP_NAMES[INPUT_GROUP[INPUT_NAMES.index(case.target)]]
        if group not in rec.groups:
            raise TableError(f'the software fault on {case.target} needs the {group} input')
        apply_software_fault(rec.t, rec.u, case.kind, case.target, case.magnitude, onset_s)
    core = FdiCore(load_fdi_params(), Thresholds.load(thresholds_path), rec.groups)
    out = core.run_recording(rec)
    enabled = set(core.availability.enabled)
    marks = {}
    for name in RESIDUAL_NAMES:
        if name in enabled:
            marks[name] = classify(out.flags[:, RESIDUAL_INDEX[name]], out.t, onset_s)
        else:
            marks[name] = 'n/a'
    after = [v for v, t in zip(out.verdict, out.t) if t >= onset_s and v]
    verdict = Counter(after).most_common(1)[0][0] if after else NONE
    return CaseResult(case, marks=marks, comm=_comm_text(rec, onset_s), verdict=verdict)


def _run_job(job: tuple) -> CaseResult:
    case, seed, trajectory, inputs, thresholds_path = job
    return run_case(case, seed, trajectory, inputs, thresholds_path=thresholds_path)


def run_all(seed: int = 0, jobs: int = 2, thresholds_path: str | None = None,
            cases: Iterable[Case] | None = None, proto_cases: Iterable[Case] | None = None
            ) -> tuple[list[CaseResult], list[CaseResult]]:
    """Results of Tables A-D (full variant, thesis trajectory) and Table E (prototype)."""
    full = list(catalogue_cases() if cases is None else cases)
    proto = list(prototype_cases() if proto_cases is None else proto_cases)
    work = ([(c, seed, 'thesis', None, thresholds_path) for c in full]
            + [(c, seed, 'prototype', PROTOTYPE_INPUTS, thresholds_path) for c in proto])
    if jobs <= 1:
        results = [_run_job(w) for w in work]
    else:
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            results = list(ex.map(_run_job, work, chunksize=2))
    return results[:len(full)], results[len(full):]


# ----------------------------------------------------------------------------- Markdown
#: the columns of Table E (thesis Tables 6.3-6.5: limit checks, observers, parity equations)
PROTO_LIM = ('lim_dq', 'lim_dtheta_m', 'lim_tau_j', 'lim_i_q')
PROTO_OBS = ('obs_tau_m', 'obs_tau_f', 'obs_tau_d', 'obs_tau_ext', 'obs_q')
PROTO_PAR = ('par_none', 'par_iso_q', 'par_iso_theta_m', 'par_iso_tau_j')
_THESIS_MARK = {'X': STEADY, '*': PEAK, '-': NONE}


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '|'.join('---' for _ in header) + '|']
    lines += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return lines


def _result_rows(results: Sequence[CaseResult], names: Sequence[str]) -> list[list[str]]:
    rows = []
    for r in results:
        c = r.case
        lead = [f'`{c.kind}`', f'`{c.target}`', c.size_text()]
        if r.error:
            rows.append(lead + [r.error] + [''] * (len(names) + 1))
        else:
            rows.append(lead + [r.marks[n] for n in names] + [r.comm, braces(r.verdict)])
    return rows


_GROUPS = (
    ('A', 'limit checks', 'lim_', 'Thesis Table 5.2: dq: noise, amplification, offset, shutdown '
     'of q; dtheta_m: the same of theta_m; tau_J: blocked link; |i_k|: no reliable detection; '
     'sum of line currents: noise, amplification, offset, hold/shutdown of any current sensor.'),
    ('B', 'parameter estimation', 'est_', 'Thesis 5.2: the direct quotients are singular where '
     'the deflection crosses zero (their calibrated thresholds are huge, so they never flag); '
     'the thesis found parameter estimation not promising.'),
    ('C', 'observers', 'obs_', 'Thesis Table 5.3: tau_m, tau_f: no reliable detection; tau_D: '
     'every fault of q and theta_m, blocked link, gear break; tau_ext: sudden changes of q, '
     'blocked link; q^: every fault of q and theta_m; i_line: every fault of the current '
     'sensors, the inverter and the BLDC.'),
    ('D', 'parity equations', 'par_', 'Thesis 5.4: each isolating equation stays quiet for '
     'faults of the signal it replaces.'),
)


def markdown(full: Sequence[CaseResult], proto: Sequence[CaseResult], seed: int = 0) -> str:
    """Tables A-E as Markdown."""
    lines = [
        f'Generated by `fdi_table --seed {seed}` with the shipped thresholds.  Each fault: '
        f'abrupt, permanent, onset {ONSET_S:g} s, {DURATION_S:g} s run, seed {seed}.  '
        f'`{STEADY}` steady flag (flags spanning >= {STEADY_SPAN_S:g} s or >= '
        f'{STEADY_TOTAL_S:g} s in total after the onset), `{PEAK}` short peak then no flag, '
        f'`{NONE}` not detected, `n/a` residual not evaluated on these signals; `comm`: signal '
        'groups with missing messages after the onset (share of samples; the residuals that '
        'need them are not evaluated meanwhile); `verdict`: most frequent isolation verdict '
        'after the onset.', '']
    for letter, title, prefix, note in _GROUPS:
        names = [n for n in RESIDUAL_NAMES if n.startswith(prefix)]
        lines += [f'**Table {letter}: {title}** (every signal, thesis trajectory)', '']
        lines += _md_table(['fault', 'target', 'magnitude'] + [f'`{n}`' for n in names]
                           + ['comm', 'verdict'], _result_rows(full, names))
        lines += ['', note, '']
    lines += [
        '**Table E: prototype variant** (chapter 6: inputs q, theta_m, tau_J, i_q; prototype '
        'trajectory; the faults of thesis Table 6.2).  Cell: this FDI / thesis Tables 6.3-6.5.  '
        'Shutdown, amplification and offset are software-side manipulations of the recorded '
        'signal after the simulation (as on the prototype, Table 6.2 "software": not fed back '
        'to the controller); unplug = `cable_break` of the sensor topic (hardware: the '
        'controller feels it; the FDI marks the signal missing instead of reading zeros).', '']
    idx = {row[0]: row for row in PROTOTYPE_ROWS}
    for sub, names, col in (('E1', PROTO_LIM, 2), ('E2', PROTO_OBS, 3), ('E3', PROTO_PAR, 4)):
        title = {'E1': 'limit checks (Table 6.3)', 'E2': 'observers (Table 6.4)',
                 'E3': 'parity equations (Table 6.5)'}[sub]
        rows = []
        for r in proto:
            thesis = idx[r.case.label][col]
            lead = [r.case.label, r.case.size_text()]
            if r.error:
                rows.append(lead + [r.error] + [''] * (len(names) + 1))
                continue
            rows.append(lead + [f'{r.marks[n]} / {_THESIS_MARK[thesis[i]]}'
                                for i, n in enumerate(names)] + [r.comm, braces(r.verdict)])
        lines += [f'**Table {sub}: prototype, {title}**', '']
        lines += _md_table(['fault', 'magnitude'] + [f'`{n}`' for n in names]
                           + ['comm', 'verdict'], rows)
        lines.append('')
    return '\n'.join(lines).rstrip() + '\n'


def replace_between_markers(text: str, body: str) -> str:
    """``text`` with everything between the fdi-table markers replaced by ``body``."""
    a = text.find(MARK_START)
    b = text.find(MARK_END)
    if a < 0 or b < 0 or b < a:
        raise TableError(f'README has no {MARK_START} ... {MARK_END} markers (in this order)')
    return text[:a + len(MARK_START)] + '\n' + body + text[b:]


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``fdi_table``; 0, or 2 on bad input (nothing written)."""
    ap = argparse.ArgumentParser(prog='fdi_table', description=__doc__.splitlines()[0])
    ap.add_argument('--out-md', help='write the tables to this Markdown file')
    ap.add_argument('--readme', help='replace the text between the markers '
                                     f'{MARK_START} and {MARK_END} of this file')
    ap.add_argument('--seed', type=int, default=0, help='simulation seed')
    ap.add_argument('--jobs', type=int, default=2, help='worker processes')
    ap.add_argument('--thresholds', help='thresholds file (default: the shipped one)')
    args = ap.parse_args(argv)
    readme_text = None
    try:
        if args.jobs < 1:
            raise TableError(f'--jobs must be >= 1, got {args.jobs}')
        if args.seed < 0:
            raise TableError(f'--seed must be >= 0, got {args.seed}')
        from joint_fdi.core.thresholds import ThresholdError, Thresholds
        try:
            Thresholds.load(args.thresholds)
        except ThresholdError as err:
            raise TableError(str(err)) from err
        if args.readme:
            try:
                readme_text = Path(args.readme).read_text()
            except OSError as err:
                raise TableError(f'cannot read {args.readme}: {err}') from err
            replace_between_markers(readme_text, '')
    except TableError as err:
        print(f'fdi_table: error: {err}', file=sys.stderr)
        return 2
    full, proto = run_all(args.seed, args.jobs, args.thresholds)
    md = markdown(full, proto, args.seed)
    if args.out_md:
        Path(args.out_md).write_text(md)
        print(f'wrote {args.out_md}')
    if readme_text is not None:
        Path(args.readme).write_text(replace_between_markers(readme_text, md))
        print(f'updated {args.readme}')
    if not args.out_md and readme_text is None:
        print(md)
    return 0


if __name__ == '__main__':
    sys.exit(main())
