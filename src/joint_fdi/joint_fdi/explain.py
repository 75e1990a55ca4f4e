"""Why a fault is or is not detected: evidence from the campaign runs plus the physics.

Two kinds of reasons are put together for the report (:mod:`joint_fdi.report_sections`):

- **evidence**, computed from the summaries of the fault's runs: which residual flagged, how
  steadily, from when; how close the others came to their thresholds (max |r|/threshold after
  the onset); whether a residual could run at all (a missing stream, a signal the variant
  lacks); whether the change detection saw what the fixed thresholds missed; how far the fault
  moved the measured signals (noise levels, :mod:`joint_fdi.observability`);
- **physics**, curated tables of the known systematic causes, with their numbers computed from
  the FDI's model (K, N, k_m), the shipped thresholds and the sensors' resolution: e.g. a tau_J
  fault enters the redundancy only as tau_J/K in q^ (5 N m = 1.7e-4 rad, one link-encoder
  count), or the thesis's own slips (eq. 5.23 divides tau_J by N, eq. 5.46 by K; eq. 6.1 prints
  k_m dq for k_m i_q).

Each curated rule (:data:`CELL_RULES`, :data:`UNOBSERVABLE`, :data:`UNDETECTED`) says when it
applies (thesis table, column, fault kind and target as ``fnmatch`` patterns, ``|`` between
alternatives, and the kind of disagreement) and gives a function of the evidence and the
physics context that returns the text.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fnmatch import fnmatchcase

import numpy as np

from joint_fdi.report import (comm_seen, detected_any, magnitude, observable, peak_ratio,
                              residual_class)
from joint_fdi.signals import RESIDUALS

Ctx = dict
Ev = dict


# ----------------------------------------------------------------------------- context
def physics_context(levels: dict | None = None) -> Ctx:
    """Numbers the reasons quote: FDI model, shipped thresholds, sensor levels.

    ``levels``: the noise / resolution level per measured signal the campaign used
    (``campaign.json``); the reference sensors' values when absent.
    """
    from joint_fdi.params import load_fdi_params
    from joint_fdi.signals import RESIDUAL_NAMES
    from joint_fdi.thresholds import Thresholds
    fp = load_fdi_params()
    m = fp.model
    thr = Thresholds.load()
    lv = {'q': 2 * math.pi / 36000, 'theta_m': 2 * math.pi / 20000, 'tau_j': 0.03,
          'i1': 0.03, 'i_q': 0.03, 'u_dc': 0.02}
    lv.update(levels or {})
    src = list(thr.sources)
    n_runs = len(src) - 1 if src and str(src[0]).startswith('command') else len(src)
    return {'K': float(m.stiffness_nm_per_rad), 'N': float(m.gear_ratio),
            'k_m': float(m.torque_constant_nm_per_a), 'd': float(m.damping_nms_per_rad),
            'f_vel': float(fp.processing.velocity_filter_hz), 'margin': float(thr.margin),
            'n_calib': n_runs, 'dynamic': bool(getattr(thr, 'dynamic', False)),
            'align_window_s': float(fp.processing.align_window_s),
            'u_dc_v': float(m.bus_voltage_v),
            'thr': {n: float(thr.values[i]) for i, n in enumerate(RESIDUAL_NAMES)},
            'ffm': {n: float(thr.fault_free_max[i]) for i, n in enumerate(RESIDUAL_NAMES)},
            'levels': lv}


# ----------------------------------------------------------------------------- evidence
def _class_of(s: dict, names: Sequence[str]) -> str:
    cls = [residual_class(s, n) for n in names]
    if all(c == 'n/a' for c in cls):
        return 'n/a'
    for c in ('steady', 'peak'):
        if c in cls:
            return c
    return 'none'


def _fixed_ratio(s: dict, name: str) -> float | None:
    """max |r| / fixed threshold after the onset (None: not recorded)."""
    v = (s.get('peak_ratio') or {}).get(name)
    return v[2] if v and len(v) > 2 else None


def _first_flag(s: dict, names: Sequence[str]) -> tuple[str, float] | None:
    best = None
    for n in names:
        d = ((s.get('residuals') or {}).get(n) or {}).get('delay_s')
        if d is not None and (best is None or d < best[1]):
            best = (n, float(d))
    return best


def _med(xs: Sequence[float]) -> float | None:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.median(xs)) if xs else None


def change_residuals(base: str) -> tuple[str, ...]:
    """The change-detection statistics (method ``change``) watching residual ``base``."""
    return tuple(r.name for r in RESIDUALS if r.method == 'change'
                 and r.name.split('_', 1)[-1] == base)


def evidence(runs: Sequence[dict], names: Sequence[str]) -> Ev:
    """What the runs of one fault show about the residuals ``names`` (one thesis column)."""
    cls = [_class_of(s, names) for s in runs]
    firsts = [f for f in (_first_flag(s, names) for s in runs) if f]
    ratios = [max((peak_ratio(s, n) for n in names if peak_ratio(s, n) is not None),
                  default=None) for s in runs]
    fixed = [max((_fixed_ratio(s, n) for n in names if _fixed_ratio(s, n) is not None),
                 default=None) for s in runs]
    dyn_only = sum(1 for s, fx in zip(runs, fixed) if fx is not None and fx <= 1.0
                   and _class_of(s, names) in ('steady', 'peak'))
    by_res = {}
    for n in names:
        c = [residual_class(s, n) for s in runs]
        by_res[n] = (sum(x == 'steady' for x in c), sum(x in ('steady', 'peak') for x in c))
    best_res = max(names, key=lambda n: (by_res[n][0], by_res[n][1])) if names else None
    change = {}
    for n in names:
        for c in change_residuals(n):
            k = [residual_class(s, c) for s in runs]
            if any(x != 'n/a' for x in k):
                change[c] = (sum(x == 'steady' for x in k), sum(x in ('steady', 'peak')
                                                             for x in k))
    comm = {}
    for s in runs:
        for g, share in (s.get('comm_after') or {}).items():
            comm[g] = max(comm.get(g, 0.0), float(share))
    obs = [s.get('observability') for s in runs if isinstance(s.get('observability'), dict)]
    sig_dev: dict[str, list] = {}
    for o in obs:
        for name, e in (o.get('signals') or {}).items():
            if e.get('ratio') is not None:
                sig_dev.setdefault(name, []).append((e['max_dev'], e['ratio']))
    strongest = most_common([o.get('strongest') for o in obs if o.get('strongest')])
    return {
        'n': len(runs), 'steady': sum(c == 'steady' for c in cls),
        'seen': sum(c in ('steady', 'peak') for c in cls), 'na': all(c == 'n/a' for c in cls),
        'residual': best_res, 'by_residual': by_res,
        'delay_ms': None if not firsts else 1e3 * float(np.median([d for _, d in firsts])),
        'first_residual': most_common([n for n, _ in firsts]),
        'ratio_med': _med([r for r in ratios if r is not None]),
        'ratio_max': max((r for r in ratios if r is not None), default=None),
        'fixed_ratio_max': max((r for r in fixed if r is not None), default=None),
        'dyn_only': dyn_only,
        'change': change, 'comm': comm, 'comm_seen': sum(comm_seen(s) for s in runs),
        'observable': sum(bool(observable(s)) for s in runs), 'n_obs_known': len(obs),
        'strongest': strongest,
        'signal': {k: (_med([d for d, _ in v]), _med([r for _, r in v]))
                   for k, v in sig_dev.items()},
        'magnitude': most_common([magnitude(s) for s in runs if magnitude(s) is not None]),
        'detected_any': sum(detected_any(s) for s in runs),
    }


def most_common(xs: Sequence):
    """The most frequent element (None for none)."""
    xs = [x for x in xs if x is not None]
    return Counter(xs).most_common(1)[0][0] if xs else None


def _f(x: float | None, spec: str = '.3g') -> str:
    return '-' if x is None else format(x, spec)


def evidence_text(status: str, ev: Ev) -> str:
    """One sentence of evidence for a cell where ours and the thesis differ."""
    n = ev['n']
    res = ev['residual']
    if status in ('ours_detects', 'partial'):
        st, se = ev['by_residual'].get(res, (0, 0))
        how = f'steady in {st}/{n}' if st else f'a short peak in {se}/{n}'
        if status == 'partial' and st and st * 2 < n:
            how = f'steady in only {st}/{n} (a short peak in {se - st})'
        first = ev['first_residual'] or res
        return (f'ours: `{res}` {how} runs, first flag {_f(ev["delay_ms"], ".0f")} ms after '
                f'the onset (first: `{first}`), max |r|/threshold {_f(ev["ratio_max"])}.')
    if ev['na']:
        return 'ours: not evaluated on these signals (the variant lacks a stream it needs).'
    parts = []
    missing = {g: v for g, v in ev['comm'].items() if v >= 0.5}
    if missing:
        g, v = max(missing.items(), key=lambda kv: kv[1])
        parts.append(f'ours: the `{g}` stream is missing in {100 * v:.0f} % of the samples '
                     f'after the onset; the residuals that need it are not evaluated meanwhile '
                     f'and the communication check reports `comm:{g}` '
                     f'({ev["comm_seen"]}/{n} runs).')
    else:
        st, se = ev['by_residual'].get(res, (0, 0))
        if se:
            parts.append(f'ours: `{res}` flags only as a short peak, in {se}/{n} runs (less '
                         f'than half): max |r|/threshold {_f(ev["ratio_max"])}.')
        else:
            parts.append(f'ours misses: max |r|/threshold = {_f(ev["ratio_med"], ".2f")} '
                         f'(largest {_f(ev["ratio_max"], ".2f")}) after the onset.')
    for c, (st, se) in ev['change'].items():
        if se:
            parts.append(f'The change detection `{c}` does see it ({"steady" if st else "peak"}'
                         f' in {max(st, se)}/{n} runs).')
            break
    if ev['n_obs_known'] and not ev['observable']:
        s = ev['strongest']
        r = ev['signal'].get(s, (None, None))[1] if s else None
        parts.append(f'No measured signal moved beyond noise (largest: `{s}` '
                     f'{_f(r, ".2g")} x its level).')
    return ' '.join(parts)


# ----------------------------------------------------------------------------- curated rules
def _match(pattern: str, value: str) -> bool:
    return any(fnmatchcase(value, p) for p in pattern.split('|'))


@dataclass(frozen=True)
class Rule:
    """A curated reason: where it applies and the text (a function of evidence and context)."""

    text: Callable[[Ev, Ctx], str]
    tables: str = '*'
    columns: str = '*'
    kinds: str = '*'
    targets: str = '*'
    status: str = '*'          # agree, partial, ours_detects, ours_misses

    def applies(self, table: str, column: str, key: tuple[str, str], status: str) -> bool:
        """Whether the rule speaks about this cell (``'*'`` arguments match any pattern)."""
        return all(value == '*' or _match(pattern, value) for pattern, value in (
            (self.tables, table), (self.columns, column), (self.kinds, key[0]),
            (self.targets, key[1]), (self.status, status)))


def _dev(ev: Ev, signal: str) -> float | None:
    """Median over the runs of the largest change of ``signal`` (signal unit)."""
    d = ev['signal'].get(signal, (None, None))[0]
    if d is None and isinstance(ev.get('magnitude'), (int, float)) and \
            ev.get('kind', '').endswith('offset'):
        return float(ev['magnitude'])
    return d


# --- tau_J
def _tau_j_small(ev: Ev, c: Ctx) -> str:
    dev = _dev(ev, 'tau_j')
    qc = c['levels']['q']
    if dev is None:
        return ('physics: tau_J enters the redundancy only as tau_J/K in q^ and tau_J/N in '
                'the motor balance.')
    return (f'physics: tau_J enters the redundancy only as tau_J/K in q^ = theta_m/N - tau_J/K '
            f'and as tau_J/N in the motor balance; its change of {dev:.3g} N m moves q^ by '
            f'{dev / c["K"]:.2e} rad = {dev / c["K"] / qc:.2f} link-encoder counts '
            f'({qc:.2e} rad; q^ - q threshold {c["thr"]["obs_q"]:.2e} rad) and the motor '
            f'balance by {dev / c["N"]:.3g} N m (parity threshold '
            f'{c["thr"]["par_none"]:.3g} N m); the controller does not read tau_J, so nothing '
            f'else changes.')


def _tau_j_big(ev: Ev, c: Ctx) -> str:
    dev = _dev(ev, 'tau_j')
    if dev is None:
        return 'physics: the whole joint torque is lost from the balances.'
    return (f'physics: the reading lost {dev:.3g} N m (the joint torque at that moment): '
            f'q^ moves by tau_J/K = {dev / c["K"]:.2e} rad = '
            f'{dev / c["K"] / c["levels"]["q"]:.1f} link-encoder counts, tau_ext^ by the '
            f'torque itself and the motor balance by tau_J/N = {dev / c["N"]:.3g} N m -- '
            f'beyond their thresholds ({c["thr"]["obs_q"]:.2e} rad, '
            f'{c["thr"]["obs_tau_ext"]:.3g} N m, {c["thr"]["par_none"]:.3g} N m).')


def _thesis_q_hat(ev: Ev, c: Ctx) -> str:
    return (f'thesis eq. 5.23/6.5 print q^ = theta_m/N - tau_J/N, eq. 5.46 tau_J/K; K is '
            f'right (a torque over a stiffness is an angle) and ours uses it.  With /N a tau_J '
            f'error would move q^ K/N = {c["K"] / c["N"]:.0f} times more (1 N m -> '
            f'{1 / c["N"]:.2e} rad instead of {1 / c["K"]:.2e} rad) -- and so would the '
            f'fault-free joint torque, which a threshold on that form has to cover.')


def _unplugged_tau_j_limit(ev: Ev, c: Ctx) -> str:
    return ('the thesis\'s tau_J limit flagged the unplugged torque sensor: the open analog '
            'input read beyond any joint torque; ours never reads a silent stream as a value '
            '(it reports `comm:joint_torque` at once).')


# --- communication
def _unplugged(ev: Ev, c: Ctx) -> str:
    return ('unplugged here = a silent stream: the FDI never reads a missing signal as a value '
            '-- the residuals that need it are not evaluated and the communication check '
            'names the stream at once -- so only residuals that do not need it can flag (from '
            'the controller reacting). On the prototype the DSP kept feeding the lost signal '
            '(zero or frozen) into every residual.')


def _unplugged_theta(ev: Ev, c: Ctx) -> str:
    return ('without the motor encoder the controller holds its last command: the link drifts '
            'and swings, which the link-side checks (dq, tau_J) see.')


# --- software faults (prototype)
def _typo_6_1(ev: Ev, c: Ctx) -> str:
    return (f'thesis eq. 6.1 prints tau_m^ = k_m dq (a velocity), a typo for k_m i_q; ours '
            f'uses k_m i_q (k_m = {c["k_m"]:.4g} N m/A), so our tau_m^, the friction observer '
            f'and the parity equations built on it see the i_q manipulation.')


def _iq_small(ev: Ev, c: Ctx) -> str:
    dev = _dev(ev, 'i_q')
    if dev is None:
        return 'physics: i_q enters only tau_m^ = k_m i_q.'
    return (f'physics: i_q enters only tau_m^ = k_m i_q: its change of {dev:.3g} A is '
            f'{c["k_m"] * dev:.3g} N m of motor torque, against the parity threshold '
            f'{c["thr"]["par_none"]:.3g} N m and the tau_m^ threshold '
            f'{c["thr"]["obs_tau_m"]:.3g} N m (the largest fault-free torque x '
            f'{c["margin"]:g}); an amplification\'s change scales with the current the '
            f'trajectory draws.')


def _fig_6_4(ev: Ev, c: Ctx) -> str:
    return ('thesis Fig. 6.4 shows this very residual (parity, no isolation) for "shutdown '
            'i_q": a clearly visible change that stayed under the threshold, which the '
            'unmodelled hysteresis of the prototype\'s torque sensor had pushed up ("often a '
            'fault could not be detected although a change of the signals was clearly '
            'visible"); ours has no such model error in its calibration.')


def _not_fed_back(ev: Ev, c: Ctx) -> str:
    return ('a software manipulation is not fed back to the controller (thesis Table 6.2, '
            'Fig. 6.3; ours the same): the motion does not change, only residuals that read '
            'the manipulated signal can react.')


# --- position sensors and the controller
def _controller_reacts(ev: Ev, c: Ctx) -> str:
    return ('the controller is a motor-position PD on the theta_m it receives (eq. 4.14): a '
            'theta_m fault changes the motion, the currents and tau_J themselves, beyond '
            'their fault-free range.')


def _limit_margin(ev: Ev, c: Ctx) -> str:
    return (f'a limit check flags whatever drives its signal beyond {c["margin"]:g} x the '
            f'largest fault-free value of the {c["n_calib"]} calibration runs (|i_k| '
            f'{c["thr"]["lim_i1"]:.3g} A, |tau_J| {c["thr"]["lim_tau_j"]:.3g} N m, |dq| '
            f'{c["thr"]["lim_dq"]:.3g} rad/s); the thesis adapted its limits "to the power of '
            f'noise, the measurement range and the physical model" (5.1) and reports no '
            f'detection by |i_k| at all and by tau_J only of the blocked link.')


def _dtheta_small(ev: Ev, c: Ctx) -> str:
    return (f'physics: theta_m turns {c["N"]:g} times faster than the link: the dtheta_m '
            f'limit ({c["thr"]["lim_dtheta_m"]:.3g} rad/s, the fastest fault-free motor speed '
            f'x {c["margin"]:g}) is far above the velocity peak a step of the reading makes '
            f'through the FDI\'s {c["f_vel"]:g} Hz velocity filter (thesis 5.1: "faults on '
            f'theta_m must be significantly higher than those on q in order to be noticed").')


def _index_correction(ev: Ev, c: Ctx) -> str:
    return ('our decoder\'s index correction snaps the lost counts back at the next Z flank: '
            'a jump of the reading, i.e. a velocity peak; the thesis\'s simple decoder never '
            'corrected the offset (4.2.1), so its reading drifted without a jump.')


def _tau_d_q(ev: Ev, c: Ctx) -> str:
    return ('ours: the friction observer in motor coordinates subtracts (tau_J + tau_D^)/N '
            '(eq. 5.21 corrected), and tau_D^ = d (dtheta_m/N - dq) reads dq: a jump of q is '
            'a short tau_f^ transient; the thesis\'s form has no q in it (Table 5.4).')


def _tau_ext_ddq(ev: Ev, c: Ctx) -> str:
    return ('ours takes ddq in tau_ext^ from q^ = theta_m/N - tau_J/K (the motor encoder is '
            '90 times finer at the link than the link encoder; the thesis itself warns that '
            'q cannot be differentiated twice on hardware): theta_m enters tau_ext^ directly, '
            'q only through tau_D^ and the gravity model.')


def _line_observer_theta(ev: Ev, c: Ctx) -> str:
    return ('the line-current observer computes the BEMF lambda(theta_m) dtheta_m and the '
            'commutation from the motor encoder (5.26): a theta_m fault is a wrong BEMF, '
            'every line-current residual reacts; the thesis lists only current-sensor, '
            'inverter and BLDC faults for it.')


def _gear_break_q(ev: Ev, c: Ctx) -> str:
    return ('with the gear broken tau_J = 0 and theta_m/N runs away from q: q^ - q = '
            'theta_m/N - q grows; the thesis\'s q^ (5.23) would do the same, its Table 5.3 '
            'lists only sensor faults for it.')


# --- electrical and mechanical faults
def _inverter_ripple(ev: Ev, c: Ctx) -> str:
    return ('in our inverter model a switch that stays open or closed distorts its phase\'s '
            'current every electrical period: current peaks beyond the largest fault-free '
            'ones and a torque ripple that reaches tau_J and the motor-link motion; the thesis '
            'saw only "small deviations" of tau_m (Figs. 4.24-4.26) and no limit or torque '
            'observer crossed.')


def _more_torque(ev: Ev, c: Ctx) -> str:
    return ('a blocked link or motor, more friction or a ripple make the controller demand '
            'more torque than at any fault-free moment: the currents and tau_m^ = k_m i_q '
            'leave their fault-free range.')


def _tau_f_relative(ev: Ev, c: Ctx) -> str:
    return (f'ours: the friction observer in motor coordinates (tau_J/N and the damping, eq. '
            f'5.21 corrected); the thesis subtracts tau_J itself (eq. 5.21/6.2), a model error '
            f'of about tau_J (tens of N m) that its threshold had to cover ("set very high", '
            f'6.4) -- ours has a fault-free peak of {c["ffm"]["obs_tau_f"]:.3g} N m, so a '
            f'change of friction or torque shows.')


def _tau_m_relative(ev: Ev, c: Ctx) -> str:
    return (f'tau_m^ = k_m i_q against a threshold at the largest fault-free motor torque x '
            f'{c["margin"]:g} ({c["thr"]["obs_tau_m"]:.3g} N m): a fault that raises the '
            f'torque demand crosses it; the thesis found tau_m^ "not well suited" with its '
            f'thresholds.')


def _friction_size(ev: Ev, c: Ctx) -> str:
    mag = ev.get('magnitude')
    size = f'x {mag:g}' if isinstance(mag, (int, float)) else 'a fixed factor'
    return (f'ours multiplies the motor friction by {size} from the onset; the prototype\'s '
            f'friction gain was a hand braking the motor, "not specified precisely regarding '
            f'the time of appearance or ... the quantity" (6.3).')


def _parity_q(ev: Ev, c: Ctx) -> str:
    return (f'q enters the motor balance only as tau_D^/N = d (dtheta_m/N - dq)/N (d = '
            f'{c["d"]:g} N m s/rad): a fault of q moves the balance by d/N = '
            f'{c["d"] / c["N"]:.3g} N m per rad/s of dq error, against its threshold '
            f'{c["thr"]["par_none"]:.3g} N m: a jump of the reading gives a peak, a steady '
            f'fault of q little.')


def _iso_theta_insensitive(ev: Ev, c: Ctx) -> str:
    return (f'isolating theta_m replaces it by N (q + tau_J/K): N = {c["N"]:g} times the link '
            f'encoder\'s count ({c["N"] * c["levels"]["q"]:.3g} rad at the motor), '
            f'differentiated twice; the thesis found this residual unusable in simulation '
            f'(> 25 % false positives, Fig. 5.6); ours, calibrated for zero false alarms, is '
            f'correspondingly insensitive.')


def _iso_quiet(ev: Ev, c: Ctx) -> str:
    return ('isolating a signal replaces it by its analytical redundancy (5.46, 5.49, 5.54): '
            'that parity equation is blind to the signal\'s faults by construction (thesis '
            '5.4); it can react only to what the fault does to the motion.')


def _dynamic(ev: Ev, c: Ctx) -> str:
    n = ev.get('dyn_only', 0)
    return (f'in {n}/{ev["n"]} runs the flag came only from the operating-point threshold '
            f'(beyond the thesis, outlook 7.2): against the fixed threshold alone -- the '
            f'thesis\'s rule -- the residual peaked at {_f(ev.get("fixed_ratio_max"), ".2f")}.')


def _partial_peak(ev: Ev, c: Ctx) -> str:
    return ('a step of a reading is a transient for residuals that differentiate it (velocity, '
            'damping, acceleration, the friction observer): they flag at the onset and settle; '
            'whether the peak outlasts the steady rule (0.2 s span or 0.1 s flagged) depends '
            'on the size of the step and the motion at that moment.')


#: reasons for a cell of a thesis table where ours and the thesis differ (most specific first)
CELL_RULES: tuple[Rule, ...] = (
    Rule(_unplugged_tau_j_limit, tables='6.3', columns='tau_J', kinds='cable_break',
         targets='joint_torque', status='ours_misses'),
    Rule(_unplugged, kinds='cable_break', status='ours_misses|partial'),
    Rule(_unplugged_theta, kinds='cable_break', targets='motor_encoder',
         status='ours_detects'),
    Rule(_tau_j_big, kinds='software_zero|sensor_zero', targets='tau_j', status='ours_detects'),
    Rule(_tau_j_small, kinds='sensor_*|software_*', targets='tau_j', status='ours_misses'),
    Rule(_thesis_q_hat, columns='q', kinds='sensor_*|software_*|cable_break',
         targets='tau_j|joint_torque'),
    Rule(_fig_6_4, tables='6.5', columns='no isolation', kinds='software_zero', targets='i_q'),
    Rule(_typo_6_1, tables='6.*', columns='tau_m|tau_f|*isolat*', kinds='software_*',
         targets='i_q', status='ours_detects'),
    Rule(_iq_small, kinds='software_*', targets='i_q', status='ours_misses|partial'),
    Rule(_not_fed_back, tables='6.*', kinds='software_*', targets='tau_j|i_q',
         status='ours_misses'),
    Rule(_dynamic, status='ours_detects|partial'),
    Rule(_index_correction, columns='dq', kinds='encoder_line_loss|encoder_skip', targets='q',
         status='ours_detects'),
    Rule(_index_correction, columns='dtheta_m', kinds='encoder_line_loss|encoder_skip',
         targets='theta_m', status='ours_detects'),
    Rule(_dtheta_small, columns='dtheta_m', kinds='sensor_*|software_*',
         targets='theta_m', status='ours_misses'),
    Rule(_tau_d_q, columns='tau_f', kinds='sensor_*|software_*|encoder_*', targets='q',
         status='ours_detects'),
    Rule(_tau_ext_ddq, columns='tau_ext', kinds='sensor_*|software_*|encoder_*',
         targets='q|theta_m'),
    Rule(_line_observer_theta, tables='5.3', columns='i_line', kinds='sensor_*|encoder_*',
         targets='theta_m', status='ours_detects'),
    Rule(_tau_f_relative, columns='tau_f', status='ours_detects'),
    Rule(_controller_reacts, tables='5.*', kinds='sensor_*|encoder_*', targets='theta_m',
         status='ours_detects'),
    Rule(_inverter_ripple, kinds='switch_*|balanced_*|inverter_*', status='ours_detects'),
    Rule(_gear_break_q, columns='q', kinds='gear_break'),
    Rule(_more_torque, kinds='link_blocked|motor_blocked|friction_gain|torque_ripple',
         status='ours_detects'),
    Rule(_tau_m_relative, columns='tau_m', status='ours_detects'),
    Rule(_limit_margin, tables='5.2|6.3', columns='dq|tau_J|i_line|i_q', status='ours_detects'),
    Rule(_friction_size, tables='6.*', kinds='friction_gain'),
    Rule(_parity_q, tables='6.5', columns='no isolation|isolating theta_m|isolating tau_J',
         kinds='software_*|sensor_*', targets='q', status='partial|ours_misses'),
    Rule(_iso_theta_insensitive, columns='isolating theta_m', status='ours_misses|partial'),
    Rule(_iso_quiet, columns='isolating q', targets='q', status='ours_misses'),
    Rule(_iso_quiet, columns='isolating theta_m', targets='theta_m', status='ours_misses'),
    Rule(_iso_quiet, columns='isolating tau_J', targets='tau_j', status='ours_misses'),
    Rule(_partial_peak, status='partial'),
)


def cell_reasons(table: str, column: str, key: tuple[str, str], status: str, ev: Ev,
                 ctx: Ctx, limit: int = 3) -> tuple[str, list[str]]:
    """The evidence sentence and up to ``limit`` curated reasons for one differing cell."""
    ev = dict(ev, kind=key[0])
    out = []
    for rule in CELL_RULES:
        if len(out) >= limit:
            break
        if rule.text is _dynamic and not ev.get('dyn_only'):
            continue
        if rule.applies(table, column, key, status):
            out.append(rule.text(ev, ctx))
    return evidence_text(status, ev), out


# ----------------------------------------------------------------------------- faults
def _reorder(ev: Ev, c: Ctx) -> str:
    return (f'consecutive messages swapped in pairs arrive within the alignment window '
            f'({c["align_window_s"]:g} s): the aligner puts each one back on its stamp, so '
            f'the FDI reads the same samples as without the fault (counted as out_of_order); '
            f'the controller does not read this stream, so the motion does not change.')


def _hold_constant(ev: Ev, c: Ctx) -> str:
    lv = c['levels'].get('u_dc', 0.02)
    return (f'the bus voltage is constant ({c["u_dc_v"]:g} V): a held reading differs from '
            f'the live one by the sensor noise only ({lv:.3g} V), and the drive regulates '
            f'the currents on its own ADC, not on this reading.')


def _generic_unobservable(ev: Ev, c: Ctx) -> str:
    s = ev['strongest']
    if not s:
        return 'the fault changed none of the signals the FDI reads.'
    dev, r = ev['signal'].get(s, (None, None))
    return (f'the largest change of a measured signal is `{s}` by {_f(dev)} '
            f'({_f(r, ".2g")} x its noise / resolution level): at this size and operating '
            f'point the fault does not reach what the FDI measures.')


def _peak_transient(ev: Ev, c: Ctx) -> str:
    return ('a single-sample fault of a reading the controller does not use: it differs from '
            'the fault-free twin in one sample; a short-peak flag (✓*) is all a detection can '
            'give, and a peak within the threshold is not told from noise.')


def _reorder_motor(ev: Ev, c: Ctx) -> str:
    return ('the controller reads the swapped motor-encoder values (the motion changes: '
            'theta_m by the amount shown), but the FDI gets every message back on its stamp: '
            'the measured signals stay consistent with each other, so every model residual '
            'holds for the motion that happened.')


def _generic_undetected(ev: Ev, c: Ctx) -> str:
    s = ev['strongest']
    dev, r = ev['signal'].get(s, (None, None)) if s else (None, None)
    what = f'`{s}` moved by {_f(dev)} ({_f(r, ".3g")} x its level)' if s else \
        'the communication state changed'
    return (f'{what}, but no residual reacts beyond its threshold: the closest came to '
            f'{_f(ev["ratio_max"], ".2f")} of it.')


#: physics of faults no method can see (matched on kind and target)
UNOBSERVABLE: tuple[Rule, ...] = (
    Rule(_reorder, kinds='msg_reorder'),
    Rule(_hold_constant, kinds='sensor_hold|sensor_zero|adc_bit_stuck', targets='u_dc'),
    Rule(_generic_unobservable),
)
#: physics of faults that change a measured signal but that the FDI misses
UNDETECTED: tuple[Rule, ...] = (
    Rule(_tau_j_small, kinds='sensor_*|software_*|torque_*|adc_bit_stuck', targets='tau_j'),
    Rule(_peak_transient, kinds='sensor_peak'),
    Rule(_reorder_motor, kinds='msg_reorder'),
    Rule(_iq_small, kinds='software_*', targets='i_q'),
    Rule(_generic_undetected),
)


def fault_reason(rules: Sequence[Rule], key: tuple[str, str], ev: Ev, ctx: Ctx) -> str:
    """The first rule of ``rules`` matching the fault ``key``, applied."""
    ev = dict(ev, kind=key[0])
    for rule in rules:
        if rule.applies('*', '*', key, '*'):
            return rule.text(ev, ctx)
    return ''
