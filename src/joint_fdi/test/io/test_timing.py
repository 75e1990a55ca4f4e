"""Sample timing over the whole file: clock offsets, jitter, late stamps and real gaps."""
from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from joint_fdi.io.timing import TimingError, fit_grid, regrid_streams

P = 1e-3
N = 4000


def slots_without(n: int, drop) -> np.ndarray:
    """Slot numbers 0..n-1 without the ``drop`` ones."""
    keep = np.ones(n, dtype=bool)
    keep[drop] = False
    return np.flatnonzero(keep)


def late_stamps(n: int, period: float, seed: int) -> np.ndarray:
    """A logger that stamps in bursts: now and then 2-7.8 periods late, then catching up by 0.3
    periods a sample (intervals 0.7 .. 8.8 periods)."""
    rng = np.random.default_rng(seed)
    t, late = np.empty(n), 0.0
    for j in range(n):
        if late <= 0.0 and rng.random() < 0.03:
            late = rng.uniform(2.0, 7.8) * period
        t[j] = j * period + late
        late = max(0.0, late - 0.3 * period)
    return t


def test_exact_grid_and_a_clock_a_fraction_of_a_percent_off():
    fit = fit_grid(np.arange(N) * P)
    tm = fit.timing
    assert (tm.period_s, tm.rate_hz, tm.n_intervals, tm.missing) == (P, 1000.0, N - 1, 0)
    assert tm.max_abs_jitter_s < 1e-12 and tm.clock_ratio is None
    assert_array_equal(fit.slots, np.arange(N))
    assert_array_equal(fit.stamps_ns(), np.arange(N) * 1_000_000)
    # the prototype's logger: 10.067 ms for a nominal 10 ms
    rng = np.random.default_rng(1)
    t = 0.25 + np.arange(100) * 0.010067 + rng.normal(0.0, 2e-5, 100)
    fit = fit_grid(t)
    assert_allclose(fit.timing.fitted_period_s, 0.010067, rtol=2e-5)
    assert fit.timing.missing == 0 and fit.timing.method == 'estimated'
    given = fit_grid(t, nominal_period_s=0.01)
    assert given.timing.period_s == 0.01 and given.timing.method == 'given'
    assert_allclose(given.timing.clock_ratio, 1.0067, rtol=2e-5)
    assert_array_equal(given.slots, np.arange(100))          # no sample lost to the clock
    assert np.all(np.diff(given.stamps_ns()) == 10_000_000)
    assert f'logger clock / nominal {given.timing.clock_ratio:.6f}' in given.timing.report()


@pytest.mark.parametrize('seed', range(3))
def test_symmetric_jitter_with_drops_and_gaps_gives_the_exact_slots(seed):
    rng = np.random.default_rng(seed)
    k = slots_without(N, np.r_[100, 1500, 1501, 2000:2100, rng.choice(N - 2, 200) + 1])
    t = 3.0 + k * P * 1.003 + rng.uniform(-0.25, 0.25, k.size) * P
    fit = fit_grid(t)
    assert_array_equal(fit.slots, k - k[0])
    assert_allclose(fit.timing.fitted_period_s, 1.003 * P, rtol=1e-5)
    assert fit.timing.missing == N - k.size
    big = max(fit.timing.gaps, key=lambda g: g.slots)
    assert big.slots >= 100 and big.row == int(np.searchsorted(k, 2100))
    assert_allclose(big.after_s, t[big.row - 1] - t[0])


@pytest.mark.parametrize('seed', range(4))
def test_late_stamps_are_no_gaps_but_real_gaps_are(seed):
    t = late_stamps(N, P, seed)
    d = np.diff(t)
    assert d.min() < 0.75 * P and d.max() > 2.5 * P           # intervals 0.7 .. 8.8 ms
    fit = fit_grid(t)
    assert fit.timing.missing == 0
    assert_array_equal(fit.slots, np.arange(N))
    assert_allclose(fit.timing.fitted_period_s, P, rtol=1e-4)
    assert fit.timing.max_abs_jitter_s > 2 * P                # reported, not counted missing
    cut = np.delete(t, np.r_[1000:1040, 3000])
    fit = fit_grid(cut)
    assert fit.timing.missing == 41
    assert_array_equal(fit.slots, slots_without(N, np.r_[1000:1040, 3000]))


def test_re_stamped_grid_is_on_whole_nanoseconds_and_near_the_file_times():
    t = 100.0 + np.arange(50) * 0.0100679
    fit = fit_grid(t)
    s = fit.stamps_ns()
    assert fit.period_ns == 10_067_900
    assert np.all(np.diff(s) == fit.period_ns) and np.all(s % fit.period_ns == 0)
    assert np.max(np.abs(fit.grid_times_s() - t)) < fit.timing.period_s / 2


def test_streams_with_their_own_phase_share_the_fullest_streams_grid():
    rng = np.random.default_rng(5)
    k = np.arange(500)
    a = (10**9 * 7 + k * 2_000_000 + rng.integers(-300_000, 300_000, k.size)).astype(np.int64)
    b = a[::2][:200] + 600_000                    # a slower stream, 0.6 ms later
    stamps = np.r_[a, b]
    streams = np.r_[np.zeros(a.size, np.int64), np.ones(b.size, np.int64)]
    new, fit = regrid_streams(stamps, streams, labels={0: '/fast', 1: '/slow'})
    assert fit.timing.missing == 0 and abs(fit.timing.period_s - 0.002) < 2e-7
    ka, kb = new[:a.size] // fit.period_ns, new[a.size:] // fit.period_ns
    assert_array_equal(np.diff(ka), 1)
    assert_array_equal(kb, ka[::2][:200])
    with pytest.raises(TimingError, match='/slow: .*is the time unit right'):
        regrid_streams(np.r_[a, b[0] + np.arange(3)], np.r_[streams[:a.size], [1, 1, 1]],
                       labels={0: '/fast', 1: '/slow'})


def test_report_and_plain_data():
    t = np.delete(np.arange(200) * 0.01, [50, 51, 52])
    tm = fit_grid(t).timing
    assert tm.missing == 3 and len(tm.gaps) == 1
    assert '3 samples missing in 1 gaps: 3 after 0.49 s' in tm.report()
    d = tm.to_dict()
    assert d['missing'] == 3 and d['gaps'] == [{'row': 50, 'after_s': 0.49, 'missing': 3}]
    assert d['rate_hz'] == pytest.approx(100.0)


@pytest.mark.parametrize('t, nominal, match', [
    ([], None, 'no sample'),
    ([0.5], None, 'one sample only'),
    ([0.0, 0.01, 0.01], None, 'must increase: sample 2'),
    ([0.0, np.nan], None, 'sample time 1 is not finite'),
    ([0.0, 1e-9, 2e-9], None, 'is the time unit right'),
    (np.r_[np.arange(10) * 1e-3, 1e6], None, 'a clock jump'),
    ([0.0, 0.001], -1.0, 'nominal period must be > 0 s'),
])
def test_times_without_a_grid_are_refused(t, nominal, match):
    with pytest.raises(TimingError, match=match):
        fit_grid(np.asarray(t, dtype=float), nominal)


def test_one_sample_with_a_nominal_period():
    fit = fit_grid([2.0], nominal_period_s=0.01)
    assert fit.timing.period_s == 0.01 and fit.stamps_ns().tolist() == [2_000_000_000]


@pytest.mark.parametrize('t_first', [-5.0, 1e12])
def test_a_clock_before_0_or_beyond_int64_ns_starts_the_recording_at_0(t_first):
    fit = fit_grid(t_first + np.arange(20) * 0.01)        # (1e12 s: 0.1 ms float resolution)
    assert fit.stamps_ns()[0] == 0 and np.all(np.diff(fit.stamps_ns()) == fit.period_ns)
    assert fit.period_ns == pytest.approx(10_000_000, rel=1e-4)
    assert 'the recording starts at 0 s' in fit.timing.report()
    assert fit.timing.to_dict()['notes'] == list(fit.timing.notes)
    assert fit_grid(2.0 + np.arange(20) * 0.01).stamps_ns()[0] == 2_000_000_000
