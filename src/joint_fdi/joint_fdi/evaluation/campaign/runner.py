"""The fault campaign: many offline scenarios (simulation + FDI), in parallel.

The pieces (the console script ``campaign`` is :mod:`joint_fdi.evaluation.campaign.cli`):

- :mod:`joint_fdi.evaluation.campaign.scenarios`: a :class:`~.scenarios.Scenario` is one
  self-contained unit of work -- one fault (or none) at one onset, on one trajectory, seed, load
  and signal variant.  :func:`~.scenarios.campaign_grid` builds the grid: every kind of the
  fault catalogue with the representative targets and magnitudes of the detection tables
  (:func:`joint_fdi.evaluation.fault_cases.catalogue_cases`), each magnitude at three levels,
  at three onset times, on both trajectories, for every seed and load -- plus fault-free runs
  (seeds held out from the threshold calibration) worth at least 30 simulated minutes.  A
  level ``f`` scales the fault's deviation from the kind's healthy value ``h``:
  ``m = h + f (m_table - h)`` (a gain of 1.5 at level 2 is 2.0); for ``side_current``, whose
  healthy value is an open circuit, the leak resistance is divided by ``f``.  The result is
  clipped into the kind's catalogue range (a clipped level that equals another one is run
  once).  Kinds without a size run once per onset.  :func:`~.scenarios.preset_grid`
  ``('prototype')`` (``campaign --preset prototype``) runs instead the faults of thesis Table
  6.2 on the prototype's inputs (q, theta_m, tau_J, i_q) and trajectory: shutdown /
  amplification / offset as software manipulations of the recorded signal
  (:data:`joint_fdi.evaluation.fault_cases.SOFTWARE_KINDS`, never fed back to the controller,
  as on the prototype), the unplugged sensors and the friction gain.  The mismatch axis
  (``campaign --plants nominal,spread --spread-seeds 0-29``) runs the grid again on plants
  drawn from the parameter envelope of joint_sim (scenario field ``plant: spread:<seed>``)
  while the FDI keeps its nominal model and thresholds; ``--kinds none`` runs the fault-free
  runs only.
- :mod:`joint_fdi.evaluation.campaign.worker`: :func:`~.worker.run_scenario` simulates one
  scenario, runs the FDI, writes its record ``<out>/<id>.npz`` and returns its summary
  (:mod:`joint_fdi.evaluation.campaign.records`: per residual the first flag after the onset,
  the flagged time and the mark of :func:`joint_fdi.evaluation.detection_tables.classify`; the
  false flags before the onset; the verdicts; the largest |r|/threshold; the observability
  against the fault-free twin).
- this module: :func:`run_campaign` runs scenarios in worker processes or on a Dask cluster,
  appends each summary to ``<out>/summaries.jsonl`` after its record is written, skips
  scenarios that have both, so an interrupted campaign resumes where it stopped, and records
  each run (wall time, jobs, counts) in ``<out>/campaign.json``.

Like :mod:`joint_fdi.evaluation.detection_tables` this is an evaluation tool that runs
simulations; it is never part of the FDI core.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
import json
import os
from pathlib import Path
import signal
import sys
import time
from typing import Any

from joint_fdi.evaluation.campaign.scenarios import SUMMARIES, CampaignError, Scenario
from joint_fdi.evaluation.campaign.worker import error_entry, run_scenario, sensor_levels

CAMPAIGN_JSON = 'campaign.json'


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
    """The scenarios already done, the rest, and the number of unreadable summary lines.

    Done: a record and an ``ok`` summary line (its stored summary is returned, by id).
    """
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
    from joint_fdi.evaluation.observability import OBSERVABLE_FACTOR
    doc['observable_factor'] = OBSERVABLE_FACTOR
    tmp = path.with_name(f'.{CAMPAIGN_JSON}.{os.getpid()}.tmp')
    tmp.write_text(json.dumps(doc, indent=1) + '\n')
    os.replace(tmp, path)
    return doc


def _checked(scenarios: Iterable[Scenario], jobs: Any) -> list[Scenario]:
    """The scenarios as a list, after checking them and ``jobs`` (:class:`CampaignError`)."""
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
    return scenarios


def _ends_mid_line(path: Path) -> bool:
    """``path`` exists and its last line was cut short (no final newline)."""
    if not (path.is_file() and path.stat().st_size):
        return False
    with open(path, 'rb') as fh:
        fh.seek(-1, os.SEEK_END)
        return fh.read(1) != b'\n'


@dataclass(frozen=True)
class _RunStart:
    """What a campaign run's entry needs from its start."""

    started: float            # time.time(), s
    t0: float                 # time.perf_counter(), s
    cpu_s: float
    load_avg: list[float] | None
    n_done: int               # scenarios already done before the run


def _run_entry(start: _RunStart, scenarios: Sequence[Scenario], ran: Sequence[dict],
               jobs: int, scheduler: Any, interrupted: bool) -> dict:
    """This run's entry of ``campaign.json`` (wall and CPU time, jobs, counts)."""
    by_id = {sc.id: sc for sc in scenarios}
    return {
        'started_utc': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime(start.started)),
        'wall_s': round(time.perf_counter() - start.t0, 3),
        'jobs': jobs if scheduler is None else None,
        'scheduler': None if scheduler is None else str(scheduler),
        'cpus': os.cpu_count(), 'load_avg_start': start.load_avg, 'load_avg_end': _load_avg(),
        'n_scenarios': len(scenarios), 'n_run': len(ran), 'n_already_done': start.n_done,
        'n_failed': sum(e.get('status') != 'ok' for e in ran), 'interrupted': interrupted,
        'sim_s_total': round(sum(sc.duration_s for sc in scenarios), 3),
        'sim_s_run': round(sum(by_id[e['id']].duration_s for e in ran), 3),
        'worker_s_run': round(sum(float(e.get('wall_s', 0.0)) for e in ran), 3),
        # local processes: this process and its workers; a Dask run: this process only
        'cpu_s': round(_cpu_s() - start.cpu_s, 3)}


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
    scenarios = _checked(scenarios, jobs)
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
    torn = _ends_mid_line(path)
    start = _RunStart(time.time(), time.perf_counter(), _cpu_s(), _load_avg(), len(results))
    ran: list[dict] = []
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
                prog.done(entry)
        interrupted = False
    finally:
        run = dict(meta or {})
        run.update(_run_entry(start, scenarios, ran, jobs, scheduler, interrupted))
        try:
            record_run(out, run)
        except OSError as err:
            if progress:
                print(f'campaign: cannot write {out / CAMPAIGN_JSON}: {err}', file=sys.stderr)
    return [results[sc.id] for sc in scenarios]
