"""The vectorized graph-bag path (joint_fdi.io.fast_bag) gives exactly the normal recording."""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
from numpy.testing import assert_array_equal
import pytest
from rclpy.serialization import serialize_message

from joint_fdi.core.alignment import Aligner
from joint_fdi.core.recording import COMM_EVENTS
from joint_fdi.core.signals import G_SW, GROUP_INPUTS, GROUP_NAMES, N_GROUPS
from joint_fdi.io import fast_bag as fastread
from joint_fdi.io import sources
from joint_fdi.io.fast_align import align_sorted
from joint_fdi.offline.replay import replay
from joint_fdi.online.topic_decoding import FDI_INPUT_TOPICS
from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagReader, BagWriter
from joint_sim.plant.core import PERIOD_NAMES

_spec = importlib.util.spec_from_file_location(
    'joint_fdi_test_sources_fastread', Path(__file__).with_name('test_sources.py'))
ts = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ts)

PERIOD_NS = 1_000_000


@pytest.fixture(scope='module')
def res():
    return ts.sim_run()


@pytest.fixture(scope='module')
def graph_bag(res, tmp_path_factory):
    return ts.write_graph_bag(tmp_path_factory.mktemp('fast') / 'run', res)


def read_both(bag: Path, **kw) -> tuple[sources.SourceData, sources.SourceData, dict]:
    """``(fast, slow, what the fast path did)`` of one bag."""
    old = fastread.ENABLED
    try:
        fastread.ENABLED = True
        fast = sources.read_source(bag, **kw)
        info = dict(fastread.LAST_INFO)
        fastread.ENABLED = False
        slow = sources.read_source(bag, **kw)
    finally:
        fastread.ENABLED = old
    return fast, slow, info


def assert_same_recording(a, b) -> None:
    assert a.groups == b.groups and a.source == b.source
    for name in ('t', 'u', 'valid', 'comm_code'):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        assert_array_equal(x, y, err_msg=name)
        assert np.array_equal(x.view(np.uint8), y.view(np.uint8)), name     # bit-identical
    assert (a.trace is None) == (b.trace is None)
    if a.trace is not None:
        assert_array_equal(a.trace, b.trace)
    assert_array_equal(a.extra['stamp_ns'], b.extra['stamp_ns'])
    assert a.extra['stamp_ns'].dtype == b.extra['stamp_ns'].dtype
    assert a.comm == b.comm


def assert_same_raw(a: list, b: list) -> None:
    assert len(a) == len(b)
    assert [(m.topic, m.msgtype, m.log_time_ns, m.raw) for m in a] == \
        [(m.topic, m.msgtype, m.log_time_ns, m.raw) for m in b]


# ----------------------------------------------------------------------------- bags
def test_clean_graph_bag_is_read_vectorized_and_identically(graph_bag) -> None:
    fast, slow, info = read_both(graph_bag, keep_raw=True)
    assert 'fallback' not in info
    assert {info[t] for t in FDI_INPUT_TOPICS} == {'vector'}
    assert fast.error is None and slow.error is None and fast.kind == slow.kind == 'graph'
    assert_same_recording(fast.recording, slow.recording)
    assert fast.recording.trace is not None
    assert_same_raw(fast.raw, slow.raw)
    assert fast.raw[5].msg.header.stamp.sec == slow.raw[5].msg.header.stamp.sec   # lazy msg


def test_read_raw_gives_the_bag_readers_messages(graph_bag) -> None:
    reader = BagReader(graph_bag)
    raws = fastread.read_raw(reader, list(FDI_INPUT_TOPICS))
    assert set(raws) == set(FDI_INPUT_TOPICS)
    for topic, raw in raws.items():
        want = [(m.log_time_ns, m.raw) for m in reader.messages([topic])]
        assert raw.n == len(want) > 1000 and raw.msgtype == reader.topics[topic]
        assert list(zip(raw.log_ns.tolist(), raw.raw_list())) == want


def test_prototype_inputs_restrict_the_fast_path_too(graph_bag) -> None:
    fast, slow, info = read_both(graph_bag, inputs=['q', 'theta_m', 'tau_j', 'i_q'])
    assert 'fallback' not in info
    assert_same_recording(fast.recording, slow.recording)


def write_faulty_bag(path: Path, res, n: int = 1500) -> Path:
    """A graph bag with message faults: drops, repeats (same and shifted stamps, stale ones),
    NaN values, a non-finite command (malformed), a second frame id on one topic."""
    me, per, cmd = res.measured, res.period, res.command
    rng = np.random.default_rng(7)
    topics = list(FDI_INPUT_TOPICS)
    drop = {(topics[i], int(k)) for i, k in zip(rng.integers(0, 7, 120), rng.integers(0, n, 120))}
    drop |= {(itf.TOPIC_LINE_CURRENTS, k) for k in range(600, 640)}     # an outage
    dup = {(topics[i], int(k)) for i, k in zip(rng.integers(0, 7, 80), rng.integers(0, n, 80))}
    stale = []
    with BagWriter(path) as w:
        for topic, msgtype in FDI_INPUT_TOPICS.items():
            w.add_topic(topic, msgtype)
        for k, t_ns in enumerate(ts.stamps_ns(res)[:n]):
            t_ns = int(t_ns)
            q = math.nan if k in (100, 101, 900) else me['q'][k]
            msgs = itf.sensor_msgs_of(t_ns, q, me['dq'][k], me['theta_m'][k],
                                      me['dtheta_m'][k], me['tau_j'][k], me['i1'][k],
                                      me['i2'][k], me['i3'][k],
                                      math.inf if k == 333 else me['u_dc'][k])
            vals = [per[p][k] for p in PERIOD_NAMES]
            if k == 444:
                vals[PERIOD_NAMES.index('duty_b')] = math.nan
            msgs[itf.TOPIC_DRIVE_STATE] = itf.set_duty_trace(itf.named_vector_msg(
                t_ns, PERIOD_NAMES, vals), res.duty_trace[k])
            msgs[itf.TOPIC_COMMAND] = itf.command_msg(
                t_ns, math.nan if k in (50, 51) else cmd['tau_m_des'][k], cmd['q_d'][k],
                cmd['dq_d'][k], cmd['ddq_d'][k])
            if k == 700:
                msgs[itf.TOPIC_JOINT_TORQUE].header.frame_id = 'jnt'    # one odd layout
            for topic, msg in msgs.items():
                if (topic, k) in drop:
                    continue
                data = serialize_message(msg)
                w.write(topic, t_ns, data)
                if (topic, k) in dup:
                    w.write(topic, t_ns, data)                          # exact repeat
                    itf.restamp(msg, t_ns + 300_000)                    # same slot, later stamp
                    w.write(topic, t_ns + 1, serialize_message(msg))
                if k % 97 == 5:
                    stale.append((topic, serialize_message(msg)))
            if k % 211 == 10 and stale:                                 # an old stamp, late
                topic, data = stale.pop(0)
                w.write(topic, t_ns, data)
    return path


def test_faulty_graph_bag_gives_the_same_recording(res, tmp_path) -> None:
    bag = write_faulty_bag(tmp_path / 'faulty', res)
    fast, slow, info = read_both(bag, keep_raw=True)
    assert 'fallback' not in info, info
    assert info[itf.TOPIC_LINK_ENCODER] == 'vector'
    assert info[itf.TOPIC_JOINT_TORQUE].startswith('per-message')   # the odd frame id
    rec = fast.recording
    assert_same_recording(rec, slow.recording)
    assert_same_raw(fast.raw, slow.raw)
    # the faults show up
    comm = rec.comm
    assert comm['command']['malformed'] == 2
    assert comm['link_encoder']['non_finite'] == 3 and comm['bus_voltage']['non_finite'] == 1
    assert comm['switching']['non_finite'] == 1
    assert comm['line_currents']['missing'] >= 40
    assert sum(comm[g]['duplicate'] + comm[g]['late'] for g in comm) > 80


def test_bags_the_fast_path_does_not_take_fall_back(res, graph_bag, tmp_path) -> None:
    cut = ts.cut_bag(graph_bag, tmp_path / 'run', 0.5)
    fastread.ENABLED = True
    with pytest.raises(sources.SourceError) as err:
        sources.load_recording(cut)
    assert err.value.partial and 'fallback' in fastread.LAST_INFO
    # a drive state whose trace length changes: values of varying width -> normal path
    bag = tmp_path / 'varying'
    me, per = res.measured, res.period
    with BagWriter(bag) as w:
        w.add_topic(itf.TOPIC_DRIVE_STATE, FDI_INPUT_TOPICS[itf.TOPIC_DRIVE_STATE])
        w.add_topic(itf.TOPIC_LINK_ENCODER, FDI_INPUT_TOPICS[itf.TOPIC_LINK_ENCODER])
        for k, t_ns in enumerate(ts.stamps_ns(res)[:200]):
            t_ns = int(t_ns)
            tr = res.duty_trace[k] if k != 77 else res.duty_trace[k][:2]
            msg = itf.set_duty_trace(itf.named_vector_msg(
                t_ns, PERIOD_NAMES, [per[p][k] for p in PERIOD_NAMES]), tr)
            w.write(itf.TOPIC_DRIVE_STATE, t_ns, serialize_message(msg))
            w.write(itf.TOPIC_LINK_ENCODER, t_ns, serialize_message(
                itf.joint_state_msg(t_ns, 'link', position=me['q'][k])))
    fast, slow, info = read_both(bag)
    assert 'fallback' in info
    assert_same_recording(fast.recording, slow.recording)


# ----------------------------------------------------------------------------- align_sorted
def _aligner_reference(period_s, window_s, expected, pushes):
    al = Aligner(period_s=period_s, window_s=window_s, expected=expected)
    samples = []
    for g, st, vals in pushes:
        samples.extend(al.push(g, st, vals))
    samples.extend(al.flush())
    return al, samples


def random_pushes(rng, n_slots: int, groups: list, trace_width: int):
    """Stamp-sorted messages with drops, duplicates, jitter and NaNs: ``(g, stamp, vals)``."""
    msgs = []
    for k in range(n_slots):
        for g in groups:
            n_in = len(GROUP_INPUTS[g])
            for _rep in range(rng.choice([0, 1, 1, 1, 1, 1, 2, 3]) if rng.random() < 0.3 else 1):
                vals = rng.normal(size=n_in + (trace_width if g == G_SW else 0))
                if rng.random() < 0.05:
                    vals[rng.integers(0, len(vals))] = rng.choice([np.nan, np.inf])
                jitter = int(rng.integers(-PERIOD_NS // 2, PERIOD_NS // 2))
                msgs.append((g, 5_000_000_000 + k * PERIOD_NS + jitter, tuple(vals.tolist())))
    order = rng.permutation(len(msgs))            # a bag order, then the stable stamp sort
    msgs = [msgs[i] for i in order]
    return sorted(msgs, key=lambda m: m[1])


@pytest.mark.parametrize('seed', range(12))
def test_align_sorted_equals_the_aligner_on_sorted_messages(seed) -> None:
    rng = np.random.default_rng(seed)
    groups = sorted(rng.choice(N_GROUPS, size=int(rng.integers(1, N_GROUPS + 1)),
                               replace=False).tolist())
    expected = list(groups)
    if seed % 4 == 3:                                  # an expected group that never comes
        expected = sorted(set(groups) | {next(g for g in range(N_GROUPS) if g not in groups)}) \
            if len(groups) < N_GROUPS else expected
    window_s = [0.0, 0.001, 0.0025, 0.005][seed % 4]
    trace_width = [0, 6, 30][seed % 3]
    pushes = random_pushes(rng, int(rng.integers(1, 400)), groups, trace_width)
    if seed == 5:                                       # messages of a group not expected
        expected = groups[:-1] or groups
    # the replay's _Collector hands the Aligner only the expected groups' messages
    al, samples = _aligner_reference(1e-3, window_s, [GROUP_NAMES[g] for g in expected],
                                     [p for p in pushes if p[0] in expected])
    events = []
    for g in sorted({p[0] for p in pushes}):
        idx = [i for i, p in enumerate(pushes) if p[0] == g]
        events.append((g, np.array([pushes[i][1] for i in idx], np.int64),
                       np.array(idx, np.int64),
                       np.array([pushes[i][2] for i in idx], np.float64)))
    out = align_sorted(al.period_ns, al.window, expected, events)
    assert_array_equal(out['k'], [s.k for s in samples])
    assert_array_equal(out['t'], [s.t for s in samples])
    if samples:
        assert_array_equal(out['u'], np.stack([s.u for s in samples]))
        assert_array_equal(out['valid'], np.stack([s.valid for s in samples]))
        assert_array_equal(out['code'], np.stack([s.code for s in samples]))
    traces = [s.trace for s in samples]
    if any(t is not None for t in traces):
        want = np.stack([t if t is not None else np.full(trace_width, np.nan) for t in traces])
        assert_array_equal(out['trace'], want)
    else:
        assert out['trace'] is None
    assert out['counts'] == al.summary()
    assert all(set(c) == set(COMM_EVENTS) for c in out['counts'].values())


def test_a_repeat_after_its_slot_completed_is_late_not_duplicate() -> None:
    """The join-by-slot rule's fine print: a complete slot is released at once."""
    pushes = [(0, 0, (1.0,)), (1, 10, (2.0,)), (0, 20, (3.0,)),     # slot 0 complete, then 0
              (0, 1_000_000, (4.0,)), (0, 1_000_010, (5.0,)), (1, 1_000_020, (6.0,))]
    al, _ = _aligner_reference(1e-3, 0.005, ['link_encoder', 'motor_encoder'], pushes)
    assert al.summary()['link_encoder']['late'] == 1
    assert al.summary()['link_encoder']['duplicate'] == 1
    events = [(g, np.array([p[1] for p in pushes if p[0] == g]),
               np.array([i for i, p in enumerate(pushes) if p[0] == g]),
               np.array([p[2] for p in pushes if p[0] == g])) for g in (0, 1)]
    out = align_sorted(al.period_ns, al.window, [0, 1], events)
    assert out['counts'] == al.summary()


# ----------------------------------------------------------------------------- replay
def test_replay_is_unchanged_by_the_fast_path(res, tmp_path) -> None:
    bag = write_faulty_bag(tmp_path / 'faulty', res, n=1200)
    out = {}
    try:
        for on in (True, False):
            fastread.ENABLED = on
            out[on] = replay(bag, out_dir=tmp_path / f'out_{on}', plots=False)
    finally:
        fastread.ENABLED = True
    a, b = out[True], out[False]
    assert_same_recording(a.recording, b.recording)
    assert_array_equal(a.output.residuals, b.output.residuals)
    assert_array_equal(a.output.flags, b.output.flags)
    assert a.output.verdict == b.output.verdict and a.events == b.events
    # the input messages are written back unchanged (the FDI outputs are serialized anew by
    # rclpy, whose CDR padding bytes are not deterministic: compare their values)
    bag_a = [(m.topic, m.log_time_ns, m.raw if m.topic in FDI_INPUT_TOPICS else m.msg)
             for m in BagReader(a.bag).messages()]
    bag_b = [(m.topic, m.log_time_ns, m.raw if m.topic in FDI_INPUT_TOPICS else m.msg)
             for m in BagReader(b.bag).messages()]
    assert len(bag_a) == len(bag_b) and sum(t in FDI_INPUT_TOPICS for t, *_ in bag_a) > 7 * 1200
    for x, y in zip(bag_a, bag_b):
        assert x[:2] == y[:2]
        if x[0] in FDI_INPUT_TOPICS:
            assert x[2] == y[2]
        else:
            assert repr(x[2]) == repr(y[2])
