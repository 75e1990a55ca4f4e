"""Plant faults (plant node): switch health, leg enables, the fault vector, phase kernels."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from joint_faults.catalogue import KINDS, FaultSpec
from joint_faults.schedule import Schedule, level, value
from joint_sim.params import JointParams
from joint_sim.plant.core import (
    PF_FRIC_GAIN_L, PF_FRIC_GAIN_M, PF_GEAR_BROKEN, PF_LEAK_G, PF_LINK_BLOCKED, PF_MOTOR_BLOCKED,
    PF_RATCHET_NM, PF_RATCHET_STEP, PF_RIPPLE_GAIN, PF_RIPPLE_POS, PF_RIPPLE_WIDTH, PF_SHORT_PAIR,
    PF_UDC_DELTA, PF_UDC_SCALE, PF_WEAR_NM, PF_WEAR_ORDER, PlantKernelParams, no_plant_faults,
    phase_fault_kernel, plant_kernel,
)
from joint_sim.plant.inverter import SW_CLOSED, SW_IDLE, SW_OK, SW_OPEN
from joint_sim.faults.common import PHASE_BREAK_R_FACTOR, seeded_rng


def _switch_index(target: str) -> int:
    return int(target[1:]) - 1          # s1..s6 -> health[0..5] (odd numbers: high side)


@dataclass
class _PlantPeriod:
    """What the plant faults active in one period set: switch health, phases, fault slots."""

    health: np.ndarray
    enabled: np.ndarray
    pf: np.ndarray
    r_scale: list[float]
    turns: list[float]
    bus_rng: dict[str, np.random.Generator]


_PHASES = ('ab', 'bc', 'ca')
_LEGS = ('a', 'b', 'c')


def _set_slot(slot: int, what: str = 'one') -> Callable:
    """Return the action that sets fault slot ``slot`` to 1 or to the fault's value ``v``."""
    def act(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
        st.pf[slot] = 1.0 if what == 'one' else v
    return act


def _switch_health(code: int) -> Callable:
    """Return the action that gives the targeted switch the health ``code``."""
    def act(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
        st.health[_switch_index(spec.target)] = code
    return act


def _shutdown(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.enabled[:] = False


def _balanced(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.health[(0 if spec.target == 'odd' else 1)::2] = SW_CLOSED


def _phase_break(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.r_scale[_PHASES.index(spec.target)] = PHASE_BREAK_R_FACTOR


def _winding_short(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.turns[_PHASES.index(spec.target)] = 1.0 - v


def _phase_short(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.pf[PF_SHORT_PAIR] = _PHASES.index(spec.target)


def _side_current(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.pf[PF_LEAK_G + _LEGS.index(spec.target)] = lev / spec.magnitude


def _friction_gain(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.pf[PF_FRIC_GAIN_M if spec.target == 'motor' else PF_FRIC_GAIN_L] = v


def _torque_ripple(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.pf[PF_RIPPLE_GAIN] = v
    st.pf[PF_RIPPLE_POS] = spec.aux_value('position')
    st.pf[PF_RIPPLE_WIDTH] = spec.aux_value('width')


def _bearing_wear(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.pf[PF_WEAR_NM] = v
    st.pf[PF_WEAR_ORDER] = spec.aux_value('order')


def _ratcheting(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.pf[PF_RATCHET_NM] = spec.magnitude
    st.pf[PF_RATCHET_STEP] = spec.aux_value('step')


def _bus_noise(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    rng = st.bus_rng.setdefault(spec.id, seeded_rng(spec, 1))
    st.pf[PF_UDC_DELTA] += v * rng.standard_normal()


def _bus_drop(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.pf[PF_UDC_SCALE] *= 1.0 - v


def _bus_shutdown(st: _PlantPeriod, spec: FaultSpec, lev: float, v: float) -> None:
    st.pf[PF_UDC_SCALE] = 0.0


#: what each plant fault kind does in a period where it is active
_PLANT_ACTIONS: dict[str, Callable[[_PlantPeriod, FaultSpec, float, float], None]] = {
    'inverter_shutdown': _shutdown,
    'switch_open': _switch_health(SW_OPEN),
    'switch_closed': _switch_health(SW_CLOSED),
    'switch_short': _switch_health(SW_CLOSED),
    'balanced_closed': _balanced,
    'balanced_short': _balanced,
    'switch_idle': _switch_health(SW_IDLE),
    'phase_break': _phase_break,
    'winding_short': _winding_short,
    'phase_short': _phase_short,
    'side_current': _side_current,
    'gear_break': _set_slot(PF_GEAR_BROKEN),
    'link_blocked': _set_slot(PF_LINK_BLOCKED),
    'motor_blocked': _set_slot(PF_MOTOR_BLOCKED),
    'friction_gain': _friction_gain,
    'torque_ripple': _torque_ripple,
    'bearing_wear': _bearing_wear,
    'ratcheting': _ratcheting,
    'bus_noise': _bus_noise,
    'bus_drop': _bus_drop,
    'bus_shutdown': _bus_shutdown,
    # the command faults act on the plant's input: CommandFaults carries them out
    'command_missing': lambda st, spec, lev, v: None,
    'command_late': lambda st, spec, lev, v: None,
}


class PlantPeriodFaults(NamedTuple):
    """The plant faults of one control period, as ``advance_period`` takes them.

    The kernel parameters (with the phase faults), switch health, leg enables, fault slots.
    """

    kernel: PlantKernelParams
    health: np.ndarray
    enabled: np.ndarray
    pf: np.ndarray


class PlantFaults:
    """Plant-side faults of a schedule, evaluated per control period."""

    def __init__(self, params: JointParams, schedule: Schedule | None = None,
                 kernel: PlantKernelParams | None = None) -> None:
        self.params = params
        self.pk0 = kernel if kernel is not None else plant_kernel(params)
        self.schedule = schedule or Schedule()
        self.pf = no_plant_faults()
        self.health = np.zeros(6, dtype=np.int64)
        self.enabled = np.ones(3, dtype=np.bool_)
        self._kernels: dict = {}
        self._bus_rng: dict[str, np.random.Generator] = {}

    def set_schedule(self, schedule: Schedule) -> None:
        self.schedule = schedule

    def at(self, t: float) -> PlantPeriodFaults:
        """The plant faults of the period starting at ``t`` [s]."""
        pf = self.pf
        healthy = no_plant_faults()
        for slot in (PF_UDC_SCALE, PF_UDC_DELTA, PF_SHORT_PAIR, PF_GEAR_BROKEN, PF_LINK_BLOCKED,
                     PF_MOTOR_BLOCKED, PF_FRIC_GAIN_M, PF_FRIC_GAIN_L, PF_RIPPLE_GAIN,
                     PF_RIPPLE_POS, PF_RIPPLE_WIDTH, PF_WEAR_NM, PF_WEAR_ORDER, PF_RATCHET_NM,
                     PF_RATCHET_STEP):
            pf[slot] = healthy[slot]
        pf[PF_LEAK_G:PF_LEAK_G + 3] = 0.0
        health = self.health
        health[:] = SW_OK
        self.enabled[:] = True
        period = _PlantPeriod(health, self.enabled, pf, [1.0, 1.0, 1.0], [1.0, 1.0, 1.0],
                              self._bus_rng)
        for spec in self.schedule.faults:
            lev = level(spec, t)
            if lev <= 0.0 or KINDS[spec.kind].acts_in != 'plant':
                continue
            _PLANT_ACTIONS[spec.kind](period, spec, lev, value(spec, t))
        r_scale, turns = period.r_scale, period.turns
        key = (tuple(r_scale), tuple(turns))
        if key == ((1.0,) * 3, (1.0,) * 3):
            kernel = self.pk0
        else:
            kernel = self._kernels.get(key)
            if kernel is None:
                kernel = phase_fault_kernel(self.pk0, self.params, r_scale, turns)
                self._kernels[key] = kernel
        return PlantPeriodFaults(kernel, health, self.enabled, pf)


