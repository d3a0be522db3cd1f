"""``ehfdi sim-node``: run the simulated valve node on a bus until SIGINT/SIGTERM."""

import argparse
import sys

from dbc.bus import add_bus_arguments, open_bus
from dbc.codec import Codec
from ehfdi.cli.signals import stop_on_signals
from ehfdi.scenario import load_scenario
from sim_node.config import TimingConfig, load_sim_node_config
from sim_node.faults import ScheduledFault
from sim_node.node import SimNode
from sim_node.params import load_plant
from sim_node.runtime import NodeRuntime
from sim_node.simulator import Simulator


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "sim-node",
        help="run the simulated servovalve/cylinder node",
        description="Run the simulated valve node: publishes SENSOR_DATA every period, applies "
        "VALVE_CMD (zero-order hold, watchdog to spool centre), accepts FAULT_INJECT. "
        "Stops on SIGINT/SIGTERM after a final NODE_STATUS.",
    )
    p.add_argument("--config", help="sim node YAML (default config/sim_node.yaml)")
    p.add_argument("--scenario", help="scenario name or YAML: scheduled faults, seed, plant overrides")
    p.add_argument("--lockstep", action="store_true",
                   help="advance a period only when the previous sensor frame was answered")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after this much simulated time (default: run until stopped)")
    add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg, plant_path = load_sim_node_config(args.config)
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
    node = SimNode(sim, cfg.node, Codec(), lockstep=timing.mode == "lockstep")
    max_periods = None
    if args.duration is not None:
        max_periods = round(args.duration / sim.period_s)
    with stop_on_signals() as stop, open_bus(cfg.bus, args) as bus:
        runtime = NodeRuntime(bus, node, timing)
        print(f"sim-node: {timing.mode} on {bus.channel_info}, period "
              f"{sim.period_s * 1e3:g} ms", file=sys.stderr, flush=True)
        stats = runtime.run(stop, max_periods)
    print(f"sim-node: stopped at t={sim.t_s:.3f} s, {stats.periods} periods, "
          f"{stats.overruns} overruns, {stats.lockstep_timeouts} lockstep timeouts, "
          f"commands_ok={node.commands_ok} watchdog_trips={node.watchdog_trips}, "
          f"rejected {node.receiver.counts}",
          file=sys.stderr)
    return 0
