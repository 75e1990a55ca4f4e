"""Turn a recorded run (a rosbag2 bag of the joint graph) back into the arrays of a SimResult.

Works on any bag with the graph's topics (MCAP or sqlite3), read with
:func:`joint_msgs_py.bag.read_messages` (MCAP chunks CRC-checked).  The true-signal stamps are
the time base; every other topic is matched to it by header stamp, and samples a topic lacks
(dropped or late in real-time mode) are NaN.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import yaml

from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagError, bag_info, read_messages
from joint_sim.controller import COMMAND_NAMES, COMMAND_UNITS
from joint_sim.params import JointParams, build, ros_parameters
from joint_sim.plant.core import PERIOD_NAMES, PERIOD_UNITS, TRUE_NAMES, TRUE_UNITS
from joint_sim.sensors import MEAS_NAMES, MEAS_UNITS
from joint_sim.simulate import SimResult

#: sensor topic -> (measured signal, JointState field) of its first joint
_JOINT_STATE_FIELDS = {
    itf.TOPIC_LINK_ENCODER: (('q', 'position'), ('dq', 'velocity')),
    itf.TOPIC_MOTOR_ENCODER: (('theta_m', 'position'), ('dtheta_m', 'velocity')),
    itf.TOPIC_JOINT_TORQUE: (('tau_j', 'effort'),),
}


class BagDataError(RuntimeError):
    """The bag lacks what a joint run needs, or cannot be read."""


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * itf.NS_PER_S + int(msg.header.stamp.nanosec)


def _messages(path: str | Path, wanted: Callable[[str], bool]) -> Iterator[tuple[str, int, object]]:
    """``(topic, log_time_ns, msg)`` of the bag's topics that are ``wanted``, in time order."""
    p = Path(path)
    if not p.exists():
        raise BagDataError(f'{p}: no such bag')
    try:
        topics = [t for t in bag_info(p).topics if wanted(t)]
        yield from read_messages(p, topics)
    except BagError as err:
        raise BagDataError(str(err)) from err


def read_topics(path: str | Path) -> tuple[dict[str, list], str | None]:
    """All graph messages of a bag as ``topic -> [(stamp_ns, msg), ...]`` plus the params YAML."""
    out: dict[str, list] = {}
    params_yaml = None
    for topic, _t, msg in _messages(path, lambda t: t in itf.TOPIC_TYPES):
        if topic == itf.TOPIC_RUN_PARAMETERS:
            params_yaml = msg.data
        elif hasattr(msg, 'header'):
            out.setdefault(topic, []).append((_stamp(msg), msg))
    return out, params_yaml


class _Table:
    """NaN-initialized signals on the time base, filled by header stamp."""

    def __init__(self, stamps: np.ndarray) -> None:
        self.index = {int(s): i for i, s in enumerate(stamps)}
        self.n = stamps.size

    def new(self, names) -> dict[str, np.ndarray]:
        return {k: np.full(self.n, np.nan) for k in names}

    def rows(self, messages: list) -> Iterator[tuple[int, object]]:
        """``(row, msg)`` of the messages whose stamp is on the time base."""
        for s, msg in messages:
            if s in self.index:
                yield self.index[s], msg


def _true(base: list, grid: _Table) -> dict[str, np.ndarray]:
    true = grid.new(TRUE_NAMES)
    for i, (_s, msg) in enumerate(base):
        vals = dict(zip(msg.name, msg.position))
        for k in TRUE_NAMES:
            true[k][i] = vals.get(k, np.nan)
    return true


def _measured(topics: dict[str, list], grid: _Table) -> dict[str, np.ndarray]:
    meas = grid.new(MEAS_NAMES)
    for topic, pairs in _JOINT_STATE_FIELDS.items():
        for i, msg in grid.rows(topics.get(topic, [])):
            for name, attr in pairs:
                arr = getattr(msg, attr)
                if len(arr):
                    meas[name][i] = arr[0]
    for i, msg in grid.rows(topics.get(itf.TOPIC_LINE_CURRENTS, [])):
        meas['i1'][i], meas['i2'][i], meas['i3'][i] = msg.vector.x, msg.vector.y, msg.vector.z
    for i, msg in grid.rows(topics.get(itf.TOPIC_BUS_VOLTAGE, [])):
        meas['u_dc'][i] = msg.voltage
    return meas


def _command(topics: dict[str, list], grid: _Table) -> dict[str, np.ndarray]:
    cmd = grid.new(COMMAND_NAMES)
    for i, msg in grid.rows(topics.get(itf.TOPIC_COMMAND, [])):
        cmd['tau_m_des'][i] = itf.command_value(msg)
        cmd['q_d'][i], cmd['dq_d'][i], cmd['ddq_d'][i] = itf.command_reference(msg)
    return cmd


def _period(topics: dict[str, list], grid: _Table,
            substeps: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    per = grid.new(PERIOD_NAMES)
    trace = np.full((grid.n, substeps, 3), np.nan)
    for i, msg in grid.rows(topics.get(itf.TOPIC_DRIVE_STATE, [])):
        vals = dict(zip(msg.name, msg.position))
        for k in PERIOD_NAMES:
            per[k][i] = vals.get(k, np.nan)
        tr = itf.duty_trace_values(msg)
        if tr is not None and tr.shape == trace.shape[1:]:
            trace[i] = tr
    return per, trace


def _units() -> dict[str, str]:
    units = {}
    for names, ul in ((TRUE_NAMES, TRUE_UNITS), (MEAS_NAMES, MEAS_UNITS),
                      (COMMAND_NAMES, COMMAND_UNITS), (PERIOD_NAMES, PERIOD_UNITS)):
        units.update(dict(zip(names, ul)))
    return units


def _time_s(stamps: np.ndarray, params: JointParams) -> np.ndarray:
    period_ns = int(round(1e9 / params.controller.rate_hz))
    if np.all(stamps % period_ns == 0):
        return (stamps // period_ns) * params.dt_control_s   # same arithmetic as the offline run
    return stamps * 1e-9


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
    grid = _Table(stamps)
    per, trace = _period(topics, grid, params.substeps)
    return SimResult(t=_time_s(stamps, params), true=_true(base, grid),
                     measured=_measured(topics, grid), command=_command(topics, grid),
                     period=per, units=_units(), params=params, duty_trace=trace)


def faults_from_bag(path: str | Path) -> list:
    """The fault schedules a bag recorded: ``[(log_time_ns, Schedule), ...]`` in order.

    The last one is the run's ground truth of what was injected when (every schedule holds
    all faults, past and future, with their times).  Read from the schedule's history topic
    (every revision) when the bag has messages on it, else from the state topic (older bags,
    where that one carried the history).
    """
    from joint_faults.schedule import Schedule
    both = (itf.TOPIC_FAULTS, itf.TOPIC_FAULTS_HISTORY)
    msgs = list(_messages(path, lambda t: t in both))
    topic = itf.TOPIC_FAULTS_HISTORY if any(m[0] == itf.TOPIC_FAULTS_HISTORY for m in msgs) \
        else itf.TOPIC_FAULTS
    return [(t, Schedule.from_yaml(msg.data)) for top, t, msg in msgs if top == topic]
