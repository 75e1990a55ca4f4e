"""Mapping files: which field of which foreign topic, or which CSV column, is which FDI input.

See :mod:`joint_fdi.io.sources` and ``config/mapping_*.yaml`` for the format.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
import math
from pathlib import Path
import re
from typing import Any

import yaml

from joint_fdi.core.signals import GROUP_INPUTS, GROUP_NAMES, INPUT_GROUP, INPUT_NAMES
from joint_fdi.io.errors import SourceError
from joint_msgs_py import interface as itf

_FIELD_STEP = re.compile(r'([A-Za-z_]\w*)(?:\[(?:(\d+)|name=([^\]]+))\])?$')
_MAPPING_KEYS = {'description', 'stamp', 'inputs', 'time_column', 'time_scale',
                 'sample_rate_hz', 'delimiter'}
_ENTRY_KEYS = {'topic', 'field', 'scale', 'offset', 'stamp', 'column'}
STAMP_SOURCES = ('header', 'log_time')


@dataclass(frozen=True)
class InputMap:
    """One FDI input: topic + field path or a CSV column; SI = scale x + offset."""

    name: str
    topic: str = ''
    field: str = ''
    column: str = ''
    scale: float = 1.0
    offset: float = 0.0
    stamp: str = 'header'
    steps: tuple = ()


@dataclass(frozen=True)
class SourceMapping:
    """A validated mapping file: ``kind`` 'bag' (topics) or 'csv' (columns)."""

    kind: str
    inputs: dict
    source: str = '<mapping>'
    time_column: str = ''
    time_scale: float = 1.0
    sample_rate_hz: float = 0.0
    delimiter: str = ','
    description: str = ''

    @property
    def topics(self) -> set:
        """Topics the mapping reads."""
        return {e.topic for e in self.inputs.values() if e.topic}

    @property
    def groups(self) -> tuple:
        """Group names the mapping provides (complete groups only; checked at load)."""
        have = {INPUT_GROUP[INPUT_NAMES.index(n)] for n in self.inputs}
        return tuple(GROUP_NAMES[g] for g in sorted(have))


def _parse_field(path: str, where: str) -> tuple:
    steps = []
    for part in path.split('.'):
        m = _FIELD_STEP.match(part.strip())
        if not m:
            raise SourceError(f'{where}: bad field path {path!r} (want e.g. position[1], '
                              'vector.x, data or position[name=motor])')
        steps.append((m.group(1), None if m.group(2) is None else int(m.group(2)), m.group(3)))
    return tuple(steps)


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SourceError(f'{where} must be a finite number, got {v!r}')
    return float(v)


def load_mapping(spec: SourceMapping | str | Path | Mapping) -> SourceMapping:
    """Read and validate a mapping (YAML file path, parsed mapping, or a SourceMapping).

    Every problem raises :class:`SourceError` naming the file and the entry: unknown keys or
    input names, entries without topic/field or column, bad field paths, non-numeric scales,
    groups given only in part or spread over several topics.
    """
    if isinstance(spec, SourceMapping):
        return spec
    src, doc = _read_spec(spec)
    body = _mapping_body(doc, src)
    is_csv = 'time_column' in body or 'sample_rate_hz' in body
    default_stamp = body.get('stamp', 'header')
    if default_stamp not in STAMP_SOURCES:
        raise SourceError(f'{src}: fdi_mapping.stamp must be one of {STAMP_SOURCES}, '
                          f'got {default_stamp!r}')
    entries = {name: _input_map(name, ent, f'{src}: input {name!r}', is_csv, default_stamp)
               for name, ent in body['inputs'].items()}
    _check_groups(entries, src, is_csv)
    if is_csv:
        return _csv_mapping(body, entries, src)
    if 'time_scale' in body or 'delimiter' in body:
        raise SourceError(f'{src}: time_scale/delimiter belong to CSV mappings (time_column or '
                          'sample_rate_hz)')
    return SourceMapping('bag', entries, src, description=str(body.get('description', '')))


def _read_spec(spec: str | Path | Mapping) -> tuple[str, Any]:
    """``(source name, parsed document)`` of a YAML file path or an already parsed mapping."""
    if not isinstance(spec, (str, Path)):
        return '<mapping>', spec
    src = str(spec)
    try:
        return src, yaml.safe_load(Path(spec).read_text())
    except OSError as err:
        raise SourceError(f'{src}: cannot read the mapping file: {err}') from err
    except yaml.YAMLError as err:
        raise SourceError(f'{src}: not YAML: {err}') from err


def _mapping_body(doc: Any, src: str) -> Mapping:
    """The ``fdi_mapping`` section, with known keys only and a non-empty ``inputs``."""
    body = doc.get('fdi_mapping') if isinstance(doc, Mapping) else None
    if not isinstance(body, Mapping):
        raise SourceError(f'{src}: expected a top-level mapping "fdi_mapping"')
    unknown = sorted(set(body) - _MAPPING_KEYS)
    if unknown:
        raise SourceError(f'{src}: unknown key fdi_mapping.{unknown[0]} '
                          f'(known: {sorted(_MAPPING_KEYS)})')
    inputs = body.get('inputs')
    if not isinstance(inputs, Mapping) or not inputs:
        raise SourceError(f'{src}: fdi_mapping.inputs must be a non-empty mapping of FDI inputs '
                          f'({", ".join(INPUT_NAMES)})')
    return body


def _input_map(name: str, ent: Any, where: str, is_csv: bool, default_stamp: str) -> InputMap:
    """One validated entry of ``fdi_mapping.inputs``: a CSV column or a topic and field."""
    if name not in INPUT_NAMES:
        raise SourceError(f'{where}: unknown FDI input (known: {", ".join(INPUT_NAMES)})')
    if not isinstance(ent, Mapping):
        raise SourceError(f'{where}: must be a mapping with '
                          f'{"column" if is_csv else "topic and field"}')
    bad = sorted(set(ent) - _ENTRY_KEYS)
    if bad:
        raise SourceError(f'{where}: unknown key {bad[0]!r} (known: {sorted(_ENTRY_KEYS)})')
    scale = _number(ent.get('scale', 1.0), f'{where}: scale')
    if scale == 0.0:
        raise SourceError(f'{where}: scale must not be 0')
    offset = _number(ent.get('offset', 0.0), f'{where}: offset')
    if is_csv:
        return InputMap(name, column=_csv_column(ent, where), scale=scale, offset=offset)
    return _topic_input(name, ent, where, scale, offset, default_stamp)


def _csv_column(ent: Mapping, where: str) -> str:
    """The ``column`` of a CSV mapping's entry (which takes no topic or field)."""
    if 'topic' in ent or 'field' in ent:
        raise SourceError(f'{where}: a CSV mapping (time_column / sample_rate_hz) takes '
                          '"column", not topic/field')
    col = ent.get('column')
    if not isinstance(col, str) or not col:
        raise SourceError(f'{where}: missing "column" (the CSV column name)')
    return col


def _topic_input(name: str, ent: Mapping, where: str, scale: float, offset: float,
                 default_stamp: str) -> InputMap:
    """A bag mapping's entry: an absolute topic, a field path and the stamp source."""
    if 'column' in ent:
        raise SourceError(f'{where}: "column" needs fdi_mapping.time_column or '
                          'sample_rate_hz (a CSV mapping)')
    topic, fpath = ent.get('topic'), ent.get('field')
    if not isinstance(topic, str) or not topic.startswith('/'):
        raise SourceError(f'{where}: missing "topic" (an absolute topic name), got {topic!r}')
    if not isinstance(fpath, str) or not fpath:
        raise SourceError(f'{where}: missing "field" (e.g. position[name=motor])')
    stamp = ent.get('stamp', default_stamp)
    if stamp not in STAMP_SOURCES:
        raise SourceError(f'{where}: stamp must be one of {STAMP_SOURCES}, got {stamp!r}')
    return InputMap(name, topic=topic, field=fpath, scale=scale, offset=offset, stamp=stamp,
                    steps=_parse_field(fpath, where))


def _check_groups(entries: Mapping[str, InputMap], src: str, is_csv: bool) -> None:
    """Each signal group given whole or not at all; in a bag, from one topic and stamp."""
    for g, ins in GROUP_INPUTS.items():
        names = [INPUT_NAMES[i] for i in ins]
        given = [n for n in names if n in entries]
        if given and len(given) != len(names):
            raise SourceError(f'{src}: group {GROUP_NAMES[g]} needs all of {names}; the mapping '
                              f'gives only {given}')
        if given and not is_csv:
            origins = {(entries[n].topic, entries[n].stamp) for n in names}
            if len(origins) > 1:
                raise SourceError(f'{src}: the inputs {names} of group {GROUP_NAMES[g]} must come '
                                  f'from one topic with one stamp source, got {sorted(origins)}')


def _csv_mapping(body: Mapping, entries: dict, src: str) -> SourceMapping:
    """A CSV mapping: exactly one of time_column and sample_rate_hz, time scale, delimiter."""
    has_t, has_rate = 'time_column' in body, 'sample_rate_hz' in body
    if has_t == has_rate:
        raise SourceError(f'{src}: give exactly one of time_column and sample_rate_hz')
    tcol = body.get('time_column', '')
    if has_t and (not isinstance(tcol, str) or not tcol):
        raise SourceError(f'{src}: time_column must be a column name, got {tcol!r}')
    rate = _number(body['sample_rate_hz'], f'{src}: sample_rate_hz') if has_rate else 0.0
    if has_rate and rate <= 0.0:
        raise SourceError(f'{src}: sample_rate_hz must be > 0 Hz, got {rate!r}')
    tscale = _number(body.get('time_scale', 1.0), f'{src}: time_scale')
    if tscale <= 0.0:
        raise SourceError(f'{src}: time_scale must be > 0, got {tscale!r}')
    delim = body.get('delimiter', ',')
    if not isinstance(delim, str) or len(delim) != 1:
        raise SourceError(f'{src}: delimiter must be one character, got {delim!r}')
    return SourceMapping('csv', entries, src, time_column=tcol, time_scale=tscale,
                         sample_rate_hz=rate, delimiter=delim,
                         description=str(body.get('description', '')))


def _extract(msg: Any, steps: tuple, ent: InputMap, topic_type: str) -> float:
    """The value at ``ent``'s field path in ``msg`` (NaN for an empty array)."""
    obj = msg
    for attr, index, lookup in steps:
        parent = obj
        try:
            obj = getattr(obj, attr)
        except AttributeError:
            fields = [f for f in dir(parent) if not f.startswith('_') and not callable(
                getattr(parent, f, None))]
            raise SourceError(f'mapping input {ent.name!r}: {ent.topic} ({topic_type}) has no '
                              f'field {attr!r} in {ent.field!r} (fields: {fields})') from None
        if lookup is not None:
            names = list(getattr(parent, 'name', None) or [])
            if lookup not in names:
                raise SourceError(f'mapping input {ent.name!r}: {ent.topic} names {names} lack '
                                  f'{lookup!r} (field {ent.field!r})')
            index = names.index(lookup)
        if index is not None:
            if len(obj) == 0:
                return math.nan
            if index >= len(obj):
                raise SourceError(f'mapping input {ent.name!r}: {ent.topic} field {attr} has '
                                  f'{len(obj)} values, no [{index}] (field {ent.field!r})')
            obj = obj[index]
    try:
        return float(obj)
    except (TypeError, ValueError):
        raise SourceError(f'mapping input {ent.name!r}: {ent.topic} field {ent.field!r} is not '
                          f'a number ({type(obj).__name__})') from None


class ForeignDecoder:
    """Foreign messages -> ``(group, stamp_ns, values)`` through a bag mapping."""

    def __init__(self, mapping: SourceMapping, topic_types: Mapping[str, str],
                 groups: Iterable[str] | None = None) -> None:
        self.topic_types = dict(topic_types)
        keep = set(mapping.groups if groups is None else groups)
        self.plan: dict[str, list] = {}
        for g, ins in GROUP_INPUTS.items():
            if GROUP_NAMES[g] not in keep:
                continue
            ents = [mapping.inputs[INPUT_NAMES[i]] for i in ins]
            self.plan.setdefault(ents[0].topic, []).append((g, ents))

    def __call__(self, topic: str, log_time_ns: int, msg: Any) -> list[tuple[int, int, tuple]]:
        out = []
        for g, ents in self.plan.get(topic, ()):
            if ents[0].stamp == 'header':
                try:
                    stamp = itf.stamp_ns(msg.header.stamp)
                except AttributeError:
                    raise SourceError(f'mapping input {ents[0].name!r}: {topic} '
                                      f'({self.topic_types.get(topic)}) has no header; use '
                                      'stamp: log_time') from None
            else:
                stamp = int(log_time_ns)
            vals = tuple(e.scale * _extract(msg, e.steps, e, self.topic_types.get(topic, '?'))
                         + e.offset for e in ents)
            out.append((g, stamp, vals))
        return out


# ============================================================================== recordings
