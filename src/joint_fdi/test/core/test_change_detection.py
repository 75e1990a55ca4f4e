"""Change detection (CUSUM, GLR), dynamic thresholds and the momentum observer: closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from joint_fdi.core.change_detection import CAP_FACTOR, ChangeDetector, change_parameters
from joint_fdi.core.detector import FdiCore
from joint_fdi.core.isolation import Isolator
from joint_fdi.core.params import load_fdi_params, replace_model
from joint_fdi.core.recording import from_signals
from joint_fdi.core.signals import (
    CHANGE_BASE_INDEX, CHANGE_BASES, GROUP_NAMES, N_CHANGE, N_KERNEL, N_RES, R_CUSUM0, R_GLR0,
    RESIDUAL_INDEX, availability,
)
from joint_fdi.core.rate import for_period
from joint_fdi.core.thresholds import (
    CHANGE_FLOOR, N_OP, ThresholdError, Thresholds, block_maxima, calibrate_dynamic, change_floor,
    fit_envelope,
)
from joint_fdi.offline.commissioning import CUSUM_MIN_S

FP = load_fdi_params()
B = CHANGE_BASES.index('obs_q')          # a signed base
L = CHANGE_BASES.index('lim_i_sum')      # a magnitude: one-sided
IQ, ISUM = RESIDUAL_INDEX['obs_q'], RESIDUAL_INDEX['lim_i_sum']


def _rows(n: int, z_q: float, z_sum: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    r = np.full((n, N_RES), np.nan)
    thr = np.full((n, N_RES), 2.0)
    r[:, IQ] = 2.0 * z_q
    r[:, ISUM] = 2.0 * z_sum
    return r, thr


def test_cusum_accumulates_the_excess_over_the_drift():
    drift = FP.processing.cusum_drift
    r, thr = _rows(40, 1.0, 1.0)
    ChangeDetector(FP).run(r, thr)
    k = np.arange(1, 41)
    np.testing.assert_allclose(r[:, R_CUSUM0 + B], (1.0 - drift) * k, rtol=1e-12)
    np.testing.assert_allclose(r[:, R_CUSUM0 + L], (1.0 - drift) * k, rtol=1e-12)
    # a negative shift: the two-sided test sees it, the one-sided magnitude test does not
    r, thr = _rows(40, -1.0, -1.0)
    ChangeDetector(FP).run(r, thr)
    np.testing.assert_allclose(r[:, R_CUSUM0 + B], (1.0 - drift) * k, rtol=1e-12)
    assert np.all(r[:, R_CUSUM0 + L] == 0.0)
    # other bases are not evaluated: NaN
    other = [R_CUSUM0 + b for b in range(N_CHANGE) if b not in (B, L)]
    assert np.all(np.isnan(r[:, other]))


def test_glr_is_the_largest_window_mean_shift():
    _, windows, _, _ = change_parameters(FP)
    assert windows[0] == 4 and np.all(windows[1:] == 2 * windows[:-1])
    a = 0.5
    r, thr = _rows(100, a)
    ChangeDetector(FP).run(r, thr)
    for k in (10, 50, 99):
        # sample k has k earlier samples: the longest window that fits is <= k
        w = max(x for x in windows if x <= k)
        assert r[k, R_GLR0 + B] == pytest.approx(a * a * w / 2.0, rel=1e-12)
    # the GLR of a zero-mean alternation stays small
    r, thr = _rows(200, 0.0)
    r[:, IQ] = 2.0 * 0.5 * (-1.0) ** np.arange(200)
    ChangeDetector(FP).run(r, thr)
    assert np.max(r[:, R_GLR0 + B]) <= 0.5 ** 2 / 8 + 1e-12


def test_clip_cap_and_restart():
    clip = FP.processing.change_clip
    drift = FP.processing.cusum_drift
    r, thr = _rows(3, 0.0)
    r[1, IQ] = 2.0 * 1e6                       # one huge sample counts as `clip` thresholds
    ChangeDetector(FP).run(r, thr)
    assert r[1, R_CUSUM0 + B] == pytest.approx(clip - drift)
    # the cap: at most CAP_FACTOR x the CUSUM threshold
    h = np.full(N_CHANGE, 4.0)
    r, thr = _rows(50, 2.0)
    ChangeDetector(FP, cusum_thresholds=h).run(r, thr)
    assert np.max(r[:, R_CUSUM0 + B]) == pytest.approx(CAP_FACTOR * 4.0)
    # a sample not evaluated restarts the tests
    r, thr = _rows(20, 1.0)
    r[10, IQ] = np.nan
    ChangeDetector(FP).run(r, thr)
    assert math.isnan(r[10, R_CUSUM0 + B]) and math.isnan(r[10, R_GLR0 + B])
    assert r[11, R_CUSUM0 + B] == pytest.approx(1.0 - drift)
    assert r[11, R_GLR0 + B] == 0.0           # no window fits yet


def test_step_equals_run():
    rng = np.random.default_rng(3)
    r, thr = _rows(600, 0.0)
    r[:, IQ] = rng.normal(0.3, 1.0, 600)
    r[:, ISUM] = np.abs(rng.normal(0.0, 1.0, 600))
    r[100:120, IQ] = np.nan
    thr[:, IQ] = rng.uniform(0.5, 2.0, 600)
    a = r.copy()
    ChangeDetector(FP).run(a, thr)
    det = ChangeDetector(FP)
    b = r.copy()
    for j in range(600):
        det.step(b[j], thr[j])
    np.testing.assert_array_equal(a, b)


def test_envelope_fit_recovers_a_linear_bound():
    rng = np.random.default_rng(0)
    op = rng.uniform(0.0, 1.0, (400, N_OP))
    peaks = 1.0 + 2.0 * op[:, 1]
    peaks[::7] *= 0.5                          # points under the envelope do not matter
    a, b = fit_envelope(peaks, op)
    assert a == pytest.approx(1.0, rel=1e-6)
    np.testing.assert_allclose(b, [0.0, 2.0, 0.0, 0.0, 0.0], atol=1e-6)
    assert np.all(a + op @ b >= peaks - 1e-12)
    with pytest.raises(ThresholdError):
        fit_envelope(np.empty(0), np.empty((0, N_OP)))


def test_block_maxima_keep_the_operating_point_of_the_peak():
    r = np.array([1.0, -3.0, 2.0, np.nan, np.nan, np.nan, 0.5])
    op = np.arange(7 * N_OP, dtype=float).reshape(7, N_OP)
    p, o = block_maxima(r, op, block=3)
    np.testing.assert_array_equal(p, [3.0])            # the all-NaN block is skipped
    np.testing.assert_array_equal(o, op[[1]])


def _runs(seed: int, n: int = 3000):
    """Synthetic fault-free residuals whose spread grows with op[0]; op 0..1."""
    rng = np.random.default_rng(seed)
    op = np.zeros((n, N_OP))
    op[:, 0] = 0.5 + 0.5 * np.sin(np.arange(n) / 200.0)
    r = np.full((n, N_RES), np.nan)
    r[:, :N_KERNEL] = rng.uniform(-1.0, 1.0, (n, N_KERNEL)) * (0.1 + op[:, [0]])
    return r, op, np.ones(n, bool)


def test_dynamic_calibration_bounds_every_fault_free_sample():
    runs = [_runs(s) for s in range(3)]
    th = calibrate_dynamic(runs, FP, margin=1.5)
    i = RESIDUAL_INDEX['par_none']
    assert th.dynamic and th.dyn_base[i] < 0.5 * th.values[i]     # tighter at rest
    for r, op, used in runs + [_runs(9)]:
        applied = th.applied(used, op)
        assert np.all(applied <= np.where(used[:, None], th.values, th.values_no_trace))
        with np.errstate(invalid='ignore'):
            assert not np.any(np.abs(r[:, :N_KERNEL]) > applied[:, :N_KERNEL])
    # the change thresholds come from the same runs: none of them flags either
    for r, op, used in runs:
        rc = r.copy()
        ChangeDetector(FP, th.values[R_CUSUM0:R_CUSUM0 + N_CHANGE]).run(rc, th.applied(used, op))
        with np.errstate(invalid='ignore'):
            assert not np.any(np.abs(rc[:, N_KERNEL:]) > th.values[N_KERNEL:])
    # YAML round trip, and the thesis's fixed rule
    back = Thresholds.from_yaml(th.to_yaml())
    np.testing.assert_array_equal(back.dyn_base, th.dyn_base)
    np.testing.assert_array_equal(back.dyn_slopes, th.dyn_slopes)
    fixed = th.fixed()
    assert not fixed.dynamic and np.all(np.isinf(fixed.values[N_KERNEL:]))
    with pytest.raises(ThresholdError, match='slopes'):
        Thresholds(values=th.values, dyn_base=th.dyn_base, dyn_slopes=-th.dyn_slopes - 1.0)


def test_momentum_observer_converges_to_a_constant_external_torque():
    fp = replace_model(FP, gravity_mass_length_kgm=0.0, damping_nms_per_rad=0.0,
                       stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0,
                       link_coulomb_friction_nm=0.0, link_viscous_friction_nms_per_rad=0.0)
    m = fp.model
    t = np.arange(3000) * 1e-3
    w0 = math.pi
    q = 0.08 * np.sin(w0 * t)
    ddq = -0.08 * w0 ** 2 * np.sin(w0 * t)
    c = 4.0                                     # M ddq = tau_J + c
    tau_j = m.link_inertia_kgm2 * ddq - c
    theta_m = m.gear_ratio * (q + tau_j / m.stiffness_nm_per_rad)
    rec = from_signals(t, dict(q=q, theta_m=theta_m, tau_j=tau_j))
    out = FdiCore(fp, Thresholds(values=np.full(N_RES, np.inf)), rec.groups).run(
        rec.t, rec.u, rec.valid)
    r = out.residuals[:, RESIDUAL_INDEX['obs_momentum']]
    # a first-order lag of K_O = 50/s: settled to 1e-3 of c after 0.5 s
    np.testing.assert_allclose(r[1500:], c, atol=2e-3 * c)
    # beside the thesis's tau_ext^ (opposite sign convention, needs the second derivative)
    np.testing.assert_allclose(out.residuals[1500:, RESIDUAL_INDEX['obs_tau_ext']], -c,
                               atol=2e-2 * c)
    assert out.op.shape == (3000, N_OP) and np.all(out.op[1000:, 4] <= 1.0)


def test_link_friction_is_part_of_the_balance_and_the_change_residual_is_its_two_means():
    """A link bearing's friction in the model leaves the momentum residual on the external
    torque alone; chg_obs_momentum is its fast minus its slow exponential mean (scipy)."""
    f_c, f_v = 1.2, 0.5
    fp = replace_model(FP, gravity_mass_length_kgm=0.0, damping_nms_per_rad=0.0,
                       stiffness_a2_nm_per_rad3=0.0, stiffness_a3_nm_per_rad5=0.0,
                       link_coulomb_friction_nm=f_c, link_viscous_friction_nms_per_rad=f_v)
    m, pr = fp.model, fp.processing
    t = np.arange(4000) * 1e-3
    w0 = math.pi
    q = 0.08 * np.sin(w0 * t)
    dq = 0.08 * w0 * np.cos(w0 * t)
    ddq = -0.08 * w0 ** 2 * np.sin(w0 * t)
    c = np.where(t >= 2.0, 3.0, 1.0)            # an external torque that steps at 2 s
    # M ddq = tau_J - tau_fl(dq) + c: dq of the signals' own q^ (filtered) is what the FDI
    # sees; with the exact speed here the balance holds to the filter's lag
    tau_j = m.link_inertia_kgm2 * ddq + f_c * np.tanh(dq / pr.rest_speed_rad_s) + f_v * dq - c
    theta_m = m.gear_ratio * (q + tau_j / m.stiffness_nm_per_rad)
    rec = from_signals(t, dict(q=q, theta_m=theta_m, tau_j=tau_j))
    out = FdiCore(fp, Thresholds(values=np.full(N_RES, np.inf)), rec.groups).run(
        rec.t, rec.u, rec.valid)
    r = out.residuals[:, RESIDUAL_INDEX['obs_momentum']]
    settled = (t > 1.0) & (t < 2.0) | (t > 3.0)
    np.testing.assert_allclose(r[settled], c[settled], atol=0.05)
    # the same signals against a model without the friction: off by the friction
    fp0 = replace_model(fp, link_coulomb_friction_nm=0.0, link_viscous_friction_nms_per_rad=0.0)
    r0 = FdiCore(fp0, Thresholds(values=np.full(N_RES, np.inf)), rec.groups).run(
        rec.t, rec.u, rec.valid).residuals[:, RESIDUAL_INDEX['obs_momentum']]
    assert np.nanmax(np.abs(r0[settled] - c[settled])) > 0.8 * f_c
    # chg_obs_momentum: the two exponential means of obs_momentum, from its first sample
    chg = out.residuals[:, RESIDUAL_INDEX['chg_obs_momentum']]
    ok = np.isfinite(r)
    assert np.array_equal(np.isfinite(chg), ok)
    x = r[ok]
    means = []
    for tau in (pr.change_fast_s, pr.change_slow_s):
        a = -math.expm1(-pr.sample_period_s / tau)
        y, _ = lfilter([a], [1.0, a - 1.0], x[1:], zi=[(1.0 - a) * x[0]])
        means.append(np.concatenate([[x[0]], y]))
    np.testing.assert_allclose(chg[ok], means[0] - means[1], atol=1e-9)
    # the step shows whole (2 N m) and fades with the slow time constant; before it, ~0
    k = np.searchsorted(t, 2.0)
    assert abs(chg[k - 1]) < 0.1 and chg[k + 150] > 1.6
    assert abs(chg[-1]) < 2.0 * math.exp(-1.9 / pr.change_slow_s) + 0.1


def test_consequence_of_a_sensor_fault_keeps_its_verdict_for_the_hold_then_names_both():
    """The drive / mechanics pattern after a sensor verdict is its ringing for hold_s; if it
    goes on, it may be the ringing or a new fault: the verdict names the sensor and the new
    pattern's components (the sensor first), never the new pattern alone while it lasts."""
    def flags(*names):
        f = np.zeros(N_RES, bool)
        for n in names:
            f[RESIDUAL_INDEX[n]] = True
        return f
    onset = flags('obs_q', 'par_none', 'par_iso_theta_m', 'par_iso_tau_j')   # the link encoder
    ringing = flags('par_iso_theta_m', 'par_iso_tau_j')                      # mechanics alone
    t = np.array([1.0, 1.2, 1.45, 1.55, 1.7])
    rows = np.vstack([onset, ringing, ringing, ringing, ringing])
    # (every signal: the structure cannot tell the motor side's mechanics from the windings)
    both = 'link_encoder|mechanics|inverter_motor'
    iso = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert iso.run(t, rows) == ['link_encoder'] * 3 + [both] * 2
    iso2 = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    assert [iso2.step(a, b) for a, b in zip(t, rows)] == ['link_encoder'] * 3 + [both] * 2
    # after a pause longer than the hold the new pattern stands alone
    iso3 = Isolator(availability(GROUP_NAMES), hold_s=0.5)
    t3 = np.array([1.0, 1.2, 2.0])
    assert iso3.run(t3, np.vstack([onset, ringing, ringing]))[-1] == 'mechanics|inverter_motor'


def test_the_tolerance_term_is_a_dead_zone_of_the_change_tests():
    """``z = sign(r) max(0, |r| - tol) / thr``: a bias within the tolerance never accumulates."""
    n = 400
    i = CHANGE_BASE_INDEX[0]
    thr = np.ones((n, N_RES))
    tol = np.zeros((n, N_RES))
    tol[:, i] = 2.0
    r = np.full((n, N_RES), np.nan)
    r[:, i] = -0.9 * 2.0                      # a persistent bias inside the tolerance
    det = ChangeDetector(FP)
    inside = r.copy()
    det.run(inside, thr, tol)
    assert np.all(inside[:, R_CUSUM0] == 0.0) and np.all(inside[:, R_GLR0] == 0.0)
    det.reset()
    bare = r.copy()
    det.run(bare, thr)                        # without the term: it accumulates
    assert bare[-1, R_CUSUM0] > 100.0
    det.reset()
    beyond = r.copy()
    beyond[:, i] = -(2.0 + 0.5)               # 0.5 thresholds beyond the tolerance
    det.run(beyond, thr, tol)
    drift = FP.processing.cusum_drift
    np.testing.assert_allclose(beyond[:, R_CUSUM0], (0.5 - drift) * np.arange(1, n + 1))
    # the live path agrees
    det.reset()
    row = r[0].copy()
    row[i] = -2.5
    for k in range(n):
        x = row.copy()
        det.step(x, thr[k], tol[k])
        assert x[R_CUSUM0] == beyond[k, R_CUSUM0]


@pytest.mark.parametrize('fast, slow', [(1.0, 1.0), (0.5, 0.1)])
def test_change_residual_time_constants_must_be_ordered(fast, slow):
    from joint_fdi.core.params import FdiParameterError, fdi_params_from_mapping
    from joint_msgs_py.typed_params import to_dict
    d = to_dict(FP)
    d['processing'].update(change_fast_s=fast, change_slow_s=slow)
    with pytest.raises(FdiParameterError, match='change_slow_s .* must be longer'):
        fdi_params_from_mapping(d)


def test_the_change_floors_are_durations():
    drift = FP.processing.cusum_drift
    cusum = np.zeros(N_RES, dtype=bool)
    cusum[R_CUSUM0:R_CUSUM0 + N_CHANGE] = True
    # the calibration's floors: CHANGE_FLOOR at 1 kHz and slower, growing with faster rates
    np.testing.assert_array_equal(change_floor(FP), CHANGE_FLOOR)
    np.testing.assert_array_equal(change_floor(for_period(FP, 1e-2).params), CHANGE_FLOOR)
    np.testing.assert_allclose(change_floor(for_period(FP, 2e-4).params), 5.0 * CHANGE_FLOOR,
                               rtol=1e-12)
    # a commissioning's CUSUMs: at least CUSUM_MIN_S of the base residual at its threshold
    for period in (1e-3, 2e-4, 1e-2):
        p = for_period(FP, period).params
        f = change_floor(p, CUSUM_MIN_S)
        want = max(2.0 * max(1.0, 1e-3 / period), (1.0 - drift) * CUSUM_MIN_S / period)
        np.testing.assert_allclose(f[cusum], want, rtol=1e-12)
        np.testing.assert_array_equal(f[~cusum], change_floor(p)[~cusum])
    # at 1 kHz: a residual at 0.8 of its threshold for 20 ms stays below the commissioned
    # floor, the same level held for 50 ms crosses it (the CUSUM tests persistent changes)
    floor = change_floor(FP, CUSUM_MIN_S)[R_CUSUM0 + B]
    assert floor == pytest.approx(15.0)
    for n_on, crosses in ((20, False), (50, True)):
        r, thr = _rows(120, 0.0)
        r[10:10 + n_on, IQ] = 0.8 * thr[10:10 + n_on, IQ]
        ChangeDetector(FP, np.full(N_CHANGE, floor)).run(r, thr)
        assert (np.nanmax(r[:, R_CUSUM0 + B]) > floor) == crosses
