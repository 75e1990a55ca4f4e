"""Campaign scenarios and the grid: round trip, stable ids, validation, levels, presets."""
from __future__ import annotations

import json
import math

import pytest

from joint_faults.catalogue import KINDS
from joint_faults.schedule import Schedule
from joint_fdi.evaluation.campaign.scenarios import (
    FAULT_FREE_SEED0, CampaignError, Scenario, campaign_grid, preset_grid, scaled_magnitude,
)
from joint_fdi.evaluation.fault_cases import PROTOTYPE_ROWS, catalogue_cases

OFFSET_Q = {'id': 'campaign', 'kind': 'sensor_offset', 'target': 'q', 'magnitude': 0.02}


# ----------------------------------------------------------------------------- scenarios
def test_scenario_round_trip_and_stable_id() -> None:
    sc = Scenario(dict(OFFSET_Q), 1.5, 'thesis', 3, 5.0, 3.0, 'full')
    assert sc.fault['start_s'] == 1.5          # the onset becomes the fault's start
    assert sc.id.startswith('sensor_offset-q-')
    back = Scenario.from_yaml(sc.to_yaml())
    assert back == sc and back.id == sc.id
    assert Scenario.from_dict(json.loads(json.dumps(sc.to_dict()))) == sc
    # the same content written differently is the same scenario
    same = Scenario(dict(OFFSET_Q, magnitude=0.02, start_s=1.5), 1.5, 'thesis', 3, 5, 3, 'full')
    assert same.id == sc.id
    # any change of content changes the id
    others = [Scenario(dict(OFFSET_Q), 1.5, 'thesis', 4, 5.0, 3.0, 'full'),
              Scenario(dict(OFFSET_Q), 1.0, 'thesis', 3, 5.0, 3.0, 'full'),
              Scenario(dict(OFFSET_Q, magnitude=0.04), 1.5, 'thesis', 3, 5.0, 3.0, 'full'),
              Scenario(dict(OFFSET_Q), 1.5, 'prototype', 3, 5.0, 3.0, 'full'),
              Scenario(dict(OFFSET_Q), 1.5, 'thesis', 3, 0.0, 3.0, 'full'),
              Scenario(dict(OFFSET_Q), 1.5, 'thesis', 3, 5.0, 4.0, 'full'),
              Scenario(dict(OFFSET_Q), 1.5, 'thesis', 3, 5.0, 3.0, 'prototype')]
    assert len({o.id for o in others} | {sc.id}) == len(others) + 1
    free = Scenario(None, None, 'prototype', 7, 0.0, 8.0)
    assert free.id.startswith('fault_free-')
    assert Scenario.from_yaml(free.to_yaml()) == free
    assert free.schedule_dict() == {'faults': []}
    # the caller's dict is copied, not aliased
    d = dict(OFFSET_Q)
    sc2 = Scenario(d, 1.5)
    d['magnitude'] = 9.0
    assert sc2.fault['magnitude'] == 0.02


@pytest.mark.parametrize('kwargs, match', [
    ({'trajectory': 'circle'}, 'unknown trajectory'),
    ({'variant': 'half'}, 'unknown variant'),
    ({'seed': -1}, 'seed'),
    ({'seed': True}, 'seed'),
    ({'seed': 1.5}, 'seed'),
    ({'duration_s': 0.0}, 'duration_s'),
    ({'duration_s': math.nan}, 'duration_s'),
    ({'load_nm': 'heavy'}, 'load_nm'),
    ({'onset_s': 3.0}, 'onset_s must be in'),
    ({'onset_s': -0.1}, 'onset_s must be in'),
    ({'onset_s': None}, 'needs onset_s'),
    ({'fault': {'target': 'q'}}, 'needs a kind'),
    ({'fault': ['sensor_offset']}, 'mapping'),
    ({'fault': dict(OFFSET_Q, start_s=1.0)}, 'differs from onset_s'),
    ({'fault': None}, 'fault-free scenario has no onset_s'),
    ({'id': 'sensor_offset-q-000000000000'}, 'does not match its content'),
])
def test_scenario_validation(kwargs, match) -> None:
    args = {'fault': dict(OFFSET_Q), 'onset_s': 1.5, 'trajectory': 'thesis', 'seed': 0,
            'load_nm': 0.0, 'duration_s': 3.0, 'variant': 'full'}
    args.update(kwargs)
    with pytest.raises(CampaignError, match=match):
        Scenario(**args)


def test_scenario_from_dict_rejects_unknown_and_missing_fields() -> None:
    good = Scenario(dict(OFFSET_Q), 1.5).to_dict()
    with pytest.raises(CampaignError, match="unknown scenario field 'colour'"):
        Scenario.from_dict(dict(good, colour='red'))
    with pytest.raises(CampaignError, match="'onset_s' missing"):
        Scenario.from_dict({k: v for k, v in good.items() if k != 'onset_s'})
    with pytest.raises(CampaignError, match='not valid YAML'):
        Scenario.from_yaml('fault: [unclosed')
    with pytest.raises(CampaignError, match='must be a mapping'):
        Scenario.from_yaml('- 1\n- 2\n')


# ----------------------------------------------------------------------------- the grid
def test_scaled_magnitude_levels() -> None:
    assert scaled_magnitude('sensor_offset', 'q', 0.02, 2.0) == pytest.approx(0.04)
    assert scaled_magnitude('sensor_gain', 'q', 1.5, 0.5) == pytest.approx(1.25)  # 1 + 0.5 * 0.5
    assert scaled_magnitude('sensor_gain', 'q', 1.5, 2.0) == pytest.approx(2.0)
    assert scaled_magnitude('side_current', 'a', 5.0, 2.0) == pytest.approx(2.5)  # lower leak R
    assert scaled_magnitude('winding_short', 'ab', 0.5, 2.0) == pytest.approx(0.9)  # clipped
    assert scaled_magnitude('msg_drop', 'link_encoder', 0.5, 2.0) == pytest.approx(1.0)


def test_default_grid_covers_catalogue_levels_onsets_and_fault_free_time() -> None:
    grid = campaign_grid()
    faulty = [s for s in grid if s.fault is not None]
    free = [s for s in grid if s.fault is None]
    assert {s.fault['kind'] for s in faulty} == set(KINDS)
    cases = catalogue_cases()
    assert {(s.fault['kind'], s.fault['target']) for s in faulty} == \
        {(c.kind, c.target) for c in cases}
    # 3 onsets x 2 trajectories x 1 seed x 2 loads per fault, 3 levels per sized case
    # (fewer where clipping makes two levels equal)
    points = 3 * 2 * 1 * 2
    sized = sum(c.magnitude is not None for c in cases)
    assert len(faulty) <= points * (3 * sized + (len(cases) - sized))
    assert len(faulty) >= points * (3 * sized + (len(cases) - sized)) - points * 2
    offs = {s.fault['magnitude'] for s in faulty
            if s.fault['kind'] == 'sensor_offset' and s.fault['target'] == 'q'}
    assert sorted(offs) == pytest.approx([0.01, 0.02, 0.04])
    assert {s.onset_s for s in faulty} == {1.0, 1.5, 2.0}
    assert sum(s.duration_s for s in free) >= 30 * 60
    assert {(s.trajectory, s.load_nm) for s in free} == \
        {(t, ld) for t in ('thesis', 'prototype') for ld in (0.0, 5.0)}
    # ceil(30 min / 8 s / 4 trajectory-load pairs) = 57 runs per pair, each with its own seed
    # from FAULT_FREE_SEED0 on (not the calibration seeds)
    assert len(free) == 4 * 57
    assert {s.seed for s in free} == set(range(FAULT_FREE_SEED0, FAULT_FREE_SEED0 + 57))
    assert len({s.id for s in grid}) == len(grid)
    # every fault the grid makes is one the schedule accepts
    for s in faulty:
        Schedule.from_dict(s.schedule_dict())


@pytest.mark.parametrize('kwargs, match', [
    ({'kinds': ['sensor_teleport']}, "kind 'sensor_teleport'"),
    ({'targets': ['elbow']}, "target 'elbow'"),
    ({'kinds': []}, 'no kind given'),
    ({'levels': (0.0,)}, 'levels must be > 0'),
    ({'onsets_s': ()}, 'no onsets'),
    ({'onsets_s': (3.5,)}, 'onset_s must be in'),
    ({'trajectories': ('circle',)}, 'unknown trajectory'),
    ({'fault_free_minutes': -1.0}, 'fault_free_minutes'),
    ({'kinds': ['sensor_offset'], 'targets': ['link_encoder']}, "target 'link_encoder'"),
])
def test_grid_rejects_bad_options(kwargs, match) -> None:
    with pytest.raises(CampaignError, match=match):
        campaign_grid(**kwargs)


# ----------------------------------------------------------------------------- prototype
def test_prototype_preset_grid_is_thesis_table_6_2() -> None:
    grid = preset_grid('prototype', levels=(1.0,), onsets_s=(1.5,), seeds=(0,),
                       loads_nm=(0.0,), fault_free_minutes=0.0)
    assert len(grid) == len(PROTOTYPE_ROWS) == 16
    assert {(s.fault['kind'], s.fault['target']) for s in grid} == \
        {key for _, key, *_ in PROTOTYPE_ROWS}
    assert {(s.trajectory, s.variant) for s in grid} == {('prototype', 'prototype')}
    soft = [s for s in grid if s.software]
    assert len(soft) == 12 and all(s.schedule_dict() == {'faults': []} for s in soft)
    mags = {(s.fault['kind'], s.fault['target']): s.fault.get('magnitude') for s in grid}
    assert mags[('software_gain', 'i_q')] == 1.5 and mags[('software_offset', 'i_q')] == 0.5
    assert mags[('software_offset', 'theta_m')] == 0.3 and mags[('friction_gain', 'motor')] == 20
    for s in grid:
        if not s.software:
            Schedule.from_dict(s.schedule_dict())
    # the default preset grid: three levels of the sized faults, three onsets, two loads,
    # fault-free runs on the prototype trajectory and variant only
    full = preset_grid('prototype')
    faulty = [s for s in full if s.fault]
    assert len(faulty) == 3 * 2 * (9 * 3 + 7)
    assert {s.fault['magnitude'] for s in faulty if s.fault['kind'] == 'software_gain'} == \
        {1.25, 1.5, 2.0}
    free = [s for s in full if s.fault is None]
    assert {(s.trajectory, s.variant) for s in free} == {('prototype', 'prototype')}
    assert sum(s.duration_s for s in free) >= 30 * 60
    assert preset_grid('catalogue', levels=(1.0,), onsets_s=(1.5,), trajectories=('thesis',),
                       loads_nm=(0.0,), fault_free_minutes=0) == \
        campaign_grid(levels=(1.0,), onsets_s=(1.5,), trajectories=('thesis',),
                      loads_nm=(0.0,), fault_free_minutes=0)
    with pytest.raises(CampaignError, match='unknown preset'):
        preset_grid('everything')
    assert scaled_magnitude('software_gain', 'q', 1.5, 2.0) == pytest.approx(2.0)
    assert scaled_magnitude('software_offset', 'i_q', 0.5, 0.5) == pytest.approx(0.25)
    with pytest.raises(CampaignError, match='acts on one of'):
        Scenario({'kind': 'software_gain', 'target': 'i1', 'magnitude': 2.0}, 1.0)
