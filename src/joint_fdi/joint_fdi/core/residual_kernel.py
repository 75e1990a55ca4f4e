"""The FDI core: every residual of thesis chapters 5 and 6, one compiled step per sample.

``fdi_step(st, pv, table, dep, u, valid, r)`` advances the FDI by one sample: ``u`` holds the
inputs (:data:`joint_fdi.core.signals.INPUT_NAMES`), ``valid`` one flag per signal group (message
arrived in time with finite values), ``r`` receives the residuals
(:data:`joint_fdi.core.signals.RESIDUAL_NAMES`, NaN where not evaluated).  The same function runs in
the FDI node (one call per aligned sample) and in the offline replay (:func:`fdi_run`, a compiled
loop over it), so live and offline results are bit-identical.

The pieces (thesis equation numbers; deviations, where the thesis is not physically consistent,
are marked *fixed*):

- **limit checks** 5.3-5.8: |i_k|, |i_q|, |tau_J|, |dq|, |dtheta_m| (velocities from the
  positions through a 2nd-order low-pass differentiator), |i1 + i2 + i3|.
- **parameter estimation** 5.13-5.16: the direct quotients K^ = tau_J / D, N^ = theta_m /
  (q + tau_J/K) (noisy, as the thesis found) and recursive least squares with forgetting (2.23)
  of ``tau_J = K phi(D) + b`` and ``theta_m = N (q + D(tau_J)) + c``, where phi is the nominal
  spring shape (phi(D) = D for a linear spring) and D(tau) its inverse.
- **observers** 5.17-5.36: tau_D^ = d (dtheta_m/N - dq); tau_m^ = k_m i_q with i_q from the line
  currents by the d/q transformation at theta_e = p theta_m (5.19 as printed is singular: the
  zero-circulation inverse ``i_ab = (i1 - i2)/3`` ... is used); the friction observer 5.21 written
  in motor coordinates (*fixed*: ``tau_f^ = L_f (int(tau_m^ - (tau_J + tau_D^)/N - tau_f^) dt -
  B_m dtheta_m)``, so that d tau_f^/dt = L_f (tau_f - tau_f^)); tau_ext^ = tau_J + tau_D^ - M ddq
  - tau_g(q) (*fixed*: the motor-side tau_f of 5.22 does not act on the link; the gravity model
  is subtracted when its parameter is set; ddq is taken from q^ = theta_m/N - tau_J/K, 90 times
  finer than the link encoder, instead of differentiating q twice; beyond the thesis the link
  bearing's friction ``F_c,l tanh(dq^/v_rest) + F_v,l dq^`` is subtracted as well, in the
  momentum observer too, whose fast-minus-slow mean is ``chg_obs_momentum``);
  q^ = theta_m/N - tau_J/K
  (5.46, *fixed* from 5.23, which divides a torque by N); the line-current observer 5.25-5.36, an
  exact discretization of
  ``(L - M) di/dt = v_ph - R i - e`` driven by the controller's switching states (period-mean
  duties x U_dc) and the BEMF table; beyond the thesis tau_m^ - tau_m,des.
- **parity equations** 5.37-5.56: ``B_m ddtheta_m + tau_J/N + tau_D^/N + tau_f^ - tau_m^``
  without isolation and with i1, i2, i3, q, theta_m or tau_J replaced by its analytical
  redundancy (5.40-5.42, 5.46, 5.49, 5.54), each with its own friction observer.

All terms of observers and parity equations pass through the same 2nd-order low-pass
(``processing.model_filter_hz``), which provides the first and second derivatives, so that the
balance holds exactly for the filtered signals.

State layout: see the ``S_*`` offsets; parameter vector: the ``P_*`` slots.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from joint_fdi.core.params import FdiParams
from joint_fdi.core.signals import (
    G_CMD, G_I, G_IQ, G_Q, G_SW, G_THM, G_TJ, G_UDC, IN_DUTY_A, IN_I1, IN_I2, IN_I3, IN_IQ, IN_Q,
    IN_TAU_J, IN_TAU_M_DES, IN_THETA_M, IN_UDC, N_GROUPS, N_IN, N_RES, R_EST_K, R_EST_K_RLS,
    R_EST_N, R_EST_N_RLS, R_LIM_DQ, R_LIM_DTHM, R_LIM_I1, R_LIM_IQ, R_LIM_ISUM, R_LIM_TJ, R_LIM_UDC,
    R_CHG_MOM, R_OBS_I1, R_OBS_MOM, R_OBS_Q, R_OBS_TCMD, R_OBS_TD, R_OBS_TEXT, R_OBS_TF,
    R_OBS_TM, R_PAR_I1, R_PAR_NONE, R_PAR_Q, R_PAR_THM, R_PAR_TJ, R_EST_UDC, R_EST_UBUS,
)

TWO_PI = 2.0 * math.pi
SQRT3_2 = math.sqrt(3.0) / 2.0
ZETA = 1.0 / math.sqrt(2.0)      # Butterworth damping of the low-pass differentiators

# ----------------------------------------------------------------------------- parameter slots
(P_N, P_K, P_A2, P_A3, P_DMAX, P_BM, P_ML, P_D, P_KT, P_KE, P_POLES, P_R, P_UDC_NOM, P_MGL,
 P_GOFF, P_T, P_LF, P_LAMBDA, P_RLS_MIN, P_WARMUP_N, P_RECOVERY_N, P_CURRENT_MODE,
 P_OBS_A, P_OBS_B, P_NSUB, P_OBS_AS, P_OBS_BS,
 P_VF_A00, P_VF_A01, P_VF_A10, P_VF_A11, P_VF_B0, P_VF_B1, P_VF_W,
 P_MF_A00, P_MF_A01, P_MF_A10, P_MF_A11, P_MF_B0, P_MF_B1, P_MF_W, P_KO, P_VREST,
 P_RLS_SPEED, P_FCL, P_FVL, P_CHG_AF, P_CHG_AS, P_RLS_CI,
 P_BUS_A, P_BUS_REF_A, P_BUS_SPREAD, P_BUS_STILL) = range(53)
P_LEN = 53
#: the bus fit learns the model's own current error only while the reading lies within this
#: many noise standard deviations of its reference (bus_voltage_noise_std_v): no deviation to
#: attribute, so whatever error the currents show is the model's
BUS_STILL_SIGMAS = 5.0
TRACE_MAX = 256                  # PWM periods per sample the state can hold
CURRENT_LINE = 1.0
CURRENT_IQ = 2.0

# ----------------------------------------------------------------------------- filters
(F_VQ, F_VTHM,                                   # velocity filters (limit checks)
 F_THM, F_Q, F_TJ, F_IQ, F_IQ1, F_IQ2, F_IQ3,    # model filter
 F_THMH, F_IQTH, F_QH, F_TJH, F_CMD) = range(14)
N_FILT = 14
N_VEL_FILT = 2
# friction observer / parity variants
V_NONE, V_I1, V_I2, V_I3, V_Q, V_THM, V_TJ = range(7)
N_VAR = 7

# ----------------------------------------------------------------------------- state offsets
S_N = 0                          # samples since start
S_STARTED = 1                    # 1 once every available group has been valid
S_SVF = 2                        # 2 per filter
S_FI = S_SVF + 2 * N_FILT        # friction observers: (integral, tau_f^) per variant
S_IOBS = S_FI + 2 * N_VAR        # line-current observer: i_ab, i_bc, i_ca
S_PREV_THM = S_IOBS + 3
S_PREV_DUTY = S_PREV_THM + 1     # 3
S_PREV_UDC = S_PREV_DUTY + 3
S_RLS_K = S_PREV_UDC + 1         # theta (2), P (4)
S_RLS_N = S_RLS_K + 6
S_PREV_TRACE = S_RLS_N + 6       # duty trace of the previous sample, leg-major (3 TRACE_MAX)
S_PREV_HAS_TRACE = S_PREV_TRACE + 3 * TRACE_MAX
S_REC = S_PREV_HAS_TRACE + 1     # recovery countdown per group
S_HOLD = S_REC + N_GROUPS        # last valid value per input
S_AVAIL = S_HOLD + N_IN          # 1 per available group (set by fdi_init)
S_SEEN = S_AVAIL + N_GROUPS      # 1 once the group has delivered a valid sample
S_MOM = S_SEEN + N_GROUPS        # momentum observer: integral, initial momentum, residual
S_OP = S_MOM + 3                 # operating point of the sample (OP_* slots)
S_CHG = S_OP + 5                 # change residual: fast mean, slow mean, started
S_RLS_E2 = S_CHG + 3             # mean squared prediction error of the RLS of K, of N
S_IOBS_REF = S_RLS_E2 + 2        # line-current observer on the bus reference: i_ab, i_bc, i_ca
#: the bus fit (est_u_dc, est_u_bus): windowed sums of |d|^2, r_ref . d, |r_ref|^2 (d: the
#: observer on the reading minus the one on the reference, r_ref: the latter minus the
#: measured currents, summed over the three lines), the squared deviation of the reading from
#: the reference, the reference itself; then the same three sums of the sample-to-sample
#: increments of d and r_ref, and d and r_ref per line of the previous sample
S_BUS = S_IOBS_REF + 3
S_BUS_INC = S_BUS + 5
#: the bus fit's model error (:func:`_bus_model_error`): the reference observer's
#: sensitivities per branch to the magnet constant (3) and to the winding resistance (3), the
#: response's sensitivity to the resistance (3), the windowed sums s.s, s.z, z.z, r.s, r.z
#: over the samples where the reading stays at its reference (5), how many they hold, and the
#: reference at the last of them
S_BUS_ERR = S_BUS_INC + 9
#: of them: how many samples the reading stood at its reference, and the reference at the last
S_BUS_STILL_N = S_BUS_ERR + 14
S_BUS_STILL_REF = S_BUS_ERR + 15
S_LEN = S_BUS_ERR + 16
#: operating point (dynamic thresholds): |dq^|, |ddq^|, |tau_J| (filtered), |dtheta_m / N| and
#: the nearness to rest exp(-(dtheta_m / (N v_rest))^2), 1 at a velocity reversal, where the
#: friction's presliding regime makes the model residuals largest
OP_NAMES = ('abs_dq', 'abs_ddq', 'abs_tau_j', 'abs_dtheta', 'near_rest')
OP_UNITS = ('rad/s', 'rad/s^2', 'N m', 'rad/s', '-')
N_OP = 5

RLS_K_P0 = (1e8, 100.0)          # initial covariance of (K, bias): (1e4 N m/rad)^2, (10 N m)^2
RLS_N_P0 = (100.0, 1.0)          # (N, offset): 10^2, (1 rad)^2


def svf_coefficients(cutoff_hz: float, period_s: float) -> tuple:
    """Exact ZOH discretization of the 2nd-order low-pass differentiator.

    Continuous filter ``x'' = w^2 (u - x) - 2 zeta w x'``; returns ``(A00, A01, A10, A11, B0,
    B1, w)`` of ``[x, x']_{k+1} = A [x, x']_k + B u_k``.
    """
    w = 2.0 * math.pi * cutoff_hz
    a = np.array([[0.0, 1.0], [-w * w, -2.0 * ZETA * w]])
    b = np.array([0.0, w * w])
    ad = expm(a * period_s)
    bd = np.linalg.solve(a, (ad - np.eye(2)) @ b)
    return (ad[0, 0], ad[0, 1], ad[1, 0], ad[1, 1], bd[0], bd[1], w)


def parameter_vector(params: FdiParams, current_mode: float) -> NDArray[np.float64]:
    """The kernel's parameter vector (``P_*`` slots) for ``params``."""
    m, pr = params.model, params.processing
    pv = np.zeros(P_LEN)
    pv[P_N] = m.gear_ratio
    pv[P_K] = m.stiffness_nm_per_rad
    pv[P_A2] = m.stiffness_a2_nm_per_rad3
    pv[P_A3] = m.stiffness_a3_nm_per_rad5
    pv[P_DMAX] = m.stiffness_valid_deflection_rad
    pv[P_BM] = m.motor_inertia_kgm2
    pv[P_ML] = m.link_inertia_kgm2
    pv[P_D] = m.damping_nms_per_rad
    pv[P_KT] = m.torque_constant_nm_per_a
    pv[P_KE] = m.bemf_constant_vs_per_rad
    pv[P_POLES] = m.pole_pairs
    pv[P_R] = m.resistance_ohm
    pv[P_UDC_NOM] = m.bus_voltage_v
    pv[P_MGL] = m.gravity_mass_length_kgm * m.gravity_m_s2
    pv[P_GOFF] = m.gravity_angle_offset_rad
    t = pr.sample_period_s
    pv[P_T] = t
    pv[P_LF] = pr.friction_gain_per_s
    pv[P_LAMBDA] = pr.rls_forgetting
    pv[P_RLS_MIN] = pr.rls_min_deflection_rad
    pv[P_WARMUP_N] = round(pr.warmup_s / t)
    pv[P_RECOVERY_N] = round(pr.recovery_s / t)
    pv[P_CURRENT_MODE] = current_mode
    l_eff = m.inductance_h - m.mutual_inductance_h
    a = math.exp(-m.resistance_ohm * t / l_eff)
    pv[P_OBS_A] = a
    pv[P_OBS_B] = (1.0 - a) / m.resistance_ohm
    nsub = pr.pwm_steps_per_sample
    pv[P_NSUB] = nsub
    if nsub > 0:
        a_s = math.exp(-m.resistance_ohm * t / nsub / l_eff)
        pv[P_OBS_AS] = a_s
        pv[P_OBS_BS] = (1.0 - a_s) / m.resistance_ohm
    pv[P_VF_A00:P_VF_W + 1] = svf_coefficients(pr.velocity_filter_hz, t)
    pv[P_MF_A00:P_MF_W + 1] = svf_coefficients(pr.model_filter_hz, t)
    pv[P_KO] = pr.momentum_gain_per_s
    pv[P_VREST] = pr.rest_speed_rad_s
    pv[P_RLS_SPEED] = pr.rls_min_speed_rad_s
    pv[P_FCL] = m.link_coulomb_friction_nm
    pv[P_FVL] = m.link_viscous_friction_nms_per_rad
    pv[P_CHG_AF] = -math.expm1(-t / pr.change_fast_s)
    pv[P_CHG_AS] = -math.expm1(-t / pr.change_slow_s)
    pv[P_RLS_CI] = pr.rls_confidence_sigmas
    pv[P_BUS_A] = -math.expm1(-t / pr.bus_fit_window_s)
    pv[P_BUS_REF_A] = -math.expm1(-t / pr.bus_reference_s)
    pv[P_BUS_SPREAD] = pr.bus_fit_spread
    pv[P_BUS_STILL] = BUS_STILL_SIGMAS * m.bus_voltage_noise_std_v
    return pv


# ----------------------------------------------------------------------------- building blocks
@numba.njit(cache=True, error_model='numpy')
def spring(defl: float, k: float, a2: float, a3: float, d_max: float) -> float:
    """Nominal spring torque (N m) of a deflection (rad): K D + a2 D^3 + a3 D^5, linear beyond."""
    ad = abs(defl)
    if ad <= d_max:
        d2 = defl * defl
        return defl * (k + d2 * (a2 + a3 * d2))
    dm2 = d_max * d_max
    edge = d_max * (k + dm2 * (a2 + a3 * dm2))
    slope = k + dm2 * (3.0 * a2 + 5.0 * a3 * dm2)
    return math.copysign(edge + slope * (ad - d_max), defl)


@numba.njit(cache=True, error_model='numpy')
def spring_slope(defl: float, k: float, a2: float, a3: float, d_max: float) -> float:
    """D spring / d defl (N m/rad)."""
    ad = min(abs(defl), d_max)
    d2 = ad * ad
    return k + d2 * (3.0 * a2 + 5.0 * a3 * d2)


@numba.njit(cache=True, error_model='numpy')
def deflection(tau: float, k: float, a2: float, a3: float, d_max: float) -> float:
    """Inverse of :func:`spring`: the deflection (rad) carrying ``tau`` (N m); tau/K if linear."""
    x = tau / k
    if a2 == 0.0 and a3 == 0.0:
        return x
    for _ in range(30):
        f = spring(x, k, a2, a3, d_max) - tau
        s = spring_slope(x, k, a2, a3, d_max)
        if s <= 0.0:
            break
        dx = f / s
        x -= dx
        if abs(dx) <= 1e-15 + 1e-12 * abs(x):
            break
    return x


@numba.njit(cache=True, error_model='numpy')
def phase_currents(i1: float, i2: float, i3: float):
    """Zero-circulation phase currents (i_ab, i_bc, i_ca) of the line currents (eq. 5.19)."""
    return (i1 - i2) / 3.0, (i2 - i3) / 3.0, (i3 - i1) / 3.0


@numba.njit(cache=True, error_model='numpy')
def dq_current(i1: float, i2: float, i3: float, theta_e: float):
    """(i_d, i_q) of the line currents at electrical angle theta_e (amplitude-invariant).

    Phase k (ab, bc, ca) sits at phi_k = (0, 2 pi/3, -2 pi/3):
    ``i_k = i_d cos(theta_e - phi_k) + i_q sin(theta_e - phi_k)``, torque = 1.5 k_e i_q.
    """
    x0, x1, x2 = phase_currents(i1, i2, i3)
    c = math.cos(theta_e)
    s = math.sin(theta_e)
    c1 = -0.5 * c + SQRT3_2 * s      # cos(theta - 2pi/3)
    s1 = -0.5 * s - SQRT3_2 * c      # sin(theta - 2pi/3)
    c2 = -0.5 * c - SQRT3_2 * s      # cos(theta + 2pi/3)
    s2 = -0.5 * s + SQRT3_2 * c      # sin(theta + 2pi/3)
    return ((x0 * c + x1 * c1 + x2 * c2) * (2.0 / 3.0),
            (x0 * s + x1 * s1 + x2 * s2) * (2.0 / 3.0))


@numba.njit(cache=True, error_model='numpy')
def table_lookup(table: NDArray[np.float64], angle: float) -> float:
    """Periodic linear interpolation in a table over [0, 2 pi)."""
    n = table.shape[0]
    x = (angle / TWO_PI) * n
    x -= math.floor(x / n) * n
    i = int(x)
    if i >= n:
        i = 0
    j = i + 1 if i + 1 < n else 0
    return table[i] + (x - i) * (table[j] - table[i])


@numba.njit(cache=True, error_model='numpy')
def svf(st: NDArray[np.float64], j: int, pv: NDArray[np.float64], base: int, u: float):
    """Filter ``j`` over one sample period with input ``u`` held (ZOH).

    Returns the filtered signal, its derivative and second derivative as means over the period
    just simulated: ``((x0 + x1)/2, (x1 - x0)/T, (v1 - v0)/T)`` -- exact means of the continuous
    filter's trajectory for the velocity and acceleration, so every filtered quantity refers to
    the same instant (half a period back) and the balance equations hold for the filtered signals.
    """
    o = S_SVF + 2 * j
    x0 = st[o]
    v0 = st[o + 1]
    x1 = pv[base] * x0 + pv[base + 1] * v0 + pv[base + 4] * u
    v1 = pv[base + 2] * x0 + pv[base + 3] * v0 + pv[base + 5] * u
    st[o] = x1
    st[o + 1] = v1
    t = pv[P_T]
    return 0.5 * (x0 + x1), (x1 - x0) / t, (v1 - v0) / t


@numba.njit(cache=True, error_model='numpy')
def svf_reset(st: NDArray[np.float64], j: int, u: float) -> None:
    """Start filter ``j`` at rest on ``u``."""
    st[S_SVF + 2 * j] = u
    st[S_SVF + 2 * j + 1] = 0.0


@numba.njit(cache=True, error_model='numpy')
def rls_update(st: NDArray[np.float64], o: int, y: float, f0: float, f1: float, lam: float,
               p00_max: float, p11_max: float) -> float:
    """Recursive least squares with forgetting (eq. 2.23) of ``y = th0 f0 + th1 f1``.

    The covariance is bounded by its initial value (no wind-up at standstill).  Returns th0.
    """
    th0, th1 = st[o], st[o + 1]
    p00, p01, p10, p11 = st[o + 2], st[o + 3], st[o + 4], st[o + 5]
    pf0 = p00 * f0 + p01 * f1
    pf1 = p10 * f0 + p11 * f1
    den = lam + f0 * pf0 + f1 * pf1
    g0 = pf0 / den
    g1 = pf1 / den
    e = y - (th0 * f0 + th1 * f1)
    st[o] = th0 + g0 * e
    st[o + 1] = th1 + g1 * e
    # P = (P - g f^T P) / lam
    fp0 = f0 * p00 + f1 * p10
    fp1 = f0 * p01 + f1 * p11
    n00 = (p00 - g0 * fp0) / lam
    n01 = (p01 - g0 * fp1) / lam
    n10 = (p10 - g1 * fp0) / lam
    n11 = (p11 - g1 * fp1) / lam
    sc = 1.0
    if n00 > p00_max:
        sc = p00_max / n00
    if n11 * sc > p11_max:
        sc = p11_max / n11
    st[o + 2] = n00 * sc
    st[o + 3] = n01 * sc
    st[o + 4] = n10 * sc
    st[o + 5] = n11 * sc
    return st[o]


@numba.njit(cache=True, error_model='numpy')
def _rls_init(st: NDArray[np.float64], o: int, th0: float, th1: float, p00: float,
              p11: float) -> None:
    st[o] = th0
    st[o + 1] = th1
    st[o + 2] = p00
    st[o + 3] = 0.0
    st[o + 4] = 0.0
    st[o + 5] = p11


# ----------------------------------------------------------------------------- the step
@numba.njit(cache=True, error_model='numpy')
def fdi_init(st: NDArray[np.float64], avail: NDArray[np.uint8]) -> None:
    """Reset the state; ``avail[g]`` = 1 for each signal group the recording has."""
    st[:] = 0.0
    for g in range(N_GROUPS):
        st[S_AVAIL + g] = float(avail[g])


@numba.njit(cache=True, error_model='numpy')
def _start(st, pv, x) -> None:
    """Initialise filters, observers and estimators on the first complete sample."""
    n = pv[P_N]
    k, a2, a3, dmax = pv[P_K], pv[P_A2], pv[P_A3], pv[P_DMAX]
    q, thm, tj = x[IN_Q], x[IN_THETA_M], x[IN_TAU_J]
    svf_reset(st, F_VQ, q)
    svf_reset(st, F_VTHM, thm)
    svf_reset(st, F_THM, thm)
    svf_reset(st, F_Q, q)
    svf_reset(st, F_TJ, tj)
    svf_reset(st, F_THMH, n * (q + deflection(tj, k, a2, a3, dmax)))
    svf_reset(st, F_QH, thm / n - deflection(tj, k, a2, a3, dmax))
    svf_reset(st, F_TJH, spring(thm / n - q, k, a2, a3, dmax))
    svf_reset(st, F_CMD, x[IN_TAU_M_DES])
    i1, i2, i3 = x[IN_I1], x[IN_I2], x[IN_I3]
    if pv[P_CURRENT_MODE] == CURRENT_LINE:
        th_e = pv[P_POLES] * thm
        svf_reset(st, F_IQ, dq_current(i1, i2, i3, th_e)[1])
        svf_reset(st, F_IQ1, dq_current(-i2 - i3, i2, i3, th_e)[1])
        svf_reset(st, F_IQ2, dq_current(i1, -i1 - i3, i3, th_e)[1])
        svf_reset(st, F_IQ3, dq_current(i1, i2, -i1 - i2, th_e)[1])
        th_h = pv[P_POLES] * n * (q + deflection(tj, k, a2, a3, dmax))
        svf_reset(st, F_IQTH, dq_current(i1, i2, i3, th_h)[1])
    else:
        for j in (F_IQ, F_IQ1, F_IQ2, F_IQ3, F_IQTH):
            svf_reset(st, j, x[IN_IQ])
    for v in range(N_VAR):
        st[S_FI + 2 * v] = 0.0
        st[S_FI + 2 * v + 1] = 0.0
    a, b, c = phase_currents(x[IN_I1], x[IN_I2], x[IN_I3])
    st[S_IOBS] = a
    st[S_IOBS + 1] = b
    st[S_IOBS + 2] = c
    st[S_IOBS_REF] = a
    st[S_IOBS_REF + 1] = b
    st[S_IOBS_REF + 2] = c
    st[S_PREV_THM] = thm
    for i in range(3):
        st[S_PREV_DUTY + i] = x[IN_DUTY_A + i]
    st[S_PREV_UDC] = x[IN_UDC] if st[S_AVAIL + G_UDC] > 0.0 else pv[P_UDC_NOM]
    for j in range(4):
        st[S_BUS + j] = 0.0
    st[S_BUS + 4] = st[S_PREV_UDC]
    for j in range(9):
        st[S_BUS_INC + j] = 0.0     # (the observers start on the measured currents: d = 0)
    for j in range(15):
        st[S_BUS_ERR + j] = 0.0
    _rls_init(st, S_RLS_K, k, 0.0, RLS_K_P0[0], RLS_K_P0[1])
    _rls_init(st, S_RLS_N, n, 0.0, RLS_N_P0[0], RLS_N_P0[1])
    st[S_PREV_HAS_TRACE] = 0.0
    for j in range(3):
        st[S_MOM + j] = 0.0
    st[S_STARTED] = 1.0
    st[S_N] = 0.0


@numba.njit(cache=True, error_model='numpy')
def fdi_step(  # noqa: C901,PLR0915 -- compiled per-sample kernel
        st: NDArray[np.float64], pv: NDArray[np.float64], table: NDArray[np.float64],
        dep: NDArray[np.uint8], u: NDArray[np.float64], valid: NDArray[np.uint8],
        trace: NDArray[np.float64], has_trace: int, r: NDArray[np.float64]) -> int:
    """One sample of every residual (see the module docstring); ``r`` NaN where not evaluated.

    Returns 1 when the line-current observer ran on a duty trace this sample (PWM rate), 0 when
    it ran on the period-mean duties (its residuals then use their coarser thresholds).

    ``dep[i, g]`` = 1 where residual i uses group g (``dep[i, :]`` all 0: residual disabled).
    ``trace`` holds the duties of the sample's PWM periods, leg-major (3 P_NSUB values) when
    ``has_trace`` is 1; the line-current observer then runs at the PWM rate, else on the
    period-mean duties.
    """
    # hold the last valid value of every input; groups count down their recovery
    for g in range(N_GROUPS):
        if st[S_AVAIL + g] == 0.0:
            continue
        ok = valid[g] != 0
        if ok:
            for i in range(N_IN):
                if _group_of(i) == g and not math.isfinite(u[i]):
                    ok = False
        if ok:
            for i in range(N_IN):
                if _group_of(i) == g:
                    st[S_HOLD + i] = u[i]
            st[S_SEEN + g] = 1.0
            if st[S_REC + g] > 0.0:
                st[S_REC + g] -= 1.0
        else:
            st[S_REC + g] = pv[P_RECOVERY_N] + 1.0
    for i in range(N_RES):
        r[i] = np.nan
    if st[S_STARTED] == 0.0:
        # start once every available group has delivered
        for g in range(N_GROUPS):
            if st[S_AVAIL + g] != 0.0 and st[S_SEEN + g] == 0.0:
                return 0
        x0 = st[S_HOLD:S_HOLD + N_IN]
        _start(st, pv, x0)
        for g in range(N_GROUPS):
            st[S_REC + g] = 0.0
    x = st[S_HOLD:S_HOLD + N_IN]
    n = pv[P_N]
    k, a2, a3, dmax = pv[P_K], pv[P_A2], pv[P_A3], pv[P_DMAX]
    bm, ml, d, kt = pv[P_BM], pv[P_ML], pv[P_D], pv[P_KT]
    t = pv[P_T]
    lf = pv[P_LF]
    poles = pv[P_POLES]
    q, thm, tj = x[IN_Q], x[IN_THETA_M], x[IN_TAU_J]
    i1, i2, i3 = x[IN_I1], x[IN_I2], x[IN_I3]
    line = pv[P_CURRENT_MODE] == CURRENT_LINE
    theta_e = poles * thm
    if line:
        iq = dq_current(i1, i2, i3, theta_e)[1]
    else:
        iq = x[IN_IQ]

    # ---- limit checks (5.3-5.8)
    r[R_LIM_I1] = abs(i1)
    r[R_LIM_I1 + 1] = abs(i2)
    r[R_LIM_I1 + 2] = abs(i3)
    r[R_LIM_IQ] = abs(iq)
    r[R_LIM_TJ] = abs(tj)
    r[R_LIM_DQ] = abs(svf(st, F_VQ, pv, P_VF_A00, q)[1])
    r[R_LIM_DTHM] = abs(svf(st, F_VTHM, pv, P_VF_A00, thm)[1])
    r[R_LIM_ISUM] = abs(i1 + i2 + i3)

    # ---- parameter estimation (5.13-5.16, RLS 2.23)
    defl = thm / n - q
    phi = spring(defl, k, a2, a3, dmax) / k           # = D for a linear spring
    r[R_EST_K] = tj / phi - k if phi != 0.0 else np.nan
    defl_t = deflection(tj, k, a2, a3, dmax)
    den = defl_t + q
    r[R_EST_N] = thm / den - n if den != 0.0 else np.nan
    lam = pv[P_LAMBDA]
    # excitation: the estimators learn only while the joint moves (at rest their regressor
    # is constant, and with forgetting the estimate wanders along the unexcited direction)
    moving = max(r[R_LIM_DQ], r[R_LIM_DTHM] / n) >= pv[P_RLS_SPEED]
    # each estimate is compared with the model only beyond its own confidence interval:
    # P_RLS_CI standard errors sqrt(P00 s2), s2 the forgetting mean of the squared prediction
    # error (model error and noise; the parameter error while the estimate settles).  A short
    # or narrow excitation (a link that moves 0.1 rad, the first motion after rest) leaves the
    # estimate's gain and offset confounded: its deviation then lies within the interval.
    ci = pv[P_RLS_CI]
    if moving and abs(defl) >= pv[P_RLS_MIN]:
        o = S_RLS_K
        err = tj - (st[o] * phi + st[o + 1])
        e2 = st[S_RLS_E2]
        st[S_RLS_E2] = err * err if e2 == 0.0 else lam * e2 + (1.0 - lam) * err * err
        rls_update(st, o, tj, phi, 1.0, lam, RLS_K_P0[0], RLS_K_P0[1])
    dev = st[S_RLS_K] - k
    wci = ci * math.sqrt(st[S_RLS_K + 2] * st[S_RLS_E2])
    r[R_EST_K_RLS] = math.copysign(max(abs(dev) - wci, 0.0), dev)
    if moving:
        o = S_RLS_N
        err = thm - (st[o] * den + st[o + 1])
        e2 = st[S_RLS_E2 + 1]
        st[S_RLS_E2 + 1] = err * err if e2 == 0.0 else lam * e2 + (1.0 - lam) * err * err
        rls_update(st, o, thm, den, 1.0, lam, RLS_N_P0[0], RLS_N_P0[1])
    dev = st[S_RLS_N] - n
    wci = ci * math.sqrt(st[S_RLS_N + 2] * st[S_RLS_E2 + 1])
    r[R_EST_N_RLS] = math.copysign(max(abs(dev) - wci, 0.0), dev)

    # ---- filtered signals for observers and parity equations
    mf = P_MF_A00
    thm_f, w_f, acc_m = svf(st, F_THM, pv, mf, thm)
    q_f, dq_f, _ddq = svf(st, F_Q, pv, mf, q)
    tj_f = svf(st, F_TJ, pv, mf, tj)[0]
    iq_f = svf(st, F_IQ, pv, mf, iq)[0]
    cmd_f = svf(st, F_CMD, pv, mf, x[IN_TAU_M_DES])[0]
    # isolation of the line currents (5.40-5.42)
    iq1 = dq_current(-i2 - i3, i2, i3, theta_e)[1]
    iq2 = dq_current(i1, -i1 - i3, i3, theta_e)[1]
    iq3 = dq_current(i1, i2, -i1 - i2, theta_e)[1]
    iq1_f = svf(st, F_IQ1, pv, mf, iq1)[0]
    iq2_f = svf(st, F_IQ2, pv, mf, iq2)[0]
    iq3_f = svf(st, F_IQ3, pv, mf, iq3)[0]
    # isolation of theta_m (5.49-5.52): theta_m^ = N (q + tau_J/K)
    thm_h = n * (q + defl_t)
    _thh_f, w_h, acc_h = svf(st, F_THMH, pv, mf, thm_h)
    iq_th = dq_current(i1, i2, i3, poles * thm_h)[1] if line else iq
    iq_th_f = svf(st, F_IQTH, pv, mf, iq_th)[0]
    # isolation of q (5.46-5.48): q^ = theta_m/N - tau_J/K
    q_h = thm / n - defl_t
    _qh_f, dq_h, ddq_h = svf(st, F_QH, pv, mf, q_h)
    # isolation of tau_J (5.54): tau_J^ = K (theta_m/N - q)
    tj_h = spring(defl, k, a2, a3, dmax)
    tj_h_f = svf(st, F_TJH, pv, mf, tj_h)[0]

    # ---- observers (5.17-5.24)
    td = d * (w_f / n - dq_f)
    tm = kt * iq_f
    r[R_OBS_TD] = td
    r[R_OBS_TM] = tm
    # link acceleration from theta_m and tau_J (q^, 5.46): the link encoder's resolution is too
    # coarse to differentiate twice (the thesis' own caveat to 5.22); the link bearing's
    # friction (beyond the thesis) at the link speed of q^ as well
    tau_g = pv[P_MGL] * math.sin(q_f + pv[P_GOFF])
    tau_fl = pv[P_FCL] * math.tanh(dq_h / pv[P_VREST]) + pv[P_FVL] * dq_h
    r[R_OBS_TEXT] = tj_f + td - ml * ddq_h - tau_g - tau_fl
    r[R_OBS_TCMD] = tm - cmd_f
    r[R_OBS_Q] = q_h - q
    # generalized momentum of the link (beyond the thesis, outlook 7.2): p = M dq^ needs the
    # first derivative only; r = K_O (p - p(0) - int(tau_J + tau_D^ - tau_g(q) + r) dt)
    # follows the external torque as a first-order lag of bandwidth K_O
    p_mom = ml * dq_h
    if st[S_N] == 0.0:
        st[S_MOM + 1] = p_mom
    st[S_MOM] += t * (tj_f + td - tau_g - tau_fl + st[S_MOM + 2])
    r_mom = pv[P_KO] * (p_mom - st[S_MOM + 1] - st[S_MOM])
    st[S_MOM + 2] = r_mom
    r[R_OBS_MOM] = r_mom
    r[R_CHG_MOM] = 0.0       # set after the evaluation check (at the end)
    st[S_OP] = abs(dq_h)
    st[S_OP + 1] = abs(ddq_h)
    st[S_OP + 2] = abs(tj_f)
    st[S_OP + 3] = abs(w_f / n)
    st[S_OP + 4] = math.exp(-(w_f / (n * pv[P_VREST])) ** 2)

    # ---- parity equations with friction observers (5.37-5.56)
    for v in range(N_VAR):
        tm_v = tm
        tj_v = tj_f
        td_v = td
        w_v = w_f
        acc_v = acc_m
        if v == V_I1:
            tm_v = kt * iq1_f
        elif v == V_I2:
            tm_v = kt * iq2_f
        elif v == V_I3:
            tm_v = kt * iq3_f
        elif v == V_Q:
            td_v = d * (w_f / n - dq_h)
        elif v == V_THM:
            w_v = w_h
            acc_v = acc_h
            td_v = d * (w_h / n - dq_f)
            tm_v = kt * iq_th_f
        elif v == V_TJ:
            tj_v = tj_h_f
        o = S_FI + 2 * v
        if st[S_N] == 0.0:
            st[o] = bm * w_v
        tf = st[o + 1]
        st[o] += t * (tm_v - (tj_v + td_v) / n - tf)
        tf = lf * (st[o] - bm * w_v)
        st[o + 1] = tf
        res = bm * acc_v + (tj_v + td_v) / n + tf - tm_v
        if v == V_NONE:
            r[R_OBS_TF] = tf
            r[R_PAR_NONE] = res
        elif v <= V_I3:
            r[R_PAR_I1 + v - V_I1] = res
        elif v == V_Q:
            r[R_PAR_Q] = res
        elif v == V_THM:
            r[R_PAR_THM] = res
        else:
            r[R_PAR_TJ] = res

    # ---- line-current observer (5.25-5.36), over the period that ended now
    thm_p = st[S_PREV_THM]
    w_mean = (thm - thm_p) / t
    th_mid = poles * 0.5 * (thm + thm_p)
    ke = pv[P_KE]
    udc = st[S_PREV_UDC]
    # the bus-voltage limit check on the value the observer uses for the period that ended
    # now, so that a wrong value and the observer's error show in the same sample
    r[R_LIM_UDC] = abs(udc - pv[P_UDC_NOM])
    va = st[S_PREV_DUTY] * udc
    vb = st[S_PREV_DUTY + 1] * udc
    vc = st[S_PREV_DUTY + 2] * udc
    e_ab = ke * w_mean * table_lookup(table, th_mid)
    e_bc = ke * w_mean * table_lookup(table, th_mid - TWO_PI / 3.0)
    e_ca = ke * w_mean * table_lookup(table, th_mid + TWO_PI / 3.0)
    em_ab, em_bc, em_ca = e_ab, e_bc, e_ca      # the period's mean back-EMF
    nsub = int(pv[P_NSUB])
    used_trace = 1 if nsub > 0 and st[S_PREV_HAS_TRACE] > 0.0 else 0
    # the same observer on the bus reference (a slow mean of the reading), for the bus fit
    uref = st[S_BUS + 4]
    y_ab, y_bc, y_ca = st[S_IOBS_REF], st[S_IOBS_REF + 1], st[S_IOBS_REF + 2]
    if st[S_N] == 0.0:
        # first sample: the observer starts on the measured currents
        x_ab, x_bc, x_ca = st[S_IOBS], st[S_IOBS + 1], st[S_IOBS + 2]
    elif used_trace:
        # PWM-rate replay of the switching states: exact for the averaged inverter
        oa, ob = pv[P_OBS_AS], pv[P_OBS_BS]
        x_ab, x_bc, x_ca = st[S_IOBS], st[S_IOBS + 1], st[S_IOBS + 2]
        d_th = poles * (thm - thm_p)
        for j in range(nsub):
            th_j = poles * thm_p + (j + 0.5) / nsub * d_th
            e_ab = ke * w_mean * table_lookup(table, th_j)
            e_bc = ke * w_mean * table_lookup(table, th_j - TWO_PI / 3.0)
            e_ca = ke * w_mean * table_lookup(table, th_j + TWO_PI / 3.0)
            da = st[S_PREV_TRACE + j]
            db = st[S_PREV_TRACE + nsub + j]
            dc = st[S_PREV_TRACE + 2 * nsub + j]
            va, vb, vc = da * udc, db * udc, dc * udc
            x_ab = oa * x_ab + ob * (va - vb - e_ab)
            x_bc = oa * x_bc + ob * (vb - vc - e_bc)
            x_ca = oa * x_ca + ob * (vc - va - e_ca)
            va, vb, vc = da * uref, db * uref, dc * uref
            y_ab = oa * y_ab + ob * (va - vb - e_ab)
            y_bc = oa * y_bc + ob * (vb - vc - e_bc)
            y_ca = oa * y_ca + ob * (vc - va - e_ca)
    else:
        oa, ob = pv[P_OBS_A], pv[P_OBS_B]
        x_ab = oa * st[S_IOBS] + ob * (va - vb - e_ab)
        x_bc = oa * st[S_IOBS + 1] + ob * (vb - vc - e_bc)
        x_ca = oa * st[S_IOBS + 2] + ob * (vc - va - e_ca)
        va = st[S_PREV_DUTY] * uref
        vb = st[S_PREV_DUTY + 1] * uref
        vc = st[S_PREV_DUTY + 2] * uref
        y_ab = oa * y_ab + ob * (va - vb - e_ab)
        y_bc = oa * y_bc + ob * (vb - vc - e_bc)
        y_ca = oa * y_ca + ob * (vc - va - e_ca)
    st[S_IOBS_REF] = y_ab
    st[S_IOBS_REF + 1] = y_bc
    st[S_IOBS_REF + 2] = y_ca
    st[S_IOBS] = x_ab
    st[S_IOBS + 1] = x_bc
    st[S_IOBS + 2] = x_ca
    r[R_OBS_I1] = (x_ab - x_ca) - i1
    r[R_OBS_I1 + 1] = (x_bc - x_ab) - i2
    r[R_OBS_I1 + 2] = (x_ca - x_bc) - i3
    # the reference observer's sensitivities (its own dynamics driven by the derivative of
    # its input): to the magnet constant (-e, over the period at its mean speed and angle),
    # to the winding resistance (-y); and the response's to the resistance (-d)
    z = S_BUS_ERR
    oa, ob = pv[P_OBS_A], pv[P_OBS_B]
    st[z] = oa * st[z] - ob * em_ab
    st[z + 1] = oa * st[z + 1] - ob * em_bc
    st[z + 2] = oa * st[z + 2] - ob * em_ca
    st[z + 3] = oa * st[z + 3] - ob * y_ab
    st[z + 4] = oa * st[z + 4] - ob * y_bc
    st[z + 5] = oa * st[z + 5] - ob * y_ca
    st[z + 6] = oa * st[z + 6] - ob * (x_ab - y_ab)
    st[z + 7] = oa * st[z + 7] - ob * (x_bc - y_bc)
    st[z + 8] = oa * st[z + 8] - ob * (x_ca - y_ca)
    _bus_fit(st, pv, r, udc - uref, x_ab - y_ab, x_bc - y_bc, x_ca - y_ca,
             (y_ab - y_ca) - i1, (y_bc - y_ab) - i2, (y_ca - y_bc) - i3)
    st[S_PREV_THM] = thm
    for i in range(3):
        st[S_PREV_DUTY + i] = x[IN_DUTY_A + i]
    st[S_PREV_UDC] = x[IN_UDC] if st[S_AVAIL + G_UDC] > 0.0 else pv[P_UDC_NOM]
    st[S_BUS + 4] += pv[P_BUS_REF_A] * (st[S_PREV_UDC] - st[S_BUS + 4])
    _keep_trace(st, pv, valid, trace, has_trace)

    # ---- not evaluated: disabled, warming up, or a signal missing / recovering
    warm = st[S_N] < pv[P_WARMUP_N]
    st[S_N] += 1.0
    for i in range(N_RES):
        used = False
        off = warm
        for g in range(N_GROUPS):
            if dep[i, g] != 0:
                used = True
                if st[S_REC + g] > 0.0:
                    off = True
        if off or not used:
            r[i] = np.nan
    # ---- chg_obs_momentum (beyond the thesis): the momentum residual's fast mean minus its slow
    # mean, exponential (processing.change_fast_s, change_slow_s), started on the residual's
    # first evaluated sample and restarted after a sample where it (or the change residual
    # itself) is not evaluated.  A step of the link-side balance shows whole after a few fast
    # time constants and fades with the slow one; a constant (an unknown load) or a change
    # slower than change_slow_s (a drift) does not show.  (Inline: as a called function it
    # cost 2 us per step in the compiled loops.)
    x_m = r[R_OBS_MOM]
    if not math.isfinite(x_m) or r[R_CHG_MOM] != r[R_CHG_MOM]:
        st[S_CHG + 2] = 0.0
        r[R_CHG_MOM] = np.nan
    else:
        if st[S_CHG + 2] == 0.0:
            st[S_CHG] = x_m
            st[S_CHG + 1] = x_m
            st[S_CHG + 2] = 1.0
        else:
            st[S_CHG] += pv[P_CHG_AF] * (x_m - st[S_CHG])
            st[S_CHG + 1] += pv[P_CHG_AS] * (x_m - st[S_CHG + 1])
        r[R_CHG_MOM] = st[S_CHG] - st[S_CHG + 1]
    return used_trace


@numba.njit(cache=True, error_model='numpy')
def _share(sdd: float, snd: float, snn: float, spread: float) -> tuple:
    """The least-squares share ``-snd / sdd`` and its spread (inf: no response to fit)."""
    if not sdd > 0.0:
        return 0.0, math.inf
    return -snd / sdd, spread * math.sqrt(max(snn - snd * snd / sdd, 0.0) / sdd)


@numba.njit(cache=True, error_model='numpy')
def _mixing(share: float, w: float, lo: float) -> tuple:
    """A fit's share where the two hypotheses can give it, within its spread; else no fit.

    A bus that changed as read gives 1; a reading error gives ``lo`` <= 0 (the reference, a
    slow mean of the reading, has taken up part of the error since the reading last stood at
    it, and the reference observer errs by that part: ``lo = -(U_ref - U_still) / dev``).  A
    share below ``lo`` by more than its spread (the currents moving against the bus change)
    is neither but a model error the fit did not learn -- e.g. the back-EMF's, where the motor
    rested before the reading deviated and starts to move while it deviates (a supply sagging
    at 2.5 V/s was read as a reading error so): spread inf.  A share above 1 stays (the
    currents moved further than the change: all of it, and the estimates clip it there).
    """
    if share >= lo - w:
        return share, w
    return share, math.inf


@numba.njit(cache=True, error_model='numpy')
def _bus_model_error(st, pv, dev, r1, r2, r3) -> tuple:
    """The reference observer's own error as ``c s + k z``: the model's errors ``(c, k)``.

    A winding of another resistance than the model's (by ``c`` ohm) moves the observer's
    currents by ``c s`` (``s``: its sensitivity to the resistance, its own dynamics driven by
    minus its currents), a magnet of another strength (by the share ``k``) by ``k z`` (``z``:
    driven by minus the back-EMF).  At low speed the first has the very shape of a bus
    response (currents duty x U / R): fitted as one, a warm winding turns a reading error into
    a real change of the bus.  Both are learnt by least squares over the samples where the
    reading stays within ``P_BUS_STILL`` of its reference (a running mean, then the fit's own
    window: the sensitivities are first order, so the errors are learnt where the joint
    is), and held while it deviates: a constant of the joint does not change with the
    reading.  ``k`` only once the back-EMF's response is independent of the currents' (the
    motor has moved); neither before any such sample.
    """
    e = S_BUS_ERR
    z1, z2, z3 = st[e] - st[e + 2], st[e + 1] - st[e], st[e + 2] - st[e + 1]
    s1, s2, s3 = st[e + 3] - st[e + 5], st[e + 4] - st[e + 3], st[e + 5] - st[e + 4]
    n = e + 9
    if abs(dev) <= pv[P_BUS_STILL]:
        st[S_BUS_STILL_N] += 1.0
        st[S_BUS_STILL_REF] = st[S_BUS + 4]
        b = max(1.0 / st[S_BUS_STILL_N], pv[P_BUS_A])
        st[n] += b * (s1 * s1 + s2 * s2 + s3 * s3 - st[n])
        st[n + 1] += b * (s1 * z1 + s2 * z2 + s3 * z3 - st[n + 1])
        st[n + 2] += b * (z1 * z1 + z2 * z2 + z3 * z3 - st[n + 2])
        st[n + 3] += b * (r1 * s1 + r2 * s2 + r3 * s3 - st[n + 3])
        st[n + 4] += b * (r1 * z1 + r2 * z2 + r3 * z3 - st[n + 4])
    sss, ssz, szz, srs, srz = st[n], st[n + 1], st[n + 2], st[n + 3], st[n + 4]
    if not sss > 0.0:
        return 0.0, 0.0
    det = sss * szz - ssz * ssz
    if not det > 1e-6 * sss * szz:
        return srs / sss, 0.0
    return (srs * szz - srz * ssz) / det, (srz * sss - srs * ssz) / det


@numba.njit(cache=True, error_model='numpy')
def _bus_fit(st, pv, r, dev, d_ab, d_bc, d_ca, r1, r2, r3) -> None:
    """est_u_dc, est_u_bus: which share of the bus reading's deviation the currents confirm.

    The observer is linear in the bus voltage: run on the reference bus ``U_ref`` (a slow mean
    of the reading) and on the reading ``U_ref + dev``, their difference ``d`` (per delta
    branch, ``d_*``) is its response to ``dev`` alone.  If the bus really is ``U_ref + a dev``,
    the measured currents are the reference observer's plus ``a`` times that response: the
    windowed least-squares fit of ``r_ref + a d = 0`` over the three line currents (``r1..r3``:
    reference observer minus measured) gives ``a^`` (1: the bus changed, as read -- the power
    source; 0: the currents show none of it -- the reading is wrong).  The fit of the levels
    takes the model's own error out of ``r_ref`` first, and the response as a winding of that
    resistance gives it (:func:`_bus_model_error`, learnt while the reading stays at its
    reference): at low speed a warm winding's error has the shape of a bus response, and a
    copy of the model with another resistance (the adaptive thresholds' tolerance terms)
    would otherwise read a reading error as a change of the bus.  Each share counts only
    beyond ``P_BUS_SPREAD`` times the fit's spread ``w`` = sqrt(unexplained / explained energy)
    (in units of the share), as a share of at most all of the deviation, and is scaled by the
    RMS deviation: est_u_dc = (min(|1 - a^|, 1) - w)+ dev_rms, est_u_bus = (min(a^, 1) - w)+
    dev_rms, in volts.  A share counts only where the response explains more of the currents
    than is left unexplained (w < 1): no deviation, or one too small against the currents' own
    errors (the model's, the noise's) for the fit to tell, gives 0; and only where one of the
    two hypotheses can give it, not below a reading error's share by more than its spread
    (:func:`_mixing`).  The same fit runs on the sample-to-sample increments of ``d`` and
    ``r_ref``, and the one with the smaller spread decides: a fast
    deviation (noise, a spike, a step's moment) is resolved there against the currents'
    smooth model errors (a warm winding, a weaker magnet: the adaptive thresholds' tolerance
    terms), which leave the fit of the levels no share to tell.
    """
    a = pv[P_BUS_A]
    l1, l2, l3 = d_ab - d_ca, d_bc - d_ab, d_ca - d_bc      # the response per line current
    # the model's own current error, learnt where the reading stays at its reference: the
    # currents' error without it, and the response of a winding of the resistance learnt
    e = S_BUS_ERR
    c, kz = _bus_model_error(st, pv, dev, r1, r2, r3)
    g1 = r1 - c * (st[e + 3] - st[e + 5]) - kz * (st[e] - st[e + 2])
    g2 = r2 - c * (st[e + 4] - st[e + 3]) - kz * (st[e + 1] - st[e])
    g3 = r3 - c * (st[e + 5] - st[e + 4]) - kz * (st[e + 2] - st[e + 1])
    h1 = l1 - c * (st[e + 6] - st[e + 8])
    h2 = l2 - c * (st[e + 7] - st[e + 6])
    h3 = l3 - c * (st[e + 8] - st[e + 7])
    st[S_BUS] += a * (h1 * h1 + h2 * h2 + h3 * h3 - st[S_BUS])
    st[S_BUS + 1] += a * (g1 * h1 + g2 * h2 + g3 * h3 - st[S_BUS + 1])
    st[S_BUS + 2] += a * (g1 * g1 + g2 * g2 + g3 * g3 - st[S_BUS + 2])
    st[S_BUS + 3] += a * (dev * dev - st[S_BUS + 3])
    # the same fit on the increments: a fast deviation (noise, a spike, the moment of a step)
    # against the currents' smooth model errors (a warm winding, a weaker magnet), which the
    # fit of the levels cannot tell from a steady deviation
    p = S_BUS_INC + 3
    k1, k2, k3 = l1 - st[p], l2 - st[p + 1], l3 - st[p + 2]
    q1, q2, q3 = r1 - st[p + 3], r2 - st[p + 4], r3 - st[p + 5]
    st[p], st[p + 1], st[p + 2] = l1, l2, l3
    st[p + 3], st[p + 4], st[p + 5] = r1, r2, r3
    st[S_BUS_INC] += a * (k1 * k1 + k2 * k2 + k3 * k3 - st[S_BUS_INC])
    st[S_BUS_INC + 1] += a * (q1 * k1 + q2 * k2 + q3 * k3 - st[S_BUS_INC + 1])
    st[S_BUS_INC + 2] += a * (q1 * q1 + q2 * q2 + q3 * q3 - st[S_BUS_INC + 2])
    lo = 0.0
    if st[S_BUS_STILL_N] > 0.0 and dev != 0.0:
        lo = min(0.0, -(st[S_BUS + 4] - st[S_BUS_STILL_REF]) / dev)
    share, w = _share(st[S_BUS], st[S_BUS + 1], st[S_BUS + 2], pv[P_BUS_SPREAD])
    share, w = _mixing(share, w, lo)
    share_i, w_i = _share(st[S_BUS_INC], st[S_BUS_INC + 1], st[S_BUS_INC + 2],
                          pv[P_BUS_SPREAD])
    share_i, w_i = _mixing(share_i, w_i, lo)
    if w_i < w:
        share, w = share_i, w_i         # the more certain of the two fits
    if not math.isfinite(w):
        r[R_EST_UDC] = 0.0
        r[R_EST_UBUS] = 0.0
        return
    rms = math.sqrt(st[S_BUS + 3])
    r[R_EST_UDC] = max(min(abs(1.0 - share), 1.0) - w, 0.0) * rms
    r[R_EST_UBUS] = max(min(share, 1.0) - w, 0.0) * rms


@numba.njit(cache=True, error_model='numpy')
def _keep_trace(st, pv, valid, trace, has_trace) -> None:
    """Remember this sample's duty trace for the observer's next step (held if missing)."""
    nsub = int(pv[P_NSUB])
    if nsub == 0:
        return
    if valid[G_SW] != 0 and has_trace != 0 and trace.shape[0] == 3 * nsub:
        ok = True
        for j in range(3 * nsub):
            if not math.isfinite(trace[j]):
                ok = False
        if ok:
            for j in range(3 * nsub):
                st[S_PREV_TRACE + j] = trace[j]
            st[S_PREV_HAS_TRACE] = 1.0
            return
    if valid[G_SW] != 0:
        st[S_PREV_HAS_TRACE] = 0.0      # a sample without trace: fall back to its mean duties


@numba.njit(cache=True, error_model='numpy')
def _group_of(i: int) -> int:
    if i == IN_Q:
        return G_Q
    if i == IN_THETA_M:
        return G_THM
    if i == IN_TAU_J:
        return G_TJ
    if i == IN_I1 or i == IN_I2 or i == IN_I3:
        return G_I
    if i == IN_IQ:
        return G_IQ
    if i == IN_UDC:
        return G_UDC
    if i == IN_TAU_M_DES:
        return G_CMD
    return G_SW


@numba.njit(cache=True, error_model='numpy')
def fdi_run(st: NDArray[np.float64], pv: NDArray[np.float64], table: NDArray[np.float64],
            dep: NDArray[np.uint8], u: NDArray[np.float64], valid: NDArray[np.uint8],
            trace: NDArray[np.float64], has_trace: NDArray[np.uint8],
            r: NDArray[np.float64], used_trace: NDArray[np.uint8],
            op: NDArray[np.float64]) -> None:
    """:func:`fdi_step` over every row of ``u`` (n, N_IN) / ``valid`` (n, N_GROUPS) into ``r``.

    ``trace`` (n, 3 P_NSUB) and ``has_trace`` (n,) are the duty traces per sample;
    ``used_trace`` (n,) receives fdi_step's return value, ``op`` (n, N_OP) the operating
    point of each sample.
    """
    for j in range(u.shape[0]):
        used_trace[j] = fdi_step(st, pv, table, dep, u[j], valid[j], trace[j], has_trace[j],
                                 r[j])
        for i in range(N_OP):
            op[j, i] = st[S_OP + i]


def new_state() -> NDArray[np.float64]:
    """A zeroed FDI state vector."""
    return np.zeros(S_LEN)
