# Reference plant: the SIMULATOR's truth (healthy). The service never reads this file.
# A self-consistent single-rod axis of the class simulated in the seed paper
# (load mass, bulk modulus, supply pressure and valve bandwidth as in a published
# Yao-group single-rod setup; areas of a published 25 mm bore test rig).
# See docs/reference_plant.md and docs/plant_model.md. SI units.
mechanics:
  mass_kg: 40.0
  viscous_damping_n_s_per_m: 45.0
  coulomb_friction_n: 52.0
  coulomb_smoothing_m_per_s: 0.005      # F_c tanh(v / this)
  area_head_m2: 4.91e-4                 # A1, bore 25 mm
  area_rod_m2: 2.90e-4                  # A2
  position_min_m: -0.1                  # end stops (x_L = 0 at mid-stroke)
  position_max_m: 0.1
  end_stop_stiffness_n_per_m: 2.0e7
  end_stop_damping_n_s_per_m: 2.0e4
hydraulics:
  volume_head_m3: 1.2e-4                # V_h1 at x_L = 0, incl. hose
  volume_rod_m3: 1.0e-4                 # V_h2 at x_L = 0, incl. hose
  bulk_modulus_pa: 2.0e8
  supply_pressure_pa: 7.0e6
  return_pressure_pa: 0.0
  internal_leakage_m3_per_s_pa: 1.0e-13 # C_tm
  external_leakage_1_m3_per_s_pa: 0.0   # C_em1
  external_leakage_2_m3_per_s_pa: 0.0   # C_em2
  relief_pressure_pa: 8.0e6             # cross-port relief valves, per chamber
  relief_conductance_m3_per_s_pa: 1.0e-9
  cavitation_pressure_pa: 5.0e4         # below this an expanding chamber stops decompressing
  flow_linear_region_pa: 1.0e4          # sqrt flow law regularised below this |dP|
valve:
  flow_gain_1_m3_per_s_sqrt_pa: 8.91e-8 # k_q1: 10 L/min at 3.5 MPa per land, u = 1
  flow_gain_2_m3_per_s_sqrt_pa: 8.91e-8 # k_q2
  natural_frequency_rad_per_s: 628.0
  damping_ratio: 0.7
  command_min: -1.0
  command_max: 1.0
initial:
  position_m: 0.0
  velocity_m_per_s: 0.0
  pressure_head_pa: 2.0e6
  pressure_rod_pa: 3.39e6
sensors:
  position_resolution_m: 1.0e-6
  position_noise_std_m: 1.0e-6
  position_range_m: [-0.12, 0.12]
  pressure_resolution_pa: 1000.0
  pressure_noise_std_pa: 5000.0
  pressure_range_pa: [0.0, 1.0e7]
disturbance:
  sine_amplitude_n: 10.0
  sine_frequency_hz: 0.3
  noise_std_n: 5.0
  noise_bandwidth_hz: 20.0              # first-order low-pass of white noise
timing:
  period_s: 0.001                       # control / bus period
  substeps: 10                          # RK4 steps per period (0.1 ms)
# What a real axis shows beyond the reference model (docs/reference_plant.md section 5;
# equations in docs/plant_model.md, "Realism"). The section and each key are optional; the
# values below are the defaults, every effect "off", and with all of them off the simulator
# is bit-identical to the reference model. Per run they are overridden by a scenario's
# `plant:` section (sim_node/params.py PlantOverrides, same key names; the spool, F_c,
# leakage, supply set point and noise are overridden there too).
realism:
  # R2: first-order lag of the pressure transducers (P1, P2 and the supply reading) [s];
  # 0 = none, in use 0 ... 1e-3, at most 0.01
  pressure_sensor_lag_s: 0.0
  # R3: P_s = P_s0 + ripple - droop x (flow drawn from the supply port) [Pa per m^3/s];
  # 0.3 MPa at the rated flow 1.667e-4 m^3/s is 1.8e9; 0 = stiff supply, at most 1e10
  supply_droop_pa_per_m3_per_s: 0.0
  supply_ripple_pa: 0.0                 # pump ripple amplitude [Pa] (about 5e4); 0 = none
  supply_ripple_hz: 0.0                 # its frequency [Hz] (9 pistons x 25 Hz = 225); <= 1000
  # R4: Stribeck friction (F_c + (F_s - F_c) exp(-(v / v_s)^2)) tanh(v / v_c): static level
  # F_s [N] >= mechanics.coulomb_friction_n (e.g. 80); null = F_c, the smoothed Coulomb law
  static_friction_n: null
  stribeck_velocity_m_per_s: 0.005      # v_s [m/s]; inert while F_s = F_c
  # R5: null underlap: each chamber open to supply and to tank through k_u lambda(x_v) s(dP),
  # lambda = 1 at x_v = 0 falling linearly to 0 at |x_v| = underlap_width.
  # k_u [m^3/(s sqrt(Pa))] per opening, e.g. 1.8e-9 (2 % of k_q); 0 = none, at most 1e-8
  underlap_flow_gain_m3_per_s_sqrt_pa: 0.0
  underlap_width: 0.02                  # [1], normalised spool travel, 0 < width <= 0.5
  # R6: entrained air, volume fraction at atmospheric pressure [1], isothermal, in series
  # with bulk_modulus_pa (normal oil about 0.005); 0 = beta_e constant; at most 0.1
  air_fraction: 0.0
  # R7: external load force on the rod, constant + amplitude sin(2 pi t / period), held over
  # each period and added to the disturbance [N, N, s]
  load_force_n: 0.0
  load_force_amplitude_n: 0.0
  load_force_period_s: 10.0
