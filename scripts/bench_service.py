#!/usr/bin/env python
"""Benchmark the supervisory service: compute time per sample, latency in real time, speed.

All figures come from one run of this script (the last line printed is one JSON object):

1. ``Pipeline.step`` compute time. The healthy scenario (``--closed-loop-s``, default
   20 s) is run in closed loop without a bus, like ``ehfdi/harness.py`` (the command
   from the sample at t_k acts over [t_k+1, t_k+2]); only ``pipeline.step`` is timed, with
   ``time.perf_counter_ns``, one sample per 1 ms period: median, p99, max [us]. The
   measurements of that run are kept.
2. ``ServiceNode.handle`` compute time: the node in closed loop with the simulator (no bus:
   each sample's SENSOR_DATA frame in, its VALVE_CMD drives the plant); one call = Receiver
   decode and counter check + pipeline step + VALVE_CMD encode, timed like 1. (Feeding a
   fresh node the measurements of section 1 open loop, as before, let its detectors see a
   plant that did not follow its commands: false isolations in the timed run.)
3. Real time over python-can's ``virtual`` bus: the sim node's :class:`NodeRuntime` in
   real-time mode in one thread, :meth:`ServiceRuntime.run` in another (two bus objects
   on one channel), for ``--seconds`` (default 60 s). The node's hooks record when sensor
   frame k was sent and when the ACTIVE command echoing it arrived (``time.perf_counter``):
   latency p50/p99/max; a deadline is missed when that command has not arrived by the
   start of period k+1 (the nominal deadline t0 + (k+1) * 1 ms, t0 = when frame 0 was
   sent) or never ("unanswered" also counts commands more than 16 periods late, which
   the 4-bit counter cannot match, e.g. after a stall of the node thread); node overruns
   (periods that started late) and watchdog trips. Both threads share the GIL; for
   scale, the round trip of a ``queue.Queue`` ping-pong between two threads is measured
   first (the machine's thread wake-up floor). By default the process is pinned to one
   CPU for both (``--cpu N``, ``--no-pin``): the two threads cannot run in parallel under
   the GIL anyway, and handing the GIL over between two virtual CPUs costs a cross-CPU
   wake-up each time (on the 2-vCPU CI machine unpinned runs had p99 latencies of 3-5 ms,
   pinned ones 0.6 ms).
   1b: the same for the L2 scenario (leakage compensation active), over the samples from
   the start of accommodation on.
   2b: the recorder: its hot-path cost per sensor frame (rx + sample + tx + tick calls:
   queue appends and the snapshot tuple) over the same frames, everything logged; and 3
   is repeated with ``ehfdi service --record``'s recording (``--no-record-run`` skips it).
4. Lockstep speed: the in-process demo loop (``ehfdi demo``'s ``run_scenario``, healthy,
   ``--closed-loop-s``), simulated seconds per wall second.

Usage: ``python scripts/bench_service.py [--seconds S] [--closed-loop-s S] [--cpu N | --no-pin]
[--controller arc|pid] [--result NAME | --no-result]``; the figures go to
``results/service.json`` (ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import os
import platform
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import can
import numpy as np
from bench_service_report import SOURCES, figures
from bench_timing import GcPauses, pinned, record_sample, stats_us, thread_wakeup_floor

from dbc.codec import Codec
from dbc.frame import ReceivedFrame
from dbc.messages import ControlWord, NodeState, SensorData, ValveCommand
from ehfdi.demo import DemoSummary, run_scenario
from ehfdi.harness import run_closed_loop
from ehfdi.results import add_result_options, result_name, write_result
from ehfdi.scenario import Scenario, load_scenario
from ehfdi.wiring import Axis, build_axis
from service.config import ServiceConfig, load_service_config
from service.device import Measurement
from service.node import ServiceNode
from service.recording.recorder import McapRecorder
from service.recording.session import open_recorder
from service.runtime import ServiceRuntime
from sim_node.config import TimingConfig
from sim_node.node import SimNode
from sim_node.runtime import MessageHook, NodeRuntime


@dataclass(frozen=True, slots=True)
class ClosedLoop:
    step_ns: np.ndarray
    measurements: list[Measurement]
    rms_m: float
    accommodation_started_s: float | None = None


def closed_loop(scenario: Scenario, service: ServiceConfig) -> ClosedLoop:
    """Section 1: the in-process closed loop (ehfdi/harness.py), timing ``pipeline.step``."""
    run = run_closed_loop(scenario, service, step_clock=time.perf_counter_ns)
    assert run.step_ns is not None and run.measurements is not None
    err = run.error_m
    settled = err[round(2.0 / (run.t_s[1] - run.t_s[0])):]
    return ClosedLoop(run.step_ns, run.measurements, float(np.sqrt(np.mean(settled * settled))),
                      run.accommodation_started_s)


def node_loop(service: ServiceConfig, scenario: Scenario,
              record: Path | None = None) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Sections 2 and 2b: the service node in closed loop with the simulator, no bus: each
    sample's SENSOR_DATA frame goes through ``ServiceNode.handle`` and the VALVE_CMD it
    returns drives the plant from the next period on. Returns the handle times [ns], the
    recorder's hot-path time per frame [ns] (rx + sample + tx + tick calls; zeros without
    ``record``) and the writer's figures."""
    axis = build_axis(scenario, service=service)
    sim, codec, cfg = axis.sim, axis.codec, axis.service_cfg
    node = axis.service_node()
    rec = open_recorder(record, cfg, codec, queue_size=10**7) if record is not None else None
    n = axis.periods
    handle = np.empty(n, dtype=np.int64)
    hot = np.zeros(n, dtype=np.int64)
    clock = time.perf_counter_ns
    pending = 0.0
    for k in range(n):
        r = sim.measure()
        fid, data = codec.encode(SensorData(k % 16, NodeState.ACTIVE, r.position_m, r.p1_pa,
                                            r.p2_pa))
        t = sim.t_s
        t0 = clock()
        if rec is not None:
            rec.rx(ReceivedFrame(t, fid, data))
        t1 = clock()
        replies = node.handle(ReceivedFrame(t, fid, data))
        t2 = clock()
        if rec is not None:
            record_sample(rec, t, node, replies)
            hot[k] = (t1 - t0) + (clock() - t2)
        handle[k] = t2 - t1
        cmd = codec.decode(*replies[0])
        assert isinstance(cmd, ValveCommand)
        sim.step(pending)
        pending = cmd.spool_setpoint
    writer: dict[str, float] = {}
    if rec is not None and record is not None:
        w0 = time.perf_counter()
        stats = rec.close()
        writer = {"messages": stats.written, "dropped": stats.dropped,
                  "file_mb": round(record.stat().st_size / 1e6, 2),
                  "drain_after_loop_s": round(time.perf_counter() - w0, 3)}
    return handle, hot, writer


def latency_hooks(codec: Codec, n: int, sent: np.ndarray,
                  arrived: np.ndarray) -> tuple[MessageHook, MessageHook]:
    """The node's hooks: ``on_sent`` stamps when sensor frame k (of the first ``n``) was sent
    into ``sent[k]``, ``on_received`` when the first ACTIVE command echoing it arrived into
    ``arrived[k]`` (``time.perf_counter``)."""
    sensor_id, command_id = codec.frame_id("SENSOR_DATA"), codec.frame_id("VALVE_CMD")
    count = [0]
    now = time.perf_counter

    def on_sent(msg: can.Message) -> None:
        if msg.arbitration_id == sensor_id and count[0] < n:
            sent[count[0]] = now()
            count[0] += 1

    def on_received(msg: can.Message) -> None:
        t = now()
        if msg.arbitration_id != command_id or count[0] == 0:
            return
        cmd = codec.decode(msg.arbitration_id, bytes(msg.data))
        if not isinstance(cmd, ValveCommand) or cmd.control_word is not ControlWord.ACTIVE:
            return
        last = count[0] - 1
        k = last - ((last - cmd.sensor_counter) % 16)
        if k >= 0 and np.isnan(arrived[k]):
            arrived[k] = t

    return on_sent, on_received


def open_recorder_off_cpu(record: Path | None, cfg: ServiceConfig,
                          codec: Codec) -> McapRecorder | None:
    """The recorder writing ``record`` (None without), its writer process moved to the CPUs
    this process is not pinned to."""
    recorder = open_recorder(record, cfg, codec) if record is not None else None
    if recorder is not None:  # the writer process runs on the other CPUs, as deployed
        others = set(range(os.cpu_count() or 1)) - os.sched_getaffinity(0)
        if others:
            os.sched_setaffinity(recorder.writer_pid, others)
    return recorder


@dataclass(frozen=True, slots=True)
class ThreadedRun:
    """What :func:`run_node_and_service_threads` measured."""

    node_runtime: NodeRuntime
    wall_s: float
    gc_pauses: GcPauses
    recorder_dropped: int


def run_node_and_service_threads(axis: Axis, node: SimNode, svc: ServiceNode, n: int,
                                 hooks: tuple[MessageHook, MessageHook],
                                 record: Path | None,
                                 idle: Callable[[], None] | None = None) -> ThreadedRun:
    """The node's real-time runtime for ``n`` periods and the service's runtime, each in its
    own thread, on two bus objects of one ``virtual`` channel (``record``: the service's
    MCAP recording, None for none; ``idle``: both loops' slack hook, the real-time mode's
    garbage collection)."""
    on_sent, on_received = hooks
    now = time.perf_counter
    channel = f"ehfdi-bench-{os.getpid()}"
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as node_bus, \
            can.Bus(interface="virtual", channel=channel) as svc_bus:
        rt = NodeRuntime(node_bus, node, TimingConfig("realtime"),
                         on_sent=on_sent, on_received=on_received, idle=idle)
        recorder = open_recorder_off_cpu(record, axis.service_cfg, axis.codec)
        srt = ServiceRuntime(svc_bus, svc, recorder=recorder, idle=idle)
        svc_thread = threading.Thread(target=srt.run, args=(stop,), name="service")
        node_thread = threading.Thread(target=rt.run, args=(threading.Event(), n), name="node")
        with GcPauses() as pauses:
            svc_thread.start()
            time.sleep(0.05)
            wall0 = now()
            node_thread.start()
            node_thread.join()
            wall = now() - wall0
        stop.set()
        svc_thread.join()
        dropped = recorder.close().dropped if recorder is not None else 0
    return ThreadedRun(rt, wall, pauses, dropped)


def latency_summary(sent: np.ndarray, arrived: np.ndarray, n: int,
                    period_s: float) -> dict[str, float]:
    """Sensor -> command latency p50/p99/max [us], unanswered frames and missed deadlines
    (command not arrived by the start of the next period, t0 = when frame 0 was sent)."""
    latency = arrived - sent
    answered = ~np.isnan(latency)
    deadlines = sent[0] + (np.arange(n) + 1) * period_s
    missed = int(np.sum(~answered | (arrived > deadlines)))
    lat_us = latency[answered] * 1e6
    return {
        "latency_p50_us": round(float(np.percentile(lat_us, 50)), 1),
        "latency_p99_us": round(float(np.percentile(lat_us, 99)), 1),
        "latency_max_us": round(float(np.max(lat_us)), 1),
        "unanswered": int(np.sum(~answered)),
        "missed_deadlines": missed,
    }


def realtime_run(seconds: float, service: ServiceConfig, scenario: Scenario,
                 record: Path | None = None,
                 idle: Callable[[], None] | None = None) -> dict[str, float]:
    """Section 3: node and service in real time over the virtual bus for ``seconds``."""
    axis = build_axis(scenario, service=service)
    sim = axis.sim
    node = axis.sim_node(lockstep=False)
    svc = axis.service_node()
    n = round(seconds / sim.period_s)
    sent = np.full(n, np.nan)
    arrived = np.full(n, np.nan)
    hooks = latency_hooks(axis.codec, n, sent, arrived)
    run = run_node_and_service_threads(axis, node, svc, n, hooks, record, idle)
    for c in list(svc.fault_history)[:5]:
        print(f"  fault decision on the healthy axis: {c.t_s:.3f} s {'+'.join(c.events)} "
              f"{c.isolated}")
    return {
        "seconds": seconds,
        "periods": run.node_runtime.stats.periods,
        "wall_s": round(run.wall_s, 3),
        **latency_summary(sent, arrived, n, sim.period_s),
        "node_overruns": run.node_runtime.stats.overruns,
        "watchdog_trips": node.watchdog_trips,
        "service_timeouts": svc.timeouts,
        "service_samples": svc.samples,
        "late_samples": svc.late_samples,
        # a healthy axis: any fault decision here is timing taken for a fault
        "fault_decisions": len(svc.fault_history),
        "recorder_dropped": run.recorder_dropped,
        **run.gc_pauses.summary(),
    }


def _gc_line(rt: dict[str, float]) -> str:
    return "garbage collector pauses: " + ", ".join(
        f"gen {g} {rt[f'gc{g}_count']:.0f}x max {rt[f'gc{g}_max_us']:.0f} us" for g in range(3))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description="ehfdi service benchmark")
    parser.add_argument("--seconds", type=float, default=60.0,
                        help="duration of the real-time run over the virtual bus (default 60 s)")
    parser.add_argument("--closed-loop-s", type=float, default=20.0,
                        help="simulated duration of the compute-time and lockstep runs (default 20 s)")
    parser.add_argument("--cpu", type=int, default=None,
                        help="CPU to pin the real-time run to (default: the lowest allowed one)")
    parser.add_argument("--no-pin", action="store_true",
                        help="run the real-time section with the process's normal CPU affinity")
    parser.add_argument("--no-record-run", action="store_true",
                        help="skip the real-time run with MCAP recording")
    parser.add_argument("--controller", choices=("arc", "pid"), default=None,
                        help="controller (default: config/service.yaml)")
    add_result_options(parser, "service")
    return parser.parse_args(argv)


def load_configs(args: argparse.Namespace) -> tuple[ServiceConfig, Scenario]:
    """The service config (with ``--controller``) and the healthy scenario (``--closed-loop-s``)."""
    controller: Literal["arc", "pid"] | None = args.controller
    service = load_service_config()
    if controller is not None:
        service = dataclasses.replace(service, controller=controller)
    scenario = dataclasses.replace(load_scenario("healthy"), duration_s=args.closed_loop_s)
    return service, scenario


def bench_pipeline_step(scenario: Scenario, service: ServiceConfig,
                        closed_loop_s: float) -> tuple[ClosedLoop, dict[str, float]]:
    """Section 1: ``Pipeline.step`` on the healthy scenario."""
    cl = closed_loop(scenario, service)
    step = stats_us(cl.step_ns)
    print(f"controller {service.controller}, healthy scenario, {closed_loop_s:g} s, "
          f"closed-loop RMS 2 s..end {cl.rms_m * 1e3:.3f} mm")
    print(f"Pipeline.step          median {step['median_us']:7.1f} us   p99 {step['p99_us']:7.1f} us"
          f"   max {step['max_us']:8.1f} us   (target median <= 100 us)")
    return cl, step


def bench_pipeline_step_accommodating(service: ServiceConfig) -> dict[str, float] | None:
    """Section 1b: the same with a fault accommodated (L2: leakage compensation, the heaviest
    path), from the start of accommodation on (None: never accommodated)."""
    faulty = closed_loop(dataclasses.replace(load_scenario("L2"), duration_s=20.0), service)
    t_acc = faulty.accommodation_started_s
    acc = stats_us(faulty.step_ns[round(t_acc / 1e-3):]) if t_acc is not None else None
    if acc is not None:
        print(f"Pipeline.step, L2 accommodated from {t_acc:.2f} s: median {acc['median_us']:7.1f} us"
              f"   p99 {acc['p99_us']:7.1f} us   max {acc['max_us']:8.1f} us")
    return acc


def bench_node_handle(service: ServiceConfig, scenario: Scenario) -> dict[str, float]:
    """Section 2: ``ServiceNode.handle`` in closed loop with the simulator."""
    handle_ns, _, _ = node_loop(service, scenario)
    handle = stats_us(handle_ns)
    print(f"ServiceNode.handle     median {handle['median_us']:7.1f} us   p99 {handle['p99_us']:7.1f} us"
          f"   max {handle['max_us']:8.1f} us")
    return handle


def bench_recorder(service: ServiceConfig, scenario: Scenario,
                   closed_loop_s: float) -> dict[str, dict[str, float]]:
    """Section 2b: the recorder's hot-path cost per frame and its writer's figures."""
    with tempfile.TemporaryDirectory() as tmp:
        handle_rec_ns, hot_ns, writer = node_loop(service, scenario, Path(tmp) / "bench.mcap")
    h, hr = stats_us(hot_ns), stats_us(handle_rec_ns + hot_ns)
    rec = {"hot_path": h, "handle_plus_recording": hr, "writer": writer}
    print(f"recorder on the hot path (rx + sample + tx + tick per frame): median "
          f"{h['median_us']:.1f} us   p99 {h['p99_us']:.1f} us; handle + recording median "
          f"{hr['median_us']:.1f} us   p99 {hr['p99_us']:.1f} us; {writer['messages']:.0f} "
          f"messages, {writer['file_mb']} MB for {closed_loop_s:g} s, "
          f"{writer['dropped']:.0f} dropped")
    return rec


def realtime_cpu(args: argparse.Namespace) -> int | None:
    """The CPU the real-time runs are pinned to (None: ``--no-pin``)."""
    cpu: int | None = None if args.no_pin else (args.cpu if args.cpu is not None
                                                else min(os.sched_getaffinity(0)))
    return cpu


def bench_realtime(seconds: float, service: ServiceConfig, scenario: Scenario,
                   cpu: int | None) -> tuple[dict[str, float], dict[str, float]]:
    """Section 3: the thread wake-up floor and the real-time run, pinned to ``cpu``."""
    where = "not pinned" if cpu is None else f"pinned to CPU {cpu}"
    with pinned(cpu):
        floor = thread_wakeup_floor()
        print(f"thread wake-up floor ({where}): queue ping-pong round trip median "
              f"{floor['median_us']:.0f} us   p99 {floor['p99_us']:.0f} us")
        rt = realtime_run(seconds, service,
                          dataclasses.replace(scenario, duration_s=seconds))
    print(f"real time, virtual bus, two threads ({where}), {seconds:g} s "
          f"({rt['periods']} periods, {rt['wall_s']:.1f} s wall):")
    print(f"  sensor -> command latency  p50 {rt['latency_p50_us']:.0f} us   "
          f"p99 {rt['latency_p99_us']:.0f} us   max {rt['latency_max_us']:.0f} us   "
          f"(target p99 <= 1000 us)")
    print(f"  missed 1 ms deadlines {rt['missed_deadlines']} (unanswered {rt['unanswered']}), "
          f"node overruns {rt['node_overruns']}, watchdog trips {rt['watchdog_trips']}, "
          f"service timeouts {rt['service_timeouts']}")
    print(f"  late samples (communication state) {rt['late_samples']}, fault decisions on "
          f"this healthy axis {rt['fault_decisions']}")
    print(f"  {_gc_line(rt)}")
    return floor, rt


def bench_realtime_recording(seconds: float, service: ServiceConfig, scenario: Scenario,
                             cpu: int | None) -> dict[str, float]:
    """Section 3 again with ``ehfdi service --record``'s recording."""
    with pinned(cpu), tempfile.TemporaryDirectory() as tmp:
        rt_rec = realtime_run(seconds, service,
                              dataclasses.replace(scenario, duration_s=seconds),
                              Path(tmp) / "rt.mcap")
    print(f"  the same with everything recorded to MCAP: latency p50 "
          f"{rt_rec['latency_p50_us']:.0f} us   p99 {rt_rec['latency_p99_us']:.0f} us   max "
          f"{rt_rec['latency_max_us']:.0f} us, missed {rt_rec['missed_deadlines']}, "
          f"recorder dropped {rt_rec['recorder_dropped']}, watchdog trips "
          f"{rt_rec['watchdog_trips']}")
    print(f"  {_gc_line(rt_rec)}")
    return rt_rec


def bench_lockstep(scenario: Scenario, service: ServiceConfig) -> DemoSummary:
    """Section 4: the in-process demo loop's speed."""
    demo = run_scenario(scenario, service=service)
    print(f"lockstep demo loop (virtual bus, one thread): {demo.counts.realtime_factor:.2f}x real time "
          f"(target >= 3x), RMS 2 s..end {demo.tracking.tracking_rms_m * 1e3:.3f} mm")
    return demo


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the figures; the last line is JSON."""
    args = parse_args(argv)
    service, scenario = load_configs(args)

    cl, step = bench_pipeline_step(scenario, service, args.closed_loop_s)
    acc = bench_pipeline_step_accommodating(service)
    handle = bench_node_handle(service, scenario)
    rec = bench_recorder(service, scenario, args.closed_loop_s)
    cpu = realtime_cpu(args)
    floor, rt = bench_realtime(args.seconds, service, scenario, cpu)
    rt_rec: dict[str, float] | None = None
    if not args.no_record_run:
        rt_rec = bench_realtime_recording(args.seconds, service, scenario, cpu)

    demo = bench_lockstep(scenario, service)
    result = {
        "controller": service.controller,
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "pipeline_step": step,
        "pipeline_step_accommodating_l2": acc,
        "service_node_handle": handle,
        "realtime": rt,
        "recording": rec,
        "realtime_recording": rt_rec,
        "realtime_cpu": cpu,
        "thread_pingpong": floor,
        "lockstep_realtime_factor": round(demo.counts.realtime_factor, 2),
        "closed_loop_rms_m": cl.rms_m,
    }
    target = result_name(args)
    if target is not None:
        write_result(target, figures(result), script="scripts/bench_service.py", sources=SOURCES,
                     data={"seconds": args.seconds, "closed_loop_s": args.closed_loop_s, **result})
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
