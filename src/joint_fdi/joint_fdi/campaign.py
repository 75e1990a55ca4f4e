"""The fault campaign: many offline scenarios (simulation + FDI), in parallel: ``campaign``.

A :class:`Scenario` is one self-contained unit of work -- one fault (or none) at one onset, on
one trajectory, seed, load and signal variant.  :func:`campaign_grid` builds the grid: every
kind of the fault catalogue with the representative targets and magnitudes of the detection
tables (:func:`joint_fdi.table.catalogue_cases`), each magnitude at three levels, at three onset
times, on both trajectories, for every seed and load -- plus fault-free runs (seeds held out from
the threshold calibration) worth at least 30 simulated minutes.  A level ``f`` scales the fault's
deviation from the kind's healthy value ``h``: ``m = h + f (m_table - h)`` (a gain of 1.5 at
level 2 is 2.0); for ``side_current``, whose healthy value is an open circuit, the leak
resistance is divided by ``f``.  The result is clipped into the kind's catalogue range (a
clipped level that equals another one is run once).  Kinds without a size run once per onset.
:func:`preset_grid` ``('prototype')`` (``campaign --preset prototype``) runs instead the faults
of thesis Table 6.2 on the prototype's inputs (q, theta_m, tau_J, i_q) and trajectory:
shutdown / amplification / offset as software manipulations of the recorded signal
(:data:`joint_fdi.table.SOFTWARE_KINDS`, never fed back to the controller, as on the
prototype), the unplugged sensors and the friction gain.

:func:`run_scenario` runs the same cores as the graph (the closed-loop simulation, the message
faults replayed through the aligner, :class:`joint_fdi.core.FdiCore` with the shipped
thresholds), writes ``<out>/<id>.npz`` (inputs, validity, communication codes, residuals, packed
flags, verdicts, the scenario and fault schedule as YAML; :func:`load_record` reopens it) and
returns a summary: per residual the first flag after the onset, the flagged time and the mark of
:func:`joint_fdi.table.classify`; the false flags before the onset; the verdicts; per residual
the largest |r|/threshold after and before the onset (:func:`peak_ratios`); and, for a fault,
its **observability**: the same run without the fault (:func:`fault_free_twin`, same seed,
trajectory, load and duration, cached per worker process) against the faulty one, per measured
signal the largest deviation after the onset in noise levels
(:func:`joint_fdi.observability.deviations`, levels from the plant's sensor parameters).
:func:`run_campaign` runs scenarios in worker processes or on a Dask cluster, appends each
summary to ``<out>/summaries.jsonl`` after its record is written, skips scenarios that have
both, so an interrupted campaign resumes where it stopped, and records each run (wall time,
jobs, counts) in ``<out>/campaign.json``.

Like :mod:`joint_fdi.table` this is an evaluation tool that runs simulations; it is never part
of the FDI core.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
import traceback
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from joint_fdi.observability import (  # noqa: F401 -- the campaign's public names
    applied_thresholds,
    deviations,
    fixed_thresholds,
    peak_ratios,
    signal_levels)
from joint_fdi.signals import RESIDUAL_NAMES
from joint_fdi.table import apply_software_fault


from joint_fdi.campaign_scenarios import (  # noqa: F401 -- the campaign's public names
    CampaignError,
    DURATION_S,
    FAULT_FREE_DURATION_S,
    FAULT_FREE_MINUTES,
    FAULT_FREE_SEED0,
    LEVELS,
    LOADS_NM,
    MAX_CHANGES,
    ONSETS_S,
    PRESETS,
    SEEDS,
    SUMMARIES,
    Scenario,
    TRAJECTORIES,
    VARIANTS,
    VERDICTS,
    _FIELDS,
    _RANK,
    _canonical,
    _num,
    _us,
    campaign_grid,
    preset_grid,
    scaled_magnitude)
from joint_fdi.campaign_record import (  # noqa: F401
    Record,
    load_record,
    summarize)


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


#: fault-free twins kept per worker process (one per trajectory, seed, load and duration)
TWIN_CACHE = 16
CAMPAIGN_JSON = 'campaign.json'


@lru_cache(maxsize=TWIN_CACHE)
def _sim_params(trajectory: str, seed: int, load_nm: float):
    """The plant's parameters of an operating point (frozen; parsed once per process)."""
    from joint_sim.params import load_params
    return load_params(overrides={'trajectory.kind': trajectory, 'sim.seed': seed,
                                  'mechanics.load_torque_nm': load_nm})


@lru_cache(maxsize=TWIN_CACHE)
def fault_free_twin(trajectory: str, seed: int, load_nm: float, duration_s: float):
    """The fault-free run of an operating point as the FDI sees it (every input), cached.

    Same seed, trajectory, load and duration as a fault scenario: the same noise sample for
    sample, so ``faulty - twin`` is exactly what the fault changed.  Returns the
    :class:`joint_fdi.recording.Recording` (read-only arrays: shared by the scenarios of a
    worker process).
    """
    from joint_sim.simulate import simulate

    from joint_fdi.evaluation import recording_from_sim
    rec = recording_from_sim(simulate(_sim_params(trajectory, seed, load_nm), duration_s))
    for a in (rec.u, rec.valid, rec.comm_code):
        a.setflags(write=False)
    return rec


@lru_cache(maxsize=1)
def _fdi_setup():
    """The shipped FDI parameters and thresholds (frozen; parsed once per process)."""
    from joint_fdi.params import load_fdi_params
    from joint_fdi.thresholds import Thresholds
    return load_fdi_params(), Thresholds.load()


@lru_cache(maxsize=1)
def sensor_levels() -> dict[str, float]:
    """Noise / resolution level of each measured input, from the plant's sensor parameters
    (:func:`joint_fdi.observability.signal_levels` of the reference parameter file)."""
    from joint_sim.params import load_params
    return signal_levels(load_params().sensors)


def _select_groups(rec, groups: Sequence[str]):
    """``rec``'s validity and codes with only ``groups`` kept (the others invalid, as in a
    recording of just those inputs)."""
    from joint_fdi.signals import GROUP_NAMES
    keep = np.array([g in groups for g in GROUP_NAMES])
    return rec.u, np.where(keep, rec.valid, 0), np.where(keep, rec.comm_code, 0)


def _as_sensor_fault(sc: Scenario) -> Scenario:
    """A software manipulation scored as the sensor fault it imitates (``software_gain`` ->
    ``sensor_gain``, ...): the identification knows the catalogue's kinds only."""
    if not sc.software:
        return sc
    fault = dict(sc.fault, kind='sensor_' + sc.fault['kind'].removeprefix('software_'))
    return Scenario(fault, sc.onset_s, sc.trajectory, sc.seed, sc.load_nm, sc.duration_s,
                    sc.variant)


def _identification(**available: Any) -> dict | None:
    """``campaign_record.summarize_identification`` when that module provides it (fault
    identification: estimated size and onset), called with the arguments it names out of
    ``available``; its failure is recorded (``{'error': ...}``), never the scenario's; None
    when there is nothing to report."""
    from joint_fdi import campaign_record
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


def _run(sc: Scenario, out_dir: Path, t0: float) -> dict:
    from joint_faults.schedule import Schedule
    from joint_sim.faults import Injector
    from joint_sim.simulate import simulate

    from joint_fdi.core import FdiCore
    from joint_fdi.evaluation import recording_from_sim

    p = _sim_params(sc.trajectory, sc.seed, sc.load_nm)
    sched = Schedule.from_dict(sc.schedule_dict())
    plant_fault = sc.fault is not None and not sc.software
    res = simulate(p, sc.duration_s, faults=Injector(p, sched) if plant_fault else None)
    t_sim = time.perf_counter()
    rec = recording_from_sim(res, inputs=VARIANTS[sc.variant])
    if sc.software:
        f = sc.fault
        apply_software_fault(rec.t, rec.u, f['kind'], f['target'], f.get('magnitude'),
                             sc.onset_s)
    fdi_params, thresholds = _fdi_setup()
    core = FdiCore(fdi_params, thresholds, rec.groups)
    out = core.run_recording(rec)
    enabled = tuple(core.availability.enabled)
    code = {v: i for i, v in enumerate(VERDICTS)}
    try:
        verdict_idx = np.array([code[v] for v in out.verdict], dtype=np.uint8)
    except KeyError as err:
        raise CampaignError(f'verdict {err.args[0]!r} is not in isolation.COMPONENTS') from None
    arrays = {
        't': out.t, 'u': rec.u.astype(np.float32), 'valid': rec.valid,
        'comm_code': rec.comm_code, 'residuals': out.residuals.astype(np.float32),
        'flags': np.packbits(out.flags, axis=1), 'n_residuals': np.int64(out.flags.shape[1]),
        'verdict': verdict_idx, 'verdicts': np.array(VERDICTS),
        'used_trace': np.asarray(out.used_trace, dtype=bool),
        'groups': np.array(rec.groups), 'enabled': np.array(enabled, dtype=str),
        'residual_names': np.array(RESIDUAL_NAMES),
        'scenario_yaml': np.array(sc.to_yaml()), 'schedule_yaml': np.array(sched.to_yaml()),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / f'{sc.id}.npz'
    tmp = out_dir / f'.{sc.id}.{os.getpid()}.npz.tmp'
    with open(tmp, 'wb') as fh:
        np.savez_compressed(fh, **arrays)
    os.replace(tmp, final)        # a record is either complete or absent
    summary = summarize(sc, out.t, out.flags, out.verdict, rec.comm_code, rec.groups, enabled)
    n = out.t.size
    summary['peak_ratio'] = peak_ratios(out.t, out.residuals,
                                        applied_thresholds(thresholds, out, n), sc.onset_s,
                                        enabled, fixed_thresholds(thresholds, out, n))
    if sc.fault is not None:
        twin = fault_free_twin(sc.trajectory, sc.seed, sc.load_nm, sc.duration_s)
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


def read_summaries(out_dir: str | os.PathLike) -> tuple[list[dict], int]:
    """The summary lines of ``out_dir/summaries.jsonl`` in order, and the unreadable ones' count.

    A line cut short by an interrupted campaign cannot be read; its scenario simply runs again.
    """
    path = Path(out_dir) / SUMMARIES
    if not path.is_file():
        return [], 0
    entries, bad = [], 0
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            e = json.loads(line)
        except json.JSONDecodeError:
            bad += 1
            continue
        if isinstance(e, dict) and isinstance(e.get('id'), str):
            entries.append(e)
        else:
            bad += 1
    return entries, bad


def done_and_todo(scenarios: Sequence[Scenario], out_dir: str | os.PathLike
                  ) -> tuple[dict[str, dict], list[Scenario], int]:
    """Stored summaries of the scenarios already done (record and ``ok`` line), the rest, and
    the number of unreadable summary lines."""
    old, bad = read_summaries(out_dir)
    latest = {e['id']: e for e in old}
    done: dict[str, dict] = {}
    todo = []
    for sc in scenarios:
        e = latest.get(sc.id)
        if e is not None and e.get('status') == 'ok' \
                and (Path(out_dir) / f'{sc.id}.npz').is_file():
            done[sc.id] = e
        else:
            todo.append(sc)
    return done, todo, bad


class _Progress:
    """``[k/n] id status, eta`` lines on stderr."""

    def __init__(self, n: int, skipped: int, enabled: bool) -> None:
        self.n, self.k, self.new = n, skipped, 0
        self.enabled = enabled
        self.t0 = time.perf_counter()

    def done(self, entry: dict) -> None:
        self.k += 1
        self.new += 1
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        eta = el / self.new * (self.n - self.k)
        what = 'ok' if entry.get('status') == 'ok' else f'ERROR {entry.get("error", "")}'
        print(f'[{self.k}/{self.n}] {entry["id"]} {what} ({entry.get("wall_s", 0.0):.2f} s), '
              f'eta {eta:.0f} s', file=sys.stderr, flush=True)


def _worker_init(parent_pid: int) -> None:
    """A worker process ends with the campaign that started it, even one killed outright.

    On Linux the kernel sends the worker SIGTERM when its parent dies (``PR_SET_PDEATHSIG``);
    without it a worker of a killed campaign would wait for work forever.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C is the campaign's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith('linux'):
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        if os.getppid() != parent_pid:         # the parent died before the line above
            os._exit(1)


def _execute(todo: list[Scenario], out_dir: Path, jobs: int, scheduler: Any
             ) -> Iterator[dict]:
    """Summaries of ``todo`` in completion order."""
    if scheduler is not None:
        yield from _execute_dask(todo, out_dir, scheduler)
    elif jobs == 1:
        for sc in todo:
            yield run_scenario(sc, out_dir)
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed
        ex = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init,
                                 initargs=(os.getpid(),))
        try:
            futs = {ex.submit(run_scenario, sc, str(out_dir)): sc for sc in todo}
            for fut in as_completed(futs):
                try:
                    yield fut.result()
                except Exception as err:  # noqa: BLE001 -- a worker died: record, go on
                    yield error_entry(futs[fut], err)
        finally:
            ex.shutdown(wait=True, cancel_futures=True)


def _execute_dask(todo: list[Scenario], out_dir: Path, scheduler: Any) -> Iterator[dict]:
    try:
        from dask.distributed import Client, as_completed
    except ImportError as err:
        raise CampaignError('a --scheduler needs dask.distributed: pip install '
                            '"dask[distributed]"') from err
    own = isinstance(scheduler, str)
    try:
        client = Client(scheduler) if own else scheduler
    except (OSError, ValueError, TimeoutError) as err:
        raise CampaignError(f'cannot reach the Dask scheduler {scheduler!r}: {err}') from err
    try:
        # the workers write the records: out_dir must be on a file system they share
        futs = {client.submit(run_scenario, sc, str(out_dir.resolve()), pure=False): sc
                for sc in todo}
        for fut in as_completed(list(futs)):
            try:
                yield fut.result()
            except Exception as err:  # noqa: BLE001 -- a worker died: record, go on
                yield error_entry(futs[fut], err)
            fut.release()
    finally:
        if own:
            client.close()


def _cpu_s() -> float:
    """CPU time (s) of this process and its waited-for children (the local workers)."""
    import resource
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _load_avg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def record_run(out_dir: str | os.PathLike, run: dict) -> dict:
    """Append one campaign run (wall time, jobs, scenario counts, ...) to ``campaign.json``.

    The file holds ``runs`` (one entry per invocation, oldest first), the noise levels of the
    observability check and its factor; it is replaced atomically.  Returns its content.
    """
    path = Path(out_dir) / CAMPAIGN_JSON
    try:
        doc = json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, json.JSONDecodeError):
        doc = {}
    if not isinstance(doc, dict) or not isinstance(doc.get('runs'), list):
        doc = {'runs': []}
    doc['runs'].append(run)
    doc['levels'] = sensor_levels()
    from joint_fdi.observability import OBSERVABLE_FACTOR
    doc['observable_factor'] = OBSERVABLE_FACTOR
    tmp = path.with_name(f'.{CAMPAIGN_JSON}.{os.getpid()}.tmp')
    tmp.write_text(json.dumps(doc, indent=1) + '\n')
    os.replace(tmp, path)
    return doc


def run_campaign(scenarios: Iterable[Scenario], out_dir: str | os.PathLike, jobs: int = 2,
                 scheduler: Any = None, progress: bool = True,
                 meta: dict | None = None) -> list[dict]:
    """Run every scenario not yet done; their summaries in the order of ``scenarios``.

    Parameters
    ----------
    scenarios
        The work (ids must be unique).
    out_dir
        Records ``<id>.npz`` and ``summaries.jsonl`` go here.  A scenario with a record and an
        ``ok`` summary line is skipped (its stored summary is returned); error entries run again.
    jobs
        Local worker processes (1: in this process); ignored with ``scheduler``.
    scheduler
        Dask scheduler address (``'tcp://host:8786'``) or a ``dask.distributed.Client``; the
        workers must see ``out_dir``.
    progress
        Print a ``[k/n] id status, eta`` line to stderr per finished scenario.
    meta
        Extra fields (e.g. the command line, the preset) for this run's entry in
        ``campaign.json`` (:func:`record_run`: wall time, jobs, counts), written at the end,
        also of an interrupted run.
    """
    scenarios = list(scenarios)
    for sc in scenarios:
        if not isinstance(sc, Scenario):
            raise CampaignError(f'scenarios must be Scenario objects, got {type(sc).__name__}')
    ids = Counter(sc.id for sc in scenarios)
    dup = [i for i, c in ids.items() if c > 1]
    if dup:
        raise CampaignError(f'scenario {dup[0]!r} is given {ids[dup[0]]} times')
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise CampaignError(f'jobs must be an integer >= 1, got {jobs!r}')
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CampaignError(f'cannot create the output directory {out}: {err}') from err
    results, todo, bad = done_and_todo(scenarios, out)
    if bad and progress:
        print(f'campaign: {bad} unreadable line(s) in {out / SUMMARIES} ignored; those '
              'scenarios run again', file=sys.stderr)
    prog = _Progress(len(scenarios), len(results), progress)
    if progress and results:
        print(f'campaign: {len(results)} of {len(scenarios)} scenarios already done in {out}',
              file=sys.stderr)
    path = out / SUMMARIES
    if path.is_file() and path.stat().st_size:
        with open(path, 'rb') as fh:
            fh.seek(-1, os.SEEK_END)
            torn = fh.read(1) != b'\n'
    else:
        torn = False
    started = time.time()
    t0 = time.perf_counter()
    cpu0 = _cpu_s()
    load0 = _load_avg()
    n_done, ran, failed = len(results), [], 0
    interrupted = True
    try:
        with open(path, 'a') as fh:
            if torn:
                fh.write('\n')       # end a line cut short by an interrupted run
            for entry in _execute(todo, out, jobs, scheduler):
                fh.write(json.dumps(entry, separators=(',', ':')) + '\n')
                fh.flush()
                results[entry['id']] = entry
                ran.append(entry)
                failed += entry.get('status') != 'ok'
                prog.done(entry)
        interrupted = False
    finally:
        wall = time.perf_counter() - t0
        by_id = {sc.id: sc for sc in scenarios}
        run = dict(meta or {})
        run.update({
            'started_utc': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime(started)),
            'wall_s': round(wall, 3), 'jobs': jobs if scheduler is None else None,
            'scheduler': None if scheduler is None else str(scheduler),
            'cpus': os.cpu_count(), 'load_avg_start': load0, 'load_avg_end': _load_avg(),
            'n_scenarios': len(scenarios), 'n_run': len(ran), 'n_already_done': n_done,
            'n_failed': failed, 'interrupted': interrupted,
            'sim_s_total': round(sum(sc.duration_s for sc in scenarios), 3),
            'sim_s_run': round(sum(by_id[e['id']].duration_s for e in ran), 3),
            'worker_s_run': round(sum(float(e.get('wall_s', 0.0)) for e in ran), 3),
            # local processes: this process and its workers; a Dask run: this process only
            'cpu_s': round(_cpu_s() - cpu0, 3)})
        try:
            record_run(out, run)
        except OSError as err:
            if progress:
                print(f'campaign: cannot write {out / CAMPAIGN_JSON}: {err}', file=sys.stderr)
    return [results[sc.id] for sc in scenarios]


# ----------------------------------------------------------------------------- CLI
def _list(text: str, conv, what: str) -> list:
    out = []
    for part in text.split(','):
        part = part.strip()
        if not part:
            continue
        try:
            if conv is int and '-' in part[1:]:
                a, b = part.split('-', 1)
                out += list(range(int(a), int(b) + 1))
            else:
                out.append(conv(part))
        except ValueError:
            raise CampaignError(f'bad {what} {part!r} in {text!r}') from None
    if not out:
        raise CampaignError(f'no {what} in {text!r}')
    return out


def _terminate(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``campaign``: 0 done, 1 some scenario failed, 2 bad input."""
    ap = argparse.ArgumentParser(prog='campaign', description=__doc__.splitlines()[0])
    ap.add_argument('--out', default='campaign_out',
                    help='output directory (default: %(default)s)')
    ap.add_argument('--jobs', type=int, default=2, help='local worker processes')
    ap.add_argument('--scheduler', help='Dask scheduler address, e.g. tcp://host:8786')
    ap.add_argument('--preset', default='catalogue', choices=sorted(PRESETS),
                    help='the fault cases: catalogue (every catalogue kind, chapter 5) or '
                         'prototype (thesis Table 6.2 on the prototype inputs q, theta_m, '
                         'tau_J, i_q and its trajectory, chapter 6); default %(default)s')
    ap.add_argument('--kinds', default='all', help='fault kinds, comma separated, or all')
    ap.add_argument('--targets', default='all', help='targets, comma separated, or all')
    ap.add_argument('--magnitudes', default=','.join(f'{x:g}' for x in LEVELS),
                    help='magnitude levels (factors on the table magnitude)')
    ap.add_argument('--onsets', default=','.join(f'{x:g}' for x in ONSETS_S),
                    help='fault onsets in s')
    ap.add_argument('--trajectories', default=None,
                    help='default: the preset\'s (catalogue: thesis,prototype; prototype: '
                         'prototype)')
    ap.add_argument('--seeds', default=','.join(map(str, SEEDS)), help='e.g. 0-2,5')
    ap.add_argument('--loads', default=','.join(f'{x:g}' for x in LOADS_NM),
                    help='link loads in N m')
    ap.add_argument('--variants', default=None,
                    help='full and/or prototype (default: the preset\'s: full / prototype)')
    ap.add_argument('--duration-s', type=float, default=DURATION_S, help='fault run length in s')
    ap.add_argument('--fault-free-minutes', type=float, default=FAULT_FREE_MINUTES,
                    help='simulated minutes of fault-free runs (0: none)')
    ap.add_argument('--fault-free-duration-s', type=float, default=FAULT_FREE_DURATION_S)
    ap.add_argument('--list', action='store_true', help='print the scenarios and exit')
    ap.add_argument('--quiet', action='store_true', help='no progress lines')
    args = ap.parse_args(argv)
    try:
        if args.jobs < 1:
            raise CampaignError(f'--jobs must be >= 1, got {args.jobs}')
        grid = preset_grid(
            args.preset,
            kinds=None if args.kinds == 'all' else _list(args.kinds, str, 'kind'),
            targets=None if args.targets == 'all' else _list(args.targets, str, 'target'),
            levels=_list(args.magnitudes, float, 'magnitude level'),
            onsets_s=_list(args.onsets, float, 'onset'),
            trajectories=None if args.trajectories is None
            else _list(args.trajectories, str, 'trajectory'),
            seeds=_list(args.seeds, int, 'seed'), loads_nm=_list(args.loads, float, 'load'),
            variants=None if args.variants is None else _list(args.variants, str, 'variant'),
            duration_s=args.duration_s,
            fault_free_minutes=args.fault_free_minutes,
            fault_free_duration_s=args.fault_free_duration_s)
    except CampaignError as err:
        print(f'campaign: error: {err}', file=sys.stderr)
        return 2
    sim_total = sum(sc.duration_s for sc in grid)
    if args.list:
        for sc in grid:
            f = sc.fault or {}
            print(f'{sc.id}  {f.get("magnitude", "-")}  onset {sc.onset_s}  {sc.trajectory}  '
                  f'seed {sc.seed}  load {sc.load_nm:g} N m  {sc.duration_s:g} s  {sc.variant}')
        print(f'{len(grid)} scenarios, {sim_total / 60.0:.1f} simulated minutes')
        return 0
    n_done = len(done_and_todo(grid, args.out)[0])
    # SIGTERM ends the campaign like Ctrl-C: running scenarios finish, queued ones are dropped
    import threading
    old_term = (signal.signal(signal.SIGTERM, _terminate)
                if threading.current_thread() is threading.main_thread() else None)
    t0 = time.perf_counter()
    try:
        results = run_campaign(grid, args.out, jobs=args.jobs, scheduler=args.scheduler,
                               progress=not args.quiet,
                               meta={'preset': args.preset,
                                     'argv': list(sys.argv[1:] if argv is None else argv)})
    except CampaignError as err:
        print(f'campaign: error: {err}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'campaign: interrupted; the same command resumes from {args.out}',
              file=sys.stderr)
        return 130
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    wall = time.perf_counter() - t0
    errors = [r for r in results if r.get('status') != 'ok']
    ran = len(results) - n_done
    print(f'{len(results)} scenarios ({sim_total / 60.0:.1f} simulated minutes): {ran} run, '
          f'{n_done} already done, {len(errors)} failed; wall time {wall:.1f} s, '
          f'{ran / wall:.2f} scenarios/s; summaries in {Path(args.out) / SUMMARIES}')
    for e in errors[:10]:
        print(f'  {e["id"]}: {e.get("error", "")}')
    return 1 if errors else 0


if __name__ == '__main__':
    sys.exit(main())
