"""Fault-injection service node: inject, list, remove and clear faults while the graph runs.

Services (common_interfaces types only, names in ``joint_msgs_py.interface``):

- ``/joint/faults/inject`` (rcl_interfaces/srv/SetParameters): one fault per request, its fields
  as parameters (``kind``, ``target``, ``magnitude``, ``start_s``, ``duration_s``, ``profile``,
  ``rate``, ``on_s``, ``off_s``, ``jitter``, ``seed``, ``id``, ``aux.<name>``), or the whole
  fault as YAML in one string parameter ``fault``.  One result per parameter: the field at fault
  carries the reason, the others "not applied: ..."; nothing changes unless all are valid.
- ``/joint/faults/load`` (SetParameters): ``path`` (a scenario file) or ``yaml`` (its text),
  ``replace`` (bool, default false: add to the schedule).
- ``/joint/faults/remove`` (SetParameters): ``id``.
- ``/joint/faults/clear`` and ``/joint/faults/list`` (std_srvs/srv/Trigger): ``list`` returns the
  schedule as YAML in ``message``.

The schedule is published latched on ``/joint/faults/active`` after every change (depth 1: the
schedule now, which the plant and sensor nodes apply) and on ``/joint/faults/active/history``
(every revision; the recorder stores it: the bag's ground truth).  Times are plant (sim)
time -- the newest /clock message, read only when a request comes (no per-period callback):
``start_s`` defaults to now; a start in the past is refused, so a run stays reproducible;
``start_in_s`` instead gives the start from now (what a call typed into a running graph wants).
"""
from __future__ import annotations

import math
import sys

from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger
import yaml

from joint_faults.catalogue import (
    DEFAULT_LIMITS, FIELDS, FaultError, check_limits, limits_from_params, make_spec,
)
from joint_faults.schedule import Schedule
from joint_msgs_py import interface as itf
from joint_msgs_py.node_tools import (
    Component, ReadyAnnouncer, declare_observers, run_many, state_publishers,
)

#: a start this far before "now" is still taken as "now" (one control period of slack)
PAST_TOLERANCE_S = 1e-3
#: a request's start relative to the plant's now [s] (instead of ``start_s``)
START_IN = 'start_in_s'


def parameter_value(p) -> object:
    """Python value of an rcl_interfaces/msg/Parameter (FaultError for unset/array types)."""
    v, t = p.value, p.value.type
    if t == ParameterType.PARAMETER_BOOL:
        return v.bool_value
    if t == ParameterType.PARAMETER_INTEGER:
        return v.integer_value
    if t == ParameterType.PARAMETER_DOUBLE:
        return v.double_value
    if t == ParameterType.PARAMETER_STRING:
        return v.string_value
    raise FaultError(p.name or '(unnamed)', f'unsupported parameter type {t} (use bool, '
                     'integer, double or string)')


def _fault_yaml(value: object) -> dict:
    """The fault fields of the string parameter ``fault`` (YAML); FaultError if it is none."""
    if not isinstance(value, str):
        raise FaultError('fault', 'must be a string with the fault as YAML')
    try:
        d = yaml.safe_load(value)
    except yaml.YAMLError as err:
        raise FaultError('fault', f'not valid YAML: {err}') from None
    if not isinstance(d, dict):
        raise FaultError('fault', 'must be a YAML mapping of fault fields')
    return d


class FaultManager(Node):
    """Owns the fault schedule of the running graph."""

    def __init__(self, *, context: Context | None = None, node_name: str = itf.NODE_FAULTS,
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides)
        scenario = self.declare_parameter('scenario_file', '', ParameterDescriptor(
            description='fault scenario YAML loaded at start ("" = none; later ones: the load '
                        'service)', read_only=True)).value
        self.limits = DEFAULT_LIMITS
        self.schedule = Schedule()
        if scenario:
            try:
                self.schedule = Schedule.load(scenario)
                for spec in self.schedule.faults:
                    check_limits(spec, self.limits)
            except FaultError as err:
                raise FaultError('scenario_file', f'{scenario}: {err}') from None
        # the schedule now (latched, depth 1) and every revision (its history topic)
        self.pub, self.pub_history = state_publishers(self, String, itf.TOPIC_FAULTS)
        # /clock on a node no executor spins: depth 1, read only when a request needs "now";
        # deaf to the process's --ros-args, so that a launch's name= (-r __node:=...) does not
        # rename it to this node's name too (two nodes of one name in `ros2 node list`)
        self._taps = Node(f'{self.get_name()}_clock', context=self.context,
                          start_parameter_services=False, enable_rosout=False,
                          use_global_arguments=False)
        self._clock_sub = self._taps.create_subscription(
            Clock, itf.TOPIC_CLOCK, lambda _: None, QoSProfile(
                depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE))
        self._now_ns = 0
        self.create_subscription(String, itf.TOPIC_RUN_PARAMETERS, self._on_params,
                                 itf.QOS_LATCHED)
        self.create_service(SetParameters, itf.SERVICE_FAULT_INJECT, self._inject)
        self.create_service(SetParameters, itf.SERVICE_FAULT_LOAD, self._load)
        self.create_service(SetParameters, itf.SERVICE_FAULT_REMOVE, self._remove)
        self.create_service(Trigger, itf.SERVICE_FAULT_CLEAR, self._clear)
        self.create_service(Trigger, itf.SERVICE_FAULT_LIST, self._list)
        self.requests = 0
        self.refused = 0
        self.published = 0
        self._publish()
        # ready once the plant and the sensors (and the observers) get the schedule
        self.ready = ReadyAnnouncer(self, [(self.pub, 2), (self.pub_history, 0)],
                                    declare_observers(self))

    # ------------------------------------------------------------------ helpers
    def now_s(self) -> float:
        """Plant time: the newest /clock message (taken on demand: no callback per period)."""
        with self._clock_sub.handle:
            while True:
                taken = self._clock_sub.handle.take_message(Clock, False)
                if taken is None:
                    break
                c = taken[0].clock
                self._now_ns = c.sec * itf.NS_PER_S + c.nanosec
        return self._now_ns * 1e-9

    def _publish(self) -> None:
        msg = String(data=self.schedule.to_yaml())
        self.pub_history.publish(msg)
        self.pub.publish(msg)
        self.published += 1

    def _on_params(self, msg: String) -> None:
        try:
            d = yaml.safe_load(msg.data)['/**']['ros__parameters']
            self.limits = limits_from_params(d)
        except (FaultError, KeyError, TypeError, yaml.YAMLError) as err:
            self.get_logger().warning(f'run parameters not understood ({err}); using the '
                                      'reference joint limits')

    def _validated(self, fields: dict):
        """FaultSpec from request fields, checked against the schedule (raises FaultError).

        ``start_in_s`` (a request's own field, not a scenario's): the start that many seconds
        of plant time from now, so that a call typed into a running graph never lies in the
        past.
        """
        now = self.now_s()
        if START_IN in fields:
            fields = dict(fields)
            delay = fields.pop(START_IN)
            if 'start_s' in fields:
                raise FaultError(START_IN, 'give start_s (plant time) or start_in_s (from now), '
                                 'not both')
            if isinstance(delay, bool) or not isinstance(delay, (int, float)) or \
                    not (math.isfinite(delay) and delay >= 0.0):
                raise FaultError(START_IN, f'must be a number of seconds >= 0, got {delay!r}')
            fields['start_s'] = now + float(delay)
        start = fields.get('start_s')
        if start is not None and isinstance(start, (int, float)) and not isinstance(
                start, bool) and math.isfinite(start) and start < now - PAST_TOLERANCE_S:
            raise FaultError('start_s', f'{start:g} s lies in the past (plant time is '
                             f'{now:.3f} s); omit it to start now')
        kind = fields.get('kind') if isinstance(fields.get('kind'), str) else 'fault'
        spec = make_spec(fields, default_id=self.schedule.next_id(kind), now_s=now)
        check_limits(spec, self.limits)
        return spec, self.schedule.add(spec)

    # ------------------------------------------------------------------ services
    @staticmethod
    def _request_fields(params: list, origin: dict) -> dict:
        """The fault fields of an inject request (FaultError naming the bad parameter).

        ``origin`` gets, per field, the index of the parameter that gave it.
        """
        fields: dict = {}
        if not params:
            raise FaultError('parameters', 'empty request: give the fault fields '
                             f'({", ".join(FIELDS)}) or one string parameter "fault"')
        for i, p in enumerate(params):
            name = p.name
            value = parameter_value(p)
            if name == 'fault':
                if len(params) != 1:
                    raise FaultError('fault', 'give either "fault" alone or the fields')
                d = _fault_yaml(value)
                fields.update(d)
                origin.update({k: i for k in d})
                continue
            if name.startswith('aux.'):
                fields.setdefault('aux', {})[name[4:]] = value
            elif (name in FIELDS and name != 'aux') or name == START_IN:
                if name in fields:
                    raise FaultError(name, 'given twice')
                fields[name] = value
            else:
                raise FaultError(name or '(unnamed)', f'unknown field (known: '
                                 f'{", ".join(FIELDS)}, {START_IN}, aux.<name>, or "fault")')
            origin[name] = i
        return fields

    def _inject(self, request, response):
        self.requests += 1
        params = list(request.parameters)
        results = [SetParametersResult(successful=True, reason='') for _ in params]
        origin: dict = {}           # field -> index of the parameter that gave it
        try:
            spec, sched = self._validated(self._request_fields(params, origin))
        except FaultError as err:
            self.refused += 1
            bad = self._index_of(err.field, origin, params)
            for i, r in enumerate(results):
                r.successful = False
                r.reason = (str(err) if i == bad else f'not applied: {err.field} is invalid')
            if not results:
                results = [SetParametersResult(successful=False, reason=str(err))]
            response.results = results
            return response
        self.schedule = sched
        self._publish()
        for i, r in enumerate(results):
            r.reason = f'injected {spec.id}' if i == 0 else 'ok'
        self.get_logger().info(f'injected {spec.id}: {spec.to_dict()}')
        response.results = results
        return response

    @staticmethod
    def _index_of(field_name: str, origin: dict, params: list) -> int:
        base = field_name.split('[')[0]
        for key in (field_name, base, field_name.split('.')[0]):
            if key in origin:
                return origin[key]
        for i, p in enumerate(params):
            if p.name == field_name:
                return i
        return 0

    def _load(self, request, response):
        self.requests += 1
        try:
            args = {p.name: parameter_value(p) for p in request.parameters}
            unknown = sorted(set(args) - {'path', 'yaml', 'replace'})
            if unknown:
                raise FaultError(unknown[0], 'unknown field (known: path, yaml, replace)')
            if ('path' in args) == ('yaml' in args):
                raise FaultError('path', 'give exactly one of path or yaml')
            replace = args.get('replace', False)
            if not isinstance(replace, bool):
                raise FaultError('replace', 'must be a bool')
            base = Schedule((), self.schedule.revision) if replace else self.schedule
            if 'path' in args:
                sched = Schedule.load(str(args['path']), base)
            else:
                sched = Schedule.from_yaml(str(args['yaml']), base)
            now = self.now_s()
            for spec in sched.faults:
                if spec not in base.faults:
                    check_limits(spec, self.limits)
                    if spec.start_s < now - PAST_TOLERANCE_S:
                        raise FaultError(f'{spec.id}.start_s', f'{spec.start_s:g} s lies in '
                                         f'the past (plant time {now:.3f} s)')
        except FaultError as err:
            self.refused += 1
            response.results = [SetParametersResult(successful=False, reason=str(err))
                                for _ in request.parameters or [None]]
            return response
        self.schedule = Schedule(sched.faults, base.revision + 1)
        self._publish()
        response.results = [SetParametersResult(
            successful=True, reason=f'{len(self.schedule.faults)} fault(s) scheduled')
            for _ in request.parameters]
        return response

    def _remove(self, request, response):
        self.requests += 1
        try:
            args = {p.name: parameter_value(p) for p in request.parameters}
            if set(args) != {'id'}:
                raise FaultError('id', 'give exactly one parameter: id')
            sched = self.schedule.remove(str(args['id']))
        except FaultError as err:
            self.refused += 1
            response.results = [SetParametersResult(successful=False, reason=str(err))
                                for _ in request.parameters or [None]]
            return response
        self.schedule = sched
        self._publish()
        response.results = [SetParametersResult(successful=True, reason='removed')]
        return response

    def _clear(self, request, response):
        self.requests += 1
        n = len(self.schedule.faults)
        self.schedule = self.schedule.cleared()
        self._publish()
        response.success = True
        response.message = f'cleared {n} fault(s)'
        return response

    def _list(self, request, response):
        self.requests += 1
        response.success = True
        response.message = self.schedule.to_yaml()
        return response

    def destroy_node(self) -> None:
        """Destroy the /clock tap node with this one."""
        self._taps.destroy_node()
        super().destroy_node()

    def close(self) -> None:
        """Print the figures and the published count (read by the launcher)."""
        print(f'fault_manager: {self.requests} requests, {self.refused} refused, '
              f'{len(self.schedule.faults)} fault(s) scheduled', flush=True)
        for topic in (itf.TOPIC_FAULTS, itf.TOPIC_FAULTS_HISTORY):
            print(f'published {topic} {self.published}', flush=True)


#: the node as a component (``joint_container fault_manager`` runs it beside others)
COMPONENT = Component(FaultManager, 'fault_manager', (FaultError,))


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``fault_manager``."""
    return run_many([COMPONENT], argv)


if __name__ == '__main__':
    sys.exit(main())
