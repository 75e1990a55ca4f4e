"""The ``campaign`` command: build the grid of a preset from the options, run it, report.

Exit codes: 0 done, 1 some scenario failed (the first ten are listed), 2 bad input (nothing
runs), 130 interrupted (Ctrl-C or SIGTERM: the running scenarios finish; the same command
resumes).  See :mod:`joint_fdi.evaluation.campaign.runner` for what a campaign writes.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Any

from joint_fdi.evaluation.campaign.runner import done_and_todo, run_campaign
from joint_fdi.evaluation.campaign.scenarios import (
    DURATION_S, FAULT_FREE_DURATION_S, FAULT_FREE_MINUTES, FDI_MODELS, LEVELS, LOADS_NM,
    ONSETS_S, PLANT_AXES, PRESETS, SEEDS, SPREAD_SEEDS, SUMMARIES, CampaignError, Scenario,
    preset_grid,
)

#: the description ``campaign --help`` prints
_DESCRIPTION = ('The fault campaign: many offline scenarios (simulation + FDI), in parallel: '
                '``campaign``.')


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


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='campaign', description=_DESCRIPTION)
    ap.add_argument('--out', default='campaign_out',
                    help='output directory (default: %(default)s)')
    ap.add_argument('--jobs', type=int, default=2, help='local worker processes')
    ap.add_argument('--scheduler', help='Dask scheduler address, e.g. tcp://host:8786')
    ap.add_argument('--preset', default='catalogue', choices=sorted(PRESETS),
                    help='the fault cases: catalogue (every catalogue kind, chapter 5) or '
                         'prototype (thesis Table 6.2 on the prototype inputs q, theta_m, '
                         'tau_J, i_q and its trajectory, chapter 6); default %(default)s')
    ap.add_argument('--kinds', default='all', help='fault kinds, comma separated, all, or '
                                                   'none (the fault-free runs only)')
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
    ap.add_argument('--plants', default='nominal',
                    help=f'plant axes, comma separated: {" and/or ".join(PLANT_AXES)} (spread: '
                         'plants drawn from the parameter envelope; the FDI keeps its nominal '
                         'model); the fault-free minutes hold for each axis; default '
                         '%(default)s')
    ap.add_argument('--spread-seeds', default=f'{SPREAD_SEEDS[0]}-{SPREAD_SEEDS[-1]}',
                    help='seeds of the spread plants, e.g. 0-29 (default: %(default)s)')
    ap.add_argument('--fdi-model', default='nominal',
                    help=f'the FDI\'s model: {" or ".join(FDI_MODELS)} (commissioned: the FDI '
                         'is commissioned (fdi_commission) on a fault-free run of each '
                         'scenario\'s plant, another noise seed); default %(default)s')
    ap.add_argument('--list', action='store_true', help='print the scenarios and exit')
    ap.add_argument('--quiet', action='store_true', help='no progress lines')
    return ap


def _grid(args: argparse.Namespace) -> list[Scenario]:
    """The scenarios the options ask for (:class:`CampaignError` on a bad one)."""
    if args.jobs < 1:
        raise CampaignError(f'--jobs must be >= 1, got {args.jobs}')
    return preset_grid(
        args.preset,
        kinds=None if args.kinds in ('all', 'none') else _list(args.kinds, str, 'kind'),
        cases=[] if args.kinds == 'none' else None,
        targets=None if args.targets == 'all' else _list(args.targets, str, 'target'),
        levels=_list(args.magnitudes, float, 'magnitude level'),
        onsets_s=_list(args.onsets, float, 'onset'),
        trajectories=None if args.trajectories is None
        else _list(args.trajectories, str, 'trajectory'),
        seeds=_list(args.seeds, int, 'seed'), loads_nm=_list(args.loads, float, 'load'),
        variants=None if args.variants is None else _list(args.variants, str, 'variant'),
        duration_s=args.duration_s,
        fault_free_minutes=args.fault_free_minutes,
        fault_free_duration_s=args.fault_free_duration_s,
        plants=_list(args.plants, str, 'plant axis'),
        spread_seeds=_list(args.spread_seeds, int, 'spread seed'), fdi_model=args.fdi_model)


def _print_grid(grid: list[Scenario]) -> None:
    for sc in grid:
        f = sc.fault or {}
        print(f'{sc.id}  {f.get("magnitude", "-")}  onset {sc.onset_s}  {sc.trajectory}  '
              f'seed {sc.seed}  load {sc.load_nm:g} N m  {sc.duration_s:g} s  {sc.variant}'
              + ('' if sc.plant == 'nominal' else f'  plant {sc.plant}'))
    print(f'{len(grid)} scenarios, {sum(sc.duration_s for sc in grid) / 60.0:.1f} simulated '
          'minutes')


def _run(grid: list[Scenario], args: argparse.Namespace, argv: list[str] | None) -> int:
    """Run the grid, print the outcome; the exit code."""
    n_done = len(done_and_todo(grid, args.out)[0])
    # SIGTERM ends the campaign like Ctrl-C: running scenarios finish, queued ones are dropped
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
    sim_total = sum(sc.duration_s for sc in grid)
    print(f'{len(results)} scenarios ({sim_total / 60.0:.1f} simulated minutes): {ran} run, '
          f'{n_done} already done, {len(errors)} failed; wall time {wall:.1f} s, '
          f'{ran / wall:.2f} scenarios/s; summaries in {Path(args.out) / SUMMARIES}')
    for e in errors[:10]:
        print(f'  {e["id"]}: {e.get("error", "")}')
    return 1 if errors else 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``campaign``: 0 done, 1 some scenario failed, 2 bad input."""
    args = _parser().parse_args(argv)
    try:
        grid = _grid(args)
    except CampaignError as err:
        print(f'campaign: error: {err}', file=sys.stderr)
        return 2
    if args.list:
        _print_grid(grid)
        return 0
    return _run(grid, args, argv)


if __name__ == '__main__':
    sys.exit(main())
