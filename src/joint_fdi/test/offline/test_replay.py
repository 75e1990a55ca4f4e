"""replay: graph bags, foreign bags and CSV logs -> residuals, output bag, summary, plots."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
from numpy.testing import assert_array_equal
import pytest
from rosbags.highlevel import AnyReader
import yaml

from joint_fdi.core.signals import N_RES, RESIDUAL_INDEX, RESIDUALS, labelled_name
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.evaluation.simulated_runs import recording_from_sim
from joint_fdi.offline.replay import main, replay
from joint_msgs_py import interface as itf
from joint_msgs_py.bag import read_messages

_spec = importlib.util.spec_from_file_location(
    'joint_fdi_test_sources', Path(__file__).parents[1] / 'io' / 'test_sources.py')
ts = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ts)

PROTOTYPE = ['q', 'theta_m', 'tau_j', 'i_q']


@pytest.fixture(scope='module')
def run():
    res = ts.sim_run()
    ref = recording_from_sim(res)
    return res, ref, ts.run_core(ref)


@pytest.fixture(scope='module')
def graph_bag(run, tmp_path_factory):
    return ts.write_graph_bag(tmp_path_factory.mktemp('graph') / 'run', run[0])


def read_bag(path: Path) -> dict:
    """topic -> [(log_time_ns, message)] of a bag, opened with rosbags' AnyReader.

    (``read_messages`` is AnyReader plus a deserializer that accepts the padding bytes rclpy's
    ``serialize_message`` may leave.)
    """
    out: dict = {}
    for topic, t_ns, msg in read_messages(path):
        out.setdefault(topic, []).append((t_ns, msg))
    return out


def test_graph_bag_replay_equals_the_core_on_the_simulation(run, graph_bag, tmp_path) -> None:
    res, ref, r_ref = run
    lines = []
    out = tmp_path / 'out'
    result = replay(graph_bag, thresholds=ts.inf_thresholds(), out_dir=out, echo=lines.append)
    assert result.exit_code == 0 and not result.partial and result.kind == 'graph'
    assert_array_equal(result.output.residuals, r_ref)         # bit for bit, NaN-aware
    assert any(line.startswith(f'residuals evaluated ({N_RES})') for line in lines)
    assert any('samples/s' in line and 'x real time' in line for line in lines)
    assert result.realtime_factor > 1.0
    # the output bag: inputs unchanged, one residual and one flag vector per sample
    topics = read_bag(out / 'fdi')
    n = ref.n
    for topic in (itf.TOPIC_FDI_RESIDUALS, itf.TOPIC_FDI_FLAGS, itf.TOPIC_LINK_ENCODER,
                  itf.TOPIC_DRIVE_STATE, itf.TOPIC_COMMAND):
        assert len(topics[topic]) == n, topic
    got = np.array([m.position for _, m in topics[itf.TOPIC_FDI_RESIDUALS]])
    assert_array_equal(got, r_ref)
    first = topics[itf.TOPIC_FDI_RESIDUALS][0][1]
    assert list(first.name) == [labelled_name(r) for r in RESIDUALS]
    assert np.all(np.isinf(first.velocity)) and not np.any(first.effort)
    assert list(topics[itf.TOPIC_FDI_FLAGS][0][1].name) == [
        'limits', 'estimation', 'observers', 'parity', 'change', 'signal', 'communication']
    assert len(topics[itf.TOPIC_FDI_VERDICT]) == 1                # '' from the start, no change
    assert len(topics[itf.TOPIC_FDI_VERDICT_HISTORY]) == 1
    assert len(topics[itf.TOPIC_DIAGNOSTICS]) == 20               # 10 Hz over 2 s
    names = [s.name for s in topics[itf.TOPIC_DIAGNOSTICS][-1][1].status]
    assert 'joint_fdi/observers' in names and 'joint_fdi/communication/switching' in names
    in_raw = {m.raw for m in ts.sources.BagReader(graph_bag).messages([itf.TOPIC_DRIVE_STATE])}
    with AnyReader([out / 'fdi']) as reader:
        conns = [c for c in reader.connections if c.topic == itf.TOPIC_DRIVE_STATE]
        assert {bytes(raw) for _, _, raw in reader.messages(connections=conns)} == in_raw
    for f in ('summary.yaml', 'summary.md', 'residuals_limits.png', 'residuals_estimation.png',
              'residuals_observers.png', 'residuals_parity.png'):
        assert (out / f).stat().st_size > 0, f
    doc = yaml.safe_load((out / 'summary.yaml').read_text())['fdi_replay']
    assert doc['complete'] and doc['samples'] == n and doc['detections'] == []
    assert doc['communication']['command']['missing'] == 0


def test_prototype_inputs_on_a_full_recording(run, graph_bag, tmp_path) -> None:
    res = run[0]
    result = replay(graph_bag, thresholds=ts.inf_thresholds(), inputs=PROTOTYPE,
                    out_dir=tmp_path / 'out', plots=False)
    ref = recording_from_sim(res, inputs=PROTOTYPE)
    assert_array_equal(result.output.residuals, ts.run_core(ref))
    av = result.output.availability
    assert av.current == 'iq' and 'obs_q' in av.enabled and 'obs_i1' in av.missing
    doc = yaml.safe_load((tmp_path / 'out' / 'summary.yaml').read_text())['fdi_replay']
    assert doc['not_evaluated']['obs_i1'].startswith('needs')
    assert doc['signals'] == ['link_encoder', 'motor_encoder', 'joint_torque', 'i_q']
    assert not list((tmp_path / 'out').glob('*.png'))


def test_foreign_bag_replay_writes_graph_topics(run, tmp_path) -> None:
    res = run[0]
    bag = ts.write_foreign_bag(tmp_path / 'proto', res)
    mapping = ts.write_yaml(tmp_path / 'm.yaml', ts.FOREIGN_MAPPING)
    result = replay(bag, mapping=mapping, thresholds=ts.inf_thresholds(),
                    out_dir=tmp_path / 'out', plots=False)
    r_ref = ts.run_core(recording_from_sim(res), trace=False)
    r = result.output.residuals
    assert_array_equal(np.isnan(r), np.isnan(r_ref))
    seen = np.isfinite(r_ref).any(axis=0)          # (the order spectra need a longer run)
    scale = np.nanmax(np.abs(r_ref[:, seen]), axis=0)
    assert np.all(np.nanmax(np.abs(r - r_ref)[:, seen], axis=0) <= 1e-6 * scale + 1e-12)
    topics = read_bag(tmp_path / 'out' / 'fdi')
    assert '/joint_states' not in topics
    q = np.array([m.position[0] for _, m in topics[itf.TOPIC_LINK_ENCODER]])
    assert np.allclose(q, res.measured['q'], rtol=1e-14, atol=1e-15)
    assert len(topics[itf.TOPIC_FDI_RESIDUALS]) == len(res.t)


def fault_free_thresholds(res, tmp_path: Path) -> Path:
    """3 x the fault-free max |r| of the CSV replay, written as a thresholds file."""
    log = ts.write_csv(tmp_path / 'clean.csv', res)
    clean = replay(log, mapping=ts.csv_mapping(), thresholds=ts.inf_thresholds())
    with np.errstate(invalid='ignore'):
        peak = np.nanmax(np.abs(clean.output.residuals), axis=0)
    values = np.where(np.isfinite(peak) & (peak > 0), 3.0 * peak, np.inf)
    path = tmp_path / 'thresholds.yaml'
    Thresholds(values=values, margin=3.0, fault_free_max=peak, sources=('clean.csv',)).save(path)
    assert not replay(log, mapping=ts.csv_mapping(), thresholds=path).events   # no false alarm
    return path


def test_a_q_offset_in_a_csv_log_is_detected_by_obs_q(run, tmp_path) -> None:
    res = run[0]
    thr = fault_free_thresholds(res, tmp_path)
    log = ts.write_csv(tmp_path / 'fault.csv', res, q_offset_rad=0.05, q_offset_from_s=1.0)
    mapping = ts.write_yaml(tmp_path / 'm.yaml', ts.csv_mapping())
    out = tmp_path / 'out'
    assert main([str(log), '--mapping', str(mapping), '--thresholds', str(thr), '--out',
                 str(out), '--no-plots']) == 0
    doc = yaml.safe_load((out / 'summary.yaml').read_text())['fdi_replay']
    obs_q = [d for d in doc['detections'] if d['residual'] == 'obs_q']
    assert obs_q, doc['detections']
    first = obs_q[0]
    assert first['method'] == 'observers' and first['kind'] == 'steady'
    assert 1.0 <= first['first_s'] <= 1.01
    assert first['flagged_s'] > 0.9 and first['peak_over_threshold'] > 10.0
    assert all(d['first_s'] >= 1.0 for d in doc['detections'])
    assert doc['verdicts'][0] == {'t_s': 0.0, 'suspect': 'none', 'suspects': []}
    assert len(doc['verdicts']) > 1
    assert 1.0 <= doc['verdicts'][1]['t_s'] <= 1.01
    md = (out / 'summary.md').read_text()
    assert '| observers | obs_q | 1.0' in md and 'steady' in md
    topics = read_bag(out / 'fdi')
    flags = np.array([m.effort[RESIDUAL_INDEX['obs_q']] for _, m in
                      topics[itf.TOPIC_FDI_RESIDUALS]])
    assert flags[:1000].sum() == 0 and flags[1000:].mean() > 0.9
    assert len(topics[itf.TOPIC_FDI_VERDICT]) >= 2
    # the state line and the history entry of every change agree
    states = [itf.fdi_verdict_values(m) for _, m in topics[itf.TOPIC_FDI_VERDICT]]
    history = [itf.fdi_verdict_values(m) for _, m in topics[itf.TOPIC_FDI_VERDICT_HISTORY]]
    assert states == [(t, s, len(f)) for t, s, f in history]
    assert [t * 1e-9 for t, _, _ in history] == [v['t_s'] for v in doc['verdicts']]


def test_truncated_bag_writes_the_partial_output_and_exits_2(run, tmp_path, capsys) -> None:
    res = run[0]
    full = ts.write_graph_bag(tmp_path / 'full', res)
    src = tmp_path / 'run'
    from joint_msgs_py.bag import BagWriter
    with BagWriter(src, chunk_bytes=64 * 1024) as w:
        for topic, msgtype in ts.FDI_INPUT_TOPICS.items():
            w.add_topic(topic, msgtype)
        for topic, t_ns, raw in ts._raw(full, 7 * len(res.t)):
            w.write(topic, t_ns, raw)
    cut = ts.cut_bag(src, tmp_path / 'cut', 0.6)
    thr = tmp_path / 't.yaml'
    ts.inf_thresholds().save(thr)
    out = tmp_path / 'out'
    assert main([str(cut), '--thresholds', str(thr), '--out', str(out), '--no-plots']) == 2
    err = capsys.readouterr().err
    assert 'INCOMPLETE' in err and 'truncated or corrupt MCAP' in err
    doc = yaml.safe_load((out / 'summary.yaml').read_text())['fdi_replay']
    assert doc['complete'] is False and 'truncated' in doc['error']
    n = doc['samples']
    assert 500 < n < len(res.t)
    assert 'Incomplete' in (out / 'summary.md').read_text()
    topics = read_bag(out / 'fdi')
    assert len(topics[itf.TOPIC_FDI_RESIDUALS]) == n
    r_full = replay(src, thresholds=thr).output.residuals
    got = np.array([m.position for _, m in topics[itf.TOPIC_FDI_RESIDUALS]])
    assert_array_equal(got[:n - 50], r_full[:n - 50])


def test_bad_inputs_exit_2_with_the_reason(run, graph_bag, tmp_path, capsys) -> None:
    thr = tmp_path / 't.yaml'
    ts.inf_thresholds().save(thr)
    assert main([str(tmp_path / 'missing'), '--thresholds', str(thr)]) == 2
    assert 'missing: no such recording' in capsys.readouterr().err
    m = ts.write_yaml(tmp_path / 'm.yaml', {'fdi_mapping': {'inputs': {
        'q': {'topic': '/joint_states', 'field': 'position[0]'}}}})
    assert main([str(graph_bag), '--mapping', str(m), '--thresholds', str(thr),
                 '--out', str(tmp_path / 'o')]) == 2
    assert 'no topic /joint_states; it has' in capsys.readouterr().err
    assert main([str(graph_bag), '--inputs', 'q,i1', '--thresholds', str(thr),
                 '--out', str(tmp_path / 'o2')]) == 2
    assert 'line_currents needs all of' in capsys.readouterr().err
    assert main([str(graph_bag), '--thresholds', str(tmp_path / 'nope.yaml')]) == 2
    assert 'nope.yaml' in capsys.readouterr().err


def test_thresholds_come_from_the_file(run, graph_bag, tmp_path) -> None:
    """Finite thresholds below the fault-free residuals flag; the bag carries them."""
    values = np.full(N_RES, np.inf)
    values[RESIDUAL_INDEX['obs_q']] = 1e-9
    path = tmp_path / 't.yaml'
    Thresholds(values=values).save(path)
    result = replay(graph_bag, thresholds=path, out_dir=tmp_path / 'out', plots=False)
    ev = [e for e in result.events if e.residual == 'obs_q']
    assert ev and abs(ev[0].start_s - 0.3) < 0.01          # from the end of the warm-up
    msg = read_bag(tmp_path / 'out' / 'fdi')[itf.TOPIC_FDI_RESIDUALS][-1][1]
    assert msg.velocity[RESIDUAL_INDEX['obs_q']] == 1e-9


def _comm_verdicts(result) -> list:
    return [(t, v) for t, v in result.verdicts if 'comm' in str(v)]


def _input_bag(path: Path, res, skip=lambda topic, k: False) -> Path:
    """The FDI inputs of ``res`` as a graph bag of many chunks, ``skip``-ped messages left out."""
    from joint_msgs_py.bag import BagWriter
    full = ts.write_graph_bag(path.with_name(path.name + '_src'), res)
    with BagWriter(path, chunk_bytes=64 * 1024) as w:
        for topic, msgtype in ts.FDI_INPUT_TOPICS.items():
            w.add_topic(topic, msgtype)
        for topic, t_ns, raw in ts._raw(full, 7 * len(res.t)):
            if not skip(topic, round(t_ns / 1e6)):
                w.write(topic, t_ns, raw)
    return path


def test_the_end_of_a_cut_bag_is_not_a_communication_fault(run, tmp_path) -> None:
    """A bag cut mid-chunk and reindexed ends in a partial sample: no comm verdict for it."""
    from mcap.reader import make_reader

    from joint_msgs_py.bag import mcap_file, reindex
    res = run[0]
    src = _input_bag(tmp_path / 'run', res)
    with mcap_file(src).open('rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    thr = tmp_path / 't.yaml'
    ts.inf_thresholds().save(thr)
    for j in (len(chunks) // 3, 2 * len(chunks) // 3):
        c = chunks[j]
        cut = tmp_path / f'cut{j}'
        cut.mkdir()
        data = mcap_file(src).read_bytes()[:c.chunk_start_offset + c.chunk_length // 2]
        (cut / mcap_file(src).name).write_bytes(data)
        (cut / 'metadata.yaml').write_text((src / 'metadata.yaml').read_text())
        assert reindex(cut).repaired
        result = replay(cut, thresholds=thr)
        assert result.exit_code == 0
        n = len(result.recording.t)
        assert 0.9 * c.message_start_time * 1e-6 < n <= c.message_start_time * 1e-6 + 1
        assert _comm_verdicts(result) == [], j
        assert all(c['missing'] == 0 for c in result.recording.comm.values()), j


def test_a_topic_that_stops_in_the_middle_is_still_a_communication_fault(run, tmp_path) -> None:
    res = run[0]
    n = len(res.t)
    stop = n // 2
    bag = _input_bag(tmp_path / 'stops', res,
                     lambda topic, k: topic == itf.TOPIC_JOINT_TORQUE and k >= stop)
    thr = tmp_path / 't.yaml'
    ts.inf_thresholds().save(thr)
    result = replay(bag, thresholds=thr)
    assert len(result.recording.t) == n                     # the others ran to the end
    assert result.recording.comm['joint_torque']['missing'] == n - stop
    comm = _comm_verdicts(result)
    assert comm and 'joint_torque' in str(comm[0][1]) and comm[0][0] >= stop * 1e-3
    # ... and one that stops within the last alignment window is the recording's end
    end = _input_bag(tmp_path / 'ends', res,
                     lambda topic, k: topic == itf.TOPIC_JOINT_TORQUE and k >= n - 2)
    result = replay(end, thresholds=thr)
    assert len(result.recording.t) == n - 2 and _comm_verdicts(result) == []
