"""Units of recorded signals: factors to SI, and errors that list the known units."""
from __future__ import annotations

import math

import pytest

from joint_fdi.io.units import UNITS, UnitError, si_factor


@pytest.mark.parametrize('unit, signal, factor', [
    ('deg', 'q', math.pi / 180), ('mrad', 'theta_m', 1e-3), ('rev', 'q', 2 * math.pi),
    ('rpm', 'dtheta_m', 2 * math.pi / 60), ('deg/s', 'dq', math.pi / 180),
    ('N m', 'tau_j', 1.0), ('Nm', 'tau_j', 1.0), ('mNm', 'tau_m_des', 1e-3),
    ('N*m', 'tau_j', 1.0), ('mA', 'i_q', 1e-3), ('µA', 'i1', 1e-6), ('kV', 'u_dc', 1e3),
    ('%', 'duty_a', 0.01), ('ms', 'time', 1e-3), ('us', 'time', 1e-6),
])
def test_units_convert_to_si(unit, signal, factor):
    assert si_factor(unit, signal) == pytest.approx(factor, rel=1e-15)


def test_unit_errors_say_what_is_known():
    with pytest.raises(UnitError, match=r"unit 'A' is a unit of current, but q is an angle "
                                        r"\(rad, mrad, urad, deg, rev\)"):
        si_factor('A', 'q')
    with pytest.raises(UnitError, match=r"unknown unit 'furlong' for tau_j, a torque "
                                        r"\(known: N m, mN m, kN m\)"):
        si_factor('furlong', 'tau_j')
    with pytest.raises(UnitError, match='unit must be a unit name'):
        si_factor(3, 'q')
    assert all(units[next(iter(units))] == 1.0 for units in UNITS.values())   # SI first
