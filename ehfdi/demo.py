"""The main job: a scenario end to end, the sim node and the supervisory service in one
process on python-can's virtual bus.

Runs a scenario in lockstep (or real time) with every sample crossing the bus as DBC
frames: the sim node (:class:`NodeRuntime`) and the service (:class:`ServiceRuntime`, the
configured ARC or PID controller) on two virtual bus objects of one channel, interleaved
in one thread. Figures come from the simulator's truth.

In lockstep the service's clock is the simulator's time (its sensor timeout is in simulated
time, like the node's watchdog), so a run is deterministic whatever the machine's load; in
real-time mode both use the wall clock.
"""

import dataclasses
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from dbc.bus import BusConfig, open_bus
from ehfdi.scenario import Scenario
from ehfdi.wiring import Axis, build_axis
from service.config import ServiceConfig, at_cycle
from service.node import ServiceNode
from service.runtime import ServiceRuntime
from service.trajectory import Trajectory
from sim_node.config import TimingConfig
from sim_node.node import SimNode
from sim_node.runtime import NodeRuntime
from sim_node.simulator import Simulator

if TYPE_CHECKING:
    from service.recording.recorder import McapRecorder
    from sim_node.cia408_runtime import ValveRuntime
    from sim_node.cia408_valve import CiA408Valve

SETTLE_S = 2.0


@dataclass(frozen=True, slots=True)
class DemoSummary:
    scenario: str
    controller: str
    mode: str
    duration_s: float
    fault_onset_s: float | None
    tracking_rms_m: float
    tracking_rms_before_fault_m: float
    tracking_rms_after_fault_m: float | None
    tracking_max_m: float
    tracking_final_m: float
    p1_range_pa: tuple[float, float]
    p2_range_pa: tuple[float, float]
    wall_s: float
    realtime_factor: float
    lockstep_timeouts: int
    overruns: int
    watchdog_trips: int
    rejected_frames: int
    service_samples: int
    service_timeouts: int
    service_rejected_frames: int
    nan_commands: int
    faults: tuple[dict[str, object], ...] = ()
    fault_status_changes: tuple[dict[str, object], ...] = ()
    mcap: str | None = None
    recorder_dropped: int = 0
    profile: str = "dbc"


def _fault_changes(svc: ServiceNode) -> tuple[dict[str, object], ...]:
    """Every change of the service's fault status, oldest first."""
    return tuple({"t_s": round(c.t_s, 6), "events": list(c.events), "alarm": c.alarm,
                  "detected_class": c.detected_class, "isolated_as": c.isolated,
                  "accommodation": c.accommodation, "size": c.size}
                 for c in svc.fault_history)


def _faults(scenario: Scenario, svc: ServiceNode) -> tuple[dict[str, object], ...]:
    """One entry per detection episode (detection .. cleared, or the end of the run), against
    the scenario's truth: the injected fault whose onset came last before the detection
    (``id`` None: a false alarm)."""
    episodes: list[dict[str, object]] = []
    cur: dict[str, object] | None = None
    for c in svc.fault_history:
        if "detection" in c.events:
            det = c.detection_time_s if c.detection_time_s is not None else c.t_s
            before = [f for f in scenario.faults if f.onset_s <= det]
            truth = max(before, key=lambda f: f.onset_s) if before else None
            name = None if truth is None else truth.id or (truth.kind.name if truth.kind else None)
            cur = {"id": name,
                   "onset_s": truth.onset_s if truth is not None else None,
                   "detected_s": det, "detected_class": c.detected_class,
                   "isolated_as": "NONE", "isolated_s": None, "size": c.size,
                   "safe_stop_s": None, "cleared_s": None}
            episodes.append(cur)
        if cur is None:
            continue
        if "isolation" in c.events:
            cur["isolated_as"], cur["isolated_s"] = c.isolated, c.t_s
        if "safe_stop" in c.events:
            cur["safe_stop_s"] = c.t_s
        if c.detected_class != "NONE":
            cur["detected_class"], cur["size"] = c.detected_class, c.size
        if "cleared" in c.events:
            cur["cleared_s"] = c.t_s
            cur = None
    return tuple(episodes)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def run_scenario(scenario: Scenario, *, realtime: bool = False, channel: str | None = None,
                 progress: bool = False, service: ServiceConfig | None = None,
                 controller: Literal["arc", "pid"] | None = None,
                 record: Path | None = None) -> DemoSummary:
    """Run ``scenario`` in-process over a virtual bus; figures from the simulator's truth.

    ``service``: the service config (default ``config/service.yaml``), its trajectory
    replaced by the scenario's; ``controller`` ("arc"/"pid") overrides its controller;
    ``record``: write the service's MCAP log there.
    """
    axis = build_axis(scenario, service=service, controller=controller)
    sim = axis.sim
    node = axis.sim_node(lockstep=not realtime)
    svc = axis.service_node()
    timing = TimingConfig("realtime" if realtime else "lockstep", axis.timing.lockstep_timeout_s)
    bus_cfg = BusConfig("virtual", channel or f"ehfdi-demo-{os.getpid()}-{id(sim)}", 0)
    truth = _Truth(axis.periods)
    clock = time.monotonic
    t0 = clock()
    recorder = _recorder(record, axis, timing, realtime)
    with open_bus(bus_cfg) as node_bus, open_bus(bus_cfg) as svc_bus:
        rt = NodeRuntime(node_bus, node, timing, clock)
        srt = ServiceRuntime(svc_bus, svc, clock if realtime else (lambda: sim.t_s),
                             recorder=recorder)
        for k in range(axis.periods):
            truth.take(k, sim, axis.trajectory)
            deadline = t0 + (k + 1) * sim.period_s
            rt.start_period()
            srt.serve_pending()
            if realtime:
                if clock() > deadline:
                    rt.stats.overruns += 1
                rt.pump_until(deadline)
            else:
                rt.pump_until_answered(timing.lockstep_timeout_s)
            if progress and k % 2000 == 0:
                print(f"\r  t = {sim.t_s:6.2f} / {scenario.duration_s:g} s", end="",
                      file=sys.stderr, flush=True)
        srt.stop()
    dropped = recorder.close().dropped if recorder is not None else 0
    if progress:
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr)
    return _summary(axis, truth, rt, node, svc, clock() - t0, record, dropped, timing.mode)


def run_axes(scenarios: Sequence[Scenario], services: Sequence[ServiceConfig], *,
             realtime: bool = False, channel: str | None = None, progress: bool = False,
             record_dir: Path | None = None) -> list[DemoSummary]:
    """Several axes (``scenarios[i]`` simulated against ``services[i]``, whose
    ``device.node_id`` sets its CAN ids) on one virtual bus: one sim node runtime with all
    the simulated axes and one service runtime with all the service's axes, as the
    ``ehfdi sim-node --axes`` and ``ehfdi service --axes`` processes run them. Every axis
    gets its own summary (and MCAP log ``record_dir/axis<node id>.mcap``); the run lasts
    the first scenario's duration. ConfigError if the axes do not fit their bus
    (``ehfdi.axes.check_axes``)."""
    from ehfdi.axes import check_axes

    if len(scenarios) != len(services) or not scenarios:
        raise ValueError("one scenario per service config, at least one")
    duration = scenarios[0].duration_s
    axes = [build_axis(dataclasses.replace(sc, duration_s=duration), service=cfg)
            for sc, cfg in zip(scenarios, services, strict=True)]
    check_axes([a.service_cfg for a in axes], "axes")
    sims = [a.sim for a in axes]
    nodes = [a.sim_node(lockstep=not realtime) for a in axes]
    svcs = [a.service_node() for a in axes]
    timing = TimingConfig("realtime" if realtime else "lockstep",
                          axes[0].timing.lockstep_timeout_s)
    bus_cfg = BusConfig("virtual", channel or f"ehfdi-axes-{os.getpid()}-{id(sims[0])}", 0)
    truths = [_Truth(a.periods) for a in axes]
    records = [record_dir / f"axis{a.service_cfg.device.node_id}.mcap"
               if record_dir is not None else None for a in axes]
    recorders = [_recorder(r, a, timing, realtime) for r, a in zip(records, axes, strict=True)]
    clock = time.monotonic
    sim0 = sims[0]
    t0 = clock()
    with open_bus(bus_cfg) as node_bus, open_bus(bus_cfg) as svc_bus:
        rt = NodeRuntime(node_bus, nodes[0], timing, clock, axes=nodes[1:])
        srt = ServiceRuntime(svc_bus, svcs[0], clock if realtime else (lambda: sim0.t_s),
                             recorder=recorders[0],
                             axes=list(zip(svcs[1:], recorders[1:], strict=True)))
        for k in range(axes[0].periods):
            for truth, a in zip(truths, axes, strict=True):
                truth.take(k, a.sim, a.trajectory)
            deadline = t0 + (k + 1) * sim0.period_s
            rt.start_period()
            srt.serve_pending()
            if realtime:
                if clock() > deadline:
                    rt.stats.overruns += 1
                rt.pump_until(deadline)
            else:
                rt.pump_until_answered(timing.lockstep_timeout_s)
            if progress and k % 2000 == 0:
                print(f"\r  t = {sim0.t_s:6.2f} / {duration:g} s, {len(axes)} axes", end="",
                      file=sys.stderr, flush=True)
        srt.stop()
    dropped = [r.close().dropped if r is not None else 0 for r in recorders]
    if progress:
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr)
    wall = clock() - t0
    return [_summary(a, truth, rt, node, svc, wall, rec, d, timing.mode)
            for a, truth, node, svc, rec, d in zip(axes, truths, nodes, svcs, records, dropped,
                                                   strict=True)]


def run_scenario_cia408(scenario: Scenario, *, channel: str | None = None,
                        progress: bool = False, service: ServiceConfig | None = None,
                        controller: Literal["arc", "pid"] | None = None,
                        node_id: int = 1, record: Path | None = None,
                        cycle_s: float | None = None) -> DemoSummary:
    """``scenario`` on the CiA 408 profile, in lockstep over a virtual bus: the simulated
    valve ``node_id`` (its runtime) and the service booting it by SDO, then cycling it by
    the SYNC in simulated time (``cycle_s``, default the config's), one SYNC cycle per
    step: the one-valve case of ``ehfdi.cia408_axes.run_axes_cia408``."""
    from ehfdi.cia408_axes import run_axes_cia408
    from service.config import load_service_config

    base = service if service is not None else load_service_config()
    if controller is not None:
        base = dataclasses.replace(base, controller=controller)
    cfg = at_cycle(dataclasses.replace(base, device=dataclasses.replace(
        base.device, node_id=node_id)), cycle_s if cycle_s is not None else base.device.cycle_s)
    return run_axes_cia408([scenario], [cfg], channel=channel, progress=progress,
                           records=[record])[0]


def _summary_cia408(axis: Axis, truth: "_Truth", vrt: "ValveRuntime", valve: "CiA408Valve",
                    svc: ServiceNode, wall: float, record: Path | None,
                    dropped: int) -> DemoSummary:
    base = _summary(axis, truth, None, None, svc, wall, record, dropped, "lockstep")
    # the valve's watchdog is its heartbeat consumer: the master's heartbeat lost
    from dbc.cia408 import EMCY_HEARTBEAT_CONSUMER

    trips = sum(code == EMCY_HEARTBEAT_CONSUMER for _, code in valve.stats.emcy_log)
    return dataclasses.replace(base, overruns=vrt.stats.overruns, profile="cia408",
                               lockstep_timeouts=vrt.stats.idle_timeouts, watchdog_trips=trips)


def _recorder(record: Path | None, axis: Axis, timing: TimingConfig,
              realtime: bool) -> "McapRecorder | None":
    if record is None:
        return None
    from service.recording.session import open_recorder

    sc = axis.scenario
    return open_recorder(record, axis.service_cfg, axis.codec, extra={
        "scenario": sc.name, "seed": sc.seed, "mode": timing.mode,
        "fault_onset_s": min((f.onset_s for f in sc.schedule()), default="none")},
        lossless=not realtime)  # in lockstep the loop may wait for the writer


class _Truth:
    """The simulator's truth per period: tracking error and chamber pressures."""

    def __init__(self, n: int) -> None:
        self.error_m = np.empty(n)
        self.p1_pa = np.empty(n)
        self.p2_pa = np.empty(n)

    def take(self, k: int, sim: Simulator, trajectory: Trajectory) -> None:
        st = sim.state
        self.error_m[k] = st.position_m - trajectory.sample(sim.t_s).position_m
        self.p1_pa[k], self.p2_pa[k] = st.p1_pa, st.p2_pa


def _summary(axis: Axis, truth: _Truth, rt: NodeRuntime | None, node: SimNode | None,
             svc: ServiceNode, wall: float, record: Path | None, dropped: int,
             mode: str) -> DemoSummary:
    scenario, sim = axis.scenario, axis.sim
    err, n = truth.error_m, axis.periods
    final_err = sim.state.position_m - axis.trajectory.sample(sim.t_s).position_m
    onset = min((f.onset_s for f in scenario.schedule()), default=None)
    i0 = round(SETTLE_S / sim.period_s)
    i_f = round(onset / sim.period_s) if onset is not None else n
    return DemoSummary(
        scenario=scenario.name,
        controller=axis.service_cfg.controller,
        mode=mode,
        duration_s=scenario.duration_s,
        fault_onset_s=onset,
        tracking_rms_m=_rms(err[i0:]),
        tracking_rms_before_fault_m=_rms(err[i0:max(i_f, i0)]),
        tracking_rms_after_fault_m=_rms(err[i_f:]) if onset is not None else None,
        tracking_max_m=float(np.max(np.abs(err[i0:]))) if n > i0 else math.nan,
        tracking_final_m=abs(final_err),
        p1_range_pa=(float(truth.p1_pa.min()), float(truth.p1_pa.max())),
        p2_range_pa=(float(truth.p2_pa.min()), float(truth.p2_pa.max())),
        wall_s=wall,
        realtime_factor=scenario.duration_s / wall,
        lockstep_timeouts=rt.stats.lockstep_timeouts if rt is not None else 0,
        overruns=rt.stats.overruns if rt is not None else 0,
        watchdog_trips=node.watchdog_trips if node is not None else 0,
        rejected_frames=sum(asdict(node.receiver.counts).values()) if node is not None else 0,
        service_samples=svc.samples,
        service_timeouts=svc.timeouts,
        service_rejected_frames=sum(asdict(svc.rejected).values()),
        nan_commands=svc.nan_commands,
        faults=_faults(scenario, svc),
        fault_status_changes=_fault_changes(svc),
        mcap=str(record) if record is not None else None,
        recorder_dropped=dropped,
    )
