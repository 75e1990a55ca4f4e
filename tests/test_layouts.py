"""The Foxglove and PlotJuggler layouts of docs/ name only topics and fields a recorded bag has.

A short lock-step run of the graph (with a fault scenario, so the schedule is not empty) is
recorded; every message path of ``docs/foxglove/joint_fdi.json`` (Foxglove's message-path
syntax: ``/topic.field.sub[i]``, ``[:]``, ``{field=="value"}``) and every curve of
``docs/plotjuggler/joint_fdi.xml`` (PlotJuggler's series names: ``/topic/field/sub``, and
``/topic/<joint name>/<position|velocity|effort>`` for a ``sensor_msgs/JointState``) must
resolve in it.  A JointState array taken by index in Foxglove must carry the element's name as
the first word of its label, so an index that points at another residual is caught.
Mutated copies of both layouts show that the check fails on a wrong topic, field, index or name.
"""
from __future__ import annotations

import copy
import json
import os
from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest

from joint_bringup.launcher import run_graph
from joint_fdi.core.signals import METHODS, RESIDUALS, labelled_name
from joint_msgs_py import names
from joint_msgs_py.bag import read_messages

ROOT = Path(__file__).resolve().parents[1]
FOXGLOVE = ROOT / 'docs' / 'foxglove' / 'joint_fdi.json'
PLOTJUGGLER = ROOT / 'docs' / 'plotjuggler' / 'joint_fdi.xml'
SCENARIO = ROOT / 'src' / 'joint_faults' / 'scenarios' / 'example.yaml'
JOINT_STATE = 'sensor_msgs/msg/JointState'
JOINT_ARRAYS = ('position', 'velocity', 'effort')


@pytest.fixture(scope='module')
def bag_messages(tmp_path_factory) -> dict[str, list]:
    """Topic -> [first, last] message of a 1 s lock-step run with the example faults."""
    bag = tmp_path_factory.mktemp('layouts') / 'run'
    summary = run_graph(1.0, 'lockstep', bag=bag, domain_id=216 + os.getpid() % 16,
                        scenario=SCENARIO)
    assert summary.lost == {}
    out: dict[str, list] = {}
    for topic, _, msg in read_messages(bag):
        out.setdefault(topic, [msg, msg])[1] = msg
    return out


# ----------------------------------------------------------------------------- Foxglove

_TOKEN = re.compile(r'\.(?P<field>[A-Za-z_]\w*)|\[(?P<index>\d+)\]|(?P<all>\[:\])'
                    r'|\{(?P<key>\w+)==(?P<quote>["\'])(?P<value>.*?)(?P=quote)\}')


def foxglove_paths(layout: dict) -> list[tuple[str, str, str]]:
    """``(panel, message path, label)`` of every topic path the layout's panels name."""
    out = []
    for panel, config in layout['configById'].items():
        for path in config.get('paths', []):
            out.append((panel, path['value'], path.get('label', '')))
        for key in ('topicPath', 'topicToRender', 'path'):
            if isinstance(config.get(key), str):
                out.append((panel, config[key], ''))
    return out


def _resolve(value, tokens: list[re.Match]):
    """The values ``tokens`` select from ``value`` (a list: ``[:]`` and filters fan out)."""
    values = [value]
    for tok in tokens:
        nxt = []
        for v in values:
            if tok['field']:
                if not hasattr(v, '__dataclass_fields__') or tok['field'] not in \
                        v.__dataclass_fields__:
                    raise LookupError(f'no field {tok["field"]!r} in {type(v).__name__}')
                nxt.append(getattr(v, tok['field']))
            elif tok['index'] is not None:
                i = int(tok['index'])
                if not hasattr(v, '__len__') or i >= len(v):
                    raise LookupError(f'index {i} beyond {len(v)} elements')
                nxt.append(v[i])
            elif tok['all']:
                nxt.extend(list(v))
            elif str(getattr(v, tok['key'], None)) == tok['value']:
                nxt.append(v)           # a filter keeps the elements that match it
        if not nxt:
            raise LookupError(f'{tok.group(0)} selects nothing')
        values = nxt
    return values


def foxglove_problem(path: str, label: str, messages: dict[str, list]) -> str | None:
    """What is wrong with one Foxglove message path against the bag, or None."""
    topic, _, rest = path.partition('.')
    if topic not in messages:
        return f'topic {topic} not in the bag'
    rest = '.' + rest if rest else ''
    tokens = list(_TOKEN.finditer(rest))
    if ''.join(t.group(0) for t in tokens) != rest:
        return f'{path}: not understood (the syntax known here: .f [i] [:] {{k=="v"}})'
    for msg in messages[topic]:
        try:
            values = _resolve(msg, tokens)
        except LookupError as err:
            return f'{path}: {err}'
        if rest and not all(isinstance(v, (int, float, str, bool)) for v in values):
            return f'{path}: selects a message, not a value'
        named = re.fullmatch(r'\.(position|velocity|effort)\[(\d+)\]', rest)
        if named and msg.__msgtype__ == JOINT_STATE:
            name = msg.name[int(named[2])]
            if label.split(' ', 1)[0] != name:
                return f'{path}: element {named[2]} is {name!r}, the label says {label!r}'
    return None


def foxglove_problems(layout: dict, messages: dict[str, list]) -> list[str]:
    """Every problem of a Foxglove layout: message paths, and panels the tree and configs share."""
    problems = [f'{panel}: {p}' for panel, path, label in foxglove_paths(layout)
                if (p := foxglove_problem(path, label, messages)) is not None]

    def leaves(node) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(node['second'])

    shown = leaves(layout['layout'])
    if sorted(shown) != sorted(layout['configById']):
        problems.append(f'panels in the tree {sorted(shown)} != configured '
                        f'{sorted(layout["configById"])}')
    return problems


def test_foxglove_layout_names_only_what_the_bag_has(bag_messages):
    layout = json.loads(FOXGLOVE.read_text())
    assert len(foxglove_paths(layout)) > 40
    assert foxglove_problems(layout, bag_messages) == []


def test_foxglove_layout_shows_what_a_user_needs():
    """Positions, torques, currents, each residual family against its threshold, the verdict,
    the fault schedule and /diagnostics."""
    layout = json.loads(FOXGLOVE.read_text())
    paths = {p for _, p, _ in foxglove_paths(layout)}
    topics = {p.partition('.')[0] for p in paths}
    assert {names.TOPIC_LINK_ENCODER, names.TOPIC_MOTOR_ENCODER, names.TOPIC_JOINT_TORQUE,
            names.TOPIC_LINE_CURRENTS, names.TOPIC_FDI_VERDICT, names.TOPIC_FAULTS,
            names.TOPIC_DIAGNOSTICS, names.TOPIC_FDI_FLAGS} <= topics
    index = {labelled_name(r): i for i, r in enumerate(RESIDUALS)}
    for method in METHODS:
        members = [index[labelled_name(r)] for r in RESIDUALS if r.method == method]
        against = [i for i in members
                   if f'{names.TOPIC_FDI_RESIDUALS}.position[{i}]' in paths
                   and f'{names.TOPIC_FDI_RESIDUALS}.velocity[{i}]' in paths]
        assert against, f'no {method} residual plotted against its threshold'


def _mutations(layout: dict) -> list[tuple[str, dict]]:
    """Copies of ``layout`` with one thing wrong each."""
    def with_path(change) -> dict:
        bad = copy.deepcopy(layout)
        for config in bad['configById'].values():
            for path in config.get('paths', []):
                new = change(path)
                if new is not None:
                    path['value'] = new
                    return bad
        raise AssertionError('no path to mutate')

    shifted = with_path(lambda p: re.sub(r'position\[(\d+)\]$',
                                         lambda m: f'position[{int(m[1]) + 1}]', p['value'])
                        if p['value'].startswith(names.TOPIC_FDI_RESIDUALS + '.position')
                        else None)
    extra_panel = copy.deepcopy(layout)
    extra_panel['configById']['Plot!orphan'] = {'paths': []}
    return [
        ('unknown topic', with_path(lambda p: p['value'].replace('/joint/sensors/', '/joint/sens/')
                                    if '/joint/sensors/' in p['value'] else None)),
        ('unknown field', with_path(lambda p: p['value'].replace('.vector.x', '.vector.w')
                                    if '.vector.x' in p['value'] else None)),
        ('index beyond the array', with_path(lambda p: re.sub(r'\[\d+\]$', '[999]', p['value'])
                                             if re.search(r'\[\d+\]$', p['value']) else None)),
        ('index of another residual', shifted),
        ('filter that matches nothing', with_path(lambda p: p['value'].replace(
            'joint_fdi/isolation', 'joint_fdi/nothing') if '{name==' in p['value'] else None)),
        ('a panel outside the tree', extra_panel),
    ]


def test_a_wrong_foxglove_layout_is_caught(bag_messages):
    layout = json.loads(FOXGLOVE.read_text())
    for what, bad in _mutations(layout):
        assert foxglove_problems(bad, bag_messages) != [], what


# ----------------------------------------------------------------------------- PlotJuggler

def plotjuggler_series(root: ET.Element) -> list[str]:
    """The series names of every curve of a PlotJuggler layout."""
    return [c.get('name') for c in root.iter('curve')]


def plotjuggler_problem(series: str, messages: dict[str, list]) -> str | None:
    """What is wrong with one PlotJuggler series name against the bag, or None."""
    topics = [t for t in messages if series.startswith(t + '/')]
    if not topics:
        return f'{series}: no topic of the bag'
    topic = max(topics, key=len)
    parts = series[len(topic) + 1:].split('/')
    for msg in messages[topic]:
        if msg.__msgtype__ == JOINT_STATE and parts[0] != 'header':
            # PlotJuggler's JointState parser: /topic/<name>/<array>, where len(array) == len(name)
            if len(parts) != 2 or parts[1] not in JOINT_ARRAYS:
                return f'{series}: a JointState series is /topic/<name>/<position|velocity|effort>'
            if parts[0] not in msg.name:
                return f'{series}: no joint {parts[0]!r} in {topic} (names {list(msg.name)})'
            if len(getattr(msg, parts[1])) != len(msg.name):
                return f'{series}: {topic}.{parts[1]} has no element per name'
            continue
        value = msg
        for part in parts:
            m = re.fullmatch(r'(\w+)(?:\[(\d+)\])?', part)
            if m is None or not hasattr(value, '__dataclass_fields__') or \
                    m[1] not in value.__dataclass_fields__:
                return f'{series}: no field {part!r}'
            value = getattr(value, m[1])
            if m[2] is not None:
                if int(m[2]) >= len(value):
                    return f'{series}: index {m[2]} beyond {len(value)}'
                value = value[int(m[2])]
        if not isinstance(value, (int, float)):
            return f'{series}: not a number ({type(value).__name__})'
    return None


def plotjuggler_problems(root: ET.Element, messages: dict[str, list]) -> list[str]:
    """Every problem of a PlotJuggler layout: its curves and the topics its loaders select."""
    problems = [p for s in plotjuggler_series(root)
                if (p := plotjuggler_problem(s, messages)) is not None]
    for node in root.iter():
        selected = node.get('selected_topics') if node.tag == 'parameters' else (
            node.get('value') if node.tag == 'selected_topics' else None)
        for topic in filter(None, (selected or '').split(';')):
            if topic not in messages:
                problems.append(f'selected topic {topic} not in the bag')
    return problems


def test_plotjuggler_layout_names_only_what_the_bag_has(bag_messages):
    root = ET.parse(PLOTJUGGLER).getroot()
    assert len(plotjuggler_series(root)) > 30
    assert plotjuggler_problems(root, bag_messages) == []
    # every residual family against its threshold
    series = set(plotjuggler_series(root))
    for method in METHODS:
        assert any(f'{names.TOPIC_FDI_RESIDUALS}/{labelled_name(r)}/position' in series and
                   f'{names.TOPIC_FDI_RESIDUALS}/{labelled_name(r)}/velocity' in series
                   for r in RESIDUALS if r.method == method), method


@pytest.mark.parametrize(('old', 'new'), [
    ('/joint/sensors/link_encoder/link/position', '/joint/sensors/link_encoder/motor/position'),
    ('/joint/sensors/link_encoder/link/position', '/joint/sensors/link_encoder/link/effort'),
    ('/joint/sensors/line_currents/vector/x', '/joint/sensors/line_currents/vector/w'),
    ('/joint/fdi/residuals/obs_tau_ext_nm/position', '/joint/fdi/residuals/obs_tau_ext/position'),
    ('/joint/sensors/bus_voltage/voltage', '/joint/sensors/bus/voltage'),
    ('/joint/command;', '/joint/commands;'),
])
def test_a_wrong_plotjuggler_layout_is_caught(bag_messages, old, new):
    text = PLOTJUGGLER.read_text()
    assert old in text
    bad = ET.fromstring(text.replace(old, new).split('\n', 2)[2])
    assert plotjuggler_problems(bad, bag_messages) != []
