"""Plant node: steps the joint core and publishes the true signals, in lock-step or real time.

Lock-step (default): the plant publishes /clock and the true signals of t_k, then advances
period k only when the controller's command stamped t_k has arrived, so a run is deterministic
and equals the offline simulation with the same parameters and seed.  If no command arrives
within ``command_timeout_s`` (wall) it holds the last command and counts a deadline miss.

Real time: a 1 kHz wall-clock loop (a steady timer of the executor); at tick k the plant
advances period k-1 with the command
stamped t_{k-1} if it has arrived, otherwise with the last one (zero-order hold, a deadline
miss), then publishes t_k.  Misses and tick lateness are reported on /joint/plant/status.

Faults: the plant follows the latched fault schedule (``/joint/faults/active``) and applies the
inverter, motor, mechanical and power-source faults and the late/missing-command faults
(:class:`joint_sim.faults.PlantFaults`, :class:`~joint_sim.faults.CommandFaults`) exactly as
the offline simulation does.
"""
from __future__ import annotations

import time

import numpy as np
import yaml
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import String

from joint_msgs_py import interface as itf
from joint_sim.faults import CommandFaults, PlantFaults
from joint_sim.nodes.common import declare, declare_observers, follow_faults, run, steady_clock
from joint_sim.params import ParameterError
from joint_sim.params import to_dict
from joint_sim.plant.core import (P_LEN, PERIOD_NAMES, TR_LEN, TRUE_NAMES, advance_period,
                                  no_plant_faults,
                                  initial_drive, initial_state, plant_kernel, true_signals)
from joint_sim.ros_params import declare_joint_params
from joint_sim.simulate import draw_drive_noise, noise_generators


class PlantNode(Node):
    """The physical joint (inverter, motor, drive, mechanics) as a node."""

    def __init__(self) -> None:
        super().__init__('joint_plant')
        self.jp = declare_joint_params(self)
        p = self.jp.params
        self.mode = declare(self, 'mode', 'lockstep', "'lockstep' or 'realtime'")
        duration = declare(self, 'duration_s', p.sim.duration_s,
                           'simulated time after which the plant ends the run [s]')
        self.wait_for = set(declare(self, 'wait_for', ['joint_sensors', 'joint_controller'],
                                    'nodes that must announce /joint/ready before the start'))
        self.observers = declare_observers(self)
        self.timeout_s = declare(self, 'command_timeout_s', 2.0,
                                 'lock-step: wall time to wait for a command before holding [s]')
        self.clock_every = declare(self, 'clock_every_periods', 1,
                                   'publish /clock every N control periods [-]')
        self.wait_faults = declare(self, 'wait_faults', False,
                                   'start only after the fault schedule has arrived')
        if self.mode not in ('lockstep', 'realtime'):
            raise ParameterError(f"mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        # a safe stop ends with the inverter off (all six switches open), latched
        self.drive_off = False
        self._legs_off = np.zeros(3, dtype=np.bool_)
        if not duration >= 0:
            raise ParameterError(f'duration_s must be >= 0 s, got {duration!r}')
        if not self.timeout_s > 0:
            raise ParameterError(f'command_timeout_s must be > 0 s, got {self.timeout_s!r}')
        if self.clock_every < 1:
            raise ParameterError(f'clock_every_periods must be >= 1, got {self.clock_every}')
        if (10 ** 9) % round(p.controller.rate_hz) or p.controller.rate_hz != round(
                p.controller.rate_hz):
            raise ParameterError('controller.rate_hz must be an integer dividing 1e9 (exact '
                                 'ns stamps)')
        self.jp.frozen = True
        self.params = p
        self.pk = plant_kernel(p)
        self.period_ns = int(round(1e9 / p.controller.rate_hz))
        self.n_periods = int(round(duration / p.dt_control_s))
        self.x = initial_state(self.pk)
        self.dstate = initial_drive(self.x)
        _, self.rng = noise_generators(p.sim.seed)
        health = np.zeros(6, dtype=np.int64)
        enabled = np.ones(3, dtype=np.bool_)
        self.tr = np.empty(TR_LEN)
        self.per = np.empty(P_LEN)
        self.trace = np.empty((self.pk.n_sub, 3))
        # load the compiled kernels now (on copies), not in the first period of the run
        advance_period(self.x.copy(), self.dstate.copy(), self.pk, 0.0, 0.0,
                       np.zeros((self.pk.n_sub, 4)), health, enabled, no_plant_faults(),
                       self.per, self.trace)
        true_signals(self.x, self.pk, no_plant_faults(), self.tr)
        self.plant_faults = PlantFaults(p, kernel=self.pk)
        self.command_faults = CommandFaults(p.dt_control_s)
        self.schedule_seen = False
        self.fk = self.plant_faults.at(0.0)
        self.k = 0
        self.tau = 0.0
        self.misses = 0
        self.late_ticks = 0
        self.max_lateness_s = 0.0
        self.commands: dict[int, float] = {}
        self.started = False
        self.finished = False
        self.finished_pending = False
        self.exit_code = 0
        self.wall0 = 0.0
        self.counts: dict[str, int] = {}
        self.ready_nodes: set[str] = set()
        # outgoing messages are built once and refilled per period
        self.msg_clock = itf.clock_msg(0)
        self.msg_true = itf.named_vector_msg(0, TRUE_NAMES, np.zeros(TR_LEN))
        self.msg_drive = itf.named_vector_msg(0, PERIOD_NAMES, np.zeros(P_LEN))
        pub = self.create_publisher
        self.pubs = {
            itf.TOPIC_CLOCK: pub(itf.Clock, itf.TOPIC_CLOCK, itf.QOS_CLOCK),
            itf.TOPIC_TRUE_SIGNALS: pub(itf.JointState, itf.TOPIC_TRUE_SIGNALS, itf.QOS_STREAM),
            itf.TOPIC_DRIVE_STATE: pub(itf.JointState, itf.TOPIC_DRIVE_STATE, itf.QOS_STREAM),
            itf.TOPIC_PLANT_STATUS: pub(itf.DiagnosticArray, itf.TOPIC_PLANT_STATUS,
                                        itf.QOS_STREAM),
            itf.TOPIC_RUN_PARAMETERS: pub(String, itf.TOPIC_RUN_PARAMETERS, itf.QOS_LATCHED),
        }
        self.sub_cmd = self.create_subscription(itf.JointState, itf.TOPIC_COMMAND,
                                                self._on_command, itf.QOS_COMMAND)
        self.create_subscription(String, itf.TOPIC_READY, self._on_ready, itf.QOS_LATCHED)
        follow_faults(self, (self.plant_faults, self.command_faults))
        self.start_timer = self.create_timer(0.01, self._try_start, clock=steady_clock())
        self.watchdog = None

    # ------------------------------------------------------------------ start-up
    def _on_ready(self, msg: String) -> None:
        self.ready_nodes.add(msg.data)

    def _waiting_for(self) -> list[str]:
        """What the start still waits for (empty: ready to start)."""
        missing = [f'{n} on {itf.TOPIC_READY}' for n in sorted(self.wait_for - self.ready_nodes)]
        consumers = {itf.TOPIC_TRUE_SIGNALS: 1}        # the sensor node; the rest: observers only
        for t, pub in self.pubs.items():
            need = consumers.get(t, 0) + self.observers
            if t != itf.TOPIC_RUN_PARAMETERS and pub.get_subscription_count() < need:
                missing.append(f'{need} subscriber(s) of {t} ({pub.get_subscription_count()} '
                               'matched)')
        if self.sub_cmd.get_publisher_count() < 1:
            missing.append(f'a publisher of {itf.TOPIC_COMMAND}')
        if self.wait_faults and not self.schedule_seen:
            missing.append(f'the fault schedule on {itf.TOPIC_FAULTS}')
        return missing

    def _try_start(self) -> None:
        if self.started:
            return
        missing = self._waiting_for()
        if missing:
            self.get_logger().info('waiting for ' + ', '.join(missing),
                                   throttle_duration_sec=2.0)
            return
        self.started = True
        self.start_timer.cancel()
        self._publish(itf.TOPIC_RUN_PARAMETERS, itf.parameters_msg(
            yaml.safe_dump({'/**': {'ros__parameters': to_dict(self.params)}}, sort_keys=False)))
        self.get_logger().info(f'start: {self.mode}, {self.n_periods} periods')
        self.wall0 = time.perf_counter()
        if self.n_periods == 0:
            self._finish()
            return
        if self.mode == 'lockstep':
            self.wait_since = time.perf_counter()
            self.watchdog = self.create_timer(0.05, self._watchdog, clock=steady_clock())
            self._publish_sample(0)
        else:
            self._realtime_start()

    # ------------------------------------------------------------------ stepping
    def _publish(self, topic: str, msg) -> None:
        self.pubs[topic].publish(msg)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _publish_sample(self, k: int) -> None:
        t_ns = k * self.period_ns
        tr = self.tr
        self.fk = self.plant_faults.at(k * self.params.dt_control_s)
        true_signals(self.x, self.fk[0], self.fk[3], tr)
        # the sensor node's input first: it is on the critical path of the lock-step loop
        self._publish(itf.TOPIC_TRUE_SIGNALS,
                      itf.restamp(itf.fill_joint_state(self.msg_true, tr), t_ns))
        if k % self.clock_every == 0:
            self._publish(itf.TOPIC_CLOCK, itf.restamp(self.msg_clock, t_ns))
        if k % 1000 == 0:
            self._publish(itf.TOPIC_PLANT_STATUS, self._status(t_ns))

    def _advance(self, k: int, tau: float) -> None:
        self.tau = tau
        noise = draw_drive_noise(self.rng, 1, self.pk.n_sub)[0]
        applied = self.command_faults.apply(k, k * self.params.dt_control_s, tau)
        pk, health, enabled, pf = self.fk
        legs = self._legs_off if self.drive_off else enabled
        advance_period(self.x, self.dstate, pk, applied, 0.0, noise, health, legs, pf,
                       self.per, self.trace)
        if not np.all(np.isfinite(self.x)):
            self.get_logger().error(f'plant state non-finite at period {k}')
            self.exit_code = 1
            self._finish()

    def _on_command(self, msg) -> None:
        try:
            tau = itf.command_value(msg)
            off = not itf.command_drive_enabled(msg)
        except itf.InterfaceError as err:
            self.get_logger().warning(f'command refused: {err}', throttle_duration_sec=1.0)
            return
        if off and not self.drive_off:
            self.get_logger().warning('command: drive off (safe stop): all switches open')
            self.drive_off = True
        t_ns = itf.stamp_ns(msg.header.stamp)
        if self.mode == 'realtime':
            self.commands[t_ns] = tau
            return
        if not self.started or self.finished_pending or t_ns != self.k * self.period_ns:
            return
        self._step_lockstep(tau)

    def _publish_drive(self, k: int) -> None:
        drive = itf.set_duty_trace(itf.fill_joint_state(self.msg_drive, self.per), self.trace)
        self._publish(itf.TOPIC_DRIVE_STATE, itf.restamp(drive, k * self.period_ns))

    def _step_lockstep(self, tau: float) -> None:
        k = self.k
        self._advance(k, tau)
        self.k += 1
        if self.k < self.n_periods and not self.finished_pending:
            self.wait_since = time.perf_counter()
            self._publish_sample(self.k)
        self._publish_drive(k)
        if self.k >= self.n_periods:
            self._finish()

    def _watchdog(self) -> None:
        if self.started and not self.finished_pending and \
                time.perf_counter() - self.wait_since > self.timeout_s:
            self.misses += 1
            self.get_logger().warning(f'no command for t = {self.k * self.period_ns} ns within '
                                      f'{self.timeout_s} s: holding the last one',
                                      throttle_duration_sec=1.0)
            self._step_lockstep(self.tau)

    def _realtime_start(self) -> None:
        """Start the 1 kHz wall-clock loop: a steady timer of the executor (no extra thread)."""
        self.rt_t0 = time.perf_counter()
        self.rt_k = 1
        self._publish_sample(0)
        self.rt_timer = self.create_timer(self.period_ns * 1e-9, self._realtime_tick,
                                          clock=steady_clock())

    def _realtime_tick(self) -> None:
        period_s = self.period_ns * 1e-9
        # run every tick that is due (more than one if the timer fired late)
        while self.rt_k <= self.n_periods and not self.finished_pending:
            k = self.rt_k
            target = self.rt_t0 + k * period_s
            late = time.perf_counter() - target
            if late < 0:
                return
            if late > 0.5 * period_s:
                self.late_ticks += 1
            self.max_lateness_s = max(self.max_lateness_s, late)
            due = (k - 1) * self.period_ns
            tau = self.commands.pop(due, None)
            if tau is None:
                self.misses += 1
                # zero-order hold: the newest command that has arrived so far
                older = [t for t in self.commands if t < due]
                if older:
                    self.tau = self.commands[max(older)]
                tau = self.tau
            for old in [t for t in self.commands if t < due]:
                del self.commands[old]
            self._advance(k - 1, tau)
            self.k = k
            if k < self.n_periods:
                self._publish_sample(k)
            self._publish_drive(k - 1)
            self.rt_k += 1
        if self.rt_k > self.n_periods:
            self.rt_timer.cancel()
            self._finish()

    # ------------------------------------------------------------------ end
    def _status(self, t_ns: int):
        wall = time.perf_counter() - self.wall0 if self.wall0 else 0.0
        sim = self.k * self.period_ns * 1e-9
        return itf.status_msg(t_ns, 'joint_plant', 0 if self.misses == 0 else 1,
                              'done' if self.finished else 'running', {
                                  'mode': self.mode, 'periods (-)': self.k,
                                  'deadline misses (-)': self.misses,
                                  'late ticks (-)': self.late_ticks,
                                  'max tick lateness (s)': f'{self.max_lateness_s:.6f}',
                                  'sim time (s)': f'{sim:.3f}', 'wall time (s)': f'{wall:.3f}',
                              })

    def _finish(self) -> None:
        if self.finished_pending:
            return
        self.finished_pending = True
        self._publish(itf.TOPIC_PLANT_STATUS, self._status(self.k * self.period_ns))
        # linger so that reliable readers (recorder) receive the last samples
        self.linger = self.create_timer(0.3 if self.mode == 'lockstep' else 1.0, self._done,
                                        clock=steady_clock())

    def _done(self) -> None:
        self.linger.cancel()
        # reliable readers that fell behind (a loaded recorder) get every sample repaired
        # before this process and its writers go away
        for pub in self.pubs.values():
            pub.wait_for_all_acked(Duration(seconds=10.0))
        self.finished = True

    def close(self) -> None:
        """Print the run's figures and the published counts (read by the launcher)."""
        wall = time.perf_counter() - self.wall0 if self.wall0 else 0.0
        print(f'plant: mode {self.mode} periods {self.k} misses {self.misses} late_ticks '
              f'{self.late_ticks} max_lateness_s {self.max_lateness_s:.6f} wall_s {wall:.3f} '
              f'cpu_s {time.process_time():.3f}', flush=True)
        for topic, n in sorted(self.counts.items()):
            print(f'published {topic} {n}', flush=True)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``plant``."""
    return run(PlantNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
