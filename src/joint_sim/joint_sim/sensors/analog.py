"""Analog sensor chain: offset, Gaussian noise, ADC quantization and saturation.

Signal chain of every analog sensor (thesis Sec. 4.1: "noise is added to the input
signal, then it is quantized and saturated by the maximum and minimum value, which the
sensor is able to detect")::

    measured = adc(true + offset + noise_std * n)

with ``n`` a pre-drawn standard-normal number (the kernels never draw random numbers, so
a call from Python and a call from inside another ``numba.njit`` loop give bit-identical
results).

ADC model (ideal ``bits``-bit converter over ``[range_min, range_max]``)
-----------------------------------------------------------------------
- ``LSB = (range_max - range_min) / 2**bits`` and there are ``2**bits`` output codes
  ``k = 0 .. 2**bits - 1`` standing for the values ``range_min + k * LSB``.  The highest
  representable value is therefore ``range_max - LSB``; ``range_max`` itself is *not* a
  code.  This is exactly what a two's-complement bipolar ADC (codes ``-2**(bits-1) ..
  2**(bits-1) - 1`` for a symmetric range ``+-R``) and an unsigned ADC (codes ``0 ..
  2**bits - 1`` for ``[0, R]``) do: they are the same grid, only the code numbering
  differs.
- Code transitions are at half-LSB points (ideal transfer function, mid-tread):
  ``k = floor((x - range_min) / LSB + 1/2)`` (round half *up*).  For a symmetric or
  unsigned range zero is a code, so this equals ``floor(x / LSB + 1/2) * LSB``.
- Saturation: ``k`` is clipped to ``[0, 2**bits - 1]``, so any input below ``range_min``
  reads ``range_min`` and any input at or above ``range_max - LSB/2`` reads
  ``range_max - LSB`` (``+-inf`` included).
- A NaN input is not a physical voltage: it is passed through as NaN (never silently
  replaced by a code), so an upstream numerical failure stays visible.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import numbers
import typing

import numba
import numpy as np

__all__ = [
    "SensorParameterError",
    "AnalogSensorParams",
    "AnalogKernelParams",
    "TorqueSensorParams",
    "TorqueKernelParams",
    "adc_code",
    "adc_code_to_value",
    "adc_quantize",
    "analog_measure",
    "torque_measure",
    "torque_ripple",
]


class SensorParameterError(ValueError):
    """A sensor parameter has a wrong type or an out-of-range value.

    The message always names the offending field as ``<Class>.<field>``.
    """


# --------------------------------------------------------------------------- validation
def _is_real(value: object) -> bool:
    """Return True for int/float-like numbers (numpy scalars included), False for bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _is_int(value: object) -> bool:
    """Return True for int-like numbers (numpy integers included), False for bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def check_real(owner: str, name: str, value: object, *, min_value: float | None = None) -> float:
    """Validate a finite real parameter and return it as ``float``.

    Parameters
    ----------
    owner : str
        Class name used in the error message.
    name : str
        Field name used in the error message.
    value : object
        Value to check.
    min_value : float or None
        Inclusive lower bound (same unit as ``value``), or None for no bound.

    Returns
    -------
    float
        ``float(value)``.

    Raises
    ------
    SensorParameterError
        If ``value`` is not a real number, is NaN/inf, or is below ``min_value``.
    """
    if not _is_real(value):
        raise SensorParameterError(
            f"{owner}.{name} must be a real number, got {type(value).__name__} {value!r}"
        )
    out = float(value)  # type: ignore[arg-type]
    if not math.isfinite(out):
        raise SensorParameterError(f"{owner}.{name} must be finite, got {out!r}")
    if min_value is not None and out < min_value:
        raise SensorParameterError(f"{owner}.{name} must be >= {min_value}, got {out!r}")
    return out


def check_int(owner: str, name: str, value: object, *, min_value: int, max_value: int) -> int:
    """Validate an integer parameter in ``[min_value, max_value]`` and return it as ``int``.

    Parameters
    ----------
    owner : str
        Class name used in the error message.
    name : str
        Field name used in the error message.
    value : object
        Value to check; bool and float are rejected.
    min_value, max_value : int
        Inclusive bounds.

    Returns
    -------
    int
        ``int(value)``.

    Raises
    ------
    SensorParameterError
        If ``value`` is not an integer or out of bounds.
    """
    if not _is_int(value):
        raise SensorParameterError(
            f"{owner}.{name} must be an int, got {type(value).__name__} {value!r}"
        )
    out = int(value)  # type: ignore[call-overload]
    if not min_value <= out <= max_value:
        raise SensorParameterError(
            f"{owner}.{name} must be in [{min_value}, {max_value}], got {out!r}"
        )
    return out


# --------------------------------------------------------------------------- parameters
class AnalogKernelParams(typing.NamedTuple):
    """Numba-friendly analog-chain parameters (build with ``AnalogSensorParams.kernel()``).

    Attributes
    ----------
    range_min : float
        Lowest code value (signal unit).
    range_max : float
        Upper end of the range (signal unit); the highest code is ``range_max - lsb``.
    lsb : float
        Quantization step ``(range_max - range_min) / 2**bits`` (signal unit).
    max_code : float
        ``2**bits - 1`` (stored as float64).
    noise_std : float
        Standard deviation of the additive Gaussian noise (signal unit).
    offset : float
        Constant additive offset (signal unit).
    """

    range_min: float
    range_max: float
    lsb: float
    max_code: float
    noise_std: float
    offset: float


@dataclass(frozen=True)
class AnalogSensorParams:
    """Parameters of one analog sensor with an ideal ADC.

    Parameters
    ----------
    range_min : float
        Lower end of the ADC input range, SI unit of the signal (e.g. A, V, N m).
    range_max : float
        Upper end of the ADC input range (signal unit), ``> range_min``.
    bits : int
        ADC resolution, 1..32 bits.
    noise_std : float
        Standard deviation of additive white Gaussian noise before the ADC (signal unit),
        ``>= 0``.
    offset : float
        Constant additive offset before the ADC (signal unit), default 0.
    """

    range_min: float
    range_max: float
    bits: int
    noise_std: float
    offset: float = 0.0

    def __post_init__(self) -> None:
        """Validate the fields and normalise them to ``float``/``int``."""
        owner = type(self).__name__
        rmin = check_real(owner, "range_min", self.range_min)
        rmax = check_real(owner, "range_max", self.range_max)
        if not rmax > rmin:
            raise SensorParameterError(
                f"{owner}.range_max must be > range_min ({rmin!r}), got {rmax!r}"
            )
        object.__setattr__(self, "range_min", rmin)
        object.__setattr__(self, "range_max", rmax)
        bits = check_int(owner, "bits", self.bits, min_value=1, max_value=32)
        object.__setattr__(self, "bits", bits)
        object.__setattr__(
            self, "noise_std", check_real(owner, "noise_std", self.noise_std, min_value=0.0)
        )
        object.__setattr__(self, "offset", check_real(owner, "offset", self.offset))

    @property
    def lsb(self) -> float:
        """Quantization step ``(range_max - range_min) / 2**bits`` (signal unit)."""
        return (self.range_max - self.range_min) / float(2**self.bits)

    def kernel(self) -> AnalogKernelParams:
        """Return the NamedTuple consumed by the njit kernels."""
        return AnalogKernelParams(
            range_min=float(self.range_min),
            range_max=float(self.range_max),
            lsb=float(self.lsb),
            max_code=float(2**self.bits - 1),
            noise_std=float(self.noise_std),
            offset=float(self.offset),
        )


class TorqueKernelParams(typing.NamedTuple):
    """Numba-friendly torque-sensor parameters (build with ``TorqueSensorParams.kernel()``).

    Attributes
    ----------
    analog : AnalogKernelParams
        ADC/noise chain (N m).
    ripple_amplitude_nm : float
        Ripple amplitude (N m).
    ripple_cycles_per_motor_rev : float
        Ripple cycles per motor (wave-generator) revolution.
    """

    analog: AnalogKernelParams
    ripple_amplitude_nm: float
    ripple_cycles_per_motor_rev: float


@dataclass(frozen=True)
class TorqueSensorParams:
    """Joint torque sensor: Harmonic-Drive ripple plus the analog chain.

    The sensor reads
    ``adc(tau + ripple_amplitude_nm * sin(ripple_cycles_per_motor_rev * theta_m)
    + offset + noise_std * n)`` with ``theta_m`` the true motor angle (rad).

    Parameters
    ----------
    analog : AnalogSensorParams
        Range (N m), resolution, noise (N m) and offset (N m) of the sensor.
    ripple_amplitude_nm : float
        Amplitude of the torque ripple (N m), ``>= 0``; reference joint: 0.5.
    ripple_cycles_per_motor_rev : float
        Ripple cycles per wave-generator (= motor) revolution, ``>= 0``; reference: 2.
    """

    analog: AnalogSensorParams
    ripple_amplitude_nm: float = 0.5
    ripple_cycles_per_motor_rev: float = 2.0

    def __post_init__(self) -> None:
        """Validate the fields."""
        owner = type(self).__name__
        if not isinstance(self.analog, AnalogSensorParams):
            raise SensorParameterError(
                f"{owner}.analog must be an AnalogSensorParams, got {type(self.analog).__name__}"
            )
        object.__setattr__(
            self,
            "ripple_amplitude_nm",
            check_real(owner, "ripple_amplitude_nm", self.ripple_amplitude_nm, min_value=0.0),
        )
        object.__setattr__(
            self,
            "ripple_cycles_per_motor_rev",
            check_real(
                owner,
                "ripple_cycles_per_motor_rev",
                self.ripple_cycles_per_motor_rev,
                min_value=0.0,
            ),
        )

    def kernel(self) -> TorqueKernelParams:
        """Return the NamedTuple consumed by :func:`torque_measure`."""
        return TorqueKernelParams(
            analog=self.analog.kernel(),
            ripple_amplitude_nm=float(self.ripple_amplitude_nm),
            ripple_cycles_per_motor_rev=float(self.ripple_cycles_per_motor_rev),
        )


# --------------------------------------------------------------------------- kernels
@numba.njit(cache=True)
def adc_code(x: float, p: AnalogKernelParams) -> int:
    """Return the ADC output code ``0 .. 2**bits - 1`` for the input ``x``.

    Parameters
    ----------
    x : float
        ADC input (signal unit); must not be NaN (NaN returns -1).
    p : AnalogKernelParams
        ADC parameters.

    Returns
    -------
    int
        ``clip(floor((x - range_min) / lsb + 1/2), 0, 2**bits - 1)``; -1 for NaN input.
    """
    if x != x:
        return -1
    u = (x - p.range_min) / p.lsb
    # clip in float first so that huge/infinite inputs never overflow the int cast
    if u < 0.0:
        u = 0.0
    elif u > p.max_code + 1.0:
        u = p.max_code + 1.0
    k = math.floor(u + 0.5)
    if k > p.max_code:
        k = p.max_code
    return int(k)


@numba.njit(cache=True)
def adc_code_to_value(code: int, p: AnalogKernelParams) -> float:
    """Return the value ``range_min + code * lsb`` (signal unit) that an ADC code stands for.

    Parameters
    ----------
    code : int
        ADC code, ``0 .. 2**bits - 1`` (not checked, so fault models may pass any code).
    p : AnalogKernelParams
        ADC parameters.

    Returns
    -------
    float
        Code value (signal unit).
    """
    return p.range_min + code * p.lsb


@numba.njit(cache=True)
def adc_quantize(x: float, p: AnalogKernelParams) -> float:
    """Quantize and saturate ``x`` like the ideal ADC of the module docstring.

    Parameters
    ----------
    x : float
        ADC input (signal unit).
    p : AnalogKernelParams
        ADC parameters.

    Returns
    -------
    float
        ``range_min + k * lsb`` with ``k`` from :func:`adc_code` (signal unit); NaN for NaN.
    """
    if x != x:
        return math.nan
    return adc_code_to_value(adc_code(x, p), p)


@numba.njit(cache=True)
def analog_measure(true_value: float, n: float, p: AnalogKernelParams) -> float:
    """Measure one analog sample: ``adc(true_value + offset + noise_std * n)``.

    Parameters
    ----------
    true_value : float
        True physical value (signal unit).
    n : float
        Pre-drawn standard-normal number (dimensionless).
    p : AnalogKernelParams
        Sensor parameters.

    Returns
    -------
    float
        Measured value (signal unit), on the ADC grid.
    """
    return adc_quantize(true_value + p.offset + p.noise_std * n, p)


@numba.njit(cache=True)
def torque_ripple(theta_m_true: float, p: TorqueKernelParams) -> float:
    """Return the torque ripple ``A sin(c theta_m)`` (N m) at the true motor angle (rad)."""
    return p.ripple_amplitude_nm * math.sin(p.ripple_cycles_per_motor_rev * theta_m_true)


@numba.njit(cache=True)
def torque_measure(tau_true: float, theta_m_true: float, n: float, p: TorqueKernelParams) -> float:
    """Measure the joint torque including the Harmonic-Drive ripple.

    Parameters
    ----------
    tau_true : float
        True joint (coupling) torque (N m).
    theta_m_true : float
        True motor angle (rad, motor side), drives the ripple phase.
    n : float
        Pre-drawn standard-normal number (dimensionless).
    p : TorqueKernelParams
        Sensor parameters.

    Returns
    -------
    float
        ``adc(tau_true + ripple(theta_m_true) + offset + noise_std * n)`` (N m).
    """
    return analog_measure(tau_true + torque_ripple(theta_m_true, p), n, p.analog)
