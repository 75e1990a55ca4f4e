"""The FDI model of a real joint, identified from short fault-free recordings (commissioning).

Unlike :mod:`.model_identification` (one long run of a joint close to the reference), this fit
takes several recordings as one data set with gaps, works on logs of a second, at any rate, with
a motor angle given at the motor or at the link side, and never falls back on the simulated
joint's values: what it cannot identify it reports, and the commissioning disables the residuals
that need it.  Three regressions on zero-phase filtered signals of every recording (each
recording filtered alone; the filter's margin at its ends is left out):

* **spring**  ``theta_m/N - q = tau_J/K + c_f`` with one offset ``c_f`` per recording -- the
  spring's zero moves between recordings by the gear's lost motion (hysteresis and backlash,
  1-3 arcmin on harmonic drives), so it is not one parameter.  With the motor angle at the
  motor side N is estimated as well (``theta_m = N q + (N/K) tau_J + c_f``).
* **motor side**  ``tau_J = k_m i_q - B_m ddtheta - d Dr - F_c tanh(dtheta/v_s) - F_v dtheta - b``
  in link coordinates (``theta = theta_m/N``; with a link-side angle N = 1 and k_m, B_m are the
  link-side equivalents N k_m, N^2 B_m -- the residuals are the same), solved with the physical
  bounds k_m > 0, B_m >= 0, d >= 0 (scipy ``lsq_linear``).
* **link side**  ``tau_J = M ddq + a sin q + b cos q + F_cl tanh(dq/v_s) + F_vl dq - d Dr``:
  the gravity of one joint of a multi-axis arm is not ``m g l sin(q)`` of the joint's own
  angle, but over the configurations a recording covers ``a sin q + b cos q`` =
  ``A sin(q + phi)`` is its first harmonic, which is the kernel's form (``m l = A / g``,
  offset phi).  It is valid over the link angles seen; the commissioning report gives them.

A parameter is *identified* when it is not at a bound and its standard error is below
``MAX_REL_SE`` of its value; weakly excited directions (e.g. k_m and B_m when the joint
torque is mostly inertial) show as a high correlation and a large standard error.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
import math

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import lsq_linear
from scipy.signal import butter, sosfiltfilt

from joint_fdi.core.recording import Recording
from joint_fdi.core.signals import G_IQ, G_Q, G_THM, G_TJ, IN_IQ, IN_Q, IN_TAU_J, IN_THETA_M
from joint_fdi.io.mapping import VELOCITY_NAMES
from joint_fdi.offline.model_regressions import (
    Estimate, FilteredRun, ModelIdentificationError, logged_derivative,
)

#: a parameter whose standard error exceeds this fraction of its value is not identified
MAX_REL_SE = 0.5
#: the smooth sign of the friction terms saturates at this fraction of the largest speed
SIGN_SPEED_FRACTION = 0.02
#: filter margin at each end of a recording, in filter time constants 1 / f_c
MARGIN_TIME_CONSTANTS = 1.5
#: fewest usable samples of the whole data set per regression parameter
MIN_SAMPLES_PER_PARAMETER = 4
SPRING_EQUATION = 'theta_m/N - q = tau_J/K + c_f (one offset per recording)'
MOTOR_EQUATION = 'tau_J = k_m i_q - B_m ddtheta - d Dr - F_c tanh(dtheta/v_s) - F_v dtheta - b'
LINK_EQUATION = 'tau_J = M ddq + a sin q + b cos q + F_cl tanh(dq/v_s) + F_vl dq - d Dr'


#: one recording, filtered and differentiated (positions, torque, current, derivatives and the
#: samples used), as the model identification's: ``theta_m`` as given (motor or link side)
Segment = FilteredRun


@dataclass
class RegressionFit:
    """One regression: its parameters (by name), covariance, figures and the fitted curve."""

    name: str
    equation: str
    names: tuple
    theta: NDArray[np.float64]
    cov: NDArray[np.float64]
    n_samples: int
    r2: float
    residual_rms: float
    at_bound: tuple = ()
    #: per segment: (y, fitted) on the used samples (for the report's fit plots)
    curves: list = field(default_factory=list)
    #: parameter name -> what else the fit found about it (said in the estimate's note)
    notes: dict = field(default_factory=dict)

    def value(self, name: str) -> float:
        """The estimate of parameter ``name``."""
        return float(self.theta[self.names.index(name)])

    def std_error(self, name: str) -> float:
        """Its standard error."""
        i = self.names.index(name)
        return float(math.sqrt(max(0.0, self.cov[i, i])))

    def max_correlation(self, name: str) -> tuple[float, str]:
        """The largest |correlation| of ``name`` with another parameter, and that parameter."""
        i = self.names.index(name)
        sd = np.sqrt(np.maximum(np.diag(self.cov), 1e-300))
        with np.errstate(invalid='ignore', divide='ignore'):
            corr = np.nan_to_num(self.cov[i] / (sd[i] * sd), nan=0.0, posinf=0.0, neginf=0.0)
        corr[i] = 0.0
        j = int(np.argmax(np.abs(corr)))
        return float(abs(corr[j])), self.names[j]


def _filter_margin(cutoff_hz: float, period_s: float) -> int:
    return max(2, math.ceil(MARGIN_TIME_CONSTANTS / (cutoff_hz * period_s)))


def segment(rec: Recording, cutoff_hz: float, period_s: float,
            keep: NDArray[np.bool_] | None = None) -> Segment | None:
    """The filtered, differentiated recording (None if too little of it is usable).

    ``keep`` restricts the samples used (cross-validation folds).
    """
    ok = np.ones(rec.n, dtype=bool)
    for g in (G_Q, G_THM, G_TJ, G_IQ):
        ok &= rec.valid[:, g] != 0
    cols = [rec.u[:, i] for i in (IN_Q, IN_THETA_M, IN_TAU_J, IN_IQ)]
    for c in cols:
        ok &= np.isfinite(c)
    pad = _filter_margin(cutoff_hz, period_s)
    if np.count_nonzero(ok) < 2 * pad + 8:
        return None
    idx = np.arange(rec.n)
    sos = butter(2, cutoff_hz, fs=1.0 / period_s, output='sos')
    padlen = min(3 * pad, rec.n - 1)
    filt = [sosfiltfilt(sos, np.interp(idx, idx[ok], c[ok]), padlen=padlen) for c in cols]
    use = ok.copy()
    for b in np.flatnonzero(~ok):
        use[max(0, b - pad):b + pad + 1] = False
    use[:pad] = False
    use[-pad:] = False
    if keep is not None:
        use &= keep
    q, th, tj, iq = filt
    vel = rec.extra.get('velocity')
    if vel is not None and np.shape(vel) != (rec.n, len(VELOCITY_NAMES)):
        vel = None
    (dq, ddq, nq), (dth, ddth, nth) = (
        logged_derivative(p, None if vel is None else vel[:, j], ok, use, sos, padlen,
                          period_s, name, rec.extra.get('velocity_use') == 'identification')
        for j, (p, name) in enumerate(((q, 'dq'), (th, 'dtheta_m'))))
    return FilteredRun(q, th, tj, iq, dq, ddq, dth, ddth, use,
                       max(1.0, 0.5 / (cutoff_hz * period_s)),
                       {k: v for k, v in (('dq', nq), ('dtheta_m', nth)) if v})


def _solve(psi: NDArray[np.float64], y: NDArray[np.float64], lower: NDArray[np.float64],
           name: str, names: tuple) -> tuple[NDArray, NDArray, float, float, tuple]:
    """Bounded least squares on column-scaled regressors: theta, cov, R^2, rms, at bound."""
    n, p = psi.shape
    if n < MIN_SAMPLES_PER_PARAMETER * p:
        raise ModelIdentificationError(
            f'{name} regression: only {n} usable samples for {p} parameters ({", ".join(names)}); '
            'record longer or add recordings')
    scale = np.sqrt(np.sum(psi * psi, axis=0))
    dead = [names[j] for j in np.flatnonzero(scale == 0.0)]
    if dead:
        raise ModelIdentificationError(f'{name} regression: {", ".join(dead)} not excited '
                                       '(its regressor is zero over the whole data set)')
    ps = psi / scale
    lo = np.where(np.isfinite(lower), lower * scale, -np.inf)
    sol = lsq_linear(ps, y, bounds=(lo, np.full(p, np.inf)), method='bvls')
    th = sol.x
    res = y - ps @ th
    rss = float(res @ res)
    sigma2 = rss / max(1, n - p)
    cov = sigma2 * np.linalg.pinv(ps.T @ ps)
    yc = y - y.mean()
    sst = float(yc @ yc)
    r2 = 1.0 - rss / sst if sst > 0.0 else math.nan
    bound = tuple(names[j] for j in range(p) if np.isfinite(lo[j]) and th[j] <= lo[j] + 1e-12)
    return th / scale, cov / np.outer(scale, scale), r2, math.sqrt(rss / n), bound


def _stack(segs: Sequence[Segment], rows) -> tuple[NDArray, NDArray, list]:
    """Regressor rows and outputs of every segment's used samples; per-segment slices."""
    psis, ys, spans, k = [], [], [], 0
    for i, s in enumerate(segs):
        psi, y = rows(i, s)
        psis.append(psi[s.use])
        ys.append(y[s.use])
        spans.append(slice(k, k + ys[-1].shape[0]))
        k += ys[-1].shape[0]
    return np.vstack(psis), np.concatenate(ys), spans


def _fit(name: str, equation: str, names: tuple, segs: Sequence[Segment], rows,
         lower: NDArray[np.float64], stacked: tuple | None = None) -> RegressionFit:
    psi, y, spans = stacked if stacked is not None else _stack(segs, rows)
    th, cov, r2, rms, bound = _solve(psi, y, lower, name, names)
    cov = cov * segs[0].n_per_eff          # the textbook figure, for coloured residuals
    fitted = psi @ th
    return RegressionFit(name, equation, names, th, cov, y.shape[0], r2, rms, bound,
                         [(y[sp], fitted[sp]) for sp in spans])


def spring_fit(segs: Sequence[Segment], link_side: bool) -> RegressionFit:
    """The spring (and the gear ratio when the motor angle is at the motor side)."""
    n_seg = len(segs)
    offs = tuple(f'c_{i}' for i in range(n_seg))

    def rows(i, s):
        onehot = np.zeros((s.q.shape[0], n_seg))
        onehot[:, i] = 1.0
        if link_side:
            return np.column_stack([s.tau_j, onehot]), s.theta_m - s.q
        return np.column_stack([s.q, s.tau_j, onehot]), s.theta_m
    if link_side:
        names = ('1/K',) + offs
        lower = np.r_[0.0, np.full(n_seg, -np.inf)]
    else:
        names = ('N', 'N/K') + offs
        lower = np.r_[0.0, 0.0, np.full(n_seg, -np.inf)]
    return _fit('spring', SPRING_EQUATION, names, segs, rows, lower)


def _sign_speed(segs: Sequence[Segment], attr: str) -> float:
    vmax = max(float(np.max(np.abs(getattr(s, attr)[s.use]), initial=0.0)) for s in segs)
    return max(SIGN_SPEED_FRACTION * vmax, 1e-6)


def motor_fit(segs: Sequence[Segment], gear_ratio: float) -> RegressionFit:
    """Motor-side torque balance in link coordinates (see the module docstring).

    The torque constant is checked for errors in the regressors: the joint torque is often a
    small difference of large terms (the motor's torque, its inertia's and its friction's --
    the torque sensor sees little more than the link's inertia), and then the regression
    of tau_J on i_q shrinks k_m while the reverse regression (i_q on tau_J and the rest)
    inflates it -- the true value lies between the two (Frisch's bounds for errors in the
    variables).  k_m's standard error is at least half that bracket, so that a torque constant
    the data cannot pin down is reported as not identified.
    """
    vs = _sign_speed(segs, 'dtheta_m') / gear_ratio

    def rows(_i, s):
        dth = s.dtheta_m / gear_ratio
        dr = dth - s.dq
        return np.column_stack([s.i_q, -s.ddtheta_m / gear_ratio, -dr, -np.tanh(dth / vs), -dth,
                                -np.ones_like(dth)]), s.tau_j
    names = ('k_m', 'B_m', 'd', 'F_c', 'F_v', 'b')
    lower = np.array([0.0, 0.0, 0.0, -np.inf, -np.inf, -np.inf])
    stacked = _stack(segs, rows)
    fit = _fit('motor', MOTOR_EQUATION, names, segs, rows, lower, stacked)
    return _bracket_torque_constant(fit, stacked[0], stacked[1])


def _bracket_torque_constant(fit: RegressionFit, psi: NDArray, y: NDArray) -> RegressionFit:
    """``fit`` with k_m's standard error at least half its errors-in-variables bracket."""
    k_fwd = fit.value('k_m')
    # reverse: i_q = (tau_J + B_m ddtheta + d Dr + F_c tanh + F_v dtheta + b) / k_m
    x = np.column_stack([y, -psi[:, 1:]])
    scale = np.sqrt(np.sum(x * x, axis=0))
    scale = np.where(scale > 0.0, scale, 1.0)
    coef = np.linalg.lstsq(x / scale, psi[:, 0], rcond=None)[0] / scale
    k_rev = 1.0 / coef[0] if coef[0] > 0.0 else math.inf
    half = 0.5 * abs(k_rev - k_fwd)
    se = fit.std_error('k_m')
    notes = dict(fit.notes)
    notes['k_m'] = (f'errors-in-variables bracket [{min(k_fwd, k_rev):.4g}, '
                    f'{max(k_fwd, k_rev):.4g}] (tau_J on i_q / i_q on tau_J)')
    if not half > se:
        return replace(fit, notes=notes)
    cov = fit.cov.copy()
    f = half / se if se > 0.0 else math.inf
    if not math.isfinite(f):
        cov[0, :] = cov[:, 0] = 0.0
        cov[0, 0] = math.inf
    else:
        cov[0, :] *= f
        cov[:, 0] *= f
    return replace(fit, cov=cov, notes=notes)


def link_fit(segs: Sequence[Segment], gear_ratio: float, damping: float) -> RegressionFit:
    """Link-side torque balance with first-harmonic gravity (see the module docstring)."""
    vs = _sign_speed(segs, 'dq')

    def rows(_i, s):
        dr = s.dtheta_m / gear_ratio - s.dq
        return (np.column_stack([s.ddq, np.sin(s.q), np.cos(s.q), np.tanh(s.dq / vs), s.dq]),
                s.tau_j + damping * dr)
    names = ('M', 'a', 'b', 'F_cl', 'F_vl')
    lower = np.array([0.0, -np.inf, -np.inf, -np.inf, -np.inf])
    return _fit('link', LINK_EQUATION, names, segs, rows, lower)


def estimate(fit: RegressionFit, name: str, unit: str, model_field: str = '',
             value: float | None = None, std_error: float | None = None,
             note: str = '') -> Estimate:
    """An :class:`Estimate` of a fitted parameter, judged identified or not."""
    v = fit.value(name) if value is None else value
    se = fit.std_error(name) if std_error is None else std_error
    if name in fit.notes:
        note = '; '.join(x for x in (note, fit.notes[name]) if x)
    why = []
    if name in fit.at_bound:
        why.append('at its physical bound (the data do not support a positive value)')
    if not math.isfinite(se) or not math.isfinite(v) or se > MAX_REL_SE * abs(v):
        corr, other = fit.max_correlation(name) if name in fit.names else (0.0, '')
        why.append(f'standard error {se:.3g} above {MAX_REL_SE:.0%} of the value'
                   + (f' (correlation {corr:.2f} with {other}: not excited apart)'
                      if corr > 0.9 else ''))
    return Estimate(name, unit, float(v), float(se), fit.name, model_field,
                    identifiable=not why, note='; '.join([note] + why if note else why))
