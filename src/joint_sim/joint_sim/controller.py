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

Modes (fault management, thesis 2.2 step 3; :func:`controller_mode_step` with a mode state
``ms`` of ``MS_LEN`` slots, the requested action set by :func:`request_action`):

- ``MODE_NORMAL``: exactly :func:`controller_step` (the same compiled function, bit-identical);
- ``MODE_TOLERANT``: the motor encoder is isolated as faulty, the law runs on its analytical
  redundancy (thesis eq. 5.49) ``theta^ = q + tau_J / a1`` (link coordinates, i.e. theta_m^ / N
  with the controller's own linear spring ``a1``, the one its gravity pre-deflection uses) and
  ``dtheta^ = dq + (d tau_J / dt) / a1`` (the link encoder's velocity plus the low-passed
  difference of tau_J, ``EST_TAU_RATE_FILTER_HZ``); the estimate is tracked in every mode from
  the q and tau_J samples the controller receives, so it is warm at the switch (the switch is
  not blended: a critically damped return from the error at the switch was tried and measured
  not to lower the transient, see the README's fault-management figures);
- ``MODE_BRAKE``: safe stop, controlled braking: from the position and velocity at the start of
  the stop ``(q0, dq0)`` the reference velocity ramps linearly to zero over ``ramp_s``
  (``qs = q0 + dq0 (tau - tau^2 / (2 ramp_s))``), the same PD law with gravity compensation at
  ``qs`` follows it with the motor torque limited to ``brake_torque_nm``; it runs on the
  estimate when the controller was tolerating a motor-encoder fault;
- ``MODE_OFF``: after ``brake_s`` of braking the torque is zero and the drive is disabled (all
  six switches open: :func:`controller_mode_step` returns False, the plant's leg enables go to
  zero).  Braking and off are latched: no later request leaves them.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from joint_msgs_py.names import (
    ACTION_NONE, ACTION_SAFE_STOP, ACTION_TOLERATE_MOTOR_ENCODER, ACTION_WARN,
)
from joint_sim.params import JointParams
from joint_sim.sensors import M_DQ, M_DTHETA_M, M_Q, M_TAU_J, M_THETA_M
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


# ----------------------------------------------------------------------------- modes
MODE_NORMAL, MODE_TOLERANT, MODE_BRAKE, MODE_OFF = range(4)
MODE_NAMES = ('normal', 'tolerant', 'brake', 'off')
#: the mode each fault-management action (joint_msgs_py.names.FDI_ACTIONS) asks for
ACTION_MODES = {ACTION_NONE: MODE_NORMAL, ACTION_WARN: MODE_NORMAL,
                ACTION_TOLERATE_MOTOR_ENCODER: MODE_TOLERANT, ACTION_SAFE_STOP: MODE_BRAKE}
#: low-pass of the torque-rate term of the estimated motor velocity (tolerant mode) [Hz]
EST_TAU_RATE_FILTER_HZ = 50.0

# mode state slots (float64 array of MS_LEN)
MS_MODE = 0          # mode of the last step (MODE_*)
MS_REQUEST = 1       # requested mode (MODE_*), applied at the next step
MS_T0 = 2            # start of the braking (s)
MS_Q0 = 3            # brake reference: start position (rad, link) ...
MS_DQ0 = 4           # ... and velocity (rad/s)
MS_BRAKE_S = 5       # braking time before the drive is disabled (s)
MS_RAMP_S = 6        # time the reference velocity ramps to zero in (s)
MS_BRAKE_TAU = 7     # motor torque limit while braking (N m)
MS_USE_EST = 8       # 1: braking on the estimate (the motor encoder was tolerated)
MS_TAU_PREV = 9      # last tau_J sample (N m), NaN before the first
MS_DTAU = 10         # low-passed d tau_J / dt (N m/s)
MS_EST_TH = 11       # estimate theta^ = q + tau_J / a1 (rad, link), NaN before the first
MS_EST_DTH = 12      # estimate dtheta^ (rad/s, link)
MS_LEN = 13


class ControllerModeError(ValueError):
    """A mode request the controller cannot carry out (unknown action, bad braking values)."""


def new_mode_state() -> NDArray[np.float64]:
    """Mode state of a controller that starts in normal mode (no estimate yet)."""
    ms = np.zeros(MS_LEN)
    ms[MS_TAU_PREV] = math.nan
    ms[MS_EST_TH] = math.nan
    ms[MS_EST_DTH] = math.nan
    return ms


def request_action(ms: NDArray[np.float64], action: str, brake_s: float = 0.0,
                   ramp_s: float = 0.0, brake_torque_nm: float = 0.0) -> None:
    """Ask for the mode of a fault-management ``action``; it applies at the next step.

    ``brake_s``, ``ramp_s`` (s) and ``brake_torque_nm`` (N m) are used by ``safe_stop`` only
    (then ``0 <= ramp_s <= brake_s`` and ``brake_torque_nm > 0``); a safe stop that has started
    keeps its own values.
    """
    try:
        mode = ACTION_MODES[action]
    except KeyError:
        raise ControllerModeError(f'unknown action {action!r} (known: '
                                  f'{", ".join(ACTION_MODES)})') from None
    if mode == MODE_BRAKE:
        vals = (brake_s, ramp_s, brake_torque_nm)
        if not all(math.isfinite(v) for v in vals) or not 0.0 <= ramp_s <= brake_s \
                or brake_torque_nm <= 0.0:
            raise ControllerModeError(
                f'safe_stop needs 0 <= ramp_s <= brake_s and brake_torque_nm > 0, got '
                f'brake_s={brake_s!r}, ramp_s={ramp_s!r}, brake_torque_nm={brake_torque_nm!r}')
        if ms[MS_MODE] < MODE_BRAKE:
            ms[MS_BRAKE_S] = brake_s
            ms[MS_RAMP_S] = ramp_s
            ms[MS_BRAKE_TAU] = brake_torque_nm
    ms[MS_REQUEST] = mode


@numba.njit(cache=True, error_model='numpy')
def _track_estimate(ck: ControllerKernelParams, dt: float, meas: NDArray[np.float64],
                    ms: NDArray[np.float64]) -> None:
    """Update theta^ and dtheta^ from this sample's q, dq and tau_J (kept when they are NaN)."""
    tau = meas[M_TAU_J]
    q = meas[M_Q]
    dq = meas[M_DQ]
    if not (math.isfinite(tau) and math.isfinite(q) and math.isfinite(dq)):
        return
    prev = ms[MS_TAU_PREV]
    if math.isfinite(prev):
        a = math.exp(-2.0 * math.pi * EST_TAU_RATE_FILTER_HZ * dt)
        ms[MS_DTAU] = a * ms[MS_DTAU] + (1.0 - a) * (tau - prev) / dt
    ms[MS_TAU_PREV] = tau
    ms[MS_EST_TH] = q + tau / ck.a1
    ms[MS_EST_DTH] = dq + ms[MS_DTAU] / ck.a1


@numba.njit(cache=True, error_model='numpy')
def _pd(ck: ControllerKernelParams, q_d: float, dq_d: float, theta: float, dtheta: float,
        limit: float) -> float:
    """The controller's law (see the module docstring) on a given theta, dtheta (link)."""
    tau_g = ck.mgl * math.sin(q_d + ck.g_off) if ck.gravity else 0.0
    theta_d = q_d + tau_g / ck.a1
    tau = (ck.kp * (theta_d - theta) + ck.kd * (dq_d - dtheta) + tau_g) / ck.n
    if tau > limit:
        tau = limit
    elif tau < -limit:
        tau = -limit
    return tau


@numba.njit(cache=True, error_model='numpy')
def controller_mode_step(ck: ControllerKernelParams, t: float, dt: float,
                         meas: NDArray[np.float64], ms: NDArray[np.float64],
                         out: NDArray[np.float64]) -> bool:
    """The command of the period starting at t in the controller's mode; False = drive off.

    ``dt`` is the control period (s); ``ms`` the mode state (:func:`new_mode_state`), updated
    in place: the requested mode is taken up here (braking and off are latched).
    """
    _track_estimate(ck, dt, meas, ms)
    mode = int(ms[MS_MODE])
    req = int(ms[MS_REQUEST])
    has_est = math.isfinite(ms[MS_EST_TH])
    if mode < MODE_BRAKE:
        if req == MODE_BRAKE:
            use_est = mode == MODE_TOLERANT and has_est
            if use_est:
                th, dth = ms[MS_EST_TH], ms[MS_EST_DTH]
            else:
                th, dth = meas[M_THETA_M] / ck.n, meas[M_DTHETA_M] / ck.n
            tau_g = ck.mgl * math.sin(th + ck.g_off) if ck.gravity else 0.0
            ms[MS_USE_EST] = 1.0 if use_est else 0.0
            ms[MS_T0] = t
            ms[MS_Q0] = th - tau_g / ck.a1
            ms[MS_DQ0] = dth
            mode = MODE_BRAKE
        else:
            mode = req
    if mode == MODE_BRAKE and t - ms[MS_T0] >= ms[MS_BRAKE_S] - 1e-9:
        mode = MODE_OFF
    ms[MS_MODE] = mode
    if mode == MODE_NORMAL or (mode == MODE_TOLERANT and not has_est):
        # no estimate yet (q or tau_J never received): the measured motor position is all there is
        controller_step(ck, t, meas, out)
        return True
    if mode == MODE_TOLERANT:
        q_d, dq_d, ddq_d = reference(ck.traj, t)
        out[C_TAU_M_DES] = _pd(ck, q_d, dq_d, ms[MS_EST_TH], ms[MS_EST_DTH], ck.limit)
        out[C_Q_D] = q_d
        out[C_DQ_D] = dq_d
        out[C_DDQ_D] = ddq_d
        return True
    tau_r = t - ms[MS_T0]
    ramp = ms[MS_RAMP_S]
    q0, dq0 = ms[MS_Q0], ms[MS_DQ0]
    if tau_r < ramp:
        qs = q0 + dq0 * (tau_r - 0.5 * tau_r * tau_r / ramp)
        dqs = dq0 * (1.0 - tau_r / ramp)
        ddqs = -dq0 / ramp
    else:
        qs = q0 + 0.5 * dq0 * ramp
        dqs = 0.0
        ddqs = 0.0
    out[C_Q_D] = qs
    out[C_DQ_D] = dqs
    out[C_DDQ_D] = ddqs
    if mode == MODE_OFF:
        out[C_TAU_M_DES] = 0.0
        out[C_DQ_D] = 0.0
        out[C_DDQ_D] = 0.0
        return False
    if ms[MS_USE_EST] > 0.0:
        th, dth = ms[MS_EST_TH], ms[MS_EST_DTH]
    else:
        th, dth = meas[M_THETA_M] / ck.n, meas[M_DTHETA_M] / ck.n
    out[C_TAU_M_DES] = _pd(ck, qs, dqs, th, dth, min(ms[MS_BRAKE_TAU], ck.limit))
    return True
