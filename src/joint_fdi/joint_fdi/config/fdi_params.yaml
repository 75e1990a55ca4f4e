# FDI parameters (ROS 2 parameter-file layout): the FDI's own model of the joint, thesis Table 5.1
# (Table 6.1 for the prototype), and how it processes the signals.  The values match the
# reference joint (joint_sim/config/joint_params.yaml); for a real joint run `identify`.
/**:
  ros__parameters:
    model:
      gear_ratio: 160.0                  # N
      stiffness_nm_per_rad: 30200.0      # K (= a1 of the stiffness polynomial)
      stiffness_a2_nm_per_rad3: 1.40e+10 # beyond the thesis: nonlinear spring (0 = linear K)
      stiffness_a3_nm_per_rad5: -3.02e+15
      stiffness_valid_deflection_rad: 0.00134
      motor_inertia_kgm2: 0.000194       # B_m
      link_inertia_kgm2: 2.07            # M
      damping_nms_per_rad: 20.0          # d
      torque_constant_nm_per_a: 0.21555  # k_m of eq. 5.20 per A of i_q = 1.5 x 0.1437
      bemf_constant_vs_per_rad: 0.1437   # k_m of eq. 5.26
      pole_pairs: 10                     # p
      resistance_ohm: 0.1935             # R
      inductance_h: 0.000566             # L
      mutual_inductance_h: -0.000028     # M_ind
      bus_voltage_v: 48.0                # U_dc (when not measured)
      bemf_table_csv: ''                 # '' = sinusoid
      gravity_mass_length_kgm: 3.53      # beyond the thesis: gravity subtracted from tau_ext
      gravity_m_s2: 9.81
      gravity_angle_offset_rad: 0.0
      link_coulomb_friction_nm: 1.0      # beyond the thesis: link bearing friction in tau_ext
      link_viscous_friction_nms_per_rad: 0.0
      tau_j_noise_std_nm: 0.03           # sensor noise levels (references of sig_noise_*)
      bus_voltage_noise_std_v: 0.02
      control_reads_joint_torque: false  # the reference joint's controller reads theta_m only
      control_reads_link_position: false
    processing:
      sample_period_s: 0.001
      velocity_filter_hz: 100.0
      model_filter_hz: 25.0
      friction_gain_per_s: 50.0          # L_f
      rls_forgetting: 0.998
      rls_min_deflection_rad: 0.0
      rls_min_speed_rad_s: 0.03          # the RLS estimators learn while the joint moves
      rls_confidence_sigmas: 3.0         # est_*_rls: the deviation beyond 3 standard errors
      warmup_s: 0.3
      recovery_s: 0.1
      current_source: auto
      pwm_steps_per_sample: 20           # 20 kHz PWM / 1 kHz samples
      align_window_s: 0.5                # a loaded 2-core machine stalls one topic by tens of ms
      momentum_gain_per_s: 50.0          # K_O of the momentum observer (beyond the thesis)
      rest_speed_rad_s: 0.01             # near rest below this link speed (dynamic thresholds)
      cusum_drift: 0.25                  # CUSUM drift, in thresholds (change detection)
      change_clip: 3.0                   # change tests clip r/threshold to +- this
      glr_window_s: 0.128                # longest GLR window (4 samples, doubling)
      change_fast_s: 0.02                # chg_obs_momentum: fast mean (noise, quantization)
      change_slow_s: 1.0                 # ... minus the slow mean (a load, a drift: followed)
      noise_window_s: 0.05               # window of the noise-level estimates (sig_noise_*)
      bus_fit_window_s: 0.05             # est_u_dc / est_u_bus: the bus fit's window (~17 L/R)
      bus_reference_s: 10.0              # ... against a slow mean of the reading
      bus_fit_spread: 1.0                # ... beyond this many times the fit's spread
