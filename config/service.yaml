# The supervisory service's own knowledge of the axis and its tuning.
# Nominal values and uncertainty sets: docs/reference_plant.md, "What the service may assume".
# Never read by the simulator, and the service never reads config/plant.yaml.
controller: arc              # arc | pid (baseline)
trajectory: {kind: sine, amplitude_m: 0.05, frequency_hz: 0.5, taper_s: 1.0}
model:
  area_head_m2: 4.91e-4
  area_rod_m2: 2.90e-4
  volume_head_m3: 1.2e-4
  volume_rod_m3: 1.0e-4
  supply_pressure_pa: 7.0e6
  return_pressure_pa: 0.0
  position_limit_m: 0.1
  coulomb_smoothing_m_per_s: 0.005
  mass_kg: {nominal: 40.0, min: 30.0, max: 60.0}
  viscous_damping_n_s_per_m: {nominal: 45.0, min: 20.0, max: 100.0}
  coulomb_friction_n: {nominal: 52.0, min: 0.0, max: 100.0}     # not in the reference bounds: our choice
  lumped_force_n: {nominal: 0.0, min: -100.0, max: 100.0}
  bulk_modulus_pa: {nominal: 2.0e8, min: 1.4e8, max: 2.8e8}
  flow_gain_m3_per_s_sqrt_pa: {nominal: 8.91e-8, min: 8.019e-8, max: 9.801e-8}
  internal_leakage_m3_per_s_pa: {nominal: 1.0e-13, min: 0.0, max: 5.0e-13}
  external_leakage_1_m3_per_s_pa: {nominal: 0.0, min: 0.0, max: 2.0e-13}
  external_leakage_2_m3_per_s_pa: {nominal: 0.0, min: 0.0, max: 2.0e-13}
  force_uncertainty_n: 30.0          # |Delta_1|
  flow_uncertainty_fraction: 0.02    # |Delta_2|, |Delta_3| as a fraction of rated flow
  rated_pressure_drop_pa: 3.5e6      # rated flow = k_q sqrt(this) at u = 1
arc:
  pressure_scale_pa: 1.0e5           # S_c3: pressures in bar inside the controller
  k1_per_s: 60.0                     # k1, k2s, T_p: stable over the realism sets (docs/controller.md, Margins)
  k2s: 30.0
  k3s: 100.0
  w3: 0.01
  adaptation_rates: [10.0, 10.0, 10.0, 500.0, 0.05, 0.05]   # theta1 (mass), b, F_c, d_n, beta, beta*k_q
  velocity_observer_rad_per_s: 1000.0
  adapt: true
  predict_delay: true               # control the state predicted ahead (transport delay, spool and sensor lags)
  prediction_horizon_s: 0.004       # 1 ms transport + the spool and sensor lags the margins are designed for
  alpha2_with_adaptation: true      # alpha2' includes d alpha2/d theta_hat . theta_hat'
  adapt_min_speed_m_per_s: 0.005    # no adaptation while the reference is slower (at rest)
oscillation:                         # a limit cycle at run time (docs/controller.md)
  enabled: true
  cutoff_hz: 10.0                    # the command's content above this ...
  tau_s: 0.5                         # ... in mean square over this (longer than a hand-over) ...
  threshold: 0.2                     # ... above this RMS (of the full command 1) is an oscillation
  gain_factor: 0.5                   # reaction: k1, k2s, k3s halved, adaptation held
pid:
  kp_per_m: 28.34
  ki_per_m_s: 3578.0
  kd_s_per_m: 0.0
  kff_s_per_m: 2.721
  derivative_filter_hz: 50.0
  integrator_limit: 0.3
runtime:
  period_s: 0.001
  sensor_timeout_s: 0.005            # no valid sensor frame this long -> safe state
  status_period_s: 0.05              # SERVICE_STATUS heartbeat
  fault_status_period_s: 0.1         # FAULT_STATUS + FAULT_ESTIMATE (and at once on change)
  max_counter_delta: 3
  degraded_hold_s: 1.0               # lost frames flag DEGRADED for this long
  safe_command_period_s: 0.01        # HOLD commands while in the safe state
  supply_timeout_s: 0.05             # no SUPPLY_DATA this long -> the supply set is bounded instead
  late_threshold_s: 0.0005           # a real-time node's frame this much behind its phase is late
  test_permit_timeout_s: 0.05        # no MACHINE_STATUS this long -> no active test permitted
device:                              # the axis' device profile (docs/cia408.md)
  profile: dbc                       # dbc (our DBC node) | cia408 (a CANopen CiA 408 valve)
  dictionary: null                   # cia408: the valve's EDS/DCF (null: dbc/ehfdi_valve.eds)
  node_id: 1                         # cia408: the valve's node id (not 16: our own frames)
  master_node_id: 127                # cia408: the service's heartbeat 0x77F, watched by the valve
  cycle_s: 0.001                     # cia408: SYNC period = runtime.period_s (one sample per SYNC)
  valve_heartbeat_ms: 50
  master_heartbeat_ms: 100
  heartbeat_timeout_s: 0.25          # no valve heartbeat this long -> no samples (comm loss)
  sync_counter_overflow: 16          # 0x1019: SYNC counter 1..16 (0: none)
  sync_window_fraction: 0.5          # cia408: 0x1007 = this part of the cycle (0: no window)
  supply_every_cycles: 10            # supply pressure TPDO3 every 10th SYNC (0: no transducer)
  boot_timeout_s: 2.0                # cia408: NMT reset -> boot-up message at most this long
  sdo_timeout_s: 0.5                 # cia408: an SDO request of the boot answered within this
bus:
  interface: virtual
  channel: ehfdi
  bitrate: 1000000
fdi:                                 # fault detection and isolation (docs/fdi.md), one section per stage
  enabled: true
  variant: adaptive                  # adaptive | fixed | learnt: which thresholds the bus reports (learnt needs normal_behaviour)
  compare_variants: false            # run the variants side by side (ehfdi evaluate sets it; learnt with a table)
  mean_time_between_false_alarms_s: 1.0e6   # the learnt variant's residual CUSUMs are designed for this (docs/normal_behaviour.md)
  normal:                            # the learnt normal-behaviour layer (docs/normal_behaviour.md)
    block_time_constants: 10.0       # block = this many time constants of the slowest reconstruction
    min_blocks: 30                   # a region with fewer learnt blocks abstains
    shift_sigmas: 2.0                # the CUSUMs' design shift of the whitened block mean
    load_edges: [-0.3, 0.0, 0.3]     # load-pressure bands, (A1 P1 - A2 P2) / (A1 Ps)
    speed_edges_m_per_s: [0.005, 0.05]   # speed bands: at rest, slow, fast
    coverage_blocks: 50              # coverage: share of learnt regions among the latest blocks
  normal_behaviour: null             # the learnt table (ehfdi learn writes it into an axis profile)
  regressors:                        # spool model and regressor filter of the batch least squares
    valve_omega_rad_per_s: 628.0     # valve datasheet: spool bandwidth and damping
    valve_damping: 0.7
    filter_rad_per_s: 50.0           # regressor filter H(s) = lam / (s + lam)
  bls:                               # batch least squares and its component decisions
    window_s: 0.3                    # batch least-squares window ...
    force_window_s: 1.0              # ... (force equation: longer, it is less excited)
    hop_s: 0.05                      # a window is solved every hop
    pe_min_leak: 1.0e-3              # persistence-of-excitation levels (lambda_min of the
    pe_min_chambers: 1.0e-4          #   normalised information matrix) below which the
    pe_min_force: 5.0e-3             #   estimate is held
    covariance_inflation: 2.0
    k_sigma: 4.0                     # confidence multiple for alarms and adaptive thresholds
    relative_margin: 0.1
    component_persistence: 3         # consecutive windows before a component alarm
    leak_stability_windows: 8
  residuals:                         # state reconstructions (ARSR) and their thresholds
    arsr_gain_per_s: 200.0
    velocity_arsr_gain_per_s: 50.0
    pressure_noise_band_pa: 25000.0
    velocity_noise_band_m_per_s: 0.002
    velocity_error_bound_m_per_s: 0.005
    persistence_samples: 5           # residual above threshold this many samples -> alarm
  jump:                              # pressure step check
    jump_threshold_pa: 100000.0      # one-sample step in one pressure reading -> sensor bias
    jump_other_ratio: 0.3
    jump_confirm_s: 0.02             # the other channel must stay quiet this long
  stuck:
    stuck_samples: 30
  observers:                         # sensor observer bank (docs/fdi.md, S)
    observer_tau_s: 1.0              # its exponential window
    bias_threshold_pa: 3.0e4         # floor of its pressure bias threshold (k_sigma x learnt scatter if larger)
    observer_null_opening: 0.03      # no bank sample below this spool opening: the widest underlap of realism
  drift:                             # the observer bank's decision
    drift_threshold_m_per_s: 3.0e-4  # floor of its drift threshold (k_sigma x learnt scatter if larger)
    drift_confirm_s: 0.5             # the best significant hypothesis this long -> isolated
    drift_baseline_min_s: 1.0        # bank armed after this much healthy baseline (its samples: moving)
    drift_estimate_tau_s: 5.0        # averaging of the estimates the observer bank uses
  null_shift:                        # the valve's null from the command at rest (docs/fdi.md, "Valve null shift")
    null_window_s: 0.25              # one estimate per this much rest
    null_rest_band_m: 1.0e-4         # at rest: the reading spans less than this (docs/fdi.md: the motion needs < 1/4 of the null set's flow)
    null_settle_windows: 0           # skipped after a move (the span test already rejects a move's tail)
    null_persistence_windows: 2      # beyond the set this many windows in a row -> detected and isolated
    healthy_null_offset: 0.01        # the valve datasheet's null bias, fraction of the spool stroke
  decision:
    isolation_timeout_s: 3.0
    clear_windows: 10                # fault gone from the estimates this many windows -> cleared
    restart_quiet_s: 2.0             # after the start, a withdrawal or an outage: no new alarm while the loop settles
    late_quiet_s: 0.1                # after a late sample: no new alarm, no drift-window sample
  active_tests: on_detection         # on_detection | at_dwell | never: active standstill tests (docs/fdi.md), each needs the machine's permission
  tests:                             # the active standstill tests' timing, excitation, limits and decision (docs/fdi.md)
    hold_settle_s: 0.3               # closed-loop hold at the paused reference before the test
    resume_s: 0.3                    # closed-loop hold after it, before the trajectory resumes
    max_motion_m: 5.0e-4             # a test never moves the reading more than this (abandoned beyond)
    phase_motion_share: 0.8          # the open-loop phases end once the reading has moved this share of it
    null_hold_s: 0.8                 # the valve at its identified null
    flow_step_s: 0.12                # each of the flow step's two steps (out and back) at most
    flow_step_travel_m: 2.0e-4       # the travel the flow step aims at
    pressure_pulse_s: 0.015          # each of the pressure step's two pulses
    pressure_pulse_speed_m_per_s: 0.008   # the speed the pulse aims at
    closed_after_pulse_s: 0.15       # the valve closed after each pulse
    between_steps_s: 0.08            # the valve at null between steps
    integration_window_s: 0.005      # the continuity equations integrated over windows of this length
    pressure_noise_pa: 5.0e3         # the readings' noise (transducer datasheets)
    position_noise_m: 2.0e-6
    distinct_ratio: 0.5              # the runner-up must leave this share of what the best explains unexplained
    significance: 25.0               # a hypothesis must lower the whitened residual sum by this (5 sigma)
    dwell_speed_m_per_s: 1.0e-3      # at_dwell: the reference at rest below this speed ...
    dwell_settle_s: 0.2              # ... for this long
    null_map:                        # the valve's null as commissioning mapped it (defaults: critical centre)
      command: 0.0                   # the identified null command
      conductances_m3_per_s_sqrt_pa: [0.0, 0.0, 0.0, 0.0]   # g_PA, g_AT, g_PB, g_BT
      underlap_width: 0.02
      tolerance: 0.01                # the null's healthy spread about it: the datasheet's 1 % until commissioning maps it
accommodation:                       # fault-compensating control (docs/accommodation.md)
  enabled: true
  confirmed_only: true               # act only on a confirmed isolation (a test, two detectors agreeing)
  ramp_s: 0.3                        # bumpless hand-over: compensation blended in over this
  max_internal_leakage_m3_per_s_pa: 5.0e-11   # maximum tolerable leakage (projection bound)
  max_contamination_fraction: 0.8    # theta_f in [0, this]: beta down to 20 % of its minimum
  leakage_adaptation_rate: 2.0
  identified_band: 0.0               # theta_beta, theta_q held at the batch-LS identification (+-band)
  identified_tau_s: 1.0              # ... which they follow with this time constant after isolation
  position_drift: true               # correct a drifting position reading (offset + rate)
  max_position_correction_m: 0.005   # ... by at most this since the last absolute reference
  drift_hold_m: 0.001                # an unconfirmed drift without a mark: held once its offset reaches this
  reference_mark_m: null             # the axis' reference (index) mark [m], if it has one
  # water (beta above its set) is reported, not compensated: with the margin-designed gains
  # the nominal ARC holds C2 at 0.056 mm median, its Theorem-3 compensation made it 0.118 mm
  # (docs/accommodation.md, "Contamination")
  compensate_water: false
  # the accommodation check (docs/accommodation.md, "The check"): after check_settle_s, the
  # tracking over check_window_s must stay within check_ratio x the pre-detection tracking
  # (mean square averaged over check_baseline_tau_s) or below check_floor_m, else the
  # hypothesis is withdrawn, the fault reported UNKNOWN and the axis held
  check_settle_s: 1.0
  check_window_s: 5.0
  check_ratio: 2.0
  check_floor_m: 1.0e-4
  check_baseline_tau_s: 5.0
realism:
  # What a real axis of this class shows around the datasheet (docs/reference_plant.md,
  # section 5): the sets the campaign draws the simulator's truth from, and the margins the
  # controller and the detectors are designed for (docs/controller.md, docs/fdi.md).
  valve_natural_frequency_rad_per_s: {nominal: 628.0, min: 400.0, max: 800.0}
  valve_damping_ratio: {nominal: 0.7, min: 0.5, max: 0.9}
  pressure_sensor_lag_s: {nominal: 0.0, min: 0.0, max: 0.001}
  supply_pressure_pa: {nominal: 7.0e6, min: 6.65e6, max: 7.35e6}     # +-5 % set point
  supply_droop_at_rated_flow_pa: {nominal: 0.0, min: 0.0, max: 3.0e5}
  supply_ripple_pa: {nominal: 0.0, min: 0.0, max: 5.0e4}
  supply_ripple_hz: {nominal: 150.0, min: 50.0, max: 300.0}         # pump frequency
  static_friction_excess_n: {nominal: 0.0, min: 0.0, max: 30.0}     # static above Coulomb
  stribeck_velocity_m_per_s: {nominal: 0.005, min: 0.002, max: 0.01}
  underlap_flow_fraction: {nominal: 0.0, min: 0.0, max: 0.01}       # null leakage / rated flow
  underlap_width: {nominal: 0.02, min: 0.01, max: 0.03}
  air_fraction: {nominal: 0.0, min: 0.0, max: 0.005}               # at atmospheric pressure
  load_variation_n: {nominal: 0.0, min: 0.0, max: 30.0}
  load_variation_period_s: {nominal: 10.0, min: 5.0, max: 30.0}
  noise_scale: {nominal: 1.0, min: 0.5, max: 2.0}
  position_noise_std_m: 1.0e-6
  pressure_noise_std_pa: 5.0e3
