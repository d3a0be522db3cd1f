"""``ehfdi demo``: sim node and controller in one process on python-can's virtual bus.

Runs a scenario (default L1: reference sinusoid, internal leakage at 8 s) in lockstep (or
``--realtime``) with every sample crossing the bus as DBC frames, and prints tracking RMS
before/after the fault and the pressure ranges, from the simulator's truth.
"""

import argparse
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import can
import numpy as np

from dbc.codec import Codec
from service.bus import BusConfig, open_bus
from service.simple_loop import ProportionalLoop, ProportionalLoopConfig
from service.trajectory import Trajectory
from sim_node.config import load_sim_node_config
from sim_node.node import SimNode
from sim_node.params import load_plant
from sim_node.runtime import NodeRuntime, TimingConfig
from sim_node.scenario import Scenario, load_scenario
from sim_node.simulator import Simulator

SETTLE_S = 2.0


def add_parser(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser(
        "demo",
        help="run sim node + controller in one process and print tracking figures",
        description="Run a scenario end to end on python-can's virtual bus (sim node and "
        "controller exchanging DBC frames every 1 ms) and print tracking RMS before and after "
        "the fault and the chamber pressure ranges.",
    )
    p.add_argument("--scenario", default="L1",
                   help="scenario name (config/scenarios/NAME.yaml) or YAML path (default L1)")
    p.add_argument("--realtime", action="store_true", help="real-time pacing instead of lockstep")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario duration")
    p.add_argument("--json", metavar="PATH", help="also write the summary as JSON")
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
    p1_range_pa: tuple[float, float]
    p2_range_pa: tuple[float, float]
    wall_s: float
    realtime_factor: float
    lockstep_timeouts: int
    watchdog_trips: int
    rejected_frames: int


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def run_scenario(scenario: Scenario, *, realtime: bool = False, channel: str | None = None,
                 progress: bool = False) -> DemoSummary:
    """Run ``scenario`` in-process over a virtual bus; figures from the simulator's truth."""
    node_cfg, plant_path = load_sim_node_config()
    plant = load_plant(plant_path).with_overrides(scenario.plant)
    sim = Simulator(plant, scenario.seed, scenario.schedule())
    codec = Codec()
    timing = TimingConfig("realtime" if realtime else "lockstep", node_cfg.timing.lockstep_timeout_s)
    node = SimNode(sim, node_cfg.node, codec, lockstep=not realtime)
    trajectory = Trajectory(scenario.trajectory)
    loop = ProportionalLoop(ProportionalLoopConfig(period_s=sim.period_s), trajectory, codec)
    bus_cfg = BusConfig("virtual", channel or f"ehfdi-demo-{os.getpid()}-{id(sim)}", 0)
    n = round(scenario.duration_s / sim.period_s)
    err = np.empty(n)
    p1 = np.empty(n)
    p2 = np.empty(n)
    t0 = time.perf_counter()
    with open_bus(bus_cfg) as node_bus, open_bus(bus_cfg) as ctrl_bus:
        rt = NodeRuntime(node_bus, node, timing)
        for k in range(n):
            st = sim.state
            err[k] = st.position_m - trajectory.sample(sim.t_s).position_m
            p1[k], p2[k] = st.p1_pa, st.p2_pa
            rt.start_period()
            _serve(ctrl_bus, loop)
            if realtime:
                rt.pump_until(t0 + (k + 1) * sim.period_s)
            else:
                rt.pump_until_answered(timing.lockstep_timeout_s)
            if progress and k % 2000 == 0:
                print(f"\r  t = {sim.t_s:6.2f} / {scenario.duration_s:g} s", end="",
                      file=sys.stderr, flush=True)
    if progress:
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr)
    wall = time.perf_counter() - t0
    onset = min((f.onset_s for f in scenario.schedule()), default=None)
    i0 = round(SETTLE_S / sim.period_s)
    i_f = round(onset / sim.period_s) if onset is not None else n
    return DemoSummary(
        scenario=scenario.name,
        controller="P+FF (built-in)",
        mode=timing.mode,
        duration_s=scenario.duration_s,
        fault_onset_s=onset,
        tracking_rms_m=_rms(err[i0:]),
        tracking_rms_before_fault_m=_rms(err[i0:max(i_f, i0)]),
        tracking_rms_after_fault_m=_rms(err[i_f:]) if onset is not None else None,
        tracking_max_m=float(np.max(np.abs(err[i0:]))),
        p1_range_pa=(float(p1.min()), float(p1.max())),
        p2_range_pa=(float(p2.min()), float(p2.max())),
        wall_s=wall,
        realtime_factor=scenario.duration_s / wall,
        lockstep_timeouts=rt.stats.lockstep_timeouts,
        watchdog_trips=node.watchdog_trips,
        rejected_frames=sum(asdict(node.receiver.counts).values()),
    )


def _serve(bus: can.BusABC, loop: ProportionalLoop) -> None:
    """Answer every sensor frame waiting on the controller's bus."""
    while (msg := bus.recv(timeout=0.0)) is not None:
        reply = loop.handle(msg.arbitration_id, bytes(msg.data))
        if reply is not None:
            bus.send(can.Message(arbitration_id=reply[0], data=reply[1], is_extended_id=False))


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
        ("P1 range [MPa]", f"{s.p1_range_pa[0] / 1e6:.3f} .. {s.p1_range_pa[1] / 1e6:.3f}"),
        ("P2 range [MPa]", f"{s.p2_range_pa[0] / 1e6:.3f} .. {s.p2_range_pa[1] / 1e6:.3f}"),
        ("fault onset [s]", "-" if s.fault_onset_s is None else f"{s.fault_onset_s:g}"),
        ("watchdog trips / rejected frames", f"{s.watchdog_trips} / {s.rejected_frames}"),
    ]
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        if args.duration <= 0:
            print("ehfdi demo: --duration must be positive", file=sys.stderr)
            return 2
        from dataclasses import replace

        scenario = replace(scenario, duration_s=args.duration)
    summary = run_scenario(scenario, realtime=args.realtime, progress=sys.stderr.isatty())
    print_summary(summary)
    if args.json:
        Path(args.json).write_text(json.dumps(asdict(summary), indent=2) + "\n")
        print(f"summary written to {args.json}")
    return 0
