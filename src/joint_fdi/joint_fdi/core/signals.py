"""What the FDI reads and what it produces: inputs, signal groups, residuals and methods.

Inputs are *measured* signals and the controller's commands only (thesis ch. 5: theta_m, q,
i1..i3, tau_J, plus the inverter switching states from the controller, Fig. 4.3; ch. 6: i_q from
the DSP).  Inputs come in groups -- one group per sensor message stream -- because a message is
either there or not: a group is *valid* at a sample when its message arrived in time with finite
values.  Each residual depends on a set of groups; it is not evaluated (NaN) while any of them is
invalid or recovering, so communication faults never leak into the model residuals.
"""
from __future__ import annotations

from dataclasses import dataclass

# ----------------------------------------------------------------------------- inputs
INPUT_NAMES = ('q', 'theta_m', 'tau_j', 'i1', 'i2', 'i3', 'i_q', 'u_dc',
               'duty_a', 'duty_b', 'duty_c', 'tau_m_des')
INPUT_UNITS = ('rad', 'rad', 'N m', 'A', 'A', 'A', 'A', 'V', '-', '-', '-', 'N m')
(IN_Q, IN_THETA_M, IN_TAU_J, IN_I1, IN_I2, IN_I3, IN_IQ, IN_UDC,
 IN_DUTY_A, IN_DUTY_B, IN_DUTY_C, IN_TAU_M_DES) = range(len(INPUT_NAMES))
N_IN = len(INPUT_NAMES)

#: signal groups (one per message stream) and the inputs each carries
GROUP_NAMES = ('link_encoder', 'motor_encoder', 'joint_torque', 'line_currents', 'i_q',
               'bus_voltage', 'switching', 'command')
(G_Q, G_THM, G_TJ, G_I, G_IQ, G_UDC, G_SW, G_CMD) = range(len(GROUP_NAMES))
N_GROUPS = len(GROUP_NAMES)
GROUP_INPUTS = {
    G_Q: (IN_Q,), G_THM: (IN_THETA_M,), G_TJ: (IN_TAU_J,), G_I: (IN_I1, IN_I2, IN_I3),
    G_IQ: (IN_IQ,), G_UDC: (IN_UDC,), G_SW: (IN_DUTY_A, IN_DUTY_B, IN_DUTY_C),
    G_CMD: (IN_TAU_M_DES,),
}
INPUT_GROUP = tuple(next(g for g, ins in GROUP_INPUTS.items() if i in ins) for i in range(N_IN))

#: pseudo-group "torque current": line currents or the DSP's i_q (processing.current_source)
CURRENT = 'current'

METHODS = ('limits', 'estimation', 'observers', 'parity', 'change', 'signal')


@dataclass(frozen=True)
class Residual:
    """One residual: name, unit, method, the groups it needs, thesis reference, meaning."""

    name: str
    unit: str
    method: str
    needs: tuple          # group names, or CURRENT
    thesis: str
    doc: str
    line_only: bool = False   # needs the three line currents (not the prototype's i_q)


_LIM, _EST, _OBS, _PAR, _CHG, _SIG = METHODS
#: the bus-voltage fit's signals: the line-current observer's and the bus reading
_BUS_NEEDS = ('line_currents', 'motor_encoder', 'switching', 'bus_voltage')
_R = Residual
RESIDUALS: tuple[Residual, ...] = (
    _R('lim_i1', 'A', _LIM, ('line_currents',), '5.3', '|i1|', True),
    _R('lim_i2', 'A', _LIM, ('line_currents',), '5.3', '|i2|', True),
    _R('lim_i3', 'A', _LIM, ('line_currents',), '5.3', '|i3|', True),
    _R('lim_i_q', 'A', _LIM, (CURRENT, 'motor_encoder'), '6.2 (i_q limit check)', '|i_q|'),
    _R('lim_tau_j', 'N m', _LIM, ('joint_torque',), '5.4', '|tau_J|'),
    _R('lim_dq', 'rad/s', _LIM, ('link_encoder',), '5.5', '|dq/dt| from q'),
    _R('lim_dtheta_m', 'rad/s', _LIM, ('motor_encoder',), '5.6', '|dtheta_m/dt| from theta_m'),
    _R('lim_i_sum', 'A', _LIM, ('line_currents',), '5.7/5.8', '|i1 + i2 + i3|', True),
    _R('est_k', 'N m/rad', _EST, ('link_encoder', 'motor_encoder', 'joint_torque'), '5.13/5.15',
       'K^ - K, direct quotient tau_J / (theta_m/N - q)'),
    _R('est_n', '-', _EST, ('link_encoder', 'motor_encoder', 'joint_torque'), '5.14/5.16',
       'N^ - N, direct quotient theta_m / (tau_J/K + q)'),
    _R('est_k_rls', 'N m/rad', _EST, ('link_encoder', 'motor_encoder', 'joint_torque'),
       '2.23 on 5.13', 'K^ - K beyond K^\'s confidence interval, recursive least squares of '
       'tau_J = K D + b'),
    _R('est_n_rls', '-', _EST, ('link_encoder', 'motor_encoder', 'joint_torque'),
       '2.23 on 5.14', 'N^ - N beyond N^\'s confidence interval, recursive least squares of '
       'theta_m = N (q + tau_J/K) + c'),
    _R('obs_tau_d', 'N m', _OBS, ('link_encoder', 'motor_encoder'), '5.17', 'tau_D^'),
    _R('obs_tau_m', 'N m', _OBS, (CURRENT, 'motor_encoder'), '5.18-5.20', 'tau_m^ = k_m i_q'),
    _R('obs_tau_f', 'N m', _OBS, (CURRENT, 'motor_encoder', 'link_encoder', 'joint_torque'),
       '5.21', 'tau_f^ (friction observer)'),
    _R('obs_tau_ext', 'N m', _OBS, ('link_encoder', 'motor_encoder', 'joint_torque'), '5.22',
       'tau_ext^ = tau_J + tau_D^ - M ddq - tau_g(q)'),
    _R('obs_tau_cmd', 'N m', _OBS, (CURRENT, 'motor_encoder', 'command'), 'beyond: Fig. 4.2',
       'tau_m^ - tau_m,des: does the drive deliver the commanded torque'),
    _R('obs_q', 'rad', _OBS, ('link_encoder', 'motor_encoder', 'joint_torque'), '5.23/5.24',
       'q^ - q, q^ = theta_m/N - tau_J/K'),
    _R('obs_i1', 'A', _OBS, ('line_currents', 'motor_encoder', 'switching'), '5.25-5.36',
       'i1^ - i1, line-current observer', True),
    _R('obs_i2', 'A', _OBS, ('line_currents', 'motor_encoder', 'switching'), '5.25-5.36',
       'i2^ - i2', True),
    _R('obs_i3', 'A', _OBS, ('line_currents', 'motor_encoder', 'switching'), '5.25-5.36',
       'i3^ - i3', True),
    _R('par_none', 'N m', _PAR, (CURRENT, 'motor_encoder', 'link_encoder', 'joint_torque'),
       '5.37/5.38', 'parity equation, no isolation'),
    _R('par_iso_i1', 'N m', _PAR, ('line_currents', 'motor_encoder', 'link_encoder',
                                   'joint_torque'), '5.39-5.45', 'i1 replaced by -i2 - i3', True),
    _R('par_iso_i2', 'N m', _PAR, ('line_currents', 'motor_encoder', 'link_encoder',
                                   'joint_torque'), '5.39-5.45', 'i2 replaced by -i1 - i3', True),
    _R('par_iso_i3', 'N m', _PAR, ('line_currents', 'motor_encoder', 'link_encoder',
                                   'joint_torque'), '5.39-5.45', 'i3 replaced by -i1 - i2', True),
    _R('par_iso_q', 'N m', _PAR, (CURRENT, 'motor_encoder', 'joint_torque'), '5.46-5.48',
       'q replaced by theta_m/N - tau_J/K'),
    _R('par_iso_theta_m', 'N m', _PAR, (CURRENT, 'link_encoder', 'joint_torque'), '5.49-5.53',
       'theta_m replaced by N (q + tau_J/K)'),
    _R('par_iso_tau_j', 'N m', _PAR, (CURRENT, 'motor_encoder', 'link_encoder'), '5.54-5.56',
       'tau_J replaced by K (theta_m/N - q)'),
    # ---- beyond the thesis
    _R('lim_u_dc', 'V', _LIM, ('bus_voltage',), 'beyond: ch. 4 power source',
       '|U_dc - U_dc,nominal|'),
    _R('obs_momentum', 'N m', _OBS, ('link_encoder', 'motor_encoder', 'joint_torque'),
       'beyond: 7.2 (generalized momentum)',
       'link-side momentum observer: K_O (M dq^ - int(tau_J + tau_D^ - tau_g(q) - tau_fl(dq^) '
       '+ r) dt)'),
    _R('chg_obs_momentum', 'N m', _OBS, ('link_encoder', 'motor_encoder', 'joint_torque'),
       'beyond: 7.2 (change of the generalized momentum residual)',
       'obs_momentum, its fast mean minus its slow mean: an abrupt change of the link-side '
       'torque balance, with an unknown constant load (and drifts) removed'),
    _R('est_u_dc', 'V', _EST, _BUS_NEEDS, 'beyond: ch. 4 bus sensor against power source',
       'the part of the bus reading\'s deviation from its slow reference that the line '
       'currents do not show (the reading is wrong), beyond the fit\'s spread', True),
    _R('est_u_bus', 'V', _EST, _BUS_NEEDS, 'beyond: ch. 4 power source against bus sensor',
       'the part of the bus reading\'s deviation from its slow reference that the line '
       'currents confirm (the bus itself changed), beyond the fit\'s spread', True),
)
#: residuals the change detection (CUSUM and GLR on the residual normalized by its threshold,
#: thesis outlook 7.2) watches: the model residuals whose faults are small and persistent
CHANGE_BASES = ('obs_q', 'obs_tau_ext', 'obs_momentum', 'obs_tau_cmd', 'obs_i1', 'obs_i2',
                'obs_i3', 'par_none', 'par_iso_q', 'par_iso_theta_m', 'par_iso_tau_j',
                'lim_i_sum', 'lim_u_dc', 'est_n_rls')
_BASE = {r.name: r for r in RESIDUALS}
RESIDUALS = RESIDUALS + tuple(
    _R(f'{kind}_{b}', '-', _CHG, _BASE[b].needs, f'beyond: 7.2 ({kind.upper()})',
       f'{kind.upper()} statistic of {b} / threshold', _BASE[b].line_only)
    for kind in ('cusum', 'glr') for b in CHANGE_BASES)
#: signal-model methods (thesis 2.2.1.2): order spectra of the motor-side torque balance over
#: theta_m (joint_fdi.core.spectral): bearing wear (locked to the angle) and torque ripple
#: (position-dependent friction: flips with the direction of motion)
_SPEC_NEEDS = (CURRENT, 'motor_encoder', 'link_encoder', 'joint_torque')
RESIDUALS = RESIDUALS + (
    _R('spec_pos_amp', 'N m', _SIG, _SPEC_NEEDS, 'beyond: 2.2.1.2 (order spectrum)',
       'largest order amplitude locked to the motor angle (bearing wear)'),
    _R('spec_dir_amp', 'N m', _SIG, _SPEC_NEEDS, 'beyond: 2.2.1.2 (order spectrum)',
       'largest order amplitude that flips with the direction of motion (torque ripple)'),
)
#: signal-based sensor checks (thesis 2.2.1, 3.2.6; joint_fdi.core.noise_level): the noise level
#: of each analog reading against the model's reference, ln(sigma^ / sigma_ref) -- extra noise
#: raises it, a frozen reading (hold) drops it; (input, group) per check (the line currents and
#: i_q are waveforms at the electrical frequency: their third differences are not the noise)
NOISE_SENSORS = (('tau_j', 'joint_torque'), ('u_dc', 'bus_voltage'))
RESIDUALS = RESIDUALS + tuple(
    _R(f'sig_noise_{s}', '-', _SIG, (g,), 'beyond: 2.2.1, 3.2.6 (noise level)',
       f'ln(noise level of {s} / model reference): extra noise (+), a frozen reading (-)',
       g == 'line_currents')
    for s, g in NOISE_SENSORS) + tuple(
    _R(f'sig_jump_{s}', '-', _SIG, (g,), 'beyond: 2.2.1, 3.2.6 (jump)',
       f'a jump of the {s} reading itself (spike, abrupt offset) / its noise level; a kink of '
       'the motion is none',
       g == 'line_currents')
    for s, g in NOISE_SENSORS)
#: the signal-based checks of the readings (noise levels, then jumps)
NOISE_RESIDUALS = tuple(f'{kind}_{s}' for kind in ('sig_noise', 'sig_jump')
                        for s, _g in NOISE_SENSORS)
RESIDUAL_NAMES = tuple(r.name for r in RESIDUALS)
RESIDUAL_UNITS = tuple(r.unit for r in RESIDUALS)
RESIDUAL_INDEX = {r.name: i for i, r in enumerate(RESIDUALS)}
N_RES = len(RESIDUALS)
(R_LIM_I1, R_LIM_I2, R_LIM_I3, R_LIM_IQ, R_LIM_TJ, R_LIM_DQ, R_LIM_DTHM, R_LIM_ISUM,
 R_EST_K, R_EST_N, R_EST_K_RLS, R_EST_N_RLS,
 R_OBS_TD, R_OBS_TM, R_OBS_TF, R_OBS_TEXT, R_OBS_TCMD, R_OBS_Q, R_OBS_I1, R_OBS_I2, R_OBS_I3,
 R_PAR_NONE, R_PAR_I1, R_PAR_I2, R_PAR_I3, R_PAR_Q, R_PAR_THM, R_PAR_TJ,
 R_LIM_UDC, R_OBS_MOM, R_CHG_MOM, R_EST_UDC,
 R_EST_UBUS) = range(RESIDUAL_INDEX['est_u_bus'] + 1)
#: the residuals the compiled kernel computes (the change statistics follow them)
N_KERNEL = R_EST_UBUS + 1
N_CHANGE = len(CHANGE_BASES)
CHANGE_BASE_INDEX = tuple(RESIDUAL_INDEX[b] for b in CHANGE_BASES)
R_CUSUM0 = RESIDUAL_INDEX[f'cusum_{CHANGE_BASES[0]}']
R_GLR0 = RESIDUAL_INDEX[f'glr_{CHANGE_BASES[0]}']
#: the change statistics (cusum_*, glr_*) and the spectral residuals
CHANGE_SLICE = slice(R_CUSUM0, R_GLR0 + N_CHANGE)
R_SPEC0 = RESIDUAL_INDEX['spec_pos_amp']
R_NOISE0 = RESIDUAL_INDEX['sig_noise_tau_j']
N_SPEC = 2

#: the residuals of the prototype variant (chapter 6: q, theta_m, tau_J and i_q only)
PROTOTYPE_RESIDUALS = tuple(r.name for r in RESIDUALS if not r.line_only)


def unit_suffix(unit: str) -> str:
    """A unit as a name suffix: 'N m/rad' -> 'nm_per_rad'."""
    s = unit.replace('N m', 'nm').replace('rad/s', 'rad_s').replace('/', '_per_')
    s = s.replace(' ', '').replace('^', '').replace('-', '')
    return s.lower()


def labelled_name(res: Residual) -> str:
    """Residual name with its unit, as published: 'obs_q_rad', 'est_n' (dimensionless)."""
    suffix = unit_suffix(res.unit)
    return f'{res.name}_{suffix}' if suffix else res.name


@dataclass(frozen=True)
class Availability:
    """Which residuals can run on the groups a recording has, and why the others cannot."""

    groups: tuple             # available group names
    current: str              # 'line', 'iq' or '' (no torque current)
    enabled: tuple            # residual names that run
    missing: dict             # residual name -> reason it cannot run

    def report(self) -> str:
        """Human-readable statement of what runs and what does not."""
        lines = [f'signals: {", ".join(self.groups) or "none"}; torque current from: '
                 f'{self.current or "none"}',
                 f'residuals evaluated ({len(self.enabled)}): {", ".join(self.enabled)}']
        for name, why in self.missing.items():
            lines.append(f'not evaluated: {name}: {why}')
        return '\n'.join(lines)


def availability(groups: set | tuple | list, current_source: str = 'auto') -> Availability:
    """Decide which residuals run on the available signal groups.

    ``current_source`` 'auto' uses the line currents when present, else the DSP's i_q.
    """
    have = set(groups)
    unknown = have - set(GROUP_NAMES)
    if unknown:
        raise ValueError(f'unknown signal group {sorted(unknown)[0]!r} (known: {GROUP_NAMES})')
    if current_source == 'line' or (current_source == 'auto' and 'line_currents' in have):
        current = 'line' if 'line_currents' in have else ''
    elif current_source in ('iq', 'auto'):
        current = 'iq' if 'i_q' in have else ''
    else:
        raise ValueError(f'current_source must be auto, line or iq, got {current_source!r}')
    enabled, missing = [], {}
    for r in RESIDUALS:
        lacks = []
        for g in r.needs:
            if g == CURRENT:
                if not current:
                    want = {'line': 'line_currents', 'iq': 'i_q'}.get(current_source,
                                                                      'line_currents or i_q')
                    lacks.append(want)
            elif g not in have:
                lacks.append(g)
        if lacks:
            missing[r.name] = 'needs ' + ', '.join(sorted(set(lacks)))
        else:
            enabled.append(r.name)
    return Availability(groups=tuple(g for g in GROUP_NAMES if g in have), current=current,
                        enabled=tuple(enabled), missing=missing)


def residual_groups(res: Residual, current: str) -> tuple:
    """Group indices a residual depends on, with the torque current resolved."""
    out = []
    for g in res.needs:
        if g == CURRENT:
            if current == 'line':
                out.append(G_I)
            elif current == 'iq':
                out.append(G_IQ)
        else:
            out.append(GROUP_NAMES.index(g))
    return tuple(out)
