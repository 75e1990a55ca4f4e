"""The fault campaign: scenarios, the grid, a tiny real campaign, resume, records, errors, Dask."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from joint_faults.catalogue import KINDS
from joint_faults.schedule import Schedule
from joint_fdi.campaign import (
    FAULT_FREE_SEED0,
    SUMMARIES,
    CampaignError,
    Scenario,
    campaign_grid,
    done_and_todo,
    load_record,
    main,
    read_summaries,
    run_campaign,
    scaled_magnitude,
    summarize,
)
from joint_fdi.signals import IN_Q, N_RES, RESIDUAL_INDEX, RESIDUAL_NAMES
from joint_fdi.table import NONE, STEADY, catalogue_cases

OFFSET_Q = {'id': 'campaign', 'kind': 'sensor_offset', 'target': 'q', 'magnitude': 0.02}
ONSET_S = 1.5


def _lines(out: Path) -> list[str]:
    return (out / SUMMARIES).read_text().splitlines()


def _strip_wall(e: dict) -> dict:
    return {k: v for k, v in e.items() if not k.startswith('wall')}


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
    seeds = {s.seed for s in free}
    assert len(seeds) > 1 and min(seeds) == FAULT_FREE_SEED0     # not the calibration seeds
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


# ----------------------------------------------------------------------------- a tiny campaign
def _tiny_grid() -> list[Scenario]:
    return campaign_grid(kinds=['sensor_offset', 'cable_break'], targets=['q', 'link_encoder'],
                         levels=(1.0,), onsets_s=(ONSET_S,), trajectories=('thesis',),
                         seeds=(0,), loads_nm=(0.0,), duration_s=3.0,
                         fault_free_minutes=0.2, fault_free_duration_s=3.0)


@pytest.fixture(scope='module')
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp('campaign')
    grid = _tiny_grid()
    results = run_campaign(grid, out, jobs=2, progress=False)
    return grid, out, results


def _by_kind(grid, results, kind):
    return next(r for s, r in zip(grid, results) if s.fault and s.fault['kind'] == kind)


def test_tiny_campaign_writes_records_and_summaries(tiny) -> None:
    grid, out, results = tiny
    assert len(grid) == 2 + 4            # 2 faults + 12 s of 3 s fault-free runs
    assert [r['id'] for r in results] == [s.id for s in grid]
    assert all(r['status'] == 'ok' for r in results), [r.get('error') for r in results]
    assert len(_lines(out)) == len(grid)
    for s in grid:
        assert (out / f'{s.id}.npz').is_file()
    assert not list(out.glob('*.tmp'))
    offset = _by_kind(grid, results, 'sensor_offset')
    obs_q = offset['residuals']['obs_q']
    assert obs_q['class'] == STEADY
    assert abs(obs_q['first_flag_s'] - ONSET_S) <= 0.05
    assert obs_q['delay_s'] == pytest.approx(obs_q['first_flag_s'] - ONSET_S)
    assert 1.0 < obs_q['flagged_s'] <= 3.0 - ONSET_S + 1e-9
    assert offset['methods']['observers']['class'] == STEADY
    assert offset['false_flags']['count'] == 0
    assert offset['verdict'] == 'link_encoder'
    assert offset['verdict_changes'][0][0] >= ONSET_S
    assert offset['comm_after'] == {}
    assert offset['sim_s'] == 3.0 and offset['wall_s'] > 0.0
    cable = _by_kind(grid, results, 'cable_break')
    assert cable['comm_after']['link_encoder'] > 0.9
    assert cable['verdict'] == 'comm:link_encoder'
    assert cable['residuals']['obs_q']['class'] == NONE    # not evaluated while q is missing
    free = [r for s, r in zip(grid, results) if s.fault is None]
    assert len(free) == 4 and len({r['scenario']['seed'] for r in free}) == 4
    for r in free:
        assert r['false_flags'] == {'count': 0, 'first_s': None, 'residuals': []}
        assert r['verdict'] is None and r['verdict_changes'] == []
        assert {e['class'] for e in r['residuals'].values()} <= {NONE, 'n/a'}
        assert not load_record(out / r['record']).flags.any()


def test_resume_skips_what_is_done(tiny, tmp_path) -> None:
    grid, src, results = tiny
    out = tmp_path / 'copy'
    shutil.copytree(src, out)
    before = _lines(out)
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob('*.npz')}
    again = run_campaign(grid, out, jobs=2, progress=False)
    assert again == results                       # the stored summaries, nothing rerun
    assert _lines(out) == before
    assert {p.name: p.stat().st_mtime_ns for p in out.glob('*.npz')} == mtimes
    # a summary without its record is not done: exactly that scenario runs again
    victim = grid[0]
    (out / f'{victim.id}.npz').unlink()
    assert [s.id for s in done_and_todo(grid, out)[1]] == [victim.id]
    third = run_campaign(grid, out, jobs=1, progress=False)
    assert len(_lines(out)) == len(before) + 1
    assert json.loads(_lines(out)[-1])['id'] == victim.id
    assert _strip_wall(third[0]) == _strip_wall(results[0])      # deterministic rerun
    # a line cut short by a kill is ignored (and its scenario reruns); the file stays readable
    (out / f'{grid[1].id}.npz').unlink()
    with open(out / SUMMARIES, 'a') as fh:
        fh.write('{"id": "cut-sh')
    entries, bad = read_summaries(out)
    assert bad == 1 and len(entries) == len(before) + 1
    run_campaign(grid, out, jobs=1, progress=False)
    entries, bad = read_summaries(out)
    assert bad == 1 and entries[-1]['id'] == grid[1].id


def test_load_record_gives_back_the_arrays(tiny) -> None:
    grid, out, results = tiny
    sc = next(s for s in grid if s.fault and s.fault['kind'] == 'sensor_offset')
    summary = results[grid.index(sc)]
    rec = load_record(out / summary['record'])
    assert rec.scenario == sc
    n = 3000
    assert rec.t.shape == (n,) and rec.t[1] - rec.t[0] == pytest.approx(1e-3)
    assert rec.u.dtype == np.float32 and rec.u.shape[0] == n
    assert rec.residuals.dtype == np.float32 and rec.residuals.shape == (n, N_RES)
    assert rec.flags.dtype == bool and rec.flags.shape == (n, N_RES)
    assert len(rec.verdict) == n and rec.residual_names == RESIDUAL_NAMES
    assert rec.valid.shape == rec.comm_code.shape == (n, len(rec.valid[0]))
    assert rec.used_trace.shape == (n,)
    # the arrays reproduce the summary: flags/verdicts survived packing
    again = summarize(rec.scenario, rec.t, rec.flags, rec.verdict, rec.comm_code, rec.groups,
                      rec.enabled)
    assert again['residuals'] == summary['residuals']
    assert again['verdict_changes'] == summary['verdict_changes']
    i = RESIDUAL_INDEX['obs_q']
    after = rec.t >= ONSET_S
    assert rec.flags[after, i].mean() > 0.9 and not rec.flags[~after, i].any()
    # the offset is in the measured q the FDI read: q jumps by 0.02 rad at the onset
    k = round(ONSET_S / 1e-3)
    jump = float(rec.u[k + 1, IN_Q] - rec.u[k - 1, IN_Q])
    assert jump == pytest.approx(0.02, abs=0.005)
    sched = Schedule.from_yaml(rec.schedule_yaml)
    assert [f.magnitude for f in sched.faults] == [0.02]
    assert yaml.safe_load(rec.schedule_yaml)['faults'][0]['start_s'] == ONSET_S


def test_load_record_rejects_other_files(tmp_path) -> None:
    np.savez(tmp_path / 'other.npz', x=np.zeros(3))
    with pytest.raises(CampaignError, match='not a campaign record'):
        load_record(tmp_path / 'other.npz')
    with pytest.raises(CampaignError, match='cannot read'):
        load_record(tmp_path / 'missing.npz')


def test_broken_scenario_is_an_error_entry_and_the_rest_runs(tmp_path, capsys) -> None:
    broken = Scenario({'kind': 'sensor_offset', 'target': 'q', 'magnitude': 1e6}, 1.0,
                      duration_s=2.0)
    good = Scenario(None, None, 'thesis', FAULT_FREE_SEED0, 0.0, 2.0)
    res = run_campaign([broken, good], tmp_path, jobs=2)
    assert res[0]['status'] == 'error' and 'magnitude' in res[0]['error']
    assert res[0]['scenario'] == broken.to_dict()
    assert res[1]['status'] == 'ok'
    assert not (tmp_path / f'{broken.id}.npz').exists()
    assert (tmp_path / f'{good.id}.npz').is_file()
    assert len(_lines(tmp_path)) == 2
    err = capsys.readouterr().err
    assert f'] {broken.id} ERROR' in err and f'] {good.id} ok' in err
    assert '[2/2]' in err and 'eta' in err
    # an error is not "done": it runs again, the good one is skipped
    again = run_campaign([broken, good], tmp_path, jobs=1, progress=False)
    assert again[0]['status'] == 'error' and again[1] == res[1]
    assert len(_lines(tmp_path)) == 3


def test_run_campaign_rejects_bad_input(tmp_path) -> None:
    sc = Scenario(None, None, duration_s=1.0)
    with pytest.raises(CampaignError, match='given 2 times'):
        run_campaign([sc, sc], tmp_path)
    with pytest.raises(CampaignError, match='jobs must be'):
        run_campaign([sc], tmp_path, jobs=0)
    with pytest.raises(CampaignError, match='Scenario objects'):
        run_campaign([sc.to_dict()], tmp_path)


def test_dask_path_matches_local_processes(tmp_path) -> None:
    distributed = pytest.importorskip('dask.distributed')
    grid = [Scenario(dict(OFFSET_Q), 1.0, duration_s=2.0),
            Scenario(None, None, 'thesis', FAULT_FREE_SEED0 + 1, 0.0, 2.0)]
    local = run_campaign(grid, tmp_path / 'local', jobs=1, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        remote = run_campaign(grid, tmp_path / 'dask', scheduler=cluster.scheduler_address,
                              progress=False)
    assert [r['status'] for r in remote] == ['ok', 'ok']
    assert [_strip_wall(r) for r in remote] == [_strip_wall(r) for r in local]
    assert len(_lines(tmp_path / 'dask')) == 2
    a = load_record(tmp_path / 'local' / local[0]['record'])
    b = load_record(tmp_path / 'dask' / remote[0]['record'])
    np.testing.assert_array_equal(a.residuals, b.residuals)


# ----------------------------------------------------------------------------- CLI
def test_cli_lists_runs_and_rejects_bad_input(tmp_path, capsys) -> None:
    tiny = ['--kinds', 'sensor_offset', '--targets', 'q', '--magnitudes', '1',
            '--onsets', '1', '--trajectories', 'thesis', '--loads', '0', '--seeds', '0',
            '--duration-s', '2', '--fault-free-minutes', '0']
    assert main(tiny + ['--list']) == 0
    out = capsys.readouterr().out
    assert out.strip().endswith('1 scenarios, 0.0 simulated minutes')
    assert out.startswith('sensor_offset-q-')
    assert main(tiny + ['--out', str(tmp_path), '--jobs', '1', '--quiet']) == 0
    out = capsys.readouterr().out
    assert '1 run, 0 already done, 0 failed' in out and 'scenarios/s' in out
    assert main(tiny + ['--out', str(tmp_path), '--jobs', '1', '--quiet']) == 0
    assert '0 run, 1 already done' in capsys.readouterr().out
    for bad, msg in ((['--kinds', 'nope'], "kind 'nope'"), (['--jobs', '0'], '--jobs'),
                     (['--onsets', 'soon'], "bad onset 'soon'"),
                     (['--seeds', '0-x'], 'bad seed'), (['--magnitudes', '-1'], 'levels')):
        assert main(tiny + bad) == 2
        assert msg in capsys.readouterr().err
