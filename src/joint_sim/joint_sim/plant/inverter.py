"""Three-phase MOSFET inverter with free-wheeling diodes, averaged over one PWM period.

Legs a, b, c feed motor terminals a, b, c (thesis Fig. 3.7).  Switch numbering as in the thesis:
MOSFETs 1, 3, 5 are the high-side switches of legs a, b, c ("odd"), 2, 4, 6 the low-side ones
("even"); ``health[2*leg]`` is the high-side, ``health[2*leg + 1]`` the low-side switch.

Per leg and PWM period the drive sets a duty ``d`` (fraction with the high-side gate on, the rest
low-side on) or disables the leg (both gates off: thesis switching state s = 2).  Each switch is
``SW_OK``, ``SW_OPEN`` (never conducts; its diode works), ``SW_CLOSED`` (always conducts) or
``SW_IDLE`` (open circuit, diode gone).  Within a period the leg is high, low, shoot-through
(both conduct: U_dc/2 by the divider, reported as a fraction) or off.  When off, the terminal
voltage is set by the diode that conducts for the sign of the line current (i > 0 into the motor:
low-side diode, v = -V_f; i < 0: high-side diode, v = U_dc + V_f).  With zero current the terminal
floats at the voltage that keeps its line current at zero, unless that voltage would forward-bias
a diode, which then starts conducting (e.g. BEMF above the bus with the inverter shut down).
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

SW_OK = 0
SW_OPEN = 1
SW_CLOSED = 2
SW_IDLE = 3

# leg status after :func:`terminal_voltages`
LEG_DRIVEN = 0       # fully driven by its switches during the whole period
LEG_DIODE_LOW = 1    # off part: low-side diode conducts
LEG_DIODE_HIGH = 2   # off part: high-side diode conducts
LEG_FLOATING = 3     # off part: no conduction, line current held at zero

I_ZERO_A = 1e-6


@numba.njit(cache=True, error_model='numpy')
def leg_fractions(duty: float, enabled: bool, h_hi: int, h_lo: int, u_dc: float):
    """Split one PWM period of a leg: (driven voltage part V, off share, shoot-through share).

    ``V`` is the period-average voltage contributed by the conducting intervals; the leg voltage
    is ``V + f_off * v_off`` with ``v_off`` from the diodes or the floating condition.
    """
    if enabled:
        w_hi = duty
        w_lo = 1.0 - duty
        w_off = 0.0
    else:
        w_hi = 0.0
        w_lo = 0.0
        w_off = 1.0
    v = 0.0
    f_off = 0.0
    f_st = 0.0
    for seg in range(3):
        if seg == 0:
            w = w_hi
            g_hi = True
            g_lo = False
        elif seg == 1:
            w = w_lo
            g_hi = False
            g_lo = True
        else:
            w = w_off
            g_hi = False
            g_lo = False
        if w <= 0.0:
            continue
        hi_on = h_hi == SW_CLOSED or (g_hi and h_hi == SW_OK)
        lo_on = h_lo == SW_CLOSED or (g_lo and h_lo == SW_OK)
        if hi_on and lo_on:
            v += w * 0.5 * u_dc
            f_st += w
        elif hi_on:
            v += w * u_dc
        elif not lo_on:
            f_off += w
    return v, f_off, f_st


@numba.njit(cache=True, error_model='numpy')
def _g_and_r(l_inv, r_ohm, i_ph, e, g, r):
    """G = T L^-1 M_T (terminal 'admittance' of di_line/dt) and r = T L^-1 (R i + e)."""
    tmp = np.empty(3)
    for a in range(3):
        tmp[a] = 0.0
        for b in range(3):
            tmp[a] += l_inv[a, b] * (r_ohm * i_ph[b] + e[b])
    # rows of T: line k = phase k - phase k-1 (k-1 mod 3)
    for k in range(3):
        km = (k + 2) % 3
        r[k] = tmp[k] - tmp[km]
        for j in range(3):
            jm = (j + 2) % 3
            # column j of M_T: +1 at row j, -1 at row j-1, so (L^-1 M_T)[a, j] =
            # L^-1[a, j] - L^-1[a, j-1]; row k of T: +1 at k, -1 at k-1
            g[k, j] = (l_inv[k, j] - l_inv[k, jm]) - (l_inv[km, j] - l_inv[km, jm])


@numba.njit(cache=True, error_model='numpy')
def terminal_voltages(duty: NDArray[np.float64], enabled: NDArray[np.bool_],  # noqa: C901,PLR0915 -- compiled kernel
                      health: NDArray[np.int64], i_ph: NDArray[np.float64],
                      e: NDArray[np.float64], u_dc: float, v_f: float, r_ohm: float,
                      l_inv: NDArray[np.float64], v_out: NDArray[np.float64],
                      status_out: NDArray[np.int64], f_off_out: NDArray[np.float64]) -> float:
    """Period-average terminal voltages (V) of the three legs; returns the shoot-through fraction.

    ``status_out`` receives the LEG_* status, ``f_off_out`` the off fraction of each leg.
    """
    il = np.empty(3)
    il[0] = i_ph[0] - i_ph[2]
    il[1] = i_ph[1] - i_ph[0]
    il[2] = i_ph[2] - i_ph[1]
    lo_b = np.empty(3)
    hi_b = np.empty(3)
    f_st_total = 0.0
    for k in range(3):
        h_hi = health[2 * k]
        h_lo = health[2 * k + 1]
        vfix, f_off, f_st = leg_fractions(duty[k], enabled[k], h_hi, h_lo, u_dc)
        f_st_total += f_st
        f_off_out[k] = f_off
        lo_b[k] = vfix + f_off * (-v_f if h_lo != SW_IDLE else -np.inf)
        hi_b[k] = vfix + f_off * (u_dc + v_f if h_hi != SW_IDLE else np.inf)
        if f_off <= 0.0:
            status_out[k] = LEG_DRIVEN
            v_out[k] = vfix
        elif il[k] > I_ZERO_A and h_lo != SW_IDLE:
            status_out[k] = LEG_DIODE_LOW
            v_out[k] = lo_b[k]
        elif il[k] < -I_ZERO_A and h_hi != SW_IDLE:
            status_out[k] = LEG_DIODE_HIGH
            v_out[k] = hi_b[k]
        else:
            status_out[k] = LEG_FLOATING
            v_out[k] = vfix
    n_float = 0
    for k in range(3):
        if status_out[k] == LEG_FLOATING:
            n_float += 1
    if n_float == 0:
        return f_st_total
    g = np.empty((3, 3))
    r = np.empty(3)
    _g_and_r(l_inv, r_ohm, i_ph, e, g, r)
    for _ in range(4):
        fl = np.empty(3, dtype=np.int64)
        n_float = 0
        for k in range(3):
            if status_out[k] == LEG_FLOATING:
                fl[n_float] = k
                n_float += 1
        if n_float == 0:
            break
        w = np.zeros(3)
        if n_float == 3:
            # only differences matter: solve legs b, c with v_a = 0, then pick the common level
            a11 = g[1, 1]
            a12 = g[1, 2]
            a21 = g[2, 1]
            a22 = g[2, 2]
            det = a11 * a22 - a12 * a21
            w[1] = (r[1] * a22 - a12 * r[2]) / det
            w[2] = (a11 * r[2] - a21 * r[1]) / det
            c_lo = -np.inf
            c_hi = np.inf
            for k in range(3):
                c_lo = max(c_lo, lo_b[k] - w[k])
                c_hi = min(c_hi, hi_b[k] - w[k])
            if c_lo <= c_hi:
                if math.isinf(c_lo) and math.isinf(c_hi):
                    c = 0.5 * u_dc - (w[0] + w[1] + w[2]) / 3.0
                elif math.isinf(c_lo):
                    c = c_hi
                elif math.isinf(c_hi):
                    c = c_lo
                else:
                    c = 0.5 * (c_lo + c_hi)
                for k in range(3):
                    v_out[k] = w[k] + c
                break
            # spread too large: the highest terminal forward-biases its high-side diode
            c = c_lo
            worst = 0
            worst_v = -np.inf
            for k in range(3):
                over = w[k] + c - hi_b[k]
                if over > worst_v:
                    worst_v = over
                    worst = k
            v_out[worst] = hi_b[worst]
            status_out[worst] = LEG_DIODE_HIGH
            continue
        # n_float in (1, 2): solve G_FF v_F = r_F - G_FK v_K
        rhs = np.empty(2)
        for a in range(n_float):
            k = fl[a]
            s = r[k]
            for j in range(3):
                if status_out[j] != LEG_FLOATING:
                    s -= g[k, j] * v_out[j]
            rhs[a] = s
        if n_float == 1:
            k = fl[0]
            w[k] = rhs[0] / g[k, k]
        else:
            k0 = fl[0]
            k1 = fl[1]
            a11 = g[k0, k0]
            a12 = g[k0, k1]
            a21 = g[k1, k0]
            a22 = g[k1, k1]
            det = a11 * a22 - a12 * a21
            w[k0] = (rhs[0] * a22 - a12 * rhs[1]) / det
            w[k1] = (a11 * rhs[1] - a21 * rhs[0]) / det
        worst = -1
        worst_v = 0.0
        for a in range(n_float):
            k = fl[a]
            if w[k] > hi_b[k] and w[k] - hi_b[k] > worst_v:
                worst_v = w[k] - hi_b[k]
                worst = k
            elif w[k] < lo_b[k] and lo_b[k] - w[k] > worst_v:
                worst_v = lo_b[k] - w[k]
                worst = k
        if worst < 0:
            for a in range(n_float):
                v_out[fl[a]] = w[fl[a]]
            break
        if w[worst] > hi_b[worst]:
            v_out[worst] = hi_b[worst]
            status_out[worst] = LEG_DIODE_HIGH
        else:
            v_out[worst] = lo_b[worst]
            status_out[worst] = LEG_DIODE_LOW
    return f_st_total


@numba.njit(cache=True, error_model='numpy')
def project_zero_line_currents(i_ph: NDArray[np.float64], l_inv: NDArray[np.float64],
                               mask: NDArray[np.bool_]) -> None:
    """Force the masked line currents to zero with the least change of magnetic energy.

    ``i <- i - L^-1 P^T (P L^-1 P^T)^-1 P i`` with P the rows of eq. 4.3 picked by ``mask``
    (two rows suffice when all three are masked: the line currents sum to zero).
    """
    rows = np.empty(2, dtype=np.int64)
    n = 0
    for k in range(3):
        if mask[k] and n < 2:
            rows[n] = k
            n += 1
    if n == 0:
        return
    p = np.zeros((n, 3))
    for a in range(n):
        k = rows[a]
        p[a, k] += 1.0
        p[a, (k + 2) % 3] -= 1.0
    wpt = l_inv @ p.T                      # (3, n)
    s = p @ wpt                            # (n, n)
    pi = p @ i_ph                          # (n,)
    if n == 1:
        lam0 = pi[0] / s[0, 0]
        for b in range(3):
            i_ph[b] -= wpt[b, 0] * lam0
    else:
        det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
        lam0 = (pi[0] * s[1, 1] - s[0, 1] * pi[1]) / det
        lam1 = (s[0, 0] * pi[1] - s[1, 0] * pi[0]) / det
        for b in range(3):
            i_ph[b] -= wpt[b, 0] * lam0 + wpt[b, 1] * lam1
