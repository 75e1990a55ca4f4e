"""The parameter-change test of a recording against its commissioning (analytic cases)."""
from __future__ import annotations

import math

import pytest

from joint_fdi.core.tolerances import ModelTolerances, Tolerance
from joint_fdi.offline.model_regressions import Estimate
from joint_fdi.offline.parameter_change import compare_parameters

TOL = ModelTolerances((
    Tolerance('link_friction', 'relative', -0.3, 0.5,
              fields=('link_coulomb_friction_nm', 'link_viscous_friction_nms_per_rad')),
    Tolerance('motor_friction', 'friction', -0.3, 0.5, level_nm=0.09),
))


def _comm(value, std, field='link_coulomb_friction_nm', identified=True):
    return {'value': value, 'std_error': std, 'unit': 'N m', 'field': field,
            'identified': identified}


def _est(name, value, std, identifiable=True, field='link_coulomb_friction_nm'):
    return Estimate(name, 'N m', value, std, 'link', field, identifiable)


def _one(comm, est, sigmas=4.0):
    out = compare_parameters({'F_cl': comm}, {'F_cl': est}, TOL, sigmas)
    assert len(out) <= 1
    return out[0] if out else None


def test_z_is_the_difference_over_both_standard_errors():
    c = _one(_comm(4.0, 0.3), _est('F_cl', 7.0, 0.4))
    assert c.z == pytest.approx(3.0 / 0.5)
    assert c.relative == pytest.approx(0.75)
    assert c.band == (-0.3, 0.5) and c.band_from == 'link_friction'


@pytest.mark.parametrize('value, verdict', [
    (7.0, 'fault'),          # +75 %, 6 sigma: beyond the +50 % band
    (5.6, 'condition'),      # +40 %, 3.2 sigma ... at 3 sigmas: within the band
    (4.5, 'unchanged'),      # 1 sigma
    (2.4, 'fault'),          # -40 %: below the -30 % band
])
def test_verdict_needs_both_significance_and_the_band(value, verdict):
    assert _one(_comm(4.0, 0.3), _est('F_cl', value, 0.4), sigmas=3.0).verdict == verdict


def test_a_large_change_within_its_noise_is_unchanged():
    """+75 % but 1.5 standard errors (a short log): not a change."""
    assert _one(_comm(4.0, 1.2), _est('F_cl', 7.0, 1.6)).verdict == 'unchanged'


def test_parameters_without_a_band_or_with_an_unphysical_value_are_not_judged():
    assert _one(_comm(100.0, 0.01, field='gear_ratio'),
                _est('F_cl', 101.0, 0.01, field='gear_ratio')).verdict == 'not judged'
    # a commissioned friction at or below 0 (a regression's artefact) has no relative band
    assert _one(_comm(-0.4, 0.03), _est('F_cl', 0.8, 0.03)).verdict == 'not judged'
    # the motor's Coulomb friction (no model field) takes the motor friction's band
    out = compare_parameters({'F_c': _comm(1.0, 0.05, field=None)},
                             {'F_c': _est('F_c', 2.0, 0.05, field='')}, TOL)
    assert out[0].verdict == 'fault' and out[0].band_from == 'motor_friction'


def test_only_parameters_identified_on_both_sides_are_compared():
    assert _one(_comm(4.0, 0.3, identified=False), _est('F_cl', 9.0, 0.3)) is None
    assert _one(_comm(4.0, 0.3), _est('F_cl', 9.0, 0.3, identifiable=False)) is None
    assert _one(_comm(4.0, math.nan), _est('F_cl', 9.0, 0.3)) is None
    assert compare_parameters({'F_cl': _comm(4.0, 0.3)}, {}, TOL) == []
    # a hand-edited commissioning entry that is not a number is skipped, not a traceback
    bad = dict(_comm(4.0, 0.3), value='four')
    assert _one(bad, _est('F_cl', 9.0, 0.3)) is None
    assert compare_parameters({'F_cl': 'x'}, {'F_cl': _est('F_cl', 9.0, 0.3)}, TOL) == []


def test_summary_entry_and_description():
    c = _one(_comm(4.0, 0.3), _est('F_cl', 7.0, 0.4))
    d = c.to_dict()
    assert d['verdict'] == 'fault' and d['declared_band'] == [-0.3, 0.5]
    assert d['z'] == pytest.approx(6.0) and d['relative_change'] == pytest.approx(0.75)
    assert 'F_cl: 4 +- 0.3 -> 7 +- 0.4 N m (+75 %, +6.0 sigma' in c.describe()


@pytest.mark.parametrize('sigmas', [0.0, -1.0, math.nan, math.inf])
def test_bad_sigmas_are_refused(sigmas):
    with pytest.raises(ValueError, match='sigmas must be a positive number'):
        compare_parameters({}, {}, TOL, sigmas)
