#!/usr/bin/env python
"""Benchmark the opt-in real-time mode (``--rt-priority``, ehfdi/realtime.py), quiet and
under load, in one run (the last line printed is one JSON object).

The measurement is ``scripts/bench_service.py``'s section 3: the sim node's real-time
runtime and the service's runtime in two threads over python-can's ``virtual`` bus, pinned
to one CPU, for ``--seconds`` each: sensor -> command latency p50/p99/max, missed 1 ms
deadlines, node overruns and watchdog trips. Four cases, in this order:

1. normal scheduling, quiet machine;
2. real-time mode (SCHED_FIFO ``--priority``, memory locked, gc frozen and collected in the
   loops' slack), quiet;
3. normal scheduling with the load: one CPU-bound process of this script's own on every
   core (each pinned to its core, normal priority, a pure-Python busy loop);
4. real-time mode with the same load.

Goal: with the load and the real-time mode, p99 <= 1 ms and no watchdog trip in
60 s. Needs the privilege the mode needs (root or CAP_SYS_NICE, a memlock limit); without
it cases 2 and 4 are reported as refused with the reason.

Usage: ``python scripts/bench_realtime.py [--seconds S] [--priority N] [--cpu N] [--result NAME
| --no-result]``; the figures go to ``results/realtime_mode.json`` (ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from bench_service import realtime_run
from bench_timing import pinned

from dbc.config_io import ConfigError
from ehfdi.realtime import enter_realtime, leave_realtime
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario
from service.config import load_service_config

SOURCES = ["ehfdi/realtime.py", "service/runtime.py", "service/node.py", "service/pipeline.py",
           "sim_node/runtime.py", "dbc", "scripts/bench_service.py", "scripts/bench_timing.py"]
CASES = {"quiet": "normal scheduling, quiet", "quiet_rt": "real-time mode, quiet",
         "load": "normal scheduling, every CPU busy", "load_rt": "real-time mode, every CPU busy"}
GOAL_P99_US = 1000.0


def figures(out: dict[str, Any]) -> list[Figure]:
    figs = []
    for case, label in CASES.items():
        r = out[case]
        refused = "refused" in r
        goal_case = case == "load_rt"
        p99 = None if refused else r["latency_p99_us"]
        figs += [
            Figure(f"{case}.latency_p99_us", f"sensor -> command latency p99 ({label}, "
                   f"{out['seconds']:g} s)", p99, "us",
                   f"<= {GOAL_P99_US:g} us" if goal_case else None,
                   None if not goal_case or p99 is None else p99 <= GOAL_P99_US,
                   headline=goal_case),
            Figure(f"{case}.missed_deadlines", f"missed 1 ms deadlines ({label})",
                   None if refused else r["missed_deadlines"], "periods"),
            Figure(f"{case}.watchdog_trips", f"watchdog trips ({label})",
                   None if refused else r["watchdog_trips"], "trips",
                   "0" if goal_case else None,
                   None if not goal_case or refused else r["watchdog_trips"] == 0),
        ]
    return figs


def _burn(cpu: int) -> None:
    os.sched_setaffinity(0, {cpu})
    x = 0
    while True:
        x = (x + 1) & 0xFFFF


@contextmanager
def cpu_load(on: bool) -> Iterator[int]:
    """One busy process per core while inside (none when ``on`` is False); yields how many."""
    procs = []
    if on:
        ctx = multiprocessing.get_context("spawn")
        for cpu in sorted(os.sched_getaffinity(0)):
            p = ctx.Process(target=_burn, args=(cpu,), daemon=True)
            p.start()
            procs.append(p)
        time.sleep(1.0)  # let them start spinning
    try:
        yield len(procs)
    finally:
        for p in procs:
            p.kill()
            p.join()


def one_case(seconds: float, cpu: int, priority: int | None, load: bool) -> dict[str, Any]:
    service = load_service_config()
    scenario = dataclasses.replace(load_scenario("healthy"), duration_s=seconds)
    with cpu_load(load) as burners, pinned(cpu):
        idle: Callable[[], None] | None = None
        if priority is not None:
            try:
                rt = enter_realtime(priority)
            except ConfigError as exc:
                return {"refused": str(exc), "load_processes": burners}
            idle = rt.idle
        try:
            r: dict[str, Any] = dict(realtime_run(seconds, service, scenario, idle=idle))
        finally:
            if priority is not None:
                leave_realtime()
    r["load_processes"] = burners
    r["rt_priority"] = priority
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="each case (default 60 s)")
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority (default 50)")
    ap.add_argument("--cpu", type=int, default=None,
                    help="CPU the loop is pinned to (default: the lowest allowed one)")
    add_result_options(ap, "realtime_mode")
    args = ap.parse_args(argv)
    cpu = args.cpu if args.cpu is not None else min(os.sched_getaffinity(0))
    cases = {"quiet": (None, False), "quiet_rt": (args.priority, False),
             "load": (None, True), "load_rt": (args.priority, True)}
    out: dict[str, Any] = {"seconds": args.seconds, "cpu": cpu, "cpus": os.cpu_count()}
    for name, (priority, load) in cases.items():
        print(f"{name}: {args.seconds:g} s ...", file=sys.stderr, flush=True)
        r = one_case(args.seconds, cpu, priority, load)
        out[name] = r
        if "refused" in r:
            print(f"{name:9s} refused: {r['refused']}")
            continue
        print(f"{name:9s} latency p50 {r['latency_p50_us']:6.0f} us  p99 "
              f"{r['latency_p99_us']:6.0f} us  max {r['latency_max_us']:7.0f} us  missed "
              f"{r['missed_deadlines']:5d}  overruns {r['node_overruns']:5d}  watchdog trips "
              f"{r['watchdog_trips']}  fault decisions {r['fault_decisions']}")
    lr = out["load_rt"]
    if "refused" not in lr:
        met = lr["latency_p99_us"] <= 1000 and lr["watchdog_trips"] == 0
        print(f"goal under load with the real-time mode (p99 <= 1 ms, no watchdog trip): "
              f"{'met' if met else 'not met'}")
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out), script="scripts/bench_realtime.py", sources=SOURCES,
                     data=out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
