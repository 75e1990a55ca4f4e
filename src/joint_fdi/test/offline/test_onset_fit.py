"""The change-point fit against brute-force least squares and closed-form statistics."""
from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from joint_fdi.offline.onset_fit import ar1, bic, fit_model, profile, revcumsum, robust_noise

N = 300
T = np.arange(N) * 1e-3


def _rss_at(e, w, h):
    x = np.column_stack([w, h])
    coef, *_ = np.linalg.lstsq(x, e, rcond=None)
    r = e - x @ coef
    return float(r @ r)


@pytest.mark.parametrize('drift', [False, True])
def test_profile_equals_least_squares_at_every_change_sample(drift):
    """The closed-form RSS_j is the RSS of the regression on [w, h_j] for each j."""
    rng = np.random.default_rng(0)
    e = rng.standard_normal(N) + np.where(np.arange(N) >= 170, 0.8, 0.0)
    w = np.column_stack([np.ones(N), np.sin(2 * np.pi * 3.0 * T)])
    z = 1.0 + 0.5 * np.cos(2 * np.pi * 5.0 * T)
    rss = profile(T, e, w, z, drift, 20, 250)
    brute = []
    for j in range(20, 251):
        h = (T - T[j]) if drift else z.copy()
        h[:j] = 0.0
        brute.append(_rss_at(e, w, h))
    assert_allclose(rss, brute, rtol=1e-9)


def test_fit_model_finds_a_step_and_its_size():
    rng = np.random.default_rng(1)
    e = 0.01 * rng.standard_normal(N)
    e[180:] += 0.3
    f = fit_model('offset', T, e, np.ones(N), 20, 250)
    assert f.j == 180 and f.cls == 'offset' and f.k == 3
    assert f.theta == pytest.approx(0.3, abs=5 * f.se)
    assert f.interval[0] <= T[180] <= f.interval[1]
    assert f.pre_sd == pytest.approx(0.01, rel=0.2)


def test_statistics_closed_form():
    assert_allclose(revcumsum(np.array([1.0, 2.0, 3.0])), [6.0, 5.0, 3.0])
    # white noise of sd 0.2 plus a step: the differences' MAD ignores the step
    x = 0.2 * np.random.default_rng(2).standard_normal(20000)
    x[10000:] += 5.0
    assert robust_noise(x) == pytest.approx(0.2, rel=0.03)
    assert robust_noise(np.ones(2)) == 0.0
    # an AR(1) series with rho = 0.6; negative correlation is clipped to 0
    rng = np.random.default_rng(3)
    r = np.zeros(20000)
    for i in range(1, r.size):
        r[i] = 0.6 * r[i - 1] + rng.standard_normal()
    assert ar1(r) == pytest.approx(0.6, abs=0.02)
    assert ar1(np.tile([1.0, -1.0], 50)) == 0.0
    assert bic(4.0, 1.0, 100.0, 3) == pytest.approx(100.0 * math.log(4.0) + 3 * math.log(100.0))
