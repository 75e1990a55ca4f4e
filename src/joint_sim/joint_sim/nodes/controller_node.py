"""Torque controller node: measured sensor topics in, desired motor torque out (1 kHz).

Runs the controller core once per sensor-bus frame (``/joint/sensors/frame``, stamped t_k) with
the newest motor-encoder values it has received (the signal its law uses; slots of the other
sensors stay NaN) and publishes the command (desired motor torque plus the reference) of that
period, stamped t_k.  The frame says how many motor-encoder messages it carried, so the
controller waits for exactly those (lock-step determinism) and runs on stale values when the
messages were dropped, delayed or the cable is broken, as a real controller's cycle would.  It
never sees the plant's true state.
"""
from __future__ import annotations

import math

import numpy as np
from rclpy.node import Node

from joint_msgs_py import interface as itf
from joint_sim.controller import C_DDQ_D, C_DQ_D, C_LEN, C_Q_D, C_TAU_M_DES, \
    controller_kernel, controller_step
from joint_sim.nodes.common import ReadyAnnouncer, declare_observers, run
from joint_sim.ros_params import declare_joint_params
from joint_sim.sensors import (M_DQ, M_DTHETA_M, M_I1, M_I2, M_I3, M_Q, M_TAU_J, M_THETA_M,
                               M_UDC, N_MEAS)

_SLOTS = {
    itf.TOPIC_LINK_ENCODER: (M_Q, M_DQ),
    itf.TOPIC_MOTOR_ENCODER: (M_THETA_M, M_DTHETA_M),
    itf.TOPIC_JOINT_TORQUE: (M_TAU_J,),
    itf.TOPIC_LINE_CURRENTS: (M_I1, M_I2, M_I3),
    itf.TOPIC_BUS_VOLTAGE: (M_UDC,),
}


#: the sensor topics the control law reads (motor position and velocity, eq. 4.15)
CONTROL_INPUTS = (itf.TOPIC_MOTOR_ENCODER,)
_SHORT = {t: itf.SENSOR_TOPIC_NAMES[t] for t in CONTROL_INPUTS}


class ControllerNode(Node):
    """The outer torque-control loop as a node."""

    def __init__(self) -> None:
        super().__init__('joint_controller')
        self.jp = declare_joint_params(self)
        observers = declare_observers(self)
        p = self.jp.params
        self.jp.frozen = True
        self.ck = controller_kernel(p)
        self.period_ns = int(round(1e9 / p.controller.rate_hz))
        self.dt = p.dt_control_s
        self.meas = np.full(N_MEAS, math.nan)
        self.cmd = np.empty(C_LEN)
        self.count = 0
        controller_step(self.ck, 0.0, np.zeros(N_MEAS), self.cmd)   # load the compiled kernel
        self.pub_cmd = self.create_publisher(itf.JointState, itf.TOPIC_COMMAND, itf.QOS_COMMAND)
        self.msg_cmd = itf.command_msg(0, 0.0, 0.0, 0.0, 0.0)
        subs = [self.create_subscription(itf.msg_class(itf.TOPIC_TYPES[topic]), topic,
                                         lambda msg, t=topic: self._on_sensor(t, msg),
                                         itf.QOS_STREAM) for topic in CONTROL_INPUTS]
        subs.append(self.create_subscription(itf.Header, itf.TOPIC_SENSOR_FRAME, self._on_frame,
                                             itf.QOS_STREAM))
        self.received = {t: 0 for t in CONTROL_INPUTS}     # messages taken so far
        self.needed = {t: 0 for t in CONTROL_INPUTS}       # messages the frames announced
        self.pending: int | None = None                    # stamp of a frame not yet run
        self.ready = ReadyAnnouncer(self, [(self.pub_cmd, 1)], observers, subs)

    def _on_frame(self, msg) -> None:
        if self.count == 0:
            self.ready.stop_repeating()
        try:
            counts = itf.frame_counts(msg)
        except itf.InterfaceError as err:
            self.get_logger().warning(f'frame refused: {err}', throttle_duration_sec=1.0)
            return
        if self.pending is not None:        # the previous frame's messages never came
            self.get_logger().warning('frame without its messages: running on stale values',
                                      throttle_duration_sec=1.0)
            self._step(self.pending)
        for topic in CONTROL_INPUTS:
            self.needed[topic] += counts.get(_SHORT[topic], 0)
        self.pending = itf.stamp_ns(msg.stamp)
        self._try_step()

    def _try_step(self) -> None:
        if self.pending is not None and all(self.received[t] >= self.needed[t]
                                            for t in CONTROL_INPUTS):
            t_ns, self.pending = self.pending, None
            self._step(t_ns)

    def _on_sensor(self, topic: str, msg) -> None:
        self.received[topic] += 1
        try:
            values = itf.sensor_values(topic, msg)
        except itf.InterfaceError as err:
            self.get_logger().warning(f'{topic}: {err}', throttle_duration_sec=1.0)
        else:
            for slot, v in zip(_SLOTS[topic], values):
                self.meas[slot] = math.nan if v is None else v
        self._try_step()

    def _step(self, t_ns: int) -> None:
        k = round(t_ns / self.period_ns)
        controller_step(self.ck, k * self.dt, self.meas, self.cmd)
        c = self.cmd
        cmd = itf.fill_joint_state(self.msg_cmd, [math.nan, c[C_Q_D]], [math.nan, c[C_DQ_D]],
                                   [c[C_TAU_M_DES], c[C_DDQ_D]])
        self.pub_cmd.publish(itf.restamp(cmd, t_ns))
        self.count += 1

    def close(self) -> None:
        """Print the published counts (read by the launcher)."""
        print(f'published {itf.TOPIC_COMMAND} {self.count}', flush=True)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``controller``."""
    return run(ControllerNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
