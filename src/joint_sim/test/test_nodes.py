"""The joint_sim nodes as classes any process can host, and the one main loop that runs them.

Each test builds its nodes in a private ``rclpy.context.Context`` on its own ROS_DOMAIN_ID with
``parameter_overrides`` (no process-wide rclpy.init, no signal handler of a node); the main loop
(:func:`joint_sim.nodes.common.run`) is run in this process with small test nodes.
"""
from __future__ import annotations

from collections.abc import Iterator
import os
import signal
import time

import numpy as np
from numpy.testing import assert_array_equal
import pytest
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
import yaml

from joint_msgs_py import names
from joint_msgs_py.bag import BagError, bag_info
from joint_msgs_py.testing.ros import private_context
from joint_sim.controller import ACTION_MODES
from joint_sim.nodes.common import run
from joint_sim.nodes.controller_node import ControllerNode
from joint_sim.nodes.plant_node import PlantNode
from joint_sim.nodes.recorder_node import RecorderNode
from joint_sim.nodes.sensors_node import SensorsNode
from joint_sim.params import ParameterError, load_params
from joint_sim.plant.core import TRUE_NAMES
from joint_sim.simulate import simulate
from joint_sim.stepping import Lockstep, Realtime

#: this file's ROS_DOMAIN_ID (the graph tests of tests/ use 1..231)
DOMAIN = 232
GRAPH_TIMEOUT_S = 60.0


@pytest.fixture
def ctx() -> Iterator[Context]:
    with private_context(DOMAIN) as context:
        yield context


def test_plant_takes_its_name_and_parameter_overrides(ctx):
    plant = PlantNode(context=ctx, node_name='plant_b', parameter_overrides=[
        Parameter('mode', value='realtime'), Parameter('duration_s', value=0.25)])
    try:
        assert plant.get_name() == 'plant_b'
        assert isinstance(plant.sched, Realtime) and plant.sched.n_periods == 250
    finally:
        plant.destroy_node()
    plant = PlantNode(context=ctx)
    try:
        assert plant.get_name() == names.NODE_PLANT and isinstance(plant.sched, Lockstep)
        assert plant.wait_for == {names.NODE_SENSORS, names.NODE_CONTROLLER}
    finally:
        plant.destroy_node()


@pytest.mark.parametrize(('name', 'value', 'message'), [
    ('mode', 'fast', "mode must be 'lockstep' or 'realtime'"),
    ('command_timeout_s', 0.0, 'command_timeout_s must be > 0 s'),
    ('clock_every_periods', 0, 'clock_every_periods must be >= 1'),
    ('duration_s', -1.0, 'duration_s must be >= 0 s'),
    ('start_timeout_s', -1.0, 'start_timeout_s must be >= 0 s'),
])
def test_plant_refuses_bad_parameters(ctx, name, value, message):
    with pytest.raises(ParameterError, match=message):
        PlantNode(context=ctx, parameter_overrides=[Parameter(name, value=value)])


def test_a_plant_whose_graph_does_not_come_up_ends_the_run_loudly(ctx, capfd):
    """A node the plant waits for never announces itself (it ended, or was never started):
    after start_timeout_s the plant says what is missing and finishes with exit code 1, so
    the launch ends instead of waiting for ever; the timeout is fixed for the run."""
    plant = PlantNode(context=ctx, node_name='plant_alone', parameter_overrides=[
        Parameter('start_timeout_s', value=0.3), Parameter('wait_for', value=['nobody'])])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(plant)
    try:
        result = plant.set_parameters([Parameter('start_timeout_s', value=10.0)])[0]
        assert not result.successful and plant.start_timeout_s == 0.3
        end = time.monotonic() + GRAPH_TIMEOUT_S
        while not plant.finished and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert plant.finished and not plant.started and plant.exit_code == 1
        assert plant.k == 0
        err = capfd.readouterr().err
        assert 'did not come up within start_timeout_s = 0.3 s' in err
        assert f'still missing: nobody on {names.TOPIC_READY}' in err
    finally:
        ex.remove_node(plant)
        plant.destroy_node()


def test_sensors_and_controller_take_their_name(ctx):
    sensors = SensorsNode(context=ctx, node_name='sensors_b')
    controller = ControllerNode(context=ctx, node_name='controller_b', parameter_overrides=[
        Parameter('reaction', value=True)])
    try:
        assert (sensors.get_name(), controller.get_name()) == ('sensors_b', 'controller_b')
        assert controller.reaction and names.TOPIC_JOINT_TORQUE in controller.inputs
    finally:
        sensors.destroy_node()
        controller.destroy_node()


def test_controller_has_a_mode_for_every_action_the_supervisor_sends():
    assert set(ACTION_MODES) == set(names.FDI_ACTIONS)


def test_recorder_needs_a_bag_path_and_closes_an_empty_bag(ctx, tmp_path, capsys):
    with pytest.raises(BagError, match='bag_path is required'):
        RecorderNode(context=ctx)
    rec = RecorderNode(context=ctx, node_name='recorder_b', parameter_overrides=[
        Parameter('bag_path', value=str(tmp_path / 'bag')), Parameter('discover', value=False)])
    try:
        rec.drain(None)
        rec.close()
    finally:
        rec.destroy_node()
    summary = yaml.safe_load((tmp_path / 'bag' / 'record_summary.yaml').read_text())
    assert summary['message_count'] == 0
    assert bag_info(tmp_path / 'bag').message_count == 0
    assert f'recorded {names.TOPIC_CLOCK} 0' in capsys.readouterr().out


def test_plant_sensors_and_controller_in_one_executor(ctx, capsys):
    """The lock-step graph as three node classes of one process: the offline run, bit for bit."""
    duration_s = 0.02
    plant = PlantNode(context=ctx, parameter_overrides=[Parameter('duration_s', value=duration_s)])
    nodes = [plant, SensorsNode(context=ctx), ControllerNode(context=ctx)]
    executor = SingleThreadedExecutor(context=ctx)
    for node in nodes:
        executor.add_node(node)
    try:
        deadline = time.monotonic() + GRAPH_TIMEOUT_S
        while not plant.finished and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert plant.finished, 'the in-process graph did not finish'
        assert (plant.exit_code, plant.k, plant.misses) == (0, 20, 0)
        assert nodes[1].count == 20 and nodes[2].count == 20
        off = simulate(load_params(), duration_s)
        assert_array_equal(plant.plant.true, np.array([off.true[n][-1] for n in TRUE_NAMES]))
        plant.close()
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
    assert 'plant: mode lockstep periods 20 misses 0 ' in capsys.readouterr().out


# ----------------------------------------------------------------------------- the main loop
class _Probe(Node):
    """A node for the main loop: publishes once, then ends (``finished``) or raises SIGINT."""

    events: list = []

    def __init__(self, *, context: Context | None = None, node_name: str = 'run_probe',
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        self.how = self.declare_parameter('how', 'finish').value
        self.count = self.declare_parameter('count', 1).value
        if self.how not in ('finish', 'sigint'):
            raise ParameterError(f'how must be finish or sigint, got {self.how!r}')
        self.pub = self.create_publisher(String, '/run_probe/out', 10)
        self.finished = False
        self.exit_code = 3 if self.how == 'finish' else 0
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        self.pub.publish(String(data='x'))
        self.events.append('tick')
        if self.how == 'finish':
            self.finished = True
        else:
            os.kill(os.getpid(), signal.SIGINT)

    def drain(self, executor) -> None:
        self.events.append(('drain', type(executor).__name__, self.context.ok()))

    def close(self) -> None:
        self.events.append('close')


@pytest.fixture
def probe(monkeypatch) -> Iterator[list]:
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN))
    _Probe.events = []
    yield _Probe.events


def test_run_ends_when_the_node_finishes_then_drains_and_closes(probe):
    code = run(_Probe, ['run_probe'], prog='probe', executor=SingleThreadedExecutor,
               drain=_Probe.drain)
    assert code == 3                                        # the node's exit_code
    assert probe[0] == 'tick'
    assert probe[-2:] == [('drain', 'SingleThreadedExecutor', True), 'close']


def test_run_stops_on_sigint_drains_and_restores_the_handler(probe):
    before = signal.getsignal(signal.SIGINT)
    code = run(_Probe, ['run_probe', '--ros-args', '-p', 'how:=sigint'], prog='probe',
               drain=_Probe.drain)
    assert code == 0
    assert probe[-2:] == [('drain', 'StreamExecutor', True), 'close']
    assert signal.getsignal(signal.SIGINT) is before


@pytest.mark.parametrize(('args', 'reason'), [
    (['-p', 'how:=never'], 'how must be finish or sigint'),      # the node's own check
    (['-p', 'count:=many'], 'count'),                           # rclpy's type check
])
def test_run_refuses_bad_parameters_with_exit_code_2(probe, capsys, args, reason):
    assert run(_Probe, ['run_probe', '--ros-args', *args], prog='probe') == 2
    err = capsys.readouterr().err
    assert err.startswith('probe: invalid parameters: ') and reason in err
    assert probe == []                                          # never built, never closed


def test_run_refuses_unknown_ros_arguments_with_exit_code_2(probe, capsys):
    assert run(_Probe, ['run_probe', '--ros-args', '--no-such-flag'], prog='probe') == 2
    assert capsys.readouterr().err.startswith('probe: invalid ROS arguments: ')
    assert probe == []


class _Idle(_Probe):
    """A node that never finishes on its own (as the sensors and the controller)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(node_name='idle_probe', **kwargs)
        self.exit_code = 0

    def _tick(self) -> None:
        self.events.append('idle')

    def drain(self, executor) -> None:
        self.events.append(('drain idle', type(executor).__name__))

    def close(self) -> None:
        self.events.append('close idle')


def test_run_many_spins_its_nodes_in_one_executor_until_one_finishes(probe):
    """The finishing node ends the process; every node drains, then every node closes."""
    from joint_msgs_py.node_tools import Component, run_many
    code = run_many([Component(_Idle, 'idle', drain=_Idle.drain),
                     Component(_Probe, 'probe', drain=_Probe.drain)], ['container'])
    assert code == 3                                        # the first non-zero exit code
    assert 'tick' in probe
    assert probe[-4:] == [('drain idle', 'StreamExecutor'), ('drain', 'StreamExecutor', True),
                          'close idle', 'close']
    # a node that cannot be built: exit code 2, the ones built before are closed
    def broken(**_kwargs):
        raise ParameterError('broken: no such joint')
    probe.clear()
    code = run_many([Component(_Idle, 'idle'), Component(broken, 'broken', (ParameterError,))],
                    ['container'])
    assert code == 2 and probe == ['close idle']


class _Pacer(Node):
    """Stands in for the FDI: echoes each true-signal sample's stamp on its flags topic, once
    ``open``; the samples it has seen (their stamps, ns)."""

    def __init__(self, *, context: Context) -> None:
        from joint_msgs_py import interface as itf
        super().__init__('pacer', context=context)
        self.itf = itf
        self.open = False
        self.seen: list[int] = []
        self.backlog: list[int] = []
        self.pub = self.create_publisher(itf.JointState, itf.TOPIC_FDI_FLAGS, itf.QOS_STREAM)
        self.create_subscription(itf.JointState, itf.TOPIC_TRUE_SIGNALS, self._on_true,
                                 itf.QOS_STREAM)

    def _on_true(self, msg) -> None:
        self.seen.append(self.itf.stamp_ns(msg.header.stamp))
        self.backlog.append(self.seen[-1])
        if self.open:
            self.release()

    def release(self) -> None:
        """Open: echo every stamp seen so far, and each one from now on."""
        self.open = True
        while self.backlog:
            self.pub.publish(self.itf.named_vector_msg(self.backlog.pop(0), ['x'], [0.0]))


def _paced_graph(ctx, duration_s, lag, timeout_s=2.0):
    plant = PlantNode(context=ctx, parameter_overrides=[
        Parameter('duration_s', value=duration_s),
        Parameter('pace_topic', value=names.TOPIC_FDI_FLAGS),
        Parameter('pace_lag_periods', value=lag), Parameter('command_timeout_s', value=timeout_s)])
    pacer = _Pacer(context=ctx)
    nodes = [plant, SensorsNode(context=ctx), ControllerNode(context=ctx), pacer]
    executor = SingleThreadedExecutor(context=ctx)
    for node in nodes:
        executor.add_node(node)
    return plant, pacer, nodes, executor


def _spin(executor, until, limit_s):
    deadline = time.monotonic() + limit_s
    while not until() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)


def test_a_paced_plant_waits_for_its_pacing_topic_and_still_runs_the_offline_loop(ctx):
    """Lock-step paced by a slower reader: no sample goes out before the reader has reached
    the sample ``pace_lag_periods`` earlier; the run is still the offline one, bit for bit."""
    duration_s, lag = 0.03, 5
    plant, pacer, nodes, executor = _paced_graph(ctx, duration_s, lag)
    try:
        _spin(executor, lambda: len(pacer.seen) >= lag and plant.pending is not None, 20.0)
        _spin(executor, lambda: False, 0.3)           # the pacer stays closed: nothing moves
        assert pacer.seen == [k * 1_000_000 for k in range(lag)] and plant.pending == lag
        pacer.release()
        _spin(executor, lambda: plant.finished, GRAPH_TIMEOUT_S)
        assert plant.finished and plant.misses == 0 and plant.pace_waits >= 1
        assert not plant.pace_stalled
        off = simulate(load_params(), duration_s)
        assert_array_equal(plant.plant.true, np.array([off.true[n][-1] for n in TRUE_NAMES]))
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()


def test_a_paced_plant_goes_on_when_its_pacing_topic_stays_silent(ctx):
    """The pacing reader stalls for longer than command_timeout_s: the plant warns, stops
    pacing (``pace_stalled``), and finishes the run without a missed command."""
    plant, pacer, nodes, executor = _paced_graph(ctx, 0.02, 3, timeout_s=0.2)
    try:
        _spin(executor, lambda: plant.finished, GRAPH_TIMEOUT_S)
        assert plant.finished and plant.pace_stalled and plant.misses == 0
        assert plant.k == 20
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()


def test_the_pacing_parameters_are_checked(ctx):
    for overrides, reason in (([Parameter('pace_topic', value='/no/such')], 'not a topic'),
                              ([Parameter('pace_lag_periods', value=0)], 'must be >= 1')):
        with pytest.raises(ParameterError, match=reason):
            PlantNode(context=ctx, parameter_overrides=overrides)
