"""The least-squares regressions of the model identification (:mod:`.model_identification`).

:func:`filtered_run` low-passes a fault-free window without phase and differentiates it;
:func:`spring_regression`, :func:`motor_regression` and :func:`link_regression` fit the three
equations of the model identification's docstring to it with :func:`least_squares`, and
:func:`combined_damping` merges the two estimates of ``d`` by inverse-variance weighting.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, sosfiltfilt

Z95 = 1.959963984540054
#: the residual autocorrelation below which its correlation length ends
CORR_END = 0.05
#: fewest samples a regression needs beyond its parameter count
MIN_EXTRA_SAMPLES = 10
#: largest condition number of the column-scaled regressors
MAX_CONDITION = 1e12
#: fewest samples away from gaps and ends the regressions need
MIN_USABLE_SAMPLES = 100
SPRING_EQUATION = 'theta_m = N q + (N/K) tau_J + c'
MOTOR_EQUATION = ('tau_J/N = k_m i_q - B_m ddtheta_m - d Dr/N - F_c sign(dtheta_m) '
                  '- F_v dtheta_m')
LINK_EQUATION = 'tau_J = M ddq + m g l_c sin(q + offset) + F_c sign(dq) + F_v dq - d Dr'


class ModelIdentificationError(ValueError):
    """A recording cannot be identified from (missing signals, too short, no excitation)."""


@dataclass(frozen=True)
class Estimate:
    """One identified parameter: value, standard error (SI units of ``unit``), 95 % interval."""

    name: str
    unit: str
    value: float
    std_error: float
    regression: str
    #: FDI model field it is written to ('' = nuisance, reported only)
    model_field: str = ''
    identifiable: bool = True
    note: str = ''

    @property
    def ci95(self) -> tuple[float, float]:
        """95 % interval ``value -+ 1.96 std_error``."""
        return (self.value - Z95 * self.std_error, self.value + Z95 * self.std_error)

    @property
    def rel_std_error(self) -> float:
        """Standard error relative to ``|value|`` (inf for a zero value)."""
        return self.std_error / abs(self.value) if self.value != 0.0 else math.inf


@dataclass(frozen=True)
class Regression:
    """Figures of one least-squares regression."""

    name: str
    equation: str
    n_samples: int
    r2: float
    residual_rms: float
    #: sqrt(n / n_eff) applied to the textbook standard errors
    se_inflation: float
    condition: float
    #: samples until the residual autocorrelation drops below 0.05 (model error shows here)
    residual_corr_samples: int = 0


@dataclass(frozen=True)
class FilteredRun:
    """The zero-phase filtered window: q, theta_m (rad), tau_j (N m), i_q (A), derivatives.

    ``dq``, ``dtheta_m`` (rad/s) and ``ddq``, ``ddtheta_m`` (rad/s^2) are central differences
    of the filtered positions, or the filtered logged velocity where the log has one that
    agrees with them (:func:`logged_derivative`); ``use`` marks the samples away from gaps and
    the ends, which alone enter the regressions; ``n_per_eff`` is ``n / n_eff = f_s / (2 f_c)``.
    """

    q: NDArray[np.float64]
    theta_m: NDArray[np.float64]
    tau_j: NDArray[np.float64]
    i_q: NDArray[np.float64]
    dq: NDArray[np.float64]
    ddq: NDArray[np.float64]
    dtheta_m: NDArray[np.float64]
    ddtheta_m: NDArray[np.float64]
    use: NDArray[np.bool_]
    n_per_eff: float
    #: per velocity (``dq``, ``dtheta_m``): where it came from (:func:`logged_derivative`)
    velocity_notes: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- least squares
def residual_correlation_length(res: NDArray[np.float64]) -> int:
    """Lags (samples) before the autocorrelation of ``res`` first drops below ``CORR_END``.

    Searched up to a quarter of the samples; 0 for a constant residual.
    """
    r = res - res.mean()
    var = float(r @ r)
    corr_len = 0
    if var > 0.0:
        for k in range(1, res.shape[0] // 4):
            if float(r[:-k] @ r[k:]) / var < CORR_END:
                break
            corr_len = k
    return corr_len


def _scaled_regressors(psi: NDArray[np.float64], name: str
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """``psi`` with unit-norm columns, the column norms and the condition number; or raise."""
    n, p = psi.shape
    if n <= p + MIN_EXTRA_SAMPLES:
        raise ModelIdentificationError(f'{name} regression: only {n} usable samples for {p} '
                                       'parameters (too short or no excitation)')
    scale = np.sqrt(np.sum(psi * psi, axis=0))
    if np.any(scale == 0.0):
        j = int(np.flatnonzero(scale == 0.0)[0])
        raise ModelIdentificationError(f'{name} regression: regressor {j} is identically zero '
                                       '(no excitation)')
    ps = psi / scale
    sv = np.linalg.svd(ps, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    if not math.isfinite(cond) or cond > MAX_CONDITION:
        raise ModelIdentificationError(f'{name} regression is singular (condition {cond:.3g}): '
                                       'the recording does not excite it')
    return ps, scale, cond


def least_squares(psi: NDArray[np.float64], y: NDArray[np.float64], name: str, equation: str,
                  n_per_eff: float) -> tuple[NDArray, NDArray, Regression]:
    """Least squares ``y ~ psi theta``: (theta, covariance (inflated), Regression).

    The covariance is ``sigma^2 (Psi^T Psi)^-1`` with the residual variance ``sigma^2``,
    inflated by ``max(1, n_per_eff)`` (the effective sample size of filtered noise).

    Raises
    ------
    ModelIdentificationError
        Too few samples, a regressor that is identically zero, or a singular regression.
    """
    n, p = psi.shape
    ps, scale, cond = _scaled_regressors(psi, name)
    theta_s, *_ = np.linalg.lstsq(ps, y, rcond=None)
    res = y - ps @ theta_s
    rss = float(res @ res)
    sigma2 = rss / (n - p)
    # effective sample size: the filtered noise is correlated over ~1 / (2 f_c), so
    # n / n_eff = fs / (2 f_c); the residual's own correlation length is reported alongside
    infl2 = max(1.0, float(n_per_eff))
    cov_s = sigma2 * infl2 * np.linalg.inv(ps.T @ ps)
    yc = y - y.mean()
    sst = float(yc @ yc)
    r2 = 1.0 - rss / sst if sst > 0.0 else float('nan')
    return theta_s / scale, cov_s / np.outer(scale, scale), Regression(
        name, equation, n, r2, math.sqrt(rss / n), math.sqrt(infl2), cond,
        residual_correlation_length(res))


# ----------------------------------------------------------------------------- signals
def iq_from_line_currents(i1: NDArray[np.float64], i2: NDArray[np.float64],
                          i3: NDArray[np.float64], theta_e: NDArray[np.float64]
                          ) -> NDArray[np.float64]:
    """i_q (A) of line currents (A) at electrical angle theta_e (rad); as kernel.dq_current."""
    x0, x1, x2 = (i1 - i2) / 3.0, (i2 - i3) / 3.0, (i3 - i1) / 3.0
    s = np.sin(theta_e)
    c = np.cos(theta_e)
    s3 = math.sqrt(3.0) / 2.0
    return (x0 * s + x1 * (-0.5 * s - s3 * c) + x2 * (-0.5 * s + s3 * c)) * (2.0 / 3.0)


def _filled(x: NDArray[np.float64], ok: NDArray[np.bool_]) -> NDArray[np.float64]:
    """``x`` with the samples not ``ok`` linearly interpolated (for filtering only)."""
    if ok.all():
        return x
    idx = np.arange(x.shape[0])
    return np.interp(idx, idx[ok], x[ok])


#: a logged velocity agrees with the derivative of its position when, on the samples used,
#: ``d(pos)/dt = a v + b dv/dt`` gives a gain ``a`` within VELOCITY_GAIN_TOL of 1, a time shift
#: ``b / a`` within VELOCITY_MAX_SHIFT_SAMPLES sample periods and R^2 >= VELOCITY_MIN_R2
VELOCITY_GAIN_TOL = 0.05
VELOCITY_MAX_SHIFT_SAMPLES = 1.0
VELOCITY_MIN_R2 = 0.99
#: share of the usable samples a logged velocity must cover to be checked or used
VELOCITY_MIN_COVER = 0.99


_USED = 'logged {name} used'


def velocity_used(name: str, note: str) -> bool:
    """Whether :func:`logged_derivative`'s ``note`` says the logged ``name`` was used."""
    return note.startswith(_USED.format(name=name) + ' (')


def logged_derivative(pos_f: NDArray[np.float64], vel: NDArray[np.float64] | None,
                      ok: NDArray[np.bool_], use: NDArray[np.bool_], sos, padlen: int | None,
                      period_s: float, name: str, use_logged: bool = False
                      ) -> tuple[NDArray, NDArray, str]:
    """``(velocity, acceleration, note)`` of the filtered position ``pos_f``.

    A logged velocity ``vel`` (SI, NaN where not logged; None: none) is filtered like the
    positions and checked against the central difference of ``pos_f``: gain, time shift and
    R^2 (a gain far from 1 is a unit error, a shift a velocity filter's lag or a skewed
    stamp).  With ``use_logged`` (the mapping's ``velocity_use: identification``) it replaces
    the difference where it agrees; otherwise, or where it does not agree, the difference is
    used.  ``note`` says which and why ('' when nothing was logged).
    """
    d = np.gradient(pos_f, period_s)
    derivative = (d, np.gradient(d, period_s))
    if vel is None or not np.isfinite(vel).any():
        return *derivative, ''
    fin = ok & np.isfinite(vel)
    cover = np.count_nonzero(fin & use) / max(1, np.count_nonzero(use))
    if cover < VELOCITY_MIN_COVER:
        return *derivative, f'logged {name} not checked: it covers {cover:.1%} of the samples'
    y = d[use]
    sst = float(np.sum((y - y.mean()) ** 2))
    if y.size < 8 or sst == 0.0:
        return *derivative, (f'logged {name} not checked: the position does not move, '
                             'nothing to check it against')
    kw = {} if padlen is None else {'padlen': padlen}
    v = sosfiltfilt(sos, _filled(vel, fin), **kw)
    dv = np.gradient(v, period_s)
    a_mat = np.column_stack([v[use], dv[use]])
    (a, b), *_ = np.linalg.lstsq(a_mat, y, rcond=None)
    res = y - a_mat @ np.array([a, b])
    r2 = 1.0 - float(res @ res) / sst
    shift = b / a if a != 0.0 else math.inf
    fig = f'gain {a:.4g}, shift {1e3 * shift:.3g} ms, R^2 {r2:.4f} against d/dt of the position'
    if r2 < VELOCITY_MIN_R2:
        why = 'does not agree: it does not follow the position'
    elif abs(a - 1.0) > VELOCITY_GAIN_TOL:
        why = 'does not agree: check its unit and scale'
    elif abs(shift) > VELOCITY_MAX_SHIFT_SAMPLES * period_s:
        why = 'does not agree: it lags or leads the position by more than a sample'
    elif use_logged:
        return v, dv, f'{_USED.format(name=name)} ({fig})'
    else:
        why = 'agrees; the regressions use the derivative (velocity_use: check)'
    return *derivative, f'logged {name} {why} ({fig})'


def filtered_run(q: NDArray[np.float64], theta_m: NDArray[np.float64],
                 tau_j: NDArray[np.float64], i_q: NDArray[np.float64], ok: NDArray[np.bool_],
                 cutoff_hz: float, period_s: float,
                 velocity: NDArray[np.float64] | None = None,
                 use_logged: bool = False) -> FilteredRun:
    """Zero-phase 2nd-order Butterworth low-pass (``cutoff_hz``) of the window, differentiated.

    Samples not ``ok`` are interpolated for the filter only; they and the samples within the
    filter's margin ``ceil(3 / (f_c T))`` of them or of the ends are left out of ``use``.
    ``velocity``: logged ``(dq, dtheta_m)`` (n, 2), NaN where not logged; ``use_logged``:
    they replace the derivatives where they agree (:func:`logged_derivative`).
    """
    sos = butter(2, cutoff_hz, fs=1.0 / period_s, output='sos')
    pad = math.ceil(3.0 / (cutoff_hz * period_s))
    use = ok.copy()
    for b in np.flatnonzero(~ok):
        use[max(0, b - pad):b + pad + 1] = False
    use[:pad] = False
    use[-pad:] = False
    if np.count_nonzero(use) < MIN_USABLE_SAMPLES:
        raise ModelIdentificationError(f'recording too short: only {np.count_nonzero(use)} '
                                       f'samples remain away from gaps and ends ({pad} samples '
                                       'filter margin); for short logs of a real joint, or '
                                       'several files, use fdi_commission')
    fq, fthm, ftj, fiq = (sosfiltfilt(sos, _filled(v, ok)) for v in (q, theta_m, tau_j, i_q))
    (dq, ddq, nq), (dthm, ddthm, nth) = (
        logged_derivative(p, None if velocity is None else velocity[:, j], ok, use, sos, None,
                          period_s, name, use_logged)
        for j, (p, name) in enumerate(((fq, 'dq'), (fthm, 'dtheta_m'))))
    return FilteredRun(fq, fthm, ftj, fiq, dq, ddq, dthm, ddthm, use,
                       1.0 / (2.0 * cutoff_hz * period_s),
                       {k: v for k, v in (('dq', nq), ('dtheta_m', nth)) if v})


def deflection_rate(run: FilteredRun, gear_ratio: float) -> NDArray[np.float64]:
    """``Dr = dtheta_m / N - dq`` (rad/s), the rate of the spring's deflection."""
    return run.dtheta_m / gear_ratio - run.dq


# ----------------------------------------------------------------------------- the regressions
def _stiffness(n_hat: float, c_hat: float, cov: NDArray[np.float64]) -> tuple[float, float]:
    """K = N / c and its standard error (delta method); infinite for ``c <= 0``."""
    if c_hat <= 0.0:
        return math.inf, math.inf
    jac = np.array([1.0 / c_hat, -n_hat / c_hat ** 2])
    return n_hat / c_hat, float(math.sqrt(max(0.0, jac @ cov[:2, :2] @ jac)))


def spring_regression(run: FilteredRun) -> tuple[dict[str, Estimate], Regression]:
    """Spring and gear: ``theta_m = N q + c tau_J + theta_m0``, K = N / c."""
    m = run.use
    psi = np.column_stack([run.q[m], run.tau_j[m], np.ones(np.count_nonzero(m))])
    th, cov, reg = least_squares(psi, run.theta_m[m], 'spring', SPRING_EQUATION, run.n_per_eff)
    k_hat, k_se = _stiffness(th[0], th[1], cov)
    est = {'N': Estimate('N', '-', float(th[0]), float(math.sqrt(cov[0, 0])), 'spring',
                         'gear_ratio'),
           'K': Estimate('K', 'N m/rad', float(k_hat), k_se, 'spring', 'stiffness_nm_per_rad',
                         note='secant (linear) stiffness over the run'),
           'theta_m0': Estimate('theta_m0', 'rad', float(th[2]), float(math.sqrt(cov[2, 2])),
                                'spring')}
    return est, reg


def motor_regression(run: FilteredRun, gear_ratio: float, min_speed_rad_s: float
                     ) -> tuple[dict[str, Estimate], Regression, tuple[float, float]]:
    """Motor side (N known): estimates k_m, B_m, friction; and the damping d with its s.e.

    ``tau_J/N = k_m i_q - B_m ddtheta_m - d Dr/N - F_c sign(dtheta_m) - F_v dtheta_m`` over
    the samples with ``|dtheta_m| > min_speed_rad_s``.
    """
    dr = deflection_rate(run, gear_ratio)
    mm = run.use & (np.abs(run.dtheta_m) > min_speed_rad_s)
    psi = np.column_stack([run.i_q[mm], -run.ddtheta_m[mm], -dr[mm] / gear_ratio,
                           -np.sign(run.dtheta_m[mm]), -run.dtheta_m[mm]])
    th, cov, reg = least_squares(psi, run.tau_j[mm] / gear_ratio, 'motor', MOTOR_EQUATION,
                                 run.n_per_eff)
    se = np.sqrt(np.diag(cov))
    est = {'k_m': Estimate('k_m', 'N m/A', float(th[0]), float(se[0]), 'motor',
                           'torque_constant_nm_per_a', note='per A of i_q'),
           'B_m': Estimate('B_m', 'kg m^2', float(th[1]), float(se[1]), 'motor',
                           'motor_inertia_kgm2'),
           'F_c,m': Estimate('F_c,m', 'N m', float(th[3]), float(se[3]), 'motor'),
           'F_v,m': Estimate('F_v,m', 'N m s/rad', float(th[4]), float(se[4]), 'motor')}
    return est, reg, (float(th[2]), float(se[2]))


def link_regression(run: FilteredRun, gear_ratio: float, offset_rad: float,
                    min_speed_rad_s: float
                    ) -> tuple[dict[str, Estimate], Regression, tuple[float, float]]:
    """Link side: estimates M, m g l_c, friction; and the damping d with its s.e.

    ``tau_J = M ddq + m g l_c sin(q + offset) + F_c sign(dq) + F_v dq - d Dr`` over the
    samples with ``|dq| > min_speed_rad_s``.
    """
    dr = deflection_rate(run, gear_ratio)
    ml = run.use & (np.abs(run.dq) > min_speed_rad_s)
    psi = np.column_stack([run.ddq[ml], np.sin(run.q[ml] + offset_rad), np.sign(run.dq[ml]),
                           run.dq[ml], -dr[ml]])
    th, cov, reg = least_squares(psi, run.tau_j[ml], 'link', LINK_EQUATION, run.n_per_eff)
    se = np.sqrt(np.diag(cov))
    est = {'M': Estimate('M', 'kg m^2', float(th[0]), float(se[0]), 'link',
                         'link_inertia_kgm2'),
           'm g l_c': Estimate('m g l_c', 'N m', float(th[1]), float(se[1]), 'link',
                               'gravity_mass_length_kgm',
                               note=f'gravity offset {offset_rad} rad taken from the base '
                                    'parameters'),
           'F_c,l': Estimate('F_c,l', 'N m', float(th[2]), float(se[2]), 'link',
                             'link_coulomb_friction_nm'),
           'F_v,l': Estimate('F_v,l', 'N m s/rad', float(th[3]), float(se[3]), 'link',
                             'link_viscous_friction_nms_per_rad')}
    return est, reg, (float(th[4]), float(se[4]))


def combined_damping(motor: tuple[float, float], link: tuple[float, float]) -> Estimate:
    """``d`` (N m s/rad) of its motor- and link-side ``(value, std_error)``, inverse-variance."""
    (d_m, d_m_se), (d_l, d_l_se) = motor, link
    w_m, w_l = 1.0 / d_m_se ** 2, 1.0 / d_l_se ** 2
    d_hat = (w_m * d_m + w_l * d_l) / (w_m + w_l)
    return Estimate('d', 'N m s/rad', d_hat, math.sqrt(1.0 / (w_m + w_l)), 'both',
                    'damping_nms_per_rad',
                    note=f'motor {d_m:.4g} +- {d_m_se:.3g}, link {d_l:.4g} +- {d_l_se:.3g}')
