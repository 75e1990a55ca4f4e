"""Torque controller node: measured sensor topics in, desired motor torque out (1 kHz).

Runs the controller core once per sensor-bus frame (``/joint/sensors/frame``, stamped t_k) with
the newest motor-encoder values it has received (the signal its law uses; slots of the other
sensors stay NaN) and publishes the command (desired motor torque plus the reference) of that
period, stamped t_k.  The frame says how many motor-encoder messages it carried, so the
controller waits for exactly those (lock-step determinism) and runs on stale values when the
messages were dropped, delayed or the cable is broken, as a real controller's cycle would.  It
never sees the plant's true state.

Fault management (``reaction:=true``, started so by ``run_graph --reaction on``): the node also
reads the link encoder and the torque sensor (the inputs of the motor-position estimate) and
every change of the supervisor's action (``/joint/fdi/action/history``) and runs the
controller in the mode the action asks for (:func:`joint_sim.controller.controller_mode_step`),
from its next cycle on: normal, tolerant (theta_m from q and tau_J), safe-stop braking, then
off -- a command with the drive disabled (:func:`joint_msgs_py.interface.command_off_msg`).
Each mode change is logged and published as a ``joint_controller/mode`` status on ``/diagnostics``.
"""
from __future__ import annotations

import math

import numpy as np
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message

from joint_msgs_py import codec
from joint_msgs_py import interface as itf
from joint_sim.controller import (
    C_DDQ_D, C_DQ_D, C_LEN, C_Q_D, C_TAU_M_DES, MODE_NAMES, MS_MODE, ControllerModeError,
    controller_kernel, controller_mode_step, controller_step, new_mode_state, request_action,
)
from joint_msgs_py.node_tools import run_many, stream_subscription
from joint_sim.nodes.common import ReadyAnnouncer, component, declare, declare_observers
from joint_sim.params import ParameterError
from joint_sim.ros_params import declare_joint_params
from joint_sim.sensors import (
    M_DQ, M_DTHETA_M, M_I1, M_I2, M_I3, M_Q, M_TAU_J, M_THETA_M, M_UDC, N_MEAS,
)

_SLOTS = {
    itf.TOPIC_LINK_ENCODER: (M_Q, M_DQ),
    itf.TOPIC_MOTOR_ENCODER: (M_THETA_M, M_DTHETA_M),
    itf.TOPIC_JOINT_TORQUE: (M_TAU_J,),
    itf.TOPIC_LINE_CURRENTS: (M_I1, M_I2, M_I3),
    itf.TOPIC_BUS_VOLTAGE: (M_UDC,),
}


#: the sensor topics the control law reads (motor position and velocity, eq. 4.15)
CONTROL_INPUTS = (itf.TOPIC_MOTOR_ENCODER,)
#: ... and with fault management: the inputs of the motor-position estimate too (eq. 5.49)
REACTION_INPUTS = (itf.TOPIC_MOTOR_ENCODER, itf.TOPIC_LINK_ENCODER, itf.TOPIC_JOINT_TORQUE)
_SHORT = {t: itf.SENSOR_TOPIC_NAMES[t] for t in REACTION_INPUTS}
#: diagnostic level of each mode (OK, WARN, ERROR)
_MODE_LEVEL = (0, 1, 2, 2)


class ControllerNode(Node):
    """The outer torque-control loop as a node."""

    def __init__(self, *, context: Context | None = None, node_name: str = itf.NODE_CONTROLLER,
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        self.jp = declare_joint_params(self)
        observers = declare_observers(self)
        self.reaction = declare(self, 'reaction', False, 'follow the fault-management action '
                                '(/joint/fdi/action/history); also reads q and tau_J')
        if not isinstance(self.reaction, bool):
            raise ParameterError(f'reaction must be true or false, got {self.reaction!r}')
        self.inputs = REACTION_INPUTS if self.reaction else CONTROL_INPUTS
        p = self.jp.params
        self.jp.frozen = True
        self.ck = controller_kernel(p)
        self.period_ns = int(round(1e9 / p.controller.rate_hz))
        self.dt = p.dt_control_s
        self.meas = np.full(N_MEAS, math.nan)
        self.cmd = np.empty(C_LEN)
        self.count = 0
        controller_step(self.ck, 0.0, np.zeros(N_MEAS), self.cmd)   # load the compiled kernel
        self.ms = new_mode_state()
        self.action: tuple | None = None                   # (action, safe-stop values) to apply
        self.mode_log: list[tuple[int, str]] = []          # (t_ns, mode) at each change
        self.pub_cmd = self.create_publisher(itf.JointState, itf.TOPIC_COMMAND, itf.QOS_COMMAND)
        # the command as a CDR template (joint_msgs_py.codec; the layout of command_msg)
        self.tpl_cmd = codec.joint_state_template((itf.JOINT_MOTOR, itf.JOINT_LINK), itf.FRAME_ID,
                                                  [0.0] * 2, [0.0] * 2, [0.0] * 2)
        decoders = codec.Decoders()
        self.decode = {t: decoders.for_type(itf.TOPIC_TYPES[t]) for t in self.inputs}
        subs = [stream_subscription(self, itf.msg_class(itf.TOPIC_TYPES[topic]), topic,
                                    lambda data, t=topic: self._on_sensor(t, data),
                                    itf.QOS_STREAM) for topic in self.inputs]
        subs.append(stream_subscription(self, itf.Header, itf.TOPIC_SENSOR_FRAME, self._on_frame,
                                        itf.QOS_STREAM))
        pubs = [(self.pub_cmd, 1)]
        self.counts = {itf.TOPIC_COMMAND: 0}
        if self.reaction:
            controller_mode_step(self.ck, 0.0, self.dt, np.zeros(N_MEAS), new_mode_state(),
                                 self.cmd)
            # a stream: the action reaches the next cycle, not the executor's next round of
            # the other entities; every change, in order (its history topic: the state topic
            # could skip a short-lived one)
            stream_subscription(self, itf.String, itf.TOPIC_FDI_ACTION_HISTORY, self._on_action,
                                itf.QOS_HISTORY)
            self.pub_diag = self.create_publisher(itf.DiagnosticArray, itf.TOPIC_DIAGNOSTICS,
                                                  itf.QOS_STREAM)
            self.counts[itf.TOPIC_DIAGNOSTICS] = 0
            pubs.append((self.pub_diag, 0))
        self.received = {t: 0 for t in self.inputs}        # messages taken so far
        self.needed = {t: 0 for t in self.inputs}          # messages the frames announced
        self.pending: int | None = None                    # stamp of a frame not yet run
        self.ready = ReadyAnnouncer(self, pubs, observers, subs)

    def _on_frame(self, data: bytes) -> None:
        if self.count == 0:
            self.ready.stop_repeating()
        try:
            msg = codec.decode_header(data)
            counts = itf.frame_counts(msg)
        except itf.InterfaceError as err:
            self.get_logger().warning(f'frame refused: {err}', throttle_duration_sec=1.0)
            return
        if self.pending is not None:        # the previous frame's messages never came
            self.get_logger().warning('frame without its messages: running on stale values',
                                      throttle_duration_sec=1.0)
            self._step(self.pending)
        for topic in self.inputs:
            self.needed[topic] += counts.get(_SHORT[topic], 0)
        self.pending = itf.stamp_ns(msg.stamp)
        self._try_step()

    def _try_step(self) -> None:
        if self.pending is not None and all(self.received[t] >= self.needed[t]
                                            for t in self.inputs):
            t_ns, self.pending = self.pending, None
            self._step(t_ns)

    def _on_sensor(self, topic: str, data: bytes) -> None:
        self.received[topic] += 1
        try:
            values = itf.sensor_values(topic, self.decode[topic](data))
        except itf.InterfaceError as err:
            self.get_logger().warning(f'{topic}: {err}', throttle_duration_sec=1.0)
        else:
            for slot, v in zip(_SLOTS[topic], values):
                self.meas[slot] = math.nan if v is None else v
        self._try_step()

    def _on_action(self, data: bytes) -> None:
        try:
            _, action, verdict, _, values = itf.fdi_action_values(
                deserialize_message(data, itf.String))
        except itf.InterfaceError as err:
            self.get_logger().error(f'action refused: {err}')
            return
        self.get_logger().info(f'action {action} (verdict {verdict or "-"})')
        self.action = (action, values)

    def _step(self, t_ns: int) -> None:
        k = round(t_ns / self.period_ns)
        c = self.cmd
        if not self.reaction:
            controller_step(self.ck, k * self.dt, self.meas, self.cmd)
            drive_on = True
        else:
            if self.action is not None:
                action, values = self.action
                self.action = None
                try:
                    request_action(self.ms, action, **values)
                except (ControllerModeError, TypeError) as err:
                    self.get_logger().error(f'action {action} not carried out: {err}')
            before = int(self.ms[MS_MODE])
            drive_on = controller_mode_step(self.ck, k * self.dt, self.dt, self.meas, self.ms,
                                            self.cmd)
            if int(self.ms[MS_MODE]) != before or not self.mode_log:
                self._mode_changed(t_ns, int(self.ms[MS_MODE]))
        if drive_on:
            cmd = self.tpl_cmd.encode(t_ns, position=(math.nan, c[C_Q_D]),
                                      velocity=(math.nan, c[C_DQ_D]),
                                      effort=(c[C_TAU_M_DES], c[C_DDQ_D]))
        else:
            cmd = itf.command_off_msg(t_ns, c[C_Q_D], c[C_DQ_D], c[C_DDQ_D])
        self.pub_cmd.publish(cmd)
        self.count += 1

    def _mode_changed(self, t_ns: int, mode: int) -> None:
        name = MODE_NAMES[mode]
        self.mode_log.append((t_ns, name))
        if len(self.mode_log) > 1:
            self.get_logger().info(f'mode {name} from t = {t_ns * 1e-9:.3f} s')
        self.pub_diag.publish(itf.status_msg(t_ns, 'joint_controller/mode', _MODE_LEVEL[mode],
                                             name, {'mode (-)': name,
                                                    'since (s)': f'{t_ns * 1e-9:.3f}'}))
        self.counts[itf.TOPIC_DIAGNOSTICS] += 1

    def close(self) -> None:
        """Print the published counts and the mode changes (read by the launcher, tests)."""
        self.counts[itf.TOPIC_COMMAND] = self.count
        for topic, n in self.counts.items():
            print(f'published {topic} {n}', flush=True)
        if self.reaction:
            print('controller: modes ' + ' '.join(f'{name}@{t_ns}' for t_ns, name in
                                                 self.mode_log), flush=True)


#: the node as a component (``joint_container controller`` runs it beside others)
COMPONENT = component(ControllerNode, 'controller')


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``controller``."""
    return run_many([COMPONENT], argv)


if __name__ == '__main__':
    raise SystemExit(main())
