"""The model tolerances propagated to every residual: the adaptive thresholds' terms.

Adaptive thresholds in the sense of Emami-Naeini et al. 1988 ("Effect of model uncertainty on
failure detection: the threshold selector", IEEE TAC 33(12)) and Ding ("Model-Based Fault
Diagnosis Techniques", ch. 10-11): every residual ``r(p)`` of the compiled kernel is a function
of the model parameters ``p`` and of the measured signals.  For each tolerance entry ``j``
(:mod:`joint_fdi.core.tolerances`) the kernel is run again, next to the nominal one and on the
same samples, with that entry at each bound of its interval (:class:`TolerancePropagation`), and
the threshold applied to a sample is widened by

    ``tol_i(t) = sum_j max_(bounds) |r_i(t; p_j at bound) - r_i(t; p)|``.

For a residual linear in the parameter (``r = r_0 + phi(t) p``, e.g. tau_ext^ in the link
inertia, tau_m^ in the torque constant) this is exactly ``|phi(t)| x`` the larger half-width of
the interval: the regressor evaluated on the measured signals, so the threshold rises only where
the joint's motion makes the parameter matter.  For residuals that pass the parameter through an
observer (the friction observers, the line-current observer, the RLS estimators) the perturbed
copy carries the parameter through the observer's own dynamics.  Summing over the entries is the
worst case over the box of intervals (for an identified covariance: a box containing the
``k_sigma`` ellipsoid, hence conservative).  Entries whose interval does not move the model (an
offset of a signal the recording lacks, a relative spread of a zero field) are skipped.

The friction is no model field (observers estimate it).  Its tolerance acts where a friction
of another size changes the residuals: on tau_f^ by the share of the expected level
(:func:`_friction_term`), and on the parity equations in the window after a motion stops (the
motor sticks, then breaks away the other way: there the parity residuals are the friction
observers' transient, which scales with the friction) by the relative share of themselves
(:func:`friction_relative_gain`; the FDI core adds the same share of the order spectra).

The cost: one kernel step per bound and sample (``python -m joint_fdi.bench.tolerance_cost``
prints it).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
import math

import numba
import numpy as np
from numpy.typing import NDArray

from joint_fdi.core import residual_kernel as kn
from joint_fdi.core.params import FdiParameterError, FdiParams, replace_model
from joint_fdi.core.signals import (
    GROUP_INPUTS, GROUP_NAMES, INPUT_NAMES, N_IN, N_KERNEL, N_RES, R_OBS_TF, R_PAR_I1, R_PAR_NONE,
    R_PAR_Q, R_PAR_THM, R_PAR_TJ,
)
from joint_fdi.core.tolerances import ModelTolerances, Tolerance, ToleranceError

#: time constant (s) of the friction level a friction tolerance without ``level_nm`` scales (a
#: slow tracker of the friction observer's estimate while the motor clearly moves)
FRICTION_LEVEL_TIME_S = 10.0
# friction and hysteresis parameters / state slots
FP_GAIN, FP_REL, FP_T, FP_L, FP_WS, FP_BETA, FP_LEVEL, FP_STICK_N, FP_RHO, FP_K = range(10)
FS_E, FS_F, FS_LEVEL, FS_INIT, FS_SIGN, FS_REST, FS_H, FS_D, FS_DINIT = range(9)
N_FP, N_FS = 10, 9
#: the reversal window (s): from the moment a motion stops (the motor sticks until the applied
#: torque overcomes the static friction, then breaks away) for this long, a parity residual is
#: the friction observers' lag on the friction's change from +F to -F -- its size and how long
#: it lasts scale with the friction (measured on the reference joint: a stick of 50-100 ms, the
#: observer's transient after the breakaway 20-40 ms)
STICK_S = 0.15
#: the residuals a friction change moves: every parity equation (through its friction observer)
FRICTION_RESIDUALS = np.array([R_PAR_NONE, R_PAR_I1, R_PAR_I1 + 1, R_PAR_I1 + 2, R_PAR_Q,
                               R_PAR_THM, R_PAR_TJ], dtype=np.int64)


@dataclass(frozen=True)
class Perturbations:
    """The perturbed kernel copies: one parameter vector and input offset per bound."""

    pvs: NDArray[np.float64]         # (C, P_LEN)
    offsets: NDArray[np.float64]     # (C, N_IN)
    owner: NDArray[np.int64]         # (C,) entry index of each copy
    delta: NDArray[np.float64]       # (C,) the bound minus the model value (entry's unit)
    names: tuple[str, ...]           # entry names (owner indexes these; the friction's last)
    #: friction and hysteresis parameters (FP_* slots); gain 0: no friction tolerance,
    #: FP_RHO 0: no hysteresis
    friction: NDArray[np.float64] = field(default_factory=lambda: np.zeros(N_FP))
    #: (C,) 1 where the copy's input offset follows the hysteresis operator
    hysteresis: NDArray[np.uint8] = field(default_factory=lambda: np.zeros(0, np.uint8))


def perturbations(tol: ModelTolerances, params: FdiParams, current_mode: float,
                  groups: Sequence[str] = GROUP_NAMES) -> Perturbations:
    """The kernel copies of ``tol`` on ``params`` (offsets of inputs not in ``groups`` skipped)."""
    have = {i for g, ins in GROUP_INPUTS.items() if GROUP_NAMES[g] in groups for i in ins}
    pvs, offs, owner, delta, names, hyst = [], [], [], [], [], []
    friction = np.zeros(N_FP)
    for e in tol.entries:
        if e.kind == 'friction':
            friction[:FP_RHO] = _friction_parameters(e, params)[:FP_RHO]
            continue
        if e.input and INPUT_NAMES.index(e.input) not in have:
            continue
        if e.kind == 'hysteresis':
            if friction[FP_RHO] > 0.0:
                raise ToleranceError(f'tolerance {e.name!r}: one hysteresis entry at most')
            friction[FP_RHO] = e.relaxation_rad
            friction[FP_K] = params.model.stiffness_nm_per_rad
        moves = e.values(params)
        if not moves:
            continue
        names.append(e.name)
        for mv in moves:
            pv, off, d = _copy(e, mv, params, current_mode)
            pvs.append(pv)
            offs.append(off)
            owner.append(len(names) - 1)
            delta.append(d)
            hyst.append(1 if e.kind == 'hysteresis' else 0)
    if friction[FP_GAIN] > 0.0:
        names.append(next(e.name for e in tol.entries if e.kind == 'friction'))
    n = len(pvs)
    return Perturbations(pvs=np.array(pvs).reshape(n, kn.P_LEN),
                         offsets=np.array(offs).reshape(n, N_IN),
                         owner=np.array(owner, dtype=np.int64), delta=np.array(delta),
                         names=tuple(names), friction=friction,
                         hysteresis=np.array(hyst, dtype=np.uint8))


def _copy(e: Tolerance, mv: dict, params: FdiParams, mode: float) -> tuple:
    """Parameter vector, input offsets and parameter step of one bound of ``e``."""
    off = np.zeros(N_IN)
    if e.input:
        off[INPUT_NAMES.index(e.input)] = mv[e.input]
        return kn.parameter_vector(params, mode), off, mv[e.input]
    try:
        pv = kn.parameter_vector(replace_model(params, **mv), mode)
    except FdiParameterError as err:
        raise ToleranceError(f'tolerance {e.name!r}: the model at {mv} is invalid: '
                             f'{err}') from err
    f = e.fields[0]
    return pv, off, mv[f] - getattr(params.model, f)


def friction_relative_gain(tol: ModelTolerances | None) -> float:
    """``max |1 - 1/alpha|`` of the friction entry (0 without one).

    The share by which a residual that is the friction's own effect moves when the friction
    lies anywhere within its tolerance (alpha = 1 + bound): the parity equations' transients
    at a reversal, the order spectra of the motor-side torque balance (its position-dependent
    friction scales with the friction).
    """
    for e in (tol.entries if tol is not None else ()):
        if e.kind == 'friction':
            return max(abs(1.0 - 1.0 / (1.0 + e.lo)), abs(1.0 - 1.0 / (1.0 + e.hi)))
    return 0.0


def _friction_parameters(e: Tolerance, params: FdiParams) -> NDArray[np.float64]:
    """FP_* slots.

    The gains: relative to the actual friction, ``max |1 - 1/alpha|`` over the factors alpha =
    1 + bound (a residual that is the friction's transient moves by that share of itself); and
    relative to the expected level ``level_nm``, ``max(|lo|, |hi|)`` (without a level, the
    tracked level is the actual friction: the relative gain).
    """
    pr = params.processing
    fp = np.zeros(N_FP)
    fp[FP_STICK_N] = round(STICK_S / pr.sample_period_s)
    fp[FP_REL] = friction_relative_gain(ModelTolerances((e,)))
    if math.isfinite(e.level_nm):
        fp[FP_GAIN] = max(abs(e.lo), abs(e.hi))
        fp[FP_LEVEL] = e.level_nm
    else:
        fp[FP_GAIN] = fp[FP_REL]
    fp[FP_T] = pr.sample_period_s
    fp[FP_L] = pr.friction_gain_per_s
    fp[FP_WS] = pr.rest_speed_rad_s
    fp[FP_BETA] = math.exp(-pr.sample_period_s / FRICTION_LEVEL_TIME_S)
    return fp


class TolerancePropagation:
    """The perturbed kernel copies of one stream and the tolerance term they give.

    :meth:`step` (one sample, after the nominal kernel's step) and :meth:`run` (the nominal
    kernel and the copies over a recording) go through the same compiled
    :func:`tolerance_step`, so live and offline give identical terms.
    """

    def __init__(self, pert: Perturbations, table: NDArray[np.float64],
                 dep: NDArray[np.uint8], avail: NDArray[np.uint8]) -> None:
        self.pert = pert
        self.table, self.dep, self.avail = table, dep, avail
        self.states = np.zeros((pert.pvs.shape[0], kn.S_LEN))
        self.friction_state = np.zeros(N_FS)
        self._u = np.empty(N_IN)
        self._r = np.empty(N_RES)
        self._dev = np.zeros((max(len(pert.names), 1), N_RES))
        self.reset()

    @property
    def n_copies(self) -> int:
        """Kernel copies run per sample."""
        return self.pert.pvs.shape[0]

    def reset(self) -> None:
        """Start every copy over (new recording)."""
        for s in self.states:
            kn.fdi_init(s, self.avail)
        self.friction_state[:] = 0.0

    def step(self, st_nom: NDArray[np.float64], u, valid, trace, has_trace: int,
             r_nom: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        """The tolerance term (N_RES,) of one sample into ``out``.

        ``st_nom``, ``r_nom``: the nominal kernel's state and residuals after this sample.
        """
        p = self.pert
        tolerance_step(self.states, p.pvs, p.offsets, p.owner, p.hysteresis, p.friction,
                       self.friction_state, self.table, self.dep, u, valid, trace, has_trace,
                       r_nom, _motor_speed(st_nom), _deflection(st_nom, p.friction), self._u,
                       self._r, self._dev, out)

    def run(self, st_nom, pv_nom, u, valid, trace, has, r, used, op) -> NDArray[np.float64]:
        """Nominal kernel (into ``r``, ``used``, ``op`` as ``fdi_run``) and tolerance terms."""
        out = np.zeros((u.shape[0], N_RES))
        p = self.pert
        tolerance_run(st_nom, pv_nom, self.states, p.pvs, p.offsets, p.owner, p.hysteresis,
                      p.friction, self.friction_state, self.table, self.dep, u, valid, trace,
                      has, r, used, op, self._u, self._r, self._dev, out)
        return out


@numba.njit(cache=True, error_model='numpy')
def _motor_speed(st: NDArray[np.float64]) -> float:
    """dtheta_m / N (rad/s, signed) of the nominal kernel's last sample (model filter)."""
    v = st[kn.S_SVF + 2 * kn.F_THM + 1]
    return math.copysign(st[kn.S_OP + 3], v) if v != 0.0 else 0.0


@numba.njit(cache=True, error_model='numpy')
def _deflection(st: NDArray[np.float64], fp: NDArray[np.float64]) -> float:
    """The spring's deflection tau_J / K (rad) of the nominal kernel's last sample (filtered).

    NaN before the kernel started (its filters then hold nothing) or without a hysteresis.
    """
    if st[kn.S_STARTED] == 0.0 or fp[FP_K] <= 0.0:
        return math.nan
    return st[kn.S_SVF + 2 * kn.F_TJ] / fp[FP_K]


@numba.njit(cache=True, error_model='numpy')
def _hysteresis(fp, fs, d: float) -> float:
    """The hysteresis operator H in [-1, 1] (the share of the bound the offset is at).

    ``dH = (dD - |dD| H) / rho`` (Dahl's model, as the reference joint's spring has it), exact
    for the deflection step ``dD`` of each sample: H turns to the sign of the deflection's
    motion over about ``rho`` = ``relaxation_rad`` of travel, and stays while it rests.
    """
    if not math.isfinite(d):
        return fs[FS_H]
    if fs[FS_DINIT] == 0.0:
        fs[FS_D] = d
        fs[FS_DINIT] = 1.0
        return fs[FS_H]
    dd = d - fs[FS_D]
    fs[FS_D] = d
    if dd != 0.0:
        s = math.copysign(1.0, dd)
        fs[FS_H] = s + (fs[FS_H] - s) * math.exp(-abs(dd) / fp[FP_RHO])
    return fs[FS_H]


@numba.njit(cache=True, error_model='numpy')
def _friction_term(fp, fs, r_nom, w) -> tuple:
    """The friction's effect this sample: (tau_f^'s change per unit of friction, reversal?).

    The friction is modelled as ``level`` times the sign of the last motion, held while the
    motor rests or sticks (``w = dtheta_m / N`` below about 1.5 ``v_rest``); the level is the
    expected one (``level_nm``), or the friction observer's estimate tau_f^ signed by the
    motion, followed with :data:`FRICTION_LEVEL_TIME_S` while the motor moves.  Through the
    kernel's discrete friction observer (``e += T (x - f)``, ``f = L e``) tau_f^ moves by ``f``.
    The second value: whether the sample lies in a reversal window (:data:`STICK_S` from the
    moment a motion stopped).
    """
    s = math.tanh(w / fp[FP_WS])
    tf = r_nom[R_OBS_TF]
    if fp[FP_LEVEL] > 0.0:
        fs[FS_LEVEL] = fp[FP_LEVEL]
    elif math.isfinite(tf) and abs(s) > 0.9:
        y = max(tf if s > 0.0 else -tf, 0.0)
        if fs[FS_INIT] == 0.0:
            fs[FS_LEVEL] = y
            fs[FS_INIT] = 1.0
        else:
            fs[FS_LEVEL] += (1.0 - fp[FP_BETA]) * (y - fs[FS_LEVEL])
    if abs(s) > 0.9:
        if fs[FS_SIGN] == 0.0:
            # the first motion: the observer starts settled on it
            fs[FS_E] = fs[FS_LEVEL] * math.copysign(1.0, s) / fp[FP_L]
            fs[FS_F] = fp[FP_L] * fs[FS_E]
        fs[FS_SIGN] = math.copysign(1.0, s)
        fs[FS_REST] = 0.0
    elif fs[FS_SIGN] != 0.0:
        fs[FS_REST] += 1.0
    x = fs[FS_LEVEL] * fs[FS_SIGN]
    fs[FS_E] += fp[FP_T] * (x - fs[FS_F])
    fs[FS_F] = fp[FP_L] * fs[FS_E]
    return fs[FS_F], 0.0 < fs[FS_REST] <= fp[FP_STICK_N]


@numba.njit(cache=True, error_model='numpy')
def tolerance_step(states, pvs, offsets, owner, hyst, fp, fs, table, dep, u, valid, trace,
                   has_trace, r_nom, w_motor, defl, work_u, work_r, dev, out) -> None:
    """One sample of every perturbed copy; ``out[i] = sum_j max_bound |r_i(p_j) - r_i(p)|``.

    Plus, with a friction tolerance: on tau_f^ the level's gain times its observed level
    (:func:`_friction_term`); on the parity equations, within a reversal window, the relative
    gain times their own magnitude (there they are the friction observers' transient, which
    scales with the friction); nothing on them elsewhere (an observer follows a friction that
    stays constant, whatever its level).
    """
    n_ent = dev.shape[0]
    for j in range(n_ent):
        for i in range(N_KERNEL):
            dev[j, i] = 0.0
    h = _hysteresis(fp, fs, defl) if fp[FP_RHO] > 0.0 else 1.0
    for c in range(pvs.shape[0]):
        share = h if hyst[c] != 0 else 1.0
        for i in range(N_IN):
            work_u[i] = u[i] + offsets[c, i] * share
        kn.fdi_step(states[c], pvs[c], table, dep, work_u, valid, trace, has_trace, work_r)
        j = owner[c]
        for i in range(N_KERNEL):
            d = abs(work_r[i] - r_nom[i])
            if d > dev[j, i]:          # NaN (not evaluated) never counts
                dev[j, i] = d
    if fp[FP_GAIN] > 0.0:
        low, reversal = _friction_term(fp, fs, r_nom, w_motor)
        j = n_ent - 1
        if reversal:
            for i in FRICTION_RESIDUALS:
                if math.isfinite(r_nom[i]):
                    dev[j, i] = fp[FP_REL] * abs(r_nom[i])
        if math.isfinite(r_nom[R_OBS_TF]):
            dev[j, R_OBS_TF] = fp[FP_GAIN] * abs(low)
    for i in range(out.shape[0]):
        out[i] = 0.0
    for i in range(N_KERNEL):
        s = 0.0
        for j in range(n_ent):
            s += dev[j, i]
        out[i] = s


@numba.njit(cache=True, error_model='numpy')
def tolerance_run(st, pv, states, pvs, offsets, owner, hyst, fp, fs, table, dep, u, valid, trace,
                  has, r, used, op, work_u, work_r, dev, out) -> None:
    """The nominal ``fdi_step`` and :func:`tolerance_step` over every row (``out`` (n, N_RES))."""
    for k in range(u.shape[0]):
        used[k] = kn.fdi_step(st, pv, table, dep, u[k], valid[k], trace[k], has[k], r[k])
        for i in range(kn.N_OP):
            op[k, i] = st[kn.S_OP + i]
        tolerance_step(states, pvs, offsets, owner, hyst, fp, fs, table, dep, u[k], valid[k],
                       trace[k], has[k], r[k], _motor_speed(st), _deflection(st, fp), work_u,
                       work_r, dev, out[k])
