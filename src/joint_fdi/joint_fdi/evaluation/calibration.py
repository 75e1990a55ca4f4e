r"""Threshold calibration from fault-free runs: ``fdi_calibrate``.

Thesis 5.1: "each threshold must be adapted to the power of noise of a sensor reading ... the
objective is ... zero false positive detection".  The FDI runs with infinite thresholds (nothing
flags) over fault-free recordings -- rosbag2 bags of the joint graph or foreign bags through
:func:`joint_fdi.io.sources.load_recording`, or offline simulations of the reference joint -- and
every residual's threshold becomes ``margin`` times the largest |r| seen
(:func:`joint_fdi.core.thresholds.calibrate`), with the operating-point envelopes and the change
tests of :func:`joint_fdi.core.thresholds.calibrate_dynamic` (``--fixed``: the thesis's fixed
thresholds alone, change tests off).  Residuals never evaluated in any run get ``inf``.

The model tolerances (``--tolerances``, default ``config/fdi_tolerances.yaml``; ``none``: off)
run with the FDI during the calibration and are written into the thresholds file: the FDI adds
their per-sample terms to every threshold (:mod:`joint_fdi.core.tolerances`).  Recordings of
another rate than the FDI parameters' are processed as ``replay`` does, on their own grid with the
processing derived for their period (:func:`joint_fdi.core.rate.for_period`); all recordings of
one calibration must share one period.  ``--check`` runs the recordings through the same path
with the thresholds file's own tolerances: the calibration runs checked against the thresholds
calibrated on them flag nothing, by construction.

Simulated calibration runs cover seeds x trajectories x durations x loads x variants, where the
variant ``full`` feeds every signal of the graph (chapter 5) and ``prototype`` only q, theta_m,
tau_J and the DSP's i_q (chapter 6).  This is the only module of the FDI besides
:mod:`joint_fdi.evaluation.simulated_runs` that runs the simulation; it does so only to produce
fault-free training data, never inside the FDI core.

The shipped ``config/fdi_thresholds.yaml`` was generated with (its first ``calibrated_from``
line)::

    fdi_calibrate --simulate --seeds 0-4 --trajectories thesis,prototype --duration-s 8 \
        --loads 0,5 --variants full,prototype,full_no_trace --margin 1.5 \
        --out src/joint_fdi/joint_fdi/config/fdi_thresholds.yaml
"""
from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
from dataclasses import replace
import itertools
import math
from pathlib import Path
import sys

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.detector import FdiCore, FdiError, FdiOutput
from joint_fdi.core.params import FdiParameterError, FdiParams, load_fdi_params
from joint_fdi.core.rate import RateAdaptation, for_period
from joint_fdi.core.recording import Recording, RecordingError
from joint_fdi.core.signals import N_RES, RESIDUAL_NAMES, RESIDUAL_UNITS
from joint_fdi.core.thresholds import (
    DEFAULT_MARGIN, ThresholdError, Thresholds, calibrate, calibrate_dynamic,
)
from joint_fdi.core.tolerances import ModelTolerances, ToleranceError
from joint_msgs_py.cli import fail, write_outputs

#: the FDI inputs of each variant (None: every signal the graph carries)
VARIANTS = {'full': None, 'prototype': ('q', 'theta_m', 'tau_j', 'i_q'),
            # every signal, but the drive's per-PWM duties withheld (like a CSV log): sets the
            # line-current observer's threshold_no_trace
            'full_no_trace': None}
TRAJECTORIES = ('thesis', 'prototype')
DEFAULT_SEEDS = (0, 1, 2, 3, 4)
DEFAULT_DURATIONS_S = (8.0,)
DEFAULT_LOADS_NM = (0.0, 5.0)


class CalibrationError(ValueError):
    """The calibration input (seeds, trajectories, bags, options) is invalid."""


def infinite_thresholds(tolerances: ModelTolerances | None = None) -> Thresholds:
    """Thresholds that never flag (for recording the raw residuals and tolerance terms)."""
    return Thresholds(values=np.full(N_RES, np.inf), tolerances=tolerances)


def recording_residuals(rec: Recording, fdi_params: FdiParams | None = None
                        ) -> NDArray[np.float64]:
    """Residuals (n, N_RES) of one recording, NaN where not evaluated (nothing flags)."""
    return recording_output(rec, fdi_params).residuals


def recording_output(rec: Recording, fdi_params: FdiParams | None = None,
                     tolerances: ModelTolerances | None = None,
                     adapt: RateAdaptation | None = None) -> FdiOutput:
    """The FDI output of one recording with thresholds that never flag (for calibration).

    ``tolerances``: the model tolerances whose terms the output carries
    (:attr:`FdiOutput.tolerance`); ``adapt``: the recording's rate adaptation (its parameters,
    order-spectrum settings and disabled residuals replace ``fdi_params``).
    """
    return _core(fdi_params, infinite_thresholds(tolerances), rec, adapt).run_recording(rec)


def _core(fdi_params: FdiParams | None, thresholds: Thresholds, rec: Recording,
          adapt: RateAdaptation | None) -> FdiCore:
    """The FDI of one calibration or check run (the same for both)."""
    if adapt is not None:
        return FdiCore(adapt.params, thresholds, rec.groups, spectral=adapt.spectral,
                       disabled=adapt.disabled)
    fp = load_fdi_params() if fdi_params is None else fdi_params
    return FdiCore(fp, thresholds, rec.groups)


def _check_choice(values: Iterable[str], known: Sequence[str], what: str) -> tuple:
    out = tuple(values)
    if not out:
        raise CalibrationError(f'no {what} given (known: {", ".join(known)})')
    bad = [v for v in out if v not in known]
    if bad:
        raise CalibrationError(f'unknown {what} {bad[0]!r} (known: {", ".join(known)})')
    return out


def simulated_run_labels(seeds: Iterable[int], trajectories: Iterable[str] = TRAJECTORIES,
                         durations_s: Iterable[float] = DEFAULT_DURATIONS_S,
                         loads_nm: Iterable[float] = DEFAULT_LOADS_NM,
                         variants: Iterable[str] = tuple(VARIANTS)) -> list[tuple]:
    """The validated grid ``(seed, trajectory, duration_s, load_nm, variant)`` of sim runs."""
    seeds = tuple(seeds)
    if not seeds:
        raise CalibrationError('no seed given')
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise CalibrationError(f'seeds must be integers >= 0, got {s!r}')
    trajectories = _check_choice(trajectories, TRAJECTORIES, 'trajectory')
    variants = _check_choice(variants, tuple(VARIANTS), 'variant')
    durations_s = tuple(float(d) for d in durations_s)
    if not durations_s or not all(math.isfinite(d) and d > 0.0 for d in durations_s):
        raise CalibrationError(f'durations must be positive seconds, got {durations_s!r}')
    loads_nm = tuple(float(x) for x in loads_nm)
    if not loads_nm or not all(math.isfinite(x) for x in loads_nm):
        raise CalibrationError(f'loads must be finite N m, got {loads_nm!r}')
    return [(int(s), tr, d, ld, v) for s in seeds for tr in trajectories for d in durations_s
            for ld in loads_nm for v in variants]


def fault_free_residuals(seeds: Iterable[int] = DEFAULT_SEEDS,
                         trajectories: Iterable[str] = TRAJECTORIES,
                         durations_s: Iterable[float] = DEFAULT_DURATIONS_S,
                         loads_nm: Iterable[float] = DEFAULT_LOADS_NM,
                         variants: Iterable[str] = tuple(VARIANTS),
                         fdi_params: FdiParams | None = None) -> list[tuple[str, NDArray]]:
    """Residuals of simulated fault-free runs of the reference joint.

    Parameters
    ----------
    seeds
        Simulation seeds (sensor and drive noise), integers >= 0.
    trajectories
        ``'thesis'`` (5 deg sine, eq. 4.14) and/or ``'prototype'`` (waypoints, chapter 6).
    durations_s
        Simulated durations in s (> 0); each run starts at rest.
    loads_nm
        Constant link load torques in N m (unknown to the FDI).
    variants
        ``'full'`` (every signal, chapter 5) and/or ``'prototype'`` (q, theta_m, tau_J, i_q).
    fdi_params
        FDI parameters (default: the shipped file).

    Returns
    -------
    list of (str, ndarray)
        One ``(label, residuals)`` per run; residuals (n, N_RES), NaN where not evaluated.
        One simulation serves every variant of the same seed, trajectory, duration and load.
    """
    return [(label, out.residuals) for label, out in fault_free_outputs(
        seeds, trajectories, durations_s, loads_nm, variants, fdi_params)]


def fault_free_outputs(seeds: Iterable[int] = DEFAULT_SEEDS,
                       trajectories: Iterable[str] = TRAJECTORIES,
                       durations_s: Iterable[float] = DEFAULT_DURATIONS_S,
                       loads_nm: Iterable[float] = DEFAULT_LOADS_NM,
                       variants: Iterable[str] = tuple(VARIANTS),
                       fdi_params: FdiParams | None = None,
                       tolerances: ModelTolerances | None = None
                       ) -> list[tuple[str, FdiOutput]]:
    """As :func:`fault_free_residuals`, the whole :class:`FdiOutput` (with operating points).

    ``tolerances``: model tolerances whose terms the outputs carry (None: none).
    """
    fp = load_fdi_params() if fdi_params is None else fdi_params
    return [(label, recording_output(rec, fp, tolerances)) for label, rec in
            fault_free_recordings(seeds, trajectories, durations_s, loads_nm, variants)]


def fault_free_recordings(seeds: Iterable[int] = DEFAULT_SEEDS,
                          trajectories: Iterable[str] = TRAJECTORIES,
                          durations_s: Iterable[float] = DEFAULT_DURATIONS_S,
                          loads_nm: Iterable[float] = DEFAULT_LOADS_NM,
                          variants: Iterable[str] = tuple(VARIANTS)):
    """``(label, Recording)`` of simulated fault-free runs (one simulation per variant set)."""
    grid = simulated_run_labels(seeds, trajectories, durations_s, loads_nm, variants)
    from joint_fdi.evaluation.simulated_runs import recording_from_sim
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate
    cache: dict = {}
    for seed, traj, dur, load, variant in grid:
        key = (seed, traj, dur, load)
        if key not in cache:
            cache.clear()
            p = load_params(overrides={'trajectory.kind': traj, 'sim.seed': seed,
                                       'mechanics.load_torque_nm': load})
            cache[key] = simulate(p, dur)
        rec = recording_from_sim(cache[key], inputs=VARIANTS[variant])
        if variant == 'full_no_trace':
            rec.trace = None
        yield f'sim:{traj}:seed={seed}:load={load:g}Nm:{dur:g}s:{variant}', rec


def calibrate_from_runs(runs: Sequence[tuple[str, NDArray | FdiOutput]],
                        margin: float = DEFAULT_MARGIN, extra_sources: Iterable[str] = (),
                        fdi_params: FdiParams | None = None, dynamic: bool = True,
                        tolerances: ModelTolerances | None = None) -> Thresholds:
    """Thresholds from labelled runs (``margin`` x fault-free max per residual).

    Runs given as :class:`FdiOutput` (:func:`recording_output`) also get the dynamic and the
    change-test thresholds (unless ``dynamic`` is False); plain residual arrays (n, N_RES) the
    fixed ones only, with the change tests off (their statistics in such arrays were computed
    against thresholds that never flag: they say nothing).  ``tolerances``: the model
    tolerances the outputs' terms came from, recorded in the thresholds.  ``extra_sources`` are
    put before the run labels in ``calibrated_from`` (e.g. the command).  Raises
    :class:`~joint_fdi.core.thresholds.ThresholdError` on empty input or bad shapes.
    """
    runs = list(runs)
    if not runs:
        raise ThresholdError('calibration needs at least one fault-free run')
    sources = tuple(extra_sources) + tuple(label for label, _ in runs)
    if dynamic and all(isinstance(r, FdiOutput) for _, r in runs):
        fp = load_fdi_params() if fdi_params is None else fdi_params
        return calibrate_dynamic([(r.residuals, r.op, r.used_trace, r.tolerance)
                                  for _, r in runs], fp, margin=margin, sources=sources,
                                 tolerances=tolerances)
    runs = [(label, r.residuals if isinstance(r, FdiOutput) else r) for label, r in runs]
    with_trace = [r for label, r in runs if not label.endswith(':full_no_trace')]
    no_trace = [r for label, r in runs if label.endswith(':full_no_trace')]
    if not with_trace:
        raise ThresholdError('calibration needs at least one run besides full_no_trace')
    th = calibrate(with_trace, margin=margin, no_trace_runs=no_trace, sources=sources)
    return replace(th.fixed(), tolerances=tolerances)


def format_summary(th: Thresholds) -> str:
    """Per residual: unit, fault-free max and threshold, one line each."""
    lines = [f'{"residual":<18}{"unit":<10}{"fault-free max":>16}{"threshold":>14}']
    for i, name in enumerate(RESIDUAL_NAMES):
        ffm = th.fault_free_max[i]
        ffm_s = f'{ffm:.4g}' if math.isfinite(ffm) else 'not evaluated'
        thr = th.values[i]
        thr_s = f'{thr:.4g}' if math.isfinite(thr) else 'inf'
        lines.append(f'{name:<18}{RESIDUAL_UNITS[i]:<10}{ffm_s:>16}{thr_s:>14}')
    return '\n'.join(lines)


# ----------------------------------------------------------------------------- CLI
def parse_seeds(text: str) -> tuple[int, ...]:
    """``'0-4'``, ``'0,2,5'`` or ``'0-2,7'`` -> seeds (CalibrationError if malformed)."""
    out: list[int] = []
    for part in text.split(','):
        part = part.strip()
        try:
            if '-' in part:
                a, b = part.split('-', 1)
                lo, hi = int(a), int(b)
                if hi < lo:
                    raise ValueError
                out.extend(range(lo, hi + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise CalibrationError(f'--seeds: cannot read {part!r} (e.g. 0-4 or 0,2,5)') from None
    if not out or min(out) < 0:
        raise CalibrationError(f'--seeds: need seeds >= 0, got {text!r}')
    return tuple(out)


def _floats(text: str, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(',') if x.strip())
    except ValueError:
        raise CalibrationError(f'{what}: cannot read {text!r} (comma-separated numbers)') from None
    if not vals:
        raise CalibrationError(f'{what}: no value given')
    return vals


def _names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(',') if x.strip())


def build_parser() -> argparse.ArgumentParser:
    """The ``fdi_calibrate`` argument parser."""
    ap = argparse.ArgumentParser(
        prog='fdi_calibrate',
        description='Calibrate the FDI thresholds (margin x fault-free max per residual) from '
                    'fault-free bags and/or simulated fault-free runs.')
    ap.add_argument('bags', nargs='*',
                    help='fault-free recordings: rosbag2 bags (directories or files) or CSV logs')
    ap.add_argument('--mapping', help='topic or column mapping YAML for foreign bags and CSV '
                                      'logs (joint_fdi.io.sources)')
    ap.add_argument('--joint', type=int,
                    help="joint of a multi-joint log (the mapping's {joint} placeholder)")
    ap.add_argument('--simulate', action='store_true',
                    help='add simulated fault-free runs of the reference joint')
    ap.add_argument('--seeds', default='0-4', help='simulation seeds, e.g. 0-4 or 0,2,5')
    ap.add_argument('--trajectories', default='thesis,prototype',
                    help='simulated trajectories (thesis, prototype)')
    ap.add_argument('--duration-s', default=','.join(f'{d:g}' for d in DEFAULT_DURATIONS_S),
                    help='simulated duration(s) in s, comma-separated')
    ap.add_argument('--loads', default=','.join(f'{x:g}' for x in DEFAULT_LOADS_NM),
                    help='constant link load torque(s) in N m, comma-separated')
    ap.add_argument('--variants', default=','.join(VARIANTS),
                    help='FDI input variants: full (every signal), prototype (q, theta_m, '
                         'tau_j, i_q), full_no_trace (every signal without the per-PWM duties)')
    ap.add_argument('--check', metavar='THRESHOLDS', nargs='?', const='',
                    help='validate instead of calibrate: run the given runs against a '
                         "thresholds file ('' or none: the shipped one), print the largest "
                         '|r|/threshold per residual and the false alarms; exit 1 if any')
    ap.add_argument('--fixed', action='store_true',
                    help='fixed thresholds only (the thesis rule): no operating-point envelope, '
                         'no change tests')
    ap.add_argument('--margin', type=float, default=DEFAULT_MARGIN,
                    help='threshold = margin x fault-free max (>= 1)')
    ap.add_argument('--fdi-params', help='FDI parameter file (default: the shipped one)')
    ap.add_argument('--tolerances', default='',
                    help="model tolerances file (default: the shipped fdi_tolerances.yaml; "
                         "'none': no tolerance terms); written into the thresholds file. "
                         '--check uses the thresholds file\'s own')
    ap.add_argument('--out', help='thresholds YAML to write (default: the shipped '
                                  'config/fdi_thresholds.yaml)')
    return ap


def false_alarms(recordings, thresholds: Thresholds, fdi_params: FdiParams,
                 adapt: RateAdaptation | None = None) -> tuple[NDArray, NDArray, int, int]:
    """Fault-free recordings through the FDI with ``thresholds`` (the calibration's path).

    Returns per residual the largest |r|/threshold and the number of flagged samples, the
    number of samples with a non-empty isolation verdict, and the number of runs.
    """
    worst = np.zeros(N_RES)
    flagged = np.zeros(N_RES, dtype=np.int64)
    verdicts = runs = 0
    for _, rec in recordings:
        out = _core(fdi_params, thresholds, rec, adapt).run_recording(rec)
        with np.errstate(invalid='ignore', divide='ignore'):
            ratio = np.abs(out.residuals) / out.applied
        worst = np.fmax(worst, np.nanmax(ratio, axis=0, initial=0.0))
        flagged += out.flags.sum(axis=0)
        verdicts += sum(1 for v in out.verdict if v)
        runs += 1
    return worst, flagged, verdicts, runs


def read_recordings(paths: Sequence[str], mapping: str | None, fdi_params: FdiParams,
                    joint: int | None = None) -> tuple[list[tuple[str, Recording]],
                                                       RateAdaptation]:
    """The recordings of ``paths`` and the rate adaptation they share (as ``replay`` reads them).

    Raises :class:`CalibrationError` naming the file: missing, unreadable, or at another
    sample period than the others.
    """
    from joint_fdi.io.sources import read_source
    recs, periods = [], []
    for path in paths:
        if not Path(path).exists():
            raise CalibrationError(f'bag {path} does not exist')
        try:
            data = read_source(path, mapping, fdi_params, joint=joint, period_s=None)
        except (ValueError, RuntimeError, OSError) as err:
            raise CalibrationError(f'cannot read {path}: {err}') from err
        if data.error is not None:
            raise CalibrationError(f'cannot read {path}: {data.error}')
        if data.recording.n == 0:
            raise CalibrationError(f'{path}: no FDI sample in the recording')
        timing = getattr(data, 'timing', None)
        periods.append(timing.period_s if timing is not None
                       else fdi_params.processing.sample_period_s)
        recs.append((f'bag:{path}', data.recording))
    return recs, _shared_adaptation(fdi_params, periods, paths)


def _shared_adaptation(fdi_params: FdiParams, periods: Sequence[float],
                       paths: Sequence[str]) -> RateAdaptation:
    """One processing for every recording: their periods agree with the first's to 1 %."""
    own = fdi_params.processing.sample_period_s
    if not periods:
        return for_period(fdi_params, own)
    ref = float(periods[0])
    for path, per in zip(paths[1:], periods[1:]):
        if abs(per - ref) > 0.01 * ref:
            raise CalibrationError(f'{path}: sampled every {per:.6g} s, {paths[0]} every '
                                   f'{ref:.6g} s: calibrate each rate on its own')
    try:
        return for_period(fdi_params, ref)
    except ValueError as err:
        raise CalibrationError(f'{paths[0]}: {err}') from err


def _tolerances(text: str) -> ModelTolerances | None:
    if text.strip().lower() == 'none':
        return None
    return ModelTolerances.load(text or None)


def _simulated(args):
    return fault_free_recordings(
        parse_seeds(args.seeds), _names(args.trajectories),
        _floats(args.duration_s, '--duration-s'), _floats(args.loads, '--loads'),
        _names(args.variants))


def _inputs(args, fp: FdiParams) -> tuple[list, RateAdaptation]:
    """The recordings of the command line (lazy for the simulated ones) and their processing."""
    recs, adapt = read_recordings(args.bags, args.mapping, fp, args.joint)
    if args.simulate:
        if adapt.period_s != fp.processing.sample_period_s:
            raise CalibrationError(
                f'the recordings are sampled every {adapt.period_s:.6g} s, the simulation every '
                f'{fp.processing.sample_period_s:.6g} s: calibrate them separately')
        # validate the grid before any run (bad options: exit 2, nothing simulated)
        simulated_run_labels(parse_seeds(args.seeds), _names(args.trajectories),
                             _floats(args.duration_s, '--duration-s'),
                             _floats(args.loads, '--loads'), _names(args.variants))
        recs = itertools.chain(recs, _simulated(args))
    return recs, adapt


def _check(args, fp: FdiParams) -> int:
    """``--check``: fault-free runs against a thresholds file; 1 if anything flags."""
    th = Thresholds.load(args.check or None)
    recs, adapt = _inputs(args, fp)
    worst, flagged, verdicts, runs = false_alarms(recs, th, fp, adapt)
    print(f'{runs} fault-free runs against {args.check or "the shipped thresholds"}')
    print(f'{"residual":17s} {"max |r|/threshold":>18s} {"flagged samples":>16s}')
    for i, name in enumerate(RESIDUAL_NAMES):
        print(f'{name:17s} {worst[i]:18.3f} {flagged[i]:16d}')
    total = int(flagged.sum())
    print(f'false alarms: {total} flagged samples, {verdicts} samples with a verdict, '
          f'in {runs} runs')
    return 1 if total or verdicts else 0


def _command_line(argv: Sequence[str]) -> str:
    return 'fdi_calibrate ' + ' '.join(argv)


def _calibrate(args, argv: Sequence[str], fp: FdiParams) -> tuple[Thresholds, int]:
    """Calibrate on the command line's recordings: (thresholds, number of runs)."""
    tol = _tolerances(args.tolerances)
    recs, adapt = _inputs(args, fp)
    runs = [(label, recording_output(rec, fp, tol, adapt)) for label, rec in recs]
    th = calibrate_from_runs(runs, margin=args.margin,
                             extra_sources=(f'command: {_command_line(argv)}',),
                             fdi_params=adapt.params, dynamic=not args.fixed, tolerances=tol)
    return th, len(runs)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``fdi_calibrate``; returns 0, or 2 on bad input (nothing written)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        if not args.bags and not args.simulate:
            raise CalibrationError('nothing to calibrate on: give fault-free bags and/or '
                                   '--simulate')
        if not (math.isfinite(args.margin) and args.margin >= 1.0):
            raise CalibrationError(f'--margin must be a number >= 1, got {args.margin!r}')
        fp = load_fdi_params(args.fdi_params)
        if args.check is not None:
            return _check(args, fp)
        th, n_runs = _calibrate(args, argv, fp)
    except (CalibrationError, ThresholdError, FdiParameterError, RecordingError, FdiError,
            ToleranceError) as err:
        return fail('fdi_calibrate', err)
    out = Path(args.out) if args.out else None
    if out is None:
        from joint_fdi.core.thresholds import default_thresholds_path
        out = default_thresholds_path()
    print(f'{n_runs} fault-free runs, margin {args.margin:g}')
    print(format_summary(th))
    return write_outputs('fdi_calibrate', out, lambda: th.save(out))


if __name__ == '__main__':
    sys.exit(main())
