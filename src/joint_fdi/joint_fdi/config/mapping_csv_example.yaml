# Column mapping for a CSV log (one header row, one row per sample).
#
#   replay log.csv --mapping mapping_csv_example.yaml
#
# fdi_mapping:
#   description       free text
#   time_column       column holding the sample time; time in s = time_scale * value
#   time_scale        e.g. 0.001 for a time column in ms (default 1.0), or
#   time_unit         the time column's unit instead: s, ms, us, ns, min, h
#   sample_rate_hz    instead of time_column: row i is at i / sample_rate_hz s
#                     (give exactly one of time_column and sample_rate_hz)
#   delimiter         one character (default ',')
#   motor_angle_side  motor (default) or link: a theta_m (and dtheta_m) logged at the link side
#                     is multiplied by the FDI parameters' model.gear_ratio (the FDI sees the
#                     motor side; with a link-side model of gear_ratio 1 nothing changes)
#   velocity_use      check (default) or identification: the model identifications
#                     (fdi_commission, identify, replay's parameter test) compare logged
#                     velocities with the derivatives of the positions and report gain, time
#                     shift and R^2; with identification they also use them in the regressions
#                     where they agree (gain within 5 %, shift within a sample, R^2 >= 0.99)
#   inputs            FDI input name (q, theta_m, tau_j, i1, i2, i3, i_q, u_dc, duty_a, duty_b,
#                     duty_c, tau_m_des) or logged velocity (dq, dtheta_m: kept with the
#                     recording, not FDI inputs) -> entry:
#     column          column name in the header row, or a list of columns (redundant sensors)
#     reduce          how a list of columns becomes one value: mean (the default; NaN if any
#                     of them is NaN)
#     unit            the column's unit, converted to SI: rad, mrad, urad, deg, rev; rad/s,
#                     deg/s, rpm, rev/s; N m, mN m, kN m; A, mA, uA; V, mV, kV; duties - or %
#     scale, offset   SI value = scale * unit factor * cell + offset (offset in SI units)
# A {joint} placeholder in column names (e.g. 'motor_position_{joint}') makes the mapping one for
# multi-joint logs: --joint K replaces it (see mapping_voraus_ad.yaml).  A missing column is named
# with the similar ones the file has.
# Time must strictly increase (an error names the first row where it does not).  The sample
# period is estimated from the whole time column: a logger clock a fraction of a percent off,
# stamp jitter and late (burst) stamps are the logger's; the samples are put on the fitted grid
# and the FDI runs on the log's own rate (its filters and windows derived for it); slots without
# a row are real gaps, reported and counted missing.  An empty or NaN cell makes that sample of
# its signal group invalid (counted as non_finite, residuals using it skip it).
fdi_mapping:
  description: bench log of the reference joint, angles in degrees, time in ms
  time_column: time_ms
  time_scale: 0.001                   # ms -> s
  inputs:
    q: {column: q_deg, scale: 0.017453292519943295}
    theta_m: {column: theta_m_deg, scale: 0.017453292519943295}
    tau_j: {column: tau_j}
    i1: {column: i1}
    i2: {column: i2}
    i3: {column: i3}
    i_q: {column: i_q}
    u_dc: {column: u_dc}
    duty_a: {column: da}
    duty_b: {column: db}
    duty_c: {column: dc}
    tau_m_des: {column: tau_cmd}
