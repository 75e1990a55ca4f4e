"""What the sensors allow: structural isolability of the joint's components, and sensor advice.

``fdi_isolability [--out DIR] [--variants full,prototype] [--pairs]``

The structural model (:mod:`joint_fdi.evaluation.structural_model`, analysed with the Linkoping
Fault Diagnosis Toolbox) gives, for a signal set, which catalogue faults are detectable and which
pairs are isolable: fault i is isolable from fault j when some testable subsystem (an MSO set) is
moved by i and not by j.  The isolation names *components*
(:func:`joint_fdi.evaluation.report.scenario_summary.expected_component`), so here

- component A is *not isolable from* B when some detectable fault of A is not isolable from some
  detectable fault of B (the structure cannot rule B out for every fault A may have);
- a component's *ambiguity set* is every component it is not isolable from (its row): the
  smallest set an honest verdict can name when that component is faulty, whatever the
  residuals; the *isolability classes* group the components linked by mutual non-isolability;
- *sensor advice*: each candidate sensor (:data:`CANDIDATES`: signals of the full set the
  prototype lacks, and sensors neither has) is added to the model with a fault of its own, and
  the ambiguity sets it shrinks are listed (with ``--pairs``, every pair too).

Structural isolability is necessary, not sufficient: a class that the structure splits can still
be confused where a fault's effect is below the model's uncertainty.  Faults the structure
cannot detect at all are listed apart and enter no class.

This module is an evaluation tool (it imports the toolbox), never part of the FDI core.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations
from pathlib import Path
import sys

import numpy as np

from joint_fdi.evaluation import structural_model as sm
from joint_fdi.evaluation.report.scenario_summary import expected_component

#: candidate sensors for the advice: name -> (FDI inputs it adds, model variables a new sensor
#: measures, what it is)
CANDIDATES = {
    'u_dc': (('u_dc',), (), "the bus voltage (the drive's ADC; the full set logs it)"),
    'tau_m_des': (('tau_m_des',), (), "the controller's torque command (the full set logs it)"),
    'line_currents': (('i1', 'i2', 'i3'), (), 'the three line currents (the full set logs them)'),
    'link_velocity': ((), ('wq',), 'a link-side velocity sensor (tachometer, gyroscope)'),
    'link_acceleration': ((), ('dwq',), 'a link-side accelerometer'),
    'motor_torque': ((), ('taum',), 'the motor-side torque before the gear (a shaft torque '
                                    'sensor)'),
}
#: the FDI inputs of the signal sets the report analyses
VARIANT_INPUTS = {'full': None, 'prototype': ('q', 'theta_m', 'tau_j', 'i_q')}


class IsolabilityError(ValueError):
    """A variant or candidate sensor the analysis does not know."""


@dataclass(frozen=True)
class Isolability:
    """The components' structural isolability for one signal set (and added sensors)."""

    variant: str
    added: tuple[str, ...]
    components: tuple[str, ...]
    #: ``not_isolable[a][b]``: some detectable fault of component a is not isolable from one of b
    not_isolable: tuple[tuple[bool, ...], ...]
    classes: tuple[tuple[str, ...], ...]
    #: (kind, target) of the catalogue faults the signals cannot detect
    undetectable: tuple[tuple[str, str], ...]
    #: per component: its detectable faults that cannot be told from a fault of another one
    confused: tuple[tuple[tuple[str, str], ...], ...] = ()

    def ambiguity(self, component: str) -> tuple[str, ...]:
        """The components a fault of ``component`` cannot be told from (its row).

        The smallest set an honest verdict can name when that component is faulty.
        """
        if component not in self.components:
            raise IsolabilityError(f'{component!r} is no component with a detectable fault '
                                   f'(components: {", ".join(self.components)})')
        row = self.not_isolable[self.components.index(component)]
        return tuple(c for c, x in zip(self.components, row) if x)

    def confused_faults(self, component: str) -> tuple[tuple[str, str], ...]:
        """The faults of ``component`` that cannot be told from another component's."""
        self.ambiguity(component)
        return self.confused[self.components.index(component)]

    def class_of(self, component: str) -> tuple[str, ...]:
        """The isolability class holding ``component``."""
        for c in self.classes:
            if component in c:
                return c
        raise IsolabilityError(f'{component!r} is no component with a detectable fault '
                               f'(components: {", ".join(self.components)})')


def _inputs(variant: str):
    if variant not in VARIANT_INPUTS:
        raise IsolabilityError(f'unknown variant {variant!r} (known: '
                               f'{", ".join(VARIANT_INPUTS)})')
    return VARIANT_INPUTS[variant]


def _signals(variant: str, sensors: Sequence[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(known signals, added sensor variables)`` of the variant with candidate ``sensors``."""
    bad = [s for s in sensors if s not in CANDIDATES]
    if bad:
        raise IsolabilityError(f'unknown candidate sensor {bad[0]!r} (known: '
                               f'{", ".join(CANDIDATES)})')
    inputs = _inputs(variant)
    names = set(sm.SIGNAL_OF_INPUT if inputs is None else inputs)
    added: set[str] = set()
    for s in sensors:
        names |= set(CANDIDATES[s][0])
        added |= set(CANDIDATES[s][1])
    return tuple(sorted(sm.known_signals(sorted(names)))), tuple(sorted(added))


def _adds_something(variant: str, sensor: str) -> bool:
    inputs = _inputs(variant)
    have = set(sm.SIGNAL_OF_INPUT if inputs is None else inputs)
    fdi_inputs, variables, _ = CANDIDATES[sensor]
    return bool(variables) or not set(fdi_inputs) <= have


def isolability(variant: str, sensors: Sequence[str] = ()) -> Isolability:
    """The components' isolability with the variant's signals and the candidate ``sensors``.

    A candidate that is a signal of the full set (the bus voltage, the command, the line
    currents) joins the known signals with its sensor model; the others are new sensors with
    faults of their own.  Computed once per (variant, sensors): the report asks per run.
    """
    return _isolability(variant, tuple(sensors))


@lru_cache(maxsize=64)
def _isolability(variant: str, sensors: tuple[str, ...]) -> Isolability:
    known, added = _signals(variant, sensors)
    st = sm.analyse(known, with_isolability=True, added=added)
    im = np.asarray(st.isolable, dtype=bool)
    n = len(st.faults)
    det = [f for f in st.faults if st.detectable[f]]
    comp_of = {f: expected_component(*f) for f in st.faults}
    comps = tuple(sorted({comp_of[f] for f in det}))
    idx = {f: i for i, f in enumerate(st.faults)}
    members = {c: [idx[f] for f in det if comp_of[f] == c] for c in comps}
    sub = im[:n, :n]
    mat = tuple(tuple(bool(sub[np.ix_(members[a], members[b])].any()) for b in comps)
                for a in comps)
    others = {a: [i for b in comps if b != a for i in members[b]] for a in comps}
    confused = tuple(tuple(st.faults[i] for i in members[a] if sub[i, others[a]].any())
                     for a in comps)
    return Isolability(variant, tuple(sensors), comps, mat, _classes(comps, mat),
                       st.undetectable(), confused)


def _classes(comps: Sequence[str], mat) -> tuple[tuple[str, ...], ...]:
    """Connected groups of mutual non-isolability (union-find over the components)."""
    parent = list(range(len(comps)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in combinations(range(len(comps)), 2):
        if mat[a][b] and mat[b][a]:
            parent[root(a)] = root(b)
    groups: dict[int, list[str]] = {}
    for i, c in enumerate(comps):
        groups.setdefault(root(i), []).append(c)
    return tuple(sorted((tuple(g) for g in groups.values()), key=lambda g: (-len(g), g)))


def sensor_advice(variant: str, pairs: bool = False) -> list[tuple[tuple[str, ...], list]]:
    """Per candidate sensor (set): ``(sensors, [(component, before, after)])``.

    ``before`` / ``after``: ``(ambiguity set, faults of the component confused with another
    one)``.  Only the components where the sensors shrink either are listed; candidates the
    variant already has are skipped.
    """
    base = isolability(variant)
    singles = [s for s in CANDIDATES if _adds_something(variant, s)]
    sets = [(s,) for s in singles] + (list(combinations(singles, 2)) if pairs else [])
    out = []
    for sensors in sets:
        after = isolability(variant, sensors)
        shrunk = []
        for c in base.components:
            before = (base.ambiguity(c), base.confused_faults(c))
            now = (tuple(x for x in after.ambiguity(c) if x in base.components),
                   after.confused_faults(c)) if c in after.components else before
            if len(before[0]) > 1 and (len(now[0]) < len(before[0])
                                       or len(now[1]) < len(before[1])):
                shrunk.append((c, before, now))
        out.append((sensors, shrunk))
    return out


def _fmt(cls: Sequence[str]) -> str:
    return '{' + ', '.join(cls) + '}'


def _faults(faults: Sequence[tuple[str, str]]) -> str:
    return ', '.join(f'{k}:{t}' for k, t in faults)


def matrix_markdown(variant: str) -> list[str]:
    """The component matrix and the ambiguity sets of ``variant``, as Markdown lines.

    ``x``: the row is not isolable from the column.
    """
    iso = isolability(variant)
    short = {c: str(k + 1) for k, c in enumerate(iso.components)}
    lines = ['| component | # | ' + ' | '.join(short[c] for c in iso.components) + ' |',
             '|---|---|' + '---|' * len(iso.components)]
    for a, row in zip(iso.components, iso.not_isolable):
        cells = ['x' if x else '.' for x in row]
        lines.append(f'| {a} | {short[a]} | ' + ' | '.join(cells) + ' |')
    lines += ['', 'Ambiguity sets -- what a fault of each component cannot be told from '
              '(its row; the smallest set an honest verdict can name when it is faulty):', '']
    for c in iso.components:
        conf = iso.confused_faults(c)
        lines.append(f'- {c}: {_fmt(iso.ambiguity(c))}' + (
            f' (for {len(conf)} of its faults: {_faults(conf)})' if conf else ''))
    return lines


def markdown(variants: Sequence[str], pairs: bool = False) -> str:
    """The isolability report: matrices, classes, undetectable faults, sensor advice."""
    lines = ['# Structural isolability of the joint', '',
             'Generated by `fdi_isolability` from the declared diagnosis model '
             '(`evaluation/structural_model.py`) with the Linkoping Fault Diagnosis Toolbox. '
             'A row component is *not isolable* from a column component (`x`) when some '
             'detectable fault of the row is structurally not isolable from one of the column; '
             'a class is a group of components linked both ways. Structure is necessary, not '
             'sufficient: a split class can still be confused below the model\'s uncertainty.',
             '']
    for v in variants:
        iso = isolability(v)
        lines += [f'## {v} ({", ".join(VARIANT_INPUTS[v] or ["every signal"])})', '']
        lines += matrix_markdown(v)
        lines += ['', 'Isolability classes (components linked by mutual non-isolability):', '']
        lines += [f'- {_fmt(c)}' for c in iso.classes]
        lines += ['', f'Not detectable with these signals ({len(iso.undetectable)} faults):', '']
        by_comp: dict[str, list[str]] = {}
        for k, t in iso.undetectable:
            by_comp.setdefault(expected_component(k, t), []).append(f'{k}:{t}')
        lines += [f'- {c}: {", ".join(sorted(fs))}' for c, fs in sorted(by_comp.items())] or \
            ['- none']
        lines += ['', '### Sensor advice', '',
                  '| added sensor(s) | ambiguity it shrinks (fault in: before -> after) |',
                  '|---|---|']
        for sensors, shrunk in sensor_advice(v, pairs):
            what = '; '.join(f'{c}: {_fmt(b[0])} ({len(b[1])} faults) -> {_fmt(a[0])}'
                             + (f' ({_faults(a[1])})' if a[1] and len(a[0]) > 1 else '')
                             for c, b, a in shrunk) or 'none'
            lines.append(f'| {" + ".join(sensors)} | {what} |')
        lines += ['', 'Candidates: ' + '; '.join(f'`{k}` {d}' for k, (_, _, d) in
                                                 CANDIDATES.items()) + '.', '']
    from joint_fdi.evaluation.residual_structure import markdown as residual_markdown
    lines += residual_markdown(variants)
    return '\n'.join(lines)


def variant_groups(variant: str) -> tuple[str, ...]:
    """The FDI's signal groups of a variant (a stream per group)."""
    from joint_fdi.core.signals import GROUP_NAMES, INPUT_GROUP, INPUT_NAMES
    inputs = _inputs(variant)
    if inputs is None:
        return GROUP_NAMES
    return tuple(g for i, g in enumerate(GROUP_NAMES)
                 if any(INPUT_GROUP[k] == i for k, n in enumerate(INPUT_NAMES) if n in inputs))


def ambiguity_config(variants: Sequence[str] = tuple(VARIANT_INPUTS)) -> dict:
    """The core's ambiguity table (``config/fdi_isolability.yaml``) from the toolbox analysis.

    Per variant: its signal groups and, per component the isolation can name, the other
    components it cannot be told from (only rows that hold another one).
    """
    from joint_fdi.core.isolation import COMPONENTS
    sets = {}
    for v in variants:
        iso = isolability(v)
        rows = {}
        for c in iso.components:
            others = [x for x in iso.ambiguity(c) if x != c and x in COMPONENTS]
            if c in COMPONENTS and others:
                rows[c] = others
        sets[v] = {'groups': list(variant_groups(v)), 'ambiguity': rows}
    return {'fdi_isolability': {'signal_sets': sets}}


_CONFIG_HEADER = """\
# The structural ambiguity the isolation widens its verdicts with (joint_fdi.core.isolation):
# per signal set, each component the structure of the joint cannot tell apart from the listed
# ones.  Generated -- do not edit -- by
#   fdi_isolability --config src/joint_fdi/joint_fdi/config/fdi_isolability.yaml
# from the declared diagnosis model (joint_fdi.evaluation.structural_model) with the Linkoping
# Fault Diagnosis Toolbox; test_isolability.py checks it against a fresh analysis.
"""


def config_text(variants: Sequence[str] = tuple(VARIANT_INPUTS)) -> str:
    """``fdi_isolability.yaml`` as text."""
    import yaml
    return _CONFIG_HEADER + yaml.safe_dump(ambiguity_config(variants), sort_keys=True,
                                           default_flow_style=None, width=96)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='fdi_isolability', description=__doc__.split('\n')[0])
    ap.add_argument('--out', default=None,
                    help='folder for isolability.md (default: print it)')
    ap.add_argument('--variants', default='full,prototype',
                    help=f'comma-separated signal sets ({", ".join(VARIANT_INPUTS)})')
    ap.add_argument('--pairs', action='store_true', help='also every pair of candidates')
    ap.add_argument('--config', default=None, metavar='YAML',
                    help="write the core's ambiguity table there (fdi_isolability.yaml) "
                         'for every variant')
    a = ap.parse_args(argv)
    variants = [v.strip() for v in a.variants.split(',') if v.strip()]
    try:
        for v in variants:
            _inputs(v)
        text = markdown(variants, a.pairs)
    except (IsolabilityError, sm.StructuralModelError) as err:
        print(f'fdi_isolability: {err}', file=sys.stderr)
        return 2
    if a.config is not None:
        try:
            Path(a.config).write_text(config_text())
        except OSError as err:
            print(f'fdi_isolability: cannot write {a.config}: {err}', file=sys.stderr)
            return 2
        print(f'wrote {a.config}')
        if a.out is None:
            return 0
    if a.out is None:
        print(text)
        return 0
    out = Path(a.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / 'isolability.md').write_text(text)
    except OSError as err:
        print(f'fdi_isolability: cannot write {out}: {err}', file=sys.stderr)
        return 2
    print(f'wrote {out / "isolability.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
