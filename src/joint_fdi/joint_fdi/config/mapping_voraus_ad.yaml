# Column mapping for the voraus-AD robot logs (github.com/vorausrobotik/voraus-ad-dataset, the
# 100 Hz CSV export: one row per sample, six joints side by side).  One joint at a time: the
# {joint} placeholder in the column names is replaced by the joint number given with --joint.
#
#   replay voraus_sample755_normal.csv --mapping mapping_voraus_ad.yaml --joint 3
#
# The prototype inputs (thesis chapter 6): q, theta_m, tau_J and the drive's i_q.
# - the log's motor angle is already divided by the gear ratio (link side): with
#   motor_angle_side: link it is multiplied by the FDI parameters' model.gear_ratio, so the FDI
#   sees the motor side (a model commissioned on these logs at the link side has gear_ratio 1:
#   then it is the identity);
# - each joint has two torque sensors: tau_j is their mean (NaN in a row if either is NaN);
# - the logged velocities are kept with the recording (Recording.extra['velocity']); the FDI
#   does not use them as inputs, and the model identifications check them against the
#   positions' derivatives (they agree: gain 0.98-1.02, shift 1-5 ms) without using them
#   (velocity_use: check, the default; with velocity_use: identification, sample 12's added
#   joint-1 friction no longer shows in the identified F_cl).
# The sample period (about 10.07 ms, not exactly 10 ms) is estimated from the whole time column;
# the FDI then runs on the log's own grid with its processing derived for that rate.
#
# Keys: see mapping_csv_example.yaml.
fdi_mapping:
  description: voraus-AD 6-axis robot (100 Hz), joint {joint}; link-side motor angle
  time_column: time
  time_unit: s
  motor_angle_side: link
  inputs:
    q: {column: 'joint_position_{joint}', unit: rad}
    theta_m: {column: 'motor_position_{joint}', unit: rad}
    tau_j:
      column: ['torque_sensor_a_{joint}', 'torque_sensor_b_{joint}']
      reduce: mean
      unit: N m
    i_q: {column: 'motor_iq_{joint}', unit: A}
    dq: {column: 'joint_velocity_{joint}', unit: rad/s}
    dtheta_m: {column: 'motor_velocity_{joint}', unit: rad/s}
