"""How large a line-current observer residual a rotor-angle error could make (issue 14).

The line-current observer (5.25-5.36) takes the back-EMF's angle from theta_m: an error ``e``
of that reading turns each branch's back-EMF ``K_e w table(p theta_m)`` by ``p e``.  Whatever
``e``, a branch's back-EMF then moves by at most ``2 K_e |w| max|table|``; through the winding
(first order, DC gain ``1/R``, time constant ``L/R``) its current by at most that over ``R``;
and a line current is the difference of two branch currents::

    |r_line| <= 4 K_e max|table| |w| / R

with ``|w|`` the largest motor speed over the last :data:`WINDOW_TAUS` winding time constants
(the winding forgets older errors).  The motor speed is bounded without trusting theta_m: the
spring ties it to the link, ``theta_m / N = q + tau_J / K``, so
``|w| <= max(|d theta_m/dt|, N |d(q + tau_J/K)/dt|)`` -- the first term for a right reading,
the second for a wrong one (a frozen, jumping or drifting theta_m).  A line-current observer
residual beyond :data:`MARGIN` times this bound (and beyond :data:`FLOOR_A`) cannot be the
motor encoder's: the isolator takes it out of the run's sets
(:class:`joint_fdi.core.isolation.Isolator`).  In the campaign (24 Dec 2026, every motor-encoder
fault of the nominal and spread plants, full variant) no residual passed the bound; balanced
shorts and closed switches, idle and open switches and phase breaks passed it in 16 runs whose
verdict had kept the motor encoder (14 nominal, 2 spread: now to the class).

The bound needs theta_m, q and tau_J at the sample (else it is infinite: nothing excluded).
:meth:`AngleBound.step` and :meth:`AngleBound.run` share one compiled loop, on the readings
rounded to float32 as the campaign records keep them, so a re-isolation from a record gives
the run's own verdicts.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.signals import G_THM, G_TJ, G_Q, IN_Q, IN_TAU_J, IN_THETA_M

#: the bound a residual must pass, in units of the largest residual an angle error can make.
#: The bound is tight: the campaign's theta_m drifts and shifts (angle errors of up to pi / p)
#: reached 1.04 of it (the averaged winding model, the back-EMF table's harmonics), and the
#: magnet constant may be 2 % above the model's; balanced shorts and closed switches lie at
#: 0.9-2.9 of it, phase breaks mostly below 1.2, winding shorts below 0.2
MARGIN = 1.5
#: ... and in amperes (a residual that small is not evidence against anything)
FLOOR_A = 1.0
#: the window of the motor speed, in winding time constants L/R (e^-5: older errors are gone)
WINDOW_TAUS = 5.0
#: samples the window may hold (beyond that, at rates above ~ CAPACITY / window, the bound is
#: infinite: nothing is excluded)
CAPACITY = 1024
# state: last time, last theta_m, last q + tau_J/K, head index, count, then (t, w) pairs
_S_T, _S_TH, _S_QS, _S_HEAD, _S_COUNT = range(5)
_S_BUF = 5


def new_state() -> NDArray[np.float64]:
    """A fresh state: no previous sample, an empty window."""
    st = np.zeros(_S_BUF + 2 * CAPACITY)
    st[_S_T] = st[_S_TH] = st[_S_QS] = np.nan
    return st


@numba.njit(cache=True)
def bound_one(st, t, th, q, tj, ok, coef, n_gear, k_inv, window_s) -> float:
    """The bound (A) at one sample; ``ok``: theta_m, q and tau_J valid there."""
    if ok == 0 or not (math.isfinite(th) and math.isfinite(q) and math.isfinite(tj)):
        st[_S_T] = st[_S_TH] = st[_S_QS] = np.nan
        st[_S_COUNT] = 0.0
        return np.inf
    qs = q + tj * k_inv
    dt = t - st[_S_T]
    if not (dt > 0.0):               # the first sample (NaN) or a time that went back
        w = np.inf
    else:
        w = max(abs(th - st[_S_TH]), n_gear * abs(qs - st[_S_QS])) / dt
    st[_S_T], st[_S_TH], st[_S_QS] = t, th, qs
    head = int(st[_S_HEAD])
    st[_S_BUF + 2 * head] = t
    st[_S_BUF + 2 * head + 1] = w
    st[_S_HEAD] = (head + 1) % CAPACITY
    count = min(int(st[_S_COUNT]) + 1, CAPACITY)
    st[_S_COUNT] = count
    wmax = 0.0
    for j in range(count):
        i = (head - j) % CAPACITY
        if st[_S_BUF + 2 * i] < t - window_s:
            return coef * wmax
        wmax = max(wmax, st[_S_BUF + 2 * i + 1])
    if count == CAPACITY:
        return np.inf                # the window holds more samples than the buffer
    return coef * wmax


@numba.njit(cache=True)
def bound_run(st, t, th, q, tj, ok, coef, n_gear, k_inv, window_s, out) -> None:
    """:func:`bound_one` for each sample of ``t``, into ``out``."""
    for k in range(t.shape[0]):
        out[k] = bound_one(st, t[k], th[k], q[k], tj[k], ok[k], coef, n_gear, k_inv, window_s)


class AngleBound:
    """The bound of :mod:`joint_fdi.core.angle_bound` for one recording or live stream.

    ``enabled`` only with the line-current observer and the three readings theta_m, q and
    tau_J; otherwise every bound is infinite.
    """

    def __init__(self, params, table: NDArray[np.float64], groups, line_observer: bool):
        m = params.model
        self.enabled = bool(line_observer) and {'motor_encoder', 'link_encoder',
                                                'joint_torque'} <= set(groups)
        tmax = float(np.max(np.abs(table))) if np.size(table) else 1.0
        self.coef = MARGIN * 4.0 * m.bemf_constant_vs_per_rad * tmax / m.resistance_ohm
        self.n_gear = float(m.gear_ratio)
        self.k_inv = 1.0 / m.stiffness_nm_per_rad
        self.window_s = WINDOW_TAUS * m.inductance_h / m.resistance_ohm
        self.state = new_state()

    def reset(self) -> None:
        """Forget the previous samples."""
        self.state = new_state()

    def run(self, t, u, valid) -> NDArray[np.float64]:
        """The bound (A) of every row of ``u`` (n, N_IN) with ``valid`` (n, N_GROUPS)."""
        n = np.shape(t)[0]
        out = np.full(n, np.inf)
        if not self.enabled or n == 0:
            return out
        u32 = np.asarray(u, np.float32).astype(np.float64)
        v = np.asarray(valid)
        ok = ((v[:, G_THM] != 0) & (v[:, G_Q] != 0) & (v[:, G_TJ] != 0)).astype(np.uint8)
        bound_run(self.state, np.ascontiguousarray(t, np.float64),
                  np.ascontiguousarray(u32[:, IN_THETA_M]), np.ascontiguousarray(u32[:, IN_Q]),
                  np.ascontiguousarray(u32[:, IN_TAU_J]), ok, self.coef, self.n_gear,
                  self.k_inv, self.window_s, out)
        return out

    def step(self, t: float, u, valid) -> float:
        """The bound (A) of one sample (the same arithmetic as :meth:`run`)."""
        if not self.enabled:
            return np.inf
        ok = 1 if valid[G_THM] and valid[G_Q] and valid[G_TJ] else 0
        return bound_one(self.state, float(t), float(np.float32(u[IN_THETA_M])),
                         float(np.float32(u[IN_Q])), float(np.float32(u[IN_TAU_J])), ok,
                         self.coef, self.n_gear, self.k_inv, self.window_s)
