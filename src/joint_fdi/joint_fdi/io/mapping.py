"""Mapping files: which field of which foreign topic, or which CSV column, is which FDI input.

See :mod:`joint_fdi.io.sources` and ``config/mapping_*.yaml`` for the format.  Beyond one column
or field per input with ``scale``/``offset``, an entry may give

- ``unit``: the raw unit (deg, mA, mN m, rpm, ...; :mod:`joint_fdi.io.units`), converted to SI;
- a list of columns / fields (redundant sensors) with ``reduce: mean`` (the default for a list;
  NaN if any is NaN);

and the mapping

- ``motor_angle_side: link`` (theta_m, dtheta_m logged at the link side; the sources multiply
  them by the FDI parameters' gear ratio);
- logged velocities ``dq`` / ``dtheta_m`` (CSV), kept with the recording, and
  ``velocity_use``: ``check`` (default: the identifications compare them with the positions'
  derivatives and report it) or ``identification`` (they also replace those derivatives
  where they agree);
- a ``{joint}`` placeholder in columns, fields or topics (multi-joint logs):
  :meth:`SourceMapping.for_joint` substitutes it;
- ``time_unit`` instead of ``time_scale`` for a CSV time column.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
import dataclasses
from dataclasses import dataclass, field
import math
from pathlib import Path
import re
from typing import Any

import yaml

from joint_fdi.core.signals import GROUP_INPUTS, GROUP_NAMES, INPUT_GROUP, INPUT_NAMES
from joint_fdi.io.errors import SourceError
from joint_fdi.io.units import UnitError, si_factor
from joint_msgs_py import interface as itf

_FIELD_STEP = re.compile(r'([A-Za-z_]\w*)(?:\[(?:(\d+)|name=([^\]]+))\])?$')
_MAPPING_KEYS = {'description', 'stamp', 'inputs', 'time_column', 'time_scale', 'time_unit',
                 'sample_rate_hz', 'delimiter', 'motor_angle_side', 'velocity_use'}
_ENTRY_KEYS = {'topic', 'field', 'scale', 'offset', 'stamp', 'column', 'unit', 'reduce'}
STAMP_SOURCES = ('header', 'log_time')
#: logged velocities a CSV mapping may name besides the FDI inputs (kept, not FDI inputs)
VELOCITY_NAMES = ('dq', 'dtheta_m')
#: how several columns / fields of one entry become one value
REDUCTIONS = ('mean',)
#: where a mapping's theta_m (and dtheta_m) is measured
MOTOR_ANGLE_SIDES = ('motor', 'link')
#: what the model identifications (commissioning, identify, replay's parameter test) do with
#: logged velocities: check them against the positions' derivatives, or also use them
VELOCITY_USES = ('check', 'identification')
#: the placeholder of multi-joint logs, substituted by the joint number
PLACEHOLDER = '{joint}'
_BRACES = re.compile(r'\{[^}]*\}')


@dataclass(frozen=True)
class InputMap:
    """One input: topic + field path(s) or CSV column(s); SI = scale x reduce(raw) + offset.

    ``scale`` includes the factor of ``unit``.  ``columns`` / ``paths`` hold every column or
    parsed field path (several: reduced by ``reduce``, the mean); ``column`` / ``field`` and
    ``steps`` are the first one's.
    """

    name: str
    topic: str = ''
    field: str = ''
    column: str = ''
    scale: float = 1.0
    offset: float = 0.0
    stamp: str = 'header'
    steps: tuple = ()
    columns: tuple = ()
    fields: tuple = ()
    paths: tuple = ()
    reduce: str = ''
    unit: str = ''

    @property
    def templated(self) -> bool:
        """Whether a column, field or topic holds the ``{joint}`` placeholder."""
        return any(PLACEHOLDER in s for s in (self.topic, *self.columns, *self.fields))

    def label(self) -> str:
        """The column(s) or topic field(s), for messages."""
        if self.columns:
            return ' + '.join(self.columns)
        return f'{self.topic} ' + ' + '.join(self.fields)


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
    #: 'motor' or 'link': theta_m (and dtheta_m) at the link side are multiplied by the gear
    #: ratio of the FDI parameters when read, so the FDI always sees the motor side
    motor_angle_side: str = 'motor'
    #: logged velocities (CSV): name in VELOCITY_NAMES -> entry
    velocities: dict = field(default_factory=dict)
    #: one of VELOCITY_USES
    velocity_use: str = 'check'
    #: the joint substituted for ``{joint}`` (None: not substituted)
    joint: int | None = None

    @property
    def topics(self) -> set:
        """Topics the mapping reads."""
        return {e.topic for e in self.inputs.values() if e.topic}

    @property
    def groups(self) -> tuple:
        """Group names the mapping provides (complete groups only; checked at load)."""
        have = {INPUT_GROUP[INPUT_NAMES.index(n)] for n in self.inputs}
        return tuple(GROUP_NAMES[g] for g in sorted(have))

    @property
    def templated(self) -> bool:
        """Whether the mapping holds the ``{joint}`` placeholder (a multi-joint log)."""
        return PLACEHOLDER in self.time_column or any(
            e.templated for e in (*self.inputs.values(), *self.velocities.values()))

    def for_joint(self, joint: int | None) -> SourceMapping:
        """The mapping with ``{joint}`` replaced by ``joint`` (itself when not templated).

        Raises :class:`SourceError` when a templated mapping gets no joint, or a joint is given
        to a mapping without the placeholder.
        """
        if joint is not None and (isinstance(joint, bool) or not isinstance(joint, int)
                                  or joint < 0):
            raise SourceError(f'--joint must be a joint number >= 0, got {joint!r}')
        if not self.templated:
            if joint is not None:
                raise SourceError(f'{self.source}: --joint {joint} given, but the mapping has no '
                                  f'{PLACEHOLDER} placeholder in its columns or fields')
            return self
        if joint is None:
            names = sorted({e.label() for e in (*self.inputs.values(),
                                                  *self.velocities.values()) if e.templated})
            raise SourceError(f'{self.source}: the mapping is for a multi-joint log ({PLACEHOLDER} '
                              f'in {", ".join(names)}); give the joint (--joint K)')
        sub = {n: _substitute(e, joint, f'{self.source}: input {n!r}')
               for n, e in self.inputs.items()}
        vel = {n: _substitute(e, joint, f'{self.source}: input {n!r}')
               for n, e in self.velocities.items()}
        j = str(joint)
        return dataclasses.replace(self, inputs=sub, velocities=vel, joint=joint,
                                   time_column=self.time_column.replace(PLACEHOLDER, j),
                                   description=self.description.replace(PLACEHOLDER, j))


def _substitute(ent: InputMap, joint: int, where: str) -> InputMap:
    """``ent`` with ``{joint}`` replaced (field paths parsed again)."""
    if not ent.templated:
        return ent
    j = str(joint)
    cols = tuple(c.replace(PLACEHOLDER, j) for c in ent.columns)
    fields = tuple(f.replace(PLACEHOLDER, j) for f in ent.fields)
    paths = tuple(_parse_field(f, where) for f in fields)
    return dataclasses.replace(ent, topic=ent.topic.replace(PLACEHOLDER, j), columns=cols,
                               column=cols[0] if cols else '', fields=fields,
                               field=fields[0] if fields else '', paths=paths,
                               steps=paths[0] if paths else ())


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
    unknown units, groups given only in part or spread over several topics, placeholders
    other than ``{joint}``.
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
    entries, velocities = {}, {}
    for name, ent in body['inputs'].items():
        where = f'{src}: input {name!r}'
        if name in VELOCITY_NAMES and not is_csv:
            raise SourceError(f'{where}: logged velocities are read from CSV columns only')
        target = velocities if name in VELOCITY_NAMES else entries
        target[name] = _input_map(name, ent, where, is_csv, default_stamp)
    if not entries:
        raise SourceError(f'{src}: fdi_mapping.inputs names no FDI input '
                          f'({", ".join(INPUT_NAMES)})')
    _check_groups(entries, src, is_csv)
    side = body.get('motor_angle_side', 'motor')
    if side not in MOTOR_ANGLE_SIDES:
        raise SourceError(f'{src}: fdi_mapping.motor_angle_side must be one of '
                          f'{MOTOR_ANGLE_SIDES}, got {side!r}')
    use = body.get('velocity_use', 'check')
    if use not in VELOCITY_USES:
        raise SourceError(f'{src}: fdi_mapping.velocity_use must be one of {VELOCITY_USES}, '
                          f'got {use!r}')
    common = {'description': str(body.get('description', '')), 'motor_angle_side': side,
              'velocities': velocities, 'velocity_use': use}
    if is_csv:
        return _csv_mapping(body, entries, src, common)
    if {'time_scale', 'time_unit', 'delimiter'} & set(body):
        raise SourceError(f'{src}: time_scale/time_unit/delimiter belong to CSV mappings '
                          '(time_column or sample_rate_hz)')
    return SourceMapping('bag', entries, src, **common)


def _read_spec(spec: str | Path | Mapping) -> tuple[str, Any]:
    """``(source name, parsed document)`` of a YAML file path or an already parsed mapping."""
    if not isinstance(spec, (str, Path)):
        return '<mapping>', spec
    src = str(spec)
    try:
        return src, yaml.safe_load(Path(spec).read_text())
    except (OSError, UnicodeDecodeError) as err:
        raise SourceError(f'{src}: cannot read the mapping file: {err}') from err
    except yaml.YAMLError as err:
        raise SourceError(f'{src}: not YAML: {err}') from err


def _mapping_body(doc: Any, src: str) -> Mapping:
    """The ``fdi_mapping`` section, with known keys only and a non-empty ``inputs``."""
    body = doc.get('fdi_mapping') if isinstance(doc, Mapping) else None
    if not isinstance(body, Mapping):
        raise SourceError(f'{src}: expected a top-level mapping "fdi_mapping"')
    unknown = sorted(set(map(str, body)) - _MAPPING_KEYS)
    if unknown:
        raise SourceError(f'{src}: unknown key fdi_mapping.{unknown[0]} '
                          f'(known: {sorted(_MAPPING_KEYS)})')
    inputs = body.get('inputs')
    if not isinstance(inputs, Mapping) or not inputs:
        raise SourceError(f'{src}: fdi_mapping.inputs must be a non-empty mapping of FDI inputs '
                          f'({", ".join(INPUT_NAMES)})')
    return body


def _input_map(name: str, ent: Any, where: str, is_csv: bool, default_stamp: str) -> InputMap:
    """One validated entry of ``fdi_mapping.inputs``: CSV column(s) or a topic and field(s)."""
    if name not in INPUT_NAMES and name not in VELOCITY_NAMES:
        raise SourceError(f'{where}: unknown FDI input (known: {", ".join(INPUT_NAMES)}; '
                          f'logged velocities: {", ".join(VELOCITY_NAMES)})')
    if not isinstance(ent, Mapping):
        raise SourceError(f'{where}: must be a mapping with '
                          f'{"column" if is_csv else "topic and field"}')
    bad = sorted(set(map(str, ent)) - _ENTRY_KEYS)
    if bad:
        raise SourceError(f'{where}: unknown key {bad[0]!r} (known: {sorted(_ENTRY_KEYS)})')
    scale = _number(ent.get('scale', 1.0), f'{where}: scale')
    if scale == 0.0:
        raise SourceError(f'{where}: scale must not be 0')
    unit = ent.get('unit', '')
    if 'unit' in ent:
        try:
            scale *= si_factor(unit, name)
        except UnitError as err:
            raise SourceError(f'{where}: {err}') from None
    offset = _number(ent.get('offset', 0.0), f'{where}: offset')
    base = InputMap(name, scale=scale, offset=offset, unit=str(unit))
    if is_csv:
        if 'topic' in ent or 'field' in ent:
            raise SourceError(f'{where}: a CSV mapping (time_column / sample_rate_hz) takes '
                              '"column", not topic/field')
        cols = _names(ent, 'column', where, 'the CSV column name')
        return dataclasses.replace(base, columns=cols, column=cols[0],
                                   reduce=_reduction(ent, cols, where))
    return _topic_input(base, ent, where, default_stamp)


def _names(ent: Mapping, key: str, where: str, what: str) -> tuple:
    """``ent[key]``: one name or a non-empty list of distinct names, with valid placeholders."""
    raw = ent.get(key)
    items = raw if isinstance(raw, list) else [raw]
    if not items or not all(isinstance(c, str) and c.strip() for c in items):
        raise SourceError(f'{where}: missing "{key}" ({what}, or a list of them), got {raw!r}')
    items = tuple(c.strip() for c in items)
    if len(set(items)) != len(items):
        raise SourceError(f'{where}: "{key}" lists a name twice: {list(items)}')
    for c in items:
        other = [b for b in _BRACES.findall(c) if b != PLACEHOLDER]
        if other:
            raise SourceError(f'{where}: unknown placeholder {other[0]} in {c!r} (known: '
                              f'{PLACEHOLDER}, the joint number)')
    return items


def _reduction(ent: Mapping, names: tuple, where: str) -> str:
    """The reduction of a list of columns / fields ('mean', the default); '' for one."""
    if 'reduce' not in ent:
        return 'mean' if len(names) > 1 else ''
    red = ent['reduce']
    if red not in REDUCTIONS:
        raise SourceError(f'{where}: reduce must be one of {list(REDUCTIONS)}, got {red!r}')
    if len(names) == 1:
        raise SourceError(f'{where}: reduce needs a list of several columns or fields')
    return red


def _topic_input(base: InputMap, ent: Mapping, where: str, default_stamp: str) -> InputMap:
    """A bag mapping's entry: an absolute topic, field path(s) and the stamp source."""
    if 'column' in ent:
        raise SourceError(f'{where}: "column" needs fdi_mapping.time_column or '
                          'sample_rate_hz (a CSV mapping)')
    topic = ent.get('topic')
    if not isinstance(topic, str) or not topic.startswith('/'):
        raise SourceError(f'{where}: missing "topic" (an absolute topic name), got {topic!r}')
    if not ent.get('field'):
        raise SourceError(f'{where}: missing "field" (e.g. position[name=motor])')
    fields = _names(ent, 'field', where, 'e.g. position[name=motor]')
    stamp = ent.get('stamp', default_stamp)
    if stamp not in STAMP_SOURCES:
        raise SourceError(f'{where}: stamp must be one of {STAMP_SOURCES}, got {stamp!r}')
    paths = tuple(_parse_field(f.replace(PLACEHOLDER, '0'), where) for f in fields)
    return dataclasses.replace(base, topic=topic, field=fields[0], fields=fields, stamp=stamp,
                               paths=paths, steps=paths[0],
                               reduce=_reduction(ent, fields, where))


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


def _time_scale(body: Mapping, src: str) -> float:
    """The time column's factor to s: ``time_scale`` or ``time_unit`` (not both)."""
    if 'time_scale' in body and 'time_unit' in body:
        raise SourceError(f'{src}: give time_scale or time_unit, not both')
    if 'time_unit' in body:
        try:
            return si_factor(body['time_unit'], 'time')
        except UnitError as err:
            raise SourceError(f'{src}: time_unit: {err}') from None
    tscale = _number(body.get('time_scale', 1.0), f'{src}: time_scale')
    if tscale <= 0.0:
        raise SourceError(f'{src}: time_scale must be > 0, got {tscale!r}')
    return tscale


def _csv_mapping(body: Mapping, entries: dict, src: str, common: dict) -> SourceMapping:
    """A CSV mapping: exactly one of time_column and sample_rate_hz, time scale, delimiter."""
    has_t, has_rate = 'time_column' in body, 'sample_rate_hz' in body
    if has_t == has_rate:
        raise SourceError(f'{src}: give exactly one of time_column and sample_rate_hz')
    tcol = body.get('time_column', '')
    if has_t and (not isinstance(tcol, str) or not tcol.strip()):
        raise SourceError(f'{src}: time_column must be a column name, got {tcol!r}')
    rate = _number(body['sample_rate_hz'], f'{src}: sample_rate_hz') if has_rate else 0.0
    if has_rate and not 1.0 <= rate <= 1e5:
        raise SourceError(f'{src}: sample_rate_hz must be within 1 .. 100000 Hz, got {rate!r}')
    if has_rate and ('time_scale' in body or 'time_unit' in body):
        raise SourceError(f'{src}: time_scale/time_unit belong to a time_column')
    tscale = _time_scale(body, src)
    delim = body.get('delimiter', ',')
    if not isinstance(delim, str) or len(delim) != 1 or delim in '"\r\n':
        raise SourceError(f'{src}: delimiter must be one character, got {delim!r}')
    return SourceMapping('csv', entries, src, time_column=str(tcol).strip(), time_scale=tscale,
                         sample_rate_hz=rate, delimiter=delim, **common)


def _extract(msg: Any, steps: tuple, ent: InputMap, path: str, topic_type: str) -> float:
    """The value at field path ``path`` (parsed: ``steps``) in ``msg`` (NaN for an empty array)."""
    obj = msg
    for attr, index, lookup in steps:
        parent = obj
        try:
            obj = getattr(obj, attr)
        except AttributeError:
            fields = [f for f in dir(parent) if not f.startswith('_') and not callable(
                getattr(parent, f, None))]
            raise SourceError(f'mapping input {ent.name!r}: {ent.topic} ({topic_type}) has no '
                              f'field {attr!r} in {path!r} (fields: {fields})') from None
        if lookup is not None:
            names = list(getattr(parent, 'name', None) or [])
            if lookup not in names:
                raise SourceError(f'mapping input {ent.name!r}: {ent.topic} names {names} lack '
                                  f'{lookup!r} (field {path!r})')
            index = names.index(lookup)
        if index is not None:
            try:
                size = len(obj)
            except TypeError:
                raise SourceError(f'mapping input {ent.name!r}: {ent.topic} field {attr} is not '
                                  f'an array, no [{index}] (field {path!r})') from None
            if size == 0:
                return math.nan
            if index >= size:
                raise SourceError(f'mapping input {ent.name!r}: {ent.topic} field {attr} has '
                                  f'{size} values, no [{index}] (field {path!r})')
            obj = obj[index]
    try:
        return float(obj)
    except (TypeError, ValueError):
        raise SourceError(f'mapping input {ent.name!r}: {ent.topic} field {path!r} is not '
                          f'a number ({type(obj).__name__})') from None


def _value(msg: Any, ent: InputMap, topic_type: str) -> float:
    """The raw value of ``ent`` in ``msg``: its field, or the mean of its fields (NaN if any)."""
    vals = [_extract(msg, steps, ent, path, topic_type)
            for steps, path in zip(ent.paths or (ent.steps,), ent.fields or (ent.field,))]
    return vals[0] if len(vals) == 1 else math.fsum(vals) / len(vals)


class ForeignDecoder:
    """Foreign messages -> ``(group, stamp_ns, values)`` through a bag mapping.

    ``factors``: per input name a factor applied after the mapping's scale and offset (the gear
    ratio for a motor angle at the link side).
    """

    def __init__(self, mapping: SourceMapping, topic_types: Mapping[str, str],
                 groups: Iterable[str] | None = None,
                 factors: Mapping[str, float] | None = None) -> None:
        self.topic_types = dict(topic_types)
        self.factors = dict(factors or {})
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
            ttype = self.topic_types.get(topic, '?')
            vals = tuple(self.factors.get(e.name, 1.0)
                         * (e.scale * _value(msg, e, ttype) + e.offset) for e in ents)
            out.append((g, stamp, vals))
        return out
