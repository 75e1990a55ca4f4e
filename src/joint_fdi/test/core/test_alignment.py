"""Alignment and communication checks: messages in any arrival order -> the same samples."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from joint_fdi.core.alignment import Aligner, AlignError
from joint_fdi.core.recording import COMM_MISSING, COMM_NONFINITE, COMM_OK
from joint_fdi.core.signals import G_I, G_Q, G_SW, G_THM, GROUP_NAMES, IN_I1, IN_Q, IN_THETA_M

P = 1e-3
NS = 1_000_000
GROUPS = ('link_encoder', 'motor_encoder', 'line_currents')


def messages(n=50):
    out = []
    for k in range(n):
        out.append((G_Q, k * NS, (0.01 * k,)))
        out.append((G_THM, k * NS, (1.6 * k,)))
        out.append((G_I, k * NS, (0.1, -0.2, 0.1 + k * 1e-3)))
    return out


def run(seq, window=0.005, expected=GROUPS):
    al = Aligner(P, window, expected=expected)
    out = []
    for g, s, v in seq:
        out.extend(al.push(g, s, v))
    out.extend(al.flush())
    return out, al


def test_complete_samples_in_order():
    samples, al = run(messages())
    assert [s.k for s in samples] == list(range(50))
    s = samples[7]
    assert s.t == pytest.approx(0.007)
    assert s.u[IN_Q] == pytest.approx(0.07) and s.u[IN_THETA_M] == pytest.approx(11.2)
    assert np.all(s.valid[[G_Q, G_THM, G_I]] == 1) and np.all(s.code[[G_Q, G_THM, G_I]] == 0)
    assert all(v == 0 for c in al.summary().values() for v in c.values())


def test_release_does_not_depend_on_interleaving_by_up_to_a_sample():
    base, _ = run(messages())
    rng = np.random.default_rng(1)
    seq = messages()
    # shuffle messages locally: each moves by less than one sample (3 messages per sample)
    keys = np.arange(len(seq)) + rng.uniform(0, 3, len(seq))
    shuffled = [seq[i] for i in np.argsort(keys)]
    again, al = run(shuffled)
    assert [s.k for s in again] == [s.k for s in base]
    for a, b in zip(base, again):
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.valid, b.valid)
    # a stream's own messages swapped (slots 20 and 21): counted, and still the same samples
    i20 = seq.index((G_Q, 20 * NS, (0.2,)))
    i21 = seq.index((G_Q, 21 * NS, (0.21,)))
    seq[i20], seq[i21] = seq[i21], seq[i20]
    again, al = run(seq)
    for a, b in zip(base, again):
        np.testing.assert_array_equal(a.u, b.u)
    assert al.counts['link_encoder']['out_of_order'] == 1


def test_a_dropped_message_is_missing_and_does_not_stall():
    seq = [m for m in messages() if not (m[0] == G_Q and m[1] == 10 * NS)]
    al = Aligner(P, 0.005, expected=GROUPS)
    released = []
    for g, s, v in seq:
        released.extend(al.push(g, s, v))
        if s == 15 * NS and g == G_I:
            # slot 10 went out once a message 5 samples newer arrived
            assert 10 in [x.k for x in released]
    released.extend(al.flush())
    s10 = next(x for x in released if x.k == 10)
    assert s10.valid[G_Q] == 0 and s10.code[G_Q] == COMM_MISSING
    assert s10.u[IN_Q] == pytest.approx(0.09)          # the last valid value is held
    assert al.counts['link_encoder']['missing'] == 1


def test_late_duplicate_and_nonfinite_messages_are_counted_not_used():
    seq = messages(30)
    seq.append((G_Q, 3 * NS, (99.0,)))                  # stale repeat of an old stamp: late
    seq.insert(29, (G_THM, 9 * NS, (5.0,)))    # a second message for slot 9, before it completes
    seq = [(g, s, (math.nan, 0.0, 0.0)) if (g == G_I and s == 20 * NS) else (g, s, v)
           for g, s, v in seq]
    samples, al = run(seq)
    c = al.summary()
    assert c['link_encoder']['late'] == 1
    assert c['motor_encoder']['duplicate'] == 1
    assert c['line_currents']['non_finite'] == 1
    s9 = next(x for x in samples if x.k == 9)
    assert s9.u[IN_THETA_M] == pytest.approx(1.6 * 9)   # the first message counts
    s20 = next(x for x in samples if x.k == 20)
    assert s20.valid[G_I] == 0 and s20.code[G_I] == COMM_NONFINITE
    assert s20.u[IN_I1] == pytest.approx(0.1)
    assert all(x.u[IN_Q] != 99.0 for x in samples)


def test_gap_in_every_stream_releases_empty_samples():
    seq = [m for m in messages(40) if not 10 * NS <= m[1] < 13 * NS]
    samples, al = run(seq)
    assert [s.k for s in samples] == list(range(40))
    for k in (10, 11, 12):
        assert not samples[k].valid.any()
    assert al.counts['motor_encoder']['missing'] == 3


def test_learned_expectations_and_trace_payload():
    al = Aligner(P, 0.003)
    out = []
    trace = tuple(np.linspace(0.4, 0.6, 6))
    for k in range(5):
        out += al.push(G_SW, k * NS, (0.5, 0.5, 0.5) + trace)
        out += al.push(G_Q, k * NS, (0.0,))
    out += al.flush()
    assert [s.k for s in out] == list(range(5))
    np.testing.assert_array_equal(out[2].trace, np.array(trace))
    assert out[2].valid[G_SW] == 1 and out[2].code[G_SW] == COMM_OK


@pytest.mark.parametrize('args, match', [
    ((G_Q, 0, (1.0, 2.0)), 'carries 1 values'),
    ((G_SW, 0, (0.5, 0.5, 0.5, 0.1)), 'duty trace'),
    ((99, 0, (1.0,)), 'unknown group'),
])
def test_bad_messages_raise(args, match):
    with pytest.raises(AlignError, match=match):
        Aligner(P, 0.005).push(*args)


def test_bad_configuration_raises():
    with pytest.raises(AlignError):
        Aligner(0.0, 0.005)
    with pytest.raises(AlignError):
        Aligner(P, -1.0)


def test_every_permutation_of_one_sample_gives_the_same_result():
    one = [(G_Q, 0, (1.0,)), (G_THM, 0, (2.0,)), (G_I, 0, (0.0, 0.0, 0.0)),
           (G_Q, NS, (1.1,)), (G_THM, NS, (2.1,)), (G_I, NS, (0.1, 0.0, -0.1))]
    ref, _ = run(one)
    for perm in itertools.permutations(one[3:]):
        got, _ = run(one[:3] + list(perm))
        for a, b in zip(ref, got):
            np.testing.assert_array_equal(a.u, b.u)
    assert GROUP_NAMES[G_Q] == 'link_encoder'


def test_a_delayed_stream_is_waited_for_used_and_marked():
    """The motor encoder's messages 12-14 arrive after slot 14 of the others: used, marked."""
    seq = messages(30)
    held = [m for m in seq if m[0] == G_THM and 12 * NS <= m[1] <= 14 * NS]
    for m in held:
        seq.remove(m)
    at = seq.index((G_I, 14 * NS, (0.1, -0.2, 0.1 + 14e-3))) + 1
    seq[at:at] = held
    samples, al = run(seq)
    for k in (12, 13, 14):
        s = next(x for x in samples if x.k == k)
        assert s.valid[G_THM] == 1 and s.u[IN_THETA_M] == pytest.approx(1.6 * k)
        # two samples behind the newest message: delayed (COMM_DELAYED); one behind: in time
        assert s.code[G_THM] == (3 if k == 12 else 0)
    assert al.counts['motor_encoder']['delayed'] == 1
    assert al.counts['motor_encoder']['late'] == 0


def test_a_dropped_message_releases_its_sample_two_samples_later():
    """A drop is not waited for a whole window: the stream's slot k + 2 shows it moved on."""
    seq = [m for m in messages(40) if not (m[0] == G_Q and m[1] == 10 * NS)]
    al = Aligner(P, 0.5, expected=GROUPS)
    for g, s, v in seq:
        out = al.push(g, s, v)
        if 10 in [x.k for x in out]:
            assert g == G_Q and s == 12 * NS
            break
    else:
        raise AssertionError('slot 10 was not released before the end')
