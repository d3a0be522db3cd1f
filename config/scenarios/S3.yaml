# Reference run with fault S3 (position sensor drift +2 mm/s) at t = 8 s; size from config/faults.yaml.
name: S3
description: "position sensor drift +2 mm/s at 8 s, reference sinusoid"
duration_s: 20.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: S3, onset_s: 8.0}
