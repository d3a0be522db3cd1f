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
