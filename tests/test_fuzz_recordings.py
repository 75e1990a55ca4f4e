"""Fuzz of recordings and mappings: every tool either runs or exits 2, never crashes.

Generated CSV logs of joint-like signals (a flexible joint: link angle, motor angle through the
gear and the spring's deflection, joint torque, q-axis current) at 50 Hz .. 5 kHz, with what
real loggers do -- a clock a fraction of a percent off, stamp jitter, late (burst) stamps,
gaps, NaN cells -- and what users get wrong: missing columns, wrong units, link-side motor
angles, bad mappings.  Each case runs ``replay``, ``compare``, ``identify`` and
``fdi_commission`` (then ``replay --commissioning`` on what it wrote) through their
``main(argv)`` (in process); each must return 0, or 2 with a message on stderr that names the
file, column or parameter -- never raise.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
import traceback

import numpy as np
import pytest
import yaml

from joint_fdi.offline import commission_cli, compare, model_identification, replay

GEAR, STIFFNESS, KT = 160.0, 30200.0, 0.21555


@dataclass
class Case:
    """One generated log and mapping, and what a refusal must name."""

    rate_hz: float
    duration_s: float = 1.0
    clock: float = 1.0                 # logger period / nominal
    jitter: float = 0.0                # symmetric stamp jitter (periods, +-)
    bursts: bool = False               # late stamps, caught up at 0.3 periods a sample
    gaps: bool = False                 # a block of rows and single rows missing
    nan_cells: bool = False
    link_side: bool = False            # theta_m logged at the link side
    angle_unit: str = 'rad'            # unit the angles are written in
    time_unit: str = 's'               # unit the time column is written in
    t_offset_s: float = 0.0            # the logger's clock at the first sample
    body: dict = field(default_factory=dict)       # mapping changes (None value: delete)
    inputs: dict = field(default_factory=dict)     # input entry changes
    drop_columns: tuple = ()
    joint_arg: bool = False            # pass --joint 1 (the mapping has {joint} or not)
    names: tuple = ()                  # a refusal must name one of these


CASES = {
    'clean_1khz': Case(1000.0),
    'clean_50hz': Case(50.0, duration_s=4.0),
    'clock_100hz': Case(100.0, duration_s=3.0, clock=1.0067),
    'jitter_250hz': Case(250.0, duration_s=2.0, jitter=0.25),
    'bursts_1khz': Case(1000.0, bursts=True),
    'gaps_2khz': Case(2000.0, gaps=True, jitter=0.1),
    'nan_5khz': Case(5000.0, duration_s=0.6, nan_cells=True),
    'everything_1khz': Case(1000.0, clock=0.997, bursts=True, gaps=True, nan_cells=True),
    'link_side_100hz': Case(100.0, duration_s=3.0, link_side=True, clock=1.0067),
    'degrees_as_radians': Case(500.0, angle_unit='deg'),
    'negative_times': Case(200.0, t_offset_s=-30.0),
    'epoch_times': Case(100.0, duration_s=2.0, t_offset_s=1.7e9, jitter=0.2),
    'time_ms_read_as_s': Case(50.0, duration_s=2.0, time_unit='ms',
                              names=("is the recording's time unit right",)),
    'time_ms_declared': Case(1000.0, time_unit='ms', body={'time_unit': 'ms'}),
    'time_s_declared_us': Case(5000.0, duration_s=0.4, body={'time_unit': 'us'},
                               names=('sample period', 'time unit')),
    'missing_column': Case(1000.0, drop_columns=('iq',), names=("'iq'",)),
    'missing_time_column': Case(1000.0, body={'time_column': 'stamp'}, names=("'stamp'",)),
    'unknown_unit': Case(1000.0, inputs={'i_q': {'column': 'iq', 'unit': 'furlong'}},
                         names=("'furlong'", "'i_q'")),
    'wrong_quantity_unit': Case(1000.0, inputs={'q': {'column': 'q', 'unit': 'A'}},
                                names=("'q'",)),
    'unknown_key': Case(1000.0, body={'sampling': 3}, names=('fdi_mapping.sampling',)),
    'bad_reduce': Case(1000.0, inputs={'tau_j': {'column': ['ta', 'tb'], 'reduce': 'max'}},
                       names=('reduce', "'tau_j'")),
    'reduce_missing_column': Case(1000.0, inputs={'tau_j': {'column': ['ta', 'tc']}},
                                  names=("'tc'",)),
    'placeholder_without_joint': Case(1000.0, inputs={'q': {'column': 'q_{joint}'}},
                                      names=('--joint', '{joint}')),
    'joint_without_placeholder': Case(1000.0, joint_arg=True, names=('--joint', '{joint}')),
    'placeholder_wrong_joint': Case(1000.0, inputs={'q': {'column': 'q{joint}'}},
                                    joint_arg=True, names=("'q1'",)),
    'bad_side': Case(1000.0, body={'motor_angle_side': 'gear'}, names=('motor_angle_side',)),
    'both_time_keys': Case(1000.0, body={'sample_rate_hz': 1000.0}, names=('sample_rate_hz',)),
    'rate_declared': Case(1000.0, body={'time_column': None, 'sample_rate_hz': 1000.0}),
    'wrong_delimiter': Case(1000.0, body={'delimiter': ';'},
                            names=("is the delimiter ','",)),
    'partial_group': Case(1000.0, inputs={'i1': {'column': 'iq'}}, names=('line_currents',)),
    'not_a_mapping': Case(1000.0, body={'inputs': None}, names=('fdi_mapping.inputs',)),
}


def signals(t: np.ndarray, rng: np.random.Generator) -> dict:
    """Joint-like signals (SI) at the true sample times ``t``."""
    q = 0.4 * np.sin(2 * np.pi * 0.7 * t) + 0.1 * np.sin(2 * np.pi * 2.3 * t + 1.0)
    tau = 30.0 * np.sin(2 * np.pi * 0.7 * t + 0.3) + rng.normal(0.0, 0.05, t.size)
    theta_m = GEAR * (q + tau / STIFFNESS)
    i_q = (tau / GEAR + 0.02 * np.sign(np.gradient(theta_m))) / KT
    return {'q': q, 'thm': theta_m, 'ta': tau + 0.1, 'tb': tau - 0.1, 'iq': i_q}


def stamps(case: Case, n: int, rng: np.random.Generator) -> np.ndarray:
    """The logger's stamps (s) of the ``n`` samples."""
    p = case.clock / case.rate_hz
    t = np.arange(n) * p + rng.uniform(-case.jitter, case.jitter, n) * p
    if case.bursts:
        late = 0.0
        for j in range(n):
            if late <= 0.0 and rng.random() < 0.03:
                late = rng.uniform(2.0, 7.8) * p
            t[j] += late
            late = max(0.0, late - 0.3 * p)
    return t


def write_case(case: Case, folder: Path, seed: int) -> tuple[Path, Path]:
    """The CSV log and the mapping YAML of ``case``."""
    rng = np.random.default_rng(seed)
    n = max(3, int(round(case.duration_s * case.rate_hz)))
    t_true = np.arange(n) / case.rate_hz
    sig = signals(t_true, rng)
    if case.link_side:
        sig['thm'] = sig['thm'] / GEAR
    for name in ('q', 'thm'):
        sig[name] = sig[name] * (180.0 / math.pi if case.angle_unit == 'deg' else 1.0)
    t = (case.t_offset_s + stamps(case, n, rng)) * (1000.0 if case.time_unit == 'ms' else 1.0)
    keep = np.ones(n, dtype=bool)
    if case.gaps:
        keep[n // 3:n // 3 + n // 20] = False
        keep[rng.choice(n - 2, n // 50, replace=False) + 1] = False
    cols = {'t': t, **sig}
    if case.nan_cells:
        for name in ('q', 'ta', 'iq'):
            cols[name] = cols[name].copy()
            cols[name][rng.choice(n, max(1, n // 40), replace=False)] = np.nan
    for name in case.drop_columns:
        del cols[name]
    log = folder / 'log.csv'
    np.savetxt(log, np.column_stack([v[keep] for v in cols.values()]), delimiter=',',
               fmt='%.15g', header=','.join(cols), comments='')
    inputs = {'q': {'column': 'q'}, 'theta_m': {'column': 'thm'},
              'tau_j': {'column': ['ta', 'tb'], 'reduce': 'mean', 'unit': 'N m'},
              'i_q': {'column': 'iq', 'unit': 'A'}}
    inputs.update(case.inputs)
    body = {'description': 'fuzz', 'time_column': 't', 'inputs': inputs}
    if case.link_side:
        body['motor_angle_side'] = 'link'
    for key, value in case.body.items():
        if value is None:
            del body[key]
        else:
            body[key] = value
    mapping = folder / 'mapping.yaml'
    mapping.write_text(yaml.safe_dump({'fdi_mapping': body}, sort_keys=False))
    return log, mapping


def run_main(tool, argv: list[str], capsys) -> tuple[int, str]:
    """``tool.main(argv)``: its exit code and stderr; an exception fails the test."""
    try:
        code = tool.main(argv)
    except SystemExit as exc:          # argparse
        code = exc.code
    except Exception:                  # the point of the test: nothing may escape
        pytest.fail(f'{tool.__name__}.main({argv}) raised:\n{traceback.format_exc()}')
    return code, capsys.readouterr().err


def check(code: int, err: str, case: Case, log: Path, mapping: Path, tool: str) -> None:
    assert code in (0, 2), (tool, code, err)
    assert 'Traceback' not in err
    if code == 2:
        named = (str(log), str(mapping), log.name, mapping.name) + case.names
        assert err.strip() and any(s in err for s in named), (tool, err)
    if case.names:
        assert code == 2 and any(s in err for s in case.names), (tool, code, err)


@pytest.mark.parametrize('name', list(CASES))
def test_replay_and_compare_run_or_refuse_by_name(name, tmp_path, capsys):
    case = CASES[name]
    log, mapping = write_case(case, tmp_path, seed=sum(map(ord, name)))
    extra = ['--joint', '1'] if case.joint_arg else []
    code, err = run_main(replay, [str(log), '--mapping', str(mapping), '--out',
                                  str(tmp_path / 'out'), '--no-plots', *extra], capsys)
    check(code, err, case, log, mapping, 'replay')
    if code == 0:
        doc = yaml.safe_load((tmp_path / 'out' / 'summary.yaml').read_text())['fdi_replay']
        assert doc['complete'] and doc['samples'] > 0
    code, err = run_main(compare, [str(log), str(log), '--mapping-sim', str(mapping),
                                   '--mapping-proto', str(mapping), '--out',
                                   str(tmp_path / 'cmp'), '--no-plots', *extra], capsys)
    check(code, err, case, log, mapping, 'compare')
    if code == 0:
        doc = yaml.safe_load((tmp_path / 'cmp' / 'comparison.yaml').read_text())
        assert all(s['nrms'] < 1e-6 for s in doc['signals'].values())     # self-comparison
    commission_and_identify(case, log, mapping, tmp_path, extra, capsys)


def commission_and_identify(case: Case, log: Path, mapping: Path, tmp_path: Path,
                            extra: list[str], capsys) -> None:
    """``identify`` and ``fdi_commission`` on the log, then ``replay --commissioning``."""
    code, err = run_main(model_identification, [str(log), '--mapping', str(mapping), '--out',
                                                str(tmp_path / 'id.yaml'), *extra], capsys)
    check(code, err, case, log, mapping, 'identify')
    comm = tmp_path / 'comm'
    code, err = run_main(commission_cli, [str(log), '--mapping', str(mapping), '--out',
                                          str(comm), '--no-plots', *extra], capsys)
    check(code, err, case, log, mapping, 'fdi_commission')
    if code == 0:
        code, err = run_main(replay, [str(log), '--mapping', str(mapping), '--commissioning',
                                      str(comm), '--out', str(tmp_path / 'out_comm'),
                                      '--no-plots', *extra], capsys)
        check(code, err, case, log, mapping, 'replay --commissioning')


def random_case(seed: int) -> Case:
    """A seeded mix of rate, clock and logger faults that must run (no refusal expected)."""
    rng = np.random.default_rng(seed)
    rate = float(np.exp(rng.uniform(math.log(50.0), math.log(5000.0))))
    return Case(rate, duration_s=float(np.clip(300.0 / rate, 0.4, 4.0)),
                clock=float(rng.uniform(0.99, 1.01)), jitter=float(rng.choice([0.0, 0.2])),
                bursts=bool(rng.random() < 0.4), gaps=bool(rng.random() < 0.5),
                nan_cells=bool(rng.random() < 0.5), link_side=bool(rng.random() < 0.5),
                angle_unit=str(rng.choice(['rad', 'deg'])))


@pytest.mark.parametrize('seed', range(10))
def test_random_loggers_run(seed, tmp_path, capsys):
    case = random_case(seed)
    log, mapping = write_case(case, tmp_path, seed)
    code, err = run_main(replay, [str(log), '--mapping', str(mapping), '--out',
                                  str(tmp_path / 'out'), '--no-plots'], capsys)
    check(code, err, case, log, mapping, 'replay')
    assert code == 0, err
    code, err = run_main(compare, [str(log), str(log), '--mapping-sim', str(mapping),
                                   '--mapping-proto', str(mapping), '--out',
                                   str(tmp_path / 'cmp'), '--no-plots'], capsys)
    check(code, err, case, log, mapping, 'compare')
    assert code == 0, err
    commission_and_identify(case, log, mapping, tmp_path, [], capsys)


@pytest.mark.parametrize('what', ['binary_log', 'log_is_a_folder', 'mapping_not_yaml',
                                  'mapping_a_list', 'mapping_empty', 'mapping_missing',
                                  'header_only', 'latin1_log'])
def test_garbage_files_are_refused_by_name(what, tmp_path, capsys):
    log, mapping = write_case(Case(1000.0, duration_s=0.2), tmp_path, 0)
    if what == 'binary_log':
        log.write_bytes(bytes(range(256)) * 4)
    elif what == 'log_is_a_folder':
        log.unlink()
        log.mkdir()
    elif what == 'mapping_not_yaml':
        mapping.write_text('fdi_mapping: [unclosed\n')
    elif what == 'mapping_a_list':
        mapping.write_text('- 1\n- 2\n')
    elif what == 'mapping_empty':
        mapping.write_text('')
    elif what == 'mapping_missing':
        mapping.unlink()
    elif what == 'header_only':
        log.write_text(log.read_text().splitlines()[0] + '\n')
    elif what == 'latin1_log':
        log.write_bytes('t,q\xe9\n0,1\n'.encode('latin-1'))
    for tool, argv in ((replay, [str(log), '--mapping', str(mapping), '--out',
                                 str(tmp_path / 'out'), '--no-plots']),
                       (compare, [str(log), str(log), '--mapping-sim', str(mapping),
                                  '--mapping-proto', str(mapping), '--out',
                                  str(tmp_path / 'cmp'), '--no-plots']),
                       (model_identification, [str(log), '--mapping', str(mapping), '--out',
                                               str(tmp_path / 'id.yaml')]),
                       (commission_cli, [str(log), '--mapping', str(mapping), '--out',
                                         str(tmp_path / 'comm'), '--no-plots'])):
        code, err = run_main(tool, argv, capsys)
        assert code == 2 and 'Traceback' not in err, (tool.__name__, code, err)
        assert log.name in err or mapping.name in err, (tool.__name__, err)
