"""joint_container: which nodes a process holds, and the ROS arguments of a composed process."""
from __future__ import annotations

import pytest

from joint_bringup.container import NODES, ContainerError, components, main, split_argv
from joint_bringup.launcher import GROUPINGS, Graph, LaunchError, _merged_ros_args


def test_every_node_of_the_graph_is_a_component():
    for name in NODES:
        (comp,) = components([name])
        assert comp.prog == name and callable(comp.make_node)


@pytest.mark.parametrize('names, reason', [
    ([], 'name at least one node'),
    (['plant', 'bogus'], "unknown node 'bogus'"),
    (['plant', 'sensors', 'plant'], "node 'plant' named twice"),
])
def test_a_bad_node_list_is_refused_with_a_reason(names, reason, capsys):
    with pytest.raises(ContainerError, match=reason):
        components(names)
    assert main(['joint_container', *names, '--ros-args', '-p', 'x:=1']) == 2
    assert reason in capsys.readouterr().err


def test_the_node_names_are_the_words_before_the_first_option():
    assert split_argv(['plant', 'sensors', '--ros-args', '-p', 'a:=b']) == \
        (['plant', 'sensors'], ['--ros-args', '-p', 'a:=b'])
    assert split_argv(['plant']) == (['plant'], [])
    assert main(['joint_container', '--help']) == 0


def test_a_composed_process_gets_each_argument_once_and_no_conflicting_value():
    a = ['x', '--ros-args', '--params-file', 'p.yaml', '-p', 'observers:=1', '-p', 'mode:=lockstep']
    b = ['y', '--ros-args', '--params-file', 'p.yaml', '-p', 'observers:=1', '-p', 'reaction:=true']
    assert _merged_ros_args([a, b]) == ['--params-file', 'p.yaml', '-p', 'observers:=1',
                                        '-p', 'mode:=lockstep', '-p', 'reaction:=true']
    with pytest.raises(LaunchError, match='observers differs'):
        _merged_ros_args([a, ['z', '--ros-args', '-p', 'observers:=0']])


@pytest.mark.parametrize('grouping', sorted(GROUPINGS))
def test_the_graph_starts_each_node_once_and_the_plant_last(grouping, tmp_path):
    g = Graph(1.0, 'lockstep', 'p.yaml', tmp_path / 'bag', 1, True, None, True, True, None,
              grouping=grouping)
    procs = g.commands()
    nodes = [n for name, _ in procs for n in name.split('+')]
    assert sorted(nodes) == sorted(n for n, _ in g.node_commands())
    assert 'plant' in procs[-1][0].split('+')
    for name, argv in procs:
        if '+' in name:
            assert argv[1:1 + len(name.split('+'))] == name.split('+')
            assert argv[0].endswith('joint_container')
