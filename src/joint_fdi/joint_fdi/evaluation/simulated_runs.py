"""Evaluation helpers: turn simulated runs into FDI recordings and score verdicts.

This module is the only part of joint_fdi that may look at a simulation (it imports joint_sim):
it feeds the FDI the *measured* signals, the controller's command and the drive's switching
states of a run -- exactly what the graph's topics carry -- and keeps the true signals and the
fault schedule aside (``Recording.extra``) for scoring only.

A run's plant is ``'nominal'`` (the reference joint, exactly the FDI's model) or
``'spread:<seed>'``: drawn from the parameter envelope (:mod:`joint_sim.spread`) while the
controller, and the FDI, keep the nominal model (:func:`plant_params`, :func:`simulate_plant`).
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from joint_fdi.core.recording import COMM_MISSING, Recording, from_signals

#: the plant of a run: the reference joint, or ``SPREAD_PREFIX + str(seed)``
PLANT_NOMINAL = 'nominal'
SPREAD_PREFIX = 'spread:'

#: FDI input <- (SimResult group, signal name)
SIM_INPUTS = {
    'q': ('measured', 'q'), 'theta_m': ('measured', 'theta_m'), 'tau_j': ('measured', 'tau_j'),
    'i1': ('measured', 'i1'), 'i2': ('measured', 'i2'), 'i3': ('measured', 'i3'),
    'u_dc': ('measured', 'u_dc'), 'i_q': ('period', 'i_q_drive'),
    'duty_a': ('period', 'duty_a'), 'duty_b': ('period', 'duty_b'),
    'duty_c': ('period', 'duty_c'), 'tau_m_des': ('command', 'tau_m_des'),
}
#: sensor topic short name -> FDI group (the message faults act per topic)
TOPIC_GROUP = {'motor_encoder': 'motor_encoder', 'link_encoder': 'link_encoder',
               'joint_torque': 'joint_torque', 'line_currents': 'line_currents',
               'bus_voltage': 'bus_voltage'}


def parse_plant(plant: object) -> int | None:
    """The spread seed of a plant name: None for ``'nominal'``, N for ``'spread:N'``.

    ValueError (naming the value) for anything else; N is an integer in [0, 2^31).
    """
    if plant == PLANT_NOMINAL:
        return None
    text = plant[len(SPREAD_PREFIX):] if isinstance(plant, str) and \
        plant.startswith(SPREAD_PREFIX) else ''
    if not (text.isdigit() and text.isascii()) or int(text) >= 2 ** 31:
        raise ValueError(f"plant must be 'nominal' or 'spread:<seed>' with a seed in "
                         f'[0, 2^31), got {plant!r}')
    return int(text)


def plant_name(spread_seed: int | None) -> str:
    """Inverse of :func:`parse_plant`."""
    return PLANT_NOMINAL if spread_seed is None else f'{SPREAD_PREFIX}{int(spread_seed)}'


@lru_cache(maxsize=1)
def _shipped_envelope():
    from joint_sim.spread import load_envelope
    return load_envelope()


def plant_params(nominal, plant: str, envelope=None):
    """The parameters of ``plant`` around ``nominal`` and the numbers drawn (``{}``: nominal).

    ``envelope``: a :class:`joint_sim.spread.Envelope`; None: the shipped one.
    """
    from joint_sim.spread import draw_plant
    seed = parse_plant(plant)
    if seed is None:
        return nominal, {}
    return draw_plant(nominal, _shipped_envelope() if envelope is None else envelope, seed)


def simulate_plant(nominal, plant: str, duration_s: float, schedule=None, envelope=None):
    """Simulate ``plant`` (:func:`plant_params`) under the nominal controller.

    ``schedule``: a :class:`joint_faults.schedule.Schedule` of plant and sensor faults (None:
    fault-free, fully compiled).  Returns the :class:`joint_sim.simulate.SimResult` and the
    numbers drawn for the plant.
    """
    from joint_sim.faults import Injector
    from joint_sim.simulate import simulate
    params, drawn = plant_params(nominal, plant, envelope)
    faults = None if schedule is None else Injector(params, schedule)
    res = simulate(params, duration_s, faults=faults,
                   controller_params=nominal if drawn else None)
    return res, drawn


def recording_from_sim(result, inputs=None, source: str = 'simulation',
                       window_s: float | None = None) -> Recording:
    """The FDI's view of a :class:`joint_sim.simulate.SimResult` (measured signals only).

    ``inputs`` restricts the inputs (e.g. the prototype set ``q, theta_m, tau_j, i_q``).  A run
    with message faults (``result.messages``) is replayed message by message, in delivery order,
    through the same :class:`joint_fdi.core.alignment.Aligner` as in the graph, so drops, delays,
    stale repeats and reordering reach the FDI as they would on the wire.
    """
    names = list(SIM_INPUTS) if inputs is None else list(inputs)
    signals = {}
    for name in names:
        group, key = SIM_INPUTS[name]
        signals[name] = np.asarray(getattr(result, group)[key], dtype=np.float64)
    trace = None
    if 'duty_a' in names and getattr(result, 'duty_trace', None) is not None \
            and result.duty_trace.shape[:1] == result.t.shape:
        # (n, S, 3) -> leg-major (n, 3 S), as the drive-state message carries it
        trace = np.transpose(result.duty_trace, (0, 2, 1)).reshape(result.t.shape[0], -1)
    extra = {f'true/{k}': v for k, v in result.true.items()}
    rec = from_signals(result.t, signals, source=source, extra=extra, trace=trace)
    if getattr(result, 'messages', None):
        if window_s is None:
            from joint_fdi.core.params import load_fdi_params
            window_s = load_fdi_params().processing.align_window_s
        rec = _through_aligner(result, rec, signals, trace, window_s, source, extra)
    return rec


def _through_aligner(result, rec: Recording, signals: dict, trace, window_s: float,
                     source: str, extra: dict) -> Recording:
    """Replay the delivered sensor messages and the drive/command streams through the aligner."""
    from joint_fdi.core.alignment import Aligner, stack_samples
    from joint_fdi.core.signals import G_CMD, G_IQ, G_SW, GROUP_INPUTS, GROUP_NAMES, INPUT_NAMES
    period = float(result.t[1] - result.t[0]) if result.t.size > 1 else 1e-3
    ns = int(round(period * 1e9))
    groups = set(rec.groups)
    al = Aligner(period, window_s, expected=tuple(groups))
    by_k: dict[int, list] = {}
    for k, topic, stamp_k, values in result.messages:
        by_k.setdefault(k, []).append((topic, stamp_k, values))
    out = []
    n = result.t.size
    for k in range(n):
        for topic, stamp_k, values in by_k.get(k, ()):
            g = TOPIC_GROUP.get(topic)
            if g not in groups:
                continue
            gi = GROUP_NAMES.index(g)
            out += al.push(gi, stamp_k * ns, tuple(values[:len(GROUP_INPUTS[gi])]))
        for gi in (G_SW, G_IQ, G_CMD):
            if GROUP_NAMES[gi] not in groups:
                continue
            vals = tuple(float(signals[INPUT_NAMES[i]][k]) for i in GROUP_INPUTS[gi])
            if gi == G_SW and trace is not None:
                vals = vals + tuple(trace[k].tolist())
            out += al.push(gi, k * ns, vals)
    out += al.flush()
    a = stack_samples([s for s in out if 0 <= s.k < n])
    idx = a['k']
    u = rec.u.copy()
    valid = np.zeros_like(rec.valid)
    code = np.full_like(rec.comm_code, COMM_MISSING)
    u[idx], valid[idx], code[idx] = a['u'], a['valid'], a['code']
    tr = None
    if trace is not None:
        tr = np.full_like(trace, np.nan)
        if a['trace'] is not None and a['trace'].shape[1] == trace.shape[1]:
            tr[idx] = a['trace']
    comm = al.summary()
    return Recording(t=rec.t, u=u, valid=valid, groups=rec.groups, source=source,
                     comm={g: comm.get(g, rec.comm[g]) for g in rec.groups}, comm_code=code,
                     extra=extra, trace=tr)


def write_graph_bag(path: Path, res, n: int | None = None) -> Path:
    """Write the FDI input messages of a simulation as the graph's nodes publish them.

    A rosbag2 MCAP bag at ``path`` with the sensor topics, the drive state (with its duty trace)
    and the command, one message each per sample (the first ``n`` samples): a graph recording
    made without ROS, for replay tests and benchmarks.
    """
    from rclpy.serialization import serialize_message

    from joint_fdi.online.topic_decoding import FDI_INPUT_TOPICS
    from joint_msgs_py import interface as itf
    from joint_msgs_py.bag import BagWriter
    from joint_sim.plant.core import PERIOD_NAMES
    me, per, cmd = res.measured, res.period, res.command
    n = len(res.t) if n is None else n
    with BagWriter(path) as w:
        for topic, msgtype in FDI_INPUT_TOPICS.items():
            w.add_topic(topic, msgtype)
        for k, t_ns in enumerate(np.round(np.asarray(res.t) * 1e9).astype(np.int64)[:n]):
            t_ns = int(t_ns)
            msgs = itf.sensor_msgs_of(t_ns, me['q'][k], me['dq'][k], me['theta_m'][k],
                                      me['dtheta_m'][k], me['tau_j'][k], me['i1'][k],
                                      me['i2'][k], me['i3'][k], me['u_dc'][k])
            msgs[itf.TOPIC_DRIVE_STATE] = itf.set_duty_trace(itf.named_vector_msg(
                t_ns, PERIOD_NAMES, [per[p][k] for p in PERIOD_NAMES]), res.duty_trace[k])
            msgs[itf.TOPIC_COMMAND] = itf.command_msg(t_ns, cmd['tau_m_des'][k], cmd['q_d'][k],
                                                      cmd['dq_d'][k], cmd['ddq_d'][k])
            for topic, msg in msgs.items():
                w.write(topic, t_ns, serialize_message(msg))
    return path
