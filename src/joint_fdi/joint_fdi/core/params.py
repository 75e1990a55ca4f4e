"""FDI parameters: the FDI's own model of the joint (thesis Tables 5.1 / 6.1) and its processing.

Loaded from one ROS 2 parameter file (``config/fdi_params.yaml``, layout ``/**: ros__parameters:``)
so ``--ros-args --params-file`` works on the FDI node.  These are the FDI's *beliefs* about the
joint -- for a real prototype they come from ``identify`` -- never the simulation's internals.
Every numeric field carries its SI unit and range; unknown, missing or out-of-range values raise
:class:`FdiParameterError` naming the field.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
import yaml

from joint_msgs_py.typed_params import ParameterError, Validated, build, ros_parameters, to_dict
from joint_msgs_py.typed_params import field_spec as _f

CURRENT_SOURCES = ('auto', 'line', 'iq')
TABLE_POINTS = 720


class FdiParameterError(ParameterError):
    """An FDI parameter file or value is invalid; the message names the field."""


#: the link bearing's friction fields: written only where identified and positive, else 0
#: (``fdi_commission``, ``identify``), never carried over from another joint's model
LINK_FRICTION_FIELDS = ('link_coulomb_friction_nm', 'link_viscous_friction_nms_per_rad')


@dataclass(frozen=True)
class ModelParams(Validated):
    """The joint model the FDI uses (thesis Table 5.1; Table 6.1 for the prototype)."""

    gear_ratio: float = _f('-', 0.0, lo_open=True,
                           doc='N, gear train transmission ratio (close to 1 when the motor '
                               'angle is logged at the link side)')
    stiffness_nm_per_rad: float = _f('N m/rad', 0.0, lo_open=True, doc='K, joint stiffness')
    stiffness_a2_nm_per_rad3: float = _f(
        'N m/rad^3', doc='cubic stiffness term (0: linear spring as in the thesis)')
    stiffness_a3_nm_per_rad5: float = _f(
        'N m/rad^5', doc='quintic stiffness term (0: linear spring as in the thesis)')
    stiffness_valid_deflection_rad: float = _f(
        'rad', 0.0, lo_open=True, doc='deflection beyond which the spring continues linearly')
    motor_inertia_kgm2: float = _f('kg m^2', 0.0, lo_open=True, doc='B_m, motor-side inertia')
    link_inertia_kgm2: float = _f('kg m^2', 0.0, lo_open=True, doc='M, link-side inertia')
    damping_nms_per_rad: float = _f('N m s/rad', 0.0, doc='d, damping constant')
    torque_constant_nm_per_a: float = _f(
        'N m/A', 0.0, lo_open=True,
        doc="k_m of eq. 5.20: motor torque per A of i_q (amplitude-invariant dq: 1.5 x BEMF "
            "constant)")
    bemf_constant_vs_per_rad: float = _f(
        'V s/rad', 0.0, lo_open=True, doc='k_m of eq. 5.26: phase BEMF peak per rad/s')
    pole_pairs: int = _f('-', 1, 100, doc='p, pole pairs of the BLDC')
    resistance_ohm: float = _f('ohm', 0.0, lo_open=True, doc='R, phase resistance')
    inductance_h: float = _f('H', 0.0, lo_open=True, doc='L, phase self-inductance')
    mutual_inductance_h: float = _f('H', doc='M_ind, mutual inductance')
    bus_voltage_v: float = _f('V', 0.0, lo_open=True,
                              doc='U_dc, used when no bus-voltage measurement is available')
    bemf_table_csv: str = field(metadata={
        'doc': "lambda(theta_e) table: CSV 'theta_e_rad,lambda' over one period; '' = sinusoid"})
    gravity_mass_length_kgm: float = _f(
        'kg m', 0.0, doc='m l_c of the gravity model subtracted from tau_ext (0: thesis eq. 5.22)')
    gravity_m_s2: float = _f('m/s^2', 0.0, doc='g')
    gravity_angle_offset_rad: float = _f('rad', -math.pi, math.pi,
                                         doc='tau_g = m g l_c sin(q + offset)')
    link_coulomb_friction_nm: float = _f(
        'N m', 0.0, default=0.0,
        doc='F_c,l, Coulomb friction of the link bearing, subtracted from the link-side '
            'balance (tau_ext^, the momentum observer) as F_c,l tanh(dq^ / v_rest) (0: none, '
            'as thesis eq. 5.22)')
    link_viscous_friction_nms_per_rad: float = _f(
        'N m s/rad', 0.0, default=0.0,
        doc='F_v,l, viscous friction of the link bearing (link-side balance, as F_c,l)')
    tau_j_noise_std_nm: float = _f(
        'N m', 0.0, lo_open=True, default=0.03,
        doc='noise standard deviation of the tau_J reading at the sample rate (the reference '
            'of sig_noise_tau_j: datasheet, or fdi_commission from the log)')
    bus_voltage_noise_std_v: float = _f(
        'V', 0.0, lo_open=True, default=0.02,
        doc='noise standard deviation of the U_dc reading (sig_noise_u_dc)')
    control_reads_joint_torque: bool = field(default=True, metadata={
        'doc': "whether the joint's control loops use the tau_J reading (joint-torque feedback, "
               "a torque-based friction or gravity compensation); false: a fault of that "
               "reading changes neither the motion nor the currents, so a current or motor-"
               "speed limit check flagging exonerates the torque sensor (the isolation)"})
    control_reads_link_position: bool = field(default=True, metadata={
        'doc': "whether the joint's control loops use the q reading (link-position feedback); "
               "false: a residual that does not read q flagging exonerates the link encoder"})

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.inductance_h - self.mutual_inductance_h <= 0.0:
            raise FdiParameterError('model: inductance_h - mutual_inductance_h must be > 0 H')


@dataclass(frozen=True)
class ProcessingParams(Validated):
    """How the FDI processes the signals."""

    sample_period_s: float = _f('s', 1e-5, 1.0, doc='nominal sample period of the recording')
    velocity_filter_hz: float = _f('Hz', 0.1, 5000.0,
                                   doc='cut-off of the velocities used by the limit checks')
    model_filter_hz: float = _f('Hz', 0.1, 5000.0,
                                doc='cut-off of the common filter of observers and parity '
                                    'equations (derivatives up to the second)')
    friction_gain_per_s: float = _f('1/s', 0.0, 1e5, lo_open=True,
                                    doc='L_f, friction observer gain (eq. 5.21)')
    rls_forgetting: float = _f('-', 0.5, 1.0, doc='forgetting factor of the RLS estimators')
    rls_min_deflection_rad: float = _f(
        'rad', 0.0, doc='RLS of K updates only while |theta_m/N - q| exceeds this')
    rls_min_speed_rad_s: float = _f(
        'rad/s', 0.0, 100.0,
        doc='both RLS estimators update only while the link, or the motor at the link side, '
            'moves at least this fast (0: always): at rest the regressor is constant and, '
            'with forgetting, the estimate drifts along the direction it does not excite')
    warmup_s: float = _f('s', 0.0, 100.0, doc='no residual is evaluated before this time')
    recovery_s: float = _f('s', 0.0, 10.0,
                           doc='residuals using a signal stay off this long after it was missing')
    current_source: str = field(metadata={
        'doc': "'line': i_q from i1, i2, i3 and theta_e; 'iq': the DSP's i_q (prototype, "
               "chapter 6); 'auto': line currents when present, else i_q"})
    pwm_steps_per_sample: int = _f(
        '-', 0, 256, doc="PWM periods per sample in the drive's duty trace (switching states); "
                         "0 = use the period-mean duties")
    align_window_s: float = _f('s', 0.0, 10.0,
                               doc='a sample is evaluated once every signal arrived or a '
                                   'message this much newer did; later ones count as late')
    momentum_gain_per_s: float = _f(
        '1/s', 0.0, 1e5, lo_open=True, default=50.0,
        doc='K_O, gain of the link-side momentum observer (its residual follows tau_ext with '
            'this bandwidth)')
    rest_speed_rad_s: float = _f(
        'rad/s', 0.0, 100.0, lo_open=True, default=0.01,
        doc='link speed below which the joint counts as near rest (velocity reversal) for the '
            'dynamic thresholds')
    cusum_drift: float = _f(
        '-', 0.0, 10.0, default=0.25,
        doc='drift nu of the CUSUM tests, in units of the residual threshold')
    change_clip: float = _f(
        '-', 0.0, 1e3, lo_open=True, default=3.0,
        doc='the change tests clip the normalized residual to +- this many thresholds')
    glr_window_s: float = _f(
        's', 0.0, 10.0, lo_open=True, default=0.128,
        doc='longest window of the GLR test (windows of 4 samples, doubling up to this)')
    change_fast_s: float = _f(
        's', 0.0, 10.0, lo_open=True, default=0.02,
        doc='time constant of the fast mean of the change residuals (chg_*: noise and '
            'quantization averaged)')
    change_slow_s: float = _f(
        's', 0.0, 1e3, lo_open=True, default=1.0,
        doc='time constant of the slow mean the change residuals (chg_*) subtract: a change '
            'slower than this is followed (an unknown constant load, a drift), a faster one '
            'shows')
    noise_window_s: float = _f(
        's', 0.0, 10.0, lo_open=True, default=0.05,
        doc='window of the noise-level estimates (sig_noise_*; at least 16 samples)')
    bus_fit_window_s: float = _f(
        's', 0.0, 10.0, lo_open=True, default=0.05,
        doc='window of the bus-voltage fit (est_u_dc, est_u_bus): how much of the bus '
            'reading\'s deviation from its reference the line currents confirm, a few '
            'winding time constants L/R')
    bus_reference_s: float = _f(
        's', 0.0, 1e4, lo_open=True, default=10.0,
        doc='time constant of the bus reference the fit compares the reading with (a slow '
            'mean of the reading: a battery\'s level is followed, an abrupt change shows)')
    bus_fit_spread: float = _f(
        '-', 0.0, 100.0, default=1.0,
        doc='est_u_dc / est_u_bus count a share only beyond this many times the fit\'s '
            'spread, sqrt(unexplained / explained current energy) (0: the raw shares)')
    rls_confidence_sigmas: float = _f(
        '-', 0.0, 100.0, default=3.0,
        doc='est_k_rls / est_n_rls are the distance of the model value from the estimate\'s '
            'confidence interval of this many standard errors (sqrt(P00) times the RMS '
            'prediction error; 0: the raw estimate minus the model)')

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.current_source not in CURRENT_SOURCES:
            raise FdiParameterError(f'processing.current_source must be one of {CURRENT_SOURCES}, '
                                    f'got {self.current_source!r}')
        if self.change_slow_s <= self.change_fast_s:
            raise FdiParameterError(
                f'processing.change_slow_s ({self.change_slow_s:g} s) must be longer than '
                f'processing.change_fast_s ({self.change_fast_s:g} s)')


@dataclass(frozen=True)
class FdiParams:
    """Everything the FDI core needs besides its thresholds."""

    model: ModelParams
    processing: ProcessingParams

    def bemf_table(self, base: Path | None = None) -> NDArray[np.float64]:
        """lambda_ab(theta_e) on a uniform grid of TABLE_POINTS over [0, 2 pi)."""
        grid = np.arange(TABLE_POINTS) * (2.0 * math.pi / TABLE_POINTS)
        name = self.model.bemf_table_csv
        if not name:
            return np.sin(grid)
        path = Path(name)
        if not path.is_absolute() and base is not None:
            path = base / path
        try:
            data = np.loadtxt(path, delimiter=',', comments='#', ndmin=2)
        except (OSError, ValueError) as err:
            raise FdiParameterError(f'model.bemf_table_csv: cannot read {path}: {err}') from err
        if data.shape[1] != 2 or data.shape[0] < 8 or not np.all(np.isfinite(data)):
            raise FdiParameterError(f'model.bemf_table_csv: {path} must have >= 8 finite rows '
                                    "'theta_e_rad,lambda'")
        x, y = data[:, 0], data[:, 1]
        if np.any(np.diff(x) <= 0) or x[-1] - x[0] > 2.0 * math.pi + 1e-9:
            raise FdiParameterError(f'model.bemf_table_csv: {path}: theta_e must rise within '
                                    'one period')
        return np.interp(grid, x, y, period=2.0 * math.pi)


def default_fdi_params_path() -> Path:
    """The FDI parameter file shipped with the package (matches the reference joint)."""
    return Path(str(resources.files('joint_fdi') / 'config' / 'fdi_params.yaml'))


def fdi_params_from_mapping(data: Mapping[str, Any], source: str = '<mapping>') -> FdiParams:
    """Build and validate :class:`FdiParams` from the ``ros__parameters`` mapping."""
    try:
        return build(FdiParams, data)
    except ParameterError as err:
        raise FdiParameterError(f'{source}: {err}') from err


def load_fdi_params(path: str | Path | None = None,
                    overrides: Mapping[str, Any] | None = None) -> FdiParams:
    """Load an FDI parameter file (default: the shipped one); ``overrides`` by dotted name."""
    p = Path(path) if path is not None else default_fdi_params_path()
    try:
        doc = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise FdiParameterError(f'cannot read FDI parameter file {p}: {err}') from err
    try:
        data = {k: dict(v) if isinstance(v, Mapping) else v
                for k, v in ros_parameters(doc, str(p)).items()}
    except ParameterError as err:
        raise FdiParameterError(str(err)) from err
    for dotted, value in (overrides or {}).items():
        keys = dotted.split('.')
        section = data.get(keys[0]) if len(keys) == 2 else None
        if not isinstance(section, dict) or keys[1] not in section:
            raise FdiParameterError(f'unknown FDI parameter {dotted}')
        data[keys[0]][keys[1]] = value
    return fdi_params_from_mapping(data, str(p))


def dump_fdi_params(params: FdiParams, path: str | Path) -> None:
    """Write ``params`` as a parameter file that :func:`load_fdi_params` reads back."""
    Path(path).write_text(yaml.safe_dump({'/**': {'ros__parameters': to_dict(params)}},
                                         sort_keys=False))


def replace_model(params: FdiParams, **values: Any) -> FdiParams:
    """A copy of ``params`` with model fields replaced (validated)."""
    d = to_dict(params)
    for k, v in values.items():
        if k not in d['model']:
            raise FdiParameterError(f'unknown model parameter {k}')
        d['model'][k] = v
    return fdi_params_from_mapping(d)
