"""``faults``: a command-line client of the fault service (what ``ros2 service call`` does).

Examples::

    faults inject kind=sensor_offset target=q magnitude=0.02 start_in_s=0.5 duration_s=1.0
    faults inject kind=adc_bit_stuck target=i1 aux.bit=10 aux.level=1
    faults load scenario.yaml [--replace]
    faults list | faults remove sensor_offset_1 | faults clear

Values are parsed as YAML scalars (numbers, true/false, strings).  Exit code 0 when the service
accepted the request, 1 when it refused it (the reasons are printed), 2 on usage errors or when
no fault service answers within ``--timeout`` seconds.
"""
from __future__ import annotations

import argparse
import sys

import yaml

from joint_msgs_py import interface as itf


def _param(name: str, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    v = ParameterValue()
    if isinstance(value, bool):
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    else:
        v.type, v.string_value = ParameterType.PARAMETER_STRING, str(value)
    return Parameter(name=name, value=v)


def fields_to_parameters(items: list[str]) -> list:
    """``['kind=sensor_offset', 'magnitude=0.02']`` -> rcl_interfaces Parameters."""
    out = []
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name:
            raise ValueError(f'expected field=value, got {item!r}')
        value = yaml.safe_load(text) if text else ''
        out.append(_param(name, value))
    return out


def call(service: str, srv_type, request, timeout_s: float):
    """Call a service once (a private node); returns the response or None on timeout."""
    import rclpy
    rclpy.init()
    try:
        node = rclpy.create_node('faults_client')
        cli = node.create_client(srv_type, service)
        if not cli.wait_for_service(timeout_sec=timeout_s):
            return None
        fut = cli.call_async(request)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout_s)
        return fut.result()
    finally:
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``faults``."""
    ap = argparse.ArgumentParser(prog='faults', description=__doc__.splitlines()[0])
    ap.add_argument('--timeout', type=float, default=10.0, help='seconds to wait (default 10)')
    sub = ap.add_subparsers(dest='cmd', required=True)
    p_inj = sub.add_parser('inject', help='inject one fault: field=value ...')
    p_inj.add_argument('fields', nargs='+')
    p_load = sub.add_parser('load', help='load a scenario file')
    p_load.add_argument('path')
    p_load.add_argument('--replace', action='store_true')
    p_rm = sub.add_parser('remove', help='remove a fault by id')
    p_rm.add_argument('id')
    sub.add_parser('list', help='print the schedule (YAML)')
    sub.add_parser('clear', help='remove every fault')
    args = ap.parse_args(argv)
    from rcl_interfaces.srv import SetParameters
    from std_srvs.srv import Trigger
    if args.cmd in ('list', 'clear'):
        service = itf.SERVICE_FAULT_LIST if args.cmd == 'list' else itf.SERVICE_FAULT_CLEAR
        resp = call(service, Trigger, Trigger.Request(), args.timeout)
        if resp is None:
            print(f'faults: no answer from {service}', file=sys.stderr)
            return 2
        print(resp.message)
        return 0 if resp.success else 1
    try:
        if args.cmd == 'inject':
            service, params = itf.SERVICE_FAULT_INJECT, fields_to_parameters(args.fields)
        elif args.cmd == 'load':
            service = itf.SERVICE_FAULT_LOAD
            params = [_param('path', args.path), _param('replace', bool(args.replace))]
        else:
            service, params = itf.SERVICE_FAULT_REMOVE, [_param('id', args.id)]
    except (ValueError, yaml.YAMLError) as err:
        print(f'faults: {err}', file=sys.stderr)
        return 2
    resp = call(service, SetParameters, SetParameters.Request(parameters=params), args.timeout)
    if resp is None:
        print(f'faults: no answer from {service}', file=sys.stderr)
        return 2
    ok = all(r.successful for r in resp.results)
    for p, r in zip(params, resp.results):
        print(f'{p.name}: {"ok" if r.successful else "REFUSED"} {r.reason}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
