# The scenario of replay_l2_before_redesign.mcap: recorded with `ehfdi demo --scenario
# tests/data/replay_l2.yaml` by the code before the redesign into peers and a composition root
# (commit 2fa13a9). tests/service/test_replay_compat.py replays it with the code as it is.
name: replay_l2
description: "severe internal leakage at 1.5 s, 3 s run: a small log with a detection, an isolation and an accommodation"
duration_s: 3.0
seed: 3
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
faults:
  - {id: L2, onset_s: 1.5}
