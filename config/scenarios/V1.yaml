# Reference run with fault V1 (valve flow-gain loss x0.6) at t = 8 s; size from config/faults.yaml.
name: V1
description: "valve flow-gain loss x0.6 at 8 s, reference sinusoid"
duration_s: 20.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: V1, onset_s: 8.0}
