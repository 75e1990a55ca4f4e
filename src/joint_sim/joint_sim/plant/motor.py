"""BLDC in delta connection (thesis 4.1, Fig. 4.6, eqs. 4.1-4.4).

State: phase currents ``i = [i_ab, i_bc, i_ca]`` (A).  Terminal (inverter leg) voltages
``v = [v_a, v_b, v_c]`` (V) give the phase voltages ``v_ph = M_T v`` with
``M_T = [[1,-1,0],[0,1,-1],[-1,0,1]]`` (thesis eq. 5.25); the line currents are
``i_line = T i`` with ``T = M_T^T = [[1,0,-1],[-1,1,0],[0,-1,1]]`` (eq. 4.3).

Phase equations with self-inductance L and mutual inductance M_ind::

    L_mat di/dt = v_ph - R i - e,   L_mat = [[L,M,M],[M,L,M],[M,M,L]],
    e = dtheta_m * k_m * lambda(theta_e),  theta_e = p theta_m mod 2 pi      (4.1, 4.2)

The zero-sequence (circulating) current of the delta has inductance L + 2M and is driven only by
the sum of the BEMFs (zero for the sinusoidal default).  Over one step h with constant
``u = v_ph - e`` the update is exact: ``i+ = Phi i + Gamma u`` with ``Phi = expm(-L_mat^-1 R h)``.

Torque (4.4): ``tau_m = k_m i . lambda(theta_e) + tau_C(theta_m)``.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm


def inductance_matrix(l_h: float, m_h: float) -> NDArray[np.float64]:
    """Phase inductance matrix of the delta winding in H."""
    return np.full((3, 3), m_h) + np.eye(3) * (l_h - m_h)


def discretize(r_ohm: float, l_h: float, m_h: float, h_s: float):
    """Exact zero-order-hold discretization ``(Phi, Gamma, L_inv)`` of the phase equations."""
    lmat = inductance_matrix(l_h, m_h)
    l_inv = np.linalg.inv(lmat)
    a = -r_ohm * l_inv
    phi = expm(a * h_s)
    gamma = np.linalg.solve(a, (phi - np.eye(3)) @ l_inv)
    return phi, gamma, l_inv


@numba.njit(cache=True, error_model='numpy')
def phase_from_line(i1: float, i2: float, i3: float):
    """Zero-circulation phase currents from line currents (inverse of eq. 4.3 on sum(i) = 0)."""
    return (i1 - i2) / 3.0, (i2 - i3) / 3.0, (i3 - i1) / 3.0


SQRT3_2 = math.sqrt(3.0) / 2.0


@numba.njit(cache=True, error_model='numpy')
def park(x0: float, x1: float, x2: float, theta_e: float):
    """Dq components of a phase quantity: ``x_k = x_d cos(theta_e - phi_k) + x_q sin(...)``.

    ``phi = (0, 2 pi/3, -2 pi/3)`` for (ab, bc, ca), matching the BEMF shapes
    ``lambda_ab = sin(theta_e)``, ``lambda_bc = sin(theta_e - 2 pi/3)``,
    ``lambda_ca = sin(theta_e + 2 pi/3)``.
    """
    c = math.cos(theta_e)
    s = math.sin(theta_e)
    # cos/sin(theta - phi_k) by the angle-sum identities
    c1 = -0.5 * c + SQRT3_2 * s
    s1 = -0.5 * s - SQRT3_2 * c
    c2 = -0.5 * c - SQRT3_2 * s
    s2 = -0.5 * s + SQRT3_2 * c
    d = (x0 * c + x1 * c1 + x2 * c2) * (2.0 / 3.0)
    q = (x0 * s + x1 * s1 + x2 * s2) * (2.0 / 3.0)
    return d, q


@numba.njit(cache=True, error_model='numpy')
def inverse_park(x_d: float, x_q: float, theta_e: float):
    """Phase quantities (ab, bc, ca) from dq components (inverse of :func:`park`)."""
    c = math.cos(theta_e)
    s = math.sin(theta_e)
    c1 = -0.5 * c + SQRT3_2 * s
    s1 = -0.5 * s - SQRT3_2 * c
    c2 = -0.5 * c - SQRT3_2 * s
    s2 = -0.5 * s + SQRT3_2 * c
    return x_d * c + x_q * s, x_d * c1 + x_q * s1, x_d * c2 + x_q * s2
