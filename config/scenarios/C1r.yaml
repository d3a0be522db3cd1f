# Reference run with fault C1r (incipient air entrainment, 4 s ramp) at t = 8 s; size from config/faults.yaml.
name: C1r
description: "incipient air entrainment, 4 s ramp at 8 s, reference sinusoid"
duration_s: 20.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: C1r, onset_s: 8.0}
