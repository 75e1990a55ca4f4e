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

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from joint_fdi.kernel import svf_coefficients
from joint_fdi.params import FdiParams
from joint_fdi.signals import G_THM, IN_THETA_M, RESIDUAL_INDEX
from joint_msgs_py.typed_params import ParameterError, Validated, build
from joint_msgs_py.typed_params import field_spec as _f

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


class SpectralParameterError(ParameterError):
    """A spectral-detector parameter is invalid; the message names the field."""


@dataclass(frozen=True)
class SpectralParams(Validated):
    """Settings of the order-spectrum detector (angles of the motor side)."""

    window_rev: float = _f('rev', 0.0, 1000.0, lo_open=True, default=8.0,
                           doc='analysed travel: motor revolutions per window')
    block_rev: float = _f('rev', 0.0, 100.0, lo_open=True, default=0.5,
                          doc='the window slides (and is re-evaluated) in blocks of this travel')
    order_min: float = _f('-', 0.0, 1000.0, lo_open=True, default=1.0,
                          doc='lowest watched order (cycles per motor revolution)')
    order_max: float = _f('-', 0.0, 1000.0, lo_open=True, default=20.0,
                          doc='highest watched order')
    order_step: float = _f('-', 0.0, 1.0, lo_open=True, default=0.25,
                           doc='spacing of the watched orders; 1/order_step must be an integer')
    exclude_orders: tuple = dataclasses.field(default=(), metadata={
        'doc': 'orders not watched (known fault-free lines, e.g. cogging); on the order grid'})
    grid_per_rev: int = _f('-', 8, 4096, default=128,
                           doc='angle-grid points per motor revolution (resampling)')
    min_speed_rad_s: float = _f('rad/s', 0.0, 1e4, lo_open=True, default=5.0,
                                doc='sample intervals slower than this are not analysed')
    max_frequency_hz: float = _f('Hz', 0.0, 1e5, lo_open=True, default=120.0,
                                 doc='an order enters only while k |dtheta_m| / 2 pi is below '
                                     'this (filter compensation limit)')
    min_coverage: float = _f('-', 0.0, 1.0, lo_open=True, default=0.7,
                             doc='share of the window an order needs to be evaluated')
    min_direction_share: float = _f('-', 0.0, 0.5, lo_open=True, default=0.2,
                                    doc='the position- and direction-locked parts of an order '
                                        'are separated when the window travelled at least this '
                                        'share in each direction; else both outputs carry the '
                                        'combined amplitude')
    max_window_s: float = _f('s', 0.0, 1e6, lo_open=True, default=5.0,
                             doc='the window is stale (NaN) when its oldest data are older')
    compensate_filter: bool = dataclasses.field(default=True, metadata={
        'doc': "divide by the kernel's model-filter response (off: raw residual spectra)"})

    def __post_init__(self) -> None:
        try:
            super().__post_init__()
        except ParameterError as err:
            raise SpectralParameterError(str(err)) from None
        _check(isinstance(self.grid_per_rev, int) and not isinstance(self.grid_per_rev, bool),
               f'grid_per_rev must be an integer, got {self.grid_per_rev!r}')
        _check(isinstance(self.compensate_filter, bool),
               f'compensate_filter must be true or false, got {self.compensate_filter!r}')
        per = 1.0 / self.order_step
        _check(abs(per - round(per)) < 1e-9, f'1/order_step must be an integer, got order_step '
               f'{self.order_step!r}')
        _check(self.order_min <= self.order_max, f'order_min {self.order_min!r} must be <= '
               f'order_max {self.order_max!r}')
        _check(_on_grid(self.order_min, self.order_step),
               f'order_min {self.order_min!r} must be a multiple of order_step '
               f'{self.order_step!r}')
        _check(self.grid_per_rev >= 4 * self.order_max,
               f'grid_per_rev {self.grid_per_rev} must be >= 4 x order_max '
               f'({4 * self.order_max:g}) for the resampling')
        blk = self.block_rev * self.grid_per_rev
        _check(abs(blk - round(blk)) < 1e-9 and round(blk) >= 1,
               f'block_rev x grid_per_rev must be a whole number of grid points, got {blk:g}')
        nb = self.window_rev / self.block_rev
        _check(abs(nb - round(nb)) < 1e-9 and round(nb) >= 2,
               f'window_rev / block_rev must be an integer >= 2, got {nb:g}')
        if not isinstance(self.exclude_orders, tuple):
            raise SpectralParameterError(f'exclude_orders must be a list of orders, got '
                                         f'{self.exclude_orders!r}')
        watched = self.orders_all()
        for x in self.exclude_orders:
            _check(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
                   f'exclude_orders: {x!r} is not a finite number')
            _check(np.any(np.abs(watched - x) < 1e-9),
                   f'exclude_orders: {x!r} is not a watched order ({self.order_min:g}..'
                   f'{self.order_max:g} in steps of {self.order_step:g})')
        _check(self.orders().size > 0, 'every watched order is excluded')

    def orders_all(self) -> NDArray[np.float64]:
        """Every order of the grid order_min..order_max (before the exclusions)."""
        per = round(1.0 / self.order_step)
        lo = round(self.order_min * per)
        hi = math.floor(self.order_max * per + 1e-9)
        return np.arange(lo, hi + 1) / per

    def orders(self) -> NDArray[np.float64]:
        """The watched orders (cycles per motor revolution)."""
        o = self.orders_all()
        keep = np.array([not any(abs(v - x) < 1e-9 for x in self.exclude_orders) for v in o],
                        dtype=bool)
        return o[keep]

    def to_dict(self) -> dict:
        """Plain mapping (lists for tuples) that :meth:`from_dict` reads back."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> SpectralParams:
        """Build from a mapping (e.g. a YAML section); missing keys keep their defaults.

        Raises :class:`SpectralParameterError` (a ValueError) naming the field on an unknown
        key, a wrong type or a value out of range.
        """
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise SpectralParameterError(f'spectral parameters must be a mapping, got '
                                         f'{type(data).__name__}')
        full = cls().to_dict()
        unknown = sorted(set(data) - set(full))
        if unknown:
            raise SpectralParameterError(f'unknown spectral parameter {unknown[0]!r} (known: '
                                         f'{", ".join(full)})')
        full.update(data)
        try:
            return build(cls, full, 'spectral')
        except SpectralParameterError:
            raise
        except ParameterError as err:
            raise SpectralParameterError(str(err)) from None


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise SpectralParameterError(f'SpectralParams.{msg}')


def _on_grid(x: float, step: float) -> bool:
    return abs(x / step - round(x / step)) < 1e-9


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


# ----------------------------------------------------------------------------- compiled core
# scalar state slots
(F_HAS_PREV, F_T, F_TH, F_X, F_CUR, F_NDONE, F_OUT_POS, F_OUT_DIR, F_OUT_SHARE,
 F_T_OLDEST, F_WIN_OK) = range(11)
F_LEN = 11
N_OUT = 3
# per-block real sums: count, sum x, sum s, sum s x, time of the first grid point
(BR_N, BR_X, BR_S, BR_SX, BR_T0) = range(5)
BR_LEN = 5
# per-block per-order complex sums: x e, s x e, e, s e  (e = gated phasor / H)
(BC_X, BC_SX, BC_E, BC_SE) = range(4)
# configuration vector slots
(C_DTH, C_L, C_NB, C_MBLK, C_WMIN, C_OMCAP, C_DOM, C_NH, C_COV, C_MAXAGE,
 C_MINDIR) = range(11)
C_LEN = 11


@numba.njit(cache=True, error_model='numpy')
def _reset(fs, bc, bw, br, amp) -> None:
    fs[:] = 0.0
    fs[F_OUT_POS] = np.nan
    fs[F_OUT_DIR] = np.nan
    fs[F_OUT_SHARE] = np.nan
    bc[:] = 0.0
    bw[:] = 0.0
    br[:] = 0.0
    amp[:] = np.nan


@numba.njit(cache=True, error_model='numpy')
def _evaluate(fs, bc, bw, br, amp, cfg, cur) -> None:
    """Spectra of the window = every block slot except ``cur`` (the one being filled)."""
    nslot = br.shape[0]
    k_n = bw.shape[2]
    n = 0.0
    sx = 0.0
    ss = 0.0
    ssx = 0.0
    t0 = np.inf
    for j in range(nslot):
        if j == cur:
            continue
        n += br[j, BR_N]
        sx += br[j, BR_X]
        ss += br[j, BR_S]
        ssx += br[j, BR_SX]
        t0 = min(t0, br[j, BR_T0])
    mx = sx / n
    ms = ss / n
    msx = ssx / n
    det = 1.0 - ms * ms
    if det > 1e-9:
        a = (mx - ms * msx) / det
        b = (msx - ms * mx) / det
    else:                       # one direction only: s x carries no new information
        a = mx
        b = 0.0
    best_x = -1.0
    best_y = -1.0
    best_c = -1.0
    share = np.nan
    need = cfg[C_COV] * n
    for k in range(k_n):
        cx = 0.0 + 0.0j
        csx = 0.0 + 0.0j
        ce = 0.0 + 0.0j
        cse = 0.0 + 0.0j
        w = 0.0
        sw = 0.0
        for j in range(nslot):
            if j == cur:
                continue
            cx += bc[j, BC_X, k]
            csx += bc[j, BC_SX, k]
            ce += bc[j, BC_E, k]
            cse += bc[j, BC_SE, k]
            w += bw[j, 0, k]
            sw += bw[j, 1, k]
        if w < need or w <= 0.0:
            amp[0, k] = np.nan
            amp[1, k] = np.nan
            continue
        # demodulated order k, the fitted constant and Coulomb-like parts removed
        px = (cx - a * ce - b * cse) / w
        py = (csx - a * cse - b * ce) / w
        # x = (P + Q s) e^{j k theta}: mean(x e) = P + sk Q, mean(s x e) = sk P + Q
        sk = sw / w
        separable = 0.5 * (1.0 - abs(sk)) >= cfg[C_MINDIR]
        if separable:
            dk = 1.0 - sk * sk
            pp = (px - sk * py) / dk
            py = (py - sk * px) / dk
            px = pp
        else:                   # (almost) one direction: the parts cannot be told apart
            py = px
        xk = abs(px) * 2.0
        yk = abs(py) * 2.0
        ck = max(xk, yk)
        if ck > best_c:
            best_c = ck
            share = yk * yk / (xk * xk + yk * yk) if separable and ck > 0.0 else np.nan
        amp[0, k] = xk
        amp[1, k] = yk
        best_x = max(best_x, xk)
        best_y = max(best_y, yk)
    fs[F_OUT_POS] = best_x if best_x >= 0.0 else np.nan
    fs[F_OUT_DIR] = best_y if best_y >= 0.0 else np.nan
    fs[F_OUT_SHARE] = share
    fs[F_T_OLDEST] = t0
    fs[F_WIN_OK] = 1.0


@numba.njit(cache=True, error_model='numpy')
def _enter(fs, bc, bw, br, amp, hk, gate, ph, nk, cfg, m, s, xv, t) -> None:
    """One grid point (index m, direction s, value xv) into the block being filled."""
    cur = int(fs[F_CUR])
    if br[cur, BR_N] == 0.0:
        br[cur, BR_T0] = t
    br[cur, BR_N] += 1.0
    br[cur, BR_X] += xv
    br[cur, BR_S] += s
    br[cur, BR_SX] += s * xv
    lt = int(cfg[C_L])
    mm = m % lt
    for k in range(nk.shape[0]):
        if gate[k] == 0:
            continue
        e = ph[(nk[k] * mm) % lt] * hk[k]
        bc[cur, BC_X, k] += xv * e
        bc[cur, BC_SX, k] += (s * xv) * e
        bc[cur, BC_E, k] += e
        bc[cur, BC_SE, k] += s * e
        bw[cur, 0, k] += 1.0
        bw[cur, 1, k] += s
    if br[cur, BR_N] >= cfg[C_MBLK]:
        nslot = br.shape[0]
        nxt = (cur + 1) % nslot
        br[nxt, :] = 0.0
        bw[nxt, :, :] = 0.0
        bc[nxt, :, :] = 0.0
        fs[F_CUR] = nxt
        done = fs[F_NDONE] + 1.0
        done = min(done, cfg[C_NB])
        fs[F_NDONE] = done
        if done >= cfg[C_NB]:
            _evaluate(fs, bc, bw, br, amp, cfg, nxt)


@numba.njit(cache=True, error_model='numpy')
def spec_step(fs, bc, bw, br, amp, hk, gate, ph, nk, orders, hinv, cfg,
              t: float, thm: float, x: float, ok: int, out) -> None:
    """One aligned sample: ``thm`` (rad), ``x`` = d^ (N m), ``ok`` = inputs valid; ``out`` (2,)."""
    out[0] = np.nan
    out[1] = np.nan
    out[2] = np.nan
    if ok == 0 or not (math.isfinite(t) and math.isfinite(thm) and math.isfinite(x)):
        fs[F_HAS_PREV] = 0.0          # never interpolate across an invalid sample
        return
    if fs[F_HAS_PREV] != 0.0:
        dt = t - fs[F_T]
        a = fs[F_TH]
        xa = fs[F_X]
        if dt > 0.0 and thm != a:
            w = (thm - a) / dt
            if abs(w) >= cfg[C_WMIN]:
                d = cfg[C_DTH]
                if thm > a:
                    m0 = math.floor(a / d) + 1.0
                    count = int(math.floor(thm / d) - m0) + 1
                    step = 1
                    s = 1.0
                else:
                    m0 = math.ceil(a / d) - 1.0
                    count = int(m0 - math.ceil(thm / d)) + 1
                    step = -1
                    s = -1.0
                if count > 0:
                    aw = abs(w)
                    om_cap = cfg[C_OMCAP]
                    dom = cfg[C_DOM]
                    nh = int(cfg[C_NH])
                    for k in range(nk.shape[0]):
                        om = orders[k] * aw
                        if om > om_cap:
                            gate[k] = 0
                            continue
                        gate[k] = 1
                        pos = om / dom
                        i = int(pos)
                        if i >= nh:
                            i = nh - 1
                        f = pos - i
                        h = hinv[i] + f * (hinv[i + 1] - hinv[i])
                        hk[k] = h if w > 0.0 else h.conjugate()
                    mi = int(m0)
                    for i in range(count):
                        m = mi + step * i
                        alpha = (m * d - a) / (thm - a)
                        xv = xa + alpha * (x - xa)
                        _enter(fs, bc, bw, br, amp, hk, gate, ph, nk, cfg, m, s, xv, t)
    fs[F_HAS_PREV] = 1.0
    fs[F_T] = t
    fs[F_TH] = thm
    fs[F_X] = x
    if fs[F_WIN_OK] != 0.0 and t - fs[F_T_OLDEST] <= cfg[C_MAXAGE]:
        out[0] = fs[F_OUT_POS]
        out[1] = fs[F_OUT_DIR]
        out[2] = fs[F_OUT_SHARE]


@numba.njit(cache=True, error_model='numpy')
def spec_run(fs, bc, bw, br, amp, hk, gate, ph, nk, orders, hinv, cfg, t, thm, x, ok,
             out) -> None:
    """:func:`spec_step` over every sample (rows of ``out`` (n, N_OUT))."""
    for j in range(t.shape[0]):
        spec_step(fs, bc, bw, br, amp, hk, gate, ph, nk, orders, hinv, cfg, t[j], thm[j], x[j],
                  ok[j], out[j])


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

    def __init__(self, params: FdiParams, sp: SpectralParams = SpectralParams()) -> None:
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
        _reset(self._fs, self._bc, self._bw, self._br, self._amp)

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

        ``u``: inputs (:data:`joint_fdi.signals.INPUT_NAMES`), ``valid``: one flag per signal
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
