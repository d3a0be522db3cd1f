"""``ehfdi sim-node``: run the simulated valve node on a bus until SIGINT/SIGTERM."""

from __future__ import annotations  # the simulator's types in the signatures: imported to run

import argparse
import dataclasses
import sys
from typing import TYPE_CHECKING

from dbc.bus_options import add_bus_arguments
from ehfdi.cli.choices import DEVICE_FAULTS, PROFILE_NAMES
from ehfdi.cli.help import HelpFormatter, examples
from ehfdi.realtime import add_realtime_argument

if TYPE_CHECKING:
    from ehfdi.profiles import DeviceProfile
    from sim_node.config import SimNodeConfig
    from sim_node.faults import ScheduledFault
    from sim_node.node import SimNode
    from sim_node.params import PlantConfig

EXAMPLES = examples(
    "ehfdi sim-node --scenario L1 -i socketcan -c vcan0",
    "ehfdi sim-node --lockstep --duration 30 -i udp_multicast -c 239.74.163.2",
    "ehfdi sim-node --profile cia408 --node-id 5 --device-fault spool-jam@12 -i socketcan -c vcan0",
    "ehfdi sim-node --axes 3 --axis-scenario 2=C1 --scenario healthy -i socketcan -c vcan0",
)


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "sim-node",
        help="run the simulated servovalve/cylinder node (DBC or CiA 408 profile)",
        description="Run the simulated valve node. Profile dbc: publishes SENSOR_DATA every "
        "period, applies VALVE_CMD (zero-order hold, watchdog to spool centre). Profile "
        "cia408: a CANopen CiA 408 valve (dbc/ehfdi_valve.eds) with NMT, SDO server, the "
        "device state machine, synchronous PDOs on the master's SYNC, heartbeat and EMCY. "
        "Both accept FAULT_INJECT (ehfdi inject). Stops on SIGINT/SIGTERM.",
        epilog=EXAMPLES, formatter_class=HelpFormatter,
    )
    p.add_argument("--config", help="sim node YAML (default config/sim_node.yaml)")
    p.add_argument("--scenario", help="scenario name or YAML: scheduled faults, seed, plant overrides")
    p.add_argument("--profile", choices=PROFILE_NAMES, default="dbc",
                   help="device profile (default dbc)")
    p.add_argument("--node-id", type=int, default=1, metavar="N",
                   help="the node id (default 1): dbc, 1-15, the CAN ids follow it (the first "
                   "axis's with --axes); cia408, the CANopen node id")
    p.add_argument("--axes", type=int, default=1, metavar="N",
                   help="simulate N axes, node ids --node-id .. --node-id+N-1 (1-15), each its "
                   "own plant (seed + axis index) on the same bus and period (cia408: N valves "
                   "on the master's one SYNC)")
    p.add_argument("--axis-scenario", action="append", default=[], metavar="ID=SCENARIO",
                   help="with --axes: this node id runs this scenario instead (repeatable)")
    p.add_argument("--cycle-ms", type=int, default=1, metavar="MS",
                   help="cia408 lockstep: plant periods integrated per SYNC (default 1)")
    p.add_argument("--device-fault", action="append", default=[], metavar="KIND@T",
                   help="cia408: the valve's own fault from simulated time T s on; KIND one of "
                   f"{', '.join(DEVICE_FAULTS)} (spool-jam sticks the spool where it is); "
                   "repeatable")
    p.add_argument("--lockstep", action="store_true",
                   help="advance only when the peer answered (dbc: the sensor frame; cia408: "
                   "the next SYNC)")
    p.add_argument("--test-permit", action=argparse.BooleanOptionalAction, default=None,
                   help="as the machine's controller, permit the service's active standstill "
                   "tests (MACHINE_STATUS TestPermit; default: the config's machine.test_permit, "
                   "true); SIGUSR1 toggles it while the node runs (kill -USR1 PID)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after this much simulated time (default: run until stopped)")
    add_realtime_argument(p)
    add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dbc.config_io import ConfigError
    from ehfdi.cli.signals import on_sigusr1
    from ehfdi.profiles import PROFILES, get_profile
    from ehfdi.scenario import load_scenario
    from sim_node.config import TimingConfig, load_sim_node_config
    from sim_node.node import SimNode
    from sim_node.params import load_plant
    from sim_node.simulator import Simulator

    cfg, plant_path = load_sim_node_config(args.config)
    if args.test_permit is not None:
        cfg = dataclasses.replace(cfg, machine=dataclasses.replace(cfg.machine,
                                                                   test_permit=args.test_permit))
    plant = load_plant(plant_path)
    scenario_name = args.scenario or cfg.scenario
    seed: int = cfg.seed
    schedule: tuple[ScheduledFault, ...] = ()
    if scenario_name:
        scenario = load_scenario(scenario_name)
        plant = plant.with_overrides(scenario.plant)
        seed, schedule = scenario.seed, scenario.schedule()
    timing = TimingConfig("lockstep", cfg.timing.lockstep_timeout_s) if args.lockstep else cfg.timing
    sim = Simulator(plant, seed, schedule)
    lockstep = timing.mode == "lockstep"
    profile = get_profile(args.profile)
    if args.device_fault and not profile.device_faults:
        raise ConfigError("command line", "--device-fault", "only with --profile " + " or ".join(
            name for name, p in PROFILES.items() if p.device_faults))
    node = SimNode(sim, cfg.node, profile.sim_codec(args.node_id, args.axes), lockstep=lockstep,
                   machine=cfg.machine)
    max_periods = None
    if args.duration is not None:
        max_periods = round(args.duration / sim.period_s)
    axes = _more_axes(args, cfg, load_plant(plant_path), seed, scenario_name, lockstep, profile)
    nodes = [node, *axes]
    period = (f"MACHINE_STATUS every {cfg.machine.period_s * 1e3:g} ms"
              if cfg.machine.period_s > 0 else "no MACHINE_STATUS")
    print(f"sim-node: as the machine, active tests {_permitted(cfg.machine.test_permit)} "
          f"({period}; SIGUSR1 toggles)", file=sys.stderr, flush=True)
    with on_sigusr1(lambda: toggle_test_permit(nodes)):
        return profile.run_sim_node(args, cfg, nodes, timing, max_periods)


def _permitted(permit: bool) -> str:
    return "permitted" if permit else "not permitted"


def toggle_test_permit(nodes: list[SimNode]) -> None:
    """The machine's permission for active tests, withdrawn where granted and granted where
    withdrawn, on every axis (from each one's next MACHINE_STATUS on)."""
    for n in nodes:
        n.machine.permit = not n.machine.permit
    print(f"sim-node: as the machine, active tests {_permitted(nodes[0].machine.permit)}",
          file=sys.stderr, flush=True)


def _more_axes(args: argparse.Namespace, cfg: SimNodeConfig, base: PlantConfig, seed: int,
               scenario_name: str | None, lockstep: bool,
               profile: DeviceProfile) -> list[SimNode]:
    """The axes after the first (``--axes``): node ids in sequence, seeds seed + index, the
    first axis's scenario unless ``--axis-scenario`` names another."""
    from dbc.config_io import ConfigError
    from ehfdi.scenario import load_scenario
    from sim_node.node import SimNode
    from sim_node.simulator import Simulator

    if args.axes < 1:
        raise ConfigError("command line", "--axes", "need at least one axis")
    ids = range(args.node_id, args.node_id + args.axes)
    per_axis: dict[int, str] = {}
    for item in args.axis_scenario:
        key, sep, name = item.partition("=")
        if not sep or not key.strip().isdigit() or int(key) not in ids:
            raise ConfigError("command line", "--axis-scenario",
                              f"{item!r}: expected ID=SCENARIO with ID one of {ids.start}.."
                              f"{ids.stop - 1}")
        per_axis[int(key)] = name
    if args.node_id in per_axis:
        raise ConfigError("command line", "--axis-scenario",
                          "the first axis runs --scenario")
    out = []
    for index, node_id in enumerate(ids[1:], 1):
        name = per_axis.get(node_id, scenario_name)
        plant, axis_seed = base, seed + index
        schedule: tuple[ScheduledFault, ...] = ()
        if name:
            sc = load_scenario(name)
            plant, axis_seed, schedule = base.with_overrides(sc.plant), sc.seed + index, sc.schedule()
        out.append(SimNode(Simulator(plant, axis_seed, schedule), cfg.node,
                           profile.sim_codec(node_id, args.axes), lockstep=lockstep,
                           machine=cfg.machine))
    return out
