"""The FDI's models against the simulated joint: on the plant's true signals they balance."""
from __future__ import annotations

import numpy as np
import pytest

from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params, replace_model
from joint_fdi.core.recording import from_signals
from joint_fdi.core.signals import INPUT_NAMES, N_RES
from joint_fdi.core.signals import RESIDUAL_INDEX as RI
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.evaluation.simulated_runs import recording_from_sim
from joint_sim.params import load_params
from joint_sim.simulate import simulate

INF = Thresholds(values=np.full(N_RES, np.inf))


@pytest.fixture(scope='module')
def run():
    return simulate(load_params(), 2.0)


def _true_recording(res):
    sig = {k: res.true[k] for k in ('q', 'theta_m', 'tau_j', 'i1', 'i2', 'i3', 'u_dc')}
    sig.update({k: res.period[k] for k in ('duty_a', 'duty_b', 'duty_c')})
    sig['tau_m_des'] = res.command['tau_m_des']
    trace = np.transpose(res.duty_trace, (0, 2, 1)).reshape(res.t.size, -1)
    return from_signals(res.t, sig, trace=trace)


def test_line_current_observer_replays_the_switching_states(run):
    """Driven by the DSP's per-PWM duties the observer (5.25-5.36) predicts the currents.

    With the true rotor angle and currents the remaining error (< 20 mA, currents up to 3 A)
    is the BEMF of a rotor angle interpolated between samples; on the period-mean duties alone
    the error is ten times larger.
    """
    rec = _true_recording(run)
    fp = load_fdi_params()
    r = FdiCore(fp, INF, rec.groups).run(rec.t, rec.u, rec.valid, rec.trace).residuals
    mean = FdiCore(fp, INF, rec.groups).run(rec.t, rec.u, rec.valid).residuals
    for name in ('obs_i1', 'obs_i2', 'obs_i3'):
        assert np.nanmax(np.abs(r[:, RI[name]])) < 0.02, name
        assert np.nanmax(np.abs(mean[:, RI[name]])) > 10 * np.nanmax(np.abs(r[:, RI[name]]))


def test_output_observer_and_parity_with_true_signals(run):
    rec = _true_recording(run)
    r = FdiCore(load_fdi_params(), INF, rec.groups).run(rec.t, rec.u, rec.valid,
                                                       rec.trace).residuals
    # q^ = theta_m/N - D(tau_J): only the hysteresis torque (A/alpha = 4.5 N m) is not modelled
    assert np.nanmax(np.abs(r[:, RI['obs_q']])) < 4.5 / 30200 * 1.1
    # motor-side balance: friction reversals and cogging (15 mN m) are what remains
    assert np.nanmax(np.abs(r[:, RI['par_none']])) < 0.06
    # tau_ext^ with the gravity and the link bearing's Coulomb friction (1 N m) modelled: the
    # LuGre friction's stiction (1.3 N m) and its bristle dynamics at reversals remain
    tau_ext = r[:, RI['obs_tau_ext']]
    assert np.nanmax(np.abs(tau_ext)) < 2.0
    assert np.nanmedian(np.abs(tau_ext)) < 0.1
    # without the friction model the balance is off by the friction (thesis 5.22)
    fp0 = replace_model(load_fdi_params(), link_coulomb_friction_nm=0.0)
    r0 = FdiCore(fp0, INF, rec.groups).run(rec.t, rec.u, rec.valid, rec.trace).residuals
    assert np.nanmedian(np.abs(r0[:, RI['obs_tau_ext']])) == pytest.approx(1.0, abs=0.1)


def test_recording_from_sim_is_measured_only(run):
    rec = recording_from_sim(run)
    np.testing.assert_array_equal(rec.u[:, INPUT_NAMES.index('q')], run.measured['q'])
    assert not np.array_equal(rec.u[:, INPUT_NAMES.index('q')], run.true['q'])
    assert 'true/q' in rec.extra and rec.trace.shape == (run.t.size, 60)
    proto = recording_from_sim(run, inputs=('q', 'theta_m', 'tau_j', 'i_q'))
    assert set(proto.groups) == {'link_encoder', 'motor_encoder', 'joint_torque', 'i_q'}
    assert proto.trace is None


@pytest.mark.parametrize('kind, extra, event', [
    ('msg_stale', {}, 'late'), ('msg_drop', {'magnitude': 0.5, 'aux': {'seed': 2}}, 'missing'),
    ('msg_delay', {'magnitude': 0.005}, 'delayed'), ('cable_break', {}, 'missing')])
def test_message_faults_reach_the_fdi_as_on_the_wire(kind, extra, event):
    """Offline runs replay the delivered messages through the graph's aligner."""
    from joint_faults.schedule import Schedule
    from joint_sim.faults import Injector
    p = load_params()
    sch = Schedule.from_dict({'faults': [dict(kind=kind, target='motor_encoder', start_s=0.5,
                                              duration_s=0.3, **extra)]})
    rec = recording_from_sim(simulate(p, 1.0, faults=Injector(p, sch)))
    assert rec.comm['motor_encoder'][event] > 0
    from joint_fdi.core.signals import GROUP_NAMES
    gi = GROUP_NAMES.index('motor_encoder')
    bad = np.flatnonzero(rec.comm_code[:, gi] != 0)
    assert bad.size and rec.t[bad[0]] >= 0.5 - 1e-9 and rec.t[bad[-1]] < 0.8 + 0.03
    out = FdiCore(load_fdi_params(), INF, rec.groups).run_recording(rec)
    assert any(v == 'comm:motor_encoder' for v in out.verdict) or event == 'delayed'
