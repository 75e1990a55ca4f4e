"""The plant's fast loop: drive + inverter + BLDC + mechanics, one PWM period per step.

State array ``x`` (float64, length ``X_LEN``), SI units::

    X_TH    theta_m*   motor angle (rad, motor side)       X_W    dtheta_m* (rad/s)
    X_Q     q*         link angle (rad)                    X_DQ   dq* (rad/s)
    X_TAU_H tau_h      hysteresis torque (N m)             X_ZM   motor LuGre bristle z (rad)
    X_ZL    link LuGre bristle z (rad)                     X_IAB, X_IBC, X_ICA phase currents (A)

Inputs of a control period: the desired motor torque from the torque controller, an external
link torque, the switch health of the six MOSFETs, the per-leg enable of the drive (all legs
disabled = inverter shut down) and the plant-fault vector ``pf`` (``PF_*`` slots, built by
``joint_faults``; :func:`no_plant_faults` is the healthy joint).  Faults that change the winding
(break of phase, winding short) change the kernel's discretization instead
(:func:`phase_fault_kernel`).  The drive reads its own encoder/ADC samples (motor encoder
resolution, current and bus ADCs of the sensor parameters) with pre-drawn noise, so runs are
bit-reproducible from the seed.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from joint_sim.drive import (
    DRV_DUTY_A, DRV_IQ, DRV_IQ_REF, DRV_LEN, drive_init, drive_step, speed_filter_coefficient,
)
from joint_sim.params import JointParams
from joint_sim.plant.inverter import (
    LEG_DIODE_HIGH, LEG_DIODE_LOW, LEG_DRIVEN, LEG_FLOATING, SW_OK, project_zero_line_currents,
    terminal_voltages,
)
from joint_sim.plant.mechanics import hysteresis_step, lugre_g, lugre_step, rigid_rhs, spring_torque
from joint_sim.plant.motor import discretize
from joint_sim.plant.tables import bemf_tables, cogging_table, periodic_lookup, periodic_lookup_row
from joint_sim.sensors import analog_measure

X_TH, X_W, X_Q, X_DQ, X_TAU_H, X_ZM, X_ZL, X_IAB, X_IBC, X_ICA = range(10)
X_LEN = 10
TWO_PI = 2.0 * math.pi
N_DRIVE_NOISE = 4        # standard normals per PWM step: three current ADCs, bus-voltage ADC

# per-period outputs of advance_period (means over the period unless noted)
P_DUTY_A, P_DUTY_B, P_DUTY_C, P_TAU_M, P_SHOOT, P_IQ_MEAS, P_IQ_REF, P_LEG_OFF_A, \
    P_LEG_OFF_B, P_LEG_OFF_C = range(10)
P_LEN = 10
PERIOD_NAMES = ('duty_a', 'duty_b', 'duty_c', 'tau_m_mean', 'shoot_through', 'i_q_drive',
                'i_q_ref', 'leg_off_a', 'leg_off_b', 'leg_off_c')
PERIOD_UNITS = ('-', '-', '-', 'N m', '-', 'A', 'A', '-', '-', '-')

# true signals sampled at the start of a period
TR_Q, TR_DQ, TR_THETA_M, TR_DTHETA_M, TR_TAU_J, TR_TAU_D, TR_TAU_M, TR_TAU_F, TR_TAU_F_LINK, \
    TR_TAU_G, TR_TAU_H, TR_I_AB, TR_I_BC, TR_I_CA, TR_I1, TR_I2, TR_I3, TR_UDC = range(18)
TR_LEN = 18
TRUE_NAMES = ('q', 'dq', 'theta_m', 'dtheta_m', 'tau_j', 'tau_d', 'tau_m', 'tau_f',
              'tau_f_link', 'tau_g', 'tau_h', 'i_ab', 'i_bc', 'i_ca', 'i1', 'i2', 'i3', 'u_dc')
TRUE_UNITS = ('rad', 'rad/s', 'rad', 'rad/s', 'N m', 'N m', 'N m', 'N m', 'N m', 'N m', 'N m',
              'A', 'A', 'A', 'A', 'A', 'A', 'V')


# plant-fault vector (float64, PF_LEN): set per period by the fault layer; slots marked
# "state" are written by the kernel itself
PF_UDC_SCALE = 0      # bus voltage factor (1 healthy; drop < 1; shutdown 0)          [-]
PF_UDC_DELTA = 1      # bus voltage deviation of this period (noise)                    [V]
PF_SHORT_PAIR = 2     # phase-to-phase short: -1 none, 0 a-b, 1 b-c, 2 c-a              [-]
PF_LEAK_G = 3         # 3 slots: conductance terminal a/b/c -> housing (side current)   [S]
PF_GEAR_BROKEN = 6    # 1: gear train broken (tau_J = tau_D = 0)                         [-]
PF_LINK_BLOCKED = 7   # 1: link blocked (dq = 0)                                         [-]
PF_MOTOR_BLOCKED = 8  # 1: motor blocked (dtheta_m = 0)                                  [-]
PF_FRIC_GAIN_M = 9    # motor friction factor (1 healthy)                                [-]
PF_FRIC_GAIN_L = 10   # link friction factor (1 healthy)                                 [-]
PF_RIPPLE_GAIN = 11   # torque ripple: extra motor friction factor inside the window     [-]
PF_RIPPLE_POS = 12    # ripple window centre, motor angle modulo 2 pi                    [rad]
PF_RIPPLE_WIDTH = 13  # ripple window width (raised cosine)                              [rad]
PF_WEAR_NM = 14       # bearing wear: amplitude of the periodic motor-side torque        [N m]
PF_WEAR_ORDER = 15    # bearing wear: cycles per motor revolution                        [-]
PF_RATCHET_NM = 16    # ratcheting: |tau_J| above which the gear slips (0 = off)         [N m]
PF_RATCHET_STEP = 17  # ratcheting: slip per event, link side                            [rad]
PF_SLIP = 18          # state: accumulated gear slip, link side                          [rad]
PF_LEAK_I = 19        # state, 3 slots: side currents of the last PWM step               [A]
PF_RATCHET_EVENTS = 22  # state: number of slips so far                                  [-]
PF_LEN = 23


def no_plant_faults() -> NDArray[np.float64]:
    """The plant-fault vector of the healthy joint."""
    pf = np.zeros(PF_LEN)
    pf[PF_UDC_SCALE] = 1.0
    pf[PF_SHORT_PAIR] = -1.0
    pf[PF_FRIC_GAIN_M] = 1.0
    pf[PF_FRIC_GAIN_L] = 1.0
    pf[PF_WEAR_ORDER] = 1.0
    return pf


class PlantKernelParams(NamedTuple):
    """Flat, numba-friendly view of the plant parameters (built by :func:`plant_kernel`)."""

    n: float
    bm: float
    ml: float
    d: float
    a1: float
    a2: float
    a3: float
    dmax: float
    k3: float
    alpha: float
    hyst_a: float
    mgl: float
    g_off: float
    tau_load: float
    m_tc: float
    m_ts: float
    m_ws: float
    m_s0: float
    m_s1: float
    m_s2: float
    l_tc: float
    l_ts: float
    l_ws: float
    l_s0: float
    l_s1: float
    l_s2: float
    r_ohm: float
    l_eff: float
    k_m: float
    pole_pairs: int
    phi: np.ndarray
    gamma: np.ndarray
    l_inv: np.ndarray
    bemf: np.ndarray
    bemf_flat: np.ndarray
    bemf_points: int
    phi9: tuple
    gamma9: tuple
    cog: np.ndarray
    u_dc: float
    v_f: float
    h: float
    n_sub: int
    mech_every: int
    bandwidth_hz: float
    i_limit_a: float
    max_mod: float
    drive_cpr: int
    speed_a: float
    cur: tuple
    udc: tuple


def plant_kernel(p: JointParams) -> PlantKernelParams:
    """Build the kernel parameters (tables, exact electrical discretization) from ``p``."""
    mo, me, mf, lf = p.motor, p.mechanics, p.motor_friction, p.link_friction
    h = p.dt_fast_s
    phi, gamma, l_inv = discretize(mo.resistance_ohm, mo.inductance_h, mo.mutual_inductance_h, h)
    i_limit = p.drive.current_limit_a_rms * math.sqrt(2.0) / math.sqrt(3.0)
    bemf = np.ascontiguousarray(bemf_tables(mo.bemf_table_csv))
    return PlantKernelParams(
        n=me.gear_ratio, bm=me.motor_inertia_kgm2, ml=me.link_inertia_kgm2,
        d=me.damping_nms_per_rad, a1=me.stiffness_a1_nm_per_rad, a2=me.stiffness_a2_nm_per_rad3,
        a3=me.stiffness_a3_nm_per_rad5, dmax=me.stiffness_valid_deflection_rad,
        k3=me.stiffness_k3_nm_per_rad, alpha=me.hysteresis_alpha_per_rad,
        hyst_a=me.hysteresis_a_nm_per_rad, mgl=me.gravity_mass_length_kgm * me.gravity_m_s2,
        g_off=me.gravity_angle_offset_rad, tau_load=me.load_torque_nm,
        m_tc=mf.coulomb_nm, m_ts=mf.static_nm, m_ws=mf.stribeck_velocity_rad_s,
        m_s0=mf.sigma0_nm_per_rad, m_s1=mf.sigma1_nms_per_rad, m_s2=mf.sigma2_nms_per_rad,
        l_tc=lf.coulomb_nm, l_ts=lf.static_nm, l_ws=lf.stribeck_velocity_rad_s,
        l_s0=lf.sigma0_nm_per_rad, l_s1=lf.sigma1_nms_per_rad, l_s2=lf.sigma2_nms_per_rad,
        r_ohm=mo.resistance_ohm, l_eff=mo.inductance_h - mo.mutual_inductance_h,
        k_m=mo.bemf_constant_vs_per_rad, pole_pairs=mo.pole_pairs,
        phi=np.ascontiguousarray(phi), gamma=np.ascontiguousarray(gamma),
        l_inv=np.ascontiguousarray(l_inv), bemf=bemf,
        bemf_flat=bemf.ravel().copy(), bemf_points=bemf.shape[1],
        phi9=tuple(float(v) for v in phi.ravel()),
        gamma9=tuple(float(v) for v in gamma.ravel()),
        cog=cogging_table(mo.cogging_amplitude_nm, mo.cogging_periods_per_rev,
                          mo.cogging_table_csv),
        u_dc=p.inverter.bus_voltage_v, v_f=p.inverter.diode_forward_voltage_v, h=h,
        n_sub=p.substeps, mech_every=p.sim.mechanics_every_pwm_steps,
        bandwidth_hz=p.drive.current_bandwidth_hz, i_limit_a=i_limit,
        max_mod=p.drive.max_modulation, speed_a=speed_filter_coefficient(h),
        drive_cpr=p.sensors.motor_encoder.counts_per_rev,
        cur=p.sensors.current.kernel(), udc=p.sensors.bus_voltage.kernel())


def phase_fault_kernel(kp: PlantKernelParams, p: JointParams, r_scale, turns) -> \
        PlantKernelParams:
    """Kernel of a winding with per-phase resistance factors and effective turn fractions.

    ``r_scale[k]`` multiplies the resistance of phase k (ab, bc, ca): a break of phase is a
    factor of 1e9 (the exact discretization then keeps its current at zero).  ``turns[k]`` is
    the fraction of phase k's turns still in the circuit (winding short: 1 - shorted share):
    its BEMF/torque row scales with it, its self inductance with its square and the mutual
    inductances with it.  The shorted turns' own loop current is not modelled.
    """
    mo = p.motor
    r = np.asarray(r_scale, dtype=float) * mo.resistance_ohm * np.asarray(turns, dtype=float)
    w = np.asarray(turns, dtype=float)
    lmat = np.outer(w, w) * mo.mutual_inductance_h
    np.fill_diagonal(lmat, w * w * mo.inductance_h)
    l_inv = np.linalg.inv(lmat)
    a = -l_inv * r[None, :]
    phi = expm(a * kp.h)
    gamma = np.linalg.solve(a, (phi - np.eye(3)) @ l_inv)
    bemf = np.ascontiguousarray(bemf_tables(mo.bemf_table_csv) * w[:, None])
    return kp._replace(
        phi=np.ascontiguousarray(phi), gamma=np.ascontiguousarray(gamma),
        l_inv=np.ascontiguousarray(l_inv), bemf=bemf, bemf_flat=bemf.ravel().copy(),
        phi9=tuple(float(v) for v in phi.ravel()), gamma9=tuple(float(v) for v in gamma.ravel()))


def initial_state(kp: PlantKernelParams, q0: float = 0.0) -> NDArray[np.float64]:
    """Joint at rest at link angle ``q0`` with the spring pre-loaded against gravity."""
    x = np.zeros(X_LEN)
    tau_g = kp.mgl * math.sin(q0 + kp.g_off) + kp.tau_load
    # solve spring_torque(defl) = tau_g by bisection (monotone)
    lo, hi = -0.1, 0.1
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if spring_torque(mid, kp.a1, kp.a2, kp.a3, kp.dmax, kp.k3) < tau_g:
            lo = mid
        else:
            hi = mid
    x[X_Q] = q0
    x[X_TH] = kp.n * (q0 + 0.5 * (lo + hi))
    return x


def initial_drive(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Drive state for a start at plant state ``x``."""
    dstate = np.zeros(DRV_LEN)
    drive_init(dstate, x[X_TH])
    return dstate


@numba.njit(cache=True, error_model='numpy')
def motor_torque(kp: PlantKernelParams, theta_m: float, i_ph: NDArray[np.float64]) -> float:
    """Electromagnetic plus cogging torque (eq. 4.4) in N m."""
    th_e = kp.pole_pairs * theta_m
    s = 0.0
    for k in range(3):
        s += i_ph[k] * periodic_lookup(kp.bemf[k], th_e)
    return kp.k_m * s + periodic_lookup(kp.cog, theta_m)


@numba.njit(cache=True, error_model='numpy')
def electrical_step(x: NDArray[np.float64], kp: PlantKernelParams, duty: NDArray[np.float64],
                    enabled: NDArray[np.bool_], health: NDArray[np.int64], u_dc: float,
                    e0: float, e1: float, e2: float, short_pair: int = -1) -> float:
    """Advance the phase currents over one PWM period (general inverter state, with diodes).

    ``e0..e2`` are the phase BEMFs (V) at the step start; ``short_pair`` k >= 0 bridges the
    terminals k and k+1 (phase-to-phase short: their phase voltage is zero, thesis 4.2.3).
    Returns the shoot-through fraction.
    """
    i_ph = x[X_IAB:X_ICA + 1].copy()
    e = np.empty(3)
    e[0] = e0
    e[1] = e1
    e[2] = e2
    v = np.empty(3)
    status = np.empty(3, dtype=np.int64)
    f_off = np.empty(3)
    f_st = terminal_voltages(duty, enabled, health, i_ph, e, u_dc, kp.v_f, kp.r_ohm, kp.l_inv,
                             v, status, f_off)
    if short_pair >= 0:
        kb = (short_pair + 1) % 3
        vm = 0.5 * (v[short_pair] + v[kb])
        v[short_pair] = vm
        v[kb] = vm
    u = np.empty(3)
    u[0] = v[0] - v[1] - e[0]
    u[1] = v[1] - v[2] - e[1]
    u[2] = v[2] - v[0] - e[2]
    i_new = kp.phi @ i_ph + kp.gamma @ u
    mask = np.zeros(3, dtype=np.bool_)
    any_mask = False
    for k in range(3):
        if f_off[k] >= 1.0 and status[k] != LEG_DRIVEN:
            km = (k + 2) % 3
            il_new = i_new[k] - i_new[km]
            if status[k] == LEG_FLOATING or \
                    (status[k] == LEG_DIODE_LOW and il_new < 0.0) or \
                    (status[k] == LEG_DIODE_HIGH and il_new > 0.0):
                mask[k] = True
                any_mask = True
    if any_mask:
        project_zero_line_currents(i_new, kp.l_inv, mask)
    x[X_IAB] = i_new[0]
    x[X_IBC] = i_new[1]
    x[X_ICA] = i_new[2]
    return f_st


@numba.njit(cache=True, error_model='numpy')
def _rhs(kp, th, w, q, dq, tau_m, tau_h, tau_bm, tau_bl, tau_in, pf):
    # gear break: no coupling (tau_J = tau_D = 0); slip: the gear's teeth moved by PF_SLIP
    c = 0.0 if pf[PF_GEAR_BROKEN] > 0.0 else 1.0
    ddth, ddq = rigid_rhs(th - kp.n * pf[PF_SLIP], w, q, dq, tau_m, tau_h * c, tau_bm, tau_bl,
                          tau_in, kp.n, kp.bm, kp.ml, kp.d * c, kp.a1 * c, kp.a2 * c,
                          kp.a3 * c, kp.dmax, kp.k3 * c, kp.m_s2 * pf[PF_FRIC_GAIN_M],
                          kp.l_s2 * pf[PF_FRIC_GAIN_L], kp.mgl, kp.g_off, kp.tau_load)
    if pf[PF_MOTOR_BLOCKED] > 0.0:
        ddth = 0.0
    if pf[PF_LINK_BLOCKED] > 0.0:
        ddq = 0.0
    return ddth, ddq


@numba.njit(cache=True, error_model='numpy')
def motor_friction_gain(kp: PlantKernelParams, theta_m: float,
                        pf: NDArray[np.float64]) -> float:
    """Motor friction factor: friction gain times the torque-ripple window (thesis 4.2.4)."""
    g = pf[PF_FRIC_GAIN_M]
    width = pf[PF_RIPPLE_WIDTH]
    if pf[PF_RIPPLE_GAIN] != 0.0 and width > 0.0:
        d = (theta_m - pf[PF_RIPPLE_POS]) % TWO_PI
        if d > math.pi:
            d -= TWO_PI
        if abs(d) < 0.5 * width:
            g *= 1.0 + pf[PF_RIPPLE_GAIN] * 0.5 * (1.0 + math.cos(TWO_PI * d / width))
    return g


@numba.njit(cache=True, error_model='numpy')
def wear_torque(theta_m: float, pf: NDArray[np.float64]) -> float:
    """Bearing-wear disturbance torque on the motor side (N m), periodic in theta_m."""
    return pf[PF_WEAR_NM] * math.sin(pf[PF_WEAR_ORDER] * theta_m)


@numba.njit(cache=True, error_model='numpy')
def mechanical_step(x: NDArray[np.float64], kp: PlantKernelParams, tau_m: float,
                    tau_in: float, h: float, pf: NDArray[np.float64]) -> None:
    """Advance the mechanics over one step h (s) with constant motor torque ``tau_m`` (N m)."""
    if pf[PF_MOTOR_BLOCKED] > 0.0:
        x[X_W] = 0.0
    if pf[PF_LINK_BLOCKED] > 0.0:
        x[X_DQ] = 0.0
    if pf[PF_GEAR_BROKEN] > 0.0:
        x[X_TAU_H] = 0.0
    th, w, q, dq = x[X_TH], x[X_W], x[X_Q], x[X_DQ]
    gm = motor_friction_gain(kp, th, pf)
    gl = pf[PF_FRIC_GAIN_L]
    zm_e, tau_bm = lugre_step(x[X_ZM], w, h, kp.m_tc * gm, kp.m_ts * gm, kp.m_ws, kp.m_s0,
                              kp.m_s1)
    zl_e, tau_bl = lugre_step(x[X_ZL], dq, h, kp.l_tc * gl, kp.l_ts * gl, kp.l_ws, kp.l_s0,
                              kp.l_s1)
    tau_bm += wear_torque(th, pf)
    th_e, th_mean = hysteresis_step(x[X_TAU_H], w / kp.n - dq, h, kp.alpha, kp.hyst_a)
    a1w, a1q = _rhs(kp, th, w, q, dq, tau_m, th_mean, tau_bm, tau_bl, tau_in, pf)
    a2w, a2q = _rhs(kp, th + 0.5 * h * w, w + 0.5 * h * a1w, q + 0.5 * h * dq,
                    dq + 0.5 * h * a1q, tau_m, th_mean, tau_bm, tau_bl, tau_in, pf)
    w2 = w + 0.5 * h * a1w
    dq2 = dq + 0.5 * h * a1q
    a3w, a3q = _rhs(kp, th + 0.5 * h * w2, w + 0.5 * h * a2w, q + 0.5 * h * dq2,
                    dq + 0.5 * h * a2q, tau_m, th_mean, tau_bm, tau_bl, tau_in, pf)
    w3 = w + 0.5 * h * a2w
    dq3 = dq + 0.5 * h * a2q
    a4w, a4q = _rhs(kp, th + h * w3, w + h * a3w, q + h * dq3, dq + h * a3q, tau_m, th_mean,
                    tau_bm, tau_bl, tau_in, pf)
    w4 = w + h * a3w
    dq4 = dq + h * a3q
    x[X_TH] = th + h / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4)
    x[X_W] = w + h / 6.0 * (a1w + 2.0 * a2w + 2.0 * a3w + a4w)
    x[X_Q] = q + h / 6.0 * (dq + 2.0 * dq2 + 2.0 * dq3 + dq4)
    x[X_DQ] = dq + h / 6.0 * (a1q + 2.0 * a2q + 2.0 * a3q + a4q)
    x[X_ZM] = zm_e
    x[X_ZL] = zl_e
    x[X_TAU_H] = 0.0 if pf[PF_GEAR_BROKEN] > 0.0 else th_e
    if pf[PF_MOTOR_BLOCKED] > 0.0:
        x[X_TH] = th
        x[X_W] = 0.0
    if pf[PF_LINK_BLOCKED] > 0.0:
        x[X_Q] = q
        x[X_DQ] = 0.0
    if pf[PF_RATCHET_NM] > 0.0 and pf[PF_GEAR_BROKEN] <= 0.0:
        # ratcheting: above the limit the teeth skip, releasing the spring by one step
        defl = x[X_TH] / kp.n - pf[PF_SLIP] - x[X_Q]
        tau_j = spring_torque(defl, kp.a1, kp.a2, kp.a3, kp.dmax, kp.k3) + x[X_TAU_H]
        if abs(tau_j) > pf[PF_RATCHET_NM]:
            pf[PF_SLIP] += math.copysign(pf[PF_RATCHET_STEP], defl)
            pf[PF_RATCHET_EVENTS] += 1.0


@numba.njit(cache=True, error_model='numpy')
def fast_step(x: NDArray[np.float64], dstate: NDArray[np.float64], kp: PlantKernelParams,
              tau_m_des: float, tau_in: float, noise4: NDArray[np.float64],
              health: NDArray[np.int64], enabled: NDArray[np.bool_], all_normal: bool,
              acc: NDArray[np.float64], pf: NDArray[np.float64], dt_mech: float = 0.0) -> float:
    """One PWM period of the drive and the electrical part; returns the motor torque (N m).

    ``dt_mech`` is the time since the mechanical state was last advanced (the mechanics step
    spans several PWM periods): the rotor angle of this PWM period is extrapolated by ``w dt``
    (encoder reading at the period's start, BEMF and torque at its middle), so the BEMF angle
    is continuous instead of frozen over a mechanics step.

    ``all_normal`` (every leg enabled, every switch healthy) selects the direct path
    ``v_k = d_k U_dc``; otherwise the general inverter model with diodes is used.
    ``acc`` (length P_LEN) accumulates the period sums of the P_* outputs.
    """
    u_dc = max(kp.u_dc * pf[PF_UDC_SCALE] + pf[PF_UDC_DELTA], 0.0)
    w = x[X_W]
    th0 = x[X_TH] + w * dt_mech
    th = th0 + 0.5 * kp.h * w
    i0 = x[X_IAB]
    i1 = x[X_IBC]
    i2 = x[X_ICA]
    # side currents to the housing: terminal voltage (duty of the running PWM period) over the
    # leak; they add to the line currents the sensors see
    for k in range(3):
        pf[PF_LEAK_I + k] = pf[PF_LEAK_G + k] * dstate[DRV_DUTY_A + k] * u_dc
    # the drive's own measurements: encoder counts, line-current and bus ADCs
    th_meas = math.floor(th0 * kp.drive_cpr / TWO_PI) * TWO_PI / kp.drive_cpr
    m1 = analog_measure(i0 - i2 + pf[PF_LEAK_I], noise4[0], kp.cur)
    m2 = analog_measure(i1 - i0 + pf[PF_LEAK_I + 1], noise4[1], kp.cur)
    m3 = analog_measure(i2 - i1 + pf[PF_LEAK_I + 2], noise4[2], kp.cur)
    mu = analog_measure(u_dc, noise4[3], kp.udc)
    drive_step(dstate, th_meas, m1, m2, m3, mu, tau_m_des, kp.h, kp.pole_pairs, kp.k_m,
               kp.r_ohm, kp.l_eff, kp.bandwidth_hz, kp.i_limit_a, kp.max_mod, kp.speed_a)
    d0 = dstate[DRV_DUTY_A]
    d1 = dstate[DRV_DUTY_A + 1]
    d2 = dstate[DRV_DUTY_A + 2]
    th_e = kp.pole_pairs * th
    nt = kp.bemf_points
    l0 = periodic_lookup_row(kp.bemf_flat, 0, nt, th_e)
    l1 = periodic_lookup_row(kp.bemf_flat, 1, nt, th_e)
    l2 = periodic_lookup_row(kp.bemf_flat, 2, nt, th_e)
    wk = w * kp.k_m
    e0 = wk * l0
    e1 = wk * l1
    e2 = wk * l2
    if all_normal:
        va = d0 * u_dc
        vb = d1 * u_dc
        vc = d2 * u_dc
        u0 = va - vb - e0
        u1 = vb - vc - e1
        u2 = vc - va - e2
        ph = kp.phi9
        ga = kp.gamma9
        x[X_IAB] = (ph[0] * i0 + ph[1] * i1 + ph[2] * i2
                    + ga[0] * u0 + ga[1] * u1 + ga[2] * u2)
        x[X_IBC] = (ph[3] * i0 + ph[4] * i1 + ph[5] * i2
                    + ga[3] * u0 + ga[4] * u1 + ga[5] * u2)
        x[X_ICA] = (ph[6] * i0 + ph[7] * i1 + ph[8] * i2
                    + ga[6] * u0 + ga[7] * u1 + ga[8] * u2)
        f_st = 0.0
    else:
        duty = np.empty(3)
        duty[0] = d0
        duty[1] = d1
        duty[2] = d2
        f_st = electrical_step(x, kp, duty, enabled, health, u_dc, e0, e1, e2,
                               int(pf[PF_SHORT_PAIR]))
    # torque with the step-mean currents (eq. 4.4)
    tau_m = kp.k_m * (0.5 * (i0 + x[X_IAB]) * l0 + 0.5 * (i1 + x[X_IBC]) * l1
                      + 0.5 * (i2 + x[X_ICA]) * l2) + periodic_lookup(kp.cog, th)
    acc[P_DUTY_A] += d0
    acc[P_DUTY_B] += d1
    acc[P_DUTY_C] += d2
    for k in range(3):
        acc[P_LEG_OFF_A + k] += 0.0 if enabled[k] else 1.0
    acc[P_TAU_M] += tau_m
    acc[P_SHOOT] += f_st
    acc[P_IQ_MEAS] += dstate[DRV_IQ]
    acc[P_IQ_REF] += dstate[DRV_IQ_REF]
    return tau_m


@numba.njit(cache=True, error_model='numpy')
def advance_period(x: NDArray[np.float64], dstate: NDArray[np.float64], kp: PlantKernelParams,
                   tau_m_des: float, tau_in: float, noise: NDArray[np.float64],
                   health: NDArray[np.int64], enabled: NDArray[np.bool_],
                   pf: NDArray[np.float64], period_out: NDArray[np.float64],
                   trace: NDArray[np.float64]) -> None:
    """Advance one control period (``kp.n_sub`` PWM steps); ``noise`` has shape (n_sub, 4).

    ``trace`` (n_sub, 3) receives the duties of each PWM period (legs a, b, c): the switching
    states the DSP applied, which the FDI's line-current observer replays (thesis 5.25).
    """
    period_out[:] = 0.0
    all_normal = pf[PF_SHORT_PAIR] < 0.0
    for k in range(3):
        if not enabled[k] or health[2 * k] != SW_OK or health[2 * k + 1] != SW_OK:
            all_normal = False
    tau_sum = 0.0
    h_mech = kp.h * kp.mech_every
    for j in range(kp.n_sub):
        tau_sum += fast_step(x, dstate, kp, tau_m_des, tau_in, noise[j], health, enabled,
                             all_normal, period_out, pf, (j % kp.mech_every) * kp.h)
        for leg in range(3):
            trace[j, leg] = dstate[DRV_DUTY_A + leg]
        if (j + 1) % kp.mech_every == 0:
            # multi-rate: the mechanics step spans mech_every PWM periods with their mean torque
            mechanical_step(x, kp, tau_sum / kp.mech_every, tau_in, h_mech, pf)
            tau_sum = 0.0
    for k in range(P_LEN):
        period_out[k] /= kp.n_sub


@numba.njit(cache=True, error_model='numpy')
def true_signals(x: NDArray[np.float64], kp: PlantKernelParams, pf: NDArray[np.float64],
                 out: NDArray[np.float64]) -> None:
    """The true ('*') signals at the current instant (TR_* slots), with the plant faults."""
    th, w, q, dq = x[X_TH], x[X_W], x[X_Q], x[X_DQ]
    defl = th / kp.n - pf[PF_SLIP] - q
    c = 0.0 if pf[PF_GEAR_BROKEN] > 0.0 else 1.0
    out[TR_Q] = q
    out[TR_DQ] = dq
    out[TR_THETA_M] = th
    out[TR_DTHETA_M] = w
    out[TR_TAU_H] = x[X_TAU_H]
    out[TR_TAU_J] = c * (spring_torque(defl, kp.a1, kp.a2, kp.a3, kp.dmax, kp.k3)
                         + x[X_TAU_H])
    out[TR_TAU_D] = c * kp.d * (w / kp.n - dq)
    i_ph = x[X_IAB:X_ICA + 1]
    out[TR_TAU_M] = motor_torque(kp, th, i_ph)
    gm = motor_friction_gain(kp, th, pf)
    gl = pf[PF_FRIC_GAIN_L]
    out[TR_TAU_F] = _lugre_torque(x[X_ZM], w, kp.m_tc * gm, kp.m_ts * gm, kp.m_ws, kp.m_s0,
                                  kp.m_s1, kp.m_s2 * pf[PF_FRIC_GAIN_M]) + wear_torque(th, pf)
    out[TR_TAU_F_LINK] = _lugre_torque(x[X_ZL], dq, kp.l_tc * gl, kp.l_ts * gl, kp.l_ws,
                                       kp.l_s0, kp.l_s1, kp.l_s2 * gl)
    out[TR_TAU_G] = kp.mgl * math.sin(q + kp.g_off)
    out[TR_I_AB] = i_ph[0]
    out[TR_I_BC] = i_ph[1]
    out[TR_I_CA] = i_ph[2]
    out[TR_I1] = i_ph[0] - i_ph[2] + pf[PF_LEAK_I]
    out[TR_I2] = i_ph[1] - i_ph[0] + pf[PF_LEAK_I + 1]
    out[TR_I3] = i_ph[2] - i_ph[1] + pf[PF_LEAK_I + 2]
    out[TR_UDC] = max(kp.u_dc * pf[PF_UDC_SCALE] + pf[PF_UDC_DELTA], 0.0)


@numba.njit(cache=True, error_model='numpy')
def _lugre_torque(z: float, w: float, tc: float, ts: float, ws: float, s0: float, s1: float,
                  s2: float) -> float:
    if s0 <= 0.0:
        return s2 * w
    g = lugre_g(w, tc, ts, ws)
    zdot = w - s0 * abs(w) * z / g if g > 0.0 else w
    return s0 * z + s1 * zdot + s2 * w
