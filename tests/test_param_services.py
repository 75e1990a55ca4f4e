"""`ros2 param list` / `ros2 param get` on a running real-time graph: every node answers.

The real-time loop keeps its process busy at every 1 ms deadline, and the FDI's process is
saturated; the parameter services must still be answered while the graph runs (they took
28-36 s through the `ros2` CLI before the StreamExecutor answered services without waiting for
slack).  :mod:`joint_bringup.param_probe` calls, as the two CLI verbs do, each node's
``list_parameters`` and then ``get_parameters`` of every parameter, with fresh clients.
Functional, not timed: every call is answered, and before the run ends.
"""
from __future__ import annotations

import os

import pytest

from joint_bringup.param_probe import run_with_probe
from joint_msgs_py import interface as itf

pytestmark = pytest.mark.timeout(300)

NODES = [itf.NODE_PLANT, itf.NODE_SENSORS, itf.NODE_CONTROLLER, itf.NODE_FDI, itf.NODE_FAULTS,
         itf.NODE_RECORDER]
DURATION_S = 15.0


def test_every_node_answers_its_parameter_services_while_the_real_time_graph_runs(tmp_path):
    summary, times, during = run_with_probe(
        DURATION_S, 'realtime', tmp_path / 'run', 60 + os.getpid() % 30, None, rounds=1,
        nodes=NODES)
    assert summary.node_exit_codes and set(summary.node_exit_codes.values()) == {0}
    assert sorted(times) == sorted(NODES)
    for node, t in times.items():
        assert t.failures == [], (node, t.failures)
        assert len(t.list_ms) == len(t.get_ms) == 1, node
        assert t.parameters > 0, node
    assert times[itf.NODE_PLANT].parameters >= 20          # the plant's model parameters
    assert during, 'the probe was not done before the run ended'
