"""The change-point fit of the fault identification: a fault model with its onset time.

The least-squares fit of a fault model (offset, gain, drift, friction factor) on a healthy
baseline, with the change time profiled in closed form over the candidate samples (the
maximum-likelihood change time), its likelihood-ratio interval and BIC; robust noise and
AR(1) estimates of the fit residuals.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

MIN_PRE = 20          # samples before the earliest change time considered (baseline)
CHI2_1_95 = 3.841     # chi-square(1) 95 % quantile: the onset's likelihood-ratio interval


# ----------------------------------------------------------------------------- statistics
def robust_noise(x: NDArray[np.float64]) -> float:
    """Standard deviation of the white noise on ``x`` from its first differences; 0 if unknown.

    The median absolute deviation of the differences: a step or a slow fault in ``x`` does not
    inflate it.
    """
    if x.size < 3:
        return 0.0
    d = np.diff(x)
    return float(np.median(np.abs(d - np.median(d)))) / (0.6745 * math.sqrt(2.0))


def revcumsum(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tail sums: element j is the sum of ``x[j:]``."""
    return np.cumsum(x[::-1])[::-1]


def ar1(r: NDArray[np.float64]) -> float:
    """Lag-1 autocorrelation of a fit residual, clipped to [0, 0.98]."""
    if r.size < 3:
        return 0.0
    rc = r - r.mean()
    den = float(rc @ rc)
    if den <= 0.0:
        return 0.0
    return float(min(max(float(rc[:-1] @ rc[1:]) / den, 0.0), 0.98))


# ----------------------------------------------------------------------------- the fit
@dataclass(frozen=True)
class Fit:
    """One fault model fitted with its change time (indices into the window's samples)."""

    cls: str
    j: int                    # change sample
    theta: float              # tail coefficient
    se: float                 # its standard error (autocorrelation-inflated)
    rss: float
    n_eff: float
    interval: tuple           # onset interval (s)
    k: int                    # parameters: baseline, coefficient, change time
    b1: float                 # healthy slope of the baseline on y
    pre_sd: float             # spread of the fit residual before the change (healthy noise)
    resid: NDArray[np.float64]


def profile(tt, e, w, z, drift: bool, j_lo: int, j_hi: int) -> NDArray[np.float64]:
    """RSS of ``e = w beta + theta h_j`` for every change sample j in [j_lo, j_hi].

    ``w`` (n, p) is the healthy baseline over the whole window, ``h_j = z 1[i >= j]`` (``z``
    fixed) or, for a drift, ``(t_i - t_j) 1[i >= j]``.  Closed form by Frisch-Waugh-Lovell:
    with ``e~`` the residual of e on w, ``RSS_j = e~'e~ - (h_j'e~)^2 / (h_j'h_j - g_j' M g_j)``,
    ``g_j = w'h_j``, ``M = (w'w)^-1``; every tail sum is one reverse cumulative sum.
    """
    beta, *_ = np.linalg.lstsq(w, e, rcond=None)
    er = e - w @ beta
    see = float(er @ er)
    m_inv = np.linalg.pinv(w.T @ w)
    if drift:
        s = tt - tt[0]
        cnt = e.size - np.arange(e.size)

        def tail(v):             # sum over i >= j of v_i (s_i - s_j)
            return revcumsum(v * s) - s * revcumsum(v)
        c = tail(er)
        bb = revcumsum(s * s) - 2.0 * s * revcumsum(s) + s * s * cnt
        g = np.column_stack([tail(w[:, k]) for k in range(w.shape[1])])
    else:
        c = revcumsum(z * er)
        bb = revcumsum(z * z)
        g = np.column_stack([revcumsum(z * w[:, k]) for k in range(w.shape[1])])
    sl = slice(j_lo, j_hi + 1)
    c, bb, g = c[sl], bb[sl], g[sl]
    den = bb - np.einsum('ij,jk,ik->i', g, m_inv, g)
    ok = den > 1e-9 * np.maximum(bb, 1e-300)
    rss = np.full(den.shape, see)
    rss[ok] = see - c[ok] * c[ok] / den[ok]
    return np.maximum(rss, 0.0)


def fit_model(cls: str, tt, e, z, j_lo: int, j_hi: int, nuis=None,
              own: bool = False) -> Fit | None:
    """Profile the change time over [j_lo, j_hi], then least squares at the best one.

    The model is ``e = b0 + b1 nuis + theta h_j``: the healthy baseline (``nuis``: structure of
    the healthy deviation, e.g. the torque for the gear's hysteresis; None: a constant) over the
    whole window, the fault after the change.  ``own``: the nuisance is the sensor's own output,
    whose fault then also scales ``b1`` (see ``fault_hypotheses._size``).  ``j_hi < j_lo`` (no
    samples before the first flag): the fault is taken as present from the window's first sample
    and fitted without a baseline.
    """
    drift = cls == 'drift'
    n = e.size
    baseline = j_hi >= j_lo
    cols = [np.ones(n)] + ([nuis] if nuis is not None and np.ptp(nuis) > 0.0 else [])
    w = np.column_stack(cols) if baseline else np.zeros((n, 0))
    if baseline:
        rss = profile(tt, e, w, z, drift, j_lo, j_hi)
        j = j_lo + int(np.argmin(rss))
    else:
        rss, j = None, 0
    h = (tt - tt[j]) if drift else np.array(z, dtype=np.float64)
    h[:j] = 0.0
    if not np.any(h != 0.0):
        return None
    x = np.column_stack([w, h])
    coef, *_ = np.linalg.lstsq(x, e, rcond=None)
    r = e - x @ coef
    rho = ar1(r)
    n_eff = max(n * (1.0 - rho) / (1.0 + rho), 4.0)
    rss_best = float(r @ r)
    s2 = rss_best / max(n - x.shape[1] - 1, 1)
    cov = np.linalg.pinv(x.T @ x) * s2 * (1.0 + rho) / (1.0 - rho)
    se = math.sqrt(max(float(cov[-1, -1]), 0.0))
    if rss is not None:
        lr = n_eff * np.log(np.maximum(rss, 1e-300) / max(rss_best, 1e-300))
        inside = np.flatnonzero(lr <= CHI2_1_95)
        interval = (float(tt[j_lo + inside[0]]), float(tt[j_lo + inside[-1]])) \
            if inside.size else (float(tt[j]), float(tt[j]))
    else:
        interval = (float(tt[0]), float(tt[0]))
    b1 = float(coef[1]) if own and w.shape[1] == 2 else 0.0
    pre_sd = float(np.std(r[:j])) if j >= MIN_PRE else float(np.std(r))
    return Fit(cls, j, float(coef[-1]), se, rss_best, n_eff, interval, x.shape[1] + 1, b1,
                pre_sd, r)


def bic(rss: float, scale: float, n_eff: float, k: int) -> float:
    """BIC of a Gaussian fit with ``n_eff`` independent samples; ``scale`` = n sigma0^2."""
    return n_eff * math.log(max(rss, 1e-300) / max(scale, 1e-300)) + k * math.log(n_eff)

