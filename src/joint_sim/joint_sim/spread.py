"""Parameter spread: plants that differ from the datasheet within a real joint's envelope.

The envelope (``config/parameter_envelope.yaml``, :func:`load_envelope`) lists entries such as
``link_stiffness`` or ``bus_voltage_v``; each names the parameter fields it acts on (dotted
names of ``config/joint_params.yaml``) and how: a factor on their nominal values (``scale``),
a value that replaces them (``value``) or one added to them (``add``), with its bounds.
:func:`draw_plant` draws one number per entry, uniform within its bounds, and returns the
perturbed parameter set (validated like a parameter file) and the numbers drawn.

Reproducible: entry ``name`` under seed ``s`` draws from
``numpy.random.default_rng([s, crc32(name)])``, so the same seed gives the same plant, and
adding or removing an entry leaves the other entries' draws unchanged.  Seed None is the
nominal plant (the parameters unchanged, nothing drawn).

Only the plant and its sensors are meant to move: the controller of a real joint and the FDI
keep their datasheet model (``simulate(..., controller_params=nominal)``).
"""
from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass
from importlib import resources
import math
from pathlib import Path
import typing
from typing import Any
import zlib

import numpy as np
import yaml

from joint_sim.params import JointParams, ParameterError, build, to_dict

#: how an entry acts on its fields
MODES = ('scale', 'value', 'add')
_ENTRY_KEYS = MODES + ('fields', 'doc')


class EnvelopeError(ParameterError):
    """An envelope file or a spread draw is invalid; the message names the entry and field."""


@dataclass(frozen=True)
class EnvelopeEntry:
    """One axis of the spread: a number drawn in ``[lo, hi]``, applied to ``fields``.

    Parameters
    ----------
    name
        Name of the entry (the key of the drawn number in :func:`draw_plant`'s dict).
    mode
        ``'scale'``: factor on the nominal value (-); ``'value'``: the fields' new value,
        ``'add'``: added to the nominal value (both in the fields' unit).
    lo, hi
        Bounds of the uniform draw, ``lo <= hi`` (a scale: ``lo > 0``).
    fields
        Dotted names of float fields of :class:`joint_sim.params.JointParams`.
    """

    name: str
    mode: str
    lo: float
    hi: float
    fields: tuple[str, ...]

    def apply(self, nominal: float, drawn: float) -> float:
        """The field's value for the drawn number."""
        if self.mode == 'scale':
            return nominal * drawn
        if self.mode == 'add':
            return nominal + drawn
        return drawn


@dataclass(frozen=True)
class Envelope:
    """The entries of a parameter spread and the file they came from."""

    entries: tuple[EnvelopeEntry, ...]
    source: str = '<dict>'

    @property
    def names(self) -> tuple[str, ...]:
        """Entry names in file order."""
        return tuple(e.name for e in self.entries)

    def entry(self, name: str) -> EnvelopeEntry:
        """The entry called ``name`` (EnvelopeError if there is none)."""
        for e in self.entries:
            if e.name == name:
                return e
        raise EnvelopeError(f'{self.source}: no envelope entry {name!r} (known: '
                            f'{", ".join(self.names)})')


def default_envelope_path() -> Path:
    """Path of the envelope shipped with the package."""
    return Path(str(resources.files('joint_sim') / 'config' / 'parameter_envelope.yaml'))


def load_envelope(path: str | Path | None = None) -> Envelope:
    """Load and validate an envelope file (default: :func:`default_envelope_path`).

    Raises :class:`EnvelopeError` (a ParameterError) naming the file, entry and key.
    """
    p = Path(path) if path is not None else default_envelope_path()
    try:
        doc = yaml.safe_load(p.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise EnvelopeError(f'cannot read envelope file {p}: {err}') from err
    return envelope_from_dict(doc, str(p))


def envelope_from_dict(doc: Any, source: str = '<dict>') -> Envelope:
    """An :class:`Envelope` from the mapping of an envelope file (``{'envelope': {...}}``)."""
    if not isinstance(doc, Mapping) or set(doc) != {'envelope'}:
        raise EnvelopeError(f'{source}: expected one top-level key "envelope" holding the '
                            'entries')
    body = doc['envelope']
    if body is None:
        body = {}
    if not isinstance(body, Mapping):
        raise EnvelopeError(f'{source}: "envelope" must be a mapping of entries')
    known = _float_fields(JointParams)
    owner: dict[str, str] = {}
    entries = []
    for name, spec in body.items():
        e = _entry(source, str(name), spec, known)
        for f in e.fields:
            if f in owner:
                raise EnvelopeError(f'{source}: field {f} is in entries {owner[f]!r} and '
                                    f'{e.name!r} (one entry per field)')
            owner[f] = e.name
        entries.append(e)
    return Envelope(tuple(entries), source)


def _entry(source: str, name: str, spec: Any, known: frozenset[str]) -> EnvelopeEntry:
    """One validated entry of ``source``."""
    where = f'{source}: envelope entry {name!r}'
    if not isinstance(spec, Mapping):
        raise EnvelopeError(f'{where} must be a mapping with one of {", ".join(MODES)} and '
                            'fields')
    unknown = sorted(str(k) for k in spec if k not in _ENTRY_KEYS)
    if unknown:
        raise EnvelopeError(f'{where}: unknown key {unknown[0]!r} (known: '
                            f'{", ".join(_ENTRY_KEYS)})')
    modes = [m for m in MODES if m in spec]
    if len(modes) != 1:
        raise EnvelopeError(f'{where} needs exactly one of {", ".join(MODES)}, got '
                            f'{", ".join(modes) or "none"}')
    mode = modes[0]
    bounds = spec[mode]
    if not isinstance(bounds, (list, tuple)) or len(bounds) != 2 or not all(
            isinstance(b, (int, float)) and not isinstance(b, bool) and math.isfinite(b)
            for b in bounds):
        raise EnvelopeError(f'{where}: {mode} must be two finite numbers [lo, hi], got '
                            f'{bounds!r}')
    lo, hi = float(bounds[0]), float(bounds[1])
    if lo > hi:
        raise EnvelopeError(f'{where}: {mode} bounds reversed ({lo:g} > {hi:g}); give '
                            '[lo, hi]')
    if mode == 'scale' and lo <= 0.0:
        raise EnvelopeError(f'{where}: a scale factor must be > 0, got {lo:g}')
    fields = spec.get('fields')
    if not isinstance(fields, (list, tuple)) or not fields or not all(
            isinstance(f, str) for f in fields):
        raise EnvelopeError(f'{where}: fields must be a non-empty list of parameter names '
                            f'(e.g. mechanics.link_inertia_kgm2), got {fields!r}')
    for f in fields:
        if f not in known:
            raise EnvelopeError(f'{where}: unknown parameter field {f!r} (a number of '
                                'joint_params.yaml, e.g. mechanics.link_inertia_kgm2)')
    if len(set(fields)) != len(fields):
        raise EnvelopeError(f'{where}: a field is listed twice')
    return EnvelopeEntry(name, mode, lo, hi, tuple(fields))


def _float_fields(cls: type, prefix: str = '') -> frozenset[str]:
    """Dotted names of every float leaf of the parameter dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    out: set[str] = set()
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out |= _float_fields(tp, f'{prefix}{f.name}.')
        elif tp is float:
            out.add(f'{prefix}{f.name}')
    return frozenset(out)


def _lookup(d: dict, dotted: str) -> tuple[dict, str]:
    keys = dotted.split('.')
    for k in keys[:-1]:
        d = d[k]
    return d, keys[-1]


def check_seed(seed: Any) -> int | None:
    """``seed`` as an int >= 0 (None stays None); EnvelopeError otherwise."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not \
            0 <= int(seed) < 2 ** 63:
        raise EnvelopeError(f'spread seed must be an integer >= 0, got {seed!r}')
    return int(seed)


def draw_factors(envelope: Envelope, seed: int | None) -> dict[str, float]:
    """The number drawn for each entry under ``seed`` ({} for None), uniform in its bounds."""
    seed = check_seed(seed)
    if seed is None:
        return {}
    out = {}
    for e in envelope.entries:
        rng = np.random.default_rng([seed, zlib.crc32(e.name.encode())])
        out[e.name] = float(e.lo + (e.hi - e.lo) * rng.random())
    return out


def apply_factors(params: JointParams, envelope: Envelope,
                  factors: Mapping[str, float]) -> JointParams:
    """``params`` with the drawn numbers ``factors`` (entry name -> number) applied.

    Entries missing from ``factors`` are left nominal; a name the envelope does not have is
    an error.  The result is validated like a parameter file.
    """
    data = to_dict(params)
    for name, x in factors.items():
        e = envelope.entry(name)
        for f in e.fields:
            node, key = _lookup(data, f)
            node[key] = e.apply(float(node[key]), float(x))
    try:
        return build(JointParams, data)
    except ParameterError as err:
        drawn = ', '.join(f'{k} {v:.6g}' for k, v in factors.items())
        raise EnvelopeError(f'{envelope.source}: the drawn plant ({drawn}) is not a valid '
                            f'parameter set: {err}') from err


def draw_plant(params: JointParams, envelope: Envelope,
               seed: int | None) -> tuple[JointParams, dict[str, float]]:
    """A plant drawn from ``envelope`` around ``params``, and the numbers drawn.

    Parameters
    ----------
    params
        The nominal (datasheet) parameter set.
    envelope
        The spread (:func:`load_envelope`).
    seed
        Integer >= 0: the draw (the same seed, the same plant); None: the nominal plant.

    Returns
    -------
    (JointParams, dict)
        The perturbed parameters and, per envelope entry, the number drawn (a factor for
        ``scale`` entries, the value in the fields' unit for ``value`` / ``add`` entries);
        for seed None ``params`` itself and ``{}``.
    """
    factors = draw_factors(envelope, seed)
    if not factors:
        return params, {}
    return apply_factors(params, envelope, factors), factors


__all__ = ['MODES', 'Envelope', 'EnvelopeEntry', 'EnvelopeError', 'apply_factors',
           'check_seed', 'default_envelope_path', 'draw_factors', 'draw_plant',
           'envelope_from_dict', 'load_envelope']
