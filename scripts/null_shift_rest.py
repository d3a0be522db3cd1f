"""Monte Carlo of the valve-null-shift check over the realism set (docs/fdi.md, "Valve null
shift"): per seed, a plant drawn as the campaign draws it (every set of the service's
config, realism included) on point-to-point moves with dwells, once healthy and once with a
null shift of a drawn size (1-12 % of the stroke, either sign) at a drawn onset.

Prints, per run and in all: the healthy rest windows' null estimates against their bound
(the largest ratio), the check's false alarms, and for the shifted runs what the service
isolated first and when, and the identified size against the true one. Last line JSON;
the figures go to ``results/null_shift_rest.json`` (``--result NAME``, ``--no-result``;
ehfdi/results.py).
"""

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from dbc.messages import FaultKind, IsolatedFault
from ehfdi.campaign.draw import draw_plant, log_uniform
from ehfdi.harness import run_closed_loop
from ehfdi.results import Figure, add_result_options, result_name, write_result
from ehfdi.scenario import Scenario, ScenarioFault
from service.config import load_service_config
from service.events import EventKind
from service.fdi.null_shift import NullShiftCheck
from service.trajectory import TrajectoryConfig

RUN_S = 20.0
SOURCES = ["service/fdi", "service/pipeline.py", "service/accommodation/null_offset.py",
           "ehfdi/campaign/draw.py", "ehfdi/harness.py", "sim_node", "config/service.yaml"]


def figures(s: dict[str, Any]) -> list[Figure]:
    runs = s["runs"]
    return [
        Figure("healthy_null_alarms", f"healthy runs with a null-shift alarm, of {runs}",
               s["healthy_null_alarms"], "runs", "0", s["healthy_null_alarms"] == 0),
        Figure("healthy_runs_with_any_detection", f"healthy runs with any detection, of {runs}",
               s["healthy_runs_with_any_detection"], "runs"),
        Figure("healthy_max_ratio_max", "healthy rest windows: largest |estimate| / bound",
               s["healthy_max_ratio_max"], "", "< 1", None if s["healthy_max_ratio_max"] is None
               else s["healthy_max_ratio_max"] < 1.0),
        Figure("null_isolated_at_all", f"shifted runs isolated as a null shift, of {runs}",
               s["null_isolated_at_all"], "runs"),
        Figure("null_delay_median_s", "null shift isolated after the onset, median",
               s["null_delay_median_s"], "s"),
        Figure("size_ratio_median", "identified / true null shift, median",
               s["size_ratio_median"], ""),
    ]


def _recording_estimates() -> list[float]:
    """Every rest window's |estimate| / bound of the runs in this process from now on."""
    ratios: list[float] = []
    estimate = NullShiftCheck.estimate

    def recorded(self: NullShiftCheck, u: float, p1: float, p2: float) -> tuple[float, float]:
        null, bound = estimate(self, u, p1, p2)
        ratios.append(abs(null) / bound)
        return null, bound

    NullShiftCheck.estimate = recorded  # type: ignore[method-assign]
    return ratios


def one(seed: int) -> dict[str, Any]:
    cfg = load_service_config()
    rng = np.random.default_rng(np.random.SeedSequence([20261224, seed]))
    plant = draw_plant(rng, cfg)
    start, stroke = float(rng.uniform(-0.04, 0.0)), float(rng.uniform(0.01, 0.06))
    trajectory = TrajectoryConfig(kind="point_to_point", start_m=start, end_m=start + stroke,
                                  move_s=float(rng.uniform(0.6, 1.5)),
                                  dwell_s=float(rng.uniform(1.0, 3.0)))
    size = log_uniform(rng, 0.01, 0.12) * (1.0 if rng.random() < 0.5 else -1.0)
    onset = float(rng.uniform(4.0, RUN_S - 8.0))
    ratios = _recording_estimates()
    healthy = run_closed_loop(Scenario(f"null-{seed}", duration_s=RUN_S, seed=seed,
                                       trajectory=trajectory, plant=plant), cfg)
    healthy_ratios = list(ratios)
    false_null = any(e.kind is EventKind.ISOLATION and e.detail == "VALVE_NULL_SHIFT"
                     for _, e in healthy.events)
    detections = [t for t, e in healthy.events if e.kind is EventKind.DETECTION]
    shifted = run_closed_loop(Scenario(
        f"null-{seed}", duration_s=RUN_S, seed=seed, trajectory=trajectory, plant=plant,
        faults=(ScenarioFault(kind=FaultKind.VALVE_NULL_SHIFT, magnitude=size, onset_s=onset),)),
        cfg)
    isolations = [(t, e) for t, e in shifted.events if e.kind is EventKind.ISOLATION and t >= onset]
    first = isolations[0] if isolations else None
    null_iso = [(t, e) for t, e in isolations if e.detail == IsolatedFault.VALVE_NULL_SHIFT.name]
    return {
        "seed": seed, "size": size, "onset_s": onset, "dwell_s": trajectory.dwell_s,
        "healthy_max_ratio": max(healthy_ratios) if healthy_ratios else None,
        "healthy_windows": len(healthy_ratios), "healthy_null_alarm": false_null,
        "healthy_any_detection": bool(detections),
        "first_isolated": first[1].detail if first else None,
        "first_isolated_after_s": first[0] - onset if first else None,
        "null_isolated_after_s": null_iso[0][0] - onset if null_iso else None,
        "size_ratio": (float(null_iso[0][1].value) / size
                       if null_iso and null_iso[0][1].value is not None else None),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=40, help="seeds (default 40)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    add_result_options(ap, "null_shift_rest")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    results = []
    with ProcessPoolExecutor(a.jobs) as pool:
        for i, r in enumerate(pool.map(one, range(1, a.runs + 1)), 1):
            results.append(r)
            print(f"[{i}/{a.runs}] seed {r['seed']}: size {r['size'] * 100:+.2f} %, healthy "
                  f"max |u0|/bound {r['healthy_max_ratio']}, first isolated "
                  f"{r['first_isolated']} after {r['first_isolated_after_s']}", flush=True)
    s = summary(results, time.perf_counter() - t0)
    target = result_name(a)
    if target is not None:
        write_result(target, figures(s), script="scripts/null_shift_rest.py", sources=SOURCES,
                     data={**s, "results": results})
    print(json.dumps(s))
    return 0


def summary(results: list[dict[str, Any]], wall_s: float) -> dict[str, Any]:
    ratios = [r["healthy_max_ratio"] for r in results if r["healthy_max_ratio"] is not None]
    first = [str(r["first_isolated"]) for r in results]
    sizes = [r["size_ratio"] for r in results if r["size_ratio"] is not None]
    delays = [r["null_isolated_after_s"] for r in results if r["null_isolated_after_s"] is not None]
    return {
        "runs": len(results), "wall_s": round(wall_s, 1),
        "healthy_null_alarms": sum(r["healthy_null_alarm"] for r in results),
        "healthy_runs_with_any_detection": sum(r["healthy_any_detection"] for r in results),
        "healthy_max_ratio_median": float(np.median(ratios)) if ratios else None,
        "healthy_max_ratio_max": max(ratios) if ratios else None,
        "first_isolated": {k: first.count(k) for k in sorted(set(first))},
        "null_isolated_at_all": len(delays),
        "null_delay_median_s": float(np.median(delays)) if delays else None,
        "size_ratio_median": float(np.median(sizes)) if sizes else None,
        "size_ratio_range": [min(sizes), max(sizes)] if sizes else None,
        "nan": any(isinstance(v, float) and math.isnan(v) for r in results for v in r.values()),
    }


if __name__ == "__main__":
    sys.exit(main())
