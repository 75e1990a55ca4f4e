"""Helpers of the bag tests (loaded by file path from test_writer/test_reader/test_reindex)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagWriter

TS = get_typestore(Stores.ROS2_JAZZY)
TOPICS = {
    itf.TOPIC_LINK_ENCODER: 'sensor_msgs/msg/JointState',
    itf.TOPIC_LINE_CURRENTS: 'geometry_msgs/msg/Vector3Stamped',
    itf.TOPIC_CLOCK: 'rosgraph_msgs/msg/Clock',
    itf.TOPIC_RUN_PARAMETERS: 'std_msgs/msg/String',
}
N = 500
PARAMS = 'joint:\n  ros__parameters:\n    gear_ratio: 100.0\n'


def cdr(topic: str, k: int) -> bytes:
    """Exact CDR (rosbags) of sample ``k`` on ``topic``."""
    t = TS.types['builtin_interfaces/msg/Time'](sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
    header = TS.types['std_msgs/msg/Header'](stamp=t, frame_id='joint')
    typ = TOPICS[topic]
    if typ == 'sensor_msgs/msg/JointState':
        msg = TS.types[typ](header=header, name=['link'], position=np.array([0.001 * k]),
                            velocity=np.array([-0.5 * k]), effort=np.array([], dtype=float))
    elif typ == 'geometry_msgs/msg/Vector3Stamped':
        msg = TS.types[typ](header=header, vector=TS.types['geometry_msgs/msg/Vector3'](
            x=1.0 * k, y=2.0 * k, z=-3.0 * k))
    elif typ == 'rosgraph_msgs/msg/Clock':
        msg = TS.types[typ](clock=t)
    else:
        msg = TS.types[typ](data=PARAMS)
    return bytes(TS.serialize_cdr(msg, typ))


def write_bag(path: Path, **kwargs) -> dict[str, list[bytes]]:
    """Interleaved samples on TOPICS (the String once), log time = k ms; returns the raw data."""
    raws: dict[str, list[bytes]] = {t: [] for t in TOPICS}
    with BagWriter(path, params_yaml=PARAMS, **kwargs) as writer:
        for topic, typ in TOPICS.items():
            writer.add_topic(topic, typ, itf.TOPIC_QOS[topic])
        for k in range(N):
            for topic in TOPICS:
                if topic == itf.TOPIC_RUN_PARAMETERS and k:
                    continue
                raws[topic].append(cdr(topic, k))
                writer.write(topic, k * 1_000_000, raws[topic][-1])
    return raws


def total(raws: dict[str, list[bytes]]) -> int:
    """Number of messages written by :func:`write_bag`."""
    return sum(map(len, raws.values()))


class FakeClock:
    """A monotonic clock (s) that moves only when told to."""

    def __init__(self, now_s: float = 1000.0) -> None:
        self.now_s = now_s

    def __call__(self) -> float:
        return self.now_s

    def advance(self, dt_s: float) -> None:
        self.now_s += dt_s
