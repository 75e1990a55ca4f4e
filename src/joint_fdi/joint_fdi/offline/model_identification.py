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
from collections.abc import Sequence
from dataclasses import dataclass, field
import math
from pathlib import Path
import sys

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.params import (
    LINK_FRICTION_FIELDS, FdiParameterError, FdiParams, dump_fdi_params, fdi_params_from_mapping,
    load_fdi_params,
)
from joint_fdi.core.recording import Recording
from joint_fdi.offline.model_regressions import (
    Estimate, FilteredRun, ModelIdentificationError, Regression, combined_damping, deflection_rate,
    filtered_run, iq_from_line_currents, link_regression, motor_regression, spring_regression,
)
from joint_msgs_py.cli import fail, write_outputs
from joint_msgs_py.typed_params import to_dict

CURRENT_CHOICES = ('auto', 'line', 'iq')
#: signal groups identify needs besides a torque current, with the signal each carries
REQUIRED_GROUPS = (('link_encoder', 'q'), ('motor_encoder', 'theta_m'),
                   ('joint_torque', 'tau_j'))
#: fewest valid samples of a usable window
MIN_VALID_SAMPLES = 100
#: a regression explaining less of the variance than this gets a warning
MIN_R2 = 0.9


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
    #: logged velocity name -> whether it replaced the position's derivative, and why
    velocity_notes: dict = field(default_factory=dict)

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
        if self.velocity_notes:
            lines.append('')
            lines.extend(f'velocity {k}: {v}' for k, v in self.velocity_notes.items())
        if self.warnings:
            lines.append('')
            lines.extend(f'WARNING: {w}' for w in self.warnings)
        return '\n'.join(lines)

    def to_params(self, base: FdiParams, set_friction_gain: bool = False) -> FdiParams:
        """``base`` with the identified model fields written in (everything else kept).

        Parameters not identifiable keep their ``base`` value, except the link bearing's
        friction: identified and positive, or 0 (the thesis's link balance -- never the base
        joint's friction).  The spring is written as linear (``stiffness_a2/a3 = 0``).
        ``set_friction_gain`` also writes the proposed L_f (``processing.friction_gain_per_s``).
        """
        d = to_dict(base)
        model = d['model']
        for e in self.estimates.values():
            if e.model_field in LINK_FRICTION_FIELDS:
                model[e.model_field] = e.value if e.identifiable and e.value > 0.0 else 0.0
                continue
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
            raise ModelIdentificationError(f'identified parameters are not valid: {err}') from err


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
    ModelIdentificationError
        Missing signals, too short a recording, no excitation or a singular regression.
    """
    if current not in CURRENT_CHOICES:
        raise ModelIdentificationError(f'current must be one of {CURRENT_CHOICES}, got '
                                       f'{current!r}')
    params = params if params is not None else load_fdi_params()
    use = _current_source(rec, current)
    win = _window(rec.t, start_s, end_s)
    t = rec.t[win]
    q, thm, tj = (rec.signal(s)[win] for s in ('q', 'theta_m', 'tau_j'))
    i_q, src = _torque_current(rec, use, params, thm, win)
    ok = np.isfinite(q) & np.isfinite(thm) & np.isfinite(tj) & np.isfinite(i_q)
    fc = cutoff_hz if cutoff_hz is not None else params.processing.model_filter_hz
    dt = _check_usable(t, q, ok, fc, min_duration_s, min_excitation_rad)
    vel = rec.extra.get('velocity')
    vel = vel[win] if vel is not None and np.shape(vel) == (rec.n, 2) else None
    run = filtered_run(q, thm, tj, i_q, ok, fc, dt, vel,
                       rec.extra.get('velocity_use') == 'identification')
    est, regs = _regressions(run, params, min_motor_speed_rad_s, min_link_speed_rad_s)
    dr_rms = float(np.sqrt(np.mean(deflection_rate(run, est['N'].value)[run.use] ** 2)))
    warnings = _flag_unidentifiable(est, max_rel_se, dr_rms)
    warnings += [f'{r.name} regression explains only R^2 = {r.r2:.3f} of the variance: poor '
                 'excitation or model mismatch' for r in regs.values() if r.r2 < MIN_R2]
    lf = 2.0 * math.pi * friction_bandwidth_fraction * params.processing.model_filter_hz
    note = (f'observer gain, not identified: bandwidth {friction_bandwidth_fraction:.3g} x '
            f'model filter {params.processing.model_filter_hz:g} Hz')
    return Identification(est, regs, lf, note, src, float(t[0]), float(t[-1]), warnings,
                          dict(run.velocity_notes))


def _current_source(rec: Recording, current: str) -> str:
    """'line' or 'iq': the torque current ``current`` asks for; raise if a signal is missing."""
    for grp, sig in REQUIRED_GROUPS:
        if grp not in rec.groups:
            raise ModelIdentificationError(f'recording lacks {sig} (signal group {grp}); '
                                           'identify needs q, theta_m, tau_j and a torque '
                                           'current')
    has_line, has_iq = 'line_currents' in rec.groups, 'i_q' in rec.groups
    use = {'auto': 'line' if has_line else 'iq', 'line': 'line', 'iq': 'iq'}[current]
    if use == 'line' and not has_line:
        raise ModelIdentificationError('recording lacks the line currents i1, i2, i3 '
                                       '(current=line)')
    if use == 'iq' and not has_iq:
        raise ModelIdentificationError('recording lacks a torque current: neither i1, i2, i3 '
                                       'nor i_q is present')
    return use


def _window(t: NDArray[np.float64], start_s: float | None, end_s: float | None) -> slice:
    """The samples from the first at or after ``start_s`` to the last at or before ``end_s``."""
    win = np.ones(t.shape[0], dtype=bool)
    if start_s is not None:
        win &= t >= start_s
    if end_s is not None:
        win &= t <= end_s
    if np.count_nonzero(win) < 2:
        raise ModelIdentificationError(f'recording too short: {np.count_nonzero(win)} samples '
                                       f'in the window {start_s} .. {end_s} s')
    idx = np.flatnonzero(win)
    return slice(int(idx[0]), int(idx[-1]) + 1)


def _torque_current(rec: Recording, use: str, params: FdiParams, theta_m: NDArray[np.float64],
                    win: slice) -> tuple[NDArray[np.float64], str]:
    """i_q (A) over the window and where it comes from (the report's 'current')."""
    if use == 'line':
        pp = params.model.pole_pairs
        i_q = iq_from_line_currents(*(rec.signal(s)[win] for s in ('i1', 'i2', 'i3')),
                                    pp * theta_m)
        return i_q, f'line currents (i_q at theta_e = {pp} theta_m)'
    return rec.signal('i_q')[win], "drive's i_q"


def _check_usable(t: NDArray[np.float64], q: NDArray[np.float64], ok: NDArray[np.bool_],
                  cutoff_hz: float, min_duration_s: float, min_excitation_rad: float) -> float:
    """The sample period (s) of a window long and excited enough for ``cutoff_hz``; or raise."""
    n_ok = int(ok.sum())
    dt = float(np.median(np.diff(t))) if t.shape[0] > 1 else 0.0
    duration = n_ok * dt
    if dt <= 0.0 or duration < min_duration_s or n_ok < MIN_VALID_SAMPLES:
        raise ModelIdentificationError(f'recording too short: {n_ok} valid samples '
                                       f'({duration:.3g} s), need at least {min_duration_s} s')
    if not 0.0 < cutoff_hz < 0.5 / dt:
        raise ModelIdentificationError(f'filter cut-off {cutoff_hz} Hz must lie in '
                                       f'(0, {0.5 / dt:.4g}) Hz')
    ptp = float(np.ptp(q[ok]))
    if ptp < min_excitation_rad:
        raise ModelIdentificationError(f'no excitation: the link moved only {ptp:.3g} rad peak '
                                       f'to peak (need >= {min_excitation_rad} rad)')
    return dt


def _regressions(run: FilteredRun, params: FdiParams, min_motor_speed_rad_s: float,
                 min_link_speed_rad_s: float
                 ) -> tuple[dict[str, Estimate], dict[str, Regression]]:
    """Spring, then motor and link side with the identified N, then d of both."""
    est, spring = spring_regression(run)
    n_hat = est['N'].value
    motor_est, motor, d_motor = motor_regression(run, n_hat, min_motor_speed_rad_s)
    link_est, link, d_link = link_regression(run, n_hat, params.model.gravity_angle_offset_rad,
                                             min_link_speed_rad_s)
    est = {**est, **motor_est, **link_est, 'd': combined_damping(d_motor, d_link)}
    return est, {'spring': spring, 'motor': motor, 'link': link}


def _flag_unidentifiable(est: dict[str, Estimate], max_rel_se: float, dr_rms: float
                         ) -> list[str]:
    """Mark (in ``est``) the model parameters the data do not determine; their warnings."""
    warnings = []
    for name, e in list(est.items()):
        why = _why_not_identifiable(e, max_rel_se) if e.model_field else ''
        if not why:
            continue
        extra = f'; the deflection rate is tiny (rms {dr_rms:.3g} rad/s)' if name == 'd' else ''
        est[name] = Estimate(e.name, e.unit, e.value, e.std_error, e.regression, e.model_field,
                             False, e.note)
        warnings.append(f'{name} = {e.value:.4g} +- {e.std_error:.3g} {e.unit} is not '
                        f'identifiable from this excitation: {why}{extra}; to_params keeps '
                        'the base value')
    return warnings


def _why_not_identifiable(e: Estimate, max_rel_se: float) -> str:
    """Why ``e`` is not identifiable ('' if it is): not positive, or too uncertain."""
    if not math.isfinite(e.value) or e.value <= 0.0:
        return f'estimate {e.value:.4g} {e.unit} is not positive'
    if e.value - 2.0 * e.std_error <= 0.0:
        return 'not significantly positive (value < 2 standard errors)'
    if e.rel_std_error > max_rel_se:
        return f'relative standard error {e.rel_std_error:.1%} > {max_rel_se:.0%}'
    return ''


# ----------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='identify', description=(
        'Identify the FDI model parameters (N, K, B_m, M, d, k_m, m g l_c) of a fault-free '
        'recording and write an FDI parameter file.'))
    ap.add_argument('recording', help='rosbag2 bag (MCAP/sqlite3) or CSV log')
    ap.add_argument('--mapping', help='topic/column mapping YAML for foreign recordings')
    ap.add_argument('--joint', type=int, help='joint number of a multi-joint log ({joint} in '
                    'the mapping)')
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
            raise ModelIdentificationError(f'recording {path} does not exist')
        if args.mapping is not None and not Path(args.mapping).is_file():
            raise ModelIdentificationError(f'mapping file {args.mapping} does not exist')
        if args.start_s is not None and args.end_s is not None and args.end_s <= args.start_s:
            raise ModelIdentificationError(f'--end-s {args.end_s} must be after --start-s '
                                           f'{args.start_s}')
        base = load_fdi_params(args.params)
        from joint_fdi.core.rate import for_period
        from joint_fdi.io.sources import read_source
        data = read_source(path, mapping=args.mapping, params=base, period_s=None,
                           joint=args.joint)
        if data.error is not None:
            raise data.error
        rec = data.recording
        # the recording's own rate: the parameters written carry its period and filters
        base = for_period(base, data.timing.period_s).params
        result = identify(rec, base, args.current, start_s=args.start_s, end_s=args.end_s)
        out_params = result.to_params(base, set_friction_gain=args.set_friction_gain)
    except (ValueError, OSError, ImportError) as err:
        msg = str(err)
        return fail('identify', msg if args.recording in msg or (
            args.mapping and args.mapping in msg) else f'{args.recording}: {msg}')
    print(result.report() + '\n')
    out = Path(args.out)
    return write_outputs('identify', out, lambda: dump_fdi_params(out_params, out))


if __name__ == '__main__':
    sys.exit(main())
