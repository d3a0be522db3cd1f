# The axes of one machine for `ehfdi service --axes config/axes.yaml` (docs/multi_axis.md).
# Every axis is `base` with its own sections merged on top; `node_id` (1-15) sets its CAN
# ids (SENSOR_DATA 0x180 + id, VALVE_CMD 0x200 + id, ...). At a 1 ms period one axis takes
# 25.8 % of a 1 Mbit/s bus (worst case): three fit one bus (77 %), a fourth needs another
# bus (`bus: {channel: ...}`) or a longer period; the service refuses a bus that does not fit.
base: service.yaml
axes:
  - node_id: 1
  - node_id: 2
    trajectory: {kind: sine, amplitude_m: 0.03, frequency_hz: 0.3, taper_s: 1.0}
