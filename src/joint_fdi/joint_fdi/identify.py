"""Offline identification of the FDI model parameters (thesis Table 6.1) from a fault-free run.

Three linear least-squares regressions on zero-phase filtered signals (offline, so the filter
may be non-causal; derivatives of the filtered positions by central differences):

* spring / gear:  ``theta_m = N q + (N/K) tau_J + c``                     -> N, K
* motor side:     ``tau_J/N = k_m i_q - B_m ddtheta_m - d (dtheta_m/N - dq)/N
  - F_c sign(dtheta_m) - F_v dtheta_m``  (samples with ``|dtheta_m| > min_motor_speed``)
                                                                          -> k_m, B_m, d
  ``tau_J/N`` has the known coefficient 1 once N is known, which fixes the torque scale.
* link side:      ``tau_J = M ddq + m g l_c sin(q + offset) + F_cl sign(dq) + F_vl dq
  - d (dtheta_m/N - dq)``  (samples with ``|dq| > min_link_speed``)     -> M, m g l_c, d

``d`` appears in both equations; its two estimates are combined by inverse-variance weighting.
Coulomb and viscous friction terms are nuisance parameters: estimated and reported, not written.
The spring is identified as *linear* (the thesis' K, a secant stiffness over the run's
deflections); :meth:`Identification.to_params` therefore sets the cubic and quintic terms to 0.

``L_f`` (friction observer gain, eq. 6.2) is an observer gain, not a physical parameter: the
observer ``tau_f^ = L_f (int(...) - B_m dtheta_m)`` is a first-order filter of the true friction
torque with bandwidth ``L_f`` rad/s, independent of B_m.  It is *proposed* so that this
bandwidth is ``friction_bandwidth_fraction`` (default 1/3) of the model filter's cut-off
``processing.model_filter_hz``: ``L_f = 2 pi fraction f_model``.

Standard errors are ``sqrt(sigma^2 diag((Psi^T Psi)^-1))`` with the residual variance
``sigma^2``.  The residuals of filtered signals are coloured, which makes this textbook figure
optimistic; it is inflated by ``sqrt(n / n_eff)`` with the effective sample size of the filtered
noise, ``n / n_eff = f_s / (2 f_c)`` (samples per correlation length ``1 / (2 f_c)`` of noise
through a low-pass of cut-off ``f_c``).  That correction covers the filter's colouring only, not
model errors (spring hysteresis, LuGre presliding friction, quantization during dwells), which
correlate the residuals over much longer times; the report shows that correlation length
("res.corr", samples until the autocorrelation drops below 0.05), and the intervals should be
read as indicative.
A parameter whose relative standard error exceeds ``max_rel_se`` (or which is not significantly
positive) is flagged *not identifiable* with a warning; it is still reported, with its
uncertainty, and :meth:`Identification.to_params` keeps the base value for it.
"""
from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from joint_msgs_py.typed_params import to_dict
from numpy.typing import NDArray
from scipy.signal import butter, sosfiltfilt

from joint_fdi.params import (
    FdiParameterError,
    FdiParams,
    dump_fdi_params,
    fdi_params_from_mapping,
    load_fdi_params,
)
from joint_fdi.recording import Recording

Z95 = 1.959963984540054
CURRENT_CHOICES = ('auto', 'line', 'iq')


class IdentificationError(ValueError):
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


@dataclass
class Identification:
    """Result of :func:`identify`: estimates by name, regressions, L_f proposal, warnings."""

    estimates: dict
    regressions: dict
    friction_gain_per_s: float
    friction_gain_note: str
    current_source: str
    t_start_s: float
    t_end_s: float
    warnings: list = field(default_factory=list)

    def __getitem__(self, name: str) -> Estimate:
        """The estimate called ``name`` (e.g. ``'K'``)."""
        return self.estimates[name]

    def report(self) -> str:
        """A plain-text table of every estimate, the regressions and the warnings."""
        lines = [(f'identification over t = {self.t_start_s:.3f} .. {self.t_end_s:.3f} s, '
                  f'current: {self.current_source}'),
                 (f'{"parameter":<10} {"value":>13} {"std.err":>11} {"95 % interval":>27} '
                  f'{"rel.se":>8}  {"unit":<10} {"regr.":<7} status')]
        for e in self.estimates.values():
            lo, hi = e.ci95
            status = ('ok' if e.identifiable else 'NOT IDENTIFIABLE') + (
                '' if e.model_field else ' (nuisance)')
            lines.append(f'{e.name:<10} {e.value:>13.6g} {e.std_error:>11.3g} '
                         f'[{lo:>11.5g}, {hi:>11.5g}] {e.rel_std_error:>8.2%}  {e.unit:<10} '
                         f'{e.regression:<7} {status}')
        lines.append(f'{"L_f":<10} {self.friction_gain_per_s:>13.6g} {"-":>11} {"":>27} '
                     f'{"":>8}  {"1/s":<10} {"-":<7} proposed: {self.friction_gain_note}')
        lines.append('')
        lines.append(f'{"regression":<8} {"samples":>8} {"R^2":>9} {"resid.rms":>11} '
                     f'{"se x":>6} {"cond":>9} {"res.corr":>8}  equation')
        for r in self.regressions.values():
            lines.append(f'{r.name:<8} {r.n_samples:>8d} {r.r2:>9.6f} {r.residual_rms:>11.4g} '
                         f'{r.se_inflation:>6.2f} {r.condition:>9.3g} '
                         f'{r.residual_corr_samples:>8d}  {r.equation}')
        if self.warnings:
            lines.append('')
            lines.extend(f'WARNING: {w}' for w in self.warnings)
        return '\n'.join(lines)

    def to_params(self, base: FdiParams, set_friction_gain: bool = False) -> FdiParams:
        """``base`` with the identified model fields written in (everything else kept).

        Parameters not identifiable keep their ``base`` value.  The spring is written as linear
        (``stiffness_a2/a3 = 0``).  ``set_friction_gain`` also writes the proposed L_f
        (``processing.friction_gain_per_s``).
        """
        d = to_dict(base)
        model = d['model']
        for e in self.estimates.values():
            if not e.model_field or not e.identifiable:
                continue
            if e.model_field == 'gravity_mass_length_kgm':
                g = base.model.gravity_m_s2 if base.model.gravity_m_s2 > 0.0 else 9.81
                model['gravity_m_s2'] = g
                model[e.model_field] = e.value / g
            else:
                model[e.model_field] = e.value
        if self['K'].identifiable:
            model['stiffness_a2_nm_per_rad3'] = 0.0
            model['stiffness_a3_nm_per_rad5'] = 0.0
        if set_friction_gain:
            d['processing']['friction_gain_per_s'] = self.friction_gain_per_s
        try:
            return fdi_params_from_mapping(d, '<identified>')
        except FdiParameterError as err:
            raise IdentificationError(f'identified parameters are not valid: {err}') from err


# ----------------------------------------------------------------------------- helpers
def iq_from_line_currents(i1: NDArray[np.float64], i2: NDArray[np.float64],
                          i3: NDArray[np.float64], theta_e: NDArray[np.float64]
                          ) -> NDArray[np.float64]:
    """i_q (A) of line currents (A) at electrical angle theta_e (rad); as kernel.dq_current."""
    x0, x1, x2 = (i1 - i2) / 3.0, (i2 - i3) / 3.0, (i3 - i1) / 3.0
    s = np.sin(theta_e)
    c = np.cos(theta_e)
    s3 = math.sqrt(3.0) / 2.0
    return (x0 * s + x1 * (-0.5 * s - s3 * c) + x2 * (-0.5 * s + s3 * c)) * (2.0 / 3.0)


def _ls(psi: NDArray[np.float64], y: NDArray[np.float64], name: str, equation: str,
        n_per_eff: float) -> tuple[NDArray, NDArray, Regression]:
    """Least squares ``y ~ psi theta``: (theta, covariance (inflated), Regression)."""
    n, p = psi.shape
    if n <= p + 10:
        raise IdentificationError(f'{name} regression: only {n} usable samples for {p} '
                                  'parameters (too short or no excitation)')
    scale = np.sqrt(np.sum(psi * psi, axis=0))
    if np.any(scale == 0.0):
        j = int(np.flatnonzero(scale == 0.0)[0])
        raise IdentificationError(f'{name} regression: regressor {j} is identically zero '
                                  '(no excitation)')
    ps = psi / scale
    sv = np.linalg.svd(ps, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    if not math.isfinite(cond) or cond > 1e12:
        raise IdentificationError(f'{name} regression is singular (condition {cond:.3g}): '
                                  'the recording does not excite it')
    theta_s, *_ = np.linalg.lstsq(ps, y, rcond=None)
    res = y - ps @ theta_s
    dof = n - p
    sigma2 = float(res @ res) / dof
    # effective sample size: the filtered noise is correlated over ~1 / (2 f_c), so
    # n / n_eff = fs / (2 f_c); the residual's own correlation length is reported alongside
    infl2 = max(1.0, float(n_per_eff))
    r = res - res.mean()
    var = float(r @ r)
    corr_len = 0
    if var > 0.0:
        for k in range(1, n // 4):
            if float(r[:-k] @ r[k:]) / var < 0.05:
                break
            corr_len = k
    inv = np.linalg.inv(ps.T @ ps)
    cov_s = sigma2 * infl2 * inv
    theta = theta_s / scale
    cov = cov_s / np.outer(scale, scale)
    yc = y - y.mean()
    sst = float(yc @ yc)
    r2 = 1.0 - float(res @ res) / sst if sst > 0.0 else float('nan')
    return theta, cov, Regression(name, equation, n, r2, math.sqrt(float(res @ res) / n),
                                  math.sqrt(infl2), cond, corr_len)


def _filled(x: NDArray[np.float64], ok: NDArray[np.bool_]) -> NDArray[np.float64]:
    """``x`` with the samples not ``ok`` linearly interpolated (for filtering only)."""
    if ok.all():
        return x
    idx = np.arange(x.shape[0])
    return np.interp(idx, idx[ok], x[ok])


# ----------------------------------------------------------------------------- identify
def identify(rec: Recording, params: FdiParams | None = None, current: str = 'auto', *,
             start_s: float | None = None, end_s: float | None = None,
             cutoff_hz: float | None = None, min_motor_speed_rad_s: float = 2.0,
             min_link_speed_rad_s: float = 0.02, max_rel_se: float = 0.25,
             friction_bandwidth_fraction: float = 1.0 / 3.0,
             min_duration_s: float = 1.0, min_excitation_rad: float = 0.01) -> Identification:
    """Identify N, K, B_m, M, d, k_m and m g l_c of a fault-free recording.

    Parameters
    ----------
    rec : Recording
        Needs q (rad), theta_m (rad), tau_j (N m) and a torque current: line currents i1..i3
        (A, with theta_m giving theta_e = p theta_m) or the DSP's i_q (A).
    params : FdiParams, optional
        Base parameters (default: the shipped file): pole pairs, gravity offset, the model
        filter cut-off and, for ``current='auto'``, nothing else.
    current : {'auto', 'line', 'iq'}
        Torque current source; 'auto' uses the line currents when present, else i_q.
    start_s, end_s : float, optional
        Time window (s) of the recording used.
    cutoff_hz : float, optional
        Cut-off (Hz) of the zero-phase low-pass (default ``processing.model_filter_hz``).
    min_motor_speed_rad_s, min_link_speed_rad_s : float
        Only samples moving faster than this (rad/s) enter the motor / link regression, where
        Coulomb friction is ``F_c sign(v)``; slower ones are in presliding friction.
    max_rel_se : float
        Relative standard error above which a parameter is flagged not identifiable.
    friction_bandwidth_fraction : float
        L_f is proposed as ``2 pi fraction model_filter_hz`` (1/s).
    min_duration_s : float
        Shortest usable recording (s).
    min_excitation_rad : float
        Smallest peak-to-peak link motion q (rad) accepted as excitation.

    Returns
    -------
    Identification

    Raises
    ------
    IdentificationError
        Missing signals, too short a recording, no excitation or a singular regression.
    """
    if current not in CURRENT_CHOICES:
        raise IdentificationError(f'current must be one of {CURRENT_CHOICES}, got {current!r}')
    params = params if params is not None else load_fdi_params()
    for grp, sig in (('link_encoder', 'q'), ('motor_encoder', 'theta_m'),
                     ('joint_torque', 'tau_j')):
        if grp not in rec.groups:
            raise IdentificationError(f'recording lacks {sig} (signal group {grp}); identify '
                                      'needs q, theta_m, tau_j and a torque current')
    has_line, has_iq = 'line_currents' in rec.groups, 'i_q' in rec.groups
    use = {'auto': 'line' if has_line else 'iq', 'line': 'line', 'iq': 'iq'}[current]
    if use == 'line' and not has_line:
        raise IdentificationError('recording lacks the line currents i1, i2, i3 (current=line)')
    if use == 'iq' and not has_iq:
        raise IdentificationError('recording lacks a torque current: neither i1, i2, i3 nor '
                                  'i_q is present')
    t = rec.t
    win = np.ones(rec.n, dtype=bool)
    if start_s is not None:
        win &= t >= start_s
    if end_s is not None:
        win &= t <= end_s
    if np.count_nonzero(win) < 2:
        raise IdentificationError(f'recording too short: {np.count_nonzero(win)} samples in '
                                  f'the window {start_s} .. {end_s} s')
    i0, i1_ = int(np.flatnonzero(win)[0]), int(np.flatnonzero(win)[-1]) + 1
    t = t[i0:i1_]
    q, thm, tj = (rec.signal(s)[i0:i1_] for s in ('q', 'theta_m', 'tau_j'))
    if use == 'line':
        i_q = iq_from_line_currents(*(rec.signal(s)[i0:i1_] for s in ('i1', 'i2', 'i3')),
                                    params.model.pole_pairs * thm)
        src = f'line currents (i_q at theta_e = {params.model.pole_pairs} theta_m)'
    else:
        i_q = rec.signal('i_q')[i0:i1_]
        src = "drive's i_q"
    ok = np.isfinite(q) & np.isfinite(thm) & np.isfinite(tj) & np.isfinite(i_q)
    n_ok = int(ok.sum())
    dt = float(np.median(np.diff(t))) if t.shape[0] > 1 else 0.0
    duration = n_ok * dt
    fc = cutoff_hz if cutoff_hz is not None else params.processing.model_filter_hz
    if dt <= 0.0 or duration < min_duration_s or n_ok < 100:
        raise IdentificationError(f'recording too short: {n_ok} valid samples '
                                  f'({duration:.3g} s), need at least {min_duration_s} s')
    if not 0.0 < fc < 0.5 / dt:
        raise IdentificationError(f'filter cut-off {fc} Hz must lie in (0, {0.5 / dt:.4g}) Hz')
    ptp = float(np.ptp(q[ok]))
    if ptp < min_excitation_rad:
        raise IdentificationError(f'no excitation: the link moved only {ptp:.3g} rad peak to '
                                  f'peak (need >= {min_excitation_rad} rad)')
    # zero-phase filtering; samples near gaps and the ends are left out of the regressions
    sos = butter(2, fc, fs=1.0 / dt, output='sos')
    pad = math.ceil(3.0 / (fc * dt))
    use_mask = ok.copy()
    bad = np.flatnonzero(~ok)
    for b in bad:
        use_mask[max(0, b - pad):b + pad + 1] = False
    use_mask[:pad] = False
    use_mask[-pad:] = False
    if np.count_nonzero(use_mask) < 100:
        raise IdentificationError(f'recording too short: only {np.count_nonzero(use_mask)} '
                                  f'samples remain away from gaps and ends ({pad} samples '
                                  'filter margin)')
    f = {k: sosfiltfilt(sos, _filled(v, ok)) for k, v in
         (('q', q), ('thm', thm), ('tj', tj), ('iq', i_q))}
    dq = np.gradient(f['q'], dt)
    ddq = np.gradient(dq, dt)
    dthm = np.gradient(f['thm'], dt)
    ddthm = np.gradient(dthm, dt)
    n_per_eff = 1.0 / (2.0 * fc * dt)
    warnings: list[str] = []
    est: dict[str, Estimate] = {}
    regs: dict[str, Regression] = {}

    # 1. spring and gear: theta_m = N q + c tau_J + b
    m = use_mask
    psi = np.column_stack([f['q'][m], f['tj'][m], np.ones(np.count_nonzero(m))])
    th, cov, regs['spring'] = _ls(psi, f['thm'][m], 'spring',
                                  'theta_m = N q + (N/K) tau_J + c', n_per_eff)
    n_hat, c_hat = th[0], th[1]
    if c_hat <= 0.0:
        k_hat, k_se = math.inf, math.inf
    else:
        k_hat = n_hat / c_hat
        jac = np.array([1.0 / c_hat, -n_hat / c_hat ** 2])
        k_se = float(math.sqrt(max(0.0, jac @ cov[:2, :2] @ jac)))
    est['N'] = Estimate('N', '-', float(n_hat), float(math.sqrt(cov[0, 0])), 'spring',
                        'gear_ratio')
    est['K'] = Estimate('K', 'N m/rad', float(k_hat), k_se, 'spring', 'stiffness_nm_per_rad',
                        note='secant (linear) stiffness over the run')
    est['theta_m0'] = Estimate('theta_m0', 'rad', float(th[2]), float(math.sqrt(cov[2, 2])),
                               'spring')

    # 2. motor side (N known): tau_J/N = k_m i_q - B_m ddth - d Dr/N - Fc sign - Fv dth
    dr = dthm / n_hat - dq
    mm = use_mask & (np.abs(dthm) > min_motor_speed_rad_s)
    psi = np.column_stack([f['iq'][mm], -ddthm[mm], -dr[mm] / n_hat, -np.sign(dthm[mm]),
                           -dthm[mm]])
    th, cov, regs['motor'] = _ls(
        psi, f['tj'][mm] / n_hat, 'motor',
        'tau_J/N = k_m i_q - B_m ddtheta_m - d Dr/N - F_c sign(dtheta_m) - F_v dtheta_m',
        n_per_eff)
    se = np.sqrt(np.diag(cov))
    est['k_m'] = Estimate('k_m', 'N m/A', float(th[0]), float(se[0]), 'motor',
                          'torque_constant_nm_per_a', note='per A of i_q')
    est['B_m'] = Estimate('B_m', 'kg m^2', float(th[1]), float(se[1]), 'motor',
                          'motor_inertia_kgm2')
    d_m, d_m_se = float(th[2]), float(se[2])
    est['F_c,m'] = Estimate('F_c,m', 'N m', float(th[3]), float(se[3]), 'motor')
    est['F_v,m'] = Estimate('F_v,m', 'N m s/rad', float(th[4]), float(se[4]), 'motor')

    # 3. link side: tau_J = M ddq + mgl sin(q + off) + Fc sign(dq) + Fv dq - d Dr
    off = params.model.gravity_angle_offset_rad
    ml = use_mask & (np.abs(dq) > min_link_speed_rad_s)
    psi = np.column_stack([ddq[ml], np.sin(f['q'][ml] + off), np.sign(dq[ml]), dq[ml],
                           -dr[ml]])
    th, cov, regs['link'] = _ls(
        psi, f['tj'][ml], 'link',
        'tau_J = M ddq + m g l_c sin(q + offset) + F_c sign(dq) + F_v dq - d Dr', n_per_eff)
    se = np.sqrt(np.diag(cov))
    est['M'] = Estimate('M', 'kg m^2', float(th[0]), float(se[0]), 'link', 'link_inertia_kgm2')
    est['m g l_c'] = Estimate('m g l_c', 'N m', float(th[1]), float(se[1]), 'link',
                              'gravity_mass_length_kgm',
                              note=f'gravity offset {off} rad taken from the base parameters')
    est['F_c,l'] = Estimate('F_c,l', 'N m', float(th[2]), float(se[2]), 'link')
    est['F_v,l'] = Estimate('F_v,l', 'N m s/rad', float(th[3]), float(se[3]), 'link')
    d_l, d_l_se = float(th[4]), float(se[4])
    w_m, w_l = 1.0 / d_m_se ** 2, 1.0 / d_l_se ** 2
    d_hat = (w_m * d_m + w_l * d_l) / (w_m + w_l)
    est['d'] = Estimate('d', 'N m s/rad', d_hat, math.sqrt(1.0 / (w_m + w_l)), 'both',
                        'damping_nms_per_rad',
                        note=f'motor {d_m:.4g} +- {d_m_se:.3g}, link {d_l:.4g} +- {d_l_se:.3g}')

    # identifiability of the physical parameters
    dr_rms = float(np.sqrt(np.mean(dr[use_mask] ** 2)))
    for name, e in list(est.items()):
        if not e.model_field:
            continue
        why = ''
        if not math.isfinite(e.value) or e.value <= 0.0:
            why = f'estimate {e.value:.4g} {e.unit} is not positive'
        elif e.value - 2.0 * e.std_error <= 0.0:
            why = 'not significantly positive (value < 2 standard errors)'
        elif e.rel_std_error > max_rel_se:
            why = f'relative standard error {e.rel_std_error:.1%} > {max_rel_se:.0%}'
        if why:
            extra = (f'; the deflection rate is tiny (rms {dr_rms:.3g} rad/s)'
                     if name == 'd' else '')
            est[name] = Estimate(e.name, e.unit, e.value, e.std_error, e.regression,
                                 e.model_field, False, e.note)
            warnings.append(f'{name} = {e.value:.4g} +- {e.std_error:.3g} {e.unit} is not '
                            f'identifiable from this excitation: {why}{extra}; to_params keeps '
                            'the base value')
    for r in regs.values():
        if r.r2 < 0.9:
            warnings.append(f'{r.name} regression explains only R^2 = {r.r2:.3f} of the '
                            'variance: poor excitation or model mismatch')
    lf = 2.0 * math.pi * friction_bandwidth_fraction * params.processing.model_filter_hz
    note = (f'observer gain, not identified: bandwidth {friction_bandwidth_fraction:.3g} x '
            f'model filter {params.processing.model_filter_hz:g} Hz')
    return Identification(est, regs, lf, note, src, float(t[0]), float(t[-1]), warnings)


# ----------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='identify', description=(
        'Identify the FDI model parameters (N, K, B_m, M, d, k_m, m g l_c) of a fault-free '
        'recording and write an FDI parameter file.'))
    ap.add_argument('recording', help='rosbag2 bag (MCAP/sqlite3) or CSV log')
    ap.add_argument('--mapping', help='topic/column mapping YAML for foreign recordings')
    ap.add_argument('--params', help='base FDI parameter file (default: the shipped one)')
    ap.add_argument('--out', default='fdi_params_identified.yaml',
                    help='parameter file to write (default: %(default)s)')
    ap.add_argument('--start-s', type=float, help='start of the window used (s)')
    ap.add_argument('--end-s', type=float, help='end of the window used (s)')
    ap.add_argument('--current', choices=CURRENT_CHOICES, default='auto',
                    help='torque current: line currents, the drive i_q, or auto')
    ap.add_argument('--set-friction-gain', action='store_true',
                    help='also write the proposed L_f (processing.friction_gain_per_s)')
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``identify <recording> [--mapping] [--params] [--out] [--start-s --end-s]``.

    Returns 0 on success, 2 on bad input (message on stderr, nothing written).
    """
    args = _parser().parse_args(argv)
    try:
        path = Path(args.recording)
        if not path.exists():
            raise IdentificationError(f'recording {path} does not exist')
        if args.mapping is not None and not Path(args.mapping).is_file():
            raise IdentificationError(f'mapping file {args.mapping} does not exist')
        if args.start_s is not None and args.end_s is not None and args.end_s <= args.start_s:
            raise IdentificationError(f'--end-s {args.end_s} must be after --start-s '
                                      f'{args.start_s}')
        base = load_fdi_params(args.params)
        from joint_fdi.sources import load_recording
        rec = load_recording(path, mapping=args.mapping, params=base)
        result = identify(rec, base, args.current, start_s=args.start_s, end_s=args.end_s)
        out_params = result.to_params(base, set_friction_gain=args.set_friction_gain)
    except (ValueError, OSError, ImportError) as err:
        print(f'identify: error: {err}', file=sys.stderr)
        return 2
    print(result.report())
    out = Path(args.out)
    try:
        dump_fdi_params(out_params, out)
    except OSError as err:
        print(f'identify: error: cannot write {out}: {err}', file=sys.stderr)
        return 2
    print(f'\nwrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
