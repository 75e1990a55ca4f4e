# The structural ambiguity the isolation widens its verdicts with (joint_fdi.core.isolation):
# per signal set, each component the structure of the joint cannot tell apart from the listed
# ones.  Generated -- do not edit -- by
#   fdi_isolability --config src/joint_fdi/joint_fdi/config/fdi_isolability.yaml
# from the declared diagnosis model (joint_fdi.evaluation.structural_model) with the Linkoping
# Fault Diagnosis Toolbox; test_isolability.py checks it against a fresh analysis.
fdi_isolability:
  signal_sets:
    full:
      ambiguity:
        current_sensor_1: [inverter_motor]
        current_sensor_2: [inverter_motor]
        current_sensor_3: [inverter_motor]
        inverter_motor: [current_sensor_1, current_sensor_2, current_sensor_3]
        mechanics: [inverter_motor]
      groups: [link_encoder, motor_encoder, joint_torque, line_currents, i_q, bus_voltage, switching,
        command]
    prototype:
      ambiguity:
        current_sensor_1: [current_sensor_2, current_sensor_3, inverter_motor, mechanics]
        current_sensor_2: [current_sensor_1, current_sensor_3, inverter_motor, mechanics]
        current_sensor_3: [current_sensor_1, current_sensor_2, inverter_motor, mechanics]
        inverter_motor: [current_sensor_1, current_sensor_2, current_sensor_3, mechanics]
        mechanics: [current_sensor_1, current_sensor_2, current_sensor_3, inverter_motor]
      groups: [link_encoder, motor_encoder, joint_torque, i_q]
