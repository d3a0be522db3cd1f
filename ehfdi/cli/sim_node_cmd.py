"""``ehfdi sim-node``: run the simulated valve node on a bus until SIGINT/SIGTERM."""

import argparse
import sys

from dbc.bus import add_bus_arguments, open_bus
from dbc.codec import Codec
from dbc.config_io import ConfigError
from ehfdi.cli.signals import stop_on_signals
from ehfdi.realtime import add_realtime_argument, realtime_from
from ehfdi.scenario import load_scenario
from sim_node.config import NodeConfig, TimingConfig, load_sim_node_config
from sim_node.faults import ScheduledFault
from sim_node.node import SimNode
from sim_node.params import PlantConfig, load_plant
from sim_node.runtime import NodeRuntime
from sim_node.simulator import Simulator

DEVICE_FAULTS = ("emcy", "heartbeat-stop", "tpdo-drop", "tpdo-stale", "spool-jam")


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "sim-node",
        help="run the simulated servovalve/cylinder node (DBC or CiA 408 profile)",
        description="Run the simulated valve node. Profile dbc: publishes SENSOR_DATA every "
        "period, applies VALVE_CMD (zero-order hold, watchdog to spool centre). Profile "
        "cia408: a CANopen CiA 408 valve (dbc/ehfdi_valve.eds) with NMT, SDO server, the "
        "device state machine, synchronous PDOs on the master's SYNC, heartbeat and EMCY. "
        "Both accept FAULT_INJECT (ehfdi inject). Stops on SIGINT/SIGTERM.",
    )
    p.add_argument("--config", help="sim node YAML (default config/sim_node.yaml)")
    p.add_argument("--scenario", help="scenario name or YAML: scheduled faults, seed, plant overrides")
    p.add_argument("--profile", choices=("dbc", "cia408"), default="dbc",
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
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after this much simulated time (default: run until stopped)")
    add_realtime_argument(p)
    add_bus_arguments(p)
    p.set_defaults(func=run)


def _device_faults(specs: list[str]) -> list[tuple[float, str]]:
    out = []
    for spec in specs:
        kind, _, at = spec.partition("@")
        if kind not in DEVICE_FAULTS:
            raise ConfigError("command line", "--device-fault",
                              f"{kind!r} is not one of {', '.join(DEVICE_FAULTS)}")
        try:
            t = float(at) if at else 0.0
        except ValueError:
            raise ConfigError("command line", "--device-fault", f"{at!r} is not a time in s") from None
        out.append((t, kind))
    return sorted(out)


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
    lockstep = timing.mode == "lockstep"
    # several CiA 408 valves: each one's FAULT_INJECT follows its node id, as in the DBC profile
    per_node = args.profile == "dbc" or args.axes != 1
    node = SimNode(sim, cfg.node, _codec(args.node_id) if per_node else Codec(),
                   lockstep=lockstep)
    max_periods = None
    if args.duration is not None:
        max_periods = round(args.duration / sim.period_s)
    axes = _more_axes(args, cfg.node, load_plant(plant_path), seed, scenario_name, lockstep)
    if args.profile == "cia408":
        return _run_cia408(args, cfg.node.reference_mark_m, [node, *axes], timing,
                           max_periods, cfg.bus)
    if args.device_fault:
        raise ConfigError("command line", "--device-fault", "only with --profile cia408")
    with stop_on_signals() as stop, open_bus(cfg.bus, args) as bus:
        rt = realtime_from(args)
        runtime = NodeRuntime(bus, node, timing, idle=rt.idle if rt is not None else None,
                              axes=axes)
        if rt is not None:
            print(f"sim-node: {rt.describe()}", file=sys.stderr, flush=True)
        print(f"sim-node: {timing.mode} on {bus.channel_info}, period "
              f"{sim.period_s * 1e3:g} ms", file=sys.stderr, flush=True)
        stats = runtime.run(stop, max_periods)
    nodes = [node, *axes]
    print(f"sim-node: stopped at t={sim.t_s:.3f} s, {stats.periods} periods, "
          f"{stats.overruns} overruns, {stats.lockstep_timeouts} lockstep timeouts, "
          f"commands_ok={sum(n.commands_ok for n in nodes)} "
          f"watchdog_trips={sum(n.watchdog_trips for n in nodes)}"
          + (f", rejected {node.receiver.counts}" if not axes else " (all axes)"),
          file=sys.stderr)
    if axes:
        for k, n in enumerate(nodes):
            print(f"sim-node: axis {args.node_id + k}: commands_ok={n.commands_ok} "
                  f"watchdog_trips={n.watchdog_trips}, rejected {n.receiver.counts}",
                  file=sys.stderr)
    return 0


def _codec(node_id: int) -> Codec:
    try:
        return Codec.for_node(node_id)
    except ValueError as exc:
        raise ConfigError("command line", "--node-id", str(exc)) from None


def _more_axes(args: argparse.Namespace, node_cfg: NodeConfig, base: PlantConfig, seed: int,
               scenario_name: str | None, lockstep: bool) -> list[SimNode]:
    """The axes after the first (``--axes``): node ids in sequence, seeds seed + index, the
    first axis's scenario unless ``--axis-scenario`` names another."""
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
        out.append(SimNode(Simulator(plant, axis_seed, schedule), node_cfg, _codec(node_id),
                           lockstep=lockstep))
    return out


def _run_cia408(args: argparse.Namespace, mark_m: float | None, nodes: list[SimNode],
                timing: TimingConfig, max_periods: int | None, bus_cfg: object) -> int:
    """The valve (or ``--axes`` valves, node ids in sequence: each its own bus handle and
    runtime thread, as separate nodes are) until stopped."""
    import threading
    from contextlib import ExitStack

    from sim_node.cia408_runtime import ValveRuntime
    from sim_node.cia408_valve import CiA408Valve

    ids = range(args.node_id, args.node_id + len(nodes))
    if not (ids.start >= 1 and ids.stop - 1 <= 127):
        raise ConfigError("command line", "--node-id", f"{ids.start}..{ids.stop - 1} is "
                          "outside 1..127")
    if args.cycle_ms < 1:
        raise ConfigError("command line", "--cycle-ms", "must be at least 1")
    if args.device_fault and len(nodes) > 1:
        raise ConfigError("command line", "--device-fault", "one valve only (not with --axes)")
    faults = _device_faults(args.device_fault)
    valves = [CiA408Valve(n.sim, node_id, reference_mark_m=mark_m, injector=n)
              for n, node_id in zip(nodes, ids, strict=True)]
    lockstep = timing.mode == "lockstep"
    with stop_on_signals() as stop, ExitStack() as stack:
        runtimes = [ValveRuntime(stack.enter_context(open_bus(bus_cfg, args)),  # type: ignore[arg-type]
                                 v, lockstep=lockstep,
                                 cycle_periods=args.cycle_ms if lockstep else 1,
                                 lockstep_timeout_s=timing.lockstep_timeout_s,
                                 answer_in_time=lockstep)
                    for v in valves]
        channel = runtimes[0].bus.channel_info
        names = f"node {ids.start}" if len(ids) == 1 else f"nodes {ids.start}..{ids.stop - 1}"
        print(f"sim-node: CiA 408 valve, {names}, {timing.mode} on {channel}, plant period "
              f"{valves[0].sim.period_s * 1e3:g} ms", file=sys.stderr, flush=True)
        rt = realtime_from(args, collect_in_slack=False)
        if rt is not None:
            print(f"sim-node: {rt.describe()}", file=sys.stderr, flush=True)
        for r in runtimes:
            r.boot()
        threads = [threading.Thread(target=r.serve, args=(stop, max_periods), daemon=True)
                   for r in runtimes[1:]]
        for th in threads:
            th.start()
        runtimes[0].serve(stop, max_periods, faults)
        stop.set()
        for th in threads:
            th.join()
    for valve, r in zip(valves, runtimes, strict=True):
        v = valve.stats
        print(f"sim-node: {'' if len(valves) == 1 else f'valve {valve.node_id}: '}stopped at "
              f"t={valve.sim.t_s:.3f} s, NMT {valve.nmt_state}, device {valve.state.name}, "
              f"{v.syncs} SYNCs, {v.tpdos_sent} TPDOs, {v.rpdos} RPDOs, {v.emcys} EMCYs, "
              f"{r.stats.overruns} overruns, {r.stats.late_answers} late SYNCs unanswered",
              file=sys.stderr)
    return 0
