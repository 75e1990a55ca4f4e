"""Residual thresholds: calibrated from fault-free runs, stored in YAML, applied as flags.

Calibration (thesis 5.1: "each threshold must be adapted to the power of noise ... the objective
is ... zero false positive detection"): for every residual the threshold is ``margin`` times the
largest |r| seen over all fault-free calibration runs (never below ``floor`` of its unit).  A flag
is raised where ``|r| > threshold`` (NaN, i.e. not evaluated, never flags).

The line-current observer is exact only when the drive publishes its per-PWM duties (the duty
trace); on the period-mean duties alone (CSV logs, foreign bags) its residuals are ten times
coarser.  Those residuals (:data:`TRACE_RESIDUALS`) therefore carry a second threshold,
``threshold_no_trace``, calibrated on fault-free runs without the trace and used for every sample
the observer ran without one.

Dynamic thresholds (thesis outlook 7.2): the model errors of observers, parity equations and
estimators grow with the motion, so a fixed threshold set by the fastest moment of the
calibration is blind at rest.  For those residuals the calibration also fits the smallest
operating-point envelope ``a + b . op`` (``op`` = |dq^|, |ddq^|, |tau_J|, |dtheta_m/N| and the
nearness to a velocity reversal, :data:`joint_fdi.core.residual_kernel.OP_NAMES`; a, b >= 0)
above every fault-free |r|, by linear programming (scipy HiGHS) on the runs' block maxima and
then on every sample the fit still misses, times the margin: ``min(fixed, margin (a + b . op))``
is never above the fixed threshold and, like it, above *every* fault-free residual of the
calibration -- the calibration runs checked against their own thresholds flag nothing.

The bus fit's shares (``est_u_dc``, ``est_u_bus``) are exactly 0 on a fault-free bus wherever
the currents cannot resolve the reading's noise, so their fault-free maximum sets no scale:
their thresholds are at least ``lim_u_dc``'s (:data:`BUS_SHARES`), no finer than the bus check.

Model tolerances (:mod:`joint_fdi.core.tolerances`): the FDI adds, per sample, the deviation the
model's declared (or identified) uncertainty explains, ``tol(t)``; the threshold that flags is
``min(fixed, margin (a + b . op)) + tol(t)`` (:class:`joint_fdi.core.detector.FdiCore`).  The
tolerances a thresholds file was calibrated with travel in it (``model_tolerances``).

The change statistics (``cusum_*``, ``glr_*``) run on the residuals normalized by the calibrated
thresholds, beyond the tolerance term (:mod:`joint_fdi.core.change_detection`).  Their thresholds
are margin x the larger of two fault-free maxima: on those normalized residuals (what the FDI
computes on the calibration runs: none of them flags) and on the residuals normalized without
the tolerance term -- a joint whose parameters use up its tolerance leaves the full noise beyond
it, which the calibration must have seen.  :meth:`Thresholds.fixed` gives the thesis's fixed
thresholds (change tests off).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
import math
from pathlib import Path

import numba
import numpy as np
from numpy.typing import NDArray
import yaml

from joint_fdi.core.residual_kernel import N_OP
from joint_fdi.core.signals import (
    CHANGE_SLICE, N_KERNEL, N_RES, RESIDUAL_INDEX, RESIDUAL_NAMES, RESIDUAL_UNITS, RESIDUALS,
)
from joint_fdi.core.tolerances import ModelTolerances, ToleranceError

#: residuals that get an operating-point envelope: model residuals of the kernel
#: (not the direct quotients est_k, est_n: they are singular where the deflection or the link
#: position crosses zero, which no operating point describes)
DYNAMIC = tuple(i for i, r in enumerate(RESIDUALS[:N_KERNEL])
                if r.method in ('estimation', 'observers', 'parity')
                and r.name not in ('est_k', 'est_n', 'est_u_dc', 'est_u_bus'))
#: the bus fit's shares of the reading's deviation (est_u_dc, est_u_bus): no finer than the
#: bus check itself (their threshold is at least lim_u_dc's): a fault-free bus fit is exactly 0
#: wherever the currents cannot resolve the reading's noise, which sets no scale
BUS_SHARES = (RESIDUAL_INDEX['est_u_dc'], RESIDUAL_INDEX['est_u_bus'])
BLOCK = 10        # samples per block maximum in the envelope fit
#: smallest change-test threshold (in thresholds) at :data:`CHANGE_FLOOR_PERIOD_S` and slower:
#: a CUSUM must have gathered two thresholds above the drift, a GLR a mean shift of one
#: threshold over two samples (:func:`change_floor`)
CHANGE_FLOOR = np.array([2.0 if r.name.startswith('cusum_') else 1.0 for r in RESIDUALS])
#: sample period [s] below which the floors grow with the rate (so that they stay a duration)
CHANGE_FLOOR_PERIOD_S = 1e-3
_CUSUM = np.array([r.name.startswith('cusum_') for r in RESIDUALS])


def change_floor(params, cusum_min_s: float = 0.0) -> NDArray[np.float64]:
    """The change tests' smallest thresholds for the sample period of ``params``.

    Counted in samples, a floor is a duration that shrinks with the rate: :data:`CHANGE_FLOOR`
    (2 thresholds of a CUSUM) is 2.7 ms of a residual at its threshold at 1 kHz, 0.5 ms at
    5 kHz.  Faster than :data:`CHANGE_FLOOR_PERIOD_S` the floors therefore scale with the rate
    (x ``CHANGE_FLOOR_PERIOD_S / T_s``); at 1 kHz and slower they are :data:`CHANGE_FLOOR`.
    ``cusum_min_s`` > 0 also keeps every CUSUM from flagging an excursion of its base residual
    shorter than that at the threshold: floor ``(1 - drift) cusum_min_s / T_s``.  A
    commissioning sets it (:data:`joint_fdi.offline.commissioning.CUSUM_MIN_S`): a few seconds
    of one joint do not hold every transient of a joint at rest, which 60 calibration runs
    do.  Shorter excursions beyond the threshold are the fixed threshold's.
    """
    pr = params.processing
    ts = pr.sample_period_s
    floor = CHANGE_FLOOR * max(1.0, CHANGE_FLOOR_PERIOD_S / ts)
    if cusum_min_s > 0.0:
        floor = np.where(_CUSUM, np.maximum(floor, (1.0 - pr.cusum_drift) * cusum_min_s / ts),
                         floor)
    return floor

DEFAULT_MARGIN = 1.5
#: residuals whose accuracy depends on the drive's duty trace
TRACE_RESIDUALS = ('obs_i1', 'obs_i2', 'obs_i3', 'est_u_dc', 'est_u_bus')
_TRACE_IDX = np.array([RESIDUAL_INDEX[n] for n in TRACE_RESIDUALS])
_TRACE_MASK = np.zeros(N_RES, dtype=bool)
_TRACE_MASK[_TRACE_IDX] = True
OP_LABELS = ('|dq^| (rad/s)', '|ddq^| (rad/s^2)', '|tau_J| (N m)', '|dtheta_m/N| (rad/s)',
             'near rest (-)')


class ThresholdError(ValueError):
    """A threshold file or value is invalid; the message names the residual."""


@dataclass(frozen=True)
class Thresholds:
    """One threshold per residual (inf = never flags), with how they were obtained."""

    values: NDArray[np.float64]
    margin: float = DEFAULT_MARGIN
    fault_free_max: NDArray[np.float64] = field(
        default_factory=lambda: np.full(N_RES, np.nan))
    sources: tuple = ()
    #: thresholds for samples without a duty trace (differ for TRACE_RESIDUALS only); None: same
    values_no_trace: NDArray[np.float64] | None = None
    #: operating-point envelope (already times the margin): base (N_RES,), slopes (N_RES, N_OP);
    #: None = fixed thresholds only
    dyn_base: NDArray[np.float64] | None = None
    dyn_slopes: NDArray[np.float64] | None = None
    #: the model tolerances whose terms the FDI adds (those of the calibration); None: none
    tolerances: ModelTolerances | None = None

    def __post_init__(self) -> None:
        if (self.dyn_base is None) != (self.dyn_slopes is None):
            raise ThresholdError('dynamic thresholds need both base and slopes')
        if self.dyn_base is not None:
            b = np.asarray(self.dyn_base, np.float64)
            sl = np.asarray(self.dyn_slopes, np.float64)
            if b.shape != (N_RES,) or sl.shape != (N_RES, N_OP):
                raise ThresholdError(f'dynamic thresholds must be ({N_RES},) and ({N_RES}, '
                                     f'{N_OP}), got {b.shape} and {sl.shape}')
            if not (np.all(b > 0.0) and np.all(sl >= 0.0)):
                raise ThresholdError('dynamic threshold bases must be > 0 and slopes >= 0')
            object.__setattr__(self, 'dyn_base', b)
            object.__setattr__(self, 'dyn_slopes', sl)
        if self.values_no_trace is None:
            object.__setattr__(self, 'values_no_trace', np.asarray(self.values, np.float64))
        nt = np.asarray(self.values_no_trace, dtype=np.float64)
        if nt.shape != (N_RES,) or not np.all(nt > 0.0):
            raise ThresholdError('thresholds without duty trace must be N_RES values > 0')
        v = np.asarray(self.values, dtype=np.float64)
        if v.shape != (N_RES,):
            raise ThresholdError(f'need {N_RES} thresholds, got shape {v.shape}')
        bad = np.flatnonzero(~(v > 0.0))
        if bad.size:
            raise ThresholdError(f'threshold of {RESIDUAL_NAMES[bad[0]]} must be > 0, '
                                 f'got {v[bad[0]]!r}')
        if not (math.isfinite(self.margin) and self.margin >= 1.0):
            raise ThresholdError(f'margin must be >= 1, got {self.margin!r}')

    @property
    def dynamic(self) -> bool:
        """Whether operating-point thresholds apply."""
        return self.dyn_base is not None

    def fixed_mask(self) -> NDArray[np.bool_]:
        """Per residual: whether its threshold has no operating-point term."""
        if self.dyn_slopes is None:
            return np.ones(N_RES, dtype=bool)
        return ~(np.asarray(self.dyn_slopes) > 0.0).any(axis=1)

    def fixed(self) -> Thresholds:
        """The fixed thresholds alone (the thesis's rule; the change tests never flag)."""
        v = np.asarray(self.values, np.float64).copy()
        nt = np.asarray(self.values_no_trace, np.float64).copy()
        v[CHANGE_SLICE] = np.inf
        nt[CHANGE_SLICE] = np.inf
        return Thresholds(values=v, margin=self.margin, fault_free_max=self.fault_free_max,
                          sources=self.sources, values_no_trace=nt, tolerances=self.tolerances)

    def applied(self, used_trace=True, op: NDArray[np.float64] | None = None
                ) -> NDArray[np.float64]:
        """The thresholds of one sample (``op`` (N_OP,)) or of (n,) samples (``op`` (n, N_OP)).

        ``used_trace``: per sample, whether the line-current observer ran on a duty trace;
        where not, :attr:`values_no_trace` apply (and no envelope for those residuals).
        """
        used = np.asarray(used_trace, dtype=bool)
        if self.dyn_base is None or op is None:
            return np.where(used[..., None], self.values, self.values_no_trace)
        op = np.asarray(op, np.float64)
        one = op.ndim == 1
        op2 = op.reshape(1, N_OP) if one else op
        u2 = np.broadcast_to(used, (op2.shape[0],)).astype(np.uint8)
        out = np.empty((op2.shape[0], N_RES))
        _applied(self.values, self.values_no_trace, self.dyn_base, self.dyn_slopes, _TRACE_MASK,
                 u2, op2, out)
        return out[0] if one else out

    def flags(self, r: NDArray[np.float64], used_trace=True,
              op: NDArray[np.float64] | None = None) -> NDArray[np.bool_]:
        """Fault flags ``|r| > threshold`` of one residual vector or an (n, N_RES) array.

        ``used_trace``: per sample (bool or (n,) bools), see :meth:`applied`; ``op`` the
        operating point(s) for the dynamic thresholds (None: fixed thresholds).
        """
        if r.ndim == 2:
            used = np.broadcast_to(np.asarray(used_trace, dtype=bool), (r.shape[0],))
        else:
            used = np.asarray(used_trace, dtype=bool)
        thr = self.applied(used, op)
        with np.errstate(invalid='ignore'):
            return np.abs(r) > thr

    def threshold(self, used_trace: bool = True) -> NDArray[np.float64]:
        """The threshold vector that applies with / without a duty trace."""
        return self.values if used_trace else self.values_no_trace

    def to_yaml(self) -> str:
        """The YAML document :meth:`from_yaml` reads."""
        res = {}
        for i, name in enumerate(RESIDUAL_NAMES):
            ent = {'threshold': _num(self.values[i]), 'unit': RESIDUAL_UNITS[i]}
            if math.isfinite(self.fault_free_max[i]):
                ent['fault_free_max'] = _num(self.fault_free_max[i])
            if self.values_no_trace[i] != self.values[i]:
                ent['threshold_no_trace'] = _num(self.values_no_trace[i])
            if self.dyn_base is not None and math.isfinite(self.dyn_base[i]):
                ent['dynamic'] = {'base': _num(self.dyn_base[i]),
                                  'slopes': [_num(x) for x in self.dyn_slopes[i]]}
            res[name] = ent
        body = {'margin': self.margin, 'calibrated_from': list(self.sources),
                'operating_point': list(OP_LABELS)}
        if self.tolerances is not None:
            body['model_tolerances'] = self.tolerances.to_mapping()
        body['residuals'] = res
        return yaml.safe_dump({'fdi_thresholds': body}, sort_keys=False)

    def save(self, path: str | Path) -> None:
        """Write the thresholds file."""
        Path(path).write_text(
            '# FDI thresholds: margin x the largest |residual| over the fault-free runs listed,\n'
            '# plus the model_tolerances terms per sample. Regenerate: the command in\n'
            '# calibrated_from (fdi_calibrate <fault-free bags or simulated runs> --out <file>)\n'
            + self.to_yaml())

    @classmethod
    def from_yaml(cls, text: str, source: str = '<yaml>') -> Thresholds:
        """Parse a thresholds document; every residual must be present, none unknown."""
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise ThresholdError(f'{source}: not YAML: {err}') from err
        if not isinstance(doc, Mapping) or not isinstance(doc.get('fdi_thresholds'), Mapping):
            raise ThresholdError(f'{source}: expected a mapping "fdi_thresholds"')
        body = doc['fdi_thresholds']
        res = body.get('residuals')
        if not isinstance(res, Mapping):
            raise ThresholdError(f'{source}: fdi_thresholds.residuals must be a mapping')
        unknown = sorted(set(res) - set(RESIDUAL_NAMES))
        if unknown:
            raise ThresholdError(f'{source}: unknown residual {unknown[0]!r}')
        vals = np.full(N_RES, np.nan)
        ffm = np.full(N_RES, np.nan)
        no_trace = np.full(N_RES, np.nan)
        dyn_b = np.full(N_RES, np.inf)
        dyn_s = np.zeros((N_RES, N_OP))
        any_dyn = False
        for name in RESIDUAL_NAMES:
            ent = res.get(name)
            if not isinstance(ent, Mapping) or 'threshold' not in ent:
                raise ThresholdError(f'{source}: residual {name}: missing threshold')
            vals[RESIDUAL_INDEX[name]] = _parse(ent['threshold'], f'{source}: {name}.threshold')
            no_trace[RESIDUAL_INDEX[name]] = _parse(ent.get('threshold_no_trace',
                                                            ent['threshold']),
                                                    f'{source}: {name}.threshold_no_trace')
            if 'fault_free_max' in ent:
                ffm[RESIDUAL_INDEX[name]] = _parse(ent['fault_free_max'],
                                                   f'{source}: {name}.fault_free_max')
            dyn = ent.get('dynamic')
            if dyn is not None:
                i = RESIDUAL_INDEX[name]
                if not isinstance(dyn, Mapping) or not isinstance(dyn.get('slopes'), list) \
                        or len(dyn['slopes']) != N_OP:
                    raise ThresholdError(f'{source}: {name}.dynamic needs base and {N_OP} '
                                         'slopes')
                dyn_b[i] = _parse(dyn.get('base'), f'{source}: {name}.dynamic.base')
                dyn_s[i] = [_parse(x, f'{source}: {name}.dynamic.slopes') for x in dyn['slopes']]
                any_dyn = True
        margin = _parse(body.get('margin', DEFAULT_MARGIN), f'{source}: margin')
        src = body.get('calibrated_from') or []
        if not isinstance(src, list):
            raise ThresholdError(f'{source}: calibrated_from must be a list')
        tol = None
        if body.get('model_tolerances') is not None:
            try:
                tol = ModelTolerances.from_mapping(body['model_tolerances'],
                                                   f'{source}: model_tolerances')
            except ToleranceError as err:
                raise ThresholdError(str(err)) from err
        try:
            return cls(values=vals, margin=margin, fault_free_max=ffm,
                       sources=tuple(str(s) for s in src), values_no_trace=no_trace,
                       dyn_base=dyn_b if any_dyn else None,
                       dyn_slopes=dyn_s if any_dyn else None, tolerances=tol)
        except ThresholdError as err:
            raise ThresholdError(f'{source}: {err}') from err

    @classmethod
    def load(cls, path: str | Path | None = None) -> Thresholds:
        """Load a thresholds file (default: the one shipped with the package)."""
        p = Path(path) if path is not None else default_thresholds_path()
        try:
            text = p.read_text()
        except OSError as err:
            raise ThresholdError(f'cannot read thresholds file {p}: {err}') from err
        return cls.from_yaml(text, str(p))


@numba.njit(cache=True, error_model='numpy')
def _applied(values, no_trace, base, slopes, trace_mask, used, op, out) -> None:
    """min(fixed, envelope) per sample (one compiled loop: a sample and a batch agree)."""
    for j in range(op.shape[0]):
        for i in range(values.shape[0]):
            fixed = values[i] if used[j] else no_trace[i]
            if not (used[j] or not trace_mask[i]):
                out[j, i] = fixed
                continue
            env = base[i]
            for k in range(op.shape[1]):
                env += op[j, k] * slopes[i, k]
            out[j, i] = fixed if fixed < env else env


def _num(x: float):
    return float(x) if math.isfinite(x) else '.inf'


def _parse(v, where: str) -> float:
    if isinstance(v, str) and v.strip().lower() in ('.inf', 'inf'):
        return math.inf
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ThresholdError(f'{where} must be a number, got {v!r}')
    return float(v)


def default_thresholds_path() -> Path:
    """The calibrated thresholds shipped with the package."""
    return Path(str(resources.files('joint_fdi') / 'config' / 'fdi_thresholds.yaml'))


def calibrate(residual_runs: Iterable[NDArray[np.float64]], margin: float = DEFAULT_MARGIN,
              floor: NDArray[np.float64] | None = None, sources: Iterable[str] = (),
              no_trace_runs: Iterable[NDArray[np.float64]] = ()) -> Thresholds:
    """Thresholds from fault-free residual arrays (each (n, N_RES), NaN = not evaluated).

    A residual never evaluated in any run gets threshold inf (it cannot flag what it never saw).
    ``no_trace_runs`` (runs whose line-current observer had no duty trace) set the
    ``threshold_no_trace`` of :data:`TRACE_RESIDUALS`; without them those are inf.
    """
    no_trace_runs = list(no_trace_runs)
    base = _calibrate(residual_runs, margin, floor)
    vals, ffm = base
    nt = vals.copy()
    nt[_TRACE_IDX] = np.inf
    if no_trace_runs:
        nt[_TRACE_IDX] = _calibrate(no_trace_runs, margin, floor)[0][_TRACE_IDX]
    return Thresholds(values=vals, margin=margin, fault_free_max=ffm, sources=tuple(sources),
                      values_no_trace=nt)


def _calibrate(residual_runs, margin, floor):
    if not (math.isfinite(margin) and margin >= 1.0):
        raise ThresholdError(f'margin must be >= 1, got {margin!r}')
    peak = np.full(N_RES, -np.inf)
    count = 0
    for r in residual_runs:
        r = np.asarray(r, dtype=np.float64)
        if r.ndim != 2 or r.shape[1] != N_RES:
            raise ThresholdError(f'residual run must have shape (n, {N_RES}), got {r.shape}')
        count += 1
        with np.errstate(invalid='ignore'):
            m = np.nanmax(np.abs(r), axis=0, initial=-np.inf)
        peak = np.maximum(peak, m)
    if count == 0:
        raise ThresholdError('calibration needs at least one fault-free run')
    seen = np.isfinite(peak)
    ffm = np.where(seen, peak, np.nan)
    floor = np.zeros(N_RES) if floor is None else np.asarray(floor, dtype=np.float64)
    vals = np.where(seen, np.maximum(margin * np.where(seen, peak, 0.0), floor), np.inf)
    vals = np.where(vals > 0.0, vals, np.where(seen, np.maximum(floor, 1e-12), np.inf))
    lim = vals[RESIDUAL_INDEX['lim_u_dc']]
    if math.isfinite(lim):
        for i in BUS_SHARES:
            if seen[i]:
                vals[i] = max(vals[i], lim)
    return vals, ffm


def block_maxima(r: NDArray[np.float64], op: NDArray[np.float64], block: int = BLOCK
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per block of ``block`` samples the largest finite |r| and the operating point there."""
    n = (r.shape[0] // block) * block
    if n == 0:
        return np.empty(0), np.empty((0, N_OP))
    a = np.abs(r[:n]).reshape(-1, block)
    ok = np.isfinite(a).any(axis=1)
    a = np.where(np.isfinite(a), a, -1.0)[ok]
    j = np.argmax(a, axis=1)
    rows = np.flatnonzero(ok) * block + j
    return a[np.arange(a.shape[0]), j], np.asarray(op[:n], np.float64)[rows]


def fit_envelope(peaks: NDArray[np.float64], op: NDArray[np.float64]
                 ) -> tuple[float, NDArray[np.float64]]:
    """The smallest mean ``a + b . op`` with ``a + b . op_s >= peak_s`` for all s (a, b >= 0).

    A linear programme (scipy HiGHS); ``op`` columns are scaled to [0, 1] for conditioning.
    """
    from scipy.optimize import linprog
    peaks = np.asarray(peaks, np.float64)
    op = np.asarray(op, np.float64)
    if peaks.size == 0 or not np.all(np.isfinite(op)):
        raise ThresholdError('envelope fit needs finite operating points and peaks')
    scale = np.max(op, axis=0)
    scale = np.where(scale > 0.0, scale, 1.0)
    x = op / scale
    c = np.concatenate(([1.0], x.mean(axis=0)))
    a_ub = -np.hstack([np.ones((x.shape[0], 1)), x])
    res = linprog(c, A_ub=a_ub, b_ub=-peaks, bounds=[(0.0, None)] * (1 + N_OP),
                  method='highs')
    if res.status != 0:
        raise ThresholdError(f'envelope fit failed: {res.message}')
    base = float(res.x[0])
    slopes = res.x[1:] / scale
    # numerical slack of the solver: lift the envelope onto the highest point it misses
    short = peaks - (base + op @ slopes)
    base += max(0.0, float(short.max()))
    return max(base, 1e-12), np.maximum(slopes, 0.0)


def calibrate_dynamic(runs: Sequence, params, margin: float = DEFAULT_MARGIN,
                      floor: NDArray[np.float64] | None = None, sources: Iterable[str] = (),
                      tolerances: ModelTolerances | None = None,
                      cusum_min_s: float = 0.0) -> Thresholds:
    """Fixed, dynamic and change-test thresholds from fault-free runs.

    ``runs``: ``(residuals (n, N_RES), op (n, N_OP), used_trace (n,)[, tol (n, N_RES)])`` per
    run, as :class:`joint_fdi.core.detector.FdiOutput` gives them with infinite thresholds
    (``tol``: its model-tolerance terms, :attr:`FdiOutput.tolerance`; None or missing: 0).
    Runs without a duty trace (``used_trace`` all False while the line-current observer ran)
    set ``threshold_no_trace`` of :data:`TRACE_RESIDUALS`.  ``tolerances``: the ones the runs'
    ``tol`` came from, recorded in the result (the FDI adds their terms).  The change tests'
    thresholds are at least :func:`change_floor` ``(params, cusum_min_s)``.
    """
    runs = [_run_arrays(run) for run in runs]
    if not runs:
        raise ThresholdError('calibration needs at least one fault-free run')
    obs = _TRACE_IDX[0]
    no_trace = [k for k, (r, _, u, _) in enumerate(runs)
                if not u.any() and np.isfinite(r[:, obs]).any()]
    with_trace = [k for k in range(len(runs)) if k not in no_trace]
    if not with_trace:
        raise ThresholdError('calibration needs at least one run with the duty trace')
    fixed = calibrate([runs[k][0] for k in with_trace], margin=margin, floor=floor,
                      no_trace_runs=[runs[k][0] for k in no_trace], sources=sources)
    base, slopes = _envelopes([runs[k] for k in with_trace], margin)
    values = fixed.values.copy()
    nt = fixed.values_no_trace.copy()
    ffm = fixed.fault_free_max.copy()
    interim = Thresholds(values=values, margin=margin, values_no_trace=nt, dyn_base=base,
                         dyn_slopes=slopes)
    peak = _change_peaks(runs, interim, params)
    change = CHANGE_SLICE
    seen = np.isfinite(peak[change]) & (peak[change] >= 0.0)
    values[change] = np.where(seen, np.maximum(margin * np.maximum(peak[change], 0.0),
                                               change_floor(params, cusum_min_s)[change]),
                                    np.inf)
    nt[change] = values[change]
    ffm[change] = np.where(seen, peak[change], np.nan)
    return Thresholds(values=values, margin=margin, fault_free_max=ffm, sources=fixed.sources,
                      values_no_trace=nt, dyn_base=base, dyn_slopes=slopes,
                      tolerances=tolerances)


def _run_arrays(run) -> tuple:
    if len(run) not in (3, 4):
        raise ThresholdError('a calibration run is (residuals, op, used_trace[, tol])')
    r, op, u = (np.asarray(run[0], np.float64), np.asarray(run[1], np.float64),
                np.asarray(run[2], bool))
    tol = run[3] if len(run) == 4 else None
    n = r.shape[0] if r.ndim == 2 else -1
    if r.ndim != 2 or r.shape[1] != N_RES or op.shape != (n, N_OP) or u.shape != (n,):
        raise ThresholdError(f'a calibration run needs residuals (n, {N_RES}), op (n, {N_OP}) '
                             f'and used_trace (n,), got {r.shape}, {op.shape}, {u.shape}')
    if tol is not None:
        tol = np.asarray(tol, np.float64)
        if tol.shape != r.shape:
            raise ThresholdError(f'tolerance terms must be {r.shape}, got {tol.shape}')
    return r, op, u, tol


#: rounds of adding the samples an envelope misses before its base is lifted onto the rest
ENVELOPE_ROUNDS = 8


def _envelopes(runs: Sequence[tuple], margin: float) -> tuple:
    """Per dynamic residual: margin x the envelope over every sample of the runs.

    Fitted on the block maxima; the samples the fit misses (the blocks' other samples, a
    shorter last block) are added as constraints and the fit repeated; whatever a last round
    still misses (the solver's slack) lifts the base.
    """
    base = np.full(N_RES, np.inf)
    slopes = np.zeros((N_RES, N_OP))
    for i in DYNAMIC:
        col = np.concatenate([r[:, i] if i not in _TRACE_IDX else np.where(u, r[:, i], np.nan)
                              for r, _, u, _ in runs])
        ops = np.concatenate([op for _, op, _, _ in runs])
        fin = np.isfinite(col) & np.all(np.isfinite(ops), axis=1)
        col, ops = np.abs(col[fin]), ops[fin]
        p, o = block_maxima(col, ops)
        if p.size == 0:
            continue
        for _ in range(ENVELOPE_ROUNDS):
            a, b = fit_envelope(p, o)
            short = col - (a + ops @ b)
            miss = short > 1e-12 * max(float(col.max()), 1e-300)
            if not miss.any():
                break
            p, o = np.concatenate([p, col[miss]]), np.concatenate([o, ops[miss]])
        a += max(0.0, float(np.max(col - (a + ops @ b), initial=0.0)))
        base[i], slopes[i] = margin * a, margin * b
    return base, slopes


def _change_peaks(runs: Sequence[tuple], interim: Thresholds, params) -> NDArray[np.float64]:
    """The change statistics' fault-free maxima, normalized beyond and without the tolerance."""
    from joint_fdi.core.change_detection import ChangeDetector
    peak = np.full(N_RES, -np.inf)
    for r, op, u, tol in runs:
        thr = interim.applied(u, op)
        for t in ((None,) if tol is None else (None, tol)):
            rc = r.copy()
            ChangeDetector(params).run(rc, thr, t)
            with np.errstate(invalid='ignore'):
                peak = np.fmax(peak, np.nanmax(np.abs(rc), axis=0, initial=-np.inf))
    return peak
