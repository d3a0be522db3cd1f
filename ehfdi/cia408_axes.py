"""Several CiA 408 valves driven by one service on one bus, in lockstep in one process
(``ehfdi demo --axes N --profile cia408``; docs/multi_axis.md, "CiA 408").

The bus has one SYNC producer and one master heartbeat, whatever the number of valves: the
loop sends the SYNC and hands it to the service's runtime as received (as the SYNC of
``ehfdi service``'s ``send_periodic`` reaches its receiving handle), which gives it to
every valve's device (``ServiceRuntime``'s shared ids); only the first axis's device sends
the master's heartbeat. Each valve has its own bus handle and runtime (a real valve is a node of its
own), its own plant, and its node id's COB-IDs; each service axis its pipeline, its status
frames on its node id's DBC ids, and its log."""

import dataclasses
import math
import os
import sys
import threading
import time
from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

import can

from dbc.bus import BusConfig, open_bus
from dbc.codec import Codec
from dbc.config_io import ConfigError
from ehfdi.demo import DemoSummary, _summary_cia408, _Truth
from ehfdi.scenario import Scenario
from ehfdi.wiring import axis_codec, build_axis
from service.cia408_boot import boot_on_bus, sync_messages
from service.cia408_device import CiA408Device, ValveLink
from service.config import ServiceConfig
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime
from sim_node.cia408_runtime import ValveRuntime
from sim_node.cia408_valve import CiA408Valve
from sim_node.node import SimNode

if TYPE_CHECKING:
    from service.recording.recorder import McapRecorder


def run_axes_cia408(scenarios: Sequence[Scenario], services: Sequence[ServiceConfig], *,
                    channel: str | None = None, progress: bool = False,
                    record_dir: Path | None = None,
                    records: Sequence[Path | None] | None = None) -> list[DemoSummary]:
    """``scenarios[i]`` simulated as the CiA 408 valve ``services[i].device.node_id``, all
    on one virtual bus at the first config's SYNC cycle, the run as long as the first
    scenario. ConfigError when the axes do not fit the bus or do not share one SYNC
    (``ehfdi.axes.check_axes``). Summaries per axis; logs ``record_dir/axis<node id>.mcap``
    (or ``records[i]``, None: not recorded)."""
    from ehfdi.axes import check_axes

    if len(scenarios) != len(services) or not scenarios:
        raise ValueError("one scenario per service config, at least one")
    if any(c.device.profile != "cia408" for c in services):
        raise ConfigError("axes", "device.profile", "every axis must be a cia408 one here")
    bus_cfg = BusConfig("virtual", channel or f"ehfdi-408-axes-{os.getpid()}-{id(services)}", 0)
    cfgs = [dataclasses.replace(c, bus=dataclasses.replace(c.bus, channel=bus_cfg.channel))
            for c in services]
    check_axes(cfgs, "axes")
    duration = scenarios[0].duration_s
    axes = [build_axis(dataclasses.replace(sc, duration_s=duration), service=cfg)
            for sc, cfg in zip(scenarios, cfgs, strict=True)]
    dev0 = cfgs[0].device
    sim0 = axes[0].sim
    cycle = round(dev0.cycle_s / sim0.period_s)  # plant periods per SYNC cycle
    if cycle < 1 or not math.isclose(cycle * sim0.period_s, dev0.cycle_s):
        raise ConfigError("axes", "device.cycle_s", f"{dev0.cycle_s} s is not a whole number "
                          f"of the node's {sim0.period_s} s periods")
    several = len(axes) > 1  # then the status frames and FAULT_INJECT follow the node id
    valves = [CiA408Valve(a.sim, a.service_cfg.device.node_id,
                          reference_mark_m=a.node_cfg.reference_mark_m,
                          injector=SimNode(a.sim, a.node_cfg,
                                           axis_codec(a.service_cfg, one_of_several=several),
                                           lockstep=True))
              for a in axes]
    truths = [_Truth(a.periods) for a in axes]
    if records is None:
        records = [record_dir / f"axis{c.device.node_id}.mcap" if record_dir is not None
                   else None for c in cfgs]
    clock = time.monotonic
    t0 = clock()
    with ExitStack() as stack:
        valve_buses = [stack.enter_context(open_bus(bus_cfg)) for _ in valves]
        svc_bus = stack.enter_context(open_bus(bus_cfg))
        vrts = [ValveRuntime(b, v, lockstep=True, cycle_periods=cycle)
                for b, v in zip(valve_buses, valves, strict=True)]
        links = _boot(vrts, svc_bus, cfgs)
        svcs: list[ServiceNode] = []
        recorders: list[McapRecorder | None] = []
        for k, (a, link, rec) in enumerate(zip(axes, links, records, strict=True)):
            device = CiA408Device.from_config(link, a.service_cfg, sync_produced_here=False,
                                              heartbeat_produced_here=k == 0)
            codec = axis_codec(a.service_cfg, one_of_several=several)
            svcs.append(ServiceNode(Pipeline(a.service_cfg), a.service_cfg, codec,
                                    device=device))
            recorders.append(None if rec is None else _recorder(rec, a.service_cfg, codec, link,
                                                                a.scenario, k == 0))
        srt = ServiceRuntime(svc_bus, svcs[0], lambda: sim0.t_s, recorder=recorders[0],
                             axes=list(zip(svcs[1:], recorders[1:], strict=True)))
        syncs = sync_messages(dev0.sync_counter_overflow)
        k = n_syncs = 0
        periods = axes[0].periods
        while k < periods:
            sync = syncs[n_syncs % len(syncs)]  # the SYNC of this cycle: to the valves,
            svc_bus.send(sync)
            srt.dispatch(sync)  # and looped back to the service's axes
            n_syncs += 1
            for vrt in vrts:
                vrt.pump_pending()  # each valve answers with its TPDOs
            srt.serve_pending()  # the SYNC to every axis, then the RPDOs answering
            for vrt in vrts:
                vrt.pump_pending()  # kept for the next SYNC
            for _ in range(min(cycle, periods - k)):
                for truth, a, vrt in zip(truths, axes, vrts, strict=True):
                    truth.take(k, a.sim, a.trajectory)
                    vrt.step_period()
                k += 1
            if progress and k % 2000 < cycle:
                print(f"\r  t = {sim0.t_s:6.2f} / {duration:g} s, {len(axes)} valves", end="",
                      file=sys.stderr, flush=True)
        srt.stop()
        for d, svc in zip(srt.drivers, svcs, strict=True):
            assert isinstance(svc.device, CiA408Device)
            d.send(svc.device.disable())
    dropped = [r.close().dropped if r is not None else 0 for r in recorders]
    if progress:
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr)
    wall = clock() - t0
    return [_summary_cia408(a, truth, vrt, valve, svc, wall, rec, d)
            for a, truth, vrt, valve, svc, rec, d in zip(axes, truths, vrts, valves, svcs,
                                                          records, dropped, strict=True)]


def _boot(vrts: list[ValveRuntime], svc_bus: can.BusABC,
          cfgs: Sequence[ServiceConfig]) -> list[ValveLink]:
    """Power the valves on and boot each by SDO in turn, while a thread serves their buses
    (canopen's SDO client waits for the answers)."""
    for vrt in vrts:
        vrt.boot()
    booted = threading.Event()

    def serve() -> None:
        while not booted.is_set():
            idle = True
            for vrt in vrts:
                msg = vrt.bus.recv(timeout=0.0)
                if msg is not None:
                    vrt.handle_message(msg)
                    idle = False
            if idle:
                time.sleep(0.001)

    server = threading.Thread(target=serve, name="valves-boot", daemon=True)
    server.start()
    try:
        return [boot_on_bus(svc_bus, c.device) for c in cfgs]
    finally:
        booted.set()
        server.join()


def _recorder(path: Path, cfg: ServiceConfig, codec: Codec, link: ValveLink,
              scenario: Scenario, heartbeat_here: bool) -> "McapRecorder":
    from service.recording.session import open_recorder

    return open_recorder(path, cfg, codec, extra={
        "scenario": scenario.name, "seed": scenario.seed, "mode": "lockstep",
        "fault_onset_s": min((f.onset_s for f in scenario.schedule()), default="none")},
        link=link, sync_produced_here=False,
        heartbeat_produced_here=heartbeat_here, lossless=True)
