"""Sensor bank of the joint: two encoders, torque sensor, three line currents, bus voltage.

One call of :func:`bank_sample` per sensor period (1 kHz) turns the true signals into the
measured ones.  It is pure and deterministic: all randomness comes in as one row of
pre-drawn standard normals (:func:`draw_sensor_noise`), so the closed-loop simulator
(calling it from its own ``numba.njit`` loop) and a ROS node (calling it from Python)
produce bit-identical measurements for the same inputs.

Slots
-----
True inputs ``true_vec`` (length ``N_TRUE``): ``T_Q`` link angle (rad), ``T_THETA_M`` motor
angle (rad, motor side), ``T_TAU_J`` joint torque (N m), ``T_I1..T_I3`` line currents (A),
``T_UDC`` DC-bus voltage (V).

Noise row ``noise_row`` (length ``N_NOISE``): ``NZ_TAU_J``, ``NZ_I1``, ``NZ_I2``, ``NZ_I3``,
``NZ_UDC`` (standard normals; the encoders use none).

Measurements ``out_meas`` (length ``N_MEAS``): see ``MEAS_NAMES`` / ``MEAS_UNITS``.

State ``state`` (length ``BANK_STATE_LEN``): link decoder in
``state[BANK_LINK_ENC:BANK_LINK_ENC + ENC_STATE_LEN]``, motor decoder in
``state[BANK_MOTOR_ENC:BANK_MOTOR_ENC + ENC_STATE_LEN]`` (``ENC_*`` slots inside each).
"""

from __future__ import annotations

from dataclasses import dataclass
import typing

import numba
import numpy as np
from numpy.typing import NDArray

from .analog import (
    AnalogKernelParams, AnalogSensorParams, SensorParameterError, TorqueKernelParams,
    TorqueSensorParams, analog_measure, torque_measure,
)
from .encoder import (
    ENC_POS, ENC_STATE_LEN, ENC_VEL, LINE_NORMAL, EncoderKernelParams, EncoderParams, encoder_init,
    encoder_update,
)

__all__ = [
    "SensorBankParams",
    "SensorBankKernelParams",
    "M_Q",
    "M_DQ",
    "M_THETA_M",
    "M_DTHETA_M",
    "M_TAU_J",
    "M_I1",
    "M_I2",
    "M_I3",
    "M_UDC",
    "N_MEAS",
    "MEAS_NAMES",
    "MEAS_UNITS",
    "T_Q",
    "T_THETA_M",
    "T_TAU_J",
    "T_I1",
    "T_I2",
    "T_I3",
    "T_UDC",
    "N_TRUE",
    "TRUE_NAMES",
    "NZ_TAU_J",
    "NZ_I1",
    "NZ_I2",
    "NZ_I3",
    "NZ_UDC",
    "N_NOISE",
    "BANK_LINK_ENC",
    "BANK_MOTOR_ENC",
    "BANK_STATE_LEN",
    "ENC_LINK",
    "ENC_MOTOR",
    "bank_init",
    "bank_sample",
    "draw_sensor_noise",
    "new_bank_state",
    "no_enc_line_force",
    "no_enc_freeze",
]

# ---- measured outputs ------------------------------------------------------------------
M_Q = 0
M_DQ = 1
M_THETA_M = 2
M_DTHETA_M = 3
M_TAU_J = 4
M_I1 = 5
M_I2 = 6
M_I3 = 7
M_UDC = 8
N_MEAS = 9
MEAS_NAMES: tuple[str, ...] = ("q", "dq", "theta_m", "dtheta_m", "tau_j", "i1", "i2", "i3", "u_dc")
MEAS_UNITS: tuple[str, ...] = ("rad", "rad/s", "rad", "rad/s", "N m", "A", "A", "A", "V")

# ---- true inputs -----------------------------------------------------------------------
T_Q = 0
T_THETA_M = 1
T_TAU_J = 2
T_I1 = 3
T_I2 = 4
T_I3 = 5
T_UDC = 6
N_TRUE = 7
TRUE_NAMES: tuple[str, ...] = ("q", "theta_m", "tau_j", "i1", "i2", "i3", "u_dc")

# ---- standard normals consumed per sample ----------------------------------------------
NZ_TAU_J = 0
NZ_I1 = 1
NZ_I2 = 2
NZ_I3 = 3
NZ_UDC = 4
N_NOISE = 5

# ---- state layout and encoder rows of enc_line_force / enc_freeze -----------------------
BANK_LINK_ENC = 0
BANK_MOTOR_ENC = ENC_STATE_LEN
BANK_STATE_LEN = 2 * ENC_STATE_LEN
ENC_LINK = 0  #: row of enc_line_force / entry of enc_freeze for the link encoder
ENC_MOTOR = 1  #: row of enc_line_force / entry of enc_freeze for the motor encoder


class SensorBankKernelParams(typing.NamedTuple):
    """Numba-friendly bank parameters (build with ``SensorBankParams.kernel()``)."""

    link_encoder: EncoderKernelParams
    motor_encoder: EncoderKernelParams
    torque: TorqueKernelParams
    current: AnalogKernelParams
    bus_voltage: AnalogKernelParams


@dataclass(frozen=True)
class SensorBankParams:
    """Parameters of all joint sensors.

    Parameters
    ----------
    link_encoder : EncoderParams
        Link-side encoder (measures q, rad).
    motor_encoder : EncoderParams
        Motor-side encoder (measures theta_m, rad at the motor).
    torque : TorqueSensorParams
        Joint torque sensor (N m).
    current : AnalogSensorParams
        Line-current sensor (A), shared by the three phases.
    bus_voltage : AnalogSensorParams
        DC-bus voltage ADC (V).
    """

    link_encoder: EncoderParams
    motor_encoder: EncoderParams
    torque: TorqueSensorParams
    current: AnalogSensorParams
    bus_voltage: AnalogSensorParams

    def __post_init__(self) -> None:
        """Check the field types."""
        owner = type(self).__name__
        expected = (
            ("link_encoder", EncoderParams),
            ("motor_encoder", EncoderParams),
            ("torque", TorqueSensorParams),
            ("current", AnalogSensorParams),
            ("bus_voltage", AnalogSensorParams),
        )
        for name, cls in expected:
            value = getattr(self, name)
            if not isinstance(value, cls):
                raise SensorParameterError(
                    f"{owner}.{name} must be a {cls.__name__}, got {type(value).__name__}"
                )

    @classmethod
    def reference(cls) -> SensorBankParams:
        """Return the reference-joint sensor set (joint-parameters.md, "Electronics, sensors").

        Link encoder 36 000 counts/rev, motor encoder 20 000 counts/rev (both raw backward
        difference velocity, index correction on); torque sensor +-200 N m, 16 bit, noise
        0.03 N m, ripple 0.5 N m at 2 cycles per motor rev; current sensors +-30 A, 12 bit,
        noise 0.03 A; bus-voltage ADC 12 bit over 0..60 V (range and 0.05 V noise *picked*).
        """
        return cls(
            link_encoder=EncoderParams(
                counts_per_rev=36000, velocity_filter_hz=0.0, index_correction=True
            ),
            motor_encoder=EncoderParams(
                counts_per_rev=20000, velocity_filter_hz=0.0, index_correction=True
            ),
            torque=TorqueSensorParams(
                analog=AnalogSensorParams(
                    range_min=-200.0, range_max=200.0, bits=16, noise_std=0.03
                ),
                ripple_amplitude_nm=0.5,
                ripple_cycles_per_motor_rev=2.0,
            ),
            current=AnalogSensorParams(range_min=-30.0, range_max=30.0, bits=12, noise_std=0.03),
            bus_voltage=AnalogSensorParams(range_min=0.0, range_max=60.0, bits=12, noise_std=0.05),
        )

    def kernel(self) -> SensorBankKernelParams:
        """Return the NamedTuple consumed by :func:`bank_init` / :func:`bank_sample`."""
        return SensorBankKernelParams(
            link_encoder=self.link_encoder.kernel(),
            motor_encoder=self.motor_encoder.kernel(),
            torque=self.torque.kernel(),
            current=self.current.kernel(),
            bus_voltage=self.bus_voltage.kernel(),
        )


# --------------------------------------------------------------------------- kernels
@numba.njit(cache=True)
def bank_init(
    state: NDArray[np.float64], kp: SensorBankKernelParams, q0: float, theta_m0: float
) -> None:
    """Home both decoders.

    Parameters
    ----------
    state : ndarray of float64, shape (BANK_STATE_LEN,)
        Bank state, overwritten.
    kp : SensorBankKernelParams
        Bank parameters.
    q0 : float
        True link angle at start (rad).
    theta_m0 : float
        True motor angle at start (rad, motor side).
    """
    if state.shape[0] < BANK_STATE_LEN:
        raise ValueError("bank state array shorter than BANK_STATE_LEN")
    encoder_init(state[BANK_LINK_ENC:BANK_LINK_ENC + ENC_STATE_LEN], kp.link_encoder, q0)
    encoder_init(state[BANK_MOTOR_ENC:BANK_MOTOR_ENC + ENC_STATE_LEN], kp.motor_encoder, theta_m0)


@numba.njit(cache=True)
def bank_sample(
    state: NDArray[np.float64],
    kp: SensorBankKernelParams,
    true_vec: NDArray[np.float64],
    noise_row: NDArray[np.float64],
    dt_s: float,
    enc_line_force: NDArray[np.int64],
    enc_freeze: NDArray[np.int64],
    out_meas: NDArray[np.float64],
) -> None:
    """Sample all sensors once.

    Parameters
    ----------
    state : ndarray of float64, shape (BANK_STATE_LEN,)
        Bank state from :func:`bank_init`, updated in place.
    kp : SensorBankKernelParams
        Bank parameters.
    true_vec : ndarray of float64, shape (N_TRUE,)
        True signals at the sample instant (``T_*`` slots; rad, N m, A, V).
    noise_row : ndarray of float64, shape (N_NOISE,)
        Pre-drawn standard normals (``NZ_*`` slots).
    dt_s : float
        Time since the previous sample (s), ``> 0``.
    enc_line_force : ndarray of int64, shape (2, 3)
        Row ``ENC_LINK`` / ``ENC_MOTOR``: forcing of A, B, Z (-1 normal, 0 LOW, 1 HIGH).
    enc_freeze : ndarray of int64 or bool, shape (2,)
        "Skip increment" fault of the link / motor decoder (nonzero = frozen).
    out_meas : ndarray of float64, shape (N_MEAS,)
        Receives the measurements (``M_*`` slots; rad, rad/s, N m, A, V).
    """
    if state.shape[0] < BANK_STATE_LEN:
        raise ValueError("bank state array shorter than BANK_STATE_LEN")
    if true_vec.shape[0] < N_TRUE or noise_row.shape[0] < N_NOISE or out_meas.shape[0] < N_MEAS:
        raise ValueError("bank_sample: true_vec, noise_row or out_meas too short")
    if enc_line_force.shape[0] < 2 or enc_freeze.shape[0] < 2:
        raise ValueError("bank_sample: enc_line_force needs shape (2, 3), enc_freeze shape (2,)")
    link = state[BANK_LINK_ENC:BANK_LINK_ENC + ENC_STATE_LEN]
    motor = state[BANK_MOTOR_ENC:BANK_MOTOR_ENC + ENC_STATE_LEN]
    encoder_update(
        link, kp.link_encoder, true_vec[T_Q], dt_s, enc_line_force[ENC_LINK], enc_freeze[ENC_LINK]
    )
    encoder_update(
        motor,
        kp.motor_encoder,
        true_vec[T_THETA_M],
        dt_s,
        enc_line_force[ENC_MOTOR],
        enc_freeze[ENC_MOTOR],
    )
    out_meas[M_Q] = link[ENC_POS]
    out_meas[M_DQ] = link[ENC_VEL]
    out_meas[M_THETA_M] = motor[ENC_POS]
    out_meas[M_DTHETA_M] = motor[ENC_VEL]
    out_meas[M_TAU_J] = torque_measure(
        true_vec[T_TAU_J], true_vec[T_THETA_M], noise_row[NZ_TAU_J], kp.torque
    )
    out_meas[M_I1] = analog_measure(true_vec[T_I1], noise_row[NZ_I1], kp.current)
    out_meas[M_I2] = analog_measure(true_vec[T_I2], noise_row[NZ_I2], kp.current)
    out_meas[M_I3] = analog_measure(true_vec[T_I3], noise_row[NZ_I3], kp.current)
    out_meas[M_UDC] = analog_measure(true_vec[T_UDC], noise_row[NZ_UDC], kp.bus_voltage)


# --------------------------------------------------------------------------- helpers
def draw_sensor_noise(rng: np.random.Generator, n_samples: int) -> NDArray[np.float64]:
    """Draw the standard normals for ``n_samples`` bank samples.

    Uses ``rng.standard_normal((n_samples, N_NOISE))`` (float64), which fills the array in
    C order from one stream: drawing row by row (``n_samples=1`` each period) yields exactly
    the same numbers as one block draw, provided nothing else draws from ``rng`` in between
    (give the sensors their own Generator, e.g. from ``numpy.random.SeedSequence.spawn``).

    Parameters
    ----------
    rng : numpy.random.Generator
        Random source, advanced by ``n_samples * N_NOISE`` normals.
    n_samples : int
        Number of samples (rows), ``>= 0``.

    Returns
    -------
    ndarray of float64, shape (n_samples, N_NOISE)
        Standard normals, columns in ``NZ_*`` order.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)):
        raise ValueError(f"n_samples must be an int >= 0, got {n_samples!r}")
    if n_samples < 0:
        raise ValueError(f"n_samples must be an int >= 0, got {n_samples!r}")
    return rng.standard_normal((int(n_samples), N_NOISE), dtype=np.float64)


def new_bank_state(
    kp: SensorBankParams | SensorBankKernelParams, q0: float, theta_m0: float
) -> NDArray[np.float64]:
    """Allocate and initialise a bank state.

    Parameters
    ----------
    kp : SensorBankParams or SensorBankKernelParams
        Bank parameters.
    q0 : float
        True link angle at start (rad).
    theta_m0 : float
        True motor angle at start (rad, motor side).

    Returns
    -------
    ndarray of float64, shape (BANK_STATE_LEN,)
        Initialised bank state.
    """
    k = kp.kernel() if isinstance(kp, SensorBankParams) else kp
    state = np.zeros(BANK_STATE_LEN, dtype=np.float64)
    bank_init(state, k, float(q0), float(theta_m0))
    return state


def no_enc_line_force() -> NDArray[np.int64]:
    """Return ``enc_line_force`` with every line normal (shape (2, 3), int64, all -1)."""
    return np.full((2, 3), LINE_NORMAL, dtype=np.int64)


def no_enc_freeze() -> NDArray[np.int64]:
    """Return ``enc_freeze`` with both decoders running (shape (2,), int64, zeros)."""
    return np.zeros(2, dtype=np.int64)
