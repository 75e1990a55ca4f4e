"""The hypotheses of the fault identification (:mod:`.fault_identification`) and their fits.

A hypothesis is one suspected component with its deviation signal, ~0 while healthy:
:func:`sensor_hypotheses` builds them for the sensors from the FDI's analytical redundancies,
:func:`friction_hypothesis` for the motor and link friction from the friction observers and a
healthy friction model.  :func:`fit_hypothesis` fits every fault model of the hypothesis with
its change time (:mod:`.onset_fit`), picks one by BIC and scores it; a frozen sensor output
(``hold``, ``zero``) or a stopped, driven motor or link (``stuck``) is recognized first.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import lsq_linear

from joint_fdi.core.params import FdiParams
from joint_fdi.core.signals import IN_I1, IN_Q, IN_TAU_J, IN_TAU_M_DES, IN_THETA_M, RESIDUAL_INDEX
from joint_fdi.offline.onset_fit import MIN_PRE, Fit, ar1, bic, fit_model, robust_noise
from joint_fdi.offline.vectorized_model import (
    deflection, first_order_lag, spring, spring_slope, svf_lowpass,
)

CLASSES = ('offset', 'gain', 'drift', 'friction_factor', 'stuck', 'hold', 'zero',
           'message_loss', 'unknown')
#: sensor targets of the components, their signal unit and input column
SENSOR_OF = {'link_encoder': 'q', 'motor_encoder': 'theta_m', 'torque_sensor': 'tau_j',
             'current_sensor_1': 'i1', 'current_sensor_2': 'i2', 'current_sensor_3': 'i3'}
COMPONENT_OF = {v: k for k, v in SENSOR_OF.items()}
UNIT = {'q': 'rad', 'theta_m': 'rad', 'tau_j': 'N m', 'i1': 'A', 'i2': 'A', 'i3': 'A'}
_COLUMN = {'q': IN_Q, 'theta_m': IN_THETA_M, 'tau_j': IN_TAU_J, 'i1': IN_I1, 'i2': IN_I1 + 1,
           'i3': IN_I1 + 2}
_POSITION = ('q', 'theta_m', 'tau_j')
_CURRENTS = ('i1', 'i2', 'i3')
HYPOTHESES = {
    'link_encoder': ('q',), 'motor_encoder': ('theta_m',), 'torque_sensor': ('tau_j',),
    'current_sensor_1': ('i1',), 'current_sensor_2': ('i2',), 'current_sensor_3': ('i3',),
    'position_torque_sensors': _POSITION, 'inverter_motor': _CURRENTS,
    # the position sensors agree when the verdict is mechanics (obs_q quiet): friction, or the
    # torque sensor, which the mechanics residuals read directly
    'mechanics': ('motor', 'link', 'tau_j'),
    'unknown': ('motor', 'link') + _POSITION + _CURRENTS,
}
#: BIC margin for "decisive" evidence (Kass & Raftery: > 10)
DECISIVE = 10.0
#: BIC difference "not worth more than a bare mention" (Kass & Raftery): a tie
TIE = 2.0
MIN_POST = 10         # samples after the latest one
MIN_HOLD = 20         # samples of a frozen output before it counts as a hold


@dataclass(frozen=True)
class Hypothesis:
    """One suspected component with its deviation signal (NaN where not evaluated)."""

    component: str
    target: str
    relation: str            # hypotheses on one relation compete by BIC
    residual: str
    unit: str
    e: NDArray[np.float64]   # deviation from the healthy relation
    y: NDArray[np.float64]   # gain regressor: the measured signal / the healthy friction
    motion: NDArray[np.float64]   # sensors: redundant estimate of y; friction: the velocity
    coulomb: float = 0.0     # friction: healthy Coulomb level (N m)
    nuisance: NDArray[np.float64] | None = None   # healthy structure of e (its slope is fitted)
    nuisance_is_y: bool = False    # the nuisance is the sensor's own output (sizes corrected)
    common: NDArray[np.float64] | float = 1.0     # factor from e to the relation's common unit


def sensor_hypotheses(targets: Sequence[str], u, res, params: FdiParams) -> list[Hypothesis]:
    """The deviation of each suspected sensor from its analytical redundancy.

    Hypotheses on one relation are made comparable by ``common``: obs_q for the position and
    torque sensors (a tau_J deviation maps to obs_q through the spring's slope), the current
    sum for the current sensors.  The healthy obs_q carries structure that follows the joint
    torque (hysteresis of the gear against the FDI's spring): every obs_q hypothesis may fit a
    slope on it, expressed in its own unit, so none of them is favoured.
    """
    out = []
    n_gear = params.model.gear_ratio
    obs_q = res[:, RESIDUAL_INDEX['obs_q']].astype(np.float64)
    isum_ok = np.isfinite(res[:, RESIDUAL_INDEX['lim_i_sum']])
    tau = u[:, IN_TAU_J]
    defl_tau = deflection(np.where(np.isfinite(tau), tau, 0.0), params)
    slope = spring_slope(defl_tau, params)
    for tg in targets:
        y = u[:, _COLUMN[tg]]
        own = False
        if tg == 'q':
            e, name, nuis, common = -obs_q, 'obs_q', defl_tau, -1.0
        elif tg == 'theta_m':
            e, name, nuis, common = n_gear * obs_q, 'obs_q', defl_tau, 1.0 / n_gear
        elif tg == 'tau_j':
            tau_hat = spring(u[:, IN_THETA_M] / n_gear - u[:, IN_Q], params)
            e, name = np.where(np.isfinite(obs_q), y - tau_hat, np.nan), 'obs_q'
            nuis, common, own = y, -1.0 / slope, True
        else:
            s = u[:, IN_I1] + u[:, IN_I1 + 1] + u[:, IN_I1 + 2]
            e, name, nuis, common, own = np.where(isum_ok, s, np.nan), 'lim_i_sum', y, 1.0, True
        rel = 'obs_q' if tg in _POSITION else 'i_sum'
        out.append(Hypothesis(COMPONENT_OF[tg], tg, rel, name, UNIT[tg], e, y, y - e,
                              nuisance=nuis, nuisance_is_y=own,
                              common=np.broadcast_to(np.asarray(common, np.float64),
                                                     e.shape)))
    return out


def friction_hypothesis(tg: str, t, u, res, params: FdiParams, lo: int, j_end: int,
                        hi: int) -> Hypothesis | None:
    """Healthy friction model fitted on ``[lo, j_end)``; the deviation from it on [lo, hi]."""
    pr, m = params.processing, params.model
    period = float(np.median(np.diff(t)))
    name = 'obs_tau_f' if tg == 'motor' else 'obs_tau_ext'
    sl = slice(lo, hi + 1)
    r = res[sl, RESIDUAL_INDEX[name]].astype(np.float64)
    if tg == 'motor':
        pos = u[sl, IN_THETA_M]
    else:        # the link angle from theta_m and tau_J (5.46): 90 x finer than the link encoder
        pos = u[sl, IN_THETA_M] / m.gear_ratio - deflection(u[sl, IN_TAU_J], params)
    ok = np.isfinite(r)
    if not np.all(np.isfinite(pos)) or ok.sum() < 2 * MIN_PRE:
        return None
    _, v, acc = svf_lowpass(pos, pr.model_filter_hz, period)
    if tg == 'link':
        # tau_ext^ has the model's link friction taken out (residual_kernel): add it back, the
        # fault scales the whole friction
        r = r + m.link_coulomb_friction_nm * np.tanh(v / pr.rest_speed_rad_s) \
            + m.link_viscous_friction_nms_per_rad * v
    pre = ok & (np.arange(r.size) < j_end - lo)
    if pre.sum() < MIN_PRE:
        return None
    vmax = float(np.max(np.abs(v[pre])))
    if not vmax > 0.0:
        return None
    v_s = 0.05 * vmax
    fric = [np.tanh(v / v_s), v]                 # Coulomb and viscous: what the fault scales
    other = [acc]                                # inertia error: not friction
    # a constant (load, model error) is separable from Coulomb friction only with motion both ways
    if min(np.sum(v[pre] > v_s), np.sum(v[pre] < -v_s)) >= MIN_PRE:
        other.append(np.ones(r.size))
    if tg == 'motor':            # tau_f^ follows the friction through the observer's lag
        fric = [first_order_lag(c, pr.friction_gain_per_s, period) for c in fric]
        other = [first_order_lag(c, pr.friction_gain_per_s, period) for c in other]
    x = np.column_stack(fric + other)
    # friction dissipates: Coulomb level and viscous coefficient are >= 0 (a short one-sided
    # window otherwise trades them against the inertia term)
    lo_b = np.r_[0.0, 0.0, np.full(len(other), -np.inf)]
    coef = lsq_linear(x[pre], r[pre], bounds=(lo_b, np.inf), method='bvls').x
    e = np.full(t.size, np.nan)
    e[sl] = np.where(ok, r - x @ coef, np.nan)
    y = np.zeros(t.size)
    y[sl] = x[:, :2] @ coef[:2]
    vel = np.zeros(t.size)
    vel[sl] = v
    return Hypothesis('mechanics', tg, f'friction_{tg}', name, '-', e, y, vel,
                      coulomb=float(abs(coef[0])))


# ----------------------------------------------------------------------------- fitting one
@dataclass(frozen=True)
class HypothesisResult:
    """The fault model chosen for one hypothesis: class, size, onset and its scores."""

    hyp: Hypothesis
    cls: str
    size: float | None
    se: float | None
    onset_s: float
    interval: tuple
    evidence: float          # BIC of no change minus BIC of the model (decisive > 10)
    explained: float         # share of the change (variance beyond the healthy noise) explained
    cbic: float              # BIC of the fit residual in the relation's common unit
    effect: float            # rms of the fitted change after the onset / healthy spread
    bound: str = ''
    definite: int = 0        # 2 hold/zero, 1 stuck: physical evidence, not a fit
    also: tuple = ()         # (class, size, se) the same data cannot tell from this one
    confirmed: bool = False  # a second relation shows the same fault (tau_J in tau_ext^)


def _window(h: Hypothesis, lo: int, i_first: int, hi: int) -> tuple[NDArray[np.int64], int]:
    """The usable samples of [lo, hi] and the last change sample considered (before the flag)."""
    idx = np.arange(lo, hi + 1)
    keep = np.isfinite(h.e[idx]) & np.isfinite(h.y[idx])
    idx = idx[keep]
    j_hi = int(np.searchsorted(idx, i_first, side='right')) - 1
    return idx, min(j_hi, idx.size - MIN_POST - 1)


def fit_hypothesis(h: Hypothesis, t, u, lo: int, i_first: int, hi: int
                   ) -> HypothesisResult | None:
    """The best fault model of ``h`` over the window [lo, hi] (first flag at ``i_first``).

    A frozen output or a stuck motor or link first; else every class with its change time
    profiled up to the first flag, with and without the healthy structure, chosen by BIC (the
    simplest within ``TIE``).  None when the window is too short or no model fits.
    """
    idx, j_hi = _window(h, lo, i_first, hi)
    if idx.size < MIN_PRE + MIN_POST + 2:
        return None
    tt, e, y = t[idx], h.e[idx], h.y[idx]
    j_lo = MIN_PRE
    sigma0 = robust_noise(e[:max(j_hi + 1, MIN_PRE)]) or robust_noise(e) or 1.0
    special = (_stuck(h, t, u, idx, j_hi, sigma0) if h.relation.startswith('friction')
               else _hold(h, t, idx, j_hi, sigma0))
    if special is not None:
        return special
    friction = h.relation.startswith('friction')
    classes = ('friction_factor',) if friction else CLASSES[:3]
    n = e.size
    nuis = None if h.nuisance is None else h.nuisance[idx]
    if nuis is not None and not np.ptp(nuis) > 0.0:
        nuis = None
    # every class with and without the healthy structure, simplest first
    variants = (None,) if nuis is None else (None, nuis)
    fits = []
    for v in variants:
        for cls in classes:
            z = None if cls == 'drift' else (np.ones(n) if cls == 'offset' else y)
            f = fit_model(cls, tt, e, z, j_lo, j_hi, v, h.nuisance_is_y)
            if f is not None and not (cls == 'friction_factor' and 1.0 + f.theta < 0.0):
                fits.append(f)          # a negative friction factor is no friction fault
    if not fits:
        return None
    n_eff = min(fits, key=lambda f: f.rss).n_eff      # one sample count for all models
    bics = [bic(f.rss, n, n_eff, f.k) for f in fits]
    # the healthy structure only where it helps decisively (it may trade against the fault);
    # then the simplest model (CLASSES order) among those as good as the best
    plain = [b for f, b in zip(fits, bics) if f.k <= 3]
    if plain and min(bics) > min(plain) - DECISIVE:
        bics = [b if f.k <= 3 else math.inf for f, b in zip(fits, bics)]
    low = min(bics)
    best = fits[next(i for i, b in enumerate(bics) if b - low < TIE)]
    also = ()
    by_cls = {f.cls: f for f in fits if f.k == best.k}
    if best.cls in ('offset', 'gain') and {'offset', 'gain'} <= set(by_cls):
        # a signal that hardly varies after the onset makes a gain look like an offset
        yp = y[best.j:]
        if float(np.mean(yp)) ** 2 > 0.98 * float(np.mean(yp * yp)):
            best = by_cls['offset']                 # the simpler of the two
            also = (('gain',) + _size(by_cls['gain']),)
    if j_hi >= j_lo:               # no change: the healthy baseline alone (as chosen)
        w = np.column_stack([np.ones(n)] + ([nuis] if best.k == 4 else []))
        beta, *_ = np.linalg.lstsq(w, e, rcond=None)
        r0 = e - w @ beta
        rss0, k0 = float(r0 @ r0), w.shape[1] + 1
    else:
        rss0, k0 = float(e @ e), 0
    bic0 = bic(rss0, n, n_eff, k0)
    bic_best = bic(best.rss, n, n_eff, best.k)
    noise = best.pre_sd if best.pre_sd > 0.0 else sigma0
    scale = n * noise * noise
    # the share of the change (the variance beyond the healthy noise) the model explains
    excess = rss0 - scale
    explained = 1.0 - max(best.rss - scale, 0.0) / excess if excess > 0.0 else 0.0
    # the fitted change itself (rms after the onset) in units of the healthy spread
    hb = (tt[best.j:] - tt[best.j]) if best.cls == 'drift' else (
        np.ones(n - best.j) if best.cls == 'offset' else y[best.j:])
    effect = abs(best.theta) * math.sqrt(float(np.mean(hb * hb))) / noise
    rc = best.resid * np.broadcast_to(np.asarray(h.common, np.float64), h.e.shape)[idx]
    rho = ar1(rc)
    n_eff_c = max(n * (1.0 - rho) / (1.0 + rho), 4.0)
    size, se = _size(best)
    return HypothesisResult(h, best.cls, size, se, float(tt[best.j]), best.interval,
                            bic0 - bic_best, min(max(explained, 0.0), 1.0),
                            bic(float(rc @ rc), n, n_eff_c, best.k), effect, also=also)


def _size(f: Fit) -> tuple[float, float]:
    """Fault size and its standard error from the fitted change ``theta``.

    With the healthy relation ``e = b0 + b1 y``: an offset c gives ``theta = c (1 - b1)``, a
    drift likewise, a gain g ``theta = (1 - b1)(1 - 1/g)``, a friction factor G
    ``theta = (G - 1)(1 + b1)``.
    """
    th, se, a = f.theta, f.se, 1.0 - f.b1
    if f.cls == 'gain':
        den = a - th
        if den == 0.0:
            return math.inf, math.inf
        return a / den, se * abs(a) / (den * den)
    if f.cls == 'friction_factor':
        return 1.0 + th / (1.0 + f.b1), se / abs(1.0 + f.b1)
    return th / a, se / abs(a)


def _hold(h: Hypothesis, t, idx, j_hi: int, sigma0: float) -> HypothesisResult | None:
    """A sensor output frozen from before the first flag to the end while the relation breaks."""
    y, e = h.y[idx], h.e[idx]
    start = max(j_hi, 0)
    tail = y[start:]
    if tail.size < MIN_HOLD or np.ptp(tail) != 0.0:
        return None
    j0 = start
    while j0 > 0 and y[j0 - 1] == y[start]:
        j0 -= 1
    run = slice(j0, None)
    base = float(np.mean(e[:j0])) if j0 >= MIN_PRE else 0.0
    if not np.max(np.abs(e[run] - base)) > 6.0 * sigma0:
        return None          # the redundant estimate does not move either: no evidence
    zero = y[start] == 0.0
    # a held output repeats the last healthy sample: the fault begins one sample later
    j = j0 if zero or j0 == 0 else j0 + 1
    j = min(j, y.size - 1)
    return HypothesisResult(h, 'zero' if zero else 'hold', float(y[start]), 0.0,
                            float(t[idx[j]]),
                            (float(t[idx[j0]]), float(t[idx[min(j0 + 1, y.size - 1)]])),
                            math.inf, 1.0, -math.inf, math.inf, definite=2)


def _stuck(h: Hypothesis, t, u, idx, j_hi: int, sigma0: float) -> HypothesisResult | None:
    """Motor (link) at rest after the flag although it moved before and is driven now."""
    if j_hi < MIN_PRE:
        return None
    v = h.motion[idx]
    vmax = float(np.max(np.abs(v[:j_hi + 1])))
    post = slice(j_hi, None)
    v_stop = 0.02 * vmax
    if not vmax > 0.0 or np.mean(np.abs(v[post]) < v_stop) < 0.9:
        return None
    r = (h.e + h.y)[idx]                       # the observed friction (minus the constant)
    drive = float(np.median(np.abs(r[post])))
    if h.target == 'motor':
        cmd = u[idx[post], IN_TAU_M_DES]
        if np.all(np.isfinite(cmd)):
            drive = min(drive, float(np.median(np.abs(cmd))))
    if not (h.coulomb > 0.0 and drive > 3.0 * h.coulomb):
        return None
    moving = np.flatnonzero(np.abs(v[:j_hi + 1]) >= v_stop)
    j = int(moving[-1]) + 1 if moving.size else 0
    # it stopped after its last motion and before the first flag
    j_end = max(min(j_hi, idx.size - 1), j)
    return HypothesisResult(h, 'stuck', drive / h.coulomb, None, float(t[idx[j]]),
                            (float(t[idx[j]]), float(t[idx[j_end]])), math.inf, 1.0,
                            -math.inf, math.inf, bound='lower', definite=1)
