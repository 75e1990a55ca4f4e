"""Supervisor node ``joint_supervisor``: the FDI verdict in, the fault-management action out.

Runs :class:`joint_fdi.online.fault_management.Supervisor` (policy: ``reactions_file``, '' = the
shipped ``config/fdi_reactions.yaml``) on the FDI's verdicts (every change, from
``/joint/fdi/verdict/history``).  Its time is the FDI's sample time: every FDI flags message
(``/joint/fdi/flags``, one per evaluated sample) steps the supervisor at that sample's stamp with
the newest verdict stamped at or before it, so a confirmation time is counted in plant time, as
offline (:mod:`joint_fdi.evaluation.closed_loop`).  When the action changes (and once at the
first sample) it publishes it latched on ``/joint/fdi/action`` (depth 1, the action now) and
``/joint/fdi/action/history`` (every change): ``stamp_ns``, ``action``, ``verdict``,
``since_ns`` and the safe-stop values -- the controller carries it out -- and a
``joint_fdi/supervisor`` status on ``/diagnostics`` (OK none, WARN warn / tolerate, ERROR safe
stop), also every ``diagnostics_period_s`` of plant time.  At exit it prints ``published <topic>
<n>`` and ``supervisor: action=.. verdict=.. changes=..``.
"""
from __future__ import annotations

import bisect

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from joint_fdi.online.fault_management import ReactionError, Supervisor, load_policy
from joint_msgs_py import interface as itf
from joint_msgs_py.node_tools import (
    Component, ReadyAnnouncer, declare_observers, run_many, state_publishers,
)

#: diagnostic level of each action (OK, WARN, WARN, ERROR)
LEVELS = {itf.ACTION_NONE: 0, itf.ACTION_WARN: 1, itf.ACTION_TOLERATE_MOTOR_ENCODER: 1,
          itf.ACTION_SAFE_STOP: 2}


class SupervisorNode(Node):
    """Thin node around :class:`Supervisor`."""

    def __init__(self, *, context: Context | None = None, node_name: str = itf.NODE_SUPERVISOR,
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)

        def declare(name, default, text, **kw):
            return self.declare_parameter(name, default, ParameterDescriptor(
                description=text, read_only=True, **kw)).value
        pfile = declare('reactions_file', '', 'reaction policy YAML ("" = the shipped one)')
        self.diag_ns = int(round(1e9 * declare(
            'diagnostics_period_s', 1.0, 'status on /diagnostics at least this often '
            '(plant time) [s]', floating_point_range=[
                FloatingPointRange(from_value=0.01, to_value=3600.0)])))
        self.wait_for = set(declare('wait_for', Parameter.Type.STRING_ARRAY, 'nodes that must '
                                    'announce /joint/ready before this one does') or [])
        observers = declare_observers(self)
        self.policy = load_policy(pfile or None)
        self.supervisor = Supervisor(self.policy)
        self.get_logger().info(f'reaction policy {self.policy.source}')
        # the action now (latched, depth 1: the controller's) and every change (its history)
        self.pub_action, self.pub_action_history = state_publishers(self, itf.String,
                                                                    itf.TOPIC_FDI_ACTION)
        self.pub_diag = self.create_publisher(itf.DiagnosticArray, itf.TOPIC_DIAGNOSTICS,
                                              itf.QOS_STREAM)
        self.counts = {itf.TOPIC_FDI_ACTION: 0, itf.TOPIC_FDI_ACTION_HISTORY: 0,
                       itf.TOPIC_DIAGNOSTICS: 0}
        # every verdict change, in order (the state topic could skip a short-lived one)
        subs = [self.create_subscription(itf.String, itf.TOPIC_FDI_VERDICT_HISTORY,
                                         self._on_verdict, itf.QOS_HISTORY),
                self.create_subscription(itf.JointState, itf.TOPIC_FDI_FLAGS, self._on_flags,
                                         itf.recorder_qos(itf.TOPIC_FDI_FLAGS))]
        self.ready_nodes: set[str] = set()
        if self.wait_for:
            self.create_subscription(itf.String, itf.TOPIC_READY,
                                     lambda m: self.ready_nodes.add(m.data), itf.QOS_READY_READER)
        # the controller reads the action's history; /diagnostics may have no reader but the
        # recorder
        self.ready = ReadyAnnouncer(self, [(self.pub_action, 0),
                                           (self.pub_action_history, 1), (self.pub_diag, 0)],
                                    observers,
                                    subs, extra=lambda: self.wait_for <= self.ready_nodes)
        self._stamps: list[int] = []          # verdicts not yet in force, by stamp
        self._verdicts: list[str] = []
        self.verdict = ''
        self.t_ns = -1
        self.last_diag_ns: int | None = None
        self.published_action: str | None = None

    def _on_verdict(self, msg) -> None:
        try:
            stamp, suspect, _ = itf.fdi_verdict_values(msg)
        except itf.InterfaceError as err:
            self.get_logger().error(f'verdict refused: {err}')
            return
        i = bisect.bisect_right(self._stamps, stamp)
        self._stamps.insert(i, stamp)
        self._verdicts.insert(i, suspect)

    def _on_flags(self, msg) -> None:
        if self.t_ns < 0:
            self.ready.stop_repeating()
        # a sample older than one already stepped (reordered delivery) counts at the newest time
        t_ns = max(itf.stamp_ns(msg.header.stamp), self.t_ns)
        self.t_ns = t_ns
        n = bisect.bisect_right(self._stamps, t_ns)
        if n:
            self.verdict = self._verdicts[n - 1]
            del self._stamps[:n], self._verdicts[:n]
        action = self.supervisor.step(t_ns * 1e-9, self.verdict)
        d = self.supervisor.decision
        if action != self.published_action:
            since = d.since_s if d.action != itf.ACTION_NONE else t_ns * 1e-9
            msg = itf.fdi_action_msg(t_ns, action, d.verdict, int(round(since * 1e9)),
                                     self.policy.safe_stop.values())
            self._send(self.pub_action_history, msg)
            self._send(self.pub_action, msg)
            if self.published_action is not None:
                self.get_logger().info(f'action {action} at t = {t_ns * 1e-9:.3f} s '
                                       f'(verdict {d.verdict or "-"} since {since:.3f} s)')
            self.published_action = action
            self._diagnostics(t_ns)
        elif self.last_diag_ns is None or t_ns - self.last_diag_ns >= self.diag_ns:
            self._diagnostics(t_ns)

    def _diagnostics(self, t_ns: int) -> None:
        d = self.supervisor.decision
        self.last_diag_ns = t_ns
        values = {'action (-)': d.action, 'verdict (-)': d.verdict or '-',
                  'current verdict (-)': self.verdict or '-',
                  'verdict since (s)': f'{d.since_s:.3f}', 'action at (s)': f'{d.at_s:.3f}'}
        self._send(self.pub_diag, itf.diagnostics_msg(t_ns, [(
            'joint_fdi/supervisor', LEVELS[d.action],
            d.action if d.action == itf.ACTION_NONE else f'{d.action} ({d.verdict})', values)]))

    def _send(self, pub, msg) -> None:
        pub.publish(msg)
        self.counts[pub.topic_name] += 1

    def close(self) -> None:
        """Print the published counts and the outcome (read by the launcher and tests)."""
        for topic in sorted(self.counts):
            print(f'published {topic} {self.counts[topic]}', flush=True)
        d = self.supervisor.decision
        print(f'supervisor: action={d.action} verdict={d.verdict or "-"} '
              f'at_s={d.at_s:.3f} changes={len(self.supervisor.history)}', flush=True)


#: the node as a component (``joint_container supervisor`` runs it beside others)
COMPONENT = Component(SupervisorNode, 'supervisor', (ReactionError, ValueError))


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``supervisor``."""
    return run_many([COMPONENT], argv)


if __name__ == '__main__':
    raise SystemExit(main())
