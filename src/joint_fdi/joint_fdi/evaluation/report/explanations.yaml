# The campaign report's curated reasons: why our FDI and the thesis differ in a cell of a
# thesis table, why no method can see a fault, why the FDI misses an observable one.
# Rendered by joint_fdi.evaluation.report.explanations, which validates this file when it loads
# it (an unknown key, a reason no rule names or a placeholder no code fills is an error).
#
# evidence:  the sentences of the evidence for a differing cell; the code picks which one and
#            fills its fields from the campaign's runs.
# reasons:   name -> text; `fields` names the computed numbers the text quotes (a field set of
#            the code; `fallback` is the text when the runs do not give them, without it the
#            reason is left out).  Every text may quote the FDI's model and thresholds
#            ({gear_ratio}, {threshold_obs_q}, {level_q}, ...) and the runs' figures ({n_runs},
#            {ratio_max}, ...).  Placeholders are Python format fields; a missing figure
#            prints as -.
# rules:     when a reason applies, most specific first: fnmatch patterns (| between
#            alternatives) on the thesis table, its column, the fault kind and target, and the
#            status of the cell (agree, partial, ours_detects, ours_misses).

evidence:
  detected_steady: >-
    ours: `{residual}` steady in {steady_runs}/{n_runs} runs, first flag {delay_ms:.0f} ms
    after the onset (first: `{first_residual}`), max |r|/threshold {ratio_max:.3g}.
  detected_peak: >-
    ours: `{residual}` a short peak in {seen_runs}/{n_runs} runs, first flag {delay_ms:.0f}
    ms after the onset (first: `{first_residual}`), max |r|/threshold {ratio_max:.3g}.
  partial_few_steady: >-
    ours: `{residual}` steady in only {steady_runs}/{n_runs} (a short peak in {peak_runs})
    runs, first flag {delay_ms:.0f} ms after the onset (first: `{first_residual}`), max
    |r|/threshold {ratio_max:.3g}.
  not_evaluated: 'ours: not evaluated on these signals (the variant lacks a stream it needs).'
  stream_missing: >-
    ours: the `{stream}` stream is missing in {missing_percent:.0f} % of the samples after
    the onset; the residuals that need it are not evaluated meanwhile and the communication
    check reports `comm:{stream}` ({comm_seen_runs}/{n_runs} runs).
  peak_only: >-
    ours: `{residual}` flags only as a short peak, in {seen_runs}/{n_runs} runs (less than
    half): max |r|/threshold {ratio_max:.3g}.
  missed: >-
    ours misses: max |r|/threshold = {ratio_median:.2f} (largest {ratio_max:.2f}) after the
    onset.
  change_detection_sees: >-
    The change detection `{statistic}` does see it ({flag_class} in {flagged_runs}/{n_runs}
    runs).
  nothing_moved: >-
    No measured signal moved beyond noise (largest: `{signal}` {signal_ratio:.2g} x its
    level).

reasons:
  # --- tau_J
  tau_j_small:
    fields: tau_j_change
    text: >-
      physics: tau_J enters the redundancy only as tau_J/K in q^ = theta_m/N - tau_J/K and
      as tau_J/N in the motor balance; its change of {tau_j_change_nm:.3g} N m moves q^ by
      {q_hat_change_rad:.2e} rad = {q_hat_change_counts:.2f} link-encoder counts
      ({level_q:.2e} rad; q^ - q threshold {threshold_obs_q:.2e} rad) and the motor balance
      by {motor_balance_change_nm:.3g} N m (parity threshold {threshold_par_none:.3g} N m);
      the controller does not read tau_J, so nothing else changes.
    fallback: >-
      physics: tau_J enters the redundancy only as tau_J/K in q^ and tau_J/N in the motor
      balance.
  tau_j_big:
    fields: tau_j_change
    text: >-
      physics: the reading lost {tau_j_change_nm:.3g} N m (the joint torque at that moment):
      q^ moves by tau_J/K = {q_hat_change_rad:.2e} rad = {q_hat_change_counts:.1f}
      link-encoder counts, tau_ext^ by the torque itself and the motor balance by tau_J/N =
      {motor_balance_change_nm:.3g} N m -- beyond their thresholds ({threshold_obs_q:.2e}
      rad, {threshold_obs_tau_ext:.3g} N m, {threshold_par_none:.3g} N m).
    fallback: 'physics: the whole joint torque is lost from the balances.'
  thesis_q_hat:
    fields: q_hat_scale
    text: >-
      thesis eq. 5.23/6.5 print q^ = theta_m/N - tau_J/N, eq. 5.46 tau_J/K; K is right (a
      torque over a stiffness is an angle) and ours uses it.  With /N a tau_J error would
      move q^ K/N = {k_over_n:.0f} times more (1 N m -> {q_hat_per_nm_over_n_rad:.2e} rad
      instead of {q_hat_per_nm_over_k_rad:.2e} rad) -- and so would the fault-free joint
      torque, which a threshold on that form has to cover.
  unplugged_tau_j_limit:
    text: >-
      the thesis's tau_J limit flagged the unplugged torque sensor: the open analog input
      read beyond any joint torque; ours never reads a silent stream as a value (it reports
      `comm:joint_torque` at once).
  # --- communication
  unplugged:
    text: >-
      unplugged here = a silent stream: the FDI never reads a missing signal as a value --
      the residuals that need it are not evaluated and the communication check names the
      stream at once -- so only residuals that do not need it can flag (from the controller
      reacting). On the prototype the DSP kept feeding the lost signal (zero or frozen) into
      every residual.
  unplugged_theta:
    text: >-
      without the motor encoder the controller holds its last command: the link drifts and
      swings, which the link-side checks (dq, tau_J) see.
  # --- software faults (prototype)
  typo_6_1:
    text: >-
      thesis eq. 6.1 prints tau_m^ = k_m dq (a velocity), a typo for k_m i_q; ours uses k_m
      i_q (k_m = {torque_constant_nm_per_a:.4g} N m/A), so our tau_m^, the friction observer
      and the parity equations built on it see the i_q manipulation.
  iq_small:
    fields: i_q_change
    text: >-
      physics: i_q enters only tau_m^ = k_m i_q: its change of {i_q_change_a:.3g} A is
      {motor_torque_change_nm:.3g} N m of motor torque, against the parity threshold
      {threshold_par_none:.3g} N m and the tau_m^ threshold {threshold_obs_tau_m:.3g} N m
      (the largest fault-free torque x {margin:g}); an amplification's change scales with
      the current the trajectory draws.
    fallback: 'physics: i_q enters only tau_m^ = k_m i_q.'
  fig_6_4:
    text: >-
      thesis Fig. 6.4 shows this very residual (parity, no isolation) for "shutdown i_q": a
      clearly visible change that stayed under the threshold, which the unmodelled
      hysteresis of the prototype's torque sensor had pushed up ("often a fault could not be
      detected although a change of the signals was clearly visible"); ours has no such
      model error in its calibration.
  not_fed_back:
    text: >-
      a software manipulation is not fed back to the controller (thesis Table 6.2, Fig. 6.3;
      ours the same): the motion does not change, only residuals that read the manipulated
      signal can react.
  # --- position sensors and the controller
  controller_reacts:
    text: >-
      the controller is a motor-position PD on the theta_m it receives (eq. 4.14): a theta_m
      fault changes the motion, the currents and tau_J themselves, beyond their fault-free
      range.
  limit_margin:
    text: >-
      a limit check flags whatever drives its signal beyond {margin:g} x the largest
      fault-free value of the {n_calibration_runs} calibration runs (|i_k|
      {threshold_lim_i1:.3g} A, |tau_J| {threshold_lim_tau_j:.3g} N m, |dq|
      {threshold_lim_dq:.3g} rad/s); the thesis adapted its limits "to the power of noise,
      the measurement range and the physical model" (5.1) and reports no detection by |i_k|
      at all and by tau_J only of the blocked link.
  dtheta_small:
    text: >-
      physics: theta_m turns {gear_ratio:g} times faster than the link: the dtheta_m limit
      ({threshold_lim_dtheta_m:.3g} rad/s, the fastest fault-free motor speed x {margin:g})
      is far above the velocity peak a step of the reading makes through the FDI's
      {velocity_filter_hz:g} Hz velocity filter (thesis 5.1: "faults on theta_m must be
      significantly higher than those on q in order to be noticed").
  index_correction:
    text: >-
      our decoder's index correction snaps the lost counts back at the next Z flank: a jump
      of the reading, i.e. a velocity peak; the thesis's simple decoder never corrected the
      offset (4.2.1), so its reading drifted without a jump.
  tau_d_q:
    text: >-
      ours: the friction observer in motor coordinates subtracts (tau_J + tau_D^)/N (eq.
      5.21 corrected), and tau_D^ = d (dtheta_m/N - dq) reads dq: a jump of q is a short
      tau_f^ transient; the thesis's form has no q in it (Table 5.4).
  tau_ext_ddq:
    text: >-
      ours takes ddq in tau_ext^ from q^ = theta_m/N - tau_J/K (the motor encoder is 90
      times finer at the link than the link encoder; the thesis itself warns that q cannot
      be differentiated twice on hardware): theta_m enters tau_ext^ directly, q only through
      tau_D^ and the gravity model.
  line_observer_theta:
    text: >-
      the line-current observer computes the BEMF lambda(theta_m) dtheta_m and the
      commutation from the motor encoder (5.26): a theta_m fault is a wrong BEMF, every
      line-current residual reacts; the thesis lists only current-sensor, inverter and BLDC
      faults for it.
  gear_break_q:
    text: >-
      with the gear broken tau_J = 0 and theta_m/N runs away from q: q^ - q = theta_m/N - q
      grows; the thesis's q^ (5.23) would do the same, its Table 5.3 lists only sensor
      faults for it.
  # --- electrical and mechanical faults
  inverter_ripple:
    text: >-
      in our inverter model a switch that stays open or closed distorts its phase's current
      every electrical period: current peaks beyond the largest fault-free ones and a torque
      ripple that reaches tau_J and the motor-link motion; the thesis saw only "small
      deviations" of tau_m (Figs. 4.24-4.26) and no limit or torque observer crossed.
  more_torque:
    text: >-
      a blocked link or motor, more friction or a ripple make the controller demand more
      torque than at any fault-free moment: the currents and tau_m^ = k_m i_q leave their
      fault-free range.
  tau_f_relative:
    text: >-
      ours: the friction observer in motor coordinates (tau_J/N and the damping, eq. 5.21
      corrected); the thesis subtracts tau_J itself (eq. 5.21/6.2), a model error of about
      tau_J (tens of N m) that its threshold had to cover ("set very high", 6.4) -- ours has
      a fault-free peak of {fault_free_max_obs_tau_f:.3g} N m, so a change of friction or
      torque shows.
  tau_m_relative:
    text: >-
      tau_m^ = k_m i_q against a threshold at the largest fault-free motor torque x
      {margin:g} ({threshold_obs_tau_m:.3g} N m): a fault that raises the torque demand
      crosses it; the thesis found tau_m^ "not well suited" with its thresholds.
  friction_size:
    fields: friction_factor
    text: >-
      ours multiplies the motor friction by x {friction_factor:g} from the onset; the
      prototype's friction gain was a hand braking the motor, "not specified precisely
      regarding the time of appearance or ... the quantity" (6.3).
    fallback: >-
      ours multiplies the motor friction by a fixed factor from the onset; the prototype's
      friction gain was a hand braking the motor, "not specified precisely regarding the
      time of appearance or ... the quantity" (6.3).
  parity_q:
    fields: damping_at_motor
    text: >-
      q enters the motor balance only as tau_D^/N = d (dtheta_m/N - dq)/N (d =
      {damping_nms_per_rad:g} N m s/rad): a fault of q moves the balance by d/N =
      {balance_per_dq_nms_per_rad:.3g} N m per rad/s of dq error, against its threshold
      {threshold_par_none:.3g} N m: a jump of the reading gives a peak, a steady fault of q
      little.
  iso_theta_insensitive:
    fields: link_count_at_motor
    text: >-
      isolating theta_m replaces it by N (q + tau_J/K): N = {gear_ratio:g} times the link
      encoder's count ({link_count_at_motor_rad:.3g} rad at the motor), differentiated
      twice; the thesis found this residual unusable in simulation (> 25 % false positives,
      Fig. 5.6); ours, calibrated for zero false alarms, is correspondingly insensitive.
  iso_quiet:
    text: >-
      isolating a signal replaces it by its analytical redundancy (5.46, 5.49, 5.54): that
      parity equation is blind to the signal's faults by construction (thesis 5.4); it can
      react only to what the fault does to the motion.
  dynamic:
    fields: dynamic_flags
    text: >-
      in {dyn_only_runs}/{n_runs} runs the flag came only from the operating-point threshold
      (beyond the thesis, outlook 7.2): against the fixed threshold alone -- the thesis's
      rule -- the residual peaked at {fixed_ratio_max:.2f}.
  partial_peak:
    text: >-
      a step of a reading is a transient for residuals that differentiate it (velocity,
      damping, acceleration, the friction observer): they flag at the onset and settle;
      whether the peak outlasts the steady rule (0.2 s span or 0.1 s flagged) depends on the
      size of the step and the motion at that moment.
  # --- faults no method can see, faults the FDI misses
  reorder:
    text: >-
      consecutive messages swapped in pairs arrive within the alignment window
      ({align_window_s:g} s): the aligner puts each one back on its stamp, so the FDI reads
      the same samples as without the fault (counted as out_of_order); the controller does
      not read this stream, so the motion does not change.
  hold_constant:
    text: >-
      the bus voltage is constant ({bus_voltage_v:g} V): a held reading differs from the
      live one by the sensor noise only ({level_u_dc:.3g} V), and the drive regulates the
      currents on its own ADC, not on this reading.
  generic_unobservable:
    fields: strongest_signal
    text: >-
      the largest change of a measured signal is `{signal}` by {signal_change:.3g}
      ({signal_ratio:.2g} x its noise / resolution level): at this size and operating point
      the fault does not reach what the FDI measures.
    fallback: 'the fault changed none of the signals the FDI reads.'
  peak_transient:
    text: >-
      a single-sample fault of a reading the controller does not use: it differs from the
      fault-free twin in one sample; a short-peak flag (✓*) is all a detection can give, and
      a peak within the threshold is not told from noise.
  reorder_motor:
    text: >-
      the controller reads the swapped motor-encoder values (the motion changes: theta_m by
      the amount shown), but the FDI gets every message back on its stamp: the measured
      signals stay consistent with each other, so every model residual holds for the motion
      that happened.
  drive_unseen_prototype:
    text: >-
      physics: the prototype's inputs (q, theta_m, tau_J, i_q) hold neither the controller's
      command nor the duty cycles, the line currents or the bus: a drive that stops driving,
      drives late or from a sagging bus changes the voltage the motor gets, and with it the
      current and the motion -- but the current and the motion it leaves still satisfy every
      relation of these four signals (the motor balance closes with i_q as measured). The full
      variant, with the command, the duties and the line currents, sees it. A flag on such a
      run comes from a range check (a current beyond the rated range) or from where the model
      stops holding, not from a redundancy relation.
  generic_undetected:
    fields: strongest_signal
    text: >-
      `{signal}` moved by {signal_change:.3g} ({signal_ratio:.3g} x its level), but no
      residual reacts beyond its threshold: the closest came to {ratio_max:.2f} of it.
    fallback: >-
      the communication state changed, but no residual reacts beyond its threshold: the
      closest came to {ratio_max:.2f} of it.

rules:

  # a cell of a thesis table where ours and the thesis differ (up to three reasons)
  thesis_cells:
    - reason: unplugged_tau_j_limit
      tables: '6.3'
      columns: 'tau_J'
      kinds: 'cable_break'
      targets: 'joint_torque'
      status: 'ours_misses'
    - {reason: unplugged, kinds: 'cable_break', status: 'ours_misses|partial'}
    - reason: unplugged_theta
      kinds: 'cable_break'
      targets: 'motor_encoder'
      status: 'ours_detects'
    - reason: tau_j_big
      kinds: 'software_zero|sensor_zero'
      targets: 'tau_j'
      status: 'ours_detects'
    - {reason: tau_j_small, kinds: 'sensor_*|software_*', targets: 'tau_j', status: 'ours_misses'}
    - reason: thesis_q_hat
      columns: 'q'
      kinds: 'sensor_*|software_*|cable_break'
      targets: 'tau_j|joint_torque'
    - reason: fig_6_4
      tables: '6.5'
      columns: 'no isolation'
      kinds: 'software_zero'
      targets: 'i_q'
    - reason: typo_6_1
      tables: '6.*'
      columns: 'tau_m|tau_f|*isolat*'
      kinds: 'software_*'
      targets: 'i_q'
      status: 'ours_detects'
    - {reason: iq_small, kinds: 'software_*', targets: 'i_q', status: 'ours_misses|partial'}
    - reason: not_fed_back
      tables: '6.*'
      kinds: 'software_*'
      targets: 'tau_j|i_q'
      status: 'ours_misses'
    - {reason: dynamic, status: 'ours_detects|partial'}
    - reason: index_correction
      columns: 'dq'
      kinds: 'encoder_line_loss|encoder_skip'
      targets: 'q'
      status: 'ours_detects'
    - reason: index_correction
      columns: 'dtheta_m'
      kinds: 'encoder_line_loss|encoder_skip'
      targets: 'theta_m'
      status: 'ours_detects'
    - reason: dtheta_small
      columns: 'dtheta_m'
      kinds: 'sensor_*|software_*'
      targets: 'theta_m'
      status: 'ours_misses'
    - reason: tau_d_q
      columns: 'tau_f'
      kinds: 'sensor_*|software_*|encoder_*'
      targets: 'q'
      status: 'ours_detects'
    - reason: tau_ext_ddq
      columns: 'tau_ext'
      kinds: 'sensor_*|software_*|encoder_*'
      targets: 'q|theta_m'
    - reason: line_observer_theta
      tables: '5.3'
      columns: 'i_line'
      kinds: 'sensor_*|encoder_*'
      targets: 'theta_m'
      status: 'ours_detects'
    - {reason: tau_f_relative, columns: 'tau_f', status: 'ours_detects'}
    - reason: controller_reacts
      tables: '5.*'
      kinds: 'sensor_*|encoder_*'
      targets: 'theta_m'
      status: 'ours_detects'
    - {reason: inverter_ripple, kinds: 'switch_*|balanced_*|inverter_*', status: 'ours_detects'}
    - {reason: gear_break_q, columns: 'q', kinds: 'gear_break'}
    - reason: more_torque
      kinds: 'link_blocked|motor_blocked|friction_gain|torque_ripple'
      status: 'ours_detects'
    - {reason: tau_m_relative, columns: 'tau_m', status: 'ours_detects'}
    - reason: limit_margin
      tables: '5.2|6.3'
      columns: 'dq|tau_J|i_line|i_q'
      status: 'ours_detects'
    - {reason: friction_size, tables: '6.*', kinds: 'friction_gain'}
    - reason: parity_q
      tables: '6.5'
      columns: 'no isolation|isolating theta_m|isolating tau_J'
      kinds: 'software_*|sensor_*'
      targets: 'q'
      status: 'partial|ours_misses'
    - {reason: iso_theta_insensitive, columns: 'isolating theta_m', status: 'ours_misses|partial'}
    - {reason: iso_quiet, columns: 'isolating q', targets: 'q', status: 'ours_misses'}
    - {reason: iso_quiet, columns: 'isolating theta_m', targets: 'theta_m', status: 'ours_misses'}
    - {reason: iso_quiet, columns: 'isolating tau_J', targets: 'tau_j', status: 'ours_misses'}
    - {reason: partial_peak, status: 'partial'}

  # a fault no method can see (the first rule that applies): kinds and targets only
  unobservable:
    - reason: drive_unseen_prototype
      kinds: 'inverter_*|switch_*|balanced_*|bus_*|command_*'
      variants: 'prototype'
    - {reason: reorder, kinds: 'msg_reorder'}
    - {reason: hold_constant, kinds: 'sensor_hold|sensor_zero|adc_bit_stuck', targets: 'u_dc'}
    - {reason: generic_unobservable}

  # an observable fault the FDI misses (the first rule that applies)
  undetected:
    - {reason: tau_j_small, kinds: 'sensor_*|software_*|torque_*|adc_bit_stuck', targets: 'tau_j'}
    - {reason: peak_transient, kinds: 'sensor_peak'}
    - {reason: reorder_motor, kinds: 'msg_reorder'}
    - {reason: iq_small, kinds: 'software_*', targets: 'i_q'}
    - {reason: generic_undetected}
