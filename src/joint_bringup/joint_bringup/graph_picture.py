"""``graph_picture``: the node graph as it runs, drawn from the live ROS graph to a PNG.

    graph_picture --out docs/node_graph.png

It starts the real graph (:func:`joint_bringup.launcher.run_graph`: lock-step, the default
grouping, with the FDI, the fault service and the recorder) on a private ``ROS_DOMAIN_ID``,
asks the ROS graph what runs (``Node.get_node_names_and_namespaces`` and, per node, its
publishers, subscriptions and services), and draws nodes and topics with matplotlib.  Nodes
that share a process (the default grouping's container) are still listed one by one.
``/rosout``, ``/parameter_events`` and every node's parameter and type-description services
are left out.  The pure part -- :class:`RosGraph`, :func:`visible`, :func:`layout`,
:func:`draw` -- takes no rclpy, so it is tested on synthetic graphs.
"""
from __future__ import annotations

import argparse
from collections.abc import Iterable
from dataclasses import dataclass
import os
from pathlib import Path
import sys
import tempfile
import threading
import time

HIDDEN_TOPICS = frozenset({'/rosout', '/parameter_events'})
#: the services every rclpy node offers by itself (parameters, type descriptions)
NODE_SERVICES = frozenset({'describe_parameters', 'get_parameter_types', 'get_parameters',
                           'list_parameters', 'set_parameters', 'set_parameters_atomically',
                           'get_type_description'})
#: the name of the introspecting node (never drawn)
SELF_NAME = 'graph_picture'
#: a node subscribing to more than this share of the topics (the recorder) is drawn with
#: faint edges that do not steer the layout
OBSERVER_SHARE = 0.6
#: where the picture starts its loops: the fault service, then the plant
FIRST = ('/joint_faults', '/joint_plant')


class GraphPictureError(RuntimeError):
    """The graph could not be captured or drawn."""


@dataclass(frozen=True)
class RosGraph:
    """A ROS graph: node names, topics with their types, who publishes, subscribes, serves."""

    nodes: tuple[str, ...]
    topics: dict[str, str]
    publishes: tuple[tuple[str, str], ...]       # (node, topic)
    subscribes: tuple[tuple[str, str], ...]      # (node, topic)
    services: tuple[tuple[str, str], ...] = ()   # (node, service)

    def observers(self) -> set[str]:
        """Nodes that subscribe to more than :data:`OBSERVER_SHARE` of the topics."""
        n = len(self.topics)
        count = {node: sum(1 for s, _ in self.subscribes if s == node) for node in self.nodes}
        return {node for node, c in count.items() if n >= 4 and c > OBSERVER_SHARE * n}


def _is_node_service(service: str) -> bool:
    return service.rsplit('/', 1)[-1] in NODE_SERVICES


def visible(graph: RosGraph, exclude_nodes: Iterable[str] = ()) -> RosGraph:
    """``graph`` without the hidden topics, the nodes' own services and ``exclude_nodes``."""
    drop = set(exclude_nodes)
    nodes = tuple(sorted(n for n in graph.nodes if n not in drop))
    keep = set(nodes)
    pubs = tuple(sorted({(n, t) for n, t in graph.publishes
                         if n in keep and t not in HIDDEN_TOPICS}))
    subs = tuple(sorted({(n, t) for n, t in graph.subscribes
                         if n in keep and t not in HIDDEN_TOPICS}))
    used = {t for _, t in pubs + subs}
    topics = {t: graph.topics[t] for t in sorted(used)}
    services = tuple(sorted({(n, s) for n, s in graph.services
                             if n in keep and not _is_node_service(s)}))
    return RosGraph(nodes, topics, pubs, subs, services)


def _vertices_and_edges(graph: RosGraph) -> tuple[list[str], list[tuple[str, str]], set]:
    """Vertex keys (``n:``, ``t:``, ``s:`` prefixed), every edge, and the faint ones."""
    faint = graph.observers()
    verts = [f'n:{n}' for n in graph.nodes] + [f't:{t}' for t in graph.topics] + \
        [f's:{s}' for s in sorted({s for _, s in graph.services})]
    edges = [(f'n:{n}', f't:{t}') for n, t in graph.publishes]
    edges += [(f't:{t}', f'n:{n}') for n, t in graph.subscribes]
    edges += [(f'n:{n}', f's:{s}') for n, s in graph.services]
    weak = {(f't:{t}', f'n:{n}') for n, t in graph.subscribes if n in faint}
    return verts, edges, weak


def _acyclic(verts: list[str], edges: list[tuple[str, str]],
             first: Iterable[str] = ()) -> list[tuple[str, str]]:
    """``edges`` without those that point back in a greedy order of the vertices.

    ``first`` are taken to the front before anything else (where a loop should start).

    The order is Eades, Lin and Smyth's heuristic for a small feedback arc set: take sinks to
    the end and sources to the front while there are any, else the vertex whose out-degree
    exceeds its in-degree most (ties in ``verts`` order).  A topic that every node publishes
    and one node reads (``/joint/ready``) thus goes late, and the control loop is cut once.
    """
    succ: dict[str, set[str]] = {v: set() for v in verts}
    pred: dict[str, set[str]] = {v: set() for v in verts}
    for a, b in edges:
        if a != b:
            succ[a].add(b)
            pred[b].add(a)
    left = list(verts)
    head: list[str] = []
    tail: list[str] = []

    def take(v: str) -> None:
        left.remove(v)
        for u in succ[v]:
            pred[u].discard(v)
        for u in pred[v]:
            succ[u].discard(v)

    for v in first:
        if v in left:
            head.append(v)
            take(v)
    while left:
        sinks = [v for v in left if not succ[v]]
        if sinks:
            for v in sinks:
                tail.insert(0, v)
                take(v)
            continue
        sources = [v for v in left if not pred[v]]
        if sources:
            for v in sources:
                head.append(v)
                take(v)
            continue
        v = max(left, key=lambda u: (len(succ[u]) - len(pred[u]), -left.index(u)))
        head.append(v)
        take(v)
    place = {v: i for i, v in enumerate(head + tail)}
    return [(a, b) for a, b in edges if place[a] < place[b]]


def layout(graph: RosGraph, dx: float = 1.0, dy: float = 1.0,
           first: Iterable[str] = ()) -> dict[str, tuple[float, float]]:
    """Positions ``(x, y)`` of every vertex key: layered from the publishers to the readers.

    ``first``: nodes whose place is at the start of their loop (the plant: the control loop
    then reads plant -> sensors -> controller, and the command is the edge that goes back).

    Layers by the longest path over the graph with its cycles broken (the control loop's
    feedback), orders within a layer by the neighbours' mean position (a few sweeps; an
    observer's edges do not count there), and stacks each layer ``dy`` apart, centred on y = 0.
    """
    verts, edges, weak = _vertices_and_edges(graph)
    dag = _acyclic(verts, edges, [f'n:{n}' for n in first])
    preds: dict[str, list[str]] = {v: [] for v in verts}
    for a, b in dag:
        preds[b].append(a)
    layer: dict[str, int] = {}

    def depth(v: str) -> int:
        if v not in layer:
            layer[v] = 0
            layer[v] = 1 + max((depth(p) for p in preds[v]), default=-1)
        return layer[v]

    for v in verts:
        depth(v)
    layers: dict[int, list[str]] = {}
    for v in verts:
        layers.setdefault(layer[v], []).append(v)
    neighbours: dict[str, list[str]] = {v: [] for v in verts}
    for a, b in edges:
        if (a, b) not in weak:      # an observer's edges do not pull the others
            neighbours[a].append(b)
            neighbours[b].append(a)
    rank = {v: float(i) for lay in layers.values() for i, v in enumerate(lay)}
    for _ in range(6):
        for k in sorted(layers):
            lay = layers[k]
            bary = {v: (sum(rank[u] for u in neighbours[v]) / len(neighbours[v])
                        if neighbours[v] else rank[v]) for v in lay}
            lay.sort(key=lambda v: (bary[v], v))
            for i, v in enumerate(lay):
                rank[v] = i - (len(lay) - 1) / 2
    return {v: (layer[v] * dx, -rank[v] * dy) for v in verts}


_STYLE = {'n': {'boxstyle': 'round,pad=0.5', 'fc': '#cfe3ff', 'ec': '#1f4e99', 'lw': 1.2},
          't': {'boxstyle': 'square,pad=0.4', 'fc': '#fff6d5', 'ec': '#8a6d00', 'lw': 0.8},
          's': {'boxstyle': 'round4,pad=0.4', 'fc': '#e8f5e0', 'ec': '#3c7a1e', 'lw': 0.8,
                'ls': '--'}}


def draw(graph: RosGraph, path: str | os.PathLike[str], title: str = '',
         first: Iterable[str] = ()) -> Path:
    """Draw ``graph`` (nodes: blue, topics: yellow, services: green) to the PNG ``path``.

    ``first`` as for :func:`layout`.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    pos = layout(graph, dx=3.4, dy=0.62, first=first)
    faint = graph.observers()
    xs = [p[0] for p in pos.values()] or [0.0]
    ys = [p[1] for p in pos.values()] or [0.0]
    width, height = max(xs) - min(xs) + 5.0, max(ys) - min(ys) + 1.6
    fig, ax = plt.subplots(figsize=(max(6.0, width * 1.05), max(3.0, height * 0.8)))
    ax.set_xlim(min(xs) - 2.5, max(xs) + 2.5)
    ax.set_ylim(min(ys) - 0.8, max(ys) + 0.8)
    ax.axis('off')
    labels = {}
    for key, (x, y) in pos.items():
        kind, name = key.split(':', 1)
        text = name + (' (every topic)' if kind == 'n' and name in faint else '')
        labels[key] = ax.text(x, y, text, ha='center', va='center', zorder=3,
                              fontsize=8 if kind == 'n' else 6.5,
                              fontweight='bold' if kind == 'n' else 'normal',
                              bbox=_STYLE[kind])
    edges = [(f'n:{n}', f't:{t}', n in faint) for n, t in graph.publishes]
    edges += [(f't:{t}', f'n:{n}', n in faint) for n, t in graph.subscribes]
    edges += [(f'n:{n}', f's:{s}', False) for n, s in graph.services]
    for a, b, is_faint in edges:
        ax.annotate('', xy=pos[b], xytext=pos[a], zorder=1 if is_faint else 2,
                    arrowprops={'arrowstyle': '-|>', 'lw': 0.4 if is_faint else 0.9,
                                'color': '#c8c8c8' if is_faint else '#404040',
                                'patchA': labels[a].get_bbox_patch(),
                                'patchB': labels[b].get_bbox_patch(),
                                'connectionstyle': 'arc3,rad=0.08', 'shrinkA': 2,
                                'shrinkB': 2})
    if title:
        ax.set_title(title, fontsize=10)
    out = Path(path)
    fig.savefig(out, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return out


# ----------------------------------------------------------------------------- the live graph

def snapshot(node) -> RosGraph:
    """The ROS graph as ``node`` (an rclpy node) sees it now, every name included."""
    from rclpy.node import NodeNameNonExistentError
    nodes, topics, pubs, subs, services = [], {}, set(), set(), set()
    for name, ns in node.get_node_names_and_namespaces():
        full = (ns.rstrip('/') + '/' + name) if ns else '/' + name
        try:
            p = node.get_publisher_names_and_types_by_node(name, ns)
            s = node.get_subscriber_names_and_types_by_node(name, ns)
            v = node.get_service_names_and_types_by_node(name, ns)
        except NodeNameNonExistentError:
            continue                    # ended between the two calls
        nodes.append(full)
        for topic, types in p + s:
            topics[topic] = types[0] if types else ''
        pubs |= {(full, t) for t, _ in p}
        subs |= {(full, t) for t, _ in s}
        services |= {(full, t) for t, _ in v}
    return RosGraph(tuple(sorted(set(nodes))), topics, tuple(sorted(pubs)), tuple(sorted(subs)),
                    tuple(sorted(services)))


def expected_nodes(record: bool) -> set[str]:
    """The node names the default lock-step graph (with FDI and fault service) brings up."""
    from joint_msgs_py import names
    out = {names.NODE_PLANT, names.NODE_SENSORS, names.NODE_CONTROLLER, names.NODE_FAULTS,
           names.NODE_FDI}
    return {'/' + n for n in out | ({names.NODE_RECORDER} if record else set())}


def announcing_nodes() -> set[str]:
    """The nodes whose announcement on ``/joint/ready`` the plant waits for (all but itself).

    A node announces itself once every endpoint it has is matched, so once all have, the
    graph's endpoints are complete.
    """
    from joint_msgs_py import names
    return {names.NODE_SENSORS, names.NODE_CONTROLLER, names.NODE_FAULTS, names.NODE_FDI}


def capture(duration_s: float, domain_id: int, record: bool = True, settle_s: float = 1.0,
            timeout_s: float = 120.0) -> RosGraph:
    """Start the graph, wait until every node is up and its endpoints stop changing, return it.

    The graph runs in a thread (:func:`joint_bringup.launcher.run_graph`, its bag in a
    temporary folder); this process looks at it through a node of its own on the same domain.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from joint_msgs_py import interface as itf

    from joint_bringup.launcher import LaunchError, run_graph

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    failure: list[BaseException] = []
    with tempfile.TemporaryDirectory(prefix='graph_picture_') as tmp:
        bag = Path(tmp) / 'bag' if record else None

        def run() -> None:
            try:
                run_graph(duration_s, 'lockstep', bag=bag, domain_id=domain_id,
                          log_dir=Path(tmp) / 'logs')
            except (LaunchError, OSError) as err:
                failure.append(err)

        runner = threading.Thread(target=run, name='graph', daemon=True)
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        try:
            node = rclpy.create_node(SELF_NAME, context=ctx, start_parameter_services=False,
                                     enable_rosout=False)
            announced: set[str] = set()
            node.create_subscription(String, itf.TOPIC_READY, lambda m: announced.add(m.data),
                                     itf.QOS_READY_READER)
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(node)
            runner.start()
            graph = _wait_stable(node, executor, runner, expected_nodes(record), announced,
                                 settle_s, timeout_s)
            executor.shutdown()
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)
            runner.join(timeout=timeout_s + 60.0 * duration_s)
        if failure:
            raise GraphPictureError(f'the graph failed: {failure[0]}')
    return visible(graph, exclude_nodes=['/' + SELF_NAME])


def _wait_stable(node, executor, runner: threading.Thread, want: set[str], announced: set[str],
                 settle_s: float, timeout_s: float) -> RosGraph:
    """The first snapshot with every ``want`` node, after every announcement, stable ``settle_s``.

    ``announced`` fills as the executor takes ``/joint/ready`` messages.
    """
    deadline = time.monotonic() + timeout_s
    last, since = None, time.monotonic()
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
        graph = snapshot(node)
        if graph != last:
            last, since = graph, time.monotonic()
        elif want <= set(graph.nodes) and announcing_nodes() <= announced and \
                time.monotonic() - since >= settle_s:
            return graph
        if not runner.is_alive() and runner.ident is not None:
            break
    seen = sorted(last.nodes) if last else []
    raise GraphPictureError(f'the graph did not come up whole: wanted {sorted(want)}, saw {seen}'
                            ' (a longer --duration gives it more time)')


def main(argv: list[str] | None = None) -> int:
    """Console script ``graph_picture``."""
    from joint_msgs_py.cli import fail, write_outputs

    ap = argparse.ArgumentParser(
        prog='graph_picture', description='Start the joint graph (lock-step, default grouping, '
        'FDI, fault service, recorder), read its nodes, topics and services from the live ROS '
        'graph and draw them to a PNG.')
    ap.add_argument('--out', default='docs/node_graph.png', help='PNG file to write '
                    '(default: %(default)s)')
    ap.add_argument('--duration', type=float, default=5.0,
                    help='simulated time of the run in s (default: %(default)s)')
    ap.add_argument('--domain-id', type=int, default=None,
                    help='ROS_DOMAIN_ID (0-232; default: 100 + pid %% 100)')
    ap.add_argument('--no-record', action='store_true', help='without the recorder')
    args = ap.parse_args(argv)
    domain = args.domain_id if args.domain_id is not None else 100 + os.getpid() % 100
    if not 0 <= domain <= 232:
        return fail(ap.prog, f'--domain-id must be within 0..232, got {domain}')
    if not args.duration > 0:
        return fail(ap.prog, f'--duration must be > 0 s, got {args.duration}')
    out = Path(args.out)
    if out.suffix.lower() != '.png':
        return fail(ap.prog, f'--out must name a .png file, got {out}')
    if not out.parent.is_dir():
        return fail(ap.prog, f'--out: folder {out.parent} does not exist')
    try:
        graph = capture(args.duration, domain, record=not args.no_record)
    except GraphPictureError as err:
        return fail(ap.prog, err)
    print(f'{len(graph.nodes)} nodes, {len(graph.topics)} topics, {len(graph.services)} '
          'services')
    return write_outputs(ap.prog, out, lambda: draw(
        graph, out, 'joint graph (lock-step, default grouping): nodes, topics, services',
        first=FIRST))


if __name__ == '__main__':
    sys.exit(main())
