"""``fdi_commission``: commission the FDI of a joint from fault-free recordings (one command).

``fdi_commission REC... --mapping M --out DIR [--joint K] [--params BASE] [--no-plots]``

See :mod:`.commissioning` for what is identified and how the thresholds are cross-validated.
Writes ``DIR/fdi_params.yaml``, ``fdi_thresholds.yaml``, ``commissioning.yaml``, ``report.md``
and the plots; ``replay REC --mapping M --commissioning DIR`` then uses it.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
import datetime
from pathlib import Path

import numpy as np

from joint_fdi.core.detector import FdiError
from joint_fdi.core.params import FdiParameterError, load_fdi_params, replace_model
from joint_fdi.core.rate import RateError, for_period
from joint_fdi.core.signals import RESIDUAL_NAMES
from joint_fdi.core.thresholds import ThresholdError
from joint_fdi.core.tolerances import ModelTolerances, ToleranceError
from joint_fdi.io.commissioning_folder import write_commissioning
from joint_fdi.io.mapping import load_mapping
from joint_fdi.io.sources import SourceError, read_source
from joint_fdi.offline.commission_fit import regression_table
from joint_fdi.offline.commissioning import LOST_MOTION_RAD, Commissioning, commission
from joint_fdi.offline.model_regressions import ModelIdentificationError
from joint_fdi.offline.parameter_change import estimates_doc
from joint_msgs_py.cli import fail

PROG = 'fdi_commission'
#: recordings of one data set may differ in rate by this much (relative)
SAME_RATE = 0.01


def read_recordings(paths: Sequence[str], mapping, base, joint: int | None) -> tuple:
    """The recordings on their own grids, their common period and the rate adaptation.

    They are read with gear ratio 1: the commissioned model is in the log's own coordinates
    (with a link-side motor angle N comes out close to 1), so no scaling is applied.
    """
    reading = replace_model(base, gear_ratio=1.0)
    datas = [read_source(p, mapping, reading, None, joint=joint, period_s=None) for p in paths]
    periods = [d.timing.period_s for d in datas]
    p0 = float(np.mean(periods))
    for p, d in zip(paths, periods):
        if abs(d - p0) > SAME_RATE * p0:
            raise SourceError(f'{p}: sampled every {d:.6g} s, the other recordings every '
                              f'{p0:.6g} s: commission recordings of one rate together')
    adapt = for_period(base, p0)
    return [d.recording for d in datas], adapt, datas


def info_doc(c: Commissioning, paths, mapping_path, joint, adapt, datas) -> dict:
    """What commissioning.yaml records besides the disabled residuals."""
    return {
        'created': datetime.datetime.now(datetime.UTC).isoformat(timespec='seconds'),
        'recordings': [str(p) for p in paths], 'mapping': str(mapping_path), 'joint': joint,
        'motor_angle_side': 'link' if c.model.link_side else 'motor',
        'sample_period_s': float(adapt.period_s),
        'timing': [_timing(d) for d in datas],
        'rate_notes': list(adapt.notes),
        'identified': estimates_doc(c.model.estimates),
        'placeholders': {f: 'not identified; no residual left running reads it'
                         for f in c.model.placeholders},
        'regressions': regression_table(c.model.fits),
        'logged_velocities': {k: list(v) for k, v in c.model.velocities.items()},
        'logged_velocities_used': list(c.model.velocities_used),
        'link_angle_range_rad': [float(x) for x in c.model.q_range_rad],
        'spring_offsets_rad': [float(x) for x in c.model.spring_offsets_rad],
        'lost_motion_rad': float(c.lost_motion_rad),
        'tolerances': {'applied': list(c.tolerances.names) if c.tolerances is not None else [],
                       'notes': dict(c.tolerance_notes)},
        'cross_validation': {'folds': c.folds,
                             'margins': {k: round(v, 4) for k, v in c.margins.items()
                                         if k not in c.disabled and v > 0.0}},
    }


def _timing(d) -> dict:
    t = d.timing
    out = {}
    for k in ('period_s', 'rate_hz', 'n_intervals', 'jitter_rms_s', 'max_abs_jitter_s', 'grid'):
        v = getattr(t, k, None)
        if v is not None:
            out[k] = v if isinstance(v, (str, int)) else float(v)
    out['gaps'] = len(getattr(t, 'gaps', ()) or ())
    return out


def report_md(c: Commissioning, info: dict, plots: Sequence[str]) -> str:
    """The commissioning report (Markdown)."""
    lines = ['# FDI commissioning report', '',
             f'Recordings: {", ".join(info["recordings"])}; joint {info["joint"]}; '
             f'motor angle at the {info["motor_angle_side"]} side; sample period '
             f'{info["sample_period_s"]:.6g} s.', '', '## Identified model', '',
             '| parameter | value | std. error | unit | identified | note |',
             '|---|---|---|---|---|---|']
    for n, e in info['identified'].items():
        lines.append(f'| {n} | {e["value"]:.6g} | {e["std_error"]:.3g} | {e["unit"]} | '
                     f'{"yes" if e["identified"] else "**no**"} | {e["note"]} |')
    lines += ['', '| regression | samples | R^2 | residual rms | equation |',
              '|---|---|---|---|---|']
    for r in info['regressions']:
        lines.append(f'| {r["name"]} | {r["samples"]} | {r["r2"]:.4f} | '
                     f'{r["residual_rms"]:.4g} | {r["equation"]} |')
    lines += ['', f'Gravity: first harmonic over link angles {info["link_angle_range_rad"]} rad '
              '(valid there only).', '']
    for k, notes in info['logged_velocities'].items():
        lines += [f'Velocity {k} in the regressions, per recording: ' + '; '.join(notes) + '.',
                  '']
    lines += ['## Residuals not evaluated', '']
    lines += [f'- `{k}`: {v}' for k, v in c.disabled.items()] or ['- none']
    lines += ['', '## Model tolerances kept after commissioning', '',
              'What moves while the joint works keeps its declared tolerance around the '
              'commissioned model; the FDI widens the thresholds by it per sample.', '']
    lines += [f'- `{k}`: {v}' for k, v in c.tolerance_notes.items()] or \
        ['- none (--tolerances none)']
    lines += ['', '## Thresholds (cross-validated)', '',
              f'Margin per residual = max(1.5, 1.25 x the largest held-back |r| / threshold); '
              f'lost motion {c.lost_motion_rad:.3g} rad added to obs_q and par_iso_tau_j.', '',
              '| residual | margin | held-back need |', '|---|---|---|']
    for k, v in info['cross_validation']['margins'].items():
        lines.append(f'| {k} | {v:.3g} | {c.needed.get(k, 0.0):.3g} |')
    if plots:
        lines += ['', '## Plots', ''] + [f'![{p}]({p})' for p in plots]
    return '\n'.join(lines) + '\n'


def plot(out: Path, c: Commissioning, recs) -> list[str]:
    """Fit plots per regression and each residual against its threshold, per recording."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    names = []
    for f in c.model.fits.values():
        fig, ax = plt.subplots(figsize=(8, 3))
        for i, (y, yf) in enumerate(f.curves):
            ax.plot(y, lw=1, label=f'measured {i}')
            ax.plot(yf, '--', lw=1, label=f'fit {i}')
        ax.set_title(f'{f.name}: {f.equation} (R^2 {f.r2:.3f})', fontsize=8)
        ax.legend(fontsize=6)
        names.append(f'fit_{f.name}.png')
        fig.savefig(out / names[-1], dpi=90)
        plt.close(fig)
    for k, (rec, o) in enumerate(zip(recs, c.runs)):
        live = [i for i in range(len(RESIDUAL_NAMES)) if np.isfinite(o.applied[:, i]).any()]
        if not live:
            continue
        fig, axes = plt.subplots(len(live), 1, figsize=(8, 1.2 * len(live)), sharex=True,
                                 squeeze=False)
        for ax, i in zip(axes[:, 0], live):
            ax.plot(rec.t, o.residuals[:, i], lw=0.8)
            ax.plot(rec.t, o.applied[:, i], 'r', lw=0.6)
            ax.plot(rec.t, -o.applied[:, i], 'r', lw=0.6)
            ax.set_ylabel(RESIDUAL_NAMES[i], fontsize=6, rotation=0, ha='right')
        names.append(f'residuals_{k}.png')
        fig.savefig(out / names[-1], dpi=80)
        plt.close(fig)
    return names


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n\n')[0])
    ap.add_argument('recordings', nargs='+', help='fault-free recordings (CSV or bags)')
    ap.add_argument('--mapping', required=True, help='column/topic mapping YAML')
    ap.add_argument('--out', required=True, help='commissioning folder to write')
    ap.add_argument('--joint', type=int, help='joint number for a {joint} mapping')
    ap.add_argument('--params', help='base FDI parameter file (processing settings only)')
    ap.add_argument('--lost-motion-rad', type=float, default=LOST_MOTION_RAD,
                    help='the gear\'s lost motion the spring zero may move by (default 2 arcmin)')
    ap.add_argument('--tolerances', default='declared',
                    help='model tolerances whose drifting entries (drifts: true) the '
                         'commissioned FDI keeps: "declared" (the shipped '
                         'config/fdi_tolerances.yaml), a tolerances YAML, or "none" '
                         '(default %(default)s)')
    ap.add_argument('--no-plots', action='store_true', help='do not write the PNG plots')
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point."""
    a = _parser().parse_args(argv)
    if not (a.lost_motion_rad >= 0.0 and np.isfinite(a.lost_motion_rad)):
        return fail(PROG, f'--lost-motion-rad must be >= 0, got {a.lost_motion_rad}')
    try:
        tol = None if a.tolerances == 'none' else ModelTolerances.load(
            None if a.tolerances == 'declared' else a.tolerances)
    except ToleranceError as err:
        return fail(PROG, f'--tolerances {a.tolerances}: {err}')
    try:
        base = load_fdi_params(a.params)
        mapping = load_mapping(a.mapping)
        recs, adapt, datas = read_recordings(a.recordings, mapping, base, a.joint)
        link = getattr(mapping, 'motor_angle_side', 'motor') == 'link'
        c = commission(recs, adapt.params, link, disabled=adapt.disabled, spectral=adapt.spectral,
                       lost_motion_rad=a.lost_motion_rad, sources=tuple(a.recordings),
                       tolerances=tol)
    except (SourceError, FdiParameterError, RateError, ModelIdentificationError, FdiError,
            ThresholdError, ToleranceError) as err:
        msg = str(err)
        named = any(p in msg for p in [*a.recordings, a.mapping, a.params or ''] if p)
        return fail(PROG, msg if named else f'{", ".join(a.recordings)}: {msg}')
    out = Path(a.out)
    info = info_doc(c, a.recordings, a.mapping, a.joint, adapt, datas)
    try:
        write_commissioning(out, c.params, c.thresholds, c.disabled, info)
        plots = [] if a.no_plots else plot(out, c, recs)
        (out / 'report.md').write_text(report_md(c, info, plots))
    except OSError as err:
        return fail(PROG, f'cannot write {out}: {err}')
    n_off = len(c.disabled)
    print(f'commissioned {len(recs)} recording(s) at {adapt.period_s:.6g} s: '
          f'{len(RESIDUAL_NAMES) - n_off} residuals run, {n_off} disabled; wrote {out}')
    return 0
