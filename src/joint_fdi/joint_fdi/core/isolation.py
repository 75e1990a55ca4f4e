"""Fault isolation: which component the flags point to (thesis ch. 5.4 and the outlook 7.2).

The rules follow the structure of the residuals:

- the line currents must sum to zero (5.7): a sum flag with exactly one line-current observer
  residual (5.36) flagged, or exactly one of the current-isolating parity equations (5.43) quiet,
  points to that current sensor; all three observer residuals flagged point to the motor /
  inverter (a current that leaves the delta);
- the output observer q^ (5.24) ties q, theta_m and tau_J together; the parity equations with
  one of them replaced by its analytical redundancy (5.46, 5.49, 5.54) tell which: the one that
  stays quiet while the others flag is the suspect (the idea of 5.4); q^ alone (a slow fault)
  cannot tell the three apart (nor the spring from them): the verdict is then the class and
  the mechanics, or the specific sensor isolated earlier from the onset's transient; a fast
  motion that q^ confirms is not a sensor fault;
- line-current observer residuals (several) without a sum flag, or the drive not delivering the
  commanded torque, point to the inverter / motor;
- the parity equations or tau_ext flagged with consistent sensors point to the mechanics
  (friction, blocked link or motor, collision, gear).

- beyond the thesis (signal-based, 2.2.1): while no model residual flags, a torque reading
  whose own noise level left its band (``sig_noise_tau_j``: extra noise, or a frozen value) or
  that jumped (``sig_jump_tau_j``) names the torque sensor (a spring's torque cannot jump).
  U_dc's checks go with its band check, against the line-current observer.  With model
  residuals flagging the signal checks are left to the model rules: a drive or an encoder
  fault makes the joint itself vibrate, and the torque sensor then rightly measures it;
  where the motor-side balance ``par_none`` does not run, nothing exonerates the joint and
  the verdict is ``torque_sensor|mechanics`` (:class:`Isolator`);
- beyond the thesis (chapter 4's power source and command path): the bus reading off (its
  band ``lim_u_dc``, its noise or jump checks, or the bus fit): the bus fit tells which -- the
  line currents show none of the reading's deviation from its reference (``est_u_dc``): the
  bus-voltage sensor; they confirm it (``est_u_bus``): the power source; neither or both
  resolved, the line-current observer on the *measured* U_dc failing still points to the
  sensor, else both stay in the set; the drive not delivering the commanded torque while the
  currents agree with the switching states (observer quiet) points to the command path (a late
  or lost command), while the observer failing points to the inverter / motor.

Each residual watched by the change detection counts as flagged when its CUSUM or GLR
statistic is (a slow fault the fixed threshold misses is isolated by the same rules).

A signal stream that is missing (dropped, late, silent, NaN) comes first: the verdict is then
``comm:<group>`` -- the residuals that need it are not evaluated, and what the others flag may
be the controller reacting to the missing signal (e.g. a silent motor encoder makes the link
move).  The verdict is held for ``hold_s`` after the last flag or gap (a fault that flags
intermittently stays isolated).  The rules use the flags and the validity; two of them also
read the line-current observer's residual values (which line carries the current sum,
:data:`SUM_LINE_SHARE`; a residual no rotor-angle error could make at the motor's speed,
:mod:`joint_fdi.core.angle_bound`).  Live and offline verdicts are identical.

**Verdicts are sets** (issue 14): a verdict names the smallest set of components consistent
with the flags, most suspected first, joined by ``|`` (``'power_source|bus_voltage_sensor'``);
:func:`members` reads one.  Two things widen a rule's answer:

- *the evidence*: where a rule tells two components apart only by a residual staying quiet
  that is less sensitive to one of them than the residual that flagged (the line-current
  observer to a bus-voltage reading, the motor-side balance to a torque-sensor offset), the
  other stays in the set, ranked after;
- *the FDI's own tests*: where the structural model tells two components apart but no residual
  of the FDI realizes the test (``evaluation.residual_structure.MISSING_TESTS``), a rule whose
  pattern both produce names both: q^ without a parity pattern (:data:`POSITION_OR_SPRING`),
  only the relations through the spring (:data:`SPRING_ONLY`), only the link-side balance
  (:data:`LINK_SIDE`: its damping, inertia and torque terms come from q, theta_m and tau_J),
  and an encoder's parity pattern while the joint torque jumps or leaves its range (the gear:
  a ratchet over a tooth shifts theta_m/N against q as an encoder offset does);
- *the history* narrows some of these sets again (:class:`Isolator`): only the spring
  relation failing while, since the flags began, the joint torque has neither jolted nor
  shaken nor the link-side balance failed is not the gear (a gear that shifts theta_m/N
  against q loads the spring) nor, where the motor current is the line currents' Park
  transform at theta_m's angle, the motor encoder (its error would be N times q's, and turn
  the current by p N times that): the link encoder; and the order spectra flagging alone
  within ``spectral_window_s`` after a reading whose spike reaches them whole (theta_m, a
  line current) was isolated are that reading's (its spike is still in their window); and
  what the run of flags so far exonerates leaves every set of the run (one fault explains
  them all): a reading no control loop of the joint uses (``model.control_reads_*``) once a
  residual that cannot depend on it flagged, both encoders once the link-side balance alone
  flagged for :data:`LINK_SIDE_S` or the torque reading jumped, everything but the three
  readings once the link-side balance and then the spring relation's estimators failed with
  every position test and the drive's quiet (a load or link friction leaves the spring
  relation, a spring or gear fault the link-side balance: the component-level structure lumps
  both into the mechanics, one fault variable cannot break both), and the balanced error
  sources (theta_m's angle, the bus reading) once two line currents were off for
  :data:`UNBALANCED_S` with the third never (:meth:`Isolator._exonerate`,
  :meth:`Isolator._unbalanced`); two evidence sets of the rules in a row narrow to what they
  share, each with what the structure adds to its line sensors (:meth:`Isolator._evidence`:
  one line, then the other line of a broken phase, is the drive or the encoder; one line,
  then q^ without a parity pattern, the motor encoder);
- *the structure*: a component the structural model of the joint cannot tell apart from
  another with the run's signals is never named alone -- each member brings its ambiguity set
  (:class:`AmbiguityTable`, ``config/fdi_isolability.yaml``, generated by ``fdi_isolability
  --config`` with the Linkoping Fault Diagnosis Toolbox and checked against it by a test).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
import math

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.angle_bound import FLOOR_A as ANGLE_FLOOR_A
from joint_fdi.core.signals import (
    CHANGE_BASE_INDEX, GROUP_NAMES, NOISE_RESIDUALS, R_CUSUM0, R_GLR0, RESIDUAL_INDEX, RESIDUALS,
    Availability, residual_groups,
)

COMPONENTS = ('link_encoder', 'motor_encoder', 'torque_sensor', 'current_sensor_1',
              'current_sensor_2', 'current_sensor_3', 'bus_voltage_sensor', 'inverter_motor',
              'power_source', 'command', 'mechanics', 'position_torque_sensors',
              'unknown') + tuple(f'comm:{g}' for g in GROUP_NAMES)
HOLD_S = 0.5
#: the separator of a verdict's members (most suspected first)
SEP = '|'
#: class names a verdict may use for a fixed set of members (in rank order)
_CLASS_MEMBERS = {'position_torque_sensors': ('link_encoder', 'motor_encoder', 'torque_sensor')}
#: verdicts that name a class of components; a held verdict inside the class is kept (the
#: specific one was isolated from a more telling pattern, e.g. the transient at the onset)
GENERIC = {**{k: set(v) for k, v in _CLASS_MEMBERS.items()}, 'unknown': set(COMPONENTS)}
#: a sensor fault makes the controller and the filters of the model residuals ring; while a
#: sensor verdict is held, the drive / mechanics patterns that follow are its consequence
SENSORS = {'link_encoder', 'motor_encoder', 'torque_sensor', 'current_sensor_1',
           'current_sensor_2', 'current_sensor_3', 'bus_voltage_sensor'}
#: only the relations through the spring fail -- the parity equation with tau_J replaced by
#: K (theta_m/N - q) (q^ too, or not: its threshold carries the gear's hysteresis band), and
#: tau_J does not enter it: not the torque sensor.  A position reading that the motor-side
#: balances do not resolve, or the spring or gear itself (a gear break): the FDI has no
#: link-side test with q or theta_m replaced that would tell them apart
#: (residual_structure.MISSING_TESTS).  The readings first: what the joint does after a sensor
#: fault stays its consequence
SPRING_ONLY = 'link_encoder|motor_encoder|mechanics'
#: q^ fails without a parity pattern that names one reading: the three readings of the spring
#: relation, or the spring / gear itself (for the same reason)
POSITION_OR_SPRING = 'position_torque_sensors|mechanics'
#: only the link-side balance fails: the mechanics, or a reading it is computed from
LINK_SIDE = 'mechanics|torque_sensor|link_encoder|motor_encoder'
_NOT_EVIDENCE = {SPRING_ONLY}
#: one observer current off without the current sum (where the bus fit does not run: the bus
#: reading stays a suspect)
_ONE_LINE = {f'current_sensor_{k}|bus_voltage_sensor|motor_encoder' for k in (1, 2, 3)}
#: how long (s) each of two line-current observer residuals must have flagged, since the
#: flags began, with the third never (nor its change tests), for the fault to be an unbalanced
#: one (:class:`Isolator`): a rotor-angle error (theta_m, which the observer takes for the
#: back-EMF) or a bus-reading error (which scales all three phase voltages) is a balanced
#: error that turns with the electrical angle, so it reaches all three lines within an
#: electrical period (15 ms at the thesis trajectory's peak speed, p = 10) -- where the lines'
#: thresholds allow: theirs differ (obs_i3's grows with the motor speed), and on a joint off
#: the FDI's model one line may stay below its threshold for long.  In the campaign (4924
#: runs, nominal and spread plants): motor-encoder faults at most 0.07 s of that pattern, one
#: bus-reading gain on one spread plant 1.07 s (the only one above 0.07 s); winding shorts and
#: phase breaks of one phase up to the whole run.  Only members beside the drive's are dropped
UNBALANCED_S = 0.25
#: the same from the residuals' values: the line-current observer residuals' RMS since the
#: flags began, the smallest below this share of the largest, after the motor's electrical
#: angle (p times theta_m's travel, from its measured speed) has turned BALANCE_TRAVEL_RAD and
#: for UNBALANCED_S, while a line's observer residual (or its change test) flags and one has
#: flagged for UNBALANCED_S (a balanced error's RMS is the same on the three lines over whole
#: electrical turns; a theta_m or bus-reading spike's is not, but it does not keep a line's
#: flag up).  In the campaign (full variant, nominal and spread plants): every motor-encoder
#: fault (256 runs with such a window) and bus-reading fault (192) at least 0.42; phase breaks
#: and winding shorts of one phase 0.013-0.06 but two of spread plants (0.20, 0.61); shorts
#: of all three phases 0.98 (balanced themselves: the rule says nothing of them)
BALANCE_RATIO = 0.25
BALANCE_TRAVEL_RAD = 4.0 * math.pi
#: how long (s) the link-side balance must have flagged while q^ - q, every parity equation and
#: the speed limits stayed quiet since the flags began, for neither encoder to be the fault.
#: A position error that moves the link-side balance by its change threshold (2.07 N m through
#: K_O M dq^) is a link velocity error of 0.02 rad/s, which takes q^ - q past its threshold
#: (0.4 mrad) within about 20 ms; on a joint off the FDI's model the balance may flag on a
#: smaller error (its margin is smaller) that q^ resolves later.  In the campaign: encoder
#: faults at most 0.045 s of that pattern but one theta_m drift on one spread plant, 0.13 s;
#: link friction, a blocked link and torque-reading faults for seconds
LINK_SIDE_S = 0.3
#: the model field whose tolerance makes the estimators' flags a broken spring relation
STIFFNESS = 'stiffness_nm_per_rad'
_LINK_BALANCE = np.array([RESIDUAL_INDEX[n] for n in ('obs_momentum', 'chg_obs_momentum',
                                                       'obs_tau_ext')])
_POSITION_TESTS = np.array([RESIDUAL_INDEX[n] for n in (
    'obs_q', 'par_none', 'par_iso_q', 'par_iso_theta_m', 'par_iso_tau_j', 'lim_dq',
    'lim_dtheta_m')])
#: the torque reading's jump check (a step or spike of the reading itself, not a kink of the
#: motion: core.noise_level)
_TORQUE_JUMP = RESIDUAL_INDEX['sig_jump_tau_j']
#: the largest gap between two samples that counts as time of a pattern (s)
_MAX_STEP_S = 0.01
#: the current sum's four members: a sum flag with no line named by the flags
_SUM_ALONE = 'current_sensor_1|current_sensor_2|current_sensor_3|inverter_motor'
#: the sum's line: the delta's line currents sum to zero, so do the line-current observer's
#: predictions, and the three observer residuals sum to (minus) the measured sum exactly.  A
#: reading error of one line lives in that line's residual alone; a side current leaves by one
#: terminal, i.e. in one line.  The line whose residual carries at least SUM_LINE_SHARE of the
#: sum's mean, the others at most SUM_LINE_OTHER each, over SUM_LINE_S of the sum's flags,
#: names that line (its current sensor, or a current leaving by its terminal).  In the campaign
#: (every run whose sum flagged): offsets, drifts, holds, stuck bits and calibration errors of
#: line 1 and side currents of terminal a named line 1, never another line; zero-mean errors
#: (noise, peaks) and winding shorts mostly name none
SUM_LINE_SHARE = 0.6
SUM_LINE_OTHER = 0.3
SUM_LINE_S = 0.02
_SUM = RESIDUAL_INDEX['lim_i_sum']
_OBS_LINES = np.array([RESIDUAL_INDEX[n] for n in ('obs_i1', 'obs_i2', 'obs_i3')])
_MOTOR_SPEED = RESIDUAL_INDEX['lim_dtheta_m']
def _with_change_tests(*names: str) -> set[int]:
    """The indices of residuals ``names`` and of their change tests (cusum_*, glr_*)."""
    return {RESIDUAL_INDEX[n] for n in RESIDUAL_INDEX
            if n.removeprefix('cusum_').removeprefix('glr_') in names}


#: the drive's own tests: the currents' limits and sum, the line-current observer, the motor's
#: torque and command observers
_DRIVE_TESTS = np.array(sorted(_with_change_tests(
    'lim_i1', 'lim_i2', 'lim_i3', 'lim_i_q', 'lim_i_sum', 'obs_i1', 'obs_i2', 'obs_i3',
    'obs_tau_m', 'obs_tau_cmd')))
#: what an unbalanced line-current pattern exonerates, and the sets it may take them from
_BALANCED_SOURCES = ('motor_encoder', 'bus_voltage_sensor')
_DRIVE_SIDE = {'current_sensor_1', 'current_sensor_2', 'current_sensor_3', 'inverter_motor',
               *_BALANCED_SOURCES}
#: the readings a joint's control loops may leave unused (``model.control_reads_*``), by
#: component, and their signal group: a fault of such a reading changes neither the motion nor
#: the currents, so only residuals whose value or threshold comes from it can flag
UNFED_GROUPS = {'torque_sensor': 'joint_torque', 'link_encoder': 'link_encoder'}
#: the residuals that exonerate an unfed torque reading when they flag: the limit checks of the
#: currents and the motor speed (with fixed thresholds).  Every other residual's flag may come
#: from the reading through its threshold: the operating point of the dynamic thresholds has
#: |tau_J| and the derivatives of q^ = theta_m/N - tau_J/K, and the model tolerance of the
#: spring's lost motion turns with the deflection (``par_iso_tau_j`` flagged on extra tau_J
#: noise in 13 of 388 campaign runs of the torque sensor, while no limit check did)
_TORQUE_FREE = ('lim_i1', 'lim_i2', 'lim_i3', 'lim_i_q', 'lim_i_sum', 'lim_dtheta_m',
                'cusum_lim_i_sum', 'glr_lim_i_sum')
CONSEQUENCE = {s: SENSORS for s in ('mechanics', 'inverter_motor', 'command',
                                    'position_torque_sensors')}
# one observer current off after a motor-encoder verdict: the observer takes the rotor angle
# from theta_m (its change statistics hold the kick of an angle spike for a while)
CONSEQUENCE.update({f'current_sensor_{k}': {'motor_encoder'} for k in (1, 2, 3)})
#: the order spectra (spec_*): statistics over a window of motor travel that holds up to
#: SpectralParams.max_window_s of the past -- after a sensor's spike or jump they flag while
#: their window still holds it
_SPECTRAL = (RESIDUAL_INDEX['spec_pos_amp'], RESIDUAL_INDEX['spec_dir_amp'])
SPECTRAL_WINDOW_S = 5.0
#: the readings whose spike reaches the spectra whole: they analyse the motor-side balance,
#: where theta_m enters through its acceleration and the currents through the motor torque
#: (tau_J enters divided by the gear ratio, q through the damping's velocity only)
#: the link side moves: the joint torque jolts or shakes (its reading jumps, its noise level
#: leaves its band, it leaves its range), or the link-side balance fails
_JOLT = tuple(RESIDUAL_INDEX[n] for n in ('sig_jump_tau_j', 'sig_noise_tau_j', 'lim_tau_j',
                                           'obs_tau_ext', 'obs_momentum', 'chg_obs_momentum'))
SPECTRAL_SOURCES = {'motor_encoder', 'current_sensor_1', 'current_sensor_2', 'current_sensor_3'}


def members(verdict: str) -> tuple[str, ...]:
    """The components a verdict names, most suspected first (``''``: none).

    ``'a|b'`` is the ranked set {a, b}; the class ``position_torque_sensors`` is its three
    sensors; ``unknown`` and ``comm:<group>`` are one member each.
    """
    if not verdict or verdict == 'none':
        return ()
    out: list[str] = []
    for part in verdict.split(SEP):
        for c in _CLASS_MEMBERS.get(part, (part,)):
            if c not in out:
                out.append(c)
    return tuple(out)


def verdict_of(names: Sequence[str]) -> str:
    """The verdict string of ranked components (duplicates dropped, the first kept)."""
    out: list[str] = []
    for n in names:
        for c in members(n):
            if c not in out:
                out.append(c)
    return SEP.join(out)


def braces(verdict: str) -> str:
    """A verdict for a table or a sentence: its component, or ``{a, b}`` for a set.

    (A ``|`` would split a Markdown table's cell.)
    """
    ms = members(verdict)
    if len(ms) <= 1 or SEP not in verdict:
        return verdict
    return '{' + ', '.join(ms) + '}'


def is_verdict(verdict: str) -> bool:
    """Whether ``verdict`` is '' or a set of known components (or a class name)."""
    return verdict == '' or all(m in COMPONENTS for m in members(verdict))


class IsolabilityTableError(ValueError):
    """``fdi_isolability.yaml`` that does not hold a valid table."""


@dataclass(frozen=True)
class AmbiguityTable:
    """Per signal set: the components a component cannot be told from (its structural row).

    ``signal_sets``: name -> (its signal groups, {component: the other components}).
    :meth:`for_groups` picks the set a recording's groups have: the richest stored set whose
    groups it has all of; with fewer signals than every stored set, the coarsest one.
    """

    signal_sets: Mapping[str, tuple[tuple[str, ...], Mapping[str, tuple[str, ...]]]]

    def for_groups(self, groups: Sequence[str]) -> dict[str, tuple[str, ...]]:
        """The ambiguity rows that hold for a recording with signal ``groups``."""
        if not self.signal_sets:
            return {}
        have = set(groups)
        fits = [(len(g), n) for n, (g, _) in self.signal_sets.items() if set(g) <= have]
        if fits:
            name = max(fits)[1]
        else:
            name = min((len(g), n) for n, (g, _) in self.signal_sets.items())[1]
        return dict(self.signal_sets[name][1])

    @classmethod
    def from_dict(cls, data: Mapping, source: str = '') -> AmbiguityTable:
        src = source or 'fdi_isolability'
        root = data.get('fdi_isolability') if isinstance(data, Mapping) else None
        sets = root.get('signal_sets') if isinstance(root, Mapping) else None
        if not isinstance(sets, Mapping) or not sets:
            raise IsolabilityTableError(f'{src}: needs fdi_isolability.signal_sets, a map of '
                                        'signal sets')
        out = {}
        for name, entry in sets.items():
            where = f'{src}: signal set {name!r}'
            if not isinstance(entry, Mapping) or set(entry) != {'groups', 'ambiguity'}:
                raise IsolabilityTableError(f'{where}: needs exactly groups and ambiguity')
            groups, amb = entry['groups'], entry['ambiguity']
            if not isinstance(groups, list) or not all(g in GROUP_NAMES for g in groups):
                raise IsolabilityTableError(f'{where}: groups must be a list of '
                                            f'{", ".join(GROUP_NAMES)}')
            if not isinstance(amb, Mapping):
                raise IsolabilityTableError(f'{where}: ambiguity must map components to lists')
            rows = {}
            for comp, others in amb.items():
                bad = [c for c in [comp, *(others if isinstance(others, list) else [None])]
                       if c not in COMPONENTS]
                if bad:
                    raise IsolabilityTableError(f'{where}: {bad[0]!r} is no component '
                                                f'(known: {", ".join(COMPONENTS)})')
                rows[str(comp)] = tuple(str(c) for c in others)
            out[str(name)] = (tuple(groups), rows)
        return cls(out)


def load_ambiguity(path=None) -> AmbiguityTable:
    """The table of ``path`` (default: the shipped ``config/fdi_isolability.yaml``)."""
    import yaml
    try:
        if path is None:
            text = resources.files('joint_fdi').joinpath(
                'config', 'fdi_isolability.yaml').read_text()
        else:
            with open(path, encoding='utf-8') as fh:
                text = fh.read()
        data = yaml.safe_load(text)
    except (OSError, yaml.YAMLError) as err:
        raise IsolabilityTableError(f'cannot read {path or "fdi_isolability.yaml"}: '
                                    f'{err}') from None
    return AmbiguityTable.from_dict(data, str(path or 'fdi_isolability.yaml'))


def widen(verdict: str, rows: Mapping[str, Sequence[str]]) -> str:
    """``verdict`` with each member's structural ambiguity set after it.

    A comm verdict and ``unknown`` stay as they are.
    """
    ms = members(verdict)
    if not ms or ms[0].startswith('comm:') or 'unknown' in ms:
        return verdict
    out = list(ms)
    for m in ms:
        out += [c for c in sorted(rows.get(m, ())) if c not in out]
    return verdict if len(out) == len(ms) else SEP.join(out)


_I = RESIDUAL_INDEX
#: the model-based residuals (every one but the signal-based noise and jump checks)
_MODEL = tuple(i for n, i in RESIDUAL_INDEX.items() if n not in NOISE_RESIDUALS)
_BASES = np.array(CHANGE_BASE_INDEX)
#: the RLS estimators of K and N (5.13/5.14 recursively), with their change tests
_ESTIMATORS = _with_change_tests('est_k_rls', 'est_n_rls')
_ESTIMATOR_INDEX = np.array(sorted(_ESTIMATORS))
#: what breaks neither the link-side balance nor the spring relation (but the readings both
#: are computed from): exonerated where both fail (:meth:`Isolator._exonerate`)
_OFF_THE_SPRING = frozenset(c for c in COMPONENTS if not c.startswith('comm:')) - {
    'torque_sensor', 'link_encoder', 'motor_encoder', 'unknown', *_CLASS_MEMBERS}
_NB = len(CHANGE_BASE_INDEX)


def _pattern(f: tuple) -> tuple[bool, bool, bool]:
    """(a model-based residual flags, of them only the order spectra, the link side moves).

    ``f``: the effective flags (:func:`effective`: a change test counts).  The link side
    moves: the joint torque jolts or shakes (its reading jumps, its noise level leaves its
    band, it leaves its range) or the link-side balance fails.
    """
    spectra = any(f[i] for i in _SPECTRAL)
    others = any(f[i] for i in _MODEL if i not in _SPECTRAL)
    return spectra or others, spectra and not others, any(f[i] for i in _JOLT)


def _any(f: tuple, *names: str) -> bool:
    return any(f[_I[n]] for n in names)


def effective(flags) -> tuple:
    """Per residual: flagged itself or (a watched one) through its CUSUM / GLR statistic."""
    fl = np.asarray(flags, dtype=bool)
    f = fl.copy()
    f[_BASES] |= fl[R_CUSUM0:R_CUSUM0 + _NB] | fl[R_GLR0:R_GLR0 + _NB]
    return tuple(f.tolist())


def suspect(flags, line_observer: bool = True) -> str:
    """The component the flag pattern points to ('' if none).

    ``flags``: one bool per residual (:data:`~joint_fdi.core.signals.RESIDUAL_NAMES`);
    ``line_observer``: whether the line-current observer runs on this recording (with it, a
    drive that misses its command while the currents are consistent is the command path).
    The bus fit's exoneration of the bus reading, the link encoder named from the spring
    relation alone and the spectra kept a sensor's need the history (:class:`Isolator`).
    """
    return _suspect(effective(flags), _observer_own(flags), bool(line_observer))


def _observer_own(flags) -> tuple:
    """The line-current observer residuals' own flags (without their change tests)."""
    return tuple(bool(flags[_I[n]]) for n in ('obs_i1', 'obs_i2', 'obs_i3'))


@lru_cache(maxsize=8192)
def _suspect(f: tuple, raw_i: tuple, line_observer: bool) -> str:
    """The signature rules (module docstring), in order; ``raw_i``: the observer's own flags."""
    if not any(f):
        return ''
    # ---- the bus: its sensor against the currents it predicts
    reading, bus = f[_I['est_u_dc']], f[_I['est_u_bus']]
    if f[_I['lim_u_dc']] or _signal(f, 'u_dc') or reading or bus:
        # the bus fit: the share of the reading's deviation the line currents confirm -- none
        # of it, the reading is wrong; all of it, the bus itself changed
        if reading != bus:
            return 'bus_voltage_sensor' if reading else 'power_source'
        # the observer predicts the currents from the measured bus: failing, the reading is
        # wrong; consistent, the bus really changed -- or the reading's error is still below
        # what the observer resolves (it filters the voltage through the windings)
        # (its change statistics gather what it resolves over time)
        if not bus and (sum(raw_i) >= 2 or sum(_obs_i(f)) >= 2):
            return 'bus_voltage_sensor'
        return 'power_source|bus_voltage_sensor'
    if not any(f[i] for i in _MODEL):
        return _signal_suspect(f)
    # ---- the line-current sensors: the sum of the currents
    if f[_I['lim_i_sum']]:
        return _current_sum_suspect(f)
    # ---- the drive: currents that do not follow the switching states
    if sum(raw_i) >= 2:
        # the observer takes the rotor angle from theta_m: a motor-encoder fault fails it too,
        # but leaves the parity equation with theta_m replaced (5.49) quiet
        if f[_I['obs_q']] and _motor_side(f) and not f[_I['par_iso_theta_m']]:
            return 'motor_encoder'
        return 'inverter_motor'
    # ---- the command path: the drive misses its command, currents and motor balance agree
    if f[_I['obs_tau_cmd']] and _command_path(f, line_observer) \
            and not f[_I['par_iso_theta_m']] and not f[_I['obs_q']]:
        return 'command'
    # ---- the position and torque sensors: q^ and the sensor-isolating parity equations
    if f[_I['obs_q']] or _any(f, 'lim_dq', 'lim_dtheta_m'):
        return _position_suspect(f)
    return _drive_or_mechanics_suspect(f, line_observer)


def _signal_suspect(f: tuple) -> str:
    """Only the signal-based checks flag: the reading whose noise or jump stands out."""
    if _signal(f, 'tau_j'):
        # the joint torque is a spring's: it cannot jump, and its noise is the sensor's
        return 'torque_sensor'
    return 'unknown'


def _signal(f: tuple, reading: str) -> bool:
    """A reading's own noise level or jump check flags (signal-based, core.noise_level)."""
    return bool(f[_I[f'sig_noise_{reading}']] or f[_I[f'sig_jump_{reading}']])


def _obs_i(f: tuple) -> list:
    """The line-current observer residuals' effective flags."""
    return [f[_I['obs_i1']], f[_I['obs_i2']], f[_I['obs_i3']]]


def _motor_side(f: tuple) -> bool:
    """A parity equation that keeps the motor-side balance with measured theta_m flags."""
    return bool(f[_I['par_none']] or f[_I['par_iso_q']] or f[_I['par_iso_tau_j']])


def _command_path(f: tuple, line_observer: bool) -> bool:
    """The currents and the motor balance agree, so a missed command is the command path's."""
    return line_observer and not any(_obs_i(f)) and not _motor_side(f)


def _current_sum_suspect(f: tuple) -> str:
    """The currents do not sum to zero (5.7): the observer (5.36) or parity (5.43) pattern."""
    obs_i = _obs_i(f)
    par_i = [f[_I['par_iso_i1']], f[_I['par_iso_i2']], f[_I['par_iso_i3']]]
    if sum(obs_i) == 1:
        return f'current_sensor_{obs_i.index(True) + 1}'
    if sum(par_i) == 2:
        return f'current_sensor_{par_i.index(False) + 1}'
    if sum(obs_i) == 3:
        return 'inverter_motor'
    if any(obs_i):
        return 'current_sensor_' + '123'[int(np.argmax(obs_i))]
    # the sum alone: one of its three readings, or a current that leaves the delta (the
    # Isolator names the line from the observer residuals' values: SUM_LINE_SHARE)
    return _SUM_ALONE


def _position_suspect(f: tuple) -> str:
    """q^ (5.24) or a speed limit flags: the parity equation that stays quiet names the sensor."""
    par_none, par_q = f[_I['par_none']], f[_I['par_iso_q']]
    par_th, par_tj = f[_I['par_iso_theta_m']], f[_I['par_iso_tau_j']]
    quiet = [name for name, flag in (('link_encoder', par_q), ('motor_encoder', par_th),
                                     ('torque_sensor', par_tj)) if not flag]
    if len(quiet) == 1 and (par_none or sum((par_q, par_th, par_tj)) == 2):
        if quiet[0] != 'torque_sensor' and (f[_I['lim_tau_j']] or f[_I['sig_jump_tau_j']]):
            # an encoder's pattern -- and the measured joint torque jumped or left its range,
            # which an encoder reading does not do: the gear or spring itself (a ratchet over
            # a tooth shifts theta_m/N against q as an encoder offset does) stays a suspect
            return f'{quiet[0]}|mechanics'
        return quiet[0]
    if not f[_I['obs_q']]:
        # the position sensors agree: the joint really moves that fast
        return 'mechanics'
    if f[_I['lim_dtheta_m']] and not f[_I['lim_dq']] and not par_th:
        return 'motor_encoder'
    if _spring_only(f):
        return SPRING_ONLY
    # q^ fails and no parity pattern singles a reading out: any of the three -- or the spring
    # or gear itself, which breaks q^ as they do (no link-side test tells them apart)
    return POSITION_OR_SPRING


def _spring_only(f: tuple) -> bool:
    """Of the parity equations only the one through the spring (tau_J replaced) flags."""
    return bool(f[_I['par_iso_tau_j']] and not (f[_I['par_none']] or f[_I['par_iso_q']]
                                                 or f[_I['par_iso_theta_m']]))


def _drive_or_mechanics_suspect(f: tuple, line_observer: bool) -> str:
    """Consistent sensors: the command path, the inverter / motor, or the mechanics."""
    if f[_I['obs_tau_cmd']]:
        if _command_path(f, line_observer):
            return 'command'
        if _any(f, 'lim_i1', 'lim_i2', 'lim_i3', 'lim_i_q') and not any(_obs_i(f)):
            # at its current limit, with the currents as the switching states make them: a
            # motor that sticks or a bearing that drags asks for more than the limit gives,
            # as a weak drive would (mechanics faults of the campaign named the drive alone
            # here for their first milliseconds)
            return 'inverter_motor|mechanics'
        return 'inverter_motor'
    obs_i = _obs_i(f)
    if sum(obs_i) >= 2:
        return 'inverter_motor'
    if sum(obs_i) == 1:
        # one observed current off while the currents still sum to zero: a reading error
        # below the sum's threshold -- or the bus reading the observer predicts all three from
        # (the phase with the largest current crosses first; where the bus fit runs, the
        # isolator exonerates it) -- or the motor encoder, whose angle the observer takes for
        # the back-EMF (a slow drift of theta_m moves one line before q^ - q crosses); and
        # the structure adds the drive (a current that leaves by that line's terminal)
        return f'current_sensor_{obs_i.index(True) + 1}|bus_voltage_sensor|motor_encoder'
    if not _motor_side(f) and not f[_I['par_iso_theta_m']] and _any(
            f, 'obs_tau_ext', 'obs_momentum', 'chg_obs_momentum', 'lim_tau_j'):
        # only the link-side balance fails: a load or link friction -- or an offset of the
        # torque reading it is computed from, which the motor-side balances (through the
        # gear) and q^ (through the stiffness) resolve only when larger -- or an encoder: its
        # damping term takes the link's velocity from q and the motor's from theta_m, and
        # its acceleration comes from q^ = theta_m/N - tau_J/K (a held reading of a moving
        # link shows there before q^ - q crosses its threshold)
        return LINK_SIDE
    if _any(f, 'par_none', 'par_iso_q', 'par_iso_theta_m', 'par_iso_tau_j', 'obs_tau_ext',
            'obs_momentum', 'chg_obs_momentum', 'lim_tau_j', 'obs_tau_d', 'obs_tau_f',
            'est_k_rls', 'est_n_rls', 'spec_pos_amp', 'spec_dir_amp'):
        # the motor-side balance fails with the measured tau_J but holds with tau_J replaced by
        # K (theta_m/N - q) (5.54): the torque sensor (the idea of 5.4)
        if f[_I['par_none']] and f[_I['par_iso_q']] and f[_I['par_iso_theta_m']] \
                and not f[_I['par_iso_tau_j']]:
            return 'torque_sensor'
        if _spring_only(f):
            return SPRING_ONLY
        if not any(f[i] for i in _MODEL if i not in _ESTIMATORS):
            # only the estimators of K and N: they fit tau_J = K (theta_m/N - q) and theta_m =
            # N (q + tau_J/K), so a drifting reading moves them as the spring or gear does
            return POSITION_OR_SPRING
        if (f[_I['sig_jump_tau_j']] or f[_I['lim_tau_j']]) and not f[_I['par_iso_tau_j']] \
                and _any(f, 'par_none', 'par_iso_q', 'par_iso_theta_m'):
            # a balance through the measured tau_J fails, the one with tau_J replaced holds,
            # and the reading jumped or left its range: the torque sensor's pattern, before
            # the other balances through it cross their thresholds (a reading error moves the
            # motor side through the gear, by 1/N of itself)
            return 'mechanics|torque_sensor'
        return 'mechanics'
    if _any(f, 'lim_i1', 'lim_i2', 'lim_i3', 'lim_i_q', 'obs_tau_m'):
        return 'inverter_motor'
    return 'unknown'


def unfed_readings(params) -> tuple[str, ...]:
    """The components of :data:`UNFED_GROUPS` whose reading no control loop of the joint uses.

    ``params``: FdiParams (``model.control_reads_joint_torque`` / ``_link_position``).
    """
    m = params.model
    return tuple(c for c, reads in (('torque_sensor', m.control_reads_joint_torque),
                                    ('link_encoder', m.control_reads_link_position))
                 if not reads)


def _without(verdict: str, drop: set) -> str:
    """A set verdict without the members ``drop``.

    Unchanged if none would be left, and for a comm verdict, ``unknown`` or a single member.
    """
    if not verdict or SEP not in verdict and verdict not in _CLASS_MEMBERS:
        return verdict
    ms = members(verdict)
    keep = [m for m in ms if m not in drop]
    if not keep or len(keep) == len(ms) or ms[0].startswith('comm:') or 'unknown' in ms:
        return verdict
    return SEP.join(keep)


@lru_cache(maxsize=4096)
def _narrower(held: str, s: str) -> bool:
    """Whether verdict ``s`` is wider than ``held`` (holds all of it and more)."""
    if s == 'unknown':
        return True
    h, w = set(members(held)), set(members(s))
    return h < w


@lru_cache(maxsize=4096)
def _common(held_raw: str, raw: str) -> str:
    """What two evidence sets of the rules (``a|b``, not a class name) share.

    In the held one's order; '' unless they overlap and neither holds the other.  Each set
    must hold every component whose fault gives its pattern (:meth:`Isolator._evidence`):
    q^ failing without a parity pattern (:data:`POSITION_OR_SPRING`) names the three
    readings of the spring relation and the spring or gear, which no fault of the drive
    breaks; :data:`SPRING_ONLY` is no evidence set: it names what the FDI's tests cannot tell
    apart (like the structure's widening), not every component that fails that relation.
    """
    if SEP not in held_raw or SEP not in raw or {held_raw, raw} & _NOT_EVIDENCE:
        return ''
    h, n = members(held_raw), members(raw)
    both = [m for m in h if m in n]
    return SEP.join(both) if both and len(both) < min(len(h), len(n)) else ''


@lru_cache(maxsize=4096)
def _consequence(held: str, s: str) -> bool:
    """Whether ``s`` may be the ringing after the sensor fault ``held`` names first."""
    ms, mh = members(s), members(held)
    return bool(ms and mh) and mh[0] in CONSEQUENCE.get(ms[0], ())


class Isolator:
    """Per-sample verdicts with hold; :meth:`step` and :meth:`run` give identical results."""

    def __init__(self, availability: Availability, hold_s: float = HOLD_S,
                 ambiguity: AmbiguityTable | None = None,
                 spectral_window_s: float = SPECTRAL_WINDOW_S,
                 unfed: Sequence[str] = (), fixed: Sequence[bool] | None = None,
                 spring_tolerance: bool = False, pole_pairs: float = 0.0) -> None:
        """Isolate for a recording with ``availability``'s signals.

        ``ambiguity``: the structural table (None: the shipped one, for the recording's
        signal groups); ``spectral_window_s``: the longest past the order spectra's window
        holds (``SpectralParams.max_window_s``); ``unfed``: components of
        :data:`UNFED_GROUPS` whose reading the joint's control loops do not use
        (``model.control_reads_*`` false); ``fixed``: per residual, whether its threshold is
        fixed (no operating-point term; None: none is taken as fixed); ``spring_tolerance``:
        whether the thresholds carry a tolerance of the stiffness (then a flag of the
        estimators of K and N is a broken spring relation, not a load on a spring that differs
        from the model: :meth:`_exonerate`); ``pole_pairs``: the motor's p, for the
        electrical angle's travel the line residuals' balance needs (:data:`BALANCE_RATIO`; 0:
        that test is off).
        """
        self.availability = availability
        self.hold_s = hold_s
        self.spectral_window_s = float(spectral_window_s)
        self._avail = np.array([g in availability.groups for g in GROUP_NAMES])
        self._line_observer = 'obs_i1' in availability.enabled
        self._bus_fit = 'est_u_dc' in availability.enabled
        #: the motor-side balance with every measured signal runs (it exonerates the joint
        #: when only the torque reading's own checks flag)
        self._motor_balance = 'par_none' in availability.enabled
        #: q^ = theta_m/N - tau_J/K against q runs: its silence (with the parity equations')
        #: exonerates the encoders where the link side fails (:meth:`_exonerate`)
        self._position_tests = 'obs_q' in availability.enabled
        self._spring_tolerance = bool(spring_tolerance)
        self._pole_pairs = float(pole_pairs) if self._line_observer else 0.0
        #: the motor current is the line currents' Park transform at theta_m's angle
        self._park = availability.current == 'line'
        self._exonerators = self._unfed_exonerators(availability, unfed, fixed)
        table = load_ambiguity() if ambiguity is None else ambiguity
        #: the structural ambiguity rows for this recording's signals
        self.ambiguity = table.for_groups(availability.groups)
        self._widened: dict[str, str] = {}
        self._evidenced: dict[str, str] = {}
        self.reset()

    @staticmethod
    def _unfed_exonerators(av: Availability, unfed: Sequence[str],
                           fixed: Sequence[bool] | None) -> dict[str, np.ndarray]:
        """Per unfed component: the residuals whose flag exonerates it (indices)."""
        out = {}
        for comp in unfed:
            if comp not in UNFED_GROUPS:
                raise ValueError(f'{comp!r} is not a reading the control may leave unused '
                                 f'({", ".join(UNFED_GROUPS)})')
            g = GROUP_NAMES.index(UNFED_GROUPS[comp])
            idx = [i for i, r in enumerate(RESIDUALS) if r.name in av.enabled
                   and g not in residual_groups(r, av.current)]
            if comp == 'torque_sensor':
                idx = [i for i in idx if RESIDUALS[i].name in _TORQUE_FREE
                       and fixed is not None and fixed[i]]
            if idx:
                out[comp] = np.array(idx, dtype=np.int64)
        return out

    def reset(self) -> None:
        """Forget the held verdict."""
        self._verdict = ''
        self._until = -np.inf
        self._direct_until = -np.inf
        self._raw = ''              # the instant rule's own set (before the structure)
        self._held_raw = ''         # the evidence set behind the held verdict
        self._model = self._spectral_only = self._jolt_now = False
        self._jolt = False          # the link side moved since the flags began
        #: the last sensor verdict the model residuals (not the spectra) produced ...
        self._sensor = ''
        self._sensor_t = -np.inf    # ... and when
        #: time (s) each line-current observer residual flagged (its own flag) since the flags
        #: began, and this sample's flags
        self._lines = np.zeros(3)
        self._lines_now = (False, False, False)
        #: whether each line's observer residual or one of its change tests flagged since then
        self._lines_seen = np.zeros(3, dtype=bool)
        #: readings the flags have exonerated since they began, of them the unused readings
        #: (:data:`UNFED_GROUPS`: proven, not only likely), and this sample's flags
        self._exonerated: set[str] = set()
        self._unused: set[str] = set()
        self._f_now: tuple = ()
        #: time (s) the link-side balance alone flagged since the flags began, and whether a
        #: position test (q^, a parity equation, a speed limit) flagged since then
        self._link_only_s = 0.0
        self._position_seen = False
        self._drive_seen = False
        self._t_last: float | None = None
        #: the line-current observer residuals summed over the current sum's flags since the
        #: flags began (times dt), how long, and this sample's residuals (None: not given)
        self._sum_lines = np.zeros(3)
        self._sum_s = 0.0
        self._r_now: NDArray[np.float64] | None = None
        #: the line-current observer residuals' squares summed since the flags began (times
        #: dt), how long, the electrical angle's travel (rad) and, per line, how long its
        #: observer residual or its change tests flagged (:data:`BALANCE_RATIO`)
        self._line_sq = np.zeros(3)
        self._line_s = 0.0
        self._travel = 0.0
        self._line_flag_s = np.zeros(3)
        #: this sample's bound on a rotor-angle error's observer residual (A,
        #: :mod:`joint_fdi.core.angle_bound`), and whether a residual passed it since the flags
        #: began (the motor encoder is then exonerated)
        self._bound_now = np.inf
        self._angle_out = False

    def _instant(self, flags, valid) -> str:
        if valid is not None:
            gaps = np.flatnonzero(self._avail & (np.asarray(valid) == 0))
            if gaps.size:
                self._raw = ''
                self._model = self._spectral_only = self._jolt_now = False
                self._lines_now = (False, False, False)
                self._f_now = ()
                return f'comm:{GROUP_NAMES[gaps[0]]}'
        f = effective(flags)
        self._f_now = f
        self._lines_now = _observer_own(flags)
        s = _suspect(f, self._lines_now, self._line_observer)
        self._model, self._spectral_only, self._jolt_now = _pattern(f) if s \
            else (False, False, False)
        if s == 'torque_sensor' and not self._motor_balance and not self._model:
            # the torque reading jumped or shook with no model residual flagging -- but the
            # motor-side balance that would see the joint itself jolt or shake does not run
            # (disabled, e.g. by a commissioning): the joint stays a suspect
            s = 'torque_sensor|mechanics'
        elif s == 'inverter_motor' and not self._motor_balance and not any(_obs_i(f)):
            # a current or motor-torque limit, the currents' own observer quiet or off -- but
            # the motor-side balance that tells a drive fault from a motor that sticks, blocks
            # or drags does not run (disabled, e.g. by a commissioning): both push the current
            # up, so the mechanics stays a suspect
            s = 'inverter_motor|mechanics'
        self._raw = s
        return self._widen(s)

    def _evidence(self, raw: str) -> str:
        """A rule's set with what the structure adds to its line sensors (the evidence set).

        Every component whose fault gives the set's pattern.  One line-current observer
        residual off is that line's sensor, the bus reading or the motor encoder -- or a
        current that leaves the delta by that line's terminal, the structure's addition (the
        drive): so is one winding's fault, which moves two lines, one crossing its threshold
        before the other.  One line, then the other, is the drive or the encoder, never the
        encoder alone.
        """
        if not raw or raw in _NOT_EVIDENCE:
            return raw
        e = self._evidenced.get(raw)
        if e is None:
            ms = list(members(raw))
            for m in tuple(ms):
                if m.startswith('current_sensor_'):
                    ms += [c for c in sorted(self.ambiguity.get(m, ())) if c not in ms]
            e = self._evidenced[raw] = SEP.join(ms)
        return e

    def _widen(self, s: str) -> str:
        w = self._widened.get(s)
        if w is None:
            w = self._widened[s] = widen(s, self.ambiguity)
        return w

    def _update(self, t: float, s: str) -> None:
        """Take the instant verdict ``s`` at ``t`` (non-empty).

        A wider verdict (a set holding every member of the held one, or ``unknown``) keeps the
        narrower one isolated before; two overlapping evidence sets of the rules in a row
        narrow to what they share (one fault explains both); a consequence verdict (its first
        member a drive or mechanics suspect) keeps a sensor verdict that the flags produced
        directly within the last ``hold_s``, and after that joins it (the ringing, or a new
        fault: both suspects) while the flags go on; the verdict itself is held ``hold_s``
        after the last flag.  Only the order spectra flagging within ``spectral_window_s``
        of the last sensor verdict is that sensor's (its spike is still in their window).
        """
        held = self._verdict
        self._track(t, not held or t > self._until)
        if self._unbalanced():
            held, s = self._balanced_out(t, held, s)
        held, s = self._sum_line(t, held, s)
        if self._raw == SPRING_ONLY and not self._jolt and (
                not held or t > self._until or 'link_encoder' in members(held)):
            # only the spring relation fails, and neither has the joint torque jolted nor
            # the link-side balance failed since the flags began: not the gear or spring,
            # which shifts theta_m/N against q by loading the spring (K per rad: 0.01 rad is
            # 300 N m) before the controller takes it up, nor the link's load.  Where the
            # FDI takes the motor current from the line currents, not theta_m either: its
            # error would be N times q's, and the Park transform turns the current by p N
            # times that, which the motor-side balances see -- the link
            # encoder.  With the drive's own i_q that test is gone: both encoders.  (Unless a
            # verdict without the link encoder is held: this pattern, the relation most
            # sensitive to a position error, is then its tail.)
            self._raw = 'link_encoder' if self._park else 'link_encoder|motor_encoder'
            s = self._widen(self._raw)
        if self._spectral_only and self._sensor and t - self._sensor_t <= self.spectral_window_s:
            # only the order spectra flag, and their window still holds the moment a sensor
            # was isolated: its spike or jump is in the spectra (a spectrum of the travel
            # since then, without it, decides about the mechanics)
            self._verdict = self._sensor
            self._until = t + self.hold_s
            return
        if self._bus_fit and self._raw in _ONE_LINE and not (
                held and t <= self._until and 'bus_voltage_sensor' in members(held)):
            # one observer current off, the bus fit quiet and no bus flag within the hold:
            # not the bus reading (the fit resolves a tenth of a volt of it, the observer
            # volts); right after a bus flag (a spike of the reading kicks the observer for a
            # few winding time constants) the reading stays in the set
            self._raw = SEP.join(m for m in members(self._raw) if m != 'bus_voltage_sensor')
            s = self._widen(self._raw)
        both = _common(self._evidence(self._held_raw), self._evidence(self._raw)) \
            if held and t <= self._until else ''
        if held and t <= self._until and _narrower(held, s):
            pass                    # a wider set: the narrower one isolated before stays
        elif both:
            # two evidence sets in a row: one fault explains both, so it is in both
            self._held_raw = both
            self._verdict = self._widen(both)
            self._direct_until = t + self.hold_s
        elif held and t <= self._direct_until and _consequence(held, s):
            pass                    # the ringing after a sensor fault, for hold_s at most
        elif held and t <= self._until and _consequence(held, s):
            # still ringing, or a new fault of the drive / mechanics: both stay suspects
            self._verdict = verdict_of([held, s])
            self._held_raw = ''
        else:
            self._verdict = s
            self._held_raw = self._raw
            self._direct_until = t + self.hold_s
        if s == held:
            self._direct_until = t + self.hold_s
        self._until = t + self.hold_s
        if self._exonerated:
            # a residual that reads neither an unfed reading nor anything computed from it
            # flagged since the flags began: the joint's motion or drive changed, which that
            # reading's fault cannot do (no control loop uses it) -- one fault explains both
            v = _without(self._verdict, self._exonerated)
            if set(members(v)) <= self._unused:
                # the rule named readings alone that no control loop uses, and a flag each
                # of them cannot cause exonerates every one: what is left to explain the flags
                # is the joint itself (the motion changed)
                v = self._widen('mechanics')
            elif self._angle_out and members(v) == ('motor_encoder',):
                # the rule named theta_m alone, but an observer residual passed what its angle
                # error could make: the line currents' other sources, the drive first
                v = self._widen('inverter_motor')
            self._verdict = v
            self._held_raw = _without(self._held_raw, self._exonerated)
        if self._model and not self._spectral_only and self._verdict \
                and members(self._verdict)[0] in SPECTRAL_SOURCES \
                and all(m in SPECTRAL_SOURCES for m in members(self._raw)):
            # (the verdict with what the structure adds: a line's side current)
            self._sensor, self._sensor_t = self._verdict, t

    def _track(self, t: float, begin: bool) -> None:
        """The run of flags' history: reset where the flags begin (again), then this sample."""
        if begin:
            self._jolt = False
            self._lines[:] = 0.0
            self._lines_seen[:] = False
            self._exonerated = set()
            self._unused = set()
            self._link_only_s = 0.0
            self._position_seen = False
            self._drive_seen = False
            self._t_last = None
            self._sum_lines[:] = 0.0
            self._sum_s = 0.0
            self._angle_out = False
            self._line_sq[:] = 0.0
            self._line_s = 0.0
            self._travel = 0.0
            self._line_flag_s[:] = 0.0
        dt = 0.0 if self._t_last is None else min(max(t - self._t_last, 0.0), _MAX_STEP_S)
        self._t_last = t
        self._jolt = self._jolt or self._jolt_now
        self._lines += dt * np.asarray(self._lines_now)
        if self._f_now:
            seen = np.asarray(_obs_i(self._f_now), dtype=bool)
            self._lines_seen |= seen
            self._line_flag_s += dt * seen
            if self._pole_pairs and self._r_now is not None:
                lines, speed = self._r_now[_OBS_LINES], self._r_now[_MOTOR_SPEED]
                if np.all(np.isfinite(lines)) and math.isfinite(speed):
                    self._line_sq += dt * lines * lines
                    self._line_s += dt
                    self._travel += dt * self._pole_pairs * abs(speed)
            if self._f_now[_SUM] and self._r_now is not None and self._line_observer:
                lines = self._r_now[_OBS_LINES]
                if np.all(np.isfinite(lines)):
                    self._sum_lines += dt * lines
                    self._sum_s += dt
        self._exonerate(dt)

    def _sum_line(self, t: float, held: str, s: str) -> tuple[str, str]:
        """The held and the instant verdict, the current sum alone narrowed to its line.

        See :data:`SUM_LINE_SHARE`: the line whose observer residual carries the sum -- its
        current sensor, or a current that leaves the delta by its terminal (the drive), most
        suspected first.  The sum's four members held from the flags' first samples narrow
        with it (the same evidence, resolved).
        """
        if self._raw != _SUM_ALONE or self._sum_s < SUM_LINE_S:
            return held, s
        total = float(self._sum_lines.sum())
        if total == 0.0:
            return held, s
        share = self._sum_lines / total
        k = int(np.argmax(share))
        if share[k] < SUM_LINE_SHARE or np.delete(np.abs(share), k).max() > SUM_LINE_OTHER:
            return held, s
        # (the structure adds the current that leaves by that line's terminal: the drive)
        self._raw = f'current_sensor_{k + 1}'
        s = self._widen(self._raw)
        if held and t <= self._until and self._held_raw == _SUM_ALONE:
            held = self._verdict = s
            self._held_raw = self._raw
        return held, s

    def _balanced_out(self, t: float, held: str, s: str) -> tuple[str, str]:
        """The held and the instant verdict without the balanced error sources.

        Two lines off for long and the third never: a fault of one winding, phase or leg (or of
        line sensors), not a balanced error -- neither the rotor angle the observer takes from
        theta_m nor the bus reading it scales every phase with.
        """
        raw = self._drop_balanced(self._raw)
        if raw != self._raw:
            self._raw, s = raw, self._widen(raw)
        kept = self._drop_balanced(held)
        if held and t <= self._until and kept != held:
            held = self._verdict = self._widen(kept)
            self._held_raw = self._drop_balanced(self._held_raw)
        return held, s

    def _unbalanced(self) -> bool:
        """The line-current observer residuals are unbalanced since the flags began.

        Two of them flagged long, one never (:data:`UNBALANCED_S`); or their RMS values differ
        by more than a balanced error's can over whole electrical turns (:data:`BALANCE_RATIO`).
        """
        c, seen = self._lines, self._lines_seen
        if (~seen).sum() == 1 and (c[seen] >= UNBALANCED_S).all():
            return True
        if not (self._travel >= BALANCE_TRAVEL_RAD and self._line_s >= UNBALANCED_S
                and self._line_flag_s.max() >= UNBALANCED_S and self._f_now
                and any(_obs_i(self._f_now))):
            return False
        sq = self._line_sq
        return bool(sq.max() > 0.0 and math.sqrt(sq.min() / sq.max()) < BALANCE_RATIO)

    def _exonerate(self, dt: float) -> None:
        """Add what this sample's flags exonerate for the rest of the flags' run.

        An unfed reading (:data:`UNFED_GROUPS`): a residual that reads neither it nor anything
        computed from it flagged -- the joint's motion or drive changed, which that reading's
        fault cannot do (no control loop uses it).  Both encoders: the link-side balance alone
        has flagged for :data:`LINK_SIDE_S` while every position test stayed quiet, or the
        torque reading jumped (a spring's torque cannot jump).  One fault explains all the
        flags of a run.
        """
        f = self._f_now
        if not f:
            return
        fa = np.asarray(f)
        self._unused |= {c for c, idx in self._exonerators.items() if fa[idx].any()}
        self._exonerated |= self._unused
        self._position_seen = self._position_seen or bool(fa[_POSITION_TESTS].any())
        if self._position_tests and not self._position_seen and fa[_LINK_BALANCE].any():
            self._link_only_s += dt
            if self._link_only_s >= LINK_SIDE_S:
                self._exonerated |= {'link_encoder', 'motor_encoder'}
        self._drive_seen = self._drive_seen or bool(fa[_DRIVE_TESTS].any())
        if self._spring_tolerance and self._link_only_s > 0.0 \
                and not (self._position_seen or self._drive_seen) \
                and fa[_ESTIMATOR_INDEX].any() and 'torque_sensor' not in self._exonerated:
            # the link-side balance and the spring relation (its estimators of K and N) both
            # failed while every position test and the drive's stayed quiet: a load or link
            # friction leaves the spring relation (the spring carries the torque its sensor
            # reads), a spring or gear fault leaves the link-side balance (the link gets the
            # torque the sensor reads), and neither relation reads a current or the drive: one
            # fault that breaks both is a reading's -- the torque reading's, where the encoders
            # are exonerated (the drive's tests: a reading error the control follows into a
            # current limit keeps the joint a suspect; a torque sensor already exonerated
            # leaves nothing for this to name).  Only where the thresholds carry the
            # stiffness's tolerance: a load on a spring stiffer or softer than the model moves
            # N's estimate by about tau_J dK / K^2, which a commissioned FDI, trusting its
            # identified K, does not cover (a link friction of a commissioned spread plant
            # named the torque sensor so, late in its run)
            self._exonerated |= _OFF_THE_SPRING
        if any(self._lines_now) and self._r_now is not None and math.isfinite(self._bound_now):
            # a line-current observer residual larger than any rotor-angle error could make at
            # the motor's speed (the speed bounded through the spring, without theta_m)
            lines = np.abs(self._r_now[_OBS_LINES])
            if np.nanmax(lines) > max(self._bound_now, ANGLE_FLOOR_A):
                self._exonerated.add('motor_encoder')
                self._angle_out = True
        if fa[_TORQUE_JUMP]:
            # the joint torque is a spring's and cannot jump: a jump of its reading is the
            # reading's own or the transmission's (a break, a slip over a tooth), not an
            # encoder's, whose fault reaches the torque only through the controller and the
            # motion (in the campaign: one of 364 motor-encoder faults, a lost encoder line,
            # jolted the motor hard enough for the jump check, without changing its verdict)
            self._exonerated |= {'link_encoder', 'motor_encoder'}

    @staticmethod
    def _drop_balanced(verdict: str) -> str:
        """A drive-side set without the balanced error sources (other sets unchanged).

        A set of balanced sources alone stays (the bus fit or a parity pattern named it).
        """
        ms = members(verdict)
        keep = [m for m in ms if m not in _BALANCED_SOURCES]
        if not keep or len(keep) == len(ms) or not set(ms) <= _DRIVE_SIDE:
            return verdict
        return SEP.join(keep)

    def step(self, t: float, flags: NDArray[np.bool_], valid=None, residuals=None,
             angle_bound: float = np.inf) -> str:
        """Verdict at time ``t`` for one flag vector (``valid``: one flag per signal group).

        ``residuals``: this sample's residual values (the current sum's line and the angle
        bound need the line-current observer's; None: the rules on the flags alone);
        ``angle_bound``: the largest observer residual a rotor-angle error could make now
        (A, :class:`joint_fdi.core.angle_bound.AngleBound`; inf: none excluded).
        """
        self._r_now = None if residuals is None else np.asarray(residuals)
        self._bound_now = float(angle_bound)
        s = self._instant(flags, valid)
        if s:
            self._update(t, s)
        elif t > self._until:
            self._verdict = ''
        return self._verdict

    def run(self, t: NDArray[np.float64], flags: NDArray[np.bool_], valid=None,
            residuals=None, angle_bound=None) -> list:
        """Verdicts of every row (rows without flags or gaps are skipped quickly).

        ``residuals``: (n, N_RES) residual values, ``angle_bound`` (n,), as for :meth:`step`.
        """
        out = [''] * len(t)
        active = flags.any(axis=1)
        if valid is not None:
            active = active | np.any(self._avail & (np.asarray(valid) == 0), axis=1)
        last = 0
        for j in np.flatnonzero(active):
            self._fill(out, t, last, j)
            self._r_now = None if residuals is None else np.asarray(residuals[j])
            self._bound_now = np.inf if angle_bound is None else float(angle_bound[j])
            s = self._instant(flags[j], None if valid is None else valid[j])
            if s:
                self._update(t[j], s)
            elif t[j] > self._until:
                self._verdict = ''
            out[j] = self._verdict
            last = j + 1
        self._fill(out, t, last, len(t))
        return out

    def _fill(self, out: list, t: NDArray[np.float64], start: int, stop: int) -> None:
        """Rows ``start:stop`` have no flag: the held verdict until it expires."""
        if not self._verdict or start >= stop:
            return
        end = min(max(int(np.searchsorted(t, self._until, side='right')), start), stop)
        for i in range(start, end):
            out[i] = self._verdict
        if end < stop:
            self._verdict = ''
