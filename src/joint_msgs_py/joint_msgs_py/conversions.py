"""Message conversions of the joint graph: values <-> the common_interfaces messages on the wire.

Every message is stamped with the *plant time* it belongs to (``header.stamp``; in lock-step mode
this is the simulated time that /clock carries).  Units are SI (REP-103).  No rclpy here: the
QoS profiles are in :mod:`joint_msgs_py.interface`, which re-exports this module with the names.

Two message flavours are used:

- physical joint quantities as ``sensor_msgs/JointState`` with joint names ``link`` (q, link
  side) and ``motor`` (theta_m, motor side): position rad, velocity rad/s, effort N m;
- *named vectors* (true signals, drive state): a ``JointState`` whose ``name`` lists the signal
  names and whose ``position`` holds their values (SI, units in the README table);
  :func:`named_vector_msg` / :func:`named_vector_values` convert them.
"""
from __future__ import annotations

from array import array
from collections.abc import Sequence
import importlib
import math
import struct

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
import numpy as np
from numpy.typing import NDArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, JointState
from std_msgs.msg import Header, String

from joint_msgs_py.names import (
    FDI_ACTIONS, FRAME_ID, JOINT_DRIVE, JOINT_LINK, JOINT_MOTOR, NS_PER_S, SENSOR_TOPIC_NAMES,
    TOPIC_BUS_VOLTAGE, TOPIC_JOINT_TORQUE, TOPIC_LINE_CURRENTS, TOPIC_LINK_ENCODER,
    TOPIC_MOTOR_ENCODER,
)


class InterfaceError(ValueError):
    """A message does not have the layout this interface defines."""


def msg_class(type_string: str) -> type:
    """Message class of a rosbag2 type string such as ``'sensor_msgs/msg/JointState'``."""
    try:
        pkg, kind, name = type_string.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ValueError, ImportError, AttributeError) as err:
        raise InterfaceError(f'unknown message type {type_string!r}') from err


# ----------------------------------------------------------------------------- time
def time_msg(t_ns: int) -> Time:
    """``builtin_interfaces/Time`` of an integer time in ns (>= 0)."""
    if t_ns < 0:
        raise InterfaceError(f'stamp must be >= 0 ns, got {t_ns}')
    return Time(sec=int(t_ns // NS_PER_S), nanosec=int(t_ns % NS_PER_S))


def stamp_ns(stamp: Time) -> int:
    """Integer ns of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def cdr_stamp_ns(data: bytes) -> int:
    """The stamp (ns) of a serialized message whose first field is a Header or a Time.

    Raw CDR as a ``raw=True`` subscription takes it: the 4-byte encapsulation (CDR little- or
    big-endian), then the stamp's int32 sec and uint32 nanosec -- read without deserializing.
    InterfaceError if ``data`` is too short or not plain CDR.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        raise InterfaceError(f'not a CDR message with a stamp ({len(data)} bytes)')
    sec, nsec = struct.unpack_from('<iI' if data[1] == 1 else '>iI', data, 4)
    return sec * NS_PER_S + nsec


def restamp(msg, t_ns: int):
    """Set ``msg.header.stamp`` (or ``msg.clock`` of a Clock) to ``t_ns`` in place; returns msg.

    Nodes build each outgoing message once and restamp/refill it per sample: constructing
    messages is the dominant cost of a 1 kHz Python node.
    """
    if t_ns < 0:
        raise InterfaceError(f'stamp must be >= 0 ns, got {t_ns}')
    st = msg.clock if isinstance(msg, Clock) else msg.header.stamp
    st.sec = int(t_ns // NS_PER_S)
    st.nanosec = int(t_ns % NS_PER_S)
    return msg


def fill_joint_state(msg: JointState, position=None, velocity=None, effort=None) -> JointState:
    """Replace the value arrays of a JointState built by this module (lengths must match)."""
    n = len(msg.name)
    for field, values in (('position', position), ('velocity', velocity), ('effort', effort)):
        if values is None:
            continue
        arr = array('d', values)
        if len(arr) != n:
            raise InterfaceError(f'JointState.{field}: {len(arr)} values for {n} names')
        setattr(msg, field, arr)
    return msg


def clock_msg(t_ns: int) -> Clock:
    """/clock message for plant time ``t_ns``."""
    return Clock(clock=time_msg(t_ns))


def _header(msg, t_ns: int):
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = FRAME_ID
    return msg


def _finite(name: str, values) -> None:
    for v in values:
        if not math.isfinite(v):
            raise InterfaceError(f'{name}: non-finite value {v!r}')


# ----------------------------------------------------------------------------- named vectors
def named_vector_msg(t_ns: int, names: Sequence[str], values) -> JointState:
    """A named vector (signal names in ``name``, values in ``position``) stamped ``t_ns``."""
    vals = [float(v) for v in values]
    if len(vals) != len(names):
        raise InterfaceError(f'{len(names)} names but {len(vals)} values')
    msg = _header(JointState(), t_ns)
    msg.name = list(names)
    msg.position = vals
    return msg


def named_vector_values(msg: JointState, names: Sequence[str]) -> NDArray[np.float64]:
    """Values of a named vector in the order of ``names`` (every name must be present)."""
    if len(msg.position) != len(msg.name):
        raise InterfaceError(f'named vector: {len(msg.name)} names, {len(msg.position)} values')
    if msg.name == names:          # the same order (a codec view of the graph's own message)
        return np.array(msg.position, dtype=np.float64)
    index = {n: i for i, n in enumerate(msg.name)}
    try:
        return np.array([msg.position[index[n]] for n in names], dtype=np.float64)
    except KeyError as err:
        raise InterfaceError(f'named vector lacks signal {err.args[0]!r}') from err


def set_duty_trace(msg: JointState, trace) -> JointState:
    """Put the per-PWM-period duties ``trace`` (n_sub, 3) into a drive-state message's effort."""
    tr = np.asarray(trace, dtype=np.float64)
    if tr.ndim != 2 or tr.shape[1] != 3:
        raise InterfaceError(f'duty trace must have shape (n_sub, 3), got {tr.shape}')
    msg.effort = array('d', tr.T.ravel())
    return msg


def duty_trace_values(msg: JointState) -> NDArray[np.float64] | None:
    """The per-PWM-period duties (n_sub, 3) of a drive-state message; None if it has none."""
    n = len(msg.effort)
    if n == 0:
        return None
    if n % 3:
        raise InterfaceError(f'drive state: {n} trace values, not a multiple of 3 legs')
    return np.asarray(msg.effort, dtype=np.float64).reshape(3, n // 3).T.copy()


# ----------------------------------------------------------------------------- joint states
def joint_state_msg(t_ns: int, joint: str, position: float | None = None,
                    velocity: float | None = None, effort: float | None = None) -> JointState:
    """A one-joint JointState; fields left ``None`` stay empty (not measured)."""
    msg = _header(JointState(), t_ns)
    msg.name = [joint]
    if position is not None:
        msg.position = [float(position)]
    if velocity is not None:
        msg.velocity = [float(velocity)]
    if effort is not None:
        msg.effort = [float(effort)]
    return msg


def joint_state_fields(msg: JointState, joint: str) -> tuple[float | None, float | None,
                                                               float | None]:
    """(position, velocity, effort) of ``joint`` in ``msg``; ``None`` where a field is empty."""
    try:
        i = list(msg.name).index(joint)
    except ValueError as err:
        raise InterfaceError(f'JointState has no joint {joint!r} (has {list(msg.name)})') from err

    def pick(arr):
        if len(arr) == 0:
            return None
        if len(arr) != len(msg.name):
            raise InterfaceError(f'JointState field length {len(arr)} != {len(msg.name)} names')
        return float(arr[i])
    return pick(msg.position), pick(msg.velocity), pick(msg.effort)


def vector3_msg(t_ns: int, x: float, y: float, z: float) -> Vector3Stamped:
    """Vector3Stamped (three line currents i1, i2, i3 in A)."""
    msg = _header(Vector3Stamped(), t_ns)
    msg.vector.x, msg.vector.y, msg.vector.z = float(x), float(y), float(z)
    return msg


def vector3_values(msg: Vector3Stamped) -> tuple[float, float, float]:
    """(x, y, z) of a Vector3Stamped."""
    return msg.vector.x, msg.vector.y, msg.vector.z


def bus_voltage_msg(t_ns: int, u_v: float) -> BatteryState:
    """Bus voltage as ``BatteryState.voltage`` (V); everything else unknown (NaN)."""
    msg = _header(BatteryState(), t_ns)
    msg.voltage = float(u_v)
    msg.current = math.nan
    msg.charge = math.nan
    msg.capacity = math.nan
    msg.design_capacity = math.nan
    msg.percentage = math.nan
    msg.present = True
    return msg


# ----------------------------------------------------------------------------- controller
def command_msg(t_ns: int, tau_m_des: float, q_d: float = math.nan, dq_d: float = math.nan,
                ddq_d: float = math.nan) -> JointState:
    """Controller command of the period starting at ``t_ns``.

    Joint ``motor``: effort = desired motor torque (N m; position/velocity NaN, not commanded).
    Joint ``link``: the reference of the period, position q_d (rad), velocity dq_d (rad/s),
    effort carries ddq_d (rad/s^2).
    """
    msg = _header(JointState(), t_ns)
    msg.name = [JOINT_MOTOR, JOINT_LINK]
    msg.position = [math.nan, float(q_d)]
    msg.velocity = [math.nan, float(dq_d)]
    msg.effort = [float(tau_m_des), float(ddq_d)]
    return msg


def command_value(msg: JointState) -> float:
    """Desired motor torque (N m) of a command message."""
    _, _, eff = joint_state_fields(msg, JOINT_MOTOR)
    if eff is None or not math.isfinite(eff):
        raise InterfaceError(f'command has no finite effort (desired motor torque): {eff!r}')
    return eff


def command_reference(msg: JointState) -> tuple[float, float, float]:
    """(q_d, dq_d, ddq_d) of a command message (NaN when the sender gave none)."""
    pos, vel, eff = joint_state_fields(msg, JOINT_LINK)
    return (math.nan if pos is None else pos, math.nan if vel is None else vel,
            math.nan if eff is None else eff)


# ----------------------------------------------------------------------------- sensors
def sensor_msgs_of(t_ns: int, q: float, dq: float, theta_m: float, dtheta_m: float,
                   tau_j: float, i1: float, i2: float, i3: float, u_dc: float) -> dict:
    """The five sensor messages of one sample, keyed by topic."""
    return {
        TOPIC_LINK_ENCODER: joint_state_msg(t_ns, JOINT_LINK, position=q, velocity=dq),
        TOPIC_MOTOR_ENCODER: joint_state_msg(t_ns, JOINT_MOTOR, position=theta_m,
                                             velocity=dtheta_m),
        TOPIC_JOINT_TORQUE: joint_state_msg(t_ns, JOINT_LINK, effort=tau_j),
        TOPIC_LINE_CURRENTS: vector3_msg(t_ns, i1, i2, i3),
        TOPIC_BUS_VOLTAGE: bus_voltage_msg(t_ns, u_dc),
    }


def fill_sensor_msg(msg, topic: str, t_ns: int, values) -> object:
    """Refill a message of :func:`sensor_msgs_of` with ``values`` (order of sensor_values)."""
    if topic in (TOPIC_LINK_ENCODER, TOPIC_MOTOR_ENCODER):
        fill_joint_state(msg, [values[0]], [values[1]])
    elif topic == TOPIC_JOINT_TORQUE:
        fill_joint_state(msg, effort=[values[0]])
    elif topic == TOPIC_LINE_CURRENTS:
        v = msg.vector
        v.x, v.y, v.z = float(values[0]), float(values[1]), float(values[2])
    elif topic == TOPIC_BUS_VOLTAGE:
        msg.voltage = float(values[0])
    else:
        raise InterfaceError(f'{topic} is not a sensor topic')
    return restamp(msg, t_ns)


def frame_text(counts: dict) -> str:
    """The frame id of a sensor-bus frame: ``motor_encoder=1,link_encoder=1,...``."""
    return ','.join(f'{SENSOR_TOPIC_NAMES.get(t, t)}={n}' for t, n in counts.items())


def frame_msg(t_ns: int, counts: dict) -> Header:
    """The sensor-bus frame of sample ``t_ns``: ``counts`` = messages delivered per topic."""
    h = Header(frame_id=frame_text(counts))
    h.stamp = time_msg(t_ns)
    return h


def frame_counts(msg: Header) -> dict:
    """``{short topic name: messages delivered}`` of a frame message."""
    out = {}
    if not msg.frame_id:
        return out
    for item in msg.frame_id.split(','):
        name, sep, n = item.partition('=')
        if not sep or not n.isdigit():
            raise InterfaceError(f'bad frame entry {item!r} in {msg.frame_id!r}')
        out[name] = int(n)
    return out


def sensor_values(topic: str, msg) -> tuple:
    """The values a sensor message carries, in the order of :func:`sensor_msgs_of`."""
    if topic == TOPIC_LINK_ENCODER:
        p, v, _ = joint_state_fields(msg, JOINT_LINK)
        return p, v
    if topic == TOPIC_MOTOR_ENCODER:
        p, v, _ = joint_state_fields(msg, JOINT_MOTOR)
        return p, v
    if topic == TOPIC_JOINT_TORQUE:
        return (joint_state_fields(msg, JOINT_LINK)[2],)
    if topic == TOPIC_LINE_CURRENTS:
        return vector3_values(msg)
    if topic == TOPIC_BUS_VOLTAGE:
        return (float(msg.voltage),)
    raise InterfaceError(f'{topic} is not a sensor topic')


# ----------------------------------------------------------------------------- status
def status_msg(t_ns: int, name: str, level: int, message: str,
               values: dict[str, object]) -> DiagnosticArray:
    """A DiagnosticArray with one status (units belong in the keys, e.g. 'misses (-)')."""
    arr = DiagnosticArray()
    arr.header.stamp = time_msg(t_ns)
    st = DiagnosticStatus(level=bytes([level]), name=name, message=message,
                          hardware_id='joint')
    st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


# ----------------------------------------------------------------------------- FDI outputs
def fdi_residuals_msg(t_ns: int, names: Sequence[str], values, thresholds, flags) -> JointState:
    """Residual vector: name (with unit), value (NaN: not evaluated), threshold, flag."""
    msg = _header(JointState(), t_ns)
    msg.name = list(names)
    n = len(msg.name)
    vals = [array('d', (float(v) for v in x)) for x in (values, thresholds, flags)]
    if any(len(v) != n for v in vals):
        raise InterfaceError(f'residual vector: {n} names, lengths {[len(v) for v in vals]}')
    msg.position, msg.velocity, msg.effort = vals
    return msg


def fdi_residuals_values(msg: JointState):
    """``(names, values, thresholds, flags)`` of a residual vector message (numpy arrays)."""
    n = len(msg.name)
    if not (len(msg.position) == len(msg.velocity) == len(msg.effort) == n):
        raise InterfaceError('residual vector: names, values, thresholds and flags differ '
                             'in length')
    return (list(msg.name), np.asarray(msg.position, dtype=np.float64),
            np.asarray(msg.velocity, dtype=np.float64), np.asarray(msg.effort) > 0.5)


def fdi_verdict_msg(t_ns: int, suspect: str, flagged: Sequence[str],
                    suspects: Sequence[str] | None = None) -> String:
    """The isolation verdict message.

    Its string ('' = none; ``a|b`` a set), the members ranked (``suspects``, default: the
    string split at ``|``) and the flagged residuals.
    """
    import yaml
    if suspects is None:
        suspects = [s for s in suspect.split('|') if s]
    return String(data=yaml.safe_dump({'stamp_ns': int(t_ns), 'suspect': suspect,
                                       'suspects': list(suspects), 'flagged': list(flagged)},
                                      sort_keys=False))


def fdi_verdict_state_msg(t_ns: int, suspect: str, n_flagged: int) -> String:
    """The verdict now (the latched state topic): one short YAML flow line.

    ``{stamp_ns: ..., suspect: ..., flagged: <count>}``: what ``ros2 topic echo --once`` shows
    without ``--full-length`` (its limit is 128 characters); the ranked suspects and the
    flagged residuals are on the history topic (:func:`fdi_verdict_msg`).
    """
    import yaml
    return String(data=yaml.safe_dump(
        {'stamp_ns': int(t_ns), 'suspect': suspect, 'flagged': int(n_flagged)},
        default_flow_style=True, sort_keys=False, width=1 << 16).strip())


def fdi_verdict_values(msg: String) -> tuple[int, str, list | int]:
    """``(stamp_ns, suspect, flagged)`` of a verdict message (history or state).

    ``flagged`` is the list of flagged residuals of a history message and their count in a
    state message.
    """
    import yaml
    try:
        d = yaml.safe_load(msg.data)
        flagged = d['flagged']
        flagged = int(flagged) if isinstance(flagged, int) else list(flagged or [])
        return int(d['stamp_ns']), str(d['suspect'] or ''), flagged
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise InterfaceError(f'not an FDI verdict: {msg.data[:80]!r}') from err


def diagnostics_msg(t_ns: int, statuses) -> DiagnosticArray:
    """A DiagnosticArray of ``(name, level, message, {key (unit): value})`` tuples."""
    arr = DiagnosticArray()
    arr.header.stamp = time_msg(t_ns)
    out = []
    for name, level, message, values in statuses:
        st = DiagnosticStatus(level=bytes([level]), name=name, message=message,
                              hardware_id='joint')
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        out.append(st)
    arr.status = out
    return arr


# ----------------------------------------------------------------------------- fault management
def command_off_msg(t_ns: int, q_d: float = math.nan, dq_d: float = math.nan,
                    ddq_d: float = math.nan) -> JointState:
    """A command that disables the drive: zero torque and joint ``drive`` at 0.0."""
    msg = command_msg(t_ns, 0.0, q_d, dq_d, ddq_d)
    msg.name = [JOINT_MOTOR, JOINT_LINK, JOINT_DRIVE]
    msg.position = [math.nan, float(q_d), 0.0]
    msg.velocity = [math.nan, float(dq_d), math.nan]
    msg.effort = [0.0, float(ddq_d), math.nan]
    return msg


def command_drive_enabled(msg: JointState) -> bool:
    """False when a command asks for the drive off (joint ``drive`` at position 0.0)."""
    if JOINT_DRIVE not in msg.name:
        return True
    pos, _, _ = joint_state_fields(msg, JOINT_DRIVE)
    if pos is None or not math.isfinite(pos):
        raise InterfaceError(f'command joint {JOINT_DRIVE!r} needs a finite position, got {pos!r}')
    return pos != 0.0


def fdi_action_msg(t_ns: int, action: str, verdict: str, since_ns: int,
                   safe_stop: dict | None = None) -> String:
    """The fault-management action from plant time ``t_ns`` on.

    ``verdict`` is the FDI verdict it answers (confirmed since ``since_ns``); ``safe_stop`` the
    braking values the controller uses for ``safe_stop`` (``brake_s``, ``ramp_s`` in s,
    ``brake_torque_nm`` in N m).
    """
    import yaml
    if action not in FDI_ACTIONS:
        raise InterfaceError(f'unknown action {action!r} (known: {", ".join(FDI_ACTIONS)})')
    d = {'stamp_ns': int(t_ns), 'action': action, 'verdict': verdict,
         'since_ns': int(since_ns)}
    d.update({k: float(v) for k, v in (safe_stop or {}).items()})
    return String(data=yaml.safe_dump(d, sort_keys=False))


def fdi_action_values(msg: String) -> tuple[int, str, str, int, dict]:
    """``(stamp_ns, action, verdict, since_ns, safe_stop values)`` of an action message."""
    import yaml
    try:
        d = yaml.safe_load(msg.data)
        action = str(d['action'])
        out = (int(d['stamp_ns']), action, str(d.get('verdict') or ''), int(d['since_ns']),
               {k: float(d[k]) for k in ('brake_s', 'ramp_s', 'brake_torque_nm') if k in d})
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise InterfaceError(f'not a fault-management action: {msg.data[:80]!r}') from err
    if action not in FDI_ACTIONS:
        raise InterfaceError(f'unknown action {action!r} (known: {", ".join(FDI_ACTIONS)})')
    return out


def parameters_msg(yaml_text: str) -> String:
    """The run's parameter file (YAML text), published latched."""
    return String(data=yaml_text)

