# Topic mapping for a foreign rosbag2 bag: the prototype (thesis chapter 6) records one
# sensor_msgs/JointState on /joint_states with joints [link, motor] (positions in degrees,
# effort[0] the joint torque in N m) and the DSP's q-axis current on /dsp/currents.
#
#   replay <bag> --mapping mapping_prototype_joint_states.yaml
#
# fdi_mapping:
#   description  free text
#   stamp        default stamp source of every input: header (msg.header.stamp) or log_time
#                (the bag's receive time; for messages without a header, e.g. std_msgs/Float64)
#   inputs       FDI input name (q, theta_m, tau_j, i1, i2, i3, i_q, u_dc, duty_a, duty_b,
#                duty_c, tau_m_des) -> entry:
#     topic      absolute topic name in the bag
#     field      field path: attribute names joined by '.', each optionally indexed by [i] or
#                by [name=<n>] (index of <n> in the message's `name` list, for JointState):
#                position[1], vector.x, data, position[name=motor]; or a list of field paths
#                of the same topic (redundant sensors), reduced by
#     reduce     mean (the default for a list; NaN if any is NaN)
#     unit       the field's unit, converted to SI: rad, mrad, urad, deg, rev; N m, mN m,
#                kN m; A, mA, uA; V, mV, kV; duties - or %
#     scale      SI value = scale * unit factor * raw + offset (deg -> rad: unit: deg, or
#                scale: 0.017453292519943295)
#     offset     (SI units)
#     stamp      header or log_time, overrides the default
#   motor_angle_side  motor (default) or link: a theta_m logged at the link side is multiplied
#                by the FDI parameters' model.gear_ratio (the FDI sees the motor side)
# All inputs of one signal group (i1/i2/i3; duty_a/duty_b/duty_c) must come from one topic with
# one stamp source: a group is one message stream.  Inputs not listed are not available; the
# availability report says which residuals cannot run without them.  A {joint} placeholder in
# topics or fields (position[name=joint{joint}]) is replaced by --joint K.  The sample period is
# estimated from the stamps of the fullest stream over the whole bag (clock offset and jitter
# are the logger's); every stream is put on that grid.
fdi_mapping:
  description: prototype joint (chapter 6) -- q, theta_m, tau_J and the DSP's i_q
  stamp: header
  inputs:
    q:
      topic: /joint_states
      field: position[name=link]
      scale: 0.017453292519943295     # deg -> rad
    theta_m:
      topic: /joint_states
      field: position[name=motor]
      scale: 0.017453292519943295     # deg -> rad
    tau_j:
      topic: /joint_states
      field: effort[0]                # N m
    i_q:
      topic: /dsp/currents
      field: vector.z                 # geometry_msgs/Vector3Stamped: z = q-axis current
      scale: 0.001                    # mA -> A
