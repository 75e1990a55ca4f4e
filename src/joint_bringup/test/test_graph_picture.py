"""graph_picture: layout and drawing of a synthetic graph, the README's picture, bad input."""
from __future__ import annotations

from pathlib import Path

import pytest

from joint_bringup.graph_picture import RosGraph, draw, layout, main, visible

ROOT = Path(__file__).resolve().parents[3]
PNG = b'\x89PNG\r\n\x1a\n'


def _loop() -> RosGraph:
    """Three nodes in a loop (a -> /x -> b -> /y -> c -> /z -> a), a recorder, the ROS noise."""
    nodes = ('/a', '/b', '/c', '/rec', '/graph_picture')
    topics = {t: 'std_msgs/msg/String' for t in ('/x', '/y', '/z', '/w', '/rosout',
                                                 '/parameter_events')}
    pubs = [('/a', '/x'), ('/b', '/y'), ('/c', '/z'), ('/c', '/w')] + \
        [(n, '/rosout') for n in nodes] + [(n, '/parameter_events') for n in nodes]
    subs = [('/b', '/x'), ('/c', '/y'), ('/a', '/z')] + \
        [('/rec', t) for t in ('/x', '/y', '/z', '/w')] + [('/graph_picture', '/rosout')]
    services = [('/a', '/a/get_parameters'), ('/a', '/a/set_parameters'),
                ('/a', '/a/get_type_description'), ('/b', '/b/describe_parameters'),
                ('/c', '/joint/faults/inject')]
    return RosGraph(nodes, topics, tuple(pubs), tuple(subs), tuple(services))


def test_visible_hides_ros_infrastructure_and_the_introspecting_node():
    g = visible(_loop(), exclude_nodes=['/graph_picture'])
    assert g.nodes == ('/a', '/b', '/c', '/rec')
    assert set(g.topics) == {'/x', '/y', '/z', '/w'}
    assert g.services == (('/c', '/joint/faults/inject'),)
    assert all(t not in ('/rosout', '/parameter_events') for _, t in g.publishes + g.subscribes)
    assert g.observers() == {'/rec'}


def test_layout_puts_publishers_before_topics_before_readers():
    g = visible(_loop(), exclude_nodes=['/graph_picture'])
    pos = layout(g)
    x = {k: p[0] for k, p in pos.items()}
    # the loop is cut once (its feedback edge /z -> a); the chain a -> /x -> b -> /y -> c -> /z
    assert x['n:/a'] < x['t:/x'] < x['n:/b'] < x['t:/y'] < x['n:/c'] < x['t:/z']
    assert x['s:/joint/faults/inject'] > x['n:/c']
    # the recorder, a reader of every topic, comes after everything it reads
    assert all(x['n:/rec'] > x[f't:{t}'] for t in g.topics)
    # every vertex has a place of its own
    assert len(set(pos.values())) == len(pos) == len(g.nodes) + len(g.topics) + 1
    # the loop starts where it is told to: with b first, the edge cut is /x -> b
    x = {k: p[0] for k, p in layout(g, first=['/b']).items()}
    assert x['n:/b'] < x['t:/y'] < x['n:/c'] < x['t:/z'] < x['n:/a'] < x['t:/x']


def test_layout_orders_a_layer_by_its_neighbours():
    """Two independent chains stay apart: no crossing of p1 -> /t1 -> s1 and p2 -> /t2 -> s2."""
    g = RosGraph(('/p1', '/p2', '/s1', '/s2'), {'/t1': 'x', '/t2': 'x'},
                 (('/p1', '/t1'), ('/p2', '/t2')), (('/s1', '/t1'), ('/s2', '/t2')))
    y = {k: p[1] for k, p in layout(g).items()}
    assert (y['n:/p1'] > y['n:/p2']) == (y['t:/t1'] > y['t:/t2']) == (y['n:/s1'] > y['n:/s2'])


def test_draw_writes_a_png(tmp_path):
    out = draw(visible(_loop(), ['/graph_picture']), tmp_path / 'g.png', 'synthetic')
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 5000


def test_the_readme_picture_is_a_png_of_the_graph():
    data = (ROOT / 'docs' / 'node_graph.png').read_bytes()
    assert data.startswith(PNG)
    width, height = int.from_bytes(data[16:20], 'big'), int.from_bytes(data[20:24], 'big')
    assert width > 800 and height > 400
    assert 'graph_picture' in (ROOT / 'README.md').read_text()


@pytest.mark.parametrize(('argv', 'message'), [
    (['--out', 'x.svg'], '.png'),
    (['--out', '/nonexistent/dir/g.png'], 'does not exist'),
    (['--domain-id', '300'], '0..232'),
    (['--duration', '0'], '> 0'),
])
def test_bad_arguments_are_refused(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith('graph_picture: error:') and message in err
