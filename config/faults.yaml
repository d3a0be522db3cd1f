# Fault catalogue (docs/reference_plant.md, "Fault catalogue"): single faults with their
# reference size and why it is that size.
# kind: the simulator's fault kind (DBC FAULT_INJECT.FaultKind); magnitude in the kind's
# unit (leakage m^3/(s Pa) target value, bulk modulus Pa target value, pressure bias Pa,
# position drift m/s, valve gain factor); ramp_s: 0 = step.
# expected: the isolation result a perfect service reports (DBC FAULT_STATUS.IsolatedFault).
L1:  {kind: INTERNAL_LEAKAGE, magnitude: 5.0e-12, ramp_s: 0.0, expected: INTERNAL_LEAKAGE, description: "internal leakage"}
L2:  {kind: INTERNAL_LEAKAGE, magnitude: 2.0e-11, ramp_s: 0.0, expected: INTERNAL_LEAKAGE, description: "severe internal leakage"}
L1r: {kind: INTERNAL_LEAKAGE, magnitude: 5.0e-12, ramp_s: 4.0, expected: INTERNAL_LEAKAGE, description: "incipient internal leakage (4 s ramp)"}
C1:  {kind: BULK_MODULUS, magnitude: 0.6e8, ramp_s: 0.0, expected: CONTAMINATION_AIR, description: "contamination, air"}
C1r: {kind: BULK_MODULUS, magnitude: 0.6e8, ramp_s: 4.0, expected: CONTAMINATION_AIR, description: "incipient air entrainment (4 s ramp)"}
C2:  {kind: BULK_MODULUS, magnitude: 4.0e8, ramp_s: 0.0, expected: CONTAMINATION_WATER, description: "contamination, water"}
E1:  {kind: EXTERNAL_LEAKAGE_1, magnitude: 3.0e-12, ramp_s: 0.0, expected: EXTERNAL_LEAKAGE_1, description: "external leakage, chamber 1"}
E2:  {kind: EXTERNAL_LEAKAGE_2, magnitude: 3.0e-12, ramp_s: 0.0, expected: EXTERNAL_LEAKAGE_2, description: "external leakage, chamber 2"}
S1:  {kind: P1_BIAS, magnitude: 2.0e5, ramp_s: 0.0, expected: P1_SENSOR_BIAS, description: "P1 sensor bias +0.2 MPa"}
S2:  {kind: P2_BIAS, magnitude: -2.0e5, ramp_s: 0.0, expected: P2_SENSOR_BIAS, description: "P2 sensor bias -0.2 MPa"}
S3:  {kind: POSITION_DRIFT, magnitude: 2.0e-3, ramp_s: 0.0, expected: POSITION_SENSOR_DRIFT, description: "position sensor drift +2 mm/s"}
S4:  {kind: P1_STUCK, ramp_s: 0.0, expected: P1_SENSOR_STUCK, description: "P1 sensor stuck at its value at onset"}
V1:  {kind: VALVE_GAIN, magnitude: 0.6, ramp_s: 0.0, expected: VALVE_GAIN_LOSS, description: "valve flow-gain loss (k_q x 0.6)"}
N1:  {kind: VALVE_NULL_SHIFT, magnitude: 0.03, ramp_s: 0.0, expected: VALVE_NULL_SHIFT, description: "valve null shift, 3 % of the spool stroke"}
