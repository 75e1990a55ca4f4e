"""The sample timing of a recording: its period over the whole file, jitter, clock and gaps.

A logger stamps its samples with its own clock: a clock a fraction of a percent off (10.067 ms
for a nominal 10 ms), stamps that jitter around the sample instants, or stamps taken in bursts
(intervals of 0.7 to 8.8 ms around 1 ms, when the logger stamps a buffer late and then catches
up).  These are properties of the logger, not faults of the messages.  :func:`fit_grid` finds the
uniform grid ``t = t0 + P k`` the samples were taken on, from *all* sample times:

1. **Slot per sample by rounding**: a first period from the median interval, refined by the
   phase coherence of the stamps (``|sum exp(2 pi j t / P)|`` peaks at the grid's period, gaps
   or not), then each sample's slot ``k = round((t - t0) / P)`` and a least-squares fit of
   ``t = t0 + P k`` over a growing prefix of the file until the whole file is fitted and the
   slots no longer change.  Exact for stamps jittering by up to about a third of a period
   either way, with any number of gaps.
2. **Stamps late by more than half a period** (rounding puts two samples into one slot): the
   samples are consecutive unless the file lacks some.  With ``x_i = (t_i - t0) / P - i`` the
   lateness of sample ``i`` in periods, a gap of ``m`` slots raises ``x`` by ``m`` for every
   later sample, while a late stamp raises it only until the logger has caught up.  The file
   is cut at every interval longer than 1.3 P (only there can a gap be).  A piece's level is
   its lowest ``x``, unknown while the piece is still catching up at its end (its last two
   intervals shorter than P).  The gap slots rise, rounded, at the first settled piece whose
   level and every later one's is higher (a backlog caught up later adds nothing; a piece
   still catching up says nothing about its slots), by at most what the interval before it
   can hold (the rest goes into the intervals before).  The grid is fitted to the samples
   stamped on time (the lowest lateness), repeated to convergence from two first periods
   (median and mean interval); the fit that leaves more samples on time is kept (of two
   alike, the one with fewer gaps).  Where a late stamp and a gap meet in one interval, which
   sample the gap precedes is ambiguous; the count of missing samples is not.

The samples are then re-stamped onto the fitted grid (:meth:`GridFit.stamps_ns`), so the
aligner counts no missing or late sample for jitter; a slot with no sample is a real gap and is
reported (:attr:`Timing.gaps`).  With a nominal period given, the grid steps by the nominal period
(the slots stay the fitted ones) and :attr:`Timing.clock_ratio` is the fitted / nominal period.
"""
from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass, field
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: an interval longer than this many periods may hold a gap (late stamps)
GAP_FACTOR = 1.3
#: a piece whose last this many intervals are all shorter than (1 - SETTLE_TOLERANCE) x the
#: period is still catching up (late stamps)
SETTLE_INTERVALS = 2
SETTLE_TOLERANCE = 0.1
#: late stamps: the grid is fitted to the samples within ON_TIME_SPAN periods of the
#: ON_TIME_QUANTILE of the lateness (the samples stamped on time)
ON_TIME_QUANTILE = 0.05
ON_TIME_SPAN = 0.25
#: first period: phase coherence within +- this share of the median interval, on the first
#: samples of each stage in turn
COHERENCE_SPAN = 0.1
COHERENCE_STAGES = (256, 2048)
#: and at most this many trial periods per stage
COHERENCE_POINTS = 8000
#: least-squares refits at most
MAX_ITERATIONS = 30
#: largest stamp of a re-stamped sample [ns] (int64 with room)
STAMP_MAX_NS = 2**62
#: shortest sample period accepted [s]
MIN_PERIOD_S = 1e-7
#: a recording may lack at most this many samples in gaps (more: a clock jump, not a gap)
MAX_MISSING = 5_000_000
#: and at most this many times its own number of samples
MAX_MISSING_FACTOR = 20


class TimingError(ValueError):
    """Sample times that give no sample grid (too few, not increasing, a clock jump)."""


@dataclass(frozen=True)
class Gap:
    """Slots of the grid without a sample: after sample ``row - 1``, before sample ``row``."""

    row: int            # index of the first sample after the gap (0-based, in file order)
    after_s: float      # time of the last sample before the gap, from the first sample [s]
    slots: int          # samples missing

    def to_dict(self) -> dict:
        """Plain-data form."""
        return {'row': self.row, 'after_s': round(self.after_s, 9), 'missing': self.slots}


@dataclass(frozen=True)
class Timing:
    """The sample timing of a recording (see the module docstring); times in s."""

    period_s: float                 # period of the grid the recording is on [s]
    rate_hz: float                  # 1 / period_s [Hz]
    n_intervals: int                # sample intervals the estimate used
    jitter_rms_s: float             # RMS of the stamps about the fitted grid [s]
    max_abs_jitter_s: float         # largest |stamp - fitted grid| [s]
    clock_ratio: float | None       # fitted / nominal period (a nominal was given), else None
    gaps: tuple[Gap, ...] = ()
    grid: str = 'native'            # the recording is on its own grid (not resampled)
    fitted_period_s: float = math.nan   # the period fitted to the stamps [s]
    nominal_period_s: float | None = None
    #: 'estimated' (fitted to the stamps), 'given' (fitted, put on the nominal period),
    #: 'declared' (the mapping's sample_rate_hz) or 'graph' (the joint graph's own stamps, on
    #: the FDI's grid by construction)
    method: str = 'estimated'
    notes: tuple[str, ...] = field(default=())

    @property
    def missing(self) -> int:
        """Samples missing in gaps."""
        return sum(g.slots for g in self.gaps)

    def to_dict(self) -> dict:
        """Plain-data form (for a summary)."""
        return {'method': self.method, 'grid': self.grid, 'period_s': self.period_s,
                'rate_hz': self.rate_hz, 'fitted_period_s': _num(self.fitted_period_s),
                'nominal_period_s': self.nominal_period_s, 'clock_ratio': self.clock_ratio,
                'n_intervals': self.n_intervals, 'jitter_rms_s': _num(self.jitter_rms_s),
                'max_abs_jitter_s': _num(self.max_abs_jitter_s), 'missing': self.missing,
                'gaps': [g.to_dict() for g in self.gaps[:100]],
                'gaps_listed': min(len(self.gaps), 100), 'gaps_total': len(self.gaps),
                'notes': list(self.notes)}

    def report(self) -> str:
        """One line: rate, how it was found, jitter, clock ratio, gaps."""
        how = {'estimated': f'estimated from {self.n_intervals} intervals',
               'given': f'as given; fitted {self.fitted_period_s * 1e3:.6g} ms from '
                        f'{self.n_intervals} intervals',
               'declared': 'the mapping\'s sample_rate_hz',
               'graph': 'the joint graph\'s grid'}.get(self.method, self.method)
        s = (f'timing: {self.rate_hz:.6g} Hz (period {self.period_s * 1e3:.6g} ms, {how}; '
             f'{self.grid} grid)')
        if math.isfinite(self.jitter_rms_s) and self.method in ('estimated', 'given'):
            s += (f'; jitter rms {self.jitter_rms_s * 1e3:.3g} ms, max '
                  f'{self.max_abs_jitter_s * 1e3:.3g} ms')
        if self.clock_ratio is not None:
            s += f'; logger clock / nominal {self.clock_ratio:.6f}'
        if self.gaps:
            where = ', '.join(f'{g.slots} after {g.after_s:.6g} s' for g in self.gaps[:5])
            more = f' (+{len(self.gaps) - 5} more)' if len(self.gaps) > 5 else ''
            s += f'; {self.missing} samples missing in {len(self.gaps)} gaps: {where}{more}'
        else:
            s += '; no gap'
        return s + ''.join(f'; {n}' for n in self.notes)


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class GridFit:
    """The grid fitted to a recording's sample times: timing and the slot of each sample."""

    timing: Timing
    slots: NDArray[np.int64]        # slot per sample, 0 for the first one
    t0_s: float                     # fitted grid time of slot 0 (the file's clock) [s]
    #: grid slot of the first sample counted from time 0 of the file's clock (the stamps stay
    #: close to the file's times), or 0 where those would be negative or beyond int64 ns
    k0: int = 0

    @property
    def period_ns(self) -> int:
        """The grid's period in whole nanoseconds (what the aligner steps by)."""
        return int(round(self.timing.period_s * 1e9))

    def stamps_ns(self) -> NDArray[np.int64]:
        """Each sample re-stamped onto the grid: ``(k0 + slot) * period_ns`` (int64 ns)."""
        return (np.int64(self.k0) + self.slots) * np.int64(self.period_ns)

    def grid_times_s(self) -> NDArray[np.float64]:
        """The re-stamped times (s)."""
        return self.stamps_ns() * 1e-9


def _first_slot(t0_s: float, period_s: float, lo: int, hi: int) -> tuple[int, tuple]:
    """``(k0, notes)``: the grid slot of slot 0 on the file's clock, 0 if unusable as a stamp."""
    period_ns = max(1, int(round(period_s * 1e9)))
    k0 = round(t0_s / period_s) if math.isfinite(t0_s / period_s) else 0
    if k0 + lo < 0 or (k0 + hi) * period_ns > STAMP_MAX_NS:
        return -lo, (f'the file\'s clock ({t0_s:.6g} s at the first sample) is outside 0 .. '
                     f'{STAMP_MAX_NS * 1e-9:.3g} s: the recording starts at 0 s',)
    return int(k0), ()


def fit_grid(t_s: ArrayLike, nominal_period_s: float | None = None,
             method: str = 'estimated') -> GridFit:
    """The uniform grid of the sample times ``t_s`` (s, strictly increasing).

    Parameters
    ----------
    t_s
        Every sample's time (s), in order.
    nominal_period_s
        The period the recording is to be put on (s); None: the fitted one.
    method
        Recorded in :attr:`Timing.method` ('estimated' or 'declared').

    Raises
    ------
    TimingError
        Fewer than 2 samples without a nominal period, non-finite or non-increasing times, or
        more missing samples than :data:`MAX_MISSING` (a clock jump).
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    if nominal_period_s is not None and not (math.isfinite(nominal_period_s)
                                             and nominal_period_s > 0.0):
        raise TimingError(f'nominal period must be > 0 s, got {nominal_period_s!r}')
    if t.size == 0:
        raise TimingError('no sample')
    if not np.all(np.isfinite(t)):
        raise TimingError(f'sample time {int(np.flatnonzero(~np.isfinite(t))[0])} is not '
                          'finite')
    d = np.diff(t)
    if np.any(d <= 0.0):
        i = int(np.flatnonzero(d <= 0.0)[0])
        raise TimingError(f'sample times must increase: sample {i + 1} at {t[i + 1]!r} s '
                          f'after {t[i]!r} s')
    if t.size == 1:
        if nominal_period_s is None:
            raise TimingError('one sample only: the sample rate cannot be estimated')
        return _finish(t, np.zeros(1, np.int64), t[0], nominal_period_s, nominal_period_s,
                       method)
    tt = t - t[0]
    fit = _fit_by_rounding(tt, d)
    if fit is None:
        fit = _fit_late_stamps(tt, d)
    k, t0, p = fit
    return _finish(t, k, t[0] + t0, p, nominal_period_s, method)


def _lsq(k: NDArray[np.int64], tt: NDArray[np.float64]) -> tuple[float, float]:
    """Least-squares ``(t0, P)`` of ``tt = t0 + P k``."""
    kf = k.astype(np.float64)
    km, tm = kf.mean(), tt.mean()
    dk = kf - km
    den = float(dk @ dk)
    p = float(dk @ (tt - tm)) / den if den > 0.0 else float(tt[-1] - tt[0])
    return tm - p * km, p


def _first_period(tt: NDArray[np.float64], d: NDArray[np.float64]) -> float:
    """A first period: the median interval, refined by the phase coherence of the samples.

    For the right period ``P`` the phases ``t / P`` of samples on a jittered grid cluster, so
    ``|sum exp(2 pi j t / P)|`` peaks there: searched within +-:data:`COHERENCE_SPAN` of the
    median interval on the first :data:`COHERENCE_STAGES` [0] samples, then ever finer on more.
    """
    p = float(np.median(d))
    width = COHERENCE_SPAN
    for m in COHERENCE_STAGES:
        ts = tt[:m]
        slots = ts[-1] / p
        if slots < 8.0:
            return p
        step = 1.0 / (8.0 * slots)
        width = min(width, COHERENCE_POINTS * step / 2.0)
        u = np.arange(-width, width + 0.5 * step, step)
        score = np.empty(u.size)
        for a in range(0, u.size, 256):
            w = 2.0 * np.pi / (p * (1.0 + u[a:a + 256]))
            score[a:a + 256] = np.abs(np.exp(1j * np.outer(w, ts)).sum(axis=1))
        p *= 1.0 + float(u[int(np.argmax(score))])
        width = 3.0 * step
        if m >= tt.size:
            break
    return p


def _fit_by_rounding(tt: NDArray[np.float64], d: NDArray[np.float64]
                     ) -> tuple[NDArray[np.int64], float, float] | None:
    """Slots by rounding on a growing prefix; None when two samples fall into one slot."""
    n = tt.size
    p = _first_period(tt, d)
    m = min(n, COHERENCE_STAGES[-1])       # then 4x per step
    t0 = float(np.median(tt[:m] - p * np.round(tt[:m] / p)))
    k = None
    for _ in range(MAX_ITERATIONS + 8):
        kk = np.round((tt[:m] - t0) / p).astype(np.int64)
        if np.any(np.diff(kk) < 1):
            return None
        if m == n and k is not None and np.array_equal(kk, k):
            break
        k = kk
        t0, p = _lsq(k, tt[:m])
        if not p > 0.0:
            return None
        m = min(n, 4 * m)
    k = np.round((tt - t0) / p).astype(np.int64)
    if np.any(np.diff(k) < 1):
        return None
    return k - k[0], t0 + p * k[0], p


def _slots_late_stamps(tt: NDArray[np.float64], d: NDArray[np.float64], t0: float,
                       p: float) -> NDArray[np.int64]:
    """Slots of consecutive samples with gaps where the lateness falls back no more."""
    n = tt.size
    x = (tt - t0) / p - np.arange(n)
    cut = np.flatnonzero(d > GAP_FACTOR * p) + 1
    starts = np.r_[0, cut]
    stops = np.r_[cut, n]
    level = np.array([_settled_level(x[a:b], d[a:b - 1], p, b == n)
                      for a, b in zip(starts, stops)])
    # lowest level of each settled piece and every later one: a backlog caught up later
    # (a lower level after a higher one) adds no gap
    lowest_after = np.fmin.accumulate(level[::-1])[::-1]
    ref = lowest_after[0] if np.isfinite(lowest_after[0]) else float(np.min(x))
    g = np.zeros(starts.size, np.int64)
    for s in range(1, starts.size):
        # the gap slots rise at the first settled piece that shows them, not before: a piece
        # still catching up says nothing about its slots
        want = int(round(lowest_after[s] - ref)) if np.isfinite(level[s]) else g[s - 1]
        g[s] = max(g[s - 1], want)
    for s in range(starts.size - 1, 0, -1):
        # at most what an interval can hold (its length plus the lateness of the sample
        # before it); the rest goes into the intervals before
        b = starts[s]
        late = max(0.0, x[b - 1] - (ref + g[s - 1]))
        room = max(0, int(round(d[b - 1] / p + late)) - 1)
        if g[s] - g[s - 1] > room:
            g[s - 1] = g[s] - room
    g -= g[0]
    return np.arange(n, dtype=np.int64) + np.repeat(np.maximum.accumulate(g), stops - starts)


def _settled_level(x: NDArray[np.float64], d: NDArray[np.float64], p: float,
                   last: bool) -> float:
    """The lowest lateness of a piece, NaN while it is still catching up at its end.

    A piece is still catching up when its last intervals are all shorter than the period (the
    logger delivering a backlog): its samples are late, and where the backlog ends is unknown;
    so is the file's last piece when it has a single sample.
    """
    tail = d[-SETTLE_INTERVALS:]
    if (last and tail.size == 0) or (tail.size
                                     and float(np.max(tail)) < (1.0 - SETTLE_TOLERANCE) * p):
        return math.nan
    return float(np.min(x))


def _fit_envelope(k: NDArray[np.int64], tt: NDArray[np.float64], p: float
                  ) -> tuple[float, float]:
    """``(t0, P)`` of the grid under late stamps: fitted to the samples closest to it."""
    r = tt - p * k
    on_time = r <= np.quantile(r, ON_TIME_QUANTILE) + ON_TIME_SPAN * p
    if np.count_nonzero(on_time) >= 2 and np.ptp(k[on_time]) > 0:
        _t0, p = _lsq(k[on_time], tt[on_time])
    r = tt - p * k
    return float(np.quantile(r, ON_TIME_QUANTILE)), p


def _fit_late_stamps(tt: NDArray[np.float64], d: NDArray[np.float64]
                     ) -> tuple[NDArray[np.int64], float, float]:
    """The grid of stamps late by more than half a period (module docstring, step 2)."""
    best = None
    for p0 in (float(np.median(d)), float(tt[-1] / (tt.size - 1))):
        t0, p = 0.0, p0
        k = None
        for _ in range(MAX_ITERATIONS):
            kk = _slots_late_stamps(tt, d, t0, p)
            if k is not None and np.array_equal(kk, k):
                break
            k = kk
            t0, p = _fit_envelope(k, tt, p)
        # the grid that leaves the most samples on time; of two alike, the one with fewer gaps
        lateness = float(np.median(np.abs(tt - t0 - p * k))) / p
        key = (round(lateness / ON_TIME_SPAN), int(k[-1] - k[0]) + 1 - k.size)
        if best is None or key < best[0]:
            best = (key, k, t0, p)
    return best[1], best[2], best[3]


def _finish(t: NDArray[np.float64], k: NDArray[np.int64], t0: float, p_fit: float,
            nominal: float | None, method: str) -> GridFit:
    """The :class:`GridFit` of slots ``k`` fitted as ``t = t0 + p_fit k``."""
    n = t.size
    if not p_fit >= MIN_PERIOD_S:
        raise TimingError(f'the samples are {p_fit:.3g} s apart: is the time unit right '
                          '(time_scale / time_unit of the time column)?')
    steps = np.diff(k)
    at = np.flatnonzero(steps > 1)
    missing = int(np.sum(steps[at] - 1)) if at.size else 0
    if missing > min(MAX_MISSING, MAX_MISSING_FACTOR * max(n, 1000)):
        j = int(at[np.argmax(steps[at])])
        raise TimingError(f'{missing} samples missing at {1.0 / p_fit:.6g} Hz, '
                          f'{int(steps[j]) - 1} of them between {t[j]!r} s and '
                          f'{t[j + 1]!r} s: a clock jump, not a gap; split the recording there')
    gaps = tuple(Gap(int(i + 1), float(t[i] - t[0]), int(steps[i] - 1)) for i in at)
    e = t - (t0 + p_fit * k)
    grid_p = nominal if nominal is not None else p_fit
    if nominal is not None and method == 'estimated':
        method = 'given'
    period_ns = max(1, int(round(grid_p * 1e9)))
    period = period_ns / 1e9
    timing = Timing(period_s=period, rate_hz=1.0 / period, n_intervals=n - 1,
                    jitter_rms_s=float(np.sqrt(np.mean(e * e))),
                    max_abs_jitter_s=float(np.max(np.abs(e))),
                    clock_ratio=None if nominal is None else p_fit / nominal,
                    gaps=gaps, fitted_period_s=p_fit, nominal_period_s=nominal,
                    method=method)
    k0, notes = _first_slot(t0, period, int(k[0]), int(k[-1]))
    if notes:
        timing = dataclasses.replace(timing, notes=notes)
    return GridFit(timing, k.astype(np.int64), float(t0), k0)


def regrid_streams(stamps_ns: NDArray[np.int64], streams: NDArray[np.int64],
                   nominal_period_s: float | None = None,
                   labels: Mapping[int, str] | None = None
                   ) -> tuple[NDArray[np.int64], GridFit]:
    """Messages of several streams re-stamped onto the grid of the fullest stream.

    Each stream's distinct stamps are fitted on their own (its jitter and gaps are its own);
    its de-jittered stamps then go into the nearest slot of the reference stream's grid.
    Returns the new stamps (int64 ns, per message) and the reference stream's :class:`GridFit`.
    ``labels`` name the streams in errors.
    """
    labels = labels or {}
    origin = int(stamps_ns.min())
    by_s = {int(g): np.flatnonzero(streams == g) for g in np.unique(streams)}
    ref = max(by_s, key=lambda g: (by_s[g].size, -g))
    rel = {g: np.unique((stamps_ns[i] - origin) * 1e-9, return_inverse=True)
           for g, i in by_s.items()}

    def fitted(g: int, nominal: float | None) -> GridFit:
        try:
            return fit_grid(rel[g][0], nominal)
        except TimingError as err:
            raise TimingError(f'{labels.get(g, f"stream {g}")}: {err}') from err

    fit = fitted(ref, nominal_period_s)
    t0, p = fit.t0_s, fit.timing.fitted_period_s
    slots = {}
    for g, (uniq, inv) in rel.items():
        if g == ref:
            slots[g] = fit.slots[inv]
        elif uniq.size >= 2:
            own = fitted(g, None)
            grid_t = own.t0_s + own.timing.fitted_period_s * own.slots
            slots[g] = np.round((grid_t - t0) / p).astype(np.int64)[inv]
        else:
            slots[g] = np.round((uniq - t0) / p).astype(np.int64)[inv]
    lo = min(int(k.min()) for k in slots.values())
    hi = max(int(k.max()) for k in slots.values())
    k0, notes = _first_slot(origin * 1e-9 + t0, fit.timing.period_s, lo, hi)
    new = np.empty(stamps_ns.size, np.int64)
    for g, idx in by_s.items():
        new[idx] = (k0 + slots[g]) * np.int64(fit.period_ns)
    timing = dataclasses.replace(fit.timing, notes=notes) if notes else fit.timing
    return new, dataclasses.replace(fit, timing=timing, t0_s=origin * 1e-9 + t0, k0=k0)


def graph_timing(period_s: float, n_samples: int, missing_runs: list[tuple[int, float, int]]
                 ) -> Timing:
    """The timing of a joint-graph bag: on the FDI's grid, gaps = slots no stream delivered."""
    return Timing(period_s=period_s, rate_hz=1.0 / period_s, n_intervals=max(0, n_samples - 1),
                  jitter_rms_s=math.nan, max_abs_jitter_s=math.nan, clock_ratio=None,
                  gaps=tuple(Gap(r, t, s) for r, t, s in missing_runs),
                  fitted_period_s=period_s, nominal_period_s=period_s, method='graph')
