"""bagdata: a recorded run read back through joint_msgs_py.bag gives the run's arrays."""
from __future__ import annotations

from pathlib import Path
import shutil

import numpy as np
from numpy.testing import assert_array_equal
import pytest
from rclpy.serialization import serialize_message
import yaml

from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagWriter, mcap_file
from joint_sim.bagdata import BagDataError, faults_from_bag, result_from_bag
from joint_sim.controller import COMMAND_NAMES
from joint_sim.params import load_params, to_dict
from joint_sim.plant.core import PERIOD_NAMES, TRUE_NAMES
from joint_sim.sensors import MEAS_NAMES
from joint_sim.simulate import simulate

DURATION_S = 0.2
DROPPED = 17                    # a sample whose bus voltage message is missing


def write_run_bag(path: Path, res) -> Path:
    """The graph's topics of a simulation, as its nodes publish them (one bus message lost)."""
    me, per, cmd, true = res.measured, res.period, res.command, res.true
    topics = [itf.TOPIC_TRUE_SIGNALS, itf.TOPIC_LINK_ENCODER, itf.TOPIC_MOTOR_ENCODER,
              itf.TOPIC_JOINT_TORQUE, itf.TOPIC_LINE_CURRENTS, itf.TOPIC_BUS_VOLTAGE,
              itf.TOPIC_DRIVE_STATE, itf.TOPIC_COMMAND, itf.TOPIC_RUN_PARAMETERS]
    with BagWriter(path) as w:
        for topic in topics:
            w.add_topic(topic, itf.TOPIC_TYPES[topic], itf.TOPIC_QOS[topic])
        text = yaml.safe_dump({'/**': {'ros__parameters': to_dict(res.params)}}, sort_keys=False)
        w.write(itf.TOPIC_RUN_PARAMETERS, 0, serialize_message(itf.parameters_msg(text)))
        for k, t_ns in enumerate(np.round(np.asarray(res.t) * 1e9).astype(np.int64).tolist()):
            msgs = {itf.TOPIC_TRUE_SIGNALS: itf.named_vector_msg(
                t_ns, TRUE_NAMES, [true[n][k] for n in TRUE_NAMES])}
            msgs.update(itf.sensor_msgs_of(t_ns, *[me[n][k] for n in (
                'q', 'dq', 'theta_m', 'dtheta_m', 'tau_j', 'i1', 'i2', 'i3', 'u_dc')]))
            msgs[itf.TOPIC_DRIVE_STATE] = itf.set_duty_trace(itf.named_vector_msg(
                t_ns, PERIOD_NAMES, [per[n][k] for n in PERIOD_NAMES]), res.duty_trace[k])
            msgs[itf.TOPIC_COMMAND] = itf.command_msg(t_ns, *[cmd[n][k] for n in COMMAND_NAMES])
            if k == DROPPED:
                del msgs[itf.TOPIC_BUS_VOLTAGE]
            for topic, msg in msgs.items():
                w.write(topic, t_ns, serialize_message(msg))
    return path


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    res = simulate(load_params(), DURATION_S)
    return res, write_run_bag(tmp_path_factory.mktemp('bagdata') / 'run', res)


def test_a_recorded_run_gives_back_the_simulation_arrays(run) -> None:
    res, bag = run
    got = result_from_bag(bag)
    assert_array_equal(got.t, res.t)
    assert got.params == res.params
    for name in TRUE_NAMES:
        assert_array_equal(got.true[name], res.true[name], err_msg=name)
    for name in COMMAND_NAMES:
        assert_array_equal(got.command[name], res.command[name], err_msg=name)
    for name in PERIOD_NAMES:
        assert_array_equal(got.period[name], res.period[name], err_msg=name)
    assert_array_equal(got.duty_trace, res.duty_trace)
    for name in MEAS_NAMES:
        want = np.array(res.measured[name], dtype=float)
        if name == 'u_dc':
            want[DROPPED] = np.nan                   # the lost message: NaN, not a neighbour
        assert_array_equal(got.measured[name], want, err_msg=name)
    assert got.units['q'] == res.units['q'] and got.units['tau_m_des'] == res.units['tau_m_des']
    assert faults_from_bag(bag) == []               # recorded without a fault schedule


def test_bad_bags_raise_bag_data_errors(run, tmp_path) -> None:
    _res, bag = run
    with pytest.raises(BagDataError, match='nope: no such bag'):
        result_from_bag(tmp_path / 'nope')
    cut = tmp_path / 'cut'
    shutil.copytree(bag, cut)
    data = mcap_file(cut).read_bytes()
    mcap_file(cut).write_bytes(data[:len(data) // 2])
    with pytest.raises(BagDataError, match='truncated MCAP.*bag_reindex'):
        result_from_bag(cut)
    with pytest.raises(BagDataError, match='truncated MCAP'):
        faults_from_bag(cut)
    bare = tmp_path / 'bare'
    with BagWriter(bare) as w:
        w.add_topic(itf.TOPIC_CLOCK, itf.TOPIC_TYPES[itf.TOPIC_CLOCK])
    with pytest.raises(BagDataError, match='no /joint/run/parameters message'):
        result_from_bag(bare)
