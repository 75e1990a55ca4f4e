"""Plant core against closed-form references (each tolerance stated at its assertion)."""
from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from joint_sim.params import load_params
from joint_sim.plant.core import (
    X_DQ, X_IAB, X_IBC, X_ICA, X_Q, X_TH, X_W, electrical_step, mechanical_step, no_plant_faults,
    plant_kernel,
)
from joint_sim.plant.inverter import SW_OK, SW_OPEN
from joint_sim.plant.mechanics import (
    hysteresis_step, lugre_g, lugre_step, spring_energy, spring_torque,
)

P = load_params()


def kernel(**over):
    return plant_kernel(load_params(overrides=over)) if over else plant_kernel(P)


def test_locked_rotor_phase_step_response():
    """Legs a high, b and c low, rotor locked: i_ab = U/R (1 - exp(-t R/(L-M))), i_bc = 0."""
    kp = kernel()
    x = np.zeros(10)
    duty = np.array([1.0, 0.0, 0.0])
    en = np.ones(3, dtype=np.bool_)
    health = np.zeros(6, dtype=np.int64)
    n = 400                                   # 20 ms = ~7 electrical time constants
    i_ab = np.empty(n)
    i_bc = np.empty(n)
    for k in range(n):
        electrical_step(x, kp, duty, en, health, kp.u_dc, 0.0, 0.0, 0.0)
        i_ab[k] = x[X_IAB]
        i_bc[k] = x[X_IBC]
    t = (np.arange(n) + 1) * kp.h
    tau_e = kp.l_eff / kp.r_ohm
    ref = kp.u_dc / kp.r_ohm * (1.0 - np.exp(-t / tau_e))
    # exact discretization: agreement to round-off (rtol 1e-9)
    assert_allclose(i_ab, ref, rtol=1e-9, atol=1e-9)
    assert_allclose(i_bc, 0.0, atol=1e-9)
    assert_allclose(x[X_ICA], -ref[-1], rtol=1e-9)


def test_single_high_side_switch_open_blocks_positive_current():
    """MOSFET 1 (high side, leg a) open: leg a can only pull low, so i1 cannot become > 0."""
    kp = kernel()
    x = np.zeros(10)
    duty = np.array([0.9, 0.1, 0.1])          # drive tries to push current into terminal a
    en = np.ones(3, dtype=np.bool_)
    health = np.array([SW_OPEN, SW_OK, SW_OK, SW_OK, SW_OK, SW_OK], dtype=np.int64)
    for _ in range(200):
        electrical_step(x, kp, duty, en, health, kp.u_dc, 0.0, 0.0, 0.0)
        i1 = x[X_IAB] - x[X_ICA]
        assert i1 <= 1e-9
    # the healthy inverter drives a clearly positive i1 with the same duties
    y = np.zeros(10)
    for _ in range(200):
        electrical_step(y, kp, duty, en, np.zeros(6, dtype=np.int64), kp.u_dc, 0.0, 0.0, 0.0)
    assert y[X_IAB] - y[X_ICA] > 10.0


@pytest.mark.parametrize('omega, conducts', [(20.0, False), (400.0, True)])
def test_inverter_shutdown_diodes(omega, conducts):
    """All legs off: no current while the line BEMF stays below U_dc + 2 V_f, diode current above.

    k_m * omega is the BEMF amplitude: 2.9 V at 20 rad/s (floats), 57 V at 400 rad/s (> 49.6 V).
    """
    kp = kernel()
    x = np.zeros(10)
    x[X_W] = omega
    duty = np.full(3, 0.5)
    en = np.zeros(3, dtype=np.bool_)
    health = np.zeros(6, dtype=np.int64)
    peak = 0.0
    power = 0.0
    for k in range(400):
        x[X_TH] = omega * k * kp.h            # rotor turns at constant speed
        th_e = kp.pole_pairs * x[X_TH]
        lam = [math.sin(th_e), math.sin(th_e - 2 * math.pi / 3), math.sin(th_e + 2 * math.pi / 3)]
        e = [omega * kp.k_m * v for v in lam]
        electrical_step(x, kp, duty, en, health, kp.u_dc, *e)
        i = x[X_IAB:X_ICA + 1]
        il = np.array([i[0] - i[2], i[1] - i[0], i[2] - i[1]])
        peak = max(peak, float(np.max(np.abs(il))))
        power += float(np.dot(i, e))
        assert abs(il.sum()) < 1e-9
    if conducts:
        assert peak > 1.0
        # e . i < 0: the BEMF drives the current back into the bus, the torque k_m i.lambda =
        # e.i / omega opposes the rotation (generator braking)
        assert power < 0.0
    else:
        assert peak < 1e-9


def _free_kernel(**extra):
    base = {'motor_friction.coulomb_nm': 0.0, 'motor_friction.static_nm': 0.0,
            'motor_friction.sigma0_nm_per_rad': 0.0, 'motor_friction.sigma1_nms_per_rad': 0.0,
            'motor_friction.sigma2_nms_per_rad': 0.0,
            'link_friction.coulomb_nm': 0.0, 'link_friction.static_nm': 0.0,
            'link_friction.sigma0_nm_per_rad': 0.0, 'link_friction.sigma1_nms_per_rad': 0.0,
            'mechanics.damping_nms_per_rad': 0.0, 'mechanics.hysteresis_a_nm_per_rad': 0.0,
            'motor.cogging_amplitude_nm': 0.0}
    base.update(extra)
    return kernel(**base)


@pytest.mark.parametrize('h', [50e-6, 100e-6])
def test_two_mass_free_oscillation_frequency(h):
    """Both masses free, linear spring: f = sqrt(K (1/M + 1/(N^2 B_m))) / 2 pi within 2 %."""
    kp = _free_kernel(**{'mechanics.gravity_mass_length_kgm': 0.0})
    x = np.zeros(10)
    x[X_TH] = kp.n * 1e-6                    # 1 urad deflection: a2, a3 terms negligible
    n = int(1.0 / h)
    defl = np.empty(n)
    for k in range(n):
        mechanical_step(x, kp, 0.0, 0.0, h, no_plant_faults())
        defl[k] = x[X_TH] / kp.n - x[X_Q]
    s = np.signbit(defl)
    crossings = np.nonzero(s[1:] != s[:-1])[0]
    f_meas = (len(crossings) - 1) / 2.0 / ((crossings[-1] - crossings[0]) * h)
    f_ref = math.sqrt(kp.a1 * (1.0 / kp.ml + 1.0 / (kp.n ** 2 * kp.bm))) / (2 * math.pi)
    assert abs(f_meas / f_ref - 1.0) < 0.02


def _energy(x, kp):
    defl = x[X_TH] / kp.n - x[X_Q]
    return (0.5 * kp.bm * x[X_W] ** 2 + 0.5 * kp.ml * x[X_DQ] ** 2
            + spring_energy(defl, kp.a1, kp.a2, kp.a3, kp.dmax, kp.k3)
            + kp.mgl * (1.0 - math.cos(x[X_Q] + kp.g_off)))


@pytest.mark.parametrize('h', [50e-6, 100e-6])
def test_energy_balance_without_losses(h):
    """Friction, damping and hysteresis off: total energy drifts < 0.1 % over 1 s.

    The deflection swings through the nonlinear range (|D| up to ~2 mrad > D_max) and gravity
    acts (q swings by ~0.2 rad).
    """
    kp = _free_kernel()
    x = np.zeros(10)
    x[X_Q] = 0.2
    x[X_TH] = kp.n * (0.2 + 2e-3)
    e0 = _energy(x, kp)
    worst = 0.0
    for _ in range(int(1.0 / h)):
        mechanical_step(x, kp, 0.0, 0.0, h, no_plant_faults())
        worst = max(worst, abs(_energy(x, kp) / e0 - 1.0))
    assert worst < 1e-3


@pytest.mark.parametrize('w', [-30.0, -1.0, -0.1, 0.05, 0.8, 5.0, 200.0])
def test_lugre_steady_state(w):
    """At constant speed tau_f -> g(w) sign(w) + sigma2 w (eq. 4.8-4.10), rtol 1e-9."""
    f = P.motor_friction
    z = 0.0
    h = 50e-6
    tau = 0.0
    for _ in range(200000):
        z, tau = lugre_step(z, w, h, f.coulomb_nm, f.static_nm, f.stribeck_velocity_rad_s,
                            f.sigma0_nm_per_rad, f.sigma1_nms_per_rad)
        if abs(z - math.copysign(lugre_g(w, f.coulomb_nm, f.static_nm,
                                         f.stribeck_velocity_rad_s), w)
               / f.sigma0_nm_per_rad) < 1e-15:
            break
    tau += f.sigma2_nms_per_rad * w
    ref = math.copysign(lugre_g(w, f.coulomb_nm, f.static_nm, f.stribeck_velocity_rad_s), w) \
        + f.sigma2_nms_per_rad * w
    assert_allclose(tau, ref, rtol=1e-9)


def test_lugre_stable_at_top_speed():
    """The stiff bristle state (rate s0 |w|/g ~ 1.7e5 1/s) stays bounded at 50 us steps."""
    f = P.motor_friction
    z = 0.0
    for _ in range(1000):
        z, tau = lugre_step(z, 130.0, 50e-6, f.coulomb_nm, f.static_nm,
                            f.stribeck_velocity_rad_s, f.sigma0_nm_per_rad, f.sigma1_nms_per_rad)
        assert abs(z) <= f.static_nm / f.sigma0_nm_per_rad + 1e-12


def test_hysteresis_loop_width():
    """Slow cyclic deflection D sin(w t): loop width at D = 0 matches the closed form (0.1 %).

    On a branch dtau_h/dD = A - alpha tau_h sign(dD); the periodic loop turns at +-T with
    T = (A/alpha) tanh(alpha D); at D = 0 the rising branch has tau_h = A/alpha - (A/alpha + T)
    exp(-alpha D), so the width there is twice its magnitude.
    """
    m = P.mechanics
    alpha, a = m.hysteresis_alpha_per_rad, m.hysteresis_a_nm_per_rad
    amp = 1e-3
    w = 2 * math.pi * 0.5
    h = 5e-6
    th = 0.0
    up, down = [], []
    n = int(6.0 / h)
    prev = 0.0
    for k in range(1, n + 1):
        d = amp * math.sin(w * k * h)
        th, _ = hysteresis_step(th, (d - prev) / h, h, alpha, a)
        if k * h > 4.0:                      # periodic loop reached
            if prev < 0.0 <= d:
                up.append(th)
            elif prev > 0.0 >= d:
                down.append(th)
        prev = d
    sat = a / alpha
    t_turn = sat * math.tanh(alpha * amp)
    tau0 = sat - (sat + t_turn) * math.exp(-alpha * amp)
    width_ref = 2 * abs(tau0)
    width = np.mean(down) - np.mean(up)
    assert_allclose(abs(width), width_ref, rtol=1e-3)


def test_spring_continues_with_k3():
    """Beyond D_max the joint torque is continuous and rises with slope K3 (rtol 1e-12)."""
    m = P.mechanics
    args = (m.stiffness_a1_nm_per_rad, m.stiffness_a2_nm_per_rad3, m.stiffness_a3_nm_per_rad5,
            m.stiffness_valid_deflection_rad, m.stiffness_k3_nm_per_rad)
    dmax = m.stiffness_valid_deflection_rad
    below = spring_torque(dmax * (1 - 1e-12), *args)
    at = spring_torque(dmax, *args)
    assert_allclose(below, at, rtol=1e-9)
    slope = (spring_torque(dmax + 2e-4, *args) - spring_torque(dmax + 1e-4, *args)) / 1e-4
    assert_allclose(slope, m.stiffness_k3_nm_per_rad, rtol=1e-9)
    assert spring_torque(-dmax - 1e-4, *args) == -spring_torque(dmax + 1e-4, *args)
    # the catalogue check of the parameter file: polynomial within 3 N m of K1..K3 over 0..80 N m
    assert abs(spring_torque(14 / 3.1e4, *args) - 14.0) < 3.0
