"""The CANopen CiA 408 profile (docs/cia408.md): the service boots each valve by NMT and
SDO (``service/cia408_boot.py``), produces the SYNC that cycles it (one SYNC per bus,
``send_periodic`` on a bus handle of its own), sends the master's heartbeat from the first
axis of a bus, and on the way out sends HOLD, then DISABLED (each applied at a SYNC), then
stops the SYNC and sends NMT stop. The simulated side is the simulated valve
(``sim_node/cia408_valve.py``) in its runtime (``sim_node/cia408_runtime.py``)."""

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from typing import TYPE_CHECKING, ClassVar

import can
from cantools.database.can import Database

from dbc import cia408 as co
from dbc.bus import BusConfig, open_bus, send_frame
from dbc.codec import Codec
from dbc.config_io import ConfigError
from dbc.database import load_database
from ehfdi.cli.signals import stop_on_signals
from ehfdi.frame_load import SERVICE_MESSAGES, MessageLoad, frame_load, message_loads
from ehfdi.profiles.base import DemoSide, DeviceProfile, DeviceStartError, NodeFigures, node_codec
from ehfdi.realtime import realtime_from
from service.cia408_boot import BootError, boot_on_bus, nmt_stop, start_sync, sync_messages
from service.cia408_device import CiA408Device, ValveLink
from service.config import DeviceConfig, ServiceConfig, at_cycle
from service.device import DevicePort
from sim_node.config import SimNodeConfig, TimingConfig

if TYPE_CHECKING:  # (the service's and the simulator's heavy modules: only where run)
    from ehfdi.wiring import Axis
    from service.recording.reader import Log
    from service.recording.session import LogExtension
    from service.runtime import ServiceRuntime
    from sim_node.cia408_runtime import ValveRuntime
    from sim_node.node import SimNode

DEVICE_FAULTS = ("emcy", "heartbeat-stop", "tpdo-drop", "tpdo-stale", "spool-jam")


def cia408_loads(db: Database, bitrate: float, cycle_ms: float,
                 node_id: int = 1, device: DeviceConfig | None = None) -> dict[str, MessageLoad]:
    """One valve's frames as the service configures it (``ehfdi/bus_budget.py``'s module
    doc) with ``device``'s settings (default: the service config's defaults), plus the
    service's own messages of ``db``."""
    dev = device if device is not None else DeviceConfig(profile="cia408", node_id=node_id,
                                                         cycle_s=cycle_ms / 1e3)
    node_id = dev.node_id
    od = co.load_dictionary(node_id)
    size = {m: co.pdo_layout(od, m).struct.size
            for m in (co.RPDO1_MAP, co.TPDO1_MAP, co.TPDO2_MAP, co.TPDO3_MAP)}
    loads = {
        "SYNC": frame_load(co.SYNC_COB_ID, 1 if dev.sync_counter_overflow else 0, cycle_ms,
                           bitrate),
        "RPDO1": frame_load(co.RPDO1_BASE + node_id, size[co.RPDO1_MAP], cycle_ms, bitrate),
        "TPDO1": frame_load(co.TPDO1_BASE + node_id, size[co.TPDO1_MAP], cycle_ms, bitrate),
        "TPDO2": frame_load(co.TPDO2_BASE + node_id, size[co.TPDO2_MAP], cycle_ms, bitrate),
        "TPDO3": frame_load(co.TPDO3_BASE + node_id, size[co.TPDO3_MAP],
                            cycle_ms * dev.supply_every_cycles, bitrate),
        "HEARTBEAT_VALVE": frame_load(co.HEARTBEAT_BASE + node_id, 1, dev.valve_heartbeat_ms,
                                      bitrate),
        "HEARTBEAT_SERVICE": frame_load(co.HEARTBEAT_BASE + dev.master_node_id, 1,
                                        dev.master_heartbeat_ms, bitrate),
    }
    dbc_loads = message_loads(db, bitrate)
    loads.update({name: dbc_loads[name] for name in SERVICE_MESSAGES if name in dbc_loads})
    return loads


def device_faults(specs: list[str]) -> list[tuple[float, str]]:
    """``--device-fault KIND@T`` as (time, kind), in time order."""
    out = []
    for spec in specs:
        kind, _, at = spec.partition("@")
        if kind not in DEVICE_FAULTS:
            raise ConfigError("command line", "--device-fault",
                              f"{kind!r} is not one of {', '.join(DEVICE_FAULTS)}")
        try:
            t = float(at) if at else 0.0
        except ValueError:
            raise ConfigError("command line", "--device-fault",
                              f"{at!r} is not a time in s") from None
        out.append((t, kind))
    return sorted(out)


def _valve(device: DevicePort) -> CiA408Device:
    assert isinstance(device, CiA408Device)
    return device


class CiA408Profile(DeviceProfile):
    name: ClassVar[str] = "cia408"
    description: ClassVar[str] = ("cia408, a CANopen CiA 408 valve booted and cycled by the "
                                  "service (device.node_id, device.cycle_s, device.dictionary)")
    cycle_option: ClassVar[bool] = True
    demo_realtime: ClassVar[bool] = False
    cycle_thread: ClassVar[bool] = True
    once_per_bus: ClassVar[tuple[str, ...]] = ("SYNC", "HEARTBEAT_SERVICE")
    longer_period: ClassVar[str] = "lengthen their SYNC cycle (device.cycle_s, or --cycle-ms)"
    device_faults: ClassVar[tuple[str, ...]] = DEVICE_FAULTS

    # --- configuration ---------------------------------------------------------------
    def check_periods(self, cfg: ServiceConfig, node_period_s: float) -> None:
        """Sampled once per SYNC cycle: a whole number of the node's periods."""
        n = cfg.runtime.period_s / node_period_s
        if not (round(n) >= 1 and math.isclose(n, round(n))):
            raise ConfigError("service config", "runtime.period_s",
                              f"{cfg.runtime.period_s} s is not a whole number of the node's "
                              f"{node_period_s} s periods")

    def codec(self, cfg: ServiceConfig, *, one_of_several: bool = False) -> Codec:
        """The contract's (only the service's own status frames are DBC messages here),
        except ``one_of_several`` valves on one service, whose status frames follow their
        node ids."""
        if not one_of_several:
            return Codec()
        return node_codec(cfg.device.node_id, "service config", "device.node_id")

    def at_cycle(self, cfg: ServiceConfig, cycle_s: float) -> ServiceConfig:
        return at_cycle(cfg, cycle_s)

    def check_bus(self, channel: str, cfgs: Sequence[ServiceConfig], source: str) -> None:
        if len({(c.device.cycle_s, c.device.sync_counter_overflow) for c in cfgs}) > 1:
            raise ConfigError(source, "axes", f"the CiA 408 valves on bus {channel} need one "
                              "SYNC: the same device.cycle_s and device.sync_counter_overflow")

    def bus_loads(self, cfg: ServiceConfig, bitrate: float) -> dict[str, MessageLoad]:
        return cia408_loads(load_database(), bitrate, cfg.device.cycle_s * 1e3,
                            device=cfg.device)

    def contract_loads(self, db: Database, bitrate: float,
                       cycle_ms: float) -> dict[str, MessageLoad]:
        return cia408_loads(db, bitrate, cycle_ms)

    # --- the live service ------------------------------------------------------------
    def start_devices(self, bus: can.BusABC, cfgs: Sequence[ServiceConfig],
                      codecs: Sequence[Codec], started: list[DevicePort]) -> None:
        """Each valve booted in turn; the first of the bus sends the master's heartbeat."""
        for k, c in enumerate(cfgs):
            print(f"service: booting CiA 408 valve {c.device.node_id} on {bus.channel_info}",
                  file=sys.stderr, flush=True)
            try:
                link = boot_on_bus(bus, c.device)
            except BootError as exc:
                raise DeviceStartError(str(exc)) from exc
            started.append(CiA408Device.from_config(link, c, sync_produced_here=False,
                                                    heartbeat_produced_here=k == 0,
                                                    codec=codecs[k]))

    def abandon(self, bus: can.BusABC, devices: Sequence[DevicePort]) -> None:
        for d in devices:
            send_frame(bus, *nmt_stop(_valve(d).link.node_id))

    def start_cycle(self, open_handle: Callable[[], can.BusABC],
                    cfgs: Sequence[ServiceConfig]) -> Callable[[], None]:
        return start_sync(open_handle(), cfgs[0].device).stop

    def wind_down(self, runtimes: "Sequence[ServiceRuntime]",
                  cfgs: Sequence[ServiceConfig]) -> None:
        """The SYNC still runs: the valves apply the HOLD, then the DISABLED, at the next
        SYNCs (what arrives meanwhile is not handled: the logs end at the stop)."""
        cycle_s = max(c.device.cycle_s for c in cfgs)
        time.sleep(3 * cycle_s)
        for r in runtimes:
            for d in r.drivers:
                r.send(_valve(d.node.device).disable())
        time.sleep(3 * cycle_s)

    def release(self, runtimes: "Sequence[ServiceRuntime]") -> None:
        for r in runtimes:
            for d in r.drivers:
                r.send(nmt_stop(_valve(d.node.device).link.node_id))

    def run_message(self, groups: Sequence[Sequence[ServiceConfig]], channels: Sequence[str],
                    several: bool) -> str:
        if several:
            return (f"{sum(len(g) for g in groups)} CiA 408 valves on {len(groups)} bus(es), "
                    "SYNC every " + ", ".join(f"{g[0].device.cycle_s * 1e3:g} ms"
                                              for g in groups))
        cfg = groups[0][0]
        return (f"{cfg.controller} on CiA 408 node {cfg.device.node_id}, SYNC every "
                f"{cfg.device.cycle_s * 1e3:g} ms")

    def device_state(self, device: DevicePort) -> str | None:
        dev = _valve(device)
        emcy = ", ".join(f"0x{e.code:04X}" for e in dev.emergencies) or "none"
        return (f"state {dev.state.name if dev.state else 'unknown'}, EMCY {emcy}, "
                f"missed cycles {dev.counts.missed_cycles}")

    def log_extension(self, cfg: ServiceConfig, device: DevicePort,
                      codec: Codec) -> "LogExtension | None":
        from service.recording.cia408_log import log_extension

        return log_extension(cfg, _valve(device), codec.dbc_text)

    def replay_device(self, cfg: ServiceConfig, codec: Codec,
                      log: "Log") -> "tuple[DevicePort, LogExtension | None]":
        from service.recording.cia408_log import device_from_log, log_extension

        device = device_from_log(cfg, log.attachments, str(log.path), codec)
        return device, log_extension(cfg, device, codec.dbc_text)

    # --- the simulated side ----------------------------------------------------------
    def sim_codec(self, node_id: int, axes: int) -> Codec:
        """Several valves: each one's FAULT_INJECT follows its node id, as in the DBC
        profile; one valve keeps the contract's."""
        if axes == 1:
            return Codec()
        return node_codec(node_id, "command line", "--node-id")

    def run_sim_node(self, args: argparse.Namespace, cfg: SimNodeConfig,
                     nodes: "list[SimNode]", timing: TimingConfig,
                     max_periods: int | None) -> int:
        """The valve (or ``--axes`` valves, node ids in sequence: each its own bus handle
        and runtime thread, as separate nodes are) until stopped."""
        from sim_node.cia408_runtime import ValveRuntime
        from sim_node.cia408_valve import CiA408Valve

        ids = range(args.node_id, args.node_id + len(nodes))
        if not (ids.start >= 1 and ids.stop - 1 <= 127):
            raise ConfigError("command line", "--node-id", f"{ids.start}..{ids.stop - 1} is "
                              "outside 1..127")
        if args.cycle_ms < 1:
            raise ConfigError("command line", "--cycle-ms", "must be at least 1")
        if args.device_fault and len(nodes) > 1:
            raise ConfigError("command line", "--device-fault",
                              "one valve only (not with --axes)")
        faults = device_faults(args.device_fault)
        mark_m = cfg.node.reference_mark_m
        valves = [CiA408Valve(n.sim, node_id, reference_mark_m=mark_m, injector=n)
                  for n, node_id in zip(nodes, ids, strict=True)]
        lockstep = timing.mode == "lockstep"
        with stop_on_signals() as stop, ExitStack() as stack:
            runtimes = [ValveRuntime(stack.enter_context(open_bus(cfg.bus, args)),
                                     v, lockstep=lockstep,
                                     cycle_periods=args.cycle_ms if lockstep else 1,
                                     lockstep_timeout_s=timing.lockstep_timeout_s,
                                     answer_in_time=lockstep, machine=n.machine)
                        for v, n in zip(valves, nodes, strict=True)]
            channel = runtimes[0].bus.channel_info
            names = (f"node {ids.start}" if len(ids) == 1
                     else f"nodes {ids.start}..{ids.stop - 1}")
            print(f"sim-node: CiA 408 valve, {names}, {timing.mode} on {channel}, plant "
                  f"period {valves[0].sim.period_s * 1e3:g} ms", file=sys.stderr, flush=True)
            rt = realtime_from(args, collect_in_slack=False)
            if rt is not None:
                print(f"sim-node: {rt.describe()}", file=sys.stderr, flush=True)
            _serve_valves(runtimes, stop, max_periods, faults)
        for valve, r in zip(valves, runtimes, strict=True):
            v = valve.stats
            print(f"sim-node: {'' if len(valves) == 1 else f'valve {valve.node_id}: '}"
                  f"stopped at t={valve.sim.t_s:.3f} s, NMT {valve.nmt_state}, device "
                  f"{valve.state.name}, {v.syncs} SYNCs, {v.tpdos_sent} TPDOs, {v.rpdos} "
                  f"RPDOs, {v.emcys} EMCYs, {r.stats.overruns} overruns, "
                  f"{r.stats.late_answers} late SYNCs unanswered", file=sys.stderr)
        return 0

    def demo_configs(self, cfgs: Sequence[ServiceConfig], channel: str) -> list[ServiceConfig]:
        """Every valve on the demo's one virtual bus (one SYNC for all)."""
        import dataclasses

        return [dataclasses.replace(c, bus=dataclasses.replace(c.bus, channel=channel))
                for c in cfgs]

    def demo_side(self, axes: "Sequence[Axis]", *, realtime: bool) -> DemoSide:
        if realtime:
            raise ConfigError("command line", "--realtime",
                              "the in-process CiA 408 demo runs in lockstep only")
        return Cia408DemoSide(axes, self)


def _serve_valves(runtimes: "list[ValveRuntime]", stop: threading.Event,
                  max_periods: int | None, faults: list[tuple[float, str]]) -> None:
    """Boot every valve, then serve each in a thread of its own (the first here)."""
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


class Cia408DemoSide:
    """The demo's simulated valves (docs/multi_axis.md, "CiA 408"): each on its own bus
    handle and runtime, booted by the service's SDO client in turn; per cycle the loop
    sends the SYNC and hands it to the service's runtime as received (as the SYNC of
    ``ehfdi service``'s ``send_periodic`` reaches its receiving handle), each valve
    answers with its TPDOs, the service with its RPDOs, then every plant period of the
    cycle is integrated."""

    mode = "lockstep"

    def __init__(self, axes: "Sequence[Axis]", profile: CiA408Profile) -> None:
        from sim_node.cia408_valve import CiA408Valve
        from sim_node.node import SimNode

        dev0, sim0 = axes[0].service_cfg.device, axes[0].sim
        self.cycle_periods = round(dev0.cycle_s / sim0.period_s)  # plant periods per SYNC
        if self.cycle_periods < 1 or not math.isclose(self.cycle_periods * sim0.period_s,
                                                      dev0.cycle_s):
            raise ConfigError("axes", "device.cycle_s", f"{dev0.cycle_s} s is not a whole "
                              f"number of the node's {sim0.period_s} s periods")
        several = len(axes) > 1  # then the status frames and FAULT_INJECT follow the node id
        self.periods = axes[0].periods
        self.cfgs = [a.service_cfg for a in axes]
        self.valves = [CiA408Valve(a.sim, a.service_cfg.device.node_id,
                                   reference_mark_m=a.node_cfg.reference_mark_m,
                                   injector=SimNode(a.sim, a.node_cfg,
                                                    profile.codec(a.service_cfg,
                                                                  one_of_several=several),
                                                    lockstep=True, machine=a.machine_cfg))
                       for a in axes]
        self.syncs = sync_messages(dev0.sync_counter_overflow)
        self.sent = 0
        self.runtimes: list[ValveRuntime] = []
        self._buses: list[can.BusABC] = []
        self._svc_bus: can.BusABC | None = None

    def open(self, stack: ExitStack, bus_cfg: BusConfig) -> None:
        self._buses = [stack.enter_context(open_bus(bus_cfg)) for _ in self.valves]

    def start(self, svc_bus: can.BusABC, codecs: Sequence[Codec]) -> list[DevicePort]:
        from sim_node.cia408_runtime import ValveRuntime

        self._svc_bus = svc_bus
        self.runtimes = [ValveRuntime(b, v, lockstep=True, cycle_periods=self.cycle_periods,
                                      machine=v.injector.machine if v.injector else None)
                         for b, v in zip(self._buses, self.valves, strict=True)]
        links = _boot(self.runtimes, svc_bus, self.cfgs)
        return [CiA408Device.from_config(link, c, sync_produced_here=False,
                                         heartbeat_produced_here=k == 0, codec=codec)
                for k, (link, c, codec) in enumerate(zip(links, self.cfgs, codecs,
                                                         strict=True))]

    def cycle(self, k: int, srt: "ServiceRuntime", take: Callable[[int], None],
              t0: float) -> int:
        assert self._svc_bus is not None
        sync = self.syncs[self.sent % len(self.syncs)]  # the SYNC of this cycle: to the
        self._svc_bus.send(sync)                         # valves,
        srt.dispatch(sync)  # and looped back to the service's axes
        self.sent += 1
        for vrt in self.runtimes:
            vrt.pump_pending()  # each valve answers with its TPDOs
        srt.serve_pending()  # the SYNC to every axis, then the RPDOs answering
        for vrt in self.runtimes:
            vrt.pump_pending()  # kept for the next SYNC
        n = min(self.cycle_periods, self.periods - k)
        for j in range(k, k + n):
            take(j)
            for vrt in self.runtimes:
                vrt.step_period()
        return n

    def wind_down(self, srt: "ServiceRuntime") -> None:
        for d in srt.drivers:
            d.send(_valve(d.node.device).disable())

    def figures(self, index: int) -> NodeFigures:
        vrt, valve = self.runtimes[index], self.valves[index]
        # the valve's watchdog is its heartbeat consumer: the master's heartbeat lost
        trips = sum(code == co.EMCY_HEARTBEAT_CONSUMER for _, code in valve.stats.emcy_log)
        return NodeFigures(vrt.stats.idle_timeouts, vrt.stats.overruns, trips, 0)


def _boot(vrts: "list[ValveRuntime]", svc_bus: can.BusABC,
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
