#!/usr/bin/env python
"""Benchmark: how many axes the *service* runs at 1 kHz on one core when the plants are
elsewhere (the goal: at least 6 with sensor -> command latency p99 <= 1 ms and no
missed deadline in 60 s). The last line printed is one JSON object.

``scripts/bench_axes.py`` runs the N plant simulations on the service's own core (the
``virtual`` bus does not cross processes), so its count is a lower bound. Here the N sim
nodes run in a child process pinned to the other CPU, as a valve ECU or a separate
simulator machine would, and the service's N axes in this process pinned to ``--cpu``,
both in the real-time mode (docs/realtime.md), over python-can's ``udp_multicast`` bus
inside a private network namespace (loopback only; the script re-runs itself under
``unshare -n``, which needs root). Each bus of the placement (as many axes per bus as the
service's bus budget admits, three at 1 ms) is a multicast port of its own. The latency
is measured in the node process (when sensor frame k was sent, when the command echoing
it arrived: one clock), so it includes two trips through the kernel's UDP loopback; the
first ``WARM_UP_S`` of each run (the child process loading its compiled kernels) are not
counted. The service's kernels are loaded before, by a 1 s one-axis run on the virtual
bus.

Usage: ``python scripts/bench_axes_split.py [--seconds S] [--max-axes N] [--cpu N]
[--keep-going] [--result NAME | --no-result]``; the figures go to
``results/axes_split.json`` (ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

import can
from bench_axes import (
    AXES_GOAL,
    LATENCY_GOAL_US,
    SOURCES,
    WARM_UP_S,
    Latencies,
    on_buses,
    run_axes_threads,
)
from bench_service import latency_summary
from bench_timing import pinned

from dbc.config_io import ConfigError
from ehfdi.realtime import enter_realtime, leave_realtime
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario
from ehfdi.wiring import build_axis
from service.runtime import ServiceRuntime
from sim_node.config import TimingConfig
from sim_node.runtime import NodeRuntime

GROUP = "239.74.163.9"
PORT_BASE = 43200  # bus k is port PORT_BASE + k (one socket receives every group of a port)
IN_NETNS = "EHFDI_BENCH_NETNS"
NETNS_SETUP = ("ip link set lo up && ip link set lo multicast on && "
               "ip route add 224.0.0.0/4 dev lo && exec \"$@\"")
START_TIMEOUT_S = 120.0


def figures(out: dict[str, Any]) -> list[Figure]:
    figs = [
        Figure("axes_meeting_goal", f"service axes at 1 kHz on one core, plants on the other, "
               f"p99 <= 1 ms and no missed deadline in {out['seconds']:g} s",
               out["axes_meeting_goal"], "axes", f">= {AXES_GOAL}",
               out["axes_meeting_goal"] >= AXES_GOAL),
        Figure("axes_meeting_p99", "service axes with p99 <= 1 ms alone", out["axes_meeting_p99"],
               "axes"),
    ]
    for r in out["runs"]:
        figs.append(Figure(f"axes_{r['axes']}.latency_p99_us",
                           f"{r['axes']} axes: worst axis's latency p99", r["latency_p99_us"], "us"))
    return figs


def _udp_bus(bus_index: int) -> can.BusABC:
    return can.Bus(interface="udp_multicast", channel=GROUP, port=PORT_BASE + bus_index)


def node_child(n_axes: int, seconds: float, cpu: int, priority: int) -> int:
    """The child: the N sim nodes in real time for WARM_UP_S + ``seconds``, per bus one
    node runtime thread; prints the worst axis's figures over ``seconds`` as JSON."""
    os.sched_setaffinity(0, {cpu})
    cfgs = on_buses(n_axes)
    healthy = dataclasses.replace(load_scenario("healthy"), duration_s=WARM_UP_S + seconds)
    axes = [build_axis(dataclasses.replace(healthy, seed=k + 1), service=cfg)
            for k, cfg in enumerate(cfgs)]
    period_s = axes[0].sim.period_s
    n = round((WARM_UP_S + seconds) / period_s)
    skip = round(WARM_UP_S / period_s)
    nodes = [a.sim_node(lockstep=False) for a in axes]
    lat = Latencies([a.codec for a in axes], n)
    channels = sorted({c.bus.channel for c in cfgs})
    idle = enter_realtime(priority).idle
    try:
        with ExitStack() as stack:
            threads, runtimes = [], []
            for b, channel in enumerate(channels):
                idx = [i for i, c in enumerate(cfgs) if c.bus.channel == channel]
                bus = stack.enter_context(_udp_bus(b))
                rt = NodeRuntime(bus, nodes[idx[0]], TimingConfig("realtime"),
                                 on_sent=lat.on_sent, on_received=lat.on_received, idle=idle,
                                 axes=[nodes[i] for i in idx[1:]])
                runtimes.append(rt)
                threads.append(threading.Thread(target=rt.run, args=(threading.Event(), n)))
            for t in threads:
                t.start()
            for t in threads:
                t.join()
    finally:
        leave_realtime()
    per_axis = [latency_summary(lat.sent[i, skip:], lat.arrived[i, skip:], n - skip, period_s)
                for i in range(n_axes)]
    print(json.dumps({
        "latency_p50_us": max(r["latency_p50_us"] for r in per_axis),
        "latency_p99_us": max(r["latency_p99_us"] for r in per_axis),
        "latency_max_us": max(r["latency_max_us"] for r in per_axis),
        "missed_deadlines": max(r["missed_deadlines"] for r in per_axis),
        "unanswered": max(r["unanswered"] for r in per_axis),
        "node_overruns": sum(rt.stats.overruns for rt in runtimes),
        "watchdog_trips": sum(nd.watchdog_trips for nd in nodes),
    }), flush=True)
    return 0


def run_split(n_axes: int, seconds: float, node_cpu: int, priority: int,
              idle: Callable[[], None]) -> dict[str, Any]:
    """The service's N axes here (one runtime thread per bus), the nodes in a child."""
    cfgs = on_buses(n_axes)
    svcs = [build_axis(load_scenario("healthy"), service=cfg).service_node() for cfg in cfgs]
    channels = sorted({c.bus.channel for c in cfgs})
    stop = threading.Event()
    with ExitStack() as stack:
        threads = []
        for b, channel in enumerate(channels):
            idx = [i for i, c in enumerate(cfgs) if c.bus.channel == channel]
            bus = stack.enter_context(_udp_bus(b))
            srt = ServiceRuntime(bus, svcs[idx[0]], idle=idle, axes=[(svcs[i], None) for i in idx[1:]])
            threads.append(threading.Thread(target=srt.run, args=(stop,)))
        for t in threads:
            t.start()
        cmd = [sys.executable, __file__, "--node-child", str(n_axes), "--seconds", str(seconds),
               "--cpu", str(node_cpu), "--priority", str(priority)]
        try:
            child = subprocess.run(cmd, capture_output=True, text=True,
                                   timeout=START_TIMEOUT_S + WARM_UP_S + seconds)
        finally:
            stop.set()
            for t in threads:
                t.join()
    if child.returncode != 0:
        raise RuntimeError(f"node process exited {child.returncode}:\n{child.stderr[-3000:]}")
    r = json.loads(child.stdout.strip().splitlines()[-1])
    # the service's own decisions over the whole run (warm-up included)
    return {"axes": n_axes, "buses": len(channels), **r,
            "fault_decisions": sum(len(s.fault_history) for s in svcs)}


def _in_netns(argv: list[str]) -> int:
    """Re-run this script in a private network namespace (multicast on loopback only)."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        print("bench_axes_split: needs unshare (util-linux) and ip (iproute2)", file=sys.stderr)
        return 2
    env = dict(os.environ, **{IN_NETNS: "1"})
    cmd = ["unshare", "-n", "sh", "-c", NETNS_SETUP, "sh", sys.executable, __file__, *argv]
    return subprocess.run(cmd, env=env).returncode


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="each N (default 60 s)")
    ap.add_argument("--max-axes", type=int, default=8, help="largest N tried (default 8)")
    ap.add_argument("--cpu", type=int, default=None,
                    help="the service's CPU (default: the lowest allowed one; the nodes get "
                    "the highest)")
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority (default 50)")
    ap.add_argument("--keep-going", action="store_true",
                    help="try every N up to --max-axes, not only until the first miss")
    ap.add_argument("--node-child", type=int, default=None, help=argparse.SUPPRESS)
    add_result_options(ap, "axes_split")
    return ap.parse_args(argv)


def sweep(args: argparse.Namespace, node_cpu: int, idle: Callable[[], None],
          out: dict[str, Any]) -> tuple[int, int]:
    """N = 1, 2, ... axes (until the first that misses the goal, or ``--max-axes``), each
    run appended to ``out["runs"]``: the largest N meeting the goal, and meeting p99 alone."""
    best = best_p99 = 0
    run_axes_threads(1, WARM_UP_S, idle)  # loads the service's compiled kernels
    for n_axes in range(1, args.max_axes + 1):
        print(f"{n_axes} axes: {args.seconds:g} s ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        r = run_split(n_axes, args.seconds, node_cpu, args.priority, idle)
        r["wall_s"] = round(time.perf_counter() - t0, 1)
        out["runs"].append(r)
        p99_ok = r["latency_p99_us"] <= LATENCY_GOAL_US
        ok = p99_ok and r["missed_deadlines"] == 0
        best_p99 = n_axes if p99_ok and best_p99 == n_axes - 1 else best_p99
        best = n_axes if ok and best == n_axes - 1 else best
        print(f"{n_axes} axes  p50 {r['latency_p50_us']:6.0f} us  p99 "
              f"{r['latency_p99_us']:6.0f} us  max {r['latency_max_us']:7.0f} us  "
              f"missed {r['missed_deadlines']:5d}  unanswered {r['unanswered']:5d}  "
              f"watchdog trips {r['watchdog_trips']}  buses {r['buses']}  "
              f"{'ok' if ok else 'goal missed'}", flush=True)
        if not ok and not args.keep_going:
            break
    return best, best_p99


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    if args.node_child is not None:
        assert args.cpu is not None
        return node_child(args.node_child, args.seconds, args.cpu, args.priority)
    if os.environ.get(IN_NETNS) != "1":
        return _in_netns(argv)
    allowed = sorted(os.sched_getaffinity(0))
    cpu = args.cpu if args.cpu is not None else allowed[0]
    others = [c for c in allowed if c != cpu]
    if not others:
        print("bench_axes_split: needs two CPUs (one for the service, one for the nodes)",
              file=sys.stderr)
        return 2
    node_cpu = others[-1]
    out: dict[str, Any] = {"seconds": args.seconds, "cpu": cpu, "node_cpu": node_cpu,
                           "runs": []}
    with pinned(cpu):
        try:
            idle = enter_realtime(args.priority).idle
        except ConfigError as exc:
            print(f"bench_axes_split: {exc}", file=sys.stderr)
            return 2
        try:
            best, best_p99 = sweep(args, node_cpu, idle, out)
        finally:
            leave_realtime()
    out["axes_meeting_goal"] = best
    out["axes_meeting_p99"] = best_p99
    print(f"service axes at 1 kHz on CPU {cpu} (nodes on CPU {node_cpu}) with p99 <= 1 ms and "
          f"no missed deadline: {best} (goal: at least 6); with p99 <= 1 ms alone: {best_p99}")
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out), script="scripts/bench_axes_split.py",
                     sources=[*SOURCES, "scripts/bench_axes.py"], data=out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
