"""Settings of the order-spectrum detector (:mod:`joint_fdi.core.spectral`), validated on build."""
from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from joint_msgs_py.typed_params import ParameterError, Validated, build
from joint_msgs_py.typed_params import field_spec as _f


class SpectralParameterError(ParameterError):
    """A spectral-detector parameter is invalid; the message names the field."""


@dataclass(frozen=True)
class SpectralParams(Validated):
    """Settings of the order-spectrum detector (angles of the motor side)."""

    window_rev: float = _f('rev', 0.0, 1000.0, lo_open=True, default=8.0,
                           doc='analysed travel: motor revolutions per window')
    block_rev: float = _f('rev', 0.0, 100.0, lo_open=True, default=0.5,
                          doc='the window slides (and is re-evaluated) in blocks of this travel')
    order_min: float = _f('-', 0.0, 1000.0, lo_open=True, default=1.0,
                          doc='lowest watched order (cycles per motor revolution)')
    order_max: float = _f('-', 0.0, 1000.0, lo_open=True, default=20.0,
                          doc='highest watched order')
    order_step: float = _f('-', 0.0, 1.0, lo_open=True, default=0.25,
                           doc='spacing of the watched orders; 1/order_step must be an integer')
    exclude_orders: tuple = dataclasses.field(default=(), metadata={
        'doc': 'orders not watched (known fault-free lines, e.g. cogging); on the order grid'})
    grid_per_rev: int = _f('-', 8, 4096, default=128,
                           doc='angle-grid points per motor revolution (resampling)')
    min_speed_rad_s: float = _f('rad/s', 0.0, 1e4, lo_open=True, default=5.0,
                                doc='sample intervals slower than this are not analysed')
    max_frequency_hz: float = _f('Hz', 0.0, 1e5, lo_open=True, default=120.0,
                                 doc='an order enters only while k |dtheta_m| / 2 pi is below '
                                     'this (filter compensation limit)')
    min_coverage: float = _f('-', 0.0, 1.0, lo_open=True, default=0.7,
                             doc='share of the window an order needs to be evaluated')
    min_direction_share: float = _f('-', 0.0, 0.5, lo_open=True, default=0.2,
                                    doc='the position- and direction-locked parts of an order '
                                        'are separated when the window travelled at least this '
                                        'share in each direction; else both outputs carry the '
                                        'combined amplitude')
    max_window_s: float = _f('s', 0.0, 1e6, lo_open=True, default=5.0,
                             doc='the window is stale (NaN) when its oldest data are older')
    compensate_filter: bool = dataclasses.field(default=True, metadata={
        'doc': "divide by the kernel's model-filter response (off: raw residual spectra)"})

    def __post_init__(self) -> None:
        try:
            super().__post_init__()
        except ParameterError as err:
            raise SpectralParameterError(str(err)) from None
        _check(isinstance(self.grid_per_rev, int) and not isinstance(self.grid_per_rev, bool),
               f'grid_per_rev must be an integer, got {self.grid_per_rev!r}')
        _check(isinstance(self.compensate_filter, bool),
               f'compensate_filter must be true or false, got {self.compensate_filter!r}')
        per = 1.0 / self.order_step
        _check(abs(per - round(per)) < 1e-9, f'1/order_step must be an integer, got order_step '
               f'{self.order_step!r}')
        _check(self.order_min <= self.order_max, f'order_min {self.order_min!r} must be <= '
               f'order_max {self.order_max!r}')
        _check(_on_grid(self.order_min, self.order_step),
               f'order_min {self.order_min!r} must be a multiple of order_step '
               f'{self.order_step!r}')
        _check(self.grid_per_rev >= 4 * self.order_max,
               f'grid_per_rev {self.grid_per_rev} must be >= 4 x order_max '
               f'({4 * self.order_max:g}) for the resampling')
        blk = self.block_rev * self.grid_per_rev
        _check(abs(blk - round(blk)) < 1e-9 and round(blk) >= 1,
               f'block_rev x grid_per_rev must be a whole number of grid points, got {blk:g}')
        nb = self.window_rev / self.block_rev
        _check(abs(nb - round(nb)) < 1e-9 and round(nb) >= 2,
               f'window_rev / block_rev must be an integer >= 2, got {nb:g}')
        if not isinstance(self.exclude_orders, tuple):
            raise SpectralParameterError(f'exclude_orders must be a list of orders, got '
                                         f'{self.exclude_orders!r}')
        watched = self.orders_all()
        for x in self.exclude_orders:
            _check(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
                   f'exclude_orders: {x!r} is not a finite number')
            _check(np.any(np.abs(watched - x) < 1e-9),
                   f'exclude_orders: {x!r} is not a watched order ({self.order_min:g}..'
                   f'{self.order_max:g} in steps of {self.order_step:g})')
        _check(self.orders().size > 0, 'every watched order is excluded')

    def orders_all(self) -> NDArray[np.float64]:
        """Every order of the grid order_min..order_max (before the exclusions)."""
        per = round(1.0 / self.order_step)
        lo = round(self.order_min * per)
        hi = math.floor(self.order_max * per + 1e-9)
        return np.arange(lo, hi + 1) / per

    def orders(self) -> NDArray[np.float64]:
        """The watched orders (cycles per motor revolution)."""
        o = self.orders_all()
        keep = np.array([not any(abs(v - x) < 1e-9 for x in self.exclude_orders) for v in o],
                        dtype=bool)
        return o[keep]

    def to_dict(self) -> dict:
        """Plain mapping (lists for tuples) that :meth:`from_dict` reads back."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> SpectralParams:
        """Build from a mapping (e.g. a YAML section); missing keys keep their defaults.

        Raises :class:`SpectralParameterError` (a ValueError) naming the field on an unknown
        key, a wrong type or a value out of range.
        """
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise SpectralParameterError(f'spectral parameters must be a mapping, got '
                                         f'{type(data).__name__}')
        full = cls().to_dict()
        unknown = sorted(set(data) - set(full))
        if unknown:
            raise SpectralParameterError(f'unknown spectral parameter {unknown[0]!r} (known: '
                                         f'{", ".join(full)})')
        full.update(data)
        try:
            return build(cls, full, 'spectral')
        except SpectralParameterError:
            raise
        except ParameterError as err:
            raise SpectralParameterError(str(err)) from None


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise SpectralParameterError(f'SpectralParams.{msg}')


def _on_grid(x: float, step: float) -> bool:
    return abs(x / step - round(x / step)) < 1e-9
