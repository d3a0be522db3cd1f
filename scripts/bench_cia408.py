#!/usr/bin/env python
"""Benchmark the CiA 408 profile against the DBC profile, in real time, in one run.

Each profile runs the healthy scenario for ``--seconds`` (default 60 s) over python-can's
``virtual`` bus, the simulated node in one thread and ``ServiceRuntime.run`` in another
(as ``scripts/bench_service.py`` section 3 does; the process pinned to one CPU, ``--cpu N``
or ``--no-pin``), plus a third bus handle on the channel that nobody reads during the run:
its queue keeps every frame with the time it was sent (the virtual bus stamps a frame
with ``time.time()`` when it is sent), read after the run, so measuring costs the loop
nothing.

CiA 408: the valve's real-time runtime (the plant on its own 1 ms clock, each SYNC
answered when it arrives), booted by the service over SDO first, then the SYNC from
python-can's ``send_periodic`` on a handle of its own (a python-can thread on ``virtual``;
the kernel's broadcast manager on SocketCAN). Figures: the SYNC period (p50, p99, max of
the intervals, and the jitter |interval - cycle| p99), SYNC -> RPDO latency (the RPDO
that follows each SYNC before the next one: the valve's TPDOs plus the service's sample,
p50/p99/max), cycles without both TPDOs, cycles without an RPDO.

DBC: the node's sensor frame starts the period. The same figures with SENSOR_DATA in the
SYNC's place and VALVE_CMD in the RPDO's.

Usage: ``python scripts/bench_cia408.py [--seconds S] [--cpu N | --no-pin] [--result NAME |
--no-result]``; the last line printed is one JSON object; the figures go to
``results/cia408.json`` (ehfdi/results.py).
"""

import argparse
import dataclasses
import gc
import json
import os
import platform
import sys
import threading
import time
from itertools import pairwise
from typing import Any

import can
import numpy as np
from bench_timing import pinned

from dbc import cia408 as co
from dbc.codec import Codec
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario
from ehfdi.wiring import build_axis
from service.cia408_boot import boot_on_bus, start_sync
from service.cia408_device import CiA408Device
from service.node import ServiceNode
from service.pipeline import Pipeline
from service.runtime import ServiceRuntime
from sim_node.cia408_runtime import ValveRuntime
from sim_node.cia408_valve import CiA408Valve
from sim_node.config import TimingConfig
from sim_node.runtime import NodeRuntime

NODE_ID = 1
SOURCES = ["dbc/cia408.py", "service/cia408_boot.py", "service/cia408_device.py",
           "service/runtime.py", "service/node.py", "service/pipeline.py",
           "sim_node/cia408_runtime.py", "sim_node/cia408_valve.py", "sim_node/runtime.py",
           "ehfdi/wiring.py"]


def figures(out: dict[str, Any]) -> list[Figure]:
    figs = []
    for profile, start, answer in (("dbc", "SENSOR_DATA", "VALVE_CMD"), ("cia408", "SYNC", "RPDO1")):
        r = out[profile]
        where = f"{'DBC' if profile == 'dbc' else 'CiA 408'} profile, {out['seconds']:g} s"
        figs += [
            Figure(f"{profile}.latency_p99_us", f"{start} -> {answer} latency p99 ({where})",
                   r["latency_p99_us"], "us"),
            Figure(f"{profile}.latency_max_us", f"{start} -> {answer} latency max ({where})",
                   r["latency_max_us"], "us"),
            Figure(f"{profile}.jitter_p99_us", f"cycle jitter |interval - cycle| p99 ({where})",
                   r["jitter_p99_us"], "us"),
            Figure(f"{profile}.cycles_unanswered", f"cycles unanswered (no {answer}), of "
                   f"{r['cycles']} ({where})", r["cycles_unanswered"], "cycles", "0",
                   r["cycles_unanswered"] == 0),
            Figure(f"{profile}.cycles_missing_data", f"cycles missing sensor data ({where})",
                   r["cycles_missing_data"], "cycles"),
        ]
    return figs


def _drain(bus: can.BusABC) -> list[tuple[int, float]]:
    out = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        out.append((msg.arbitration_id, msg.timestamp))
    return out


def cycle_figures(frames: list[tuple[int, float]], start_id: int, answer_id: int,
                  data_ids: tuple[int, ...], cycle_s: float) -> dict[str, object]:
    """Per cycle (from one ``start_id`` frame to the next): its interval, the first
    ``answer_id`` frame's delay after it, whether every ``data_ids`` frame came."""
    starts = [i for i, (cid, _) in enumerate(frames) if cid == start_id]
    intervals, latency = [], []
    no_data = no_answer = 0
    for a, b in pairwise(starts):
        t0 = frames[a][1]
        intervals.append(frames[b][1] - t0)
        inside = frames[a + 1:b]
        ids = {cid for cid, _ in inside}
        if not all(d in ids for d in data_ids):
            no_data += 1
        answer = next((t for cid, t in inside if cid == answer_id), None)
        if answer is None:
            no_answer += 1
        else:
            latency.append(answer - t0)
    iv = np.array(intervals) * 1e6
    worst = int(np.argmax(iv))
    lat = np.array(latency) * 1e6
    return {
        "cycles": len(intervals),
        "period_p50_us": round(float(np.percentile(iv, 50)), 1),
        "period_p99_us": round(float(np.percentile(iv, 99)), 1),
        "period_max_us": round(float(iv.max()), 1),
        "period_max_at_cycle": worst,
        "jitter_p99_us": round(float(np.percentile(np.abs(iv - cycle_s * 1e6), 99)), 1),
        "latency_p50_us": round(float(np.percentile(lat, 50)), 1) if lat.size else None,
        "latency_p99_us": round(float(np.percentile(lat, 99)), 1) if lat.size else None,
        "latency_max_us": round(float(lat.max()), 1) if lat.size else None,
        "cycles_missing_data": no_data,
        "cycles_unanswered": no_answer,
    }


def run_dbc(seconds: float) -> dict[str, object]:
    axis = build_axis(dataclasses.replace(load_scenario("healthy"), duration_s=seconds + 1))
    node = axis.sim_node(lockstep=False)
    svc = axis.service_node()
    channel = f"ehfdi-bench408-dbc-{os.getpid()}"
    n = round(seconds / axis.sim.period_s)
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as monitor, \
            can.Bus(interface="virtual", channel=channel) as node_bus, \
            can.Bus(interface="virtual", channel=channel) as svc_bus:
        rt = NodeRuntime(node_bus, node, TimingConfig("realtime"))
        srt = ServiceRuntime(svc_bus, svc)
        svc_thread = threading.Thread(target=srt.run, args=(stop,), name="service")
        svc_thread.start()
        time.sleep(0.05)
        rt.run(threading.Event(), n)
        stop.set()
        svc_thread.join()
        frames = _drain(monitor)
    codec = Codec()
    # the sensor frame is the cycle's start and its data at once: nothing else to miss
    figs = cycle_figures(frames, codec.frame_id("SENSOR_DATA"), codec.frame_id("VALVE_CMD"),
                         (), axis.sim.period_s)
    figs.update(node_overruns=rt.stats.overruns, watchdog_trips=node.watchdog_trips,
                service_timeouts=svc.timeouts)
    return figs


def run_cia408(seconds: float) -> dict[str, object]:
    axis = build_axis(dataclasses.replace(load_scenario("healthy"), duration_s=seconds + 5))
    cfg = dataclasses.replace(axis.service_cfg, device=dataclasses.replace(
        axis.service_cfg.device, profile="cia408", node_id=NODE_ID))
    valve = CiA408Valve(axis.sim, NODE_ID)
    channel = f"ehfdi-bench408-co-{os.getpid()}"
    stop_valve, stop_svc = threading.Event(), threading.Event()
    with can.Bus(interface="virtual", channel=channel) as monitor, \
            can.Bus(interface="virtual", channel=channel) as valve_bus, \
            can.Bus(interface="virtual", channel=channel) as svc_bus, \
            can.Bus(interface="virtual", channel=channel) as sync_bus:
        vrt = ValveRuntime(valve_bus, valve, lockstep=False)
        vrt.boot()
        valve_thread = threading.Thread(target=vrt.serve, args=(stop_valve,), name="valve")
        valve_thread.start()
        link = boot_on_bus(svc_bus, cfg.device)
        device = CiA408Device.from_config(link, cfg, sync_produced_here=False)
        svc = ServiceNode(Pipeline(cfg), cfg, axis.codec, device=device)
        srt = ServiceRuntime(svc_bus, svc)
        _drain(monitor)  # the boot's frames are not the cycle's
        svc_thread = threading.Thread(target=srt.run, args=(stop_svc,), name="service")
        svc_thread.start()
        sync = start_sync(sync_bus, cfg.device)
        time.sleep(seconds)
        sync.stop()
        stop_svc.set()
        svc_thread.join()
        stop_valve.set()
        valve_thread.join()
        frames = _drain(monitor)
    nid = NODE_ID
    figs = cycle_figures(frames, co.SYNC_COB_ID, co.RPDO1_BASE + nid,
                         (co.TPDO1_BASE + nid, co.TPDO2_BASE + nid), cfg.device.cycle_s)
    figs.update(valve_overruns=vrt.stats.overruns, service_timeouts=svc.timeouts,
                service_missed_cycles=device.counts.missed_cycles,
                emcys=[f"0x{c:04X} at {t:.3f} s" for t, c in valve.stats.emcy_log],
                valve_state=valve.state.name)
    return figs


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0, help="real time per profile (60)")
    p.add_argument("--cpu", type=int, default=0, help="pin the process to this CPU (0)")
    p.add_argument("--no-pin", action="store_true", help="do not pin")
    add_result_options(p, "cia408")
    args = p.parse_args(argv)
    if args.seconds <= 0:
        p.error("--seconds must be positive")
    cpu = None if args.no_pin else args.cpu
    out: dict[str, object] = {"machine": platform.node(), "python": platform.python_version(),
                              "seconds": args.seconds, "cpu": cpu}
    with pinned(cpu):
        for name, run in (("dbc", run_dbc), ("cia408", run_cia408)):
            # the same heap for both: what the run before left is collected and frozen
            # (a full collection over it paused the second run's threads for 0.3 s)
            gc.collect()
            gc.freeze()
            print(f"{name} profile, {args.seconds:g} s real time ...", file=sys.stderr,
                  flush=True)
            out[name] = run(args.seconds)
            gc.unfreeze()
    rows = ("cycles", "period_p50_us", "period_p99_us", "period_max_us", "jitter_p99_us",
            "latency_p50_us", "latency_p99_us", "latency_max_us", "cycles_missing_data",
            "cycles_unanswered")
    print(f"{'figure':22} {'DBC':>10} {'CiA 408':>10}")
    for r in rows:
        print(f"{r:22} {out['dbc'][r]!s:>10} {out['cia408'][r]!s:>10}")  # type: ignore[index]
    print("DBC: period = SENSOR_DATA to SENSOR_DATA, latency SENSOR_DATA -> VALVE_CMD;"
          " CiA 408: SYNC to SYNC, SYNC -> RPDO1")
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out), script="scripts/bench_cia408.py", sources=SOURCES,
                     data=out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
