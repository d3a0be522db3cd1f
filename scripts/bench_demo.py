#!/usr/bin/env python
"""Benchmark ``ehfdi demo``'s lockstep loop with and without the MCAP recording, and show
where the recording's cost lies. The last line printed is one JSON object.

Each repeat runs the healthy scenario (``--duration`` simulated seconds, the shipped
configs) once without recording and once with everything recorded (the demo's lossless
recorder: the loop waits for the writer rather than drop a record), alternately, so that
both see the same machine. Per run: the realtime factor (simulated s / wall s, the
recorder's close included, as ``ehfdi demo`` prints it), the loop process's CPU time and
the writer process's CPU time (``RUSAGE_CHILDREN``: the writer is the only child, reaped
in ``close()``). ``duration / writer CPU`` is the writer's own ceiling; ``duration /
(loop CPU with recording)`` the loop's. Medians over the repeats; figures within one run.

The goal: the demo with recording at least 10x real time.

Usage: ``python scripts/bench_demo.py [--duration S] [--repeats N] [--result NAME |
--no-result]``; the figures go to ``results/demo.json`` (ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import resource
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from ehfdi.demo import run_scenario
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import load_scenario

SOURCES = ["service", "dbc", "sim_node", "ehfdi/demo.py", "ehfdi/frame_loop.py", "ehfdi/wiring.py"]
GOAL_WITH_RECORDING_X = 10.0


def figures(out: dict[str, Any]) -> list[Figure]:
    rec, plain = out["record"], out["no_record"]
    where = f"healthy {out['duration_s']:g} s, median of {out['repeats']}"
    return [
        Figure("demo_realtime_factor", f"demo, no recording, realtime factor ({where})",
               plain["realtime_factor"], "x"),
        Figure("demo_with_recording_realtime_factor", f"demo with everything recorded, "
               f"realtime factor ({where})", rec["realtime_factor"], "x",
               f">= {GOAL_WITH_RECORDING_X:g}x", rec["realtime_factor"] >= GOAL_WITH_RECORDING_X,
               headline=True),
        Figure("recording_slowdown", "slowdown from recording", out["recording_slowdown"], "x"),
        Figure("loop_ceiling_x", "with recording: the loop process's ceiling (duration / its CPU)",
               rec["loop_ceiling_x"], "x"),
        Figure("writer_ceiling_x", "with recording: the writer process's ceiling "
               "(duration / its CPU)", rec["writer_ceiling_x"], "x"),
        Figure("mcap_mb", "log size", round(rec["mcap_bytes"] / 1e6, 2), "MB"),
    ]


def _cpu_s(who: int) -> float:
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def one_run(duration_s: float, record: Path | None) -> dict[str, float]:
    scenario = dataclasses.replace(load_scenario("healthy"), duration_s=duration_s)
    self0, child0 = _cpu_s(resource.RUSAGE_SELF), _cpu_s(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    demo = run_scenario(scenario, record=record)
    wall = time.perf_counter() - t0
    loop_cpu = _cpu_s(resource.RUSAGE_SELF) - self0
    writer_cpu = _cpu_s(resource.RUSAGE_CHILDREN) - child0
    size = record.stat().st_size if record is not None else 0
    return {"realtime_factor": demo.counts.realtime_factor, "wall_s": wall, "loop_cpu_s": loop_cpu,
            "writer_cpu_s": writer_cpu, "mcap_bytes": float(size)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s per run (default 20)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each kind (default 3)")
    add_result_options(ap, "demo")
    args = ap.parse_args(argv)
    runs: dict[str, list[dict[str, float]]] = {"no_record": [], "record": []}
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.repeats):
            runs["no_record"].append(one_run(args.duration, None))
            runs["record"].append(one_run(args.duration, Path(d) / f"run{k}.mcap"))
            print(f"repeat {k + 1}/{args.repeats}: no recording "
                  f"{runs['no_record'][-1]['realtime_factor']:.2f}x, recording "
                  f"{runs['record'][-1]['realtime_factor']:.2f}x", flush=True)
    out: dict[str, Any] = {"duration_s": args.duration, "repeats": args.repeats}
    for kind, rs in runs.items():
        med = {key: statistics.median(r[key] for r in rs) for key in rs[0]}
        out[kind] = {key: round(v, 3) for key, v in med.items()}
    rec = out["record"]
    out["record"]["writer_ceiling_x"] = round(args.duration / rec["writer_cpu_s"], 2)
    out["record"]["loop_ceiling_x"] = round(args.duration / rec["loop_cpu_s"], 2)
    out["recording_slowdown"] = round(out["no_record"]["realtime_factor"]
                                      / rec["realtime_factor"], 2)
    print(f"demo, healthy {args.duration:g} s, median of {args.repeats}: "
          f"{out['no_record']['realtime_factor']:.2f}x without recording, "
          f"{rec['realtime_factor']:.2f}x with (goal >= 10x); recording costs "
          f"{out['recording_slowdown']:.2f}x")
    print(f"  with recording: loop process CPU {rec['loop_cpu_s']:.2f} s (ceiling "
          f"{rec['loop_ceiling_x']:.1f}x), writer process CPU {rec['writer_cpu_s']:.2f} s "
          f"(ceiling {rec['writer_ceiling_x']:.1f}x), log {rec['mcap_bytes'] / 1e6:.1f} MB")
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out), script="scripts/bench_demo.py", sources=SOURCES, data=out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
