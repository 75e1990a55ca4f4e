"""Tests of the incremental-encoder model against exact integer references.

Reference for every fault-free case: ``count == floor(theta * cpr / (2 pi))`` exactly and
``pos == count * 2 pi / cpr`` exactly (no tolerance).  Velocity bounds are stated per test.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from joint_sim.sensors import (
    ENC_COUNT, ENC_ERRORS, ENC_INDEX_FLANKS, ENC_INITIALIZED, ENC_LAST_A, ENC_LAST_B, ENC_LAST_Z,
    ENC_POS, ENC_STATE_LEN, ENC_TRUE_COUNT, ENC_VEL, LINE_A, LINE_B, LINE_STUCK_HIGH,
    LINE_STUCK_LOW, LINE_Z, QUAD_ILLEGAL, EncoderParams, SensorParameterError, encoder_init,
    encoder_lines, encoder_true_count, encoder_update, new_encoder_state, no_line_force, quad_step,
)

TWO_PI = 2.0 * np.pi
CPR = 20000
DT = 1e-3


def ref_count(theta: float, cpr: int = CPR) -> int:
    """Analytic true count."""
    return math.floor(theta * cpr / TWO_PI)


def forced(a: int = -1, b: int = -1, z: int = -1) -> np.ndarray:
    """Build a line_force array."""
    return np.array([a, b, z], dtype=np.int64)


def run(state, kp, thetas, force=None, freeze=False):
    """Feed a sequence of angles; return the decoder counts after each call."""
    lf = no_line_force() if force is None else force
    out = []
    for th in thetas:
        encoder_update(state, kp, float(th), DT, lf, freeze)
        out.append(int(state[ENC_COUNT]))
    return np.array(out, dtype=np.int64)


# --------------------------------------------------------------------------- lines
def test_lines_gray_sequence_and_index():
    seq = {0: (0, 0), 1: (1, 0), 2: (1, 1), 3: (0, 1)}
    for n in range(-3 * 40, 3 * 40 + 1):
        a, b, z = encoder_lines(n, 40)
        assert (a, b) == seq[n % 4], n
        assert z == (1 if n % 40 == 0 else 0), n
    # Z is one count wide at 0, +-cpr; absent right next to it
    assert encoder_lines(-CPR, CPR)[2] == 1
    assert encoder_lines(-1, CPR) == (0, 1, 0)
    assert encoder_lines(-CPR - 1, CPR)[2] == 0
    # consecutive counts differ in exactly one of A/B (Gray code), forward = +1
    for n in range(-10, 10):
        a0, b0, _ = encoder_lines(n, CPR)
        a1, b1, _ = encoder_lines(n + 1, CPR)
        assert (a0 != a1) + (b0 != b1) == 1
        assert quad_step(a0, b0, a1, b1) == 1
        assert quad_step(a1, b1, a0, b0) == -1


def test_quadrature_table_all_16_entries():
    order = [(0, 0), (1, 0), (1, 1), (0, 1)]
    for i, (a0, b0) in enumerate(order):
        for j, (a1, b1) in enumerate(order):
            expected = {0: 0, 1: 1, 3: -1, 2: QUAD_ILLEGAL}[(j - i) % 4]
            assert quad_step(a0, b0, a1, b1) == expected


def test_true_count_formula_negative_angles():
    for th in (-7.0, -1e-9, 0.0, 1e-9, 3.3, -TWO_PI, TWO_PI):
        assert encoder_true_count(th, CPR) == ref_count(th)


def test_init_homes_counter():
    kp = EncoderParams(CPR).kernel()
    st = np.full(ENC_STATE_LEN, 123.0)
    encoder_init(st, kp, -1.234)
    n0 = ref_count(-1.234)
    assert st[ENC_COUNT] == n0 and st[ENC_TRUE_COUNT] == n0
    assert st[ENC_POS] == n0 * TWO_PI / CPR
    assert st[ENC_VEL] == 0.0 and st[ENC_ERRORS] == 0.0 and st[ENC_INITIALIZED] == 1.0
    assert (st[ENC_LAST_A], st[ENC_LAST_B], st[ENC_LAST_Z]) == encoder_lines(n0, CPR)


# --------------------------------------------------------------------------- fault-free
@pytest.mark.parametrize("counts_per_period", [0.37, 3.3, 157.7, 12345.6])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_ramp_counts_exact(counts_per_period, direction):
    kp = EncoderParams(CPR).kernel()
    # start about 1/3 of the run before zero: negative angles, zero crossings both ways
    theta0 = -direction * 100.3 * counts_per_period * TWO_PI / CPR
    rate = direction * counts_per_period * TWO_PI / CPR / DT  # rad/s
    thetas = theta0 + rate * DT * np.arange(1, 301)
    st = new_encoder_state(kp, theta0)
    flanks = 0
    prev = ref_count(theta0)
    for th in thetas:
        encoder_update(st, kp, float(th), DT, no_line_force(), False)
        n = ref_count(th)
        assert st[ENC_COUNT] == n
        assert st[ENC_POS] == n * TWO_PI / CPR
        # rising Z flank whenever a multiple of cpr is entered
        lo, hi = (prev + 1, n) if n >= prev else (n, prev - 1)
        flanks += hi // CPR - (lo - 1) // CPR if hi >= lo else 0
        prev = n
    assert st[ENC_ERRORS] == 0
    assert st[ENC_INDEX_FLANKS] == flanks
    assert flanks >= 1  # every case crosses zero at least once


def test_reversals_between_samples_exact():
    kp = EncoderParams(36000).kernel()
    t = np.arange(1, 3001) * DT
    thetas = 0.05 * np.sin(2 * np.pi * 7.3 * t) + 0.003 * np.sin(2 * np.pi * 91.0 * t)
    st = new_encoder_state(kp, 0.0)
    counts = run(st, kp, thetas)
    assert_array_equal(counts, [ref_count(th, 36000) for th in thetas])
    assert st[ENC_ERRORS] == 0


def test_raw_velocity_within_one_lsb_per_dt():
    kp = EncoderParams(CPR, velocity_filter_hz=0.0).kernel()
    rate = 3.7  # rad/s, 11.8 counts per period
    lsb = TWO_PI / CPR
    st = new_encoder_state(kp, -0.2)
    vel = []
    for k in range(1, 501):
        encoder_update(st, kp, -0.2 + rate * k * DT, DT, no_line_force(), False)
        vel.append(st[ENC_VEL])
    vel = np.array(vel)
    assert np.all(np.abs(vel - rate) < lsb / DT)
    # the mean telescopes: error <= 2 LSB over the whole window
    assert abs(vel.mean() - rate) <= 2 * lsb / (DT * vel.size)


def test_filtered_velocity_converges_with_exact_discretisation():
    f_hz = 50.0
    kp = EncoderParams(CPR, velocity_filter_hz=f_hz).kernel()
    a = math.exp(-2 * math.pi * f_hz * DT)
    lsb = TWO_PI / CPR
    rate = -2.5
    st = new_encoder_state(kp, 0.3)
    for k in range(1, 301):
        encoder_update(st, kp, 0.3 + rate * k * DT, DT, no_line_force(), False)
        # y_k = sum (1-a) a^(k-j) (rate + e_j), |e_j| < lsb/dt
        gain = 1.0 - a**k
        assert abs(st[ENC_VEL] - rate * gain) <= gain * lsb / DT + 1e-12
    assert abs(st[ENC_VEL] - rate) < lsb / DT

    # impulse response of one position step of 100 counts, exact recursion
    st = new_encoder_state(kp, 0.0)
    jump = 100.5 * lsb
    encoder_update(st, kp, jump, DT, no_line_force(), False)
    v1 = (1 - a) * 100 * lsb / DT
    assert_allclose(st[ENC_VEL], v1, rtol=1e-12)
    for k in range(2, 20):
        encoder_update(st, kp, jump, DT, no_line_force(), False)
        assert_allclose(st[ENC_VEL], v1 * a ** (k - 1), rtol=1e-9)


# --------------------------------------------------------------------------- faults
def _ramp(theta_start, rate, n_steps):
    return theta_start + rate * DT * np.arange(1, n_steps + 1)


@pytest.mark.parametrize("index_correction", [True, False])
def test_a_stuck_low_freezes_counter_offset_persists(index_correction):
    kp = EncoderParams(CPR, index_correction=index_correction).kernel()
    rate = 20.0  # rad/s = 63.7 counts per period
    st = new_encoder_state(kp, 0.1)
    th = _ramp(0.1, rate, 50)
    assert_array_equal(run(st, kp, th), [ref_count(x) for x in th])
    c_loss = int(st[ENC_COUNT])

    # A lost for 100 periods (2 rad = 6366 counts, no Z on the way): B toggles only
    th = _ramp(th[-1], rate, 100)
    counts = run(st, kp, th, force=forced(a=LINE_STUCK_LOW))
    assert np.all(np.abs(counts - c_loss) <= 2)
    assert st[ENC_ERRORS] == 0

    # A back: the offset stays exactly constant while moving (no Z yet)
    th = _ramp(th[-1], rate, 50)
    counts = run(st, kp, th)
    offsets = np.array([ref_count(x) for x in th]) - counts
    assert np.all(offsets == offsets[0])
    moved = ref_count(th[0] - rate * DT) - c_loss  # counts travelled while A was lost
    assert abs(offsets[0] - moved) <= 2 and offsets[0] > 6000

    # the next rising Z flank (crossing 2 pi): removed with index correction only
    th = _ramp(th[-1], rate, 200)
    assert th[0] < TWO_PI < th[-1]
    counts = run(st, kp, th)
    after = np.array([ref_count(x) for x in th]) > CPR
    offsets = np.array([ref_count(x) for x in th]) - counts
    if index_correction:
        assert np.all(offsets[after] == 0)
    else:
        assert np.all(offsets == offsets[0])
    assert st[ENC_INDEX_FLANKS] == 1


def test_a_stuck_low_across_index_snaps_to_true_revolution():
    """Documented rule: the Z correction acts on what the decoder sees, also with A lost."""
    kp = EncoderParams(CPR, index_correction=True).kernel()
    st = new_encoder_state(kp, TWO_PI - 1.0)
    th = _ramp(TWO_PI - 1.0, 20.0, 100)  # crosses 2 pi with A lost
    counts = run(st, kp, th, force=forced(a=LINE_STUCK_LOW))
    crossed = np.array([ref_count(x) for x in th]) >= CPR
    assert np.all(np.abs(counts[crossed] - CPR) <= 2)  # snapped to the index, then frozen
    assert np.all(np.abs(counts[~crossed] - ref_count(TWO_PI - 1.0)) <= 2)


def test_force_change_at_standstill_is_a_line_change():
    kp = EncoderParams(CPR).kernel()
    theta = (4 * 101 + 1 + 0.5) * TWO_PI / CPR  # count mod 4 == 1 -> (A, B) = (1, 0)
    st = new_encoder_state(kp, theta)
    n0 = ref_count(theta)
    run(st, kp, [theta], force=forced(a=LINE_STUCK_LOW))  # (1,0) -> (0,0): -1
    assert st[ENC_COUNT] == n0 - 1
    run(st, kp, [theta])  # (0,0) -> (1,0): +1
    assert st[ENC_COUNT] == n0
    assert st[ENC_ERRORS] == 0


def test_b_stuck_high_offset():
    kp = EncoderParams(CPR, index_correction=False).kernel()
    st = new_encoder_state(kp, -0.5)
    th = _ramp(-0.5, -15.0, 80)  # backward, 47.7 counts per period
    c_loss = ref_count(-0.5)
    counts = run(st, kp, th, force=forced(b=LINE_STUCK_HIGH))
    assert np.all(np.abs(counts - c_loss) <= 2)
    th2 = _ramp(th[-1], -15.0, 40)
    counts = run(st, kp, th2)
    offsets = np.array([ref_count(x) for x in th2]) - counts
    assert np.all(offsets == offsets[0])
    assert abs(offsets[0] - (ref_count(th[-1]) - c_loss)) <= 2
    assert st[ENC_ERRORS] == 0


def test_freeze_offset_vanishes_at_index_flank():
    """Thesis Fig. 4.18: skip increment -> constant output, offset removed by the Z flank."""
    kp = EncoderParams(CPR, index_correction=True).kernel()
    rate = 10.0
    st = new_encoder_state(kp, 1.0)
    run(st, kp, _ramp(1.0, rate, 20))
    th = _ramp(1.2, rate, 50)  # frozen for 0.5 rad (1592 counts)
    c_freeze = int(st[ENC_COUNT])
    counts = run(st, kp, th, freeze=True)
    assert np.all(counts == c_freeze)  # "a constant value on the sensor's output"
    assert np.all(st[ENC_VEL] == 0.0)
    th2 = _ramp(th[-1], rate, 500)  # released; crosses 2 pi at about step 358
    counts = run(st, kp, th2)
    true = np.array([ref_count(x) for x in th2])
    offset = ref_count(th[-1]) - c_freeze
    assert offset > 1500
    before = true < CPR
    assert np.all(true[before] - counts[before] == offset)  # resumes without a jump
    assert np.all(counts[~before] == true[~before])  # vanishes at the Z flank
    assert st[ENC_ERRORS] == 0


def test_freeze_suppresses_index_correction_while_active():
    kp = EncoderParams(CPR, index_correction=True).kernel()
    st = new_encoder_state(kp, TWO_PI - 0.2)
    th = _ramp(TWO_PI - 0.2, 10.0, 40)  # frozen across 2 pi
    c_freeze = int(st[ENC_COUNT])
    counts = run(st, kp, th, freeze=np.int64(1))
    assert np.all(counts == c_freeze) and st[ENC_INDEX_FLANKS] == 1
    offset = ref_count(th[-1]) - c_freeze
    th2 = _ramp(th[-1], 10.0, 50)  # no new flank: offset persists after release
    counts = run(st, kp, th2)
    assert np.all(np.array([ref_count(x) for x in th2]) - counts == offset)
    # move back across 2 pi: the rising flank entering count cpr removes it
    th3 = _ramp(th2[-1], -10.0, 80)
    counts = run(st, kp, th3)
    true = np.array([ref_count(x) for x in th3])
    assert np.all(counts[true <= CPR] == true[true <= CPR])


def test_z_stuck_low_no_index_correction():
    kp = EncoderParams(CPR, index_correction=True).kernel()
    st = new_encoder_state(kp, TWO_PI - 0.6)
    run(st, kp, _ramp(TWO_PI - 0.6, 10.0, 20), freeze=True)  # build an offset
    offset = int(st[ENC_TRUE_COUNT] - st[ENC_COUNT])
    assert offset > 0
    flanks0 = st[ENC_INDEX_FLANKS]
    th = _ramp(TWO_PI - 0.4, 10.0, 80)  # crosses 2 pi with Z lost
    counts = run(st, kp, th, force=forced(z=LINE_STUCK_LOW))
    assert np.all(np.array([ref_count(x) for x in th]) - counts == offset)
    assert st[ENC_INDEX_FLANKS] == flanks0
    # Z restored: the next index (moving back across 2 pi) corrects
    th2 = _ramp(th[-1], -10.0, 80)
    counts = run(st, kp, th2)
    true = np.array([ref_count(x) for x in th2])
    assert np.all(counts[true <= CPR] == true[true <= CPR])


def test_z_restored_on_index_is_a_rising_flank():
    kp = EncoderParams(CPR, index_correction=True).kernel()
    theta = 3 * TWO_PI + 0.5 * TWO_PI / CPR  # true count exactly 3 cpr, Z high
    st = new_encoder_state(kp, theta)
    st[ENC_COUNT] -= 40  # inject an offset of 40 counts (multiple of 4: same A/B state)
    run(st, kp, [theta], force=forced(z=LINE_STUCK_LOW))
    assert st[ENC_COUNT] == 3 * CPR - 40
    run(st, kp, [theta])  # Z goes back high at standstill: rising flank -> snap
    assert st[ENC_COUNT] == 3 * CPR


def test_z_stuck_high_onset_is_a_spurious_index():
    """Documented consequence: Z forced HIGH away from the index is one rising flank."""
    kp = EncoderParams(CPR, index_correction=True).kernel()
    theta = 5000.5 * TWO_PI / CPR  # a quarter revolution
    st = new_encoder_state(kp, theta)
    th = _ramp(theta, 10.0, 50)
    counts = run(st, kp, th, force=forced(z=LINE_STUCK_HIGH))
    # snapped to the nearest multiple of cpr (0, half-way rounds up) at the onset, then
    # no further flank while Z stays HIGH: the offset is the quarter revolution
    assert st[ENC_INDEX_FLANKS] == 1
    assert_array_equal(np.array([ref_count(x) for x in th]) - counts, 5000)


def test_illegal_transitions_counted_and_ignored():
    kp = EncoderParams(CPR).kernel()
    theta = (4 * 7 + 2 + 0.5) * TWO_PI / CPR  # count mod 4 == 2 -> (A, B) = (1, 1)
    st = new_encoder_state(kp, theta)
    n0 = ref_count(theta)
    both_low = forced(a=LINE_STUCK_LOW, b=LINE_STUCK_LOW)
    run(st, kp, [theta], force=both_low)  # (1,1) -> (0,0): illegal
    assert st[ENC_ERRORS] == 1 and st[ENC_COUNT] == n0
    run(st, kp, [theta + 100 * TWO_PI / CPR], force=both_low)  # no edges at all
    assert st[ENC_ERRORS] == 1 and st[ENC_COUNT] == n0
    run(st, kp, [theta + 100 * TWO_PI / CPR])  # released at count mod 4 == 2: illegal again
    assert st[ENC_ERRORS] == 2 and st[ENC_COUNT] == n0
    run(st, kp, [theta + 105 * TWO_PI / CPR])  # decoding resumes normally
    assert st[ENC_COUNT] == n0 + 5 and st[ENC_ERRORS] == 2


# --------------------------------------------------------------------------- determinism
@numba.njit
def _njit_trajectory(state, kp, thetas, forces, freezes, out):
    for k in range(thetas.shape[0]):
        encoder_update(state, kp, thetas[k], 1e-3, forces[k], freezes[k])
        out[k, :] = state


def _schedule(n):
    rng = np.random.default_rng(7)
    thetas = np.cumsum(rng.normal(0.0, 0.05, n)) - 0.3
    forces = np.full((n, 3), -1, dtype=np.int64)
    forces[100:180, LINE_A] = 0
    forces[300:340, LINE_B] = 1
    thetas[490:530] = 30.5 * TWO_PI / CPR  # hold at count mod 4 == 2, (A, B) = (1, 1)
    forces[500:520, :2] = 0  # both lines dropped and restored at once: 2 illegal changes
    forces[600:700, LINE_Z] = 0
    freezes = np.zeros(n, dtype=np.int64)
    freezes[400:450] = 1
    return thetas, forces, freezes


def test_python_and_njit_loop_bit_identical():
    kp = EncoderParams(CPR, velocity_filter_hz=80.0).kernel()
    thetas, forces, freezes = _schedule(1000)
    st1 = new_encoder_state(kp, -0.3)
    out1 = np.empty((1000, ENC_STATE_LEN))
    for k in range(1000):
        encoder_update(st1, kp, float(thetas[k]), 1e-3, forces[k], int(freezes[k]))
        out1[k] = st1
    st2 = new_encoder_state(kp, -0.3)
    out2 = np.empty((1000, ENC_STATE_LEN))
    _njit_trajectory(st2, kp, thetas, forces, freezes, out2)
    assert_array_equal(out1, out2)
    st3 = new_encoder_state(kp, -0.3)
    out3 = np.empty((1000, ENC_STATE_LEN))
    _njit_trajectory(st3, kp, thetas, forces, freezes, out3)
    assert_array_equal(out2, out3)
    assert out1[-1, ENC_ERRORS] == 2  # the schedule exercised the illegal path


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"counts_per_rev": 0}, "counts_per_rev"),
        ({"counts_per_rev": -20000}, "counts_per_rev"),
        ({"counts_per_rev": 20002}, "counts_per_rev"),
        ({"counts_per_rev": 20000.0}, "counts_per_rev"),
        ({"counts_per_rev": True}, "counts_per_rev"),
        ({"counts_per_rev": 20000, "velocity_filter_hz": -1.0}, "velocity_filter_hz"),
        ({"counts_per_rev": 20000, "velocity_filter_hz": float("nan")}, "velocity_filter_hz"),
        ({"counts_per_rev": 20000, "velocity_filter_hz": "50"}, "velocity_filter_hz"),
        ({"counts_per_rev": 20000, "index_correction": 1}, "index_correction"),
    ],
)
def test_bad_parameters_raise(kwargs, field):
    with pytest.raises(SensorParameterError, match=field):
        EncoderParams(**kwargs)


def test_parameter_normalisation():
    p = EncoderParams(
        np.int64(36000), velocity_filter_hz=np.float32(10), index_correction=np.bool_(False)
    )
    kp = p.kernel()
    assert type(kp.counts_per_rev) is int and type(kp.velocity_filter_hz) is float
    assert kp.index_correction is False


def test_kernel_input_errors():
    kp = EncoderParams(CPR).kernel()
    st = new_encoder_state(kp, 0.0)
    with pytest.raises(ValueError, match="dt_s"):
        encoder_update(st, kp, 0.1, 0.0, no_line_force(), False)
    with pytest.raises(ValueError, match="line_force"):
        encoder_update(st, kp, 0.1, DT, forced(a=2), False)
    with pytest.raises(ValueError, match="finite"):
        encoder_update(st, kp, float("nan"), DT, no_line_force(), False)
    with pytest.raises(ValueError, match="initialised"):
        encoder_update(np.zeros(ENC_STATE_LEN), kp, 0.1, DT, no_line_force(), False)
    with pytest.raises(ValueError, match="ENC_STATE_LEN"):
        encoder_init(np.zeros(3), kp, 0.0)
