"""Commissioning, step 1: the FDI model of a joint from its fault-free recordings.

Turns the regressions of :mod:`.commission_model` into FDI parameters and the list of residuals
that cannot run: every parameter the data do not identify is reported, and every residual that
needs it is disabled (with the reason).  Model fields that no residual left running reads are
written as neutral placeholders (1 in SI units), never as the simulated reference joint's values;
``commissioning.yaml`` lists them.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
import math

import numpy as np

from joint_fdi.core.noise_level import N_NOISE, REFERENCE_FIELD, NoiseDetector, references
from joint_fdi.core.params import (
    LINK_FRICTION_FIELDS, FdiParameterError, FdiParams, fdi_params_from_mapping,
)
from joint_fdi.core.recording import Recording
from joint_fdi.core.signals import G_UDC, IN_UDC, NOISE_SENSORS, RESIDUALS
from joint_fdi.offline.commission_model import (
    RegressionFit, Segment, estimate, link_fit, motor_fit, segment, spring_fit,
)
from joint_fdi.offline.model_regressions import (
    Estimate, ModelIdentificationError, velocity_used,
)
from joint_msgs_py.typed_params import to_dict

G_STD = 9.81
#: the identification's low-pass: this fraction of the sample rate, at most the model filter's
CUTOFF_FRACTION = 0.2
#: residuals resting on each part of the model (kernel structure, residual_kernel docstring)
SPRING_RESIDUALS = ('est_k', 'est_n', 'est_k_rls', 'est_n_rls', 'obs_q', 'par_iso_q',
                    'par_iso_theta_m', 'par_iso_tau_j', 'obs_tau_ext', 'obs_momentum',
                    'chg_obs_momentum')
#: everything mechanical rests on the gear ratio (known: 1 with a link-side motor angle)
GEAR_RESIDUALS = SPRING_RESIDUALS + ('obs_tau_d', 'obs_tau_f', 'par_none', 'par_iso_i1',
                                     'par_iso_i2', 'par_iso_i3', 'spec_pos_amp', 'spec_dir_amp')
MOTOR_RESIDUALS = ('obs_tau_m', 'obs_tau_f', 'obs_tau_cmd', 'par_none', 'par_iso_i1',
                   'par_iso_i2', 'par_iso_i3', 'par_iso_q', 'par_iso_theta_m', 'par_iso_tau_j',
                   'spec_pos_amp', 'spec_dir_amp')
LINK_RESIDUALS = ('obs_tau_ext', 'obs_momentum', 'chg_obs_momentum')
#: the line-current observer needs R, L and the BEMF constant, which commissioning does not
#: identify yet (it would need a fit of the phase voltage equation on the switching states)
LINE_OBSERVER = ('obs_i1', 'obs_i2', 'obs_i3')
#: direct quotients tau_J / D and theta_m / (q + tau_J/K): singular where the deflection comes
#: within the gear's lost motion of zero
QUOTIENTS = ('est_k', 'est_n')
#: the smallest relative change the RLS residuals must see: a gear ratio off by 0.1 % (a
#: slipping stage), a stiffness off by 10 %; a residual whose parameter the commissioning data
#: determine only to worse than a third of this is disabled (it would flag its own noise)
RLS_SMALLEST_N = 1e-3
RLS_SMALLEST_K = 0.1


@dataclass
class ModelFit:
    """What step 1 found: parameters, estimates, disabled residuals, the regressions."""

    params: FdiParams
    estimates: dict
    disabled: dict
    fits: dict
    placeholders: tuple
    link_side: bool
    #: per recording: the spring offset c_f (rad) and the link angles covered (rad)
    spring_offsets_rad: tuple = ()
    q_range_rad: tuple = (math.nan, math.nan)
    notes: list = field(default_factory=list)
    #: logged velocity name -> per recording used, whether it was used and why (none logged: {})
    velocities: dict = field(default_factory=dict)
    #: the logged velocities the regressions used in every recording
    velocities_used: tuple = ()


def identification_cutoff_hz(params: FdiParams) -> float:
    """The identification's low-pass cut-off for the parameters' sample period."""
    fs = 1.0 / params.processing.sample_period_s
    return min(CUTOFF_FRACTION * fs, params.processing.model_filter_hz)


def segments(recs: Sequence[Recording], params: FdiParams,
             keeps: Sequence[np.ndarray | None] | None = None) -> list[Segment]:
    """Every recording filtered (those too short for the filter left out)."""
    fc = identification_cutoff_hz(params)
    period = params.processing.sample_period_s
    keeps = keeps or [None] * len(recs)
    segs = [segment(r, fc, period, k) for r, k in zip(recs, keeps)]
    segs = [s for s in segs if s is not None and s.use.any()]
    if not segs:
        raise ModelIdentificationError(
            'no recording is long enough for the identification filter '
            f'({fc:.3g} Hz low-pass: each needs more than '
            f'{2 * math.ceil(1.5 / (fc * period)) + 8} valid samples of q, theta_m, tau_J, i_q)')
    return segs


def _disable(disabled: dict, names: Sequence[str], why: str) -> None:
    for n in names:
        disabled.setdefault(n, why)


def _spring(segs, link_side, disabled, est, lost_motion_rad):
    sp = spring_fit(segs, False)
    n_hat, nk = sp.value('N'), sp.value('N/K')
    k = n_hat / nk if nk > 0.0 else math.inf
    est['N'] = estimate(sp, 'N', '-', 'gear_ratio', note=(
        'motor angle given at the link side: N is the ratio left over (close to 1) and k_m, '
        'B_m are link-side equivalents' if link_side else ''))
    e_k = estimate(sp, 'N/K', 'N m/rad', 'stiffness_nm_per_rad', value=k,
                   std_error=k * sp.std_error('N/K') / nk if nk > 0.0 else math.inf,
                   note='secant (linear) stiffness')
    est['K'] = e_k
    offs = tuple(sp.theta[-len(segs):].tolist())
    if not est['N'].identifiable:
        _disable(disabled, GEAR_RESIDUALS, f'gear ratio not identified: {est["N"].note}')
    if not e_k.identifiable:
        _disable(disabled, SPRING_RESIDUALS, f'stiffness not identified: {e_k.note}')
    for name, e, smallest in (('est_n_rls', est['N'], RLS_SMALLEST_N), ('est_k_rls', e_k,
                                                                        RLS_SMALLEST_K)):
        if 3.0 * e.std_error > smallest * abs(e.value):
            disabled.setdefault(name, (
                f'not excited enough: 3 standard errors of {e.name} over the commissioning data '
                f'({3.0 * e.std_error:.3g}) exceed the smallest change it should see '
                f'({smallest:.1%} of {e.name})'))
    d_min = min(float(np.min(np.abs(s.theta_m / (n_hat or 1.0) - s.q - c / (n_hat or 1.0))[s.use]))
                for s, c in zip(segs, offs))
    if d_min < lost_motion_rad:
        _disable(disabled, QUOTIENTS,
                 f'direct quotient: the deflection comes within the lost motion '
                 f'({lost_motion_rad:.3g} rad) of zero, where the quotient is singular')
    return sp, offs


def _motor(segs, gear, est, disabled):
    mo = motor_fit(segs, gear)
    est['k_m'] = estimate(mo, 'k_m', 'N m/A', 'torque_constant_nm_per_a', note='per A of i_q')
    est['B_m'] = estimate(mo, 'B_m', 'kg m^2', 'motor_inertia_kgm2')
    est['d'] = estimate(mo, 'd', 'N m s/rad', 'damping_nms_per_rad')
    for n, u in (('F_c', 'N m'), ('F_v', 'N m s/rad'), ('b', 'N m')):
        est[n] = estimate(mo, n, u)
    if not est['k_m'].identifiable:
        _disable(disabled, MOTOR_RESIDUALS, f'torque constant not identified: {est["k_m"].note}')
        # the regression's other parameters move with k_m along the direction the data do
        # not pin down (its scale): none of them is identified either
        for n in ('B_m', 'd', 'F_c', 'F_v', 'b'):
            e = est[n]
            est[n] = replace(e, identifiable=False, note='; '.join(
                x for x in (e.note, 'the motor-side regression is not identified (its torque '
                            'constant is not): its parameters scale with k_m') if x))
    if not est['d'].identifiable:
        disabled.setdefault('obs_tau_d', f'damping not identified: {est["d"].note}')
    return mo


def _link(segs, gear, damping, est, disabled):
    try:
        li = link_fit(segs, gear, damping)
    except ModelIdentificationError as err:
        _disable(disabled, LINK_RESIDUALS, f'link side not identified: {err}')
        return None
    est['M'] = estimate(li, 'M', 'kg m^2', 'link_inertia_kgm2')
    a, b = li.value('a'), li.value('b')
    amp = math.hypot(a, b)
    cov = li.cov[1:3, 1:3]
    jac = np.array([a, b]) / amp if amp > 0.0 else np.zeros(2)
    amp_se = float(math.sqrt(max(0.0, jac @ cov @ jac)))
    est['m l'] = Estimate('m l', 'kg m', amp / G_STD, amp_se / G_STD, 'link',
                          'gravity_mass_length_kgm',
                          note=f'first harmonic A sin(q + phi) of the gravity over the link '
                               f'angles seen, phi = {math.atan2(b, a):.4f} rad')
    for n, u, f in (('F_cl', 'N m', 'link_coulomb_friction_nm'),
                    ('F_vl', 'N m s/rad', 'link_viscous_friction_nms_per_rad')):
        est[n] = estimate(li, n, u, f, note='the FDI models the link friction only where it is '
                                            'identified and positive (else 0, as thesis 5.22)')
    if not est['M'].identifiable:
        _disable(disabled, LINK_RESIDUALS, f'link inertia not identified: {est["M"].note}')
    return li


def noise_levels(recs, base: FdiParams, keeps=None) -> dict:
    """The reference noise level of each analog reading the recordings have.

    Model field -> the median of its noise estimate (:mod:`joint_fdi.core.noise_level`) over
    the samples kept (``keeps``: one mask per recording, None: all): the sig_noise_* checks then
    watch a reading for a change from the joint's own noise, not the datasheet's.
    """
    levels: dict = {}
    for k, rec in enumerate(recs):
        est = NoiseDetector(base).run(rec.u, rec.valid)[:, :N_NOISE]
        sigma = np.exp(est) * references(base)
        if keeps is not None:
            sigma = sigma[np.asarray(keeps[k], dtype=bool)]
        for j, (name, _g) in enumerate(NOISE_SENSORS):
            v = sigma[:, j]
            v = v[np.isfinite(v) & (v > 0.0)]
            if v.size:
                levels.setdefault(REFERENCE_FIELD[name], []).append(v)
    return {f: float(np.median(np.concatenate(v))) for f, v in levels.items()}


def _model_fields(base: FdiParams, est: dict, gravity_phase: float, recs, used: set,
                  keeps=None) -> tuple:
    """The parameter mapping of the commissioned model and the placeholder fields."""
    d = to_dict(base)
    model = d['model']
    placeholders = []
    for e in est.values():
        if e.model_field:
            ok = math.isfinite(e.value) and (e.value > 0.0 or e.model_field in (
                'damping_nms_per_rad', 'gravity_mass_length_kgm'))
            model[e.model_field] = e.value if ok else 1.0
    for f in LINK_FRICTION_FIELDS:
        # no friction model where it is not identified: 0 is the thesis's link balance, not a
        # placeholder (the link residuals read it; their cross-validated thresholds cover it)
        e = next((e for e in est.values() if e.model_field == f), None)
        model[f] = e.value if e is not None and e.identifiable and e.value > 0.0 else 0.0
    model['stiffness_a2_nm_per_rad3'] = 0.0
    model['stiffness_a3_nm_per_rad5'] = 0.0
    model['gravity_m_s2'] = G_STD
    model['gravity_angle_offset_rad'] = gravity_phase
    if 'm l' not in est:
        model['gravity_mass_length_kgm'] = 0.0
    if 'M' not in est:
        model['link_inertia_kgm2'] = 1.0
        placeholders.append('link_inertia_kgm2')
    if not ({'obs_i1', 'obs_i2', 'obs_i3'} & used):
        for f in ('resistance_ohm', 'inductance_h', 'bemf_constant_vs_per_rad'):
            model[f] = 1.0
            placeholders.append(f)
        model['mutual_inductance_h'] = 0.0
    udc = [r.u[r.valid[:, G_UDC] != 0, IN_UDC] for r in recs if 'bus_voltage' in r.groups]
    udc = np.concatenate(udc) if udc else np.empty(0)
    if udc.size and np.isfinite(udc).any():
        model['bus_voltage_v'] = float(np.nanmedian(udc))
    else:
        model['bus_voltage_v'] = 1.0
        placeholders.append('bus_voltage_v')
    model.update(noise_levels(recs, base, keeps))
    for e in est.values():
        if e.model_field and not e.identifiable and e.model_field not in placeholders \
                and e.model_field not in LINK_FRICTION_FIELDS:
            placeholders.append(e.model_field)
    return d, tuple(placeholders)


def fit_model(recs: Sequence[Recording], base: FdiParams, link_side: bool,
              lost_motion_rad: float, keeps=None) -> ModelFit:
    """Identify the FDI model from fault-free recordings (all on ``base``'s sample period).

    Raises
    ------
    ModelIdentificationError
        Signals missing, recordings too short, a regression with too few samples.
    """
    need = {'link_encoder', 'motor_encoder', 'joint_torque'}
    for r in recs:
        lack = need - set(r.groups)
        if lack or not ({'i_q', 'line_currents'} & set(r.groups)):
            raise ModelIdentificationError(
                f'{r.source}: commissioning needs q, theta_m, tau_j and i_q (or the line '
                f'currents); the recording lacks {", ".join(sorted(lack)) or "a torque current"}')
        if 'i_q' not in r.groups:
            raise ModelIdentificationError(
                f'{r.source}: commissioning identifies the torque constant from i_q; map the '
                "drive's i_q (line currents alone need the pole pairs and gear ratio first)")
    segs = segments(recs, base, keeps)
    est, disabled = {}, {}
    sp, offs = _spring(segs, link_side, disabled, est, lost_motion_rad)
    gear = est['N'].value if est['N'].value > 0.0 else 1.0
    mo = _motor(segs, gear, est, disabled)
    li = _link(segs, gear, est['d'].value, est, disabled)
    if any('line_currents' in r.groups for r in recs):
        _disable(disabled, LINE_OBSERVER,
                 'line-current observer: R, L and the BEMF constant are not identified by '
                 'commissioning (needs a fit of the phase voltage equation)')
    phase = math.atan2(li.value('b'), li.value('a')) if li is not None else 0.0
    used = {r.name for r in RESIDUALS} - set(disabled)
    mapping, placeholders = _model_fields(base, est, phase, recs, used, keeps)
    try:
        params = fdi_params_from_mapping(mapping, '<commissioned>')
    except FdiParameterError as err:
        raise ModelIdentificationError(f'identified parameters are not valid: {err}') from err
    qs = np.concatenate([s.q[s.use] for s in segs])
    fits = {f.name: f for f in (sp, mo, li) if f is not None}
    vel = {name: [s.velocity_notes.get(name, f'logged {name}: none') for s in segs]
           for name in ('dq', 'dtheta_m') if any(name in s.velocity_notes for s in segs)}
    used = tuple(k for k, notes in vel.items() if all(velocity_used(k, n) for n in notes))
    return ModelFit(params, est, disabled, fits, placeholders, link_side, offs,
                    (float(qs.min()), float(qs.max())), velocities=vel, velocities_used=used)


def regression_table(fits: dict) -> list[dict]:
    """The regressions' figures as plain data (for commissioning.yaml and the report)."""
    return [{'name': f.name, 'equation': f.equation, 'samples': f.n_samples,
             'r2': float(f.r2), 'residual_rms': float(f.residual_rms),
             'at_bound': list(f.at_bound)} for f in fits.values()]


__all__ = ['ModelFit', 'RegressionFit', 'fit_model', 'identification_cutoff_hz',
           'regression_table', 'segments']
