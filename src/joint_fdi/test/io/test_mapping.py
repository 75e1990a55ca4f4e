"""Mappings: units, several columns per input, link-side motor angles, multi-joint placeholders."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from joint_fdi.io import mapping as mp
from joint_fdi.io.mapping import SourceError, load_mapping

CONFIG = Path(mp.__file__).parents[1] / 'config'


def csv_doc(**inputs) -> dict:
    """A CSV mapping with a time column and the given inputs."""
    return {'fdi_mapping': {'time_column': 't', 'inputs': inputs}}


def test_unit_and_scale_multiply_and_offset_stays_si():
    m = load_mapping(csv_doc(q={'column': 'a', 'unit': 'deg', 'scale': -2.0, 'offset': 0.5}))
    e = m.inputs['q']
    assert e.scale == pytest.approx(-2.0 * math.pi / 180) and e.offset == 0.5 and e.unit == 'deg'
    with pytest.raises(SourceError, match=r"input 'q': unit 'mA' is a unit of current"):
        load_mapping(csv_doc(q={'column': 'a', 'unit': 'mA'}))


def test_time_unit_or_time_scale():
    doc = csv_doc(q={'column': 'a'})
    doc['fdi_mapping']['time_unit'] = 'ms'
    assert load_mapping(doc).time_scale == 1e-3
    doc['fdi_mapping']['time_scale'] = 0.001
    with pytest.raises(SourceError, match='time_scale or time_unit, not both'):
        load_mapping(doc)
    del doc['fdi_mapping']['time_scale']
    doc['fdi_mapping']['time_unit'] = 'deg'
    with pytest.raises(SourceError, match="time_unit: unit 'deg' is a unit of angle"):
        load_mapping(doc)


def test_several_columns_are_reduced_by_their_mean():
    m = load_mapping(csv_doc(tau_j={'column': ['a', 'b'], 'reduce': 'mean'},
                             q={'column': ['c', 'd']}))
    assert m.inputs['tau_j'].columns == ('a', 'b') and m.inputs['tau_j'].reduce == 'mean'
    assert m.inputs['q'].reduce == 'mean' and m.inputs['q'].label() == 'c + d'
    for ent, match in (({'column': 'a', 'reduce': 'mean'}, 'reduce needs a list'),
                       ({'column': ['a', 'b'], 'reduce': 'max'}, r"reduce must be one of \['mean'"),
                       ({'column': ['a', 'a']}, 'lists a name twice'),
                       ({'column': []}, 'missing "column"'),
                       ({'column': ['a', 3]}, 'missing "column"')):
        with pytest.raises(SourceError, match=match):
            load_mapping(csv_doc(tau_j=ent))


def test_bag_fields_may_be_a_list_too():
    m = load_mapping({'fdi_mapping': {'inputs': {'tau_j': {
        'topic': '/js', 'field': ['effort[0]', 'effort[1]'], 'unit': 'mNm'}}}})
    e = m.inputs['tau_j']
    assert e.paths == ((('effort', 0, None),), (('effort', 1, None),)) and e.reduce == 'mean'
    assert e.steps == e.paths[0] and e.scale == 1e-3


def test_motor_angle_side_and_velocities():
    m = load_mapping(csv_doc(theta_m={'column': 'm'}, dtheta_m={'column': 'w', 'unit': 'rpm'}))
    assert m.motor_angle_side == 'motor' and set(m.velocities) == {'dtheta_m'}
    assert 'dtheta_m' not in m.inputs and m.groups == ('motor_encoder',)
    doc = csv_doc(theta_m={'column': 'm'})
    doc['fdi_mapping']['motor_angle_side'] = 'link'
    assert load_mapping(doc).motor_angle_side == 'link'
    doc['fdi_mapping']['motor_angle_side'] = 'gear'
    with pytest.raises(SourceError, match=r"motor_angle_side must be one of \('motor', 'link'\)"):
        load_mapping(doc)
    with pytest.raises(SourceError, match='names no FDI input'):
        load_mapping(csv_doc(dq={'column': 'w'}))
    with pytest.raises(SourceError, match="input 'dq': logged velocities are read from CSV"):
        load_mapping({'fdi_mapping': {'inputs': {'q': {'topic': '/a', 'field': 'data'},
                                                 'dq': {'topic': '/a', 'field': 'data'}}}})


def test_velocity_use_is_check_unless_identification_is_asked_for():
    doc = csv_doc(q={'column': 'q'}, dq={'column': 'v'})
    assert load_mapping(doc).velocity_use == 'check'
    doc['fdi_mapping']['velocity_use'] = 'identification'
    assert load_mapping(doc).velocity_use == 'identification'
    doc['fdi_mapping']['velocity_use'] = 'kernel'
    with pytest.raises(SourceError, match=r"velocity_use must be one of \('check', "
                                          r"'identification'\), got 'kernel'"):
        load_mapping(doc)


def test_joint_placeholder_is_substituted_and_checked():
    m = load_mapping(csv_doc(q={'column': 'q_{joint}'},
                             tau_j={'column': ['ta_{joint}', 'tb_{joint}']}))
    assert m.templated
    m3 = m.for_joint(3)
    assert not m3.templated and m3.joint == 3
    assert m3.inputs['q'].column == 'q_3' and m3.inputs['tau_j'].columns == ('ta_3', 'tb_3')
    with pytest.raises(SourceError, match=r'multi-joint log \(\{joint\} in q_\{joint\}, '
                                          r'ta_\{joint\} \+ tb_\{joint\}\); give the joint'):
        m.for_joint(None)
    plain = load_mapping(csv_doc(q={'column': 'q'}))
    assert plain.for_joint(None) is plain
    with pytest.raises(SourceError, match='--joint 2 given, but the mapping has no'):
        plain.for_joint(2)
    for bad in (-1, True, 1.5):
        with pytest.raises(SourceError, match='--joint must be a joint number'):
            m.for_joint(bad)
    with pytest.raises(SourceError, match=r"unknown placeholder \{axis\} in 'q_\{axis\}'"):
        load_mapping(csv_doc(q={'column': 'q_{axis}'}))
    bag = load_mapping({'fdi_mapping': {'inputs': {'q': {
        'topic': '/js', 'field': 'position[name=j{joint}]'}}}})
    assert bag.for_joint(4).inputs['q'].steps == (('position', None, 'j4'),)


def test_shipped_example_mappings_validate() -> None:
    proto = load_mapping(CONFIG / 'mapping_prototype_joint_states.yaml')
    assert proto.kind == 'bag' and set(proto.groups) >= {'link_encoder', 'motor_encoder'}
    assert proto.inputs['theta_m'].steps == (('position', None, 'motor'),)
    example = load_mapping(CONFIG / 'mapping_csv_example.yaml')
    assert example.kind == 'csv' and example.inputs['q'].column


def test_shipped_voraus_mapping():
    m = load_mapping(CONFIG / 'mapping_voraus_ad.yaml')
    assert m.kind == 'csv' and m.motor_angle_side == 'link' and m.templated
    assert m.groups == ('link_encoder', 'motor_encoder', 'joint_torque', 'i_q')
    m2 = m.for_joint(2)
    assert m2.inputs['tau_j'].columns == ('torque_sensor_a_2', 'torque_sensor_b_2')
    assert m2.velocities['dtheta_m'].column == 'motor_velocity_2'
    assert 'joint 2' in m2.description
