"""Campaign report: which method detects, isolates which fault, how fast, at what false-alarm rate.

Reads what a campaign wrote (``summaries.jsonl``, one JSON object per scenario, and
``campaign.json``, its runs' wall times; see :mod:`joint_fdi.campaign`) and writes
``report.md`` and ``report.html`` (figures embedded, viewable offline):

- the issue's targets, each with the figure achieved and met / not met: no false alarm in the
  fault-free runs; >= 95 % of the faults that change a measured signal beyond noise
  (:mod:`joint_fdi.observability`) detected with a steady flag; >= 90 % of the detected ones
  isolated to the right component; median detection delay <= 20 ms; the faults no method can
  see listed with the physical reason; 500 scenarios x 3 s in < 3 min on 2 cores;
- the faults no method can see, and the observable faults the FDI misses, each with its
  reason (evidence from the runs plus the physics, :mod:`joint_fdi.explain`);
- thesis Tables 5.2, 5.3 (full variant) and 6.3-6.5 (prototype variant) with our mark beside
  the thesis's in every cell and a reason for every cell where they differ
  (:mod:`joint_fdi.thesis_tables`, :mod:`joint_fdi.report_sections`);
- per variant and method the detection matrix (``✓`` a steady flag in at least half of the
  fault's scenarios, ``✓*`` detected but mostly a short peak only, ``-``; with the share of
  scenarios detected), the detection delay per fault, its distribution, the isolation
  confusion matrix;
- fault identification (estimated against injected size and onset) where the summaries carry
  it, fault management (``--reactions`` JSON of ``fdi_reaction_benchmark``), the campaign's
  wall time.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from joint_fdi.report_html import figure_delays, figure_observability, render_html  # noqa: F401
from joint_fdi.signals import RESIDUALS
from joint_fdi.table import STEADY_TOTAL_S

CURRENT_TARGETS = {'i1': 'current_sensor_1', 'i2': 'current_sensor_2', 'i3': 'current_sensor_3'}
SENSOR_TARGETS = {'q': 'link_encoder', 'theta_m': 'motor_encoder', 'tau_j': 'torque_sensor',
                  'u_dc': 'bus_voltage_sensor', 'i_q': 'current_sensor', **CURRENT_TARGETS}
ELECTRICAL = {'inverter_shutdown', 'switch_open', 'switch_closed', 'balanced_closed',
              'switch_short', 'balanced_short', 'switch_idle', 'phase_break', 'phase_short',
              'winding_short', 'side_current'}
MECHANICAL = {'gear_break', 'link_blocked', 'motor_blocked', 'friction_gain', 'torque_ripple',
              'bearing_wear', 'ratcheting'}
COMM_KINDS = {'msg_drop', 'msg_delay', 'msg_stale', 'msg_reorder', 'cable_break'}
#: the issue's targets
TARGET_DETECTED = 0.95
TARGET_ISOLATED = 0.90
TARGET_DELAY_S = 0.020
TARGET_WALL = (500, 3.0, 180.0, 2)      # scenarios, s each, wall s, cores
STEADY, PEAK, NONE = '✓', '✓*', '-'
_RANK = {NONE: 0, PEAK: 1, STEADY: 2}


class ReportError(ValueError):
    """The campaign output cannot be read (missing file, malformed summary line)."""


def expected_component(kind: str, target: str) -> str:
    """The component a fault of ``kind`` on ``target`` belongs to (the isolation's truth).

    The DSP's i_q (software faults of the prototype) is a current measurement: its truth is
    the class ``current_sensor``, which any ``current_sensor_<k>`` verdict meets.
    """
    if kind in ELECTRICAL:
        return 'inverter_motor'
    if kind in MECHANICAL:
        return 'mechanics'
    if kind.startswith('bus_'):
        return 'power_source'
    if kind in COMM_KINDS:
        return f'comm:{target}'
    if kind.startswith('command_'):
        return 'command'
    return SENSOR_TARGETS.get(target, target)


def isolated_right(truth: str, verdict: str) -> bool:
    """The verdict names the faulty component (or, for a class truth, one of the class)."""
    if truth == 'current_sensor':
        return verdict.startswith('current_sensor')
    return verdict == truth


#: verdicts the identification may make specific (a class, or the mechanics that a torque-sensor
#: fault and a link-side load share when only the link balance sees it)
REFINABLE = {'position_torque_sensors', 'mechanics', 'unknown'}


def refined_verdict(s: dict) -> str:
    """The verdict after fault identification (the two-stage isolation, offline only).

    Where the signature rules leave a class or ``mechanics`` and the identification's best
    hypothesis names one component, that component; otherwise the signature verdict.
    """
    verdict = s.get('verdict') or ''
    est = (s.get('identification') or {}).get('estimate') or {}
    comp = est.get('component') or ''
    if verdict in REFINABLE and comp and comp not in REFINABLE and not comp.startswith('comm:'):
        return comp
    return verdict


def load_summaries(path: str | Path) -> list[dict]:
    """The summaries of a campaign folder (or a summaries.jsonl file)."""
    p = Path(path)
    f = p / 'summaries.jsonl' if p.is_dir() else p
    if not f.exists():
        raise ReportError(f'{f}: no such file (run the campaign first)')
    out = []
    for i, line in enumerate(f.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as err:
            raise ReportError(f'{f}:{i}: not a JSON summary: {err}') from err
    return out


def load_campaign_meta(path: str | Path) -> dict:
    """``campaign.json`` of a campaign folder ({} when absent)."""
    p = Path(path)
    f = (p if p.is_dir() else p.parent) / 'campaign.json'
    if not f.is_file():
        return {}
    try:
        doc = json.loads(f.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ReportError(f'{f}: not readable JSON: {err}') from err
    return doc if isinstance(doc, dict) else {}


# ----------------------------------------------------------------------------- one scenario
def fault_key(s: dict) -> tuple[str, str] | None:
    """``(kind, target)`` of a summary's fault, None for a fault-free run."""
    fault = (s.get('scenario') or {}).get('fault')
    if not fault:
        return None
    return str(fault.get('kind')), str(fault.get('target'))


def variant(s: dict) -> str:
    """The FDI variant of a summary (``full`` when not recorded)."""
    return str((s.get('scenario') or {}).get('variant') or 'full')


def magnitude(s: dict):
    """The fault's magnitude (None for a kind without size)."""
    return ((s.get('scenario') or {}).get('fault') or {}).get('magnitude')


def residual_class(s: dict, name: str) -> str:
    """'steady', 'peak', 'none' or 'n/a' of one residual in one scenario summary."""
    mark = ((s.get('residuals') or {}).get(name) or {}).get('class')
    return {STEADY: 'steady', PEAK: 'peak', 'n/a': 'n/a'}.get(mark, 'none')


def delays(s: dict) -> list[float]:
    """Delays (s) from the onset to each residual's first flag after it."""
    return [float(e['delay_s']) for e in (s.get('residuals') or {}).values()
            if e.get('delay_s') is not None]


def _window_s(s: dict) -> float:
    sc = s.get('scenario') or {}
    onset = sc.get('onset_s')
    return float(sc.get('duration_s') or 0.0) - float(onset or 0.0)


def comm_seen(s: dict) -> bool:
    """The communication checks saw the fault steadily: the samples with a stream missing
    after the onset add up to the steady rule's total (``>= 0.1 s``)."""
    w = _window_s(s)
    return any(float(v) * w >= STEADY_TOTAL_S - 1e-9 for v in (s.get('comm_after') or {}).values())


def false_flags(s: dict) -> int:
    ff = s.get('false_flags') or {}
    return int(ff.get('count', 0) if isinstance(ff, dict) else ff)


def observable(s: dict) -> bool | None:
    """Whether the fault changed a measured signal beyond noise (None: not recorded)."""
    ob = s.get('observability')
    return None if not isinstance(ob, dict) else bool(ob.get('observable'))


def lasting_change(s: dict) -> bool:
    """The fault's change of the signals lasts (so a steady flag is asked for), or is
    not recorded; False for a transient change (e.g. a single-sample peak)."""
    ob = s.get('observability')
    return not isinstance(ob, dict) or ob.get('change', STEADY) == STEADY


def detected_steady(s: dict) -> bool:
    """A residual flagged steadily, or the communication checks saw a stream missing."""
    return any(residual_class(s, r.name) == 'steady' for r in RESIDUALS) or comm_seen(s)


def detected_any(s: dict) -> bool:
    """Detected at all (a steady flag, a short peak or a missing stream)."""
    return any(residual_class(s, r.name) in ('steady', 'peak') for r in RESIDUALS) \
        or comm_seen(s)


def detected_as_asked(s: dict) -> bool:
    """Steadily where the change lasts; at least a short peak where the change itself is
    transient (a steady flag cannot follow from a one-sample fault)."""
    return detected_steady(s) or (not lasting_change(s) and detected_any(s))


def peak_ratio(s: dict, name: str) -> float | None:
    """max |r|/threshold of a residual after the onset (None: not recorded / evaluated)."""
    v = (s.get('peak_ratio') or {}).get(name)
    return None if not v else v[0]


# ----------------------------------------------------------------------------- aggregation
def mark_of(classes: list[str]) -> tuple[str, float]:
    """The table mark of one residual (or column) over a fault's scenarios, and the share
    detected: ``✓`` steady in at least half, ``✓*`` detected in at least half, else ``-``."""
    n = len(classes)
    steady = sum(c == 'steady' for c in classes)
    seen = sum(c in ('steady', 'peak') for c in classes)
    if n and steady and steady * 2 >= n:
        mark = STEADY
    elif n and seen and seen * 2 >= n:
        mark = PEAK
    else:
        mark = NONE
    return mark, seen / n if n else 0.0


def analyse(summaries: list[dict], meta: dict | None = None) -> dict:
    """Aggregate the summaries (and ``campaign.json``'s ``meta``) into the report's tables."""
    ok = [s for s in summaries if s.get('status', 'ok') == 'ok' and not s.get('error')]
    errors = [s for s in summaries if s not in ok]
    # the newest summary of a scenario counts (a resumed campaign may hold older lines)
    latest: dict[str, dict] = {}
    anon = []
    for s in ok:
        (latest.__setitem__(s['id'], s) if 'id' in s else anon.append(s))
    ok = list(latest.values()) + anon
    faulty: dict[tuple, list] = defaultdict(list)
    fault_free = []
    for s in ok:
        key = fault_key(s)
        (fault_free.append(s) if key is None else faulty[key].append(s))
    by_variant: dict[str, dict] = defaultdict(lambda: defaultdict(list))
    for key, runs in faulty.items():
        for s in runs:
            by_variant[variant(s)][key].append(s)
    matrix: dict[str, dict] = {}
    for var, faults in sorted(by_variant.items()):
        mat = {}
        for key, runs in sorted(faults.items()):
            row = {}
            for res in RESIDUALS:
                classes = [residual_class(s, res.name) for s in runs]
                mark, share = mark_of(classes)
                row[res.name] = {'mark': mark, 'detected_share': share,
                                 'evaluated': any(c != 'n/a' for c in classes)}
            mat[key] = row
        matrix[var] = mat
    delay = {}
    confusion: Counter = Counter()
    n_steady = isolated = 0
    for key, runs in sorted(faulty.items()):
        d = []
        truth = expected_component(*key)
        for s in runs:
            first = delays(s)
            if first:
                d.append(min(first))
            n_steady += detected_steady(s)
            verdict = s.get('verdict') or ''
            confusion[(truth, verdict or 'none')] += 1
            isolated += isolated_right(truth, verdict)
        delay[key] = d
    runs_all = [s for runs in faulty.values() for s in runs]
    ff_hours = sum(float(s['scenario']['duration_s']) for s in fault_free) / 3600.0
    all_delays = [x for v in delay.values() for x in v]
    n_faulty = len(runs_all)
    return {'matrix': matrix, 'delays': delay, 'confusion': confusion, 'errors': errors,
            'faulty': dict(faulty), 'fault_free': fault_free, 'runs': runs_all,
            'n_faulty': n_faulty, 'n_fault_free': len(fault_free), 'fault_free_hours': ff_hours,
            'fault_free_alarm_runs': sum(1 for s in fault_free if false_flags(s)),
            'pre_onset_alarm_runs': sum(false_flags(s) > 0 for s in runs_all),
            'steady_share': n_steady / n_faulty if n_faulty else math.nan,
            'isolated_share': isolated / n_faulty if n_faulty else math.nan,
            'median_delay_s': float(np.median(all_delays)) if all_delays else math.nan,
            'targets': targets(runs_all, fault_free, meta or {}), 'meta': meta or {}}


def wall_projection(runs: list[dict], meta: dict) -> dict:
    """The campaign's wall time and the projection to the target (500 scenarios x 3 s on 2
    cores): ``500 x`` the mean CPU time of the 3 s fault scenarios ``/ 2`` -- what the work
    costs on two free cores; on a shared machine their wall time also holds the waiting (given
    beside it, ``500 x`` mean worker wall time ``/ min(jobs, 2)``)."""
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


def targets(runs: list[dict], fault_free: list[dict], meta: dict) -> list[dict]:
    """The issue's targets: ``{name, target, achieved, met, note}`` each (met None: no data)."""
    out = []
    n_ff_alarm = sum(1 for s in fault_free if false_flags(s))
    n_pre = sum(false_flags(s) > 0 for s in runs)
    ff_min = sum(float(s['scenario']['duration_s']) for s in fault_free) / 60.0
    out.append({'name': 'false alarms in the fault-free runs', 'target': '0',
                'achieved': f'{n_ff_alarm} of {len(fault_free)} runs ({ff_min:.1f} min); '
                            f'{n_pre} fault runs flagged before their onset',
                'met': (n_ff_alarm == 0 and n_pre == 0) if fault_free else None})
    known = [s for s in runs if observable(s) is not None]
    obs = [s for s in known if observable(s)]
    det = [s for s in obs if detected_as_asked(s)]
    strict = [s for s in obs if detected_steady(s)]
    note = (f'{len(obs)} of {len(known)} fault runs observable; strictly steady: '
            f'{_pct(len(strict), len(obs))}' if known else
            'no observability in these summaries (campaign run before it was recorded)')
    out.append({'name': 'observable faults detected (steady flag; a transient change: a '
                        'short peak)', 'target': f'>= {100 * TARGET_DETECTED:.0f} %',
                'achieved': _pct(len(det), len(obs)),
                'met': (len(det) >= TARGET_DETECTED * len(obs)) if obs else None,
                'note': note})
    def right(s: dict) -> bool:
        return isolated_right(expected_component(*fault_key(s)), s.get('verdict') or '')

    def refined_right(s: dict) -> bool:
        return isolated_right(expected_component(*fault_key(s)), refined_verdict(s))

    iso = [s for s in det if right(s)]
    out.append({'name': 'detected observable faults isolated to the right component',
                'target': f'>= {100 * TARGET_ISOLATED:.0f} %',
                'achieved': _pct(len(iso), len(det)),
                'met': (len(iso) >= TARGET_ISOLATED * len(det)) if det else None,
                'note': f'of all fault runs: {_pct(sum(map(right, runs)), len(runs))}; with '
                        f'the fault identification as a second stage (offline): '
                        f'{_pct(sum(map(refined_right, det)), len(det))}'})
    d = [min(delays(s)) for s in det if delays(s)]
    med = float(np.median(d)) if d else math.nan
    out.append({'name': 'median detection delay (first residual flag, detected observable '
                        'faults)', 'target': f'<= {1e3 * TARGET_DELAY_S:.0f} ms',
                'achieved': f'{1e3 * med:.1f} ms over {len(d)} runs' if d else '-',
                'met': (med <= TARGET_DELAY_S) if d else None})
    n_unobs = len(known) - len(obs)
    out.append({'name': 'faults no method can see: listed with the physical reason',
                'target': 'listed', 'achieved': f'{n_unobs} fault runs, see below',
                'met': True if known else None})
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
    out.append({'name': f'campaign wall time: {n_t} scenarios x {dur:g} s on {cores} cores',
                'target': f'< {limit / 60:.0f} min', 'achieved': achieved, 'met': met})
    return out


def _pct(k: int, n: int) -> str:
    return f'{100.0 * k / n:.1f} % ({k} of {n})' if n else '-'


# ----------------------------------------------------------------------------- Markdown
def _md_matrix(rows: dict, method: str) -> list[str]:
    names = [r.name for r in RESIDUALS if r.method == method
             and any(row[r.name]['evaluated'] for row in rows.values())]
    if not names:
        return []
    lines = ['| fault | target | ' + ' | '.join(f'`{n}`' for n in names) + ' |',
             '|---|---|' + '---|' * len(names)]
    for (kind, target), row in rows.items():
        cells = [f"{row[n]['mark']} {100 * row[n]['detected_share']:.0f} %"
                 if row[n]['mark'] != NONE else NONE for n in names]
        lines.append(f'| `{kind}` | `{target}` | ' + ' | '.join(cells) + ' |')
    return lines


def render_markdown(a: dict, reactions: dict | None = None) -> str:
    """The report as Markdown."""
    from joint_fdi import report_sections as sec
    hours = a['fault_free_hours']
    rate = a['fault_free_alarm_runs'] / hours if hours else math.nan
    per_var = Counter(variant(s) for s in a['runs'])
    out = ['# FDI campaign report', '',
           f"{a['n_faulty']} fault scenarios ("
           + ', '.join(f'{n} {v} variant' for v, n in sorted(per_var.items())) + '), '
           f"{a['n_fault_free']} fault-free runs ({a['fault_free_hours'] * 60:.1f} simulated "
           f"minutes), {len(a['errors'])} failed.", '']
    out += sec.targets_section(a['targets'])
    out += ['## Headline figures', '', '| figure | achieved |', '|---|---|',
            f"| false alarms per fault-free hour | {rate:.2f} "
            f"({a['fault_free_alarm_runs']} runs with a flag) |",
            f"| faulty runs flagged before the onset | {a['pre_onset_alarm_runs']} |",
            f"| faults detected with a steady flag (or a stream found missing) | "
            f"{100 * a['steady_share']:.1f} % |",
            f"| faults isolated to the right component | {100 * a['isolated_share']:.1f} % |",
            f"| median detection delay | {1e3 * a['median_delay_s']:.1f} ms |", '']
    out += sec.observability_sections(a)
    out += sec.thesis_sections(a)
    for var, rows in a['matrix'].items():
        for method in dict.fromkeys(r.method for r in RESIDUALS):   # every method, in order
            body = _md_matrix(rows, method)
            if not body:
                continue
            out += [f'## Detection matrix: {method} ({var} variant)', '',
                    '`✓` steady flag in at least half of the scenarios of the fault, `✓*` '
                    'detected but mostly a short peak, `-` not detected; the share of '
                    'scenarios detected.', '']
            out += body + ['']
    out += ['## Detection delay', '', '| fault | target | scenarios detected | median (ms) | '
            '90 % (ms) |', '|---|---|---|---|---|']
    for (kind, target), d in a['delays'].items():
        med = f'{1e3 * np.median(d):.1f}' if d else '-'
        p90 = f'{1e3 * np.percentile(d, 90):.1f}' if d else '-'
        out.append(f'| `{kind}` | `{target}` | {len(d)} | {med} | {p90} |')
    out += ['', '![detection delay](delays.png)', '', '## Isolation confusion matrix', '',
            'Rows: the component the fault belongs to; columns: the most frequent verdict '
            'after the onset (`none`: no verdict).', '']
    truths = sorted({t for t, _ in a['confusion']})
    verdicts = sorted({v for _, v in a['confusion']})
    out.append('| true component | ' + ' | '.join(f'`{v}`' for v in verdicts) + ' |')
    out.append('|---|' + '---|' * len(verdicts))
    for t in truths:
        out.append(f'| `{t}` | ' + ' | '.join(str(a['confusion'].get((t, v), '')) or ''
                                            for v in verdicts) + ' |')
    out.append('')
    out += sec.identification_section(a['runs'])
    out += sec.reactions_section(reactions)
    out += sec.wall_section(wall_projection(a['runs'], a['meta']))
    if a['errors']:
        out += ['## Failed scenarios', '']
        out += [f"- `{s.get('id')}`: {s.get('error') or s.get('status')}" for s in a['errors']]
    return '\n'.join(out).rstrip() + '\n'


def load_reactions(path: str | Path) -> dict:
    """The JSON written by ``fdi_reaction_benchmark --json PATH``."""
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as err:
        raise ReportError(f'{path}: cannot read the reactions: {err}') from err
    except json.JSONDecodeError as err:
        raise ReportError(f'{path}: not JSON: {err}') from err
    if not isinstance(doc, (dict, list)):
        raise ReportError(f'{path}: expected a JSON object or list, got {type(doc).__name__}')
    return doc if isinstance(doc, dict) else {'results': doc}


def write_report(campaign_dir: str | Path, out_dir: str | Path | None = None,
                 reactions: str | Path | None = None) -> Path:
    """Read a campaign folder, write report.md, report.html and the figures; returns report.md."""
    summaries = load_summaries(campaign_dir)
    meta = load_campaign_meta(campaign_dir)
    react = load_reactions(reactions) if reactions is not None else None
    a = analyse(summaries, meta)
    out = Path(out_dir) if out_dir is not None else Path(campaign_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = render_markdown(a, react)
    figs = {'delays.png': figure_delays(a), 'observability.png': figure_observability(a)}
    for name, data in figs.items():
        (out / name).write_bytes(data)
    (out / 'report.md').write_text(md)
    (out / 'report.html').write_text(render_html(md, figs))
    return out / 'report.md'


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``campaign_report``; 2 on bad input."""
    ap = argparse.ArgumentParser(prog='campaign_report', description=__doc__.splitlines()[0])
    ap.add_argument('campaign', help='campaign output folder (with summaries.jsonl)')
    ap.add_argument('--out', help='where to write the report (default: the campaign folder)')
    ap.add_argument('--reactions', help='JSON of fdi_reaction_benchmark --json PATH (fault '
                                        'management) to render in the report')
    args = ap.parse_args(argv)
    try:
        path = write_report(args.campaign, args.out, args.reactions)
    except ReportError as err:
        print(f'campaign_report: error: {err}', file=sys.stderr)
        return 2
    print(f'wrote {path} and {path.with_suffix(".html")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
