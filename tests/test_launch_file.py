"""The launch file's description, built with stand-ins for launch and launch_ros.

launch_ros is not on the package registries, so the launch file cannot be run here; these
stand-ins record what it declares, evaluate its conditions for each ``grouping`` and check which
processes ``ros2 launch`` would start: each node once, the closed loop in one ``joint_container``
by default, every node alone with ``grouping:=separate``.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path
import sys
import types

import pytest

from joint_bringup.container import NODES
from joint_bringup.launcher import GROUPINGS
from joint_msgs_py import names

LAUNCH_FILE = Path(__file__).resolve().parents[1] / 'src/joint_bringup/launch/joint_graph.launch.py'


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration(_Recorded):
    def value(self, cfg):
        return cfg[self.args[0]]


class PythonExpression(_Recorded):
    def value(self, cfg):
        return eval(''.join(p if isinstance(p, str) else p.value(cfg) for p in self.args[0]))


class ParameterValue(_Recorded):
    def value(self, cfg):
        v = self.args[0]
        return self.kwargs['value_type'](v.value(cfg) if hasattr(v, 'value') else v)


class IfCondition(_Recorded):
    def holds(self, cfg) -> bool:
        e = self.args[0]
        v = e.value(cfg) if hasattr(e, 'value') else e
        return v if isinstance(v, bool) else str(v).lower() == 'true'


def _stand_ins() -> dict[str, types.ModuleType]:
    mods = {}

    def module(name, **attrs):
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        mods[name] = m

    rec = {n: type(n, (_Recorded,), {}) for n in (
        'LaunchDescription', 'DeclareLaunchArgument', 'EmitEvent', 'RegisterEventHandler',
        'OnProcessExit', 'Shutdown', 'Node')}
    module('launch', LaunchDescription=rec['LaunchDescription'])
    module('launch.actions', DeclareLaunchArgument=rec['DeclareLaunchArgument'],
           EmitEvent=rec['EmitEvent'], RegisterEventHandler=rec['RegisterEventHandler'])
    module('launch.conditions', IfCondition=IfCondition)
    module('launch.event_handlers', OnProcessExit=rec['OnProcessExit'])
    module('launch.events', Shutdown=rec['Shutdown'])
    module('launch.substitutions', LaunchConfiguration=LaunchConfiguration,
           PythonExpression=PythonExpression)
    module('launch_ros')
    module('launch_ros.actions', Node=rec['Node'])
    module('launch_ros.parameter_descriptions', ParameterValue=ParameterValue)
    module('ament_index_python')
    module('ament_index_python.packages', get_package_share_directory=lambda pkg: f'/share/{pkg}')
    return mods


@pytest.fixture(scope='module')
def description():
    saved = {k: sys.modules.get(k) for k in _stand_ins()}
    sys.modules.update(_stand_ins())
    try:
        spec = importlib.util.spec_from_file_location('joint_graph_launch', LAUNCH_FILE)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod.generate_launch_description()
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def _defaults(desc) -> dict[str, str]:
    return {a.args[0]: a.kwargs['default_value'] for a in desc.args[0]
            if type(a).__name__ == 'DeclareLaunchArgument'}


def _started(desc, **cfg) -> list:
    """The Node actions ``ros2 launch`` would start with these launch arguments."""
    values = {**_defaults(desc), **cfg}
    nodes = [a for a in desc.args[0] if type(a).__name__ == 'Node']
    return [n for n in nodes if n.kwargs.get('condition') is None
            or n.kwargs['condition'].holds(values)]


def _node_names(node) -> list[str]:
    """The nodes a started process holds (a container: the ones it is given)."""
    if node.kwargs['executable'] == 'joint_container':
        return list(node.kwargs['arguments'])
    return [node.kwargs['executable']]


@pytest.mark.parametrize('grouping', sorted(GROUPINGS))
def test_every_node_starts_once_in_its_grouping(description, grouping):
    started = _started(description, grouping=grouping, record='true', reaction='true')
    nodes = [n for s in started for n in _node_names(s)]
    assert sorted(nodes) == sorted(set(nodes))
    assert set(nodes) == set(NODES)
    containers = [s for s in started if s.kwargs['executable'] == 'joint_container']
    assert sorted(sorted(c.kwargs['arguments']) for c in containers) == \
        sorted(sorted(g) for g in GROUPINGS[grouping])
    for c in containers:
        # a name= would rename every node of the process (duplicate node names)
        assert 'name' not in c.kwargs
    assert len({s.kwargs['name'] for s in started if 'name' in s.kwargs}) == \
        len([s for s in started if 'name' in s.kwargs])


def test_the_loop_is_the_default_and_the_run_ends_with_the_plant(description):
    assert _defaults(description)['grouping'] == 'loop'
    handlers = [a for a in description.args[0] if type(a).__name__ == 'RegisterEventHandler']
    targets = [h.args[0].kwargs['target_action'] for h in handlers]
    plant_procs = [n for n in (_started(description, grouping=g)
                               for g in GROUPINGS) for n in n if 'plant' in _node_names(n)]
    assert plant_procs and all(p in targets for p in plant_procs)
    separate = _started(description, grouping='separate')
    assert {n.kwargs.get('name') for n in separate} >= {names.NODE_PLANT, names.NODE_SENSORS,
                                                        names.NODE_CONTROLLER}


@pytest.mark.parametrize('reaction, mode, topic', [
    ('true', 'lockstep', names.TOPIC_FDI_FLAGS), ('false', 'lockstep', ''),
    ('true', 'realtime', '')])
def test_the_plant_is_paced_by_the_fdi_with_the_reaction_in_lock_step(description, reaction,
                                                                       mode, topic):
    cfg = {**_defaults(description), 'reaction': reaction, 'mode': mode}
    plants = [n for g in GROUPINGS for n in _started(description, grouping=g)
              if 'plant' in _node_names(n)]
    for p in plants:
        params = {k: v for d in p.kwargs['parameters'] if isinstance(d, dict) for k, v in d.items()}
        assert params['pace_topic'].value(cfg) == topic


def test_the_default_bag_is_a_folder_no_other_run_uses(description):
    """Two launches must not meet "folder exists" (the recorder would end and the graph
    wait for it): the default bag names this process and is not there yet."""
    import os
    bag = Path(_defaults(description)['bag'])
    assert bag.parent.name == 'bags' and bag.name.endswith(f'_{os.getpid()}_launch')
    assert not bag.exists()


@pytest.mark.parametrize('grouping', sorted(GROUPINGS))
def test_any_process_that_ends_ends_the_launch(description, grouping):
    """The plant's end ends the run; a helper that ends first (a recorder refusing its folder,
    an FDI refusing its parameters) ends it too, instead of leaving the plant waiting."""
    handlers = [a for a in description.args[0] if type(a).__name__ == 'RegisterEventHandler']
    targets = [h.args[0].kwargs['target_action'] for h in handlers]
    started = _started(description, grouping=grouping, record='true', reaction='true')
    assert started and all(any(p is t for t in targets) for p in started)
    assert all(type(h.args[0].kwargs['on_exit'][0].kwargs['event']).__name__ == 'Shutdown'
               for h in handlers)
