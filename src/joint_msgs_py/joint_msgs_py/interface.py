"""The one interface module of the joint graph: names, message types, QoS, conversions.

Only common_interfaces types travel on the wire.  The topic, service and node names are defined
in :mod:`joint_msgs_py.names` (pure, for the cores that must not import rclpy) and the message
conversions in :mod:`joint_msgs_py.conversions`; this module re-exports both next to the QoS
profile of every topic, so a node takes all it needs from here.  The README has the table of
all topics.
"""
from __future__ import annotations

import os
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String

from joint_msgs_py.codec import frame_bytes
from joint_msgs_py.conversions import (
    InterfaceError, bus_voltage_msg, cdr_stamp_ns, clock_msg, command_drive_enabled, command_msg,
    command_off_msg,
    command_reference, command_value, diagnostics_msg, duty_trace_values, fdi_action_msg,
    fdi_action_values, fdi_residuals_msg, fdi_residuals_values, fdi_verdict_msg,
    fdi_verdict_state_msg, fdi_verdict_values, fill_joint_state, fill_sensor_msg, frame_counts,
    frame_msg, joint_state_fields, joint_state_msg,
    msg_class, named_vector_msg, named_vector_values, parameters_msg, restamp, sensor_msgs_of,
    sensor_values, set_duty_trace, stamp_ns, status_msg, time_msg, vector3_msg, vector3_values,
)
from joint_msgs_py.names import (
    ACTION_NONE, ACTION_SAFE_STOP, ACTION_TOLERATE_MOTOR_ENCODER, ACTION_WARN, FDI_ACTIONS,
    FDI_COMM_GROUP, FDI_DIAGNOSTIC_GROUPS, FDI_DIAGNOSTIC_TOPICS, FRAME_ID, JOINT_DRIVE, JOINT_LINK,
    JOINT_MOTOR, NODE_CONTROLLER, NODE_FAULTS, NODE_FDI, NODE_PLANT, NODE_PLAY, NODE_RECORDER,
    NODE_SENSORS, NODE_SUPERVISOR, NS_PER_S, QOS_RECORDER_DEPTH, SENSOR_TOPIC_NAMES, SENSOR_TOPICS,
    SERVICE_FAULT_CLEAR, SERVICE_FAULT_INJECT, SERVICE_FAULT_LIST, SERVICE_FAULT_LOAD,
    SERVICE_FAULT_REMOVE, STATE_HISTORY, STREAM_DEPTH, TOPIC_BUS_VOLTAGE, TOPIC_CLOCK,
    TOPIC_COMMAND,
    TOPIC_DIAGNOSTICS, TOPIC_DRIVE_STATE, TOPIC_FAULTS, TOPIC_FAULTS_HISTORY, TOPIC_FDI_ACTION,
    TOPIC_FDI_ACTION_HISTORY, TOPIC_FDI_DIAGNOSTICS, TOPIC_FDI_FLAGS, TOPIC_FDI_RESIDUALS,
    TOPIC_FDI_VERDICT, TOPIC_FDI_VERDICT_HISTORY, TOPIC_JOINT_TORQUE,
    TOPIC_LINE_CURRENTS, TOPIC_LINK_ENCODER, TOPIC_MOTOR_ENCODER, TOPIC_PLANT_STATUS, TOPIC_READY,
    TOPIC_RUN_PARAMETERS, TOPIC_SENSOR_FRAME, TOPIC_TRUE_SIGNALS, TOPIC_TYPES,
)


# ----------------------------------------------------------------------------- transport
#: the Fast DDS profile of the graph's nodes (a deeper shared-memory port: see the file)
FASTDDS_PROFILES = str(Path(__file__).with_name('config') / 'fastdds_profiles.xml')


#: the environment variables that name a Fast DDS XML profile file: Fast DDS 2.x (Jazzy's)
#: reads the first only, Fast DDS 3.x (Kilted on) the second
FASTDDS_PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def use_fastdds_profiles(env: dict | None = None) -> str:
    """Point Fast DDS at :data:`FASTDDS_PROFILES` unless the environment names a profile file.

    A file named in either of :data:`FASTDDS_PROFILE_VARIABLES` is kept, and named in the
    other as well, so that both Fast DDS generations read the same file.  ``env`` defaults
    to this process's environment.  Returns the file in force.
    """
    env = os.environ if env is None else env
    chosen = next((env[v] for v in FASTDDS_PROFILE_VARIABLES if env.get(v)), FASTDDS_PROFILES)
    for var in FASTDDS_PROFILE_VARIABLES:
        if not env.get(var):
            env[var] = chosen
    return chosen


# ----------------------------------------------------------------------------- QoS
def _reliable(depth: int, durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


#: signal streams: reliable (lock-step and lossless recording need every sample), volatile;
#: STREAM_DEPTH samples of history (how long a reader may stall at 1 kHz without losing any)
QOS_STREAM = _reliable(STREAM_DEPTH, DurabilityPolicy.VOLATILE)
#: commands of the controller
QOS_COMMAND = _reliable(STREAM_DEPTH, DurabilityPolicy.VOLATILE)
#: latched state: late joiners get the last value (run parameters, the fault schedule, the
#: verdict, the action: the state topics of names.STATE_HISTORY)
QOS_LATCHED = _reliable(1, DurabilityPolicy.TRANSIENT_LOCAL)
#: a reader of /joint/ready: every node of the graph announces itself there, repeatedly, and a
#: KEEP_LAST history is shared by all writers of the topic (one instance: String has no key),
#: so with depth 1 one node's announcement can always overwrite another's before the reader
#: takes it (seen with the whole graph in one executor); the depth keeps every node's
QOS_READY_READER = _reliable(64, DurabilityPolicy.TRANSIENT_LOCAL)
#: the history topic of a latched state (names.STATE_HISTORY): latched with HISTORY_DEPTH
#: changes, so a reader gets every change, also one made before it matched; a reliable
#: KEEP_LAST writer of depth 1 could drop a change that a slow reader has not acknowledged
#: when the next one comes (a verdict can change at consecutive samples)
HISTORY_DEPTH = 1000
QOS_HISTORY = _reliable(HISTORY_DEPTH, DurabilityPolicy.TRANSIENT_LOCAL)
#: /clock as rclpy's time source expects it
QOS_CLOCK = _reliable(STREAM_DEPTH, DurabilityPolicy.VOLATILE)

#: the QoS every publisher of a topic offers
TOPIC_QOS = {t: QOS_STREAM for t in TOPIC_TYPES}
TOPIC_QOS.update({TOPIC_CLOCK: QOS_CLOCK, TOPIC_RUN_PARAMETERS: QOS_LATCHED,
                  TOPIC_READY: QOS_LATCHED, TOPIC_COMMAND: QOS_COMMAND})
TOPIC_QOS.update({t: QOS_LATCHED for t in STATE_HISTORY})
TOPIC_QOS.update({h: QOS_HISTORY for h in STATE_HISTORY.values()})


def recorder_qos(topic: str) -> QoSProfile:
    """QoS for a recorder/monitor subscription of ``topic``: deep and reliable."""
    return _reliable(QOS_RECORDER_DEPTH, TOPIC_QOS.get(topic, QOS_STREAM).durability)


__all__ = ['ACTION_NONE', 'ACTION_SAFE_STOP', 'ACTION_TOLERATE_MOTOR_ENCODER', 'ACTION_WARN',
           'FDI_ACTIONS', 'FDI_COMM_GROUP', 'FDI_DIAGNOSTIC_GROUPS', 'FDI_DIAGNOSTIC_TOPICS',
           'FRAME_ID', 'JOINT_DRIVE', 'JOINT_LINK', 'JOINT_MOTOR', 'NODE_CONTROLLER',
           'NODE_FAULTS', 'NODE_FDI', 'NODE_PLANT', 'NODE_PLAY', 'NODE_RECORDER', 'NODE_SENSORS',
           'NODE_SUPERVISOR', 'NS_PER_S', 'QOS_RECORDER_DEPTH', 'SENSOR_TOPICS',
           'SENSOR_TOPIC_NAMES', 'SERVICE_FAULT_CLEAR', 'SERVICE_FAULT_INJECT',
           'SERVICE_FAULT_LIST', 'SERVICE_FAULT_LOAD', 'SERVICE_FAULT_REMOVE', 'STREAM_DEPTH',
           'TOPIC_BUS_VOLTAGE', 'TOPIC_CLOCK', 'TOPIC_COMMAND', 'TOPIC_DIAGNOSTICS',
           'TOPIC_DRIVE_STATE', 'TOPIC_FAULTS', 'TOPIC_FAULTS_HISTORY', 'TOPIC_FDI_ACTION',
           'TOPIC_FDI_ACTION_HISTORY', 'TOPIC_FDI_DIAGNOSTICS', 'TOPIC_FDI_FLAGS',
           'TOPIC_FDI_RESIDUALS', 'TOPIC_FDI_VERDICT', 'TOPIC_FDI_VERDICT_HISTORY',
           'TOPIC_JOINT_TORQUE', 'STATE_HISTORY',
           'TOPIC_LINE_CURRENTS', 'TOPIC_LINK_ENCODER', 'TOPIC_MOTOR_ENCODER',
           'TOPIC_PLANT_STATUS', 'TOPIC_READY', 'TOPIC_RUN_PARAMETERS', 'TOPIC_SENSOR_FRAME',
           'TOPIC_TRUE_SIGNALS', 'TOPIC_TYPES', 'QOS_CLOCK', 'QOS_COMMAND', 'HISTORY_DEPTH',
           'QOS_HISTORY', 'QOS_LATCHED', 'QOS_READY_READER', 'QOS_STREAM', 'TOPIC_QOS',
           'recorder_qos', 'FASTDDS_PROFILES', 'FASTDDS_PROFILE_VARIABLES',
           'use_fastdds_profiles',
           'InterfaceError', 'msg_class', 'time_msg', 'stamp_ns', 'restamp', 'fill_joint_state',
           'clock_msg', 'named_vector_msg', 'named_vector_values', 'set_duty_trace',
           'duty_trace_values', 'joint_state_msg', 'joint_state_fields', 'vector3_msg',
           'vector3_values', 'bus_voltage_msg', 'cdr_stamp_ns', 'command_msg', 'command_value',
           'command_reference', 'sensor_msgs_of', 'fill_sensor_msg', 'frame_msg', 'frame_bytes',
           'frame_counts',
           'sensor_values', 'status_msg', 'fdi_residuals_msg', 'fdi_residuals_values',
           'fdi_verdict_msg', 'fdi_verdict_state_msg', 'fdi_verdict_values', 'diagnostics_msg',
           'command_off_msg',
           'command_drive_enabled', 'fdi_action_msg', 'fdi_action_values', 'parameters_msg',
           'Clock', 'DiagnosticArray', 'Header', 'JointState', 'String']
