#!/usr/bin/env python
"""Benchmark the compiled per-sample path against the interpreted one, side by side in one
run (docs/performance.md, "The compiled path"). The last line printed is one JSON object;
``--json`` writes it to a file too.

Each repeat runs, for the interpreted path (``EHFDI_INTERPRETED=1``) and then the compiled
one, each benchmark in a fresh process, so both see the same machine minutes apart:

- ``scripts/bench_replay.py``: replay of a 20 s L1 log, loop and whole command, MATCH;
- ``scripts/bench_demo.py --repeats 1``: the healthy demo with and without recording;
- ``scripts/bench_service.py --seconds S --no-record-run``: ``Pipeline.step`` and
  ``ServiceNode.handle`` per sample, the real-time loop on one CPU;
- one campaign run (``ehfdi.campaign.run.run_one``, 24 s simulated), the CPU time of its
  process per run (one untimed run first: the kernels' first load is the worker's start).

Medians over the repeats, and the ratio compiled / interpreted of each figure. Needs the
compiled path built (``python scripts/build_compiled.py``): exit code 1 otherwise.

Usage: ``python scripts/bench_compiled.py [--repeats N] [--service-seconds S] [--json F]
[--result NAME | --no-result]``; the figures go to ``results/compiled_path.json``
(ehfdi/results.py; the benchmarks it runs are told ``--no-result``).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dbc import compiled  # noqa: E402
from ehfdi.results import Figure, add_result_options, result_name, write_result  # noqa: E402

SOURCES = ["dbc", "service", "sim_node", "ehfdi/demo.py", "ehfdi/profiles", "ehfdi/campaign",
           "scripts/build_compiled.py", "scripts/bench_replay.py", "scripts/bench_demo.py",
           "scripts/bench_service.py"]
"""The compiled modules (dbc.compiled.MODULES: dbc, service), what they run with, the build
and the benchmarks this one runs."""
#: the figures of one_mode: (label, unit, goal, whether larger is better for the goal)
FIGURES: dict[str, tuple[str, str, str | None, float | None, bool]] = {
    "replay_loop_x": ("replay of the 20 s L1 log, realtime factor", "x", ">= 100x", 100.0, True),
    "replay_whole_command_x": ("replay, the whole command, realtime factor", "x", None, None,
                               True),
    "demo_x": ("demo, healthy 20 s, realtime factor", "x", None, None, True),
    "demo_with_recording_x": ("demo with recording, realtime factor", "x", ">= 20x", 20.0,
                              True),
    "pipeline_step_median_us": ("Pipeline.step, median", "us", None, None, False),
    "handle_median_us": ("ServiceNode.handle, median", "us", "<= 8 us", 8.0, False),
    "handle_p99_us": ("ServiceNode.handle, p99", "us", "<= 30 us", 30.0, False),
    "realtime_p99_us": ("real time, sensor -> command latency p99", "us", None, None, False),
    "campaign_run_cpu_s": ("one 24 s campaign run, CPU time", "s", "<= 0.5 s", 0.5, False),
}


def figures(result: dict[str, Any]) -> list[Figure]:
    """Per figure of one_mode: its median on each path, and the ratio compiled/interpreted."""
    out = []
    for key, (label, unit, goal, bound, larger) in FIGURES.items():
        for mode in MODES:
            value = result["median"][mode].get(key)
            met = None if bound is None or value is None else (
                value >= bound if larger else value <= bound)
            out.append(Figure(f"{mode}.{key}", f"{label} ({mode})", value, unit, goal, met))
        ratio = result["compiled_over_interpreted"].get(key)
        out.append(Figure(f"ratio.{key}", f"{label}: compiled / interpreted", ratio, ""))
    return out

MODES = {"interpreted": "1", "compiled": "0"}
CAMPAIGN_RUNS = 3
_CAMPAIGN = f"""
import json, resource
from ehfdi.campaign.run import run_one
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
run_one(1)
t0 = cpu()
for seed in range(2, {2 + CAMPAIGN_RUNS}):
    run_one(seed)
print(json.dumps({{"cpu_s_per_run": (cpu() - t0) / {CAMPAIGN_RUNS}}}))
"""


def _last_json(cmd: list[str], mode: str) -> dict[str, Any]:
    env = {**os.environ, compiled.SWITCH: MODES[mode]}
    out = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} ({mode}) failed:\n{out.stderr[-2000:]}")
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def one_mode(mode: str, service_seconds: float) -> dict[str, float]:
    py = sys.executable
    rep = _last_json([py, "scripts/bench_replay.py", "--duration", "20", "--no-result"], mode)
    if not rep["match"]:
        raise RuntimeError(f"replay did not match ({mode})")
    demo = _last_json([py, "scripts/bench_demo.py", "--duration", "20", "--repeats", "1",
                       "--no-result"], mode)
    svc = _last_json([py, "scripts/bench_service.py", "--seconds", str(service_seconds),
                      "--no-record-run", "--no-result"], mode)
    camp = _last_json([py, "-c", _CAMPAIGN], mode)
    return {
        "replay_loop_x": rep["realtime_factor"],
        "replay_whole_command_x": rep["realtime_factor_whole_command"],
        "demo_x": demo["no_record"]["realtime_factor"],
        "demo_with_recording_x": demo["record"]["realtime_factor"],
        "pipeline_step_median_us": svc["pipeline_step"]["median_us"],
        "handle_median_us": svc["service_node_handle"]["median_us"],
        "handle_p99_us": svc["service_node_handle"]["p99_us"],
        "realtime_p99_us": svc["realtime"]["latency_p99_us"],
        "campaign_run_cpu_s": round(camp["cpu_s_per_run"], 3),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=2, help="interleaved repeats (default 2)")
    ap.add_argument("--service-seconds", type=float, default=10.0,
                    help="bench_service.py's real-time section length (default 10 s)")
    ap.add_argument("--json", type=Path, help="also write the result here")
    add_result_options(ap, "compiled_path")
    args = ap.parse_args(argv)
    if compiled.decide() != "compiled":
        print(f"bench_compiled: the compiled path is not in use ({compiled.decide()}): "
              "python scripts/build_compiled.py", file=sys.stderr)
        return 1
    runs: dict[str, list[dict[str, float]]] = {m: [] for m in MODES}
    for k in range(args.repeats):
        for mode in MODES:
            runs[mode].append(one_mode(mode, args.service_seconds))
            print(f"repeat {k + 1}/{args.repeats} {mode}: {json.dumps(runs[mode][-1])}",
                  flush=True)
    med = {m: {key: round(statistics.median(r[key] for r in rs), 3) for key in rs[0]}
           for m, rs in runs.items()}
    ratio = {key: round(med["compiled"][key] / med["interpreted"][key], 3)
             for key in med["compiled"] if med["interpreted"][key]}
    result = {"repeats": args.repeats, "modules_compiled": len(compiled.MODULES),
              "median": med, "compiled_over_interpreted": ratio, "runs": runs}
    print(f"{'figure':<28}{'interpreted':>13}{'compiled':>11}{'ratio':>8}")
    for key in med["compiled"]:
        print(f"{key:<28}{med['interpreted'][key]:>13g}{med['compiled'][key]:>11g}"
              f"{ratio.get(key, float('nan')):>8.2f}")
    line = json.dumps(result)
    if args.json is not None:
        args.json.write_text(line + "\n")
    print(line)
    name = result_name(args)
    if name is not None:
        write_result(name, figures(result), script="scripts/bench_compiled.py",
                     sources=SOURCES, data={**result, "mode": "interpreted and compiled, "
                                            "side by side"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
