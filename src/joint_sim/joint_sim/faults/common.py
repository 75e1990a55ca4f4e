"""What the fault layers share: the measured slots of each target and topic, seeded noise."""
from __future__ import annotations

import zlib

import numpy as np

from joint_faults.catalogue import KINDS, FaultSpec
from joint_sim.sensors import M_DQ, M_DTHETA_M, M_I1, M_I2, M_I3, M_Q, M_TAU_J, M_THETA_M, M_UDC

#: measured slots of each sensor target: (value slot, velocity slot or None)
SENSOR_SLOTS = {'q': (M_Q, M_DQ), 'theta_m': (M_THETA_M, M_DTHETA_M), 'tau_j': (M_TAU_J, None),
                'i1': (M_I1, None), 'i2': (M_I2, None), 'i3': (M_I3, None),
                'u_dc': (M_UDC, None)}
#: measured slots carried by each sensor topic (short names of joint_msgs_py.interface)
TOPIC_SLOTS = {'motor_encoder': (M_THETA_M, M_DTHETA_M), 'link_encoder': (M_Q, M_DQ),
               'joint_torque': (M_TAU_J,), 'line_currents': (M_I1, M_I2, M_I3),
               'bus_voltage': (M_UDC,)}
PHASE_BREAK_R_FACTOR = 1e9


def seeded_rng(spec: FaultSpec, salt: int = 0) -> np.random.Generator:
    """Return the generator of the fault ``spec`` (seeded by its seed, id and ``salt``)."""
    return np.random.default_rng([spec.seed, int(spec.aux_value('seed')) if 'seed' in
                                  KINDS[spec.kind].aux else 0, zlib.crc32(spec.id.encode()),
                                  salt])


