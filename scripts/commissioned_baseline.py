#!/usr/bin/env python
"""The commissioned campaign's judged runs without commissioning: the same axes, runs and
supply modes as ``ehfdi campaign --commissioned`` (ehfdi/campaign/commissioned.py), judged
with the service config as shipped (no axis profile, the adaptive thresholds), so that the
commissioned figures have their like-for-like baseline. Prints a summary and JSON.

Usage: ``python scripts/commissioned_baseline.py [--axes 100] [--seed 1] [--runs-per-axis 3]
[--jobs 2] [--json PATH] [--result NAME | --no-result]``; the figures go to
``results/commissioned_baseline.json`` (ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import logging
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from ehfdi.campaign.commissioned import SEED_STRIDE, axis_plant, false_alarm_bound_per_hour
from ehfdi.campaign.draw import draw_run
from ehfdi.campaign.run import judge, simulate
from ehfdi.results import Figure, add_result_options, result_name, write_result
from service.config import load_service_config

SOURCES = ["ehfdi/campaign", "ehfdi/harness.py", "service/fdi", "service/accommodation",
           "service/pipeline.py", "service/config.py", "config/service.yaml", "sim_node"]
"""What the false alarms of the judged runs depend on (the campaign's draw and judge, the
detectors, the accommodation, the plant)."""


def figures(out: dict[str, Any]) -> list[Figure]:
    """Per supply mode: the false alarms, the healthy time, the 95 % bound."""
    figs = []
    for name in ("supply_measured", "no_supply_sensor"):
        m = out[name]
        where = f"{name.replace('_', ' ')}, not commissioned, {m['axes']} axes"
        figs += [
            Figure(f"{name}.false_alarms", f"false alarms in {m['healthy_s']:.0f} s of healthy "
                   f"time ({where})", m["false_alarms"], "alarms"),
            Figure(f"{name}.false_alarms_on_moves", f"of those on point-to-point moves ({where})",
                   m["false_alarms_on_moves"], "alarms"),
            Figure(f"{name}.false_alarm_bound_per_hour",
                   f"false-alarm rate, 95 % upper bound ({where})",
                   m["false_alarm_bound_per_hour"], "1/h"),
        ]
    return figs


def axis_runs(job: tuple[int, bool, int]) -> dict[str, Any]:
    axis_seed, supply, runs = job
    logging.getLogger().setLevel(logging.ERROR)
    base = load_service_config()
    plant, _ = axis_plant(axis_seed, base)
    alarms, healthy_s, moves = 0, 0.0, 0
    for j in range(1, runs + 1):
        drawn = draw_run(axis_seed * SEED_STRIDE + j, base)
        drawn = dataclasses.replace(drawn, scenario=dataclasses.replace(
            drawn.scenario, plant=plant, supply_sensor=supply))
        out = judge(drawn, base, simulate(drawn, base))
        alarms += out.false_alarms
        healthy_s += out.monitored_before_fault_s
        moves += out.false_alarms if out.trajectory.startswith("moves") else 0
    return {"axis": axis_seed, "supply": supply, "false_alarms": alarms,
            "healthy_s": healthy_s, "false_alarms_on_moves": moves}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--axes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--runs-per-axis", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", metavar="PATH")
    add_result_options(ap, "commissioned_baseline")
    args = ap.parse_args()
    jobs = [(a, s, args.runs_per_axis) for a in range(args.seed, args.seed + args.axes)
            for s in (True, False)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(axis_runs, jobs))
    out: dict[str, Any] = {"wall_s": time.perf_counter() - t0}
    for supply in (True, False):
        mine = [r for r in rows if r["supply"] == supply]
        fa = sum(r["false_alarms"] for r in mine)
        healthy = sum(r["healthy_s"] for r in mine)
        name = "supply_measured" if supply else "no_supply_sensor"
        out[name] = {"axes": len(mine), "false_alarms": fa, "healthy_s": healthy,
                     "false_alarms_on_moves": sum(r["false_alarms_on_moves"] for r in mine),
                     "false_alarm_bound_per_hour": false_alarm_bound_per_hour(fa, healthy)}
        print(f"{name}: {fa} false alarms in {healthy:.0f} s "
              f"({out[name]['false_alarms_on_moves']} on point-to-point moves)")
    print(json.dumps(out, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    result = result_name(args)
    if result is not None:
        write_result(result, figures(out), script="scripts/commissioned_baseline.py",
                     sources=SOURCES, data={"axes": args.axes, "seed": args.seed,
                                            "runs_per_axis": args.runs_per_axis, **out})


if __name__ == "__main__":
    main()
