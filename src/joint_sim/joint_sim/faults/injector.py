"""All four fault layers of one schedule as the offline loop's hooks."""
from __future__ import annotations

import numpy as np

from joint_faults.schedule import Schedule
from joint_sim.params import JointParams
from joint_sim.faults.common import TOPIC_SLOTS
from joint_sim.faults.messages import CommandFaults, CommFaults
from joint_sim.faults.plant import PlantFaults
from joint_sim.faults.sensors import SensorFaults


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
