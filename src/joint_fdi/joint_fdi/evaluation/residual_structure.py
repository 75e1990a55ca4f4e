"""Which relations of the joint's diagnosis model each FDI residual tests, and what they isolate.

Every model-based residual of the FDI (:data:`joint_fdi.core.signals.RESIDUALS`) evaluates a set
of equations of the structural model (:data:`joint_fdi.evaluation.structural_model.EQUATIONS`):
the parity equation with q replaced (5.46) uses the motor balance, the spring and the torque
reading but not the link encoder, and so on (:func:`residual_equations`).  With those sets the
Linkoping Fault Diagnosis Toolbox gives

- each residual's structural redundancy (a test needs at least 1: its equations over-determine
  their unknowns) and the MSO sets it contains (the minimal tests it realizes);
- the fault signature matrix of the FDI (``DiagnosisModel.FSM``: a residual is moved by a
  fault that enters one of its equations) and the isolability it gives
  (``IsolabilityAnalysisFSM``), per component as :mod:`joint_fdi.evaluation.isolability` does
  for the model itself;
- the gap: the component pairs the model can tell apart and the FDI's residuals cannot
  (a test is missing), and the faults the model can detect and no residual is moved by.

The CUSUM / GLR statistics test what their base residual tests; the limit checks (an envelope,
no relation), the damping-torque estimate ``obs_tau_d`` (a bound on an estimate: redundancy 0)
and the signal-based checks (a reading's own noise and jumps) are no model tests and are left
out.  :data:`MISSING_TESTS` names, for each gap, the relation of the model that would close
it.  Structure is necessary, not sufficient: a residual that structurally sees a fault can
still miss it below its threshold (the spring relation ``obs_q`` carries the
unmodelled hysteresis band of the gear in its threshold, so a torque-sensor offset inside that
band is seen only by the link balance, which a load moves as well).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from joint_fdi.evaluation import structural_model as sm
from joint_fdi.evaluation.isolability import VARIANT_INPUTS, _classes, isolability
from joint_fdi.evaluation.report.scenario_summary import expected_component

_READ = ('reading_i1', 'reading_i2', 'reading_i3', 'excess_1', 'excess_2', 'excess_3', 'adc_1',
         'adc_2', 'adc_3', 'terminal_a', 'terminal_b', 'terminal_c')
#: the motor's q current from the line currents (the delta and the rotor angle of theta_m)
_CUR_LINE = _READ + ('line_1', 'line_2', 'line_3', 'sensor_theta_m')
#: ... or from the drive's i_q (the Park transform of its own readings)
_CUR_IQ = ('drive_iq', 'excess_1', 'excess_2', 'excess_3', 'adc_1', 'adc_2', 'adc_3',
           'terminal_a', 'terminal_b', 'terminal_c', 'sensor_theta_m')
_MOTOR_KIN = ('sensor_theta_m', 'motor_velocity')
_LINK_KIN = ('sensor_q', 'link_velocity')
_SPRING = ('sensor_q', 'sensor_theta_m', 'sensor_tau_j', 'spring')
#: the motor-side balance with every measured signal (5.37): torque from the current, inertia,
#: friction, damping, the measured joint torque
_MOTOR_BAL = ('motor_torque', 'motor_balance', 'motor_friction', 'damping', 'sensor_tau_j',
              *_MOTOR_KIN, *_LINK_KIN)
#: the link-side balance (5.22, the momentum observer): tau_J + tau_D - M ddq - tau_g - tau_fl
_LINK_BAL = ('link_balance', 'gravity', 'link_friction', 'damping', 'sensor_tau_j', *_LINK_KIN,
             *_MOTOR_KIN)


#: (component a, component b) the model tells apart and the FDI's residuals do not -> the test
#: the model has for it (one relation of its MSO sets that no residual evaluates)
_LINK_Q = ('the link-side balance with q replaced by theta_m/N - tau_J/K (gravity and damping '
           'from q^ too): link friction and a load move it, the link encoder does not')
_LINK_THM = ('the link-side balance with theta_m replaced by N (q + tau_J/K) (the damping from '
             'dq and dtau_J/dt): link friction and a load move it, the motor encoder does not')
_LINK_TJ = ('the link-side balance with tau_J replaced by the spring K (theta_m/N - q) and its '
            'hysteresis: a load moves it, a torque-sensor fault does not -- the relation the '
            'issue names; its threshold carries the hysteresis band unless the FDI models it')
_DRIVE_IQ = ("the drive's i_q against the Park transform of the line currents: the drive's own "
             'current reading moves it, a late or lost command does not')
_CMD_ANGLE = ('obs_tau_cmd with the Park angle from N (q + tau_J/K) instead of theta_m: the '
              'command path and the current readings move it, the motor encoder does not')
_OBS_ANGLE = ('the line-current observer with the rotor angle from N (q + tau_J/K): the '
              'inverter and the windings move it, the motor encoder does not')
MISSING_TESTS = {
    'full': {
        ('mechanics', 'link_encoder'): _LINK_Q,
        ('mechanics', 'motor_encoder'): _LINK_THM,
        ('mechanics', 'torque_sensor'): _LINK_TJ,
        ('inverter_motor', 'motor_encoder'): _OBS_ANGLE,
        ('command', 'current_sensor'): _DRIVE_IQ,
        ('current_sensor', 'command'): _DRIVE_IQ,
        ('command', 'motor_encoder'): _CMD_ANGLE,
        ('current_sensor', 'motor_encoder'): _CMD_ANGLE,
    },
    'prototype': {
        ('mechanics', 'link_encoder'): _LINK_Q,
        ('mechanics', 'motor_encoder'): _LINK_THM,
        ('mechanics', 'torque_sensor'): _LINK_TJ,
    },
}


def _without(eqs: Sequence[str], *drop: str) -> tuple[str, ...]:
    return tuple(e for e in eqs if e not in drop)


def residual_equations(current: str = 'line') -> dict[str, tuple[str, ...]]:
    """Per model-based base residual: the structural model's equations it evaluates.

    ``current``: where the motor current comes from (``'line'``: the line currents, ``'iq'``:
    the drive's i_q; :attr:`joint_fdi.core.signals.Availability.current`).
    """
    cur = _CUR_LINE if current == 'line' else _CUR_IQ
    bal = cur + _MOTOR_BAL
    observer = ('inverter_d', 'inverter_q', 'voltage_d', 'voltage_q', 'line_1', 'line_2',
                'line_3', *_READ, 'reading_u_dc', 'adc_u', *_MOTOR_KIN)
    out = {
        'lim_i_sum': _READ + ('line_1', 'line_2', 'line_3', 'sensor_theta_m'),
        'lim_u_dc': ('reading_u_dc', 'adc_u', 'bus'),
        'est_k': _SPRING, 'est_n': _SPRING, 'est_k_rls': _SPRING, 'est_n_rls': _SPRING,
        'obs_q': _SPRING,
        'obs_tau_m': cur + ('motor_torque', 'motor_balance', 'motor_friction', 'damping',
                            'sensor_tau_j', *_MOTOR_KIN, *_LINK_KIN),
        'obs_tau_f': bal,
        'obs_tau_ext': _LINK_BAL, 'obs_momentum': _LINK_BAL, 'chg_obs_momentum': _LINK_BAL,
        # the drive's torque from its measured currents against the command: the readings'
        # Park transform is the drive's i_q, which its loop makes follow the reference
        'obs_tau_cmd': ('reading_i1', 'reading_i2', 'reading_i3', 'line_1', 'line_2', 'line_3',
                        'drive_iq', 'current_control', 'command', 'sensor_theta_m')
        if current == 'line' else ('drive_iq', 'excess_1', 'excess_2', 'excess_3',
                                   'current_control', 'command', 'sensor_theta_m'),
        'obs_i1': observer, 'obs_i2': observer, 'obs_i3': observer,
        # the bus fit: the observer on the reading against the one on the bus's reference (its
        # level before): the part of the reading's deviation the currents do not show tests
        # the reading; the part they confirm tests the bus -- the observer on the bus model
        # instead of the reading, which a real bus change and the inverter move, a reading
        # error does not
        'est_u_dc': observer,
        'est_u_bus': _without(observer, 'reading_u_dc', 'adc_u') + ('bus',),
        'par_none': bal,
        'par_iso_q': _without(bal, 'sensor_q') + ('spring',),
        'par_iso_theta_m': _without(bal, 'sensor_theta_m') + ('spring',),
        'par_iso_tau_j': _without(bal, 'sensor_tau_j') + ('spring',),
        'spec_pos_amp': bal, 'spec_dir_amp': bal,
    }
    for k, line in enumerate(('1', '2', '3')):
        # i_k replaced by minus the other two: the delta's sum instead of its own reading
        own = (f'reading_i{line}', f'excess_{line}', f'adc_{line}', f'terminal_{"abc"[k]}')
        out[f'par_iso_i{line}'] = _without(_CUR_LINE + _MOTOR_BAL, *own)
    return out


@dataclass(frozen=True)
class ResidualStructure:
    """The FDI's residuals against the model, for one variant's signals."""

    variant: str
    residuals: tuple[str, ...]              # the model-based residuals that run
    redundancy: tuple[int, ...]             # per residual: structural redundancy of its set
    n_mso: tuple[int, ...]                  # per residual: MSO sets it contains
    #: per residual: the (kind, target) faults that move it
    sensitive: tuple[tuple[tuple[str, str], ...], ...]
    components: tuple[str, ...]
    #: ``not_isolable[a][b]`` by the FDI's residuals (as Isolability.not_isolable)
    not_isolable: tuple[tuple[bool, ...], ...]
    classes: tuple[tuple[str, ...], ...]
    #: faults the model detects that no residual is moved by
    unseen: tuple[tuple[str, str], ...]
    #: (a, b): the model tells a from b, the residuals do not
    missing: tuple[tuple[str, str], ...]

    def ambiguity(self, component: str) -> tuple[str, ...]:
        row = self.not_isolable[self.components.index(component)]
        return tuple(c for c, x in zip(self.components, row) if x)


def _groups(variant: str) -> tuple[str, ...]:
    from joint_fdi.evaluation.isolability import variant_groups
    return variant_groups(variant)


@lru_cache(maxsize=8)
def residual_structure(variant: str) -> ResidualStructure:
    """The FDI's residual structure with ``variant``'s signals (toolbox analysis, seconds)."""
    from joint_fdi.core.signals import availability
    if variant not in VARIANT_INPUTS:
        raise ValueError(f'unknown variant {variant!r} (known: {", ".join(VARIANT_INPUTS)})')
    av = availability(_groups(variant))
    eqs = residual_equations(av.current)
    names = tuple(n for n in eqs if n in av.enabled)
    inputs = VARIANT_INPUTS[variant]
    known = tuple(sorted(sm.known_signals(None if inputs is None else sorted(inputs))))
    faults = tuple(f for f in sm.catalogue_faults() if sm.fault_equations(*f))
    model, eq_names = sm.diagnosis_model(known, faults)
    index = {n: i for i, n in enumerate(eq_names)}
    sets = []
    for n in names:
        rows = [index[e] for e in eqs[n]]
        used = {v for e in eqs[n] for v in sm.EQUATIONS[e]}
        rows += [index[f'{d} = d/dt {x}'] for d, x in sm.DERIVATIVES if d in used and x in used]
        sets.append(np.array(sorted(rows)))
    red = tuple(int(model.Redundancy(s)) for s in sets)
    msos = [set(int(i) for i in m) for m in model.MSO()]
    n_mso = tuple(sum(1 for m in msos if m <= set(s.tolist())) for s in sets)
    fsm = np.asarray(model.FSM(sets), dtype=bool)            # residual x fault
    col = {name: j for j, name in enumerate(model.f)}
    fcols = [col[sm.fault_name(*f)] for f in faults]
    sig = fsm[:, fcols]
    sensitive = tuple(tuple(f for f, x in zip(faults, sig[i]) if x) for i in range(len(names)))
    base = isolability(variant)
    det_model = {f for f in faults if f not in set(base.undetectable)}
    seen = sig.any(axis=0)
    unseen = tuple(f for f, s in zip(faults, seen) if f in det_model and not s)
    comp_of = {f: expected_component(*f) for f in faults}
    comps = base.components
    members = {c: [j for j, f in enumerate(faults) if comp_of[f] == c and seen[j]]
               for c in comps}

    def confused(i: int, j: int) -> bool:
        # no residual moved by fault i stays quiet for fault j
        return not np.any(sig[:, i] & ~sig[:, j])

    mat = tuple(tuple(any(confused(i, j) for i in members[a] for j in members[b])
                      if members[a] and members[b] else a == b for b in comps) for a in comps)
    missing = tuple((a, b) for ai, a in enumerate(comps) for bi, b in enumerate(comps)
                    if a != b and mat[ai][bi] and not base.not_isolable[ai][bi])
    return ResidualStructure(variant, names, red, n_mso, sensitive, comps, mat,
                             _classes(comps, mat), unseen, missing)


def markdown(variants: Sequence[str] = tuple(VARIANT_INPUTS)) -> list[str]:
    """The report's section: each residual's test, and the isolability the residuals reach."""
    lines = ['## What the FDI\'s residuals test', '',
             'Each model-based residual evaluates a set of the diagnosis model\'s equations '
             '(`evaluation/residual_structure.py`); the toolbox gives its redundancy, the MSO '
             'sets it contains, the faults that move it, and the isolability of the residual '
             'set, compared with what the model allows.', '']
    for v in variants:
        rs = residual_structure(v)
        lines += [f'### {v}', '', '| residual | redundancy | MSO sets | faults that move it |',
                  '|---|---|---|---|']
        for n, r, m, s in zip(rs.residuals, rs.redundancy, rs.n_mso, rs.sensitive):
            comps = sorted({expected_component(*f) for f in s})
            lines.append(f'| {n} | {r} | {m} | {len(s)} ({", ".join(comps)}) |')
        lines += ['', 'Component pairs the model tells apart and the residuals do not, and the '
                  'test that would tell them apart:', '']
        tests = MISSING_TESTS.get(v, {})
        lines += [f'- {a} from {b}: {tests.get((a, b), "(no test named yet)")}'
                  for a, b in rs.missing] or ['- none']
        lines += ['', 'Faults the model detects that no residual is moved by: '
                  + (', '.join(f'{k}:{t}' for k, t in rs.unseen) or 'none') + '.', '']
    return lines
