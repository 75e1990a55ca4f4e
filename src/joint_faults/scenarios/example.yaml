# Fault scenario: a schedule of faults (plant time in s, magnitudes in SI units).
# Load at start:  run_graph --scenario src/joint_faults/scenarios/example.yaml
# or at run time: faults load src/joint_faults/scenarios/example.yaml
faults:
  - {id: q_offset, kind: sensor_offset, target: q, magnitude: 0.02, start_s: 0.5, duration_s: 1.0}
  - {id: tauj_drift, kind: sensor_offset, target: tau_j, magnitude: 5.0, start_s: 1.0,
     duration_s: 1.5, profile: drift, rate: 10.0}
  - {id: i1_contact, kind: sensor_zero, target: i1, start_s: 1.2, duration_s: 1.0,
     profile: intermittent, on_s: 0.05, off_s: 0.1, seed: 3}
  - {id: s1_open, kind: switch_open, target: s1, start_s: 2.0}
