"""Evaluation helpers: turn simulated runs into FDI recordings and score verdicts.

This module is the only part of joint_fdi that may look at a simulation (it imports joint_sim):
it feeds the FDI the *measured* signals, the controller's command and the drive's switching
states of a run -- exactly what the graph's topics carry -- and keeps the true signals and the
fault schedule aside (``Recording.extra``) for scoring only.
"""
from __future__ import annotations

import numpy as np

from joint_fdi.recording import COMM_MISSING, COMM_OK, Recording, from_signals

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


def recording_from_sim(result, inputs=None, source: str = 'simulation') -> Recording:
    """The FDI's view of a :class:`joint_sim.simulate.SimResult` (measured signals only).

    ``inputs`` restricts the inputs (e.g. the prototype set ``q, theta_m, tau_j, i_q``).
    Samples a message fault kept from the receivers (``result.delivered``) are missing.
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
    rec = from_signals(result.t, signals, source=source,
                       extra={f'true/{k}': v for k, v in result.true.items()}, trace=trace)
    from joint_fdi.signals import GROUP_NAMES
    for topic, flags in result.delivered.items():
        g = TOPIC_GROUP.get(topic)
        if g is None or g not in rec.groups:
            continue
        gi = GROUP_NAMES.index(g)
        lost = np.asarray(flags) == 0
        rec.valid[lost, gi] = 0
        rec.comm_code[lost, gi] = COMM_MISSING
        rec.comm[g]['missing'] = int(np.count_nonzero(rec.comm_code[:, gi] != COMM_OK))
    return rec
