"""Fault management: the reaction policy file and the supervisor's confirmation and latching."""
from __future__ import annotations

import math

import pytest
import yaml

from joint_fdi.core.isolation import COMPONENTS
from joint_fdi.online.fault_management import (
    ACTIONS, Decision, ReactionError, ReactionPolicy, Rule, SafeStop, Supervisor,
    default_policy_path, load_policy, off_policy, policy_from_dict,
)
from joint_msgs_py import interface as itf


@pytest.fixture(scope='module')
def shipped():
    return load_policy()


def _policy(**over) -> dict:
    d = {'fdi_reactions': {
        'confirm_s': 0.02, 'latch_tolerate': True, 'default': {'action': 'warn'},
        'safe_stop': {'brake_s': 0.3, 'ramp_s': 0.1, 'brake_torque_nm': 0.5},
        'rules': {'motor_encoder': {'action': 'tolerate_motor_encoder', 'confirm_s': 0.01},
                  'inverter_motor': {'action': 'safe_stop', 'confirm_s': 0.05},
                  'link_encoder': 'warn'},
        'while_tolerating': {'link_encoder': {'action': 'safe_stop'}}}}
    d['fdi_reactions'].update(over)
    return d


def test_actions_are_the_documented_four_in_order_of_severity():
    assert ACTIONS == ('none', 'warn', 'tolerate_motor_encoder', 'safe_stop')


def test_shipped_policy_names_every_component(shipped):
    """Every verdict the FDI can give has its own rule: none falls to the default by accident."""
    assert shipped.source == str(default_policy_path())
    missing = [c for c in COMPONENTS if c not in shipped.rules]
    assert missing == []
    assert shipped.rule('motor_encoder').action == 'tolerate_motor_encoder'
    assert shipped.rule('comm:motor_encoder').action == 'tolerate_motor_encoder'
    assert shipped.rule('link_encoder').action == 'warn'
    assert shipped.rule('inverter_motor').action == 'safe_stop'
    assert shipped.rule('link_encoder', tolerating=True).action == 'safe_stop'
    assert shipped.rule('').action == 'none'
    assert shipped.rule('a_component_added_later') == shipped.default
    assert shipped.safe_stop.ramp_s <= shipped.safe_stop.brake_s


def test_policy_round_trips_through_its_dict(shipped):
    again = policy_from_dict(shipped.to_dict())
    assert dict(again.rules) == dict(shipped.rules)
    assert dict(again.while_tolerating) == dict(shipped.while_tolerating)
    assert again.default == shipped.default and again.safe_stop == shipped.safe_stop


def test_rules_inherit_the_file_confirmation():
    p = policy_from_dict(_policy())
    assert p.rule('link_encoder') == Rule('warn', 0.02)
    assert p.rule('motor_encoder') == Rule('tolerate_motor_encoder', 0.01)
    assert p.rule('link_encoder', tolerating=True) == Rule('safe_stop', 0.02)
    with pytest.raises(TypeError):
        p.rules['x'] = Rule('warn')          # frozen


@pytest.mark.parametrize('over, match', [
    ({'rules': {'motor_encoder': {'action': 'reboot'}}}, r'rules\.motor_encoder: action'),
    ({'rules': {'motor_encoder': {'action': 'warn', 'confirm_s': -1}}}, 'confirm_s must be'),
    ({'rules': {'motor_encoder': {'action': 'warn', 'confirm': 1}}}, "unknown field 'confirm'"),
    ({'rules': {'Motor Encoder': 'warn'}}, 'verdict names'),
    ({'rules': {'motor_encoder': {'confirm_s': 0.1}}}, 'missing field action'),
    ({'rules': ['motor_encoder']}, 'rules must map'),
    ({'safe_stop': {'brake_s': 0.1, 'ramp_s': 0.2}}, 'ramp_s must be'),
    ({'safe_stop': {'brake_torque_nm': 0.0}}, 'brake_torque_nm must be'),
    ({'safe_stop': {'brake_s': 'long'}}, 'brake_s must be a finite number'),
    ({'safe_stop': {'brake': 1.0}}, "safe_stop: unknown field 'brake'"),
    ({'latch_tolerate': 'yes'}, 'latch_tolerate must be'),
    ({'confirm_s': math.inf}, 'confirm_s must be'),
    ({'colour': 'red'}, "unknown field 'colour'"),
    ({'default': {'action': 'panic'}}, 'default: action'),
])
def test_bad_policies_are_refused_naming_the_field(over, match):
    with pytest.raises(ReactionError, match=match):
        policy_from_dict(_policy(**over), 'test.yaml')


def test_bad_files_are_refused(tmp_path):
    with pytest.raises(ReactionError, match='cannot read'):
        load_policy(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('fdi_reactions: [')
    with pytest.raises(ReactionError, match='not valid YAML'):
        load_policy(bad)
    bad.write_text(yaml.safe_dump({'reactions': {}}))
    with pytest.raises(ReactionError, match="top-level key 'fdi_reactions'"):
        load_policy(bad)
    d = _policy()
    del d['fdi_reactions']['rules']
    bad.write_text(yaml.safe_dump(d))
    with pytest.raises(ReactionError, match='missing field rules'):
        load_policy(bad)


def _run(sup: Supervisor, seq, dt=1e-3):
    """Step ``seq`` = [(verdict, n samples), ...]; return the actions, one per sample."""
    out, k = [], 0
    for verdict, n in seq:
        for _ in range(n):
            out.append(sup.step(k * dt, verdict))
            k += 1
    return out


def test_a_transient_verdict_is_not_acted_on():
    sup = Supervisor(policy_from_dict(_policy()))
    acts = _run(sup, [('', 100), ('inverter_motor', 49), ('', 100)])
    assert set(acts) == {'none'}
    assert sup.history == []


def test_action_once_the_verdict_persisted_its_confirmation():
    sup = Supervisor(policy_from_dict(_policy()))
    acts = _run(sup, [('', 100), ('motor_encoder', 30)])
    # verdict from sample 100 (t = 0.1 s), confirmation 0.01 s: acted on at sample 110
    assert acts[109] == 'none' and acts[110] == 'tolerate_motor_encoder'
    d = sup.decision
    assert d == Decision('tolerate_motor_encoder', 'motor_encoder', 0.1, 0.11)


def test_safe_stop_is_latched_and_outranks_everything():
    sup = Supervisor(policy_from_dict(_policy()))
    acts = _run(sup, [('inverter_motor', 60), ('', 500), ('motor_encoder', 50), ('', 10)])
    assert acts[49] == 'none' and acts[50] == 'safe_stop'
    assert set(acts[50:]) == {'safe_stop'}
    assert sup.history == [(0.05, 'safe_stop', 'inverter_motor')]


@pytest.mark.parametrize('latch', [True, False])
def test_tolerate_latches_only_when_configured(latch):
    sup = Supervisor(policy_from_dict(_policy(latch_tolerate=latch)))
    acts = _run(sup, [('motor_encoder', 20), ('', 20)])
    assert acts[19] == 'tolerate_motor_encoder'
    assert acts[-1] == ('tolerate_motor_encoder' if latch else 'none')


def test_warn_follows_the_verdict_and_escalation_while_tolerating():
    p = policy_from_dict(_policy())
    sup = Supervisor(p)
    acts = _run(sup, [('link_encoder', 30), ('', 5)])
    assert acts[19] == 'none' and acts[20] == 'warn' and acts[-1] == 'none'
    sup = Supervisor(p)
    acts = _run(sup, [('motor_encoder', 20), ('link_encoder', 30)])
    # while tolerating, losing q is a stop (0.02 s after the link-encoder verdict began)
    assert acts[39] == 'tolerate_motor_encoder' and acts[40] == 'safe_stop'


def test_unknown_verdict_gets_the_default_rule():
    sup = Supervisor(policy_from_dict(_policy()))
    acts = _run(sup, [('brand_new_component', 30)])
    assert acts[-1] == 'warn' and sup.decision.verdict == 'brand_new_component'


def test_off_policy_never_acts():
    sup = Supervisor(off_policy())
    acts = _run(sup, [(c, 700) for c in COMPONENTS])
    assert set(acts) == {'none'}


def test_supervisor_is_deterministic_and_resets():
    p = load_policy()
    seq = [('', 10), ('mechanics', 3), ('', 40), ('motor_encoder', 200), ('unknown', 80),
           ('link_encoder', 100), ('', 50)]
    a = Supervisor(p)
    first = _run(a, seq)
    hist = list(a.history)
    a.reset()
    assert a.action == 'none' and a.history == []
    assert _run(a, seq) == first and a.history == hist
    assert _run(Supervisor(p), seq) == first


def test_time_must_not_go_back():
    sup = Supervisor(off_policy())
    sup.step(1.0, '')
    with pytest.raises(ReactionError, match='went back'):
        sup.step(0.5, '')
    with pytest.raises(ReactionError, match='finite'):
        sup.step(math.nan, '')


def test_typed_values_validate_themselves():
    with pytest.raises(ReactionError):
        Rule('explode')
    with pytest.raises(ReactionError):
        SafeStop(brake_s=-1.0)
    with pytest.raises(ReactionError, match='verdict names'):
        ReactionPolicy(rules={'': Rule('warn')})


def test_action_message_round_trip(shipped):
    msg = itf.fdi_action_msg(1_500_000_000, 'safe_stop', 'inverter_motor', 1_450_000_000,
                             shipped.safe_stop.values())
    assert itf.fdi_action_values(msg) == (1_500_000_000, 'safe_stop', 'inverter_motor',
                                          1_450_000_000, shipped.safe_stop.values())
    with pytest.raises(itf.InterfaceError):
        itf.fdi_action_msg(0, 'explode', '', 0)
    with pytest.raises(itf.InterfaceError):
        itf.fdi_action_values(itf.String(data='action: explode\nstamp_ns: 0\nsince_ns: 0'))
    with pytest.raises(itf.InterfaceError):
        itf.fdi_action_values(itf.String(data='[1, 2'))


def test_drive_off_command():
    on = itf.command_msg(0, 0.3, 0.1, 0.0, 0.0)
    off = itf.command_off_msg(5, 0.1, 0.0, 0.0)
    assert itf.command_drive_enabled(on) and not itf.command_drive_enabled(off)
    assert itf.command_value(off) == 0.0 and itf.command_reference(off)[0] == 0.1


def test_a_set_verdict_stops_only_when_every_member_calls_for_it():
    """A set the isolation cannot split: a stop needs every member to call for one, and a
    sensor is tolerated only when it is the set alone."""
    p = load_policy()
    stop = p.rule('mechanics|inverter_motor')
    assert stop.action == 'safe_stop'
    assert stop.confirm_s == max(p.rule('mechanics').confirm_s,
                                 p.rule('inverter_motor').confirm_s)
    assert p.rule('power_source|bus_voltage_sensor').action == 'warn'
    assert p.rule('mechanics|torque_sensor').action == 'warn'
    assert p.rule('motor_encoder').action == 'tolerate_motor_encoder'
    assert p.rule('motor_encoder|mechanics').action == 'warn'
    # while tolerating, losing the torque sensor is a stop, and so is a set of stops
    assert p.rule('torque_sensor|mechanics', tolerating=True).action == 'safe_stop'
    # a class name the file lists keeps its own rule
    assert p.rule('position_torque_sensors') == p.rules['position_torque_sensors']
    sup = Supervisor(p)
    acts = _run(sup, [('power_source|bus_voltage_sensor', 100)])
    # confirmed after the longest of its members' confirmations (power_source's 0.05 s)
    assert set(acts[:49]) == {'none'} and set(acts[51:]) == {'warn'}
