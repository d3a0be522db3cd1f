#!/usr/bin/env python
"""Benchmark: how many axes one core runs at 1 kHz (the goal: at least 6 with sensor
-> command latency p99 <= 1 ms and no missed deadline in 60 s). The last line printed is
one JSON object.

For N = 1, 2, ... (up to ``--max-axes``, stopping after the first N that misses the goal
unless ``--keep-going``, which also counts the axes meeting the latency half alone):
N healthy axes (node ids 1..N, seeds 1..N) in one sim node runtime and one service
runtime, as ``ehfdi sim-node --axes N`` and ``ehfdi service --axes FILE`` run them, each
runtime in its own thread over python-can's ``virtual`` bus (as many axes on a bus as the
service's bus budget admits, three at 1 ms; one node and one service runtime thread per
bus, as ``ehfdi service --axes`` runs several buses), the whole process pinned to
one CPU and, unless ``--no-rt``, in the real-time mode (docs/realtime.md). Per axis: the
latency from the node's sending of sensor frame k to the arrival of the command that
echoes it; a deadline is missed when that command has not arrived by the start of the
next period. The figures are the worst axis's. A 1 s one-axis run first, not measured,
loads the compiled kernels (a cost of the process's start, not of its steady state).

The N plant simulations share the core with the service here (python-can's ``virtual``
bus does not cross processes; the GIL makes two threads one core anyway): a deployment
with the node on its own machine leaves the service the whole core, so the count is a
lower bound. Needs root or CAP_SYS_NICE for the real-time mode (else ``--no-rt``).

Usage: ``python scripts/bench_axes.py [--seconds S] [--max-axes N] [--cpu N] [--no-rt]
[--result NAME | --no-result]``; the figures go to ``results/axes.json`` (ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import os
import sys
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

import can
import numpy as np
from bench_service import latency_summary
from bench_timing import pinned

from dbc.config_io import ConfigError
from dbc.messages import ControlWord, ValveCommand
from ehfdi.axes import check_axes, numbered_axes
from ehfdi.realtime import enter_realtime, leave_realtime
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario
from ehfdi.wiring import build_axis
from service.config import ServiceConfig, load_service_config
from service.runtime import ServiceRuntime
from sim_node.config import TimingConfig
from sim_node.runtime import NodeRuntime

LATENCY_GOAL_US = 1000.0
WARM_UP_S = 1.0  # one axis, discarded: the process's first steps load the compiled kernels
AXES_GOAL = 6
SOURCES = ["service/runtime.py", "service/node.py", "service/pipeline.py", "service/fdi",
           "service/accommodation", "sim_node", "dbc", "ehfdi/axes.py", "ehfdi/realtime.py",
           "ehfdi/wiring.py", "scripts/bench_service.py"]


def figures(out: dict[str, Any]) -> list[Figure]:
    how = "real-time mode" if out["rt"] else "normal scheduling"
    figs = [
        Figure("axes_meeting_goal", f"axes at 1 kHz on one core, plants on it too, with p99 <= "
               f"1 ms and no missed deadline in {out['seconds']:g} s ({how})",
               out["axes_meeting_goal"], "axes", f">= {AXES_GOAL}",
               out["axes_meeting_goal"] >= AXES_GOAL),
        Figure("axes_meeting_p99", f"axes with p99 <= 1 ms alone ({how})",
               out["axes_meeting_p99"], "axes"),
    ]
    for r in out["runs"]:
        figs.append(Figure(f"axes_{r['axes']}.latency_p99_us",
                           f"{r['axes']} axes: worst axis's latency p99 ({how})",
                           r["latency_p99_us"], "us"))
    return figs


class Latencies:
    """Per axis: when sensor frame k was sent and when its command arrived (perf_counter)."""

    def __init__(self, codecs: list[Any], n: int) -> None:
        self.sensor = {c.frame_id("SENSOR_DATA"): i for i, c in enumerate(codecs)}
        self.command = {c.frame_id("VALVE_CMD"): i for i, c in enumerate(codecs)}
        self.codecs = codecs
        self.n = n
        self.sent = np.full((len(codecs), n), np.nan)
        self.arrived = np.full((len(codecs), n), np.nan)
        self.count = [0] * len(codecs)

    def on_sent(self, msg: can.Message) -> None:
        i = self.sensor.get(msg.arbitration_id)
        if i is not None and self.count[i] < self.n:
            self.sent[i, self.count[i]] = time.perf_counter()
            self.count[i] += 1

    def on_received(self, msg: can.Message) -> None:
        t = time.perf_counter()
        i = self.command.get(msg.arbitration_id)
        if i is None or self.count[i] == 0:
            return
        cmd = self.codecs[i].decode(msg.arbitration_id, bytes(msg.data))
        if not isinstance(cmd, ValveCommand) or cmd.control_word is not ControlWord.ACTIVE:
            return
        last = self.count[i] - 1
        k = last - ((last - cmd.sensor_counter) % 16)
        if k >= 0 and np.isnan(self.arrived[i, k]):
            self.arrived[i, k] = t


def on_buses(n_axes: int) -> list[ServiceConfig]:
    """N axes (node ids 1..N), as many on each bus as its budget admits (the service's own
    check: ``ehfdi.axes.check_axes``), further buses for the rest."""
    cfgs = numbered_axes(load_service_config(), n_axes)
    per_bus = 1
    while per_bus < n_axes:
        try:
            check_axes(cfgs[:per_bus + 1], "bench")
        except ConfigError:
            break
        per_bus += 1
    placed = [dataclasses.replace(c, bus=dataclasses.replace(c.bus, channel=f"bus{k // per_bus}"))
              for k, c in enumerate(cfgs)]
    check_axes(placed, "bench")
    return placed


def run_axes_threads(n_axes: int, seconds: float,
                     idle: Callable[[], None] | None) -> dict[str, Any]:
    """N axes in real time for ``seconds``: per bus (a ``virtual`` channel) one node runtime
    and one service runtime thread, as ``ehfdi service --axes`` runs several buses; the
    worst axis's figures."""
    cfgs = on_buses(n_axes)
    healthy = dataclasses.replace(load_scenario("healthy"), duration_s=seconds)
    axes = [build_axis(dataclasses.replace(healthy, seed=k + 1), service=cfg)
            for k, cfg in enumerate(cfgs)]
    period_s = axes[0].sim.period_s
    n = round(seconds / period_s)
    nodes = [a.sim_node(lockstep=False) for a in axes]
    svcs = [a.service_node() for a in axes]
    lat = Latencies([a.codec for a in axes], n)
    buses = sorted({c.bus.channel for c in cfgs})
    stop = threading.Event()
    node_rts: list[NodeRuntime] = []
    node_threads, svc_threads = [], []
    with ExitStack() as stack:
        for channel in buses:
            idx = [i for i, c in enumerate(cfgs) if c.bus.channel == channel]
            name = f"ehfdi-bench-axes-{os.getpid()}-{n_axes}-{channel}"
            node_bus = stack.enter_context(can.Bus(interface="virtual", channel=name))
            svc_bus = stack.enter_context(can.Bus(interface="virtual", channel=name))
            rt = NodeRuntime(node_bus, nodes[idx[0]], TimingConfig("realtime"),
                             on_sent=lat.on_sent, on_received=lat.on_received, idle=idle,
                             axes=[nodes[i] for i in idx[1:]])
            srt = ServiceRuntime(svc_bus, svcs[idx[0]], idle=idle,
                                 axes=[(svcs[i], None) for i in idx[1:]])
            node_rts.append(rt)
            svc_threads.append(threading.Thread(target=srt.run, args=(stop,)))
            node_threads.append(threading.Thread(target=rt.run, args=(threading.Event(), n)))
        for t in svc_threads:
            t.start()
        time.sleep(0.05)
        wall0 = time.perf_counter()
        for t in node_threads:
            t.start()
        for t in node_threads:
            t.join()
        wall = time.perf_counter() - wall0
        stop.set()
        for t in svc_threads:
            t.join()
    per_axis = [latency_summary(lat.sent[i], lat.arrived[i], n, period_s)
                for i in range(n_axes)]
    worst = max(per_axis, key=lambda r: (r["missed_deadlines"], r["latency_p99_us"]))
    return {
        "axes": n_axes,
        "buses": len(buses),
        "wall_s": round(wall, 3),
        "latency_p50_us": worst["latency_p50_us"],
        "latency_p99_us": max(r["latency_p99_us"] for r in per_axis),
        "latency_max_us": max(r["latency_max_us"] for r in per_axis),
        "missed_deadlines": max(r["missed_deadlines"] for r in per_axis),
        "node_overruns": sum(rt.stats.overruns for rt in node_rts),
        "watchdog_trips": sum(nd.watchdog_trips for nd in nodes),
        "fault_decisions": sum(len(s.fault_history) for s in svcs),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="each N (default 60 s)")
    ap.add_argument("--max-axes", type=int, default=8, help="largest N tried (default 8)")
    ap.add_argument("--cpu", type=int, default=None,
                    help="CPU to pin to (default: the lowest allowed one)")
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority (default 50)")
    ap.add_argument("--no-rt", action="store_true", help="normal scheduling")
    ap.add_argument("--keep-going", action="store_true",
                    help="try every N up to --max-axes, not only until the first miss")
    add_result_options(ap, "axes")
    args = ap.parse_args(argv)
    cpu = args.cpu if args.cpu is not None else min(os.sched_getaffinity(0))
    out: dict[str, Any] = {"seconds": args.seconds, "cpu": cpu, "rt": not args.no_rt, "runs": []}
    best = 0
    best_p99 = 0  # the largest N whose p99 <= 1 ms, missed deadlines or not
    with pinned(cpu):
        idle = None
        if not args.no_rt:
            try:
                idle = enter_realtime(args.priority).idle
            except ConfigError as exc:
                print(f"bench_axes: {exc} (or use --no-rt)", file=sys.stderr)
                return 2
        try:
            # warm-up, not measured: the first steps of a process load the compiled kernels
            run_axes_threads(1, WARM_UP_S, idle)
            for n_axes in range(1, args.max_axes + 1):
                print(f"{n_axes} axes: {args.seconds:g} s ...", file=sys.stderr, flush=True)
                r = run_axes_threads(n_axes, args.seconds, idle)
                out["runs"].append(r)
                ok = r["latency_p99_us"] <= LATENCY_GOAL_US and r["missed_deadlines"] == 0
                print(f"{n_axes} axes  p50 {r['latency_p50_us']:6.0f} us  p99 "
                      f"{r['latency_p99_us']:6.0f} us  max {r['latency_max_us']:7.0f} us  "
                      f"missed {r['missed_deadlines']:5d}  watchdog trips "
                      f"{r['watchdog_trips']}  buses {r['buses']}  "
                      f"{'ok' if ok else 'goal missed'}", flush=True)
                if r["latency_p99_us"] <= LATENCY_GOAL_US and best_p99 == n_axes - 1:
                    best_p99 = n_axes
                if ok and best == n_axes - 1:
                    best = n_axes
                if not ok and not args.keep_going:
                    break
        finally:
            if not args.no_rt:
                leave_realtime()
    out["axes_meeting_goal"] = best
    out["axes_meeting_p99"] = best_p99
    print(f"axes at 1 kHz on one core with p99 <= 1 ms and no missed deadline: {best} "
          f"(goal: at least 6); with p99 <= 1 ms alone: {best_p99}"
          f"{'' if args.keep_going or best_p99 <= best else ' or more (see --keep-going)'}")
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out), script="scripts/bench_axes.py", sources=SOURCES,
                     data=out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
