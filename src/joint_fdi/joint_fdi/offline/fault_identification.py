"""Fault identification: onset time, kind and size of the fault the FDI isolated.

Thesis 2.2.2 asks the diagnosis for the "type, size, location and time" of a fault and the
outlook 7.2 for more than fixed thresholds; here, once the isolation named a component,
:func:`identify_fault` estimates when the fault began and how large it is from what the FDI
itself sees -- the measured inputs ``u``, its residuals, flags and verdicts and its model
(:class:`joint_fdi.core.params.FdiParams`), never the plant state or the injected faults.

**Deviation signals** (~0 while healthy; one per hypothesis, in the suspect's unit):

- position and torque sensors: the output observer 5.23/5.46, ``obs_q = theta_m/N - D(tau_J) -
  q``, written for each sensor -- q: ``e = -obs_q`` (rad); theta_m: ``e = N obs_q`` (rad);
  tau_J: ``e = tau_J - S(theta_m/N - q)`` (N m; the redundancy 5.54, S the FDI's spring, D its
  inverse: exact for the nonlinear spring);
- line-current sensor k: the signed sum ``e = i1 + i2 + i3`` (5.7, A);
- friction: the friction observer ``tau_f^`` (5.21, motor) or ``tau_ext^`` (5.22, link) minus
  its healthy model ``a tanh(v/v_s) + b v + c_acc a_v (+ c)`` (Coulomb a >= 0, viscous b >= 0,
  an inertia term, a constant only with motion both ways) fitted before the onset, passed
  through the residual's own filters (the kernel's 25 Hz low-pass, the observer's lag).

**Fault models** after the change sample j, on a baseline over the whole window (a constant, and
where it earns its parameter by BIC a slope on the healthy structure -- obs_q follows the joint
torque through the gear's hysteresis): offset ``e = c``; gain ``e = (1 - 1/g) y`` (``y = g x``
regressed on the measured signal, which carries no noise of the other sensors: no
errors-in-variables bias); drift ``e = rate (t - t_j)``; friction factor ``e = (G - 1) h0``.
For every model the residual sum of squares is profiled over every change sample from the window
start up to the first verdict (closed form, reverse cumulative sums): the least-squares change
time is the maximum-likelihood (GLR) change time for Gaussian noise and may precede the first
flag.  The model is chosen by BIC (sample count corrected for the lag-1 autocorrelation of the
fit residual, which also inflates the standard errors; the simplest of the models within 2 wins);
the onset interval holds the change times within the 95 % likelihood-ratio bound.  A sensor
output frozen while the relation breaks is a ``hold`` (``zero`` at 0); a motor or link that
stops while it is driven is ``stuck`` (its friction factor is then only a lower bound).

**Hypotheses** follow the verdict: a sensor -> its own; ``position_torque_sensors`` -> q,
theta_m, tau_J; ``inverter_motor`` -> the three current sensors (the isolation may blame the
inverter for a current sensor); ``mechanics`` (the position sensors agree) -> motor and link
friction and the torque sensor, which the mechanics residuals read directly; ``unknown`` -> all;
a set verdict (``a|b``) -> its first, most suspected member's.
Hypotheses on one relation (obs_q; the current sum) compete by BIC of their fit residuals in the
relation's common unit; those within 10 (no decisive difference: an offset on q shifts obs_q
exactly like one on theta_m) are returned as ``alternatives``.  Across relations the largest
change (in units of the residual's healthy spread) among the adequate models wins -- those that
explain >= 80 % of the change and exceed the healthy spread; a torque-sensor fault must also
appear in tau_ext^, which reads tau_J directly.  Without an adequate model the class is
``unknown``, with the onset of a mean change of the first flagged residual.  A communication
verdict gives the share of missing samples.

Only the evaluation (:func:`joint_fdi.evaluation.campaign.records.summarize_identification`)
compares the estimate with the injected fault.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
import math

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.isolation import GENERIC, SEP, is_verdict, members
from joint_fdi.core.params import FdiParams
from joint_fdi.core.signals import (
    GROUP_NAMES, IN_TAU_J, N_GROUPS, N_IN, N_RES, RESIDUAL_INDEX, RESIDUAL_NAMES,
)
from joint_fdi.offline.fault_hypotheses import (
    DECISIVE, HYPOTHESES, MIN_POST, UNIT, HypothesisResult, fit_hypothesis, friction_hypothesis,
    sensor_hypotheses,
)
from joint_fdi.offline.onset_fit import MIN_PRE, bic, fit_model
from joint_fdi.offline.vectorized_model import svf_lowpass

#: a model is adequate when it explains this share of the change (variance beyond the noise)
ADEQUATE = 0.8
#: ... and the change (rms after the onset) is at least the residual's healthy spread: smaller
#: ones are side effects of the fault elsewhere (a friction fault shifts obs_q a little)
MIN_EFFECT = 1.0
UNKNOWN_LOOKBACK_S = 0.25   # s before the first flag searched for the onset of an unknown fault


class FaultIdentificationError(ValueError):
    """Bad input to the fault identification (shapes, times, verdict names)."""


def finite_or_none(x) -> float | None:
    """``x`` as a float, or None for None, NaN and infinities (for JSON)."""
    return None if x is None or not math.isfinite(float(x)) else float(x)


@dataclass(frozen=True)
class FaultEstimate:
    """What :func:`identify_fault` found out about the isolated fault.

    ``size`` is in ``size_unit`` -- the sensor's unit for an offset, that unit per s for a
    drift, the factor for a gain or friction factor, the held value for a hold, the share of
    missing samples for a message loss; None where the class has no size.  ``bound`` is
    ``'lower'`` when ``size`` is only a lower bound (a stuck motor: its friction is at least
    that).  ``alternatives`` lists ``(component, target, fault_class, size, size_unit,
    std_error)`` of hypotheses the data cannot tell from this one (no decisive BIC difference:
    e.g. an offset on q or on theta_m, which shift obs_q alike).
    """

    component: str            # joint_fdi.core.isolation.COMPONENTS, or the verdict when ambiguous
    target: str               # q, theta_m, tau_j, i1..i3, motor, link, a signal group, or ''
    fault_class: str          # one of fault_hypotheses.CLASSES
    size: float | None
    size_unit: str
    std_error: float | None
    onset_s: float
    onset_interval_s: tuple
    first_flag_s: float
    residual: str             # the deviation signal the estimate rests on
    explained: float | None   # share of the deviation's variance the model explains
    verdict: str              # the FDI's verdict the identification started from
    text: str
    bound: str = ''
    alternatives: tuple = ()

    def to_dict(self) -> dict:
        """Plain, JSON-serializable mapping (NaN as None)."""
        d = asdict(self)
        d['onset_interval_s'] = [finite_or_none(x) for x in self.onset_interval_s]
        d['alternatives'] = [list(a) for a in self.alternatives]
        for k in ('size', 'std_error', 'onset_s', 'first_flag_s', 'explained'):
            d[k] = finite_or_none(d[k])
        return d


# ----------------------------------------------------------------------------- the episode
def _check(t, u, valid, residuals, flags, verdict, params):
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise FaultIdentificationError(f't must be 1-D with at least 2 samples, got shape '
                                       f'{t.shape}')
    if not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0.0):
        raise FaultIdentificationError('t must be finite and strictly increasing')
    n = t.size
    shapes = {'u': (u, (n, N_IN)), 'valid': (valid, (n, N_GROUPS)),
              'residuals': (residuals, (n, N_RES)), 'flags': (flags, (n, N_RES))}
    arrays = {}
    for name, (a, shape) in shapes.items():
        a = np.asarray(a)
        if a.shape != shape:
            what = {'u': 'inputs', 'valid': 'groups'}.get(name, 'residuals')
            raise FaultIdentificationError(f'{name} must have shape {shape} (samples x '
                                           f'{what}), got {a.shape}')
        arrays[name] = a
    if len(verdict) != n:
        raise FaultIdentificationError(f'verdict must have one entry per sample ({n}), got '
                                       f'{len(verdict)}')
    bad = next((v for v in verdict if not is_verdict(v)), None)
    if bad is not None:
        raise FaultIdentificationError(f'unknown verdict {bad!r} (known: '
                                       "isolation.COMPONENTS, sets of them joined by '|', or "
                                       "'' for none)")
    if not isinstance(params, FdiParams):
        raise FaultIdentificationError(f'params must be FdiParams, got {type(params).__name__}')
    return (t, arrays['u'].astype(np.float64), arrays['valid'],
            arrays['residuals'].astype(np.float64), arrays['flags'].astype(bool),
            tuple(_most_suspected(v) for v in verdict))


def _most_suspected(verdict: str) -> str:
    """A set verdict's first member (the one the hypotheses start from); others as given."""
    return members(verdict)[0] if SEP in verdict else verdict


def _compatible(a: str, b: str) -> bool:
    """Whether two verdicts may name the same fault (a class and its member, shared suspects)."""
    return (a == b or a in GENERIC.get(b, ()) or b in GENERIC.get(a, ())
            or bool(set(HYPOTHESES.get(a, ())) & set(HYPOTHESES.get(b, ()))))


def _episode(t, verdict, lookback_s: float):
    """The isolated component, the first flag of its episode, and the window [lo, hi].

    The component is the most frequent verdict (a class such as ``position_torque_sensors``
    gives way to the most frequent specific member seen).  Its episode reaches back from the
    component's first verdict over every verdict without a gap (the isolation may name other
    suspects first: a theta_m drift upsets the commutation and looks like a current sensor),
    and over gaps to earlier runs of verdicts that may name the same fault (a current sensor
    flagged, quiet, then called the inverter); the onset is searched up to the episode's first
    verdict, the window starts after the run before it (at most ``lookback_s`` earlier) and
    ends with the component's last verdict.
    """
    seen = [v for v in verdict if v]
    if not seen:
        return None
    count = Counter(seen)
    comp = max(count, key=lambda v: (count[v], -seen.index(v)))
    if comp in GENERIC:
        members = {v: c for v, c in count.items() if v in GENERIC[comp] and v != comp}
        if members:
            comp = max(members, key=lambda v: (members[v], -seen.index(v)))
    same = {comp} | {g for g, members in GENERIC.items() if comp in members}
    inside = np.array([v in same for v in verdict])
    hi = int(np.flatnonzero(inside)[-1])
    # runs of consecutive verdicts; the episode is the run of the component's first verdict and
    # the earlier runs, back to the first that holds no verdict compatible with the component
    busy = np.array([bool(v) for v in verdict], dtype=np.int8)
    edges = np.flatnonzero(np.diff(np.r_[0, busy, 0]))
    runs = list(zip(edges[::2], edges[1::2]))          # [start, end)
    k = next(i for i, (a, b) in enumerate(runs) if inside[a:b].any())
    while k > 0 and any(_compatible(v, comp) for v in verdict[runs[k - 1][0]:runs[k - 1][1]]
                        if v):
        k -= 1
    i_first = int(runs[k][0])
    lo = int(runs[k - 1][1]) if k > 0 else 0
    lo = max(lo, int(np.searchsorted(t, t[i_first] - lookback_s)))
    return comp, i_first, lo, hi


# ----------------------------------------------------------------------------- the API
def identify_fault(t: NDArray[np.float64], u: NDArray[np.float64], valid: NDArray[np.uint8],
                   residuals: NDArray[np.float64], flags: NDArray[np.bool_],
                   verdict: Sequence[str], params: FdiParams,
                   lookback_s: float = 3.0) -> FaultEstimate | None:
    """Onset, kind and size of the fault the FDI isolated; None if it isolated none.

    Parameters
    ----------
    t
        Sample times in s, shape (n,), strictly increasing.
    u
        FDI inputs, shape (n, N_IN), :data:`joint_fdi.core.signals.INPUT_NAMES` order and units.
    valid
        Validity per signal group, shape (n, N_GROUPS).
    residuals, flags
        The FDI's residuals (NaN: not evaluated) and flags, shape (n, N_RES).
    verdict
        The FDI's verdict per sample (:data:`joint_fdi.core.isolation.COMPONENTS`, '' = none).
    params
        The FDI's model.
    lookback_s
        How far before the first verdict (s) the analysis window (and the onset search) reaches.

    Returns
    -------
    FaultEstimate or None
        None when no sample has a verdict.

    Raises
    ------
    FaultIdentificationError
        On inputs of the wrong shape, times that do not increase, unknown verdicts.
    """
    t, u, valid, res, flags, verdict = _check(t, u, valid, residuals, flags, verdict, params)
    if not (isinstance(lookback_s, (int, float)) and lookback_s > 0.0):
        raise FaultIdentificationError(f'lookback_s must be > 0 s, got {lookback_s!r}')
    ep = _episode(t, verdict, float(lookback_s))
    if ep is None:
        return None
    comp, i_first, lo, hi = ep
    if comp.startswith('comm:'):
        return _message_loss(comp, t, valid, lo, i_first, hi)
    results = []
    targets = HYPOTHESES.get(comp, ())
    for h in sensor_hypotheses([tg for tg in targets if tg in UNIT], u, res, params):
        r = fit_hypothesis(h, t, u, lo, i_first, hi)
        if r is not None and h.target == 'tau_j':
            seen = _seen_by_link(r, t, u, res, params, lo, hi)
            if seen is False:
                continue              # tau_ext^ contradicts it
            r = replace(r, confirmed=bool(seen))
        if r is not None:
            results.append(r)
    for tg in (tg for tg in targets if tg in ('motor', 'link')):
        j_end, r = i_first, None
        for _ in range(2):        # healthy model before the first flag, then before the onset
            h = friction_hypothesis(tg, t, u, res, params, lo, j_end, hi)
            r_new = fit_hypothesis(h, t, u, lo, i_first, hi) if h is not None else None
            if r_new is None:
                break
            r = r_new
            j_end = int(np.searchsorted(t, r.interval[0]))     # the earliest plausible onset
        if r is not None:
            results.append(r)
    return _choose(comp, results, t, res, flags, lo, i_first, hi)


def _adequate(r: HypothesisResult) -> bool:
    """The model explains the change, and the change exceeds the residual's healthy spread."""
    return r.explained >= ADEQUATE and r.effect >= MIN_EFFECT


def _seen_by_link(r: HypothesisResult, t, u, res, params: FdiParams, lo: int,
                  hi: int) -> bool | None:
    """Whether a torque-sensor fault found in obs_q shows in tau_ext^ (5.22) as well.

    tau_ext^ reads tau_J directly: a sensor fault adds its error one to one, on top of the link
    friction (modelled from before the onset, as for a friction fault).  The least-squares
    factor of the deviation on the predicted error must lie within [0.5, 2].  None: nothing to
    check against (no healthy link model: no motion before the onset).
    """
    if r.cls not in ('offset', 'gain', 'drift') or r.size is None or not math.isfinite(r.size):
        return None
    j0 = int(np.searchsorted(t, r.onset_s))
    link = friction_hypothesis('link', t, u, res, params, lo, j0, hi)
    if link is None:
        return None
    sl = slice(j0, hi + 1)
    tau = u[lo:hi + 1, IN_TAU_J]
    if r.cls == 'offset':
        err = np.full(tau.size, r.size)
    elif r.cls == 'drift':
        err = r.size * np.maximum(t[lo:hi + 1] - r.onset_s, 0.0)
    else:
        err = (1.0 - 1.0 / r.size) * tau if r.size != 0.0 else np.zeros(tau.size)
    err[:j0 - lo] = 0.0
    err = svf_lowpass(err, params.processing.model_filter_hz, float(np.median(np.diff(t))))[0]
    f, e = err[j0 - lo:], link.e[sl]
    ok = np.isfinite(e)
    den = float(f[ok] @ f[ok])
    if ok.sum() < MIN_POST or not den > 0.0:
        return None
    return 0.5 <= float(f[ok] @ e[ok]) / den <= 2.0


def _choose(comp, results, t, res, flags, lo, i_first, hi) -> FaultEstimate:
    first_s = float(t[i_first])
    good = [r for r in results if r.definite or r.evidence >= DECISIVE]
    if not good:
        return _unknown(comp, t, res, flags, lo, i_first, hi)
    by_rel: dict[str, list[HypothesisResult]] = {}
    for r in good:
        by_rel.setdefault(r.hyp.relation, []).append(r)
    leaders = []
    for rs in by_rel.values():
        lead = min(rs, key=lambda r: (-r.definite, r.cbic))
        ties = [r for r in rs if r is not lead and not r.definite
                and r.cbic - lead.cbic < DECISIVE]
        leaders.append((lead, ties))
    # across relations: physical evidence first, then among the models that explain the change
    # one that a second relation confirms (a tau_J fault seen in obs_q and in tau_ext^: a
    # friction observer absorbs it too, as a friction change), then the largest change in units
    # of its residual's healthy spread (a side effect, such as the obs_q shift of a friction
    # fault, is smaller); a model that explains only part of a change is no match
    lead, ties = max(leaders, key=lambda lt: (lt[0].definite, _adequate(lt[0]),
                                              _adequate(lt[0]) and lt[0].confirmed,
                                              lt[0].effect if _adequate(lt[0])
                                              else lt[0].explained))
    if not lead.definite and not _adequate(lead):
        return _unknown(comp, t, res, flags, lo, i_first, hi, partial=lead)
    fn = finite_or_none
    alts = tuple((r.hyp.component, r.hyp.target, r.cls, fn(r.size), _unit(r), fn(r.se))
                 for r in ties)
    alts += tuple((lead.hyp.component, lead.hyp.target, cls, fn(size),
                   _unit(replace(lead, cls=cls)), fn(se)) for cls, size, se in lead.also)
    component = lead.hyp.component
    if ties:          # the data cannot tell these apart: name the class they belong to
        comps = {lead.hyp.component} | {r.hyp.component for r in ties}
        if comps <= GENERIC['position_torque_sensors']:
            component = 'position_torque_sensors'
        elif all(c.startswith('current_sensor_') for c in comps):
            component = 'current_sensors'
        else:
            component = comp
    unit = _unit(lead)
    text = _text(component, lead, unit, first_s, alts)
    return FaultEstimate(
        component=component, target=lead.hyp.target,
        fault_class=lead.cls, size=lead.size, size_unit=unit, std_error=lead.se,
        onset_s=lead.onset_s, onset_interval_s=lead.interval, first_flag_s=first_s,
        residual=lead.hyp.residual, explained=lead.explained, verdict=comp, text=text,
        bound=lead.bound, alternatives=alts)


def _unit(r: HypothesisResult) -> str:
    if r.cls in ('offset', 'hold', 'zero'):
        return r.hyp.unit
    if r.cls == 'drift':
        return f'{r.hyp.unit}/s'
    return '-'


def _fmt(x: float | None) -> str:
    return '-' if x is None or not math.isfinite(x) else f'{x:.4g}'


def _text(component: str, r: HypothesisResult, unit: str, first_s: float, alts: tuple) -> str:
    h = r.hyp
    where = f'{h.target} friction' if h.relation.startswith('friction') else h.target
    u = '' if unit == '-' else f' {unit}'
    if r.cls == 'hold':
        what = f'output held at {_fmt(r.size)}{u}'
    elif r.cls == 'zero':
        what = 'output zero'
    elif r.cls == 'stuck':
        what = (f'{h.target} stuck although driven: friction factor >= {_fmt(r.size)} '
                '(or blocked)')
    else:
        what = f'{r.cls.replace("_", " ")} {_fmt(r.size)}{u} +- {_fmt(r.se)}'
    line = (f'{component} ({where}): {what} from {r.onset_s:.3f} s [{r.interval[0]:.3f}, '
            f'{r.interval[1]:.3f}] (first flag {first_s:.3f} s; residual {h.residual}')
    if r.cls not in ('hold', 'zero', 'stuck'):
        line += f', explains {100.0 * r.explained:.1f} %'
    line += ')'
    if alts:
        line += '; as well explained by: ' + ', '.join(
            f'{a[1]} {a[2]} {_fmt(a[3])}{"" if a[4] == "-" else " " + a[4]}' for a in alts)
    return line


def _unknown(comp, t, res, flags, lo, i_first, hi,
             partial: HypothesisResult | None = None) -> FaultEstimate:
    """No model explains the change: the onset from a mean change of the first flagged residual.

    The change is searched at most ``UNKNOWN_LOOKBACK_S`` before the first flag (a residual that
    follows the motion has other "changes" further back) and must be decisive (BIC), else the
    onset is the first flag.  ``partial``: the best model, which explains too little.
    """
    names = [RESIDUAL_NAMES[i] for i in np.flatnonzero(flags[i_first])]
    later = np.flatnonzero(flags[i_first:hi + 1].any(axis=0))
    if not names and later.size:
        names = [RESIDUAL_NAMES[later[0]]]
    onset, interval, used = float(t[i_first]), (float(t[i_first]), float(t[i_first])), ''
    start = max(lo, int(np.searchsorted(t, t[i_first] - UNKNOWN_LOOKBACK_S)))
    for name in names:
        x = res[:, RESIDUAL_INDEX[name]]
        idx = np.arange(start, hi + 1)
        idx = idx[np.isfinite(x[idx])]
        j_hi = min(int(np.searchsorted(idx, i_first, side='right')) - 1,
                   idx.size - MIN_POST - 1)
        if j_hi < MIN_PRE:
            continue
        xs = x[idx].astype(np.float64)
        f = fit_model('offset', t[idx], xs, np.ones(idx.size), MIN_PRE, j_hi)
        if f is None:
            continue
        xc = xs - xs.mean()
        if bic(float(xc @ xc), idx.size, f.n_eff, 2) - bic(f.rss, idx.size, f.n_eff, 3) \
                >= DECISIVE:
            onset, interval, used = float(t[idx[f.j]]), f.interval, name
            break
    text = (f'{comp}: no offset, gain, drift or friction model explains the change; onset '
            f'{onset:.3f} s [{interval[0]:.3f}, {interval[1]:.3f}]'
            + (f' from a mean change of {used}' if used else ' = first verdict')
            + f' (first flag {t[i_first]:.3f} s)')
    if partial is not None:
        h = partial.hyp
        text += (f'; best partial model: {h.target} {partial.cls.replace("_", " ")} '
                 f'{_fmt(partial.size)} on {h.residual}, explains '
                 f'{100.0 * partial.explained:.0f} % of the change')
    return FaultEstimate(component=comp, target='', fault_class='unknown', size=None,
                         size_unit='', std_error=None, onset_s=onset, onset_interval_s=interval,
                         first_flag_s=float(t[i_first]), residual=used, explained=None,
                         verdict=comp, text=text)


def _message_loss(comp, t, valid, lo, i_first, hi) -> FaultEstimate:
    group = comp.split(':', 1)[1]
    gap = valid[lo:hi + 1, GROUP_NAMES.index(group)] == 0
    j0 = int(np.argmax(gap)) if gap.any() else i_first - lo
    share = float(np.mean(gap[j0:]))
    m = gap.size - j0
    se = math.sqrt(share * (1.0 - share) / m) if m > 0 else None
    onset = float(t[lo + j0])
    text = (f'{comp}: {100.0 * share:.1f} % of the samples missing from {onset:.3f} s '
            f'(first verdict {t[i_first]:.3f} s)')
    return FaultEstimate(component=comp, target=group, fault_class='message_loss', size=share,
                         size_unit='-', std_error=se, onset_s=onset,
                         onset_interval_s=(onset, onset), first_flag_s=float(t[i_first]),
                         residual=f'valid[{group}]', explained=None, verdict=comp, text=text)
