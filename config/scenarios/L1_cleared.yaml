# Internal leakage L1 that appears at 8 s and is gone again at 12 s (a seal that recovers,
# or a repair): the service detects, isolates and accommodates it, then sees it clear and
# withdraws the compensation. `ehfdi demo --scenario L1_cleared --json` lists each change.
name: L1_cleared
description: "internal leakage, step at 8 s, cleared at 12 s, reference sinusoid"
duration_s: 18.0
seed: 1
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: L1, onset_s: 8.0, clear_s: 12.0}
