# The envelope of a real joint's parameter spread around the datasheet (issue 13, "The envelope
# to hold"): joint_sim.spread.draw_plant draws one number per entry, uniform within its bounds
# and reproducible by a seed, and applies it to every field the entry lists (dotted names of
# config/joint_params.yaml).  Each entry has exactly one of
#   scale: [lo, hi]   a factor on the nominal value of each field (0 < lo <= hi)
#   value: [lo, hi]   each field is set to the drawn value (the fields' unit)
#   add:   [lo, hi]   the drawn value is added to each field (the fields' unit)
# A field belongs to one entry at most.  Everything not listed (gear ratio, inductances, link
# bearing friction, the controller's gains and its model values, the sensors' noise) keeps its
# nominal value.  The drawn numbers are reported by entry name, so names of value / add entries
# carry their unit.
envelope:
  link_stiffness:
    scale: [0.90, 1.10]         # a1 +-10 %
    # the whole torque-deflection characteristic scales: the polynomial a1 D + a2 D^3 + a3 D^5,
    # the slope beyond its valid range and the hysteresis gain A (tau_h ~ A / alpha); the
    # deflection scales (valid range, hysteresis alpha) stay
    fields: [mechanics.stiffness_a1_nm_per_rad, mechanics.stiffness_a2_nm_per_rad3,
             mechanics.stiffness_a3_nm_per_rad5, mechanics.stiffness_k3_nm_per_rad,
             mechanics.hysteresis_a_nm_per_rad]
  link_inertia:
    scale: [0.85, 1.15]         # +-15 %
    fields: [mechanics.link_inertia_kgm2]
  motor_inertia:
    scale: [0.90, 1.10]         # +-10 %
    fields: [mechanics.motor_inertia_kgm2]
  motor_coulomb_friction:
    scale: [0.70, 1.50]         # Coulomb and static friction together (static >= Coulomb holds)
    fields: [motor_friction.coulomb_nm, motor_friction.static_nm]
  motor_viscous_friction:
    scale: [0.50, 2.00]
    fields: [motor_friction.sigma2_nms_per_rad]
  joint_damping:
    scale: [0.70, 1.50]         # d of tau_D = d (dtheta_m / N - dq)
    fields: [mechanics.damping_nms_per_rad]
  winding_resistance:
    scale: [1.00, 1.25]         # +0..25 %: a warm winding
    fields: [motor.resistance_ohm]
  torque_constant:
    scale: [0.95, 1.02]         # -5..+2 %: BEMF and torque constant are one k_m
    fields: [motor.bemf_constant_vs_per_rad]
  mass_length:
    scale: [0.80, 1.20]         # m * l_c of the link +-20 %
    fields: [mechanics.gravity_mass_length_kgm]
  bus_voltage_v:
    value: [42.0, 54.0]         # a battery bus, V
    fields: [inverter.bus_voltage_v]
  torque_sensor_offset_nm:
    add: [-0.10, 0.10]          # N m
    fields: [sensors.torque.analog.offset]
