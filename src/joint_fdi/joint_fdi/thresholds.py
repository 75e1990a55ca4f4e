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
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
import yaml
from numpy.typing import NDArray

from joint_fdi.signals import RESIDUAL_INDEX, RESIDUAL_NAMES, RESIDUAL_UNITS, N_RES

DEFAULT_MARGIN = 1.5
#: residuals whose accuracy depends on the drive's duty trace
TRACE_RESIDUALS = ('obs_i1', 'obs_i2', 'obs_i3')
_TRACE_IDX = np.array([RESIDUAL_INDEX[n] for n in TRACE_RESIDUALS])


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

    def __post_init__(self) -> None:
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

    def flags(self, r: NDArray[np.float64], used_trace=True) -> NDArray[np.bool_]:
        """Fault flags ``|r| > threshold`` of one residual vector or an (n, N_RES) array.

        ``used_trace``: per sample (bool or (n,) bools), whether the line-current observer ran
        on a duty trace; where not, :attr:`values_no_trace` apply.
        """
        used = np.asarray(used_trace, dtype=bool)
        thr = np.where(used[..., None], self.values, self.values_no_trace) if r.ndim == 2 \
            else (self.values if bool(used) else self.values_no_trace)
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
            res[name] = ent
        doc = {'fdi_thresholds': {'margin': self.margin, 'calibrated_from': list(self.sources),
                                  'residuals': res}}
        return yaml.safe_dump(doc, sort_keys=False)

    def save(self, path: str | Path) -> None:
        """Write the thresholds file."""
        Path(path).write_text(
            '# FDI thresholds: margin x the largest |residual| over the fault-free runs listed.\n'
            '# Regenerate with: fdi_calibrate <fault-free bags or simulated runs> --out <file>\n'
            + self.to_yaml())

    @classmethod
    def from_yaml(cls, text: str, source: str = '<yaml>') -> 'Thresholds':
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
        margin = _parse(body.get('margin', DEFAULT_MARGIN), f'{source}: margin')
        src = body.get('calibrated_from') or []
        if not isinstance(src, list):
            raise ThresholdError(f'{source}: calibrated_from must be a list')
        try:
            return cls(values=vals, margin=margin, fault_free_max=ffm,
                       sources=tuple(str(s) for s in src), values_no_trace=no_trace)
        except ThresholdError as err:
            raise ThresholdError(f'{source}: {err}') from err

    @classmethod
    def load(cls, path: str | Path | None = None) -> 'Thresholds':
        """Load a thresholds file (default: the one shipped with the package)."""
        p = Path(path) if path is not None else default_thresholds_path()
        try:
            text = p.read_text()
        except OSError as err:
            raise ThresholdError(f'cannot read thresholds file {p}: {err}') from err
        return cls.from_yaml(text, str(p))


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
    return vals, ffm
