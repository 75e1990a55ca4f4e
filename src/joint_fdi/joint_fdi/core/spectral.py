"""Signal-model detection (thesis 2.2.1.2, outlook 7.2): order spectra of the motor-side torque.

Bearing wear and torque ripple (thesis 3.2.1, 4.2.4) add a motor-side torque that is periodic in
the motor *angle*; since the speed varies, the analysis runs over theta_m, not over time (order
tracking).  The analysed signal is the FDI's own motor-side torque balance

    d^ = obs_tau_f - par_none + obs_tau_d / N = tau_m^ - B_m ddtheta_m - tau_J / N,

the torque the motor delivers beyond inertia and gear (friction, cogging, wear, ripple), as it
comes out of the kernel's model filter (``processing.model_filter_hz``); the damping term is
added back because its link velocity (dq from the link encoder, noisy) is not needed here.
Per sample:

1. **resampling on theta_m**: between two valid samples every point of a uniform angle grid
   (``grid_per_rev`` per revolution) that the motor passed gets d^ by linear interpolation, with
   the direction of motion s = +-1 and the speed w of that sample interval; intervals slower than
   ``min_speed_rad_s`` are skipped (stiction, encoder quantization); nothing is interpolated
   across an invalid sample;
2. **filter compensation**: each grid value enters order k with the phasor
   ``exp(-j k theta) / H(j k w)``, H the model filter's discrete response times the mean gain of
   the linear interpolation (``sinc^2``), both known from the FDI parameters, so that a line
   ``A sin(k theta)`` is measured at its size at any speed and in both directions (H(-jW) is the
   conjugate: the filter's phase flips with the direction); an order takes a grid point only
   while ``k |w| / 2 pi <= max_frequency_hz`` (beyond, the filter has removed too much);
3. **sliding DFT**: per block of ``block_rev`` revolutions the sums of every order are kept; the
   window is the last ``window_rev / block_rev`` complete blocks (``window_rev`` revolutions of
   travel), evaluated at each block end; an order counts when it took at least ``min_coverage``
   of the window's grid points;
4. **fault-free model**: a constant torque ``a`` and a Coulomb-like friction ``b s`` are fitted to
   the window (means of d^ and s d^) and their share of every order removed -- the friction's
   sign change at each reversal would otherwise leak into all orders; orders in
   ``exclude_orders`` (known fault-free lines, e.g. cogging or a torque-sensor ripple) are not
   watched (none by default: the FDI parameters hold no cogging table);
5. **position- and direction-locked parts**: per order the window gives ``mean(d^ e_k)`` and
   ``mean(s d^ e_k)``; with the line modelled as ``(P + Q s) e^{j k theta}`` and ``s_k`` the mean
   direction, ``[1 s_k; s_k 1] [P; Q]`` equals them.  ``2|P|`` is the amplitude of a torque that
   depends on the angle only (bearing wear), ``2|Q|`` of one that changes sign with the motion
   (position-dependent friction: the catalogue's torque ripple).  When the window travelled less
   than ``min_direction_share`` in one of the directions the two cannot be told apart and both
   carry the combined amplitude.

Outputs (:data:`NAMES`): ``spec_pos_amp`` (N m), the largest ``2|P_k|`` over the watched orders;
``spec_dir_amp`` (N m), the largest ``2|Q_k|``; ``spec_dir_share`` (-), ``|Q|^2 / (|P|^2 +
|Q|^2)`` at the order with the largest amplitude -- an isolation feature (~0 bearing wear, ~1
torque ripple), not a residual: meaningful only while an amplitude flags, NaN when the window
has no reversal.  All NaN while not evaluable: the sample's motor encoder or residuals are
invalid (missing stream, kernel warm-up or recovery), the first window is not full, no order is
covered, or the window's oldest data are older than ``max_window_s`` (the motor moved too
little or too slowly to refresh it).  :meth:`SpectralDetector.spectrum` gives the per-order
amplitudes of the last window.

The detector reads ``theta_m`` and the kernel residuals ``obs_tau_f``, ``par_none`` and
``obs_tau_d`` (signal groups: torque current -- line currents or i_q --, motor encoder, link
encoder, joint torque) and its FDI parameters only.  :meth:`SpectralDetector.run` is a compiled
loop over the same compiled step as :meth:`SpectralDetector.step`: bit-identical outputs.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.order_tracking import (
    BR_LEN, C_COV, C_DOM, C_DTH, C_L, C_LEN, C_MAXAGE, C_MBLK, C_MINDIR, C_NB, C_NH, C_OMCAP,
    C_WMIN, F_LEN, N_OUT, spec_reset, spec_run, spec_step,
)
from joint_fdi.core.params import FdiParams
from joint_fdi.core.residual_kernel import svf_coefficients
from joint_fdi.core.signals import G_THM, IN_THETA_M, RESIDUAL_INDEX
from joint_fdi.core.spectral_params import SpectralParameterError, SpectralParams

NAMES = ('spec_pos_amp', 'spec_dir_amp', 'spec_dir_share')
UNITS = ('N m', 'N m', '-')
LABELLED_NAMES = ('spec_pos_amp_nm', 'spec_dir_amp_nm', 'spec_dir_share')
#: the outputs that are residuals (thresholded); spec_dir_share is an isolation feature
RESIDUAL_OUTPUTS = ('spec_pos_amp', 'spec_dir_amp')
#: kernel residuals the detector reads (they combine to the motor-side torque balance)
RESIDUALS_USED = ('obs_tau_f', 'par_none', 'obs_tau_d')
#: signal groups it depends on (through those residuals and theta_m); 'current' = line
#: currents or the DSP's i_q, as the kernel's processing.current_source picks
GROUPS_USED = ('motor_encoder', 'link_encoder', 'joint_torque', 'current')

H_POINTS = 4096          # compensation table points over [0, 2 pi max_frequency_hz]
MIN_FILTER_GAIN = 1e-3   # the compensation may amplify at most 1000x
#: the detector's settings when none are given
DEFAULT_SPECTRAL_PARAMS = SpectralParams()


def filter_response(params: FdiParams, omega: NDArray[np.float64]) -> NDArray[np.complex128]:
    """The kernel model filter's response at ``omega`` (rad/s of signal frequency), discrete.

    ``y_k = (x_k + x_{k+1}) / 2``, ``x_{k+1} = A x_k + B u_k`` (:func:`kernel.svf`), i.e.
    ``H(z) = (1 + z) / 2 * [(z - A11) B0 + A01 B1] / det(z I - A)`` at ``z = exp(j omega T)``.
    """
    t = params.processing.sample_period_s
    a00, a01, a10, a11, b0, b1, _w = svf_coefficients(params.processing.model_filter_hz, t)
    z = np.exp(1j * np.asarray(omega, dtype=np.float64) * t)
    det = (z - a00) * (z - a11) - a01 * a10
    return 0.5 * (1.0 + z) * ((z - a11) * b0 + a01 * b1) / det


def interpolation_response(period_s: float, omega: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean gain of linear interpolation between samples ``period_s`` apart: sinc^2."""
    half = 0.5 * np.asarray(omega, dtype=np.float64) * period_s
    safe = np.where(half == 0.0, 1.0, half)
    return np.where(half == 0.0, 1.0, (np.sin(safe) / safe) ** 2)


# ----------------------------------------------------------------------------- the detector
class SpectralDetector:
    """Order spectra of the motor-side torque balance over theta_m (see the module docstring).

    Parameters
    ----------
    params
        The FDI parameters (the model filter and sample period set the compensation).
    sp
        Detector settings.
    """

    names = NAMES
    units = UNITS
    labelled_names = LABELLED_NAMES

    def __init__(self, params: FdiParams, sp: SpectralParams = DEFAULT_SPECTRAL_PARAMS) -> None:
        if not isinstance(sp, SpectralParams):
            raise SpectralParameterError(f'sp must be SpectralParams, got {type(sp).__name__}')
        self.params = params
        self.sp = sp
        period = params.processing.sample_period_s
        om_cap = 2.0 * math.pi * sp.max_frequency_hz
        if sp.max_frequency_hz >= 0.4 / period:
            raise SpectralParameterError(
                f'SpectralParams.max_frequency_hz {sp.max_frequency_hz:g} Hz must be below '
                f'0.4 x the sample rate ({0.4 / period:g} Hz)')
        grid = np.linspace(0.0, om_cap, H_POINTS + 1)
        if sp.compensate_filter:
            h = filter_response(params, grid) * interpolation_response(period, grid)
            if np.min(np.abs(h)) < MIN_FILTER_GAIN:
                raise SpectralParameterError(
                    f'SpectralParams.max_frequency_hz {sp.max_frequency_hz:g} Hz: the model '
                    f'filter ({params.processing.model_filter_hz:g} Hz) passes less than '
                    f'{MIN_FILTER_GAIN:g} there; lower it')
        else:
            h = np.ones(H_POINTS + 1, dtype=np.complex128)
        #: compensation table 1 / H over [0, 2 pi max_frequency_hz]
        self._hinv = (1.0 / h).astype(np.complex128)
        self.orders = sp.orders()
        per = round(1.0 / sp.order_step)
        n_table = sp.grid_per_rev * per
        self._ph = np.exp(-2j * np.pi * np.arange(n_table) / n_table)
        self._nk = np.round(self.orders * per).astype(np.int64)
        nb = round(sp.window_rev / sp.block_rev)
        self.n_blocks = nb
        self._cfg = np.zeros(C_LEN)
        self._cfg[C_DTH] = 2.0 * math.pi / sp.grid_per_rev
        self._cfg[C_L] = n_table
        self._cfg[C_NB] = nb
        self._cfg[C_MBLK] = round(sp.block_rev * sp.grid_per_rev)
        self._cfg[C_WMIN] = sp.min_speed_rad_s
        self._cfg[C_OMCAP] = om_cap
        self._cfg[C_DOM] = om_cap / H_POINTS
        self._cfg[C_NH] = H_POINTS
        self._cfg[C_COV] = sp.min_coverage
        self._cfg[C_MAXAGE] = sp.max_window_s
        self._cfg[C_MINDIR] = sp.min_direction_share
        k = self.orders.size
        self._fs = np.zeros(F_LEN)
        self._bc = np.zeros((nb + 1, 4, k), dtype=np.complex128)
        self._bw = np.zeros((nb + 1, 2, k))
        self._br = np.zeros((nb + 1, BR_LEN))
        self._amp = np.zeros((2, k))
        self._hk = np.ones(k, dtype=np.complex128)
        self._gate = np.zeros(k, dtype=np.uint8)
        self._out = np.empty(N_OUT)
        self._i_tf = RESIDUAL_INDEX['obs_tau_f']
        self._i_par = RESIDUAL_INDEX['par_none']
        self._i_td = RESIDUAL_INDEX['obs_tau_d']
        self._inv_n = 1.0 / params.model.gear_ratio
        self.reset()

    def reset(self) -> None:
        """Start over (new recording)."""
        spec_reset(self._fs, self._bc, self._bw, self._br, self._amp)

    def _args(self):
        return (self._fs, self._bc, self._bw, self._br, self._amp, self._hk, self._gate,
                self._ph, self._nk, self.orders, self._hinv, self._cfg)

    def _signal(self, u: NDArray[np.float64], valid: NDArray[np.uint8],
                r: NDArray[np.float64]):
        u = np.asarray(u, dtype=np.float64)
        r = np.asarray(r, dtype=np.float64)
        valid = np.asarray(valid)
        thm = u[..., IN_THETA_M]
        x = (r[..., self._i_tf] - r[..., self._i_par]) + r[..., self._i_td] * self._inv_n
        ok = ((valid[..., G_THM] != 0) & np.isfinite(thm) & np.isfinite(x)).astype(np.uint8)
        return thm, x, ok

    def step(self, t: float, u: NDArray[np.float64], valid: NDArray[np.uint8],
             r: NDArray[np.float64]) -> NDArray[np.float64]:
        """One aligned sample -> ``(spec_pos_amp, spec_dir_amp)`` in N m (NaN: not evaluable).

        ``u``: inputs (:data:`joint_fdi.core.signals.INPUT_NAMES`), ``valid``: one flag per signal
        group, ``r``: the kernel's residuals of the sample (:data:`RESIDUAL_NAMES`).
        """
        thm, x, ok = self._signal(u, valid, r)
        spec_step(*self._args(), float(t), float(thm), float(x), int(ok), self._out)
        return self._out.copy()

    def run(self, t: NDArray[np.float64], u: NDArray[np.float64], valid: NDArray[np.uint8],
            r: NDArray[np.float64]) -> NDArray[np.float64]:
        """A whole recording: (n, N_OUT), bit-identical to :meth:`step` over its rows."""
        t = np.ascontiguousarray(t, dtype=np.float64)
        u = np.asarray(u)
        r = np.asarray(r)
        valid = np.asarray(valid)
        n = t.shape[0]
        if u.ndim != 2 or r.ndim != 2 or valid.ndim != 2 or not (
                u.shape[0] == r.shape[0] == valid.shape[0] == n):
            raise ValueError(f'run needs t (n,), u (n, N_IN), valid (n, N_GROUPS) and r (n, '
                             f'N_RES) with the same n, got {t.shape}, {u.shape}, '
                             f'{valid.shape}, {r.shape}')
        thm, x, ok = self._signal(u, valid, r)
        out = np.empty((n, N_OUT))
        spec_run(*self._args(), t, np.ascontiguousarray(thm), np.ascontiguousarray(x),
                 np.ascontiguousarray(ok), out)
        return out

    def spectrum(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(orders, position-locked, direction-locked)`` amplitudes (N m) of the last window.

        NaN for orders without enough coverage and before the first window is full.
        """
        return self.orders.copy(), self._amp[0].copy(), self._amp[1].copy()
