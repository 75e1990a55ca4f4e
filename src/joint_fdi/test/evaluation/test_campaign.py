"""The fault campaign: a tiny real campaign, resume, records, errors, Dask, the CLI."""
from __future__ import annotations

import json
import math
from pathlib import Path
import shutil

import numpy as np
import pytest
import yaml

from joint_faults.schedule import Schedule
from joint_fdi.core.signals import IN_IQ, IN_Q, N_RES, RESIDUAL_INDEX, RESIDUAL_NAMES
from joint_fdi.evaluation.campaign import worker
from joint_fdi.evaluation.campaign.cli import main
from joint_fdi.evaluation.campaign.records import load_record, summarize
from joint_fdi.evaluation.campaign.runner import (
    CAMPAIGN_JSON, done_and_todo, read_summaries, run_campaign,
)
from joint_fdi.evaluation.campaign.scenarios import (
    FAULT_FREE_SEED0, SUMMARIES, CampaignError, Scenario, campaign_grid,
)
from joint_fdi.evaluation.campaign.worker import fault_free_twin, run_scenario
from joint_fdi.evaluation.detection_tables import NONE, STEADY

OFFSET_Q = {'id': 'campaign', 'kind': 'sensor_offset', 'target': 'q', 'magnitude': 0.02}
ONSET_S = 1.5


def _lines(out: Path) -> list[str]:
    return (out / SUMMARIES).read_text().splitlines()


def _strip_wall(e: dict) -> dict:
    return {k: v for k, v in e.items() if not k.startswith('wall') and k != 'cpu_s'}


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
        assert 'observability' not in r                  # a fault-free run is its own twin
        assert all(v[0] is None for v in r['peak_ratio'].values())    # no "after"


def test_tiny_campaign_observability_peaks_and_campaign_json(tiny) -> None:
    grid, out, results = tiny
    offset = _by_kind(grid, results, 'sensor_offset')
    ob = offset['observability']
    q = ob['signals']['q']
    count = 2 * math.pi / 36000                          # one link-encoder count
    # the offset is in the measured q, nothing else changes (the controller reads theta_m)
    assert q['level'] == pytest.approx(count, rel=1e-3)
    assert q['max_dev'] == pytest.approx(0.02, abs=2 * count)
    assert q['ratio'] == pytest.approx(q['max_dev'] / count, rel=1e-3)
    assert q['first_s'] == pytest.approx(ONSET_S, abs=1e-3)
    assert ob['strongest'] == 'q' and ob['observable'] and ob['change'] == STEADY
    for name in ('theta_m', 'tau_j', 'i1', 'i_q'):
        assert ob['signals'][name]['max_dev'] == 0.0, name
    assert ob['comm'] == {}
    # max |r|/threshold: q^ - q far beyond its threshold after the onset, within it before
    after, before, fixed = offset['peak_ratio']['obs_q']
    assert after > 10.0 and before < 1.0 and fixed <= after + 1e-9
    assert set(offset['peak_ratio']) == set(r for r, e in offset['residuals'].items()
                                            if e['class'] != 'n/a')
    cable = _by_kind(grid, results, 'cable_break')
    assert cable['observability']['comm']['link_encoder'] > 0.9
    assert cable['observability']['observable']
    doc = json.loads((out / CAMPAIGN_JSON).read_text())
    run = doc['runs'][-1]
    assert run['n_scenarios'] == run['n_run'] == len(grid) and run['n_failed'] == 0
    assert run['jobs'] == 2 and run['wall_s'] > 0 and not run['interrupted']
    assert run['sim_s_run'] == pytest.approx(sum(sc.duration_s for sc in grid))
    assert doc['levels']['q'] == pytest.approx(count) and doc['observable_factor'] == 5.0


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


def test_software_fault_scenario_manipulates_the_recording_only(tmp_path) -> None:
    sc = Scenario({'id': 'campaign', 'kind': 'software_gain', 'target': 'i_q',
                   'magnitude': 3.0}, 1.0, 'prototype', 0, 0.0, 2.0, 'prototype')
    res = run_scenario(sc, tmp_path)
    assert res['status'] == 'ok', res.get('error')
    rec = load_record(tmp_path / res['record'])
    assert yaml.safe_load(rec.schedule_yaml)['faults'] == []     # not a plant fault
    twin = fault_free_twin('prototype', 0, 0.0, 2.0)
    after = rec.t >= 1.0
    np.testing.assert_allclose(rec.u[after, IN_IQ], 3.0 * twin.u[after, IN_IQ], rtol=1e-6,
                               atol=1e-6)
    np.testing.assert_allclose(rec.u[~after, IN_IQ], twin.u[~after, IN_IQ], rtol=1e-6,
                               atol=1e-6)
    np.testing.assert_allclose(rec.u[:, IN_Q], twin.u[:, IN_Q], atol=1e-6)  # motion unchanged
    ob = res['observability']
    assert ob['strongest'] == 'i_q' and ob['signals']['q']['max_dev'] == 0.0
    assert set(ob['signals']) == {'q', 'theta_m', 'tau_j', 'i_q'}    # the prototype's inputs
    assert 'i1' not in ob['signals']
    # the identification scores it as the sensor fault it imitates
    as_sensor = worker._as_sensor_fault(sc)
    assert as_sensor.fault['kind'] == 'sensor_gain' and as_sensor.fault['target'] == 'i_q'
    assert worker._as_sensor_fault(Scenario(dict(OFFSET_Q), 1.0)).fault['kind'] == \
        'sensor_offset'


def test_identification_hook(tmp_path, monkeypatch) -> None:
    from joint_fdi.evaluation.campaign import records as campaign_record
    seen = {}

    def fake(scenario, t, verdict, extra=None):
        seen['args'] = (scenario.id, t.shape, len(verdict), extra)
        return {'estimate': {'size': 1.0}}

    monkeypatch.setattr(campaign_record, 'summarize_identification', fake, raising=False)
    sc = Scenario(dict(OFFSET_Q), 1.0, duration_s=2.0)
    res = run_scenario(sc, tmp_path)
    assert res['identification'] == {'estimate': {'size': 1.0}}
    assert seen['args'] == (sc.id, (2000,), 2000, None)

    def broken(sc, rec):
        raise ValueError('cannot identify')

    monkeypatch.setattr(campaign_record, 'summarize_identification', broken)
    res = run_scenario(Scenario(dict(OFFSET_Q, magnitude=0.03), 1.0, duration_s=2.0), tmp_path)
    assert res['status'] == 'ok'
    assert res['identification'] == {'error': 'ValueError: cannot identify'}

    def needs(sc, voltage_map):
        return {}

    monkeypatch.setattr(campaign_record, 'summarize_identification', needs)
    assert 'voltage_map' in worker._identification(sc=sc)['error']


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
    proto = ['--preset', 'prototype', '--magnitudes', '1', '--onsets', '1.5', '--loads', '0',
             '--fault-free-minutes', '0', '--list']
    assert main(proto) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1] == '16 scenarios, 0.8 simulated minutes'
    assert all(' prototype  seed 0' in ln and ln.endswith('prototype') for ln in lines[:-1])
    assert sum(ln.startswith('software_') for ln in lines) == 12
    assert main(proto + ['--kinds', 'software_zero']) == 0
    assert capsys.readouterr().out.strip().endswith('4 scenarios, 0.2 simulated minutes')
    for bad, msg in ((['--kinds', 'nope'], "kind 'nope'"), (['--jobs', '0'], '--jobs'),
                     (['--onsets', 'soon'], "bad onset 'soon'"),
                     (['--seeds', '0-x'], 'bad seed'), (['--magnitudes', '-1'], 'levels')):
        assert main(tiny + bad) == 2
        assert msg in capsys.readouterr().err


def test_reisolating_the_records_gives_the_campaigns_verdicts(tiny, tmp_path, capsys) -> None:
    """The isolation needs only what a record holds: isolated again with the same rules, every
    verdict is the campaign's; with other rules (no structural table) the command writes the
    changed verdicts where the report reads them."""
    from joint_fdi.core import isolation
    from joint_fdi.evaluation.campaign import reisolate as ri
    grid, out, results = tiny
    summaries, counts = ri.reisolate(out)
    assert counts == {'runs': len(grid), 'changed': 0, 'skipped': 0, 'errors': []}
    by_id = {r['id']: r for r in results}
    for s in summaries:
        r = by_id[s['id']]
        assert {k: s[k] for k in ri.VERDICT_FIELDS} == {k: r[k] for k in ri.VERDICT_FIELDS}
        assert Path(s['record']).is_absolute() and Path(s['record']).exists()
    assert ri.main([str(out), '--check']) == 0
    assert '0 verdicts changed' in capsys.readouterr().out
    dst = tmp_path / 'again'
    assert ri.main([str(out), '--out', str(dst), '--jobs', '2']) == 0
    meta = json.loads((dst / CAMPAIGN_JSON).read_text())
    assert meta['reisolated_from'] == str(out.resolve())
    assert len(read_summaries(dst)[0]) == len(grid)
    # a failed run's line before the same scenario's later success (the campaign runs a failed
    # scenario again): the failed line is kept as it is, the later one isolated anew
    lines = (out / SUMMARIES).read_text()
    failed = {'id': grid[0].id, 'status': 'error', 'scenario': grid[0].to_dict(),
              'error': 'ParameterError: an earlier attempt'}
    (out / SUMMARIES).write_text(json.dumps(failed) + '\n' + lines)
    summaries, counts = ri.reisolate(out)
    assert counts['skipped'] == 1 and counts['changed'] == 0 and summaries[0] == failed
    (out / SUMMARIES).write_text(lines)
    # bad input: a clear message, nothing written
    assert ri.main([str(out)]) == 2
    assert ri.main([str(out), '--out', str(out)]) == 2
    assert ri.main([str(tmp_path / 'nowhere'), '--check']) == 2
    err = capsys.readouterr().err
    assert 'give --out DST or --check' in err and 'must not be the source' in err
    assert 'cannot read' in err
    # the sensor offset on q isolates to the link encoder, held as the set widens
    sc = next(s for s in grid if s.fault and s.fault['kind'] == 'sensor_offset')
    verdict, _ = ri.record_verdicts(out / results[grid.index(sc)]['record'])
    assert isolation.members(max(set(verdict) - {''}, key=verdict.count))[0] == 'link_encoder'


def test_a_record_of_an_older_residual_set_is_mapped_by_name() -> None:
    """Residuals added since a record was made did not run in it: they never flag there."""
    from joint_fdi.evaluation.campaign.reisolate import _by_name
    old = tuple(n for n in RESIDUAL_NAMES if n not in ('est_u_dc', 'est_u_bus'))
    flags = np.zeros((3, len(old)), dtype=bool)
    flags[1, old.index('lim_u_dc')] = True
    flags[2, old.index('cusum_obs_q')] = True
    out = _by_name(flags, old, 'r.npz')
    assert out.shape == (3, N_RES) and out.sum() == 2
    assert out[1, RESIDUAL_INDEX['lim_u_dc']] and out[2, RESIDUAL_INDEX['cusum_obs_q']]
    assert not out[:, RESIDUAL_INDEX['est_u_dc']].any()
    same = np.ones((2, N_RES), dtype=bool)
    assert _by_name(same, RESIDUAL_NAMES, 'r.npz') is same
    for names, fl, msg in ((old + ('gone',), np.zeros((1, len(old) + 1), bool), "'gone'"),
                           (old, np.zeros((1, 3), bool), 'residual names for 3 flags'),
                           (None, np.zeros((1, 3), bool), f'this FDI has {N_RES}')):
        with pytest.raises(CampaignError, match=msg):
            _by_name(fl, names, 'r.npz')
