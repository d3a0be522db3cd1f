#!/usr/bin/env python
"""The identification's goal figures over drawn plants (docs/commissioning.md).

For each of ``--plants`` axes drawn as the randomized campaign draws them
(ehfdi/campaign/draw.py ``draw_plant``: every set of the service's config and its realism
sets, so including what the service does not model: unequal lands, Stribeck friction, air,
supply droop and ripple, sensor lag, underlap), runs the commissioning scenario in
lockstep with recording (accommodation off: a commissioning run does not react to
alarms), identifies the axis from its log (service/commissioning/identify.py, as
``ehfdi identify`` does) and compares with the drawn truth. Prints per parameter the share
within the goal, the median and 95th-percentile error, the share of plants whose truth lies
in the written set, the identification's time per log; then, with the identified config
against the handwritten one on the same plant (both monitor-only): the false alarms in
``HEALTHY_RUNS`` healthy runs of drawn trajectories (the campaign's draw, 24 s each), and
the internal-leakage detectability floor, the smallest of ``LEAK_LADDER`` that the
detectors detect on the first of those trajectories; then JSON.

Truth for the flow gain: the mean of the two lands' (the service models one). For the bulk
modulus: the drawn liquid's (air, where drawn, lowers the effective one at low pressure:
counted as the service's model error, as the campaign counts it).

Usage: ``PYTHONPATH=. python scripts/bench_identify.py [--plants 50] [--seed 1] [--jobs 2]
[--json PATH] [--result NAME | --no-result]``; the figures go to ``results/identify.json``
(ehfdi/results.py).
"""

import argparse
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ehfdi.results import Figure, add_result_options, result_name, write_result

#: the identification's goals: relative for these, absolute for the internal leakage
GOAL_RELATIVE = {"mass_kg": 0.05, "bulk_modulus_pa": 0.05, "flow_gain_m3_per_s_sqrt_pa": 0.05}
GOAL_LEAK_ABS = 1e-13
#: healthy runs per plant and config for the false-alarm comparison
HEALTHY_RUNS = 2
#: internal-leakage step sizes [m^3/(s Pa)] for the detectability floor: from the
#: campaign's smallest (5e-13, the healthy set's edge) up, log-spaced by about 3x
LEAK_LADDER = (5e-13, 1.5e-12, 5e-12)
#: the step's onset in the floor runs: after the campaign's earliest onset (3 s) plus the
#: detectors' restart quiet time, well before the run's end
LEAK_ONSET_S = 6.0
SOURCES = ["service/commissioning", "service/recording/reader.py", "ehfdi/cli/identify.py",
           "ehfdi/campaign/draw.py", "ehfdi/demo.py", "ehfdi/harness.py", "service/fdi",
           "sim_node", "config/service.yaml", "config/scenarios/commissioning.yaml"]


def figures(summary: dict[str, Any]) -> list[Figure]:
    plants = summary["plants"]
    figs = []
    for key, p in summary["params"].items():
        leak = key == "internal_leakage_m3_per_s_pa"
        goal = f"|error| <= {GOAL_LEAK_ABS:g}" if leak else (
            f"within {100 * GOAL_RELATIVE[key]:g} %" if key in GOAL_RELATIVE else None)
        within = p["within_goal"]
        figs += [
            Figure(f"{key}.within_goal", f"{key}: plants identified within the goal, of {plants}",
                   None if within != within else round(100 * within, 1), "%", goal),
            Figure(f"{key}.median_error", f"{key}: error, median",
                   p["median_error"] if leak else round(100 * p["median_error"], 2),
                   "m^3/(s Pa)" if leak else "%"),
            Figure(f"{key}.truth_in_set", f"{key}: truth inside the written set",
                   round(100 * p["truth_in_set"], 1), "%"),
        ]
    for name in ("handwritten", "identified"):
        c = summary[name]
        figs += [
            Figure(f"{name}.false_alarms", f"{name} config: false alarms in "
                   f"{HEALTHY_RUNS * plants} healthy runs", c["false_alarms"], "alarms"),
            Figure(f"{name}.leak_floor_median", f"{name} config: internal-leakage floor, median "
                   "(inf: not detected up to the ladder's top)", c["leak_floor_median"],
                   "m^3/(s Pa)"),
        ]
    figs += [
        Figure("refused", f"plants the identification refused, of {plants}", summary["refused"],
               "plants"),
        Figure("identify_s_median", "identification per log, median",
               round(summary["identify_s_median"], 3), "s"),
        Figure("floor_no_worse_share", "plants whose identified floor is no worse than the "
               "handwritten one", round(100 * summary["floor_no_worse_share"], 1), "%"),
    ]
    return figs


def compare(plant: Any, rng: np.random.Generator, seed: int, configs: dict[str, Any]
            ) -> dict[str, Any]:
    """False alarms and leakage floor per config on one plant (module doc)."""
    from dbc.messages import FaultKind
    from ehfdi.campaign.draw import RUN_S, draw_trajectory
    from ehfdi.harness import run_closed_loop
    from ehfdi.scenario import Scenario, ScenarioFault
    from service.events import EventKind

    trajectories = [draw_trajectory(rng)[0] for _ in range(HEALTHY_RUNS)]
    out: dict[str, Any] = {}
    for name, cfg in configs.items():
        alarms = 0
        for j, tr in enumerate(trajectories):
            sc = Scenario(f"healthy-{j}", duration_s=RUN_S, seed=seed + j, trajectory=tr,
                          plant=plant)
            alarms += sum(1 for _, e in run_closed_loop(sc, cfg).events
                          if e.kind is EventKind.DETECTION)
        floor = None
        for size in LEAK_LADDER:
            sc = Scenario("leak", duration_s=RUN_S, seed=seed, trajectory=trajectories[0],
                          plant=plant, faults=(ScenarioFault(kind=FaultKind.INTERNAL_LEAKAGE,
                                                             magnitude=size,
                                                             onset_s=LEAK_ONSET_S),))
            if any(t >= LEAK_ONSET_S and e.kind in (EventKind.DETECTION, EventKind.ISOLATION)
                   for t, e in run_closed_loop(sc, cfg).events):
                floor = size
                break
        out[name] = {"false_alarms": alarms, "leak_floor": floor}
    return out


def one(args: tuple[int, int, str]) -> dict[str, Any]:
    seed, index, tmp = args
    from ehfdi.campaign.draw import draw_plant
    from ehfdi.cli.identify import identified_config, read_identification_log
    from ehfdi.demo import run_scenario
    from ehfdi.scenario import load_scenario
    from service.commissioning.identify import identify
    from service.config import load_service_config
    from service.recording.reader import read_log
    from service.recording.replay import log_config
    from service.recording.schemas import TOPIC_SAMPLE
    from sim_node.params import load_plant

    cfg = load_service_config()
    rng = np.random.default_rng([seed, index])
    ov = draw_plant(rng, cfg)
    sc = dataclasses.replace(load_scenario("commissioning"), plant=ov, seed=1000 * seed + index)
    log_path = Path(tmp) / f"plant{index}.mcap"
    # a commissioning run does not react to alarms (docs/commissioning.md): the sets are
    # what it is for, so a detection on them must not stop the run
    monitor_only = dataclasses.replace(cfg, accommodation=dataclasses.replace(
        cfg.accommodation, enabled=False))
    run_scenario(sc, record=log_path, service=monitor_only)
    t0 = time.perf_counter()
    read = read_identification_log(log_path)  # as ehfdi identify reads it
    assert not isinstance(read, str), read
    res = identify(read.cfg, [read.samples])
    seconds = time.perf_counter() - t0
    log = read_log(log_path, {TOPIC_SAMPLE})
    kept = res.kept()
    written = Path(tmp) / f"plant{index}.yaml"
    written.write_text(yaml.safe_dump(identified_config(res, None, kept)))
    identified = log_config(log, written)
    log_path.unlink()
    written.unlink()
    h = load_plant().with_overrides(ov).valve
    truth = {"mass_kg": ov.mass_kg, "bulk_modulus_pa": ov.bulk_modulus_pa,
             "flow_gain_m3_per_s_sqrt_pa": 0.5 * (h.flow_gain_1_m3_per_s_sqrt_pa
                                                 + h.flow_gain_2_m3_per_s_sqrt_pa),
             "internal_leakage_m3_per_s_pa": ov.internal_leakage_m3_per_s_pa,
             "coulomb_friction_n": ov.coulomb_friction_n,
             "viscous_damping_n_s_per_m": ov.viscous_damping_n_s_per_m}
    out: dict[str, Any] = {"index": index, "seconds": seconds, "refused": res.refusals(),
                           "air_fraction": float(ov.air_fraction or 0.0), "params": {}}
    for key, truth_value in truth.items():
        assert truth_value is not None  # draw_plant draws every one of them
        value = float(truth_value)
        p = res.parameters[key]
        # a parameter the log does not pin keeps the config's set (service/commissioning/identify.py)
        lo, hi = ((getattr(cfg.model, key).min, getattr(cfg.model, key).max) if key in kept
                  else p.bounds())
        out["params"][key] = {"truth": float(value), "estimate": float(p.value),
                              "kept": key in kept, "in_set": bool(lo <= value <= hi)}
    out["compare"] = compare(ov, rng, 1000 * seed + index,
                             {"handwritten": monitor_only, "identified": identified})
    return out


def _floor_key(floor: float | None) -> float:
    return float("inf") if floor is None else floor


def _median_floor(floors: list[float | None]) -> float:
    return float(np.median([_floor_key(f) for f in floors]))


def run_plants(a: argparse.Namespace) -> list[dict[str, Any]]:
    """:func:`one` for each of ``--plants`` drawn plants, ``--jobs`` at a time."""
    from ehfdi.cli.progress import Progress

    results = []
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(a.jobs) as pool, \
            Progress(sys.stderr) as progress:
        for k, r in enumerate(pool.map(one, [(a.seed, i, tmp) for i in range(a.plants)]), 1):
            results.append(r)
            progress.update(f"  {k} / {a.plants} plants")
    return results


def parameter_summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per parameter over the plants: within the goal, median and p95 error, truth in the
    set, config kept; printed as a table."""
    params: dict[str, Any] = {}
    print(f"{'parameter':32s} {'within goal':>12s} {'median err':>11s} {'p95 err':>9s} "
          f"{'truth in set':>13s} {'config kept':>12s}")
    for key in results[0]["params"]:
        rows = [r["params"][key] for r in results]
        if key == "internal_leakage_m3_per_s_pa":
            err = [abs(x["estimate"] - x["truth"]) for x in rows]
            goal = sum(e <= GOAL_LEAK_ABS for e in err) / len(err)
            fmt = "{:.2e}"
        else:
            err = [abs(x["estimate"] / x["truth"] - 1.0) if x["truth"] else float("inf")
                   for x in rows]
            g = GOAL_RELATIVE.get(key)
            goal = sum(e <= g for e in err) / len(err) if g is not None else float("nan")
            fmt = "{:.1%}"
        in_set = sum(x["in_set"] for x in rows) / len(rows)
        kept_n = sum(x["kept"] for x in rows)
        med, p95 = float(np.median(err)), float(np.percentile(err, 95))
        params[key] = {"within_goal": goal, "median_error": med, "p95_error": p95,
                       "truth_in_set": in_set, "config_kept": kept_n}
        goal_s = "-" if goal != goal else f"{goal:.0%}"
        print(f"{key:32s} {goal_s:>12s} {fmt.format(med):>11s} {fmt.format(p95):>9s} "
              f"{in_set:>13.0%} {kept_n:>12d}")
    return params


def config_summary(results: list[dict[str, Any]], name: str, plants: int) -> dict[str, Any]:
    """The ``name`` config's false alarms and internal-leakage floors over the plants;
    printed."""
    fa = [r["compare"][name]["false_alarms"] for r in results]
    floors = [r["compare"][name]["leak_floor"] for r in results]
    s = {"plants_with_false_alarm": sum(1 for f in fa if f),
         "false_alarms": sum(fa),
         "leak_floor_median": _median_floor(floors),
         "leak_not_detected": sum(1 for f in floors if f is None)}
    print(f"{name:12s} config: false alarms {s['false_alarms']} in {HEALTHY_RUNS * plants}"
          f" healthy runs ({s['plants_with_false_alarm']} plants); internal-leakage floor "
          f"median {s['leak_floor_median']:.2g}, not detected up to {LEAK_LADDER[-1]:.0e} "
          f"on {s['leak_not_detected']} plants")
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plants", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", metavar="PATH")
    add_result_options(ap, "identify")
    a = ap.parse_args()
    if a.plants < 1 or a.jobs < 1:
        ap.error("--plants and --jobs must be at least 1")
    t0 = time.perf_counter()
    results = run_plants(a)
    summary: dict[str, Any] = {"plants": a.plants, "seed": a.seed,
                               "refused": sum(1 for r in results if r["refused"]),
                               "identify_s_median": statistics.median(r["seconds"] for r in results),
                               "identify_s_max": max(r["seconds"] for r in results),
                               "wall_s": time.perf_counter() - t0}
    summary["params"] = parameter_summary(results)
    for name in ("handwritten", "identified"):
        summary[name] = config_summary(results, name, a.plants)
    no_worse = sum(1 for r in results if _floor_key(r["compare"]["identified"]["leak_floor"])
                   <= _floor_key(r["compare"]["handwritten"]["leak_floor"]))
    summary["floor_no_worse_share"] = no_worse / len(results)
    print(f"identified floor no worse than handwritten on {no_worse} of {len(results)} plants")
    print(f"refused: {summary['refused']} of {a.plants}; identification per log median "
          f"{summary['identify_s_median']:.2f} s, max {summary['identify_s_max']:.2f} s; "
          f"{summary['wall_s']:.0f} s wall")
    text = json.dumps({"summary": summary, "results": results})
    target = result_name(a)
    if target is not None:
        write_result(target, figures(summary), script="scripts/bench_identify.py",
                     sources=SOURCES, data={"summary": summary, "results": results})
    print(text)
    if a.json:
        Path(a.json).write_text(text)


if __name__ == "__main__":
    main()
