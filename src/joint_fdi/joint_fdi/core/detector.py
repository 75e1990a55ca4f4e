"""The FDI core object: parameters + thresholds + availability around the compiled kernel.

:class:`FdiCore` is what both the FDI node (:meth:`FdiCore.step`, one aligned sample at a time)
and the offline replay (:meth:`FdiCore.run`, a whole recording) use; both call the same compiled
:func:`joint_fdi.core.residual_kernel.fdi_step`, so their residuals are bit-identical on the same
samples.

Two arguments beyond the thresholds:

- ``disabled`` (residual name -> reason): residuals that must not run on this joint or rate
  (a parameter that could not be identified, a method the sample rate makes meaningless).  They
  are not evaluated (NaN, never flag) and are listed in :attr:`FdiCore.availability` ``.missing``
  with their reason, as residuals lacking a signal are; so are the change statistics
  (``cusum_*``, ``glr_*``) of a disabled base residual.
- model tolerances (:mod:`joint_fdi.core.tolerances`; by default those the thresholds were
  calibrated with): perturbed copies of the kernel run next to the nominal one
  (:mod:`joint_fdi.core.tolerance_propagation`), and each residual's threshold is widened per
  sample by the deviation the model's uncertainty explains.  The change tests see the residual
  beyond that term.  ``step`` and ``run`` add the same term (:attr:`FdiOutput.tolerance`).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core import residual_kernel as kn
from joint_fdi.core.angle_bound import AngleBound
from joint_fdi.core.change_detection import ChangeDetector
from joint_fdi.core.isolation import STIFFNESS, Isolator, unfed_readings
from joint_fdi.core.noise_level import N_NOISE, NoiseDetector
from joint_fdi.core.params import FdiParams
from joint_fdi.core.signals import (
    GROUP_NAMES, N_CHANGE, N_GROUPS, N_IN, N_RES, N_SPEC, R_CUSUM0, R_NOISE0, R_SPEC0,
    RESIDUAL_INDEX,
    RESIDUAL_NAMES, RESIDUALS, Availability, availability, residual_groups,
)
from joint_fdi.core.spectral import SpectralDetector
from joint_fdi.core.spectral_params import SpectralParams
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.core.tolerance_propagation import (
    TolerancePropagation, friction_relative_gain, perturbations,
)
from joint_fdi.core.tolerances import ModelTolerances, ToleranceError


class FdiError(RuntimeError):
    """The FDI cannot run on what it was given (no usable signal, wrong shapes)."""


@dataclass
class FdiOutput:
    """Residuals, flags and verdicts of a recording: arrays with one row per sample."""

    t: NDArray[np.float64]
    residuals: NDArray[np.float64]      # (n, N_RES), NaN where not evaluated
    flags: NDArray[np.bool_]            # (n, N_RES)
    verdict: list = field(default_factory=list)   # per sample: suspected component ('' = none)
    availability: Availability | None = None
    #: per sample: the line-current observer ran on a duty trace (its thresholds apply)
    used_trace: NDArray[np.bool_] | None = None
    #: (n, N_OP) operating point of each sample (kernel.OP_NAMES)
    op: NDArray[np.float64] | None = None
    #: (n, N_RES) the threshold applied to each residual and sample (model tolerance included)
    applied: NDArray[np.float64] | None = None
    #: (n, N_RES) the model-tolerance term within ``applied`` (0: none)
    tolerance: NDArray[np.float64] | None = None


def disabled_with_change_tests(disabled: Mapping[str, str] | None) -> dict[str, str]:
    """``disabled`` and the change statistics (cusum_*, glr_*) of every disabled base residual.

    Raises :class:`FdiError` for a name that is not a residual.
    """
    out = {}
    for name, why in (disabled or {}).items():
        if name not in RESIDUAL_INDEX:
            raise FdiError(f'disabled: unknown residual {name!r}')
        out[str(name)] = str(why)
    for name in list(out):
        for kind in ('cusum', 'glr'):
            if f'{kind}_{name}' in RESIDUAL_INDEX:
                out.setdefault(f'{kind}_{name}', f'its base residual {name} is disabled: '
                                                 f'{out[name]}')
    return out


def _without(av: Availability, disabled: Mapping[str, str]) -> Availability:
    """``av`` with the disabled residuals moved to ``missing`` (a lacking signal stays first)."""
    missing = dict(av.missing)
    for name, why in disabled.items():
        missing.setdefault(name, f'disabled: {why}')
    return Availability(groups=av.groups, current=av.current,
                        enabled=tuple(n for n in av.enabled if n not in disabled),
                        missing=missing)


class FdiCore:
    """The FDI of one recording / one live stream."""

    def __init__(self, params: FdiParams, thresholds: Thresholds, groups,
                 spectral: SpectralParams | None = None,
                 disabled: Mapping[str, str] | None = None,
                 tolerances: ModelTolerances | None = None) -> None:
        self.params = params
        self.thresholds = thresholds
        #: residual name -> why it does not run (given, with the change tests of its bases)
        self.disabled = disabled_with_change_tests(disabled)
        self.availability = _without(availability(groups, params.processing.current_source),
                                     self.disabled)
        av = self.availability
        if not av.enabled:
            raise FdiError('no residual can run on the signals given:\n' + av.report())
        mode = kn.CURRENT_LINE if av.current == 'line' else kn.CURRENT_IQ
        self.pv = kn.parameter_vector(params, mode)
        self.table = params.bemf_table()
        self.dep = np.zeros((N_RES, N_GROUPS), dtype=np.uint8)
        for name in av.enabled:
            res = RESIDUALS[RESIDUAL_INDEX[name]]
            for g in residual_groups(res, av.current):
                self.dep[RESIDUAL_INDEX[name], g] = 1
        self.avail = np.array([1 if g in av.groups else 0 for g in GROUP_NAMES], dtype=np.uint8)
        self.state = kn.new_state()
        kn.fdi_init(self.state, self.avail)
        #: the model tolerances whose terms widen the thresholds (None: none)
        self.tolerances = thresholds.tolerances if tolerances is None else tolerances
        tol = self.tolerances
        self.isolator = Isolator(av, spectral_window_s=(spectral or SpectralParams()).max_window_s,
                                 unfed=unfed_readings(params), fixed=thresholds.fixed_mask(),
                                 spring_tolerance=tol is not None and tol.covers(STIFFNESS),
                                 pole_pairs=params.model.pole_pairs)
        #: the largest observer residual a rotor-angle error could make (the isolator's)
        self.angle_bound = AngleBound(params, self.table, av.groups, 'obs_i1' in av.enabled)
        self.change = ChangeDetector(
            params, thresholds.values[R_CUSUM0:R_CUSUM0 + N_CHANGE])
        #: the order-spectrum detector (signal models), when its signals are there
        self.spectral = SpectralDetector(params, spectral or SpectralParams()) \
            if {'spec_pos_amp', 'spec_dir_amp'} & set(av.enabled) else None
        #: the noise-level checks of the analog readings (signal-based), when one is enabled
        enabled = set(av.enabled)
        noise_on = np.array([RESIDUAL_NAMES[R_NOISE0 + j] in enabled
                             for j in range(2 * N_NOISE)])
        self.noise = NoiseDetector(params) if noise_on.any() else None
        self._noise_off = ~noise_on
        #: residuals disabled by name that the kernel or the tests still compute: set to NaN
        self._off = np.array([n in self.disabled for n in RESIDUAL_NAMES])
        self.propagation = self._propagation(mode)
        #: the order spectra's share of a friction within its tolerance (0: none)
        self.spectral_tolerance = friction_relative_gain(self.tolerances) \
            if self.propagation is not None and self.spectral is not None else 0.0
        self._tol = np.zeros(N_RES)
        self._r = np.empty(N_RES)
        #: the thresholds applied in the last :meth:`step`
        self.last_thresholds = thresholds.applied(True)
        self.n_trace = 3 * params.processing.pwm_steps_per_sample
        self.last_used_trace = False
        self._no_trace = np.zeros(max(self.n_trace, 1))
        self._warm_up()
        #: the model-tolerance terms of the last :meth:`step`
        self.last_tolerance = self._tol.copy()

    def _warm_up(self) -> None:
        """Load (or compile) the kernels now, on a scratch state.

        Not on the first live sample, where a cold numba cache would stall a node for seconds.
        """
        scratch = kn.new_state()
        kn.fdi_init(scratch, self.avail)
        kn.fdi_step(scratch, self.pv, self.table, self.dep, np.zeros(N_IN),
                    np.zeros(N_GROUPS, dtype=np.uint8), self._no_trace, 0, self._r)
        self.change.step(self._r, self.last_thresholds, self._tol)
        self.change.reset()
        if self.spectral is not None:
            self.spectral.step(0.0, np.zeros(N_IN), np.zeros(N_GROUPS, dtype=np.uint8), self._r)
            self.spectral.reset()
        if self.noise is not None:
            self.noise.step(np.zeros(N_IN), np.zeros(N_GROUPS, dtype=np.uint8))
            self.noise.run(np.zeros((1, N_IN)), np.zeros((1, N_GROUPS), dtype=np.uint8))
            self.noise.reset()
        if self.propagation is not None:
            self.propagation.step(scratch, np.zeros(N_IN), np.zeros(N_GROUPS, dtype=np.uint8),
                                  self._no_trace, 0, self._r, self._tol)
            self.propagation.reset()
        # the compiled loops of :meth:`run` too: the live FDI evaluates a backlog in batches,
        # and a cold cache would compile them at the first one, seconds into a run
        n = 2
        self.run(np.arange(n) * self.params.processing.sample_period_s, np.zeros((n, N_IN)),
                 np.zeros((n, N_GROUPS), dtype=np.uint8))
        self.reset()
        self._tol[:] = 0.0

    def _propagation(self, mode: float) -> TolerancePropagation | None:
        if self.tolerances is None or not self.tolerances.entries:
            return None
        try:
            pert = perturbations(self.tolerances, self.params, mode, self.availability.groups)
        except ToleranceError as err:
            raise FdiError(f'model tolerances: {err}') from err
        if not pert.names:
            return None
        return TolerancePropagation(pert, self.table, self.dep, self.avail)

    def _spectral_term(self, r: NDArray[np.float64], tol: NDArray[np.float64]) -> None:
        """The order spectra's tolerance terms (one row or (n, N_RES)) into ``tol``."""
        if self.spectral_tolerance > 0.0:
            spec = r[..., R_SPEC0:R_SPEC0 + N_SPEC]
            tol[..., R_SPEC0:R_SPEC0 + N_SPEC] = np.where(
                np.isfinite(spec), self.spectral_tolerance * np.abs(spec), 0.0)

    def reset(self) -> None:
        """Start over (new recording)."""
        kn.fdi_init(self.state, self.avail)
        self.isolator.reset()
        self.angle_bound.reset()
        self.change.reset()
        if self.spectral is not None:
            self.spectral.reset()
        if self.noise is not None:
            self.noise.reset()
        if self.propagation is not None:
            self.propagation.reset()

    def _noise(self, r: NDArray[np.float64], u: NDArray[np.float64],
               valid: NDArray[np.uint8]) -> None:
        """The noise-level residuals (one row or (n, N_RES)) into ``r``."""
        sl = slice(R_NOISE0, R_NOISE0 + 2 * N_NOISE)
        if self.noise is None:
            r[..., sl] = np.nan
            return
        r[..., sl] = self.noise.step(u, valid) if u.ndim == 1 else self.noise.run(u, valid)
        r[..., sl][..., self._noise_off] = np.nan

    def _trace(self, trace) -> tuple:
        if trace is None or self.n_trace == 0:
            return self._no_trace, 0
        tr = np.asarray(trace, dtype=np.float64)
        if tr.shape != (self.n_trace,):
            return self._no_trace, 0          # another PWM count: use the mean duties
        return tr, 1

    @staticmethod
    def _comm_ok(valid, code):
        """Per group: delivered in time and in order (the isolation's communication check)."""
        if code is None:
            return valid
        return (np.asarray(valid) != 0) & (np.asarray(code) == 0)

    def step(self, t: float, u: NDArray[np.float64], valid: NDArray[np.uint8],
             trace: NDArray[np.float64] | None = None, code: NDArray[np.int8] | None = None):
        """One aligned sample: returns ``(residuals, flags, verdict)`` (copies).

        ``trace``: the sample's per-PWM duties, leg-major (``3 * pwm_steps_per_sample``);
        ``code``: the aligner's communication code per group (a delayed or reordered message
        is used, but the isolation names its stream).
        """
        tr, has = self._trace(trace)
        u = np.asarray(u, np.float64)
        valid = np.asarray(valid, np.uint8)
        used = kn.fdi_step(self.state, self.pv, self.table, self.dep, u, valid, tr, has, self._r)
        #: whether the line-current observer ran on a duty trace in the last step
        self.last_used_trace = bool(used)
        if self.spectral is not None:
            self._r[R_SPEC0:R_SPEC0 + N_SPEC] = self.spectral.step(t, u, valid, self._r)[:N_SPEC]
        self._noise(self._r, u, valid)
        op = self.state[kn.S_OP:kn.S_OP + kn.N_OP]
        thr = self.thresholds.applied(bool(used), op)
        if self.propagation is not None:
            self.propagation.step(self.state, u, valid, tr, has, self._r, self._tol)
            self._spectral_term(self._r, self._tol)
            self.change.step(self._r, thr, self._tol)
            thr = thr + self._tol
        else:
            self.change.step(self._r, thr)
        self.last_thresholds = thr
        self.last_tolerance = self._tol.copy()
        self._r[self._off] = np.nan
        r = self._r.copy()
        with np.errstate(invalid='ignore'):
            f = np.abs(r) > thr
        # the isolator reads residual values as the campaign records keep them (float32), so
        # that campaign_reisolate gives the verdicts of the run itself
        return r, f, self.isolator.step(t, f, self._comm_ok(valid, code), r.astype(np.float32),
                                        self.angle_bound.step(t, u, valid))

    def run_recording(self, rec) -> FdiOutput:
        """A whole :class:`joint_fdi.core.recording.Recording` (with its duty trace, if any)."""
        return self.run(rec.t, rec.u, rec.valid, rec.trace, rec.comm_code)

    def trace_arrays(self, trace: NDArray[np.float64] | None, n: int) -> tuple:
        """``(trace (n, 3 pwm_steps), has (n,))`` as the kernel takes them for ``n`` samples."""
        if trace is None or self.n_trace == 0 or np.shape(trace) != (n, self.n_trace):
            return np.zeros((n, max(self.n_trace, 1))), np.zeros(n, dtype=np.uint8)
        tr = np.ascontiguousarray(trace, dtype=np.float64)
        return tr, np.all(np.isfinite(tr), axis=1).astype(np.uint8)

    def run(self, t: NDArray[np.float64], u: NDArray[np.float64],
            valid: NDArray[np.uint8], trace: NDArray[np.float64] | None = None,
            code: NDArray[np.int8] | None = None) -> FdiOutput:
        """A whole recording at once (same kernel, compiled loop).

        ``trace`` (n, 3 * pwm_steps_per_sample), rows with NaN = no trace for that sample;
        ``code`` (n, N_GROUPS) the communication codes (see :meth:`step`).
        """
        u = np.ascontiguousarray(u, dtype=np.float64)
        valid = np.ascontiguousarray(valid, dtype=np.uint8)
        if u.ndim != 2 or u.shape[1] != N_IN or valid.shape != (u.shape[0], N_GROUPS):
            raise FdiError(f'inputs must be (n, {N_IN}) and validity (n, {N_GROUPS}), got '
                           f'{u.shape} and {valid.shape}')
        r = np.empty((u.shape[0], N_RES))
        n = u.shape[0]
        tr, has = self.trace_arrays(trace, n)
        used = np.zeros(n, dtype=np.uint8)
        op = np.zeros((n, kn.N_OP))
        if self.propagation is not None:
            # the copies need the nominal state of each sample: one loop over both
            tol = self.propagation.run(self.state, self.pv, u, valid, tr, has, r, used, op)
        else:
            kn.fdi_run(self.state, self.pv, self.table, self.dep, u, valid, tr, has, r, used, op)
            tol = np.zeros((n, N_RES))
        if self.spectral is not None:
            r[:, R_SPEC0:R_SPEC0 + N_SPEC] = self.spectral.run(
                np.asarray(t, np.float64), u, valid, r)[:, :N_SPEC]
        self._noise(r, u, valid)
        thr = self.thresholds.applied(used.astype(bool), op)
        if self.propagation is not None:
            self._spectral_term(r, tol)
            self.change.run(r, thr, tol)
            thr = thr + tol
        else:
            self.change.run(r, thr)
        r[:, self._off] = np.nan
        with np.errstate(invalid='ignore'):
            flags = np.abs(r) > thr
        t = np.asarray(t, np.float64)
        verdict = self.isolator.run(t, flags, self._comm_ok(valid, code), r.astype(np.float32),
                                    self.angle_bound.run(t, u, valid))
        return FdiOutput(t=np.asarray(t, np.float64), residuals=r, flags=flags,
                         verdict=verdict, availability=self.availability,
                         used_trace=used.astype(bool), op=op, applied=thr, tolerance=tol)
