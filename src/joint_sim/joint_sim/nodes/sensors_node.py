"""Sensor publishers: turn the plant's true signals into the measured ones (thesis Fig. 4.12).

Subscribes to ``/joint/true/signals``, runs the sensor models of the core (encoders with their
quadrature decoders, torque sensor, line-current sensors, bus-voltage ADC) with the seeded
sensor noise stream, and publishes one topic per sensor, stamped with the plant time of the
sample.  The injected faults (latched ``/joint/faults/active``) act here: encoder line and
decoder faults inside the encoder model, sensor/ADC faults on its outputs (thesis Fig. 4.12),
message faults on what is published (:mod:`joint_sim.faults`).  After the sample's messages the
node publishes the sensor-bus frame (``/joint/sensors/frame``: how many messages of each topic
this frame carried), which is the controller's cycle trigger.
"""
from __future__ import annotations

import numpy as np
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from joint_msgs_py import codec
from joint_msgs_py import interface as itf
from joint_msgs_py.node_tools import run_many, stream_subscription
from joint_sim.faults import TOPIC_SLOTS, CommFaults, SensorFaults
from joint_sim.nodes.common import (
    ReadyAnnouncer, component, declare, declare_observers, declare_spread, follow_faults,
)
from joint_sim.plant.core import TR_Q, TR_THETA_M, TRUE_NAMES
from joint_sim.ros_params import declare_joint_params
from joint_sim.sensors import N_MEAS, N_TRUE, bank_sample, draw_sensor_noise, new_bank_state
from joint_sim.simulate import noise_generators, true_to_sensor_input


class SensorsNode(Node):
    """Measured signals from true ones, one message per sensor and sample."""

    def __init__(self, *, context: Context | None = None, node_name: str = itf.NODE_SENSORS,
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        self.jp = declare_joint_params(self)
        observers = declare_observers(self)
        # the sensors of a plant drawn from the parameter spread (the torque-sensor offset);
        # give the plant node the same spread_seed
        p, self.spread = declare_spread(self, self.jp.params)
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
        self.wait_faults = declare(self, 'wait_faults', False,
                                   'announce ready only after the fault schedule arrived')
        self.sensor_faults = SensorFaults(p)
        self.comm = CommFaults(self.dt)
        self.schedule_seen = False
        self.pubs = {t: self.create_publisher(itf.msg_class(itf.TOPIC_TYPES[t]), t,
                                              itf.QOS_STREAM) for t in itf.SENSOR_TOPICS}
        self.pub_frame = self.create_publisher(itf.Header, itf.TOPIC_SENSOR_FRAME,
                                               itf.QOS_STREAM)
        self.encoder = codec.SensorEncoder()       # CDR templates, patched per sample
        self.decode_true = codec.JointStateDecoder()
        self.counts = {t: 0 for t in itf.SENSOR_TOPICS}
        self.short = itf.SENSOR_TOPIC_NAMES
        # load the compiled kernels now, not on the first sample of the run
        scratch = new_bank_state(self.sk, 0.0, 0.0)
        lf, fr = self.sensor_faults.encoders(0.0)
        bank_sample(scratch, self.sk, np.zeros(N_TRUE), np.zeros(5), self.dt, lf, fr,
                    self.meas)
        follow_faults(self, (self.sensor_faults, self.comm))
        true_to_sensor_input(np.zeros(len(TRUE_NAMES)), self.tv)
        sub = stream_subscription(self, itf.JointState, itf.TOPIC_TRUE_SIGNALS, self._on_true,
                                  itf.QOS_STREAM)
        # a writer must see its readers itself (a reader seeing the writer is not enough: a
        # sample written before the writer matched it is not delivered to it): the controller
        # on the motor encoder, the observers (recorder) on every topic
        consumers = {itf.TOPIC_MOTOR_ENCODER: 1}
        pubs = [(pub, consumers.get(t, 0)) for t, pub in self.pubs.items()]
        self.ready = ReadyAnnouncer(self, pubs + [(self.pub_frame, 1)], observers, [sub],
                                    extra=lambda: self.schedule_seen or not self.wait_faults)

    def _on_true(self, data: bytes) -> None:
        if self.count == 0:
            self.ready.stop_repeating()
        try:
            msg = self.decode_true(data)
            tr = itf.named_vector_values(msg, TRUE_NAMES)
        except itf.InterfaceError as err:
            self.get_logger().warning(f'true sample refused: {err}', throttle_duration_sec=1.0)
            return
        t_ns = itf.stamp_ns(msg.header.stamp)
        k, rem = divmod(t_ns, self.period_ns)
        if rem or k <= self.k_prev:
            self.get_logger().warning(f'skipping true sample at {t_ns} ns (k_prev {self.k_prev})',
                                      throttle_duration_sec=1.0)
            return
        if self.state is None:
            self.state = new_bank_state(self.sk, tr[TR_Q], tr[TR_THETA_M])
        dt = self.dt * (k - self.k_prev) if self.k_prev >= 0 else self.dt
        self.k_prev = k
        true_to_sensor_input(tr, self.tv)
        t = k * self.dt
        noise = draw_sensor_noise(self.rng, 1)[0]
        line_force, freeze = self.sensor_faults.encoders(t)
        bank_sample(self.state, self.sk, self.tv, noise, dt, line_force, freeze, self.meas)
        self.sensor_faults.apply(t, self.meas, tr)
        m = self.meas
        sent = {topic: self.comm.deliver(k, t, self.short[topic], tuple(
            float(m[i]) for i in TOPIC_SLOTS[self.short[topic]])) for topic in itf.SENSOR_TOPICS}
        frame = itf.frame_bytes(t_ns, {topic: len(v) for topic, v in sent.items()})
        # the controller's input and the frame first: they are on the critical path
        encode = self.encoder.encode
        for topic in itf.SENSOR_TOPICS:      # motor encoder first
            for k_msg, values in sent[topic]:
                self.pubs[topic].publish(encode(topic, k_msg * self.period_ns, values))
            self.counts[topic] += len(sent[topic])
            if topic == itf.TOPIC_MOTOR_ENCODER:
                self.pub_frame.publish(frame)
        self.count += 1

    def close(self) -> None:
        """Print the published counts (read by the launcher)."""
        for topic in sorted(self.pubs):
            print(f'published {topic} {self.counts[topic]}', flush=True)
        print(f'published {itf.TOPIC_SENSOR_FRAME} {self.count}', flush=True)


#: the node as a component (``joint_container sensors`` runs it beside others)
COMPONENT = component(SensorsNode, 'sensors')


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``sensors``."""
    return run_many([COMPONENT], argv)


if __name__ == '__main__':
    raise SystemExit(main())
