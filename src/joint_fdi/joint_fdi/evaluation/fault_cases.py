"""The fault cases the evaluation injects: one row per catalogue kind, and thesis Table 6.2.

- :func:`catalogue_cases`: every kind of the fault catalogue, with one representative target
  per sensor / component type and a magnitude that changes a measured signal clearly beyond its
  noise (the rows of ``fdi_table``'s Tables A-D, the grid of ``campaign``);
- :data:`PROTOTYPE_ROWS` and :func:`prototype_cases`: the faults of the thesis's prototype
  experiment (Table 6.2) with the thesis's marks of Tables 6.3-6.5 (``fdi_table``'s Table E,
  ``campaign --preset prototype``);
- :func:`apply_software_fault`: the prototype's software-side manipulations (shutdown,
  amplification, offset of a recorded FDI input, never fed back to the controller).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

#: the prototype's FDI inputs (thesis chapter 6): q, theta_m, tau_J and the DSP's i_q
PROTOTYPE_INPUTS = ('q', 'theta_m', 'tau_j', 'i_q')


class FaultCaseError(ValueError):
    """A fault case that cannot be applied (a software fault on a wrong input or size)."""


@dataclass(frozen=True)
class Case:
    """One table row: a catalogue fault (or a software-side i_q manipulation)."""

    label: str                 # row label
    kind: str                  # catalogue kind, or one of SOFTWARE_KINDS
    target: str
    magnitude: float | None    # None: the kind has no size
    unit: str
    aux: tuple = ()            # sorted (name, value)

    def spec(self, onset_s: float) -> dict:
        """The fault mapping for :meth:`joint_faults.schedule.Schedule.from_dict`."""
        d = {'id': 'table', 'kind': self.kind, 'target': self.target, 'start_s': onset_s}
        if self.magnitude is not None:
            d['magnitude'] = self.magnitude
        if self.aux:
            d['aux'] = dict(self.aux)
        return d

    def size_text(self) -> str:
        """Magnitude as printed in the table."""
        parts = []
        if self.magnitude is not None:
            unit = '' if self.unit == '-' else self.unit
            parts.append(f'{self.magnitude:g} {unit}'.strip())
        parts += [f'{k} {v:g}' for k, v in self.aux]
        return ', '.join(parts) or '-'


_SENS = ('q', 'theta_m', 'tau_j', 'i1', 'u_dc')
_SU = {'q': 'rad', 'theta_m': 'rad', 'tau_j': 'N m', 'i1': 'A', 'u_dc': 'V'}
#: offsets clearly beyond the sensor noise / resolution.  theta_m: 2 pi/p = 0.628 rad would be
#: invisible to the commutation; 0.3 rad (3 rad electrical) is a real encoder offset.
_OFFSET = {'q': 0.02, 'theta_m': 0.3, 'tau_j': 5.0, 'i1': 0.5, 'u_dc': 5.0}
_NOISE = {'q': 0.002, 'theta_m': 0.1, 'tau_j': 1.0, 'i1': 0.3, 'u_dc': 3.0}
_PEAKV = {'q': 0.05, 'theta_m': 2.0, 'tau_j': 20.0, 'i1': 5.0, 'u_dc': 20.0}
_DRIFT = {'q': 0.02, 'theta_m': 0.5, 'tau_j': 5.0, 'i1': 0.5, 'u_dc': 5.0}
_TOPICS = ('motor_encoder', 'link_encoder')


def _c(kind: str, target: str, magnitude: float | None = None, unit: str = '-',
       aux: dict | None = None) -> Case:
    return Case(f'{kind} {target}', kind, target, magnitude, unit,
                tuple(sorted((aux or {}).items())))


def catalogue_cases() -> list[Case]:
    """The rows of Tables A-D: every catalogue kind, one target per sensor/component type."""
    cases: list[Case] = []
    for s in _SENS:
        u = _SU[s]
        cases += [_c('sensor_gain', s, 1.5), _c('sensor_offset', s, _OFFSET[s], u),
                  _c('sensor_noise', s, _NOISE[s], u), _c('sensor_hold', s),
                  _c('sensor_zero', s), _c('sensor_peak', s, _PEAKV[s], u),
                  _c('sensor_drift', s, _DRIFT[s], f'{u}/s'),
                  _c('sensor_calibration', s, 1.1, aux={'offset': _OFFSET[s] / 2})]
    cases += [_c('adc_bit_stuck', 'tau_j', aux={'bit': 10, 'level': 1}),
              _c('adc_bit_stuck', 'i1', aux={'bit': 6, 'level': 1}),
              _c('adc_bit_stuck', 'u_dc', aux={'bit': 8, 'level': 1}),
              _c('current_burned', 'i1')]
    for s in ('q', 'theta_m'):
        cases += [_c('encoder_skip', s), _c('encoder_line_loss', s, aux={'line': 0}),
                  _c('position_shift', s, 0.02 if s == 'q' else 0.5, 'rad/s')]
    cases += [_c('torque_positioning', 'tau_j', 0.8, 'rad'),
              _c('torque_overrange', 'tau_j', 5.0, 'N m', aux={'range': 1.0, 'gain': 1.0}),
              _c('inverter_shutdown', 'inverter'), _c('switch_open', 's1'),
              _c('switch_closed', 's1'), _c('balanced_closed', 'odd'),
              _c('switch_short', 's1'), _c('balanced_short', 'odd'), _c('switch_idle', 's1'),
              _c('phase_break', 'ab'), _c('phase_short', 'ab'),
              _c('winding_short', 'ab', 0.5), _c('side_current', 'a', 5.0, 'ohm'),
              _c('gear_break', 'gear'), _c('link_blocked', 'link'),
              _c('motor_blocked', 'motor'), _c('friction_gain', 'motor', 20.0),
              _c('friction_gain', 'link', 20.0),
              _c('torque_ripple', 'motor', 5.0, aux={'position': 0.0, 'width': 1.0}),
              _c('bearing_wear', 'motor', 0.2, 'N m', aux={'order': 7.0}),
              _c('ratcheting', 'gear', 2.0, 'N m', aux={'step': 0.02}),
              _c('bus_noise', 'bus', 5.0, 'V'), _c('bus_drop', 'bus', 0.5),
              _c('bus_shutdown', 'bus')]
    for topic in _TOPICS:
        cases += [_c('msg_drop', topic, 0.5, aux={'seed': 1}),
                  _c('msg_delay', topic, 0.01, 's'), _c('msg_stale', topic),
                  _c('msg_reorder', topic), _c('cable_break', topic)]
    cases += [_c('command_late', 'command', 0.01, 's'), _c('command_missing', 'command')]
    return cases


#: software-side sensor faults of the prototype (thesis Table 6.2 "software"): applied to the
#: recorded FDI inputs after the simulation, never fed back to the controller (Fig. 6.3)
SOFTWARE_KINDS = ('software_zero', 'software_gain', 'software_offset')
#: the healthy value of each sized software kind (gain 1, offset 0)
SOFTWARE_HEALTHY = {'software_gain': 1.0, 'software_offset': 0.0}
#: the FDI inputs a software fault may act on (the prototype's signals)
SOFTWARE_TARGETS = PROTOTYPE_INPUTS
_IQ_OFFSET_A = 0.5
_PROTO_OFFSET = {**_OFFSET, 'i_q': _IQ_OFFSET_A}
_PROTO_UNIT = {**_SU, 'i_q': 'A'}
#: rows of thesis Tables 6.3-6.5 and the thesis's marks (limit checks dq, dtheta_m, tau_J, i_q;
#: observers tau_m, tau_f, tau_D, tau_ext, q; parity none, iso q, iso theta_m, iso tau_J);
#: ``X`` = ✓, ``*`` = ✓* (short peak, then no signaled fault), ``-`` = not detected
PROTOTYPE_ROWS = (
    ('shutdown q', ('software_zero', 'q'), '*---', '--XXX', '*-XX'),
    ('shutdown theta_m', ('software_zero', 'theta_m'), '-*--', '--XXX', 'XX-X'),
    ('shutdown i_q', ('software_zero', 'i_q'), '----', '-----', '----'),
    ('shutdown tau_J', ('software_zero', 'tau_j'), '----', '-----', '----'),
    ('amplify q', ('software_gain', 'q'), '*---', '--X*X', 'X-XX'),
    ('amplify theta_m', ('software_gain', 'theta_m'), '-*--', '--XXX', 'XX-X'),
    ('amplify i_q', ('software_gain', 'i_q'), '----', '-----', 'XXXX'),
    ('amplify tau_J', ('software_gain', 'tau_j'), '----', '-----', '----'),
    ('offset q', ('software_offset', 'q'), '*---', '--**X', '*-*X'),
    ('offset theta_m', ('software_offset', 'theta_m'), '-*--', '--**X', '**-X'),
    ('offset i_q', ('software_offset', 'i_q'), '----', '-----', '----'),
    ('offset tau_J', ('software_offset', 'tau_j'), '----', '-----', '----'),
    ('unplug q', ('cable_break', 'link_encoder'), '*---', '--XXX', '--XX'),
    ('unplug theta_m', ('cable_break', 'motor_encoder'), '-*--', '--*-X', 'XXXX'),
    ('unplug tau_J', ('cable_break', 'joint_torque'), '--X-', '---XX', 'XXX-'),
    ('friction gain', ('friction_gain', 'motor'), '----', '-----', 'XXXX'),
)


def prototype_cases() -> list[Case]:
    """The rows of Table E (thesis Table 6.2 faults)."""
    out = []
    for label, (kind, tgt), *_ in PROTOTYPE_ROWS:
        if kind in ('software_gain', 'friction_gain'):
            out.append(Case(label, kind, tgt, 1.5 if kind == 'software_gain' else 20.0, '-'))
        elif kind == 'software_offset':
            out.append(Case(label, kind, tgt, _PROTO_OFFSET[tgt], _PROTO_UNIT[tgt]))
        else:
            out.append(Case(label, kind, tgt, None, '-'))
    return out


def apply_software_fault(t: NDArray[np.float64], u: NDArray[np.float64], kind: str,
                         target: str, magnitude: float | None, onset_s: float) -> None:
    """A software-side sensor fault on the recorded FDI inputs ``u`` (in place, from the onset).

    Parameters
    ----------
    t
        Sample times in s, shape (n,).
    u
        FDI inputs, shape (n, N_IN) in :data:`joint_fdi.core.signals.INPUT_NAMES` order and units.
    kind
        ``'software_zero'`` (shutdown: the reading is 0), ``'software_gain'`` (multiplied by
        ``magnitude``) or ``'software_offset'`` (``magnitude`` in the signal's unit added).
    target
        The FDI input, one of :data:`SOFTWARE_TARGETS`.
    onset_s
        Samples with ``t >= onset_s`` are manipulated.
    """
    from joint_fdi.core.signals import INPUT_NAMES
    if target not in SOFTWARE_TARGETS:
        raise FaultCaseError(f'a software fault acts on one of {", ".join(SOFTWARE_TARGETS)}, '
                         f'got {target!r}')
    col = INPUT_NAMES.index(target)
    after = np.asarray(t) >= onset_s - 1e-12
    if kind == 'software_zero':
        u[after, col] = 0.0
        return
    if magnitude is None or not math.isfinite(float(magnitude)):
        raise FaultCaseError(f'{kind} needs a finite magnitude, got {magnitude!r}')
    if kind == 'software_gain':
        u[after, col] *= float(magnitude)
    elif kind == 'software_offset':
        u[after, col] += float(magnitude)
    else:
        raise FaultCaseError(f'unknown software fault {kind!r} (one of '
                             f'{", ".join(SOFTWARE_KINDS)})')
