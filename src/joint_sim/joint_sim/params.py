"""Typed, validated parameters of the simulated joint, loaded from a ROS 2 parameter YAML file.

Every numeric field carries its SI unit in ``metadata['unit']`` and its admissible range in
``metadata['min']`` / ``metadata['max']`` (with ``min_open`` / ``max_open`` for strict bounds), so
that the ROS nodes turn the same fields into ``ParameterDescriptor`` s
(:mod:`joint_sim.ros_params`).
The YAML layout is the ROS 2 parameter-file layout::

    /**:
      ros__parameters:
        motor:
          resistance_ohm: 0.1935
          ...

so ``--ros-args --params-file joint_params.yaml`` works on the nodes.  Unknown keys, missing keys,
wrong types, NaN/inf and out-of-range values raise :class:`ParameterError` naming the field.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
import math
from pathlib import Path
from typing import Any

import yaml

from joint_msgs_py.typed_params import ParameterError, build, ros_parameters, to_dict
from joint_msgs_py.typed_params import Validated as _Validated
from joint_msgs_py.typed_params import field_spec as _f
from joint_sim.sensors import (
    AnalogSensorParams, EncoderParams, SensorBankParams, TorqueSensorParams,
)


@dataclass(frozen=True)
class MotorParams(_Validated):
    """BLDC in delta connection (thesis 4.1, eqs. 4.1-4.4)."""

    resistance_ohm: float = _f('ohm', 0.0, lo_open=True, doc='phase resistance R')
    inductance_h: float = _f('H', 0.0, lo_open=True, doc='phase self-inductance L')
    mutual_inductance_h: float = _f('H', doc='mutual inductance M_ind between phases')
    bemf_constant_vs_per_rad: float = _f('V s/rad', 0.0, lo_open=True,
                                         doc='k_m: coil EMF peak per motor speed; torque constant')
    pole_pairs: int = _f('-', 1, doc='p: electrical angle = p * theta_m')
    bemf_table_csv: str = field(metadata={
        'doc': 'CSV of the BEMF shape lambda(theta_e) (columns theta_e_rad, lambda_ab[, lambda_bc,'
               ' lambda_ca]); empty = sinusoid'})
    cogging_amplitude_nm: float = _f('N m', 0.0, doc='cogging torque amplitude')
    cogging_periods_per_rev: int = _f('-', 0, doc='cogging periods per mechanical revolution')
    cogging_table_csv: str = field(metadata={
        'doc': 'CSV of the cogging torque (columns theta_m_rad, tau_nm) over one revolution; '
               'empty = sinusoid from amplitude and periods'})

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.inductance_h - self.mutual_inductance_h <= 0 or \
                self.inductance_h + 2 * self.mutual_inductance_h <= 0:
            raise ParameterError('MotorParams.mutual_inductance_h makes the inductance matrix '
                                 'singular: need L - M > 0 and L + 2M > 0')


@dataclass(frozen=True)
class InverterParams(_Validated):
    """Three-leg MOSFET inverter with free-wheeling diodes (thesis Fig. 3.7, eq. 5.25)."""

    bus_voltage_v: float = _f('V', 0.0, lo_open=True, doc='DC bus U_dc')
    diode_forward_voltage_v: float = _f('V', 0.0, 5.0, doc='free-wheeling diode drop')


@dataclass(frozen=True)
class LuGreParams(_Validated):
    """LuGre friction (thesis eqs. 4.8-4.10), in the coordinates of the side it acts on."""

    coulomb_nm: float = _f('N m', 0.0, doc='tau_C: Coulomb friction')
    static_nm: float = _f('N m', 0.0, doc='tau_S: static (breakaway) friction')
    stribeck_velocity_rad_s: float = _f('rad/s', 0.0, lo_open=True, doc='Stribeck velocity')
    sigma0_nm_per_rad: float = _f('N m/rad', 0.0, doc='bristle stiffness')
    sigma1_nms_per_rad: float = _f('N m s/rad', 0.0, doc='bristle damping')
    sigma2_nms_per_rad: float = _f('N m s/rad', 0.0, doc='viscous friction')

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.static_nm < self.coulomb_nm:
            raise ParameterError(f'{type(self).__name__}.static_nm must be >= coulomb_nm')
        if self.coulomb_nm > 0 and self.sigma0_nm_per_rad == 0:
            raise ParameterError(f'{type(self).__name__}.sigma0_nm_per_rad must be > 0 when '
                                 'coulomb_nm > 0')


@dataclass(frozen=True)
class MechanicsParams(_Validated):
    """Two-mass flexible joint (thesis eqs. 4.5-4.7, 4.11-4.13) with gravity and load."""

    gear_ratio: float = _f('-', 0.0, lo_open=True, doc='N')
    motor_inertia_kgm2: float = _f('kg m^2', 0.0, lo_open=True, doc='B_m, motor side')
    link_inertia_kgm2: float = _f('kg m^2', 0.0, lo_open=True, doc='M, link side')
    damping_nms_per_rad: float = _f('N m s/rad', 0.0, doc='d, joint damping (eq. 4.6)')
    stiffness_a1_nm_per_rad: float = _f('N m/rad', 0.0, lo_open=True, doc='a1 (eq. 4.11)')
    stiffness_a2_nm_per_rad3: float = _f('N m/rad^3', doc='a2 (eq. 4.11)')
    stiffness_a3_nm_per_rad5: float = _f('N m/rad^5', doc='a3 (eq. 4.11)')
    stiffness_valid_deflection_rad: float = _f(
        'rad', 0.0, lo_open=True, doc='|delta| up to which the polynomial holds; beyond: slope K3')
    stiffness_k3_nm_per_rad: float = _f('N m/rad', 0.0, lo_open=True,
                                        doc='slope beyond the valid range')
    hysteresis_alpha_per_rad: float = _f('1/rad', 0.0, doc='alpha (eq. 4.12)')
    hysteresis_a_nm_per_rad: float = _f('N m/rad', 0.0, doc='A (eq. 4.12)')
    gravity_mass_length_kgm: float = _f('kg m', 0.0, doc='m * l_c of the link')
    gravity_m_s2: float = _f('m/s^2', 0.0, doc='g')
    gravity_angle_offset_rad: float = _f(
        'rad', -math.pi, math.pi,
        doc='tau_g = m g l sin(q + offset); 0: link hangs down at q = 0 (thesis)')
    load_torque_nm: float = _f('N m', doc='tau_L, constant load torque at the link')

    def __post_init__(self) -> None:
        super().__post_init__()
        d = self.stiffness_valid_deflection_rad
        slope = (self.stiffness_a1_nm_per_rad + 3 * self.stiffness_a2_nm_per_rad3 * d ** 2
                 + 5 * self.stiffness_a3_nm_per_rad5 * d ** 4)
        if slope <= 0:
            raise ParameterError('MechanicsParams.stiffness_valid_deflection_rad: the stiffness '
                                 'polynomial is not increasing up to this deflection')


@dataclass(frozen=True)
class DriveParams(_Validated):
    """The drive's fast inner loop: commutation and dq current control (runs at the PWM rate)."""

    pwm_frequency_hz: float = _f('Hz', 1000.0, 200000.0, doc='PWM / current-loop / step rate')
    current_bandwidth_hz: float = _f('Hz', 0.0, lo_open=True, doc='PI current loop bandwidth')
    current_limit_a_rms: float = _f('A', 0.0, lo_open=True,
                                    doc='line-current limit (rms) protecting the gear')
    max_modulation: float = _f('-', 0.0, 1.0, lo_open=True,
                               doc='|v_dq| limit as a fraction of the measured bus voltage')


@dataclass(frozen=True)
class ControllerParams(_Validated):
    """Torque controller (outer loop): PD on the motor position with gravity compensation."""

    rate_hz: float = _f('Hz', 1.0, 100000.0, doc='controller / sensor sampling rate')
    kp_nm_per_rad: float = _f('N m/rad', 0.0, doc='stiffness gain, link coordinates')
    kd_nms_per_rad: float = _f('N m s/rad', 0.0, doc='damping gain, link coordinates')
    gravity_compensation: bool = field(metadata={
        'doc': 'add m g l sin(q_d + offset) and its elastic offset'})
    motor_torque_limit_nm: float = _f('N m', 0.0, lo_open=True, doc='|tau_m_des| limit')


@dataclass(frozen=True)
class TrajectoryParams(_Validated):
    """Reference trajectories: thesis eq. 4.14 or the prototype's waypoints (thesis Fig. 6.2)."""

    kind: str = field(metadata={'doc': "'thesis' or 'prototype'"})
    amplitude_rad: float = _f('rad', 0.0, doc='thesis: q_id amplitude (5 deg)')
    frequency_hz: float = _f('Hz', 0.0, doc='thesis: q_id frequency (0.5 Hz)')
    waypoints_rad: tuple = field(metadata={
        'doc': 'prototype: link angles approached one after another (rad)'})
    move_time_s: float = _f('s', 0.0, lo_open=True, doc='prototype: duration of each move')
    dwell_time_s: float = _f('s', 0.0, doc='prototype: hold time at each waypoint')

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.kind not in ('thesis', 'prototype'):
            raise ParameterError(f"TrajectoryParams.kind must be 'thesis' or 'prototype', "
                                 f'got {self.kind!r}')
        if not self.waypoints_rad or not all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w)
                for w in self.waypoints_rad):
            raise ParameterError('TrajectoryParams.waypoints_rad must be a non-empty list of '
                                 'finite angles (rad)')


@dataclass(frozen=True)
class SimParams(_Validated):
    """Run settings: duration, seed, and the mechanics step as a multiple of the PWM step."""

    duration_s: float = _f('s', 0.0, lo_open=True, doc='simulated time')
    seed: int = _f('-', 0, doc='seed of all noise generators')
    mechanics_every_pwm_steps: int = _f(
        '-', 1, 20, doc='mechanics (RK4) step = this many PWM steps (multi-rate; 1 = same rate)')


@dataclass(frozen=True)
class JointParams:
    """The whole parameter set of the simulated joint."""

    motor: MotorParams
    inverter: InverterParams
    motor_friction: LuGreParams
    link_friction: LuGreParams
    mechanics: MechanicsParams
    drive: DriveParams
    controller: ControllerParams
    trajectory: TrajectoryParams
    sensors: SensorBankParams
    sim: SimParams

    def __post_init__(self) -> None:
        ratio = self.drive.pwm_frequency_hz / self.controller.rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ParameterError('drive.pwm_frequency_hz must be an integer multiple of '
                                 f'controller.rate_hz (got ratio {ratio})')
        if round(ratio) % self.sim.mechanics_every_pwm_steps:
            raise ParameterError('sim.mechanics_every_pwm_steps must divide the PWM steps per '
                                 f'control period ({round(ratio)})')

    @property
    def substeps(self) -> int:
        """Number of PWM/electrical steps per controller (= sensor) period."""
        return int(round(self.drive.pwm_frequency_hz / self.controller.rate_hz))

    @property
    def dt_fast_s(self) -> float:
        """Electrical / PWM step in s."""
        return 1.0 / self.drive.pwm_frequency_hz

    @property
    def dt_control_s(self) -> float:
        """Controller / sensor period in s."""
        return 1.0 / self.controller.rate_hz


# ---------------------------------------------------------------------------------------------
# Building dataclasses from nested dicts, with exact error messages.

def default_params_path() -> Path:
    """Path of the reference parameter file shipped with the package."""
    return Path(str(resources.files('joint_sim') / 'config' / 'joint_params.yaml'))


def load_params(path: str | Path | None = None,
                overrides: Mapping[str, Any] | None = None) -> JointParams:
    """Load and validate a parameter file (default: the reference set).

    Parameters
    ----------
    path
        ROS 2 parameter YAML file; ``None`` uses :func:`default_params_path`.
    overrides
        Dotted names to replace after loading, e.g. ``{'sim.seed': 3}``; validated like the file.
    """
    p = Path(path) if path is not None else default_params_path()
    try:
        doc = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ParameterError(f'cannot read parameter file {p}: {err}') from err
    data = _deep_copy(ros_parameters(doc, str(p)))
    for dotted, value in (overrides or {}).items():
        node = data
        keys = dotted.split('.')
        for k in keys[:-1]:
            if not isinstance(node.get(k), dict):
                raise ParameterError(f'unknown parameter {dotted}')
            node = node[k]
        if keys[-1] not in node:
            raise ParameterError(f'unknown parameter {dotted}')
        node[keys[-1]] = value
    return build(JointParams, data)


def _deep_copy(m: Mapping[str, Any]) -> dict:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in m.items()}


def dump_params(params: JointParams, path: str | Path) -> None:
    """Write ``params`` as a ROS 2 parameter file that :func:`load_params` reads back."""
    Path(path).write_text(yaml.safe_dump({'/**': {'ros__parameters': to_dict(params)}},
                                         sort_keys=False))


__all__ = [
    'AnalogSensorParams', 'ControllerParams', 'DriveParams', 'EncoderParams', 'InverterParams',
    'JointParams', 'LuGreParams', 'MechanicsParams', 'MotorParams', 'ParameterError',
    'SensorBankParams', 'SimParams', 'TorqueSensorParams', 'TrajectoryParams', 'build',
    'default_params_path', 'dump_params', 'load_params', 'ros_parameters', 'to_dict',
]
