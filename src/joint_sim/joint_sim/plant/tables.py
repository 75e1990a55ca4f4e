"""Periodic lookup tables: BEMF shape lambda(theta_e) and cogging torque tau_C(theta_m).

Tables are sampled on a uniform grid over one period [0, 2 pi) and interpolated linearly with
wrap-around, like the measured tables of the thesis (Fig. 4.5).  A table can be loaded from a CSV
file of a measurement (any grid; it is resampled onto the uniform grid).
"""
from __future__ import annotations

import math
from pathlib import Path

import numba
import numpy as np
from numpy.typing import NDArray

TABLE_POINTS = 3600
TWO_PI = 2.0 * math.pi


class TableError(ValueError):
    """A lookup-table file is missing, malformed or not periodic."""


@numba.njit(cache=True, error_model='numpy')
def periodic_lookup(table: NDArray[np.float64], angle_rad: float) -> float:
    """Linear interpolation in a table sampled uniformly over [0, 2 pi), angle wrapped."""
    n = table.shape[0]
    x = (angle_rad / TWO_PI) * n
    x = x - math.floor(x / n) * n
    i = int(math.floor(x))
    frac = x - i
    if i >= n:
        i = 0
    j = i + 1
    if j >= n:
        j = 0
    return table[i] + frac * (table[j] - table[i])


@numba.njit(cache=True, error_model='numpy')
def periodic_lookup_row(table: NDArray[np.float64], row: int, n: int, angle_rad: float) -> float:
    """:func:`periodic_lookup` in row ``row`` of a flattened (rows * n) table, without a view."""
    x = (angle_rad / TWO_PI) * n
    x = x - math.floor(x / n) * n
    i = int(math.floor(x))
    frac = x - i
    if i >= n:
        i = 0
    j = i + 1
    if j >= n:
        j = 0
    base = row * n
    return table[base + i] + frac * (table[base + j] - table[base + i])


def _grid(n: int = TABLE_POINTS) -> NDArray[np.float64]:
    return np.arange(n) * (TWO_PI / n)


def _resample(x: NDArray[np.float64], y: NDArray[np.float64], what: str) -> NDArray[np.float64]:
    if x.ndim != 1 or x.size < 4 or not np.all(np.isfinite(x)) or not np.all(np.isfinite(y)):
        raise TableError(f'{what}: need >= 4 finite rows')
    if np.any(np.diff(x) <= 0):
        raise TableError(f'{what}: angle column must be strictly increasing')
    if x[0] < 0 or x[-1] - x[0] > TWO_PI + 1e-9:
        raise TableError(f'{what}: angles must lie in one period [0, 2 pi]')
    g = _grid()
    return np.interp(g, x, y, period=TWO_PI)


def _read_csv(path: str | Path, what: str) -> NDArray[np.float64]:
    try:
        data = np.loadtxt(path, delimiter=',', comments='#', ndmin=2, dtype=float)
    except (OSError, ValueError) as err:
        raise TableError(f'{what}: cannot read {path}: {err}') from err
    return data


def bemf_tables(csv_path: str = '') -> NDArray[np.float64]:
    """BEMF shapes of the three phases, shape (3, TABLE_POINTS), over theta_e.

    Default: lambda_ab = sin(theta_e), lambda_bc = sin(theta_e - 2 pi/3),
    lambda_ca = sin(theta_e + 2 pi/3) (parameter file: sinusoid, no 3rd harmonic).
    A CSV holds ``theta_e_rad, lambda_ab[, lambda_bc, lambda_ca]``; with one shape column the
    other phases are the same shape shifted by -+2 pi/3.
    """
    g = _grid()
    if not csv_path:
        return np.stack([np.sin(g), np.sin(g - TWO_PI / 3), np.sin(g + TWO_PI / 3)])
    data = _read_csv(csv_path, 'BEMF table')
    if data.shape[1] not in (2, 4):
        raise TableError(f'BEMF table {csv_path}: need 2 or 4 columns, got {data.shape[1]}')
    ab = _resample(data[:, 0], data[:, 1], f'BEMF table {csv_path}')
    if data.shape[1] == 4:
        bc = _resample(data[:, 0], data[:, 2], f'BEMF table {csv_path}')
        ca = _resample(data[:, 0], data[:, 3], f'BEMF table {csv_path}')
    else:
        shift = TABLE_POINTS // 3
        bc = np.roll(ab, shift)      # lambda_bc(theta) = lambda_ab(theta - 2 pi/3)
        ca = np.roll(ab, -shift)     # lambda_ca(theta) = lambda_ab(theta + 2 pi/3)
    return np.stack([ab, bc, ca])


def cogging_table(amplitude_nm: float, periods_per_rev: int,
                  csv_path: str = '') -> NDArray[np.float64]:
    """Cogging torque over theta_m in N m, shape (TABLE_POINTS,).

    Default: ``amplitude_nm * sin(periods_per_rev * theta_m)``; a CSV holds
    ``theta_m_rad, tau_nm`` over one mechanical revolution.
    """
    g = _grid()
    if not csv_path:
        return amplitude_nm * np.sin(periods_per_rev * g)
    data = _read_csv(csv_path, 'cogging table')
    if data.shape[1] != 2:
        raise TableError(f'cogging table {csv_path}: need 2 columns, got {data.shape[1]}')
    return _resample(data[:, 0], data[:, 1], f'cogging table {csv_path}')
