"""Change detection on normalized residuals: CUSUM and GLR tests (thesis outlook 7.2).

A fixed threshold sees a fault only when one sample of the residual exceeds it; a small
persistent change -- "clearly visible in the residuals" (thesis Fig. 6.4) but below the
threshold -- is missed.  The sequential tests here accumulate it.  Each watched residual
(:data:`joint_fdi.core.signals.CHANGE_BASES`) is first normalized by the threshold that applies to
the sample (``z = r / threshold``; with dynamic thresholds this removes the operating-point
dependence of the model errors) and clipped to +-``processing.change_clip`` (a single large
sample is the fixed threshold's business; clipped, it cannot hold a sequential test up for long).
With model tolerances (:mod:`joint_fdi.core.tolerances`) the part of the residual the model's
uncertainty explains at that sample is removed first, ``z = sign(r) max(0, |r| - tol) /
threshold`` (``threshold`` the calibrated part, without ``tol``): a joint whose parameters sit
anywhere within their tolerance gives a persistent bias below ``tol``, which a CUSUM would
otherwise accumulate however small it is.  Then

- **CUSUM** (Page): ``g+ = max(0, g+ + z - nu)``, ``g- = max(0, g- - z - nu)``, statistic
  ``max(g+, g-)`` (residuals that are magnitudes, the ``lim_*``, use ``g+`` only), each capped
  at :data:`CAP_FACTOR` times its threshold so that it falls below it soon after the fault is
  gone;
- **GLR** for a change of the mean of unknown size and onset: ``max_L (S_k - S_{k-L})^2 / (2 L)``
  over windows ``L`` = 4, 8, ... samples up to ``processing.glr_window_s`` (``S`` the running sum
  of ``z``); the maximizing ``L`` estimates the onset.

Both statistics are new residuals (``cusum_<base>``, ``glr_<base>``, method ``change``) with
thresholds calibrated like every other one (margin x the fault-free maximum), so the zero
false-alarm rule holds for them too.  A sample where the base residual is not evaluated (NaN)
restarts its tests.  :func:`change_step` and :func:`change_run` are compiled and give identical
results; the FDI node and the offline replay both go through them.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.params import FdiParams
from joint_fdi.core.signals import (
    CHANGE_BASE_INDEX, CHANGE_BASES, N_CHANGE, N_RES, R_CUSUM0, R_GLR0,
)

MIN_WINDOW = 4
#: a CUSUM statistic is held at most this many times its threshold
CAP_FACTOR = 1.5
# per base: g+, g-, samples since restart, ring position, then the ring of running sums
C_GP, C_GM, C_COUNT, C_POS, C_SUM, C_RING = range(6)


def change_parameters(params: FdiParams) -> tuple:
    """``(drift, windows, ring)``: CUSUM drift, GLR window lengths (samples), ring length."""
    pr = params.processing
    longest = max(MIN_WINDOW, int(round(pr.glr_window_s / pr.sample_period_s)))
    windows = []
    w = MIN_WINDOW
    while w <= longest:
        windows.append(w)
        w *= 2
    return (float(pr.cusum_drift), np.array(windows, dtype=np.int64), windows[-1] + 1,
            float(pr.change_clip))


#: which bases are magnitudes (>= 0): one-sided CUSUM
ONE_SIDED = np.array([b.startswith('lim_') for b in CHANGE_BASES], dtype=np.bool_)
BASE_INDEX = np.array(CHANGE_BASE_INDEX, dtype=np.int64)


class ChangeDetector:
    """The change statistics of one stream (state + parameters).

    ``cusum_thresholds``: the thresholds of the ``cusum_*`` residuals (N_CHANGE,), for the cap;
    None (calibration): no cap.
    """

    def __init__(self, params: FdiParams, cusum_thresholds: NDArray | None = None) -> None:
        self.drift, self.windows, self.ring, self.clip = change_parameters(params)
        self.cap = np.full(N_CHANGE, np.inf) if cusum_thresholds is None \
            else CAP_FACTOR * np.asarray(cusum_thresholds, np.float64)
        self.state = np.zeros((N_CHANGE, C_RING + self.ring))

    def reset(self) -> None:
        """Restart every test."""
        self.state[:] = 0.0

    def step(self, r: NDArray[np.float64], thr: NDArray[np.float64],
             tol: NDArray[np.float64] | None = None) -> None:
        """Fill the change statistics of one residual row ``r`` in place.

        ``thr``: the calibrated thresholds of the sample, ``tol``: its model-tolerance terms
        (None: 0; the threshold applied to the flags is ``thr + tol``).
        """
        change_step(self.state, r, thr, _NO_TOL if tol is None else tol, self.drift, self.clip,
                    self.cap, self.windows, ONE_SIDED, BASE_INDEX)

    def run(self, r: NDArray[np.float64], thr: NDArray[np.float64],
            tol: NDArray[np.float64] | None = None) -> None:
        """Fill them for every row of ``r`` (n, N_RES); ``thr``, ``tol`` (n, N_RES) as in step."""
        if tol is None:
            tol = np.zeros_like(thr)
        change_run(self.state, r, thr, tol, self.drift, self.clip, self.cap, self.windows,
                   ONE_SIDED, BASE_INDEX)


_NO_TOL = np.zeros(N_RES)


@numba.njit(cache=True, error_model='numpy')
def change_step(cs: NDArray[np.float64], r: NDArray[np.float64], thr: NDArray[np.float64],
                tol: NDArray[np.float64], drift: float, clip: float, cap: NDArray[np.float64],
                windows: NDArray[np.int64], one_sided: NDArray[np.bool_],
                base: NDArray[np.int64]) -> None:
    """One sample of the CUSUM and GLR statistics (see the module docstring)."""
    ring = cs.shape[1] - C_RING
    for b in range(base.shape[0]):
        i = base[b]
        if tol[i] > 0.0:
            # the part the model's tolerance explains is not a change
            z = math.copysign(max(abs(r[i]) - tol[i], 0.0), r[i]) / thr[i]
        else:
            z = r[i] / thr[i]
        if not np.isfinite(z):
            # not evaluated (or a threshold of inf: never flags): restart
            cs[b, C_GP] = 0.0
            cs[b, C_GM] = 0.0
            cs[b, C_COUNT] = 0.0
            cs[b, C_POS] = 0.0
            cs[b, C_SUM] = 0.0
            r[R_CUSUM0 + b] = np.nan
            r[R_GLR0 + b] = np.nan
            continue
        z = min(max(z, -clip), clip)
        gp = min(max(0.0, cs[b, C_GP] + z - drift), cap[b])
        cs[b, C_GP] = gp
        if one_sided[b]:
            g = gp
        else:
            gm = min(max(0.0, cs[b, C_GM] - z - drift), cap[b])
            cs[b, C_GM] = gm
            g = max(gp, gm)
        r[R_CUSUM0 + b] = g
        # GLR over the windows that fit since the restart
        count = int(cs[b, C_COUNT])
        pos = int(cs[b, C_POS])
        s = cs[b, C_SUM] + z
        cs[b, C_SUM] = s
        cs[b, C_RING + pos] = s
        best = 0.0
        for w in windows:
            if w > count:
                break
            j = pos - w
            if j < 0:
                j += ring
            d = s - cs[b, C_RING + j]
            v = d * d / (2.0 * w)
            if v > best:
                best = v
        r[R_GLR0 + b] = best
        cs[b, C_POS] = float((pos + 1) % ring)
        if count < ring:
            cs[b, C_COUNT] = float(count + 1)


@numba.njit(cache=True, error_model='numpy')
def change_run(cs: NDArray[np.float64], r: NDArray[np.float64], thr: NDArray[np.float64],
               tol: NDArray[np.float64], drift: float, clip: float, cap: NDArray[np.float64],
               windows: NDArray[np.int64], one_sided: NDArray[np.bool_],
               base: NDArray[np.int64]) -> None:
    """:func:`change_step` over every row of ``r``, ``thr`` and ``tol`` (n, N_RES)."""
    for j in range(r.shape[0]):
        change_step(cs, r[j], thr[j], tol[j], drift, clip, cap, windows, one_sided, base)


assert N_RES >= R_GLR0 + N_CHANGE
