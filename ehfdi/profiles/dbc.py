"""The project's own DBC profile (``dbc/ehfdi.dbc``): the valve node sends SENSOR_DATA
every period and drives the cycle, the service answers each with VALVE_CMD. Nothing to
boot, no cycle source, nothing to send on the way out beyond the service's own shutdown
frames; every id follows the node id (docs/multi_axis.md)."""

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import asdict, replace
from typing import TYPE_CHECKING, ClassVar

import can
from cantools.database.can import Database

from dbc.bus import BusConfig, open_bus
from dbc.codec import Codec
from dbc.config_io import ConfigError
from ehfdi.cli.signals import stop_on_signals
from ehfdi.frame_load import MessageLoad, frame_load, message_loads
from ehfdi.profiles.base import DemoSide, DeviceProfile, NodeFigures, node_codec
from ehfdi.realtime import realtime_from
from service.config import ServiceConfig
from service.dbc_device import DbcDevice
from service.device import DevicePort
from sim_node.config import SimNodeConfig, TimingConfig

if TYPE_CHECKING:  # (the service's and the simulator's heavy modules: only where run)
    from ehfdi.wiring import Axis
    from service.recording.reader import Log
    from service.recording.session import LogExtension
    from service.runtime import ServiceRuntime
    from sim_node.node import SimNode
    from sim_node.runtime import NodeRuntime


class DbcProfile(DeviceProfile):
    name: ClassVar[str] = "dbc"
    description: ClassVar[str] = "dbc, our DBC node (SENSOR_DATA answered by VALVE_CMD)"

    # --- configuration ---------------------------------------------------------------
    def check_periods(self, cfg: ServiceConfig, node_period_s: float) -> None:
        if not math.isclose(cfg.runtime.period_s, node_period_s):
            raise ConfigError("service config", "runtime.period_s",
                              f"{cfg.runtime.period_s} s differs from the node's "
                              f"{node_period_s} s")

    def codec(self, cfg: ServiceConfig, *, one_of_several: bool = False) -> Codec:
        """Every id follows ``device.node_id`` (``dbc.codec.node_database``)."""
        return node_codec(cfg.device.node_id, "service config", "device.node_id")

    def bus_loads(self, cfg: ServiceConfig, bitrate: float) -> dict[str, MessageLoad]:
        """The contract's messages, the control period for SENSOR_DATA/VALVE_CMD and the
        status periods for the service's status frames."""
        loads = message_loads(self.codec(cfg).database, bitrate)
        rt = cfg.runtime
        periods_ms = {"SENSOR_DATA": rt.period_s * 1e3, "VALVE_CMD": rt.period_s * 1e3,
                      "SERVICE_STATUS": rt.status_period_s * 1e3,
                      "FAULT_STATUS": rt.fault_status_period_s * 1e3,
                      "FAULT_ESTIMATE": rt.fault_status_period_s * 1e3,
                      "FAULT_CONFIDENCE": rt.fault_status_period_s * 1e3}
        for name, cycle_ms in periods_ms.items():
            if name in loads:
                ld = loads[name]
                loads[name] = replace(frame_load(int(ld.frame_id, 16), ld.dlc, cycle_ms,
                                                 bitrate), send_type=ld.send_type)
        return loads

    def contract_loads(self, db: Database, bitrate: float,
                       cycle_ms: float) -> dict[str, MessageLoad]:
        return message_loads(db, bitrate)

    # --- the live service ------------------------------------------------------------
    def start_devices(self, bus: can.BusABC, cfgs: Sequence[ServiceConfig],
                      codecs: Sequence[Codec], started: list[DevicePort]) -> None:
        started.extend(DbcDevice(codec, c.runtime) for c, codec in zip(cfgs, codecs,
                                                                       strict=True))

    def run_message(self, groups: Sequence[Sequence[ServiceConfig]], channels: Sequence[str],
                    several: bool) -> str:
        cfg = groups[0][0]
        period = f"period {cfg.runtime.period_s * 1e3:g} ms"
        if several:
            return (f"{sum(len(g) for g in groups)} axes on {len(groups)} bus(es), "
                    f"{period}")
        return f"{cfg.controller} on {channels[0]}, {period}"

    def replay_device(self, cfg: ServiceConfig, codec: Codec,
                      log: "Log") -> "tuple[DevicePort, LogExtension | None]":
        from service.recording.replay import dbc_replay_device

        return dbc_replay_device(cfg, codec, log)

    # --- the simulated side ----------------------------------------------------------
    def sim_codec(self, node_id: int, axes: int) -> Codec:
        return node_codec(node_id, "command line", "--node-id")

    def run_sim_node(self, args: argparse.Namespace, cfg: SimNodeConfig,
                     nodes: "list[SimNode]", timing: TimingConfig,
                     max_periods: int | None) -> int:
        from sim_node.runtime import NodeRuntime

        node, axes = nodes[0], nodes[1:]
        with stop_on_signals() as stop, open_bus(cfg.bus, args) as bus:
            rt = realtime_from(args)
            runtime = NodeRuntime(bus, node, timing, idle=rt.idle if rt is not None else None,
                                  axes=axes)
            if rt is not None:
                print(f"sim-node: {rt.describe()}", file=sys.stderr, flush=True)
            print(f"sim-node: {timing.mode} on {bus.channel_info}, period "
                  f"{node.sim.period_s * 1e3:g} ms", file=sys.stderr, flush=True)
            stats = runtime.run(stop, max_periods)
        print(f"sim-node: stopped at t={node.sim.t_s:.3f} s, {stats.periods} periods, "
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

    def demo_side(self, axes: "Sequence[Axis]", *, realtime: bool) -> DemoSide:
        return DbcDemoSide(axes, realtime=realtime)


class DbcDemoSide:
    """The demo's sim nodes: one node runtime with every axis on one bus handle, each
    period its frames sent and the period integrated, then the service serves, then the
    node waits for the commands (lockstep) or for the period's end (real time)."""

    def __init__(self, axes: "Sequence[Axis]", *, realtime: bool) -> None:
        self.realtime = realtime
        self.timing = TimingConfig("realtime" if realtime else "lockstep",
                                   axes[0].timing.lockstep_timeout_s)
        self.mode: str = self.timing.mode
        self.period_s = axes[0].sim.period_s
        self.nodes = [a.sim_node(lockstep=not realtime) for a in axes]
        self._runtimes = [a.service_cfg.runtime for a in axes]
        self.clock: Callable[[], float] = time.monotonic
        self._bus: can.BusABC | None = None
        self._rt: NodeRuntime | None = None

    def open(self, stack: ExitStack, bus_cfg: BusConfig) -> None:
        self._bus = stack.enter_context(open_bus(bus_cfg))

    def start(self, svc_bus: can.BusABC, codecs: Sequence[Codec]) -> list[DevicePort]:
        from sim_node.runtime import NodeRuntime

        assert self._bus is not None
        self._rt = NodeRuntime(self._bus, self.nodes[0], self.timing, self.clock,
                               axes=self.nodes[1:])
        return [DbcDevice(codec, runtime)
                for codec, runtime in zip(codecs, self._runtimes, strict=True)]

    def cycle(self, k: int, srt: "ServiceRuntime", take: Callable[[int], None],
              t0: float) -> int:
        rt = self._rt
        assert rt is not None
        take(k)
        deadline = t0 + (k + 1) * self.period_s
        rt.start_period()
        srt.serve_pending()
        if self.realtime:
            if self.clock() > deadline:
                rt.stats.overruns += 1
            rt.pump_until(deadline)
        else:
            rt.pump_until_answered(self.timing.lockstep_timeout_s)
        return 1

    def wind_down(self, srt: "ServiceRuntime") -> None:
        pass

    def figures(self, index: int) -> NodeFigures:
        rt, node = self._rt, self.nodes[index]
        assert rt is not None
        return NodeFigures(rt.stats.lockstep_timeouts, rt.stats.overruns, node.watchdog_trips,
                           sum(asdict(node.receiver.counts).values()))
