# The identification run of a new axis (docs/commissioning.md): a dwell, a multi-sine sweep
# of 20 s, slow moves over half the excursion and fast moves over all of it, each followed
# by a dwell; within +-40 mm and 0.15 m/s. Healthy: its log is what `ehfdi identify` reads.
name: commissioning
description: "commissioning run: dwell, 0.2-5 Hz multi-sine sweep, slow and fast moves, healthy"
duration_s: 50.0
seed: 1
trajectory: {kind: commissioning, amplitude_m: 0.04, sweep_s: 20.0, taper_s: 1.0,
             slow_move_s: 5.0, move_s: 1.0, dwell_s: 1.0, max_velocity_m_per_s: 0.15}
faults: []
