"""Campaign report: which method detects, isolates which fault, how fast, at what false-alarm rate.

Reads the summaries a campaign wrote (``summaries.jsonl``, one JSON object per scenario, see
:mod:`joint_fdi.campaign`) and writes ``report.md`` and ``report.html`` (figures embedded, viewable
offline):

- per method the detection matrix in the form of thesis Tables 5.2, 5.3, 6.3-6.5: per fault
  (kind and target) and residual ``✓`` (a steady flag in at least half of its scenarios),
  ``✓*`` (detected, but mostly a short peak only) or ``-``, with the share of scenarios detected;
- the detection delay (first flag of any residual after the onset) per fault: median and 90th
  percentile, and its distribution;
- false alarms per fault-free hour (any flag in a fault-free run, and flags before the onset in
  faulty runs);
- the isolation confusion matrix: the component a fault's kind and target point to against the
  verdict the FDI gave.
"""
from __future__ import annotations

import argparse
import base64
import io
import json
import math
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from joint_fdi.signals import METHODS, RESIDUALS

CURRENT_TARGETS = {'i1': 'current_sensor_1', 'i2': 'current_sensor_2', 'i3': 'current_sensor_3'}
SENSOR_TARGETS = {'q': 'link_encoder', 'theta_m': 'motor_encoder', 'tau_j': 'torque_sensor',
                  'u_dc': 'bus_voltage_sensor', **CURRENT_TARGETS}
ELECTRICAL = {'inverter_shutdown', 'switch_open', 'switch_closed', 'balanced_closed',
              'switch_short', 'balanced_short', 'switch_idle', 'phase_break', 'phase_short',
              'winding_short', 'side_current'}
MECHANICAL = {'gear_break', 'link_blocked', 'motor_blocked', 'friction_gain', 'torque_ripple',
              'bearing_wear', 'ratcheting'}
COMM_KINDS = {'msg_drop', 'msg_delay', 'msg_stale', 'msg_reorder', 'cable_break'}


class ReportError(ValueError):
    """The campaign output cannot be read (missing file, malformed summary line)."""


def expected_component(kind: str, target: str) -> str:
    """The component a fault of ``kind`` on ``target`` belongs to (the isolation's truth)."""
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


def _fault_key(s: dict) -> tuple[str, str] | None:
    fault = (s.get('scenario') or {}).get('fault')
    if not fault:
        return None
    return str(fault.get('kind')), str(fault.get('target'))


STEADY, PEAK = '✓', '✓*'


def _residual_class(s: dict, name: str) -> str:
    """'steady', 'peak' or 'none' of one residual in one scenario summary."""
    mark = ((s.get('residuals') or {}).get(name) or {}).get('class')
    return {STEADY: 'steady', PEAK: 'peak'}.get(mark, 'none')


def _delays(s: dict) -> list[float]:
    """Delays (s) from the onset to each residual's first flag after it."""
    return [float(e['delay_s']) for e in (s.get('residuals') or {}).values()
            if e.get('delay_s') is not None]


def _comm_seen(s: dict) -> bool:
    """The communication checks saw the fault (a stream missing in most samples after it)."""
    return any(float(v) >= 0.5 for v in (s.get('comm_after') or {}).values())


def _false_flags(s: dict) -> int:
    ff = s.get('false_flags') or {}
    return int(ff.get('count', 0) if isinstance(ff, dict) else ff)


def analyse(summaries: list[dict]) -> dict:
    """Aggregate the summaries into the report's tables (plain dicts and lists)."""
    ok = [s for s in summaries if s.get('status', 'ok') == 'ok' and not s.get('error')]
    errors = [s for s in summaries if s not in ok]
    faulty = defaultdict(list)
    fault_free = []
    for s in ok:
        key = _fault_key(s)
        (fault_free.append(s) if key is None else faulty[key].append(s))
    matrix = {}
    delays = {}
    confusion = Counter()
    detected_steady = 0
    isolated = 0
    for key, runs in sorted(faulty.items()):
        row = {}
        for res in RESIDUALS:
            classes = [_residual_class(s, res.name) for s in runs]
            n = len(classes)
            steady = sum(c == 'steady' for c in classes)
            seen = sum(c in ('steady', 'peak') for c in classes)
            mark = '✓' if steady * 2 >= n and steady else ('✓*' if seen * 2 >= n and seen
                                                           else '-')
            row[res.name] = {'mark': mark, 'detected_share': seen / n if n else 0.0}
        matrix[key] = row
        d = []
        for s in runs:
            first = _delays(s)
            if first:
                d.append(min(first))
            if any(_residual_class(s, r.name) == 'steady' for r in RESIDUALS) or _comm_seen(s):
                detected_steady += 1
            truth = expected_component(*key)
            verdict = s.get('verdict') or ''
            confusion[(truth, verdict or 'none')] += 1
            isolated += verdict == truth
        delays[key] = d
    ff_hours = sum(float(s['scenario']['duration_s']) for s in fault_free) / 3600.0
    ff_alarms = sum(1 for s in fault_free if _false_flags(s))
    pre_onset = sum(_false_flags(s) > 0 for runs in faulty.values() for s in runs)
    n_faulty = sum(len(v) for v in faulty.values())
    all_delays = [x for v in delays.values() for x in v]
    return {'matrix': matrix, 'delays': delays, 'confusion': confusion, 'errors': errors,
            'n_faulty': n_faulty, 'n_fault_free': len(fault_free), 'fault_free_hours': ff_hours,
            'fault_free_alarm_runs': ff_alarms, 'pre_onset_alarm_runs': pre_onset,
            'steady_share': detected_steady / n_faulty if n_faulty else math.nan,
            'isolated_share': isolated / n_faulty if n_faulty else math.nan,
            'median_delay_s': float(np.median(all_delays)) if all_delays else math.nan}


def _md_matrix(a: dict, method: str) -> list[str]:
    names = [r.name for r in RESIDUALS if r.method == method]
    lines = ['| fault | target | ' + ' | '.join(f'`{n}`' for n in names) + ' |',
             '|---|---|' + '---|' * len(names)]
    for (kind, target), row in a['matrix'].items():
        cells = [f"{row[n]['mark']} {100 * row[n]['detected_share']:.0f} %"
                 if row[n]['mark'] != '-' else '-' for n in names]
        lines.append(f'| `{kind}` | `{target}` | ' + ' | '.join(cells) + ' |')
    return lines


def _figure_delays(a: dict) -> bytes:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    d = [x * 1e3 for v in a['delays'].values() for x in v]
    fig, ax = plt.subplots(figsize=(6, 3))
    if d:
        ax.hist(d, bins=min(40, max(5, len(d) // 3)), color='C0')
    ax.set_xlabel('detection delay (ms)')
    ax.set_ylabel('scenarios')
    ax.set_title('first flag of any residual after the fault onset', fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=90)
    plt.close(fig)
    return buf.getvalue()


def render_markdown(a: dict) -> str:
    """The report as Markdown."""
    hours = a['fault_free_hours']
    rate = a['fault_free_alarm_runs'] / hours if hours else math.nan
    out = ['# FDI campaign report', '',
           f"{a['n_faulty']} fault scenarios, {a['n_fault_free']} fault-free runs "
           f"({a['fault_free_hours'] * 60:.1f} simulated minutes), {len(a['errors'])} failed.",
           '',
           '| figure | achieved |', '|---|---|',
           f"| false alarms per fault-free hour | {rate:.2f} "
           f"({a['fault_free_alarm_runs']} runs with a flag) |",
           f"| faulty runs flagged before the onset | {a['pre_onset_alarm_runs']} |",
           f"| faults detected with a steady flag (or a stream found missing) | "
           f"{100 * a['steady_share']:.1f} % |",
           f"| faults isolated to the right component | {100 * a['isolated_share']:.1f} % |",
           f"| median detection delay | {1e3 * a['median_delay_s']:.1f} ms |", '']
    for method in METHODS:
        out += [f'## Detection matrix: {method}', '',
                '`✓` steady flag in at least half of the scenarios of the fault, `✓*` detected '
                'but mostly a short peak, `-` not detected; the share of scenarios detected.', '']
        out += _md_matrix(a, method) + ['']
    out += ['## Detection delay', '', '| fault | target | scenarios detected | median (ms) | '
            '90 % (ms) |', '|---|---|---|---|---|']
    for (kind, target), d in a['delays'].items():
        n = len(d)
        med = f'{1e3 * np.median(d):.1f}' if d else '-'
        p90 = f'{1e3 * np.percentile(d, 90):.1f}' if d else '-'
        out.append(f'| `{kind}` | `{target}` | {n} | {med} | {p90} |')
    out += ['', '![detection delay](delays.png)', '', '## Isolation confusion matrix', '']
    truths = sorted({t for t, _ in a['confusion']})
    verdicts = sorted({v for _, v in a['confusion']})
    out.append('| true component | ' + ' | '.join(f'`{v}`' for v in verdicts) + ' |')
    out.append('|---|' + '---|' * len(verdicts))
    for t in truths:
        out.append(f'| `{t}` | ' + ' | '.join(str(a['confusion'].get((t, v), '')) or ''
                                            for v in verdicts) + ' |')
    if a['errors']:
        out += ['', '## Failed scenarios', '']
        out += [f"- `{s.get('id')}`: {s.get('error') or s.get('status')}" for s in a['errors']]
    return '\n'.join(out) + '\n'


def render_html(markdown: str, figures: dict[str, bytes]) -> str:
    """A self-contained HTML page of the Markdown report (tables, figures inline)."""
    import html
    body = []
    table: list[list[str]] = []

    def flush_table():
        if not table:
            return
        rows = [r for r in table if not set(''.join(r)) <= set('-|: ')]
        body.append('<table>' + ''.join(
            '<tr>' + ''.join(f'<{"th" if i == 0 else "td"}>{html.escape(c.strip(" `"))}'
                             f'</{"th" if i == 0 else "td"}>' for c in r) + '</tr>'
            for i, r in enumerate(rows)) + '</table>')
        table.clear()

    for line in markdown.splitlines():
        if line.startswith('|'):
            table.append(line.strip('|').split('|'))
            continue
        flush_table()
        if line.startswith('!['):
            name = line[line.index('(') + 1:line.index(')')]
            data = base64.b64encode(figures.get(name, b'')).decode()
            body.append(f'<img alt="{html.escape(name)}" src="data:image/png;base64,{data}">')
        elif line.startswith('#'):
            level = len(line) - len(line.lstrip('#'))
            body.append(f'<h{level}>{html.escape(line.lstrip("# "))}</h{level}>')
        elif line.startswith('- '):
            body.append(f'<p>&bull; {html.escape(line[2:])}</p>')
        elif line.strip():
            body.append(f'<p>{html.escape(line)}</p>')
    flush_table()
    style = ('body{font-family:sans-serif;max-width:1400px;margin:auto}table{border-collapse:'
             'collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 5px}')
    return (f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>FDI campaign report'
            f'</title><style>{style}</style></head><body>{"".join(body)}</body></html>\n')


def write_report(campaign_dir: str | Path, out_dir: str | Path | None = None) -> Path:
    """Read a campaign folder, write report.md, report.html and delays.png; returns report.md."""
    summaries = load_summaries(campaign_dir)
    a = analyse(summaries)
    out = Path(out_dir) if out_dir is not None else Path(campaign_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = render_markdown(a)
    fig = _figure_delays(a)
    (out / 'delays.png').write_bytes(fig)
    (out / 'report.md').write_text(md)
    (out / 'report.html').write_text(render_html(md, {'delays.png': fig}))
    return out / 'report.md'


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``campaign_report``; 2 on bad input."""
    ap = argparse.ArgumentParser(prog='campaign_report', description=__doc__.splitlines()[0])
    ap.add_argument('campaign', help='campaign output folder (with summaries.jsonl)')
    ap.add_argument('--out', help='where to write the report (default: the campaign folder)')
    args = ap.parse_args(argv)
    try:
        path = write_report(args.campaign, args.out)
    except ReportError as err:
        print(f'campaign_report: error: {err}', file=sys.stderr)
        return 2
    print(f'wrote {path} and {path.with_suffix(".html")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
