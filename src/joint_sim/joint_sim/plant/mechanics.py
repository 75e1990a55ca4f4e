"""Two-mass flexible joint: stiffness with hysteresis, damping, LuGre friction, gravity.

Thesis eqs. 4.5-4.13.  Motor side (motor coordinates)::

    B_m ddtheta_m = tau_m - tau_J/N - tau_D/N - tau_f                     (4.5)
    tau_D = d (dtheta_m/N - dq)                                           (4.6)

link side::

    M ddq = tau_J + tau_D - tau_f,link - tau_ext,  tau_ext = tau_g + tau_L + tau_in   (4.7)
    tau_g = m g l_c sin(q + offset)

The thesis writes the same tau_f in 4.5 and 4.7; here the link side has its own bearing friction
(parameter file: 'link bearing friction, if modelled separately'), set its Coulomb/static values to
zero to drop it.  Joint torque (4.11-4.13)::

    tau_J = a1 D + a2 D^3 + a3 D^5 + tau_h,  D = theta_m/N - q   (|D| <= D_max; beyond: slope K3)
    dtau_h/dt = -alpha |dD/dt| tau_h + A dD/dt

LuGre (4.8-4.10): ``tau_f = s0 z + s1 dz/dt + s2 w``, ``dz/dt = w - s0 |w| z / g(w)``,
``g(w) = Tc + (Ts - Tc) exp(-(w/ws)^2)``.

Integration over one step h: the bristle states z and the hysteresis torque are stiff (rates up
to s0 |w|/g(w) ~ 1e5 1/s) and are advanced *exactly* for the velocity at the step start
(``x_ss + (x - x_ss) exp(-lambda h)``), their step-mean values enter the forces; the four rigid
states (theta_m, dtheta_m, q, dq) use classic RK4.
"""
from __future__ import annotations

import math

import numba


@numba.njit(cache=True, error_model='numpy')
def spring_torque(defl: float, a1: float, a2: float, a3: float, d_max: float,
                  k3: float) -> float:
    """Elastic joint torque (N m) of the deflection ``defl`` (rad), eq. 4.11 without tau_h."""
    ad = abs(defl)
    if ad <= d_max:
        d2 = defl * defl
        return defl * (a1 + d2 * (a2 + a3 * d2))
    dm2 = d_max * d_max
    edge = d_max * (a1 + dm2 * (a2 + a3 * dm2))
    return math.copysign(edge + k3 * (ad - d_max), defl)


@numba.njit(cache=True, error_model='numpy')
def spring_energy(defl: float, a1: float, a2: float, a3: float, d_max: float,
                  k3: float) -> float:
    """Potential energy (J) of the spring at deflection ``defl`` (integral of spring_torque)."""
    ad = abs(defl)
    x = min(ad, d_max)
    e = a1 * x ** 2 / 2.0 + a2 * x ** 4 / 4.0 + a3 * x ** 6 / 6.0
    if ad > d_max:
        edge = d_max * (a1 + d_max ** 2 * (a2 + a3 * d_max ** 2))
        y = ad - d_max
        e += edge * y + k3 * y * y / 2.0
    return e


@numba.njit(cache=True, error_model='numpy')
def relax_exact(x0: float, drive: float, rate: float, h: float):
    """Exact solution of ``dx/dt = drive - rate * x`` over h (drive, rate >= 0 constant).

    Returns ``(x(h), mean of x over [0, h])``.
    """
    lam_h = rate * h
    if lam_h < 1e-12:
        xe = x0 + drive * h
        return xe, x0 + 0.5 * drive * h
    em1 = math.expm1(-lam_h)          # exp(-lambda h) - 1, accurate for small lambda h
    x_ss = drive / rate
    xe = x_ss + (x0 - x_ss) * (1.0 + em1)
    return xe, x_ss + (x0 - x_ss) * (-em1 / lam_h)


@numba.njit(cache=True, error_model='numpy')
def lugre_g(w: float, tc: float, ts: float, ws: float) -> float:
    """Stribeck curve g(w) (eq. 4.10) in N m."""
    r2 = (w / ws) ** 2
    if r2 > 745.0:                     # exp(-r2) underflows to 0
        return tc
    return tc + (ts - tc) * math.exp(-r2)


@numba.njit(cache=True, error_model='numpy')
def lugre_step(z0: float, w0: float, h: float, tc: float, ts: float, ws: float, s0: float,
               s1: float):
    """Exact bristle update for the speed w0 over h.

    Returns ``(z_end, tau_bristle)`` with the step-mean bristle torque
    ``s0 * mean(z) + s1 * mean(dz/dt)`` (N m); the viscous part s2 w is added by the caller.
    """
    if s0 <= 0.0:
        return 0.0, 0.0
    g = lugre_g(w0, tc, ts, ws)
    rate = s0 * abs(w0) / g if g > 0.0 else 0.0
    ze, zm = relax_exact(z0, w0, rate, h)
    return ze, s0 * zm + s1 * (ze - z0) / h


@numba.njit(cache=True, error_model='numpy')
def hysteresis_step(th0: float, rate_defl: float, h: float, alpha: float, a: float):
    """Exact update of eq. 4.12 for a constant deflection rate; returns (tau_h_end, mean)."""
    return relax_exact(th0, a * rate_defl, alpha * abs(rate_defl), h)


@numba.njit(cache=True, error_model='numpy')
def rigid_rhs(th: float, w: float, q: float, dq: float, tau_m: float, tau_h: float,
              tau_bm: float, tau_bl: float, tau_in: float, n: float, bm: float, ml: float,
              d: float, a1: float, a2: float, a3: float, dmax: float, k3: float, s2m: float,
              s2l: float, mgl: float, g_off: float, tau_load: float):
    """Accelerations (ddtheta_m, ddq) of eqs. 4.5/4.7 with frozen bristle/hysteresis torques."""
    defl = th / n - q
    tau_j = spring_torque(defl, a1, a2, a3, dmax, k3) + tau_h
    tau_d = d * (w / n - dq)
    tau_fm = tau_bm + s2m * w
    tau_fl = tau_bl + s2l * dq
    tau_ext = mgl * math.sin(q + g_off) + tau_load + tau_in
    ddth = (tau_m - tau_j / n - tau_d / n - tau_fm) / bm
    ddq = (tau_j + tau_d - tau_fl - tau_ext) / ml
    return ddth, ddq
