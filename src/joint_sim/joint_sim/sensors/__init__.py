"""Sensor models of the flexible joint (pure numerical core, no ROS).

- :mod:`.encoder` -- incremental A/B/Z encoder and quadrature decoder with line faults.
- :mod:`.analog` -- analog chain (offset, noise, ideal ADC) and the joint torque sensor.
- :mod:`.bank` -- all joint sensors sampled together (:func:`bank_sample`).

All kernels are ``numba.njit(cache=True)`` functions, callable from Python and from other
njit code with identical results; randomness is passed in as pre-drawn standard normals.
"""

from __future__ import annotations

from .analog import (
    AnalogKernelParams, AnalogSensorParams, SensorParameterError, TorqueKernelParams,
    TorqueSensorParams, adc_code, adc_code_to_value, adc_quantize, analog_measure, torque_measure,
    torque_ripple,
)
from .bank import (
    BANK_LINK_ENC, BANK_MOTOR_ENC, BANK_STATE_LEN, ENC_LINK, ENC_MOTOR, M_DQ, M_DTHETA_M, M_I1,
    M_I2, M_I3, M_Q, M_TAU_J, M_THETA_M, M_UDC, MEAS_NAMES, MEAS_UNITS, N_MEAS, N_NOISE, N_TRUE,
    NZ_I1, NZ_I2, NZ_I3, NZ_TAU_J, NZ_UDC, T_I1, T_I2, T_I3, T_Q, T_TAU_J, T_THETA_M, T_UDC,
    TRUE_NAMES, SensorBankKernelParams, SensorBankParams, bank_init, bank_sample, draw_sensor_noise,
    new_bank_state, no_enc_freeze, no_enc_line_force,
)
from .encoder import (
    ENC_COUNT, ENC_ERRORS, ENC_INDEX_FLANKS, ENC_INITIALIZED, ENC_LAST_A, ENC_LAST_B, ENC_LAST_Z,
    ENC_POS, ENC_STATE_LEN, ENC_TRUE_COUNT, ENC_VEL, LINE_A, LINE_B, LINE_NORMAL, LINE_STUCK_HIGH,
    LINE_STUCK_LOW, LINE_Z, QUAD_ILLEGAL, EncoderKernelParams, EncoderParams, encoder_init,
    encoder_lines, encoder_true_count, encoder_update, new_encoder_state, no_line_force, quad_step,
)

__all__ = [
    # analog
    "AnalogKernelParams",
    "AnalogSensorParams",
    "SensorParameterError",
    "TorqueKernelParams",
    "TorqueSensorParams",
    "adc_code",
    "adc_code_to_value",
    "adc_quantize",
    "analog_measure",
    "torque_measure",
    "torque_ripple",
    # encoder
    "ENC_COUNT",
    "ENC_ERRORS",
    "ENC_INDEX_FLANKS",
    "ENC_INITIALIZED",
    "ENC_LAST_A",
    "ENC_LAST_B",
    "ENC_LAST_Z",
    "ENC_POS",
    "ENC_STATE_LEN",
    "ENC_TRUE_COUNT",
    "ENC_VEL",
    "LINE_A",
    "LINE_B",
    "LINE_NORMAL",
    "LINE_STUCK_HIGH",
    "LINE_STUCK_LOW",
    "LINE_Z",
    "QUAD_ILLEGAL",
    "EncoderKernelParams",
    "EncoderParams",
    "encoder_init",
    "encoder_lines",
    "encoder_true_count",
    "encoder_update",
    "new_encoder_state",
    "no_line_force",
    "quad_step",
    # bank
    "BANK_LINK_ENC",
    "BANK_MOTOR_ENC",
    "BANK_STATE_LEN",
    "ENC_LINK",
    "ENC_MOTOR",
    "M_DQ",
    "M_DTHETA_M",
    "M_I1",
    "M_I2",
    "M_I3",
    "M_Q",
    "M_TAU_J",
    "M_THETA_M",
    "M_UDC",
    "MEAS_NAMES",
    "MEAS_UNITS",
    "N_MEAS",
    "N_NOISE",
    "N_TRUE",
    "NZ_I1",
    "NZ_I2",
    "NZ_I3",
    "NZ_TAU_J",
    "NZ_UDC",
    "T_I1",
    "T_I2",
    "T_I3",
    "T_Q",
    "T_TAU_J",
    "T_THETA_M",
    "T_UDC",
    "TRUE_NAMES",
    "SensorBankKernelParams",
    "SensorBankParams",
    "bank_init",
    "bank_sample",
    "draw_sensor_noise",
    "new_bank_state",
    "no_enc_freeze",
    "no_enc_line_force",
]
