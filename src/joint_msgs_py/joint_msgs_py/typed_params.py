"""Typed, validated parameter dataclasses from ROS 2 parameter-file YAML (shared by the packages).

A numeric field declared with :func:`field_spec` carries its SI unit in ``metadata['unit']`` and
its admissible range in ``metadata['min']`` / ``metadata['max']`` (``min_open`` / ``max_open`` for
strict bounds); :class:`Validated` range-checks them after construction; :func:`build` makes a
(nested) dataclass from a mapping with exact error messages naming the field; :func:`to_dict` is
its inverse; :func:`ros_parameters` unwraps the ``/**: ros__parameters:`` layout.
"""
from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import field
import math
import re
import typing
from typing import Any


class ParameterError(ValueError):
    """A parameter file or value is invalid; the message names the offending field."""


def field_spec(unit: str, lo: float | None = None, hi: float | None = None, *,
               lo_open: bool = False, hi_open: bool = False, doc: str = '',
               default: Any = dataclasses.MISSING) -> Any:
    """Declare a numeric field with unit, range and description metadata."""
    meta = {'unit': unit, 'min': lo, 'max': hi, 'min_open': lo_open, 'max_open': hi_open,
            'doc': doc}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def check_field(cls_name: str, f: dataclasses.Field, value: Any) -> None:
    meta = f.metadata
    if 'unit' not in meta or isinstance(value, (str, bool, tuple)):
        return
    name = f'{cls_name}.{f.name}'
    if not math.isfinite(value):
        raise ParameterError(f'{name} must be finite, got {value!r}')
    lo, hi = meta.get('min'), meta.get('max')
    if lo is not None and (value < lo or (meta.get('min_open') and value == lo)):
        op = '>' if meta.get('min_open') else '>='
        raise ParameterError(f'{name} must be {op} {lo} {meta["unit"]}, got {value!r}')
    if hi is not None and (value > hi or (meta.get('max_open') and value == hi)):
        op = '<' if meta.get('max_open') else '<='
        raise ParameterError(f'{name} must be {op} {hi} {meta["unit"]}, got {value!r}')


class Validated:
    """Mixin: range-check every field declared with :func:`_f` after construction."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            check_field(type(self).__name__, f, getattr(self, f.name))


_YAML11_FLOAT = re.compile(r'[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+')


def _to_bool(path: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ParameterError(f'{path} must be true or false, got {value!r}')
    return value


def _to_int(path: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParameterError(f'{path} must be an integer, got {value!r}')
    return value


def _to_float(path: str, value: Any) -> float:
    if isinstance(value, str) and _YAML11_FLOAT.fullmatch(value.strip()):
        # PyYAML (YAML 1.1) reads '1.4e10' as a string; ROS' parser reads it as a double
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f'{path} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f'{path} must be finite, got {value!r}')
    return value


def _to_str(path: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ParameterError(f'{path} must be a string, got {value!r}')
    return value


def _to_number_tuple(path: str, value: Any) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)):
        raise ParameterError(f'{path} must be a list, got {value!r}')
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ParameterError(f'{path}[{i}] must be a finite number, got {v!r}')
        out.append(float(v))
    return tuple(out)


#: the converter of each scalar field type
_SCALARS = {bool: _to_bool, int: _to_int, float: _to_float, str: _to_str}


def _convert(path: str, tp: Any, value: Any) -> Any:
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ParameterError(f'{path} must be a mapping, got {type(value).__name__}')
        return build(tp, value, path)
    if tp in _SCALARS:
        return _SCALARS[tp](path, value)
    if tp is tuple or typing.get_origin(tp) is tuple:
        return _to_number_tuple(path, value)
    raise ParameterError(f'{path}: unsupported field type {tp!r}')


def build(cls: type, data: Mapping[str, Any], path: str = '') -> Any:
    """Build dataclass ``cls`` from a nested mapping; every key required, none unknown."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    prefix = f'{path}.' if path else ''
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ParameterError(f'unknown parameter {prefix}{unknown[0]} (known: {", ".join(names)})')
    missing = [n for n in names if n not in data]
    if missing:
        raise ParameterError(f'missing parameter {prefix}{missing[0]}')
    kwargs = {n: _convert(prefix + n, hints[n], data[n]) for n in names}
    try:
        return cls(**kwargs)
    except ParameterError as err:
        raise ParameterError(f'{prefix.rstrip(".") or cls.__name__}: {err}') from err
    except ValueError as err:  # sensor parameter errors subclass ValueError
        raise ParameterError(f'{prefix.rstrip(".") or cls.__name__}: {err}') from err


def to_dict(obj: Any) -> dict:
    """Nested plain-dict form of a parameter dataclass (inverse of :func:`build`)."""
    out: dict = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_dict(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def ros_parameters(doc: Any, source: str = '<yaml>') -> Mapping[str, Any]:
    """Extract the ``ros__parameters`` mapping of a ROS 2 parameter-file document."""
    if not isinstance(doc, Mapping) or len(doc) != 1:
        raise ParameterError(f'{source}: expected one node key (e.g. "/**") holding '
                             'ros__parameters')
    (node_key, body), = doc.items()
    if not isinstance(body, Mapping) or set(body) != {'ros__parameters'}:
        raise ParameterError(f'{source}: {node_key!r} must hold exactly "ros__parameters"')
    params = body['ros__parameters']
    if not isinstance(params, Mapping):
        raise ParameterError(f'{source}: ros__parameters must be a mapping')
    return params


__all__ = ['ParameterError', 'Validated', 'build', 'check_field', 'field_spec', 'ros_parameters',
           'to_dict']
