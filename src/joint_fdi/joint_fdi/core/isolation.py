"""Fault isolation: which component the flags point to (thesis ch. 5.4 and the outlook 7.2).

The rules follow the structure of the residuals:

- the line currents must sum to zero (5.7): a sum flag with exactly one line-current observer
  residual (5.36) flagged, or exactly one of the current-isolating parity equations (5.43) quiet,
  points to that current sensor; all three observer residuals flagged point to the motor /
  inverter (a current that leaves the delta);
- the output observer q^ (5.24) ties q, theta_m and tau_J together; the parity equations with
  one of them replaced by its analytical redundancy (5.46, 5.49, 5.54) tell which: the one that
  stays quiet while the others flag is the suspect (the idea of 5.4); q^ alone (a slow fault)
  cannot tell the three apart: the verdict is then the class, or the specific sensor isolated
  earlier from the onset's transient; a fast motion that q^ confirms is not a sensor fault;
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
- beyond the thesis (chapter 4's power source and command path): the bus voltage out of its
  band (``lim_u_dc``) with the line-current observer -- which predicts the currents from the
  *measured* U_dc -- failing points to the bus-voltage sensor; with the observer consistent the
  bus really changed: the power source; the drive not delivering the commanded torque while the
  currents agree with the switching states (observer quiet) points to the command path (a late
  or lost command), while the observer failing points to the inverter / motor.

Each residual watched by the change detection counts as flagged when its CUSUM or GLR
statistic is (a slow fault the fixed threshold misses is isolated by the same rules).

A signal stream that is missing (dropped, late, silent, NaN) comes first: the verdict is then
``comm:<group>`` -- the residuals that need it are not evaluated, and what the others flag may
be the controller reacting to the missing signal (e.g. a silent motor encoder makes the link
move).  The verdict is held for ``hold_s`` after the last flag or gap (a fault that flags
intermittently stays isolated).  The rules use the flags and the validity only, so live and
offline verdicts are identical.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.signals import (
    CHANGE_BASE_INDEX, GROUP_NAMES, NOISE_RESIDUALS, R_CUSUM0, R_GLR0, RESIDUAL_INDEX,
    Availability,
)

COMPONENTS = ('link_encoder', 'motor_encoder', 'torque_sensor', 'current_sensor_1',
              'current_sensor_2', 'current_sensor_3', 'bus_voltage_sensor', 'inverter_motor',
              'power_source', 'command', 'mechanics', 'position_torque_sensors',
              'unknown') + tuple(f'comm:{g}' for g in GROUP_NAMES)
HOLD_S = 0.5
#: verdicts that name a class of components; a held verdict inside the class is kept (the
#: specific one was isolated from a more telling pattern, e.g. the transient at the onset)
GENERIC = {'position_torque_sensors': {'link_encoder', 'motor_encoder', 'torque_sensor'},
           'unknown': set(COMPONENTS)}
#: a sensor fault makes the controller and the filters of the model residuals ring; while a
#: sensor verdict is held, the drive / mechanics patterns that follow are its consequence
SENSORS = {'link_encoder', 'motor_encoder', 'torque_sensor', 'current_sensor_1',
           'current_sensor_2', 'current_sensor_3', 'bus_voltage_sensor'}
CONSEQUENCE = {s: SENSORS for s in ('mechanics', 'inverter_motor', 'command',
                                    'position_torque_sensors')}

_I = RESIDUAL_INDEX
#: the model-based residuals (every one but the signal-based noise and jump checks)
_MODEL = tuple(i for n, i in RESIDUAL_INDEX.items() if n not in NOISE_RESIDUALS)
_BASES = np.array(CHANGE_BASE_INDEX)
_NB = len(CHANGE_BASE_INDEX)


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
    """
    raw_i = tuple(bool(flags[_I[n]]) for n in ('obs_i1', 'obs_i2', 'obs_i3'))
    return _suspect(effective(flags), raw_i, bool(line_observer))


@lru_cache(maxsize=8192)
def _suspect(f: tuple, raw_i: tuple, line_observer: bool) -> str:
    """The signature rules (module docstring), in order; ``raw_i``: the observer's own flags."""
    if not any(f):
        return ''
    # ---- the bus: its sensor against the currents it predicts
    if f[_I['lim_u_dc']] or _signal(f, 'u_dc'):
        return 'bus_voltage_sensor' if sum(raw_i) >= 2 else 'power_source'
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
    return 'current_sensor_' + '123'[int(np.argmax(obs_i))] if any(obs_i) else 'unknown'


def _position_suspect(f: tuple) -> str:
    """q^ (5.24) or a speed limit flags: the parity equation that stays quiet names the sensor."""
    par_none, par_q = f[_I['par_none']], f[_I['par_iso_q']]
    par_th, par_tj = f[_I['par_iso_theta_m']], f[_I['par_iso_tau_j']]
    quiet = [name for name, flag in (('link_encoder', par_q), ('motor_encoder', par_th),
                                     ('torque_sensor', par_tj)) if not flag]
    if len(quiet) == 1 and (par_none or sum((par_q, par_th, par_tj)) == 2):
        return quiet[0]
    if not f[_I['obs_q']]:
        # the position sensors agree: the joint really moves that fast
        return 'mechanics'
    if f[_I['lim_dtheta_m']] and not f[_I['lim_dq']] and not par_th:
        return 'motor_encoder'
    return 'position_torque_sensors'


def _drive_or_mechanics_suspect(f: tuple, line_observer: bool) -> str:
    """Consistent sensors: the command path, the inverter / motor, or the mechanics."""
    if f[_I['obs_tau_cmd']]:
        return 'command' if _command_path(f, line_observer) else 'inverter_motor'
    obs_i = _obs_i(f)
    if sum(obs_i) >= 2:
        return 'inverter_motor'
    if sum(obs_i) == 1:
        return f'current_sensor_{obs_i.index(True) + 1}'
    if _any(f, 'par_none', 'par_iso_q', 'par_iso_theta_m', 'par_iso_tau_j', 'obs_tau_ext',
            'obs_momentum', 'chg_obs_momentum', 'lim_tau_j', 'obs_tau_d', 'obs_tau_f',
            'est_k_rls', 'est_n_rls', 'spec_pos_amp', 'spec_dir_amp'):
        # the motor-side balance fails with the measured tau_J but holds with tau_J replaced by
        # K (theta_m/N - q) (5.54): the torque sensor (the idea of 5.4)
        if f[_I['par_none']] and f[_I['par_iso_q']] and f[_I['par_iso_theta_m']] \
                and not f[_I['par_iso_tau_j']]:
            return 'torque_sensor'
        return 'mechanics'
    if _any(f, 'lim_i1', 'lim_i2', 'lim_i3', 'lim_i_q', 'obs_tau_m'):
        return 'inverter_motor'
    return 'unknown'


class Isolator:
    """Per-sample verdicts with hold; :meth:`step` and :meth:`run` give identical results."""

    def __init__(self, availability: Availability, hold_s: float = HOLD_S) -> None:
        self.availability = availability
        self.hold_s = hold_s
        self._avail = np.array([g in availability.groups for g in GROUP_NAMES])
        self._line_observer = 'obs_i1' in availability.enabled
        self.reset()

    def reset(self) -> None:
        """Forget the held verdict."""
        self._verdict = ''
        self._until = -np.inf
        self._direct_until = -np.inf

    def _instant(self, flags, valid) -> str:
        if valid is not None:
            gaps = np.flatnonzero(self._avail & (np.asarray(valid) == 0))
            if gaps.size:
                return f'comm:{GROUP_NAMES[gaps[0]]}'
        return suspect(flags, self._line_observer)

    def _update(self, t: float, s: str) -> None:
        """Take the instant verdict ``s`` at ``t`` (non-empty).

        A generic verdict (a class) keeps a specific member held before; a consequence verdict
        keeps a sensor verdict that the flags produced directly within the last ``hold_s``; the
        verdict itself is held ``hold_s`` after the last flag.
        """
        held = self._verdict
        if held and t <= self._until and held in GENERIC.get(s, ()):
            pass                    # a class: the specific member isolated before stays
        elif held and t <= self._direct_until and held in CONSEQUENCE.get(s, ()):
            pass                    # the ringing after a sensor fault, for hold_s at most
        else:
            self._verdict = s
            self._direct_until = t + self.hold_s
        if s == held:
            self._direct_until = t + self.hold_s
        self._until = t + self.hold_s

    def step(self, t: float, flags: NDArray[np.bool_], valid=None) -> str:
        """Verdict at time ``t`` for one flag vector (``valid``: one flag per signal group)."""
        s = self._instant(flags, valid)
        if s:
            self._update(t, s)
        elif t > self._until:
            self._verdict = ''
        return self._verdict

    def run(self, t: NDArray[np.float64], flags: NDArray[np.bool_], valid=None) -> list:
        """Verdicts of every row (rows without flags or gaps are skipped quickly)."""
        out = [''] * len(t)
        active = flags.any(axis=1)
        if valid is not None:
            active = active | np.any(self._avail & (np.asarray(valid) == 0), axis=1)
        last = 0
        for j in np.flatnonzero(active):
            self._fill(out, t, last, j)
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
