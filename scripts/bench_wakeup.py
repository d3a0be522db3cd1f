#!/usr/bin/env python
"""How late one Python thread wakes for a 1 ms period, with normal and SCHED_FIFO
scheduling, quiet and with every CPU busy: what the real-time mode's scheduler part does by
itself, without the service's two threads and the bus (docs/realtime.md, "Measured").
The last line printed is one JSON object.

Each case runs in a fresh process pinned to ``--cpu``: ``--wakeups`` periods of 1 ms, each
a sleep until the next absolute deadline on the monotonic clock; the lateness is the time
from the deadline to the return of the sleep. The load is one CPU-bound process per core
(normal priority, pinned to its core: ``bench_realtime.cpu_load``). Needs root or
CAP_SYS_NICE for the SCHED_FIFO cases (otherwise they are reported as refused).

Usage: ``python scripts/bench_wakeup.py [--wakeups N] [--priority P] [--cpu K] [--result NAME
| --no-result]``; the figures go to ``results/wakeup.json`` (ehfdi/results.py).
"""

import argparse
import json
import multiprocessing
import os
import sys
import time
from typing import Any

import numpy as np
from bench_realtime import cpu_load

from ehfdi.results import Figure, add_result_options, result_name, write_result

SOURCES = ["scripts/bench_realtime.py"]
"""Nothing of the service runs here: the scheduler's part alone (and the load's code)."""
CASES = {"quiet": "normal scheduling, quiet", "quiet_fifo": "SCHED_FIFO, quiet",
         "load": "normal scheduling, every CPU busy", "load_fifo": "SCHED_FIFO, every CPU busy"}


def figures(out: dict[str, Any]) -> list[Figure]:
    figs = []
    for case, label in CASES.items():
        r = out[case]
        for stat in ("p99_us", "max_us"):
            figs.append(Figure(f"{case}.{stat}", f"1 ms wake-up lateness {stat[:-3]} ({label})",
                               r.get(stat), "us"))
    return figs


def _wake(cpu: int, priority: int | None, n: int, out: Any) -> None:
    os.sched_setaffinity(0, {cpu})
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except PermissionError as exc:
            out.send({"refused": str(exc)})
            return
    late = np.empty(n)
    deadline = time.monotonic()
    for k in range(n):
        deadline += 1e-3
        wait = deadline - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        late[k] = time.monotonic() - deadline
    us = late * 1e6
    out.send({"p50_us": round(float(np.percentile(us, 50)), 1),
              "p99_us": round(float(np.percentile(us, 99)), 1),
              "max_us": round(float(us.max()), 1), "wakeups": n})


def one_case(cpu: int, priority: int | None, load: bool, n: int) -> dict[str, Any]:
    ctx = multiprocessing.get_context("spawn")
    with cpu_load(load):
        recv, send = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_wake, args=(cpu, priority, n, send))
        p.start()
        result: dict[str, Any] = recv.recv()
        p.join()
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--wakeups", type=int, default=5000, help="periods per case (default 5000)")
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority (default 50)")
    ap.add_argument("--cpu", type=int, default=None, help="CPU (default the lowest allowed)")
    add_result_options(ap, "wakeup")
    args = ap.parse_args(argv)
    cpu = args.cpu if args.cpu is not None else min(os.sched_getaffinity(0))
    out: dict[str, Any] = {"cpu": cpu, "wakeups": args.wakeups}
    for name, priority, load in (("quiet", None, False), ("quiet_fifo", args.priority, False),
                                 ("load", None, True), ("load_fifo", args.priority, True)):
        r = one_case(cpu, priority, load, args.wakeups)
        out[name] = r
        if "refused" in r:
            print(f"{name:10s} refused: {r['refused']}")
        else:
            print(f"{name:10s} lateness p50 {r['p50_us']:7.1f} us  p99 {r['p99_us']:7.1f} us  "
                  f"max {r['max_us']:8.1f} us")
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out), script="scripts/bench_wakeup.py", sources=SOURCES,
                     data=out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
