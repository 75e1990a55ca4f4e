"""Plant node: steps the joint core and publishes the true signals, in lock-step or real time.

Lock-step (default): the plant publishes /clock and the true signals of t_k, then advances
period k only when the controller's command stamped t_k has arrived, so a run is deterministic
and equals the offline simulation with the same parameters and seed.  If no command arrives
within ``command_timeout_s`` (wall) it holds the last command and counts a deadline miss.

Real time: a 1 kHz wall-clock loop on absolute CLOCK_MONOTONIC deadlines (tick k at
t0 + k T: a deadline of the process's StreamExecutor, which sleeps in its wait until then, so
no drift accumulates; a steady timer under any other executor).  At tick k the plant advances
period k-1 with the command stamped t_{k-1} if it has arrived, otherwise with the last one
(zero-order hold, a deadline miss), then publishes t_k.  **The deadline**: the command of
period k must reach the plant before tick k+1.  Misses, late ticks (more than half a period)
and the worst tick lateness are reported on /joint/plant/status and in the summary line; the
status also carries tick 0's CLOCK_MONOTONIC time, from which the FDI measures its latency
from each sample's stamp.  In real time the node's thread asks for ``SCHED_FIFO`` at
``rt_priority`` and the CPUs of ``cpu_affinity``; where the process may not, the summary says
so and the run goes on.  Both schedules are :mod:`joint_sim.stepping` (pure); this
node carries out the periods they release.

Faults: the plant follows the latched fault schedule (``/joint/faults/active``) and applies the
inverter, motor, mechanical and power-source faults and the late/missing-command faults
(:class:`joint_sim.faults.PlantFaults`, :class:`~joint_sim.faults.CommandFaults`) exactly as
the offline simulation does.

Spread: with the read-only ``spread_seed`` N >= 0 (default -1: the nominal joint) the plant is
drawn from the parameter envelope (``spread_envelope``, :mod:`joint_sim.spread`) and
``/joint/run/parameters`` carries the drawn set; give the sensors node the same seed (its
torque-sensor offset is part of the draw); the controller keeps the nominal model, as in
``simulate --spread-seed N``.
"""
from __future__ import annotations

import time

import numpy as np
import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from joint_msgs_py import codec
from joint_msgs_py import interface as itf
from joint_msgs_py.node_tools import add_deadline, run_many, stream_subscription
from joint_sim.nodes.common import (
    component, declare, declare_observers, declare_spread, follow_faults, steady_clock,
)
from joint_sim.params import ParameterError, to_dict
from joint_sim.plant.core import P_LEN, PERIOD_NAMES, TR_LEN, TRUE_NAMES
from joint_sim.ros_params import declare_joint_params
from joint_sim.stepping import Period, PlantStepper, SteppingError, make_schedule


#: at the end: how long the plant waits for its readers' acknowledgements at most [s]
ACK_WAIT_S = 10.0
#: after the last period, per mode: how long the plant waits before it checks its readers'
#: acknowledgements [s]
LINGER_S = {'lockstep': 0.05, 'realtime': 0.5}
#: default of ``start_timeout_s``: long enough for a cold numba cache (the first start after
#: an install compiles every kernel), short enough that a graph that cannot start ends [s]
START_TIMEOUT_S = 300.0


class PlantNode(Node):
    """The physical joint (inverter, motor, drive, mechanics) as a node."""

    def __init__(self, *, context: Context | None = None, node_name: str = itf.NODE_PLANT,
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        self.jp = declare_joint_params(self)
        # the plant may be drawn from the parameter spread; the joint parameters stay nominal
        self.params, self.spread = declare_spread(self, self.jp.params)
        p = self.params
        self.mode = declare(self, 'mode', 'lockstep', "'lockstep' or 'realtime'")
        duration = declare(self, 'duration_s', p.sim.duration_s,
                           'simulated time after which the plant ends the run [s]')
        self.wait_for = set(declare(self, 'wait_for', [itf.NODE_SENSORS, itf.NODE_CONTROLLER],
                                    'nodes that must announce /joint/ready before the start'))
        self.observers = declare_observers(self)
        timeout_s = declare(self, 'command_timeout_s', 2.0,
                            'lock-step: wall time to wait for a command before holding [s]')
        self.clock_every = declare(self, 'clock_every_periods', 1,
                                   'publish /clock every N control periods [-]')
        self.wait_faults = declare(self, 'wait_faults', False,
                                   'start only after the fault schedule has arrived')
        self.pace_topic = declare(self, 'pace_topic', '', 'lock-step: a topic stamped per sample '
                                  '(the FDI\'s /joint/fdi/flags) that paces the run: sample k '
                                  'goes out once it has reached sample k - pace_lag_periods '
                                  '("" = no pacing)')
        self.pace_lag = declare(self, 'pace_lag_periods', 10,
                                'lock-step: how many samples the pacing topic may lag [-]')
        ro = ParameterDescriptor
        self.rt_priority = self.declare_parameter('rt_priority', 20, ro(
            description='real time: SCHED_FIFO priority of the stepping thread (1-99; 0: keep '
                        'the normal scheduling) [-]', read_only=True)).value
        self.cpu_affinity = list(self.declare_parameter(
            'cpu_affinity', Parameter.Type.INTEGER_ARRAY, ro(
                description='real time: the CPUs the stepping thread may run on ([] = any)',
                read_only=True)).value or [])
        self.start_timeout_s = float(self.declare_parameter('start_timeout_s', START_TIMEOUT_S, ro(
            description='wall time to wait for the graph (the awaited nodes, the readers, the '
                        'command\'s publisher, the fault schedule) before the plant gives up: '
                        'it says what is missing and ends the run with exit code 1 [s]; 0: no '
                        'limit', read_only=True)).value)
        if not (0.0 <= self.start_timeout_s < float('inf')):
            raise ParameterError(f'start_timeout_s must be >= 0 s, got {self.start_timeout_s}')
        if not 0 <= self.rt_priority <= 99:
            raise ParameterError(f'rt_priority must be 0..99, got {self.rt_priority}')
        self.sched_report = 'normal (lock-step)'
        if self.pace_topic and self.pace_topic not in itf.TOPIC_TYPES:
            raise ParameterError(f'pace_topic {self.pace_topic!r} is not a topic of the graph')
        if self.pace_lag < 1:
            raise ParameterError(f'pace_lag_periods must be >= 1, got {self.pace_lag}')
        try:
            self.sched = make_schedule(self.mode, p.controller.rate_hz, duration, timeout_s)
        except SteppingError as err:
            raise ParameterError(str(err)) from None
        if self.clock_every < 1:
            raise ParameterError(f'clock_every_periods must be >= 1, got {self.clock_every}')
        self.period_ns = self.sched.period_ns
        self.jp.frozen = True
        self.plant = PlantStepper(p)
        if self.spread:
            self.get_logger().info('plant drawn from the parameter spread: ' + ', '.join(
                f'{k} {v:.4g}' for k, v in self.spread.items()))
        self._build_io()
        self.start_wait0 = time.perf_counter()
        self.start_timer = self.create_timer(0.01, self._try_start, clock=steady_clock())

    def _build_io(self) -> None:
        """Publishers (messages built once, refilled per period), subscriptions, run state."""
        self.started = False
        self.finished = False
        self.finished_pending = False
        self.exit_code = 0
        self.wall0 = 0.0
        #: wall time [s, perf_counter] at which the last period was done (0: not yet)
        self.wall_end = 0.0
        self.counts: dict[str, int] = {}
        self.ready_nodes: set[str] = set()
        # the hot messages as CDR templates (joint_msgs_py.codec): stamp and values patched
        self.tpl_clock = codec.clock_template()
        self.tpl_true = codec.joint_state_template(TRUE_NAMES, itf.FRAME_ID, np.zeros(TR_LEN))
        self.tpl_drive = self._drive_template(np.asarray(self.plant.trace).shape[0])
        self.decode_cmd = codec.JointStateDecoder()
        pub = self.create_publisher
        self.pubs = {
            itf.TOPIC_CLOCK: pub(itf.Clock, itf.TOPIC_CLOCK, itf.QOS_CLOCK),
            itf.TOPIC_TRUE_SIGNALS: pub(itf.JointState, itf.TOPIC_TRUE_SIGNALS, itf.QOS_STREAM),
            itf.TOPIC_DRIVE_STATE: pub(itf.JointState, itf.TOPIC_DRIVE_STATE, itf.QOS_STREAM),
            itf.TOPIC_PLANT_STATUS: pub(itf.DiagnosticArray, itf.TOPIC_PLANT_STATUS,
                                        itf.QOS_STREAM),
            itf.TOPIC_RUN_PARAMETERS: pub(String, itf.TOPIC_RUN_PARAMETERS, itf.QOS_LATCHED),
        }
        self.sub_cmd = stream_subscription(self, itf.JointState, itf.TOPIC_COMMAND,
                                           self._on_command, itf.QOS_COMMAND)
        self.create_subscription(String, itf.TOPIC_READY, self._on_ready, itf.QOS_READY_READER)
        follow_faults(self, (self.plant.plant_faults, self.plant.command_faults))
        self.watchdog = None
        self.rt_timer = None
        #: pacing (lock-step): the newest stamp of the pacing topic, and the sample held back
        #: until it is reached (with the wall time it was held from)
        self.paced_ns = -1
        self.pending: int | None = None
        self.pending_since = 0.0
        self.pace_waits = 0
        self.pace_stalled = False
        self.sub_pace = None
        if self.pace_topic and self.mode == 'lockstep':
            self.sub_pace = stream_subscription(
                self, itf.msg_class(itf.TOPIC_TYPES[self.pace_topic]), self.pace_topic,
                self._on_pace, itf.recorder_qos(self.pace_topic))

    @staticmethod
    def _drive_template(n_sub: int) -> codec.Template:
        """The drive state's template: PERIOD_NAMES values, 3 legs x ``n_sub`` PWM duties."""
        return codec.joint_state_template(PERIOD_NAMES, itf.FRAME_ID, np.zeros(P_LEN),
                                          effort=np.zeros(3 * n_sub))

    @property
    def k(self) -> int:
        """Control periods advanced so far."""
        return self.sched.k

    @property
    def misses(self) -> int:
        """Deadline misses so far (periods run on a held command)."""
        return self.sched.misses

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
        if self.sub_pace is not None and self.sub_pace.get_publisher_count() < 1:
            missing.append(f'a publisher of {self.pace_topic} (pace_topic)')
        if self.wait_faults and not self.schedule_seen:
            missing.append(f'the fault schedule on {itf.TOPIC_FAULTS}')
        return missing

    def _try_start(self) -> None:
        if self.started:
            return
        missing = self._waiting_for()
        if missing:
            waited = time.perf_counter() - self.start_wait0
            if 0.0 < self.start_timeout_s < waited:
                # a node the graph cannot run without is not there (it ended, or never came):
                # end the run loudly instead of waiting for ever
                self.get_logger().error(
                    f'the graph did not come up within start_timeout_s = '
                    f'{self.start_timeout_s:g} s; still missing: ' + ', '.join(missing)
                    + '; ending the run')
                self.start_timer.cancel()
                self.exit_code = 1
                self.finished = True
                return
            self.get_logger().info('waiting for ' + ', '.join(missing),
                                   throttle_duration_sec=2.0)
            return
        self.started = True
        self.start_timer.cancel()
        self._publish(itf.TOPIC_RUN_PARAMETERS, itf.parameters_msg(
            yaml.safe_dump({'/**': {'ros__parameters': to_dict(self.params)}}, sort_keys=False)))
        self.get_logger().info(f'start: {self.mode}, {self.sched.n_periods} periods')
        self.wall0 = time.perf_counter()
        first = self.sched.start(self.wall0)
        if first is None:
            self._finish()
            return
        self._publish_sample(first)
        if self.mode == 'lockstep':
            self.watchdog = self.create_timer(0.05, self._watchdog, clock=steady_clock())
        else:
            self.sched_report = realtime_scheduling(self.rt_priority, self.cpu_affinity)
            self.get_logger().info(f'real time: scheduling {self.sched_report}')
            # the 1 kHz wall-clock loop on absolute deadlines (tick k at t0 + k T)
            if not add_deadline(self, self._rt_deadline, int(self.sched.next_due_s() * 1e9)):
                self.rt_timer = self.create_timer(self.period_ns * 1e-9, self._realtime_tick,
                                                  clock=steady_clock())

    # ------------------------------------------------------------------ stepping
    def _publish(self, topic: str, msg) -> None:
        self.pubs[topic].publish(msg)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _publish_sample(self, k: int) -> None:
        t_ns = k * self.period_ns
        tr = self.plant.sample(k)
        # the sensor node's input first: it is on the critical path of the lock-step loop
        self._publish(itf.TOPIC_TRUE_SIGNALS, self.tpl_true.encode(t_ns, position=tr))
        if k % self.clock_every == 0:
            self._publish(itf.TOPIC_CLOCK, self.tpl_clock.encode(t_ns))
        if k % 1000 == 0:
            self._publish(itf.TOPIC_PLANT_STATUS, self._status(t_ns))

    def _carry_out(self, period: Period) -> None:
        """Advance ``period``, publish the next sample (critical path first), then its drive."""
        k = period.k
        if not self.plant.advance(k, period.tau_nm):
            self.get_logger().error(f'plant state non-finite at period {k}')
            self.exit_code = 1
            self._finish()
        if period.next_sample is not None and not self.finished_pending:
            self._release(period.next_sample)
        trace = self.plant.trace
        # effort: the duties of each PWM period, leg-major (a..., b..., c...)
        self._publish(itf.TOPIC_DRIVE_STATE, self.tpl_drive.encode(
            k * self.period_ns, position=self.plant.period, effort=trace.T.ravel()))
        if period.next_sample is None:
            self._finish()

    def _paced(self, k: int) -> bool:
        """Whether sample ``k`` may go out: no pacing, or its topic reached k - lag."""
        return self.sub_pace is None or self.paced_ns >= (k - self.pace_lag) * self.period_ns

    def _release(self, k: int) -> None:
        """Publish sample ``k`` now, or hold it back until the pacing topic catches up."""
        if self._paced(k):
            self._publish_sample(k)
            return
        self.pending, self.pending_since = k, time.perf_counter()
        self.pace_waits += 1

    def _send_pending(self) -> None:
        k, self.pending = self.pending, None
        self._publish_sample(k)
        self.sched.sample_sent(time.perf_counter())

    def _on_pace(self, data: bytes) -> None:
        try:
            self.paced_ns = max(self.paced_ns, itf.cdr_stamp_ns(data))
        except itf.InterfaceError as err:
            self.get_logger().warning(f'{self.pace_topic}: {err}', throttle_duration_sec=1.0)
            return
        if self.pending is not None and self._paced(self.pending):
            self._send_pending()

    def _on_command(self, data: bytes) -> None:
        try:
            msg = self.decode_cmd(data)
            tau = itf.command_value(msg)
            off = not itf.command_drive_enabled(msg)
        except itf.InterfaceError as err:
            self.get_logger().warning(f'command refused: {err}', throttle_duration_sec=1.0)
            return
        if off and not self.plant.drive_off:
            self.get_logger().warning('command: drive off (safe stop): all switches open')
            self.plant.drive_off = True
        t_ns = itf.stamp_ns(msg.header.stamp)
        if self.mode == 'realtime':
            self.sched.put(t_ns, tau)
            return
        if self.started:
            period = self.sched.on_command(t_ns, tau, time.perf_counter())
            if period is not None:
                self._carry_out(period)

    def _watchdog(self) -> None:
        if self.pending is not None:
            if time.perf_counter() - self.pending_since > self.sched.timeout_s:
                # the pacing topic's publisher stalled: go on without it (counted, not hidden)
                self.get_logger().warning(
                    f'{self.pace_topic} silent for {self.sched.timeout_s} s at sample '
                    f'{self.pending}: no more pacing')
                self.sub_pace = None
                self.pace_stalled = True
                self._send_pending()
            return
        period = self.sched.on_watchdog(time.perf_counter())
        if period is not None:
            self.get_logger().warning(f'no command for t = {period.k * self.period_ns} ns '
                                      f'within {self.sched.timeout_s} s: holding the last one',
                                      throttle_duration_sec=1.0)
            self._carry_out(period)

    def _realtime_tick(self) -> None:
        # run every tick that is due (more than one if the timer fired late)
        while (period := self.sched.next_period(time.perf_counter())) is not None:
            self._carry_out(period)
        if self.sched.done:
            if self.rt_timer is not None:
                self.rt_timer.cancel()
            self._finish()

    def _rt_deadline(self, _now_ns: int) -> int | None:
        """The deadline callback: the ticks due now; the next tick's absolute time [ns]."""
        self._realtime_tick()
        return None if self.sched.done else int(self.sched.next_due_s() * 1e9)

    # ------------------------------------------------------------------ end
    def _status(self, t_ns: int):
        wall = time.perf_counter() - self.wall0 if self.wall0 else 0.0
        sim = self.k * self.period_ns * 1e-9
        return itf.status_msg(t_ns, itf.NODE_PLANT, 0 if self.misses == 0 else 1,
                              'done' if self.finished else 'running', {
                                  'mode': self.mode, 'periods (-)': self.k,
                                  'deadline misses (-)': self.misses,
                                  'late ticks (-)': self.sched.late_ticks,
                                  'max tick lateness (s)': f'{self.sched.max_lateness_s:.6f}',
                                  'sim time (s)': f'{sim:.3f}', 'wall time (s)': f'{wall:.3f}',
                                  'tick 0 monotonic (ns)': int(self.wall0 * 1e9),
                                  'scheduling (-)': self.sched_report,
                              })

    def _finish(self) -> None:
        if self.finished_pending:
            return
        self.finished_pending = True
        self.wall_end = time.perf_counter()
        self.sched.stop()
        if self.watchdog is not None:
            self.watchdog.cancel()
        self._publish(itf.TOPIC_PLANT_STATUS, self._status(self.k * self.period_ns))
        # linger a little (in real time a reader may still be a tick behind), then check the
        # acknowledgements every 50 ms: a reliable reader that has every sample says so at the
        # next heartbeat (100 ms, joint_msgs_py's Fast DDS profile)
        self.acks_since: float | None = None
        self.linger = self.create_timer(LINGER_S[self.mode], self._start_acks,
                                        clock=steady_clock())

    def _start_acks(self) -> None:
        self.linger.cancel()
        self.linger = self.create_timer(0.05, self._done, clock=steady_clock())
        self._done()

    def _done(self) -> None:
        # reliable readers that fell behind (a loaded recorder) get every sample repaired
        # before this process and its writers go away: checked without blocking, so that a
        # reader in this process (the recorder of loop_recorder) goes on taking meanwhile
        if self.acks_since is None:
            self.acks_since = time.perf_counter()
        waiting = [t for t, pub in self.pubs.items()
                   if not pub.wait_for_all_acked(Duration(seconds=0))]
        if waiting and time.perf_counter() - self.acks_since > ACK_WAIT_S:
            self.get_logger().warning(f'not acknowledged after {ACK_WAIT_S} s: '
                                      + ', '.join(waiting))
        if not waiting or time.perf_counter() - self.acks_since > ACK_WAIT_S:
            self.linger.cancel()
            self.finished = True

    def _executor_figures(self) -> str:
        ref = getattr(self, '_joint_stream_executor', None)
        ex = ref() if ref is not None else None
        if ex is None:
            return ''
        return f' gc_runs {ex.gc_runs} gc_max_ms {ex.gc_max_s * 1e3:.3f}'

    def close(self) -> None:
        """Print the run's figures and the published counts (read by the launcher)."""
        now = time.perf_counter()
        wall = now - self.wall0 if self.wall0 else 0.0
        # the run itself (tick 0 to the last period) and its end (linger, acknowledgements)
        run = (self.wall_end or now) - self.wall0 if self.wall0 else 0.0
        print(f'plant: mode {self.mode} periods {self.k} misses {self.misses} late_ticks '
              f'{self.sched.late_ticks} max_lateness_s {self.sched.max_lateness_s:.6f} '
              f'wall_s {wall:.3f} run_s {run:.3f} end_s {wall - run:.3f} '
              f'cpu_s {time.process_time():.3f} pace_waits {self.pace_waits}'
              f' pace_stalled {int(self.pace_stalled)} sched '
              f'{self.sched_report.replace(" ", "_")}{self._executor_figures()}', flush=True)
        for topic, n in sorted(self.counts.items()):
            print(f'published {topic} {n}', flush=True)


def realtime_scheduling(priority: int, cpus: list[int]) -> str:
    """Ask for SCHED_FIFO at ``priority`` and the CPUs ``cpus`` for this thread; what was got.

    Returns e.g. ``'fifo:20 cpus:1'``; a refusal is said in the text (``'normal (SCHED_FIFO
    refused: ...)'``) and is not an error: the run goes on with the normal scheduling.
    """
    import os
    out = []
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            out.append('cpus:' + ','.join(str(c) for c in cpus))
        except (OSError, ValueError) as err:
            out.append(f'cpus any (affinity refused: {err})')
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            out.insert(0, f'fifo:{priority}')
        except (OSError, AttributeError) as err:
            out.insert(0, f'normal (SCHED_FIFO refused: {err})')
    else:
        out.insert(0, 'normal')
    return ' '.join(out)


#: the node as a component (``joint_container plant`` runs it beside others)
COMPONENT = component(PlantNode, 'plant')


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``plant``."""
    return run_many([COMPONENT], argv)


if __name__ == '__main__':
    raise SystemExit(main())
