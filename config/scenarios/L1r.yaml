# Reference run with fault L1r (incipient internal leakage, 4 s ramp) at t = 8 s; size from config/faults.yaml.
name: L1r
description: "incipient internal leakage, 4 s ramp at 8 s, reference sinusoid"
duration_s: 20.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: L1r, onset_s: 8.0}
