# Reference run with fault C2 (contamination (water), step) at t = 8 s; size from config/faults.yaml.
name: C2
description: "contamination (water), step at 8 s, reference sinusoid"
duration_s: 20.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: C2, onset_s: 8.0}
