"""Campaign report: which method detects, isolates which fault, how fast, at what false-alarm rate.

Reads what a campaign wrote (``summaries.jsonl``, one JSON object per scenario, and
``campaign.json``, its runs' wall times; see :mod:`joint_fdi.evaluation.campaign.runner`) and writes
``report.md`` and ``report.html`` (figures embedded, viewable offline):

- the issue's targets, each with the figure achieved and met / not met: no false alarm in the
  fault-free runs; >= 95 % of the faults that change a measured signal beyond noise
  (:mod:`joint_fdi.evaluation.observability`) detected with a steady flag; >= 90 % of the
  detected ones isolated to the right component; median detection delay <= 20 ms; the faults
  no method can see listed with the physical reason; 500 scenarios x 3 s in < 3 min on 2 cores
  (:mod:`joint_fdi.evaluation.report.targets`);
- the faults no method can see, and the observable faults the FDI misses, each with its
  reason (evidence from the runs plus the physics,
  :mod:`joint_fdi.evaluation.report.explanations`);
- thesis Tables 5.2, 5.3 (full variant) and 6.3-6.5 (prototype variant) with our mark beside
  the thesis's in every cell and a reason for every cell where they differ
  (:mod:`joint_fdi.evaluation.thesis_reference`, :mod:`joint_fdi.evaluation.report.sections`);
- per variant and method the detection matrix (``✓`` a steady flag in at least half of the
  fault's scenarios, ``✓*`` detected but mostly a short peak only, ``-``; with the share of
  scenarios detected), the detection delay per fault, its distribution, the isolation
  confusion matrix;
- with plants drawn from the parameter envelope (the campaign's ``spread`` axis), their
  false-alarm and detection figures beside the nominal ones, which the rest of the report
  shows (:mod:`joint_fdi.evaluation.report.plant_axes`);
- fault identification (estimated against injected size and onset) where the summaries carry
  it, fault management (``--reactions`` JSON of ``fdi_reaction_benchmark``), the campaign's
  wall time;

and ``targets.json``: the target figures as numbers per group of runs, with the isolation to
the structural class and the wrong verdicts (:mod:`joint_fdi.evaluation.report.target_figures`).
"""
from __future__ import annotations

import argparse
from collections import Counter, defaultdict
import json
import math
from pathlib import Path
import sys

import numpy as np

from joint_fdi.core.signals import RESIDUALS
from joint_fdi.evaluation.detection_tables import NONE
from joint_fdi.evaluation.report import sections as sec
from joint_fdi.evaluation.report.explanation_texts import ExplanationsError
from joint_fdi.evaluation.report.html_page import figure_delays, figure_observability, render_html
from joint_fdi.evaluation.report.plant_axes import mismatch_section, split_plants
from joint_fdi.evaluation.report.scenario_summary import (
    delays, detected_steady, expected_component, false_flags, fault_key, isolated_right, mark_of,
    residual_class, variant,
)
from joint_fdi.evaluation.report.target_figures import figures as target_figures_of
from joint_fdi.evaluation.report.target_figures import target_figures
from joint_fdi.evaluation.report.targets import targets, wall_projection
from joint_msgs_py.cli import fail


class ReportError(ValueError):
    """The campaign output cannot be read (missing file, malformed summary line)."""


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


# ----------------------------------------------------------------------------- aggregation
def analyse(summaries: list[dict], meta: dict | None = None) -> dict:
    """Aggregate the summaries (and ``campaign.json``'s ``meta``) into the report's tables."""
    ok = [s for s in summaries if s.get('status', 'ok') == 'ok' and not s.get('error')]
    errors = [s for s in summaries if s not in ok]
    # the newest summary of a scenario counts (a resumed campaign may hold older lines)
    latest: dict[str, dict] = {}
    anon = []
    for s in ok:
        (latest.__setitem__(s['id'], s) if 'id' in s else anon.append(s))
    # the figures below are the nominal plants'; the spread ones go beside them
    ok, mismatched = split_plants(list(latest.values()) + anon)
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
            'targets': targets(runs_all, fault_free, meta or {}), 'meta': meta or {},
            'mismatched': mismatched}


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


def render_markdown(a: dict, reactions: dict | None = None, twins: dict | None = None) -> str:
    """The report as Markdown."""
    hours = a['fault_free_hours']
    rate = a['fault_free_alarm_runs'] / hours if hours else math.nan
    per_var = Counter(variant(s) for s in a['runs'])
    out = ['# FDI campaign report', '',
           f"{a['n_faulty']} fault scenarios ("
           + ', '.join(f'{n} {v} variant' for v, n in sorted(per_var.items())) + '), '
           f"{a['n_fault_free']} fault-free runs ({a['fault_free_hours'] * 60:.1f} simulated "
           f"minutes), {len(a['errors'])} failed.", '']
    out += sec.targets_section(a['targets'])
    out += mismatch_section(a['runs'] + a['fault_free'] + a.get('mismatched', []))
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
    from joint_fdi.core.isolation import braces
    out.append('| true component | ' + ' | '.join(f'`{braces(v)}`' for v in verdicts) + ' |')
    out.append('|---|' + '---|' * len(verdicts))
    for t in truths:
        out.append(f'| `{t}` | ' + ' | '.join(str(a['confusion'].get((t, v), '')) or ''
                                            for v in verdicts) + ' |')
    out.append('')
    out += _isolability_section(a)
    out += sec.twins_section(twins)
    out += sec.identification_section(a['runs'])
    out += sec.reactions_section(reactions)
    out += sec.wall_section(wall_projection(a['runs'], a['meta']))
    if a['errors']:
        out += ['## Failed scenarios', '']
        out += [f"- `{s.get('id')}`: {s.get('error') or s.get('status')}" for s in a['errors']]
    return '\n'.join(out).rstrip() + '\n'


def _isolability_section(a: dict) -> list[str]:
    """What the sensors allow beside the achieved isolation, per variant of the runs.

    The structural model's component matrix and ambiguity sets; to the component, to the
    class, wrong.
    """
    from joint_fdi.evaluation.isolability import VARIANT_INPUTS, matrix_markdown
    out = ['## Structural isolability beside the achieved', '',
           'From the declared diagnosis model (`fdi_isolability`; the sensor advice there). A '
           'verdict isolates to the *class* when its components hold the faulty one and none '
           'the structure tells it from; it is *wrong* when they do not hold it. Percentages of '
           'the detected observable faults.', '']
    runs = list(a['runs'])
    for var in sorted(a['matrix']):
        if var not in VARIANT_INPUTS:
            continue
        f = target_figures_of([s for s in runs if variant(s) == var])
        out += [f'### {var}', '',
                f"To the component {f['isolated_to_component_pct']} %, to the class "
                f"{f['isolated_to_class_pct']} %, wrong {f['wrong_verdict_pct']} %, too wide "
                f"{f['too_wide_verdict_pct']} %, no verdict {f['no_verdict_pct']} % "
                f"({f['detected']} detected observable faults). On the way to the verdict "
                f"held longest: a wrong set at some moment after the onset in "
                f"{f['wrong_at_a_moment_pct']} % of them, for a median "
                f"{f['wrong_moment_median_ms']} ms (at most {f['wrong_moment_max_ms']} ms).",
                '']
        out += matrix_markdown(var) + ['']
    return out


def _load_json(path: str | Path, what: str):
    """The JSON document at ``path`` (ReportError naming ``what`` if unreadable)."""
    try:
        return json.loads(Path(path).read_text())
    except OSError as err:
        raise ReportError(f'{path}: cannot read the {what}: {err}') from err
    except json.JSONDecodeError as err:
        raise ReportError(f'{path}: not JSON: {err}') from err


def load_reactions(path: str | Path) -> dict:
    """The JSON written by ``fdi_reaction_benchmark --json PATH``."""
    doc = _load_json(path, 'reactions')
    if not isinstance(doc, (dict, list)):
        raise ReportError(f'{path}: expected a JSON object or list, got {type(doc).__name__}')
    return doc if isinstance(doc, dict) else {'results': doc}


def load_twins(path: str | Path) -> dict:
    """The JSON written by ``campaign_twins SRC --out PATH``."""
    doc = _load_json(path, 'twins')
    if not isinstance(doc, dict) or not isinstance(doc.get('by_plant_axis'), dict) \
            or not isinstance(doc.get('pairs'), dict):
        raise ReportError(f'{path}: not the JSON of campaign_twins (no by_plant_axis / pairs)')
    return doc


def write_report(campaign_dir: str | Path, out_dir: str | Path | None = None,
                 reactions: str | Path | None = None, twins: str | Path | None = None) -> Path:
    """Read a campaign folder, write report.md, report.html and the figures; returns report.md."""
    summaries = load_summaries(campaign_dir)
    meta = load_campaign_meta(campaign_dir)
    react = load_reactions(reactions) if reactions is not None else None
    tw = load_twins(twins) if twins is not None else None
    a = analyse(summaries, meta)
    out = Path(out_dir) if out_dir is not None else Path(campaign_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = render_markdown(a, react, tw)
    figs = {'delays.png': figure_delays(a), 'observability.png': figure_observability(a)}
    for name, data in figs.items():
        (out / name).write_bytes(data)
    (out / 'report.md').write_text(md)
    (out / 'report.html').write_text(render_html(md, figs))
    tf = target_figures(list(a['runs']) + list(a['fault_free']) + list(a['mismatched']))
    (out / 'targets.json').write_text(json.dumps({
        'about': 'per group of runs (nominal: nominal plants and FDI; <plant axis>/<FDI model> '
                 'of the mismatch axis): false alarms, detection and isolation; isolation '
                 'percentages are of the detected observable faults (joint_fdi.evaluation.'
                 'report.target_figures)', 'groups': tf}, indent=1) + '\n')
    return out / 'report.md'


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``campaign_report``; 2 on bad input."""
    ap = argparse.ArgumentParser(prog='campaign_report', description=__doc__.splitlines()[0])
    ap.add_argument('campaign', help='campaign output folder (with summaries.jsonl)')
    ap.add_argument('--out', help='where to write the report (default: the campaign folder)')
    ap.add_argument('--reactions', help='JSON of fdi_reaction_benchmark --json PATH (fault '
                                        'management) to render in the report')
    ap.add_argument('--twins', help='JSON of campaign_twins (isolation at the fault\'s size) '
                                    'to render in the report')
    args = ap.parse_args(argv)
    try:
        path = write_report(args.campaign, args.out, args.reactions, args.twins)
    except (ReportError, ExplanationsError) as err:
        return fail('campaign_report', err)
    print(f'wrote {path} and {path.with_suffix(".html")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
