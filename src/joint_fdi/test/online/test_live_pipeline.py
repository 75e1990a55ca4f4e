"""The live FDI pipeline (no ROS): equals the batch core, counts communication faults, levels."""
from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_array_equal
import pytest

from joint_fdi.core.alignment import Aligner
from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.recording import COMM_EVENTS
from joint_fdi.core.signals import N_RES, RESIDUAL_INDEX
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.online.live_pipeline import (
    DIAGNOSTIC_GROUPS, ERROR, FLAG_NAMES, OK, WARN, LiveError, LiveFdi, MalformedMessage,
)
from joint_fdi.online.topic_decoding import FDI_INPUT_TOPICS, TOPIC_GROUPS, decode
from joint_msgs_py import interface as itf
from joint_sim.params import load_params
from joint_sim.plant.core import PERIOD_NAMES
from joint_sim.simulate import simulate

DURATION = 1.6


@pytest.fixture(scope='module')
def sim():
    return simulate(load_params(), DURATION)


def _messages(res, k: int) -> list:
    """The FDI input messages of sample k of an offline run, in the graph's order."""
    m = {n: float(v[k]) for n, v in res.measured.items()}
    t_ns = k * 1_000_000
    out = list(itf.sensor_msgs_of(t_ns, m['q'], m['dq'], m['theta_m'], m['dtheta_m'],
                                  m['tau_j'], m['i1'], m['i2'], m['i3'], m['u_dc']).items())
    out.append((itf.TOPIC_COMMAND, itf.command_msg(t_ns, float(res.command['tau_m_des'][k]))))
    drive = itf.named_vector_msg(t_ns, PERIOD_NAMES, [float(res.period[n][k])
                                                       for n in PERIOD_NAMES])
    if getattr(res, 'duty_trace', None) is not None:          # the DSP's per-PWM duties
        itf.set_duty_trace(drive, res.duty_trace[k])
    out.append((itf.TOPIC_DRIVE_STATE, drive))
    return out


def _stream(res) -> list:
    return [tm for k in range(res.t.size) for tm in _messages(res, k)]


def _run(live: LiveFdi, stream) -> list:
    outs = []
    for topic, msg in stream:
        try:
            outs.extend(live.push(topic, msg, 0.0))
        except MalformedMessage:
            pass
    return outs + live.flush()


def _inf() -> Thresholds:
    return Thresholds(values=np.full(N_RES, np.inf))


def test_live_equals_batch_core(sim):
    """Message by message through LiveFdi = FdiCore.run on the aligner's samples, bit for bit."""
    params = load_fdi_params()
    thr = Thresholds.load()
    stream = _stream(sim)
    outs = _run(LiveFdi(params, thr), stream)
    groups = [g for t in FDI_INPUT_TOPICS for g in TOPIC_GROUPS[t]]
    al = Aligner(params.processing.sample_period_s, params.processing.align_window_s, groups)
    samples = []
    for topic, msg in stream:
        for g, stamp, values in decode(topic, msg):
            samples.extend(al.push(g, stamp, values))
    samples.extend(al.flush())
    core = FdiCore(params, thr, groups)
    trace = None
    if core.n_trace:
        trace = np.stack([s.trace if s.trace is not None else np.full(core.n_trace, np.nan)
                          for s in samples])
        assert np.isfinite(trace).all()             # the drive state carried its duty trace
    batch = core.run(np.array([s.t for s in samples]), np.stack([s.u for s in samples]),
                     np.stack([s.valid for s in samples]), trace=trace)
    assert len(outs) == sim.t.size == len(samples)
    assert_array_equal(np.array([o.stamp_ns for o in outs]), np.arange(sim.t.size) * 1_000_000)
    assert_array_equal(np.stack([o.residuals for o in outs]), batch.residuals)
    assert_array_equal(np.stack([o.flags for o in outs]), batch.flags)
    assert [o.verdict for o in outs] == batch.verdict
    assert np.isfinite(batch.residuals[-1]).sum() > N_RES // 2    # the residuals do run


def test_communication_faults_counted_never_model_flags(sim):
    """Drops, late, duplicate, out-of-order, NaN and malformed: counted, no model flag."""
    stream = _stream(sim)
    # a 20 ms alignment window: a message 30 samples late is late
    short = load_fdi_params(overrides={'processing.align_window_s': 0.02})
    live = LiveFdi(short, Thresholds.load())
    clean = _run(LiveFdi(short, Thresholds.load()), stream)
    assert not any(o.method_flags[:-1].any() for o in clean), 'fault-free run flags'
    per = 7                                     # messages per sample in _messages

    def at(k, topic):
        return next(i for i in range(k * per, (k + 1) * per) if stream[i][0] == topic)
    bad = list(stream)
    for k in range(400, 405):                                   # 5 motor-encoder drops
        bad[at(k, itf.TOPIC_MOTOR_ENCODER)] = None
    late = bad[at(450, itf.TOPIC_LINK_ENCODER)]
    bad[at(450, itf.TOPIC_LINK_ENCODER)] = None
    i480 = at(480, itf.TOPIC_LINK_ENCODER)
    bad[i480] = [bad[i480], late]                               # 30 samples late
    i500 = at(500, itf.TOPIC_JOINT_TORQUE)
    bad[i500] = [bad[i500], bad[i500]]                          # duplicate
    i520, i521 = at(520, itf.TOPIC_BUS_VOLTAGE), at(521, itf.TOPIC_BUS_VOLTAGE)
    bad[i520], bad[i521] = bad[i521], bad[i520]                 # out of order, in time
    nan = itf.sensor_msgs_of(540_000_000, *([math.nan] * 9))[itf.TOPIC_LINE_CURRENTS]
    bad[at(540, itf.TOPIC_LINE_CURRENTS)] = (itf.TOPIC_LINE_CURRENTS, nan)
    broken = itf.joint_state_msg(560_000_000, itf.JOINT_LINK, effort=1.0)   # no motor joint
    i560 = at(560, itf.TOPIC_COMMAND)
    bad[i560] = [(itf.TOPIC_COMMAND, broken), bad[i560]]
    flat = []
    for item in bad:
        if isinstance(item, list):
            flat.extend(item)
        elif item is not None:
            flat.append(item)
    with pytest.raises(MalformedMessage, match='command'):
        LiveFdi(load_fdi_params(), _inf()).push(itf.TOPIC_COMMAND, broken)
    outs = _run(live, flat)
    assert [o.k for o in outs] == list(range(sim.t.size))
    counts = live.comm_counts()
    assert counts['motor_encoder']['missing'] == 5
    assert counts['link_encoder']['missing'] == 1 and counts['link_encoder']['late'] == 1
    assert counts['joint_torque']['duplicate'] == 1
    assert counts['bus_voltage']['out_of_order'] == 1 and counts['bus_voltage']['missing'] == 0
    assert counts['line_currents']['non_finite'] == 1
    assert counts['command']['malformed'] == 1 and counts['command']['missing'] == 0
    assert sum(c[e] for c in counts.values() for e in c) == 11
    comm = [o.k for o in outs if o.method_flags[FLAG_NAMES.index('communication')]]
    assert comm == [400, 401, 402, 403, 404, 450, 540]
    assert not any(o.method_flags[:-1].any() for o in outs)
    assert all(o.verdict == '' or o.verdict.startswith('comm:') for o in outs)   # no component
    # the residuals that need a missing signal are not evaluated there
    assert np.isnan(outs[402].residuals[RESIDUAL_INDEX['obs_q']])
    diag = live.diagnostics(outs[-1].t)['communication']
    me = next(s for s in diag if s[0].endswith('/motor_encoder'))
    assert me[3]['missing (-)'] == 5 and me[1] == OK           # > 1 s ago


def test_diagnostic_levels(sim):
    """ERROR while flagged, WARN within 1 s after or not evaluated, OK otherwise."""
    thr = np.full(N_RES, np.inf)
    i = RESIDUAL_INDEX['lim_tau_j']
    tau = np.abs(sim.measured['tau_j'])
    thr[i] = float(np.percentile(tau[400:], 90))         # flags now and then
    live = LiveFdi(load_fdi_params(), Thresholds(values=thr))
    stream = _stream(sim)
    drop_k = 400
    stream = [(t, m) for t, m in stream if not (t == itf.TOPIC_BUS_VOLTAGE and
                                                itf.stamp_ns(m.header.stamp) == drop_k * 10**6)]
    outs = _run(live, stream)
    last_flag = -np.inf
    seen = set()
    for o in outs:
        lim = [RESIDUAL_INDEX[n] for n in RESIDUAL_INDEX if n.startswith('lim_')]
        if o.flags[i]:
            last_flag = o.t
            want = ERROR
        elif o.t - last_flag <= 1.0 or np.isnan(o.residuals[lim]).any():
            want = WARN
        else:
            want = OK
        assert o.levels[0] == want, o.k
        seen.add(want)
        if o.t >= 0.5:          # after warm-up every other method is evaluated, never flags
            # (the order spectra, 'signal', are not evaluated before 8 motor revolutions: WARN)
            assert o.levels[1:5] == (OK,) * 4 or o.k in range(drop_k, drop_k + 200), o.k
            assert o.levels[DIAGNOSTIC_GROUPS.index('signal')] in (OK, WARN)
    assert seen == {OK, WARN, ERROR}
    comm = [o.levels[DIAGNOSTIC_GROUPS.index('communication')] for o in outs]
    assert comm[drop_k] == ERROR and comm[drop_k + 500] == WARN and comm[drop_k + 1050] == OK
    assert comm[drop_k - 1] == OK
    # the diagnostics of the newest sample: one summary plus one status per residual / group
    diag = live.diagnostics()
    assert set(diag) == {'limits', 'estimation', 'observers', 'parity', 'change', 'signal',
                         'communication'}
    st = {s[0]: s for g in diag.values() for s in g}
    tj = st['joint_fdi/limits/lim_tau_j']
    assert set(tj[3]) == {'residual (N m)', 'threshold (N m)', 'margin (-)', 'flagged (-)'}
    assert float(tj[3]['threshold (N m)']) == pytest.approx(thr[i], rel=1e-5)
    assert st['joint_fdi/parity/par_none'][3]['margin (-)'] == 'inf'
    assert st['joint_fdi/limits'][1] == max(s[1] for s in diag['limits'][1:])
    assert set(st['joint_fdi/communication/bus_voltage'][3]) == {
        f'{e} (-)' for e in COMM_EVENTS + ('malformed',)} >= {
        'missing (-)', 'non_finite (-)', 'late (-)', 'duplicate (-)', 'out_of_order (-)',
        'malformed (-)'}
    assert st['joint_fdi/communication/bus_voltage'][3]['missing (-)'] == 1
    # diagnostics due every 0.1 s of plant time and on each level change
    due = [o.k for o in outs if o.diag_due]
    assert set(range(0, sim.t.size, 100)) <= set(due)
    assert all(o.diag_due for o in outs if o.levels_changed)


def test_missing_topics_make_residuals_unavailable(sim):
    """Without line currents and drive state: those residuals WARN 'not available', never run."""
    topics = [itf.TOPIC_LINK_ENCODER, itf.TOPIC_MOTOR_ENCODER, itf.TOPIC_JOINT_TORQUE]
    live = LiveFdi(load_fdi_params(), _inf(), topics)
    outs = _run(live, [tm for tm in _stream(sim)[:7 * 600] if tm[0] in topics])
    assert len(outs) == 600
    assert np.all(np.isnan(np.stack([o.residuals for o in outs])[:, RESIDUAL_INDEX['obs_i1']]))
    st = {s[0]: s for s in live.diagnostics()['observers']}
    assert st['joint_fdi/observers/obs_i1'][1] == WARN
    assert 'not available' in st['joint_fdi/observers/obs_i1'][2]
    assert st['joint_fdi/observers/obs_q'][1] == OK
    with pytest.raises(LiveError, match='not an FDI input topic'):
        LiveFdi(load_fdi_params(), _inf(), ['/joint/true/signals'])


def test_latency_statistics(sim):
    live = LiveFdi(load_fdi_params(), _inf())
    outs = []
    for j, (topic, msg) in enumerate(_stream(sim)[:7 * 100]):
        o = live.push(topic, msg, recv_wall_s=float(j))
        live.mark_published(o, float(j) + 0.002)
        outs.extend(o)
    lat = live.latency()
    assert lat['n'] == len(outs) > 90
    assert lat['p50_ms'] == pytest.approx(2.0) and lat['max_ms'] == pytest.approx(2.0)


def test_the_isolation_status_names_the_set():
    """``/diagnostics``' isolation status: OK without a verdict, WARN with one; a set reads as
    'one of {...}' with its members ranked; the verdict message carries them as a list."""
    from joint_fdi.online.live_pipeline import isolation_status
    from joint_msgs_py import interface as itf
    import yaml
    name, level, text, values = isolation_status('')
    assert name == 'joint_fdi/isolation' and level == 0 and values['set size (-)'] == 0
    _, level, text, values = isolation_status('link_encoder')
    assert level == 1 and text == 'link_encoder' and values['suspects (-)'] == 'link_encoder'
    _, level, text, values = isolation_status('power_source|bus_voltage_sensor')
    assert text.startswith('one of {power_source, bus_voltage_sensor}')
    assert values['set size (-)'] == 2 and values['verdict (-)'] == \
        'power_source|bus_voltage_sensor'
    msg = itf.fdi_verdict_msg(5, 'mechanics|torque_sensor', ['obs_tau_ext'])
    d = yaml.safe_load(msg.data)
    assert d['suspects'] == ['mechanics', 'torque_sensor']
    assert itf.fdi_verdict_values(msg) == (5, 'mechanics|torque_sensor', ['obs_tau_ext'])
    assert yaml.safe_load(itf.fdi_verdict_msg(5, '', []).data)['suspects'] == []


def _outputs_equal(a, b) -> None:
    assert [o.k for o in a] == [o.k for o in b]
    assert_array_equal(np.stack([o.residuals for o in a]), np.stack([o.residuals for o in b]))
    assert_array_equal(np.stack([o.thresholds for o in a]), np.stack([o.thresholds for o in b]))
    assert_array_equal(np.stack([o.flags for o in a]), np.stack([o.flags for o in b]))
    assert_array_equal(np.stack([o.method_flags for o in a]),
                       np.stack([o.method_flags for o in b]))
    for x, y in zip(a, b):
        assert (x.verdict, x.verdict_changed, x.levels, x.levels_changed, x.diag_due,
                x.recv_wall_s) == (y.verdict, y.verdict_changed, y.levels, y.levels_changed,
                                   y.diag_due, y.recv_wall_s), x.k


@pytest.mark.parametrize('seed', [0, 1])
def test_batches_equal_samples_one_by_one(sim, seed):
    """accept + evaluate in batches of any size = push per message, bit for bit: residuals,
    thresholds, flags, method flags, verdicts, levels, the diagnostics' timing and content."""
    thr = Thresholds.load().values.copy()
    i = RESIDUAL_INDEX['lim_tau_j']
    thr[i] = float(np.percentile(np.abs(sim.measured['tau_j'][400:]), 90))   # flags often
    stream = _stream(sim)
    # communication faults: drops of one topic, a NaN reading, a late message
    stream = [(t, m) for t, m in stream if not (
        t == itf.TOPIC_BUS_VOLTAGE and 300 <= itf.stamp_ns(m.header.stamp) // 10**6 < 310)]
    nan = itf.sensor_msgs_of(700_000_000, *([math.nan] * 9))[itf.TOPIC_LINE_CURRENTS]
    stream = [(t, nan if t == itf.TOPIC_LINE_CURRENTS and
               itf.stamp_ns(m.header.stamp) == 700_000_000 else m) for t, m in stream]
    one = LiveFdi(load_fdi_params(), Thresholds(values=thr))
    ref, ref_diag = [], []
    for j, (topic, msg) in enumerate(stream):
        for o in one.push(topic, msg, float(j)):
            ref.append(o)
            if o.diag_due:
                ref_diag.append(one.diagnostics(o.t, o))
    ref.extend(one.flush())
    batched = LiveFdi(load_fdi_params(), Thresholds(values=thr))
    rng = np.random.default_rng(seed)
    outs, diags, sizes = [], [], []
    j = 0
    while j < len(stream):
        n = int(rng.integers(1, 400))
        for jj in range(j, min(j + n, len(stream))):
            batched.accept(*stream[jj], float(jj))
        j += n
        sizes.append(batched.pending)
        got = batched.evaluate()
        outs.extend(got)
        diags.extend(batched.diagnostics(o.t, o) for o in got if o.diag_due)
    outs.extend(batched.flush())
    assert max(sizes) > 20 and batched.pending == 0
    assert any(o.flags[i] for o in ref) and any(o.method_flags[-1] for o in ref)
    _outputs_equal(ref, outs)
    # the diagnostics of each due sample are those it had one by one, but for the
    # communication counts: those at the call, which a batch has seen further
    assert len(diags) == len(ref_diag)
    for got, want in zip(diags, ref_diag):
        assert {g: v for g, v in got.items() if g != 'communication'} == \
            {g: v for g, v in want.items() if g != 'communication'}
        for x, y in zip(got['communication'], want['communication']):
            assert x[:3] == y[:3]
            assert all(x[3][key] >= y[3][key] for key in y[3])
    assert_array_equal(batched._last_flag, one._last_flag)
    assert_array_equal(batched._last_bad, one._last_bad)


def test_a_batch_with_a_broken_duty_trace_goes_sample_by_sample(sim):
    """A duty trace with NaN inside: the step uses it, the compiled loop would not; the batch
    falls back to steps and the outputs stay those of push."""
    stream = _stream(sim)[:7 * 200]
    k_bad = 150
    for t, m in stream:
        if t == itf.TOPIC_DRIVE_STATE and itf.stamp_ns(m.header.stamp) == k_bad * 10**6:
            trace = np.asarray(itf.duty_trace_values(m), dtype=np.float64)
            assert trace.size, 'the graph carries a duty trace'
            trace[0, 0] = math.nan
            itf.set_duty_trace(m, trace)
    ref = _run(LiveFdi(load_fdi_params(), Thresholds.load()), stream)
    live = LiveFdi(load_fdi_params(), Thresholds.load())
    for topic, msg in stream:
        live.accept(topic, msg, 0.0)
    assert not live._batchable(live._pending)
    _outputs_equal(ref, live.evaluate() + live.flush())
