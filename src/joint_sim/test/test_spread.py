"""Parameter spread: the envelope's bounds hold, draws are reproducible, nominal is identity."""
from __future__ import annotations

import dataclasses

import numpy as np
from numpy.testing import assert_array_equal
import pytest
from rclpy.parameter import Parameter
import yaml

from joint_msgs_py.testing.ros import private_context
from joint_sim.params import ParameterError, load_params, to_dict
from joint_sim.simulate import SimulationError, main, simulate
from joint_sim.spread import (
    EnvelopeError, apply_factors, draw_factors, draw_plant, envelope_from_dict, load_envelope,
)

#: this file's ROS_DOMAIN_ID (test_nodes.py: 232, tests/: up to 231)
DOMAIN = 226
NOMINAL = load_params()
ENVELOPE = load_envelope()


def _value(params, dotted: str) -> float:
    d = to_dict(params)
    for k in dotted.split('.'):
        d = d[k]
    return d


def _leaves(d: dict, prefix: str = ''):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, f'{prefix}{k}.')
        else:
            yield f'{prefix}{k}', v


def test_shipped_envelope_holds_the_issue_bounds() -> None:
    want = {'link_stiffness': ('scale', 0.9, 1.1), 'link_inertia': ('scale', 0.85, 1.15),
            'motor_inertia': ('scale', 0.9, 1.1),
            'motor_coulomb_friction': ('scale', 0.7, 1.5),
            'motor_viscous_friction': ('scale', 0.5, 2.0), 'joint_damping': ('scale', 0.7, 1.5),
            'winding_resistance': ('scale', 1.0, 1.25), 'torque_constant': ('scale', 0.95, 1.02),
            'mass_length': ('scale', 0.8, 1.2), 'bus_voltage_v': ('value', 42.0, 54.0),
            'torque_sensor_offset_nm': ('add', -0.1, 0.1)}
    got = {e.name: (e.mode, e.lo, e.hi) for e in ENVELOPE.entries}
    assert got == pytest.approx(want) and set(got) == set(want)
    stiff = ENVELOPE.entry('link_stiffness').fields
    assert {'mechanics.stiffness_a1_nm_per_rad', 'mechanics.stiffness_a3_nm_per_rad5',
            'mechanics.hysteresis_a_nm_per_rad'} <= set(stiff)
    assert ENVELOPE.entry('motor_coulomb_friction').fields == (
        'motor_friction.coulomb_nm', 'motor_friction.static_nm')


def test_draws_stay_within_bounds_and_move_every_listed_field_only() -> None:
    listed = {f for e in ENVELOPE.entries for f in e.fields}
    nominal = dict(_leaves(to_dict(NOMINAL)))
    seen = {e.name: [] for e in ENVELOPE.entries}
    for seed in range(40):
        plant, drawn = draw_plant(NOMINAL, ENVELOPE, seed)
        assert set(drawn) == set(seen)
        for e in ENVELOPE.entries:
            x = drawn[e.name]
            assert e.lo <= x <= e.hi
            seen[e.name].append(x)
            for f in e.fields:
                nom = nominal[f]
                want = {'scale': nom * x, 'value': x, 'add': nom + x}[e.mode]
                assert _value(plant, f) == pytest.approx(want, rel=1e-12, abs=1e-15)
        for name, v in _leaves(to_dict(plant)):
            if name not in listed:
                assert v == nominal[name], name
    # uniform over the bounds: 40 draws reach into both outer fifths of each range
    for e in ENVELOPE.entries:
        frac = (np.array(seen[e.name]) - e.lo) / (e.hi - e.lo)
        assert frac.min() < 0.2 and frac.max() > 0.8, e.name


def test_stiffness_scales_the_whole_characteristic() -> None:
    plant = apply_factors(NOMINAL, ENVELOPE, {'link_stiffness': 0.9})
    me0, me = NOMINAL.mechanics, plant.mechanics
    from joint_sim.plant.mechanics import spring_torque
    for defl in (-2e-3, -5e-4, 1e-4, 1e-3, 3e-3):          # inside and beyond the valid range
        nom = spring_torque(defl, me0.stiffness_a1_nm_per_rad, me0.stiffness_a2_nm_per_rad3,
                            me0.stiffness_a3_nm_per_rad5, me0.stiffness_valid_deflection_rad,
                            me0.stiffness_k3_nm_per_rad)
        new = spring_torque(defl, me.stiffness_a1_nm_per_rad, me.stiffness_a2_nm_per_rad3,
                            me.stiffness_a3_nm_per_rad5, me.stiffness_valid_deflection_rad,
                            me.stiffness_k3_nm_per_rad)
        assert new == pytest.approx(0.9 * nom, rel=1e-12)
    assert me.hysteresis_a_nm_per_rad == pytest.approx(0.9 * me0.hysteresis_a_nm_per_rad)
    assert me.hysteresis_alpha_per_rad == me0.hysteresis_alpha_per_rad


def test_draws_are_reproducible_and_independent_per_entry() -> None:
    a, fa = draw_plant(NOMINAL, ENVELOPE, 7)
    b, fb = draw_plant(NOMINAL, load_envelope(), 7)
    assert a == b and fa == fb
    _, fc = draw_plant(NOMINAL, ENVELOPE, 8)
    assert all(fa[k] != fc[k] for k in fa)
    # an envelope without one entry draws the same numbers for the others
    doc = yaml.safe_load(_shipped_text())
    del doc['envelope']['link_inertia']
    fewer = draw_factors(envelope_from_dict(doc), 7)
    assert fewer == {k: v for k, v in fa.items() if k != 'link_inertia'}


def _shipped_text() -> str:
    from joint_sim.spread import default_envelope_path
    return default_envelope_path().read_text()


def test_seed_none_is_the_nominal_plant() -> None:
    plant, drawn = draw_plant(NOMINAL, ENVELOPE, None)
    assert plant is NOMINAL and drawn == {}
    # an empty envelope draws nothing and changes nothing
    plant, drawn = draw_plant(NOMINAL, envelope_from_dict({'envelope': {}}), 3)
    assert plant == NOMINAL and drawn == {}
    # drawn numbers at their identity give back the nominal parameters
    ident = {e.name: {'scale': 1.0, 'add': 0.0}.get(e.mode, _value(NOMINAL, e.fields[0]))
             for e in ENVELOPE.entries}
    assert apply_factors(NOMINAL, ENVELOPE, ident) == NOMINAL


def _env(**entry) -> dict:
    return {'envelope': {'x': entry}}


@pytest.mark.parametrize(('doc', 'match'), [
    (_env(scale=[1.1, 0.9], fields=['motor.resistance_ohm']), 'bounds reversed'),
    (_env(scale=[0.0, 1.2], fields=['motor.resistance_ohm']), 'scale factor must be > 0'),
    (_env(scale=[-1.0, 1.2], fields=['motor.resistance_ohm']), 'scale factor must be > 0'),
    (_env(scale=[0.9, 1.1], fields=['motor.resistance_ohm'], colour='red'),
     "unknown key 'colour'"),
    (_env(scale=[0.9, 1.1], fields=['motor.resistence_ohm']),
     "unknown parameter field 'motor.resistence_ohm'"),
    (_env(scale=[0.9, 1.1], fields=['motor.pole_pairs']), 'unknown parameter field'),
    (_env(scale=[0.9, 1.1], fields=[]), 'fields must be a non-empty list'),
    (_env(fields=['motor.resistance_ohm']), 'exactly one of scale, value, add, got none'),
    (_env(scale=[0.9, 1.1], add=[0, 1], fields=['motor.resistance_ohm']), 'exactly one of'),
    (_env(value=[42.0], fields=['inverter.bus_voltage_v']), 'two finite numbers'),
    (_env(value=[42.0, float('nan')], fields=['inverter.bus_voltage_v']), 'two finite'),
    (_env(value=[42.0, True], fields=['inverter.bus_voltage_v']), 'two finite'),
    ({'envelope': {'x': [0.9, 1.1]}}, "entry 'x' must be a mapping"),
    ({'envelope': {'a': {'scale': [0.9, 1.1], 'fields': ['motor.resistance_ohm']},
                   'b': {'add': [0.0, 0.1], 'fields': ['motor.resistance_ohm']}}},
     "in entries 'a' and 'b'"),
    ({'entries': {}}, 'top-level key "envelope"'),
    ([1, 2], 'top-level key "envelope"'),
    ({'envelope': [1]}, 'must be a mapping of entries'),
])
def test_bad_envelopes_are_refused_with_the_entry_named(doc, match) -> None:
    with pytest.raises(EnvelopeError, match=match):
        envelope_from_dict(doc, 'bad.yaml')


def test_bad_envelope_files_and_seeds(tmp_path) -> None:
    with pytest.raises(EnvelopeError, match='cannot read envelope file'):
        load_envelope(tmp_path / 'none.yaml')
    (tmp_path / 'broken.yaml').write_text('envelope: [unclosed\n')
    with pytest.raises(EnvelopeError, match='broken.yaml'):
        load_envelope(tmp_path / 'broken.yaml')
    for seed in (-1, 1.5, True, '3'):
        with pytest.raises(EnvelopeError, match='spread seed must be an integer >= 0'):
            draw_plant(NOMINAL, ENVELOPE, seed)
    assert issubclass(EnvelopeError, ParameterError)
    # a draw that leaves the parameters' admissible range names the field
    env = envelope_from_dict(_env(value=[-2.0, -1.0], fields=['inverter.bus_voltage_v']))
    with pytest.raises(EnvelopeError, match='bus_voltage_v'):
        draw_plant(NOMINAL, env, 0)
    with pytest.raises(EnvelopeError, match="no envelope entry 'nope'"):
        apply_factors(NOMINAL, ENVELOPE, {'nope': 1.0})


def test_simulate_runs_the_drawn_plant_under_the_nominal_controller() -> None:
    plant = apply_factors(NOMINAL, ENVELOPE, {'mass_length': 1.2, 'link_stiffness': 0.9})
    own = simulate(plant, 0.2)
    same = simulate(plant, 0.2, controller_params=plant)
    assert_array_equal(own.command['tau_m_des'], same.command['tau_m_des'])
    nominal_ctrl = simulate(plant, 0.2, controller_params=NOMINAL)
    assert nominal_ctrl.params == plant
    assert not np.array_equal(own.command['tau_m_des'], nominal_ctrl.command['tau_m_des'])
    fast = dataclasses.replace(NOMINAL, controller=dataclasses.replace(
        NOMINAL.controller, rate_hz=2000.0))
    with pytest.raises(SimulationError, match='rate of params'):
        simulate(plant, 0.2, controller_params=fast)


def test_simulate_cli_records_the_draw(tmp_path, capsys) -> None:
    out = tmp_path / 'run'
    assert main(['--duration', '0.05', '--no-plots', '--spread-seed', '5', '--out',
                 str(out)]) == 0
    meta = yaml.safe_load((out / 'spread.yaml').read_text())
    short = load_params(overrides={'sim.duration_s': 0.05})
    plant, drawn = draw_plant(short, ENVELOPE, 5)
    assert meta['spread_seed'] == 5 and meta['drawn'] == pytest.approx(drawn)
    assert load_params(out / 'params.yaml') == plant
    assert 'spread seed 5' in capsys.readouterr().out
    assert main(['--duration', '0.05', '--no-plots', '--out', str(tmp_path / 'nom')]) == 0
    assert not (tmp_path / 'nom' / 'spread.yaml').exists()
    bad = tmp_path / 'bad.yaml'
    bad.write_text('envelope: {r: {scale: [1.2, 1.1], fields: [motor.resistance_ohm]}}\n')
    capsys.readouterr()
    for argv, msg in ((['--envelope', str(bad)], '--envelope needs --spread-seed'),
                      (['--spread-seed', '1', '--envelope', str(bad)], 'bounds reversed'),
                      (['--spread-seed', '-1'], 'spread seed must be an integer >= 0')):
        assert main(argv + ['--out', str(tmp_path / 'x'), '--no-plots']) == 2
        assert msg in capsys.readouterr().err


def test_plant_and_sensor_nodes_draw_the_same_plant_read_only() -> None:
    from joint_sim.nodes.plant_node import PlantNode
    from joint_sim.nodes.sensors_node import SensorsNode
    plant, drawn = draw_plant(NOMINAL, ENVELOPE, 4)
    with private_context(DOMAIN) as ctx:
        node = PlantNode(context=ctx, parameter_overrides=[Parameter('spread_seed', value=4)])
        sensors = SensorsNode(context=ctx, parameter_overrides=[
            Parameter('spread_seed', value=4)])
        try:
            assert node.params == plant and node.spread == drawn
            assert node.plant.kernel.ml == plant.mechanics.link_inertia_kgm2
            assert sensors.sk.torque.analog.offset == plant.sensors.torque.analog.offset != 0.0
            res = node.set_parameters([Parameter('spread_seed', value=5)])[0]
            assert not res.successful
        finally:
            node.destroy_node()
            sensors.destroy_node()
        nominal = PlantNode(context=ctx)
        try:
            assert nominal.params == NOMINAL and nominal.spread == {}
        finally:
            nominal.destroy_node()
        for over, msg in (([Parameter('spread_seed', value=-2)], 'spread_seed'),
                          ([Parameter('spread_envelope', value='/no/such.yaml')],
                           'spread_envelope needs spread_seed'),
                          ([Parameter('spread_seed', value=1),
                            Parameter('spread_envelope', value='/no/such.yaml')],
                           'cannot read envelope file')):
            with pytest.raises(ParameterError, match=msg):
                PlantNode(context=ctx, parameter_overrides=over)
