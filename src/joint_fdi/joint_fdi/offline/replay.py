"""Offline replay: any recording -> residuals, flags, verdicts, an output bag, a summary, plots.

``replay <recording> [--mapping m.yaml] [--params p.yaml] [--thresholds t.yaml] [--out dir]
[--no-plots] [--inputs q,theta_m,tau_j,i_q]``

The recording is read by :mod:`joint_fdi.io.sources` (graph bag, foreign bag through a topic
mapping, CSV log through a column mapping) along the live node's path -- decode -> Aligner --
and the whole recording runs through :meth:`joint_fdi.core.detector.FdiCore.run` (the node's
compiled kernel, so the residuals equal the node's bit for bit on the same messages), faster than
real time.  Written to ``out_dir``:

- ``fdi/`` -- a new rosbag2 MCAP bag (``fdi/fdi.mcap`` + ``metadata.yaml``): the inputs and
  the FDI's residuals, flags, verdicts and diagnostics as the node publishes them
  (:mod:`joint_fdi.io.output_bag` lists the topics);
- ``summary.yaml`` / ``summary.md`` -- detection events per residual, the verdict timeline, the
  communication counts, the residuals not evaluated and why;
- ``residuals_<method>.png`` -- each residual with its +-threshold band, flagged spans shaded.

With ``--commissioning`` the recording's own model is also identified, where it can be, and
compared parameter by parameter with the commissioned one
(:mod:`joint_fdi.offline.parameter_change`): a change of ``--parameter-sigmas`` standard
errors beyond its declared tolerance band is a fault of the recording as a whole (summary key
``parameter_changes``), one within the band a condition.

A recording that breaks off (truncated or corrupt bag) is processed up to the break; everything
is written, the summary says so and ``replay`` exits 2 (as for any bad input).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import math
from pathlib import Path
import sys
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
import yaml

from joint_fdi.core.conditions import track_conditions
from joint_fdi.core.detector import FdiCore, FdiError, FdiOutput
from joint_fdi.core.isolation import members
from joint_fdi.core.params import FdiParameterError, FdiParams, load_fdi_params, replace_model
from joint_fdi.core.recording import Recording
from joint_fdi.core.signals import INPUT_NAMES, METHODS, RESIDUALS
from joint_fdi.core.rate import RateError, for_period
from joint_fdi.core.thresholds import ThresholdError, Thresholds
from joint_fdi.io.commissioning_folder import (
    CommissionedFdi, CommissioningError, load_commissioning,
)
from joint_fdi.io.output_bag import write_output_bag
from joint_fdi.io.sources import SourceError, read_source
from joint_fdi.offline.parameter_change import DEFAULT_SIGMAS, compare_parameters

#: flagged samples closer than this belong to one detection event [s]
MERGE_GAP_S = 0.1
#: an event is 'steady' (thesis: check mark) if it stays flagged this long without a break, else
#: 'peak' (thesis: check mark with asterisk, only peaks cross the threshold) [s]
STEADY_S = 0.05
#: at most this many points per residual curve in the plots
PLOT_POINTS = 20000
#: at most this many shaded flag spans per residual in the plots
MAX_SPANS = 500
#: a recording may differ in rate from its commissioning by this much (relative)
COMMISSIONED_RATE_TOLERANCE = 0.01


@dataclass(frozen=True)
class DetectionEvent:
    """One span of a residual's flags (gaps shorter than MERGE_GAP_S merged)."""

    residual: str
    method: str
    start_s: float          # first flagged sample, recording time [s]
    end_s: float            # last flagged sample [s]
    flagged_s: float        # time actually flagged [s]
    peak_ratio: float       # max |r| / threshold in the span [-]
    kind: str               # 'steady' or 'peak'


@dataclass
class ReplayResult:
    """What a replay produced (arrays, events, where the files are, how fast it ran)."""

    source: str
    kind: str
    recording: Recording
    output: FdiOutput | None
    report: str
    events: list = field(default_factory=list)
    verdicts: list = field(default_factory=list)     # [(t_s, suspect)] on change
    out_dir: Path | None = None
    bag: Path | None = None
    plots: list = field(default_factory=list)
    partial: bool = False
    error: str = ''
    samples_per_s: float = math.nan      # core throughput
    realtime_factor: float = math.nan    # recording time / core time
    total_s: float = math.nan            # wall time of the whole replay (read, run, write)
    timing: Any = None                   # the recording's timing (joint_fdi.io.timing)
    rate: Any = None                     # the rate adaptation (joint_fdi.core.rate)
    commissioning: str = ''              # the commissioning folder used
    #: slow physical drifts tracked (joint_fdi.core.conditions): reported, never flagged
    conditions: Any = None
    #: with a commissioning: the parameter-change test (None: not run), see
    #: :func:`parameter_change_doc`
    parameter_changes: Any = None

    @property
    def parameter_faults(self) -> list:
        """The parameters whose change is a fault (empty without the test)."""
        if not self.parameter_changes:
            return []
        return [c for c in self.parameter_changes['changes'] if c.verdict == 'fault']

    @property
    def exit_code(self) -> int:
        """0 if the whole recording was processed, 2 if it broke off."""
        return 2 if self.partial else 0


# ----------------------------------------------------------------------------- analysis
def detection_events(t: NDArray[np.float64], residuals: NDArray[np.float64],
                     flags: NDArray[np.bool_], thresholds: NDArray[np.float64],
                     period_s: float) -> list[DetectionEvent]:
    """Every detection event of every residual, in residual order then time.

    ``thresholds``: one per residual (N_RES,) or the applied ones per sample (n, N_RES).
    """
    out = []
    gap = max(1, int(round(MERGE_GAP_S / period_s)))
    steady = max(1, int(round(STEADY_S / period_s)))
    for i, res in enumerate(RESIDUALS):
        idx = np.flatnonzero(flags[:, i])
        if idx.size == 0:
            continue
        breaks = np.flatnonzero(np.diff(idx) > gap)
        starts = np.r_[0, breaks + 1]
        stops = np.r_[breaks, idx.size - 1]
        for a, b in zip(starts, stops):
            sel = idx[a:b + 1]
            runs = np.split(sel, np.flatnonzero(np.diff(sel) > 1) + 1)
            longest = max(len(r) for r in runs)
            span = slice(sel[0], sel[-1] + 1)
            thr = thresholds[span, i] if thresholds.ndim == 2 else thresholds[i]
            with np.errstate(invalid='ignore', divide='ignore'):
                peak = float(np.nanmax(np.abs(residuals[span, i]) / thr))
            out.append(DetectionEvent(res.name, res.method, float(t[sel[0]] - t[0]),
                                      float(t[sel[-1]] - t[0]), float(sel.size * period_s),
                                      peak, 'steady' if longest >= steady else 'peak'))
    return out


def _set_text(verdict: str) -> str:
    """A verdict for a reader: its component, or 'one of {a, b}' (most suspected first)."""
    ms = members(verdict)
    if not ms:
        return 'none'
    return ms[0] if len(ms) == 1 else 'one of {' + ', '.join(ms) + '}'


def verdict_timeline(t: NDArray[np.float64], verdict: list) -> list[tuple[float, str]]:
    """``[(t_s from the start, suspect)]`` at every change of the verdict ('' = none)."""
    out, prev = [], None
    for ti, v in zip(t, verdict):
        if v != prev:
            out.append((float(ti - t[0]), v))
            prev = v
    return out


def _last_true_time(t: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Per row and column: time of the latest True up to this row (-inf if none yet)."""
    stamp = np.where(mask, t[:, None], -np.inf)
    return np.maximum.accumulate(stamp, axis=0)


# ----------------------------------------------------------------------------- summary, plots
def _summary_doc(r: ReplayResult, thresholds: Thresholds) -> dict:
    rec, out = r.recording, r.output
    av = out.availability if out is not None else None
    return {'fdi_replay': {
        'source': r.source, 'kind': r.kind,
        'complete': not r.partial, 'error': r.error or None,
        'samples': int(rec.n),
        'start_s': float(rec.t[0]) if rec.n else None,
        'duration_s': float(rec.t[-1] - rec.t[0]) if rec.n else 0.0,
        'signals': list(rec.groups),
        'timing': _timing_doc(r),
        'commissioning': r.commissioning or None,
        'torque_current_from': av.current if av else '',
        'throughput': {'samples_per_s': _num(r.samples_per_s),
                       'x_real_time': _num(r.realtime_factor),
                       'total_wall_s': _num(r.total_s)},
        'detections': [{
            'method': e.method, 'residual': e.residual, 'first_s': round(e.start_s, 6),
            'last_s': round(e.end_s, 6), 'flagged_s': round(e.flagged_s, 6),
            'peak_over_threshold': round(e.peak_ratio, 4), 'kind': e.kind} for e in r.events],
        'verdicts': [{'t_s': round(t, 6), 'suspect': v or 'none',
                      'suspects': list(members(v))} for t, v in r.verdicts],
        'communication': rec.comm,
        'not_evaluated': dict(av.missing) if av else {},
        'conditions': r.conditions,
        'parameter_changes': None if r.parameter_changes is None else {
            k: ([c.to_dict() for c in v] if k == 'changes' else v)
            for k, v in r.parameter_changes.items()},
        'thresholds_from': list(thresholds.sources)[:3],
    }}


def _timing_doc(r: ReplayResult) -> dict:
    """The grid the FDI ran on: the recording's own (rate estimated over the file)."""
    t, doc = r.timing, {}
    if r.rate is not None:
        doc['fdi_period_s'] = float(r.rate.period_s)
        doc['rate_notes'] = list(r.rate.notes)
    if t is None:
        doc['grid'] = 'native (graph bag at the FDI period)'
        return doc
    for k in ('period_s', 'rate_hz', 'n_intervals', 'jitter_rms_s', 'max_abs_jitter_s',
              'clock_ratio'):
        v = getattr(t, k, None)
        if v is not None:
            doc[k] = None if not math.isfinite(float(v)) else float(v)
    doc['grid'] = str(getattr(t, 'grid', 'native'))
    doc['gaps'] = len(getattr(t, 'gaps', ()) or ())
    return doc


def _num(x: float):
    return None if not math.isfinite(x) else round(float(x), 3)


def _summary_md(r: ReplayResult, doc: dict) -> str:
    d = doc['fdi_replay']
    lines = [f'# FDI replay of `{r.source}`', '']
    if r.partial:
        lines += [f'**Incomplete: the recording broke off.** {r.error}', '',
                  'Everything below covers the samples read before the break.', '']
    lines += [f'- kind: {r.kind}; samples: {d["samples"]}; duration: {d["duration_s"]:.3f} s',
              f'- signals: {", ".join(d["signals"]) or "none"}; torque current from: '
              f'{d["torque_current_from"] or "none"}',
              f'- throughput: {d["throughput"]["samples_per_s"]} samples/s, '
              f'{d["throughput"]["x_real_time"]} x real time', '',
              '## Detections', '']
    if r.events:
        lines += ['| method | residual | first (s) | flagged (s) | peak abs(r)/threshold | kind |',
                  '|---|---|---|---|---|---|']
        for e in r.events:
            mark = 'steady (✓)' if e.kind == 'steady' else 'peak (✓*)'
            lines.append(f'| {e.method} | {e.residual} | {e.start_s:.3f} | {e.flagged_s:.3f} | '
                         f'{e.peak_ratio:.2f} | {mark} |')
    else:
        lines.append('No residual crossed its threshold.')
    if r.parameter_faults:
        lines += ['', '**Parameter-change test: ' + ', '.join(
            f'{c.name} ({c.field or "no model field"}) {100 * c.relative:+.0f} %'
            for c in r.parameter_faults) + ' beyond the declared tolerance: a fault of the '
            'recording as a whole** (section "Parameters against the commissioning").']
    lines += ['', '## Verdict timeline', '']
    lines += [f'- {t:.3f} s: {_set_text(v)}' for t, v in r.verdicts] or ['- none']
    lines += ['', '## Communication', '', '| group | ' + ' | '.join(
        next(iter(r.recording.comm.values()), {}).keys()) + ' |']
    if r.recording.comm:
        lines.append('|---' * (1 + len(next(iter(r.recording.comm.values())))) + '|')
        for g, c in r.recording.comm.items():
            lines.append(f'| {g} | ' + ' | '.join(str(v) for v in c.values()) + ' |')
    lines += ['', '## Not evaluated', '']
    lines += [f'- {k}: {v}' for k, v in d['not_evaluated'].items()] or ['- (all evaluated)']
    pc = r.parameter_changes
    if pc is not None:
        lines += ['', '## Parameters against the commissioning', '', pc['how'], '']
        if pc['note']:
            lines.append(f'- {pc["note"]}')
        lines += [f'- {c.describe()}' for c in pc['changes']] or ['- nothing to compare']
        for k, notes in (pc.get('logged_velocities') or {}).items():
            lines.append(f'- velocity {k}: {"; ".join(notes)}')
    return '\n'.join(lines) + '\n'


def _flag_spans(flags: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """``[(first, last)]`` sample indices of the runs of True."""
    idx = np.flatnonzero(flags)
    if idx.size == 0:
        return []
    cut = np.flatnonzero(np.diff(idx) > 1)
    return list(zip(idx[np.r_[0, cut + 1]], idx[np.r_[cut, idx.size - 1]]))


def plot_residuals(out_dir: Path, rec: Recording, out: FdiOutput,
                   thresholds: Thresholds) -> list[Path]:
    """One PNG per method: each evaluated residual, its +-threshold band, flagged spans."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t = rec.t - rec.t[0] if rec.n else rec.t
    step = max(1, rec.n // PLOT_POINTS)
    files = []
    for method in METHODS:
        idx = [i for i, r in enumerate(RESIDUALS) if r.method == method
               and np.isfinite(out.residuals[:, i]).any()]
        if not idx:
            continue
        fig, axes = plt.subplots(len(idx), 1, figsize=(8, 1.6 * len(idx) + 0.6), sharex=True,
                                 squeeze=False)
        for ax, i in zip(axes[:, 0], idx):
            res = RESIDUALS[i]
            ax.plot(t[::step], out.residuals[::step, i], lw=0.7, color='C0')
            thr = out.applied[::step, i]
            if np.isfinite(thr).any():
                ax.fill_between(t[::step], -thr, thr, color='C2', alpha=0.15, lw=0)
                ax.plot(t[::step], thr, color='C2', lw=0.6)
                ax.plot(t[::step], -thr, color='C2', lw=0.6)
            for a, b in _flag_spans(out.flags[:, i])[:MAX_SPANS]:
                ax.axvspan(t[a], t[b], color='C3', alpha=0.25, lw=0)
            ax.set_ylabel(f'{res.name}\n({res.unit})', fontsize=7)
            ax.tick_params(labelsize=7)
        axes[-1, 0].set_xlabel('t (s)')
        fig.suptitle(f'{method}: residual, threshold band (green), flagged (red)', fontsize=9)
        fig.tight_layout()
        path = out_dir / f'residuals_{method}.png'
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(path)
    return files


# ----------------------------------------------------------------------------- replay
def _setup(path, mapping, params, thresholds, inputs, keep_raw, joint, commissioning):
    """Read the recording and fit the FDI to its rate: (data, params, thresholds, adaptation).

    A commissioned joint brings its parameters, thresholds and disabled residuals; a recording
    at another rate than its commissioning is refused.  Otherwise the given (or shipped)
    parameters are adapted to the recording's own rate (:func:`joint_fdi.core.rate.for_period`).
    """
    disabled, comm = {}, None
    if commissioning is not None:
        comm = commissioning if isinstance(commissioning, CommissionedFdi) \
            else load_commissioning(commissioning)
        params, thresholds, disabled = comm.params, comm.thresholds, dict(comm.disabled)
    if not isinstance(params, FdiParams):
        params = load_fdi_params(params)
    if not isinstance(thresholds, Thresholds):
        thresholds = Thresholds.load(thresholds)
    # a commissioned model is in the log's own coordinates (fdi_commission reads with N = 1)
    reading = params if commissioning is None else replace_model(params, gear_ratio=1.0)
    data = read_source(path, mapping, reading, inputs, keep_raw=keep_raw, joint=joint,
                       period_s=None)
    timing = getattr(data, 'timing', None)
    period = timing.period_s if timing is not None else params.processing.sample_period_s
    own = params.processing.sample_period_s
    if commissioning is not None and abs(period - own) > COMMISSIONED_RATE_TOLERANCE * own:
        raise SourceError(f'{path}: sampled every {period:.6g} s, but the joint was commissioned '
                          f'at {own:.6g} s ({commissioning}): commission at this rate')
    # a commissioned joint runs at its commissioning's period: a logger clock a fraction of a
    # percent off is the logger's, not a reason to re-derive the commissioned filters
    adapt = for_period(params, own if commissioning is not None else period)
    adapt.disabled.update(disabled)
    return data, adapt.params, thresholds, adapt, comm


def parameter_change_doc(comm: CommissionedFdi, rec: Recording, params: FdiParams,
                         sigmas: float = DEFAULT_SIGMAS) -> dict:
    """The parameter-change test of ``rec`` against its commissioning ``comm``.

    ``{'how', 'sigmas', 'note', 'changes': [ParameterChange]}``; ``note`` says why nothing was
    compared (the recording does not identify the model, the commissioning lists no
    parameters).
    """
    from joint_fdi.core.tolerances import ModelTolerances
    from joint_fdi.offline.commission_fit import fit_model
    from joint_fdi.offline.model_regressions import ModelIdentificationError
    how = (f'The recording\'s model identified as the commissioning identifies it; a parameter '
           f'changed at {sigmas:g} standard errors of the difference, a fault beyond its '
           f'declared tolerance band (fdi_tolerances.yaml), a condition within it.')
    doc = {'how': how, 'sigmas': float(sigmas), 'note': '', 'changes': []}
    info = comm.info
    identified = info.get('identified')
    if not isinstance(identified, dict) or not identified:
        doc['note'] = 'the commissioning lists no identified parameters'
        return doc
    link = info.get('motor_angle_side') == 'link'
    lost = float(info.get('lost_motion_rad', 0.0) or 0.0)
    try:
        fit = fit_model([rec], params, link, lost)
    except (ModelIdentificationError, FdiError, FdiParameterError) as err:
        doc['note'] = f'the recording does not identify the model: {err}'
        return doc
    doc['changes'] = compare_parameters(identified, fit.estimates, ModelTolerances.load(),
                                        sigmas)
    doc['logged_velocities'] = {k: list(v) for k, v in fit.velocities.items()}
    used = set(fit.velocities_used)
    was = info.get('logged_velocities_used') or []
    was = {str(k) for k in was} if isinstance(was, list) else set()
    if used != was:
        doc['note'] = ('the commissioning and this identification differ in the logged '
                       f'velocities they use ({", ".join(sorted(was)) or "none"} against '
                       f'{", ".join(sorted(used)) or "none"}): give both the same '
                       'mapping velocity_use')
    return doc


def replay(path: str | Path, mapping=None, params: FdiParams | str | Path | None = None,
           thresholds: Thresholds | str | Path | None = None, out_dir: str | Path | None = None,
           inputs=None, plots: bool = True, echo=None, joint: int | None = None,
           commissioning=None, parameter_sigmas: float = DEFAULT_SIGMAS) -> ReplayResult:
    """Replay a recording through the FDI (see the module docstring).

    Parameters
    ----------
    path
        Bag folder, ``.mcap``, ``.db3`` or ``.csv``.
    mapping
        Topic/column mapping (YAML path or :class:`joint_fdi.io.sources.SourceMapping`); needed for
        CSV logs and foreign bags.
    params, thresholds
        FDI parameters and thresholds (objects or files; default: the shipped ones).
    out_dir
        Where to write the bag, summary and plots (``None``: write nothing).
    inputs
        Restrict to these FDI inputs (whole groups), e.g. ``['q', 'theta_m', 'tau_j', 'i_q']``.
    plots
        Write the residual plots.
    echo
        Called with each line of the report (e.g. ``print``); default: silent.
    joint
        Joint number of a multi-joint log (a mapping with ``{joint}`` placeholders).
    commissioning
        A commissioning folder (``fdi_commission --out``) or its
        :class:`joint_fdi.io.commissioning_folder.CommissionedFdi`: its parameters,
        thresholds and disabled residuals replace ``params`` and ``thresholds``; the
        recording's parameters are compared with its (:func:`parameter_change_doc`).
    parameter_sigmas
        Standard errors of a parameter's change that count as a change (with a
        commissioning).

    Raises
    ------
    SourceError, FdiError
        Bad input before any sample could be processed.  A recording that breaks off later does
        not raise: the result has ``partial=True`` and its files cover what was read.
    """
    echo = echo or (lambda _line: None)
    if not (parameter_sigmas > 0.0 and math.isfinite(parameter_sigmas)):
        raise FdiError(f'parameter_sigmas must be a positive number, got {parameter_sigmas!r}')
    t_start = time.perf_counter()
    data, params, thresholds, adapt, comm = _setup(path, mapping, params, thresholds, inputs,
                                                   out_dir is not None, joint, commissioning)
    rec = data.recording
    result = ReplayResult(source=str(path), kind=data.kind, recording=rec, output=None, report='',
                          timing=getattr(data, 'timing', None), rate=adapt,
                          commissioning=str(commissioning) if commissioning else '')
    for line in adapt.report().splitlines():
        echo(line)
    if data.error is not None:
        result.partial, result.error = True, str(data.error)
        echo(f'replay: {data.error}')
        echo(f'replay: processing the {rec.n} samples read before the break')
    if rec.n == 0:
        if not result.partial:
            raise SourceError(f'{path}: no FDI sample in the recording')
        result.report = 'no sample'
        if out_dir is not None:
            _write_summaries(Path(out_dir), result, thresholds)
        return result
    core = FdiCore(params, thresholds, rec.groups, spectral=adapt.spectral,
                   disabled=adapt.disabled)
    result.report = core.availability.report()
    for line in result.report.splitlines():
        echo(line)
    t0 = time.perf_counter()
    out = core.run_recording(rec)
    dt = max(time.perf_counter() - t0, 1e-9)
    result.output = out
    result.conditions = track_conditions(core, rec, out).summary()
    period = params.processing.sample_period_s
    result.samples_per_s = rec.n / dt
    result.realtime_factor = rec.n * period / dt
    result.events = detection_events(rec.t, out.residuals, out.flags, out.applied, period)
    result.verdicts = verdict_timeline(rec.t, out.verdict)
    if comm is not None and not result.partial:
        result.parameter_changes = parameter_change_doc(comm, rec, params, parameter_sigmas)
        pc = result.parameter_changes
        judged = [c for c in pc['changes'] if c.verdict in ('fault', 'condition')]
        echo('parameters against the commissioning: ' + (pc['note'] or (
            '; '.join(c.describe() for c in judged) if judged else
            f'{len(pc["changes"])} compared, none changed')))
    if out_dir is not None:
        od = Path(out_dir)
        od.mkdir(parents=True, exist_ok=True)
        result.bag = od / 'fdi'
        write_output_bag(result.bag, data, out, thresholds)
        if plots:
            result.plots = plot_residuals(od, rec, out, thresholds)
    result.total_s = time.perf_counter() - t_start
    if out_dir is not None:
        _write_summaries(Path(out_dir), result, thresholds)
    shown = ', '.join(f'{t:.3f} s {v or "none"}' for t, v in result.verdicts[:8])
    more = len(result.verdicts) - 8
    echo(f'detections: {len(result.events)} events on '
         f'{len({e.residual for e in result.events})} residuals; verdicts: {shown or "none"}'
         + (f' ... ({more} more changes, see summary.md)' if more > 0 else ''))
    echo(f'throughput: {rec.n} samples in {dt:.3f} s = {result.samples_per_s:.0f} samples/s '
         f'= {result.realtime_factor:.0f} x real time (core); whole replay '
         f'{result.total_s:.2f} s = {rec.n * period / result.total_s:.1f} x real time')
    return result


def _write_summaries(od: Path, result: ReplayResult, thresholds: Thresholds) -> None:
    od.mkdir(parents=True, exist_ok=True)
    doc = _summary_doc(result, thresholds)
    (od / 'summary.yaml').write_text(yaml.safe_dump(doc, sort_keys=False, allow_unicode=True))
    (od / 'summary.md').write_text(_summary_md(result, doc))


def main(argv: list[str] | None = None) -> int:
    """Console script ``replay``: exit 0 when the whole recording ran, 2 on bad input."""
    ap = argparse.ArgumentParser(prog='replay', description='Replay a recording (rosbag2 bag, '
                                 'foreign bag with --mapping, CSV log with --mapping) through '
                                 'the FDI; write an output bag, a summary and residual plots.')
    ap.add_argument('recording', help='bag folder, .mcap, .db3 or .csv')
    ap.add_argument('--mapping', help='topic or column mapping YAML (foreign bags, CSV logs)')
    ap.add_argument('--params', help='FDI parameter file (default: the shipped one)')
    ap.add_argument('--thresholds', help='thresholds file (default: the shipped one)')
    ap.add_argument('--out', help='output folder (default: <recording>_fdi)')
    ap.add_argument('--no-plots', action='store_true', help='do not write the PNG plots')
    ap.add_argument('--inputs', help='restrict the FDI inputs, e.g. q,theta_m,tau_j,i_q '
                    f'(known: {",".join(INPUT_NAMES)})')
    ap.add_argument('--joint', type=int, help='joint number of a multi-joint log ({joint} '
                    'placeholders in the mapping)')
    ap.add_argument('--commissioning', help='commissioning folder (fdi_commission --out): its '
                    'parameters, thresholds and disabled residuals')
    ap.add_argument('--parameter-sigmas', type=float, default=DEFAULT_SIGMAS,
                    help='with --commissioning: standard errors of a parameter\'s change '
                         f'that count as a change (default {DEFAULT_SIGMAS:g})')
    args = ap.parse_args(argv)
    if not (args.parameter_sigmas > 0.0 and math.isfinite(args.parameter_sigmas)):
        print(f'replay: --parameter-sigmas must be a positive number, got '
              f'{args.parameter_sigmas}', file=sys.stderr)
        return 2
    if args.commissioning and (args.params or args.thresholds):
        print('replay: --commissioning brings its own parameters and thresholds; drop --params '
              '/ --thresholds', file=sys.stderr)
        return 2
    src = Path(args.recording)
    out = Path(args.out) if args.out else src.with_name(src.stem + '_fdi')
    if (out / 'fdi').exists():
        print(f'replay: {out / "fdi"} exists; not overwriting (choose another --out)',
              file=sys.stderr)
        return 2
    try:
        res = replay(src, mapping=args.mapping, params=args.params, thresholds=args.thresholds,
                     out_dir=out, inputs=args.inputs.split(',') if args.inputs else None,
                     plots=not args.no_plots, echo=print, joint=args.joint,
                     commissioning=args.commissioning, parameter_sigmas=args.parameter_sigmas)
    except (SourceError, FdiError, FdiParameterError, ThresholdError, RateError,
            CommissioningError) as err:
        print(f'replay: {err}', file=sys.stderr)
        return 2
    print(f'wrote {out}/: fdi/ (bag), summary.yaml, summary.md'
          + (f', {len(res.plots)} plots' if res.plots else ''))
    if res.partial:
        print(f'replay: INCOMPLETE -- the recording broke off; the output covers the '
              f'{res.recording.n} samples read before: {res.error}', file=sys.stderr)
    return res.exit_code


if __name__ == '__main__':
    sys.exit(main())
