"""A joint the model does not match: the issue's measured cases raise no alarm any more.

Issue 13 measured, with the plant's parameters moved within a real joint's spread and the FDI on
its shipped model and thresholds: stiffness -10 %: cusum_obs_q; link inertia +15 %: cusum_obs_q,
glr_obs_q; motor Coulomb/static friction x1.5: the parity CUSUMs; winding resistance +20 %:
obs_i1..3; torque constant -5 %: obs_tau_cmd, obs_i*; a 44 V bus: lim_u_dc.  The shipped
thresholds now carry the model's tolerances (joint_fdi.core.tolerances): the same plants, on
another seed than the calibration's, both trajectories, every signal and the prototype's, must
leave every residual below its threshold.  Without the tolerance terms the same runs flag.
"""
from __future__ import annotations

import numpy as np
import pytest

from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.signals import RESIDUAL_NAMES
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.core.tolerances import ModelTolerances
from joint_fdi.evaluation.simulated_runs import recording_from_sim
from joint_sim.params import load_params
from joint_sim.simulate import simulate

P0 = load_params()
ME, MO, MF = P0.mechanics, P0.motor, P0.motor_friction
CASES = {
    'stiffness -10 %': {'mechanics.stiffness_a1_nm_per_rad': 0.9 * ME.stiffness_a1_nm_per_rad},
    'link inertia +15 %': {'mechanics.link_inertia_kgm2': 1.15 * ME.link_inertia_kgm2},
    'motor friction x1.5': {'motor_friction.coulomb_nm': 1.5 * MF.coulomb_nm,
                            'motor_friction.static_nm': 1.5 * MF.static_nm},
    'winding resistance +20 %': {'motor.resistance_ohm': 1.2 * MO.resistance_ohm},
    'torque constant -5 %': {'motor.bemf_constant_vs_per_rad':
                             0.95 * MO.bemf_constant_vs_per_rad},
    '44 V bus': {'inverter.bus_voltage_v': 44.0},
    'several at once': {'mechanics.stiffness_a1_nm_per_rad': 0.92 * ME.stiffness_a1_nm_per_rad,
                        'mechanics.damping_nms_per_rad': 1.4 * ME.damping_nms_per_rad,
                        'motor_friction.coulomb_nm': 0.7 * MF.coulomb_nm,
                        'motor_friction.static_nm': 0.7 * MF.static_nm,
                        'motor.resistance_ohm': 1.25 * MO.resistance_ohm,
                        'inverter.bus_voltage_v': 53.0,
                        'sensors.torque.analog.offset': -0.1},
}
PROTOTYPE = ('q', 'theta_m', 'tau_j', 'i_q')


@pytest.fixture(scope='module')
def shipped() -> Thresholds:
    return Thresholds.load()


def _outputs(overrides: dict, trajectory: str, thresholds: Thresholds, tolerances=None):
    res = simulate(load_params(overrides={'trajectory.kind': trajectory, 'sim.seed': 7,
                                          **overrides}), 8.0)
    fp = load_fdi_params()
    for inputs in (None, PROTOTYPE):
        rec = recording_from_sim(res, inputs=inputs)
        yield FdiCore(fp, thresholds, rec.groups, tolerances=tolerances).run_recording(rec)


def _flagged(out) -> dict:
    n = out.flags.sum(axis=0)
    return {RESIDUAL_NAMES[i]: int(n[i]) for i in np.flatnonzero(n)}


def test_shipped_thresholds_carry_the_declared_tolerances(shipped):
    assert shipped.tolerances == ModelTolerances.load()


@pytest.mark.parametrize('trajectory', ('thesis', 'prototype'))
@pytest.mark.parametrize('case', list(CASES))
def test_no_alarm_within_the_tolerance(shipped, case, trajectory):
    for out in _outputs(CASES[case], trajectory, shipped):
        assert not out.flags.any(), f'{case}, {trajectory}: {_flagged(out)}'
        assert set(out.verdict) == {''}


@pytest.mark.parametrize('case, trajectory, expect', [
    ('stiffness -10 %', 'prototype', 'obs_q'),
    ('winding resistance +20 %', 'thesis', 'obs_i'),
    ('44 V bus', 'thesis', 'lim_u_dc'),
])
def test_without_the_tolerance_terms_the_same_runs_flag(shipped, case, trajectory, expect):
    flagged = set()
    for out in _outputs(CASES[case], trajectory, shipped, tolerances=ModelTolerances()):
        flagged |= set(_flagged(out))
    assert any(expect in name for name in flagged), flagged
