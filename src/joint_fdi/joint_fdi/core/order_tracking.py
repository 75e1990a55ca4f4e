"""The compiled order-tracking kernel of :class:`joint_fdi.core.spectral.SpectralDetector`.

Resampling of the motor-side torque balance on a uniform theta_m grid, the filter-compensated
phasor sums per block of travel and the sliding-window spectra with the fault-free constant and
Coulomb parts removed (steps 1-5 of :mod:`joint_fdi.core.spectral`).  The state lives in arrays
the detector allocates; :func:`spec_run` loops over the same :func:`spec_step` as one call per
sample does, so both give bit-identical outputs.

Arrays (k watched orders, ``nb + 1`` block slots, the one being filled included):

- ``fs`` (F_LEN,): scalar state (``F_*`` slots), ``cfg`` (C_LEN,): configuration (``C_*``);
- ``br`` (nb + 1, BR_LEN): per block count, sum x, sum s, sum s x, time of the first point;
- ``bc`` (nb + 1, 4, k) complex: per block and order sum x e, s x e, e, s e (``BC_*``);
- ``bw`` (nb + 1, 2, k): per block and order the count and the direction sum of the points;
- ``amp`` (2, k): position- and direction-locked amplitudes (N m) of the last window;
- ``hk`` (k,), ``gate`` (k,): per sample interval the compensation 1/H and whether the order
  is below the frequency limit; ``ph`` the phasor table, ``nk`` the orders on it, ``hinv`` the
  compensation table over [0, 2 pi max_frequency_hz].
"""
from __future__ import annotations

import math

import numba
import numpy as np

# scalar state slots
(F_HAS_PREV, F_T, F_TH, F_X, F_CUR, F_NDONE, F_OUT_POS, F_OUT_DIR, F_OUT_SHARE,
 F_T_OLDEST, F_WIN_OK) = range(11)
F_LEN = 11
N_OUT = 3
# per-block real sums: count, sum x, sum s, sum s x, time of the first grid point
(BR_N, BR_X, BR_S, BR_SX, BR_T0) = range(5)
BR_LEN = 5
# per-block per-order complex sums: x e, s x e, e, s e  (e = gated phasor / H)
(BC_X, BC_SX, BC_E, BC_SE) = range(4)
# configuration vector slots
(C_DTH, C_L, C_NB, C_MBLK, C_WMIN, C_OMCAP, C_DOM, C_NH, C_COV, C_MAXAGE,
 C_MINDIR) = range(11)
C_LEN = 11


@numba.njit(cache=True, error_model='numpy')
def spec_reset(fs, bc, bw, br, amp) -> None:
    """Empty every window sum; the outputs and the spectrum NaN (a new recording)."""
    fs[:] = 0.0
    fs[F_OUT_POS] = np.nan
    fs[F_OUT_DIR] = np.nan
    fs[F_OUT_SHARE] = np.nan
    bc[:] = 0.0
    bw[:] = 0.0
    br[:] = 0.0
    amp[:] = np.nan


@numba.njit(cache=True, error_model='numpy')
def _evaluate(fs, bc, bw, br, amp, cfg, cur) -> None:  # noqa: C901,PLR0915 -- compiled per-sample kernel
    """Spectra of the window = every block slot except ``cur`` (the one being filled)."""
    nslot = br.shape[0]
    k_n = bw.shape[2]
    n = 0.0
    sx = 0.0
    ss = 0.0
    ssx = 0.0
    t0 = np.inf
    for j in range(nslot):
        if j == cur:
            continue
        n += br[j, BR_N]
        sx += br[j, BR_X]
        ss += br[j, BR_S]
        ssx += br[j, BR_SX]
        t0 = min(t0, br[j, BR_T0])
    mx = sx / n
    ms = ss / n
    msx = ssx / n
    det = 1.0 - ms * ms
    if det > 1e-9:
        a = (mx - ms * msx) / det
        b = (msx - ms * mx) / det
    else:                       # one direction only: s x carries no new information
        a = mx
        b = 0.0
    best_x = -1.0
    best_y = -1.0
    best_c = -1.0
    share = np.nan
    need = cfg[C_COV] * n
    for k in range(k_n):
        cx = 0.0 + 0.0j
        csx = 0.0 + 0.0j
        ce = 0.0 + 0.0j
        cse = 0.0 + 0.0j
        w = 0.0
        sw = 0.0
        for j in range(nslot):
            if j == cur:
                continue
            cx += bc[j, BC_X, k]
            csx += bc[j, BC_SX, k]
            ce += bc[j, BC_E, k]
            cse += bc[j, BC_SE, k]
            w += bw[j, 0, k]
            sw += bw[j, 1, k]
        if w < need or w <= 0.0:
            amp[0, k] = np.nan
            amp[1, k] = np.nan
            continue
        # demodulated order k, the fitted constant and Coulomb-like parts removed
        px = (cx - a * ce - b * cse) / w
        py = (csx - a * cse - b * ce) / w
        # x = (P + Q s) e^{j k theta}: mean(x e) = P + sk Q, mean(s x e) = sk P + Q
        sk = sw / w
        separable = 0.5 * (1.0 - abs(sk)) >= cfg[C_MINDIR]
        if separable:
            dk = 1.0 - sk * sk
            pp = (px - sk * py) / dk
            py = (py - sk * px) / dk
            px = pp
        else:                   # (almost) one direction: the parts cannot be told apart
            py = px
        xk = abs(px) * 2.0
        yk = abs(py) * 2.0
        ck = max(xk, yk)
        if ck > best_c:
            best_c = ck
            share = yk * yk / (xk * xk + yk * yk) if separable and ck > 0.0 else np.nan
        amp[0, k] = xk
        amp[1, k] = yk
        best_x = max(best_x, xk)
        best_y = max(best_y, yk)
    fs[F_OUT_POS] = best_x if best_x >= 0.0 else np.nan
    fs[F_OUT_DIR] = best_y if best_y >= 0.0 else np.nan
    fs[F_OUT_SHARE] = share
    fs[F_T_OLDEST] = t0
    fs[F_WIN_OK] = 1.0


@numba.njit(cache=True, error_model='numpy')
def _enter(fs, bc, bw, br, amp, hk, gate, ph, nk, cfg, m, s, xv, t) -> None:
    """One grid point (index m, direction s, value xv) into the block being filled."""
    cur = int(fs[F_CUR])
    if br[cur, BR_N] == 0.0:
        br[cur, BR_T0] = t
    br[cur, BR_N] += 1.0
    br[cur, BR_X] += xv
    br[cur, BR_S] += s
    br[cur, BR_SX] += s * xv
    lt = int(cfg[C_L])
    mm = m % lt
    for k in range(nk.shape[0]):
        if gate[k] == 0:
            continue
        e = ph[(nk[k] * mm) % lt] * hk[k]
        bc[cur, BC_X, k] += xv * e
        bc[cur, BC_SX, k] += (s * xv) * e
        bc[cur, BC_E, k] += e
        bc[cur, BC_SE, k] += s * e
        bw[cur, 0, k] += 1.0
        bw[cur, 1, k] += s
    if br[cur, BR_N] >= cfg[C_MBLK]:
        nslot = br.shape[0]
        nxt = (cur + 1) % nslot
        br[nxt, :] = 0.0
        bw[nxt, :, :] = 0.0
        bc[nxt, :, :] = 0.0
        fs[F_CUR] = nxt
        done = fs[F_NDONE] + 1.0
        done = min(done, cfg[C_NB])
        fs[F_NDONE] = done
        if done >= cfg[C_NB]:
            _evaluate(fs, bc, bw, br, amp, cfg, nxt)


@numba.njit(cache=True, error_model='numpy')
def spec_step(fs, bc, bw, br, amp, hk, gate, ph, nk, orders, hinv, cfg,
              t: float, thm: float, x: float, ok: int, out) -> None:
    """One aligned sample: ``thm`` (rad), ``x`` = d^ (N m), ``ok`` = inputs valid; ``out`` (2,)."""
    out[0] = np.nan
    out[1] = np.nan
    out[2] = np.nan
    if ok == 0 or not (math.isfinite(t) and math.isfinite(thm) and math.isfinite(x)):
        fs[F_HAS_PREV] = 0.0          # never interpolate across an invalid sample
        return
    if fs[F_HAS_PREV] != 0.0:
        dt = t - fs[F_T]
        a = fs[F_TH]
        xa = fs[F_X]
        if dt > 0.0 and thm != a:
            w = (thm - a) / dt
            if abs(w) >= cfg[C_WMIN]:
                d = cfg[C_DTH]
                if thm > a:
                    m0 = math.floor(a / d) + 1.0
                    count = int(math.floor(thm / d) - m0) + 1
                    step = 1
                    s = 1.0
                else:
                    m0 = math.ceil(a / d) - 1.0
                    count = int(m0 - math.ceil(thm / d)) + 1
                    step = -1
                    s = -1.0
                if count > 0:
                    aw = abs(w)
                    om_cap = cfg[C_OMCAP]
                    dom = cfg[C_DOM]
                    nh = int(cfg[C_NH])
                    for k in range(nk.shape[0]):
                        om = orders[k] * aw
                        if om > om_cap:
                            gate[k] = 0
                            continue
                        gate[k] = 1
                        pos = om / dom
                        i = int(pos)
                        if i >= nh:
                            i = nh - 1
                        f = pos - i
                        h = hinv[i] + f * (hinv[i + 1] - hinv[i])
                        hk[k] = h if w > 0.0 else h.conjugate()
                    mi = int(m0)
                    for i in range(count):
                        m = mi + step * i
                        alpha = (m * d - a) / (thm - a)
                        xv = xa + alpha * (x - xa)
                        _enter(fs, bc, bw, br, amp, hk, gate, ph, nk, cfg, m, s, xv, t)
    fs[F_HAS_PREV] = 1.0
    fs[F_T] = t
    fs[F_TH] = thm
    fs[F_X] = x
    if fs[F_WIN_OK] != 0.0 and t - fs[F_T_OLDEST] <= cfg[C_MAXAGE]:
        out[0] = fs[F_OUT_POS]
        out[1] = fs[F_OUT_DIR]
        out[2] = fs[F_OUT_SHARE]


@numba.njit(cache=True, error_model='numpy')
def spec_run(fs, bc, bw, br, amp, hk, gate, ph, nk, orders, hinv, cfg, t, thm, x, ok,
             out) -> None:
    """:func:`spec_step` over every sample (rows of ``out`` (n, N_OUT))."""
    for j in range(t.shape[0]):
        spec_step(fs, bc, bw, br, amp, hk, gate, ph, nk, orders, hinv, cfg, t[j], thm[j], x[j],
                  ok[j], out[j])
