"""Every node of the graph is a class that any process can host (as a component container does).

The nodes are built in a private ``rclpy.context.Context`` with ``parameter_overrides`` and spun
together in one executor: the fault service, the plant, the sensors, the controller and the FDI
run a lock-step scenario in this process, and the FDI's drain hook (what its main loop calls at
shutdown) releases the samples its aligner still holds.
"""
from __future__ import annotations

from collections.abc import Iterator

import pytest
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from joint_faults.catalogue import FaultError
from joint_faults.nodes.fault_manager import FaultManager
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.nodes.fdi_node import FdiNode, FdiNodeError
from joint_fdi.nodes.play_node import PlayNode
from joint_fdi.nodes.supervisor_node import SupervisorNode
from joint_fdi.online.fault_management import ReactionError
from joint_fdi.online.live_pipeline import LiveFdi
from joint_msgs_py import interface as itf
from joint_msgs_py.testing.ros import private_context, spin_until
from joint_sim.nodes.controller_node import ControllerNode
from joint_sim.nodes.plant_node import PlantNode
from joint_sim.nodes.sensors_node import SensorsNode

DOMAIN = 205
TIMEOUT_S = 60.0


@pytest.fixture
def ctx() -> Iterator[Context]:
    with private_context(DOMAIN) as context:
        yield context


def _spin(executor, cond, timeout_s: float = TIMEOUT_S) -> bool:
    return spin_until(executor, cond, timeout_s)


def test_fdi_diagnostic_groups_are_the_interface_ones():
    """The live FDI builds exactly the groups whose topics the interface names, in order."""
    diag = LiveFdi(load_fdi_params(), Thresholds.load()).diagnostics()
    assert tuple(diag) == itf.FDI_DIAGNOSTIC_GROUPS
    assert itf.FDI_DIAGNOSTIC_TOPICS == tuple(f'{itf.TOPIC_FDI_DIAGNOSTICS}/{g}' for g in diag)


@pytest.mark.parametrize(('cls', 'name', 'overrides', 'error', 'message'), [
    (FaultManager, 'joint_faults', [('scenario_file', '/nonexistent/scenario.yaml')],
     FaultError, 'scenario_file'),
    (FdiNode, 'joint_fdi', [('inputs', ['/joint/true/signals'])], FdiNodeError,
     'not an FDI input topic'),
    (SupervisorNode, 'joint_supervisor', [('reactions_file', '/nonexistent/reactions.yaml')],
     ReactionError, 'reactions.yaml'),
])
def test_node_classes_take_name_and_overrides(ctx, cls, name, overrides, error, message):
    node = cls(context=ctx)
    renamed = cls(context=ctx, node_name=f'{name}_b')
    try:
        assert (node.get_name(), renamed.get_name()) == (name, f'{name}_b')
    finally:
        node.destroy_node()
        renamed.destroy_node()
    with pytest.raises(error, match=message):
        cls(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in overrides])


def test_play_node_ends_with_exit_code_1_when_its_readers_never_come(ctx, capsys):
    play = PlayNode([], {}, 1.0, start_timeout_s=0.2, context=ctx, parameter_overrides=[
        Parameter('wait_for', value=['nobody'])])
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(play)
    try:
        assert _spin(executor, lambda: play.finished, 10.0)
        assert play.exit_code == 1
        play.close()
    finally:
        executor.shutdown()
        play.destroy_node()
    out = capsys.readouterr()
    assert 'play: readers not matched within 0.2 s' in out.err
    assert 'play: messages=0 of 0 ' in out.out


def test_the_graph_in_one_process(ctx, capsys):
    duration_s, n = 0.05, 50
    wait = [Parameter('wait_faults', value=True)]
    plant = PlantNode(context=ctx, parameter_overrides=[
        Parameter('duration_s', value=duration_s), *wait, Parameter('wait_for', value=[
            itf.NODE_SENSORS, itf.NODE_CONTROLLER, itf.NODE_FAULTS, itf.NODE_FDI])])
    fdi = FdiNode(context=ctx)
    nodes = [FaultManager(context=ctx), fdi, SensorsNode(context=ctx, parameter_overrides=wait),
             ControllerNode(context=ctx), plant]
    executor = SingleThreadedExecutor(context=ctx)
    for node in nodes:
        executor.add_node(node)
    try:
        assert _spin(executor, lambda: plant.finished), 'the in-process graph did not finish'
        assert (plant.exit_code, plant.k, plant.misses) == (0, n, 0)
        fdi.drain(executor)                   # what its main loop does at shutdown
        assert fdi.counts[itf.TOPIC_FDI_RESIDUALS] == n
        assert fdi.counts[itf.TOPIC_FDI_FLAGS] == n
        assert fdi.live.samples == n
        assert all(c[e] == 0 for c in fdi.live.comm_counts().values() for e in c)
        for node in nodes:
            node.close()
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
    out = capsys.readouterr().out
    assert f'published {itf.TOPIC_FDI_RESIDUALS} {n}' in out
    assert f'published {itf.TOPIC_FAULTS} 1' in out
    assert f'fdi: samples={n} ' in out


@pytest.fixture(scope='module')
def commissioning_folder(tmp_path_factory):
    """A commissioning folder of the simulated joint (prototype inputs, 4 s fault-free)."""
    from joint_fdi.evaluation.campaign.scenarios import VARIANTS
    from joint_fdi.evaluation.simulated_runs import recording_from_sim, simulate_plant
    from joint_fdi.io.commissioning_folder import write_commissioning
    from joint_fdi.offline.commissioning import commission
    from joint_sim.params import load_params
    res, _ = simulate_plant(load_params(overrides={'sim.seed': 3}), 'nominal', 4.0)
    c = commission([recording_from_sim(res, inputs=VARIANTS['prototype'])], load_fdi_params(),
                   link_side=False)
    folder = tmp_path_factory.mktemp('comm')
    write_commissioning(folder, c.params, c.thresholds, c.disabled, {})
    return folder, c.disabled


def test_fdi_node_runs_on_a_commissioning_folder(ctx, commissioning_folder):
    """The node takes the folder's model and thresholds and leaves its disabled residuals off."""
    folder, disabled = commissioning_folder
    node = FdiNode(context=ctx, parameter_overrides=[Parameter('commissioning',
                                                               value=str(folder))])
    try:
        missing = node.live.core.availability.missing
        assert disabled and all(name in missing for name in disabled)
        assert node.get_parameter('commissioning').value == str(folder)
    finally:
        node.destroy_node()
    with pytest.raises(FdiNodeError, match='commissioning brings its own'):
        FdiNode(context=ctx, parameter_overrides=[
            Parameter('commissioning', value=str(folder)),
            Parameter('params_file', value=str(folder / 'fdi_params.yaml'))])
    with pytest.raises(FdiNodeError, match='no such commissioning folder'):
        FdiNode(context=ctx, parameter_overrides=[
            Parameter('commissioning', value=str(folder / 'nowhere'))])
