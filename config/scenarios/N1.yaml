# Valve null shift N1 (3 % of the spool stroke, step) at t = 8 s, during a dwell of
# point-to-point moves: the rest windows see the axis hold with the command offset.
name: N1
description: "valve null shift, step at 8 s, point-to-point moves with 2 s dwells"
duration_s: 20.0
seed: 1
trajectory: {kind: point_to_point, start_m: 0.0, end_m: 0.05, move_s: 1.0, dwell_s: 2.0}
faults:
  - {id: N1, onset_s: 8.0}
