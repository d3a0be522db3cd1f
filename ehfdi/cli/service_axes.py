"""``ehfdi service --axes FILE``: several axes in one service process (docs/multi_axis.md).

One bus handle per channel of the axes file and one runtime per bus with one driver per
axis (the first bus's runtime in the main thread, the others in threads of their own).
CiA 408 valves: each bus also gets a handle of its own for the SYNC (``send_periodic``,
one SYNC for all its valves, received by the service like any node), every valve is
booted by SDO in turn before the SYNC starts, the first axis of a bus sends the master's
heartbeat; on the way out every valve gets HOLD, then DISABLED (each applied at a SYNC),
the SYNC stops and each valve gets NMT stop."""

import argparse
import dataclasses
import sys
import threading
import time
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

import can

from dbc.bus import open_bus, send_frame
from dbc.config_io import ConfigError
from ehfdi.cli.signals import stop_on_signals
from ehfdi.realtime import realtime_from
from ehfdi.wiring import axis_codec
from service.config import ServiceConfig
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime

if TYPE_CHECKING:
    from service.recording.recorder import McapRecorder


def axis_log(record: str, node_id: int) -> Path:
    p = Path(record)
    return p.with_name(f"{p.stem}.axis{node_id}{p.suffix or '.mcap'}")


def run_axes(args: argparse.Namespace) -> int:
    from ehfdi.axes import load_axes

    if args.cycle_ms is not None and args.cycle_ms < 1:
        raise ConfigError("command line", "--cycle-ms", "must be at least 1 ms")
    cfgs, budgets = load_axes(args.axes, args.cycle_ms / 1e3 if args.cycle_ms else None)
    if args.controller is not None:
        cfgs = [dataclasses.replace(c, controller=args.controller) for c in cfgs]
    profiles = {c.device.profile for c in cfgs}
    if len(profiles) > 1:
        raise ConfigError(args.axes, "device.profile", "one service drives one device "
                          "profile: run a service for the dbc axes and one for the cia408 ones")
    if getattr(args, "channel", None) and len(budgets) > 1:
        raise ConfigError("command line", "--channel", "the axes use several buses: give "
                          "each its channel in the axes file")
    for b in budgets:
        print(f"service: {b.describe()}", file=sys.stderr)
    groups: dict[str, list[ServiceConfig]] = {}
    for c in cfgs:
        groups.setdefault(c.bus.channel, []).append(c)
    recorders: dict[int, McapRecorder | None] = {c.device.node_id: None for c in cfgs}
    if len(groups) > 1 or profiles == {"cia408"}:
        # threads sharing the GIL (one runtime per bus; python-can's SYNC task off
        # SocketCAN): hand it over often
        sys.setswitchinterval(0.0005)
    try:
        with stop_on_signals() as stop, ExitStack() as buses:
            if profiles == {"cia408"}:
                nodes = _serve_cia408(args, groups, recorders, stop, buses)
            else:
                nodes = _serve_dbc(args, groups, recorders, stop, buses)
    finally:
        for n, rec in recorders.items():
            if rec is not None:
                rs = rec.close()
                print(f"service: axis {n} log finished: {rs.written} messages, "
                      f"{rs.dropped} dropped", file=sys.stderr)
    if nodes is None:
        return 1
    for n, node in nodes.items():
        print(f"service: axis {n} stopped at t={node.t_s:.3f} s, samples={node.samples} "
              f"timeouts={node.timeouts} decisions={len(node.fault_history)}, rejected "
              f"{node.rejected}", file=sys.stderr)
    return 0


def _runtimes(args: argparse.Namespace, groups: dict[str, list[ServiceConfig]],
              buses: list[can.BusABC], nodes: dict[int, ServiceNode],
              recorders: "dict[int, McapRecorder | None]") -> list[ServiceRuntime]:
    realtime = realtime_from(args)
    runtimes = [
        ServiceRuntime(bus, nodes[g[0].device.node_id], recorder=recorders[g[0].device.node_id],
                       idle=realtime.idle if realtime is not None else None,
                       axes=[(nodes[c.device.node_id], recorders[c.device.node_id])
                             for c in g[1:]])
        for bus, g in zip(buses, groups.values(), strict=True)]
    if realtime is not None:
        print(f"service: {realtime.describe()}", file=sys.stderr, flush=True)
    return runtimes


def _run_all(runtimes: list[ServiceRuntime], stop: threading.Event,
             duration_s: float | None) -> None:
    threads = [threading.Thread(target=r.run, args=(stop, duration_s), daemon=True)
               for r in runtimes[1:]]
    for t in threads:
        t.start()
    try:
        runtimes[0].run(stop, duration_s)
    finally:  # the others stop too, and are done before their recorders close
        stop.set()
        for t in threads:
            t.join()


def _serve_dbc(args: argparse.Namespace, groups: dict[str, list[ServiceConfig]],
               recorders: "dict[int, McapRecorder | None]", stop: threading.Event,
               stack: ExitStack) -> dict[int, ServiceNode]:
    cfgs = [c for g in groups.values() for c in g]
    nodes = {c.device.node_id: ServiceNode(Pipeline(c), c, axis_codec(c)) for c in cfgs}
    if args.record:
        from service.recording.session import open_recorder

        for c in cfgs:
            n = c.device.node_id
            recorders[n] = open_recorder(axis_log(args.record, n), c, nodes[n].codec,
                                         extra={"mode": "service", "axes": len(cfgs)})
    buses = [stack.enter_context(open_bus(g[0].bus, args)) for g in groups.values()]
    runtimes = _runtimes(args, groups, buses, nodes, recorders)
    print(f"service: {len(cfgs)} axes on {len(buses)} bus(es), period "
          f"{cfgs[0].runtime.period_s * 1e3:g} ms", file=sys.stderr, flush=True)
    _run_all(runtimes, stop, args.duration)
    return nodes


def _serve_cia408(args: argparse.Namespace, groups: dict[str, list[ServiceConfig]],
                  recorders: "dict[int, McapRecorder | None]", stop: threading.Event,
                  stack: ExitStack) -> dict[int, ServiceNode] | None:
    """None when a valve does not boot (the reason printed)."""
    from service.cia408_boot import BootError, boot_on_bus, nmt_stop, start_sync
    from service.cia408_device import CiA408Device

    cfgs = [c for g in groups.values() for c in g]
    buses = [stack.enter_context(open_bus(g[0].bus, args)) for g in groups.values()]
    sync_buses = [stack.enter_context(open_bus(g[0].bus, args)) for g in groups.values()]
    nodes: dict[int, ServiceNode] = {}
    devices: dict[int, CiA408Device] = {}
    for bus, group in zip(buses, groups.values(), strict=True):
        for k, c in enumerate(group):
            n = c.device.node_id
            print(f"service: booting CiA 408 valve {n} on {bus.channel_info}", file=sys.stderr,
                  flush=True)
            try:
                link = boot_on_bus(bus, c.device)
            except BootError as exc:
                print(f"ehfdi: {exc}", file=sys.stderr)
                for b, g in zip(buses, groups.values(), strict=True):  # the ones already up
                    for booted in g:
                        if booted.device.node_id in devices:
                            send_frame(b, *nmt_stop(booted.device.node_id))
                return None
            devices[n] = CiA408Device.from_config(link, c, sync_produced_here=False,
                                                  heartbeat_produced_here=k == 0)
            codec = axis_codec(c, one_of_several=True)
            nodes[n] = ServiceNode(Pipeline(c), c, codec, device=devices[n])
            if args.record:
                from service.recording.session import open_recorder

                recorders[n] = open_recorder(
                    axis_log(args.record, n), c, codec, extra={"mode": "service",
                                                               "axes": len(cfgs)},
                    link=link, sync_produced_here=False, heartbeat_produced_here=k == 0)
    runtimes = _runtimes(args, groups, buses, nodes, recorders)
    syncs = [start_sync(b, g[0].device) for b, g in zip(sync_buses, groups.values(), strict=True)]
    cycle_s = max(g[0].device.cycle_s for g in groups.values())
    print(f"service: {len(cfgs)} CiA 408 valves on {len(buses)} bus(es), SYNC every "
          + ", ".join(f"{g[0].device.cycle_s * 1e3:g} ms" for g in groups.values()),
          file=sys.stderr, flush=True)
    try:
        _run_all(runtimes, stop, args.duration)  # each runtime ends with HOLD commands
        # the SYNC still runs: the valves apply the HOLD, then the DISABLED, at the next
        # SYNCs (what arrives meanwhile is not handled: the logs end at the stop)
        time.sleep(3 * cycle_s)
        for r in runtimes:
            for d in r.drivers:
                assert isinstance(d.node.device, CiA408Device)
                r.send(d.node.device.disable())
        time.sleep(3 * cycle_s)
    finally:
        for s in syncs:
            s.stop()
        for r in runtimes:
            for d in r.drivers:
                assert isinstance(d.node.device, CiA408Device)
                r.send(nmt_stop(d.node.device.link.node_id))
    for n, dev in devices.items():
        emcy = ", ".join(f"0x{e.code:04X}" for e in dev.emergencies) or "none"
        print(f"service: valve {n} state {dev.state.name if dev.state else 'unknown'}, EMCY "
              f"{emcy}, missed cycles {dev.counts.missed_cycles}", file=sys.stderr)
    return nodes
