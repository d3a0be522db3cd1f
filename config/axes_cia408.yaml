# Two CiA 408 valves (node ids 1 and 2) driven by one service on one bus, cycled by one
# SYNC (docs/multi_axis.md, "CiA 408"). At 1 ms one valve uses about 45 % of a 1 Mbit/s
# bus, so two need the 2 ms cycle:
#   ehfdi service --axes config/axes_cia408.yaml --cycle-ms 2 [bus options]
#   ehfdi sim-node --profile cia408 --axes 2 [--lockstep --cycle-ms 2] [bus options]
# Each axis is the base config with its own sections on top (any section of a service
# config); the node ids must be 1..15 (each axis's status frames follow its node id).
base: service.yaml
axes:
  - node_id: 1
    device: {profile: cia408}
  - node_id: 2
    device: {profile: cia408}
