"""Commissioning: the FDI of a real joint from its fault-free recordings, in one command.

``fdi_commission REC... --mapping M --out DIR [--joint K]``

1. Read every recording on its own grid (:func:`joint_fdi.io.sources.read_source`, the period
   estimated over the whole file) and derive the FDI's processing from the rate
   (:func:`joint_fdi.core.rate.for_period`).  Several files are one data set with gaps.
2. Identify the model (:mod:`.commission_fit`): parameters with standard errors; what the data
   do not identify is reported and the residuals needing it are disabled.
3. Thresholds by cross-validation: the data are split into folds (the files, or with one file
   ``FOLDS`` interleaved sets of blocks, :func:`fold_block_s` long); for each fold the model is
   identified and the thresholds calibrated (fixed, operating-point envelope and change tests,
   margin 1) on the other folds, and the held-back fold's largest ``|r| / threshold`` is the
   margin that residual needs. The margin written is ``max(MIN_MARGIN, SAFETY x needed)``, per
   residual.  Residuals resting on the spring's zero (``obs_q``, ``par_iso_tau_j``) get the
   gear's lost motion on top: the zero moves between recordings by it, and a recording in one
   direction cannot show how much.  What moves after the commissioning (a warm winding, a warm
   magnet, warm grease, a battery bus, a torque sensor's zero: the declared tolerances marked
   ``drifts``) keeps its tolerance around the commissioned model
   (:meth:`joint_fdi.core.tolerances.ModelTolerances.after_commissioning`); the thresholds are
   calibrated beyond those terms, which the FDI adds per sample.
4. Write ``DIR``: ``fdi_params.yaml``, ``fdi_thresholds.yaml``, ``commissioning.yaml`` (what was
   identified, disabled and why, the folds' margins) and ``report.md`` with plots of the fits
   and of each residual against its threshold.

``replay REC --mapping M --commissioning DIR`` and the FDI node's ``commissioning`` parameter
then run on it.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
import math

import numpy as np

from joint_fdi.core import residual_kernel as kn
from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import FdiParams
from joint_fdi.core.recording import Recording
from joint_fdi.core.noise_level import N_NOISE
from joint_fdi.core.signals import (
    CHANGE_SLICE, N_KERNEL, N_RES, NOISE_SENSORS, R_NOISE0, RESIDUAL_INDEX, RESIDUAL_NAMES,
)
from joint_fdi.core.thresholds import Thresholds, calibrate_dynamic, change_floor
from joint_fdi.core.tolerances import ModelTolerances
from joint_fdi.offline.commission_fit import ModelFit, fit_model
from joint_fdi.offline.model_regressions import ModelIdentificationError

#: contiguous folds of a single recording
FOLDS = 3
#: blocks of one recording dealt to the folds in turn [s], at least FOLD_BLOCK_MIN samples:
#: long against the correlation time of the filtered residuals (1 / (2 f_c), 25 ms at 20 Hz),
#: so that a held-back block is not predicted by its neighbours
FOLD_BLOCK_S = 0.2
FOLD_BLOCK_MIN = 8
MIN_MARGIN = 1.5
SAFETY = 1.25
#: shortest excursion of a base residual at its threshold a commissioned CUSUM may flag [s]
#: (:func:`joint_fdi.core.thresholds.change_floor`; 15 thresholds at 1 kHz, the floor of 2 at
#: 100 Hz): a commissioning's few seconds do not hold every transient of a joint at rest -- one
#: count of the link encoder as the link creeps under its load moves the damping torque and
#: the link-side balance for ~20 ms at up to 0.8 of its threshold
CUSUM_MIN_S = 0.02
#: the gear's lost motion (hysteresis + backlash) the spring's zero can move by between
#: recordings: 2 arcmin, the upper end of harmonic drives' datasheets; --lost-motion-rad
LOST_MOTION_RAD = 2.0 * math.pi / (180.0 * 60.0)


@dataclass
class Commissioning:
    """The commissioned FDI: model, thresholds, disabled residuals, and how they were found."""

    model: ModelFit
    thresholds: Thresholds
    disabled: dict
    margins: dict                       # residual name -> margin written
    needed: dict                        # residual name -> largest held-back |r|/threshold
    folds: list
    lost_motion_rad: float
    #: the model tolerances the FDI adds (None: none) and, per declared entry, what became of it
    tolerances: ModelTolerances | None = None
    tolerance_notes: dict = field(default_factory=dict)
    #: per recording: residuals (n, N_RES), applied thresholds, flags of the final FDI
    runs: list = field(default_factory=list)

    @property
    def params(self) -> FdiParams:
        """The commissioned FDI parameters."""
        return self.model.params


def _infinite() -> Thresholds:
    return Thresholds(values=np.full(N_RES, np.inf))


def _run(params: FdiParams, thr: Thresholds, rec: Recording, disabled: dict, spectral=None,
         tol: ModelTolerances | None = None):
    core = FdiCore(params, thr, rec.groups, spectral=spectral, disabled=disabled,
                   tolerances=tol if tol is not None else ModelTolerances())
    return core.run_recording(rec)


def _tol(o) -> np.ndarray | None:
    """The tolerance terms of a run (None: none)."""
    return None if o.tolerance is None or not np.any(o.tolerance) else o.tolerance


def fold_block_s(duration_s: float, memory_s: float, n_folds: int = FOLDS) -> float:
    """The length of the blocks one recording is dealt to the folds in (s).

    At least :data:`FOLD_BLOCK_S`; and twice the longest memory among the residuals (the RLS
    estimators': ``T / (1 - lambda)``), so that a held-back block is not predicted by the
    estimators' memory of its neighbours -- as long as the recording still gives every fold
    two blocks.
    """
    return max(FOLD_BLOCK_S, min(2.0 * memory_s, duration_s / (2.0 * n_folds)))


def _fold_masks(recs: Sequence[Recording], n_folds: int, params: FdiParams
                ) -> list[list[np.ndarray]]:
    """Per fold, per recording: the held-back samples.

    Several recordings: one fold per recording.  One recording: blocks of
    :func:`fold_block_s` dealt to the folds in turn, so that every fold holds back every part
    of the motion (rest, acceleration, constant speed) -- contiguous thirds would ask the
    thresholds of one regime to cover another that the recording shows only once.
    """
    if len(recs) >= 2:
        return [[np.full(r.n, i == j) for j, r in enumerate(recs)] for i in range(len(recs))]
    n = recs[0].n
    pr = params.processing
    period_s = pr.sample_period_s
    memory_s = period_s / max(1.0 - pr.rls_forgetting, 1e-9)
    block_s = fold_block_s(n * period_s, memory_s, n_folds)
    block = max(FOLD_BLOCK_MIN, int(round(block_s / period_s)))
    which = (np.arange(n) // block) % n_folds
    return [[which == f] for f in range(n_folds)]


def _masked(r: np.ndarray, keep: np.ndarray) -> np.ndarray:
    out = r.copy()
    out[~keep] = np.nan
    return out


#: residuals whose size the sample's operating point does not describe: the RLS estimates
#: (an average over their memory) and the damping torque (the spring's deflection rate, which
#: rings at a stop while |dq|, |ddq| and |dtheta_m| are near 0)
NO_ENVELOPE = ('est_k_rls', 'est_n_rls', 'obs_tau_d')


#: change tests the commissioning does not calibrate: an RLS estimate is itself an average over
#: its memory, so that a CUSUM or GLR of it sums every excursion for that long, and how long they
#: last one commissioning run does not show
NOT_COMMISSIONED = ('cusum_est_n_rls', 'glr_est_n_rls')
NOT_COMMISSIONED_WHY = ('a change test of an RLS estimate (itself an average over its memory): '
                        'one commissioning run does not show how long its excursions last')


def _calibrate(params, outs, keeps, sources=(), tol=None) -> Thresholds:
    runs = [(_masked(o.residuals, k), o.op, o.used_trace, _tol(o)) for o, k in zip(outs, keeps)]
    thr = calibrate_dynamic(runs, params, margin=1.0, sources=sources, tolerances=tol,
                            cusum_min_s=CUSUM_MIN_S)
    if thr.dyn_base is None:
        return thr
    base = thr.dyn_base.copy()
    for name in NO_ENVELOPE:
        base[RESIDUAL_INDEX[name]] = np.inf
    return replace(thr, dyn_base=base)


def _beyond_tolerance(o, held: np.ndarray) -> np.ndarray:
    """Per sample of ``held``: ``max(|r| - tol, 0) / (applied - tol)`` (the threshold's share)."""
    tol = o.tolerance[held] if o.tolerance is not None else 0.0
    with np.errstate(invalid='ignore', divide='ignore'):
        q = np.maximum(np.abs(o.residuals[held]) - tol, 0.0) / (o.applied[held] - tol)
    return np.where(np.isfinite(q), q, 0.0)


def _needed_margins(recs, base, link_side, lost_motion, n_folds, disabled, spectral,
                    tol=None) -> tuple:
    """Per residual, the largest held-back |r| / threshold over the folds (beyond ``tol``)."""
    needed = np.zeros(N_RES)
    folds = []
    for held in _fold_masks(recs, n_folds, base):
        train = [~h for h in held]
        try:
            mf = fit_model(recs, base, link_side, lost_motion, keeps=train)
        except ModelIdentificationError as err:
            folds.append({'skipped': str(err)})
            continue
        # the final model's residuals (``disabled``), whatever this fold's smaller data set
        # identifies: the held-back part tests the structure that will run (a residual this
        # fold would disable still gets its margin measured)
        outs = [_run(mf.params, _infinite(), r, disabled, spectral, tol) for r in recs]
        thr = _calibrate(mf.params, outs, train, tol=tol)
        outs = [_run(mf.params, thr, r, disabled, spectral, tol) for r in recs]
        ratio = np.zeros(N_RES)
        for o, h in zip(outs, held):
            q = _beyond_tolerance(o, h)
            if q.size:
                ratio = np.maximum(ratio, q.max(axis=0))
        needed = np.maximum(needed, ratio)
        folds.append({'held_back_samples': int(sum(int(h.sum()) for h in held)),
                      'worst': _worst(ratio)})
    return needed, folds


def _worst(ratio: np.ndarray, k: int = 5) -> dict:
    idx = np.argsort(-ratio)[:k]
    return {RESIDUAL_NAMES[i]: round(float(ratio[i]), 4) for i in idx if ratio[i] > 0.0}


def _scaled(thr: Thresholds, margins: np.ndarray) -> Thresholds:
    """``thr`` with each residual's fixed and envelope thresholds times its margin."""
    vals = thr.values * margins
    nt = thr.values_no_trace * margins
    base = None if thr.dyn_base is None else thr.dyn_base * margins
    slopes = None if thr.dyn_slopes is None else thr.dyn_slopes * margins[:, None]
    return Thresholds(values=vals, margin=float(np.max(margins[np.isfinite(vals)],
                                                        initial=MIN_MARGIN)),
                      fault_free_max=thr.fault_free_max, sources=thr.sources,
                      values_no_trace=nt, dyn_base=base, dyn_slopes=slopes,
                      tolerances=thr.tolerances)


def _with_lost_motion(thr: Thresholds, k_nm_per_rad: float, lost_motion: float) -> Thresholds:
    """Widen the residuals on the spring's zero by the lost motion (both threshold kinds)."""
    vals, nt = thr.values.copy(), thr.values_no_trace.copy()
    base = None if thr.dyn_base is None else thr.dyn_base.copy()
    for name, amount in (('obs_q', lost_motion), ('par_iso_tau_j', k_nm_per_rad * lost_motion)):
        i = RESIDUAL_INDEX[name]
        if not math.isfinite(amount):
            continue
        vals[i] += amount
        nt[i] += amount
        if base is not None and math.isfinite(base[i]):
            base[i] += amount
    return replace(thr, values=vals, values_no_trace=nt, dyn_base=base)


#: the link-side balance: at rest the link bearing holds whatever torque lies within its friction
LINK_BALANCE = ('obs_tau_ext', 'obs_momentum', 'chg_obs_momentum')


def _with_link_rest_band(thr: Thresholds, f_cl_nm: float) -> Thresholds:
    """Widen the link-side balance near rest by the commissioned link Coulomb friction.

    At rest the bearing's friction holds any torque up to its breakaway, which the model's
    ``F_c,l tanh(dq/v_rest)`` (0 at rest) cannot say: a motor that creeps under a load moves
    tau_J while the link stays.  The envelope's nearness-to-rest slope and the fixed
    threshold (the applied one is the smaller of the two) get ``F_c,l``; 0 (not identified)
    changes nothing.  As for the lost motion, after the change tests are calibrated: they
    normalize by the wider threshold and stay conservative.
    """
    if not (f_cl_nm > 0.0 and math.isfinite(f_cl_nm)):
        return thr
    vals, nt = thr.values.copy(), thr.values_no_trace.copy()
    slopes = None if thr.dyn_slopes is None else thr.dyn_slopes.copy()
    rest = kn.OP_NAMES.index('near_rest')
    for name in LINK_BALANCE:
        i = RESIDUAL_INDEX[name]
        vals[i] += f_cl_nm
        nt[i] += f_cl_nm
        if slopes is not None:
            slopes[i, rest] += f_cl_nm
    return replace(thr, values=vals, values_no_trace=nt, dyn_slopes=slopes)


def disabled_with_change_tests(disabled: dict) -> dict:
    """``disabled`` and the change tests (cusum_*, glr_*) of every disabled base residual."""
    out = dict(disabled)
    for name in disabled:
        for kind in ('cusum', 'glr'):
            if f'{kind}_{name}' in RESIDUAL_INDEX:
                out.setdefault(f'{kind}_{name}', f'its base residual {name} is disabled')
    return out


def _off(thr: Thresholds, disabled: dict) -> Thresholds:
    """Disabled residuals (and the change tests on them) never flag, whatever the core does."""
    vals, nt = thr.values.copy(), thr.values_no_trace.copy()
    base = None if thr.dyn_base is None else thr.dyn_base.copy()
    for name in disabled_with_change_tests(disabled):
        i = RESIDUAL_INDEX.get(name)
        if i is None:
            continue
        vals[i] = nt[i] = np.inf
        if base is not None:
            base[i] = np.inf
    return replace(thr, values=vals, values_no_trace=nt, dyn_base=base)


#: the jump checks: a dimensionless statistic, normalized by the reading's own noise level
JUMP_CHECKS = tuple(f'sig_jump_{s}' for s, _g in NOISE_SENSORS)


def _with_jump_floor(thr: Thresholds, shipped: Thresholds) -> Thresholds:
    """The jump checks' thresholds no lower than the shipped calibration's.

    Their statistic is normalized by the reading's own noise level, so its tail is the
    statistic's, not the joint's: seconds of commissioning data do not show it (a noise
    outlier of 4.7 sigma in one of 456 fault-free spread runs crossed 1.5 times the maximum of
    8 s), the shipped calibration's 480 s do.  A commissioning whose data show larger jumps
    keeps its own.
    """
    vals, nt = thr.values.copy(), thr.values_no_trace.copy()
    base = None if thr.dyn_base is None else thr.dyn_base.copy()
    for name in JUMP_CHECKS:
        i = RESIDUAL_INDEX[name]
        vals[i] = max(vals[i], shipped.values[i])
        nt[i] = max(nt[i], shipped.values_no_trace[i])
        if base is not None and math.isfinite(base[i]):
            base[i] = max(base[i], shipped.values[i])
    return replace(thr, values=vals, values_no_trace=nt, dyn_base=base)


def _spectra_unexcited(recs: Sequence[Recording], spectral) -> dict:
    """The order spectra, when the data do not turn the motor through one spectral window."""
    from joint_fdi.core.signals import IN_THETA_M
    from joint_fdi.core.spectral_params import SpectralParams
    sp = spectral if spectral is not None else SpectralParams()
    revs = max(float(np.nansum(np.abs(np.diff(r.u[:, IN_THETA_M])))) for r in recs) / (2 * math.pi)
    if revs >= sp.window_rev:
        return {}
    why = (f'order spectra need {sp.window_rev:g} motor revolutions per window; the '
           f'commissioning data turn the motor {revs:.3g} revolutions')
    return {'spec_pos_amp': why, 'spec_dir_amp': why}


def commission(recs: Sequence[Recording], base: FdiParams, link_side: bool, *,
               disabled: dict | None = None, lost_motion_rad: float = LOST_MOTION_RAD,
               n_folds: int = FOLDS, min_margin: float = MIN_MARGIN,
               safety: float = SAFETY, sources: Sequence[str] = (),
               spectral=None, tolerances: ModelTolerances | None | str = 'declared'
               ) -> Commissioning:
    """Commission the FDI on fault-free recordings (all on ``base``'s sample period).

    ``disabled``: residuals already known not to run (e.g. from the rate), name -> reason;
    ``spectral``: the order-spectrum settings for the rate (``RateAdaptation.spectral``);
    ``tolerances``: the declared model tolerances whose drifting entries the commissioned FDI
    keeps (``'declared'``: the shipped ones; None: no tolerance terms).

    Raises
    ------
    ModelIdentificationError
        Missing signals, recordings too short for the filter or the regressions.
    """
    disabled = dict(disabled or {})
    disabled.update(_spectra_unexcited(recs, spectral))
    model = fit_model(recs, base, link_side, lost_motion_rad)
    dis = {**disabled, **model.disabled}
    for name in NOT_COMMISSIONED:
        dis.setdefault(name, NOT_COMMISSIONED_WHY)
    if isinstance(tolerances, str):
        tolerances = ModelTolerances.load()
    tol, notes = (None, {}) if tolerances is None else \
        tolerances.after_commissioning(model.params)
    if tol is not None and not tol.entries:
        tol = None
    needed, folds = _needed_margins(recs, base, link_side, lost_motion_rad, n_folds, dis,
                                    spectral, tol)
    margins = np.maximum(min_margin, safety * needed)
    outs = [_run(model.params, _infinite(), r, dis, spectral, tol) for r in recs]
    dis.update(_never_nonzero(outs, dis))
    keeps = [np.ones(r.n, dtype=bool) for r in recs]
    thr = _calibrate(model.params, outs, keeps, sources, tol)
    # the change tests normalize by the applied thresholds: recalibrate them on the scaled ones
    # (the noise-level checks too: a held-back block may move differently, and at a low rate
    # the motion's own third differences are part of the estimate)
    idx = np.arange(N_RES)
    cv = (idx < N_KERNEL) | ((idx >= R_NOISE0) & (idx < R_NOISE0 + 2 * N_NOISE))
    scaled = _scaled(thr, np.where(cv, margins, 1.0))
    runs = [(o.residuals, o.op, o.used_trace, _tol(o)) for o in outs]
    final = _change_from(scaled, model.params, runs, margins)
    lost = max(lost_motion_rad, _offset_spread(model))
    final = _with_lost_motion(final, model.estimates['K'].value, lost)
    final = _off(_with_link_rest_band(final, model.params.model.link_coulomb_friction_nm), dis)
    final = _with_jump_floor(final, Thresholds.load())
    runs = [_run(model.params, final, r, dis, spectral, tol) for r in recs]
    return Commissioning(model, final, dis, {RESIDUAL_NAMES[i]: float(margins[i])
                                             for i in range(N_RES)},
                         {RESIDUAL_NAMES[i]: float(needed[i]) for i in range(N_RES)},
                         folds, lost, tolerances=tol, tolerance_notes=notes, runs=runs)


def _never_nonzero(outs, disabled: dict) -> dict:
    """Model residuals evaluated on the commissioning data but 0 in every sample, with why.

    ``est_k_rls`` / ``est_n_rls`` read the estimate's distance beyond its confidence interval:
    0 throughout when the data never excite the estimate beyond it (a short log, a narrow
    motion).  No threshold can be calibrated on zeros (it would be 0 and flag the first
    nonzero value anywhere), so the residual does not run.
    """
    out = {}
    for i in range(N_KERNEL):
        name = RESIDUAL_NAMES[i]
        if name in disabled:
            continue
        cols = [o.residuals[:, i] for o in outs]
        seen = any(np.isfinite(c).any() for c in cols)
        if seen and all(np.nanmax(np.abs(c), initial=0.0) == 0.0 for c in cols):
            out[name] = ('0 in every sample of the commissioning data (the data do not move it '
                         'off zero): no threshold can be calibrated on it')
    return out


def _offset_spread(model: ModelFit) -> float:
    """How far the spring's zero moved between the recordings (0 for one recording)."""
    offs = model.spring_offsets_rad
    return float(max(offs) - min(offs)) if len(offs) > 1 else 0.0


def _change_from(scaled: Thresholds, params, runs, margins) -> Thresholds:
    """The change-test thresholds calibrated on the residuals normalized by ``scaled``."""
    from joint_fdi.core.change_detection import ChangeDetector
    peak = np.full(N_RES, -np.inf)
    for r, op, u, tol in runs:
        # with and without the tolerance terms: a joint that uses up its tolerance leaves
        # the full noise beyond it (as joint_fdi.core.thresholds calibrates them)
        for t in ((None,) if tol is None else (None, tol)):
            rc = r.copy()
            ChangeDetector(params).run(rc, scaled.applied(u, op), t)
            with np.errstate(invalid='ignore'):
                peak = np.fmax(peak, np.nanmax(np.abs(rc), axis=0, initial=-np.inf))
    vals, nt = scaled.values.copy(), scaled.values_no_trace.copy()
    change = np.zeros(N_RES, dtype=bool)
    change[CHANGE_SLICE] = True
    seen = np.isfinite(peak) & change
    vals[change] = np.where(seen[change], np.maximum(margins[change] * np.maximum(
        peak[change], 0.0), change_floor(params, CUSUM_MIN_S)[change]), np.inf)
    nt[change] = vals[change]
    return replace(scaled, values=vals, values_no_trace=nt)
