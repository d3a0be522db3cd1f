#!/usr/bin/env python
"""Benchmark the campaign on Dask: runs per second on 1 and on 2 workers of the local
cluster (``ehfdi campaign``'s engine, ehfdi/cluster.py), the scaling efficiency and what
2000 runs would take. The last line printed is one JSON object.

The same ``--runs`` seeds on each worker count, one after the other in one run of this
script (the machines are shared and noisy: compare within one run). Timed: from the first
job submitted to the last result (the cluster's start, 1-3 s, reported apart). Before
timing, every worker runs one job untimed (a fresh worker process loads the compiled
kernels from the cache the first time: a cost of the worker's start, not per run).

Efficiency = (runs/s on 2 workers) / (2 x runs/s on 1 worker). The goals: at
least 90 %, and 2000 runs of 20 s in at most 10 minutes on two cores (the campaign's runs
are 24 s; the estimate scales by run length).

Usage: ``python scripts/bench_campaign.py [--runs N] [--seed S] [--workers 1,2] [--result NAME
| --no-result]``; the figures go to ``results/campaign_scaling.json`` (ehfdi/results.py).
"""

import argparse
import json
import logging
import sys
import time
from typing import Any

from ehfdi.campaign.draw import RUN_S
from ehfdi.campaign.run import RunOutcome, run_one
from ehfdi.cluster import fan_out, open_client
from ehfdi.results import Figure, add_result_options, result_name, write_result

SOURCES = ["ehfdi/cluster.py", "ehfdi/campaign", "ehfdi/harness.py", "ehfdi/frame_loop.py",
           "service", "sim_node", "dbc"]
EFFICIENCY_GOAL = 0.9
ESTIMATE_GOAL_S = 600.0


def figures(out: dict[str, Any]) -> list[Figure]:
    figs = [Figure(f"workers_{c['workers']}.runs_per_s", f"campaign runs per second on "
                   f"{c['workers']} worker(s), {c['runs']} runs of {out['run_duration_s']:g} s",
                   c["runs_per_s"], "runs/s") for c in out["cases"]]
    if "efficiency_2_workers" in out:
        eff, est = out["efficiency_2_workers"], out["estimate_2000_runs_of_20_s_on_2_workers_s"]
        figs += [
            Figure("efficiency_2_workers", "scaling efficiency on 2 workers", round(100 * eff, 1),
                   "%", f">= {100 * EFFICIENCY_GOAL:g} %", eff >= EFFICIENCY_GOAL),
            Figure("estimate_2000_runs_min", "2000 runs of 20 s on 2 workers, estimated",
                   round(est / 60, 1), "min", f"<= {ESTIMATE_GOAL_S / 60:g} min",
                   est <= ESTIMATE_GOAL_S),
        ]
    return figs


def _job(seed: int) -> RunOutcome:
    logging.getLogger().setLevel(logging.ERROR)
    return run_one(seed)


def timed(workers: int, seeds: list[int]) -> dict[str, Any]:
    t0 = time.perf_counter()
    with open_client(None, workers) as client:
        client.wait_for_workers(workers)
        start_s = time.perf_counter() - t0
        fan_out(client, _job, [10_000_000 + k for k in range(workers)], show_progress=False)
        t1 = time.perf_counter()
        fanned = fan_out(client, _job, seeds, label=lambda o: f"seed {o.seed}")
        wall = time.perf_counter() - t1
    done = len(fanned.done())
    return {"workers": workers, "runs": done, "cluster_start_s": round(start_s, 2),
            "wall_s": round(wall, 2), "runs_per_s": round(done / wall, 4),
            "outcomes": [o.seed for o in fanned.done()]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=40, help="runs per worker count (default 40)")
    ap.add_argument("--seed", type=int, default=1, help="first seed (default 1)")
    ap.add_argument("--workers", default="1,2", help="worker counts, comma separated")
    add_result_options(ap, "campaign_scaling")
    args = ap.parse_args(argv)
    seeds = list(range(args.seed, args.seed + args.runs))
    counts = [int(w) for w in args.workers.split(",")]
    out: dict[str, Any] = {"runs": args.runs, "run_duration_s": RUN_S, "cases": []}
    for w in counts:
        print(f"{w} worker(s): {args.runs} runs ...", file=sys.stderr, flush=True)
        r = timed(w, seeds)
        r.pop("outcomes")
        out["cases"].append(r)
        print(f"{w} worker(s): {r['runs']} runs in {r['wall_s']:.1f} s, {r['runs_per_s']:.3f} "
              f"runs/s (cluster start {r['cluster_start_s']:.1f} s)", flush=True)
    by = {c["workers"]: c for c in out["cases"]}
    if 1 in by and 2 in by:
        eff = by[2]["runs_per_s"] / (2 * by[1]["runs_per_s"])
        est_s = 2000 / by[2]["runs_per_s"] * 20.0 / RUN_S
        out["efficiency_2_workers"] = round(eff, 3)
        out["estimate_2000_runs_of_20_s_on_2_workers_s"] = round(est_s, 1)
        print(f"scaling efficiency on 2 workers: {eff:.1%} (goal >= 90 %)")
        print(f"2000 runs x 20 s on 2 workers: about {est_s / 60:.1f} min (goal <= 10 min)")
    target = result_name(args)
    if target is not None:
        write_result(target, figures(out), script="scripts/bench_campaign.py", sources=SOURCES,
                     data=out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
