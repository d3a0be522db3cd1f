"""``ehfdi service``: run the supervisory service on a bus until SIGINT/SIGTERM."""

import argparse
import dataclasses
import sys
import time
from typing import TYPE_CHECKING

from dbc.bus import add_bus_arguments, open_bus
from dbc.codec import Codec
from dbc.config_io import ConfigError
from ehfdi.cli.signals import stop_on_signals
from ehfdi.realtime import add_realtime_argument, realtime_from
from ehfdi.wiring import axis_codec
from service.config import ServiceConfig, at_cycle, load_service_config
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime

if TYPE_CHECKING:
    pass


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
    p.add_argument("--profile", choices=("dbc", "cia408"),
                   help="device profile (default: the config's device.profile): dbc, our DBC "
                   "node; cia408, a CANopen CiA 408 valve booted and cycled by the service "
                   "(device.node_id, device.cycle_s, device.dictionary)")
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
    add_realtime_argument(p)
    add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.axes:
        from ehfdi.cli.service_axes import run_axes

        return run_axes(args)
    cfg = load_service_config(args.config)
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
    if args.cycle_ms is not None:
        if cfg.device.profile != "cia408" or args.cycle_ms < 1:
            raise ConfigError("command line", "--cycle-ms",
                              "needs the cia408 profile and at least 1 ms")
        cfg = at_cycle(cfg, args.cycle_ms / 1e3)
    if cfg.device.profile == "cia408":
        return _run_cia408(args, cfg)
    codec = axis_codec(cfg)
    node = ServiceNode(Pipeline(cfg), cfg, codec)
    recorder = None
    if args.record:
        from service.recording.session import open_recorder

        recorder = open_recorder(args.record, cfg, codec, extra={"mode": "service"})
    try:
        with stop_on_signals() as stop, open_bus(cfg.bus, args) as bus:
            rt = realtime_from(args)
            runtime = ServiceRuntime(bus, node, recorder=recorder,
                                     idle=rt.idle if rt is not None else None)
            if rt is not None:
                print(f"service: {rt.describe()}", file=sys.stderr, flush=True)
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


def _run_cia408(args: argparse.Namespace, cfg: ServiceConfig) -> int:
    """Boot the valve, start the SYNC, run the loop; on the way out HOLD, DISABLED (each
    applied at a SYNC), then the SYNC stops and the valve gets NMT stop."""
    from service.cia408_boot import BootError, boot_on_bus, nmt_stop, start_sync
    from service.cia408_device import CiA408Device

    dev = cfg.device
    with stop_on_signals() as stop, open_bus(cfg.bus, args) as bus, \
            open_bus(cfg.bus, args) as sync_bus:
        print(f"service: booting CiA 408 valve {dev.node_id} on {bus.channel_info}",
              file=sys.stderr, flush=True)
        try:
            link = boot_on_bus(bus, dev)
        except BootError as exc:
            print(f"ehfdi: {exc}", file=sys.stderr)
            return 1
        device = CiA408Device.from_config(link, cfg, sync_produced_here=False)
        codec = Codec()
        node = ServiceNode(Pipeline(cfg), cfg, codec, device=device)
        # python-can's SYNC task is a thread off SocketCAN: let it have the GIL promptly
        sys.setswitchinterval(0.0005)
        recorder = None
        if args.record:
            from service.recording.session import open_recorder

            recorder = open_recorder(args.record, cfg, codec, extra={"mode": "service"},
                                     link=link, sync_produced_here=False)
        rt = realtime_from(args)
        runtime = ServiceRuntime(bus, node, recorder=recorder,
                                 idle=rt.idle if rt is not None else None)
        if rt is not None:
            print(f"service: {rt.describe()}", file=sys.stderr, flush=True)
        sync = start_sync(sync_bus, dev)
        print(f"service: {cfg.controller} on CiA 408 node {dev.node_id}, SYNC every "
              f"{dev.cycle_s * 1e3:g} ms", file=sys.stderr, flush=True)
        try:
            stats = runtime.run(stop, args.duration)  # ends with a HOLD
            # the SYNC still runs: the valve applies the HOLD, then the DISABLED, at the
            # next SYNCs (what arrives meanwhile is not handled: the log ends at the stop)
            time.sleep(3 * dev.cycle_s)
            runtime.send(device.disable())
            time.sleep(3 * dev.cycle_s)
        finally:
            sync.stop()
            runtime.send(nmt_stop(dev.node_id))
            if recorder is not None:
                rs = recorder.close()
                print(f"service: log {args.record} finished: {rs.written} messages, "
                      f"{rs.dropped} dropped", file=sys.stderr)
    emcy = ", ".join(f"0x{e.code:04X}" for e in device.emergencies) or "none"
    print(f"service: stopped at t={node.t_s:.3f} s, samples={node.samples} "
          f"timeouts={node.timeouts} nan_commands={node.nan_commands} "
          f"send_errors={stats.send_errors}, valve state "
          f"{device.state.name if device.state else 'unknown'}, EMCY {emcy}, "
          f"missed cycles {device.counts.missed_cycles}", file=sys.stderr)
    return 0
