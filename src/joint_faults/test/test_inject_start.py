"""The fault service's start of an injected fault: absolute (start_s) or from now (start_in_s)."""
from __future__ import annotations

from rcl_interfaces.srv import SetParameters
import pytest
import yaml

from joint_faults.client import _param
from joint_faults.nodes.fault_manager import FaultManager
from joint_msgs_py.testing.ros import private_context

DOMAIN = 218


@pytest.fixture
def manager():
    with private_context(DOMAIN) as context:
        node = FaultManager(context=context)
        node.now_s = lambda: 2.5            # plant time of a graph that runs (no /clock here)
        try:
            yield node
        finally:
            node.destroy_node()


def _inject(node, **fields):
    req = SetParameters.Request(parameters=[_param(k, v) for k, v in fields.items()])
    return node._inject(req, SetParameters.Response()).results


def test_start_in_s_starts_from_the_plants_now(manager):
    res = _inject(manager, kind='sensor_offset', target='q', magnitude=0.02, start_in_s=1.5)
    assert all(r.successful for r in res), [r.reason for r in res]
    spec = yaml.safe_load(manager.schedule.to_yaml())['faults'][0]
    assert spec['start_s'] == pytest.approx(4.0)
    # the YAML form of the README's calls takes it too
    res = _inject(manager, fault='{kind: sensor_offset, target: tau_j, magnitude: 1.0, '
                                 'start_in_s: 0.0}')
    assert all(r.successful for r in res), [r.reason for r in res]
    assert yaml.safe_load(manager.schedule.to_yaml())['faults'][1]['start_s'] == \
        pytest.approx(2.5)


@pytest.mark.parametrize(('fields', 'reason'), [
    ({'start_in_s': 1.0, 'start_s': 3.0}, 'not both'),
    ({'start_in_s': -0.5}, 'start_in_s: must be a number of seconds >= 0'),
    ({'start_in_s': 'soon'}, 'start_in_s: must be a number of seconds >= 0'),
    ({'start_s': 1.0}, 'lies in the past'),
    ({'duration_s': -1.0}, 'duration_s'),     # refused, as the README says (not "permanent")
])
def test_bad_starts_are_refused_and_change_nothing(manager, fields, reason):
    before = manager.schedule.to_yaml()
    res = _inject(manager, kind='sensor_offset', target='q', magnitude=0.02, **fields)
    assert not all(r.successful for r in res)
    assert any(reason in r.reason for r in res), [r.reason for r in res]
    assert manager.schedule.to_yaml() == before


def _readme_calls() -> list[str]:
    """The YAML of every inject call in the README (the ones users copy)."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / 'README.md').read_text()
    return re.findall(r"/joint/faults/inject .*?string_value: '(\{.*?\})'", text)


@pytest.mark.parametrize('fault', _readme_calls())
def test_the_readme_calls_work_on_a_graph_that_runs(manager, fault):
    """Typed into a graph 2.5 s into its run, each README call is accepted: none gives a start
    that lies in the past."""
    res = _inject(manager, fault=fault)
    assert all(r.successful for r in res), [r.reason for r in res]


def test_the_readme_shows_its_calls():
    assert len(_readme_calls()) >= 5


def test_a_scenario_path_is_found_from_any_directory(tmp_path, monkeypatch):
    """The README's relative path works when the caller started elsewhere (the installed
    share, or the package's own folder); a missing file says where it was looked for."""
    from joint_faults.catalogue import FaultError
    from joint_faults.schedule import Schedule, find_scenario
    monkeypatch.chdir(tmp_path)
    found = find_scenario('src/joint_faults/scenarios/example.yaml')
    assert found.is_file() and found.name == 'example.yaml'
    assert Schedule.load('src/joint_faults/scenarios/example.yaml').faults
    assert find_scenario('example.yaml') == found
    (tmp_path / 'mine.yaml').write_text('faults: []\n')
    assert find_scenario('mine.yaml') == tmp_path / 'mine.yaml'     # the caller's own first
    with pytest.raises(FaultError, match='no such file; looked in .*nothere.yaml'):
        find_scenario('nothere.yaml')
