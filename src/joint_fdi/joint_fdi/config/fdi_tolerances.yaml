# FDI model tolerances (joint_fdi.core.tolerances): how far a real joint may lie from the FDI's
# model (config/fdi_params.yaml) without that being a fault.  Each entry moves model fields
# (`fields`, relative: value x (1 + lo) .. x (1 + hi); absolute: between two values in the
# field's unit) or adds an offset to one FDI input (`input`, in its unit; `hysteresis`: an
# offset that turns between its bounds as the deflection reverses); `friction` scales the
# friction the friction observers estimate.  The FDI runs one copy
# of its kernel per bound next to the nominal one and widens each residual's threshold, per
# sample, by the sum over the entries of the largest deviation the bounds give (adaptive
# thresholds, Emami-Naeini et al. 1988).  fdi_calibrate embeds the tolerances it used into the
# thresholds file (its change tests are calibrated on the residuals beyond these terms).
# The spread is a real joint's (issue 13).  Entries marked `drifts: true` move while a joint
# works (temperature, wear, a battery): fdi_commission keeps them around the joint's
# commissioned model (ModelTolerances.after_commissioning); the others it identifies, and its
# cross-validated thresholds cover what the identification leaves uncertain.
fdi_tolerances:
  source: declared (issue 13 envelope)
  parameters:
    stiffness:
      fields: [stiffness_nm_per_rad]
      relative: [-0.10, 0.10]
      doc: link stiffness a1 (the nonlinear terms kept)
    link_inertia:
      fields: [link_inertia_kgm2]
      relative: [-0.15, 0.15]
    motor_inertia:
      fields: [motor_inertia_kgm2]
      relative: [-0.10, 0.10]
    damping:
      fields: [damping_nms_per_rad]
      relative: [-0.30, 0.50]
      doc: x0.7 .. x1.5
    winding_resistance:
      fields: [resistance_ohm]
      drifts: true
      relative: [0.0, 0.25]
      doc: a warm winding (copper +0.39 %/K, up to about +65 K)
    magnet_constant:
      fields: [torque_constant_nm_per_a, bemf_constant_vs_per_rad]
      drifts: true
      relative: [-0.05, 0.02]
      doc: one magnet flux for both constants (a warm magnet loses some)
    gravity:
      fields: [gravity_mass_length_kgm]
      relative: [-0.20, 0.20]
      doc: m l_c (payload, cabling)
    bus_voltage:
      fields: [bus_voltage_v]
      drifts: true
      absolute: [42.0, 54.0]
      doc: a 48 V battery bus between empty and full (V)
    torque_sensor_offset:
      input: tau_j
      drifts: true
      offset: [-0.1, 0.1]
      doc: joint-torque sensor zero (N m)
    lost_motion:
      input: q
      hysteresis: [-1.5e-4, 1.5e-4]
      relaxation_rad: 2.5e-4
      doc: >-
        the FDI's spring has no hysteresis or backlash: at a given torque and motor angle the
        link angle lies within this band (rad), on the side the deflection last moved to,
        turning over relaxation_rad of deflection (the reference joint: hysteresis torque
        A/alpha = 4.5 N m over K = 30200 N m/rad, 1/alpha = 2.5e-4 rad)
    link_friction:
      fields: [link_coulomb_friction_nm, link_viscous_friction_nms_per_rad]
      drifts: true
      relative: [-0.30, 0.50]
      doc: >-
        link bearing friction x0.7 .. x1.5 around the model's (a bearing warms up, its grease
        ages)
    motor_friction:
      drifts: true
      friction: [-0.30, 0.50]
      level_nm: 0.09
      doc: >-
        motor Coulomb/static friction x0.7 .. x1.5 around the level the friction observer
        finds on the reference joint (0.09 N m at the motor while it moves); no model field:
        the friction observers estimate the friction, the tolerance widens the parity
        equations by their observers' response to a change of that level
