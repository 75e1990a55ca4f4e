"""A probe's own node on a running graph's domain, spun in a thread (no rclpy at import).

:class:`GraphProbe` is what the probes of the running graph share
(:mod:`joint_bringup.injection_probe`, :mod:`joint_bringup.param_probe`): an rclpy context of
its own on the graph's ROS domain, one node without parameter services or rosout, and a
:class:`joint_msgs_py.node_tools.StreamExecutor` spinning it in a daemon thread until
:meth:`GraphProbe.close`.  Subclasses create their entities, then call :meth:`start`.
"""
from __future__ import annotations

import threading

#: how long a spin waits at most, so that close() is seen in time [s]
SPIN_STEP_S = 0.05


class GraphProbe:
    """A node named ``name`` on ROS domain ``domain_id``, spun by :meth:`start`."""

    def __init__(self, domain_id: int, name: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context, start_parameter_services=False,
                         enable_rosout=False)
        self.executor = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def start(self) -> None:
        """Spin the node in the thread (its entities created)."""
        from joint_msgs_py.node_tools import StreamExecutor
        self.executor = StreamExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=SPIN_STEP_S)

    def close(self) -> None:
        """Stop the thread; destroy the node and shut the context down."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        if self.executor is not None:
            self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
