"""Optical incremental encoder (A/B quadrature + index Z) and its decoder.

Line signals (thesis Sec. 4.1, Fig. 4.7)
----------------------------------------
The true angle ``theta`` (rad) maps to the true quadrature count
``n = floor(theta * cpr / (2 pi))`` (:func:`encoder_true_count`).  The lines are a Gray
sequence of ``n mod 4`` (``0, 1, 2, 3 -> (A, B) = (0, 0), (1, 0), (1, 1), (0, 1)``; counting
up is the positive direction) and ``Z = 1`` only for ``n mod cpr == 0`` (one count wide, at
the zero angle of every revolution); mod is Python floor-mod, also for negative counts.
``cpr`` must be a multiple of 4 so that Z always sits in the same A/B state (as on a disc).

Decoder (:func:`encoder_update`, once per sensor period)
--------------------------------------------------------
1. The lines at the *previous* true count are re-read with the new ``line_force``, so a
   fault that starts or ends at standstill is seen as a line change, as in hardware.
2. Every count between the previous and the new true count is visited in order (the net
   path: motion inside one period is taken as monotonic; exact without faults), the forced
   levels (``-1`` normal, ``0`` stuck LOW, ``1`` stuck HIGH; thesis Sec. 4.2.1: a lost
   signal "will stay on LOW") are what the decoder sees.
3. Each observed A/B change is decoded with the standard 4x4 quadrature table
   (:func:`quad_step`): +1 / -1, or an illegal double change, which is counted in
   ``ENC_ERRORS`` and ignored.  With A stuck LOW only B toggles, the decoder counts
   -1, +1, -1, ... and the position freezes: an offset that persists after A returns
   (thesis Fig. 4.20).
4. Index correction (if enabled): on every observed *rising* Z flank the counter is snapped
   to the nearest multiple of ``cpr`` (half-way rounds up), which removes any offset smaller
   than half a revolution ("a positive flank on Z resets this offset", thesis 4.2.1).  This
   also happens while A or B are lost (the rule is applied to whatever the decoder sees);
   the thesis model lacked it ("the offset does not vanish on positive flanks of Z"),
   ``index_correction=False`` reproduces that behaviour.  With Z stuck LOW there are no
   flanks and hence no correction; Z released while the line is HIGH is a rising flank.
   Z forced HIGH away from the index is one (spurious) rising flank at the onset: the
   counter snaps to the nearest multiple of ``cpr``, then no flank while Z stays HIGH.
5. ``freeze`` (fault "skip increment"): "while active, no changes on the input signal can
   be detected" -- the counter is held, *including* the index correction; the decoder
   still tracks the line levels (so decoding resumes from the actual lines without a
   spurious count when the freeze ends) and still counts illegal transitions.  The offset
   accumulated while frozen is removed at the first rising Z flank after the freeze ends
   (thesis Fig. 4.18: the offset vanishes at the next zero crossing).
6. ``ENC_POS = count * 2 pi / cpr`` (rad) and ``ENC_VEL`` = backward difference of
   ``ENC_POS`` over ``dt_s`` (rad/s), optionally through a first-order low-pass
   discretised exactly for a held input: ``v = a v_prev + (1 - a) raw``,
   ``a = exp(-2 pi f dt)``.  An index snap is a real position jump and shows in the velocity.

Decoder state (float64 array of length ``ENC_STATE_LEN``; counts are integer-valued, exact
below 2**53): see the ``ENC_*`` slot constants.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import typing

import numba
import numpy as np
from numpy.typing import NDArray

from .analog import SensorParameterError, check_int, check_real

__all__ = [
    "EncoderParams",
    "EncoderKernelParams",
    "ENC_COUNT",
    "ENC_TRUE_COUNT",
    "ENC_LAST_A",
    "ENC_LAST_B",
    "ENC_LAST_Z",
    "ENC_POS",
    "ENC_VEL",
    "ENC_ERRORS",
    "ENC_INDEX_FLANKS",
    "ENC_INITIALIZED",
    "ENC_STATE_LEN",
    "LINE_NORMAL",
    "LINE_STUCK_LOW",
    "LINE_STUCK_HIGH",
    "LINE_A",
    "LINE_B",
    "LINE_Z",
    "QUAD_ILLEGAL",
    "encoder_true_count",
    "encoder_lines",
    "quad_step",
    "encoder_init",
    "encoder_update",
    "new_encoder_state",
    "no_line_force",
]

TWO_PI = 2.0 * math.pi

# ---- decoder state slots ----------------------------------------------------------------
ENC_COUNT = 0  #: decoder counter (counts)
ENC_TRUE_COUNT = 1  #: true count at the last call (counts), the start of the next path
ENC_LAST_A = 2  #: last level of A seen by the decoder (after forcing), 0/1
ENC_LAST_B = 3  #: last level of B seen by the decoder, 0/1
ENC_LAST_Z = 4  #: last level of Z seen by the decoder, 0/1
ENC_POS = 5  #: measured position count * 2 pi / cpr (rad)
ENC_VEL = 6  #: velocity estimate (rad/s)
ENC_ERRORS = 7  #: number of illegal (double) A/B transitions seen since init
ENC_INDEX_FLANKS = 8  #: number of rising Z flanks seen by the decoder since init
ENC_INITIALIZED = 9  #: 1.0 after encoder_init
ENC_STATE_LEN = 10

# ---- line forcing (line_force entries) and line order ------------------------------------
LINE_NORMAL = -1  #: line passes the true signal
LINE_STUCK_LOW = 0  #: line stays LOW (lost signal, thesis 4.2.1)
LINE_STUCK_HIGH = 1  #: line stays HIGH
LINE_A = 0
LINE_B = 1
LINE_Z = 2

QUAD_ILLEGAL = 2  #: quad_step result for a double (A and B) change


class EncoderKernelParams(typing.NamedTuple):
    """Numba-friendly encoder parameters (build with ``EncoderParams.kernel()``).

    Attributes
    ----------
    counts_per_rev : int
        Quadrature counts per revolution.
    velocity_filter_hz : float
        Velocity low-pass corner (Hz); 0 = raw backward difference.
    index_correction : bool
        Snap the counter on rising Z flanks.
    """

    counts_per_rev: int
    velocity_filter_hz: float
    index_correction: bool


@dataclass(frozen=True)
class EncoderParams:
    """Incremental encoder parameters.

    Parameters
    ----------
    counts_per_rev : int
        Quadrature counts per revolution (4 x lines), positive multiple of 4, e.g. 20000.
    velocity_filter_hz : float
        Corner frequency (Hz) of the first-order low-pass on the backward-difference
        velocity, ``>= 0``; 0 gives the raw backward difference.
    index_correction : bool
        If True a rising flank of Z snaps the counter to the nearest multiple of
        ``counts_per_rev``.
    """

    counts_per_rev: int
    velocity_filter_hz: float = 0.0
    index_correction: bool = True

    def __post_init__(self) -> None:
        """Validate the fields and normalise their types."""
        owner = type(self).__name__
        cpr = check_int(owner, "counts_per_rev", self.counts_per_rev, min_value=4, max_value=2**40)
        if cpr % 4 != 0:
            raise SensorParameterError(
                f"{owner}.counts_per_rev must be a multiple of 4 (quadrature), got {cpr!r}"
            )
        object.__setattr__(self, "counts_per_rev", cpr)
        object.__setattr__(
            self,
            "velocity_filter_hz",
            check_real(owner, "velocity_filter_hz", self.velocity_filter_hz, min_value=0.0),
        )
        if not isinstance(self.index_correction, (bool, np.bool_)):
            raise SensorParameterError(
                f"{owner}.index_correction must be a bool, got "
                f"{type(self.index_correction).__name__} {self.index_correction!r}"
            )
        object.__setattr__(self, "index_correction", bool(self.index_correction))

    @property
    def rad_per_count(self) -> float:
        """Position resolution ``2 pi / counts_per_rev`` (rad)."""
        return TWO_PI / self.counts_per_rev

    def kernel(self) -> EncoderKernelParams:
        """Return the NamedTuple consumed by the njit kernels."""
        return EncoderKernelParams(
            counts_per_rev=int(self.counts_per_rev),
            velocity_filter_hz=float(self.velocity_filter_hz),
            index_correction=bool(self.index_correction),
        )


# --------------------------------------------------------------------------- kernels
@numba.njit(cache=True)
def encoder_true_count(theta_rad: float, counts_per_rev: int) -> int:
    """Return the true quadrature count ``floor(theta * cpr / (2 pi))``.

    Parameters
    ----------
    theta_rad : float
        True angle (rad), finite.
    counts_per_rev : int
        Quadrature counts per revolution.

    Returns
    -------
    int
        Count (may be negative).
    """
    return math.floor(theta_rad * counts_per_rev / TWO_PI)


@numba.njit(cache=True)
def encoder_lines(count: int, counts_per_rev: int) -> tuple[int, int, int]:
    """Return the encoder line levels ``(a, b, z)`` (0/1) at an integer count.

    Parameters
    ----------
    count : int
        Quadrature count (any sign).
    counts_per_rev : int
        Quadrature counts per revolution (needed for Z).

    Returns
    -------
    tuple of int
        ``(A, B)`` from ``count mod 4 = 0, 1, 2, 3 -> (0, 0), (1, 0), (1, 1), (0, 1)``;
        ``Z = 1`` iff ``count mod counts_per_rev == 0``.
    """
    m = count & 3  # two's complement: equals Python floor-mod 4 for negative counts
    a = ((m + 1) >> 1) & 1
    b = m >> 1
    z = 1 if count % counts_per_rev == 0 else 0
    return a, b, z


@numba.njit(cache=True)
def quad_step(a0: int, b0: int, a1: int, b1: int) -> int:
    """Decode one A/B transition with the standard 4x4 quadrature table.

    Parameters
    ----------
    a0, b0 : int
        Previous levels (0/1).
    a1, b1 : int
        New levels (0/1).

    Returns
    -------
    int
        +1 (forward), -1 (backward), 0 (no change) or ``QUAD_ILLEGAL`` (both lines changed).
    """
    s0 = 2 * b0 + (a0 ^ b0)  # Gray state index 0..3
    s1 = 2 * b1 + (a1 ^ b1)
    d = (s1 - s0) & 3
    if d == 1:
        return 1
    if d == 3:
        return -1
    if d == 2:
        return QUAD_ILLEGAL
    return 0


@numba.njit(cache=True)
def _check_state(state: NDArray[np.float64]) -> None:
    """Raise ValueError if ``state`` is too short."""
    if state.shape[0] < ENC_STATE_LEN:
        raise ValueError("encoder state array shorter than ENC_STATE_LEN")


@numba.njit(cache=True)
def encoder_init(state: NDArray[np.float64], p: EncoderKernelParams, theta0_rad: float) -> None:
    """Home the decoder at the true angle ``theta0_rad``.

    Parameters
    ----------
    state : ndarray of float64, shape (ENC_STATE_LEN,)
        Decoder state, overwritten.
    p : EncoderKernelParams
        Encoder parameters.
    theta0_rad : float
        True angle at start (rad); counter = true count, lines = true lines, velocity 0.
    """
    _check_state(state)
    if not math.isfinite(theta0_rad):
        raise ValueError("encoder_init: theta0_rad must be finite")
    cpr = p.counts_per_rev
    n0 = encoder_true_count(theta0_rad, cpr)
    a, b, z = encoder_lines(n0, cpr)
    state[ENC_COUNT] = n0
    state[ENC_TRUE_COUNT] = n0
    state[ENC_LAST_A] = a
    state[ENC_LAST_B] = b
    state[ENC_LAST_Z] = z
    state[ENC_POS] = n0 * TWO_PI / cpr
    state[ENC_VEL] = 0.0
    state[ENC_ERRORS] = 0.0
    state[ENC_INDEX_FLANKS] = 0.0
    state[ENC_INITIALIZED] = 1.0


@numba.njit(cache=True)
def encoder_update(  # noqa: C901,PLR0915 -- compiled kernel
    state: NDArray[np.float64],
    p: EncoderKernelParams,
    theta_true_rad: float,
    dt_s: float,
    line_force: NDArray[np.int64],
    freeze: bool,
) -> None:
    """Advance the decoder to the true angle ``theta_true_rad`` (one sensor period).

    Cost is O(|change of true count|) with a few integer operations per count.

    Parameters
    ----------
    state : ndarray of float64, shape (ENC_STATE_LEN,)
        Decoder state from :func:`encoder_init`, updated in place.
    p : EncoderKernelParams
        Encoder parameters.
    theta_true_rad : float
        True angle at the end of the period (rad), finite.
    dt_s : float
        Sensor period (s), ``> 0``.
    line_force : ndarray of int64, shape (3,)
        Forcing of A, B, Z (``LINE_A/B/Z``): -1 normal, 0 stuck LOW, 1 stuck HIGH.
    freeze : bool or int
        Fault "skip increment": nonzero holds the counter (see module docstring).

    Raises
    ------
    ValueError
        Uninitialised/short state, non-finite angle, ``dt_s <= 0`` or a bad force value.
    """
    _check_state(state)
    if state[ENC_INITIALIZED] != 1.0:
        raise ValueError("encoder_update: state not initialised (call encoder_init)")
    if not math.isfinite(theta_true_rad):
        raise ValueError("encoder_update: theta_true_rad must be finite")
    if not dt_s > 0.0:
        raise ValueError("encoder_update: dt_s must be > 0")
    if line_force.shape[0] < 3:
        raise ValueError("encoder_update: line_force needs 3 entries (A, B, Z)")
    fa = line_force[LINE_A]
    fb = line_force[LINE_B]
    fz = line_force[LINE_Z]
    if fa < -1 or fa > 1 or fb < -1 or fb > 1 or fz < -1 or fz > 1:
        raise ValueError("encoder_update: line_force entries must be -1, 0 or 1")
    frozen = freeze != 0

    cpr = p.counts_per_rev
    half = cpr // 2
    n = np.int64(state[ENC_TRUE_COUNT])
    n_new = encoder_true_count(theta_true_rad, cpr)
    cnt = np.int64(state[ENC_COUNT])
    la = np.int64(state[ENC_LAST_A])
    lb = np.int64(state[ENC_LAST_B])
    lz = np.int64(state[ENC_LAST_Z])
    errors = np.int64(state[ENC_ERRORS])
    flanks = np.int64(state[ENC_INDEX_FLANKS])

    step = 1 if n_new >= n else -1
    nsteps = abs(n_new - n)
    r = n % cpr  # position within the revolution, tracked incrementally
    for k in range(nsteps + 1):
        if k > 0:  # k == 0 re-reads the previous count with the new forcing
            n += step
            r += step
            if r == cpr:
                r = 0
            elif r < 0:
                r = cpr - 1
        m = n & 3
        a = ((m + 1) >> 1) & 1
        b = m >> 1
        z = 1 if r == 0 else 0
        if fa >= 0:
            a = fa
        if fb >= 0:
            b = fb
        if fz >= 0:
            z = fz
        if a != la or b != lb:
            d = quad_step(la, lb, a, b)
            if d == QUAD_ILLEGAL:
                errors += 1
            elif not frozen:
                cnt += d
            la = a
            lb = b
        if z != lz:
            if z == 1:
                flanks += 1
                if p.index_correction and not frozen:
                    cnt = ((cnt + half) // cpr) * cpr
            lz = z

    pos_old = state[ENC_POS]
    pos = cnt * TWO_PI / cpr
    raw = (pos - pos_old) / dt_s
    if p.velocity_filter_hz > 0.0:
        alpha = math.exp(-TWO_PI * p.velocity_filter_hz * dt_s)
        vel = alpha * state[ENC_VEL] + (1.0 - alpha) * raw
    else:
        vel = raw

    state[ENC_COUNT] = cnt
    state[ENC_TRUE_COUNT] = n_new
    state[ENC_LAST_A] = la
    state[ENC_LAST_B] = lb
    state[ENC_LAST_Z] = lz
    state[ENC_POS] = pos
    state[ENC_VEL] = vel
    state[ENC_ERRORS] = errors
    state[ENC_INDEX_FLANKS] = flanks


# --------------------------------------------------------------------------- helpers
def new_encoder_state(
    params: EncoderParams | EncoderKernelParams, theta0_rad: float
) -> NDArray[np.float64]:
    """Allocate and home a decoder state.

    Parameters
    ----------
    params : EncoderParams or EncoderKernelParams
        Encoder parameters.
    theta0_rad : float
        True angle at start (rad).

    Returns
    -------
    ndarray of float64, shape (ENC_STATE_LEN,)
        Initialised decoder state.
    """
    kp = params.kernel() if isinstance(params, EncoderParams) else params
    state = np.zeros(ENC_STATE_LEN, dtype=np.float64)
    encoder_init(state, kp, float(theta0_rad))
    return state


def no_line_force() -> NDArray[np.int64]:
    """Return ``line_force`` with all three lines normal (``[-1, -1, -1]``, int64)."""
    return np.full(3, LINE_NORMAL, dtype=np.int64)
