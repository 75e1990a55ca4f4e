"""CSV logs as arrays: each data row's time and every mapped signal in SI units.

:func:`read_csv_columns` reads a CSV log through a column mapping
(:class:`joint_fdi.io.mapping.SourceMapping` of kind 'csv'): the header row names the columns;
each later row is one sample.  An entry of several columns is their mean (NaN if any is NaN);
``scale`` (with the factor of ``unit``) and ``offset`` give SI, then a per-input factor (the gear
ratio for a motor angle at the link side).  An empty or ``nan``/``na``/``null`` cell is NaN.
Every problem raises :class:`joint_fdi.io.errors.SourceError` naming the file, row and column;
a column the file lacks is listed with the similar ones the file has.
"""
from __future__ import annotations

from collections.abc import Mapping
import csv
from dataclasses import dataclass
import difflib
import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from joint_fdi.io.errors import SourceError
from joint_fdi.io.mapping import InputMap, SourceMapping

#: cells read as NaN (lower case)
NAN_CELLS = ('', 'nan', 'na', 'null', 'none')
#: at most this many header columns are listed in an error
HEADER_SHOWN = 60


@dataclass
class CsvColumns:
    """A CSV log's data rows: times (s), file lines and the mapped signals (SI) per row."""

    t_s: NDArray[np.float64]
    lines: NDArray[np.int64]
    #: input or velocity name -> (rows,) values in SI units
    values: dict


def _cell(text: str, line: int, column: str, path: Path) -> float:
    s = text.strip()
    if s.lower() in NAN_CELLS:
        return math.nan
    try:
        return float(s)
    except ValueError:
        raise SourceError(f'{path}: row {line}, column {column!r}: not a number: '
                          f'{text!r}') from None


def _missing_columns(path: Path, header: list[str], missing: list[tuple[str, str]]) -> str:
    """The error text for columns the header lacks, each with the similar ones it has."""
    parts = []
    for col, who in missing:
        similar = difflib.get_close_matches(col, header, n=4, cutoff=0.6)
        hint = f'; similar: {", ".join(repr(c) for c in similar)}' if similar else ''
        parts.append(f'{col!r} ({who}{hint})')
    shown = header if len(header) <= HEADER_SHOWN else header[:HEADER_SHOWN] + ['...']
    hint = ''
    if len(header) == 1:
        other = [d for d in ',;\t| ' if d in header[0]]
        if other:
            hint = f' (one column: is the delimiter {other[0]!r} rather than the mapping\'s?)'
    return f'{path}: no column {", ".join(parts)}; the file has {shown}{hint}'


def _header(path: Path, mapping: SourceMapping) -> tuple[list[str], list, dict[str, int]]:
    """The header, the rows after it and the index of every column the mapping names."""
    try:
        with path.open(newline='') as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as err:
        raise SourceError(f'{path}: cannot read: {err}') from err
    if '\0' in text:
        raise SourceError(f'{path}: not a text file (NUL bytes)')
    try:
        rows = list(csv.reader(text.splitlines(), delimiter=mapping.delimiter))
    except csv.Error as err:
        raise SourceError(f'{path}: not a CSV file: {err}') from err
    if not rows or not any(c.strip() for c in rows[0]):
        raise SourceError(f'{path}: empty CSV (no header row)')
    header = [h.strip() for h in rows[0]]
    want: list[tuple[str, str]] = []
    if mapping.time_column:
        want.append((mapping.time_column, 'time_column'))
    for ent in (*mapping.inputs.values(), *mapping.velocities.values()):
        want += [(c, f'input {ent.name}') for c in ent.columns]
    missing = [(c, who) for c, who in want if c not in header]
    if missing:
        raise SourceError(_missing_columns(path, header, missing))
    twice = sorted({c for c, _ in want if header.count(c) > 1})
    if twice:
        raise SourceError(f'{path}: column {twice[0]!r} appears {header.count(twice[0])} times '
                          'in the header; which one is meant is unclear')
    return header, rows[1:], {c: header.index(c) for c, _ in want}


def read_csv_columns(path: Path, mapping: SourceMapping,
                     factors: Mapping[str, float] | None = None) -> CsvColumns:
    """Every data row of the CSV log ``path`` through ``mapping`` (see the module docstring).

    ``factors``: per input name a factor applied after scale and offset.  Times are the
    ``time_column`` x ``time_scale`` (finite, strictly increasing) or ``row / sample_rate_hz``.
    """
    header, rows, idx = _header(path, mapping)
    cols = list(idx)
    data, t_s, lines = [], [], []
    tcol = mapping.time_column
    t_prev = None
    for r, row in enumerate(rows):
        line = r + 2                                  # 1-based, after the header
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise SourceError(f'{path}: row {line} has {len(row)} cells, the header '
                              f'{len(header)}')
        cells = [_cell(row[idx[c]], line, c, path) for c in cols]
        if tcol:
            t = cells[0] * mapping.time_scale
            if not math.isfinite(t):
                raise SourceError(f'{path}: row {line}: time {tcol!r} is not finite')
        else:
            t = r / mapping.sample_rate_hz
        if t_prev is not None and not t > t_prev:
            raise SourceError(f'{path}: row {line}: time {t!r} s does not increase '
                              f'(previous row {t_prev!r} s)')
        t_prev = t
        t_s.append(t)
        lines.append(line)
        data.append(cells)
    if not data:
        raise SourceError(f'{path}: no data rows after the header')
    table = np.array(data, dtype=np.float64)
    at = {c: j for j, c in enumerate(cols)}
    factors = factors or {}
    values = {e.name: factors.get(e.name, 1.0) * _reduced(table, at, e)
              for e in (*mapping.inputs.values(), *mapping.velocities.values())}
    return CsvColumns(np.array(t_s, dtype=np.float64), np.array(lines, dtype=np.int64), values)


def _reduced(table: NDArray[np.float64], at: dict[str, int], ent: InputMap) -> NDArray:
    """``scale x reduce(columns) + offset`` of one entry (the mean of several; NaN if any)."""
    raw = table[:, [at[c] for c in ent.columns]]
    v = raw[:, 0] if raw.shape[1] == 1 else raw.mean(axis=1)
    with np.errstate(over='ignore', invalid='ignore'):
        return ent.scale * v + ent.offset
