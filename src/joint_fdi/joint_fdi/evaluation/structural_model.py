"""The joint's diagnosis model as structure: which faults the variant's signals can detect at all.

A fault is *structurally detectable* with a set of known signals when one of the equations it
enters lies in the over-determined part ``M+`` of the model's Dulmage-Mendelsohn decomposition
(Blanke et al., "Diagnosis and Fault-Tolerant Control", ch. 5; Krysander, Aslund & Nyberg 2008):
only there do the known signals over-determine the unknowns, so only there can a residual exist
that the fault moves.  A fault whose equations all lie in the just-determined part changes
unknowns that no other equation pins -- every signal stays consistent with the model for *some*
value of them, whatever the fault's size.  The analysis is the Linkoping Fault Diagnosis
Toolbox's (``faultdiagnosistoolbox``: :class:`DiagnosisModel`, its ``dmperm.Mplus`` with mixed
causality, ``IsolabilityAnalysis``).

The model (:data:`EQUATIONS`, one entry per relation, the variables it contains) covers the
mechanics (motor and link balances, spring, damping, friction, gravity: thesis eqs. 4.5-4.12),
the motor in the dq frame (its torque, the voltage equations, the line currents of the delta),
the inverter (the dq voltage the duties and the bus apply), the bus, the drive's ADCs and its
i_q, the drive's torque and current controller, and every sensor.  The load and the friction
are *known within a tolerance* (the FDI's thresholds bound them), so they are no unknowns: the
link and motor balances are redundancy relations.

Which variables are known depends on the recording (:func:`known_signals`): with every signal
(the ``full`` variant) the duties, the command, the line currents and the bus are known; the
prototype's logs have q, theta_m, tau_J and the drive's i_q only.  Then the command is an
unknown that appears in the drive's controller alone, and every fault of the drive (inverter,
switches, bus, command, the bus-voltage ADC) lies in the just-determined part: *not detectable*
on those four signals, at any size.

Every catalogue kind acting in the plant or its sensors (:data:`joint_faults.catalogue.KINDS`,
``acts_in`` other than ``comm``) has a fault variable per target, entering the equations of
:func:`fault_equations`; the communication faults (``msg_*``, ``cable_break``) are outside this
model -- the communication checks see them whenever the stream is recorded.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
import contextlib
from dataclasses import dataclass
from functools import lru_cache
import io

#: every equation: name -> the variables it contains (unknowns and known signals alike; which
#: are known is the variant's).  Derivatives are separate variables tied by the differential
#: constraints in :data:`DERIVATIVES`.
EQUATIONS: dict[str, tuple[str, ...]] = {
    # mechanics (thesis 4.5-4.12), first order: angle, velocity, acceleration
    'motor_velocity': ('dthm', 'wm'),
    'motor_balance': ('dwm', 'taum', 'tauj', 'taud', 'tauf'),
    'motor_friction': ('tauf', 'wm'),
    'spring': ('tauj', 'thm', 'q'),
    'damping': ('taud', 'wm', 'wq'),
    'link_velocity': ('dq', 'wq'),
    'link_balance': ('dwq', 'tauj', 'taud', 'taug', 'taufl'),
    'gravity': ('taug', 'q'),
    'link_friction': ('taufl', 'wq'),
    # the motor: surface magnets, torque from the q current and the rotor angle (cogging);
    # the delta's voltage equations in the dq frame; the line currents the windings draw
    'motor_torque': ('taum', 'iq', 'thm'),
    'voltage_d': ('did', 'id', 'iq', 'vd', 'wm'),
    'voltage_q': ('diq', 'iq', 'id', 'vq', 'wm'),
    'line_1': ('i1', 'id', 'iq', 'thm'),
    'line_2': ('i2', 'id', 'iq', 'thm'),
    'line_3': ('i3', 'id', 'iq', 'thm'),
    # inverter and bus: the dq voltage the duties apply from the bus
    'inverter_d': ('vd', 'duty_a', 'duty_b', 'duty_c', 'udc', 'thm'),
    'inverter_q': ('vq', 'duty_a', 'duty_b', 'duty_c', 'udc', 'thm'),
    'bus': ('udc',),
    # what a current reading holds beyond the line current the windings draw: its ADC's error
    # e and a current s leaving the delta at that terminal, between the sensor and the motor
    # (both zero when healthy).  They enter every relation as their sum x: y_i = i_line + x --
    # a side current and an ADC offset on that line are the same to every signal
    'adc_1': ('e1',),
    'adc_2': ('e2',),
    'adc_3': ('e3',),
    'adc_u': ('eu',),
    'terminal_a': ('s_a',),
    'terminal_b': ('s_b',),
    'terminal_c': ('s_c',),
    'excess_1': ('x1', 'e1', 's_a'),
    'excess_2': ('x2', 'e2', 's_b'),
    'excess_3': ('x3', 'e3', 's_c'),
    'reading_i1': ('y_i1', 'i1', 'x1'),
    'reading_i2': ('y_i2', 'i2', 'x2'),
    'reading_i3': ('y_i3', 'i3', 'x3'),
    'reading_u_dc': ('y_udc', 'udc', 'eu'),
    # the drive's i_q: the Park transform of its readings with its encoder's angle, i.e. the
    # windings' i_q (the d current drops out) plus the transformed excesses
    'drive_iq': ('y_iq', 'iq', 'x1', 'x2', 'x3', 'y_thm', 'thm'),
    # the drive's torque control as the FDI models it: the commanded torque sets the current
    # reference, the closed current loop makes its i_q follow it (the loop's internals are the
    # drive's: duties follow from them, measured in the full variant)
    'command': ('iqref', 'tau_m_des'),
    'current_control': ('y_iq', 'iqref'),
    # the sensors as the FDI reads them
    'sensor_q': ('y_q', 'q'),
    'sensor_theta_m': ('y_thm', 'thm'),
    'sensor_tau_j': ('y_tj', 'tauj'),
}
#: differential constraints (derivative, variable)
DERIVATIVES = (('dthm', 'thm'), ('dwm', 'wm'), ('dq', 'q'), ('dwq', 'wq'), ('did', 'id'),
               ('diq', 'iq'))
#: the FDI inputs (joint_fdi.core.signals.INPUT_NAMES) as model variables
SIGNAL_OF_INPUT = {'q': 'y_q', 'theta_m': 'y_thm', 'tau_j': 'y_tj', 'i1': 'y_i1', 'i2': 'y_i2',
                   'i3': 'y_i3', 'i_q': 'y_iq', 'u_dc': 'y_udc', 'duty_a': 'duty_a',
                   'duty_b': 'duty_b', 'duty_c': 'duty_c', 'tau_m_des': 'tau_m_des'}
SIGNALS = tuple(SIGNAL_OF_INPUT.values())

_SENSOR_EQ = {'q': 'sensor_q', 'theta_m': 'sensor_theta_m', 'tau_j': 'sensor_tau_j',
              'i1': 'adc_1', 'i2': 'adc_2', 'i3': 'adc_3', 'u_dc': 'adc_u'}
#: a software fault corrupts the value the FDI reads: the sensor's equation, or the drive's i_q
_SOFTWARE_EQ = {'q': 'sensor_q', 'theta_m': 'sensor_theta_m', 'tau_j': 'sensor_tau_j',
                'i_q': 'drive_iq'}
_TERMINAL = {'a': 'terminal_a', 'b': 'terminal_b', 'c': 'terminal_c'}
_WINDING = ('motor_torque', 'voltage_d', 'voltage_q')
_INVERTER = ('inverter_d', 'inverter_q')
#: per catalogue group: the equations a fault of that group enters (by target where it matters)
_BY_KIND = {
    'inverter_shutdown': _INVERTER, 'switch_open': _INVERTER, 'switch_closed': _INVERTER,
    'switch_short': _INVERTER, 'switch_idle': _INVERTER, 'balanced_closed': _INVERTER,
    'balanced_short': _INVERTER,
    # an open, shorted or partly shorted winding breaks the delta's symmetry: the voltage
    # equations and the torque the line currents give
    'phase_break': _WINDING, 'phase_short': _WINDING, 'winding_short': _WINDING,
    'gear_break': ('spring',), 'ratcheting': ('spring',),
    'link_blocked': ('link_balance',), 'motor_blocked': ('motor_balance',),
    'torque_ripple': ('motor_torque',), 'bearing_wear': ('motor_friction',),
    'bus_noise': ('bus',), 'bus_drop': ('bus',), 'bus_shutdown': ('bus',),
    'command_late': ('command',), 'command_missing': ('command',),
}


class StructuralModelError(ValueError):
    """A fault or variant the structural model does not know."""


def fault_equations(kind: str, target: str) -> tuple[str, ...] | None:
    """The equations the catalogue fault ``kind`` on ``target`` enters (None: a comm fault).

    Sensor, ADC and position faults enter their sensor's equation (a line-current ADC the
    drive's i_q is computed from, so both the published reading and the drive's i_q carry
    it); a side current leaves the delta at one terminal (that line current); the friction
    gain the friction of its side.
    """
    from joint_faults.catalogue import KINDS
    from joint_fdi.evaluation.fault_cases import SOFTWARE_KINDS, SOFTWARE_TARGETS
    if kind in SOFTWARE_KINDS:
        if target not in SOFTWARE_TARGETS:
            raise StructuralModelError(f'software fault {kind!r} has no target {target!r} '
                                       f'(targets: {", ".join(SOFTWARE_TARGETS)})')
        return (_SOFTWARE_EQ[target],)
    k = KINDS.get(kind)
    if k is None:
        raise StructuralModelError(f'unknown fault kind {kind!r}')
    if target not in k.targets:
        raise StructuralModelError(f'fault kind {kind!r} has no target {target!r} '
                                   f'(targets: {", ".join(k.targets)})')
    if k.acts_in == 'comm':
        return None
    if kind in _BY_KIND:
        return _BY_KIND[kind]
    if kind == 'side_current':
        return (_TERMINAL[target],)
    if kind == 'friction_gain':
        return ('motor_friction',) if target == 'motor' else ('link_friction',)
    if target in _SENSOR_EQ:
        return (_SENSOR_EQ[target],)
    raise StructuralModelError(f'fault kind {kind!r} on {target!r} has no equation in the '
                               'structural model')


def catalogue_faults() -> tuple[tuple[str, str], ...]:
    """Every (kind, target) that acts in the plant, its sensors or the values the FDI reads.

    The catalogue's kinds (:data:`joint_faults.catalogue.KINDS`) but the communication ones,
    and the software faults of the evaluation
    (:data:`joint_fdi.evaluation.fault_cases.SOFTWARE_KINDS`).
    """
    from joint_faults.catalogue import KINDS
    from joint_fdi.evaluation.fault_cases import SOFTWARE_KINDS, SOFTWARE_TARGETS
    return tuple((k.name, t) for k in KINDS.values() if k.acts_in != 'comm'
                 for t in k.targets) + tuple((k, t) for k in SOFTWARE_KINDS
                                             for t in SOFTWARE_TARGETS)


def fault_name(kind: str, target: str) -> str:
    return f'f_{kind}_{target}'


def known_signals(inputs: Iterable[str] | None) -> tuple[str, ...]:
    """The model's known variables for a recording with FDI ``inputs`` (None: every input)."""
    names = list(SIGNAL_OF_INPUT) if inputs is None else list(inputs)
    bad = [n for n in names if n not in SIGNAL_OF_INPUT]
    if bad:
        raise StructuralModelError(f'unknown FDI input {bad[0]!r} (known: '
                                   f'{", ".join(SIGNAL_OF_INPUT)})')
    return tuple(SIGNAL_OF_INPUT[n] for n in names)


@dataclass(frozen=True)
class Structure:
    """The analysed model of one signal set."""

    known: tuple[str, ...]
    faults: tuple[tuple[str, str], ...]
    #: per fault (kind, target): detectable (one of its equations in M+)
    detectable: dict
    #: the equations of the over-determined part
    over_determined: tuple[str, ...]
    #: number of MSO sets (minimal testable subsystems; None when not computed)
    n_mso: int | None
    #: the toolbox's isolability matrix: ``isolable[i][j]`` is 1 where fault i can *not* be
    #: isolated from fault j (the diagonal is 1; None when not computed: one decomposition per
    #: fault, seconds)
    isolable: tuple | None

    def undetectable(self) -> tuple[tuple[str, str], ...]:
        return tuple(f for f in self.faults if not self.detectable[f])


def added_sensor(variable: str) -> tuple[str, str, str]:
    """``(equation, reading, fault)`` names of a sensor added on model variable ``variable``."""
    return f'sensor_added_{variable}', f'y_added_{variable}', f'f_sensor_added_{variable}'


def diagnosis_model(known: Sequence[str], faults: Sequence[tuple[str, str]] | None = None,
                    added: Sequence[str] = ()):
    """The toolbox's :class:`DiagnosisModel` of the joint with ``known`` signals.

    ``added``: model variables measured by sensors the joint does not have (sensor placement):
    each adds a reading, its equation and a fault of its own (a new sensor can fail too).
    """
    import faultdiagnosistoolbox as fdt
    faults = catalogue_faults() if faults is None else tuple(faults)
    all_vars = {v for vs in EQUATIONS.values() for v in vs} | {v for d in DERIVATIVES for v in d}
    bad = [v for v in added if v not in all_vars or v in SIGNALS]
    if bad:
        raise StructuralModelError(f'cannot add a sensor on {bad[0]!r}: not an unknown of the '
                                   'model')
    known = tuple(known) + tuple(added_sensor(v)[1] for v in added)
    equations = dict(EQUATIONS)
    equations.update({added_sensor(v)[0]: (added_sensor(v)[1], v) for v in added})
    eqs = list(equations)
    per_eq: dict[str, list[str]] = {e: [] for e in eqs}
    for kind, target in faults:
        for e in fault_equations(kind, target) or ():
            per_eq[e].append(fault_name(kind, target))
    for v in added:
        per_eq[added_sensor(v)[0]].append(added_sensor(v)[2])
    variables = sorted({v for vs in equations.values() for v in vs}
                       | {v for d in DERIVATIVES for v in d})
    unknown = [v for v in variables if v not in known]
    rels = [list(equations[e]) + per_eq[e] for e in eqs]
    rels += [fdt.DiffConstraint(d, x) for d, x in DERIVATIVES]
    f_names = [fault_name(k, t) for k, t in faults if fault_equations(k, t)]
    f_names += [added_sensor(v)[2] for v in added]
    z = [v for v in variables if v in known]
    with contextlib.redirect_stdout(io.StringIO()):     # the toolbox prints its checks
        model = fdt.DiagnosisModel({'type': 'VarStruc', 'x': unknown, 'f': f_names, 'z': z,
                                    'rels': rels}, name='flexible joint')
    return model, eqs + [
        f'{d} = d/dt {x}' for d, x in DERIVATIVES]


@lru_cache(maxsize=64)
def analyse(known: tuple[str, ...], with_mso: bool = False,
            with_isolability: bool = False, added: tuple[str, ...] = ()) -> Structure:
    """Structural detectability (optionally isolability, MSO count) of the faults, ``known``.

    ``added``: sensors added on these model variables (:func:`diagnosis_model`); their own
    faults are in the isolability matrix after the catalogue's (rows and columns), not in
    :attr:`Structure.faults`.
    """
    from faultdiagnosistoolbox import dmperm
    import numpy as np
    faults = tuple(f for f in catalogue_faults() if fault_equations(*f))
    model, eq_names = diagnosis_model(known, faults, added)
    plus = set(int(i) for i in dmperm.Mplus(model.X, causality='mixed'))
    col = {name: j for j, name in enumerate(model.f)}
    det = {}
    for f in faults:
        rows = np.flatnonzero(model.F[:, col[fault_name(*f)]])
        det[f] = bool(any(int(r) in plus for r in rows))
    im = model.IsolabilityAnalysis() if with_isolability else None
    n_mso = len(model.MSO()) if with_mso else None
    return Structure(known=known, faults=faults, detectable=det,
                     over_determined=tuple(eq_names[i] for i in sorted(plus)), n_mso=n_mso,
                     isolable=None if im is None else tuple(tuple(int(x) for x in row)
                                                            for row in im))


def detectable(kind: str, target: str, inputs: Iterable[str] | None) -> bool | None:
    """Whether ``kind`` on ``target`` is structurally detectable with the FDI ``inputs``.

    None for a communication fault (outside the model: the communication checks see it
    when its stream is recorded).
    """
    if fault_equations(kind, target) is None:
        return None
    return analyse(tuple(sorted(known_signals(inputs)))).detectable[(kind, target)]


def redundancy(known: Sequence[str]) -> int:
    """Structural redundancy of the over-determined part (equations minus unknowns)."""
    model, _ = diagnosis_model(tuple(known))
    return int(model.Redundancy())
