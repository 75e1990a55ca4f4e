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
from joint_sim.faults.common import PHASE_BREAK_R_FACTOR, SENSOR_SLOTS, TOPIC_SLOTS
from joint_sim.faults.injector import Injector
from joint_sim.faults.messages import CommandFaults, CommFaults
from joint_sim.faults.plant import PlantFaults, PlantPeriodFaults
from joint_sim.faults.sensors import SensorFaults

__all__ = ['CommFaults', 'CommandFaults', 'Injector', 'PHASE_BREAK_R_FACTOR', 'PlantFaults',
           'PlantPeriodFaults', 'SENSOR_SLOTS', 'SensorFaults', 'TOPIC_SLOTS']
