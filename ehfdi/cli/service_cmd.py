"""``ehfdi service``: run the supervisory service on a bus until SIGINT/SIGTERM."""

import argparse
import dataclasses
import sys

from dbc.bus import add_bus_arguments, open_bus
from dbc.codec import Codec
from dbc.config_io import ConfigError
from ehfdi.cli.signals import stop_on_signals
from service.config import load_service_config
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "service",
        help="run the supervisory service (position controller) on a bus",
        description="Run the service: answers every SENSOR_DATA frame with a VALVE_CMD from "
        "the configured controller, supervises the sensor stream (timeout -> safe state with "
        "HOLD commands, lost frames -> degraded) and sends SERVICE_STATUS every 50 ms. "
        "Stops on SIGINT/SIGTERM (or after --duration) with a final HOLD command and "
        "SERVICE_STATUS STOPPING.",
    )
    p.add_argument("--config", help="service YAML (default config/service.yaml)")
    p.add_argument("--controller", choices=("arc", "pid"),
                   help="position controller (default: the config's `controller`)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after this much wall time (default: run until stopped)")
    p.add_argument("--record", metavar="MCAP",
                   help="record every frame, the internals and the decisions to this MCAP file "
                   "(finished on SIGINT/SIGTERM; after SIGKILL `ehfdi replay` recovers all but "
                   "the last ~0.25 s)")
    add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_service_config(args.config)
    if args.controller is not None:
        cfg = dataclasses.replace(cfg, controller=args.controller)
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("command line", "--duration", "must be positive")
    codec = Codec()
    node = ServiceNode(Pipeline(cfg), cfg, codec)
    recorder = None
    if args.record:
        from service.recording.session import open_recorder

        # the recorder's forwarder thread (it pickles batches for the writer process)
        # shares the GIL with the loop: hand it over often
        sys.setswitchinterval(0.0005)
        recorder = open_recorder(args.record, cfg, codec, extra={"mode": "service"})
    try:
        with stop_on_signals() as stop, open_bus(cfg.bus, args) as bus:
            runtime = ServiceRuntime(bus, node, recorder=recorder)
            print(f"service: {cfg.controller} on {bus.channel_info}, period "
                  f"{cfg.runtime.period_s * 1e3:g} ms"
                  + (f", recording to {args.record}" if args.record else ""),
                  file=sys.stderr, flush=True)
            stats = runtime.run(stop, args.duration)
    finally:
        if recorder is not None:
            rs = recorder.close()
            print(f"service: log {args.record} finished: {rs.written} messages, "
                  f"{rs.dropped} dropped", file=sys.stderr)
    print(f"service: stopped at t={node.t_s:.3f} s, samples={node.samples} "
          f"timeouts={node.timeouts} nan_commands={node.nan_commands} "
          f"send_errors={stats.send_errors}, rejected {node.rejected}", file=sys.stderr)
    return 0
