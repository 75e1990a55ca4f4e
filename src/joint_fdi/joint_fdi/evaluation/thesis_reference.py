"""The thesis's detection tables as data: Tables 5.2, 5.3 (simulation) and 6.3-6.5 (prototype).

Each table is transcribed as a module-level dict keyed by our fault ``(kind, target)`` -> the
thesis's mark per thesis column (:data:`THESIS_5_2`, :data:`THESIS_5_3`, :data:`THESIS_6_3`,
:data:`THESIS_6_4`, :data:`THESIS_6_5`), with the thesis's name of the fault beside it
(:data:`ROW_NAMES`) and the mapping of each thesis column to our residuals
(:class:`ThesisTable`).  Marks: ``✓`` detected (chapter 6: steadily), ``✓*`` short peak, then no
signaled fault (Tables 6.3-6.5 only), ``-`` not detected.

How the thesis's wording maps to our catalogue:

- Chapter 5 (Tables 5.2, 5.3) lists, per checked value, the faults it detected; every fault the
  thesis simulated (section 4.2) and did not list is ``-``.  Faults the thesis did not simulate
  (e.g. drifts, ADC bits, communication, power source) are not in these tables.  Its general
  sensor faults -- amplification (``sensor_gain``), offset, noise gain (``sensor_noise``),
  hold, shutdown (``sensor_zero``) -- act on q, theta_m, tau_J and each line current (ours:
  ``i1`` stands for "any current sensor"); the position sensors also skip increments
  (``encoder_skip``) and lose encoder lines (``encoder_line_loss``).  Inverter: shutdown,
  single open / closed / short / idle, balanced closed / short (any switch: target ``*``); BLDC:
  break of phase, phase-to-phase short; mechanics: gear train break, blocked link, blocked motor,
  friction gain (the motor's friction tau_f), torque ripples.
- "every fault of position sensor q" is every one of these seven faults on q; "every fault of
  the inverter / the BLDC" every one above.
- Table 5.3's tau_ext row says "any sudden changes in position signal q": read as the faults
  that make q jump (amplification, offset, noise, shutdown), not the ones that freeze it (hold,
  skipped increments, a lost line); those cells are marked as interpreted.
- Tables 6.3-6.5: the rows of thesis Table 6.2; shutdown / amplify / offset are software
  manipulations of the recorded signal (ours: ``software_zero`` / ``software_gain`` /
  ``software_offset``, never fed back to the controller), unplug is the hardware fault
  (``cable_break`` of the sensor's stream), the friction gain acts on the motor.  Where a
  campaign ran the in-sensor fault instead (``sensor_zero q`` ...), the report uses it and says
  so (:attr:`ThesisRow.alternatives`).
"""
from __future__ import annotations

from dataclasses import dataclass

from joint_fdi.evaluation.detection_tables import NONE, PEAK, STEADY
from joint_fdi.evaluation.fault_cases import PROTOTYPE_ROWS

Key = tuple[str, str]
#: thesis fault names of the general sensor faults (section 4.2.1), by our kind
_GENERAL = {'sensor_gain': 'amplification', 'sensor_offset': 'offset',
            'sensor_noise': 'noise gain', 'sensor_hold': 'hold', 'sensor_zero': 'shutdown'}
_POSITION = {'encoder_skip': 'skip increment', 'encoder_line_loss': 'loss of encoder line'}
_SENSOR_NAME = {'q': 'q', 'theta_m': 'theta_m', 'tau_j': 'tau_J', 'i1': 'any current sensor'}
_INVERTER = {'inverter_shutdown': 'inverter shutdown', 'switch_open': 'single open',
             'switch_closed': 'single closed', 'balanced_closed': 'balanced closed',
             'switch_short': 'single short', 'balanced_short': 'balanced short',
             'switch_idle': 'single idle'}
_BLDC = {'phase_break': 'break of phase', 'phase_short': 'phase-to-phase short'}
_MECH = {('gear_break', 'gear'): 'gear train break', ('link_blocked', 'link'): 'blocked link',
         ('motor_blocked', 'motor'): 'blocked motor', ('friction_gain', 'motor'): 'friction gain',
         ('torque_ripple', 'motor'): 'torque ripples'}


def _simulated() -> dict[Key, str]:
    """The faults of thesis section 4.2 (simulated in chapter 5), our key -> thesis name."""
    rows: dict[Key, str] = {}
    for s in ('q', 'theta_m', 'tau_j', 'i1'):
        for kind, name in _GENERAL.items():
            rows[(kind, s)] = f'{name} (sensor {_SENSOR_NAME[s]})'
    for s in ('q', 'theta_m'):
        for kind, name in _POSITION.items():
            rows[(kind, s)] = f'{name} (sensor {s})'
    rows.update({(k, '*'): f'inverter: {v}' for k, v in _INVERTER.items()})
    rows.update({(k, '*'): f'BLDC: {v}' for k, v in _BLDC.items()})
    rows.update(_MECH)
    return rows


#: the thesis's name of each fault, by our (kind, target): section 4.2 and Table 6.2
ROW_NAMES: dict[Key, str] = _simulated()
ROW_NAMES.update({key: label for label, key, *_ in PROTOTYPE_ROWS})
SIMULATED_KEYS = tuple(_simulated())


def _every(sensor: str) -> list[Key]:
    return [(k, sensor) for k in (*_GENERAL, *_POSITION)]


def _chapter5(columns: tuple[str, ...], detected: dict[str, list[Key]]
              ) -> dict[Key, dict[str, str]]:
    """Every simulated fault, ``✓`` in the columns that list it, ``-`` elsewhere."""
    out = {key: {c: NONE for c in columns} for key in SIMULATED_KEYS}
    for col, keys in detected.items():
        for key in keys:
            out[key][col] = STEADY
    return out


_T52_COLS = ('dq', 'dtheta_m', 'tau_J', 'i_line', 'sum i_line')
#: Table 5.2 "List of detected faults for the method of limit checking and sum of line
#: currents": dq: noise gain, amplification, offset, shutdown (sensor q); dtheta: the same of
#: theta_m; tau_J: blocked link; i_line: no reliable detection; sum i_line: noise gain,
#: amplification, offset, hold/shutdown (any current sensor)
THESIS_5_2: dict[Key, dict[str, str]] = _chapter5(_T52_COLS, {
    'dq': [(k, 'q') for k in ('sensor_noise', 'sensor_gain', 'sensor_offset', 'sensor_zero')],
    'dtheta_m': [(k, 'theta_m') for k in ('sensor_noise', 'sensor_gain', 'sensor_offset',
                                           'sensor_zero')],
    'tau_J': [('link_blocked', 'link')],
    'sum i_line': [(k, 'i1') for k in _GENERAL],
})

_T53_COLS = ('tau_m', 'tau_D', 'tau_f', 'tau_ext', 'q', 'i_line')
_SUDDEN_Q = [(k, 'q') for k in ('sensor_gain', 'sensor_offset', 'sensor_noise', 'sensor_zero')]
#: Table 5.3 "List of detected faults by observer methods": tau_m, tau_f: no reliable
#: detection; tau_D: every fault of theta_m and of q, blocked link, gear train break; tau_ext:
#: any sudden changes in position signal q, blocked link; q: every fault of q and of theta_m;
#: i_line: every fault of the current sensors, of the inverter and of the BLDC
THESIS_5_3: dict[Key, dict[str, str]] = _chapter5(_T53_COLS, {
    'tau_D': _every('theta_m') + _every('q') + [('link_blocked', 'link'), ('gear_break', 'gear')],
    'tau_ext': _SUDDEN_Q + [('link_blocked', 'link')],
    'q': _every('q') + _every('theta_m'),
    'i_line': [(k, 'i1') for k in _GENERAL] + [(k, '*') for k in (*_INVERTER, *_BLDC)],
})
#: cells whose mark rests on reading the thesis's wording (not a literal list entry)
INTERPRETED: dict[str, set[tuple[Key, str]]] = {
    '5.3': {(k, 'tau_ext') for k in _every('q')},
}

_MARK = {'X': STEADY, '*': PEAK, '-': NONE}


def _chapter6(position: int, columns: tuple[str, ...]) -> dict[Key, dict[str, str]]:
    """The marks in ``PROTOTYPE_ROWS``' field ``position`` (2 limits, 3 observers, 4 parity)."""
    return {row[1]: {c: _MARK[row[position][i]] for i, c in enumerate(columns)}
            for row in PROTOTYPE_ROWS}


_T63_COLS = ('dq', 'dtheta_m', 'tau_J', 'i_q')
_T64_COLS = ('tau_m', 'tau_f', 'tau_D', 'tau_ext', 'q')
_T65_COLS = ('no isolation', 'isolating q', 'isolating theta_m', 'isolating tau_J')
#: Table 6.3 "List of detected faults on the robotic joint prototype by limit checking"
THESIS_6_3: dict[Key, dict[str, str]] = _chapter6(2, _T63_COLS)
#: Table 6.4 "List of detected faults on the robotic joint prototype by observers"
THESIS_6_4: dict[Key, dict[str, str]] = _chapter6(3, _T64_COLS)
#: Table 6.5 "List of detected faults on the robotic joint prototype by parity equations"
THESIS_6_5: dict[Key, dict[str, str]] = _chapter6(4, _T65_COLS)

#: a campaign that ran the in-sensor fault instead of the prototype's software manipulation
ALTERNATIVES: dict[Key, tuple[Key, ...]] = {
    (f'software_{m}', s): ((f'sensor_{m}', s),)
    for m in ('zero', 'gain', 'offset') for s in ('q', 'theta_m', 'tau_j')}


@dataclass(frozen=True)
class ThesisTable:
    """One thesis table: which of our residuals stand for each of its columns, and its marks."""

    number: str                      # '5.2'
    title: str                       # the thesis's caption
    variant: str                     # our FDI variant it compares with: 'full' or 'prototype'
    columns: tuple[tuple[str, tuple[str, ...]], ...]   # (thesis column, our residuals)
    marks: dict                      # (kind, target) -> {column: mark}
    binary: bool                     # chapter 5: detected or not (no ✓* in the thesis)

    def thesis_mark(self, key: Key) -> dict[str, str] | None:
        """The thesis's marks of our fault ``key`` (a ``*`` target matches any), or None."""
        if key in self.marks:
            return self.marks[key]
        return self.marks.get((key[0], '*'))

    def residuals(self, column: str) -> tuple[str, ...]:
        """Our residuals that stand for a thesis column."""
        return dict(self.columns)[column]


TABLES: tuple[ThesisTable, ...] = (
    ThesisTable('5.2', 'List of detected faults for the method of limit checking and sum of '
                'line currents', 'full',
                (('dq', ('lim_dq',)), ('dtheta_m', ('lim_dtheta_m',)), ('tau_J', ('lim_tau_j',)),
                 ('i_line', ('lim_i1', 'lim_i2', 'lim_i3')), ('sum i_line', ('lim_i_sum',))),
                THESIS_5_2, True),
    ThesisTable('5.3', 'List of detected faults by observer methods', 'full',
                (('tau_m', ('obs_tau_m',)), ('tau_D', ('obs_tau_d',)), ('tau_f', ('obs_tau_f',)),
                 ('tau_ext', ('obs_tau_ext',)), ('q', ('obs_q',)),
                 ('i_line', ('obs_i1', 'obs_i2', 'obs_i3'))),
                THESIS_5_3, True),
    ThesisTable('6.3', 'List of detected faults on the robotic joint prototype by limit '
                'checking', 'prototype',
                (('dq', ('lim_dq',)), ('dtheta_m', ('lim_dtheta_m',)), ('tau_J', ('lim_tau_j',)),
                 ('i_q', ('lim_i_q',))), THESIS_6_3, False),
    ThesisTable('6.4', 'List of detected faults on the robotic joint prototype by observers',
                'prototype',
                (('tau_m', ('obs_tau_m',)), ('tau_f', ('obs_tau_f',)), ('tau_D', ('obs_tau_d',)),
                 ('tau_ext', ('obs_tau_ext',)), ('q', ('obs_q',))), THESIS_6_4, False),
    ThesisTable('6.5', 'List of detected faults on the robotic joint prototype by parity '
                'equations', 'prototype',
                (('no isolation', ('par_none',)), ('isolating q', ('par_iso_q',)),
                 ('isolating theta_m', ('par_iso_theta_m',)),
                 ('isolating tau_J', ('par_iso_tau_j',))), THESIS_6_5, False),
)


def row_name(key: Key) -> str:
    """The thesis's name of our fault ``key`` ('' if the thesis has none)."""
    return ROW_NAMES.get(key) or ROW_NAMES.get((key[0], '*'), '')


def compare(ours: str, thesis: str, binary: bool) -> str:
    """How our mark compares with the thesis's.

    ``'agree'``, ``'partial'`` (both detect, one steadily, one only a peak: chapter 6),
    ``'ours_detects'`` or ``'ours_misses'``.
    """
    o, t = ours in (STEADY, PEAK), thesis in (STEADY, PEAK)
    if o and t:
        return 'agree' if binary or ours == thesis else 'partial'
    if o == t:
        return 'agree'
    return 'ours_detects' if o else 'ours_misses'
