"""Parameter file loading and validation."""
from __future__ import annotations

import math

import pytest
import yaml

from joint_sim.params import ParameterError, default_params_path, dump_params, load_params


def test_reference_file_loads_with_reference_values():
    p = load_params()
    assert p.mechanics.gear_ratio == 160.0
    assert p.motor.resistance_ohm == 0.1935
    assert p.mechanics.stiffness_a2_nm_per_rad3 == 1.40e10
    assert p.sensors.motor_encoder.counts_per_rev == 20000
    assert p.substeps == 20
    assert math.isclose(p.dt_fast_s, 50e-6)


def test_roundtrip(tmp_path):
    p = load_params()
    dump_params(p, tmp_path / 'p.yaml')
    assert load_params(tmp_path / 'p.yaml') == p


def _doc():
    return yaml.safe_load(default_params_path().read_text())


def _write(tmp_path, doc):
    f = tmp_path / 'p.yaml'
    f.write_text(yaml.safe_dump(doc))
    return f


@pytest.mark.parametrize('section, key, value, match', [
    ('mechanics', 'link_inertia_kgm2', -2.0, 'link_inertia_kgm2 must be > 0'),
    ('mechanics', 'motor_inertia_kgm2', float('nan'), 'motor_inertia_kgm2 must be finite'),
    ('motor', 'pole_pairs', 2.5, 'pole_pairs must be an integer'),
    ('controller', 'gravity_compensation', 'yes', 'gravity_compensation must be true or false'),
    ('trajectory', 'kind', 'circle', "kind must be 'thesis' or 'prototype'"),
    ('motor_friction', 'static_nm', 0.01, 'static_nm must be >= coulomb_nm'),
    ('drive', 'pwm_frequency_hz', 20500.0, 'integer multiple'),
])
def test_bad_values_name_the_field(tmp_path, section, key, value, match):
    doc = _doc()
    doc['/**']['ros__parameters'][section][key] = value
    with pytest.raises(ParameterError, match=match):
        load_params(_write(tmp_path, doc))


def test_unknown_and_missing_keys(tmp_path):
    doc = _doc()
    doc['/**']['ros__parameters']['mechanics']['inertia_typo'] = 1.0
    with pytest.raises(ParameterError, match='unknown parameter mechanics.inertia_typo'):
        load_params(_write(tmp_path, doc))
    doc = _doc()
    del doc['/**']['ros__parameters']['motor']['resistance_ohm']
    with pytest.raises(ParameterError, match='missing parameter motor.resistance_ohm'):
        load_params(_write(tmp_path, doc))
    doc = _doc()
    doc['/**']['ros__parameters']['sensors']['motor_encoder']['counts_per_rev'] = 0
    with pytest.raises(ParameterError, match='counts_per_rev'):
        load_params(_write(tmp_path, doc))


def test_bad_file_and_overrides(tmp_path):
    with pytest.raises(ParameterError, match='cannot read'):
        load_params(tmp_path / 'nope.yaml')
    (tmp_path / 'x.yaml').write_text('motor: {}\n')
    with pytest.raises(ParameterError, match='ros__parameters'):
        load_params(tmp_path / 'x.yaml')
    with pytest.raises(ParameterError, match='unknown parameter sim.speed'):
        load_params(overrides={'sim.speed': 1})
