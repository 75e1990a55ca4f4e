"""The model's declared uncertainty: one tolerance per model parameter (or input, or friction).

The FDI's model (:mod:`joint_fdi.core.params`) is never exact on a real joint: its stiffness,
inertias, damping, winding resistance, magnet constant, gravity term, bus voltage, torque
sensor offset and friction lie somewhere within a spread.  :class:`ModelTolerances` states that
spread, per parameter (``config/fdi_tolerances.yaml``: declared), or from an identification's
covariance (:meth:`ModelTolerances.from_covariance`: ``k_sigma`` standard deviations).
:mod:`joint_fdi.core.tolerance_propagation` propagates it to every residual (the adaptive
thresholds).

Kinds of entries:

- ``relative: [lo, hi]``: the model fields (``fields``, moved together: the torque and BEMF
  constants are one magnet) times ``1 + lo`` .. ``1 + hi`` (``lo <= 0 <= hi``);
- ``absolute: [lo, hi]``: one model field between two values in its own unit (the bus voltage of
  a battery, 42-54 V); the model's value must lie within;
- ``offset: [lo, hi]``: added to one FDI input (``input``, in its unit; a torque sensor's offset);
- ``hysteresis: [lo, hi]``: added to one FDI input, but turning from one bound to the other as
  the joint's deflection reverses, over ``relaxation_rad`` of deflection (the lost motion of a
  spring with hysteresis or backlash, which the model's spring has not);
- ``friction: [lo, hi]``: the motor friction the friction observers estimate, times ``1 + lo``
  .. ``1 + hi`` around ``level_nm`` (N m; without it, around the level tracked while running).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from importlib import resources
import math
from pathlib import Path

import numpy as np
import yaml

from joint_fdi.core.params import FdiParams, ModelParams
from joint_fdi.core.signals import INPUT_NAMES

KINDS = ('relative', 'absolute', 'offset', 'hysteresis', 'friction')
#: model fields a tolerance may move (the floats of ModelParams)
MODEL_FIELDS = tuple(f.name for f in fields(ModelParams) if f.type in ('float', float))
#: an identified positive parameter whose k-sigma interval reaches zero keeps this share of its
#: value as the lower bound (the report says so)
POSITIVE_FLOOR = 0.05


class ToleranceError(ValueError):
    """A tolerance file or value is invalid; the message names the entry."""


@dataclass(frozen=True)
class Tolerance:
    """One entry: which model fields (or which input) move, how, and between which bounds."""

    name: str
    kind: str
    lo: float
    hi: float
    fields: tuple[str, ...] = ()
    input: str = ''
    doc: str = ''
    #: friction only: the motor-side friction level (N m) the model expects; NaN: tracked
    level_nm: float = math.nan
    #: hysteresis only: the deflection (rad) over which the offset turns to the other bound
    relaxation_rad: float = math.nan
    #: the parameter moves while the joint works (temperature, wear, a battery): a
    #: commissioning measures the joint once and keeps this tolerance around what it found
    #: (:meth:`ModelTolerances.after_commissioning`); the others it identifies
    drifts: bool = False

    def __post_init__(self) -> None:
        where = f'tolerance {self.name!r}'
        if self.kind not in KINDS:
            raise ToleranceError(f'{where}: kind must be one of {KINDS}, got {self.kind!r}')
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo <= self.hi):
            raise ToleranceError(f'{where}: need finite bounds lo <= hi, got '
                                 f'[{self.lo!r}, {self.hi!r}]')
        if self.kind in ('offset', 'hysteresis'):
            if self.input not in INPUT_NAMES or self.fields:
                raise ToleranceError(f'{where}: an {self.kind} needs one input of {INPUT_NAMES} '
                                     f'and no fields, got input {self.input!r}')
            if self.kind == 'hysteresis' and not 0.0 < self.relaxation_rad < math.inf:
                raise ToleranceError(f'{where}: a hysteresis needs relaxation_rad > 0 rad, got '
                                     f'{self.relaxation_rad!r}')
        elif self.kind == 'friction':
            if self.fields or self.input:
                raise ToleranceError(f'{where}: a friction tolerance takes no fields or input')
            if not (math.isnan(self.level_nm) or 0.0 < self.level_nm < math.inf):
                raise ToleranceError(f'{where}: level_nm must be > 0 N m, got {self.level_nm!r}')
        else:
            if not self.fields or self.input:
                raise ToleranceError(f'{where}: a {self.kind} tolerance needs model fields '
                                     'and no input')
            bad = [f for f in self.fields if f not in MODEL_FIELDS]
            if bad:
                raise ToleranceError(f'{where}: unknown model field {bad[0]!r} (known: '
                                     f'{", ".join(MODEL_FIELDS)})')
            if self.kind == 'absolute' and len(self.fields) != 1:
                raise ToleranceError(f'{where}: an absolute range applies to one field')
        if self.kind != 'absolute' and not self.lo <= 0.0 <= self.hi:
            raise ToleranceError(f'{where}: the interval [{self.lo:g}, {self.hi:g}] must '
                                 'contain 0 (the model itself)')
        if self.kind in ('relative', 'friction') and self.lo <= -1.0:
            raise ToleranceError(f'{where}: a relative lower bound must be > -1, got '
                                 f'{self.lo:g}')

    def values(self, params: FdiParams) -> list[dict]:
        """The model fields (or the input offset) at each bound that moves the model."""
        m = params.model
        out: list[dict] = []
        if self.kind == 'friction':
            return out                   # no model field: see _friction_term
        for b in (self.lo, self.hi):
            if self.kind in ('offset', 'hysteresis'):
                if b != 0.0:
                    out.append({self.input: b})
            elif self.kind == 'relative':
                vals = {f: getattr(m, f) * (1.0 + b) for f in self.fields}
                if b != 0.0 and any(getattr(m, f) != 0.0 for f in self.fields):
                    out.append(vals)
            else:
                f = self.fields[0]
                nominal = getattr(m, f)
                if not self.lo <= nominal <= self.hi:
                    raise ToleranceError(
                        f'tolerance {self.name!r}: the model\'s {f} = {nominal:g} lies outside '
                        f'its range [{self.lo:g}, {self.hi:g}]')
                if b != nominal:
                    out.append({f: b})
        return out

    def to_dict(self) -> dict:
        """The YAML entry of :meth:`ModelTolerances.from_mapping`."""
        d: dict = {'input': self.input} if self.input else \
            {'fields': list(self.fields)} if self.fields else {}
        d[self.kind] = [float(self.lo), float(self.hi)]
        for key in ('level_nm', 'relaxation_rad'):
            if math.isfinite(getattr(self, key)):
                d[key] = float(getattr(self, key))
        if self.drifts:
            d['drifts'] = True
        if self.doc:
            d['doc'] = self.doc
        return d


@dataclass(frozen=True)
class ModelTolerances:
    """The model's uncertainty: one :class:`Tolerance` per entry, and where it came from."""

    entries: tuple[Tolerance, ...] = ()
    source: str = 'declared'

    def __post_init__(self) -> None:
        names = [e.name for e in self.entries]
        if len(set(names)) != len(names):
            raise ToleranceError(f'tolerance names must be unique, got {names}')

    @property
    def names(self) -> tuple[str, ...]:
        """The entry names, in order."""
        return tuple(e.name for e in self.entries)

    def covers(self, field_name: str) -> bool:
        """Whether an entry widens the thresholds for an error of model field ``field_name``."""
        return any(field_name in e.fields for e in self.entries)

    def __getitem__(self, name: str) -> Tolerance:
        """The entry ``name``."""
        for e in self.entries:
            if e.name == name:
                return e
        raise KeyError(name)

    @classmethod
    def from_covariance(cls, names: Sequence[str], values: Sequence[float], cov,
                        k_sigma: float = 3.0, source: str = 'identified') -> ModelTolerances:
        """Intervals ``value +- k_sigma sigma`` of identified model fields (absolute ranges).

        ``names``: model fields (:data:`MODEL_FIELDS`), ``values`` their estimates, ``cov`` the
        estimates' covariance (len(names) x len(names), in the fields' units).  The off-diagonal
        terms are not used: the box of the per-parameter intervals contains the k-sigma
        ellipsoid, so the propagated worst case is conservative.  A positive field whose
        interval reaches zero keeps :data:`POSITIVE_FLOOR` x its value as lower bound (said in
        the entry's ``doc``).
        """
        names = list(names)
        vals = np.asarray(values, np.float64)
        c = np.atleast_2d(np.asarray(cov, np.float64))
        n = len(names)
        if vals.shape != (n,) or c.shape != (n, n):
            raise ToleranceError(f'from_covariance: {n} names need {n} values and an {n}x{n} '
                                 f'covariance, got {vals.shape} and {c.shape}')
        if not (math.isfinite(k_sigma) and k_sigma > 0.0):
            raise ToleranceError(f'from_covariance: k_sigma must be > 0, got {k_sigma!r}')
        entries = []
        for i, name in enumerate(names):
            var = c[i, i]
            if not (math.isfinite(vals[i]) and math.isfinite(var) and var >= 0.0):
                raise ToleranceError(f'from_covariance: {name}: value {vals[i]!r} and variance '
                                     f'{var!r} must be finite, the variance >= 0')
            half = k_sigma * math.sqrt(var)
            lo, hi = vals[i] - half, vals[i] + half
            doc = f'{vals[i]:.6g} +- {k_sigma:g} sigma ({half:.3g})'
            if vals[i] > 0.0 and lo <= 0.0:
                lo = POSITIVE_FLOOR * vals[i]
                doc += f'; lower bound clamped to {POSITIVE_FLOOR:g} x the value (not ' \
                       'identifiable to better than its own size)'
            entries.append(Tolerance(name, 'absolute', lo, hi, fields=(name,), doc=doc))
        return cls(tuple(entries), source=f'{source} (k_sigma {k_sigma:g})')

    def merged(self, other: ModelTolerances) -> ModelTolerances:
        """These entries, replaced by ``other``'s where they move the same field or input."""
        taken = {f for e in other.entries for f in e.fields} | \
            {e.input for e in other.entries if e.input}
        keep = tuple(e for e in self.entries
                     if not (set(e.fields) & taken or (e.input and e.input in taken))
                     and e.name not in other.names)
        return ModelTolerances(keep + other.entries, source=f'{self.source} + {other.source}')

    def after_commissioning(self, params: FdiParams) -> tuple[ModelTolerances, dict]:
        """The tolerances of a commissioned joint: the drifting entries around its own model.

        A commissioning identifies the joint's parameters once (its cross-validated thresholds
        cover what the identification left uncertain); what moves while the joint works after
        that -- a winding warming up, a magnet losing flux, grease warming, a battery sagging,
        a torque sensor's zero -- keeps its declared tolerance (entries marked ``drifts``),
        now around the commissioned values.  A friction entry tracks this joint's own level
        (its ``level_nm`` belongs to the declared joint).  An absolute range that does not
        contain the commissioned value (another joint's bus) is left out.  Returns the
        tolerances and, per entry left out or changed, why.
        """
        keep: list[Tolerance] = []
        notes: dict[str, str] = {}
        for e in self.entries:
            if not e.drifts:
                notes[e.name] = ('the commissioning widens the spring-zero residuals by the '
                                 'gear\'s lost motion instead' if e.kind == 'hysteresis' else
                                 'identified by the commissioning (cross-validated thresholds)')
                continue
            if e.kind == 'friction' and math.isfinite(e.level_nm):
                e = replace(e, level_nm=math.nan)
                notes[e.name] = 'kept, around the friction level tracked on this joint'
            elif e.kind == 'absolute':
                v = getattr(params.model, e.fields[0])
                if not e.lo <= v <= e.hi:
                    notes[e.name] = (f'left out: the declared range [{e.lo:g}, {e.hi:g}] does '
                                     f'not contain this joint\'s {e.fields[0]} = {v:g}')
                    continue
                notes[e.name] = 'kept'
            else:
                notes[e.name] = 'kept'
            keep.append(e)
        return ModelTolerances(tuple(keep), source=f'{self.source}, drifting entries after '
                                                   'commissioning'), notes

    # ------------------------------------------------------------------ YAML
    def to_mapping(self) -> dict:
        """The ``fdi_tolerances`` body (also embedded in a thresholds file)."""
        return {'source': self.source,
                'parameters': {e.name: e.to_dict() for e in self.entries}}

    @classmethod
    def from_mapping(cls, body, where: str = '<tolerances>') -> ModelTolerances:
        """Parse an ``fdi_tolerances`` body: ``source`` and ``parameters: {name: entry}``."""
        if not isinstance(body, Mapping) or not isinstance(body.get('parameters', {}), Mapping):
            raise ToleranceError(f'{where}: expected a mapping with "parameters"')
        entries = []
        for name, ent in (body.get('parameters') or {}).items():
            entries.append(_entry(str(name), ent, f'{where}: {name}'))
        try:
            return cls(tuple(entries), source=str(body.get('source', 'declared')))
        except ToleranceError as err:
            raise ToleranceError(f'{where}: {err}') from err

    def to_yaml(self) -> str:
        """The YAML document :meth:`from_yaml` reads."""
        return yaml.safe_dump({'fdi_tolerances': self.to_mapping()}, sort_keys=False)

    @classmethod
    def from_yaml(cls, text: str, source: str = '<yaml>') -> ModelTolerances:
        """Parse a tolerances document."""
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise ToleranceError(f'{source}: not YAML: {err}') from err
        if not isinstance(doc, Mapping) or 'fdi_tolerances' not in doc:
            raise ToleranceError(f'{source}: expected a mapping "fdi_tolerances"')
        return cls.from_mapping(doc['fdi_tolerances'], source)

    @classmethod
    def load(cls, path: str | Path | None = None) -> ModelTolerances:
        """Load a tolerances file (default: the declared one shipped with the package)."""
        p = Path(path) if path is not None else default_tolerances_path()
        try:
            text = p.read_text()
        except OSError as err:
            raise ToleranceError(f'cannot read tolerances file {p}: {err}') from err
        return cls.from_yaml(text, str(p))

    def save(self, path: str | Path) -> None:
        """Write a tolerances file."""
        Path(path).write_text('# FDI model tolerances (joint_fdi.core.tolerances)\n'
                              + self.to_yaml())


def _entry(name: str, ent, where: str) -> Tolerance:
    if not isinstance(ent, Mapping):
        raise ToleranceError(f'{where}: expected a mapping')
    kinds = [k for k in KINDS if k in ent]
    if len(kinds) != 1:
        raise ToleranceError(f'{where}: give exactly one of {", ".join(KINDS)}')
    kind = kinds[0]
    bounds = ent[kind]
    if not (isinstance(bounds, list) and len(bounds) == 2
            and all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)):
        raise ToleranceError(f'{where}.{kind} must be two numbers [lo, hi], got {bounds!r}')
    flds = ent.get('fields', [])
    if isinstance(flds, str):
        flds = [flds]
    if not isinstance(flds, list):
        raise ToleranceError(f'{where}.fields must be a list of model fields')
    unknown = sorted(set(ent) - {kind, 'fields', 'input', 'doc', 'level_nm', 'relaxation_rad',
                                 'drifts'})
    if unknown:
        raise ToleranceError(f'{where}: unknown key {unknown[0]!r}')
    extra = {}
    for key in ('level_nm', 'relaxation_rad'):
        v = ent.get(key, math.nan)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ToleranceError(f'{where}.{key} must be a number, got {v!r}')
        extra[key] = float(v)
    drifts = ent.get('drifts', False)
    if not isinstance(drifts, bool):
        raise ToleranceError(f'{where}.drifts must be true or false, got {drifts!r}')
    try:
        return Tolerance(name, kind, float(bounds[0]), float(bounds[1]),
                         fields=tuple(str(f) for f in flds), input=str(ent.get('input', '')),
                         doc=str(ent.get('doc', '')), drifts=drifts, **extra)
    except ToleranceError as err:
        raise ToleranceError(f'{where}: {err}') from err


def default_tolerances_path() -> Path:
    """The declared tolerances shipped with the package."""
    return Path(str(resources.files('joint_fdi') / 'config' / 'fdi_tolerances.yaml'))
