"""The campaign report's figures and its self-contained HTML page.

The Markdown is :func:`joint_fdi.evaluation.report.document.render_markdown`'s.
"""
from __future__ import annotations

import base64
import io
import re

from joint_fdi.evaluation.observability import OBSERVABLE_FACTOR
from joint_fdi.evaluation.report.scenario_summary import detected_as_asked


def _figure(draw) -> bytes:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.2))
    draw(ax)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=90)
    plt.close(fig)
    return buf.getvalue()


def figure_delays(a: dict) -> bytes:
    """Histogram of the detection delays (ms)."""
    d = [x * 1e3 for v in a['delays'].values() for x in v]

    def draw(ax):
        if d:
            ax.hist(d, bins=min(40, max(5, len(d) // 3)), color='C0')
        ax.set_xlabel('detection delay (ms)')
        ax.set_ylabel('scenarios')
        ax.set_title('first flag of any residual after the fault onset', fontsize=9)
    return _figure(draw)


def figure_observability(a: dict) -> bytes:
    """Per fault run the largest signal change against the largest residual, detected or not.

    Signal change in noise levels, residual as |r|/threshold, both log scale.
    """
    pts = []
    for s in a['runs']:
        ob = s.get('observability')
        pr = [v[0] for v in (s.get('peak_ratio') or {}).values() if v and v[0] is not None]
        if isinstance(ob, dict) and pr:
            pts.append((max(float(ob.get('max_ratio') or 0.0), 1e-3), max(max(pr), 1e-3),
                        detected_as_asked(s), bool(ob.get('comm'))))

    def draw(ax):
        for det, colour, label in ((True, 'C2', 'detected'), (False, 'C3', 'not detected')):
            for comm, marker in ((False, 'o'), (True, 'x')):
                p = [(x, y) for x, y, dd, cc in pts if dd == det and cc == comm]
                if p:
                    ax.scatter(*zip(*p), s=12, c=colour, marker=marker,
                               label=label + (' (messages changed)' if comm else ''))
        if pts:
            ax.set_xscale('log')
            ax.set_yscale('log')
            ax.legend(fontsize=8)
        ax.axvline(OBSERVABLE_FACTOR, color='k', lw=0.8, ls='--')
        ax.axhline(1.0, color='k', lw=0.8, ls=':')
        ax.set_xlabel('largest change of a measured signal (noise levels)')
        ax.set_ylabel('largest |r| / threshold')
        ax.set_title('observability vs detection (dashed: observable, dotted: threshold)',
                     fontsize=9)
    return _figure(draw)


_SEP = re.compile(r'^\s*:?-{3,}:?\s*$')
_CELL = re.compile(r'(?<!\\)\|')
_INLINE = re.compile(r'(\*\*[^*]+\*\*|`[^`]+`)')


def _inline(text: str) -> str:
    """Escape a Markdown line for HTML, with ``**bold**`` (a disagreement) and `code`."""
    import html
    parts = []
    for tok in _INLINE.split(text):
        if tok.startswith('**') and tok.endswith('**') and len(tok) > 4:
            parts.append(f'<b class="d">{html.escape(tok[2:-2].strip("`"))}</b>')
        elif tok.startswith('`') and tok.endswith('`') and len(tok) > 2:
            parts.append(f'<code>{html.escape(tok[1:-1])}</code>')
        else:
            parts.append(html.escape(tok))
    return ''.join(parts)


def render_html(markdown: str, figures: dict[str, bytes]) -> str:
    """A self-contained HTML page of the Markdown report (tables, figures inline)."""
    import html
    body = []
    table: list[list[str]] = []
    items: list[str] = []

    def flush():
        if table:
            rows = [r for r in table if not all(_SEP.match(c) for c in r)]
            body.append('<table>' + ''.join(
                '<tr>' + ''.join(f'<{"th" if i == 0 else "td"}>{_inline(c.strip())}'
                                 f'</{"th" if i == 0 else "td"}>' for c in r) + '</tr>'
                for i, r in enumerate(rows)) + '</table>')
            table.clear()
        if items:
            body.append('<ul>' + ''.join(f'<li>{_inline(x)}</li>' for x in items) + '</ul>')
            items.clear()

    for line in markdown.splitlines():
        if line.startswith('|'):
            if items:
                flush()
            cells = _CELL.split(line.strip()[1:-1] if line.strip().endswith('|')
                                else line.strip()[1:])
            table.append([c.replace('\\|', '|') for c in cells])
            continue
        if line.startswith('- '):
            if table:
                flush()
            items.append(line[2:])
            continue
        flush()
        if line.startswith('!['):
            name = line[line.index('(') + 1:line.index(')')]
            data = base64.b64encode(figures.get(name, b'')).decode()
            body.append(f'<img alt="{html.escape(name)}" src="data:image/png;base64,{data}">')
        elif line.startswith('#'):
            level = len(line) - len(line.lstrip('#'))
            body.append(f'<h{level}>{_inline(line.lstrip("# "))}</h{level}>')
        elif line.strip():
            body.append(f'<p>{_inline(line)}</p>')
    flush()
    style = ('body{font-family:sans-serif;max-width:1400px;margin:auto}table{border-collapse:'
             'collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 5px}'
             'b.d{background:#fde2c8;font-weight:normal}code{font-size:11px}')
    return (f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>FDI campaign report'
            f'</title><style>{style}</style></head><body>{"".join(body)}</body></html>\n')
