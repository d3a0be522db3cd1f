# Healthy reference run: 50 mm 0.5 Hz sinusoid, seeded disturbance and sensor noise.
name: healthy
description: "healthy axis, reference sinusoid"
duration_s: 20.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults: []
