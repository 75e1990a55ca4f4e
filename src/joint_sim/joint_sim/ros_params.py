"""Declare the joint parameter set as ROS 2 parameters (with units and ranges) and read it back.

Every field of :class:`joint_sim.params.JointParams` becomes a node parameter with its dotted
name (``motor.resistance_ohm``), so the same YAML file works as ``--ros-args --params-file``.
Each parameter gets a ``ParameterDescriptor`` with the unit and meaning in its description and
the admissible range; changes at run time are validated by rebuilding the dataclasses and are
refused with the reason (a run's parameters are fixed once it has started).
"""
from __future__ import annotations

import dataclasses
import sys
import typing
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from joint_sim.params import JointParams, ParameterError, build, load_params, to_dict

_BIG_INT = 2 ** 63 - 1


def _descriptor(name: str, f: dataclasses.Field, tp: Any) -> ParameterDescriptor:
    meta = f.metadata
    unit = meta.get('unit')
    desc = meta.get('doc', '') + (f' [{unit}]' if unit and unit != '-' else '')
    d = ParameterDescriptor(name=name, description=desc.strip())
    lo, hi = meta.get('min'), meta.get('max')
    if lo is not None or hi is not None:
        if tp is float:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(lo) if lo is not None else -sys.float_info.max,
                to_value=float(hi) if hi is not None else sys.float_info.max, step=0.0)]
        elif tp is int:
            d.integer_range = [IntegerRange(
                from_value=int(lo) if lo is not None else -_BIG_INT,
                to_value=int(hi) if hi is not None else _BIG_INT, step=1)]
        bounds = []
        if meta.get('min_open'):
            bounds.append(f'> {lo}')
        if meta.get('max_open'):
            bounds.append(f'< {hi}')
        if bounds:
            d.additional_constraints = 'strictly ' + ' and '.join(bounds)
    return d


def _fields(cls: type, prefix: str = ''):
    """Yield (dotted name, field, type) for every leaf field of a parameter dataclass."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        name = f'{prefix}{f.name}'
        if dataclasses.is_dataclass(tp):
            yield from _fields(tp, name + '.')
        else:
            yield name, f, tp


def _lookup(d: dict, dotted: str) -> Any:
    for k in dotted.split('.'):
        d = d[k]
    return d


def _assign(d: dict, dotted: str, value: Any) -> None:
    keys = dotted.split('.')
    for k in keys[:-1]:
        d = d.setdefault(k, {})
    d[keys[-1]] = value


def _to_python(tp: Any, value: Any) -> Any:
    if tp is tuple or typing.get_origin(tp) is tuple:
        return list(value)
    return value


class JointParameterSet:
    """The joint parameters of a node: declared with descriptors, validated on every change."""

    def __init__(self, node, defaults: JointParams | None = None) -> None:
        self._node = node
        base = to_dict(defaults if defaults is not None else load_params())
        self._names = []
        for name, f, tp in _fields(JointParams):
            default = _lookup(base, name)
            if tp is tuple or typing.get_origin(tp) is tuple:
                default = [float(v) for v in default]
            try:
                node.declare_parameter(name, default, _descriptor(name, f, tp))
            except (InvalidParameterValueException, InvalidParameterTypeException) as err:
                raise ParameterError(f'{name}: {err}') from err
            self._names.append((name, tp))
        self.params = self._build({})
        self.frozen = False
        node.add_on_set_parameters_callback(self._on_set)

    def _build(self, changes: dict[str, Any]) -> JointParams:
        data: dict = {}
        for name, tp in self._names:
            value = changes[name] if name in changes else \
                self._node.get_parameter(name).value
            _assign(data, name, _to_python(tp, value))
        return build(JointParams, data)

    def _on_set(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if any(p.name == n for n, _ in self._names)}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            candidate = self._build(changes)
        except ParameterError as err:
            return SetParametersResult(successful=False, reason=str(err))
        if self.frozen:
            return SetParametersResult(successful=False, reason=(
                f'{", ".join(sorted(changes))}: joint parameters are fixed during a run'))
        self.params = candidate
        return SetParametersResult(successful=True)


def declare_joint_params(node, defaults: JointParams | None = None) -> JointParameterSet:
    """Declare every joint parameter on ``node``; raises ParameterError for invalid values."""
    return JointParameterSet(node, defaults)
