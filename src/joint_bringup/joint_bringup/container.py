"""Several nodes of the graph in one process, one executor spinning them (a component container).

    joint_container plant sensors controller --ros-args --params-file joint_params.yaml

rclpy has no component container of its own (rclcpp_components is C++), so this is one for the
graph's Python nodes.  Each node stays the rclpy ``Node`` its own executable (``ros2 run joint_sim
plant``) builds, with its own name, parameters, publishers and subscriptions; here they share
the process, its DDS participant and one executor, and every message between them still goes
through the middleware (the wire, the QoS and the bags are the same).  The ``--ros-args`` apply
to every node of the process; a parameter a node does not declare is ignored by it.  The
process ends when one of its nodes has finished (the plant at the end of its run) or at SIGINT.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from joint_msgs_py.node_tools import Component, run_many

#: the graph's nodes by name: the module whose ``COMPONENT`` builds it
NODES = {
    'plant': 'joint_sim.nodes.plant_node',
    'sensors': 'joint_sim.nodes.sensors_node',
    'controller': 'joint_sim.nodes.controller_node',
    'recorder': 'joint_sim.nodes.recorder_node',
    'fdi': 'joint_fdi.nodes.fdi_node',
    'supervisor': 'joint_fdi.nodes.supervisor_node',
    'fault_manager': 'joint_faults.nodes.fault_manager',
}


class ContainerError(ValueError):
    """The node list of a container is not usable."""


def components(names: list[str]) -> list[Component]:
    """The components of ``names`` (in order); ContainerError for an unknown or repeated one."""
    if not names:
        raise ContainerError(f'name at least one node ({", ".join(NODES)})')
    unknown = [n for n in names if n not in NODES]
    if unknown:
        raise ContainerError(f'unknown node {unknown[0]!r}; the graph has {", ".join(NODES)}')
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ContainerError(f'node {repeated[0]!r} named twice (node names must be unique)')
    return [importlib.import_module(NODES[n]).COMPONENT for n in names]


def split_argv(argv: list[str]) -> tuple[list[str], list[str]]:
    """``(node names, the rest)`` of a command line: the names are the words before any option."""
    names = []
    for i, a in enumerate(argv):
        if a.startswith('-'):
            return names, argv[i:]
        names.append(a)
    return names, []


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``joint_container NODE [NODE ...] [--ros-args ...]``."""
    argv = list(sys.argv if argv is None else argv)
    words, rest = split_argv(argv[1:])
    if rest[:1] in (['-h'], ['--help']):
        ap = argparse.ArgumentParser(
            prog='joint_container', usage='%(prog)s NODE [NODE ...] [--ros-args ...]',
            description=__doc__.split('\n')[0], epilog=f'nodes: {", ".join(NODES)}; the '
            '--ros-args (parameters, --params-file, remappings) apply to every node')
        ap.add_argument('NODE', nargs='+', help='a node of the graph to run in this process')
        ap.print_help()
        return 0
    try:
        comps = components(words)
    except ContainerError as err:
        print(f'joint_container: {err}', file=sys.stderr)
        return 2
    return run_many(comps, [argv[0], *rest], prog='joint_container')


if __name__ == '__main__':
    sys.exit(main())
