"""``ehfdi service``: run the supervisory service on a bus until SIGINT/SIGTERM."""

import argparse
import dataclasses
from typing import TYPE_CHECKING

from dbc.bus_options import add_bus_arguments
from ehfdi.cli.choices import PROFILE_DESCRIPTIONS, PROFILE_NAMES
from ehfdi.cli.help import HelpFormatter, examples
from ehfdi.live_option import add_live_argument
from ehfdi.realtime import add_realtime_argument

if TYPE_CHECKING:
    from service.config import ServiceConfig

EXAMPLES = examples(
    "ehfdi service -i socketcan -c can0 --record run.mcap",
    "ehfdi service --profile cia408 --node-id 5 --cycle-ms 2 -i socketcan -c can0",
    "ehfdi service --axis-profile axis.yaml --duration 600 -i socketcan -c can0",
    "ehfdi service --axes config/axes.yaml --record shift.mcap",
)


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "service",
        help="run the supervisory service (position controller) on a bus",
        description="Run the service: answers every SENSOR_DATA frame with a VALVE_CMD from "
        "the configured controller, supervises the sensor stream (timeout -> safe state with "
        "HOLD commands, lost frames -> degraded) and sends SERVICE_STATUS every 50 ms. "
        "Stops on SIGINT/SIGTERM (or after --duration) with a final HOLD command and "
        "SERVICE_STATUS STOPPING.",
        epilog=EXAMPLES, formatter_class=HelpFormatter,
    )
    p.add_argument("--axis-profile", metavar="PROFILE.yaml",
                   help="the axis profile `ehfdi commission` wrote: its model, gains and "
                   "learnt normal behaviour applied over the service config")
    p.add_argument("--config", help="service YAML (default config/service.yaml)")
    p.add_argument("--profile", choices=PROFILE_NAMES,
                   help="device profile (default: the config's device.profile): "
                   + "; ".join(PROFILE_DESCRIPTIONS.values()))
    p.add_argument("--node-id", type=int, metavar="N",
                   help="the axis's node id (default: the config's device.node_id): dbc, 1-15, "
                   "its CAN ids follow it; cia408, the valve's CANopen node id")
    p.add_argument("--cycle-ms", type=int, metavar="MS",
                   help="cia408: the SYNC cycle (default: the config's device.cycle_s; with "
                   "--axes, of every valve); the service samples once per cycle, its sample "
                   "period becomes the cycle "
                   "(docs/cia408.md, \"Cycle times\")")
    p.add_argument("--controller", choices=("arc", "pid"),
                   help="position controller (default: the config's `controller`)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after this much wall time (default: run until stopped)")
    p.add_argument("--record", metavar="MCAP",
                   help="record every frame, the internals and the decisions to this MCAP file "
                   "(finished on SIGINT/SIGTERM; after SIGKILL `ehfdi replay` recovers all but "
                   "the last ~0.25 s)")
    p.add_argument("--axes", metavar="AXES.yaml",
                   help="drive several axes: each with its node id, config sections and bus "
                   "(docs/multi_axis.md; config/axes.yaml); dbc or cia408 (several valves, "
                   "one SYNC per bus, each booted in turn); one log per axis with --record "
                   "(RUN.mcap -> RUN.axis<N>.mcap); refused if a bus does not fit its axes")
    add_live_argument(p)
    add_realtime_argument(p)
    add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dbc.config_io import ConfigError
    from ehfdi.profiles import get_profile
    from ehfdi.service_run import serve

    if args.axes:
        from ehfdi.cli.service_axes import run_axes

        return run_axes(args)
    cfg = _config(args)
    if args.controller is not None:
        cfg = dataclasses.replace(cfg, controller=args.controller)
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("command line", "--duration", "must be positive")
    if args.profile is not None or args.node_id is not None:
        try:
            cfg = dataclasses.replace(cfg, device=dataclasses.replace(
                cfg.device, profile=args.profile or cfg.device.profile,
                node_id=args.node_id if args.node_id is not None else cfg.device.node_id))
        except ValueError as exc:
            raise ConfigError("command line", "--profile/--node-id", str(exc)) from None
    profile = get_profile(cfg.device.profile)
    if args.cycle_ms is not None:
        if args.cycle_ms < 1:
            raise ConfigError("command line", "--cycle-ms", "must be at least 1 ms")
        cfg = profile.at_cycle(cfg, args.cycle_ms / 1e3)
    profile.codec(cfg)  # ConfigError for a node id the profile has no ids for
    return serve(args, [cfg], several=False)


def _config(args: argparse.Namespace) -> "ServiceConfig":
    """The service config (``--config``) with the axis profile (``--axis-profile``) over it."""
    from ehfdi.axis_profile import load_axis_profile, service_config_with

    profile = load_axis_profile(args.axis_profile) if args.axis_profile else None
    return service_config_with(profile, args.config)
