"""No node parameter says "successful" to a change it ignores (``ros2 param set`` while the
node runs): every one is read-only, or the node refuses the change with a reason."""
from __future__ import annotations

import pytest
from rclpy.parameter import Parameter

from joint_msgs_py.testing.ros import private_context

DOMAIN = 217
#: a value of each ParameterType, for a parameter declared with a type but no value
SAMPLE = {1: True, 2: 1, 3: 1.0, 4: 'x', 6: [True], 7: [1], 8: [1.0], 9: ['x']}
#: rclpy's own parameters, which it handles itself
BUILT_IN = {'use_sim_time', 'start_type_description_service'}


def _nodes(tmp_path):
    from joint_faults.nodes.fault_manager import FaultManager
    from joint_fdi.nodes.fdi_node import FdiNode
    from joint_fdi.nodes.supervisor_node import SupervisorNode
    from joint_sim.nodes.controller_node import ControllerNode
    from joint_sim.nodes.plant_node import PlantNode
    from joint_sim.nodes.recorder_node import RecorderNode
    from joint_sim.nodes.sensors_node import SensorsNode
    return {
        'plant': lambda c: PlantNode(context=c),
        'sensors': lambda c: SensorsNode(context=c),
        'controller': lambda c: ControllerNode(context=c),
        'recorder': lambda c: RecorderNode(context=c, parameter_overrides=[
            Parameter('bag_path', value=str(tmp_path / 'bag')),
            Parameter('discover', value=False)]),
        'fault_manager': lambda c: FaultManager(context=c),
        'fdi': lambda c: FdiNode(context=c),
        'supervisor': lambda c: SupervisorNode(context=c),
    }


@pytest.mark.parametrize('which', ['plant', 'sensors', 'controller', 'recorder',
                                   'fault_manager', 'fdi', 'supervisor'])
def test_every_parameter_refuses_a_change_at_run_time(tmp_path, which):
    with private_context(DOMAIN) as context:
        node = _nodes(tmp_path)[which](context)
        try:
            names = sorted(set(node._parameters) - BUILT_IN)
            assert names
            accepted = []
            for name in names:
                param = node._parameters[name]
                value = param.value if param.type_ != Parameter.Type.NOT_SET else \
                    SAMPLE[node.describe_parameter(name).type]
                result = node.set_parameters([Parameter(name, value=value)])[0]
                if result.successful:
                    accepted.append(name)
                else:
                    assert result.reason, name
            assert accepted == [], f'{which} takes changes it ignores: {accepted}'
        finally:
            if hasattr(node, 'close') and which == 'recorder':
                node.drain(None)
                node.close()
            node.destroy_node()
