"""The FDI core object: parameters + thresholds + availability around the compiled kernel.

:class:`FdiCore` is what both the FDI node (:meth:`FdiCore.step`, one aligned sample at a time)
and the offline replay (:meth:`FdiCore.run`, a whole recording) use; both call the same compiled
:func:`joint_fdi.core.residual_kernel.fdi_step`, so their residuals are bit-identical on the same
samples.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core import residual_kernel as kn
from joint_fdi.core.change_detection import ChangeDetector
from joint_fdi.core.isolation import Isolator
from joint_fdi.core.params import FdiParams
from joint_fdi.core.signals import (
    GROUP_NAMES, N_CHANGE, N_GROUPS, N_IN, N_RES, N_SPEC, R_CUSUM0, R_SPEC0, RESIDUAL_INDEX,
    RESIDUALS, Availability, availability, residual_groups,
)
from joint_fdi.core.spectral import SpectralDetector
from joint_fdi.core.spectral_params import SpectralParams
from joint_fdi.core.thresholds import Thresholds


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
    #: (n, N_RES) the threshold applied to each residual and sample
    applied: NDArray[np.float64] | None = None


class FdiCore:
    """The FDI of one recording / one live stream."""

    def __init__(self, params: FdiParams, thresholds: Thresholds, groups,
                 spectral: SpectralParams | None = None) -> None:
        self.params = params
        self.thresholds = thresholds
        self.availability = availability(groups, params.processing.current_source)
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
        self.isolator = Isolator(av)
        self.change = ChangeDetector(
            params, thresholds.values[R_CUSUM0:R_CUSUM0 + N_CHANGE])
        #: the order-spectrum detector (signal models), when its signals are there
        self.spectral = SpectralDetector(params, spectral or SpectralParams()) \
            if 'spec_pos_amp' in av.enabled else None
        self._r = np.empty(N_RES)
        #: the thresholds applied in the last :meth:`step`
        self.last_thresholds = thresholds.applied(True)
        self.n_trace = 3 * params.processing.pwm_steps_per_sample
        self.last_used_trace = False
        # load (or compile) the kernel now, on a scratch state: not on the first live sample,
        # where a cold numba cache would stall a node for seconds
        scratch = kn.new_state()
        kn.fdi_init(scratch, self.avail)
        self._no_trace = np.zeros(max(self.n_trace, 1))
        kn.fdi_step(scratch, self.pv, self.table, self.dep, np.zeros(N_IN),
                    np.zeros(N_GROUPS, dtype=np.uint8), self._no_trace, 0, self._r)
        self.change.step(self._r, self.last_thresholds)
        self.change.reset()
        if self.spectral is not None:
            self.spectral.step(0.0, np.zeros(N_IN), np.zeros(N_GROUPS, dtype=np.uint8), self._r)
            self.spectral.reset()

    def reset(self) -> None:
        """Start over (new recording)."""
        kn.fdi_init(self.state, self.avail)
        self.isolator.reset()
        self.change.reset()
        if self.spectral is not None:
            self.spectral.reset()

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
        used = kn.fdi_step(self.state, self.pv, self.table, self.dep, np.asarray(u, np.float64),
                           np.asarray(valid, np.uint8), tr, has, self._r)
        #: whether the line-current observer ran on a duty trace in the last step
        self.last_used_trace = bool(used)
        if self.spectral is not None:
            self._r[R_SPEC0:R_SPEC0 + N_SPEC] = self.spectral.step(t, u, valid, self._r)[:N_SPEC]
        op = self.state[kn.S_OP:kn.S_OP + kn.N_OP]
        thr = self.thresholds.applied(bool(used), op)
        self.last_thresholds = thr
        self.change.step(self._r, thr)
        r = self._r.copy()
        with np.errstate(invalid='ignore'):
            f = np.abs(r) > thr
        return r, f, self.isolator.step(t, f, self._comm_ok(valid, code))

    def run_recording(self, rec) -> FdiOutput:
        """A whole :class:`joint_fdi.core.recording.Recording` (with its duty trace, if any)."""
        return self.run(rec.t, rec.u, rec.valid, rec.trace, rec.comm_code)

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
        if trace is None or self.n_trace == 0 or np.shape(trace) != (n, self.n_trace):
            tr = np.zeros((n, max(self.n_trace, 1)))
            has = np.zeros(n, dtype=np.uint8)
        else:
            tr = np.ascontiguousarray(trace, dtype=np.float64)
            has = np.all(np.isfinite(tr), axis=1).astype(np.uint8)
        used = np.zeros(n, dtype=np.uint8)
        op = np.zeros((n, kn.N_OP))
        kn.fdi_run(self.state, self.pv, self.table, self.dep, u, valid, tr, has, r, used, op)
        if self.spectral is not None:
            r[:, R_SPEC0:R_SPEC0 + N_SPEC] = self.spectral.run(
                np.asarray(t, np.float64), u, valid, r)[:, :N_SPEC]
        thr = self.thresholds.applied(used.astype(bool), op)
        self.change.run(r, thr)
        with np.errstate(invalid='ignore'):
            flags = np.abs(r) > thr
        verdict = self.isolator.run(np.asarray(t, np.float64), flags,
                                    self._comm_ok(valid, code))
        return FdiOutput(t=np.asarray(t, np.float64), residuals=r, flags=flags,
                         verdict=verdict, availability=self.availability,
                         used_trace=used.astype(bool), op=op, applied=thr)
