"""Turn a recorded run (a rosbag2 bag of the joint graph) back into the arrays of a SimResult.

Works on any bag with the graph's topics (MCAP or sqlite3), read with rosbags' AnyReader.  The
true-signal stamps are the time base; every other topic is matched to it by header stamp, and
samples a topic lacks (dropped or late in real-time mode) are NaN.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from rosbags.highlevel import AnyReader

from joint_msgs_py import interface as itf
from joint_sim.controller import COMMAND_NAMES, COMMAND_UNITS
from joint_sim.params import JointParams, build, ros_parameters
from joint_sim.plant.core import PERIOD_NAMES, PERIOD_UNITS, TRUE_NAMES, TRUE_UNITS
from joint_sim.sensors import MEAS_NAMES, MEAS_UNITS
from joint_sim.simulate import SimResult


class BagDataError(RuntimeError):
    """The bag lacks what a joint run needs."""


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * itf.NS_PER_S + int(msg.header.stamp.nanosec)


def read_topics(path: str | Path) -> tuple[dict[str, list], str | None]:
    """All graph messages of a bag as ``topic -> [(stamp_ns, msg), ...]`` plus the params YAML."""
    p = Path(path)
    if not p.exists():
        raise BagDataError(f'{p}: no such bag')
    out: dict[str, list] = {}
    params_yaml = None
    with AnyReader([p]) as reader:
        conns = [c for c in reader.connections if c.topic in itf.TOPIC_TYPES]
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == itf.TOPIC_RUN_PARAMETERS:
                params_yaml = msg.data
                continue
            if not hasattr(msg, 'header'):
                continue
            out.setdefault(conn.topic, []).append((_stamp(msg), msg))
    return out, params_yaml


def result_from_bag(path: str | Path) -> SimResult:
    """The run recorded in ``path`` as a :class:`SimResult` (time base: true-signal stamps)."""
    topics, params_yaml = read_topics(path)
    if params_yaml is None:
        raise BagDataError(f'{path}: no {itf.TOPIC_RUN_PARAMETERS} message (run parameters)')
    params: JointParams = build(JointParams, ros_parameters(yaml.safe_load(params_yaml)))
    base = sorted(topics.get(itf.TOPIC_TRUE_SIGNALS, []), key=lambda x: x[0])
    if not base:
        raise BagDataError(f'{path}: no {itf.TOPIC_TRUE_SIGNALS} messages')
    stamps = np.array([s for s, _ in base], dtype=np.int64)
    index = {s: i for i, s in enumerate(stamps)}
    n = stamps.size

    def table(names):
        return {k: np.full(n, np.nan) for k in names}

    true = table(TRUE_NAMES)
    for i, (_s, msg) in enumerate(base):
        vals = dict(zip(msg.name, msg.position))
        for k in TRUE_NAMES:
            true[k][i] = vals.get(k, np.nan)
    meas = table(MEAS_NAMES)
    fields = {
        itf.TOPIC_LINK_ENCODER: (('q', 'position'), ('dq', 'velocity')),
        itf.TOPIC_MOTOR_ENCODER: (('theta_m', 'position'), ('dtheta_m', 'velocity')),
        itf.TOPIC_JOINT_TORQUE: (('tau_j', 'effort'),),
    }
    for topic, pairs in fields.items():
        for s, msg in topics.get(topic, []):
            if s in index:
                for name, attr in pairs:
                    arr = getattr(msg, attr)
                    if len(arr):
                        meas[name][index[s]] = arr[0]
    for s, msg in topics.get(itf.TOPIC_LINE_CURRENTS, []):
        if s in index:
            i = index[s]
            meas['i1'][i], meas['i2'][i], meas['i3'][i] = msg.vector.x, msg.vector.y, msg.vector.z
    for s, msg in topics.get(itf.TOPIC_BUS_VOLTAGE, []):
        if s in index:
            meas['u_dc'][index[s]] = msg.voltage
    cmd = table(COMMAND_NAMES)
    for s, msg in topics.get(itf.TOPIC_COMMAND, []):
        if s in index:
            i = index[s]
            cmd['tau_m_des'][i] = itf.command_value(msg)
            cmd['q_d'][i], cmd['dq_d'][i], cmd['ddq_d'][i] = itf.command_reference(msg)
    per = table(PERIOD_NAMES)
    trace = np.full((n, params.substeps, 3), np.nan)
    for s, msg in topics.get(itf.TOPIC_DRIVE_STATE, []):
        if s in index:
            vals = dict(zip(msg.name, msg.position))
            for k in PERIOD_NAMES:
                per[k][index[s]] = vals.get(k, np.nan)
            tr = itf.duty_trace_values(msg)
            if tr is not None and tr.shape == trace.shape[1:]:
                trace[index[s]] = tr
    units = {}
    for names, ul in ((TRUE_NAMES, TRUE_UNITS), (MEAS_NAMES, MEAS_UNITS),
                      (COMMAND_NAMES, COMMAND_UNITS), (PERIOD_NAMES, PERIOD_UNITS)):
        units.update(dict(zip(names, ul)))
    period_ns = int(round(1e9 / params.controller.rate_hz))
    if np.all(stamps % period_ns == 0):
        t = (stamps // period_ns) * params.dt_control_s   # same arithmetic as the offline run
    else:
        t = stamps * 1e-9
    return SimResult(t=t, true=true, measured=meas, command=cmd, period=per,
                     units=units, params=params, duty_trace=trace)


def faults_from_bag(path: str | Path) -> list:
    """The fault schedules a bag recorded: ``[(log_time_ns, Schedule), ...]`` in order.

    The last one is the run's ground truth of what was injected when (every schedule holds
    all faults, past and future, with their times).
    """
    from joint_faults.schedule import Schedule
    p = Path(path)
    if not p.exists():
        raise BagDataError(f'{p}: no such bag')
    out = []
    with AnyReader([p]) as reader:
        conns = [c for c in reader.connections if c.topic == itf.TOPIC_FAULTS]
        for conn, t, raw in reader.messages(connections=conns):
            out.append((t, Schedule.from_yaml(reader.deserialize(raw, conn.msgtype).data)))
    return out

