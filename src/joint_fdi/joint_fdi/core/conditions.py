"""Slow physical drifts of the joint, tracked as conditions: reported, never flagged.

A real joint changes slowly while it works: the winding warms and its resistance rises
(copper +0.39 %/K), the magnet loses some flux when warm (the torque and BEMF constants fall),
the gear's friction falls as its grease warms, a battery bus sags from 54 towards 42 V.  None of
these is a fault as long as it stays within the model's declared tolerance
(:mod:`joint_fdi.core.tolerances`): the adaptive thresholds absorb any value within it, at any
speed, so the residuals do not flag them.  This module estimates them per recording -- estimate,
range, within the tolerance or not -- for the replay's summary (:meth:`Conditions.summary`).

Estimates (exponentially weighted over :data:`DRIFT_TIME_S`):

- **bus voltage**: the measured U_dc;
- **winding resistance** and **magnet constant** (torque and BEMF constants, one factor): a
  weighted least-squares fit of the residuals that depend on them (the line-current observer
  ``obs_i1..3`` -- the line-current/voltage balance of the winding -- and ``obs_tau_cmd``) onto
  their sensitivities, which the tolerance's kernel copies give sample by sample:
  ``r(p) = r(p_true) + S (p - p_true)`` with ``S = (r(p_bound) - r(p)) / (p_bound - p)``; each
  residual is weighted by the inverse of its variance over the recording.  An estimate is given
  once its standard error is below a quarter of the tolerance's width;
- **motor friction level**: the friction observer's |tau_f^| while the motor moves; referred to
  the tolerance's declared level (``level_nm``), else to its first settled value.

Time constants -- what separates a drift from a fault:

- the fault side is set by the detection: the residuals follow a change within the model
  filter's time constant (``1 / (2 pi model_filter_hz)``, 6 ms at 25 Hz), the fixed thresholds
  decide per sample and the change tests within their windows (GLR: 4 samples up to
  ``processing.glr_window_s``, 0.128 s);
- the drift side: the estimates average over :data:`DRIFT_TIME_S` (10 s, 80 x the longest GLR
  window); physical drifts (winding temperature: minutes, grease warm-up: tens of minutes,
  battery: hours) are followed with a lag of about that;
- a change within the declared tolerance does not flag, whatever its speed (the tolerance says
  the joint may lie anywhere in it); a change beyond it flags -- a fast one within the change
  tests' windows (a fault), a slow one when it leaves the tolerance, which the condition then
  reports as outside (commission the joint again).  :attr:`Condition.max_rate_per_s` shows how
  fast the estimate moved: a physical drift moves by a small share of its tolerance per second.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

import numba
import numpy as np
from numpy.typing import NDArray

from joint_fdi.core import residual_kernel as kn
from joint_fdi.core.signals import G_UDC, IN_UDC, N_RES, R_OBS_I1, R_OBS_TCMD, R_OBS_TF
from joint_fdi.core.tolerance_propagation import perturbations
from joint_fdi.core.tolerances import ModelTolerances

#: the estimates' averaging time (s)
DRIFT_TIME_S = 10.0
#: an estimate is given once its standard error is below this share of the tolerance's width
MAX_SE_SHARE = 0.25
#: a mean estimate is given once its samples hold this share of the weight of a settled one
SETTLE = 0.2
#: samples within this time (s) count as one in the standard error (the residuals are filtered)
CORRELATION_S = 0.01
#: condition name -> (tolerance entry, residuals fitted, unit)
FITTED = {
    'winding_resistance': ('winding_resistance', (R_OBS_I1, R_OBS_I1 + 1, R_OBS_I1 + 2), 'ohm'),
    'magnet_constant': ('magnet_constant', (R_OBS_I1, R_OBS_I1 + 1, R_OBS_I1 + 2, R_OBS_TCMD),
                        'N m/A'),
}


@dataclass(frozen=True)
class Condition:
    """One tracked quantity over a recording (NaN where it could not be estimated)."""

    name: str
    unit: str
    nominal: float                  # the FDI model's value (friction: the first settled one)
    estimate: float                 # at the end of the recording
    lo: float                       # range of the settled estimate
    hi: float
    tolerance: tuple[float, float]  # declared, absolute (NaN: none declared)
    within: bool | None             # None: not estimated or no tolerance
    settled_s: float                # time of the first settled estimate (NaN: never)
    max_rate_per_s: float           # largest change of the estimate per second
    note: str = ''

    def to_dict(self) -> dict:
        """Plain values for a YAML summary."""
        def num(x):
            return None if not math.isfinite(x) else float(x)
        return {'unit': self.unit, 'nominal': num(self.nominal), 'estimate': num(self.estimate),
                'range': [num(self.lo), num(self.hi)],
                'tolerance': [num(self.tolerance[0]), num(self.tolerance[1])],
                'within_tolerance': self.within, 'settled_s': num(self.settled_s),
                'max_rate_per_s': num(self.max_rate_per_s), 'note': self.note}


@dataclass
class Conditions:
    """The conditions of one recording, with the estimates' traces."""

    time_constant_s: float
    fault_window_s: float
    items: tuple[Condition, ...] = ()
    t: NDArray[np.float64] | None = None
    #: name -> estimate per sample (NaN until settled)
    traces: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> Condition:
        """The condition ``name``."""
        return next(c for c in self.items if c.name == name)

    def summary(self) -> dict:
        """For ``summary.yaml``: the time constants and one entry per condition."""
        return {'time_constant_s': self.time_constant_s,
                'fault_window_s': self.fault_window_s,
                'conditions': {c.name: c.to_dict() for c in self.items}}

    def report(self) -> str:
        """One line per condition."""
        lines = [f'conditions (averaged over {self.time_constant_s:g} s; faults are changes '
                 f'within {self.fault_window_s:g} s beyond the tolerance):']
        for c in self.items:
            if not math.isfinite(c.estimate):
                lines.append(f'  {c.name}: not estimated ({c.note})')
                continue
            state = {True: 'within', False: 'OUTSIDE', None: 'no'}[c.within]
            lines.append(f'  {c.name}: {c.estimate:.4g} {c.unit} (range {c.lo:.4g} .. '
                         f'{c.hi:.4g}; nominal {c.nominal:.4g}; {state} tolerance '
                         f'{c.tolerance[0]:.4g} .. {c.tolerance[1]:.4g})')
        return '\n'.join(lines)


def track_conditions(core, rec, out, time_constant_s: float = DRIFT_TIME_S) -> Conditions:
    """The conditions of a recording the FDI ran on.

    ``core``: the :class:`joint_fdi.core.detector.FdiCore` that produced ``out``
    (:class:`joint_fdi.core.detector.FdiOutput`) from ``rec``
    (:class:`joint_fdi.core.recording.Recording`).
    """
    t = np.asarray(out.t, np.float64)
    period = core.params.processing.sample_period_s
    beta = math.exp(-period / time_constant_s)
    tol = core.tolerances or ModelTolerances()
    res = Conditions(time_constant_s=time_constant_s,
                     fault_window_s=core.params.processing.glr_window_s, t=t)
    items = [_bus(rec, core, tol, beta, res)]
    items += _fitted(core, rec, out, tol, beta, res)
    items.append(_friction(out, core, tol, beta, res))
    res.items = tuple(items)
    return res


def _tolerance_range(tol: ModelTolerances, entry: str, nominal: float) -> tuple:
    """The declared tolerance of ``entry`` as absolute values around ``nominal``."""
    if entry not in tol.names:
        return (math.nan, math.nan)
    e = tol[entry]
    if e.kind == 'absolute':
        return (e.lo, e.hi)
    return (nominal * (1.0 + e.lo), nominal * (1.0 + e.hi))


def _summarize(name, unit, nominal, trace, t, tol_range, res: Conditions, note='',
               se: NDArray[np.float64] | None = None) -> Condition:
    """The condition of an estimate's trace; ``se``: its standard error per sample.

    Within the tolerance unless a settled estimate lies beyond it by more than two standard
    errors.
    """
    res.traces[name] = trace
    ok = np.isfinite(trace)
    if not ok.any():
        return Condition(name, unit, nominal, math.nan, math.nan, math.nan, tol_range, None,
                         math.nan, math.nan, note or 'not enough data')
    vals = trace[ok]
    lo, hi = float(vals.min()), float(vals.max())
    within = None
    if all(math.isfinite(x) for x in tol_range):
        band = 2.0 * (se[ok] if se is not None else np.zeros(vals.shape))
        within = not bool(np.any((vals + band < tol_range[0]) | (vals - band > tol_range[1])))
    m = max(1, int(round(res.time_constant_s / max(t[1] - t[0], 1e-12)))) if t.size > 1 else 1
    rate = math.nan
    if vals.size > m:
        tt = t[ok]
        rate = float(np.max(np.abs(vals[m:] - vals[:-m]) / (tt[m:] - tt[:-m])))
    return Condition(name, unit, nominal, float(vals[-1]), lo, hi, tol_range, within,
                     float(t[ok][0]), rate, note)


def _ew(x: NDArray[np.float64], use: NDArray[np.bool_], beta: float, settle: float
        ) -> NDArray[np.float64]:
    """Exponentially weighted mean of ``x`` over the samples ``use``.

    NaN until the weight of the samples used reaches ``settle`` (time constants of data).
    """
    out = np.full(x.shape, np.nan)
    _ew_run(np.asarray(x, np.float64), np.asarray(use, np.bool_), beta, settle, out)
    return out


@numba.njit(cache=True, error_model='numpy')
def _ew_run(x, use, beta, settle, out) -> None:
    m = 0.0
    w = 0.0
    for k in range(x.shape[0]):
        if use[k] and math.isfinite(x[k]):
            m = beta * m + (1.0 - beta) * x[k]
            w = beta * w + (1.0 - beta)
        if w >= settle:
            out[k] = m / w


def _bus(rec, core, tol, beta, res) -> Condition:
    nominal = core.params.model.bus_voltage_v
    rng = _tolerance_range(tol, 'bus_voltage', nominal)
    if 'bus_voltage' not in core.availability.groups:
        return _summarize('bus_voltage', 'V', nominal, np.full(res.t.shape, np.nan), res.t, rng,
                          res, 'needs bus_voltage')
    trace = _ew(rec.u[:, IN_UDC], rec.valid[:, G_UDC] != 0, beta, SETTLE)
    return _summarize('bus_voltage', 'V', nominal, trace, res.t, rng, res)


def _friction(out, core, tol, beta, res) -> Condition:
    r = out.residuals[:, R_OBS_TF]
    moving = out.op[:, 3] > 3.0 * core.params.processing.rest_speed_rad_s
    # tau_f^ opposes the motion: its magnitude while moving is the friction level
    trace = _ew(np.abs(r), moving & np.isfinite(r), beta, SETTLE)
    ok = np.isfinite(trace)
    e = tol['motor_friction'] if 'motor_friction' in tol.names else None
    note = '' if ok.any() else 'needs obs_tau_f while the motor moves'
    if e is not None and math.isfinite(e.level_nm):
        ref = e.level_nm
    else:
        ref = float(trace[ok][0]) if ok.any() else math.nan
        if ok.any():
            note = 'nominal: the first settled value (no friction level declared)'
    rng = (math.nan, math.nan)
    if e is not None and math.isfinite(ref):
        rng = (ref * (1.0 + e.lo), ref * (1.0 + e.hi))
    return _summarize('motor_friction', 'N m', ref, trace, res.t, rng, res, note)


def _fitted(core, rec, out, tol: ModelTolerances, beta, res) -> list[Condition]:
    """Winding resistance and magnet constant from the residuals' sensitivities.

    Two passes (Gauss-Newton): the second linearizes around the first's final estimates, so
    that one parameter's error does not bias the other's sensitivity.
    """
    m = core.params.model
    nominal = {'winding_resistance': m.resistance_ohm,
               'magnet_constant': m.torque_constant_nm_per_a}
    names = [c for c, (e, idx, _) in FITTED.items() if e in tol.names and any(
        np.isfinite(out.residuals[:, i]).any() for i in idx)]
    items = []
    for c, (e, idx, unit) in FITTED.items():
        if c not in names:
            why = f'needs the tolerance entry {e}' if e not in tol.names else \
                'needs ' + ', '.join(_NAMES[i] for i in idx)
            items.append(_summarize(c, unit, nominal[c], np.full(res.t.shape, np.nan), res.t,
                                    _tolerance_range(tol, e, nominal[c]), res, why))
    if names:
        sub = ModelTolerances(tuple(tol[FITTED[c][0]] for c in names))
        x, se = _fit_once(core, rec, out.residuals, sub, beta)
        last = x[np.isfinite(x).all(axis=1)]
        if last.size:
            from joint_fdi.core.detector import FdiCore
            from joint_fdi.core.thresholds import Thresholds
            p2 = _moved(core.params, sub, last[-1])
            core2 = FdiCore(p2, Thresholds(values=np.full(N_RES, np.inf)),
                            core.availability.groups, disabled=core.disabled)
            x, se = _fit_once(core2, rec, core2.run_recording(rec).residuals, sub, beta)
            x = x + np.array([getattr(p2.model, e.fields[0]) - getattr(m, e.fields[0])
                              for e in sub.entries])
        for j, c in enumerate(names):
            rng = _tolerance_range(tol, FITTED[c][0], nominal[c])
            # the magnet entry moves both constants: report the torque constant
            scale = nominal[c] / getattr(m, sub.entries[j].fields[0])
            v = nominal[c] + x[:, j] * scale
            e_v = se[:, j] * abs(scale)
            v[~(e_v < MAX_SE_SHARE * (rng[1] - rng[0]))] = np.nan
            items.append(_summarize(c, FITTED[c][2], nominal[c], v, res.t, rng, res, se=e_v))
    order = list(FITTED)
    return sorted(items, key=lambda c: order.index(c.name))


def _moved(params, sub: ModelTolerances, x: NDArray[np.float64]):
    """``params`` with each entry's fields moved by ``x`` (in the first field's unit)."""
    from joint_fdi.core.params import replace_model
    vals = {}
    for e, dx in zip(sub.entries, x):
        f0 = getattr(params.model, e.fields[0])
        factor = (f0 + dx) / f0
        for f in e.fields:
            vals[f] = getattr(params.model, f) * min(max(factor, 0.5), 2.0)
    return replace_model(params, **vals)


def _fit_once(core, rec, residuals, sub: ModelTolerances, beta) -> tuple:
    """Per sample the fitted parameter steps (first field's unit) and their standard errors."""
    pert = perturbations(sub, core.params, core.pv[kn.P_CURRENT_MODE], core.availability.groups)
    # one copy per entry: the bound farthest from the model
    pick = [int(np.flatnonzero(pert.owner == j)[np.argmax(np.abs(pert.delta[pert.owner == j]))])
            for j in range(len(pert.names))]
    # one weighted fit over the residuals of every fitted condition: 1 / each one's variance
    w = np.zeros(N_RES)
    for i in {i for c in FITTED.values() if c[0] in sub.names for i in c[1]}:
        col = residuals[:, i]
        sd = float(np.nanstd(col)) if np.isfinite(col).any() else 0.0
        w[i] = 1.0 / sd ** 2 if sd > 0.0 else 0.0
    u, valid = np.ascontiguousarray(rec.u, np.float64), np.ascontiguousarray(rec.valid, np.uint8)
    tr, has = core.trace_arrays(rec.trace, u.shape[0])
    states = np.zeros((len(pick), kn.S_LEN))
    for s in states:
        kn.fdi_init(s, core.avail)
    est = np.full((u.shape[0], len(pick)), np.nan)
    se = np.full((u.shape[0], len(pick)), np.nan)
    _fit_run(states, pert.pvs[pick], pert.delta[pick], core.table, core.dep, u, valid, tr, has,
             np.ascontiguousarray(residuals), w, beta, est, se)
    return est, se


_NAMES = {R_OBS_I1: 'obs_i1', R_OBS_I1 + 1: 'obs_i2', R_OBS_I1 + 2: 'obs_i3',
          R_OBS_TCMD: 'obs_tau_cmd'}


@numba.njit(cache=True, error_model='numpy')
def _sensitivities(states, pvs, delta, table, dep, u, valid, trace, has, r, w, sens, rc) -> bool:
    """One sample of the copies: ``sens[c, i] = (r_i(p_c) - r_i(p)) / delta_c``, all finite."""
    ok = True
    for c in range(pvs.shape[0]):
        kn.fdi_step(states[c], pvs[c], table, dep, u, valid, trace, has, rc)
        for i in range(N_RES):
            if w[i] > 0.0:
                sens[c, i] = (rc[i] - r[i]) / delta[c]
                if not (math.isfinite(sens[c, i]) and math.isfinite(r[i])):
                    ok = False
    return ok


@numba.njit(cache=True, error_model='numpy')
def _accumulate(a, b, sens, r, w, beta) -> float:
    """Forget by ``beta`` and add one sample to the normal equations; its weighted |r|^2."""
    n_p = a.shape[0]
    for c in range(n_p):
        bc = 0.0
        for i in range(N_RES):
            if w[i] > 0.0:
                bc -= w[i] * sens[c, i] * r[i]
        b[c] = beta * b[c] + bc
        for d in range(n_p):
            acd = 0.0
            for i in range(N_RES):
                if w[i] > 0.0:
                    acd += w[i] * sens[c, i] * sens[d, i]
            a[c, d] = beta * a[c, d] + acd
    e2 = 0.0
    for i in range(N_RES):
        if w[i] > 0.0:
            e2 += w[i] * r[i] * r[i]
    return e2


@numba.njit(cache=True, error_model='numpy')
def _fit_run(states, pvs, delta, table, dep, u, valid, trace, has, r, w, beta, est, se) -> None:
    """EW weighted least squares of ``r ~ -S x`` (x = p_true - p, S from the copies).

    ``w`` (N_RES,): the weight of each residual fitted (0: not fitted).  A sample enters when
    every fitted residual and sensitivity is finite.  ``se``: the estimate's standard error,
    with the samples of one :data:`CORRELATION_S` counted as one (the residuals are filtered).
    """
    n_p = pvs.shape[0]
    a = np.zeros((n_p, n_p))
    b = np.zeros(n_p)
    ss = 0.0
    n_eff = 0.0
    sens = np.zeros((n_p, N_RES))
    rc = np.empty(N_RES)
    corr = max(1.0, CORRELATION_S / pvs[0, kn.P_T])
    for k in range(u.shape[0]):
        if not _sensitivities(states, pvs, delta, table, dep, u[k], valid[k], trace[k], has[k],
                              r[k], w, sens, rc):
            continue
        n_eff = beta * n_eff + 1.0
        ss = beta * ss + _accumulate(a, b, sens, r[k], w, beta)
        tr_a = np.trace(a)
        if n_eff < 10.0 * corr or not tr_a > 0.0:
            continue
        inv = np.linalg.inv(a + 1e-9 * tr_a * np.eye(n_p))
        x = inv @ b
        # residual variance per fitted sample after the fit, with correlated samples
        s2 = max(ss - x @ b, 0.0) / n_eff
        for c in range(n_p):
            est[k, c] = x[c]
            se[k, c] = math.sqrt(max(inv[c, c] * s2 * corr, 0.0))
