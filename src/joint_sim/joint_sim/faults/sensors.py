"""Sensor faults (sensor node): encoder faults inside the model, then faults on the outputs."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math

import numpy as np

from joint_faults.catalogue import KINDS, FaultSpec
from joint_faults.schedule import Schedule, level, value
from joint_sim.params import JointParams
from joint_sim.plant.core import TR_TAU_J
from joint_sim.sensors import ENC_LINK, ENC_MOTOR, adc_code, adc_code_to_value
from joint_sim.faults.common import SENSOR_SLOTS, seeded_rng


@dataclass(frozen=True)
class _SensorSample:
    """One active sensor fault at one sample: the fault, its level and value, the slots."""

    spec: FaultSpec
    lev: float
    edge: bool
    t: float
    v: float
    meas: np.ndarray
    true_vec: np.ndarray
    a: int
    b: int | None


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
        a, b = SENSOR_SLOTS[spec.target]
        action = _SENSOR_ACTIONS.get(spec.kind)
        if action is not None:      # the encoder faults act inside the model (encoders())
            action(self, _SensorSample(spec, lev, edge, t, value(spec, t), meas, true_vec, a, b))

    def _adc_bit_stuck(self, s: _SensorSample) -> None:
        p = self.adc[s.spec.target]
        code = adc_code(s.meas[s.a], p)
        if code >= 0:
            bit = 1 << int(s.spec.aux_value('bit'))
            code = code | bit if int(s.spec.aux_value('level')) else code & ~bit
            s.meas[s.a] = adc_code_to_value(code, p)

    def _zero(self, s: _SensorSample) -> None:
        s.meas[s.a] = 0.0
        if s.b is not None:
            s.meas[s.b] = 0.0

    def _torque_positioning(self, s: _SensorSample) -> None:
        s.meas[s.a] *= math.cos(s.v)

    def _torque_overrange(self, s: _SensorSample) -> None:
        if abs(s.true_vec[TR_TAU_J]) > s.spec.aux_value('range'):
            self._latched.add(s.spec.id)
        if s.spec.id in self._latched:
            s.meas[s.a] = s.spec.aux_value('gain') * s.meas[s.a] + s.spec.magnitude

    def _drift(self, s: _SensorSample) -> None:
        s.meas[s.a] += s.spec.magnitude * (s.t - s.spec.start_s)

    def _gain(self, s: _SensorSample) -> None:
        s.meas[s.a] *= s.v
        if s.b is not None:
            s.meas[s.b] *= s.v

    def _offset(self, s: _SensorSample) -> None:
        s.meas[s.a] += s.v

    def _noise(self, s: _SensorSample) -> None:
        rng = self._rngs.setdefault(s.spec.id, seeded_rng(s.spec, 2))
        s.meas[s.a] += s.v * rng.standard_normal()

    def _hold(self, s: _SensorSample) -> None:
        held = self._held.get(s.spec.id)
        if held is not None:
            s.meas[s.a] = held[0]
            if s.b is not None:
                s.meas[s.b] = held[1]

    def _peak(self, s: _SensorSample) -> None:
        if s.edge:                    # the first sample of each on-interval
            s.meas[s.a] += s.spec.magnitude

    def _calibration(self, s: _SensorSample) -> None:
        s.meas[s.a] = s.v * s.meas[s.a] + s.spec.aux_value('offset') * s.lev
        if s.b is not None:
            s.meas[s.b] *= s.v


#: what each output-side sensor fault kind does to the measurement slots
_SENSOR_ACTIONS: dict[str, Callable[[SensorFaults, _SensorSample], None]] = {
    'adc_bit_stuck': SensorFaults._adc_bit_stuck,
    'current_burned': SensorFaults._zero,
    'sensor_zero': SensorFaults._zero,
    'torque_positioning': SensorFaults._torque_positioning,
    'torque_overrange': SensorFaults._torque_overrange,
    'position_shift': SensorFaults._drift,
    'sensor_drift': SensorFaults._drift,
    'sensor_gain': SensorFaults._gain,
    'sensor_offset': SensorFaults._offset,
    'sensor_noise': SensorFaults._noise,
    'sensor_hold': SensorFaults._hold,
    'sensor_peak': SensorFaults._peak,
    'sensor_calibration': SensorFaults._calibration,
}


