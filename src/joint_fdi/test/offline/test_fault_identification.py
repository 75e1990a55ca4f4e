"""Fault identification: known faults on synthetic residuals, model choice, errors, a run."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from joint_fdi.core.params import load_fdi_params, replace_model
from joint_fdi.core.signals import (
    IN_I1, IN_Q, IN_TAU_J, IN_THETA_M, N_GROUPS, N_IN, N_RES, RESIDUAL_INDEX,
)
from joint_fdi.offline.fault_identification import (
    FaultEstimate, FaultIdentificationError, identify_fault,
)
from joint_fdi.offline.vectorized_model import deflection

PARAMS = load_fdi_params()
#: a linear spring: the synthetic joint below is built with it in closed form
LINEAR = replace_model(PARAMS, stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)
N_GEAR = LINEAR.model.gear_ratio
K = LINEAR.model.stiffness_nm_per_rad
DT = 1e-3
N = 3000
WARMUP = 300
COLUMN = {'q': IN_Q, 'theta_m': IN_THETA_M, 'tau_j': IN_TAU_J, 'i1': IN_I1, 'i2': IN_I1 + 1,
          'i3': IN_I1 + 2}
NOISE = {'q': 2e-5, 'theta_m': 1e-4, 'tau_j': 0.02, 'i1': 0.02, 'i2': 0.02, 'i3': 0.02}
COMPONENT = {'q': 'link_encoder', 'theta_m': 'motor_encoder', 'tau_j': 'torque_sensor',
             'i1': 'current_sensor_1', 'i2': 'current_sensor_2', 'i3': 'current_sensor_3'}


def _fault(y, t, cls, size, onset):
    """The measured signal ``y`` with the fault: offset, gain, drift, hold or zero."""
    on = t >= onset - 1e-12
    out = y.copy()
    if cls == 'offset':
        out[on] += size
    elif cls == 'gain':
        out[on] *= size
    elif cls == 'drift':
        out[on] += size * (t[on] - onset)
    elif cls == 'hold':
        out[on] = y[np.argmax(on) - 1]
    elif cls == 'zero':
        out[on] = 0.0
    return out


def scene(target=None, cls='offset', size=0.0, onset=1.2, first_flag=1.35,
          verdict=None, seed=0):
    """A synthetic run of the joint with one sensor fault and the FDI's view of it.

    The joint follows a slow sine with a torque that changes sign; the residuals are those of the
    FDI (obs_q, |i1 + i2 + i3|) computed from the measured signals with the linear spring; the
    verdict names the component from ``first_flag`` on.  Returns (t, u, valid, res, flags,
    verdict) for :func:`identify_fault`.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(N) * DT
    q = 0.08 * np.sin(np.pi * t) + 0.01
    tau = 3.0 * np.sin(2.0 * np.pi * 0.7 * t) + 1.0
    true = {'q': q, 'theta_m': N_GEAR * (q + tau / K), 'tau_j': tau}
    for k, ph in enumerate((0.0, -2.0 * np.pi / 3.0, 2.0 * np.pi / 3.0)):
        true[f'i{k + 1}'] = 0.8 * np.sin(2.0 * np.pi * 3.0 * t + ph)
    u = np.zeros((N, N_IN))
    for name, col in COLUMN.items():
        y = true[name] + NOISE[name] * rng.standard_normal(N)
        u[:, col] = _fault(y, t, cls, size, onset) if name == target else y
    res = np.full((N, N_RES), np.nan)
    obs_q = u[:, IN_THETA_M] / N_GEAR - u[:, IN_TAU_J] / K - u[:, IN_Q]
    res[WARMUP:, RESIDUAL_INDEX['obs_q']] = obs_q[WARMUP:]
    res[WARMUP:, RESIDUAL_INDEX['lim_i_sum']] = np.abs(u[WARMUP:, IN_I1:IN_I1 + 3].sum(axis=1))
    flags = np.zeros((N, N_RES), dtype=bool)
    verdicts = [''] * N
    if target is not None or verdict is not None:
        i0 = round(first_flag / DT)
        name = 'obs_q' if target in ('q', 'theta_m', 'tau_j') else 'lim_i_sum'
        flags[i0:, RESIDUAL_INDEX[name]] = True
        verdicts[i0:] = [verdict or COMPONENT[target]] * (N - i0)
    valid = np.ones((N, N_GROUPS), dtype=np.uint8)
    return t, u, valid, res, flags, verdicts


# ----------------------------------------------------------------------------- exact recovery
@pytest.mark.parametrize('target, cls, size, tol, onset_tol_s', [
    ('q', 'offset', 0.01, 1e-4, 0.0015),
    ('q', 'gain', 1.3, 1e-3, 0.0015),
    ('q', 'drift', -0.004, 1e-5, 0.005),
    ('theta_m', 'offset', 0.2, 1e-3, 0.0015),
    ('theta_m', 'gain', 0.9, 1e-4, 0.0015),
    ('theta_m', 'drift', 0.3, 1e-3, 0.005),
    ('tau_j', 'offset', 4.0, 0.1, 0.0015),
    ('tau_j', 'gain', 1.5, 0.03, 0.005),
    ('tau_j', 'drift', 2.0, 0.06, 0.03),     # 0.6 N m noise (the link encoder, times K)
    ('i1', 'offset', 0.3, 0.01, 0.0015),
    ('i2', 'gain', 1.4, 0.01, 0.005),
    ('i3', 'drift', 0.5, 0.01, 0.01),
])
def test_known_fault_is_recovered_and_its_model_chosen(target, cls, size, tol, onset_tol_s):
    """Each fault model on each sensor: the class, the size within ``tol`` (the sensor's unit,
    or the factor) and the onset within ``onset_tol_s`` of 1.2 s, 150 ms before the first flag."""
    est = identify_fault(*scene(target, cls, size), LINEAR)
    assert isinstance(est, FaultEstimate)
    assert (est.component, est.target, est.fault_class) == (COMPONENT[target], target, cls)
    assert est.size == pytest.approx(size, abs=tol)
    assert 0.0 < est.std_error < tol
    assert est.onset_s == pytest.approx(1.2, abs=onset_tol_s)
    assert est.first_flag_s == pytest.approx(1.35)
    lo, hi = est.onset_interval_s
    assert lo - onset_tol_s <= 1.2 <= hi + onset_tol_s and lo <= est.onset_s <= hi
    assert est.explained > 0.95
    unit = {'q': 'rad', 'theta_m': 'rad', 'tau_j': 'N m'}.get(target, 'A')
    assert est.size_unit == {'offset': unit, 'drift': f'{unit}/s', 'gain': '-'}[cls]


def test_onset_is_found_without_a_flag_lag_too():
    """The first flag at the onset itself: same estimate."""
    est = identify_fault(*scene('q', 'offset', 0.01, onset=1.2, first_flag=1.2), LINEAR)
    assert est.onset_s == pytest.approx(1.2, abs=1.5 * DT)


def test_gain_and_offset_are_told_apart_only_where_the_signal_varies():
    """An offset is not taken for a gain, nor a gain for an offset (the same sensor, the signal
    crosses zero after the onset)."""
    off = identify_fault(*scene('theta_m', 'offset', 0.05), LINEAR)
    gain = identify_fault(*scene('theta_m', 'gain', 1.02), LINEAR)
    assert off.fault_class == 'offset' and gain.fault_class == 'gain'


def test_nonlinear_spring_is_exact_for_the_torque_sensor():
    """With the shipped (nonlinear) spring a torque offset is still found in N m."""
    t, u, valid, res, flags, verdict = scene('tau_j', 'offset', 4.0)
    # rebuild the joint and the residual with the nonlinear spring
    tau = u[:, IN_TAU_J] - np.where(t >= 1.2, 4.0, 0.0)
    u[:, IN_THETA_M] = N_GEAR * (u[:, IN_Q] + deflection(tau, PARAMS))
    obs_q = u[:, IN_THETA_M] / N_GEAR - deflection(u[:, IN_TAU_J], PARAMS) - u[:, IN_Q]
    res[WARMUP:, RESIDUAL_INDEX['obs_q']] = obs_q[WARMUP:]
    est = identify_fault(t, u, valid, res, flags, verdict, PARAMS)
    assert (est.target, est.fault_class) == ('tau_j', 'offset')
    assert est.size == pytest.approx(4.0, abs=0.05)


# ----------------------------------------------------------------------------- ambiguity, classes
def test_class_verdict_reports_the_sensors_it_cannot_tell_apart():
    """An offset on q shifts obs_q exactly like one on theta_m (N times larger, opposite sign):
    under the class verdict both are returned."""
    est = identify_fault(*scene('q', 'offset', 0.01, verdict='position_torque_sensors'),
                         LINEAR)
    assert est.component == 'position_torque_sensors'
    assert est.fault_class == 'offset'
    sizes = {est.target: est.size} | {a[1]: a[3] for a in est.alternatives if a[2] == 'offset'}
    assert sizes['q'] == pytest.approx(0.01, abs=1e-4)
    assert sizes['theta_m'] == pytest.approx(-N_GEAR * 0.01, rel=1e-2)


def test_current_gain_is_located_among_three_sensors():
    """The inverter verdict: a gain on i2 is found on i2 (the sum follows i2's waveform)."""
    est = identify_fault(*scene('i2', 'gain', 1.4, verdict='inverter_motor'), LINEAR)
    assert (est.component, est.target, est.fault_class) == ('current_sensor_2', 'i2', 'gain')
    assert est.size == pytest.approx(1.4, abs=0.01)


def test_episode_reaches_back_over_a_gap_to_the_same_suspect():
    """The isolation names current sensor 1, falls quiet, then blames the inverter: one fault,
    its onset before the first of the two verdicts; an earlier verdict on another component
    (the link encoder) bounds the search."""
    t, u, valid, res, flags, verdict = scene('i1', 'gain', 1.5, first_flag=1.3)
    runs = [(0.5, 0.6, 'link_encoder'), (1.3, 1.4, 'current_sensor_1'),
            (1.8, 3.0, 'inverter_motor')]
    verdict = [''] * N
    for a, b, comp in runs:
        verdict[round(a / DT):round(b / DT)] = [comp] * (round(b / DT) - round(a / DT))
    est = identify_fault(t, u, valid, res, flags, verdict, LINEAR)
    assert est.verdict == 'inverter_motor'
    assert (est.target, est.fault_class) == ('i1', 'gain')
    assert est.first_flag_s == pytest.approx(1.3)
    assert est.onset_s == pytest.approx(1.2, abs=0.005)
    assert est.size == pytest.approx(1.5, abs=0.01)


@pytest.mark.parametrize('target, cls', [('q', 'hold'), ('i1', 'zero')])
def test_frozen_and_zero_outputs(target, cls):
    est = identify_fault(*scene(target, cls, 0.0), LINEAR)
    assert (est.target, est.fault_class) == (target, cls)
    assert est.onset_s == pytest.approx(1.2, abs=1.5 * DT)
    if cls == 'zero':
        assert est.size == 0.0
    else:
        u = scene(target, cls, 0.0)[1]
        assert est.size == u[round(1.2 / DT), COLUMN[target]]


def test_message_loss_share():
    t, u, valid, res, flags, verdict = scene()
    rng = np.random.default_rng(3)
    i0 = round(1.5 / DT)
    gaps = rng.random(N - i0) < 0.3
    gaps[0] = True
    valid[i0:, 0] = np.where(gaps, 0, 1)
    verdict = [''] * i0 + ['comm:link_encoder'] * (N - i0)
    est = identify_fault(t, u, valid, res, flags, verdict, LINEAR)
    assert (est.fault_class, est.target) == ('message_loss', 'link_encoder')
    assert est.onset_s == pytest.approx(1.5)
    assert est.size == pytest.approx(gaps.mean(), abs=1e-12)
    assert est.size == pytest.approx(0.3, abs=3 * est.std_error + 0.01)


def test_no_model_fits_gives_unknown_with_an_onset():
    """The inverter verdict but healthy current sensors: no size, the onset from the flag."""
    t, u, valid, res, flags, verdict = scene()
    i0 = round(1.4 / DT)
    flags[i0:, RESIDUAL_INDEX['lim_i_sum']] = True
    verdict = [''] * i0 + ['inverter_motor'] * (N - i0)
    est = identify_fault(t, u, valid, res, flags, verdict, LINEAR)
    assert est.fault_class == 'unknown' and est.size is None and est.target == ''
    assert est.onset_s == pytest.approx(1.4, abs=0.25)
    assert est.onset_s <= 1.4 + 1e-9


# ----------------------------------------------------------------------------- no fault, errors
def test_no_verdict_gives_none():
    assert identify_fault(*scene(), LINEAR) is None


def test_deterministic_and_json_serializable():
    args = scene('tau_j', 'drift', 2.0)
    a, b = identify_fault(*args, LINEAR), identify_fault(*args, LINEAR)
    assert a == b
    d = json.loads(json.dumps(a.to_dict()))
    assert d['fault_class'] == 'drift' and d['target'] == 'tau_j'
    assert d['size'] == pytest.approx(a.size)
    assert d['onset_interval_s'] == pytest.approx(list(a.onset_interval_s))
    assert d['text'] == a.text and d['text'].startswith('torque_sensor (tau_j): drift ')


def test_bad_input_is_refused_with_a_reason():
    t, u, valid, res, flags, verdict = scene('q', 'offset', 0.01)
    cases = [
        ((t[:-1], u, valid, res, flags, verdict, LINEAR), 'u must have shape'),
        ((t, u[:, :3], valid, res, flags, verdict, LINEAR), 'u must have shape'),
        ((t, u, valid[:, :2], res, flags, verdict, LINEAR), 'valid must have shape'),
        ((t, u, valid, res[:, :5], flags, verdict, LINEAR), 'residuals must have shape'),
        ((t, u, valid, res, flags[:10], verdict, LINEAR), 'flags must have shape'),
        ((t, u, valid, res, flags, verdict[:-1], LINEAR), 'one entry per sample'),
        ((t, u, valid, res, flags, verdict[:-1] + ['gearbox'], LINEAR),
         "unknown verdict 'gearbox'"),
        ((t[::-1].copy(), u, valid, res, flags, verdict, LINEAR), 'strictly increasing'),
        ((np.full(N, np.nan), u, valid, res, flags, verdict, LINEAR), 'finite'),
        ((t[:1], u[:1], valid[:1], res[:1], flags[:1], verdict[:1], LINEAR), 'at least 2'),
        ((t, u, valid, res, flags, verdict, {'model': None}), 'params must be FdiParams'),
    ]
    for args, match in cases:
        with pytest.raises(FaultIdentificationError, match=match):
            identify_fault(*args)
    with pytest.raises(ValueError, match='lookback_s'):
        identify_fault(t, u, valid, res, flags, verdict, LINEAR, lookback_s=0.0)


# ----------------------------------------------------------------------------- a simulated run
@pytest.mark.parametrize('fault, onset, size_tol, onset_tol_s', [
    ({'kind': 'sensor_offset', 'target': 'theta_m', 'magnitude': 0.3}, 1.0, 0.03, 0.002),
    ({'kind': 'friction_gain', 'target': 'link', 'magnitude': 20.0}, 1.5, 0.10, 0.15),
])
def test_simulated_fault_is_identified(tmp_path, fault, onset, size_tol, onset_tol_s):
    """The closed-loop simulation with the FDI (campaign runner): size within ``size_tol``
    (relative to the deviation from healthy), onset within ``onset_tol_s`` (the link sticks a
    while before it moves against 20 x its friction)."""
    from joint_fdi.evaluation.campaign.records import load_record, summarize_identification
    from joint_fdi.evaluation.campaign.scenarios import Scenario
    from joint_fdi.evaluation.campaign.worker import run_scenario

    sc = Scenario(fault, onset, 'thesis', 0, 0.0, onset + 1.5)
    entry = run_scenario(sc, tmp_path)
    assert entry['status'] == 'ok', entry.get('error')
    rec = load_record(tmp_path / entry['record'])
    s = summarize_identification(rec.scenario, rec.t, rec.u, rec.valid, rec.residuals,
                                 rec.flags, rec.verdict, PARAMS)
    json.dumps(s)
    assert set(s) >= {'estimate', 'truth', 'onset_error_s', 'size_error_rel'}
    assert s['truth'] == {'kind': fault['kind'], 'target': fault['target'],
                          'magnitude': fault['magnitude'],
                          'unit': 'rad' if fault['target'] == 'theta_m' else '-',
                          'onset_s': onset}
    assert s['target_match'] == 'exact' and s['class_match'] is True
    assert abs(s['size_error_rel']) < size_tol
    assert abs(s['onset_error_s']) < onset_tol_s
    est = s['estimate']
    assert est['onset_interval_s'][0] - 1e-9 <= onset + onset_tol_s
    assert math.isfinite(est['std_error'])
