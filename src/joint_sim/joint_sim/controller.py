"""Torque controller (outer loop, 1 kHz): follows the link reference from the sensor outputs.

A motor-position PD with elastic gravity compensation (the standard, passivity-based regulator
of flexible joints)::

    theta    = theta_m / N,  dtheta = dtheta_m / N          (measured, link coordinates; eq. 4.15)
    tau_g,d  = m g l sin(q_d + offset)                      (0 without gravity compensation)
    theta_d  = q_d + tau_g,d / a1                           (spring pre-deflection for gravity)
    tau_link = Kp (theta_d - theta) + Kd (dq_d - dtheta) + tau_g,d
    tau_m,des = clip(tau_link / N, +-limit)

It uses only the measured signals and the trajectory, never the plant state.  There is no
acceleration feed-forward, so the link follows 'a little behind' the reference (thesis Fig. 4.8).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from joint_sim.params import JointParams
from joint_sim.sensors import M_DTHETA_M, M_THETA_M
from joint_sim.trajectories import TrajectoryKernelParams, reference, trajectory_kernel

C_TAU_M_DES, C_Q_D, C_DQ_D, C_DDQ_D = range(4)
C_LEN = 4
COMMAND_NAMES = ('tau_m_des', 'q_d', 'dq_d', 'ddq_d')
COMMAND_UNITS = ('N m', 'rad', 'rad/s', 'rad/s^2')


class ControllerKernelParams(NamedTuple):
    """numba view of the controller parameters plus the model values it needs."""

    kp: float
    kd: float
    gravity: bool
    limit: float
    n: float
    a1: float
    mgl: float
    g_off: float
    traj: TrajectoryKernelParams


def controller_kernel(p: JointParams) -> ControllerKernelParams:
    """Kernel parameters of the controller (its model values come from the parameter set)."""
    c, me = p.controller, p.mechanics
    return ControllerKernelParams(
        kp=c.kp_nm_per_rad, kd=c.kd_nms_per_rad, gravity=c.gravity_compensation,
        limit=c.motor_torque_limit_nm, n=me.gear_ratio, a1=me.stiffness_a1_nm_per_rad,
        mgl=me.gravity_mass_length_kgm * me.gravity_m_s2, g_off=me.gravity_angle_offset_rad,
        traj=trajectory_kernel(p.trajectory))


@numba.njit(cache=True, error_model='numpy')
def controller_step(ck: ControllerKernelParams, t: float, meas: NDArray[np.float64],
                    out: NDArray[np.float64]) -> None:
    """Compute the command of the period starting at t from the measured signals ``meas``."""
    q_d, dq_d, ddq_d = reference(ck.traj, t)
    tau_g = ck.mgl * math.sin(q_d + ck.g_off) if ck.gravity else 0.0
    theta_d = q_d + tau_g / ck.a1
    theta = meas[M_THETA_M] / ck.n
    dtheta = meas[M_DTHETA_M] / ck.n
    tau_link = ck.kp * (theta_d - theta) + ck.kd * (dq_d - dtheta) + tau_g
    tau = tau_link / ck.n
    if tau > ck.limit:
        tau = ck.limit
    elif tau < -ck.limit:
        tau = -ck.limit
    out[C_TAU_M_DES] = tau
    out[C_Q_D] = q_d
    out[C_DQ_D] = dq_d
    out[C_DDQ_D] = ddq_d
