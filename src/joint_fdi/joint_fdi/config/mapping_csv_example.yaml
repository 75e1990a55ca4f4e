# Column mapping for a CSV log (one header row, one row per sample).
#
#   replay log.csv --mapping mapping_csv_example.yaml
#
# fdi_mapping:
#   description     free text
#   time_column     column holding the sample time; time in s = time_scale * value
#   time_scale      e.g. 0.001 for a time column in ms (default 1.0)
#   sample_rate_hz  instead of time_column: row i is at i / sample_rate_hz s
#                   (give exactly one of time_column and sample_rate_hz)
#   delimiter       one character (default ',')
#   inputs          FDI input name -> entry:
#     column        column name in the header row
#     scale, offset SI value = scale * cell + offset
# Time must strictly increase (an error names the first row where it does not) and the log must
# be sampled at the FDI's processing.sample_period_s (within 1 %).  An empty or NaN cell makes
# that sample of its signal group invalid (counted as non_finite, residuals using it skip it).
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
