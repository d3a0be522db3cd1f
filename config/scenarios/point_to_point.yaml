# Healthy rest-to-rest moves 0 -> 50 mm -> 0 ..., quintic profile, 1 s moves, 1 s dwell.
name: point_to_point
description: "healthy axis, quintic point-to-point moves"
duration_s: 20.0
seed: 1
trajectory: {kind: point_to_point, start_m: 0.0, end_m: 0.05, move_s: 1.0, dwell_s: 1.0}
faults: []
