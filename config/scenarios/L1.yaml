# Reference run with fault L1 (internal leakage, step) at t = 8 s; size from config/faults.yaml.
name: L1
description: "internal leakage, step at 8 s, reference sinusoid"
duration_s: 20.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: L1, onset_s: 8.0}
