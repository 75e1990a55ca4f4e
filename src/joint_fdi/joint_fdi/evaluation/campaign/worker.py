"""One campaign scenario, as a worker process runs it: simulate, run the FDI, record, summarize.

:func:`run_scenario` runs the same cores as the graph (the closed-loop simulation, the message
faults replayed through the aligner, :class:`joint_fdi.core.detector.FdiCore` with the shipped
thresholds), writes ``<out>/<id>.npz`` (inputs, validity, communication codes, residuals, packed
flags, verdicts, the scenario and fault schedule as YAML;
:func:`joint_fdi.evaluation.campaign.records.load_record` reopens it) and returns the summary
(:func:`joint_fdi.evaluation.campaign.records.summarize`), with per residual the largest
|r|/threshold after and before the onset
(:func:`joint_fdi.evaluation.observability.peak_ratios`) and, for a fault, its
**observability**: the same run without the fault (:func:`fault_free_twin`, same seed,
trajectory, load and duration, cached per worker process) against the faulty one, per measured
signal the largest deviation after the onset in noise levels
(:func:`joint_fdi.evaluation.observability.deviations`).  A scenario that fails becomes an
error entry (:func:`error_entry`), never an exception.

A scenario on a ``spread:<seed>`` plant simulates the plant drawn from the parameter envelope
under the nominal controller (:func:`joint_fdi.evaluation.simulated_runs.simulate_plant`; its
twin is the same plant without the fault), while the FDI keeps the shipped model and
thresholds; the numbers drawn go into the record (``plant_factors_json``) and the summary
(``plant_factors``).
"""
from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
import json
import os
from pathlib import Path
import time
import traceback
from typing import Any

import numpy as np

from joint_fdi.core.signals import RESIDUAL_NAMES
from joint_fdi.evaluation.campaign.records import summarize
from joint_fdi.evaluation.campaign.scenarios import (
    COMMISSION_DURATION_S, COMMISSION_SEED_OFFSET, VARIANTS, CampaignError, Scenario,
)
from joint_fdi.evaluation.fault_cases import apply_software_fault
from joint_fdi.evaluation.observability import (
    applied_thresholds, deviations, fixed_thresholds, peak_ratios, signal_levels,
)

#: fault-free twins kept per worker process (one per trajectory, seed, load and duration)
TWIN_CACHE = 16


def run_scenario(scenario: Scenario, out_dir: str | os.PathLike) -> dict:
    """Simulate, run the FDI, write ``out_dir/<id>.npz`` and return the summary.

    Any failure (a fault the schedule refuses, a diverging simulation, a full disk) is returned
    as an error entry (``status: 'error'`` with the reason) instead of raised, so one bad
    scenario never stops a campaign; a successful run has ``status: 'ok'``.
    """
    t0 = time.perf_counter()
    c0 = time.process_time()
    try:
        summary = _run(scenario, Path(out_dir), t0)
        # CPU time of this process: on a shared machine the wall time says how busy it was,
        # the CPU time what the scenario costs
        summary['cpu_s'] = time.process_time() - c0
        return summary
    except Exception as err:  # noqa: BLE001 -- recorded as this scenario's error entry
        return error_entry(scenario, err, time.perf_counter() - t0)


def error_entry(scenario: Scenario, err: BaseException, wall_s: float = 0.0) -> dict:
    """The summary line of a scenario that failed."""
    tb = traceback.format_exception(type(err), err, err.__traceback__)
    return {'id': scenario.id, 'status': 'error', 'error': f'{type(err).__name__}: {err}',
            'traceback': ''.join(tb[-3:]), 'scenario': scenario.to_dict(), 'wall_s': wall_s}


@lru_cache(maxsize=TWIN_CACHE)
def _sim_params(trajectory: str, seed: int, load_nm: float):
    """The plant's parameters of an operating point (frozen; parsed once per process)."""
    from joint_sim.params import load_params
    return load_params(overrides={'trajectory.kind': trajectory, 'sim.seed': seed,
                                  'mechanics.load_torque_nm': load_nm})


@lru_cache(maxsize=TWIN_CACHE)
def fault_free_twin(trajectory: str, seed: int, load_nm: float, duration_s: float,
                    plant: str = 'nominal'):
    """The fault-free run of an operating point as the FDI sees it (every input), cached.

    Same seed, trajectory, load, duration and plant as a fault scenario: the same noise sample
    for sample, so ``faulty - twin`` is exactly what the fault changed.  Returns the
    :class:`joint_fdi.core.recording.Recording` (read-only arrays: shared by the scenarios of a
    worker process).
    """
    from joint_fdi.evaluation.simulated_runs import recording_from_sim, simulate_plant
    res, _ = simulate_plant(_sim_params(trajectory, seed, load_nm), plant, duration_s)
    rec = recording_from_sim(res)
    for a in (rec.u, rec.valid, rec.comm_code):
        a.setflags(write=False)
    return rec


@lru_cache(maxsize=TWIN_CACHE)
def commissioned(trajectory: str, seed: int, load_nm: float, plant: str, variant: str):
    """The FDI commissioned on a fault-free run of the plant (another noise seed), cached.

    The commissioning of a real joint (:func:`joint_fdi.offline.commissioning.commission`)
    on :data:`COMMISSION_DURATION_S` of the scenario's plant, trajectory and load with noise
    seed ``seed + COMMISSION_SEED_OFFSET``, seen through the variant's inputs.
    """
    from joint_fdi.core.params import load_fdi_params
    from joint_fdi.evaluation.simulated_runs import recording_from_sim, simulate_plant
    from joint_fdi.offline.commissioning import commission
    p = _sim_params(trajectory, seed + COMMISSION_SEED_OFFSET, load_nm)
    res, _ = simulate_plant(p, plant, COMMISSION_DURATION_S)
    rec = recording_from_sim(res, inputs=VARIANTS[variant])
    return commission([rec], load_fdi_params(), link_side=False)


def _fdi_setup():
    """The shipped FDI parameters and thresholds (frozen; parsed once per process)."""
    from joint_fdi.core.params import load_fdi_params
    from joint_fdi.core.thresholds import Thresholds
    return load_fdi_params(), Thresholds.load()


@lru_cache(maxsize=1)
def sensor_levels() -> dict[str, float]:
    """Noise / resolution level of each measured input, from the plant's sensor parameters.

    :func:`joint_fdi.evaluation.observability.signal_levels` of the reference parameter file.
    """
    from joint_sim.params import load_params
    return signal_levels(load_params().sensors)


def _select_groups(rec, groups: Sequence[str]):
    """``rec``'s inputs, validity and codes with only ``groups`` kept.

    The other groups are invalid, as in a recording of just those inputs.
    """
    from joint_fdi.core.signals import GROUP_NAMES
    keep = np.array([g in groups for g in GROUP_NAMES])
    return rec.u, np.where(keep, rec.valid, 0), np.where(keep, rec.comm_code, 0)


def _as_sensor_fault(sc: Scenario) -> Scenario:
    """A software manipulation scored as the sensor fault it imitates.

    ``software_gain`` -> ``sensor_gain``, ...: the identification knows the catalogue's kinds
    only.
    """
    if not sc.software:
        return sc
    fault = dict(sc.fault, kind='sensor_' + sc.fault['kind'].removeprefix('software_'))
    return Scenario(fault, sc.onset_s, sc.trajectory, sc.seed, sc.load_nm, sc.duration_s,
                    sc.variant, sc.plant, sc.fdi_model)


def _identification(**available: Any) -> dict | None:
    """The fault identification's summary, when the records module provides one.

    :func:`joint_fdi.evaluation.campaign.records.summarize_identification` (estimated size and
    onset), called with the arguments it names out of ``available``; its failure is recorded
    (``{'error': ...}``), never the scenario's; None when there is nothing to report.
    """
    from joint_fdi.evaluation.campaign import records as campaign_record
    fn = getattr(campaign_record, 'summarize_identification', None)
    if fn is None:
        return None
    import inspect
    try:
        params = inspect.signature(fn).parameters
        aliases = {'scenario': 'sc', 'recording': 'rec', 'output': 'out', 'fdi': 'out',
                   'fdi_output': 'out', 'result': 'out'}
        kwargs = {}
        for name, prm in params.items():
            key = name if name in available else aliases.get(name)
            if key in available:
                kwargs[name] = available[key]
            elif prm.default is inspect.Parameter.empty and prm.kind not in (
                    prm.VAR_KEYWORD, prm.VAR_POSITIONAL):
                return {'error': f'summarize_identification needs {name!r}, which the '
                                 'campaign does not have'}
        if any(p.kind is p.VAR_KEYWORD for p in params.values()):
            kwargs = dict(available, **kwargs)
        return fn(**kwargs)
    except Exception as err:  # noqa: BLE001 -- identification is extra; the run stands
        return {'error': f'{type(err).__name__}: {err}'}


def encode_verdicts(verdicts) -> tuple[tuple[str, ...], np.ndarray]:
    """``(vocabulary, per-sample index)`` of a run's verdicts (the record's compact form).

    The vocabulary is the run's distinct verdicts ('' first); each must name known components
    (:func:`joint_fdi.core.isolation.is_verdict`).
    """
    from joint_fdi.core.isolation import is_verdict
    vocab = tuple(sorted(set(verdicts) | {''}))
    bad = [v for v in vocab if not is_verdict(v)]
    if bad:
        raise CampaignError(f'verdict {bad[0]!r} names no component of isolation.COMPONENTS')
    if len(vocab) > 255:
        raise CampaignError(f'{len(vocab)} distinct verdicts in one run (at most 255)')
    code = {v: i for i, v in enumerate(vocab)}
    return vocab, np.array([code[v] for v in verdicts], dtype=np.uint8)


def _run(sc: Scenario, out_dir: Path, t0: float) -> dict:
    from joint_faults.schedule import Schedule
    from joint_fdi.core.detector import FdiCore
    from joint_fdi.evaluation.simulated_runs import recording_from_sim, simulate_plant

    p = _sim_params(sc.trajectory, sc.seed, sc.load_nm)
    sched = Schedule.from_dict(sc.schedule_dict())
    plant_fault = sc.fault is not None and not sc.software
    res, drawn = simulate_plant(p, sc.plant, sc.duration_s, sched if plant_fault else None)
    t_sim = time.perf_counter()
    rec = recording_from_sim(res, inputs=VARIANTS[sc.variant])
    if sc.software:
        f = sc.fault
        apply_software_fault(rec.t, rec.u, f['kind'], f['target'], f.get('magnitude'),
                             sc.onset_s)
    if sc.fdi_model == 'commissioned':
        comm = commissioned(sc.trajectory, sc.seed, sc.load_nm, sc.plant, sc.variant)
        fdi_params, thresholds = comm.params, comm.thresholds
        core = FdiCore(fdi_params, thresholds, rec.groups, disabled=comm.disabled)
    else:
        fdi_params, thresholds = _fdi_setup()
        core = FdiCore(fdi_params, thresholds, rec.groups)
    out = core.run_recording(rec)
    enabled = tuple(core.availability.enabled)
    vocab, verdict_idx = encode_verdicts(out.verdict)
    arrays = {
        't': out.t, 'u': rec.u.astype(np.float32), 'valid': rec.valid,
        'comm_code': rec.comm_code, 'residuals': out.residuals.astype(np.float32),
        'flags': np.packbits(out.flags, axis=1), 'n_residuals': np.int64(out.flags.shape[1]),
        'verdict': verdict_idx, 'verdicts': np.array(vocab),
        'used_trace': np.asarray(out.used_trace, dtype=bool),
        'groups': np.array(rec.groups), 'enabled': np.array(enabled, dtype=str),
        'residual_names': np.array(RESIDUAL_NAMES),
        'scenario_yaml': np.array(sc.to_yaml()), 'schedule_yaml': np.array(sched.to_yaml()),
        'plant_factors_json': np.array(json.dumps(drawn)),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / f'{sc.id}.npz'
    tmp = out_dir / f'.{sc.id}.{os.getpid()}.npz.tmp'
    with open(tmp, 'wb') as fh:
        np.savez_compressed(fh, **arrays)
    os.replace(tmp, final)        # a record is either complete or absent
    summary = summarize(sc, out.t, out.flags, out.verdict, rec.comm_code, rec.groups, enabled,
                        plant_factors=drawn)
    n = out.t.size
    summary['peak_ratio'] = peak_ratios(out.t, out.residuals,
                                        applied_thresholds(thresholds, out, n), sc.onset_s,
                                        enabled, fixed_thresholds(thresholds, out, n))
    if sc.fault is not None:
        twin = fault_free_twin(sc.trajectory, sc.seed, sc.load_nm, sc.duration_s, sc.plant)
        tu, tv, tc = _select_groups(twin, rec.groups)
        summary['observability'] = deviations(out.t, sc.onset_s, rec.groups, rec.u, rec.valid,
                                              rec.comm_code, tu, tv, tc, sensor_levels())
    ident = _identification(sc=_as_sensor_fault(sc), t=out.t, rec=rec, out=out, u=rec.u,
                            valid=rec.valid, residuals=out.residuals, flags=out.flags,
                            verdict=out.verdict, schedule=sched, onset_s=sc.onset_s,
                            fault=None if sc.fault is None else dict(sc.fault),
                            enabled=enabled, params=fdi_params, fdi_params=fdi_params,
                            groups=rec.groups)
    if ident is not None:
        summary['identification'] = ident
    summary.update(record=final.name, sim_s=sc.duration_s,
                   wall_sim_s=t_sim - t0, wall_s=time.perf_counter() - t0)
    return summary
