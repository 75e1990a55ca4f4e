"""The FDI's processing at any sample rate: filters, observers, warm-up, windows and spectra.

The shipped FDI parameters are set for the joint graph's 1 kHz.  A recording of another rate
(a 100 Hz robot log, a 5 kHz bench log) is processed on its own grid; :func:`for_period` derives
the processing for its period ``T`` (fs = 1 / T) from the parameters' own, keeping every
quantity that is defined in seconds or hertz and limiting what the rate cannot support:

- **filters** (velocity filter of the limit checks, the common model filter of observers and
  parity equations): cut-offs at most :data:`FILTER_MAX_SHARE` x fs.  The kernel discretizes them
  exactly (ZOH, :func:`joint_fdi.core.residual_kernel.svf_coefficients`), so any cut-off below
  Nyquist is stable; 0.2 fs keeps the mean-over-the-period derivatives close to the continuous
  filter's;
- **observer gains** (friction observer L_f, momentum observer K_O: forward-Euler integrators,
  stable for gain x T < 2, without overshoot below 1): at most :data:`OBSERVER_MAX_GAIN_T` / T;
- **RLS forgetting** (per sample): rescaled to keep its memory in seconds,
  ``lambda' = lambda ** (T / T_params)``, within the parameter's range;
- **warm-up**: at least :data:`WARMUP_TIME_CONSTANTS` of the slowest filter / observer time
  constant (and :data:`WARMUP_MIN_SAMPLES` samples);
- **GLR window**: at least :data:`change_detection.MIN_WINDOW` samples;
- **duty trace**: ``pwm_steps_per_sample`` 0 at any rate but the parameters' own (the drive's
  per-PWM trace exists only on the graph's grid);
- **order spectra**: ``max_frequency_hz`` below :data:`SPECTRAL_MAX_SHARE` x fs (the detector
  refuses 0.4 fs) and where the model filter still passes the detector's minimum gain; when
  that band lies below the lowest watched frequency (``order_min x min_speed_rad_s / 2 pi``) the
  spectra are meaningless and disabled;
- **noise-level and jump checks** (``sig_noise_*``, ``sig_jump_*``): disabled where a third
  difference passes the motion at the model filter's cut-off with more than
  :data:`NOISE_MOTION_GAIN` of its amplitude (at 25 Hz: below about 580 Hz).

Methods the rate makes meaningless are returned in :attr:`RateAdaptation.disabled` (residual ->
reason), as missing signals are: the line-current observer (``obs_i1..3``) once the period
exceeds the winding's electrical time constant (L - M) / R -- the current at the end of a period
then depends on the last part of the period's voltage, which its mean duties do not give --,
the order spectra and the noise checks (above).  At the parameters' own period nothing
changes: the shipped parameters at 1 kHz come back unchanged (the campaign's figures stay).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np

from joint_fdi.core.change_detection import MIN_WINDOW
from joint_fdi.core.params import FdiParameterError, FdiParams, ProcessingParams
from joint_fdi.core.signals import CHANGE_BASES, NOISE_RESIDUALS
from joint_fdi.core.spectral import (
    H_POINTS, MIN_FILTER_GAIN, filter_response, interpolation_response,
)
from joint_fdi.core.spectral_params import SpectralParams
from joint_msgs_py.typed_params import ParameterError

#: filter cut-offs at most this share of the sample rate
FILTER_MAX_SHARE = 0.2
#: observer gain x sample period at most this (forward-Euler integrators)
OBSERVER_MAX_GAIN_T = 0.5
#: the warm-up lasts at least this many of the slowest filter / observer time constants
WARMUP_TIME_CONSTANTS = 5.0
#: and at least this many samples
WARMUP_MIN_SAMPLES = 10
#: the order spectra's max_frequency_hz stays below this share of the sample rate
SPECTRAL_MAX_SHARE = 0.35
#: the noise-level and jump checks run while a third difference passes the motion up to the
#: model filter's cut-off with at most this share of its amplitude
NOISE_MOTION_GAIN = 0.02
#: periods this close (relative) to the parameters' own are the same rate
SAME_PERIOD_RTOL = 1e-9
#: range of processing.sample_period_s
PERIOD_RANGE_S = (1e-5, 1.0)
#: damping of the kernel's 2nd-order filters (Butterworth)
_ZETA = 1.0 / math.sqrt(2.0)
#: the residuals of the line-current observer (and their change statistics)
LINE_OBSERVER = ('obs_i1', 'obs_i2', 'obs_i3')
SPECTRAL_RESIDUALS = ('spec_pos_amp', 'spec_dir_amp')


class RateError(FdiParameterError):
    """A sample period the FDI cannot run at; the message names it."""


@dataclass(frozen=True)
class RateAdaptation:
    """The FDI's processing derived for one sample period (see :func:`for_period`)."""

    period_s: float
    #: the parameters with processing.sample_period_s = period_s, filters etc. derived
    params: FdiParams
    #: the order-spectrum settings; None: order spectra meaningless at this rate
    spectral: SpectralParams | None
    #: residual name -> reason it is not evaluated at this rate
    disabled: dict[str, str]
    #: what was changed and why, one line each
    notes: tuple[str, ...]

    def report(self) -> str:
        """The notes and disabled residuals, one per line ('' when nothing changed)."""
        lines = [f'rate {1.0 / self.period_s:.6g} Hz: {n}' for n in self.notes]
        lines += [f'not evaluated: {k}: {v}' for k, v in self.disabled.items()]
        return '\n'.join(lines)


def for_period(params: FdiParams, period_s: float,
               spectral: SpectralParams | None = None) -> RateAdaptation:
    """Derive the FDI's processing for sample period ``period_s`` (s) from ``params``.

    Parameters
    ----------
    params
        FDI parameters; their ``processing.sample_period_s`` is the period they were set for.
    period_s
        The recording's sample period (s), e.g. ``SourceData.timing.period_s``.
    spectral
        Order-spectrum settings to adapt (default: :class:`SpectralParams` defaults).

    Returns
    -------
    RateAdaptation
        ``params`` itself (and ``spectral`` unchanged) when the period is the parameters' own
        and their processing suits it.

    Raises
    ------
    RateError
        ``period_s`` not a finite number within ``PERIOD_RANGE_S``.
    """
    period_s = _checked_period(period_s)
    pr = params.processing
    if abs(period_s - pr.sample_period_s) <= SAME_PERIOD_RTOL * pr.sample_period_s:
        period_s = pr.sample_period_s
    notes: list[str] = []
    new = _processing(pr, period_s, notes)
    adapted = params if new == pr else replace(params, processing=new)
    sp = spectral if spectral is not None else SpectralParams()
    disabled = _line_observer(adapted, period_s)
    disabled.update(_noise_checks(adapted, period_s))
    sp_new, why = _spectral(adapted, sp, period_s, notes)
    if sp_new is None:
        disabled.update({name: why for name in SPECTRAL_RESIDUALS})
    return RateAdaptation(period_s, adapted, sp_new, disabled, tuple(notes))


def _checked_period(period_s: float) -> float:
    lo, hi = PERIOD_RANGE_S
    if isinstance(period_s, bool) or not isinstance(period_s, (int, float, np.floating)) \
            or not math.isfinite(period_s):
        raise RateError(f'sample period must be a finite number of seconds, got {period_s!r}')
    if not lo <= period_s <= hi:
        hz = f' ({1.0 / period_s:g} Hz)' if period_s > 0.0 else ''
        raise RateError(f'sample period {period_s:g} s{hz} is outside the FDI\'s range '
                        f'{lo:g} .. {hi:g} s (processing.sample_period_s); is the recording\'s '
                        'time unit right?')
    return float(period_s)


def _processing(pr: ProcessingParams, period_s: float, notes: list[str]) -> ProcessingParams:
    """The processing parameters at ``period_s``; each change appended to ``notes``."""
    fs = 1.0 / period_s
    ch: dict = {}
    f_cap = FILTER_MAX_SHARE * fs
    for name, what in (('velocity_filter_hz', 'velocity filter'),
                       ('model_filter_hz', 'model filter')):
        if getattr(pr, name) > f_cap:
            ch[name] = f_cap
            notes.append(f'{name} {getattr(pr, name):g} -> {f_cap:g} Hz: the {what} cut-off is '
                         f'kept <= {FILTER_MAX_SHARE:g} x the sample rate')
    g_cap = OBSERVER_MAX_GAIN_T / period_s
    for name, what in (('friction_gain_per_s', 'friction observer'),
                       ('momentum_gain_per_s', 'momentum observer')):
        if getattr(pr, name) > g_cap:
            ch[name] = g_cap
            notes.append(f'{name} {getattr(pr, name):g} -> {g_cap:g} 1/s: the {what} integrates '
                         f'by forward Euler; gain x period is kept <= {OBSERVER_MAX_GAIN_T:g}')
    if period_s != pr.sample_period_s:
        ch['sample_period_s'] = period_s
        notes.append(f'sample_period_s {pr.sample_period_s:g} -> {period_s:g} s: the '
                     'recording\'s period')
        lam = max(0.5, pr.rls_forgetting ** (period_s / pr.sample_period_s))
        if lam != pr.rls_forgetting:
            ch['rls_forgetting'] = lam
            memory_s = pr.sample_period_s / max(1.0 - pr.rls_forgetting, 1e-300)
            notes.append(f'rls_forgetting {pr.rls_forgetting:g} -> {lam:.6g}: the same memory '
                         f'in seconds ({memory_s:.3g} s)' + (' as far as its range allows'
                                                            if lam == 0.5 else ''))
        if pr.pwm_steps_per_sample:
            ch['pwm_steps_per_sample'] = 0
            notes.append(f'pwm_steps_per_sample {pr.pwm_steps_per_sample} -> 0: the drive\'s '
                         f'duty trace exists at {1.0 / pr.sample_period_s:g} Hz only; the '
                         'line-current observer uses the period-mean duties')
    tau_s = _slowest_time_constant_s(pr, ch)
    warm = max(WARMUP_TIME_CONSTANTS * tau_s, WARMUP_MIN_SAMPLES * period_s)
    if pr.warmup_s < warm:
        ch['warmup_s'] = warm
        notes.append(f'warmup_s {pr.warmup_s:g} -> {warm:.4g} s: at least '
                     f'{WARMUP_TIME_CONSTANTS:g} time constants ({tau_s:.3g} s) of the slowest '
                     f'filter / observer and {WARMUP_MIN_SAMPLES} samples')
    glr = MIN_WINDOW * period_s
    if pr.glr_window_s < glr:
        ch['glr_window_s'] = glr
        notes.append(f'glr_window_s {pr.glr_window_s:g} -> {glr:g} s: the GLR test needs '
                     f'windows of at least {MIN_WINDOW} samples')
    if not ch:
        return pr
    try:
        return replace(pr, **ch)
    except ParameterError as err:
        raise RateError(f'at {fs:g} Hz: {err}') from err


def _slowest_time_constant_s(pr: ProcessingParams, ch: dict) -> float:
    """The longest time constant (s) of the kernel's filters and observers after ``ch``."""
    def get(name: str) -> float:
        return ch.get(name, getattr(pr, name))
    filt = [1.0 / (_ZETA * 2.0 * math.pi * get(n)) for n in ('velocity_filter_hz',
                                                             'model_filter_hz')]
    obs = [1.0 / get(n) for n in ('friction_gain_per_s', 'momentum_gain_per_s')]
    return max(filt + obs)


def _line_observer(params: FdiParams, period_s: float) -> dict[str, str]:
    """The line-current observer's residuals, disabled beyond the electrical time constant."""
    m = params.model
    tau_el_s = (m.inductance_h - m.mutual_inductance_h) / m.resistance_ohm
    if period_s <= tau_el_s:
        return {}
    why = (f'sample period {period_s * 1e3:.4g} ms exceeds the winding\'s electrical time '
           f'constant (L - M)/R = {tau_el_s * 1e3:.3g} ms: the period-mean duties do not '
           'determine the line currents')
    out = {name: why for name in LINE_OBSERVER}
    for base in LINE_OBSERVER:
        if base in CHANGE_BASES:
            out.update({f'{kind}_{base}': f'its base {base} is not evaluated: {why}'
                        for kind in ('cusum', 'glr')})
    return out


def _noise_checks(params: FdiParams, period_s: float) -> dict[str, str]:
    """The noise-level and jump checks, disabled where the motion dominates third differences.

    A third difference passes a line of frequency f with the gain (2 sin(pi f T))^3, about
    (2 pi f T)^3; the checks measure the sensor's noise only while the joint's own motion up to
    the model filter's band (``processing.model_filter_hz``, the FDI's bandwidth of the joint)
    passes with at most :data:`NOISE_MOTION_GAIN` of its amplitude.
    """
    f_hz = params.processing.model_filter_hz
    gain = (2.0 * math.sin(min(math.pi * f_hz * period_s, 0.5 * math.pi))) ** 3
    if gain <= NOISE_MOTION_GAIN:
        return {}
    why = (f'at {1.0 / period_s:g} Hz a third difference passes the joint\'s motion at the '
           f'model filter\'s {f_hz:g} Hz with {gain:.3g} of its amplitude (> '
           f'{NOISE_MOTION_GAIN:g}): the sensor noise cannot be told from the motion')
    return {name: why for name in NOISE_RESIDUALS}


def _spectral(params: FdiParams, sp: SpectralParams, period_s: float,
              notes: list[str]) -> tuple[SpectralParams | None, str]:
    """The order-spectrum settings at ``period_s``, or ``(None, reason)``."""
    fs = 1.0 / period_s
    cap = min(sp.max_frequency_hz, SPECTRAL_MAX_SHARE * fs)
    cap = _passband_hz(params, sp, period_s, cap)
    f_lo = sp.order_min * sp.min_speed_rad_s / (2.0 * math.pi)
    if cap <= f_lo:
        return None, (f'at {fs:g} Hz the order spectra could only use frequencies below '
                      f'{cap:.3g} Hz ({SPECTRAL_MAX_SHARE:g} x the sample rate, model filter '
                      f'{params.processing.model_filter_hz:g} Hz), below their lowest one, '
                      f'{f_lo:.3g} Hz (order_min {sp.order_min:g} at min_speed_rad_s '
                      f'{sp.min_speed_rad_s:g})')
    if cap == sp.max_frequency_hz:
        return sp, ''
    notes.append(f'spectral max_frequency_hz {sp.max_frequency_hz:g} -> {cap:.4g} Hz: below '
                 f'{SPECTRAL_MAX_SHARE:g} x the sample rate'
                 + (' and within the model filter\'s pass band' if sp.compensate_filter else ''))
    return replace(sp, max_frequency_hz=cap), ''


def _passband_hz(params: FdiParams, sp: SpectralParams, period_s: float, cap: float) -> float:
    """The largest frequency <= ``cap`` (Hz) the detector's filter compensation accepts."""
    if not sp.compensate_filter:
        return cap
    for _ in range(60):
        grid = np.linspace(0.0, 2.0 * math.pi * cap, H_POINTS + 1)
        gain = np.abs(filter_response(params, grid) * interpolation_response(period_s, grid))
        low = np.flatnonzero(gain < MIN_FILTER_GAIN)
        if low.size == 0:
            return cap
        cap = 0.95 * grid[low[0]] / (2.0 * math.pi)
        if cap <= 0.0:
            break
    return 0.0
