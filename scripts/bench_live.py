#!/usr/bin/env python
"""Benchmark the live view's cost to the service loop (``--live``, docs/live_view.md).

The loop: the service node in closed loop with the simulator, paced at its 1 ms period
(no bus: each sample's SENSOR_DATA frame through ``ServiceNode.handle``, its VALVE_CMD
drives the plant from the next period on), with the recorder's hot-path calls as the
driver makes them (rx, sample, tx, tick, flush). Timed per sample with
``time.perf_counter_ns``: from the frame's arrival to the recorder's flush, the loop's whole
work for the sample. The simulator's step and the wait for the next period are not timed.

Four modes, run in turn in every repeat (interleaved, so that all see the same machine):
``record`` (the MCAP log, as ``ehfdi service --record``), ``record_live`` (the same with
``--live``, and a viewer subscribed to every topic: ``scripts/live_client.py`` in a process
of its own), ``none`` (no log) and ``live`` (``--live`` alone, the viewer subscribed).
The process is pinned to one CPU (``--cpu``), the writer and the viewer to the others, as
``scripts/bench_service.py`` does, and runs in the real-time mode (``--rt-priority``,
default 10, as ``ehfdi service --rt-priority``: SCHED_FIFO, memory locked; 0: normal
scheduling), so that the other processes of a shared machine do not preempt the loop and
what is measured is the live view's effect on it; the writer drops the policy at its start,
the viewer is put back to normal scheduling when started. Per mode: the medians over the repeats of each run's
median and p99 [us]. The goal: ``record_live``'s p99 within 10 % of ``record``'s.

Usage: ``python scripts/bench_live.py [--seconds S] [--repeats N] [--cpu N | --no-pin]``;
the last line printed is one JSON object; the figures go to ``results/live_view.json``.
"""

import argparse
import dataclasses
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_timing import pinned, record_sample, stats_us

from dbc.frame import ReceivedFrame
from dbc.messages import NodeState, SensorData, ValveCommand
from ehfdi.live_option import live_url
from ehfdi.realtime import enter_realtime
from ehfdi.results import Figure, write_result
from ehfdi.scenario import load_scenario
from ehfdi.wiring import build_axis
from service.config import load_service_config
from service.recording.live import LiveAddress
from service.recording.recorder import McapRecorder
from service.recording.session import open_recorder

MODES = ("record", "record_live", "none", "live")
CLIENT = Path(__file__).resolve().parent / "live_client.py"
SUBSCRIBE_WAIT_S = 2.0
"""The viewer's start-up (its imports, the connection, the subscriptions) before the loop."""


def _off_cpu(pid: int) -> None:
    """Move process ``pid`` (the writer, the viewer), every thread of it (the live view's
    server threads start with the writer), to the CPUs this process is not pinned to."""
    others = set(range(os.cpu_count() or 1)) - os.sched_getaffinity(0)
    if not others:
        return
    for task in Path(f"/proc/{pid}/task").iterdir():
        os.sched_setaffinity(int(task.name), others)


def _viewer(rec: McapRecorder | None, seconds: float) -> "subprocess.Popen[str] | None":
    if rec is None or rec.live_port is None:
        return None
    proc = subprocess.Popen([sys.executable, str(CLIENT), live_url("127.0.0.1", rec.live_port),
                             "--seconds", str(seconds + 120)], stdout=subprocess.PIPE, text=True)
    _off_cpu(proc.pid)
    os.sched_setscheduler(proc.pid, os.SCHED_OTHER, os.sched_param(0))  # not the loop's policy
    time.sleep(SUBSCRIBE_WAIT_S)
    return proc


def one_run(mode: str, seconds: float, folder: Path) -> dict[str, Any]:
    """One paced run in ``mode``: the per-sample times' figures and the viewer's counts."""
    scenario = dataclasses.replace(load_scenario("healthy"), duration_s=seconds)
    axis = build_axis(scenario, service=load_service_config())
    sim, codec = axis.sim, axis.codec
    node = axis.service_node()
    children_cpu_s = _children_cpu_s()
    path = folder / f"{mode}.mcap" if mode.startswith("record") else None
    live = LiveAddress("127.0.0.1", 0) if mode.endswith("live") else None
    rec = open_recorder(path, axis.service_cfg, codec, live=live) if mode != "none" else None
    if rec is not None:
        _off_cpu(rec.writer_pid)
    viewer = _viewer(rec, seconds)
    n, period_s = axis.periods, sim.period_s
    times = np.empty(n, dtype=np.int64)
    clock, pending = time.perf_counter_ns, 0.0
    start = time.perf_counter()
    for k in range(n):
        if (wait_s := start + k * period_s - time.perf_counter()) > 0:
            time.sleep(wait_s)
        r = sim.measure()
        t = sim.t_s
        frame = ReceivedFrame(t, *codec.encode(SensorData(k % 16, NodeState.ACTIVE,
                                                          r.position_m, r.p1_pa, r.p2_pa)))
        t0 = clock()
        if rec is not None:
            rec.rx(frame)
        replies = node.handle(frame)
        if rec is not None:
            record_sample(rec, t, node, replies)
        times[k] = clock() - t0
        cmd = codec.decode(*replies[0])
        assert isinstance(cmd, ValveCommand)
        sim.step(pending)
        pending = cmd.spool_setpoint
    late = time.perf_counter() - start - n * period_s
    stats = rec.close() if rec is not None else None
    viewed: dict[str, Any] = {"messages": {}, "cpu_s": 0.0}
    if viewer is not None:
        out, _ = viewer.communicate(timeout=120)
        viewed = json.loads(out.splitlines()[-1])
    received: dict[str, int] = viewed["messages"]
    # the writer's CPU time: its process's and the viewer's (both reaped now), less the viewer's
    writer_cpu_s = _children_cpu_s() - children_cpu_s - viewed["cpu_s"]
    return {**stats_us(times), "samples": n, "late_at_end_s": round(late, 3),
            "recorder_dropped": stats.dropped if stats is not None else 0,
            "viewer_messages": sum(received.values()),
            "viewer_samples": received.get("/service/sample", 0),
            "writer_cpu_s": round(writer_cpu_s, 3), "viewer_cpu_s": viewed["cpu_s"]}


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def summary(runs: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, float]]:
    """Per mode: medians over the repeats of the per-run median and p99 [us]."""
    keys = ("median_us", "p99_us", "viewer_messages", "writer_cpu_s", "viewer_cpu_s")
    return {mode: {k: statistics.median(r[k] for r in rs) for k in keys}
            for mode, rs in runs.items()}


def paired_ratio(runs: dict[str, list[dict[str, Any]]], with_: str, without: str) -> float:
    """The median over the repeats of each repeat's p99 ratio (the two runs of a pair next
    to each other in time)."""
    return float(statistics.median(a["p99_us"] / b["p99_us"]
                                   for a, b in zip(runs[with_], runs[without], strict=True)))


def figures(s: dict[str, dict[str, float]], runs: dict[str, list[dict[str, Any]]]
            ) -> list[Figure]:
    ratio = s["record_live"]["p99_us"] / s["record"]["p99_us"]
    alone = s["live"]["p99_us"] / s["none"]["p99_us"]
    paired = paired_ratio(runs, "record_live", "record")
    out = [Figure(f"{mode}_{q}", f"loop time per sample, {q[:-3]}, {mode.replace('_', ' + ')}",
                  round(s[mode][q], 1), "us") for mode in MODES for q in ("median_us", "p99_us")]
    return [*out,
            Figure("p99_ratio_live_over_record", "loop p99 with --live over without (both "
                   "recording)", round(ratio, 3), "", "<= 1.10", ratio <= 1.10, headline=True),
            Figure("p99_ratio_live_over_record_paired", "the same, median over the repeats of "
                   "each repeat's ratio", round(paired, 3), "", "<= 1.10", paired <= 1.10),
            Figure("p99_ratio_live_alone_over_none", "loop p99 with --live alone over no log "
                   "(the recorder's hot path added)", round(alone, 3), ""),
            Figure("viewer_messages_per_run", "messages the viewer received per run "
                   "(record + live)", s["record_live"]["viewer_messages"], ""),
            Figure("writer_cpu_record_s", "writer process CPU time per run, recording",
                   round(s["record"]["writer_cpu_s"], 2), "s"),
            Figure("writer_cpu_record_live_s", "writer process CPU time per run, recording "
                   "+ live", round(s["record_live"]["writer_cpu_s"], 2), "s"),
            Figure("viewer_cpu_s", "viewer process CPU time per run (scripts/live_client.py)",
                   round(s["record_live"]["viewer_cpu_s"], 2), "s")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="paced seconds per run (default 8)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each mode (default 3)")
    ap.add_argument("--cpu", type=int, default=0, help="the CPU the loop is pinned to (default 0)")
    ap.add_argument("--no-pin", action="store_true", help="leave the affinity alone")
    ap.add_argument("--rt-priority", type=int, default=10,
                    help="SCHED_FIFO priority of the loop (default 10; 0: normal scheduling)")
    args = ap.parse_args(argv)
    if args.rt_priority:
        enter_realtime(args.rt_priority, collect_in_slack=False)
    runs: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    with tempfile.TemporaryDirectory() as d, pinned(None if args.no_pin else args.cpu):
        for k in range(args.repeats):
            for mode in MODES:
                runs[mode].append(r := one_run(mode, args.seconds, Path(d)))
                print(f"repeat {k + 1} {mode:<12} median {r['median_us']:7.1f} us  p99 "
                      f"{r['p99_us']:7.1f} us  writer CPU {r['writer_cpu_s']:.2f} s  viewer "
                      f"{r['viewer_messages']} messages, CPU {r['viewer_cpu_s']:.2f} s",
                      flush=True)
    s = summary(runs)
    figs = figures(s, runs)
    for f in figs:
        print(f"  {f.label}: {f.value} {f.unit}" + (f" (goal {f.goal}: {'met' if f.met else 'NOT met'})"
                                                    if f.goal else ""))
    data = {"seconds": args.seconds, "repeats": args.repeats, "pinned_cpu": None if args.no_pin
            else args.cpu, "rt_priority": args.rt_priority,
            "interpreted": os.environ.get("EHFDI_INTERPRETED") == "1",
            "summary": s, "runs": runs}
    path = write_result("live_view", figs, script="scripts/bench_live.py",
                        sources=["service/recording", "service/node.py", "ehfdi/live_option.py"],
                        data=data)
    print(f"written to {path}")
    print(json.dumps({f.key: f.value for f in figs}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
