"""Model tolerances: the shipped file, bad files naming the entry, the covariance form."""
from __future__ import annotations

import numpy as np
import pytest

from joint_fdi.core import residual_kernel as kn
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.signals import N_RES
from joint_fdi.core.thresholds import ThresholdError, Thresholds
from joint_fdi.core.tolerance_propagation import perturbations
from joint_fdi.core.tolerances import ModelTolerances, ToleranceError, default_tolerances_path

FP = load_fdi_params()


def test_shipped_file_round_trips_and_fits_the_shipped_model():
    tol = ModelTolerances.load()
    assert default_tolerances_path().is_file()
    assert ModelTolerances.from_yaml(tol.to_yaml()) == tol
    assert {'stiffness', 'link_inertia', 'winding_resistance', 'magnet_constant',
            'bus_voltage', 'torque_sensor_offset', 'motor_friction'} <= set(tol.names)
    assert tol['winding_resistance'].lo == 0.0 and tol['winding_resistance'].hi == 0.25
    assert (tol['bus_voltage'].lo, tol['bus_voltage'].hi) == (42.0, 54.0)
    pert = perturbations(tol, FP, kn.CURRENT_LINE)
    # two bounds per entry, one for a one-sided interval (resistance +0..25 %)
    assert pert.pvs.shape == (2 * (len(tol.entries) - 1) - 1, kn.P_LEN)
    r = int(np.flatnonzero(pert.owner == pert.names.index('winding_resistance'))[0])
    assert pert.pvs[r, kn.P_R] == pytest.approx(1.25 * FP.model.resistance_ohm)
    assert pert.delta[r] == pytest.approx(0.25 * FP.model.resistance_ohm)
    # an offset of a signal the recording lacks moves nothing
    proto = perturbations(tol, FP, kn.CURRENT_IQ, ('link_encoder', 'motor_encoder', 'i_q'))
    assert 'torque_sensor_offset' not in proto.names and 'lost_motion' in proto.names


@pytest.mark.parametrize('text, match', [
    ('fdi_tolerances: {parameters: {k: {fields: [stiffnes], relative: [-0.1, 0.1]}}}',
     "unknown model field 'stiffnes'"),
    ('fdi_tolerances: {parameters: {k: {fields: [resistance_ohm], relative: [0.1, 0.2]}}}',
     'must contain 0'),
    ('fdi_tolerances: {parameters: {k: {fields: [resistance_ohm], relative: [-0.1, 0.1], '
     'absolute: [1, 2]}}}', 'exactly one of'),
    ('fdi_tolerances: {parameters: {k: {input: tau_x, offset: [-1, 1]}}}', 'one input'),
    ('fdi_tolerances: {parameters: {k: {fields: [resistance_ohm], relative: [-0.1]}}}',
     'two numbers'),
    ('fdi_tolerances: {parameters: {k: {fields: [resistance_ohm], relative: [-0.1, 0.1], '
     'sigma: 3}}}', "unknown key 'sigma'"),
    ('fdi_tolerances: {parameters: {k: {friction: [-1.0, 0.5]}}}', 'must be > -1'),
    ('fdi_tolerances: {parameters: {k: {friction: [-0.1, 0.5], drifts: yes please}}}',
     'drifts must be true or false'),
    ('tolerances: {}', 'fdi_tolerances'),
    ('fdi_tolerances: [', 'not YAML'),
])
def test_bad_files_name_the_entry(text, match):
    with pytest.raises(ToleranceError, match=match):
        ModelTolerances.from_yaml(text, 'x.yaml')
    assert issubclass(ToleranceError, ValueError)


def test_from_covariance_gives_k_sigma_intervals_and_merges():
    k = FP.model.stiffness_nm_per_rad
    cov = np.diag([300.0 ** 2, 0.3 ** 2])
    ident = ModelTolerances.from_covariance(['stiffness_nm_per_rad', 'link_inertia_kgm2'],
                                            [k, 0.2], cov, k_sigma=3.0)
    st = ident['stiffness_nm_per_rad']
    assert st.kind == 'absolute' and st.fields == ('stiffness_nm_per_rad',)
    assert (st.lo, st.hi) == pytest.approx((k - 900.0, k + 900.0))
    # 0.2 +- 0.9 reaches zero: the lower bound keeps a share of the value, and says so
    li = ident['link_inertia_kgm2']
    assert li.lo == pytest.approx(0.05 * 0.2) and li.hi == pytest.approx(1.1)
    assert 'clamped' in li.doc and 'k_sigma 3' in ident.source
    merged = ModelTolerances.load().merged(ident)
    assert 'stiffness' not in merged.names and 'link_inertia' not in merged.names
    assert 'stiffness_nm_per_rad' in merged.names and 'bus_voltage' in merged.names
    for bad in (dict(names=['x_y'], values=[1.0], cov=[[1.0]]),
                dict(names=['resistance_ohm'], values=[1.0], cov=np.eye(2)),
                dict(names=['resistance_ohm'], values=[1.0], cov=[[-1.0]]),
                dict(names=['resistance_ohm'], values=[1.0], cov=[[1.0]], k_sigma=0.0)):
        with pytest.raises(ToleranceError):
            ModelTolerances.from_covariance(**bad)


def test_thresholds_carry_their_tolerances_through_yaml():
    th = Thresholds(values=np.ones(N_RES), tolerances=ModelTolerances.load())
    back = Thresholds.from_yaml(th.to_yaml())
    assert back.tolerances == th.tolerances and back.fixed().tolerances == th.tolerances
    assert Thresholds.from_yaml(Thresholds(values=np.ones(N_RES)).to_yaml()).tolerances is None
    text = th.to_yaml().replace('relative:\n        - -0.1', 'relative:\n        - 0.05', 1)
    with pytest.raises(ThresholdError, match='model_tolerances: stiffness: .*contain 0'):
        Thresholds.from_yaml(text, 'th.yaml')


def test_after_commissioning_keeps_what_drifts_around_the_joint():
    """A commissioned joint keeps the drifting entries (warm winding, magnet, grease, battery,
    torque-sensor zero) and leaves the identified ones to the commissioning, saying why."""
    from joint_fdi.core.params import replace_model
    tol = ModelTolerances.load()
    drifting = {'winding_resistance', 'magnet_constant', 'bus_voltage', 'torque_sensor_offset',
                'motor_friction', 'link_friction'}
    assert {e.name for e in tol.entries if e.drifts} == drifting
    kept, notes = tol.after_commissioning(FP)
    assert set(kept.names) == drifting and set(notes) == set(tol.names)
    assert 'identified by the commissioning' in notes['stiffness']
    assert 'lost motion' in notes['lost_motion']
    # the friction follows this joint's own level, not the declared joint's
    assert np.isnan(kept['motor_friction'].level_nm) and np.isfinite(
        tol['motor_friction'].level_nm)
    # another joint's bus: the declared battery range does not apply
    kept_600, notes_600 = tol.after_commissioning(replace_model(FP, bus_voltage_v=600.0))
    assert 'bus_voltage' not in kept_600.names and '600' in notes_600['bus_voltage']
    assert ModelTolerances.from_yaml(kept.to_yaml()) == kept
