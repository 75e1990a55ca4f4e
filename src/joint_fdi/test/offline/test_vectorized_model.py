"""The vectorized FDI model pieces: the compiled kernel's own values, closed-form cases."""
from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from joint_fdi.core import residual_kernel as kn
from joint_fdi.core.params import load_fdi_params, replace_model
from joint_fdi.offline.vectorized_model import (
    deflection, first_order_lag, spring, spring_slope, svf_lowpass,
)

PARAMS = load_fdi_params()
LINEAR = replace_model(PARAMS, stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0)


def test_vectorized_model_matches_the_kernel():
    """spring, its slope and inverse, and the 25 Hz filter are the compiled kernel's own."""
    pv = kn.parameter_vector(PARAMS, kn.CURRENT_LINE)
    spr = (pv[kn.P_K], pv[kn.P_A2], pv[kn.P_A3], pv[kn.P_DMAX])
    d = np.linspace(-3e-3, 3e-3, 61)
    np.testing.assert_allclose(spring(d, PARAMS), [kn.spring(x, *spr) for x in d], rtol=1e-12)
    np.testing.assert_allclose(spring_slope(d, PARAMS), [kn.spring_slope(x, *spr) for x in d],
                               rtol=1e-12)
    tau = np.linspace(-150.0, 150.0, 31)
    np.testing.assert_allclose(deflection(tau, PARAMS), [kn.deflection(x, *spr) for x in tau],
                               rtol=1e-9, atol=1e-15)
    x = np.cumsum(np.random.default_rng(0).standard_normal(400)) * 0.01 + 3.0
    st = kn.new_state()
    kn.svf_reset(st, 0, x[0])
    ref = np.array([kn.svf(st, 0, pv, kn.P_MF_A00, xi) for xi in x])
    pr = PARAMS.processing
    mean, vel, acc = svf_lowpass(x, pr.model_filter_hz, pr.sample_period_s)
    np.testing.assert_allclose(mean, ref[:, 0], atol=1e-12)
    np.testing.assert_allclose(vel, ref[:, 1], atol=1e-9)
    np.testing.assert_allclose(acc, ref[:, 2], atol=1e-6)


def test_linear_spring_and_its_inverse_are_k_times_the_deflection():
    k = LINEAR.model.stiffness_nm_per_rad
    d = np.linspace(-2e-3, 2e-3, 41)
    assert_allclose(spring(d, LINEAR), k * d, rtol=1e-15)
    assert_allclose(spring_slope(d, LINEAR), k, rtol=1e-15)
    assert_allclose(deflection(k * d, LINEAR), d, rtol=1e-15)


def test_nonlinear_spring_round_trips_inside_and_beyond_its_valid_range():
    """deflection(spring(d)) = d, also beyond d_max where the spring continues linearly."""
    d_max = PARAMS.model.stiffness_valid_deflection_rad
    d = np.linspace(-2.0 * d_max, 2.0 * d_max, 81)
    assert_allclose(deflection(spring(d, PARAMS), PARAMS), d, rtol=1e-10, atol=1e-15)
    outside = np.abs(d) > d_max
    slope_edge = spring_slope(np.array([d_max]), PARAMS)[0]
    assert_allclose(spring_slope(d[outside], PARAMS), slope_edge, rtol=1e-15)


def test_first_order_lag_step_response_is_closed_form():
    """From rest, a unit step: y_k = 1 - (1 - g T)^(k + 1) (the kernel's Euler step)."""
    g, period = 30.0, 1e-3
    y = first_order_lag(np.ones(200), g, period)
    assert_allclose(y, 1.0 - (1.0 - g * period) ** (np.arange(200) + 1.0), rtol=1e-12)


def test_low_pass_of_a_constant_is_that_constant_at_rest():
    mean, vel, acc = svf_lowpass(np.full(300, 2.5), 25.0, 1e-3)
    assert_allclose(mean, 2.5, rtol=1e-12)
    assert_allclose(vel, 0.0, atol=1e-9)
    assert_allclose(acc, 0.0, atol=1e-6)
