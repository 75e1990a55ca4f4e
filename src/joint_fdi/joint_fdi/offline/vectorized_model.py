"""The FDI's model pieces over whole arrays: the spring, its inverse and the kernel's filters.

Vectorized counterparts of the compiled per-sample functions of
:mod:`joint_fdi.core.residual_kernel` (``spring``, ``spring_slope``, ``deflection``, ``svf``
and the friction observer's lag), for the offline fault identification; the tests check them
against the kernel.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import signal as sps

from joint_fdi.core.params import FdiParams
from joint_fdi.core.residual_kernel import svf_coefficients


def spring(defl: NDArray[np.float64], params: FdiParams) -> NDArray[np.float64]:
    """The FDI's spring torque (N m) of deflections (rad), vectorized ``kernel.spring``."""
    m = params.model
    k, a2, a3, dm = (m.stiffness_nm_per_rad, m.stiffness_a2_nm_per_rad3,
                     m.stiffness_a3_nm_per_rad5, m.stiffness_valid_deflection_rad)
    d2 = defl * defl
    inside = defl * (k + d2 * (a2 + a3 * d2))
    dm2 = dm * dm
    edge = dm * (k + dm2 * (a2 + a3 * dm2))
    slope = k + dm2 * (3.0 * a2 + 5.0 * a3 * dm2)
    outside = np.copysign(edge + slope * (np.abs(defl) - dm), defl)
    return np.where(np.abs(defl) <= dm, inside, outside)


def spring_slope(defl: NDArray[np.float64], params: FdiParams) -> NDArray[np.float64]:
    """D spring / d deflection (N m/rad), vectorized ``kernel.spring_slope``."""
    m = params.model
    ad = np.minimum(np.abs(defl), m.stiffness_valid_deflection_rad)
    d2 = ad * ad
    return m.stiffness_nm_per_rad + d2 * (3.0 * m.stiffness_a2_nm_per_rad3
                                          + 5.0 * m.stiffness_a3_nm_per_rad5 * d2)


def svf_lowpass(x: NDArray[np.float64], hz: float, period_s: float) -> tuple:
    """The kernel's 2nd-order low-pass differentiator over ``x``: (mean, velocity, acceleration).

    Started at rest on the first value (``kernel.svf_reset``); the outputs are the means over
    each period as ``kernel.svf`` returns them, so they match the residuals' filtered terms.
    """
    a00, a01, a10, a11, b0, b1, _w = svf_coefficients(hz, period_s)
    a = np.array([[a00, a01], [a10, a11]])
    b = np.array([[b0], [b1]])
    states = []
    for row, start in (([1.0, 0.0], x[0]), ([0.0, 1.0], 0.0)):
        # state after sample k: C (zI - A)^-1 B z u  (the kernel's update uses u_k)
        num, den = sps.ss2tf(a, b, np.array([row]), np.zeros((1, 1)))
        num = np.append(num[0][1:], 0.0)
        zi = sps.lfilter_zi(num, den) * x[0]
        k, _ = sps.lfilter(num, den, x, zi=zi)
        states.append((np.concatenate(([start], k[:-1])), k))
    (p0, p1), (v0, v1) = states
    return 0.5 * (p0 + p1), (p1 - p0) / period_s, (v1 - v0) / period_s


def first_order_lag(x: NDArray[np.float64], gain_per_s: float, period_s: float
                    ) -> NDArray[np.float64]:
    """The friction observer's first-order lag (its Euler step in the kernel), from rest."""
    g = gain_per_s * period_s
    y = sps.lfilter([g], [1.0, -(1.0 - g)], x, zi=np.array([0.0]))[0]
    return y


def deflection(tau: NDArray[np.float64], params: FdiParams) -> NDArray[np.float64]:
    """Inverse of :func:`spring` by Newton steps (vectorized ``kernel.deflection``)."""
    m = params.model
    x = tau / m.stiffness_nm_per_rad
    if m.stiffness_a2_nm_per_rad3 == 0.0 and m.stiffness_a3_nm_per_rad5 == 0.0:
        return x
    for _ in range(30):
        slope = spring_slope(x, params)
        dx = np.where(slope > 0.0, (spring(x, params) - tau) / slope, 0.0)
        x = x - dx
        if np.all(np.abs(dx) <= 1e-15 + 1e-12 * np.abs(x)):
            break
    return x
