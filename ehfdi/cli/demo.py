"""``ehfdi demo``: sim node and the supervisory service in one process on python-can's virtual bus.

Runs a scenario (default L1: reference sinusoid, internal leakage at 8 s) in lockstep (or
``--realtime``) with every sample crossing the bus as DBC frames: the sim node
(:class:`NodeRuntime`) and the service (:class:`ServiceNode` with the configured ARC or PID
controller, :class:`ServiceRuntime`) on two virtual bus objects of one channel,
interleaved in one thread. Prints tracking figures and pressure ranges from the
simulator's truth.

In lockstep the service's clock is the simulator's time (its sensor timeout is in simulated
time, like the node's watchdog), so a run is deterministic whatever the machine's load; in
real-time mode both use the wall clock.
"""

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from dbc.bus import BusConfig, open_bus
from dbc.codec import Codec
from dbc.config_io import ConfigError
from ehfdi.scenario import Scenario, load_scenario
from service.config import ServiceConfig, load_service_config
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime
from service.trajectory import Trajectory
from sim_node.config import TimingConfig, load_sim_node_config
from sim_node.node import SimNode
from sim_node.params import load_plant
from sim_node.runtime import NodeRuntime
from sim_node.simulator import Simulator

SETTLE_S = 2.0


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "demo",
        help="run sim node + service in one process and print tracking figures",
        description="Run a scenario end to end on python-can's virtual bus (sim node and "
        "service exchanging DBC frames every 1 ms) and print tracking RMS before and after "
        "the fault, the largest and final tracking error and the chamber pressure ranges.",
    )
    p.add_argument("--scenario", default="L1",
                   help="scenario name (config/scenarios/NAME.yaml) or YAML path (default L1)")
    p.add_argument("--no-accommodation", action="store_true",
                   help="disable the fault-compensating control (for comparison)")
    p.add_argument("--controller", choices=("arc", "pid"),
                   help="position controller of the service (default: the service config's)")
    p.add_argument("--config", metavar="YAML",
                   help="service config (default config/service.yaml); the scenario's "
                   "trajectory replaces its trajectory")
    p.add_argument("--realtime", action="store_true", help="real-time pacing instead of lockstep")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario duration")
    p.add_argument("--json", metavar="PATH", help="also write the summary as JSON")
    p.add_argument("--out", metavar="DIR",
                   help="where the MCAP log and its report go (default: a fresh folder "
                   "runs/<time>-<scenario>)")
    p.add_argument("--no-record", action="store_true",
                   help="do not write the MCAP log and report")
    p.set_defaults(func=run)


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
    node_cfg, plant_path = load_sim_node_config()
    plant = load_plant(plant_path).with_overrides(scenario.plant)
    sim = Simulator(plant, scenario.seed, scenario.schedule())
    codec = Codec()
    timing = TimingConfig("realtime" if realtime else "lockstep", node_cfg.timing.lockstep_timeout_s)
    node = SimNode(sim, node_cfg.node, codec, lockstep=not realtime)
    svc_cfg = service if service is not None else load_service_config()
    svc_cfg = dataclasses.replace(svc_cfg, trajectory=scenario.trajectory)
    if controller is not None:
        svc_cfg = dataclasses.replace(svc_cfg, controller=controller)
    if not math.isclose(svc_cfg.runtime.period_s, sim.period_s):
        raise ConfigError("service config", "runtime.period_s",
                          f"{svc_cfg.runtime.period_s} s differs from the node's {sim.period_s} s")
    svc = ServiceNode(Pipeline(svc_cfg), svc_cfg, codec)
    trajectory = Trajectory(scenario.trajectory)
    bus_cfg = BusConfig("virtual", channel or f"ehfdi-demo-{os.getpid()}-{id(sim)}", 0)
    n = round(scenario.duration_s / sim.period_s)
    err = np.empty(n)
    p1 = np.empty(n)
    p2 = np.empty(n)
    clock = time.monotonic
    t0 = clock()
    recorder = None
    if record is not None:
        from service.recording.session import open_recorder

        recorder = open_recorder(record, svc_cfg, codec, extra={
            "scenario": scenario.name, "seed": scenario.seed, "mode": timing.mode,
            "fault_onset_s": min((f.onset_s for f in scenario.schedule()), default="none")},
            lossless=not realtime)  # in lockstep the loop may wait for the writer
    with open_bus(bus_cfg) as node_bus, open_bus(bus_cfg) as svc_bus:
        rt = NodeRuntime(node_bus, node, timing, clock)
        srt = ServiceRuntime(svc_bus, svc, clock if realtime else (lambda: sim.t_s),
                             recorder=recorder)
        for k in range(n):
            st = sim.state
            err[k] = st.position_m - trajectory.sample(sim.t_s).position_m
            p1[k], p2[k] = st.p1_pa, st.p2_pa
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
    wall = clock() - t0
    final_err = sim.state.position_m - trajectory.sample(sim.t_s).position_m
    onset = min((f.onset_s for f in scenario.schedule()), default=None)
    i0 = round(SETTLE_S / sim.period_s)
    i_f = round(onset / sim.period_s) if onset is not None else n
    return DemoSummary(
        scenario=scenario.name,
        controller=svc_cfg.controller,
        mode=timing.mode,
        duration_s=scenario.duration_s,
        fault_onset_s=onset,
        tracking_rms_m=_rms(err[i0:]),
        tracking_rms_before_fault_m=_rms(err[i0:max(i_f, i0)]),
        tracking_rms_after_fault_m=_rms(err[i_f:]) if onset is not None else None,
        tracking_max_m=float(np.max(np.abs(err[i0:]))) if n > i0 else math.nan,
        tracking_final_m=abs(final_err),
        p1_range_pa=(float(p1.min()), float(p1.max())),
        p2_range_pa=(float(p2.min()), float(p2.max())),
        wall_s=wall,
        realtime_factor=scenario.duration_s / wall,
        lockstep_timeouts=rt.stats.lockstep_timeouts,
        overruns=rt.stats.overruns,
        watchdog_trips=node.watchdog_trips,
        rejected_frames=sum(asdict(node.receiver.counts).values()),
        service_samples=svc.samples,
        service_timeouts=svc.timeouts,
        service_rejected_frames=sum(asdict(svc.rejected).values()),
        nan_commands=svc.nan_commands,
        faults=_faults(scenario, svc),
        fault_status_changes=_fault_changes(svc),
        mcap=str(record) if record is not None else None,
        recorder_dropped=dropped,
    )


def _mm(x: float | None) -> str:
    return "-" if x is None or math.isnan(x) else f"{x * 1e3:.3f}"


def print_summary(s: DemoSummary) -> None:
    print(f"scenario {s.scenario}: {s.duration_s:g} s, {s.mode}, controller {s.controller}, "
          f"{s.realtime_factor:.1f}x real time")
    rows = [
        ("tracking RMS 2 s..end [mm]", _mm(s.tracking_rms_m)),
        ("tracking RMS 2 s..fault [mm]", _mm(s.tracking_rms_before_fault_m)),
        ("tracking RMS fault..end [mm]", _mm(s.tracking_rms_after_fault_m)),
        ("tracking max |e| 2 s..end [mm]", _mm(s.tracking_max_m)),
        ("tracking final |e| [mm]", _mm(s.tracking_final_m)),
        ("P1 range [MPa]", f"{s.p1_range_pa[0] / 1e6:.3f} .. {s.p1_range_pa[1] / 1e6:.3f}"),
        ("P2 range [MPa]", f"{s.p2_range_pa[0] / 1e6:.3f} .. {s.p2_range_pa[1] / 1e6:.3f}"),
        ("fault onset [s]", "-" if s.fault_onset_s is None else f"{s.fault_onset_s:g}"),
        ("realtime factor", f"{s.realtime_factor:.2f}x ({s.wall_s:.2f} s wall)"),
        ("node: watchdog trips / rejected frames", f"{s.watchdog_trips} / {s.rejected_frames}"),
        ("service: samples / timeouts / rejected frames",
         f"{s.service_samples} / {s.service_timeouts} / {s.service_rejected_frames}"),
    ]
    if not s.faults:
        rows.append(("fault detected", "none"))
    for f in s.faults:
        truth = "false alarm" if f["id"] is None else f"injected {f['id']} at {f['onset_s']:g} s"
        rows.append((f"fault detected at {f['detected_s']:.3f} s", f"{f['detected_class']}, "
                     f"isolated as {f['isolated_as']} (size {f['size']:.4g}); {truth}"))
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
    if s.fault_status_changes:
        print("  fault status changes (service time; events: detected / isolated / accommodation):")
        events = [", ".join(c["events"]) for c in s.fault_status_changes]  # type: ignore[arg-type]
        w = max(map(len, events))
        for c, ev in zip(s.fault_status_changes, events, strict=True):
            print(f"    {c['t_s']:9.3f} s  {ev:<{w}}  {c['detected_class']} / {c['isolated_as']} / "
                  f"{c['accommodation']}")


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        if args.duration <= 0:
            print("ehfdi demo: --duration must be positive", file=sys.stderr)
            return 2
        scenario = dataclasses.replace(scenario, duration_s=args.duration)
    service = load_service_config(args.config)
    if args.no_accommodation:
        service = dataclasses.replace(service, accommodation=dataclasses.replace(
            service.accommodation, enabled=False))
    out: Path | None = None
    if not args.no_record:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = Path(args.out) if args.out else Path("runs") / f"{stamp}-{scenario.name}"
        out.mkdir(parents=True, exist_ok=True)
    summary = run_scenario(scenario, realtime=args.realtime, progress=sys.stderr.isatty(),
                           service=service, controller=args.controller,
                           record=out / f"{scenario.name}.mcap" if out is not None else None)
    print_summary(summary)
    if out is not None and summary.mcap is not None:
        print(f"MCAP log: {summary.mcap}" + (f" ({summary.recorder_dropped} records dropped)"
                                             if summary.recorder_dropped else ""))
        from service.recording.report import write_report

        rep = write_report([Path(summary.mcap)], out)
        print(f"report: {rep}")
    if args.json:
        Path(args.json).write_text(json.dumps(asdict(summary), indent=2) + "\n")
        print(f"summary written to {args.json}")
    return 0
