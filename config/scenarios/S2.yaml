# Reference run with fault S2 (P2 sensor bias -0.2 MPa) at t = 8 s; size from config/faults.yaml.
name: S2
description: "P2 sensor bias -0.2 MPa at 8 s, reference sinusoid"
duration_s: 20.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: S2, onset_s: 8.0}
