"""The output bag of a replay: the inputs and the FDI's residuals, flags, verdicts, diagnostics.

:func:`write_output_bag` writes a new rosbag2 MCAP bag (a folder with the ``.mcap`` file and
``metadata.yaml``) with what the FDI node would have published on the same recording:

- the inputs: the original messages of a graph bag, unchanged; for CSV logs and foreign bags
  the inputs as the graph's topics, built with the interface builders (a non-finite sample is
  written with NaN, a missing one not at all);
- ``/joint/fdi/residuals`` (one per sample, with the applied thresholds and the flags),
  ``/joint/fdi/flags`` (one per sample: limits, estimation, observers, parity, communication),
  ``/joint/fdi/verdict`` (on change) and ``/diagnostics`` (every ``DIAG_PERIOD_S`` of recording
  time, with the levels of :mod:`joint_fdi.online.live_pipeline`).

Every message's log time is its sample time, as the recorder writes it: the header stamp of a
stamped input (:class:`joint_msgs_py.bag.SampleTimes`; an input without one keeps its recorded
log time) and the sample's stamp for the FDI's outputs.  The messages are written in log-time
order (ties: inputs first, in bag order), so the bag's chunks follow one another in time.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.detector import FdiOutput
from joint_fdi.core.recording import COMM_NONFINITE, COMM_OK, Recording
from joint_fdi.core.signals import (
    GROUP_INPUTS, GROUP_NAMES, METHODS, N_RES, RESIDUAL_NAMES, RESIDUALS, labelled_name,
)
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.io.sources import SourceData, comm_invalid
from joint_fdi.online.live_pipeline import (
    DIAG_PERIOD_S, ERROR, FLAG_NAMES, OK, RECENT_S, WARN, residual_status, summary_status,
)
from joint_fdi.online.topic_decoding import DRIVE_FIELDS
from joint_msgs_py import interface as itf
from joint_msgs_py.bag import SampleTimes

#: the residuals' labels (name with unit) in the residual messages
LABELS = tuple(labelled_name(r) for r in RESIDUALS)


def _last_true_time(t: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Per row and column: time of the latest True up to this row (-inf if none yet)."""
    stamp = np.where(mask, t[:, None], -np.inf)
    return np.maximum.accumulate(stamp, axis=0)


# ----------------------------------------------------------------------------- output bag
class _Diagnostics:
    """The live node's diagnostic statuses (:mod:`joint_fdi.online.live_pipeline`) per sample."""

    def __init__(self, rec: Recording, out: FdiOutput) -> None:
        self.rec, self.out = rec, out
        self.last_flag = _last_true_time(rec.t, out.flags)
        self.expected = [GROUP_NAMES.index(g) for g in rec.groups]
        bad = rec.comm_code != COMM_OK
        self.last_bad = _last_true_time(rec.t, bad)
        self.missing = out.availability.missing
        self.cum = {g: np.cumsum(rec.comm_code[:, GROUP_NAMES.index(g)] != COMM_OK)
                    for g in rec.groups}

    def threshold(self, j: int) -> NDArray[np.float64]:
        """The thresholds applied to sample ``j`` (the core's, per sample)."""
        return self.out.applied[j]

    def statuses(self, j: int) -> list:
        """Every status of sample ``j``: per method its summary and residuals, communication."""
        t, r, f = self.rec.t[j], self.out.residuals[j], self.out.flags[j]
        thr = self.threshold(j)
        out = []
        for method in METHODS:
            sts = []
            for i, res in enumerate(RESIDUALS):
                if res.method == method:
                    sts.append(residual_status(method, res, float(r[i]), bool(f[i]),
                                               float(thr[i]), t - self.last_flag[j, i],
                                               self.missing))
            out += [summary_status(method, sts)] + sts
        sts = []
        for g in self.rec.groups:
            gi = GROUP_NAMES.index(g)
            if self.rec.comm_code[j, gi] != COMM_OK:
                level, text = ERROR, 'missing or non-finite now'
            elif t - self.last_bad[j, gi] <= RECENT_S:
                level, text = WARN, f'missing or non-finite within the last {RECENT_S:g} s'
            else:
                level, text = OK, 'ok'
            sts.append((f'joint_fdi/communication/{g}', level, text,
                        {'invalid samples so far (-)': int(self.cum[g][j])}))
        return out + [summary_status('communication', sts)] + sts


def _input_messages(rec: Recording, j: int, t_ns: int) -> list:
    """The graph's input messages of sample ``j`` (valid or non-finite groups only)."""
    u, code = rec.u[j], rec.comm_code[j]

    def val(g: str) -> tuple | None:
        gi = GROUP_NAMES.index(g)
        if g not in rec.groups or code[gi] not in (COMM_OK, COMM_NONFINITE):
            return None
        if code[gi] == COMM_NONFINITE:
            return tuple(math.nan for _ in GROUP_INPUTS[gi])
        return tuple(float(u[i]) for i in GROUP_INPUTS[gi])
    out = []
    if (v := val('link_encoder')) is not None:
        out.append((itf.TOPIC_LINK_ENCODER, itf.joint_state_msg(t_ns, itf.JOINT_LINK,
                                                                position=v[0])))
    if (v := val('motor_encoder')) is not None:
        out.append((itf.TOPIC_MOTOR_ENCODER, itf.joint_state_msg(t_ns, itf.JOINT_MOTOR,
                                                                 position=v[0])))
    if (v := val('joint_torque')) is not None:
        out.append((itf.TOPIC_JOINT_TORQUE, itf.joint_state_msg(t_ns, itf.JOINT_LINK,
                                                                effort=v[0])))
    if (v := val('line_currents')) is not None:
        out.append((itf.TOPIC_LINE_CURRENTS, itf.vector3_msg(t_ns, *v)))
    if (v := val('bus_voltage')) is not None:
        out.append((itf.TOPIC_BUS_VOLTAGE, itf.bus_voltage_msg(t_ns, v[0])))
    sw, iq = val('switching'), val('i_q')
    if sw is not None or iq is not None:
        vals = (sw or (math.nan,) * 3) + (iq or (math.nan,))
        out.append((itf.TOPIC_DRIVE_STATE, itf.named_vector_msg(t_ns, DRIVE_FIELDS, vals)))
    if (v := val('command')) is not None:
        out.append((itf.TOPIC_COMMAND, itf.command_msg(t_ns, v[0])))
    return out


class _TopicWriter:
    """Messages for a bag, kept until :meth:`write_to` writes them in log-time order."""

    def __init__(self) -> None:
        self.items: list[tuple[int, int, str, bytes, str | None]] = []

    @property
    def written(self) -> int:
        return len(self.items)

    def put(self, topic: str, t_ns: int, raw: bytes, msgtype: str | None = None) -> None:
        """Keep one serialized message of log time ``t_ns`` (ns)."""
        self.items.append((int(t_ns), len(self.items), topic, raw, msgtype))

    def write_to(self, bag) -> None:
        """Write every message in log-time order, each topic added on its first message."""
        known: set = set()
        for t_ns, _n, topic, raw, msgtype in sorted(self.items, key=lambda m: (m[0], m[1])):
            if topic not in known:
                bag.add_topic(topic, msgtype or itf.TOPIC_TYPES[topic], itf.TOPIC_QOS[topic]
                              if topic in itf.TOPIC_QOS else None)
                known.add(topic)
            bag.write(topic, t_ns, raw)


def method_flags(rec: Recording, out: FdiOutput) -> NDArray[np.float64]:
    """Per sample, 1.0 where a residual of the method flags: :data:`METHODS`, communication."""
    method_idx = [np.array([i for i, r in enumerate(RESIDUALS) if r.method == m])
                  for m in METHODS]
    return np.column_stack([out.flags[:, idx].any(axis=1) for idx in method_idx]
                           + [comm_invalid(rec)]).astype(np.float64)


def _write_inputs(w: _TopicWriter, data: SourceData, stamps: list[int], serialize) -> None:
    """A graph bag's messages unchanged; else the inputs as the graph's topics."""
    if data.kind == 'graph':
        times, known = SampleTimes(), set()
        for m in data.raw:
            if m.topic not in known:
                times.add_topic(m.topic, m.msgtype)
                known.add(m.topic)
            w.put(m.topic, times.log_time(m.topic, m.raw, m.log_time_ns), m.raw, m.msgtype)
        return
    for j, t_ns in enumerate(stamps):
        for topic, msg in _input_messages(data.recording, j, t_ns):
            w.put(topic, t_ns, serialize(msg))


def _write_fdi(w: _TopicWriter, rec: Recording, out: FdiOutput, thr: NDArray[np.float64],
               stamps: list[int], serialize) -> None:
    """Residuals and flags per sample, the verdict on change, diagnostics per period."""
    res_msg = itf.fdi_residuals_msg(stamps[0], LABELS, np.full(N_RES, np.nan), thr,
                                    np.zeros(N_RES))
    flag_msg = itf.named_vector_msg(stamps[0], FLAG_NAMES, np.zeros(len(FLAG_NAMES)))
    mflags = method_flags(rec, out)
    diag = _Diagnostics(rec, out)
    diag_ns = int(round(DIAG_PERIOD_S * 1e9))
    prev_verdict, prev_slot = None, None
    for j, t_ns in enumerate(stamps):
        itf.fill_joint_state(res_msg, out.residuals[j], velocity=diag.threshold(j),
                             effort=out.flags[j].astype(float))
        w.put(itf.TOPIC_FDI_RESIDUALS, t_ns, serialize(itf.restamp(res_msg, t_ns)))
        itf.fill_joint_state(flag_msg, mflags[j])
        w.put(itf.TOPIC_FDI_FLAGS, t_ns, serialize(itf.restamp(flag_msg, t_ns)))
        if out.verdict[j] != prev_verdict:
            flagged = [RESIDUAL_NAMES[i] for i in np.flatnonzero(out.flags[j])]
            # as the node: every change on the history topic, the short state line beside it
            w.put(itf.TOPIC_FDI_VERDICT_HISTORY, t_ns,
                  serialize(itf.fdi_verdict_msg(t_ns, out.verdict[j], flagged)))
            w.put(itf.TOPIC_FDI_VERDICT, t_ns,
                  serialize(itf.fdi_verdict_state_msg(t_ns, out.verdict[j], len(flagged))))
            prev_verdict = out.verdict[j]
        slot = t_ns // diag_ns
        if slot != prev_slot:
            w.put(itf.TOPIC_DIAGNOSTICS, t_ns,
                  serialize(itf.diagnostics_msg(t_ns, diag.statuses(j))))
            prev_slot = slot


def write_output_bag(path: Path, data: SourceData, out: FdiOutput,
                     thresholds: Thresholds) -> int:
    """Write the replay's bag (module docstring); returns the number of messages written."""
    from rclpy.serialization import serialize_message

    from joint_msgs_py.bag import BagWriter
    rec = data.recording
    stamps = [int(s) for s in rec.extra['stamp_ns']]
    thr = np.asarray(thresholds.values, dtype=np.float64)
    w = _TopicWriter()
    _write_inputs(w, data, stamps, serialize_message)
    if stamps:
        _write_fdi(w, rec, out, thr, stamps, serialize_message)
    with BagWriter(path) as bag:
        w.write_to(bag)
    return w.written
