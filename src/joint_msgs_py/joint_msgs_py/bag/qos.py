"""Offered QoS profiles of bag topics: rclpy profiles, rosbag2 YAML, rosbags ``Qos`` (no rclpy)."""
from __future__ import annotations

from typing import Any

from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime,
)
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from ruamel.yaml import YAMLError as RuamelYAMLError
import yaml

from joint_msgs_py.bag.layout import BagError

__all__ = ['qos_profiles', 'qos_yaml']


def _policy(value: Any, enum: type) -> Any:
    name = getattr(value, 'name', value)
    if isinstance(name, int):
        return enum(name)
    return enum.__members__[str(name).upper()]


def _qos_time(value: Any) -> QosTime:
    ns = int(getattr(value, 'nanoseconds', value or 0))
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _qos_of_profile(profile: Any) -> Qos:
    """Rosbags ``Qos`` of an rclpy-like QoSProfile (read by attribute, rclpy is not imported)."""
    return Qos(_policy(profile.history, QosHistory), int(profile.depth),
               _policy(profile.reliability, QosReliability),
               _policy(profile.durability, QosDurability), _qos_time(profile.deadline),
               _qos_time(profile.lifespan), _policy(profile.liveliness, QosLiveliness),
               _qos_time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def qos_profiles(spec: Any) -> list[Qos]:
    """Offered QoS profiles (rosbags ``Qos``) of ``spec``.

    ``spec``: None, rosbag2 ``offered_qos_profiles`` YAML text, a dict, a rosbags ``Qos``, an
    rclpy ``QoSProfile`` or ``TopicEndpointInfo`` (read by attribute), or a list of those.
    """
    if spec is None:
        return []
    if isinstance(spec, Qos):
        return [spec]
    try:
        if isinstance(spec, str):
            return parse_qos(spec) if spec.strip() and spec.strip() != '[]' else []
        if isinstance(spec, dict):
            return parse_qos([spec])
        if isinstance(spec, (list, tuple)):
            return [q for item in spec for q in qos_profiles(item)]
        return [_qos_of_profile(getattr(spec, 'qos_profile', spec))]
    except (AttributeError, KeyError, TypeError, ValueError, yaml.YAMLError,
            RuamelYAMLError) as err:
        raise BagError(f'cannot read a QoS profile from {spec!r}: {err}') from err


def qos_yaml(qos: list[Qos]) -> str:
    """The rosbag2 ``offered_qos_profiles`` YAML text (metadata version 9) of ``qos``."""
    return yaml.safe_dump(dump_qos_v9(qos), default_flow_style=False, sort_keys=False).strip()
