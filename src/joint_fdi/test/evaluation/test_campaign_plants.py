"""The campaign's mismatch axis: plant field, grid, spread runs recorded, report beside nominal."""
from __future__ import annotations

import json

import numpy as np
from numpy.testing import assert_array_equal
import pytest

from joint_fdi.core.signals import IN_TAU_J, IN_UDC
from joint_fdi.evaluation.campaign.cli import main
from joint_fdi.evaluation.campaign.records import load_record
from joint_fdi.evaluation.campaign.scenarios import (
    FAULT_FREE_SEED0, CampaignError, Scenario, campaign_grid,
)
from joint_fdi.evaluation.campaign.worker import run_scenario
from joint_fdi.evaluation.report.plant_axes import (
    false_alarm_factors, mismatch_section, mismatch_targets, plant_axis_rows, split_plants,
)
from joint_fdi.evaluation.simulated_runs import parse_plant, plant_params, simulate_plant
from joint_sim.params import load_params
from joint_sim.spread import draw_factors, load_envelope

OFFSET_Q = {'id': 'campaign', 'kind': 'sensor_offset', 'target': 'q', 'magnitude': 0.02}


# ----------------------------------------------------------------------------- scenarios
def test_nominal_scenarios_keep_their_ids_and_old_dicts_still_load() -> None:
    # ids written by the campaign before the plant axis existed
    sc = Scenario(dict(OFFSET_Q), 1.5, 'thesis', 3, 5.0, 3.0, 'full')
    assert sc.id == 'sensor_offset-q-50daf169bcac' and sc.plant == 'nominal'
    free = Scenario(None, None, 'prototype', 107, 5.0, 8.0, 'prototype')
    assert free.id == 'fault_free-78ee052bd8ce'
    old = {k: v for k, v in sc.to_dict().items() if k not in ('plant', 'fdi_model')}
    assert Scenario.from_dict(old) == sc
    assert Scenario(dict(OFFSET_Q), 1.5, 'thesis', 3, 5.0, 3.0, 'full', plant='nominal',
                    fdi_model='nominal').id == sc.id


def test_spread_plant_is_part_of_the_content() -> None:
    sc = Scenario(dict(OFFSET_Q), 1.5, plant='spread:7')
    assert sc.spread_seed == 7 and sc.id != Scenario(dict(OFFSET_Q), 1.5).id
    assert Scenario(dict(OFFSET_Q), 1.5, plant='spread:007') == sc      # canonical spelling
    assert Scenario(dict(OFFSET_Q), 1.5, plant='spread:8').id != sc.id
    back = Scenario.from_yaml(sc.to_yaml())
    assert back == sc and back.plant == 'spread:7'
    assert Scenario.from_dict(json.loads(json.dumps(sc.to_dict()))).id == sc.id


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'plant': 'spread'}, "plant must be 'nominal' or 'spread:<seed>'"),
    ({'plant': 'spread:-1'}, 'spread:<seed>'),
    ({'plant': 'spread:x'}, 'spread:<seed>'),
    ({'plant': 'spread:2147483648'}, 'spread:<seed>'),
    ({'plant': 'warm'}, 'spread:<seed>'),
    ({'plant': 3}, 'spread:<seed>'),
    ({'fdi_model': 'tuned'}, "unknown fdi_model 'tuned'"),
])
def test_bad_plant_and_fdi_model_are_refused(kwargs, match) -> None:
    with pytest.raises(CampaignError, match=match):
        Scenario(dict(OFFSET_Q), 1.5, **kwargs)


def test_parse_plant() -> None:
    assert parse_plant('nominal') is None and parse_plant('spread:0') == 0
    p = load_params()
    assert plant_params(p, 'nominal') == (p, {})
    plant, drawn = plant_params(p, 'spread:2')
    assert drawn == draw_factors(load_envelope(), 2) and plant != p


# ----------------------------------------------------------------------------- the grid
def _grid(**kw):
    return campaign_grid(kinds=['sensor_offset', 'friction_gain'], levels=(1.0,),
                         onsets_s=(1.0, 2.0), fault_free_minutes=2.0, **kw)


def test_grid_spread_axis_beside_the_unchanged_nominal_one() -> None:
    nominal = _grid()
    both = _grid(plants=('nominal', 'spread'), spread_seeds=range(5, 10))
    assert [s.id for s in both if s.plant == 'nominal'] == [s.id for s in nominal]
    spread = [s for s in both if s.plant != 'nominal']
    faulty = [s for s in spread if s.fault is not None]
    free = [s for s in spread if s.fault is None]
    assert len(faulty) == sum(s.fault is not None for s in nominal)
    assert {s.spread_seed for s in spread} <= set(range(5, 10))
    # fault-free minutes hold on each axis, on both trajectories and loads
    assert sum(s.duration_s for s in free) >= 2.0 * 60.0
    assert {(s.trajectory, s.load_nm) for s in free} == \
        {(t, ld) for t in ('thesis', 'prototype') for ld in (0.0, 5.0)}
    # the k-th fault-free run of an operating point runs on the k-th spread seed
    assert all(s.spread_seed == 5 + (s.seed - FAULT_FREE_SEED0) % 5 for s in free)
    # a fault scenario's spread seed does not depend on the other kinds in the grid
    alone = campaign_grid(kinds=['friction_gain'], levels=(1.0,), onsets_s=(1.0, 2.0),
                          fault_free_minutes=0.0, plants=('spread',), spread_seeds=range(5, 10))
    assert {s.id for s in alone} == {s.id for s in faulty if s.fault['kind'] == 'friction_gain'}
    assert len({s.id for s in both}) == len(both)


@pytest.mark.parametrize(('kwargs', 'match'), [
    ({'plants': ()}, 'no plants given'),
    ({'plants': ('warm',)}, "unknown plant axis 'warm'"),
    ({'plants': ('spread', 'spread')}, 'given twice'),
    ({'plants': ('spread',), 'spread_seeds': ()}, 'no spread seeds'),
    ({'plants': ('spread',), 'spread_seeds': (-1,)}, 'spread seeds must be integers'),
    ({'fdi_model': 'tuned'}, "unknown fdi_model 'tuned'"),
])
def test_grid_refuses_bad_plant_options(kwargs, match) -> None:
    with pytest.raises(CampaignError, match=match):
        _grid(**kwargs)


def test_cli_plant_options(capsys) -> None:
    base = ['--kinds', 'sensor_offset', '--targets', 'q', '--magnitudes', '1', '--onsets', '1',
            '--loads', '0', '--trajectories', 'thesis', '--fault-free-minutes', '0.25']
    assert main(base + ['--plants', 'nominal,spread', '--spread-seeds', '3-4', '--list']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    plants = [ln.rsplit('plant ', 1)[1] for ln in lines[:-1] if 'plant spread:' in ln]
    assert len(plants) == (len(lines) - 1) // 2 and set(plants) <= {'spread:3', 'spread:4'}
    assert main(['--kinds', 'none', '--loads', '0', '--trajectories', 'thesis',
                 '--fault-free-minutes', '0.25', '--plants', 'spread', '--list']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith('2 scenarios') and all('fault_free-' in ln for ln in lines[:-1])
    for extra, msg in ((['--plants', 'cold'], "unknown plant axis 'cold'"),
                       (['--plants', 'spread', '--spread-seeds', 'a'], "bad spread seed 'a'"),
                       (['--fdi-model', 'tuned'], 'tuned')):
        assert main(base + extra + ['--list']) == 2
        assert msg in capsys.readouterr().err


# ----------------------------------------------------------------------------- a spread run
def test_spread_run_simulates_the_drawn_plant_and_records_its_numbers(tmp_path) -> None:
    drawn = draw_factors(load_envelope(), 3)
    sc = Scenario(None, None, 'thesis', FAULT_FREE_SEED0, 0.0, 1.0, plant='spread:3')
    summary = run_scenario(sc, tmp_path)
    assert summary['status'] == 'ok', summary.get('error')
    assert summary['plant'] == 'spread:3' and summary['plant_factors'] == pytest.approx(drawn)
    rec = load_record(tmp_path / summary['record'])
    assert rec.scenario == sc and rec.plant_factors == pytest.approx(drawn)
    # the FDI saw the drawn plant: its bus voltage (noise 0.02 V), its joint torque
    assert np.mean(rec.u[:, IN_UDC]) == pytest.approx(drawn['bus_voltage_v'], abs=0.02)
    p = load_params(overrides={'sim.seed': FAULT_FREE_SEED0})
    res, _ = simulate_plant(p, 'spread:3', 1.0)
    assert_array_equal(rec.u[:, IN_TAU_J], res.measured['tau_j'].astype(np.float32))
    res, _ = simulate_plant(p, 'nominal', 1.0)
    assert not np.allclose(rec.u[:, IN_TAU_J], res.measured['tau_j'], atol=0.05)
    nominal = run_scenario(Scenario(None, None, 'thesis', FAULT_FREE_SEED0, 0.0, 1.0),
                           tmp_path)
    assert nominal['plant'] == 'nominal' and nominal['plant_factors'] == {}
    assert load_record(tmp_path / nominal['record']).plant_factors == {}


def test_spread_fault_run_is_compared_with_the_same_plant(tmp_path) -> None:
    sc = Scenario(dict(OFFSET_Q, magnitude=0.01), 0.5, 'thesis', 0, 0.0, 1.0, plant='spread:3')
    summary = run_scenario(sc, tmp_path)
    assert summary['status'] == 'ok', summary.get('error')
    sig = summary['observability']['signals']
    # the twin is the same drawn plant: only the faulty signal moved
    assert summary['observability']['strongest'] == 'q'
    assert sig['u_dc']['max_dev'] == 0.0 and sig['tau_j']['max_dev'] == 0.0


# ----------------------------------------------------------------------------- the report
def _free(plant: str, residuals=(), factors=None, minutes=8.0 / 60.0) -> dict:
    return {'id': f'{plant}-{len(residuals)}-{id(factors)}', 'status': 'ok',
            'scenario': {'fault': None, 'onset_s': None, 'duration_s': minutes * 60.0,
                         'plant': plant},
            'residuals': {r: {'class': '-'} for r in ('obs_i1', 'lim_u_dc')},
            'false_flags': {'count': 5 * len(residuals), 'residuals': list(residuals)},
            'plant_factors': factors or {}}


def test_report_shows_the_spread_axis_beside_nominal() -> None:
    warm = {'winding_resistance': 1.24, 'bus_voltage_v': 48.0, 'link_inertia': 1.0}
    cold = {'winding_resistance': 1.01, 'bus_voltage_v': 42.5, 'link_inertia': 1.0}
    runs = [_free('nominal'), _free('nominal'), _free('spread:1', ['obs_i1'], warm),
            _free('spread:2', ['lim_u_dc'], cold), _free('spread:3', [], cold)]
    nominal, spread = split_plants(runs)
    assert len(nominal) == 2 and len(spread) == 3
    rows = plant_axis_rows(runs)
    assert list(rows) == [('nominal', 'nominal', 'full'), ('spread', 'nominal', 'full')]
    assert rows[('nominal', 'nominal', 'full')]['free_alarm'] == 0
    assert rows[('spread', 'nominal', 'full')]['free_alarm'] == 2
    t = mismatch_targets(spread)
    assert t[0]['met'] is False and t[1]['met'] is None       # no fault runs: no data
    fa = {r['residual']: r for r in false_alarm_factors(spread)}
    assert fa['obs_i1']['runs'] == 1 and fa['obs_i1']['evaluated'] == 3
    assert fa['obs_i1']['ends'] == {} and fa['obs_i1']['plants'] == 1   # too few plants
    md = '\n'.join(mismatch_section(runs))
    assert '| spread | nominal | full | 2 of 3 |' in md
    assert '| nominal | nominal | full | 0 of 2 |' in md
    # a commissioned FDI and a second variant get rows of their own, the pair a total
    proto = dict(_free('spread:7', ['obs_i1'], cold))
    proto['scenario'] = dict(proto['scenario'], variant='prototype', fdi_model='commissioned')
    comm = dict(_free('spread:8', [], cold))
    comm['scenario'] = dict(comm['scenario'], fdi_model='commissioned')
    rows = plant_axis_rows(runs + [proto, comm])
    assert list(rows)[2:] == [('spread', 'commissioned', 'all'), ('spread', 'commissioned',
                                                                  'full'),
                              ('spread', 'commissioned', 'prototype')]
    assert rows[('spread', 'commissioned', 'all')]['free_alarm'] == 1
    assert rows[('spread', 'nominal', 'full')]['n_free'] == 3
    nominal_again, others = split_plants(runs + [dict(comm, scenario=dict(
        comm['scenario'], plant='nominal'))])
    assert len(nominal_again) == 2 and len(others) == 4     # a commissioned FDI is not nominal
    # three warm plants (and the same one twice): the drawn resistance is at its upper end
    hot = [_free(f'spread:{k}', ['obs_i1'], dict(warm, winding_resistance=w))
           for k, w in ((4, 1.24), (5, 1.2), (6, 1.22), (6, 1.22))]
    fa = {r['residual']: r for r in false_alarm_factors(spread + hot)}
    assert fa['obs_i1']['runs'] == 5 and fa['obs_i1']['plants'] == 4
    assert fa['obs_i1']['ends'] == {'winding_resistance': pytest.approx(0.9)}
    assert '`winding_resistance` 0.90' in '\n'.join(mismatch_section(runs + hot))
    assert mismatch_section(nominal) == []
    # enough clean minutes meet the target
    clean = [_free(f'spread:{k}', [], cold) for k in range(450)]
    assert mismatch_targets(clean)[0]['met'] is True


def test_report_figures_are_the_nominal_plants() -> None:
    from joint_fdi.evaluation.report.document import analyse, render_markdown
    runs = [_free('nominal'), _free('spread:1', ['obs_i1'], {'winding_resistance': 1.24})]
    a = analyse(runs)
    assert a['n_fault_free'] == 1 and a['fault_free_alarm_runs'] == 0
    assert a['targets'][0]['met'] is True
    md = render_markdown(a)
    assert '## Mismatched plants (parameter spread)' in md
    assert '| spread | nominal | full | 1 of 1 |' in md


def test_commissioned_fdi_runs_on_its_plant(tmp_path) -> None:
    """fdi_model 'commissioned': the FDI commissioned on a fault-free run of the drawn plant
    (another noise seed) runs the scenario, with what it could not identify disabled."""
    from joint_fdi.evaluation.campaign.worker import commissioned
    sc = Scenario(None, None, 'thesis', FAULT_FREE_SEED0, 0.0, 1.0, plant='spread:3',
                  variant='prototype', fdi_model='commissioned')
    summary = run_scenario(sc, tmp_path)
    assert summary['status'] == 'ok', summary.get('error')
    comm = commissioned('thesis', FAULT_FREE_SEED0, 0.0, 'spread:3', 'prototype')
    rec = load_record(tmp_path / summary['record'])
    assert rec.scenario.fdi_model == 'commissioned'
    assert comm.disabled and not set(comm.disabled) & set(rec.enabled)
