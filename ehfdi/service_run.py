"""The live service's one run (``ehfdi service``, one axis or an axes file's): one bus
handle per channel, the device profile's devices started on each (the CiA 408 boot by SDO,
each valve in turn), one runtime per bus with one driver per axis (the first bus's runtime
in the main thread, the others in threads of their own), the profile's cycle source
started per bus (the CiA 408 SYNC on a handle of its own), the loop until SIGINT/SIGTERM
or the duration, then the profile's way out (CiA 408: HOLD, DISABLED, the SYNC stopped, NMT
stop). One axis is the case N = 1; only the lines printed differ (one axis: its log and
its figures; several: one log per axis, ``RUN.axis<N>.mcap``)."""

import argparse
import sys
import threading
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

import can

from dbc.bus import open_bus
from dbc.config_io import ConfigError
from ehfdi.cli.signals import stop_on_signals
from ehfdi.live_option import live_from, live_url
from ehfdi.profiles import DeviceProfile, DeviceStartError, get_profile
from ehfdi.realtime import realtime_from
from service.config import ServiceConfig
from service.device import DevicePort
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime

if TYPE_CHECKING:
    from dbc.codec import Codec
    from service.recording.live import LiveAddress
    from service.recording.recorder import McapRecorder

Groups = list[list[ServiceConfig]]
"""The axes of each bus, in the order of their channels' first appearance."""


def axis_log(record: str, node_id: int) -> Path:
    """``RUN.mcap`` -> ``RUN.axis<node id>.mcap``."""
    p = Path(record)
    return p.with_name(f"{p.stem}.axis{node_id}{p.suffix or '.mcap'}")


def serve(args: argparse.Namespace, cfgs: Sequence[ServiceConfig], *, several: bool) -> int:
    """Run the axes ``cfgs`` (``several``: from an axes file) until stopped; the exit code
    (1 when a device did not start)."""
    names = {c.device.profile for c in cfgs}
    if len(names) > 1:
        raise ConfigError(args.axes or "config", "device.profile", "one service drives one "
                          "device profile: run a service for the axes of each of "
                          + ", ".join(sorted(names)))
    profile = get_profile(cfgs[0].device.profile)
    groups: dict[str, list[ServiceConfig]] = {}
    for c in cfgs:
        groups.setdefault(c.bus.channel, []).append(c)
    if len(groups) > 1 or profile.cycle_thread:
        # threads sharing the GIL (one runtime per bus; python-can's SYNC task off
        # SocketCAN): hand it over often
        sys.setswitchinterval(0.0005)
    live = live_from(args, several)
    recorders: dict[int, McapRecorder | None] = {c.device.node_id: None for c in cfgs}
    try:
        with stop_on_signals() as stop, ExitStack() as stack:
            ran = _serve(args, profile, list(groups.values()), recorders, stop, stack, several,
                         live)
    finally:
        for n, rec in recorders.items():
            if rec is not None:
                rs = rec.close()
                which = f"axis {n} log" if several else (f"log {args.record}" if args.record
                                                         else "live view")
                print(f"service: {which} finished: {rs.written} messages, "
                      f"{rs.dropped} dropped", file=sys.stderr)
    if ran is None:
        return 1
    nodes, runtimes = ran
    _report(profile, nodes, runtimes, several)
    return 0


def _serve(args: argparse.Namespace, profile: DeviceProfile, groups: Groups,
           recorders: "dict[int, McapRecorder | None]", stop: threading.Event,
           stack: ExitStack, several: bool, live: "LiveAddress | None"
           ) -> tuple[dict[int, ServiceNode], list[ServiceRuntime]] | None:
    """None when a device did not start (the reason printed, the started ones let go)."""
    buses = [stack.enter_context(open_bus(g[0].bus, args)) for g in groups]
    nodes = _start(args, profile, groups, buses, recorders, several, live)
    if nodes is None:
        return None
    runtimes = _runtimes(args, groups, buses, nodes, recorders)

    def handle_for(group: list[ServiceConfig]) -> Callable[[], can.BusABC]:
        return lambda: stack.enter_context(open_bus(group[0].bus, args))

    stops = [profile.start_cycle(handle_for(g), g) for g in groups]
    print(f"service: {profile.run_message(groups, [b.channel_info for b in buses], several)}"
          + (f", recording to {args.record}" if args.record and not several else ""),
          file=sys.stderr, flush=True)
    cfgs = [c for g in groups for c in g]
    try:
        _run_all(runtimes, stop, args.duration)  # each runtime ends with HOLD commands
        profile.wind_down(runtimes, cfgs)
    finally:
        for s in stops:
            s()
        profile.release(runtimes)
    return nodes, runtimes


def _start(args: argparse.Namespace, profile: DeviceProfile, groups: Groups,
           buses: list[can.BusABC], recorders: "dict[int, McapRecorder | None]",
           several: bool, live: "LiveAddress | None") -> dict[int, ServiceNode] | None:
    """Every axis's device started, its node built and its log opened (and served live:
    one axis only)."""
    nodes: dict[int, ServiceNode] = {}
    started: list[list[DevicePort]] = []
    axes = sum(len(g) for g in groups)
    for bus, group in zip(buses, groups, strict=True):
        codecs = [profile.codec(c, one_of_several=several) for c in group]
        devices: list[DevicePort] = []
        started.append(devices)
        try:
            profile.start_devices(bus, group, codecs, devices)
        except DeviceStartError as exc:
            print(f"ehfdi: {exc}", file=sys.stderr)
            for b, devs in zip(buses, started, strict=False):  # the ones already up
                profile.abandon(b, devs)
            return None
        for c, codec, device in zip(group, codecs, devices, strict=True):
            n = c.device.node_id
            nodes[n] = ServiceNode(Pipeline(c), c, codec, device)
            if args.record or live is not None:
                recorders[n] = _recorder(args.record, c, codec, profile, device, axes, several,
                                         live)
    return nodes


def _recorder(record: str | None, c: ServiceConfig, codec: "Codec", profile: DeviceProfile,
              device: DevicePort, axes: int, several: bool,
              live: "LiveAddress | None") -> "McapRecorder":
    """One axis's recorder: its log (``record``, None: none) and the live view."""
    from service.recording.session import open_recorder

    extra: dict[str, object] = {"mode": "service"}
    if several:
        extra["axes"] = axes
    path = (axis_log(record, c.device.node_id) if several else record) if record else None
    rec = open_recorder(path, c, codec, extra, extension=profile.log_extension(c, device, codec),
                        live=live)
    if live is not None:
        print(f"service: live view on {live_url(live.host, rec.live_port)}", file=sys.stderr,
              flush=True)
    return rec


def _runtimes(args: argparse.Namespace, groups: Groups, buses: list[can.BusABC],
              nodes: dict[int, ServiceNode],
              recorders: "dict[int, McapRecorder | None]") -> list[ServiceRuntime]:
    realtime = realtime_from(args)
    runtimes = [
        ServiceRuntime(bus, nodes[g[0].device.node_id], recorder=recorders[g[0].device.node_id],
                       idle=realtime.idle if realtime is not None else None,
                       axes=[(nodes[c.device.node_id], recorders[c.device.node_id])
                             for c in g[1:]])
        for bus, g in zip(buses, groups, strict=True)]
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


def _report(profile: DeviceProfile, nodes: dict[int, ServiceNode],
            runtimes: list[ServiceRuntime], several: bool) -> None:
    if not several:
        node = next(iter(nodes.values()))
        state = profile.device_state(node.device)
        print(f"service: stopped at t={node.t_s:.3f} s, samples={node.samples} "
              f"timeouts={node.timeouts} nan_commands={node.nan_commands} "
              f"send_errors={runtimes[0].stats.send_errors}, "
              + (f"valve {state}" if state is not None else f"rejected {node.rejected}"),
              file=sys.stderr)
        return
    for n, node in nodes.items():
        print(f"service: axis {n} stopped at t={node.t_s:.3f} s, samples={node.samples} "
              f"timeouts={node.timeouts} decisions={len(node.fault_history)}, rejected "
              f"{node.rejected}", file=sys.stderr)
        state = profile.device_state(node.device)
        if state is not None:
            print(f"service: valve {n} {state}", file=sys.stderr)
