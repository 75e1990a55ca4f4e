"""The fault service under a launch's ``name=``: one node of that name, its helper apart."""
from __future__ import annotations

import rclpy
from rclpy.context import Context

from joint_faults.nodes.fault_manager import FaultManager

DOMAIN = 219


def test_a_remapped_name_renames_the_service_node_only():
    context = Context()
    # what `ros2 launch` passes for Node(..., name='faults_renamed')
    rclpy.init(context=context, domain_id=DOMAIN,
               args=['fault_manager', '--ros-args', '-r', '__node:=faults_renamed'])
    node = FaultManager(context=context)
    try:
        assert node.get_name() == 'faults_renamed'
        assert node._taps.get_name() == 'faults_renamed_clock'
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
