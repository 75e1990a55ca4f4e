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

:func:`run_scenario` runs the same cores as the graph (the closed-loop simulation, the message
faults replayed through the aligner, :class:`joint_fdi.core.FdiCore` with the shipped
thresholds), writes ``<out>/<id>.npz`` (inputs, validity, communication codes, residuals, packed
flags, verdicts, the scenario and fault schedule as YAML; :func:`load_record` reopens it) and
returns a summary: per residual the first flag after the onset, the flagged time and the mark of
:func:`joint_fdi.table.classify`; the false flags before the onset; the verdicts.
:func:`run_campaign` runs scenarios in worker processes or on a Dask cluster, appends each
summary to ``<out>/summaries.jsonl`` after its record is written, and skips scenarios that have
both, so an interrupted campaign resumes where it stopped.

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
from pathlib import Path
from typing import Any

import numpy as np

from joint_fdi.signals import RESIDUAL_NAMES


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
    try:
        return _run(scenario, Path(out_dir), t0)
    except Exception as err:  # noqa: BLE001 -- recorded as this scenario's error entry
        return error_entry(scenario, err, time.perf_counter() - t0)


def error_entry(scenario: Scenario, err: BaseException, wall_s: float = 0.0) -> dict:
    """The summary line of a scenario that failed."""
    tb = traceback.format_exception(type(err), err, err.__traceback__)
    return {'id': scenario.id, 'status': 'error', 'error': f'{type(err).__name__}: {err}',
            'traceback': ''.join(tb[-3:]), 'scenario': scenario.to_dict(), 'wall_s': wall_s}


def _run(sc: Scenario, out_dir: Path, t0: float) -> dict:
    from joint_faults.schedule import Schedule
    from joint_sim.faults import Injector
    from joint_sim.params import load_params
    from joint_sim.simulate import simulate

    from joint_fdi.core import FdiCore
    from joint_fdi.evaluation import recording_from_sim
    from joint_fdi.params import load_fdi_params
    from joint_fdi.thresholds import Thresholds

    p = load_params(overrides={'trajectory.kind': sc.trajectory, 'sim.seed': sc.seed,
                               'mechanics.load_torque_nm': sc.load_nm})
    sched = Schedule.from_dict(sc.schedule_dict())
    res = simulate(p, sc.duration_s, faults=Injector(p, sched) if sc.fault else None)
    t_sim = time.perf_counter()
    rec = recording_from_sim(res, inputs=VARIANTS[sc.variant])
    core = FdiCore(load_fdi_params(), Thresholds.load(), rec.groups)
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


def run_campaign(scenarios: Iterable[Scenario], out_dir: str | os.PathLike, jobs: int = 2,
                 scheduler: Any = None, progress: bool = True) -> list[dict]:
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
    with open(path, 'a') as fh:
        if torn:
            fh.write('\n')       # end a line cut short by an interrupted run
        for entry in _execute(todo, out, jobs, scheduler):
            fh.write(json.dumps(entry, separators=(',', ':')) + '\n')
            fh.flush()
            results[entry['id']] = entry
            prog.done(entry)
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
    ap.add_argument('--kinds', default='all', help='catalogue kinds, comma separated, or all')
    ap.add_argument('--targets', default='all', help='targets, comma separated, or all')
    ap.add_argument('--magnitudes', default=','.join(f'{x:g}' for x in LEVELS),
                    help='magnitude levels (factors on the table magnitude)')
    ap.add_argument('--onsets', default=','.join(f'{x:g}' for x in ONSETS_S),
                    help='fault onsets in s')
    ap.add_argument('--trajectories', default=','.join(TRAJECTORIES))
    ap.add_argument('--seeds', default=','.join(map(str, SEEDS)), help='e.g. 0-2,5')
    ap.add_argument('--loads', default=','.join(f'{x:g}' for x in LOADS_NM),
                    help='link loads in N m')
    ap.add_argument('--variants', default='full', help='full and/or prototype')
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
        grid = campaign_grid(
            kinds=None if args.kinds == 'all' else _list(args.kinds, str, 'kind'),
            targets=None if args.targets == 'all' else _list(args.targets, str, 'target'),
            levels=_list(args.magnitudes, float, 'magnitude level'),
            onsets_s=_list(args.onsets, float, 'onset'),
            trajectories=_list(args.trajectories, str, 'trajectory'),
            seeds=_list(args.seeds, int, 'seed'), loads_nm=_list(args.loads, float, 'load'),
            variants=_list(args.variants, str, 'variant'), duration_s=args.duration_s,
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
                               progress=not args.quiet)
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
