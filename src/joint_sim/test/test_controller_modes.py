"""Controller modes (fault management): normal = the plain law bit for bit, tolerant, safe stop."""
from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from joint_faults.schedule import Schedule
from joint_sim.controller import (
    C_DQ_D, C_LEN, C_Q_D, C_TAU_M_DES, EST_TAU_RATE_FILTER_HZ, MODE_BRAKE, MODE_NORMAL, MODE_OFF,
    MODE_TOLERANT, MS_DTAU, MS_EST_DTH, MS_EST_TH, MS_MODE, ControllerModeError, controller_kernel,
    controller_mode_step, controller_step, new_mode_state, request_action,
)
from joint_sim.faults import Injector
from joint_sim.params import load_params
from joint_sim.plant.core import P_LEG_OFF_A, PERIOD_NAMES
from joint_sim.sensors import M_DQ, M_DTHETA_M, M_Q, M_TAU_J, M_THETA_M, N_MEAS
from joint_sim.simulate import SimulationError, simulate

DT = 1e-3
ONSET_S = 1.0
DUR_S = 2.0
BRAKE = {'brake_s': 0.3, 'ramp_s': 0.15, 'brake_torque_nm': 0.8}


@pytest.fixture(scope='module')
def params():
    return load_params(None, {'sim.duration_s': DUR_S})


@pytest.fixture(scope='module')
def ck(params):
    return controller_kernel(params)


class Requests:
    """Supervision hooks that request ``action`` for the periods from ``k0`` on."""

    def __init__(self, k0: int | None = None, action: str = 'none', **values) -> None:
        self.k0, self.action, self.values = k0, action, values
        self.after_calls = 0

    def before(self, k, t, ms):
        if self.k0 is not None and k == self.k0:
            request_action(ms, self.action, **self.values)

    def after(self, k, t, meas, cmd, per, trace):
        assert trace.shape[1] == 3 and per.shape[0] == len(PERIOD_NAMES)
        self.after_calls += 1


def _zero_theta_m(params):
    return Schedule.from_dict({'faults': [{'id': 'z', 'kind': 'sensor_zero', 'target': 'theta_m',
                                           'start_s': ONSET_S}]})


def _meas(rng) -> np.ndarray:
    m = np.full(N_MEAS, np.nan)
    m[M_THETA_M], m[M_DTHETA_M] = rng.normal(0.0, 5.0), rng.normal(0.0, 40.0)
    m[M_Q], m[M_DQ] = rng.normal(0.0, 0.1), rng.normal(0.0, 0.3)
    m[M_TAU_J] = rng.normal(0.0, 20.0)
    return m


def test_normal_mode_is_the_plain_law_bit_for_bit(ck):
    rng = np.random.default_rng(1)
    ms = new_mode_state()
    a, b = np.empty(C_LEN), np.empty(C_LEN)
    for k in range(500):
        m = _meas(rng)
        controller_step(ck, k * DT, m, a)
        assert controller_mode_step(ck, k * DT, DT, m, ms, b)
        assert_array_equal(a, b)
    assert ms[MS_MODE] == MODE_NORMAL


def test_supervised_loop_without_requests_equals_the_fault_loop(params):
    sched = _zero_theta_m(params)
    plain = simulate(params, faults=Injector(params, sched))
    hooks = Requests()
    sup = simulate(params, faults=Injector(params, sched), supervisor=hooks)
    for group in ('true', 'measured', 'command', 'period'):
        for name, arr in getattr(plain, group).items():
            assert_array_equal(getattr(sup, group)[name], arr, err_msg=f'{group}/{name}')
    assert_array_equal(sup.duty_trace, plain.duty_trace)
    assert hooks.after_calls == plain.t.size
    assert_array_equal(sup.mode, np.zeros(plain.t.size, dtype=np.int8))
    assert plain.mode.size == 0


def test_supervisor_needs_a_fault_layer(params):
    with pytest.raises(SimulationError, match='needs a fault layer'):
        simulate(params, 0.01, supervisor=Requests())


def test_estimate_is_theta_m_over_n_from_q_and_tau_j(ck):
    """theta^ = q + tau_J / a1 (eq. 5.49 / N); a constant torque rate r: dtheta^ = dq + r/a1."""
    ms = new_mode_state()
    out = np.empty(C_LEN)
    rate, q, dq = 50.0, 0.03, 0.2              # N m/s, rad, rad/s
    for k in range(400):
        m = np.full(N_MEAS, np.nan)
        m[M_THETA_M], m[M_DTHETA_M] = 0.0, 0.0
        m[M_Q], m[M_DQ], m[M_TAU_J] = q, dq, 1.0 + rate * k * DT
        controller_mode_step(ck, k * DT, DT, m, ms, out)
    assert_allclose(ms[MS_EST_TH], q + (1.0 + rate * 399 * DT) / ck.a1, rtol=1e-14)
    # first-order low-pass of a constant difference (399 updates): rate (1 - a^399)
    a = math.exp(-2.0 * math.pi * EST_TAU_RATE_FILTER_HZ * DT)
    assert_allclose(ms[MS_DTAU], rate * (1.0 - a ** 399), rtol=1e-9)
    assert_allclose(ms[MS_EST_DTH], dq + ms[MS_DTAU] / ck.a1, rtol=1e-14)


def test_tolerant_mode_runs_the_law_on_the_estimate(ck):
    """The command equals the plain law fed with theta_m = N theta^, dtheta_m = N dtheta^."""
    rng = np.random.default_rng(2)
    ms = new_mode_state()
    request_action(ms, 'tolerate_motor_encoder')
    out, ref = np.empty(C_LEN), np.empty(C_LEN)
    taus = []
    for k in range(300):
        m = _meas(rng)
        m[M_TAU_J] = 5.0 * math.sin(k * 0.01)       # smooth, so the torque stays unclipped
        m[M_Q] = 0.05 * math.sin(k * 0.002)
        assert controller_mode_step(ck, k * DT, DT, m, ms, out)
        fed = m.copy()
        fed[M_THETA_M], fed[M_DTHETA_M] = ck.n * ms[MS_EST_TH], ck.n * ms[MS_EST_DTH]
        controller_step(ck, k * DT, fed, ref)
        assert_allclose(out, ref, rtol=1e-9, atol=1e-12)
        taus.append(out[C_TAU_M_DES])
    assert ms[MS_MODE] == MODE_TOLERANT
    # the (wild) motor-encoder values played no part: a different theta_m gives the same output
    assert np.ptp(taus) > 0.0


def test_tolerant_mode_without_an_estimate_uses_the_encoder(ck):
    ms = new_mode_state()
    request_action(ms, 'tolerate_motor_encoder')
    m = _meas(np.random.default_rng(3))
    m[M_Q] = np.nan                      # q never received (no subscription, cable break)
    a, b = np.empty(C_LEN), np.empty(C_LEN)
    controller_mode_step(ck, 0.5, DT, m, ms, a)
    controller_step(ck, 0.5, m, b)
    assert_array_equal(a, b)


def test_tolerance_keeps_the_link_on_track_with_a_dead_motor_encoder(params):
    """sensor_zero on theta_m: the plain loop throws the link off; tolerant mode 10 ms later keeps
    it on the reference (true signals, evaluation only)."""
    sched = _zero_theta_m(params)
    k0 = int(round(ONSET_S / DT))
    plain = simulate(params, faults=Injector(params, sched))
    tol = simulate(params, faults=Injector(params, sched),
                   supervisor=Requests(k0 + 10, 'tolerate_motor_encoder'))
    after = slice(k0, None)
    dev_plain = np.max(np.abs(plain.true['q'] - plain.command['q_d'])[after])
    dev_tol = np.max(np.abs(tol.true['q'] - tol.command['q_d'])[after])
    assert dev_plain > math.radians(30.0)
    assert dev_tol < math.radians(1.0)
    assert_array_equal(tol.mode[:k0 + 10], MODE_NORMAL)
    assert_array_equal(tol.mode[k0 + 10:], MODE_TOLERANT)
    # identical up to the switch
    assert_array_equal(tol.true['q'][:k0 + 11], plain.true['q'][:k0 + 11])


def test_safe_stop_brakes_on_a_ramp_then_switches_the_drive_off(ck):
    ms = new_mode_state()
    out = np.empty(C_LEN)
    m = np.zeros(N_MEAS)
    m[M_THETA_M], m[M_DTHETA_M] = 0.02 * ck.n, 0.1 * ck.n        # link coords 0.02 rad, 0.1 rad/s
    assert controller_mode_step(ck, 0.0, DT, m, ms, out)
    request_action(ms, 'safe_stop', **BRAKE)
    t0 = 0.001
    tau_g = ck.mgl * math.sin(0.02 + ck.g_off)
    q0 = 0.02 - tau_g / ck.a1
    qs, dqs, on = [], [], []
    for k in range(400):
        on.append(controller_mode_step(ck, t0 + k * DT, DT, m, ms, out))
        qs.append(out[C_Q_D])
        dqs.append(out[C_DQ_D])
        assert abs(out[C_TAU_M_DES]) <= BRAKE['brake_torque_nm'] + 1e-15
        if k == 0:
            assert ms[MS_MODE] == MODE_BRAKE
    qs, dqs, on = np.array(qs), np.array(dqs), np.array(on)
    tau = np.arange(400) * DT
    ramp = BRAKE['ramp_s']
    in_ramp = tau < ramp
    assert_allclose(dqs[in_ramp], 0.1 * (1.0 - tau[in_ramp] / ramp), rtol=1e-12)
    assert_allclose(qs[in_ramp], q0 + 0.1 * (tau[in_ramp] - tau[in_ramp] ** 2 / (2 * ramp)),
                    rtol=1e-12)
    assert_allclose(qs[~in_ramp], q0 + 0.1 * ramp / 2, rtol=1e-12)
    assert_array_equal(dqs[~in_ramp], 0.0)
    n_brake = int(round(BRAKE['brake_s'] / DT))
    assert on[:n_brake].all() and not on[n_brake:].any()
    assert ms[MS_MODE] == MODE_OFF and out[C_TAU_M_DES] == 0.0
    # latched: nothing leaves the stop
    request_action(ms, 'none')
    assert not controller_mode_step(ck, 1.0, DT, m, ms, out)
    request_action(ms, 'tolerate_motor_encoder')
    assert not controller_mode_step(ck, 1.001, DT, m, ms, out)
    assert ms[MS_MODE] == MODE_OFF


def test_safe_stop_in_the_loop_opens_every_switch(params):
    k0 = int(round(ONSET_S / DT))
    res = simulate(params, faults=Injector(params, Schedule()),
                   supervisor=Requests(k0, 'safe_stop', **BRAKE))
    n_brake = int(round(BRAKE['brake_s'] / DT))
    assert_array_equal(res.mode[k0:k0 + n_brake], MODE_BRAKE)
    assert_array_equal(res.mode[k0 + n_brake:], MODE_OFF)
    legs_off = np.stack([res.period[PERIOD_NAMES[P_LEG_OFF_A + j]] for j in range(3)])
    assert_array_equal(legs_off[:, :k0 + n_brake], 0.0)
    assert_array_equal(legs_off[:, k0 + n_brake:], 1.0)
    # with the legs open and the BEMF far below the bus no current flows: the line currents
    # decay to zero within a few electrical time constants
    late = slice(k0 + n_brake + 50, None)
    assert np.max(np.abs(res.true['i1'][late])) < 1e-3
    assert np.all(np.isfinite(res.true['q']))


def test_bad_requests_are_refused():
    ms = new_mode_state()
    with pytest.raises(ControllerModeError, match='unknown action'):
        request_action(ms, 'stop')
    with pytest.raises(ControllerModeError, match='ramp_s <= brake_s'):
        request_action(ms, 'safe_stop', brake_s=0.1, ramp_s=0.2, brake_torque_nm=0.5)
    with pytest.raises(ControllerModeError, match='brake_torque_nm > 0'):
        request_action(ms, 'safe_stop', brake_s=0.1, ramp_s=0.1, brake_torque_nm=0.0)
    with pytest.raises(ControllerModeError):
        request_action(ms, 'safe_stop', brake_s=math.nan, ramp_s=0.1, brake_torque_nm=0.5)
    assert ms[MS_MODE] == MODE_NORMAL
