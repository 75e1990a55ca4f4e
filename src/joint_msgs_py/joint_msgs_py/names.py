"""The joint graph's names: topics, services, nodes, joints, message types, FDI groups, actions.

Pure constants (no rclpy, no message packages), so that the pure cores (the FDI, the controller,
fault management) take their names from here instead of keeping copies.
:mod:`joint_msgs_py.interface` re-exports every name of this module next to the QoS profiles
and the message conversions.  The README has the table of all topics.
"""
from __future__ import annotations

# ----------------------------------------------------------------------------- topic names
TOPIC_CLOCK = '/clock'
TOPIC_RUN_PARAMETERS = '/joint/run/parameters'      # std_msgs/String (YAML), latched
TOPIC_PLANT_STATUS = '/joint/plant/status'          # diagnostic_msgs/DiagnosticArray
TOPIC_READY = '/joint/ready'                        # std_msgs/String node name, latched
# plant: true signals ("*" in the thesis), published each control period at t_k
TOPIC_TRUE_SIGNALS = '/joint/true/signals'          # named vector: every true signal
TOPIC_DRIVE_STATE = '/joint/drive/state'            # named vector: duties, i_q, ... of period k;
#                                                     effort = the duty of each PWM period,
#                                                     leg-major (a..., b..., c...)
# sensor publishers: measured signals at t_k (behind the sensor models, thesis Fig. 4.12)
TOPIC_LINK_ENCODER = '/joint/sensors/link_encoder'    # JointState link: q, dq
TOPIC_MOTOR_ENCODER = '/joint/sensors/motor_encoder'  # JointState motor: theta_m, dtheta_m
TOPIC_JOINT_TORQUE = '/joint/sensors/joint_torque'    # JointState link: effort tau_J
TOPIC_LINE_CURRENTS = '/joint/sensors/line_currents'  # Vector3Stamped (i1, i2, i3)
TOPIC_BUS_VOLTAGE = '/joint/sensors/bus_voltage'      # BatteryState.voltage
# sensor bus frame: one per sample, after its messages; frame_id = "topic=n,..." (messages of
# each sensor topic delivered in this frame) -- the controller's cycle trigger
TOPIC_SENSOR_FRAME = '/joint/sensors/frame'          # std_msgs/Header
# torque controller
TOPIC_COMMAND = '/joint/command'    # JointState motor: effort tau_m,des; link: q_d, dq_d, ddq_d
# fault injection (joint_faults): the schedule of injected faults, the ground truth of a run
TOPIC_FAULTS = '/joint/faults/active'                # std_msgs/String (YAML), latched
#: every revision of the schedule (the ground truth of a run; see HISTORY_SUFFIX)
TOPIC_FAULTS_HISTORY = TOPIC_FAULTS + '/history'
SERVICE_FAULT_INJECT = '/joint/faults/inject'        # rcl_interfaces/srv/SetParameters
SERVICE_FAULT_REMOVE = '/joint/faults/remove'        # rcl_interfaces/srv/SetParameters (id)
SERVICE_FAULT_LOAD = '/joint/faults/load'            # rcl_interfaces/srv/SetParameters (path|yaml)
SERVICE_FAULT_CLEAR = '/joint/faults/clear'          # std_srvs/srv/Trigger
SERVICE_FAULT_LIST = '/joint/faults/list'            # std_srvs/srv/Trigger (YAML in message)

# fault detection and isolation (joint_fdi)
# residuals: JointState, name = residual (with unit), position = value (NaN: not evaluated),
# velocity = threshold, effort = flag (1.0 / 0.0)
TOPIC_FDI_RESIDUALS = '/joint/fdi/residuals'
TOPIC_FDI_FLAGS = '/joint/fdi/flags'           # named vector: a flag per method + comm (1 / 0)
# the verdict now: std_msgs/String, one short YAML line {stamp_ns, suspect, flagged: count};
# every change with the ranked suspects and the flagged residuals on its history topic
TOPIC_FDI_VERDICT = '/joint/fdi/verdict'
TOPIC_FDI_VERDICT_HISTORY = TOPIC_FDI_VERDICT + '/history'
TOPIC_FDI_DIAGNOSTICS = '/joint/fdi/diagnostics'  # prefix: /joint/fdi/diagnostics/<group>
TOPIC_DIAGNOSTICS = '/diagnostics'             # diagnostic_msgs/DiagnosticArray (ROS standard)
#: the FDI's diagnostic group of the communication (missing, late, malformed messages)
FDI_COMM_GROUP = 'communication'
#: the FDI's diagnostic groups: its methods (joint_fdi.core.signals.METHODS), then communication
FDI_DIAGNOSTIC_GROUPS = ('limits', 'estimation', 'observers', 'parity', 'change', 'signal',
                         FDI_COMM_GROUP)
FDI_DIAGNOSTIC_TOPICS = tuple(f'{TOPIC_FDI_DIAGNOSTICS}/{g}' for g in FDI_DIAGNOSTIC_GROUPS)
# fault management (joint_fdi supervisor): the reaction to the verdict, which the controller
# carries out; std_msgs/String YAML: stamp_ns, action, verdict, since_ns, safe-stop values
TOPIC_FDI_ACTION = '/joint/fdi/action'
TOPIC_FDI_ACTION_HISTORY = TOPIC_FDI_ACTION + '/history'
#: latched state topics give the current state (depth 1: a late joiner, ``ros2 topic echo
#: --once`` say, gets the state now); each has a history topic ``<topic>/history`` (latched
#: with a deep history) with every change, for readers that need them all (the recorder, the
#: supervisor, the evaluation)
HISTORY_SUFFIX = '/history'
STATE_HISTORY = {TOPIC_FAULTS: TOPIC_FAULTS_HISTORY, TOPIC_FDI_VERDICT: TOPIC_FDI_VERDICT_HISTORY,
                 TOPIC_FDI_ACTION: TOPIC_FDI_ACTION_HISTORY}

SENSOR_TOPICS = (TOPIC_MOTOR_ENCODER, TOPIC_LINK_ENCODER, TOPIC_JOINT_TORQUE,
                 TOPIC_LINE_CURRENTS, TOPIC_BUS_VOLTAGE)
#: short name of each sensor topic (the fault catalogue's comm targets)
SENSOR_TOPIC_NAMES = {t: t.rsplit('/', 1)[1] for t in SENSOR_TOPICS}

#: message type of every topic, as the rosbag2 type string
TOPIC_TYPES = {
    TOPIC_CLOCK: 'rosgraph_msgs/msg/Clock',
    TOPIC_RUN_PARAMETERS: 'std_msgs/msg/String',
    TOPIC_PLANT_STATUS: 'diagnostic_msgs/msg/DiagnosticArray',
    TOPIC_READY: 'std_msgs/msg/String',
    TOPIC_TRUE_SIGNALS: 'sensor_msgs/msg/JointState',
    TOPIC_DRIVE_STATE: 'sensor_msgs/msg/JointState',
    TOPIC_LINK_ENCODER: 'sensor_msgs/msg/JointState',
    TOPIC_MOTOR_ENCODER: 'sensor_msgs/msg/JointState',
    TOPIC_JOINT_TORQUE: 'sensor_msgs/msg/JointState',
    TOPIC_LINE_CURRENTS: 'geometry_msgs/msg/Vector3Stamped',
    TOPIC_BUS_VOLTAGE: 'sensor_msgs/msg/BatteryState',
    TOPIC_SENSOR_FRAME: 'std_msgs/msg/Header',
    TOPIC_COMMAND: 'sensor_msgs/msg/JointState',
    TOPIC_FAULTS: 'std_msgs/msg/String',
    TOPIC_FDI_RESIDUALS: 'sensor_msgs/msg/JointState',
    TOPIC_FDI_FLAGS: 'sensor_msgs/msg/JointState',
    TOPIC_FDI_VERDICT: 'std_msgs/msg/String',
    TOPIC_DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    **{t: 'diagnostic_msgs/msg/DiagnosticArray' for t in FDI_DIAGNOSTIC_TOPICS},
    TOPIC_FDI_ACTION: 'std_msgs/msg/String',
}
TOPIC_TYPES.update({h: TOPIC_TYPES[t] for t, h in STATE_HISTORY.items()})

# ----------------------------------------------------------------------------- fault management
#: the fault-management actions (joint_fdi.online.fault_management carries the policy,
#: joint_sim.controller.ACTION_MODES the controller mode of each)
ACTION_NONE = 'none'
ACTION_WARN = 'warn'
ACTION_TOLERATE_MOTOR_ENCODER = 'tolerate_motor_encoder'
ACTION_SAFE_STOP = 'safe_stop'
#: the actions, in order of severity
FDI_ACTIONS = (ACTION_NONE, ACTION_WARN, ACTION_TOLERATE_MOTOR_ENCODER, ACTION_SAFE_STOP)

# ----------------------------------------------------------------------------- nodes
#: the default node names; a node waits for the others' announcements on TOPIC_READY by these
NODE_PLANT = 'joint_plant'
NODE_SENSORS = 'joint_sensors'
NODE_CONTROLLER = 'joint_controller'
NODE_FAULTS = 'joint_faults'
NODE_FDI = 'joint_fdi'
NODE_SUPERVISOR = 'joint_supervisor'
NODE_RECORDER = 'recorder'
NODE_PLAY = 'joint_play'

# ----------------------------------------------------------------------------- joints, frames
JOINT_LINK = 'link'
JOINT_MOTOR = 'motor'
#: optional third joint of a command: position 1.0 = drive enabled, 0.0 = inverter off (all
#: switches open; sent by the controller at the end of a safe stop)
JOINT_DRIVE = 'drive'
FRAME_ID = 'joint'

# ----------------------------------------------------------------------------- time, depths
NS_PER_S = 1_000_000_000
#: writer history of the streams: a reliable KEEP_LAST writer overwrites samples a slow reader has
#: not acknowledged yet, so this is how long (at 1 kHz) a reader may stall without losing any
STREAM_DEPTH = 2000
#: monitors and recorders: deep queue so that nothing is dropped under load
QOS_RECORDER_DEPTH = 100000

__all__ = [n for n in dir() if n.isupper()]
