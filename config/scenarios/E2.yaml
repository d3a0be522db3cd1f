# Reference run with fault E2 (external leakage chamber 2, step) at t = 8 s; size from config/faults.yaml.
name: E2
description: "external leakage chamber 2, step at 8 s, reference sinusoid"
duration_s: 20.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: E2, onset_s: 8.0}
