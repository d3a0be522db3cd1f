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

Usage: ``python scripts/bench_compiled.py [--repeats N] [--service-seconds S] [--json F]``.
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
    rep = _last_json([py, "scripts/bench_replay.py", "--duration", "20"], mode)
    if not rep["match"]:
        raise RuntimeError(f"replay did not match ({mode})")
    demo = _last_json([py, "scripts/bench_demo.py", "--duration", "20", "--repeats", "1"], mode)
    svc = _last_json([py, "scripts/bench_service.py", "--seconds", str(service_seconds),
                      "--no-record-run"], mode)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
