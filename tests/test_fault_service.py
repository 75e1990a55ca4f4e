"""The fault service as a real process: bad requests refused with reasons, the graph injected."""
from __future__ import annotations

import math
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from joint_faults.catalogue import KINDS
from joint_faults.client import _param
from joint_msgs_py import interface as itf

rclpy = pytest.importorskip('rclpy')
from rcl_interfaces.msg import Parameter, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

BIN = Path(sys.executable).parent


def _domain(offset: int) -> int:
    return 150 + (os.getpid() + 40 + offset) % 80


class Client:
    """A private rclpy context calling the fault services."""

    def __init__(self, domain: int) -> None:
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('fault_test_client', context=self.ctx)
        self.exe = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.exe.add_node(self.node)
        self.clients = {}

    def call(self, name, srv, request, timeout=10.0):
        cli = self.clients.get(name)
        if cli is None:
            cli = self.clients[name] = self.node.create_client(srv, name)
            assert cli.wait_for_service(timeout_sec=30.0), f'{name} not available'
        fut = cli.call_async(request)
        self.exe.spin_until_future_complete(fut, timeout_sec=timeout)
        assert fut.done(), f'{name}: no answer'
        return fut.result()

    def inject(self, params):
        return self.call(itf.SERVICE_FAULT_INJECT, SetParameters,
                         SetParameters.Request(parameters=params))

    def listing(self) -> str:
        return self.call(itf.SERVICE_FAULT_LIST, Trigger, Trigger.Request()).message

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture(scope='module')
def manager(tmp_path_factory):
    domain = _domain(0)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    log = (tmp_path_factory.mktemp('fm') / 'fault_manager.log').open('w')
    proc = subprocess.Popen([str(BIN / 'fault_manager')], stdout=log, stderr=subprocess.STDOUT,
                            env=env, start_new_session=True)
    client = Client(domain)
    yield proc, client
    client.close()
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        pytest.fail('fault_manager did not stop on SIGINT')


def _invalid_request(rng: random.Random) -> list:
    """Parameters of a fault request with at least one invalid field."""
    name = rng.choice(list(KINDS))
    kind = KINDS[name]
    fields = {'kind': name, 'target': rng.choice(kind.targets), 'start_s': rng.uniform(1, 9)}
    how = rng.randrange(10)
    if how == 0:
        fields['kind'] = rng.choice(['', 'nope', name + 'x', 'SENSOR_GAIN'])
    elif how == 1:
        fields['target'] = rng.choice(['', 'knee', 's0', 'd'])
    elif how == 2:
        fields['magnitude'] = rng.choice([math.nan, math.inf, -math.inf, 1e30, -1e30])
    elif how == 3:
        fields['start_s'] = rng.choice([-1.0, math.nan, -1e-2])
    elif how == 4:
        fields['duration_s'] = rng.choice([-0.5, 0.0, math.nan, -2.0])
    elif how == 5:
        fields['profile'] = rng.choice(['ramp', 'sine', ''])
    elif how == 6:
        fields[rng.choice(['colour', 'magnitud', 'aux', 'fault2'])] = 1.0
    elif how == 7:
        fields['aux.' + rng.choice(['bitz', 'q', 'seed2'])] = 2
    elif how == 8:
        fields['id'] = rng.choice(['a b', '', 'x' * 70, 'bad/id'])
    else:
        fields['magnitude'] = 'not a number'
    params = [_param(k, v) for k, v in fields.items()]
    if rng.random() < 0.1:      # an unsupported parameter type (a byte array)
        params.append(Parameter(name='magnitude', value=ParameterValue(type=6)))
    rng.shuffle(params)
    return params


def test_thousand_invalid_requests_refused_without_change(manager):
    proc, client = manager
    before = client.listing()
    rng = random.Random(99)
    for i in range(1000):
        params = _invalid_request(rng)
        resp = client.inject(params)
        assert len(resp.results) == len(params), i
        assert not any(r.successful for r in resp.results), (i, params)
        reasons = [r.reason for r in resp.results if not r.reason.startswith('not applied')]
        assert len(reasons) == 1 and reasons[0], (i, [r.reason for r in resp.results])
    assert client.listing() == before
    assert proc.poll() is None


def test_empty_and_yaml_requests(manager):
    _, client = manager
    resp = client.inject([])
    assert len(resp.results) == 1 and not resp.results[0].successful
    resp = client.inject([_param('fault', '{kind: sensor_gain, target: q, magnitude: .nan}')])
    assert not resp.results[0].successful and 'magnitude' in resp.results[0].reason


def test_inject_list_remove_clear(manager):
    _, client = manager
    resp = client.inject([_param('kind', 'sensor_offset'), _param('target', 'q'),
                          _param('magnitude', 0.02), _param('start_s', 5.0),
                          _param('duration_s', 1.0), _param('id', 'svc_offset')])
    assert all(r.successful for r in resp.results), [r.reason for r in resp.results]
    resp = client.inject([_param('fault', '{kind: adc_bit_stuck, target: i1, start_s: 5.0, '
                                          'aux: {bit: 11, level: 1}}')])
    assert resp.results[0].successful, resp.results[0].reason
    # the 12-bit current ADC has no bit 12; an overlapping second offset on q conflicts
    bad = client.inject([_param('kind', 'adc_bit_stuck'), _param('target', 'i2'),
                         _param('aux.bit', 12)])
    assert 'aux.bit' in bad.results[2].reason and '12 bits' in bad.results[2].reason
    bad = client.inject([_param('kind', 'sensor_gain'), _param('target', 'q'),
                         _param('start_s', 5.5)])
    assert 'overlaps' in bad.results[2].reason
    listing = client.listing()
    assert 'svc_offset' in listing and 'adc_bit_stuck_1' in listing
    rm = client.call(itf.SERVICE_FAULT_REMOVE, SetParameters,
                     SetParameters.Request(parameters=[_param('id', 'svc_offset')]))
    assert rm.results[0].successful and 'svc_offset' not in client.listing()
    rm = client.call(itf.SERVICE_FAULT_REMOVE, SetParameters,
                     SetParameters.Request(parameters=[_param('id', 'svc_offset')]))
    assert not rm.results[0].successful and 'no scheduled fault' in rm.results[0].reason
    cl = client.call(itf.SERVICE_FAULT_CLEAR, Trigger, Trigger.Request())
    assert cl.success and 'adc_bit_stuck_1' not in client.listing()


def test_graph_injection_through_the_service_lands_in_the_bag(tmp_path):
    # the start lies far enough into the run for the client's discovery: the lock-step graph
    # runs at about 2.5x, and a start in the past is refused
    DURATION_S, START_S = 8.0, 6.0
    from joint_bringup.launcher import run_graph
    from joint_sim.bagdata import faults_from_bag, result_from_bag
    domain = _domain(1)
    bag = tmp_path / 'run'
    box = {}
    worker = threading.Thread(target=lambda: box.setdefault('summary', run_graph(
        DURATION_S, 'lockstep', bag=bag, domain_id=domain)))
    worker.start()
    client = Client(domain)
    try:
        resp = client.inject([_param('kind', 'sensor_offset'), _param('target', 'q'),
                              _param('magnitude', 0.05), _param('start_s', START_S),
                              _param('id', 'live_offset')])
        assert all(r.successful for r in resp.results), [r.reason for r in resp.results]
    finally:
        client.close()
        worker.join(timeout=300)
    summary = box['summary']
    assert summary.lost == {} and all(c == 0 for c in summary.exit_codes.values())
    truth = faults_from_bag(bag)[-1][1]
    assert truth.ids() == ['live_offset'] and truth.faults[0].start_s == START_S
    res = result_from_bag(bag)
    err = res.measured['q'] - res.true['q']
    k = int(START_S * 1000)
    assert np.max(np.abs(err[:k])) < 1e-3
    np.testing.assert_allclose(err[k:], 0.05, atol=1e-3)
