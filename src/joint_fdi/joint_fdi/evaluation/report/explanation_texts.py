"""The curated texts of the report's reasons (``explanations.yaml``): loaded, checked, rendered.

The file holds prose with named placeholders; the code that computes the figures is
:mod:`joint_fdi.evaluation.report.explanations`, which says which fields exist (a name and a
type each).  :func:`load_texts` checks the whole file against them when it loads it, so a typo
fails at once with its place in the file and not, half-rendered, in some report:

- an unknown or a missing key, a value of the wrong type;
- a placeholder no code fills, a conversion (``!r``), an attribute or index lookup, or a format
  spec the field's type cannot take;
- a rule naming an unknown reason, a reason no rule names, a pattern that matches no thesis
  table, column, fault kind or cell status.

:func:`render` fills a text; a field whose figure the runs do not give (None) prints as ``-``.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path
import string
from typing import Any

import yaml

#: the statuses of a thesis-table cell (:func:`joint_fdi.evaluation.thesis_reference.compare`)
STATUSES = ('agree', 'partial', 'ours_detects', 'ours_misses')
#: the rule lists: the thesis cells take every pattern, the two fault lists kind and target
RULE_KEYS = {'thesis_cells': ('tables', 'columns', 'kinds', 'targets', 'status'),
             'unobservable': ('kinds', 'targets', 'variants'),
             'undetected': ('kinds', 'targets', 'variants')}
#: the signal variants a fault rule may name (joint_fdi.evaluation.campaign.scenarios.VARIANTS)
VARIANTS = ('full', 'prototype')
_SAMPLE = {float: 1.0, int: 1, str: 'x'}

FieldTypes = Mapping[str, type]


class ExplanationsError(ValueError):
    """The curated texts cannot be used: unreadable file, unknown key, unfilled placeholder."""


@dataclass(frozen=True)
class Reason:
    """One curated reason: its text, the field set it quotes and the text without them."""

    text: str
    fields: str | None = None
    fallback: str | None = None


@dataclass(frozen=True)
class Rule:
    """Where a reason applies: ``fnmatch`` patterns, ``|`` between alternatives, ``*`` any."""

    reason: str
    tables: str = '*'
    columns: str = '*'
    kinds: str = '*'
    targets: str = '*'
    status: str = '*'
    variants: str = '*'

    def applies(self, table: str, column: str, key: tuple[str, str], status: str,
                variant: str = '*') -> bool:
        """Whether the rule speaks about this cell (``'*'`` arguments match any pattern)."""
        return all(value == '*' or _match(pattern, value) for pattern, value in (
            (self.tables, table), (self.columns, column), (self.kinds, key[0]),
            (self.targets, key[1]), (self.status, status), (self.variants, variant)))


@dataclass(frozen=True)
class Texts:
    """The checked content of the file."""

    evidence: dict[str, str]
    reasons: dict[str, Reason]
    rules: dict[str, tuple[Rule, ...]]


@dataclass(frozen=True)
class Vocabulary:
    """What the code provides and what the patterns may name (the file is checked against it).

    Parameters
    ----------
    evidence_sentences
        The keys of ``evidence`` the code renders.
    evidence_fields
        The fields of the evidence sentences, name -> type.
    common_fields
        The fields every reason may quote (the physics context and the runs' figures).
    field_sets
        Per field set a reason may name, its extra fields.
    tables, columns, kinds
        The thesis table numbers, their column names and the fault kinds the patterns of the
        rules may match.
    """

    evidence_sentences: tuple[str, ...]
    evidence_fields: FieldTypes
    common_fields: FieldTypes
    field_sets: Mapping[str, FieldTypes]
    tables: tuple[str, ...]
    columns: tuple[str, ...]
    kinds: tuple[str, ...]


def _match(pattern: str, value: str) -> bool:
    return any(fnmatchcase(value, p) for p in pattern.split('|'))


class _DashFormatter(string.Formatter):
    """``str.format`` that prints a missing figure (None) as ``-``."""

    def format_field(self, value: Any, format_spec: str) -> str:
        return '-' if value is None else format(value, format_spec)


_FORMATTER = _DashFormatter()


def render(template: str, fields: Mapping[str, Any]) -> str:
    """``template`` with its placeholders filled from ``fields`` (None prints as ``-``)."""
    return _FORMATTER.vformat(template, (), fields)


# ----------------------------------------------------------------------------- checking
def _check_template(where: str, text: Any, fields: FieldTypes) -> str:
    if not isinstance(text, str) or not text.strip():
        raise ExplanationsError(f'{where}: expected a text, got {text!r}')
    try:
        parsed = list(string.Formatter().parse(text))
    except ValueError as err:
        raise ExplanationsError(f'{where}: {err} in {text!r}') from err
    for _, name, spec, conversion in parsed:
        if name is None:
            continue
        if not name.isidentifier():
            raise ExplanationsError(f'{where}: placeholder {{{name}}} is not a field name '
                                    '(no attribute, index or positional fields)')
        if name not in fields:
            raise ExplanationsError(f'{where}: no code fills the placeholder {{{name}}} '
                                    f'(fields here: {", ".join(sorted(fields))})')
        if conversion is not None or '{' in (spec or ''):
            raise ExplanationsError(f'{where}: {{{name}}}: no conversion or nested field')
        try:
            format(_SAMPLE[fields[name]], spec or '')
        except (ValueError, TypeError) as err:
            raise ExplanationsError(f'{where}: {{{name}:{spec}}}: {err}') from err
    return text


def _mapping(where: str, value: Any, allowed: Iterable[str], required: Iterable[str] = ()
             ) -> dict:
    if not isinstance(value, dict):
        raise ExplanationsError(f'{where}: expected a mapping, got {type(value).__name__}')
    allowed = tuple(allowed)
    unknown = sorted(str(k) for k in value if k not in allowed)
    if unknown:
        raise ExplanationsError(f'{where}: unknown key {unknown[0]!r} (known: '
                                f'{", ".join(allowed)})')
    missing = [k for k in required if k not in value]
    if missing:
        raise ExplanationsError(f'{where}: missing key {missing[0]!r}')
    return value


def _check_reason(where: str, entry: Any, vocab: Vocabulary) -> Reason:
    entry = _mapping(where, entry, ('fields', 'text', 'fallback'), ('text',))
    fields = entry.get('fields')
    if fields is not None and fields not in vocab.field_sets:
        raise ExplanationsError(f'{where}.fields: unknown field set {fields!r} (known: '
                                f'{", ".join(sorted(vocab.field_sets))})')
    if fields is None and 'fallback' in entry:
        raise ExplanationsError(f'{where}.fallback: a fallback needs a field set (fields)')
    extra = vocab.field_sets[fields] if fields is not None else {}
    text = _check_template(f'{where}.text', entry['text'], {**vocab.common_fields, **extra})
    fallback = entry.get('fallback')
    if fallback is not None:
        fallback = _check_template(f'{where}.fallback', fallback, vocab.common_fields)
    return Reason(text, fields, fallback)


def _check_pattern(where: str, pattern: Any, known: Iterable[str] | None) -> str:
    if not isinstance(pattern, str) or not pattern:
        raise ExplanationsError(f'{where}: expected a pattern text, got {pattern!r}')
    if known is not None:
        known = tuple(known)
        for alt in pattern.split('|'):
            if not any(fnmatchcase(k, alt) for k in known):
                raise ExplanationsError(f'{where}: {alt!r} matches none of '
                                        f'{", ".join(known)}')
    return pattern


def _check_rules(where: str, items: Any, keys: tuple[str, ...], reasons: Mapping[str, Reason],
                 vocab: Vocabulary) -> tuple[Rule, ...]:
    if not isinstance(items, list) or not items:
        raise ExplanationsError(f'{where}: expected a list of rules')
    known = {'tables': vocab.tables, 'columns': vocab.columns, 'kinds': vocab.kinds,
             'targets': None, 'status': STATUSES, 'variants': VARIANTS}
    out = []
    for i, item in enumerate(items):
        at = f'{where}[{i}]'
        item = _mapping(at, item, ('reason',) + keys, ('reason',))
        if item['reason'] not in reasons:
            raise ExplanationsError(f'{at}.reason: unknown reason {item["reason"]!r}')
        patterns = {k: _check_pattern(f'{at}.{k}', v, known[k]) for k, v in item.items()
                    if k != 'reason'}
        out.append(Rule(item['reason'], **patterns))
    return tuple(out)


def check_texts(doc: Any, vocab: Vocabulary, source: str = 'explanations') -> Texts:
    """The checked :class:`Texts` of a parsed file (:class:`ExplanationsError` on a fault)."""
    doc = _mapping(source, doc, ('evidence', 'reasons', 'rules'), ('evidence', 'reasons', 'rules'))
    ev = _mapping(f'{source}: evidence', doc['evidence'], vocab.evidence_sentences,
                  vocab.evidence_sentences)
    evidence = {k: _check_template(f'{source}: evidence.{k}', v, vocab.evidence_fields)
                for k, v in ev.items()}
    if not isinstance(doc['reasons'], dict) or not doc['reasons']:
        raise ExplanationsError(f'{source}: reasons: expected a mapping of reasons')
    reasons = {str(name): _check_reason(f'{source}: reasons.{name}', entry, vocab)
               for name, entry in doc['reasons'].items()}
    rules_doc = _mapping(f'{source}: rules', doc['rules'], RULE_KEYS, RULE_KEYS)
    rules = {name: _check_rules(f'{source}: rules.{name}', rules_doc[name], keys, reasons, vocab)
             for name, keys in RULE_KEYS.items()}
    named = {r.reason for rs in rules.values() for r in rs}
    unused = [name for name in reasons if name not in named]
    if unused:
        raise ExplanationsError(f'{source}: reasons.{unused[0]}: no rule names this reason')
    return Texts(evidence, reasons, rules)


def load_texts(path: str | Path, vocab: Vocabulary) -> Texts:
    """Read and check a texts file (:class:`ExplanationsError` with its place on a fault)."""
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text(encoding='utf-8'))
    except OSError as err:
        raise ExplanationsError(f'{p}: cannot read the texts: {err}') from err
    except yaml.YAMLError as err:
        raise ExplanationsError(f'{p}: not valid YAML: {err}') from err
    return check_texts(doc, vocab, str(p))
