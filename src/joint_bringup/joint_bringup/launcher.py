"""Start the joint graph as separate processes, run a scenario, stop everything, summarize.

This is what ``ros2 launch joint_bringup joint_graph.launch.py`` does for users with a ROS 2
install, for machines without ``ros2 launch``: it starts the recorder, the FDI node (joint_fdi's
``fdi``), the sensor publishers, the torque controller and the plant (each its console script,
in its own process group, on a private ROS_DOMAIN_ID), waits for the plant to finish the
scenario, stops the other processes with SIGINT (SIGKILL only after a bounded wait), checks that
the recorder got every published message, prints a summary and writes the plots from the
recorded bag.  With ``--reaction on`` it also starts joint_fdi's ``supervisor`` (fault
management: the FDI verdict -> an action) and the controller follows that action.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from joint_msgs_py.names import (
    NODE_CONTROLLER, NODE_FAULTS, NODE_FDI, NODE_SENSORS, NODE_SUPERVISOR, TOPIC_FDI_FLAGS,
)
from joint_msgs_py.bag import new_bag_path
from joint_msgs_py.bag.writer import COMPRESSIONS
from joint_msgs_py.interface import use_fastdds_profiles
from joint_sim.params import ParameterError, default_params_path, load_params

NODES = ('sensors', 'controller', 'plant')
#: how the nodes share processes: per grouping, the sets of nodes that run in one process
#: (``joint_container``, one executor); every other node has its own process.  The recorder
#: and the FDI, supervisor and fault service stay alone: their parameters (``params_file`` of
#: the recorder and of the FDI, say) would collide in one process's ``--ros-args``.
GROUPINGS = {
    'separate': (),
    'loop': (('sensors', 'controller', 'plant'),),
    # the recorder beside the loop too: its subscriptions are in-process readers of the loop's
    # ten topics per period (no shared-memory delivery each), and the FDI gets a core of its own
    'loop_recorder': (('recorder', 'sensors', 'controller', 'plant'),),
}
DEFAULT_GROUPING = 'loop'
#: real time: the recorder beside the loop, so that the FDI has a core of its own and keeps
#: up (graph_benchmark: FDI latency p99 of tens of ms instead of tens of seconds behind)
REALTIME_GROUPING = 'loop_recorder'
#: the recorder's chunk compressions (its ``compression`` parameter)
BAG_COMPRESSIONS = tuple(COMPRESSIONS)
_COUNT = re.compile(r'^(published|recorded) (\S+) (\d+)$')
_PLANT = re.compile(r'^plant: (.*)$')


def proc_nodes(proc: str) -> list[str]:
    """The nodes of a process named by :meth:`Graph.commands` (``a+b``: a container of both)."""
    return proc.split('+')


class LaunchError(RuntimeError):
    """A process of the graph could not be started or did not end as expected."""


@dataclass
class Proc:
    """One started process with its log file."""

    name: str
    popen: subprocess.Popen
    log: Path
    exit_code: int | None = None
    killed: bool = False


@dataclass
class RunSummary:
    """What a graph run produced."""

    bag: Path | None
    mode: str
    sim_s: float
    wall_s: float
    misses: int
    plant_line: str
    published: dict = field(default_factory=dict)
    recorded: dict = field(default_factory=dict)
    exit_codes: dict = field(default_factory=dict)
    killed: list = field(default_factory=list)
    cpu_s: dict = field(default_factory=dict)
    logs: dict = field(default_factory=dict)
    #: per process, the StreamExecutor's time budget [s] per part (``budget:`` lines; only
    #: when the processes ran with ``JOINT_GRAPH_BUDGET`` set, as graph_benchmark does)
    budget: dict = field(default_factory=dict)
    #: the FDI's latency from each sample's stamp (real time): n, p50_ms, p99_ms, max_ms
    fdi_latency: dict = field(default_factory=dict)
    #: wall time of the run itself [s]: the plant's tick 0 to its last period (``wall_s``
    #: adds the end: the readers' acknowledgements of the last samples)
    run_s: float = 0.0

    @property
    def factor(self) -> float:
        """Simulated seconds per wall second of the run (tick 0 to the last period)."""
        return self.sim_s / self.run_s if self.run_s > 0 else 0.0

    def node_log(self, node: str) -> Path:
        """The log file of the process that ran ``node`` (KeyError: no process ran it)."""
        return {n: log for proc, log in self.logs.items() for n in proc_nodes(proc)}[node]

    @property
    def node_exit_codes(self) -> dict:
        """Per node, its process's exit code (a process of several nodes gives each its own)."""
        return {n: c for proc, c in self.exit_codes.items() for n in proc_nodes(proc)}

    @property
    def lost(self) -> dict:
        """Messages published but not recorded, per topic (empty when lossless)."""
        if self.bag is None:
            return {}
        return {t: n - self.recorded.get(t, 0) for t, n in self.published.items()
                if self.recorded.get(t, 0) != n}


def _script(name: str) -> list[str]:
    exe = Path(sys.executable).parent / name
    if exe.exists():
        return [str(exe)]
    raise LaunchError(f'console script {name!r} not found next to {sys.executable}')


def _start(name: str, argv: list[str], env: dict, log_dir: Path) -> Proc:
    log = log_dir / f'{name}.log'
    fh = log.open('w')
    try:
        p = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=env,
                             start_new_session=True)
    except OSError as err:
        raise LaunchError(f'cannot start {name}: {err}') from err
    finally:
        fh.close()
    return Proc(name, p, log)


def stop(proc: Proc, timeout_s: float = 10.0) -> None:
    """SIGINT the process group, wait up to ``timeout_s``, then SIGKILL (recorded as killed)."""
    if proc.popen.poll() is None:
        try:
            os.killpg(proc.popen.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            proc.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.killed = True
            os.killpg(proc.popen.pid, signal.SIGKILL)
            proc.popen.wait(timeout=5.0)
    proc.exit_code = proc.popen.returncode


def cpu_seconds(pid: int) -> float:
    """User + system CPU time (s) a running process used so far (all its threads)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return float('nan')
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _parse_counts(log: Path, kind: str) -> dict:
    out = {}
    for line in log.read_text(errors='replace').splitlines():
        m = _COUNT.match(line.strip())
        if m and m.group(1) == kind:
            out[m.group(2)] = out.get(m.group(2), 0) + int(m.group(3))
    return out


def run_graph(duration_s: float, mode: str = 'lockstep', params_file: str | None = None,
              bag: str | Path | None = None, domain_id: int | None = None,
              timeout_s: float | None = None, log_dir: Path | None = None,
              clock_every: int = 1, faults: bool = True,
              scenario: str | Path | None = None, fdi: bool = True,
              reaction: bool = False, reactions_file: str | Path | None = None,
              spread_seed: int = -1, commissioning: str | Path | None = None,
              grouping: str | None = None, bag_compression: str = 'zstd') -> RunSummary:
    """Run the graph once; ``bag=None`` runs without the recorder.

    ``bag_compression``: the recorder's chunk compression (``zstd`` or ``none``).

    ``grouping`` (:data:`GROUPINGS`): which nodes share a process (``separate``: each its own;
    default :data:`DEFAULT_GROUPING` in lock-step, :data:`REALTIME_GROUPING` in real time).

    ``spread_seed`` >= 0 runs a plant drawn from the parameter envelope (the plant and sensor
    nodes' ``spread_seed``; the controller stays nominal); ``commissioning`` runs the FDI node
    on a commissioning folder (``fdi_commission --out``).

    ``faults`` starts the fault-injection service (``fault_manager``) with the optional
    ``scenario`` file; the plant starts only when the plant and sensor nodes hold the schedule.
    ``fdi`` starts the FDI node (``joint_fdi``, shipped parameters and thresholds); the plant
    waits for it too, and at the end it is stopped after the plant and the controller and
    before the recorder, so that it evaluates and publishes every sample.
    ``reaction`` starts the fault-management ``supervisor`` (policy ``reactions_file``, default
    the shipped one) after the FDI and runs the controller with ``reaction:=true`` (it follows
    the supervisor's action); the plant waits for the supervisor too; it is stopped after the
    FDI.
    """
    _check_options(duration_s, mode, faults, scenario, fdi, reaction, reactions_file)
    if grouping is None:
        grouping = REALTIME_GROUPING if mode == 'realtime' else DEFAULT_GROUPING
    if grouping not in GROUPINGS:
        raise LaunchError(f'grouping must be one of {", ".join(GROUPINGS)}, got {grouping!r}')
    pfile = str(params_file or default_params_path())
    load_params(pfile)                          # fail early with the field name
    if bag_compression not in BAG_COMPRESSIONS:
        raise LaunchError(f'bag_compression must be one of {", ".join(BAG_COMPRESSIONS)}, got '
                          f'{bag_compression!r}')
    bag_path = Path(bag) if bag is not None else None
    if bag_path is not None and bag_path.exists() and any(bag_path.iterdir()):
        raise LaunchError(f'bag folder {bag_path} exists and is not empty')
    if log_dir is None:
        log_dir = (bag_path.parent / f'{bag_path.name}.logs') if bag_path else \
            Path('bags') / 'logs'
    log_dir.mkdir(parents=True, exist_ok=True)
    if commissioning is not None:
        from joint_fdi.io.commissioning_folder import CommissioningError, load_commissioning
        try:
            load_commissioning(commissioning)       # fail early with the file named
        except CommissioningError as err:
            raise LaunchError(str(err)) from None
    if isinstance(spread_seed, bool) or not isinstance(spread_seed, int) or spread_seed < -1:
        raise LaunchError(f'spread_seed must be an integer >= -1, got {spread_seed!r}')
    graph = Graph(duration_s, mode, pfile, bag_path, clock_every, faults, scenario, fdi,
                  reaction, reactions_file, spread_seed,
                  str(Path(commissioning).resolve()) if commissioning is not None else '',
                  grouping, bag_compression)
    env = _environment(domain_id)
    limit = timeout_s if timeout_s is not None else \
        (60.0 + duration_s * (30.0 if mode == 'lockstep' else 1.5))
    procs: list[Proc] = []
    t0 = time.perf_counter()
    try:
        for name, argv in graph.commands():
            procs.append(_start(name, argv, env, log_dir))
        plant = procs[-1]
        _wait_for(plant, procs, limit, log_dir)
        # let the consumers drain what is still queued (real time: a backlog may exist)
        time.sleep(3.0 if mode == 'realtime' else 0.2)
        cpu = {p.name: cpu_seconds(p.popen.pid) for p in procs if p is not plant}
    finally:
        _stop_all(procs)
    return _summary(procs, graph, time.perf_counter() - t0, cpu)


def _check_options(duration_s: float, mode: str, faults: bool, scenario: str | Path | None,
                   fdi: bool, reaction: bool, reactions_file: str | Path | None) -> None:
    """Raise LaunchError for options that do not fit together or files that are not there."""
    if reaction and not fdi:
        raise LaunchError('the reaction needs the FDI (fdi=True)')
    if reactions_file is not None and not reaction:
        raise LaunchError('a reactions file needs reaction=True')
    if reactions_file is not None and not Path(reactions_file).is_file():
        raise LaunchError(f'reactions file {reactions_file} does not exist')
    if scenario is not None and not faults:
        raise LaunchError('a scenario needs the fault service (faults=True)')
    if scenario is not None:
        from joint_faults.catalogue import FaultError
        from joint_faults.schedule import Schedule
        try:
            Schedule.load(scenario)                 # fail early with the field name
        except FaultError as err:
            raise LaunchError(f'scenario {scenario}: {err}') from None
    if mode not in ('lockstep', 'realtime'):
        raise LaunchError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
    if not duration_s > 0:
        raise LaunchError(f'duration must be > 0 s, got {duration_s!r}')


def _environment(domain_id: int | None) -> dict:
    """The processes' environment: a private ROS_DOMAIN_ID, localhost discovery, Fast DDS."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id if domain_id is not None else 100 + os.getpid() % 100)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    use_fastdds_profiles(env)
    return env


@dataclass(frozen=True)
class Graph:
    """What one run starts: the processes and their parameters."""

    duration_s: float
    mode: str
    params_file: str
    bag: Path | None
    clock_every: int
    faults: bool
    scenario: str | Path | None
    fdi: bool
    reaction: bool
    reactions_file: str | Path | None
    spread_seed: int = -1
    commissioning: str = ''
    grouping: str = 'separate'
    bag_compression: str = 'zstd'

    def commands(self) -> list[tuple[str, list[str]]]:
        """``(name, argv)`` of every process in start order; the plant's is the last one.

        A process of several nodes (:data:`GROUPINGS`) is named after them (``a+b``) and runs
        ``joint_container`` with the union of their ROS arguments.
        """
        out = self.node_commands()
        for group in GROUPINGS[self.grouping]:
            members = [(n, a) for n, a in out if n in group]
            if len(members) < 2:
                continue
            at = max(i for i, (n, _) in enumerate(out) if n in group)
            merged = (('+'.join(n for n, _ in members),
                       _script('joint_container') + [n for n, _ in members] + ['--ros-args'] +
                       _merged_ros_args([a for _, a in members])))
            out = [c for c in out[:at] if c[0] not in group] + [merged] + out[at + 1:]
        return out

    def node_commands(self) -> list[tuple[str, list[str]]]:
        """``(node, argv)`` of every node in its own process, in start order; plant last."""
        observers = ['-p', f'observers:={1 if self.bag is not None else 0}']
        common = ['--ros-args', '--params-file', self.params_file, *observers]
        out = []
        if self.bag is not None:
            out.append(('recorder', _script('recorder') + [
                '--ros-args', '-p', f'bag_path:={self.bag}', '-p',
                f'params_file:={self.params_file}', '-p',
                f'compression:={self.bag_compression}']))
        if self.fdi:
            # its times come from the message stamps (no /clock); its own parameter files
            out.append(('fdi', _script('fdi') + ['--ros-args', *observers] + (
                ['-p', f'commissioning:={self.commissioning}'] if self.commissioning else [])))
        if self.reaction:
            out.append(('supervisor', _script('supervisor') + ['--ros-args', *observers] + (
                ['-p', f'reactions_file:={Path(self.reactions_file).resolve()}']
                if self.reactions_file is not None else [])))
        # sensors and controller take every time from the message stamps: no use_sim_time, so
        # they need no /clock subscription (each one costs a message per period)
        wait = ['-p', 'wait_faults:=true'] if self.faults else []
        spread = ['-p', f'spread_seed:={self.spread_seed}'] if self.spread_seed >= 0 else []
        if self.faults:
            out.append(('fault_manager', _script('fault_manager') + ['--ros-args', *observers] + (
                ['-p', f'scenario_file:={Path(self.scenario).resolve()}']
                if self.scenario else [])))
        out.append(('sensors', _script('sensors') + common + wait + spread))
        out.append(('controller', _script('controller') + common + (
            ['-p', 'reaction:=true'] if self.reaction else [])))
        out.append(('plant', _script('plant') + common + wait + spread + [
            '-p', f'mode:={self.mode}', '-p', f'duration_s:={float(self.duration_s)}',
            '-p', f'wait_for:=[{",".join(self.awaited())}]',
            '-p', f'clock_every_periods:={int(self.clock_every)}'] + self.pacing()))
        return out

    def pacing(self) -> list[str]:
        """The plant's pacing arguments: with the reaction in lock-step, the FDI's flags.

        The supervisor's action changes the joint, so the plant time at which it takes effect
        must not depend on how far the FDI has fallen behind the loop (the load of the
        machine): the plant sends sample k only once the FDI has flagged sample k - 10.
        """
        if self.reaction and self.mode == 'lockstep':
            return ['-p', f'pace_topic:={TOPIC_FDI_FLAGS}']
        return []

    def awaited(self) -> list[str]:
        """The nodes the plant waits for (their announcements on /joint/ready)."""
        return [NODE_SENSORS, NODE_CONTROLLER] + ([NODE_FAULTS] if self.faults else []) + (
            [NODE_FDI] if self.fdi else []) + ([NODE_SUPERVISOR] if self.reaction else [])


def _merged_ros_args(argvs: list[list[str]]) -> list[str]:
    """The ROS arguments of several nodes' command lines for one process, each once.

    ``-p name:=value`` twice with different values cannot be given to one process: LaunchError.
    """
    out: list[str] = []
    seen: set[tuple[str, str]] = set()
    params: dict[str, str] = {}
    for argv in argvs:
        args = argv[argv.index('--ros-args') + 1:]
        for flag, value in zip(args[::2], args[1::2]):
            if flag == '-p':
                key, _, val = value.partition(':=')
                if params.setdefault(key, val) != val:
                    raise LaunchError(f'parameter {key} differs between the nodes of one process '
                                      f'({params[key]} and {val})')
            if (flag, value) not in seen:
                seen.add((flag, value))
                out += [flag, value]
    return out


def _ended_early(procs: list[Proc], plant: Proc) -> None:
    """Raise LaunchError if a process other than the plant has ended."""
    for p in procs:
        if p is not plant and p.popen.poll() is not None:
            raise LaunchError(f'{p.name} ended early (exit {p.popen.returncode}); see {p.log}')


def _wait_for(plant: Proc, procs: list[Proc], limit_s: float, log_dir: Path) -> None:
    """Wait (at most ``limit_s``) until the plant ends; LaunchError if another one ends first."""
    deadline = time.perf_counter() + limit_s
    while plant.popen.poll() is None:
        _ended_early(procs, plant)
        if time.perf_counter() > deadline:
            raise LaunchError(f'plant did not finish within {limit_s:.0f} s; logs in {log_dir}')
        time.sleep(0.05)
    _ended_early(procs, plant)


def _stop_all(procs: list[Proc]) -> None:
    """Stop the producers first, then the consumers that drain, the recorder last.

    The FDI takes what is queued, evaluates the last samples and waits for their acks; the
    recorder, stopped last, drains everything.
    """
    last = ('fdi', 'supervisor', 'recorder')
    for p in [p for p in procs if not set(proc_nodes(p.name)) & set(last)]:
        stop(p)
    for name in last:
        for p in [p for p in procs if name in proc_nodes(p.name)]:
            stop(p, timeout_s=30.0 if name == 'fdi' else 10.0)


def _summary(procs: list[Proc], graph: Graph, wall_s: float, cpu: dict) -> RunSummary:
    """The run's summary from the processes' logs (their ``published``/``plant:`` lines)."""
    plant = procs[-1]
    published: dict = {}
    for p in procs:
        if p.name != 'recorder':           # a container's nodes print their own counts
            for t, n in _parse_counts(p.log, 'published').items():
                published[t] = published.get(t, 0) + n
    recorded = {}
    for p in procs:
        if 'recorder' in proc_nodes(p.name) and graph.bag is not None:
            recorded = _parse_counts(p.log, 'recorded')
    plant_line = ''
    misses = 0
    sim_s = 0.0
    run_s = 0.0
    for line in plant.log.read_text(errors='replace').splitlines():
        m = _PLANT.match(line.strip())
        if m:
            plant_line = m.group(1)
            kv = dict(zip(plant_line.split()[::2], plant_line.split()[1::2]))
            misses = int(kv.get('misses', 0))
            sim_s = int(kv.get('periods', 0)) / load_params(graph.params_file).controller.rate_hz
            wall_s = float(kv.get('wall_s', wall_s))
            run_s = float(kv.get('run_s', wall_s))
    cpu[plant.name] = _plant_cpu(plant.log)      # the plant's process (and its container's)
    budget, latency = {}, {}
    for p in procs:
        for line in p.log.read_text(errors='replace').splitlines():
            if line.startswith('budget: '):
                kv = line[len('budget: '):].split()
                budget[p.name] = {k[:-2] if k.endswith('_s') else k: float(v)
                                  for k, v in zip(kv[::2], kv[1::2])}
            elif line.startswith('fdi: stamp_latency '):
                latency = {k: float(v) for k, v in (
                    item.split('=') for item in line.split()[2:])}
    return RunSummary(bag=graph.bag, mode=graph.mode, sim_s=sim_s, wall_s=wall_s,
                      misses=misses, plant_line=plant_line, published=published,
                      recorded=recorded, exit_codes={p.name: p.exit_code for p in procs},
                      killed=[p.name for p in procs if p.killed], cpu_s=cpu,
                      logs={p.name: p.log for p in procs}, budget=budget,
                      fdi_latency=latency, run_s=run_s)


def _plant_cpu(log: Path) -> float:
    for line in log.read_text(errors='replace').splitlines():
        if line.startswith('plant: ') and ' cpu_s ' in line:
            return float(line.split(' cpu_s ')[1].split()[0])
    return float('nan')


def print_summary(s: RunSummary) -> None:
    """Human-readable summary of a run."""
    print(f'mode {s.mode}: {s.sim_s:.3f} s simulated in {s.run_s:.3f} s wall '
          f'({s.factor:.2f}x real time), deadline misses {s.misses}; end of run '
          f'(acknowledgements) {max(s.wall_s - s.run_s, 0.0):.3f} s')
    if s.mode == 'realtime':
        words = s.plant_line.split()
        periods = int(dict(zip(words[::2], words[1::2])).get('periods', 0))
        print(f'deadlines (command of period k at the plant before tick k+1): '
              f'{periods - s.misses} of {periods} met'
              + (f' ({100 * (1 - s.misses / periods):.3f} %)' if periods else '')
              + f'; plant: {s.plant_line}')
        if s.fdi_latency:
            lat = s.fdi_latency
            print(f'FDI latency, sample stamp -> flags published: p50 {lat["p50_ms"]:.3f} ms, '
                  f'p99 {lat["p99_ms"]:.3f} ms, max {lat["max_ms"]:.3f} ms '
                  f'({int(lat["n"])} samples)')
    print(f'{"topic":40s} {"published":>10s} {"recorded":>10s}')
    for t in sorted(set(s.published) | set(s.recorded)):
        rec = s.recorded.get(t, '-') if s.bag is not None else '-'
        print(f'{t:40s} {s.published.get(t, "-")!s:>10s} {rec!s:>10s}')
    print('CPU (s): ' + ', '.join(f'{k} {v:.2f}' for k, v in s.cpu_s.items()))
    print(f'exit codes: {s.exit_codes}' + (f'; SIGKILLed: {s.killed}' if s.killed else ''))
    if s.bag is not None:
        print(f'bag: {s.bag}' + ('  (lossless)' if not s.lost else f'  LOST: {s.lost}'))


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``run_graph`` (the main job)."""
    ap = argparse.ArgumentParser(prog='run_graph', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=3.0, help='simulated time in s')
    ap.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    ap.add_argument('--params', help='ROS 2 parameter YAML (default: the reference joint)')
    ap.add_argument('--bag', help='bag folder (default: bags/<date>_<time>_<mode>)')
    ap.add_argument('--no-record', action='store_true', help='run without the recorder')
    ap.add_argument('--bag-compression', choices=BAG_COMPRESSIONS, default='zstd',
                    help='chunk compression of the bag (default zstd, about 4x smaller)')
    ap.add_argument('--no-plots', action='store_true', help='do not write the figures')
    ap.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID (default: 100 + pid %% 100)')
    ap.add_argument('--clock-every', type=int, default=1,
                    help='publish /clock every N control periods (default 1 = 1 kHz)')
    ap.add_argument('--scenario', help='fault scenario YAML loaded by the fault service')
    ap.add_argument('--no-faults', action='store_true',
                    help='run without the fault-injection service')
    ap.add_argument('--no-fdi', action='store_true', help='run without the FDI node')
    ap.add_argument('--reaction', choices=('off', 'on'), default='off',
                    help='fault management: the supervisor maps the FDI verdict to an action '
                    '(warn, tolerate the motor encoder, safe stop) that the controller carries '
                    'out (default off)')
    ap.add_argument('--reactions', help='reaction policy YAML for --reaction on (default: '
                    "joint_fdi's config/fdi_reactions.yaml)")
    ap.add_argument('--spread-seed', type=int, default=-1,
                    help='plant drawn from the parameter envelope with this seed (-1: nominal)')
    ap.add_argument('--commissioning', help='commissioning folder for the FDI node '
                    '(fdi_commission --out)')
    ap.add_argument('--grouping', choices=tuple(GROUPINGS), default=None,
                    help='which nodes share a process: separate (each its own), loop (plant, '
                    'sensors and controller in one joint_container; the lock-step default), '
                    'loop_recorder (the recorder with them; the real-time default)')
    args = ap.parse_args(argv)
    bag = None if args.no_record else (args.bag or str(new_bag_path(args.mode)))
    try:
        summary = run_graph(args.duration, args.mode, args.params, bag, args.domain_id,
                            clock_every=args.clock_every, faults=not args.no_faults,
                            scenario=args.scenario, fdi=not args.no_fdi,
                            reaction=args.reaction == 'on', reactions_file=args.reactions,
                            spread_seed=args.spread_seed, commissioning=args.commissioning,
                            grouping=args.grouping, bag_compression=args.bag_compression)
    except (LaunchError, ParameterError) as err:
        print(f'run_graph: {err}', file=sys.stderr)
        return 1
    print_summary(summary)
    bad = [n for n, c in summary.exit_codes.items() if c not in (0, None)]
    if summary.bag is not None and not args.no_plots:
        from joint_sim.bagdata import result_from_bag
        from joint_sim.plots import write_thesis_figures
        res = result_from_bag(summary.bag)
        for p in write_thesis_figures(res, summary.bag.parent / f'{summary.bag.name}.plots'):
            print(f'wrote {p}')
    if bad or summary.lost or summary.killed:
        print(f'run_graph: problems: exit codes {bad}, lost {summary.lost}, '
              f'killed {summary.killed}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
