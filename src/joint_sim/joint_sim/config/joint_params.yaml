# Reference parameter set of the simulated joint (ROS 2 parameter-file layout).
# Source: shared/reference/joint-parameters.md (shoulder-pitch joint, LWR 4+ class, N = 160).
# Units are SI and stated in each name; values marked "picked" are engineering choices.
/**:
  ros__parameters:
    motor:
      resistance_ohm: 0.1935            # 1.5 x terminal resistance 129 mOhm
      inductance_h: 0.000566            # L (picked so that L - M = 0.594 mH = 1.5 x 396 uH)
      mutual_inductance_h: -0.000028    # M_ind = -0.05 L (picked)
      bemf_constant_vs_per_rad: 0.1437  # k_m: coil EMF peak per rad/s; tau = 1.5 k_m I_coil_peak
      pole_pairs: 10
      bemf_table_csv: ''                # '' = sinusoid, no 3rd harmonic
      cogging_amplitude_nm: 0.015
      cogging_periods_per_rev: 120
      cogging_table_csv: ''
    inverter:
      bus_voltage_v: 48.0
      diode_forward_voltage_v: 0.8      # picked (MOSFET body diode)
    motor_friction:                     # LuGre, motor side
      coulomb_nm: 0.077
      static_nm: 0.10
      stribeck_velocity_rad_s: 1.6
      sigma0_nm_per_rad: 100.0
      sigma1_nms_per_rad: 0.28
      sigma2_nms_per_rad: 0.0004
    link_friction:                      # LuGre, link bearing (picked)
      coulomb_nm: 1.0
      static_nm: 1.3
      stribeck_velocity_rad_s: 0.01
      sigma0_nm_per_rad: 130000.0
      sigma1_nms_per_rad: 1000.0
      sigma2_nms_per_rad: 0.0
    mechanics:
      gear_ratio: 160.0
      motor_inertia_kgm2: 0.000194
      link_inertia_kgm2: 2.07
      damping_nms_per_rad: 20.0
      stiffness_a1_nm_per_rad: 30200.0
      stiffness_a2_nm_per_rad3: 1.40e+10
      stiffness_a3_nm_per_rad5: -3.02e+15
      stiffness_valid_deflection_rad: 0.00134
      stiffness_k3_nm_per_rad: 57000.0
      hysteresis_alpha_per_rad: 4000.0
      hysteresis_a_nm_per_rad: 18000.0
      gravity_mass_length_kgm: 3.53
      gravity_m_s2: 9.81
      gravity_angle_offset_rad: 0.0     # tau_g = m g l sin(q): link hangs down at q = 0 (thesis)
      load_torque_nm: 0.0
    drive:
      pwm_frequency_hz: 20000.0
      current_bandwidth_hz: 1000.0
      current_limit_a_rms: 7.0          # keeps the link torque below the 176 N m repeated peak
      max_modulation: 0.95
    controller:
      rate_hz: 1000.0
      kp_nm_per_rad: 6000.0
      kd_nms_per_rad: 300.0
      gravity_compensation: true
      motor_torque_limit_nm: 1.1
    trajectory:
      kind: thesis                      # thesis: q_id = 5 deg sin(pi t) (eq. 4.14); prototype
      amplitude_rad: 0.08726646259971647
      frequency_hz: 0.5
      waypoints_rad: [0.3490658503988659, -0.17453292519943295, 0.17453292519943295]
      move_time_s: 1.5
      dwell_time_s: 1.0
    sensors:
      link_encoder:
        counts_per_rev: 36000
        velocity_filter_hz: 50.0
        index_correction: true
      motor_encoder:
        counts_per_rev: 20000
        velocity_filter_hz: 200.0
        index_correction: true
      torque:
        analog:
          range_min: -200.0
          range_max: 200.0
          bits: 16
          noise_std: 0.03
          offset: 0.0
        ripple_amplitude_nm: 0.5
        ripple_cycles_per_motor_rev: 2.0
      current:
        range_min: -30.0
        range_max: 30.0
        bits: 12
        noise_std: 0.03
        offset: 0.0
      bus_voltage:
        range_min: 0.0
        range_max: 60.0
        bits: 12
        noise_std: 0.02
        offset: 0.0
    sim:
      duration_s: 3.0
      seed: 0
      mechanics_every_pwm_steps: 2   # mechanics RK4 at 100 us (parameter file: 50..100 us)
