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

from joint_fdi.signals import GROUP_NAMES, RESIDUAL_INDEX, Availability

COMPONENTS = ('link_encoder', 'motor_encoder', 'torque_sensor', 'current_sensor_1',
              'current_sensor_2', 'current_sensor_3', 'inverter_motor', 'mechanics',
              'position_torque_sensors', 'unknown') + tuple(f'comm:{g}' for g in GROUP_NAMES)
HOLD_S = 0.5
#: verdicts that name a class of components; a held verdict inside the class is kept (the
#: specific one was isolated from a more telling pattern, e.g. the transient at the onset)
GENERIC = {'position_torque_sensors': {'link_encoder', 'motor_encoder', 'torque_sensor'},
           'unknown': set(COMPONENTS)}

_I = RESIDUAL_INDEX


def _any(f: tuple, *names: str) -> bool:
    return any(f[_I[n]] for n in names)


@lru_cache(maxsize=4096)
def suspect(f: tuple) -> str:
    """The component the flag pattern ``f`` (one bool per residual) points to; '' if none."""
    if not any(f):
        return ''
    obs_i = [f[_I['obs_i1']], f[_I['obs_i2']], f[_I['obs_i3']]]
    par_i = [f[_I['par_iso_i1']], f[_I['par_iso_i2']], f[_I['par_iso_i3']]]
    if f[_I['lim_i_sum']]:
        if sum(obs_i) == 1:
            return f'current_sensor_{obs_i.index(True) + 1}'
        if sum(par_i) == 2:
            return f'current_sensor_{par_i.index(False) + 1}'
        if sum(obs_i) == 3:
            return 'inverter_motor'
        return 'current_sensor_' + '123'[int(np.argmax(obs_i))] if any(obs_i) else 'unknown'
    par_none, par_q = f[_I['par_none']], f[_I['par_iso_q']]
    par_th, par_tj = f[_I['par_iso_theta_m']], f[_I['par_iso_tau_j']]
    if f[_I['obs_q']] or _any(f, 'lim_dq', 'lim_dtheta_m'):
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
    if sum(obs_i) >= 2 or f[_I['obs_tau_cmd']]:
        return 'inverter_motor'
    if sum(obs_i) == 1:
        return f'current_sensor_{obs_i.index(True) + 1}'
    if _any(f, 'par_none', 'par_iso_q', 'par_iso_theta_m', 'par_iso_tau_j', 'obs_tau_ext',
            'lim_tau_j', 'obs_tau_d', 'obs_tau_f', 'est_k_rls', 'est_n_rls'):
        if par_none and not par_tj and f[_I['est_k_rls']]:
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
        self.reset()

    def reset(self) -> None:
        """Forget the held verdict."""
        self._verdict = ''
        self._until = -np.inf

    def _instant(self, flags, valid) -> str:
        if valid is not None:
            gaps = np.flatnonzero(self._avail & (np.asarray(valid) == 0))
            if gaps.size:
                return f'comm:{GROUP_NAMES[gaps[0]]}'
        return suspect(tuple(bool(x) for x in flags))

    @staticmethod
    def _merge(held: str, held_until: float, t: float, s: str) -> str:
        """The verdict after ``s`` at ``t``: a generic ``s`` keeps a specific held verdict."""
        if held and t <= held_until and held in GENERIC.get(s, ()):
            return held
        return s

    def step(self, t: float, flags: NDArray[np.bool_], valid=None) -> str:
        """Verdict at time ``t`` for one flag vector (``valid``: one flag per signal group)."""
        s = self._instant(flags, valid)
        if s:
            self._verdict = self._merge(self._verdict, self._until, t, s)
            self._until = t + self.hold_s
        elif t > self._until:
            self._verdict = ''
        return self._verdict

    def run(self, t: NDArray[np.float64], flags: NDArray[np.bool_], valid=None) -> list:
        """Verdicts of every row (rows without flags or gaps are skipped quickly)."""
        out = [''] * len(t)
        active = flags.any(axis=1)
        if valid is not None:
            active = active | np.any(self._avail & (np.asarray(valid) == 0), axis=1)
        verdict, until = self._verdict, self._until
        last = 0
        for j in np.flatnonzero(active):
            if verdict and last < j:
                stop = int(np.searchsorted(t, until, side='right'))
                stop = min(max(stop, last), j)
                for i in range(last, stop):
                    out[i] = verdict
                if stop < j:
                    verdict = ''
            s = self._instant(flags[j], None if valid is None else valid[j])
            if s:
                verdict, until = self._merge(verdict, until, t[j], s), t[j] + self.hold_s
            elif t[j] > until:
                verdict = ''
            out[j] = verdict
            last = j + 1
        if verdict and last < len(t):
            stop = int(np.searchsorted(t, until, side='right'))
            stop = min(max(stop, last), len(t))
            for i in range(last, stop):
                out[i] = verdict
            if stop < len(t):
                verdict = ''
        self._verdict, self._until = verdict, until
        return out
