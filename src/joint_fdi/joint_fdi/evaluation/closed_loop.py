"""Fault management in the offline closed loop, and what it buys: ``fdi_reaction_benchmark``.

:func:`run_closed_loop` simulates the joint with a fault schedule (``joint_sim.faults.Injector``)
while the FDI runs *online*: after every control period k the period's FDI inputs -- the sensor
messages delivered in it, the drive's switching states and i_q, the command; exactly what
:func:`joint_fdi.evaluation.simulated_runs.recording_from_sim` builds from a finished run, in
the same order -- go through a :class:`joint_fdi.core.alignment.Aligner` into
:meth:`joint_fdi.core.detector.FdiCore.step`; each released sample's verdict goes to the
:class:`joint_fdi.online.fault_management.Supervisor`, and the controller follows its action
from period k + 1 on (the one-period latency of the graph, where the FDI needs the drive state
of period k, which exists only once the command of k was applied).
A silent stream delays its samples by the alignment window here as in the graph.  While no
action is taken the loop is the open loop: the same plant run and bit-identical residuals to the
offline pipeline (``tests``: ``test_closed_loop_fdi.py``).

:func:`reaction_benchmark` runs a set of faults on both trajectories with and without the
reaction and scores the runs on the plant's *true* signals (this module is evaluation code, like
:mod:`joint_fdi.evaluation.simulated_runs`; the FDI and the supervisor see measured signals
only): the link's deviation from the nominal reference ``|q* - q_d|`` after the onset (max,
RMS), the peak ``|tau_J*|`` and line current after the onset, the time from the onset to the
action, whether the
plant stayed finite.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import sys
import time

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.alignment import Aligner
from joint_fdi.core.detector import FdiCore
from joint_fdi.core.signals import G_CMD, G_IQ, G_SW, GROUP_INPUTS, GROUP_NAMES, INPUT_NAMES, N_RES
from joint_fdi.evaluation.simulated_runs import SIM_INPUTS, TOPIC_GROUP
from joint_fdi.core.isolation import braces
from joint_fdi.online.fault_management import (
    ReactionPolicy, Supervisor, load_policy, off_policy, policy_from_dict,
)


class ClosedLoopError(ValueError):
    """A closed-loop run or benchmark was asked for something impossible."""


def _slots() -> dict:
    """FDI input name -> (SimResult group, index in the loop's per-period vector)."""
    from joint_sim.controller import COMMAND_NAMES
    from joint_sim.plant.core import PERIOD_NAMES
    from joint_sim.sensors import MEAS_NAMES
    names = {'measured': MEAS_NAMES, 'period': PERIOD_NAMES, 'command': COMMAND_NAMES}
    return {inp: (grp, names[grp].index(key)) for inp, (grp, key) in SIM_INPUTS.items()}


class FdiSupervision:
    """The FDI and the supervisor as the offline loop's hooks (``SupervisionHooks``)."""

    def __init__(self, injector, core: FdiCore, supervisor: Supervisor, groups, n: int,
                 period_s: float, window_s: float) -> None:
        self.injector = injector
        self.core = core
        self.supervisor = supervisor
        self.policy = supervisor.policy
        self.groups = set(groups)
        self.aligner = Aligner(period_s, window_s, expected=tuple(sorted(self.groups)))
        self.ns = int(round(period_s * 1e9))
        self.n = n
        self.slots = _slots()
        self.residuals = np.full((n, N_RES), np.nan)
        self.flags = np.zeros((n, N_RES), dtype=bool)
        self.verdict = [''] * n
        #: per sample: the supervisor's action after that sample
        self.action = ['none'] * n
        #: per period: the action the controller was asked for
        self.requested = ['none'] * n
        #: (sample k, period k it was decided after, action, verdict) at every change
        self.changes: list[tuple[int, int, str, str]] = []
        self._log_pos = 0
        self._pending = 'none'
        self._applied = 'none'
        self._period = -1

    def before(self, k: int, t: float, ms: NDArray) -> None:
        from joint_sim.controller import request_action
        if self._pending != self._applied:
            request_action(ms, self._pending, **self.policy.safe_stop.values())
            self._applied = self._pending
        self.requested[k] = self._applied

    def after(self, k: int, t: float, meas: NDArray, cmd: NDArray, per: NDArray,
              trace: NDArray) -> None:
        self._period = k
        vec = {'measured': meas, 'period': per, 'command': cmd}
        log = self.injector.message_log
        out = []
        for _k, topic, stamp_k, values in log[self._log_pos:]:
            g = TOPIC_GROUP.get(topic)
            if g not in self.groups:
                continue
            gi = GROUP_NAMES.index(g)
            out += self.aligner.push(gi, stamp_k * self.ns, tuple(values[:len(GROUP_INPUTS[gi])]))
        self._log_pos = len(log)
        for gi in (G_SW, G_IQ, G_CMD):
            if GROUP_NAMES[gi] not in self.groups:
                continue
            vals = []
            for i in GROUP_INPUTS[gi]:
                grp, j = self.slots[INPUT_NAMES[i]]
                vals.append(float(vec[grp][j]))
            if gi == G_SW:
                vals += np.asarray(trace).T.ravel().tolist()     # leg-major, as on the wire
            out += self.aligner.push(gi, k * self.ns, tuple(vals))
        self._take(out)

    def finish(self) -> None:
        """Evaluate the samples still waiting in the aligner (end of the run)."""
        self._take(self.aligner.flush(), act=False)

    def _take(self, samples, act: bool = True) -> None:
        for s in samples:
            if not 0 <= s.k < self.n:
                continue
            r, f, v = self.core.step(s.t, s.u, s.valid, s.trace, code=s.code)
            self.residuals[s.k] = r
            self.flags[s.k] = f
            self.verdict[s.k] = v
            if not act:
                self.action[s.k] = self.supervisor.action
                continue
            before = self.supervisor.action
            a = self.supervisor.step(s.t, v)
            self.action[s.k] = a
            if a != before:
                self.changes.append((s.k, self._period, a, self.supervisor.decision.verdict))
            self._pending = a


@dataclass
class ClosedLoopResult:
    """A closed-loop run: the simulation, the online FDI and the supervisor's actions."""

    sim: object                      # joint_sim.simulate.SimResult (shorter if it diverged)
    residuals: NDArray[np.float64]   # (n, N_RES) per sample, NaN where not evaluated
    flags: NDArray[np.bool_]
    verdict: list
    action: list                     # per sample: the supervisor's action after it
    requested: list                  # per period: the action the controller was asked for
    changes: list                    # (sample k, decided after period k, action, verdict)
    diverged: bool = False
    policy: ReactionPolicy | None = None
    schedule: object = None
    extra: dict = field(default_factory=dict)

    @property
    def first_action(self) -> tuple | None:
        """``(sample k, period, action, verdict)`` of the first intervention, else warning.

        An intervention tolerates or stops safely; None if the supervisor never acted.
        """
        return next((c for c in self.changes if c[2] not in ('none', 'warn')),
                    next((c for c in self.changes if c[2] != 'none'), None))


def run_closed_loop(params, schedule=None, policy: ReactionPolicy | None = None,
                    duration_s: float | None = None, fdi_params=None, thresholds=None,
                    inputs=None) -> ClosedLoopResult:
    """Simulate with the fault ``schedule`` while the FDI and the supervisor run online.

    Parameters
    ----------
    params
        The joint's parameters (``joint_sim.params.JointParams``).
    schedule
        ``joint_faults.schedule.Schedule`` (None: fault-free).
    policy
        Reaction policy (None: :func:`joint_fdi.online.fault_management.off_policy`, never
        acts -- the open loop with the FDI watching).
    duration_s
        Simulated time in s (default ``params.sim.duration_s``).
    fdi_params, thresholds
        The FDI's parameters and thresholds (default: the shipped ones).
    inputs
        FDI input names to use (default all; e.g. the prototype set).
    """
    from joint_faults.schedule import Schedule
    from joint_fdi.core.params import load_fdi_params
    from joint_fdi.core.recording import from_signals
    from joint_fdi.core.thresholds import Thresholds
    from joint_sim.faults import Injector
    from joint_sim.simulate import simulate
    schedule = schedule if schedule is not None else Schedule()
    policy = policy if policy is not None else off_policy()
    fp = fdi_params if fdi_params is not None else load_fdi_params()
    thr = thresholds if thresholds is not None else Thresholds.load()
    names = list(SIM_INPUTS) if inputs is None else list(inputs)
    unknown = sorted(set(names) - set(SIM_INPUTS))
    if unknown:
        raise ClosedLoopError(f'unknown FDI input {unknown[0]!r} (known: {list(SIM_INPUTS)})')
    groups = from_signals(np.zeros(1), {nm: np.zeros(1) for nm in names}).groups
    dur = params.sim.duration_s if duration_s is None else float(duration_s)
    n = int(round(dur / params.dt_control_s))
    inj = Injector(params, schedule)
    hook = FdiSupervision(inj, FdiCore(fp, thr, groups), Supervisor(policy), groups, n,
                          params.dt_control_s, fp.processing.align_window_s)
    res = simulate(params, dur, faults=inj, supervisor=hook, allow_divergence=True)
    hook.finish()
    m = res.t.shape[0]
    return ClosedLoopResult(
        sim=res, residuals=hook.residuals[:m], flags=hook.flags[:m], verdict=hook.verdict[:m],
        action=hook.action[:m], requested=hook.requested[:m], changes=hook.changes,
        diverged=m < n, policy=policy, schedule=schedule)


# ============================================================================== benchmark
#: (label, fault spec without start) -- the magnitudes of
#: joint_fdi.evaluation.fault_cases.catalogue_cases
MOTOR_ENCODER_FAULTS = (
    ('sensor_offset theta_m 0.3 rad', {'kind': 'sensor_offset', 'target': 'theta_m',
                                       'magnitude': 0.3}),
    ('sensor_gain theta_m 1.5', {'kind': 'sensor_gain', 'target': 'theta_m', 'magnitude': 1.5}),
    ('sensor_hold theta_m', {'kind': 'sensor_hold', 'target': 'theta_m'}),
    ('sensor_zero theta_m', {'kind': 'sensor_zero', 'target': 'theta_m'}),
    ('encoder_line_loss theta_m A', {'kind': 'encoder_line_loss', 'target': 'theta_m',
                                     'aux': {'line': 0}}),
    ('cable_break motor_encoder', {'kind': 'cable_break', 'target': 'motor_encoder'}),
    ('sensor_drift theta_m 0.5 rad/s', {'kind': 'sensor_drift', 'target': 'theta_m',
                                        'magnitude': 0.5}),
)
SEVERE_FAULTS = (
    ('switch_short s1', {'kind': 'switch_short', 'target': 's1'}),
    ('phase_short ab', {'kind': 'phase_short', 'target': 'ab'}),
    ('winding_short ab 0.5', {'kind': 'winding_short', 'target': 'ab', 'magnitude': 0.5}),
    ('motor_blocked', {'kind': 'motor_blocked', 'target': 'motor'}),
    ('link_blocked', {'kind': 'link_blocked', 'target': 'link'}),
    ('gear_break', {'kind': 'gear_break', 'target': 'gear'}),
)
OTHER_FAULTS = (
    ('no fault', None),
    ('sensor_offset q 0.02 rad', {'kind': 'sensor_offset', 'target': 'q', 'magnitude': 0.02}),
)
BENCH_FAULTS = MOTOR_ENCODER_FAULTS + SEVERE_FAULTS + OTHER_FAULTS
#: (trajectory, onset s, duration s): the thesis sine; the prototype during its second move
BENCH_RUNS = (('thesis', 1.5, 3.0), ('prototype', 3.0, 4.5))


def _reference(params, t: NDArray[np.float64]) -> NDArray[np.float64]:
    from joint_sim.trajectories import reference, trajectory_kernel
    tk = trajectory_kernel(params.trajectory)
    return np.array([reference(tk, float(x))[0] for x in t])


def score(cl: ClosedLoopResult, params, onset_s: float) -> dict:
    """Figures of one run on the plant's true signals (evaluation only)."""
    from joint_sim.controller import MODE_NAMES
    res = cl.sim
    t = res.t
    after = t >= onset_s - 1e-9
    dev = np.abs(res.true['q'] - _reference(params, t))
    i_line = np.max(np.abs(np.stack([res.true[k] for k in ('i1', 'i2', 'i3')])), axis=0)
    fin = np.all(np.isfinite(dev)) and not cl.diverged
    first = cl.first_action
    early = [c for c in cl.changes if c[2] != 'none' and t[min(c[0], len(t) - 1)] < onset_s]
    d = {
        'max_dev_rad': float(np.max(dev[after])) if after.any() else math.nan,
        'rms_dev_rad': float(np.sqrt(np.mean(dev[after] ** 2))) if after.any() else math.nan,
        'peak_tau_j_nm': float(np.max(np.abs(res.true['tau_j'][after]))) if after.any()
        else math.nan,
        'peak_i_line_a': float(np.max(i_line[after])) if after.any() else math.nan,
        'finite': bool(fin),
        'simulated_s': float(t[-1] + params.dt_control_s) if t.size else 0.0,
        'first_action': first[2] if first else 'none',
        'first_verdict': first[3] if first else '',
        # the action applies from the period after the one it was decided in
        'action_delay_s': (float((first[1] + 1) * params.dt_control_s - onset_s)
                           if first else math.nan),
        'early_actions': len(early),
        'final_mode': MODE_NAMES[int(res.mode[-1])] if res.mode.size else 'normal',
        'actions': [[int(k), int(p), a, v] for k, p, a, v in cl.changes],
    }
    after_v = [v for v, a in zip(cl.verdict, after) if a and v]
    d['main_verdict'] = max(set(after_v), key=after_v.count) if after_v else ''
    return d


def reaction_benchmark(faults=BENCH_FAULTS, runs=BENCH_RUNS, policy: ReactionPolicy | None = None,
                       seed: int = 0, progress: bool = False) -> dict:
    """Each fault on each trajectory, without (``off``) and with (``on``) the reaction.

    Returns ``{'policy': ..., 'rows': [{'fault', 'trajectory', 'onset_s', 'off': figures,
    'on': figures}, ...], 'wall_s': ...}`` (figures of :func:`score`).
    """
    from joint_faults.schedule import Schedule
    from joint_sim.params import load_params
    pol = policy if policy is not None else load_policy()
    rows = []
    t0 = time.perf_counter()
    for traj, onset, dur in runs:
        params = load_params(overrides={'trajectory.kind': traj, 'sim.seed': seed})
        for label, spec in faults:
            faults_d = [] if spec is None else [dict(spec, id='bench', start_s=onset)]
            sched = Schedule.from_dict({'faults': faults_d})
            row = {'fault': label, 'trajectory': traj, 'onset_s': onset, 'duration_s': dur}
            for name, p in (('off', off_policy()), ('on', pol)):
                w0 = time.perf_counter()
                cl = run_closed_loop(params, sched, p, dur)
                row[name] = score(cl, params, onset)
                row[name]['wall_s'] = time.perf_counter() - w0
            rows.append(row)
            if progress:
                print(f'[{len(rows)}/{len(runs) * len(faults)}] {traj} {label}: '
                      f'{row["on"]["first_action"]}', file=sys.stderr, flush=True)
    return {'policy': pol.to_dict(), 'policy_source': pol.source, 'seed': seed,
            'rows': rows, 'wall_s': time.perf_counter() - t0}


def stop_counts(result: dict, policy: ReactionPolicy | None = None) -> dict:
    """Safe stops against what each run's true fault calls for (evaluation only).

    The truth's component (:func:`joint_fdi.evaluation.report.scenario_summary.
    expected_component`) and its rule in ``policy`` (default: the result's own): a *needless*
    stop is a safe stop in a run whose fault does not call for one (or has no fault); a
    *missed* stop, none where it does.  Rows whose label is not a benchmark fault are skipped.
    Returns ``{'runs', 'stops', 'needless', 'missed', 'needless_runs', 'missed_runs'}``.
    """
    from joint_fdi.evaluation.report.scenario_summary import expected_component
    pol = policy if policy is not None else policy_from_dict(result['policy'])
    spec_of = dict(BENCH_FAULTS)
    out = {'runs': 0, 'stops': 0, 'needless': 0, 'missed': 0, 'needless_runs': [],
           'missed_runs': []}
    for r in result['rows']:
        if r['fault'] not in spec_of:
            continue
        spec = spec_of[r['fault']]
        truth = expected_component(spec['kind'], spec['target']) if spec else ''
        wants = bool(truth) and pol.rule(truth).action == 'safe_stop'
        stopped = any(a[2] == 'safe_stop' for a in r['on']['actions'])
        label = f"{r['fault']} ({r['trajectory']})"
        out['runs'] += 1
        out['stops'] += stopped
        if stopped and not wants:
            out['needless'] += 1
            out['needless_runs'].append(label)
        if wants and not stopped:
            out['missed'] += 1
            out['missed_runs'].append(label)
    return out


def _f(x: float, scale: float = 1.0, fmt: str = '.2f') -> str:
    return 'n/a' if x is None or not math.isfinite(x) else format(x * scale, fmt)


def markdown(result: dict) -> str:
    """The benchmark as a Markdown table (angles in deg, delays in ms)."""
    head = ('| fault | trajectory | verdict -> action | delay (ms) | max dev off / on (deg) | '
            'RMS dev off / on (deg) | peak tau_J off / on (N m) | peak i off / on (A) | '
            'finite off / on | final mode |')
    lines = [head, '|' + '---|' * 10]
    deg = 180.0 / math.pi
    for r in result['rows']:
        off, on = r['off'], r['on']
        act = f'{braces(on["first_verdict"]) or "-"} -> {on["first_action"]}' \
            if on['first_action'] != 'none' else '- (none)'
        if on['early_actions']:
            act += f' ({on["early_actions"]} before the onset)'
        lines.append(
            f'| {r["fault"]} | {r["trajectory"]} | {act} | {_f(on["action_delay_s"], 1e3, ".0f")}'
            f' | {_f(off["max_dev_rad"], deg)} / {_f(on["max_dev_rad"], deg)}'
            f' | {_f(off["rms_dev_rad"], deg, ".3f")} / {_f(on["rms_dev_rad"], deg, ".3f")}'
            f' | {_f(off["peak_tau_j_nm"], 1, ".1f")} / {_f(on["peak_tau_j_nm"], 1, ".1f")}'
            f' | {_f(off["peak_i_line_a"], 1, ".1f")} / {_f(on["peak_i_line_a"], 1, ".1f")}'
            f' | {"yes" if off["finite"] else "no"} / {"yes" if on["finite"] else "no"}'
            f' | {on["final_mode"]} |')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``fdi_reaction_benchmark``."""
    ap = argparse.ArgumentParser(prog='fdi_reaction_benchmark', description=(
        'Offline closed loop with fault management: each fault on both trajectories with and '
        'without the reaction; prints a Markdown table.'))
    ap.add_argument('--policy', help='reaction policy YAML (default: the shipped one)')
    ap.add_argument('--json', help='also write the figures to this JSON file')
    ap.add_argument('--seed', type=int, default=0, help='noise seed')
    ap.add_argument('--faults', help='comma-separated substrings: only faults whose label '
                    'contains one of them')
    ap.add_argument('--trajectories', default='thesis,prototype',
                    help='comma-separated: thesis, prototype')
    args = ap.parse_args(argv)
    from joint_fdi.online.fault_management import ReactionError
    try:
        pol = load_policy(args.policy)
    except ReactionError as err:
        print(f'fdi_reaction_benchmark: {err}', file=sys.stderr)
        return 2
    faults = BENCH_FAULTS
    if args.faults:
        keys = [k.strip() for k in args.faults.split(',') if k.strip()]
        faults = tuple(f for f in BENCH_FAULTS if any(k in f[0] for k in keys))
        if not faults:
            print(f'fdi_reaction_benchmark: no fault matches {args.faults!r}', file=sys.stderr)
            return 2
    trajs = [s.strip() for s in args.trajectories.split(',') if s.strip()]
    runs = tuple(r for r in BENCH_RUNS if r[0] in trajs)
    if not runs or len(runs) != len(trajs):
        print(f'fdi_reaction_benchmark: trajectories must be among thesis, prototype; got '
              f'{args.trajectories!r}', file=sys.stderr)
        return 2
    result = reaction_benchmark(faults, runs, pol, args.seed, progress=True)
    result['stops'] = stop_counts(result, pol)
    print(markdown(result))
    st = result['stops']
    print(f'\nsafe stops: {st["stops"]} of {st["runs"]} runs with the reaction; needless '
          f'(the fault does not call for one): {st["needless"]}'
          + (f' ({", ".join(st["needless_runs"])})' if st['needless_runs'] else '')
          + f'; missed: {st["missed"]}'
          + (f' ({", ".join(st["missed_runs"])})' if st['missed_runs'] else ''))
    print(f'{len(result["rows"]) * 2} runs in {result["wall_s"]:.0f} s wall')
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1, allow_nan=True))
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
