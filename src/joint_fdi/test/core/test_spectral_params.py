"""Settings of the order-spectrum detector: defaults, the watched orders, refused values."""
from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
import pytest

from joint_fdi.core.spectral_params import SpectralParameterError, SpectralParams


def test_watched_orders_are_the_grid_without_the_exclusions():
    sp = SpectralParams(order_min=1.0, order_max=2.0, order_step=0.25, exclude_orders=(1.5,))
    assert_allclose(sp.orders_all(), [1.0, 1.25, 1.5, 1.75, 2.0])
    assert_allclose(sp.orders(), [1.0, 1.25, 1.75, 2.0])
    default = SpectralParams()
    assert default.orders().size == round((20.0 - 1.0) / 0.25) + 1
    assert np.all(np.diff(default.orders()) == 0.25)


def test_from_dict_defaults_and_partial():
    assert SpectralParams.from_dict(None) == SpectralParams()
    assert SpectralParams.from_dict({}) == SpectralParams()
    sp = SpectralParams.from_dict({'window_rev': 4, 'exclude_orders': [2, 10.0],
                                   'compensate_filter': False})
    assert sp.window_rev == 4.0 and sp.exclude_orders == (2.0, 10.0)
    assert 2.0 not in sp.orders() and 10.0 not in sp.orders() and 2.25 in sp.orders()
    assert SpectralParams.from_dict(sp.to_dict()) == sp


@pytest.mark.parametrize('data, match', [
    ({'window_length': 8}, 'unknown spectral parameter'),
    ({'window_rev': 'eight'}, 'window_rev must be a number'),
    ({'window_rev': -1.0}, 'window_rev must be >'),
    ({'min_speed_rad_s': float('nan')}, 'min_speed_rad_s must be finite'),
    ({'grid_per_rev': 64.5}, 'grid_per_rev must be an integer'),
    ({'compensate_filter': 1}, 'compensate_filter must be true or false'),
    ({'order_step': 0.3}, '1/order_step must be an integer'),
    ({'order_min': 5.0, 'order_max': 2.0}, 'order_min'),
    ({'order_min': 1.1}, 'multiple of order_step'),
    ({'grid_per_rev': 64}, 'grid_per_rev 64 must be >= 4 x order_max'),
    ({'block_rev': 0.3}, 'window_rev / block_rev|whole number of grid points'),
    ({'window_rev': 8.0, 'block_rev': 3.0}, 'window_rev / block_rev must be an integer'),
    ({'exclude_orders': [2.1]}, 'not a watched order'),
    ({'exclude_orders': 'two'}, 'exclude_orders'),
    ({'min_coverage': 1.5}, 'min_coverage must be <='),
    ([1, 2], 'must be a mapping'),
])
def test_bad_parameters_are_refused(data, match):
    with pytest.raises(SpectralParameterError, match=match) as err:
        SpectralParams.from_dict(data)
    assert isinstance(err.value, ValueError)
