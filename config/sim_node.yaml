# The simulated valve node (stand-in for a real valve ECU).
plant: plant.yaml            # relative to this file
scenario: null               # optional scenario name/path: scheduled faults, seed, plant overrides
seed: 1                      # noise seed when no scenario is given
bus:
  interface: virtual         # any python-can interface; override with -i/-c/-b/--bus-kwargs
  channel: ehfdi
  bitrate: 1000000
node:
  watchdog_s: 0.010          # no valid command this long -> spool to centre (fail-safe)
  status_period_s: 0.050     # NODE_STATUS heartbeat
  injection_enabled: true    # accept FAULT_INJECT frames
  max_counter_delta: 3       # E2E: largest accepted counter jump (lost frames)
  supply_period_s: 0.010     # SUPPLY_DATA every 10 ms; 0 = no supply transducer
machine:                     # the machine's controller, which the node stands in for
  test_permit: true          # MACHINE_STATUS TestPermit: the service may run active tests (--no-test-permit)
  period_s: 0.010            # MACHINE_STATUS every 10 ms; 0 = none sent
timing:
  mode: realtime             # realtime | lockstep (--lockstep)
  lockstep_timeout_s: 0.1    # wall time to wait for the command answering a sensor frame
