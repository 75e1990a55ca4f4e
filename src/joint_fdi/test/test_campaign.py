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
from joint_fdi import campaign as campaign_mod
from joint_fdi.campaign import (
    CAMPAIGN_JSON,
    FAULT_FREE_SEED0,
    SUMMARIES,
    CampaignError,
    Scenario,
    campaign_grid,
    done_and_todo,
    fault_free_twin,
    load_record,
    main,
    peak_ratios,
    preset_grid,
    read_summaries,
    run_campaign,
    run_scenario,
    scaled_magnitude,
    summarize,
)
from joint_fdi.observability import OBSERVABLE_FACTOR, deviations, signal_levels
from joint_fdi.signals import (GROUP_NAMES, IN_IQ, IN_Q, IN_TAU_J, N_GROUPS, N_IN, N_RES,
                               RESIDUAL_INDEX, RESIDUAL_NAMES)
from joint_fdi.table import NONE, PEAK, PROTOTYPE_ROWS, STEADY, catalogue_cases

OFFSET_Q = {'id': 'campaign', 'kind': 'sensor_offset', 'target': 'q', 'magnitude': 0.02}
ONSET_S = 1.5


def _lines(out: Path) -> list[str]:
    return (out / SUMMARIES).read_text().splitlines()


def _strip_wall(e: dict) -> dict:
    return {k: v for k, v in e.items() if not k.startswith('wall') and k != 'cpu_s'}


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


def _pair(n=2000, onset_k=1000):
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(0)
    twin = np.zeros((n, N_IN))
    twin[:, IN_Q] = np.round(np.sin(t) / 1e-4) * 1e-4            # a quantized reading
    twin[:, IN_TAU_J] = 10.0 + 0.03 * rng.standard_normal(n)     # a noisy one
    valid = np.ones((n, N_GROUPS), dtype=np.uint8)
    code = np.zeros((n, N_GROUPS), dtype=np.int8)
    return t, twin, valid, code, t[onset_k]


LEVELS = {'q': 1e-4, 'theta_m': 1e-4, 'tau_j': 0.03, 'i1': 0.03, 'i2': 0.03, 'i3': 0.03,
          'i_q': 0.03, 'u_dc': 0.02}
GROUPS = ('link_encoder', 'joint_torque', 'motor_encoder')


def test_observability_on_a_synthetic_pair() -> None:
    t, twin, valid, code, onset = _pair()
    after = t >= onset
    # a step of 10 counts on q from the onset: observable, lasting, from the onset
    u = twin.copy()
    u[after, IN_Q] += 10e-4
    d = deviations(t, onset, GROUPS, u, valid, code, twin, valid, code, LEVELS)
    assert d['signals']['q']['ratio'] == pytest.approx(10.0)
    assert d['signals']['q']['first_s'] == pytest.approx(onset)
    assert d['signals']['tau_j']['ratio'] == 0.0 and d['strongest'] == 'q'
    assert d['observable'] and d['change'] == STEADY
    assert d['first_change_s'] == pytest.approx(onset)
    assert d['changed_s'] == pytest.approx(after.sum() * 1e-3)
    assert 'i1' not in d['signals']                  # not a group of this recording
    # a change before the onset does not count
    u = twin.copy()
    u[:900, IN_Q] += 1.0
    assert not deviations(t, onset, GROUPS, u, valid, code, twin, valid, code,
                          LEVELS)['observable']
    # one sample of 20 counts: observable, but a transient change
    u = twin.copy()
    u[1500, IN_Q] += 20e-4
    d = deviations(t, onset, GROUPS, u, valid, code, twin, valid, code, LEVELS)
    assert d['observable'] and d['change'] == PEAK and d['changed_s'] == pytest.approx(1e-3)
    # a held noisy reading differs from the live one by noise only: below 5 levels
    u = twin.copy()
    u[after, IN_TAU_J] = twin[1000, IN_TAU_J]
    d = deviations(t, onset, GROUPS, u, valid, code, twin, valid, code, LEVELS)
    assert 2.0 < d['signals']['tau_j']['ratio'] < OBSERVABLE_FACTOR and not d['observable']
    assert d['change'] == NONE
    # messages missing after the onset: observable through the communication state, and the
    # missing samples' values are not compared
    v = valid.copy()
    c = code.copy()
    g = GROUP_NAMES.index('link_encoder')
    v[1200:1300, g] = 0
    c[1200:1300, g] = 1
    u = twin.copy()
    u[1200:1300, IN_Q] = np.nan
    d = deviations(t, onset, GROUPS, u, v, c, twin, valid, code, LEVELS)
    assert d['comm'] == {'link_encoder': pytest.approx(0.1)} and d['observable']
    assert d['signals']['q']['max_dev'] == 0.0 and d['first_change_s'] == pytest.approx(1.2)
    with pytest.raises(ValueError, match='differ in shape'):
        deviations(t, onset, GROUPS, u[:10], v, c, twin, valid, code, LEVELS)


def test_signal_levels_from_the_sensor_parameters() -> None:
    from joint_sim.sensors import SensorBankParams
    lv = signal_levels(SensorBankParams.reference())
    assert lv['q'] == pytest.approx(2 * math.pi / 36000)
    assert lv['theta_m'] == pytest.approx(2 * math.pi / 20000)
    assert lv['tau_j'] == pytest.approx(0.03)                  # noise above the 16-bit lsb
    assert lv['i1'] == lv['i_q'] == pytest.approx(0.03)
    assert lv['u_dc'] == pytest.approx(0.05)                   # reference bus ADC noise


def test_peak_ratios_closed_form() -> None:
    t = np.arange(10) * 1e-3
    r = np.full((10, N_RES), np.nan)
    i, j = RESIDUAL_INDEX['obs_q'], RESIDUAL_INDEX['par_none']
    r[:, i] = [0.1, -0.2, 0.1, 0.1, 0.1, 0.4, -0.6, 0.1, 0.2, 0.1]
    r[:5, j] = 0.05
    thr = np.full((10, N_RES), 0.2)
    thr[7:, i] = 0.1                                      # a dynamic threshold drops
    fixed = np.full(N_RES, 0.2)
    out = peak_ratios(t, r, thr, 0.005, ('obs_q', 'par_none'), fixed)
    assert out['obs_q'] == pytest.approx([3.0, 1.0, 3.0])
    assert out['par_none'] == [None, 0.25, None]           # never evaluated after the onset
    free = peak_ratios(t, r, thr, None, ('obs_q',))
    assert free['obs_q'] == [None, pytest.approx(3.0)]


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
    as_sensor = campaign_mod._as_sensor_fault(sc)
    assert as_sensor.fault['kind'] == 'sensor_gain' and as_sensor.fault['target'] == 'i_q'
    assert campaign_mod._as_sensor_fault(Scenario(dict(OFFSET_Q), 1.0)).fault['kind'] == \
        'sensor_offset'


def test_identification_hook(tmp_path, monkeypatch) -> None:
    from joint_fdi import campaign_record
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
    assert 'voltage_map' in campaign_mod._identification(sc=sc)['error']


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
