"""A schedule of faults: validated, conflict-free, with the time profile of each fault.

The schedule is the ground truth of a run: the fault node publishes it (latched) as YAML, every
node that applies faults evaluates it at the sample time, and the recorder stores it.
:func:`level` is the one place where a fault's time profile (thesis 3.1) is evaluated.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml

from joint_faults.catalogue import KINDS, FaultError, FaultSpec, make_spec, overlap, slots

#: intermittent patterns are generated up to this time after the start (s)
PATTERN_HORIZON_S = 7200.0


@lru_cache(maxsize=256)
def _pattern(on_s: float, off_s: float, jitter: float, seed: int,
             span_s: float) -> np.ndarray:
    """Edges [t_on0, t_off0, t_on1, ...] relative to the start, covering ``span_s``."""
    rng = np.random.default_rng(seed)
    mean = 0.5 * (on_s + off_s)
    n = int(min(span_s, PATTERN_HORIZON_S) / mean) + 4
    f = rng.uniform(1.0 - jitter, 1.0 + jitter, size=2 * n)
    lengths = np.empty(2 * n)
    lengths[0::2] = on_s * f[0::2]
    lengths[1::2] = off_s * f[1::2]
    return np.concatenate(([0.0], np.cumsum(lengths)))


def level(spec: FaultSpec, t: float) -> float:
    """The fault's share of its size at time ``t`` (0 inactive .. 1 full size)."""
    if t < spec.start_s or t >= spec.end_s:
        return 0.0
    dt = t - spec.start_s
    if spec.profile == 'abrupt':
        return 1.0
    if spec.profile == 'drift':
        span = abs(spec.magnitude - KINDS[spec.kind].healthy)
        return 1.0 if span == 0.0 else min(1.0, spec.rate * dt / span)
    span = spec.duration_s if spec.duration_s is not None else PATTERN_HORIZON_S
    edges = _pattern(spec.on_s, spec.off_s, spec.jitter, spec.seed, span)
    i = int(np.searchsorted(edges, dt, side='right')) - 1
    return 1.0 if i % 2 == 0 and i < edges.size - 1 else 0.0


def value(spec: FaultSpec, t: float) -> float:
    """The fault's effective magnitude at ``t`` (the healthy value when inactive)."""
    h = KINDS[spec.kind].healthy
    return h + (spec.magnitude - h) * level(spec, t)


@dataclass(frozen=True)
class Schedule:
    """An immutable, conflict-free list of faults with a revision counter."""

    faults: tuple = ()
    revision: int = 0

    def ids(self) -> list[str]:
        return [f.id for f in self.faults]

    def add(self, spec: FaultSpec) -> Schedule:
        """A new schedule with ``spec`` added (FaultError if the id exists or it conflicts)."""
        if spec.id in self.ids():
            raise FaultError('id', f'a fault with id {spec.id!r} is already scheduled')
        mine = slots(spec)
        for other in self.faults:
            if mine & slots(other) and overlap(spec, other):
                shared = ', '.join(sorted(mine & slots(other)))
                raise FaultError('start_s', f'overlaps fault {other.id!r} ({other.kind} on '
                                 f'{other.target}, {other.start_s:g} s to {other.end_s:g} s) on '
                                 f'{shared}')
        return Schedule(self.faults + (spec,), self.revision + 1)

    def remove(self, fault_id: str) -> Schedule:
        if fault_id not in self.ids():
            raise FaultError('id', f'no scheduled fault with id {fault_id!r}')
        return Schedule(tuple(f for f in self.faults if f.id != fault_id), self.revision + 1)

    def cleared(self) -> Schedule:
        return Schedule((), self.revision + 1)

    def next_id(self, kind: str) -> str:
        n = 1
        while f'{kind}_{n}' in self.ids():
            n += 1
        return f'{kind}_{n}'

    def active(self, t: float) -> list[FaultSpec]:
        """Faults whose window contains ``t`` (intermittent ones only while on)."""
        return [f for f in self.faults if level(f, t) > 0.0]

    # ------------------------------------------------------------------ files and messages
    def to_dict(self) -> dict:
        return {'revision': self.revision, 'faults': [f.to_dict() for f in self.faults]}

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_dict(cls, d, base: Schedule | None = None) -> Schedule:
        """Schedule from ``{'faults': [...]}`` (or a bare list), added on top of ``base``."""
        if isinstance(d, dict):
            items = d.get('faults', [])
            revision = d.get('revision', 0)
        else:
            items, revision = d, 0
        if not isinstance(items, list):
            raise FaultError('faults', 'must be a list of fault mappings')
        sched = base if base is not None else cls((), int(revision) if isinstance(
            revision, int) else 0)
        for i, item in enumerate(items):
            try:
                default_id = sched.next_id(item.get('kind', 'fault')) \
                    if isinstance(item, dict) else ''
                sched = sched.add(make_spec(item, default_id=default_id))
            except FaultError as err:
                raise FaultError(f'faults[{i}].{err.field}', err.reason) from None
        if base is None and isinstance(d, dict) and isinstance(revision, int):
            sched = Schedule(sched.faults, revision)
        return sched

    @classmethod
    def from_yaml(cls, text: str, base: Schedule | None = None) -> Schedule:
        try:
            d = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise FaultError('scenario', f'not valid YAML: {err}') from None
        if d is None:
            d = {'faults': []}
        if isinstance(d, dict) and 'faults' not in d and 'kind' in d:
            d = {'faults': [d]}
        return cls.from_dict(d, base)

    @classmethod
    def load(cls, path: str | Path, base: Schedule | None = None) -> Schedule:
        """Read a scenario file (YAML: ``faults: [{kind: ..., target: ..., ...}, ...]``).

        A relative path is found as :func:`find_scenario` does (also from another directory
        than the workspace's).
        """
        try:
            text = find_scenario(path).read_text()
        except OSError as err:
            raise FaultError('scenario', f'cannot read {path}: {err}') from None
        return cls.from_yaml(text, base)


PACKAGE = 'joint_faults'


def _package_roots() -> list[Path]:
    """Where this package's files lie: its installed share (colcon), then its source folder."""
    roots = []
    try:
        from ament_index_python.packages import get_package_share_directory
        roots.append(Path(get_package_share_directory(PACKAGE)))
    except (ImportError, LookupError, ValueError):
        pass                                # no ament index (a venv without colcon)
    src = Path(__file__).resolve().parents[1]
    if (src / 'scenarios').is_dir():
        roots.append(src)
    return roots


def find_scenario(path: str | Path, cwd: str | Path | None = None) -> Path:
    """The scenario file ``path`` names, wherever the caller was started from.

    An absolute path is taken as it is.  A relative one is looked up from ``cwd`` (default:
    the current directory), then in the package's installed share and its source folder --
    as given, without a leading ``.../joint_faults/`` (the README's
    ``src/joint_faults/scenarios/example.yaml``), and as ``scenarios/<name>``.  Raises
    :class:`FaultError` naming every place looked in.
    """
    p = Path(path)
    if p.is_absolute():
        if p.is_file():
            return p
        raise FaultError('path', f'cannot read {p}: no such file')
    tried = [Path(cwd or Path.cwd()) / p]
    parts = p.parts
    tails = [p]
    if PACKAGE in parts:
        tails.append(Path(*parts[parts.index(PACKAGE) + 1:]))
    tails.append(Path('scenarios') / p.name)
    for root in _package_roots():
        tried += [root / t for t in tails if str(t) not in ('', '.')]
    for cand in tried:
        if cand.is_file():
            return cand
    raise FaultError('path', f'cannot read {path}: no such file; looked in ' +
                     ', '.join(str(c) for c in dict.fromkeys(tried)))


def intervals(spec: FaultSpec, t_end: float) -> list[tuple[float, float]]:
    """The on-intervals of ``spec`` up to ``t_end`` (for plots and scoring)."""
    end = min(spec.end_s, t_end)
    if spec.start_s >= end:
        return []
    if spec.profile != 'intermittent':
        return [(spec.start_s, end)]
    span = spec.duration_s if spec.duration_s is not None else PATTERN_HORIZON_S
    edges = spec.start_s + _pattern(spec.on_s, spec.off_s, spec.jitter, spec.seed, span)
    out = []
    for a, b in zip(edges[0::2], edges[1::2]):
        if a >= end:
            break
        out.append((float(a), float(min(b, end))))
    return out


__all__ = ['Schedule', 'level', 'value', 'intervals']
