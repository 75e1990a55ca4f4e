"""Joint parameters as ROS 2 parameters: descriptors, overrides, refused changes."""
from __future__ import annotations

import os

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from joint_sim.params import ParameterError, load_params
from joint_sim.ros_params import declare_joint_params


@pytest.fixture()
def context():
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=200 + os.getpid() % 30)
    yield ctx
    rclpy.shutdown(context=ctx)


def _node(ctx, overrides=()):
    return Node('t_params', context=ctx, parameter_overrides=list(overrides))


def test_declares_every_field_with_unit_and_range(context):
    node = _node(context)
    try:
        js = declare_joint_params(node)
        assert js.params == load_params()
        d = node.describe_parameter('mechanics.link_inertia_kgm2')
        assert '[kg m^2]' in d.description
        assert d.floating_point_range[0].from_value == 0.0
        assert 'strictly' in d.additional_constraints
        assert node.get_parameter('trajectory.waypoints_rad').type_ == Parameter.Type.DOUBLE_ARRAY
    finally:
        node.destroy_node()


def test_override_from_params_file_is_validated(context):
    node = _node(context, [Parameter('mechanics.link_inertia_kgm2', value=-1.0)])
    try:
        with pytest.raises(ParameterError, match='link_inertia_kgm2'):
            declare_joint_params(node)
    finally:
        node.destroy_node()
    node = _node(context, [Parameter('sim.seed', value=5)])
    try:
        assert declare_joint_params(node).params.sim.seed == 5
    finally:
        node.destroy_node()


def test_runtime_changes_refused_with_reason(context):
    node = _node(context)
    try:
        js = declare_joint_params(node)
        res = node.set_parameters([Parameter('motor.resistance_ohm', value=-0.1)])[0]
        assert not res.successful and 'resistance_ohm' in res.reason
        res = node.set_parameters([Parameter('trajectory.kind', value='circle')])[0]
        assert not res.successful and 'kind' in res.reason
        assert node.get_parameter('motor.resistance_ohm').value == 0.1935
        ok = node.set_parameters([Parameter('sim.seed', value=3)])[0]
        assert ok.successful and js.params.sim.seed == 3
        js.frozen = True
        res = node.set_parameters([Parameter('sim.seed', value=4)])[0]
        assert not res.successful and 'fixed during a run' in res.reason
        assert js.params.sim.seed == 3
    finally:
        node.destroy_node()
