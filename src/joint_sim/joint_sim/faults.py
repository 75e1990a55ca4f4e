"""Where the faults act: the plant, the sensor outputs, the messages, the command.

Pure numpy (no rclpy).  The catalogue and the schedule are ``joint_faults``'; the effects live
here, next to the models they act on.  Each class follows one
:class:`~joint_faults.schedule.Schedule` and is evaluated once per sample, so the offline
simulation (:class:`Injector` with ``simulate(..., faults=...)``) and the graph's nodes produce
the same faulty signals from the same schedule:

- :class:`PlantFaults` (plant node): switch health, leg enables, the plant-fault vector ``pf``
  and, for winding faults, a re-discretized kernel (thesis 4.2.2-4.2.4, 3.2.10);
- :class:`SensorFaults` (sensor node): encoder line/decoder faults *inside* the sensor model,
  then ADC, current-sensor, torque-sensor and general faults on its outputs (thesis Fig. 4.12);
- :class:`CommFaults` (sensor node): what happens to each sensor topic's messages;
- :class:`CommandFaults` (plant node): late or missing controller commands.

Random parts (extra noise, drops, bus noise) draw from generators seeded by the fault itself
(``seed`` and id), never from the run's own noise streams: a fault-free schedule reproduces
the fault-free run bit for bit.
"""
from __future__ import annotations

import math
import zlib
from collections import deque

import numpy as np

from joint_faults.catalogue import KINDS, FaultSpec
from joint_faults.schedule import Schedule, level, value
from joint_sim.params import JointParams
from joint_sim.plant.core import (PF_FRIC_GAIN_L, PF_FRIC_GAIN_M, PF_GEAR_BROKEN, PF_LEAK_G,
                                  PF_LINK_BLOCKED, PF_MOTOR_BLOCKED, PF_RATCHET_NM,
                                  PF_RATCHET_STEP, PF_RIPPLE_GAIN, PF_RIPPLE_POS,
                                  PF_RIPPLE_WIDTH, PF_SHORT_PAIR, PF_UDC_DELTA, PF_UDC_SCALE,
                                  PF_WEAR_NM, PF_WEAR_ORDER, PlantKernelParams,
                                  no_plant_faults, phase_fault_kernel, plant_kernel)
from joint_sim.plant.inverter import SW_CLOSED, SW_IDLE, SW_OK, SW_OPEN
from joint_sim.plant.core import TR_TAU_J
from joint_sim.sensors import (ENC_LINK, ENC_MOTOR, M_DQ, M_DTHETA_M, M_I1, M_I2, M_I3, M_Q,
                               M_TAU_J, M_THETA_M, M_UDC, adc_code, adc_code_to_value)

#: measured slots of each sensor target: (value slot, velocity slot or None)
SENSOR_SLOTS = {'q': (M_Q, M_DQ), 'theta_m': (M_THETA_M, M_DTHETA_M), 'tau_j': (M_TAU_J, None),
                'i1': (M_I1, None), 'i2': (M_I2, None), 'i3': (M_I3, None),
                'u_dc': (M_UDC, None)}
#: measured slots carried by each sensor topic (short names of joint_msgs_py.interface)
TOPIC_SLOTS = {'motor_encoder': (M_THETA_M, M_DTHETA_M), 'link_encoder': (M_Q, M_DQ),
               'joint_torque': (M_TAU_J,), 'line_currents': (M_I1, M_I2, M_I3),
               'bus_voltage': (M_UDC,)}
PHASE_BREAK_R_FACTOR = 1e9


def _rng(spec: FaultSpec, salt: int = 0) -> np.random.Generator:
    return np.random.default_rng([spec.seed, int(spec.aux_value('seed')) if 'seed' in
                                  KINDS[spec.kind].aux else 0, zlib.crc32(spec.id.encode()),
                                  salt])


def _switch_index(target: str) -> int:
    return int(target[1:]) - 1          # s1..s6 -> health[0..5] (odd numbers: high side)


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

    def at(self, t: float):
        """``(kernel, health, enabled, pf)`` for the period starting at ``t``."""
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
        r_scale = [1.0, 1.0, 1.0]
        turns = [1.0, 1.0, 1.0]
        for spec in self.schedule.faults:
            lev = level(spec, t)
            if lev <= 0.0 or KINDS[spec.kind].acts_in != 'plant':
                continue
            kind, tg = spec.kind, spec.target
            v = value(spec, t)
            if kind == 'inverter_shutdown':
                self.enabled[:] = False
            elif kind == 'switch_open':
                health[_switch_index(tg)] = SW_OPEN
            elif kind in ('switch_closed', 'switch_short'):
                health[_switch_index(tg)] = SW_CLOSED
            elif kind in ('balanced_closed', 'balanced_short'):
                health[(0 if tg == 'odd' else 1)::2] = SW_CLOSED
            elif kind == 'switch_idle':
                health[_switch_index(tg)] = SW_IDLE
            elif kind == 'phase_break':
                r_scale[('ab', 'bc', 'ca').index(tg)] = PHASE_BREAK_R_FACTOR
            elif kind == 'winding_short':
                turns[('ab', 'bc', 'ca').index(tg)] = 1.0 - v
            elif kind == 'phase_short':
                pf[PF_SHORT_PAIR] = ('ab', 'bc', 'ca').index(tg)
            elif kind == 'side_current':
                pf[PF_LEAK_G + ('a', 'b', 'c').index(tg)] = lev / spec.magnitude
            elif kind == 'gear_break':
                pf[PF_GEAR_BROKEN] = 1.0
            elif kind == 'link_blocked':
                pf[PF_LINK_BLOCKED] = 1.0
            elif kind == 'motor_blocked':
                pf[PF_MOTOR_BLOCKED] = 1.0
            elif kind == 'friction_gain':
                pf[PF_FRIC_GAIN_M if tg == 'motor' else PF_FRIC_GAIN_L] = v
            elif kind == 'torque_ripple':
                pf[PF_RIPPLE_GAIN] = v
                pf[PF_RIPPLE_POS] = spec.aux_value('position')
                pf[PF_RIPPLE_WIDTH] = spec.aux_value('width')
            elif kind == 'bearing_wear':
                pf[PF_WEAR_NM] = v
                pf[PF_WEAR_ORDER] = spec.aux_value('order')
            elif kind == 'ratcheting':
                pf[PF_RATCHET_NM] = spec.magnitude
                pf[PF_RATCHET_STEP] = spec.aux_value('step')
            elif kind == 'bus_noise':
                rng = self._bus_rng.setdefault(spec.id, _rng(spec, 1))
                pf[PF_UDC_DELTA] += v * rng.standard_normal()
            elif kind == 'bus_drop':
                pf[PF_UDC_SCALE] *= 1.0 - v
            elif kind == 'bus_shutdown':
                pf[PF_UDC_SCALE] = 0.0
        key = (tuple(r_scale), tuple(turns))
        if key == ((1.0,) * 3, (1.0,) * 3):
            kernel = self.pk0
        else:
            kernel = self._kernels.get(key)
            if kernel is None:
                kernel = phase_fault_kernel(self.pk0, self.params, r_scale, turns)
                self._kernels[key] = kernel
        return kernel, health, self.enabled, pf


class SensorFaults:
    """Sensor faults of a schedule: encoder lines/decoder inside the model, then the outputs."""

    def __init__(self, params: JointParams, schedule: Schedule | None = None) -> None:
        self.params = params
        sk = params.sensors.kernel()
        self.adc = {'tau_j': sk.torque.analog, 'i1': sk.current, 'i2': sk.current,
                    'i3': sk.current, 'u_dc': sk.bus_voltage}
        self.schedule = schedule or Schedule()
        self.line_force = np.full((2, 3), -1, dtype=np.int64)
        self.freeze = np.zeros(2, dtype=np.int64)
        self.last_out = np.full(9, math.nan)
        self._held: dict[str, tuple] = {}
        self._prev_level: dict[str, float] = {}
        self._latched: set[str] = set()
        self._rngs: dict[str, np.random.Generator] = {}

    def set_schedule(self, schedule: Schedule) -> None:
        self.schedule = schedule

    def encoders(self, t: float):
        """``(line_force, freeze)`` arrays for the sensor bank at ``t``."""
        self.line_force[:] = -1
        self.freeze[:] = 0
        for spec in self.schedule.faults:
            if spec.kind not in ('encoder_skip', 'encoder_line_loss') or level(spec, t) <= 0:
                continue
            enc = ENC_LINK if spec.target == 'q' else ENC_MOTOR
            if spec.kind == 'encoder_skip':
                self.freeze[enc] = 1
            else:
                self.line_force[enc, int(spec.aux_value('line'))] = 0     # held LOW
        return self.line_force, self.freeze

    def apply(self, t: float, meas: np.ndarray, true_vec: np.ndarray) -> None:
        """Turn the sensor models' outputs ``meas`` (M_* slots) into the faulty ones, in place.

        ``true_vec`` (TR_* slots) is used only by the over-range fault (it deforms the sensor
        when the *true* torque exceeds its range).
        """
        order = ('adc', 'current', 'torque', 'position', 'sensor')
        active = [(s, level(s, t)) for s in self.schedule.faults
                  if KINDS[s.kind].acts_in == 'sensors']
        edges = {}
        for spec, lev in active:
            prev = self._prev_level.get(spec.id, 0.0)
            self._prev_level[spec.id] = lev
            edges[spec.id] = lev > 0.0 and prev <= 0.0
            if spec.kind == 'sensor_hold' and edges[spec.id]:
                a, b = SENSOR_SLOTS[spec.target]
                self._held[spec.id] = (self.last_out[a], self.last_out[b] if b is not None
                                       else math.nan)
        for group in order:
            for spec, lev in active:
                if lev <= 0.0 or KINDS[spec.kind].group != group:
                    continue
                self._one(spec, lev, edges[spec.id], t, meas, true_vec)
        self.last_out[:] = meas

    def _one(self, spec: FaultSpec, lev: float, edge: bool, t: float, meas: np.ndarray,
             true_vec: np.ndarray) -> None:
        kind = spec.kind
        a, b = SENSOR_SLOTS[spec.target]
        v = value(spec, t)
        if kind == 'adc_bit_stuck':
            p = self.adc[spec.target]
            code = adc_code(meas[a], p)
            if code >= 0:
                bit = 1 << int(spec.aux_value('bit'))
                code = code | bit if int(spec.aux_value('level')) else code & ~bit
                meas[a] = adc_code_to_value(code, p)
        elif kind in ('current_burned', 'sensor_zero'):
            meas[a] = 0.0
            if b is not None:
                meas[b] = 0.0
        elif kind == 'torque_positioning':
            meas[a] *= math.cos(v)
        elif kind == 'torque_overrange':
            if abs(true_vec[TR_TAU_J]) > spec.aux_value('range'):
                self._latched.add(spec.id)
            if spec.id in self._latched:
                meas[a] = spec.aux_value('gain') * meas[a] + spec.magnitude
        elif kind in ('position_shift', 'sensor_drift'):
            meas[a] += spec.magnitude * (t - spec.start_s)
        elif kind == 'sensor_gain':
            meas[a] *= v
            if b is not None:
                meas[b] *= v
        elif kind == 'sensor_offset':
            meas[a] += v
        elif kind == 'sensor_noise':
            rng = self._rngs.setdefault(spec.id, _rng(spec, 2))
            meas[a] += v * rng.standard_normal()
        elif kind == 'sensor_hold':
            held = self._held.get(spec.id)
            if held is not None:
                meas[a] = held[0]
                if b is not None:
                    meas[b] = held[1]
        elif kind == 'sensor_peak':
            if edge:                    # the first sample of each on-interval
                meas[a] += spec.magnitude
        elif kind == 'sensor_calibration':
            meas[a] = v * meas[a] + spec.aux_value('offset') * lev
            if b is not None:
                meas[b] *= v


class CommFaults:
    """Message faults on the sensor topics: what is delivered in each period."""

    def __init__(self, dt_s: float, schedule: Schedule | None = None) -> None:
        self.dt = dt_s
        self.schedule = schedule or Schedule()
        self._queue: dict[str, deque] = {t: deque() for t in TOPIC_SLOTS}
        self._last: dict[str, tuple] = {}
        self._stale: dict[str, tuple] = {}
        self._held: dict[str, tuple | None] = {}
        self._rngs: dict[str, np.random.Generator] = {}

    def set_schedule(self, schedule: Schedule) -> None:
        self.schedule = schedule

    def _fault(self, topic: str, t: float) -> FaultSpec | None:
        for spec in self.schedule.faults:
            if spec.target == topic and KINDS[spec.kind].acts_in == 'comm' and \
                    level(spec, t) > 0.0:
                return spec
        return None

    def deliver(self, k: int, t: float, topic: str, sample: tuple) -> list[tuple]:
        """Messages of ``topic`` to deliver in period ``k``: ``[(stamp_k, values), ...]``.

        ``sample`` is this period's message content (its stamp is ``k``), in delivery order.
        """
        spec = self._fault(topic, t)
        queue = self._queue[topic]
        out: list[tuple] = []
        kind = spec.kind if spec is not None else None
        if kind != 'msg_stale':
            self._stale.pop(topic, None)
        if kind != 'msg_reorder' and self._held.get(topic) is not None:
            out.append(self._held[topic])       # a pair cut short by the fault's end
            self._held[topic] = None
        msg = (k, sample)
        if kind == 'cable_break':
            msg = None
        elif kind == 'msg_drop':
            rng = self._rngs.setdefault(spec.id, _rng(spec, 3))
            if rng.random() < spec.magnitude:
                msg = None
        elif kind == 'msg_stale':
            if topic not in self._stale:
                self._stale[topic] = self._last.get(topic, msg)
            msg = self._stale[topic]
        elif kind == 'msg_reorder':
            held = self._held.get(topic)
            if held is None:
                self._held[topic] = msg
                msg = None
            else:
                out.append(msg)
                msg = held
                self._held[topic] = None
        delay = max(1, round(spec.magnitude / self.dt)) if kind == 'msg_delay' else 0
        if msg is not None:
            queue.append((k + delay, msg))
        if queue and queue[0][0] <= k:
            due = [item for item in queue if item[0] <= k]
            due.sort(key=lambda item: item[0])      # stable: in sending order per due time
            out.extend(m for _, m in due)
            kept = [item for item in queue if item[0] > k]
            queue.clear()
            queue.extend(kept)
        if out:
            self._last[topic] = out[-1]
        return out


class CommandFaults:
    """Late or missing controller commands, as the drive receives them."""

    def __init__(self, dt_s: float, schedule: Schedule | None = None) -> None:
        self.dt = dt_s
        self.schedule = schedule or Schedule()
        self._history: deque = deque(maxlen=100001)
        self._applied = 0.0

    def set_schedule(self, schedule: Schedule) -> None:
        self.schedule = schedule

    def apply(self, k: int, t: float, tau: float) -> float:
        """The torque the drive applies in period ``k`` when the controller sent ``tau``."""
        self._history.append(tau)
        for spec in self.schedule.faults:
            if spec.target != 'command' or level(spec, t) <= 0.0:
                continue
            if spec.kind == 'command_missing':
                return self._applied
            if spec.kind == 'command_late':
                d = max(1, round(spec.magnitude / self.dt))
                if len(self._history) > d:
                    self._applied = self._history[-1 - d]
                return self._applied
        self._applied = tau
        return tau


__all__ = ['PlantFaults', 'SensorFaults', 'CommFaults', 'CommandFaults', 'Injector',
           'SENSOR_SLOTS', 'TOPIC_SLOTS']


class Injector:
    """All four fault layers of one schedule, as the offline loop's hooks (``FaultHooks``)."""

    def __init__(self, params: JointParams, schedule: Schedule) -> None:
        self.schedule = schedule
        self.plant_faults = PlantFaults(params, schedule)
        self.sensor_faults = SensorFaults(params, schedule)
        self.comm = CommFaults(params.dt_control_s, schedule)
        self.commands = CommandFaults(params.dt_control_s, schedule)
        #: every sensor message as delivered: (period k, topic, stamp period, values), in order
        self.message_log: list[tuple] = []

    def plant(self, t: float):
        return self.plant_faults.at(t)

    def encoders(self, t: float):
        return self.sensor_faults.encoders(t)

    def sensors(self, t: float, meas: np.ndarray, true_vec: np.ndarray) -> None:
        self.sensor_faults.apply(t, meas, true_vec)

    def controller_view(self, k: int, t: float, meas: np.ndarray, view: np.ndarray) -> dict:
        flags = {}
        for topic, slots in TOPIC_SLOTS.items():
            got = self.comm.deliver(k, t, topic, tuple(float(meas[s]) for s in slots))
            flags[topic] = 1 if got else 0
            for stamp_k, values in got:
                self.message_log.append((k, topic, stamp_k, values))
            for _, values in got:           # the newest delivered message counts
                for s, v in zip(slots, values):
                    view[s] = v
        return flags

    def command(self, k: int, t: float, tau: float) -> float:
        return self.commands.apply(k, t, tau)
