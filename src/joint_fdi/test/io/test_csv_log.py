"""CSV logs of any rate and clock through a mapping: the recording's own grid, gaps, reductions."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.recording import COMM_MISSING, COMM_NONFINITE
from joint_fdi.core.signals import GROUP_NAMES
from joint_fdi.io import sources
from joint_fdi.io.sources import SourceError, read_source

CONFIG = Path(sources.__file__).parents[1] / 'config'
VORAUS = Path('/work/shared/data/voraus-ad')
VORAUS_FILES = ('voraus_sample755_normal.csv', 'voraus_sample1702_normal.csv',
                'voraus_sample12_anomaly.csv')
G_Q, G_THM, G_TJ = (GROUP_NAMES.index(g) for g in ('link_encoder', 'motor_encoder',
                                                    'joint_torque'))


def write_log(path: Path, t: np.ndarray, **cols) -> Path:
    """A CSV log with a time column ``t`` (s) and the given columns."""
    names = ['t', *cols]
    data = np.column_stack([t, *cols.values()])
    np.savetxt(path, data, delimiter=',', fmt='%.17g', header=','.join(names), comments='')
    return path


def joint_log(path: Path, t: np.ndarray, seed: int = 0) -> Path:
    """Joint-like signals at the times ``t``: q, theta_m (link side), two torque sensors."""
    rng = np.random.default_rng(seed)
    q = 0.3 * np.sin(2 * np.pi * 0.5 * t)
    return write_log(path, t, q=q, thm=q + 1e-4 * np.cos(t), ta=30 * q + rng.normal(0, .1, t.size),
                     tb=30 * q + rng.normal(0, .1, t.size), w=np.gradient(q, t))


def mapping(**extra) -> dict:
    """The column mapping of :func:`joint_log`."""
    body = {'time_column': 't', 'inputs': {'q': {'column': 'q', 'unit': 'rad'},
                                           'theta_m': {'column': 'thm'},
                                           'tau_j': {'column': ['ta', 'tb']}}}
    body.update(extra)
    return {'fdi_mapping': body}


def no_events(rec) -> bool:
    return all(v == 0 for c in rec.comm.values() for v in c.values())


def test_a_100_hz_log_with_an_off_clock_runs_on_its_own_grid(tmp_path):
    rng = np.random.default_rng(2)
    t = np.arange(500) * 0.010067 + rng.normal(0, 2e-5, 500)
    log = joint_log(tmp_path / 'log.csv', t)
    data = read_source(log, mapping())
    rec, tm = data.recording, data.timing
    assert rec.n == 500 and no_events(rec) and data.kind == 'csv'
    assert_allclose(tm.period_s, 0.010067, rtol=1e-5)
    assert tm.method == 'estimated' and tm.missing == 0 and tm.grid == 'native'
    assert_allclose(np.diff(rec.t), tm.period_s, rtol=1e-9)
    assert_allclose(rec.t, t, atol=2e-4)                   # re-stamped, on the file's clock
    # the period given: within 1 %, put on it, no sample lost to the clock difference
    given = read_source(log, mapping(), period_s=0.01)
    assert given.recording.n == 500 and no_events(given.recording)
    assert_allclose(given.timing.clock_ratio, 1.0067, rtol=1e-5)
    assert_allclose(np.diff(given.recording.t), 0.01, rtol=1e-9)
    with pytest.raises(SourceError, match=r'sampled every 0\.010067 s but the FDI runs every '
                                          r'0\.001 s \(the period given\)'):
        read_source(log, mapping(), period_s=0.001)


def test_burst_stamps_are_no_message_faults_but_missing_rows_are(tmp_path):
    rng = np.random.default_rng(4)
    n, p = 3000, 1e-3
    t, late = np.empty(n), 0.0
    for j in range(n):                           # intervals 0.7 .. 8.8 ms around 1 ms
        if late <= 0.0 and rng.random() < 0.03:
            late = rng.uniform(2.0, 7.8) * p
        t[j] = j * p + late
        late = max(0.0, late - 0.3 * p)
    assert np.diff(t).min() < 0.75 * p and np.diff(t).max() > 5 * p
    data = read_source(joint_log(tmp_path / 'burst.csv', t), mapping())
    assert data.recording.n == n and no_events(data.recording)
    assert_allclose(data.timing.period_s, p, rtol=1e-4)
    keep = np.ones(n, dtype=bool)
    keep[1200:1250] = False
    data = read_source(joint_log(tmp_path / 'gap.csv', t[keep]), mapping())
    rec = data.recording
    assert rec.n == n and data.timing.missing == 50
    assert [(g.row, g.slots) for g in data.timing.gaps] == [(1200, 50)]
    assert all(rec.comm[g]['missing'] == 50 for g in rec.groups)
    assert all(rec.comm[g][e] == 0 for g in rec.groups for e in ('late', 'duplicate'))
    assert np.all(rec.comm_code[1200:1250, G_Q] == COMM_MISSING)
    assert not rec.valid[1200:1250].any() and rec.valid[1250:, G_Q].all()


def test_redundant_sensors_are_averaged_and_a_nan_one_invalidates(tmp_path):
    t = np.arange(200) * 0.005
    log = joint_log(tmp_path / 'log.csv', t)
    lines = log.read_text().splitlines()
    cells = lines[51].split(',')
    cells[4] = 'nan'                                     # tb of data row 50
    lines[51] = ','.join(cells)
    log.write_text('\n'.join(lines) + '\n')
    raw = np.genfromtxt(log, delimiter=',', names=True)
    rec = read_source(log, mapping()).recording
    ok = np.arange(200) != 50
    assert_allclose(rec.signal('tau_j')[ok], ((raw['ta'] + raw['tb']) / 2)[ok], rtol=1e-15)
    assert rec.valid[50, G_TJ] == 0 and rec.comm_code[50, G_TJ] == COMM_NONFINITE
    assert rec.comm['joint_torque']['non_finite'] == 1 and rec.valid[50, G_Q] == 1


def test_link_side_motor_angle_and_logged_velocities(tmp_path):
    t = np.arange(300) * 0.002
    keep = np.r_[0:100, 103:300]
    log = joint_log(tmp_path / 'log.csv', t[keep])
    raw = np.genfromtxt(log, delimiter=',', names=True)
    params = load_fdi_params()
    n_gear = params.model.gear_ratio
    m = mapping(motor_angle_side='link')
    m['fdi_mapping']['inputs'].update(dq={'column': 'w'}, dtheta_m={'column': 'w'})
    rec = read_source(log, m, params).recording
    assert rec.n == 300
    at = keep - keep[0]
    assert_allclose(rec.u[at, 1], n_gear * raw['thm'], rtol=1e-15)
    assert_allclose(rec.u[at, 0], raw['q'], rtol=0)
    vel = rec.extra['velocity']
    assert vel.shape == (300, 2) and np.isnan(vel[100:103]).all()
    assert_allclose(vel[at, 0], raw['w'], rtol=0)
    assert_allclose(vel[at, 1], n_gear * raw['w'], rtol=1e-15)
    assert rec.slice(0, 10).extra['velocity'].shape == (10, 2)
    link_model = dataclasses.replace(params, model=dataclasses.replace(params.model,
                                                                         gear_ratio=1.0))
    assert_allclose(read_source(log, m, link_model).recording.u[at, 1], raw['thm'], rtol=0)
    assert 'velocity' not in read_source(log, mapping()).recording.extra


def test_placeholder_columns_and_their_errors(tmp_path):
    t = np.arange(50) * 0.01
    log = write_log(tmp_path / 'multi.csv', t, pos_1=t, pos_2=2 * t, motor_pos_1=t, mpos_2=t)
    inputs = {'q': {'column': 'pos_{joint}'}, 'theta_m': {'column': 'motor_pos_{joint}'}}
    m = {'fdi_mapping': {'time_column': 't', 'inputs': inputs}}
    rec = read_source(log, m, joint=1).recording
    assert_allclose(rec.signal('q'), t, atol=1e-15)
    with pytest.raises(SourceError, match=r"no column 'motor_pos_2' \(input theta_m; similar: "
                                          r"'motor_pos_1'"):
        read_source(log, m, joint=2)
    with pytest.raises(SourceError, match='give the joint'):
        read_source(log, m)
    with pytest.raises(SourceError, match='needs a mapping with a {joint} placeholder'):
        read_source(tmp_path / 'bag', None, joint=1)


@pytest.mark.parametrize('body, match', [
    ('t,q\n', 'no data rows after the header'),
    ('', 'empty CSV'),
    ('t,q\n0,1\n', 'one sample only: the sample rate cannot be estimated'),
    ('t,q\n0,1\n0.001,x\n', r"row 3, column 'q': not a number: 'x'"),
    ('t,q\n0,1\ninf,2\n', "row 3: time 't' is not finite"),
    ('t,q\n0,1\n1e-12,2\n2e-12,3\n', 'is the time unit right'),
    ('t,q,q\n0,1,1\n0.001,2,2\n', "column 'q' appears 2 times in the header"),
    ('t,q\n0,1\n0.001\n', 'row 3 has 1 cells, the header 2'),
    ('t,q\n0,1\0\n', 'not a text file'),
])
def test_bad_logs_are_named(tmp_path, body, match):
    log = tmp_path / 'bad.csv'
    log.write_text(body)
    m = {'fdi_mapping': {'time_column': 't', 'inputs': {'q': {'column': 'q'}}}}
    with pytest.raises(SourceError, match=match):
        read_source(log, m)


@pytest.mark.skipif(not (VORAUS / VORAUS_FILES[0]).exists(), reason='shared data not present')
@pytest.mark.parametrize('name', VORAUS_FILES)
def test_voraus_logs_every_joint(name):
    raw = np.genfromtxt(VORAUS / name, delimiter=',', names=True)
    params = load_fdi_params()
    for joint in range(1, 7):
        data = read_source(VORAUS / name, CONFIG / 'mapping_voraus_ad.yaml', params,
                           joint=joint)
        rec = data.recording
        assert rec.n == raw.size and no_events(rec) and data.timing.missing == 0
        assert_allclose(data.timing.period_s, 0.01007, rtol=2e-3)      # not exactly 10 ms
        assert rec.groups == ('link_encoder', 'motor_encoder', 'joint_torque', 'i_q')
        assert_array_equal(rec.signal('q'), raw[f'joint_position_{joint}'])
        assert_allclose(rec.signal('theta_m'),
                        params.model.gear_ratio * raw[f'motor_position_{joint}'], rtol=1e-15)
        assert_allclose(rec.signal('tau_j'), (raw[f'torque_sensor_a_{joint}']
                                              + raw[f'torque_sensor_b_{joint}']) / 2,
                        rtol=1e-15)
        assert_array_equal(rec.extra['velocity'][:, 0], raw[f'joint_velocity_{joint}'])
