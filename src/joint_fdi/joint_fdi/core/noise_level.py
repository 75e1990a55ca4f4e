"""Signal-based sensor checks (thesis 2.2.1, 3.2.6): noise level and jumps of a reading.

A model residual sees a sensor fault only through the relation it checks, and its threshold has
to cover everything the model leaves out (the link encoder's 5 N m per count in the spring
relation, a joint's parameter spread).  Two of the general sensor faults of chapter 3.2.6 /
4.2.1 leave every such relation nearly intact but change the reading's own statistics:

- **extra noise** (Fig. 4.16): the reading's noise level rises (0.5 N m on a torque sensor
  whose noise is 0.03 N m is invisible against a 15 N m spring threshold);
- **hold** (Fig. 4.17): the reading freezes; its noise vanishes while the joint moves.

The check estimates the noise standard deviation of one reading from its third differences,
which remove a smooth signal's content up to a quadratic (a third difference of white noise of
standard deviation sigma has variance 20 sigma^2; a sine of frequency f and amplitude a adds at
most a (2 pi f T)^3):

    sigma^_k = sqrt(m_k / 20),   m_k = m_(k-1) + (d3_k^2 - m_(k-1)) / min(k, n_w)

(a running mean over the first ``n_w`` samples, then an exponential window of ``n_w`` samples,
``n_w = max(MIN_WINDOW, processing.noise_window_s / T)``).  The estimate is robust (Huber):
after the first window each ``d3_k^2`` enters clipped to :data:`HUBER`^2 ``m_(k-1)``, so that a
single jump or peak of the reading -- an abrupt offset, a spike, which the model residuals
judge -- moves it by a few per cent only, while a lasting rise of the noise still grows the
level by up to a factor ``1 + (HUBER^2 - 1) / n_w`` per sample (0.5 N m of extra noise on
0.03 N m crosses its threshold within 20 samples).  Its residual is the log ratio to
the reading's reference noise level of the FDI model (``model.*_noise_std_*``: the datasheet
value, or ``fdi_commission``'s median over the user's log):

    sig_noise_<s> = ln(sigma^ / sigma_ref),  clipped to +- :data:`CLIP`.

The same state gives a **jump check** (a spike, an abrupt offset: thesis Fig. 3.5, 4.15), the
third difference against the level before it:

    sig_jump_<s> = |d3_k| / sqrt(m_(k-1))

(about 1 for white noise; a spike of a reading whose noise is sigma gives up to 3 a /
(sqrt(20) sigma)).  A jump flags for the 3-4 samples its third differences last: a peak, never
a lasting flag -- a lasting offset is the model residuals' to hold.

The level's threshold is calibrated like every other one (margin x the fault-free maximum of
|r|), so it flags a noise level that rose *or* fell beyond what fault-free runs show:
two-sided on the log scale.  The checks watch the readings whose third differences see the
sensor rather than the signal: tau_J (a spring's torque, smooth up to the joint's bandwidth) and
U_dc (a bus).  An encoder is quantized, not noisy (its noise level is 0 at rest).  A line
current is a sinusoid at the electrical frequency, p times the motor speed (160 Hz at
100 rad/s: a third difference at 1 kHz passes it whole), and the drive's i_q carries its
current loop's ripple: their third differences measure the waveform, whose level changes
with the speed (a 4.8x spread of the estimate in fault-free runs, and false alarms once
commissioned on one run), so they are not watched; their sensors have the current sum and the
line-current observer.  A sample where the reading's stream is invalid or not finite restarts
its estimate (NaN until ``n_w + 3`` valid samples, and none during ``processing.warmup_s``); a
held value is never taken for a frozen sensor.

:func:`noise_step` (one sample) and :func:`noise_run` (a compiled loop over it) give identical
results; the FDI node and the offline replay both go through :class:`NoiseDetector`.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.params import FdiParams
from joint_fdi.core.signals import GROUP_NAMES, INPUT_NAMES, NOISE_SENSORS

#: the log ratio is clipped to +- this (a frozen reading: sigma^ = 0)
CLIP = 20.0
#: a third difference enters the level at most this many of its current standard deviations
HUBER = 3.0
#: the shortest window (samples), whatever the rate
MIN_WINDOW = 16
#: per sensor: the last three readings, the mean square, the valid samples in a row (then one
#: count of the samples since the first valid one, for the warm-up)
N_ST = 5
#: which model field holds each sensor's reference noise level
REFERENCE_FIELD = {'tau_j': 'tau_j_noise_std_nm', 'u_dc': 'bus_voltage_noise_std_v'}
INPUT_OF = np.array([INPUT_NAMES.index(s) for s, _g in NOISE_SENSORS], dtype=np.int64)
GROUP_OF = np.array([GROUP_NAMES.index(g) for _s, g in NOISE_SENSORS], dtype=np.int64)
N_NOISE = len(NOISE_SENSORS)


def window_samples(params: FdiParams) -> int:
    """The estimate's window in samples at the FDI's sample period."""
    pr = params.processing
    return max(MIN_WINDOW, int(round(pr.noise_window_s / pr.sample_period_s)))


def references(params: FdiParams) -> NDArray[np.float64]:
    """The reference noise level of each watched reading (its unit), from the FDI model."""
    return np.array([getattr(params.model, REFERENCE_FIELD[s]) for s, _g in NOISE_SENSORS],
                    dtype=np.float64)


@numba.njit(cache=True, error_model='numpy')
def noise_step(st: NDArray[np.float64], u: NDArray[np.float64], valid: NDArray[np.uint8],
               ref: NDArray[np.float64], n_w: int, n_warm: int, inputs: NDArray[np.int64],
               groups: NDArray[np.int64], out: NDArray[np.float64]) -> None:
    """One sample: ``out[j]`` sensor j's log noise ratio, ``out[N + j]`` its jump statistic.

    NaN while not evaluable.
    ``n_warm``: no output during the FDI's warm-up, counted from the first valid sample.
    """
    n_st = N_ST * inputs.shape[0]
    if st[n_st] > 0.0 or valid.any():
        st[n_st] += 1.0
    warm = st[n_st] <= n_warm
    n_s = inputs.shape[0]
    for j in range(n_s):
        x = u[inputs[j]]
        o = N_ST * j
        out[n_s + j] = np.nan
        if valid[groups[j]] == 0 or not math.isfinite(x):
            st[o + 4] = 0.0
            out[j] = np.nan
            continue
        k = st[o + 4] + 1.0
        st[o + 4] = k
        if k >= 4.0:
            d3 = x - 3.0 * st[o] + 3.0 * st[o + 1] - st[o + 2]
            m = k - 3.0
            e = d3 * d3
            if m > n_w and not warm:
                # the jump check: this third difference against the level before it
                out[n_s + j] = math.sqrt(e / st[o + 3]) if st[o + 3] > 0.0 else \
                    (0.0 if e == 0.0 else CLIP)
            if m > n_w:
                # robust (Huber): one sample adds at most HUBER^2 times the current level
                e = min(e, HUBER * HUBER * st[o + 3])
            st[o + 3] += (e - st[o + 3]) / min(m, float(n_w))
        st[o + 2] = st[o + 1]
        st[o + 1] = st[o]
        st[o] = x
        if warm or k < n_w + 3.0:
            out[j] = np.nan
            continue
        s = math.sqrt(st[o + 3] / 20.0)
        if s <= 0.0:
            out[j] = -CLIP
        else:
            out[j] = min(CLIP, max(-CLIP, math.log(s / ref[j])))


@numba.njit(cache=True, error_model='numpy')
def noise_run(st: NDArray[np.float64], u: NDArray[np.float64], valid: NDArray[np.uint8],
              ref: NDArray[np.float64], n_w: int, n_warm: int, inputs: NDArray[np.int64],
              groups: NDArray[np.int64], out: NDArray[np.float64]) -> None:
    """:func:`noise_step` over every row of ``u`` (n, N_IN) into ``out`` (n, 2 N_NOISE)."""
    for i in range(u.shape[0]):
        noise_step(st, u[i], valid[i], ref, n_w, n_warm, inputs, groups, out[i])


class NoiseDetector:
    """The noise-level checks of one stream (state + parameters)."""

    def __init__(self, params: FdiParams) -> None:
        self.n_w = window_samples(params)
        self.ref = references(params)
        pr = params.processing
        self.n_warm = int(round(pr.warmup_s / pr.sample_period_s))
        self.state = np.zeros(N_ST * N_NOISE + 1)
        self._out = np.empty(2 * N_NOISE)

    def reset(self) -> None:
        """Restart every estimate."""
        self.state[:] = 0.0

    def step(self, u: NDArray[np.float64], valid: NDArray[np.uint8]) -> NDArray[np.float64]:
        """The residuals of one sample (2 N_NOISE,: levels, jumps), valid until the next call."""
        noise_step(self.state, np.asarray(u, np.float64), np.asarray(valid, np.uint8), self.ref,
                   self.n_w, self.n_warm, INPUT_OF, GROUP_OF, self._out)
        return self._out

    def run(self, u: NDArray[np.float64], valid: NDArray[np.uint8]) -> NDArray[np.float64]:
        """The residuals of every row (n, 2 N_NOISE): levels, then jumps."""
        out = np.empty((u.shape[0], 2 * N_NOISE))
        noise_run(self.state, np.ascontiguousarray(u, np.float64),
                  np.ascontiguousarray(valid, np.uint8), self.ref, self.n_w, self.n_warm, INPUT_OF,
                  GROUP_OF, out)
        return out
