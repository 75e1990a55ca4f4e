"""Sections of the campaign report beyond the detection matrices.

The report is :mod:`joint_fdi.evaluation.report.document`; these are its sections:

- the issue's targets (achieved, met / not met);
- the faults no method can see and the observable faults the FDI misses, with reasons;
- thesis Tables 5.2, 5.3, 6.3-6.5 beside ours, every differing cell with its reason;
- fault identification, fault management (``fdi_reaction_benchmark`` JSON), wall time.

Every function returns Markdown lines; none of them runs a simulation.
"""
from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Sequence
import math

import numpy as np

from joint_fdi.core.signals import RESIDUAL_NAMES
from joint_fdi.evaluation.detection_tables import NONE
from joint_fdi.evaluation.fault_cases import PROTOTYPE_ROWS
from joint_fdi.evaluation.report import explanations as explain
from joint_fdi.evaluation.report.scenario_summary import (
    detected_as_asked, fault_key, lasting_change, magnitude, mark_of, observable,
    structurally_detectable, variant,
)
from joint_fdi.evaluation.thesis_reference import (
    ALTERNATIVES, INTERPRETED, SIMULATED_KEYS, TABLES, ThesisTable, compare, row_name,
)


def cell(text: str) -> str:
    """Text for a Markdown table cell (``|`` escaped)."""
    return str(text).replace('|', '\\|')


def _fmt_mag(m) -> str:
    return '-' if m is None else f'{m:g}' if isinstance(m, (int, float)) else str(m)


def _met(m) -> str:
    return {True: 'met', False: '**not met**', None: 'no data'}[m]


def targets_section(targets: Sequence[dict]) -> list[str]:
    """The targets table."""
    out = ['## Targets', '', '| target | required | achieved | |', '|---|---|---|---|']
    for t in targets:
        note = f" ({t['note']})" if t.get('note') else ''
        out.append(f"| {t['name']} | {t['target']} | {t['achieved']}{note} | "
                   f"{_met(t['met'])} |")
    return out + ['', 'A fault is *observable* when it moves a measured signal (q, theta_m, '
                  'tau_J, the line currents, i_q, U_dc) by more than 5 x its noise / '
                  'resolution level against the same run without the fault (same seed), or '
                  'changes what the communication checks see, and it is structurally '
                  'detectable with the variant\'s signals (section "Structural '
                  'detectability"); a change that lasts asks for a steady flag, a transient '
                  'one (a single-sample peak) for at least a short peak.', '']


# ----------------------------------------------------------------------------- observability
def _groups(runs: Sequence[dict]) -> dict[tuple, list]:
    g: dict[tuple, list] = defaultdict(list)
    for s in runs:
        g[(variant(s),) + fault_key(s) + (magnitude(s),)].append(s)
    return g


def _structural_reason(var: str, kind: str, target: str) -> str:
    from joint_fdi.evaluation.campaign.scenarios import VARIANTS
    from joint_fdi.evaluation.structural_model import fault_equations, known_signals
    known = ', '.join(known_signals(VARIANTS[var]))
    eqs = ', '.join(f'`{e}`' for e in fault_equations(kind, target) or ())
    return (f'structure: not detectable at any size with the {var} signals ({known}): the '
            f'fault enters {eqs}, outside the over-determined part of the model (every signal '
            'stays consistent with it for some value of the unknowns).')


def structural_section(runs: Sequence[dict]) -> list[str]:
    """What the structural model allows per variant (faultdiagnosistoolbox), and the runs."""
    from joint_fdi.evaluation.campaign.scenarios import VARIANTS
    from joint_fdi.evaluation.structural_model import (
        analyse, fault_equations, known_signals, redundancy,
    )
    groups: list[tuple] = []
    seen = sorted({(s.get('scenario') or {}).get('variant', 'full') for s in runs} & set(VARIANTS))
    if not seen:
        return []
    out = ['## Structural detectability', '',
           'The diagnosis model of the joint as structure (`joint_fdi.evaluation.'
           'structural_model`: mechanics, motor, inverter, bus, the drive\'s ADCs, its i_q and '
           'torque control, the sensors), analysed with the Linkoping Fault Diagnosis Toolbox '
           '(`faultdiagnosistoolbox`, Dulmage-Mendelsohn decomposition with mixed causality). '
           'A fault is detectable only where one of its equations lies in the over-determined '
           'part. Faults that are not count as not observable in the figures above, whatever '
           'the signals did; a run flagged all the same was flagged by a range check or where '
           'the model stops holding (e.g. a current beyond the sensors\' range), and is listed '
           'here, not counted.', '',
           '| variant | known signals | redundancy | catalogue faults not detectable | runs '
           '| of them flagged |', '|---|---|---|---|---|---|']
    for var in seen:
        known = tuple(sorted(known_signals(VARIANTS[var])))
        st = analyse(known)
        und = st.undetectable()
        rs = [s for s in runs if (s.get('scenario') or {}).get('variant', 'full') == var
              and structurally_detectable(s) is False]
        flagged = sum(detected_as_asked(s) for s in rs)
        out.append(f"| {var} | {', '.join(known_signals(VARIANTS[var]))} | "
                   f"{redundancy(known)} | {len(und)} of {len(st.faults)} | {len(rs)} | "
                   f"{flagged} |")
        by_eq: dict[tuple, list] = defaultdict(list)
        for k, t in und:
            by_eq[fault_equations(k, t)].append((k, t))
        groups.extend((var, eqs, fs) for eqs, fs in by_eq.items())
    if groups:
        out += ['', '| variant | faults not detectable | their equations | why |',
                '|---|---|---|---|']
        for var, eqs, fs in groups:
            on: dict[str, list] = defaultdict(list)
            for k, t in fs:
                on[k].append(t)
            names = ', '.join(f"`{k}` ({' '.join(ts)})" for k, ts in on.items())
            why = (explain.fixed_reason('unobservable', fs[0], var)
                   or _structural_reason(var, *fs[0]))
            out.append(f"| {var} | {names} | {', '.join(f'`{e}`' for e in eqs)} | "
                       f"{cell(why)} |")
    return out + ['']


def observability_sections(a: dict) -> list[str]:
    """Unobservable faults and observable-but-undetected faults, with reasons."""
    runs = [s for s in a['runs'] if observable(s) is not None]
    if not runs:
        return ['## Observability', '', 'The summaries carry no observability (a campaign '
                'run before the fault-free twins were recorded): rerun the campaign.', '']
    ctx = explain.physics_context((a.get('meta') or {}).get('levels'))
    out = structural_section(a['runs'] + a.get('mismatched', []))
    out += ['## Faults no method can see', '',
           'Fault runs whose measured signals stayed within 5 noise levels of the fault-free '
           'twin (and whose messages arrived as without the fault), and fault runs that are '
           'not structurally detectable with their variant\'s signals (see above): no method '
           'can detect them from these signals.', '',
           '| variant | fault | target | magnitude | runs | largest change | reason |',
           '|---|---|---|---|---|---|---|']
    unobs = 0
    for (var, kind, target, mag), rs in sorted(_groups(runs).items(), key=str):
        bad = [s for s in rs if not observable(s)]
        if not bad:
            continue
        unobs += len(bad)
        ev = explain.evidence(bad, ())
        s = ev['strongest']
        big = (f"`{s}` {explain.format_or_dash(ev['signal'].get(s, (None, None))[1], '.2g')} x"
               if s else '-')
        why = explain.unobservable_reason((kind, target), ev, ctx, var)
        if structurally_detectable(bad[0]) is False:
            why = f'{_structural_reason(var, kind, target)} {why}'.strip()
        out.append(f'| {var} | `{kind}` | `{target}` | {_fmt_mag(mag)} | {len(bad)}/{len(rs)} '
                   f'| {big} | {cell(why)} |')
    if not unobs:
        out.append('| - | none | | | | | |')
    out += ['', '## Observable faults the FDI misses', '',
            'Fault runs that are observable but were not detected as asked (no steady flag '
            'where the change lasts, no flag at all where it is transient), with the evidence '
            'and the physics.', '',
            '| variant | fault | target | magnitude | missed | largest change | closest '
            'residual (max \\|r\\|/thr) | reason |', '|---|---|---|---|---|---|---|---|']
    missed = 0
    for (var, kind, target, mag), rs in sorted(_groups(runs).items(), key=str):
        bad = [s for s in rs if observable(s) and not detected_as_asked(s)]
        if not bad:
            continue
        missed += len(bad)
        ev = explain.evidence(bad, RESIDUAL_NAMES)
        best = _closest(bad)
        s = ev['strongest']
        big = (f"`{s}` {explain.format_or_dash(ev['signal'].get(s, (None, None))[1], '.3g')} x"
               if s else 'comm')
        why = explain.undetected_reason((kind, target), ev, ctx, var)
        trans = '' if all(lasting_change(x) for x in bad) else ' (transient change)'
        out.append(f'| {var} | `{kind}` | `{target}` | {_fmt_mag(mag)} | {len(bad)}/{len(rs)}'
                   f'{trans} | {big} | {best} | '
                   f'{cell(why)} |')
    if not missed:
        out.append('| - | none | | | | | | |')
    return out + ['', '![observability against detection](observability.png)', '']


def _closest(runs: Sequence[dict]) -> str:
    """The residual that came closest to its threshold (median over the runs of its peak)."""
    per: dict[str, list] = defaultdict(list)
    for s in runs:
        for name, v in (s.get('peak_ratio') or {}).items():
            if v and v[0] is not None:
                per[name].append(v[0])
    if not per:
        return '-'
    name, vals = max(per.items(), key=lambda kv: float(np.median(kv[1])))
    return f'`{name}` {float(np.median(vals)):.2f}'


# ----------------------------------------------------------------------------- thesis tables
def _table_rows(table: ThesisTable, faults: dict[tuple, list]) -> list[tuple]:
    """``(thesis row name, our key, runs, thesis marks, note)`` in the thesis's order."""
    rows = []
    if table.number.startswith('6'):
        for label, key, *_ in PROTOTYPE_ROWS:
            note = ''
            use = key if key in faults else next((k for k in ALTERNATIVES.get(key, ())
                                                  if k in faults), None)
            if use is None:
                continue
            if use != key:
                note = f'ran as `{use[0]}` (in the sensor, fed back to the controller)'
            rows.append((label, use, faults[use], table.marks[key], note))
        return rows
    order = {k: i for i, k in enumerate(SIMULATED_KEYS)}
    for key in sorted(faults, key=lambda k: (order.get(k, order.get((k[0], '*'), 1e9)), k)):
        marks = table.thesis_mark(key)
        if marks is not None:
            rows.append((row_name(key), key, faults[key], marks, ''))
    return rows


def thesis_table_section(table: ThesisTable, faults: dict[tuple, list], ctx: dict) -> list[str]:
    """One thesis table beside ours: cells ``ours / thesis``, reasons for every difference."""
    rows = _table_rows(table, faults)
    if not rows:
        return []
    cols = [c for c, _ in table.columns]
    out = [f'### Thesis Table {table.number}: {table.title}', '',
           f'Our {table.variant}-variant runs; columns: the thesis\'s ('
           + ', '.join(f'{c} = ' + ' / '.join(f'`{r}`' for r in table.residuals(c))
                       for c in cols) + '). Cell: ours / thesis; **bold**: they differ '
           '(reasons below).' + (' The thesis lists detected faults only (no ✓*): ours '
                                  '✓ or ✓* against its ✓ agrees.' if table.binary else ''),
           '', '| thesis fault | ours | runs | ' + ' | '.join(cols) + ' |',
           '|---|---|---|' + '---|' * len(cols)]
    cells_out: list[tuple] = []          # (row label, key, column, ours, thesis, evidence, why)
    counts: dict[str, int] = defaultdict(int)
    interp = INTERPRETED.get(table.number, set())
    for label, key, runs, marks, note in rows:
        cells = []
        for c in cols:
            names = table.residuals(c)
            cls = [explain.column_class(s, names) for s in runs]
            ours = 'n/a' if all(x == 'n/a' for x in cls) else mark_of(cls)[0]
            thesis = marks[c]
            status = compare(ours if ours != 'n/a' else NONE, thesis, table.binary)
            counts[status] += 1
            star = '†' if (key, c) in interp else ''
            cell = f'{ours} / {thesis}{star}'
            if status != 'agree':
                cell = f'**{cell}**'
                ev = explain.evidence(runs, names)
                text, why = explain.cell_reasons(table.number, c, key, status, ev, ctx)
                cells_out.append((label, key, c, ours, thesis, text, why))
            cells.append(cell)
        lead = f'{label}' + (f' ({note})' if note else '')
        out.append(f'| {lead} | `{key[0]} {key[1]}` | {len(runs)} | ' + ' | '.join(cells) + ' |')
    n = sum(counts.values())
    out += ['', f"{counts['agree']} of {n} cells agree; {counts['ours_detects']} ours detects "
            f"where the thesis did not, {counts['ours_misses']} ours misses what the thesis "
            f"detected, {counts['partial']} both detect but one only as a short peak."
            + (' † the thesis\'s wording interpreted (see joint_fdi.evaluation.thesis_reference).'
               if interp else ''), '']
    # a curated reason that several cells share is written once, below, and cited as [k]
    uses = Counter(w for *_, why in cells_out for w in why)
    legend = {w: i + 1 for i, w in enumerate(w for w in dict.fromkeys(
        w for *_, why in cells_out for w in why) if uses[w] > 1)}
    for label, key, c, ours, thesis, text, why in cells_out:
        refs = ''.join(f' [{legend[w]}]' for w in why if w in legend)
        inline = ' '.join(w for w in why if w not in legend)
        out.append(f'- {label} (`{key[0]} {key[1]}`), {c}: ours {ours} / thesis {thesis} -- '
                   f'{text}{refs}' + (f' {inline}' if inline else ''))
    if legend:
        out += ['', f'Reasons shared by several cells of Table {table.number}:', '']
        out += [f'{k}. {w}' for w, k in legend.items()]
    return out + ['']


def thesis_sections(a: dict) -> list[str]:
    """Every thesis table for which the campaign has runs of the right variant."""
    ctx = explain.physics_context((a.get('meta') or {}).get('levels'))
    by_var: dict[str, dict] = defaultdict(lambda: defaultdict(list))
    for s in a['runs']:
        by_var[variant(s)][fault_key(s)].append(s)
    body = []
    for table in TABLES:
        body += thesis_table_section(table, by_var.get(table.variant, {}), ctx)
    if not body:
        return []
    return ['## Thesis tables beside ours', '',
            'Ours: the campaign\'s mark over all runs of the fault (every magnitude, onset, '
            'seed, load): `✓` a steady flag in at least half of them, `✓*` detected in at '
            'least half but mostly a short peak, `-` otherwise, `n/a` not evaluated on these '
            'signals. Thesis: its table, transcribed in joint_fdi.evaluation.thesis_reference. '
            'Each reason gives the evidence of our runs, then the physical cause where it is '
            'known.', ''] \
        + body


# ----------------------------------------------------------------------------- the rest
def _num(x) -> str:
    if isinstance(x, bool) or x is None:
        return str(x)
    if isinstance(x, (int, float)):
        return f'{x:.4g}' if math.isfinite(x) else str(x)
    return str(x)


def _ms(x) -> str:
    return '-' if not isinstance(x, (int, float)) else f'{1e3 * x:.0f}'


def _estimate_text(est: dict) -> str:
    """'target: class size unit' of an identification estimate."""
    size = '' if est.get('size') is None else f" {_num(est['size'])}"
    unit = est.get('size_unit') or ''
    size += f' {unit}' if size and unit not in ('', '-') else ''
    bound = ' (lower bound)' if est.get('bound') == 'lower' else ''
    return f"{est.get('target') or est.get('component')}: {est.get('fault_class')}{size}{bound}"


def identification_section(runs: Sequence[dict]) -> list[str]:
    """Estimated against injected class, target, size and onset, where the summaries carry it.

    The summaries' ``identification`` entry
    (:func:`joint_fdi.evaluation.campaign.records.summarize_identification`: ``estimate`` -- the
    FaultEstimate --, ``truth``, ``onset_error_s``, ``size_error_rel``, ``class_match``,
    ``target_match``); an entry of another layout as its flattened fields.
    """
    ident = [(s, s['identification']) for s in runs if isinstance(s.get('identification'), dict)]
    if not ident:
        return []
    out = ['## Fault identification', '',
           'What the identification (onset, class and size from the FDI\'s own '
           'view) estimated, beside the injected fault. Size error: relative to the fault\'s '
           'deviation from healthy; software faults of the prototype are scored as the sensor '
           'fault they imitate.', '']
    scored = [(s, d) for s, d in ident if 'estimate' in d or 'truth' in d]
    other = [(s, d) for s, d in ident if (s, d) not in scored]
    failed = sum('error' in d for _, d in other)
    if scored:
        cm = [d.get('class_match') for _, d in scored if d.get('class_match') is not None]
        tm = [d.get('target_match') for _, d in scored if d.get('target_match') is not None]
        oe = [abs(d['onset_error_s']) for _, d in scored
              if isinstance(d.get('onset_error_s'), (int, float))]
        se = [abs(d['size_error_rel']) for _, d in scored
              if isinstance(d.get('size_error_rel'), (int, float))]
        none = sum(d.get('estimate') is None for _, d in scored)
        out += [f'{len(scored)} runs: no estimate in {none}; class right in '
                f'{sum(map(bool, cm))} of {len(cm)} with a known class; target exact in '
                f'{tm.count("exact")}, ambiguous (among equally good alternatives) in '
                f'{tm.count("ambiguous")}, wrong in {tm.count("wrong")}; median |onset error| '
                f'{_ms(float(np.median(oe))) if oe else "-"} ms; median |size error| '
                + (f'{100 * float(np.median(se)):.1f} %' if se else '-') + '.', '',
                'Per fault case (all onsets, seeds and loads together): the runs, how many got '
                'an estimate, the most frequent estimate, the shares with the right class and '
                'the exact target, the median |size error| and |onset error|; each run is in '
                '`summaries.jsonl` (`identification`).', '',
                '| fault | target | variant | magnitude | runs | estimated | most frequent '
                'estimate | class right | target exact | median \\|size error\\| | '
                'median \\|onset error\\| (ms) |',
                '|---|---|---|---|---|---|---|---|---|---|---|']
        groups: dict = {}
        for s, d in scored:
            kind, target = fault_key(s) or ('fault_free', '-')
            groups.setdefault((kind, target, variant(s), str(magnitude(s))), []).append((s, d))
        for (kind, target, var, _m), items in sorted(groups.items()):
            ests = [d.get('estimate') for _, d in items if d.get('estimate')]
            texts = Counter(_estimate_text(e) for e in ests)
            top = texts.most_common(1)[0][0] if texts else '-'
            cls = [d.get('class_match') for _, d in items if d.get('class_match') is not None]
            tgt = [d.get('target_match') for _, d in items if d.get('target_match') is not None]
            ser = [abs(d['size_error_rel']) for _, d in items
                   if isinstance(d.get('size_error_rel'), (int, float))]
            oer = [abs(d['onset_error_s']) for _, d in items
                   if isinstance(d.get('onset_error_s'), (int, float))]
            exact = tgt.count('exact')
            out.append(
                f"| `{kind}` | `{target}` | {var} | {_fmt_mag(magnitude(items[0][0]))} | "
                f"{len(items)} | {len(ests)} | {cell(top)} | "
                f"{f'{sum(map(bool, cls))}/{len(cls)}' if cls else '-'} | "
                f"{f'{exact}/{len(tgt)}' if tgt else '-'} | "
                f"{f'{100 * float(np.median(ser)):.1f} %' if ser else '-'} | "
                f"{_ms(float(np.median(oer))) if oer else '-'} |")
        out.append('')
    if other and len(other) > failed:
        out += ['| fault | target | variant | fields |', '|---|---|---|---|']
        for s, d in other:
            if 'error' in d:
                continue
            kind, target = fault_key(s) or ('fault_free', '-')
            flat = _flatten(d, limit=0)
            out.append(f'| `{kind}` | `{target}` | {variant(s)} | '
                       + cell(', '.join(f'{k} = {_num(v)}' for k, v in flat.items()
                                        if not isinstance(v, (dict, list)))) + ' |')
        out.append('')
    if failed:
        out += [f'{failed} identification(s) failed (their `error` is in the summaries).', '']
    return out


def _flatten(d, prefix: str = '', limit: int = 60) -> dict:
    """Nested mappings as ``a.b`` keys.

    Lists and mappings of up to ``limit`` characters of text are kept whole.
    """
    out = {}
    for k, v in (d.items() if isinstance(d, dict) else enumerate(d)):
        name = f'{prefix}{k}'
        if isinstance(v, dict) or (isinstance(v, list) and v and len(str(v)) > limit):
            out.update(_flatten(v, name + '.', limit))
        else:
            out[name] = v
    return out


def reactions_section(doc: dict | None) -> list[str]:
    """The fault-management benchmark (``fdi_reaction_benchmark --json``).

    Its rows (``fault``, ``trajectory``, figures without (``off``) and with (``on``) the
    reaction) as the benchmark's own table (:func:`joint_fdi.evaluation.closed_loop.markdown`);
    a JSON of another layout as a table of its rows' flattened scalar fields; the rest (policy,
    wall time) as field / value.
    """
    if doc is None:
        return []
    out = ['## Fault management', '', 'From `fdi_reaction_benchmark --json`: each fault '
           'without (off) and with (on) the fault reaction, on the plant\'s true signals.', '']
    rows_key = next((k for k in ('rows', 'results', 'reactions', 'scenarios')
                     if isinstance(doc.get(k), list)
                     and all(isinstance(r, dict) for r in doc[k])), None)
    rows = doc.get(rows_key) if rows_key else None
    table = None
    if rows:
        try:
            from joint_fdi.evaluation.closed_loop import markdown as bench_markdown
            table = bench_markdown({'rows': rows}).splitlines()
        except (ImportError, KeyError, TypeError, ValueError):
            table = None
        if table is None:
            flat_rows = [{k: v for k, v in _flatten(r, limit=0).items()
                          if not isinstance(v, (dict, list))} for r in rows]
            cols: list[str] = []
            for r in flat_rows:
                cols += [k for k in r if k not in cols]
            table = ['| ' + ' | '.join(cols) + ' |', '|' + '---|' * len(cols)]
            table += ['| ' + ' | '.join(_num(r.get(c, '')) for c in cols) + ' |'
                      for r in flat_rows]
        out += table + ['']
    flat = _flatten({k: v for k, v in doc.items() if k != rows_key}, limit=60)
    if flat:
        out += ['| field | value |', '|---|---|']
        out += [f'| {k} | {_num(v)} |' for k, v in flat.items()]
        out.append('')
    return out


def wall_section(w: dict) -> list[str]:
    """The campaign's runs (campaign.json) and the projection to the wall-time target."""
    out = ['## Campaign wall time', '']
    runs = w.get('runs') or []
    if runs:
        out += ['| started (UTC) | scenarios | run | already done | failed | jobs | wall (s) | '
                'scenarios/s | worker s per scenario | CPU (s) | load avg (start / end) |',
                '|---|---|---|---|---|---|---|---|---|---|---|']
        for r in runs:
            n = r.get('n_run') or 0
            wall = float(r.get('wall_s') or 0.0)
            rate = f'{n / wall:.2f}' if n and wall else '-'
            per = f"{float(r.get('worker_s_run', 0.0)) / n:.2f}" if n else '-'
            la = r.get('load_avg_start'), r.get('load_avg_end')
            load = ' / '.join('-' if x is None else f'{x[0]:.1f}' for x in la)
            out.append(f"| {r.get('started_utc', '-')} | {r.get('n_scenarios', '-')} | {n} | "
                       f"{r.get('n_already_done', '-')} | {r.get('n_failed', '-')} | "
                       f"{r.get('jobs') or r.get('scheduler')} | {wall:.1f} | {rate} | {per} | "
                       f"{_num(r.get('cpu_s', '-'))} | {load} |")
        out.append('')
    else:
        out += ['No campaign.json (a campaign run before it was recorded).', '']
    if 'mean_cpu_s' in w:
        out += [f"Projection: 500 scenarios x 3 s = 500 x {w['mean_cpu_s']:.2f} s (mean CPU time "
                f"of the {w['n_cpu']} 3 s runs here: simulation, fault-free twin, FDI, record) / "
                f"2 cores = {w['projected_s']:.0f} s (target < 180 s). From their wall time "
                f"(mean {w['mean_worker_s']:.2f} s, which on a shared machine includes waiting "
                f"for the CPU): {w['projected_wall_s']:.0f} s. The load average shows how much "
                'of the machine the campaign had.', '']
    elif 'projected_s' in w:
        out += [f"Projection: 500 scenarios x 3 s = 500 x {w['mean_worker_s']:.2f} s (mean "
                f"worker wall time of the {w['n_worker']} 3 s runs here) / 2 workers = "
                f"{w['projected_s']:.0f} s (target < 180 s).", '']
    return out


def twins_section(doc: dict | None) -> list[str]:
    """Isolation at the fault's size: the counterfactual twins of ``campaign_twins``.

    Per plant axis the class figure beside the class figure at the fault's size, and per pair
    (faulty component / extra member) how many extra members had a twin and how many of those
    the FDI's residuals could not tell from the fault (:mod:`joint_fdi.evaluation.twins`).
    """
    if doc is None:
        return []
    out = ['## Isolation at the fault\'s size (counterfactual twins)', '',
           'From `campaign_twins`: for each too-wide verdict of the nominal FDI and each member '
           'beside the faulty component that the structure tells it from, the same run with a '
           'fault of that member reproducing what the fault did to the signal the two share '
           '(the twin, closed loop, same noise). A twin is *indistinguishable* when no residual '
           'differs from the fault\'s by a threshold (each run in its own thresholds) for more '
           f"than half the window after the onset (limit {_num(doc.get('limit', ''))}). "
           'Members without a twin construction never count so. A run with *any* extra member '
           'an indistinguishable twin stays too wide for an isolation on the tests\' flags that '
           'is never wrong on the twin: the ceiling is the class figure with every other too-'
           'wide and every wrong verdict fixed. It is the resolution of the tests, not a bound '
           'on every isolator: rules on values below the thresholds (the current sum\'s line) '
           'may pass it.',
           '', '| plant axis | detected | to the class | too wide | every extra member an '
           'indistinguishable twin | to the class at the fault\'s size | one extra member an '
           'indistinguishable twin | ceiling to the class |',
           '|---|---|---|---|---|---|---|---|']
    for axis, g in doc['by_plant_axis'].items():
        out.append(f"| {axis} | {g.get('detected', '')} | {_num(g.get('to_class_pct', ''))} % "
                   f"| {g.get('too_wide', '')} | {g.get('all_extra_indistinguishable', '')} | "
                   f"{_num(g.get('to_class_at_size_pct', ''))} % | "
                   f"{g.get('any_extra_indistinguishable', '')} | "
                   f"{_num(g.get('class_ceiling_pct', ''))} % |")
    out += ['', '| faulty component / extra member | members | twins | indistinguishable |',
            '|---|---|---|---|']
    for key, c in doc['pairs'].items():
        if c.get('twins'):
            out.append(f"| {key} | {c.get('members', 0)} | {c['twins']} | "
                       f"{c.get('indistinguishable', 0)} |")
    none = sorted(k for k, c in doc['pairs'].items() if not c.get('twins'))
    if none:
        out += ['', 'Without a twin construction: ' + ', '.join(f'`{k}`' for k in none) + '.']
    return out + _narrowed_rows(doc.get('narrowed')) + ['']


def _narrowed_rows(nar: dict | None) -> list[str]:
    """The twins of the verdicts that left a twin member out (``campaign_twins --narrowed``)."""
    if not nar:
        return []
    out = ['', '### The narrowed verdicts against their twins', '',
           'From `campaign_twins --narrowed`: for each verdict to the class that leaves out a '
           'member the truth has a twin with, the twin run (a fault of that member that moves '
           'the shared signal alike) isolated by the same FDI. Where the twin\'s verdict does '
           'not hold the member, the narrowing would be *wrong on the twin*: it narrowed on a '
           'pattern a fault of the left-out member produces too.', '',
           '| plant axis | verdicts checked | twins | twin verdicts wrong | twins undetected |',
           '|---|---|---|---|---|']
    for axis, g in nar['by_plant_axis'].items():
        out.append(f"| {axis} | {g.get('checked', 0)} | {g.get('twins', 0)} | "
                   f"{g.get('twin_wrong', 0)} | {g.get('twin_undetected', 0)} |")
    out += ['', '| faulty component / left-out member | twins | twin verdicts wrong | twins '
            'undetected |', '|---|---|---|---|']
    for key, c in nar['pairs'].items():
        out.append(f"| {key} | {c.get('twins', 0)} | {c.get('twin_wrong', 0)} | "
                   f"{c.get('twin_undetected', 0)} |")
    wrong = nar.get('wrong_runs', [])
    if wrong:
        out += ['', 'Wrong on the twin:', '']
        out += [f"- `{w['id']}` (`{w['verdict']}`): its {w['member']} twin isolated as "
                f"`{w['twin_verdict']}`" for w in wrong]
    return out
