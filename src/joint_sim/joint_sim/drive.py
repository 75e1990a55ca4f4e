"""The drive's fast inner loop (runs on the DSP at the PWM rate, inside the plant's fast loop).

Each PWM period the drive reads the motor encoder (for commutation, theta_e = p theta_m), its
three line-current ADCs and the bus-voltage ADC, runs a dq current controller (PI with
decoupling and BEMF feed-forward, anti-windup by conditional integration) towards
``i_q,ref = tau_m,des / (1.5 k_m)`` (``i_d,ref = 0``), and writes the duty cycles of the three
legs for the *next* period (one-period computation delay, as on a real DSP), with min-max
(space-vector equivalent) centring.  The switching state of the period is the duty vector plus
the per-leg enable (thesis Fig. 4.3: s = 2 when a leg is off).

Drive state array layout (float64, ``DRV_LEN``): see the ``DRV_*`` slot constants.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from joint_sim.plant.motor import inverse_park, park, phase_from_line

DRV_INT_D = 0        # integrator of the d-axis PI (V)
DRV_INT_Q = 1        # integrator of the q-axis PI (V)
DRV_DUTY_A = 2       # duties that apply in the current PWM period
DRV_DUTY_B = 3
DRV_DUTY_C = 4
DRV_NEXT_A = 5       # duties computed this period, applied in the next
DRV_NEXT_B = 6
DRV_NEXT_C = 7
DRV_THETA_PREV = 8   # last encoder reading (rad)
DRV_OMEGA = 9        # filtered speed estimate (rad/s, motor)
DRV_ID = 10          # measured d/q currents (A, phase amplitude)
DRV_IQ = 11
DRV_VD = 12          # commanded d/q voltages (V)
DRV_VQ = 13
DRV_IQ_REF = 14
DRV_LEN = 15

SPEED_FILTER_HZ = 300.0  # low-pass of the drive's speed estimate (BEMF feed-forward only)


def speed_filter_coefficient(h_s: float) -> float:
    """Pole of the discretized speed low-pass for step h_s."""
    return math.exp(-2.0 * math.pi * SPEED_FILTER_HZ * h_s)


@numba.njit(cache=True, error_model='numpy')
def drive_init(state: NDArray[np.float64], theta_m0: float) -> None:
    """Reset the drive: integrators zero, 50 % duties (zero phase voltage)."""
    state[:] = 0.0
    for k in range(3):
        state[DRV_DUTY_A + k] = 0.5
        state[DRV_NEXT_A + k] = 0.5
    state[DRV_THETA_PREV] = theta_m0


@numba.njit(cache=True, error_model='numpy')
def drive_step(state: NDArray[np.float64], theta_m_meas: float, i1: float, i2: float, i3: float,
               u_dc_meas: float, tau_m_des: float, h: float, pole_pairs: int, k_m: float,
               r_ohm: float, l_eff_h: float, bandwidth_hz: float, i_limit_a: float,
               max_mod: float, speed_filter_a: float) -> None:
    """One PWM period of the current controller.

    Moves the previously computed duties to ``DRV_DUTY_*`` (they apply now) and computes new ones
    from this period's measurements into ``DRV_NEXT_*``.
    """
    for k in range(3):
        state[DRV_DUTY_A + k] = state[DRV_NEXT_A + k]
    # speed estimate from the encoder (first-order low-pass on the difference)
    raw = (theta_m_meas - state[DRV_THETA_PREV]) / h
    state[DRV_THETA_PREV] = theta_m_meas
    a = speed_filter_a
    omega = a * state[DRV_OMEGA] + (1.0 - a) * raw
    state[DRV_OMEGA] = omega
    theta_e = pole_pairs * theta_m_meas
    i_ab, i_bc, i_ca = phase_from_line(i1, i2, i3)
    i_d, i_q = park(i_ab, i_bc, i_ca, theta_e)
    state[DRV_ID] = i_d
    state[DRV_IQ] = i_q
    iq_ref = tau_m_des / (1.5 * k_m)
    if iq_ref > i_limit_a:
        iq_ref = i_limit_a
    elif iq_ref < -i_limit_a:
        iq_ref = -i_limit_a
    state[DRV_IQ_REF] = iq_ref
    wc = 2.0 * math.pi * bandwidth_hz
    kp = l_eff_h * wc
    ki = r_ohm * wc
    omega_e = pole_pairs * omega
    e_d = 0.0 - i_d
    e_q = iq_ref - i_q
    ff_d = -omega_e * l_eff_h * i_q
    ff_q = omega_e * l_eff_h * i_d + omega * k_m
    v_d = kp * e_d + state[DRV_INT_D] + ki * h * e_d + ff_d
    v_q = kp * e_q + state[DRV_INT_Q] + ki * h * e_q + ff_q
    v_max = max_mod * max(u_dc_meas, 0.0)
    mag = math.sqrt(v_d * v_d + v_q * v_q)
    if mag > v_max:
        scale = v_max / mag if mag > 0.0 else 0.0
        v_d *= scale
        v_q *= scale
    else:
        state[DRV_INT_D] += ki * h * e_d
        state[DRV_INT_Q] += ki * h * e_q
    state[DRV_VD] = v_d
    state[DRV_VQ] = v_q
    # the duties apply one period later: advance the angle by 1.5 periods (delay compensation)
    v_ab, v_bc, _v_ca = inverse_park(v_d, v_q, theta_e + 1.5 * omega_e * h)
    # terminal voltages with v_a - v_b = v_ab, v_b - v_c = v_bc, centred in the bus
    va = 0.0
    vb = va - v_ab
    vc = vb - v_bc
    vmax = max(va, max(vb, vc))
    vmin = min(va, min(vb, vc))
    off = 0.5 * u_dc_meas - 0.5 * (vmax + vmin)
    if u_dc_meas > 0.0:
        state[DRV_NEXT_A] = min(1.0, max(0.0, (va + off) / u_dc_meas))
        state[DRV_NEXT_B] = min(1.0, max(0.0, (vb + off) / u_dc_meas))
        state[DRV_NEXT_C] = min(1.0, max(0.0, (vc + off) / u_dc_meas))
    else:
        state[DRV_NEXT_A] = 0.5
        state[DRV_NEXT_B] = 0.5
        state[DRV_NEXT_C] = 0.5
