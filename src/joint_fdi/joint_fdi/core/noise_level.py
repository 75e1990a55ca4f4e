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

The same state gives a **jump check** (a spike, an abrupt offset: thesis Fig. 3.5, 4.15) that
tells a jump of the *reading* from a jump of the joint's motion.  A reading's step ``a`` leaves
the third differences ``(a, -2a, a)``, a spike ``(a, -3a, 3a, -a)``; the signal around them is
unchanged.  The torque of a real joint is a spring's and continuous, but its slope or curvature
can change within a sample: link friction that sticks (the deflection then ramps at the motor's
speed), a load or contact that starts.  Sampled, a change ``b`` of the slope at a fraction
``phi`` of the period gives ``(b (1 - phi), b (2 phi - 1), -b phi)`` -- as large as a step's,
and the bare third difference flags it as one (a link friction 10x its value named the torque
sensor).  What tells them apart is what the event leaves behind: over a window of third
differences, their sum is the change of the curvature and their first moment the change of the
slope, both zero for a step or a spike of the reading and the whole event for the motion:

    E_k = max |d3_i|, i in k-6..k-2 (the window's middle five),
    M0_k = sum d3_i,  M1_k = sum (i - k + 4) d3_i,   i in k-8..k,
    sig_jump_<s> = max(0, E_k - |M1_k| - |M0_k|) / sqrt(m_(k-9))

(``m_(k-9)``: the level before the window).  Any step, spike or kink whose largest third
difference lies in the middle five lies wholly in the window, so a step gives ``2 a``, a spike
``3 a`` (as the bare third difference did) and a kink of the slope or the curvature, of any
size, nothing beyond the noise.  Over the calibration runs the fault-free maximum is 4.2 for
tau_J (the bare check's: 4.8) and 4.7 for U_dc (4.3): the check is as sensitive to the
reading's own jumps as before.  A jump flags for the samples whose window holds its whole
pattern, from 2 samples after the reading jumped: a peak, never a lasting flag -- a lasting
offset is the model residuals' to hold, and a jump of the motion theirs alone.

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
#: the jump check's window of third differences (the middle JUMP_MID either side of its centre
#: hold the event's largest one)
JUMP_HALF = 4
JUMP_MID = 2
JUMP_N = 2 * JUMP_HALF + 1
#: per sensor: the last three readings, the mean square, the valid samples in a row, then the
#: last JUMP_N third differences and the mean square before each (oldest first); then one count
#: of the samples since the first valid one, for the warm-up
N_ST = 5 + 2 * JUMP_N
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
def _jump(st: NDArray[np.float64], d: int, lv: int) -> float:
    """The reading-jump statistic of the window ``st[d:d + JUMP_N]`` (oldest first).

    Against the level ``st[lv]`` before its first third difference (NaN where not yet known).
    """
    big = 0.0
    m0 = 0.0
    m1 = 0.0
    for i in range(JUMP_N):
        v = st[d + i]
        m0 += v
        m1 += (i - JUMP_HALF) * v
        if abs(i - JUMP_HALF) <= JUMP_MID:
            big = max(big, abs(v))
    num = max(0.0, big - abs(m1) - abs(m0))
    level = st[lv]
    if not math.isfinite(level) or not math.isfinite(num):
        return np.nan
    if level > 0.0:
        return num / math.sqrt(level)
    return 0.0 if num == 0.0 else CLIP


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
            level = st[o + 3]
            # the window of third differences moves on by one
            for i in range(JUMP_N - 1):
                st[o + 5 + i] = st[o + 6 + i]
                st[o + 5 + JUMP_N + i] = st[o + 6 + JUMP_N + i]
            st[o + 4 + JUMP_N] = d3
            st[o + 4 + 2 * JUMP_N] = level if m > n_w else np.nan
            if m > n_w and not warm and m >= n_w + JUMP_N:
                out[n_s + j] = _jump(st, o + 5, o + 5 + JUMP_N)
            if m > n_w:
                # robust (Huber): one sample adds at most HUBER^2 times the current level
                e = min(e, HUBER * HUBER * level)
            st[o + 3] += (e - level) / min(m, float(n_w))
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
