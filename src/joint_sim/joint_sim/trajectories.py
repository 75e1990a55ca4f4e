"""Reference trajectories of the link.

- ``thesis`` (eq. 4.14): ``q_id = A sin(2 pi f t)`` with A = 5 deg, f = 0.5 Hz.
- ``prototype`` (thesis Fig. 6.2): the waypoints are approached one after another, each in a
  quintic (minimum-jerk) move of ``move_time_s`` from rest to rest, followed by a dwell of
  ``dwell_time_s``; the start is q = 0.  After the last waypoint the reference holds.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from joint_sim.params import TrajectoryParams

KIND_THESIS = 0
KIND_PROTOTYPE = 1


class TrajectoryKernelParams(NamedTuple):
    """numba view of :class:`TrajectoryParams`."""

    kind: int
    amplitude: float
    frequency: float
    waypoints: np.ndarray
    move_time: float
    dwell_time: float


def trajectory_kernel(p: TrajectoryParams) -> TrajectoryKernelParams:
    """Kernel parameters of a trajectory."""
    return TrajectoryKernelParams(
        kind=KIND_THESIS if p.kind == 'thesis' else KIND_PROTOTYPE,
        amplitude=p.amplitude_rad, frequency=p.frequency_hz,
        waypoints=np.asarray(p.waypoints_rad, dtype=np.float64), move_time=p.move_time_s,
        dwell_time=p.dwell_time_s)


@numba.njit(cache=True, error_model='numpy')
def reference(tk: TrajectoryKernelParams, t: float):
    """Reference ``(q_d, dq_d, ddq_d)`` at time t (rad, rad/s, rad/s^2)."""
    if tk.kind == KIND_THESIS:
        w = 2.0 * math.pi * tk.frequency
        return (tk.amplitude * math.sin(w * t), tk.amplitude * w * math.cos(w * t),
                -tk.amplitude * w * w * math.sin(w * t))
    seg = tk.move_time + tk.dwell_time
    n = tk.waypoints.shape[0]
    j = int(math.floor(t / seg)) if t > 0.0 else 0
    if j >= n:
        return tk.waypoints[n - 1], 0.0, 0.0
    start = 0.0 if j == 0 else tk.waypoints[j - 1]
    delta = tk.waypoints[j] - start
    tau = (t - j * seg) / tk.move_time
    if tau >= 1.0:
        return tk.waypoints[j], 0.0, 0.0
    if tau <= 0.0:
        return start, 0.0, 0.0
    s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / tk.move_time
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (tk.move_time * tk.move_time)
    return start + delta * s, delta * ds, delta * dds
