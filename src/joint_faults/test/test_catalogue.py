"""Fault specs, time profiles and schedules: validation, profiles, conflicts, files."""
from __future__ import annotations

import math
import random

import pytest

from joint_faults.catalogue import (
    DEFAULT_LIMITS, KINDS, FaultError, check_limits, limits_from_params, make_spec,
)
from joint_faults.schedule import Schedule, intervals, level, value


def spec(**kw):
    kw.setdefault('kind', 'sensor_offset')
    kw.setdefault('target', 'q')
    return make_spec(kw, default_id='f1')


def test_every_kind_builds_with_its_defaults():
    for name, kind in KINDS.items():
        s = make_spec({'kind': name, 'target': kind.targets[0]}, default_id='x')
        assert s.magnitude == kind.default
        lo, hi = kind.magnitude_range(s.target)
        assert (lo <= s.magnitude <= hi) or name == 'sensor_noise'
        assert kind.text and kind.thesis and kind.acts_in in ('sensors', 'plant', 'comm')


def test_abrupt_drift_intermittent_levels():
    a = spec(magnitude=0.1, start_s=1.0, duration_s=2.0)
    assert [level(a, t) for t in (0.99, 1.0, 2.99, 3.0)] == [0.0, 1.0, 1.0, 0.0]
    d = spec(magnitude=0.1, start_s=1.0, profile='drift', rate=0.05)
    assert value(d, 1.0) == 0.0 and value(d, 2.0) == pytest.approx(0.05)
    assert value(d, 3.0) == pytest.approx(0.1) and value(d, 100.0) == pytest.approx(0.1)
    g = make_spec({'kind': 'sensor_gain', 'target': 'q', 'magnitude': 3.0, 'profile': 'drift',
                   'rate': 1.0, 'start_s': 0.0}, default_id='g')
    assert value(g, 1.0) == pytest.approx(2.0)      # from the healthy gain 1 towards 3
    i = spec(start_s=0.5, duration_s=1.0, profile='intermittent', on_s=0.1, off_s=0.2, seed=1)
    on = [(a, b) for a, b in intervals(i, 10.0)]
    assert on[0] == (0.5, pytest.approx(0.6)) and on[1][0] == pytest.approx(0.8)
    assert all(b <= 1.5 for _, b in on)
    assert level(i, 0.55) == 1.0 and level(i, 0.7) == 0.0


def test_intermittent_jitter_is_seeded():
    a = spec(start_s=0.0, duration_s=5.0, profile='intermittent', on_s=0.1, off_s=0.1,
             jitter=0.5, seed=7)
    b = spec(start_s=0.0, duration_s=5.0, profile='intermittent', on_s=0.1, off_s=0.1,
             jitter=0.5, seed=8)
    assert intervals(a, 5.0) == intervals(a, 5.0) != intervals(b, 5.0)


@pytest.mark.parametrize('fields,field', [
    ({'kind': 'no_such'}, 'kind'),
    ({'target': 'elbow'}, 'target'),
    ({'magnitude': math.nan}, 'magnitude'),
    ({'magnitude': math.inf}, 'magnitude'),
    ({'magnitude': 'abc'}, 'magnitude'),
    ({'magnitude': 100.0}, 'magnitude'),            # 100 rad offset on q: no physical sense
    ({'start_s': -1.0}, 'start_s'),
    ({'duration_s': -0.5}, 'duration_s'),
    ({'duration_s': 0.0}, 'duration_s'),
    ({'profile': 'sawtooth'}, 'profile'),
    ({'profile': 'drift'}, 'rate'),
    ({'profile': 'drift', 'rate': -1.0}, 'rate'),
    ({'rate': 1.0}, 'rate'),
    ({'profile': 'intermittent', 'on_s': 0.1}, 'off_s'),
    ({'on_s': 0.1}, 'on_s'),
    ({'aux': {'bit': 3}}, 'aux.bit'),
    ({'colour': 'red'}, 'colour'),
    ({'id': 'has space'}, 'id'),
])
def test_invalid_fields_name_the_field(fields, field):
    with pytest.raises(FaultError) as e:
        spec(**fields)
    assert e.value.field == field and e.value.reason


def test_drift_refused_for_faults_without_size():
    with pytest.raises(FaultError, match='no size'):
        make_spec({'kind': 'gear_break', 'profile': 'drift', 'rate': 1.0}, default_id='g')


def test_limits_from_run_parameters():
    lim = limits_from_params({'sensors': {'current': {'bits': 10}, 'torque': {
        'analog': {'bits': 16}}, 'bus_voltage': {'bits': 12}}, 'controller': {'rate_hz': 500}})
    assert lim['adc_bits']['i1'] == 10 and lim['period_s'] == 0.002
    bad = make_spec({'kind': 'adc_bit_stuck', 'target': 'i1', 'aux': {'bit': 12}},
                    default_id='b')
    with pytest.raises(FaultError, match='12 bits') as e:
        check_limits(bad, DEFAULT_LIMITS)
    assert e.value.field == 'aux.bit'
    with pytest.raises(FaultError) as e:
        check_limits(make_spec({'kind': 'msg_delay', 'target': 'joint_torque',
                                'magnitude': 1e-4}, default_id='d'), DEFAULT_LIMITS)
    assert e.value.field == 'magnitude'


def test_schedule_conflicts_and_ids():
    s = Schedule().add(spec(start_s=0.0, duration_s=1.0))
    with pytest.raises(FaultError, match='overlaps') as e:
        s.add(make_spec({'kind': 'sensor_gain', 'target': 'q', 'start_s': 0.5}, default_id='g'))
    assert e.value.field == 'start_s'
    s = s.add(make_spec({'kind': 'sensor_gain', 'target': 'q', 'start_s': 1.0}, default_id='g'))
    s = s.add(make_spec({'kind': 'sensor_gain', 'target': 'tau_j'}, default_id='h'))
    with pytest.raises(FaultError, match='already'):
        s.add(spec(id='g', target='i1'))
    # inverter shutdown occupies every switch
    inv = Schedule().add(make_spec({'kind': 'switch_open', 'target': 's3'}, default_id='a'))
    with pytest.raises(FaultError, match='switch.s3'):
        inv.add(make_spec({'kind': 'inverter_shutdown'}, default_id='b'))
    inv.add(make_spec({'kind': 'balanced_closed', 'target': 'even'}, default_id='c'))
    with pytest.raises(FaultError):
        inv.add(make_spec({'kind': 'balanced_short', 'target': 'odd'}, default_id='c'))
    assert s.revision == 3 and s.remove('g').ids() == ['f1', 'h'] and s.cleared().faults == ()


def test_yaml_round_trip_and_file_errors(tmp_path):
    s = Schedule.from_dict({'faults': [
        {'kind': 'sensor_offset', 'target': 'q', 'magnitude': 0.02, 'start_s': 0.5,
         'duration_s': 1.0},
        {'kind': 'sensor_zero', 'target': 'i1', 'profile': 'intermittent', 'on_s': 0.05,
         'off_s': 0.1, 'seed': 3},
        {'kind': 'adc_bit_stuck', 'target': 'tau_j', 'aux': {'bit': 4, 'level': 0}}]})
    again = Schedule.from_yaml(s.to_yaml())
    assert again.faults == s.faults and again.ids() == ['sensor_offset_1', 'sensor_zero_1',
                                                        'adc_bit_stuck_1']
    bad = tmp_path / 'bad.yaml'
    bad.write_text('faults:\n  - {kind: sensor_offset, target: q, magnitude: .nan}\n')
    with pytest.raises(FaultError) as e:
        Schedule.load(bad)
    assert e.value.field == 'faults[0].magnitude'
    with pytest.raises(FaultError, match='cannot read'):
        Schedule.load(tmp_path / 'missing.yaml')
    (tmp_path / 'x.yaml').write_text('faults: [1, 2')
    with pytest.raises(FaultError, match='YAML'):
        Schedule.load(tmp_path / 'x.yaml')


def random_invalid(rng: random.Random) -> dict:
    """A fault request with exactly one invalid field (of many kinds of invalid)."""
    name = rng.choice(list(KINDS))
    kind = KINDS[name]
    d = {'kind': name, 'target': rng.choice(kind.targets), 'start_s': rng.uniform(0, 5)}
    how = rng.randrange(12)
    if how == 0:
        d['kind'] = rng.choice(['', 'offset', name.upper(), name + '_x', 42, None])
    elif how == 1:
        d['target'] = rng.choice(['', 'elbow', 's7', 'abc', 3, None, 'Q'])
    elif how == 2:
        d['magnitude'] = rng.choice([math.nan, math.inf, -math.inf, 'big', [], True])
    elif how == 3:
        lo, hi = kind.magnitude_range(d['target'])
        if name == 'sensor_noise':
            lo = 0.0
        d['magnitude'] = rng.choice([lo - 1.0 - abs(lo), hi + 1.0 + abs(hi)])
    elif how == 4:
        d['start_s'] = rng.choice([-1e-3, -5.0, math.nan, math.inf, 'now'])
    elif how == 5:
        d['duration_s'] = rng.choice([-1e-3, -3.0, 0.0, math.nan, 'long'])
    elif how == 6:
        d['profile'] = rng.choice(['ramp', '', 'ABRUPT', 7])
    elif how == 7:
        d.update(profile='drift', rate=rng.choice([0.0, -1.0, math.nan, None]))
        if not kind.sized:
            d['rate'] = 1.0
    elif how == 8:
        d.update(profile='intermittent', on_s=rng.choice([0.0, -1.0, math.nan, 1e5]),
                 off_s=0.1)
    elif how == 9:
        d['aux'] = {rng.choice(['bitz', 'gain2', 'x']): 1.0}
    elif how == 10:
        d[rng.choice(['colour', 'magnitud', 'Start_s', 'target2'])] = 1
    else:
        d['id'] = rng.choice(['', 'a b', 'x' * 65, 'ü', 5])
    return d


def test_thousand_random_invalid_specs_all_refused():
    rng = random.Random(1234)
    sched = Schedule().add(spec(start_s=0.0, duration_s=1.0))
    for _ in range(1500):
        d = random_invalid(rng)
        with pytest.raises(FaultError) as e:
            sched.add(make_spec(d, default_id='z'))
        assert e.value.field and e.value.reason
    assert sched.ids() == ['f1']
