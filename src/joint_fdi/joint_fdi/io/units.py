"""Units of recorded signals: names a mapping may give (``unit: deg``) and their factor to SI.

Every FDI input, logged velocity and the time column is one quantity (angle, torque, ...); a
mapping entry's ``unit`` must be one of that quantity's units.  Names are compared without
spaces, ``*`` or ``.`` (``N m``, ``Nm``, ``N*m`` and ``N.m`` are the same), ``µ`` spelled ``u``.
"""
from __future__ import annotations

import math

#: quantity -> unit name -> factor to the SI unit (the first name of each)
UNITS: dict[str, dict[str, float]] = {
    'angle': {'rad': 1.0, 'mrad': 1e-3, 'urad': 1e-6, 'deg': math.pi / 180.0,
              'rev': 2.0 * math.pi},
    'angular velocity': {'rad/s': 1.0, 'mrad/s': 1e-3, 'deg/s': math.pi / 180.0,
                         'rpm': 2.0 * math.pi / 60.0, 'rev/s': 2.0 * math.pi},
    'torque': {'N m': 1.0, 'mN m': 1e-3, 'kN m': 1e3},
    'current': {'A': 1.0, 'mA': 1e-3, 'uA': 1e-6, 'kA': 1e3},
    'voltage': {'V': 1.0, 'mV': 1e-3, 'kV': 1e3},
    'ratio': {'-': 1.0, '1': 1.0, '%': 0.01},
    'time': {'s': 1.0, 'ms': 1e-3, 'us': 1e-6, 'ns': 1e-9, 'min': 60.0, 'h': 3600.0},
}
#: what each named signal is
QUANTITY = {'q': 'angle', 'theta_m': 'angle', 'tau_j': 'torque', 'tau_m_des': 'torque',
            'i1': 'current', 'i2': 'current', 'i3': 'current', 'i_q': 'current',
            'u_dc': 'voltage', 'duty_a': 'ratio', 'duty_b': 'ratio', 'duty_c': 'ratio',
            'dq': 'angular velocity', 'dtheta_m': 'angular velocity', 'time': 'time'}


class UnitError(ValueError):
    """A unit name that is unknown or of another quantity; the message lists the known ones."""


def _key(name: str) -> str:
    return name.replace(' ', '').replace('*', '').replace('.', '').replace('µ', 'u')


_INDEX = {q: {_key(u): f for u, f in units.items()} for q, units in UNITS.items()}


def si_factor(unit: object, signal: str) -> float:
    """The factor from ``unit`` to SI for the signal ``signal`` (an input name or 'time').

    Raises
    ------
    UnitError
        ``unit`` is not a string, unknown, or a unit of another quantity (the message says
        which, and lists the units of ``signal``'s quantity).
    """
    quantity = QUANTITY[signal]
    known = ', '.join(UNITS[quantity])
    if not isinstance(unit, str) or not unit.strip():
        raise UnitError(f'unit must be a unit name ({known}), got {unit!r}')
    key = _key(unit)
    if key in _INDEX[quantity]:
        return _INDEX[quantity][key]
    other = [q for q, idx in _INDEX.items() if key in idx]
    if other:
        raise UnitError(f'unit {unit!r} is a unit of {other[0]}, but {signal} is '
                        f'{"an" if quantity[0] in "aeiou" else "a"} {quantity} ({known})')
    raise UnitError(f'unknown unit {unit!r} for {signal}, {"an" if quantity[0] in "aeiou" else "a"}'
                    f' {quantity} (known: {known})')
