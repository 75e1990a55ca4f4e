"""Sensor publishers: turn the plant's true signals into the measured ones (thesis Fig. 4.12).

Subscribes to ``/joint/true/signals``, runs the sensor models of the core (encoders with their
quadrature decoders, torque sensor, line-current sensors, bus-voltage ADC) with the seeded
sensor noise stream, and publishes one topic per sensor, stamped with the plant time of the
sample.  Sensor faults will act here, behind the sensor models and before the controller.
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node

from joint_msgs_py import interface as itf
from joint_sim.nodes.common import ReadyAnnouncer, declare_observers, run
from joint_sim.plant.core import TR_Q, TR_THETA_M, TRUE_NAMES
from joint_sim.ros_params import declare_joint_params
from joint_sim.sensors import (M_DQ, M_DTHETA_M, M_I1, M_I2, M_I3, M_Q, M_TAU_J, M_THETA_M,
                               M_UDC, N_MEAS, N_TRUE, bank_sample, draw_sensor_noise,
                               new_bank_state, no_enc_freeze, no_enc_line_force)
from joint_sim.simulate import noise_generators, true_to_sensor_input


class SensorsNode(Node):
    """Measured signals from true ones, one message per sensor and sample."""

    def __init__(self) -> None:
        super().__init__('joint_sensors')
        self.jp = declare_joint_params(self)
        observers = declare_observers(self)
        p = self.jp.params
        self.jp.frozen = True
        self.sk = p.sensors.kernel()
        self.period_ns = int(round(1e9 / p.controller.rate_hz))
        self.dt = p.dt_control_s
        self.rng, _ = noise_generators(p.sim.seed)
        self.state = None
        self.k_prev = -1
        self.count = 0
        self.tv = np.empty(N_TRUE)
        self.meas = np.empty(N_MEAS)
        self.line_force = no_enc_line_force()
        self.freeze = no_enc_freeze()
        self.pubs = {t: self.create_publisher(itf.msg_class(itf.TOPIC_TYPES[t]), t,
                                              itf.QOS_STREAM) for t in itf.SENSOR_TOPICS}
        self.out = itf.sensor_msgs_of(0, *([0.0] * 9))     # reused, refilled per sample
        # load the compiled kernels now, not on the first sample of the run
        scratch = new_bank_state(self.sk, 0.0, 0.0)
        bank_sample(scratch, self.sk, np.zeros(N_TRUE), np.zeros(5), self.dt, self.line_force,
                    self.freeze, self.meas)
        true_to_sensor_input(np.zeros(len(TRUE_NAMES)), self.tv)
        sub = self.create_subscription(itf.JointState, itf.TOPIC_TRUE_SIGNALS, self._on_true,
                                       itf.QOS_STREAM)
        # a writer must see its readers itself (a reader seeing the writer is not enough: a
        # sample written before the writer matched it is not delivered to it): the controller
        # on the motor encoder, the observers (recorder) on every topic
        consumers = {itf.TOPIC_MOTOR_ENCODER: 1}
        self.ready = ReadyAnnouncer(self, [(pub, consumers.get(t, 0))
                                           for t, pub in self.pubs.items()], observers, [sub])

    def _on_true(self, msg) -> None:
        if self.count == 0:
            self.ready.stop_repeating()
        t_ns = itf.stamp_ns(msg.header.stamp)
        k, rem = divmod(t_ns, self.period_ns)
        if rem or k <= self.k_prev:
            self.get_logger().warning(f'skipping true sample at {t_ns} ns (k_prev {self.k_prev})',
                                      throttle_duration_sec=1.0)
            return
        tr = itf.named_vector_values(msg, TRUE_NAMES)
        if self.state is None:
            self.state = new_bank_state(self.sk, tr[TR_Q], tr[TR_THETA_M])
        dt = self.dt * (k - self.k_prev) if self.k_prev >= 0 else self.dt
        self.k_prev = k
        true_to_sensor_input(tr, self.tv)
        noise = draw_sensor_noise(self.rng, 1)[0]
        bank_sample(self.state, self.sk, self.tv, noise, dt, self.line_force, self.freeze,
                    self.meas)
        m = self.meas
        out = self.out
        itf.fill_joint_state(out[itf.TOPIC_MOTOR_ENCODER], [m[M_THETA_M]], [m[M_DTHETA_M]])
        itf.fill_joint_state(out[itf.TOPIC_LINK_ENCODER], [m[M_Q]], [m[M_DQ]])
        itf.fill_joint_state(out[itf.TOPIC_JOINT_TORQUE], effort=[m[M_TAU_J]])
        cur = out[itf.TOPIC_LINE_CURRENTS].vector
        cur.x, cur.y, cur.z = float(m[M_I1]), float(m[M_I2]), float(m[M_I3])
        out[itf.TOPIC_BUS_VOLTAGE].voltage = float(m[M_UDC])
        for topic in itf.SENSOR_TOPICS:      # motor encoder first: the controller's trigger
            self.pubs[topic].publish(itf.restamp(out[topic], t_ns))
        self.count += 1

    def close(self) -> None:
        """Print the published counts (read by the launcher)."""
        for topic in sorted(self.pubs):
            print(f'published {topic} {self.count}', flush=True)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``sensors``."""
    return run(SensorsNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
