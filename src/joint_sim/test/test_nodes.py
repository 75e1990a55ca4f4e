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
])
def test_plant_refuses_bad_parameters(ctx, name, value, message):
    with pytest.raises(ParameterError, match=message):
        PlantNode(context=ctx, parameter_overrides=[Parameter(name, value=value)])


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
    assert probe[-2:] == [('drain', 'EventsExecutor', True), 'close']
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
    assert probe[-4:] == [('drain idle', 'EventsExecutor'), ('drain', 'EventsExecutor', True),
                          'close idle', 'close']
    # a node that cannot be built: exit code 2, the ones built before are closed
    def broken(**_kwargs):
        raise ParameterError('broken: no such joint')
    probe.clear()
    code = run_many([Component(_Idle, 'idle'), Component(broken, 'broken', (ParameterError,))],
                    ['container'])
    assert code == 2 and probe == ['close idle']
