"""Sources: graph bags, foreign bags through a mapping and CSV logs give the FDI the same input."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64
import yaml

from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.signals import GROUP_NAMES, N_RES, RESIDUAL_NAMES, RESIDUALS
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.evaluation.simulated_runs import recording_from_sim, write_graph_bag
from joint_fdi.io import sources
from joint_fdi.io.sources import SourceError, load_mapping, load_messages, load_recording
from joint_fdi.online.topic_decoding import FDI_INPUT_TOPICS
from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagError, BagReader, BagWriter, mcap_file
from joint_sim.params import load_params
from joint_sim.simulate import simulate

DURATION_S = 2.0
DEG = math.pi / 180.0

FOREIGN_MAPPING = {'fdi_mapping': {'stamp': 'header', 'inputs': {
    'q': {'topic': '/joint_states', 'field': 'position[name=link]', 'scale': DEG},
    'theta_m': {'topic': '/joint_states', 'field': 'position[name=motor]', 'scale': DEG},
    'tau_j': {'topic': '/joint_states', 'field': 'effort[0]'},
    'i1': {'topic': '/currents', 'field': 'vector.x'},
    'i2': {'topic': '/currents', 'field': 'vector.y'},
    'i3': {'topic': '/currents', 'field': 'vector.z'},
    'u_dc': {'topic': '/bus', 'field': 'voltage'},
    'duty_a': {'topic': '/drive', 'field': 'position[name=da]'},
    'duty_b': {'topic': '/drive', 'field': 'position[name=db]'},
    'duty_c': {'topic': '/drive', 'field': 'position[name=dc]'},
    'i_q': {'topic': '/drive', 'field': 'position[name=iq]', 'scale': 0.001},   # mA
    'tau_m_des': {'topic': '/cmd', 'field': 'data', 'stamp': 'log_time'},
}}}
CSV_COLUMNS = {'q': 'q_deg', 'theta_m': 'theta_m_deg', 'tau_j': 'tau_j', 'i1': 'i1', 'i2': 'i2',
               'i3': 'i3', 'i_q': 'i_q', 'u_dc': 'u_dc', 'duty_a': 'da', 'duty_b': 'db',
               'duty_c': 'dc', 'tau_m_des': 'tau_cmd'}


# ----------------------------------------------------------------------------- builders
def sim_run(duration_s: float = DURATION_S):
    """An offline simulation of the reference joint (fault-free)."""
    return simulate(load_params(), duration_s)


def stamps_ns(res) -> np.ndarray:
    """Integer ns stamps of a simulation's samples."""
    return np.round(np.asarray(res.t) * 1e9).astype(np.int64)


def write_foreign_bag(path: Path, res) -> Path:
    """A prototype-like bag: /joint_states in degrees, currents, drive named vector in mA."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import BatteryState, JointState
    me, per, cmd = res.measured, res.period, res.command
    with BagWriter(path) as w:
        for topic, msgtype in (('/joint_states', 'sensor_msgs/msg/JointState'),
                               ('/currents', 'geometry_msgs/msg/Vector3Stamped'),
                               ('/bus', 'sensor_msgs/msg/BatteryState'),
                               ('/drive', 'sensor_msgs/msg/JointState'),
                               ('/cmd', 'std_msgs/msg/Float64')):
            w.add_topic(topic, msgtype)
        for k, t_ns in enumerate(stamps_ns(res)):
            t_ns = int(t_ns)
            js = JointState()
            js.header.stamp = itf.time_msg(t_ns)
            js.name = ['link', 'motor']
            js.position = [float(me['q'][k] / DEG), float(me['theta_m'][k] / DEG)]
            js.velocity = [float(me['dq'][k]), float(me['dtheta_m'][k])]
            js.effort = [float(me['tau_j'][k]), 0.0]
            cur = Vector3Stamped()
            cur.header.stamp = itf.time_msg(t_ns)
            cur.vector.x, cur.vector.y, cur.vector.z = (float(me[c][k])
                                                        for c in ('i1', 'i2', 'i3'))
            bus = BatteryState()
            bus.header.stamp = itf.time_msg(t_ns)
            bus.voltage = float(me['u_dc'][k])
            drive = JointState()
            drive.header.stamp = itf.time_msg(t_ns)
            drive.name = ['iq', 'da', 'db', 'dc']
            drive.position = [float(per['i_q_drive'][k] * 1000.0), float(per['duty_a'][k]),
                              float(per['duty_b'][k]), float(per['duty_c'][k])]
            for topic, msg in (('/joint_states', js), ('/currents', cur), ('/bus', bus),
                               ('/drive', drive),
                               ('/cmd', Float64(data=float(cmd['tau_m_des'][k])))):
                w.write(topic, t_ns, serialize_message(msg))
    return path


def csv_values(res, q_offset_rad: float = 0.0, q_offset_from_s: float = 0.0) -> dict:
    """Column name -> values of a CSV log of the simulation (angles in degrees)."""
    me, per, cmd = res.measured, res.period, res.command
    t = np.asarray(res.t)
    q = np.asarray(me['q']) + np.where(t >= q_offset_from_s - 1e-12, q_offset_rad, 0.0)
    return {'q_deg': q / DEG, 'theta_m_deg': np.asarray(me['theta_m']) / DEG,
            'tau_j': me['tau_j'], 'i1': me['i1'], 'i2': me['i2'], 'i3': me['i3'],
            'i_q': per['i_q_drive'], 'u_dc': me['u_dc'], 'da': per['duty_a'],
            'db': per['duty_b'], 'dc': per['duty_c'], 'tau_cmd': cmd['tau_m_des']}


def write_csv(path: Path, res, with_time: bool = True, **fault) -> Path:
    """A CSV log (full precision, '%.17g') with a time column in ms, or without time."""
    cols = csv_values(res, **fault)
    names = (['time_ms'] if with_time else []) + list(cols)
    data = [np.asarray(res.t) * 1000.0] if with_time else []
    data += [np.asarray(v, dtype=np.float64) for v in cols.values()]
    np.savetxt(path, np.column_stack(data), delimiter=',', fmt='%.17g',
               header=','.join(names), comments='')
    return path


def csv_mapping(with_time: bool = True) -> dict:
    """A column mapping for :func:`write_csv`."""
    inputs = {name: {'column': col} for name, col in CSV_COLUMNS.items()}
    inputs['q']['scale'] = DEG
    inputs['theta_m']['scale'] = DEG
    body = {'inputs': inputs}
    if with_time:
        body.update(time_column='time_ms', time_scale=0.001)
    else:
        body['sample_rate_hz'] = 1000.0
    return {'fdi_mapping': body}


def write_yaml(path: Path, doc: dict) -> Path:
    """Write a YAML document."""
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def inf_thresholds() -> Thresholds:
    """Thresholds that never flag."""
    return Thresholds(values=np.full(N_RES, np.inf))


def run_core(rec, trace: bool = True):
    """Residuals of a recording (with its duty trace unless ``trace`` is False)."""
    core = FdiCore(load_fdi_params(), inf_thresholds(), rec.groups)
    return core.run(rec.t, rec.u, rec.valid, rec.trace if trace else None).residuals


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope='module')
def run():
    res = sim_run()
    ref = recording_from_sim(res)
    assert ref.trace is not None
    # foreign bags and CSV logs carry the period-mean duties only: their reference has no trace
    return res, ref, run_core(ref), run_core(ref, trace=False)


@pytest.fixture(scope='module')
def graph_bag(run, tmp_path_factory):
    return write_graph_bag(tmp_path_factory.mktemp('graph') / 'run', run[0])


# ----------------------------------------------------------------------------- graph bags
def test_graph_bag_gives_the_simulation_samples_and_residuals(run, graph_bag) -> None:
    res, ref, r_ref, r_mean = run
    rec = load_recording(graph_bag)
    assert rec.groups == ref.groups == GROUP_NAMES
    assert_array_equal(rec.u, ref.u)
    assert_array_equal(rec.valid, ref.valid)
    assert_array_equal(rec.trace, ref.trace)
    assert_allclose(rec.t, ref.t, rtol=0, atol=1e-12)
    assert all(sum(c.values()) == 0 for c in rec.comm.values()), rec.comm
    assert set(rec.comm['switching']) >= {'missing', 'late', 'malformed'}
    r = run_core(rec)
    assert_array_equal(r, r_ref)                  # bit for bit, NaN where not evaluated
    # every residual evaluated at the end but the order spectra (8 motor revolutions first)
    spectral = [i for i, res in enumerate(RESIDUALS) if res.method == 'signal']
    assert np.isfinite(np.delete(r[-1], spectral)).all() and np.isnan(r[0]).all()
    assert not np.array_equal(r, r_mean, equal_nan=True)      # the trace matters


def test_load_messages_yields_bag_order_and_the_mcap_file_path_works(graph_bag) -> None:
    msgs = list(load_messages(mcap_file(graph_bag)))
    assert len(msgs) == 7 * 2000
    times = [t for _, t, _ in msgs]
    assert times == sorted(times)
    topic, t, msg = msgs[0]
    assert t == 0 and topic in FDI_INPUT_TOPICS and itf.stamp_ns(msg.header.stamp) == 0


def test_bag_order_is_mcaps_log_time_order(tmp_path) -> None:
    """Messages written out of time order come back in mcap's log-time order."""
    from mcap.reader import make_reader
    rng = np.random.default_rng(3)
    path = tmp_path / 'shuffled'
    with BagWriter(path, chunk_bytes=2048) as w:
        w.add_topic(itf.TOPIC_LINK_ENCODER, FDI_INPUT_TOPICS[itf.TOPIC_LINK_ENCODER])
        w.add_topic(itf.TOPIC_COMMAND, FDI_INPUT_TOPICS[itf.TOPIC_COMMAND])
        for k in rng.permutation(400):
            t_ns = int(k // 2) * 1_000_000                     # pairs of equal log times
            topic = itf.TOPIC_LINK_ENCODER if k % 2 else itf.TOPIC_COMMAND
            msg = (itf.joint_state_msg(t_ns, 'link', position=float(k)) if k % 2
                   else itf.command_msg(t_ns, float(k)))
            w.write(topic, t_ns, serialize_message(msg))
    with mcap_file(path).open('rb') as f:
        want = [(c.topic, m.log_time, m.data) for _, c, m in
                make_reader(f).iter_messages(log_time_order=True)]
    got = [(m.topic, m.log_time_ns, m.raw) for m in BagReader(path).messages()]
    assert len(got) == 400 and got == want
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)


def test_prototype_inputs_restrict_the_groups(run, graph_bag) -> None:
    res = run[0]
    inputs = ['q', 'theta_m', 'tau_j', 'i_q']
    rec = load_recording(graph_bag, inputs=inputs)
    ref = recording_from_sim(res, inputs=inputs)
    assert rec.groups == ref.groups == ('link_encoder', 'motor_encoder', 'joint_torque', 'i_q')
    assert_array_equal(run_core(rec), run_core(ref))
    with pytest.raises(SourceError, match='line_currents needs all of'):
        load_recording(graph_bag, inputs=['q', 'i1'])
    with pytest.raises(SourceError, match="unknown input 'x'"):
        load_recording(graph_bag, inputs=['q', 'x'])


def test_sqlite3_bag_reads_like_mcap(run, graph_bag, tmp_path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    path = tmp_path / 'db'
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {}
        for topic, t_ns, raw in _raw(graph_bag, 700):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, FDI_INPUT_TOPICS[topic], typestore=store)
            w.write(conns[topic], t_ns, raw)
    rec = load_recording(path)
    full = load_recording(graph_bag)
    assert rec.n == 100
    assert_array_equal(rec.u, full.u[:100])


def _raw(bag: Path, count: int):
    out = []
    for m in BagReader(bag).messages():
        out.append((m.topic, m.log_time_ns, m.raw))
        if len(out) == count:
            break
    return out


# ----------------------------------------------------------------------------- foreign bags
def test_foreign_bag_through_a_mapping_gives_the_same_residuals(run, tmp_path) -> None:
    res, ref, _, r_ref = run
    assert ref.trace is not None
    bag = write_foreign_bag(tmp_path / 'proto', res)
    mapping = write_yaml(tmp_path / 'm.yaml', FOREIGN_MAPPING)
    rec = load_recording(bag, mapping=mapping)
    assert rec.groups == GROUP_NAMES
    assert_allclose(rec.u, ref.u, rtol=1e-14, atol=1e-15)
    r = run_core(rec)
    assert_array_equal(np.isnan(r), np.isnan(r_ref))
    scale = np.nanmax(np.abs(r_ref), axis=0)
    ok = np.isfinite(r_ref)
    assert_allclose(r[ok], r_ref[ok], rtol=1e-6,
                    atol=1e-6 * np.broadcast_to(scale, r.shape)[ok].max())
    for i, name in enumerate(RESIDUAL_NAMES):
        if np.isfinite(r_ref[:, i]).any():      # (NaN alike in both: checked above)
            assert np.nanmax(np.abs(r[:, i] - r_ref[:, i])) <= 1e-6 * scale[i] + 1e-12, name


def test_foreign_messages_with_the_mapping_only_read_its_topics(run, tmp_path) -> None:
    bag = write_foreign_bag(tmp_path / 'proto', run[0])
    m = dict(FOREIGN_MAPPING['fdi_mapping'])
    m['inputs'] = {k: v for k, v in m['inputs'].items() if k in ('q', 'theta_m', 'tau_j')}
    got = {t for t, _, _ in load_messages(bag, mapping={'fdi_mapping': m})}
    assert got == {'/joint_states'}


# ----------------------------------------------------------------------------- CSV logs
@pytest.mark.parametrize('with_time', [True, False])
def test_csv_log_gives_the_same_residuals(run, tmp_path, with_time) -> None:
    res, ref, _, r_ref = run
    log = write_csv(tmp_path / 'log.csv', res, with_time=with_time)
    rec = load_recording(log, mapping=csv_mapping(with_time))
    assert rec.groups == GROUP_NAMES
    assert_allclose(rec.u, ref.u, rtol=1e-14, atol=1e-15)
    r = run_core(rec)
    assert_array_equal(np.isnan(r), np.isnan(r_ref))
    scale = np.nanmax(np.abs(r_ref), axis=0)
    for i, name in enumerate(RESIDUAL_NAMES):
        if np.isfinite(r_ref[:, i]).any():      # (NaN alike in both: checked above)
            assert np.nanmax(np.abs(r[:, i] - r_ref[:, i])) <= 1e-6 * scale[i] + 1e-12, name


def test_csv_nan_cells_are_invalid_samples(run, tmp_path) -> None:
    res = run[0]
    log = write_csv(tmp_path / 'log.csv', res)
    lines = log.read_text().splitlines()
    cells = lines[501].split(',')
    cells[list(CSV_COLUMNS.values()).index('i2') + 1] = 'nan'   # row of sample 500
    lines[501] = ','.join(cells)
    lines[601] = lines[601].replace(lines[601].split(',')[1], '', 1)   # empty q cell
    log.write_text('\n'.join(lines) + '\n')
    rec = load_recording(log, mapping=csv_mapping())
    gi, gq = GROUP_NAMES.index('line_currents'), GROUP_NAMES.index('link_encoder')
    assert rec.valid[500, gi] == 0 and rec.valid[499, gi] == 1 and rec.valid[501, gi] == 1
    assert rec.valid[600, gq] == 0 and rec.valid[500, gq] == 1
    assert rec.comm['line_currents']['non_finite'] == 1
    assert rec.comm['link_encoder']['non_finite'] == 1


# ----------------------------------------------------------------------------- bad inputs
def test_missing_recording_is_named(tmp_path) -> None:
    with pytest.raises(SourceError, match='nope: no such recording'):
        load_recording(tmp_path / 'nope')
    with pytest.raises(SourceError, match='no such recording'):
        load_recording(tmp_path / 'nope.csv', mapping=csv_mapping())
    with pytest.raises(SourceError, match='no such recording'):
        list(load_messages(tmp_path / 'nope.mcap'))
    (tmp_path / 'notes.txt').write_text('x')
    with pytest.raises(SourceError, match='notes.txt: unknown recording kind'):
        load_recording(tmp_path / 'notes.txt')


def cut_bag(src: Path, dst: Path, fraction: float) -> Path:
    """A copy of bag ``src`` whose .mcap is cut after ``fraction`` of its bytes."""
    dst.mkdir()
    file = mcap_file(src)
    data = file.read_bytes()
    (dst / file.name).write_bytes(data[:int(len(data) * fraction)])
    (dst / 'metadata.yaml').write_text((src / 'metadata.yaml').read_text())
    return dst


def test_truncated_bag_raises_with_the_partial_recording(run, tmp_path) -> None:
    res = run[0]
    src = tmp_path / 'run'
    with BagWriter(src, chunk_bytes=64 * 1024) as w:       # many chunks, so a prefix survives
        for topic, msgtype in FDI_INPUT_TOPICS.items():
            w.add_topic(topic, msgtype)
        for topic, t_ns, raw in _raw(write_graph_bag(tmp_path / 'full', res), 7 * 2000):
            w.write(topic, t_ns, raw)
    cut = cut_bag(src, tmp_path / 'cut', 0.5)
    got = []
    with pytest.raises(SourceError, match=r'cut/run_0\.mcap: truncated or corrupt MCAP: read '
                                          r'\d+ messages') as info:
        for item in load_messages(cut):
            got.append(item)
    assert info.value.partial and info.value.messages_read == len(got) > 1000
    assert isinstance(info.value.__cause__, BagError)       # the bag reader's error, wrapped
    with pytest.raises(SourceError, match='truncated') as info:
        load_recording(cut)
    part = info.value.recording
    full = load_recording(src)
    assert 200 < part.n < full.n
    assert_array_equal(part.u[:part.n - 50], full.u[:part.n - 50])


def test_corrupt_bag_is_named(run, graph_bag, tmp_path) -> None:
    bad = tmp_path / 'bad'
    bad.mkdir()
    from mcap.reader import make_reader
    with mcap_file(graph_bag).open('rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    data = bytearray(mcap_file(graph_bag).read_bytes())
    c = chunks[len(chunks) // 2]
    mid = c.chunk_start_offset + c.chunk_length // 2
    data[mid:mid + 64] = bytes(64)               # footer intact, a chunk's data broken (CRC)
    (bad / mcap_file(graph_bag).name).write_bytes(bytes(data))
    (bad / 'metadata.yaml').write_text((graph_bag / 'metadata.yaml').read_text())
    with pytest.raises(SourceError,
                       match=r'bad/run_0\.mcap: corrupt MCAP: reading failed after') as info:
        load_recording(bad)
    assert info.value.partial and 0 < info.value.recording.n < 2000
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(b'not an mcap file at all')
    with pytest.raises(SourceError, match='garbage.mcap: truncated or corrupt MCAP'):
        load_recording(garbage)


def test_mapping_errors_name_the_entry(run, tmp_path) -> None:
    bag = write_foreign_bag(tmp_path / 'proto', run[0])

    def mapping(**change):
        m = yaml.safe_load(yaml.safe_dump(FOREIGN_MAPPING))
        for name, ent in change.items():
            if ent is None:
                del m['fdi_mapping']['inputs'][name]
            else:
                m['fdi_mapping']['inputs'][name] = ent
        return write_yaml(tmp_path / 'm.yaml', m)

    with pytest.raises(SourceError, match=r"no topic /nope; it has \['/bus', '/cmd', '/currents', "
                                          r"'/drive', '/joint_states'\]"):
        load_recording(bag, mapping=mapping(q={'topic': '/nope', 'field': 'position[0]'}))
    with pytest.raises(SourceError, match="input 'q'.*has no field 'positon'"):
        load_recording(bag, mapping=mapping(q={'topic': '/joint_states', 'field': 'positon[0]'}))
    with pytest.raises(SourceError, match=r"input 'q'.*names \['link', 'motor'\] lack 'wrist'"):
        load_recording(bag, mapping=mapping(
            q={'topic': '/joint_states', 'field': 'position[name=wrist]'}))
    with pytest.raises(SourceError, match="input 'q'.*has 2 values, no \\[5\\]"):
        load_recording(bag, mapping=mapping(q={'topic': '/joint_states', 'field': 'position[5]'}))
    with pytest.raises(SourceError, match="input 'tau_m_des'.*has no header; use stamp: log_time"):
        load_recording(bag, mapping=mapping(tau_m_des={'topic': '/cmd', 'field': 'data'}))
    with pytest.raises(SourceError, match="input 'torque': unknown FDI input"):
        load_mapping(mapping(torque={'topic': '/joint_states', 'field': 'effort[0]'}))
    with pytest.raises(SourceError, match="input 'q': missing \"field\""):
        load_mapping(mapping(q={'topic': '/joint_states'}))
    with pytest.raises(SourceError, match="input 'q': bad field path 'position\\[x\\]'"):
        load_mapping(mapping(q={'topic': '/joint_states', 'field': 'position[x]'}))
    with pytest.raises(SourceError, match="input 'q': scale must be a finite number"):
        load_mapping(mapping(q={'topic': '/joint_states', 'field': 'position[0]', 'scale': 'deg'}))
    with pytest.raises(SourceError,
                       match=r"group line_currents needs all of \['i1', 'i2', 'i3'\]"):
        load_mapping(mapping(i2=None))
    with pytest.raises(SourceError, match='group line_currents must come from one topic'):
        load_mapping(mapping(i2={'topic': '/other', 'field': 'vector.y'}))
    with pytest.raises(SourceError, match='expected a top-level mapping "fdi_mapping"'):
        load_mapping({'inputs': {}})


def test_csv_errors_name_the_row_and_columns(run, tmp_path) -> None:
    res = run[0]
    log = write_csv(tmp_path / 'log.csv', res)
    m = csv_mapping()
    m['fdi_mapping']['inputs']['q']['column'] = 'q_rad'
    with pytest.raises(SourceError, match=r"no column 'q_rad' \(input q; similar: 'q_deg'\); "
                                          r"the file has \['time_ms', 'q_deg'"):
        load_recording(log, mapping=m)
    lines = log.read_text().splitlines()
    lines[11] = lines[9]                        # row 12 repeats the time of row 10
    log.write_text('\n'.join(lines) + '\n')
    with pytest.raises(SourceError, match=r'log\.csv: row 12: time 0\.008 s does not increase'):
        load_recording(log, mapping=csv_mapping())
    with pytest.raises(SourceError, match='needs a column mapping'):
        load_recording(log)
    slow = write_csv(tmp_path / 'slow.csv', res, with_time=False)
    m = csv_mapping(with_time=False)
    m['fdi_mapping']['sample_rate_hz'] = 500.0
    with pytest.raises(SourceError,
                       match=r'sampled every 0\.002 s but the FDI runs every 0\.001 s'):
        load_recording(slow, mapping=m, period_s=0.001)
    assert load_recording(slow, mapping=m).t[1] == 0.002     # on its own grid
    m = csv_mapping()
    m['fdi_mapping']['sample_rate_hz'] = 1000.0
    with pytest.raises(SourceError, match='exactly one of time_column and sample_rate_hz'):
        load_mapping(m)


def test_foreign_bag_of_another_rate_with_jitter_goes_on_its_own_grid(tmp_path) -> None:
    """100 Hz with an off clock, stamps jittering, a second stream 3 ms later, a link-side
    motor angle and two torque sensors: every sample in its slot, nothing missing or late."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    rng = np.random.default_rng(8)
    n, period = 300, 0.010067
    k = np.arange(n)
    t_js = (5e9 + k * period * 1e9 + rng.normal(0, 3e4, n)).astype(np.int64)
    t_cur = t_js + 3_000_000 + rng.integers(-20_000, 20_000, n)
    link_deg = 10.0 * np.sin(k / 30.0)
    with BagWriter(tmp_path / 'robot') as w:
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        w.add_topic('/cur', 'geometry_msgs/msg/Vector3Stamped')
        for j in k:
            js = JointState()
            js.header.stamp = itf.time_msg(int(t_js[j]))
            js.name = ['link', 'motor']
            js.position = [float(link_deg[j]), float(link_deg[j] + 0.01)]
            js.effort = [float(j), float(j) + 1.0]
            w.write('/joint_states', int(t_js[j]), serialize_message(js))
            cur = Vector3Stamped()
            cur.header.stamp = itf.time_msg(int(t_cur[j]))
            cur.vector.z = float(100 * j)
            w.write('/cur', int(t_cur[j]), serialize_message(cur))
    mapping = {'fdi_mapping': {'motor_angle_side': 'link', 'inputs': {
        'q': {'topic': '/joint_states', 'field': 'position[name=link]', 'unit': 'deg'},
        'theta_m': {'topic': '/joint_states', 'field': 'position[name=motor]', 'unit': 'deg'},
        'tau_j': {'topic': '/joint_states', 'field': ['effort[0]', 'effort[1]']},
        'i_q': {'topic': '/cur', 'field': 'vector.z', 'unit': 'mA'}}}}
    params = load_fdi_params()
    data = sources.read_source(tmp_path / 'robot', mapping, params)
    rec = data.recording
    assert data.kind == 'foreign' and rec.n == n
    assert all(v == 0 for c in rec.comm.values() for v in c.values()), rec.comm
    assert_allclose(data.timing.period_s, period, rtol=1e-5)
    assert_allclose(rec.signal('q'), link_deg * DEG, rtol=1e-15)
    assert_allclose(rec.signal('theta_m'), params.model.gear_ratio * (link_deg + 0.01) * DEG,
                    rtol=1e-14)
    assert_allclose(rec.signal('tau_j'), k + 0.5, rtol=0)
    assert_allclose(rec.signal('i_q'), 0.1 * k, rtol=1e-15)
    with pytest.raises(SourceError, match='sampled every 0.010067 s but the FDI runs every'):
        sources.read_source(tmp_path / 'robot', mapping, params, period_s=0.001)
    given = sources.read_source(tmp_path / 'robot', mapping, params, period_s=0.01)
    assert given.recording.n == n and given.timing.clock_ratio == pytest.approx(1.0067, 1e-5)
